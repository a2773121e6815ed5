//! The ECU emulator of the simulated vehicle: the other end of the Movebox
//! protocol. It consumes the driver's command frames with the checks a real
//! box makes and drives the simulated actuators; it publishes the status
//! frames.
//!
//! Checks on every command frame: the checksum must match (else fault
//! `checksum`), the alive counter must advance by exactly one per message
//! (frozen or jumping: fault `counter`), values must lie within the box's
//! limits (else fault `range`: refused, never clamped into something else),
//! and while enabled each command stream must stay fresh
//! (`command_timeout_ms`, else fault `timeout`). Any fault drops the box to
//! its safe state: steering held, braking at `safe_state_decel_mps2`. Faults
//! latch until the driver acknowledges by sending enable = 0 on both
//! commands, as real boxes require a deliberate re-engagement.
//!
//! Control modes: `Manual` while not enabled (in simulation nobody drives
//! then, so the emulator holds the brake), `Autonomous` while enabled and
//! healthy, `DriverOverride` while the emulated safety driver's input
//! (`SIM_DRIVER_INPUT`, simulation only) is active: the emulated driver
//! brakes the car to a standstill and every command is ignored.
use super::dbc::Database;
use super::movebox::{self, counter_advanced, gear, ControlMode, Faults};
use super::CanFrame;
use std::sync::Arc;
use tandem_types::{ActuatorCommand, EgoState};

/// ECU emulator parameters (`[dbw.ecu_emulator]` in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EcuParams {
    /// A command stream older than this while enabled is a fault, ms.
    pub command_timeout_ms: u32,
    /// Largest road-wheel angle accepted, radians.
    pub max_steering_rad: f64,
    /// Largest acceleration accepted, m/s².
    pub max_accel_mps2: f64,
    /// Largest deceleration accepted (positive), m/s².
    pub max_decel_mps2: f64,
    /// Braking in the safe state, m/s².
    pub safe_state_decel_mps2: f64,
    /// Braking while nobody drives (manual mode in simulation), m/s².
    pub manual_hold_decel_mps2: f64,
    /// Braking of the emulated safety driver during an override, m/s².
    pub override_decel_mps2: f64,
    /// The override ends this long after the last `SIM_DRIVER_INPUT` frame, ms.
    pub override_hold_ms: u32,
    /// Steering-wheel to road-wheel ratio (for `STEER_MODE` = 1).
    pub steering_ratio: f64,
}

/// ECU emulator counters.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct EcuCounters {
    /// Command frames accepted.
    pub accepted: u64,
    /// Frames with a wrong checksum.
    pub checksum_errors: u64,
    /// Frames whose alive counter did not advance by one.
    pub counter_errors: u64,
    /// Frames with values beyond the limits.
    pub range_errors: u64,
    /// Command streams that went stale while enabled.
    pub timeouts: u64,
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Status frames that could not be encoded.
    pub encode_errors: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Stream {
    alive: Option<u8>,
    last_s: Option<f64>,
    enable: bool,
}

/// The emulated box.
#[derive(Debug, Clone)]
pub struct EcuEmulator {
    db: Arc<Database>,
    p: EcuParams,
    steer: Stream,
    long: Stream,
    steer_target_rad: f64,
    accel_target_mps2: f64,
    gear: f64,
    faults: Faults,
    override_until_s: f64,
    /// The emulated safety driver holds the engage button until then.
    engage_until_s: f64,
    /// Time of the last `actuators` call (the status frames' "now").
    now_s: f64,
    mode: ControlMode,
    alive_out: [u8; 4],
    counters: EcuCounters,
}

impl EcuEmulator {
    /// An emulator speaking the protocol of `db`.
    pub fn new(db: Arc<Database>, p: EcuParams) -> Self {
        Self {
            db,
            p,
            steer: Stream::default(),
            long: Stream::default(),
            steer_target_rad: 0.0,
            accel_target_mps2: 0.0,
            gear: gear::DRIVE,
            faults: Faults::default(),
            override_until_s: f64::NEG_INFINITY,
            engage_until_s: f64::NEG_INFINITY,
            now_s: 0.0,
            mode: ControlMode::Manual,
            alive_out: [15; 4],
            counters: EcuCounters::default(),
        }
    }

    /// Current control mode.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// Latched faults.
    pub fn faults(&self) -> Faults {
        self.faults
    }

    /// Counters.
    pub fn counters(&self) -> &EcuCounters {
        &self.counters
    }

    /// Takes in one frame from the bus at `now_s`.
    pub fn on_frame(&mut self, now_s: f64, f: &CanFrame) {
        let Ok(d) = self.db.decode(f) else {
            self.counters.decode_errors += 1;
            return;
        };
        let which = match d.message.as_str() {
            movebox::STEER_CMD => 0,
            movebox::LONG_CMD => 1,
            movebox::SIM_DRIVER_INPUT => {
                let hold_until = now_s + self.p.override_hold_ms as f64 / 1000.0;
                self.override_until_s = match d.get("OVERRIDE").unwrap_or(0.0) > 0.5 {
                    true => hold_until,
                    false => f64::NEG_INFINITY,
                };
                self.engage_until_s = match d.get("ENGAGE").unwrap_or(0.0) > 0.5 {
                    true => hold_until,
                    false => f64::NEG_INFINITY,
                };
                return;
            }
            // Body commands carry no safety function here; status ids are ours.
            _ => return,
        };
        let alive = match self.db.check_integrity(f) {
            Ok(a) => a,
            Err(_) => {
                self.counters.checksum_errors += 1;
                self.faults.checksum = true;
                return;
            }
        };
        let stream = if which == 0 { &mut self.steer } else { &mut self.long };
        let advanced = stream.alive.is_none_or(|prev| counter_advanced(prev, alive));
        stream.alive = Some(alive);
        if !advanced {
            self.counters.counter_errors += 1;
            self.faults.counter = true;
            return;
        }
        let g = |n: &str| d.get(n).unwrap_or(0.0);
        if which == 0 {
            let mut angle = g("STEER_ANGLE_TARGET");
            if g("STEER_MODE") > 0.5 {
                angle /= self.p.steering_ratio;
            }
            if angle.abs() > self.p.max_steering_rad + 1e-9 {
                self.counters.range_errors += 1;
                self.faults.range = true;
                return;
            }
            self.steer_target_rad = angle;
            self.steer.enable = g("STEER_ENABLE") > 0.5;
            self.steer.last_s = Some(now_s);
        } else {
            let a = g("ACCEL_TARGET");
            if a > self.p.max_accel_mps2 + 1e-9 || a < -self.p.max_decel_mps2 - 1e-9 || g("LONG_MODE") > 0.5 {
                // Throttle/brake mode is not emulated: refused like a bad value.
                self.counters.range_errors += 1;
                self.faults.range = true;
                return;
            }
            self.accel_target_mps2 = a;
            let req = g("GEAR_REQUEST");
            if req != gear::NONE {
                self.gear = req;
            }
            self.long.enable = g("LONG_ENABLE") > 0.5;
            self.long.last_s = Some(now_s);
        }
        self.counters.accepted += 1;
        // A deliberate disengagement acknowledges latched faults.
        if !self.steer.enable && !self.long.enable && self.steer.last_s.is_some() && self.long.last_s.is_some() {
            self.faults = Faults::default();
        }
    }

    /// The actuator targets at `now_s` for the vehicle in state `ego`.
    pub fn actuators(&mut self, now_s: f64, ego: &EgoState) -> ActuatorCommand {
        self.now_s = now_s;
        let timeout = self.p.command_timeout_ms as f64 / 1000.0;
        for s in [self.steer, self.long] {
            if s.enable && s.last_s.is_some_and(|t| now_s - t > timeout) && !self.faults.timeout {
                self.faults.timeout = true;
                self.counters.timeouts += 1;
            }
        }
        let hold = ActuatorCommand {
            steering_rad: ego.steering_rad,
            accel_mps2: 0.0,
        };
        self.mode = if now_s <= self.override_until_s {
            ControlMode::DriverOverride
        } else if self.faults.any() {
            ControlMode::SafeState
        } else if self.steer.enable && self.long.enable {
            ControlMode::Autonomous
        } else {
            ControlMode::Manual
        };
        match self.mode {
            ControlMode::DriverOverride => ActuatorCommand {
                accel_mps2: -self.p.override_decel_mps2,
                ..hold
            },
            ControlMode::SafeState => ActuatorCommand {
                accel_mps2: -self.p.safe_state_decel_mps2,
                ..hold
            },
            ControlMode::Manual => ActuatorCommand {
                accel_mps2: -self.p.manual_hold_decel_mps2,
                ..hold
            },
            ControlMode::Autonomous => ActuatorCommand {
                steering_rad: self.steer_target_rad,
                accel_mps2: self.accel_target_mps2,
            },
        }
    }

    fn next_alive(&mut self, k: usize) -> u8 {
        self.alive_out[k] = (self.alive_out[k] + 1) & 0x0F;
        self.alive_out[k]
    }

    /// The status frames of this cycle for the vehicle in state `ego`.
    pub fn status_frames(&mut self, ego: &EgoState, wheel_speeds_mps: [f64; 4]) -> Vec<CanFrame> {
        let b = |x: bool| if x { 1.0 } else { 0.0 };
        let enabled = self.mode == ControlMode::Autonomous;
        let mut status = vec![
            ("CONTROL_MODE", self.mode.raw()),
            ("GEAR", self.gear),
            ("STEER_ENABLED", b(enabled && self.steer.enable)),
            ("LONG_ENABLED", b(enabled && self.long.enable)),
            ("DRIVER_ENGAGE", b(self.now_s <= self.engage_until_s)),
        ];
        status.extend(self.faults.signals());
        let clamp = |v: f64, lim: f64| v.clamp(-lim, lim);
        let w = wheel_speeds_mps.map(|v| v.clamp(0.0, 81.91));
        let frames: [(&str, Vec<(&str, f64)>); 4] = [
            (movebox::STATUS, status),
            (
                movebox::STEER_STATUS,
                vec![("STEER_ANGLE", clamp(ego.steering_rad, 10.0)), ("STEER_RATE", 0.0)],
            ),
            (
                movebox::WHEEL_SPEEDS,
                vec![
                    ("WHEEL_SPEED_FL", w[0]),
                    ("WHEEL_SPEED_FR", w[1]),
                    ("WHEEL_SPEED_RL", w[2]),
                    ("WHEEL_SPEED_RR", w[3]),
                ],
            ),
            (
                movebox::MOTION_STATUS,
                vec![
                    ("LONG_ACCEL", clamp(ego.accel_mps2, 20.0)),
                    ("LAT_ACCEL", clamp(ego.lateral_accel_mps2, 20.0)),
                    ("YAW_RATE", clamp(ego.yaw_rate_radps, 3.0)),
                ],
            ),
        ];
        let mut out = Vec::with_capacity(4);
        for (k, (name, values)) in frames.into_iter().enumerate() {
            let a = self.next_alive(k);
            match self.db.encode_with_integrity(name, &values, a) {
                Ok(f) => out.push(f),
                Err(_) => self.counters.encode_errors += 1,
            }
        }
        out
    }
}
