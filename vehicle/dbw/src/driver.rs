//! The drive-by-wire driver of the vehicle agent: turns actuator targets
//! into Movebox command frames once per control cycle (100 Hz, the agent's
//! physics loop; the body frame every tenth cycle) and reads the box's
//! status frames back.
//!
//! It checks every status frame (checksum, alive counter advancing by one
//! per message, decodable) and counts what fails; watches for the status
//! stream stopping (`status_timeout_ms`); and refuses to send enable while
//! the box reports a fault, its safe state, a driver override, or nothing
//! recent. What it learned is [`MoveboxDriver::health`], which the mode
//! logic turns into `Manual` (driver override) or `SafeStop` (faults).
//!
//! Pure: frames in and out, time passed in.
use super::dbc::Database;
use super::movebox::{self, counter_advanced, ControlMode, Faults};
use super::CanFrame;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Driver parameters (`[dbw.driver]` in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DriverParams {
    /// The box counts as silent after this long without `MB_STATUS`, ms.
    pub status_timeout_ms: u32,
    /// Steering rate limit sent with every steering command, rad/s.
    pub steer_rate_limit_radps: f64,
    /// Cycles between body frames (10 at 100 Hz: 10 Hz).
    pub body_every_cycles: u32,
}

/// What the driver is asked to command this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DbwCommand {
    /// Whether the vehicle should be under automated control.
    pub enable: bool,
    /// Road-wheel angle, radians.
    pub steering_rad: f64,
    /// Longitudinal acceleration, m/s².
    pub accel_mps2: f64,
    /// Gear request (`movebox::gear`).
    pub gear: f64,
    /// Hazard lights.
    pub hazard: bool,
    /// Horn.
    pub horn: bool,
}

/// The box's state as last reported.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct BoxStatus {
    /// Control mode.
    pub control_mode: ControlMode,
    /// Gear (`movebox::gear`).
    pub gear: f64,
    /// Steering enabled.
    pub steer_enabled: bool,
    /// Longitudinal control enabled.
    pub long_enabled: bool,
    /// Fault flags.
    pub faults: Faults,
    /// The safety driver presses the engage button.
    pub driver_engage: bool,
    /// Measured road-wheel angle, radians.
    pub steer_angle_rad: f64,
    /// Measured steering rate, rad/s.
    pub steer_rate_radps: f64,
    /// Wheel speeds FL, FR, RL, RR, m/s.
    pub wheel_speeds_mps: [f64; 4],
    /// Longitudinal acceleration, m/s².
    pub long_accel_mps2: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
}

/// What the mode logic needs to know.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Health {
    /// No status received yet.
    Starting,
    /// Status fresh, no fault, under automated control or ready for it.
    Ok,
    /// The human took over.
    DriverOverride,
    /// The box reports faults or its safe state.
    Fault(String),
    /// The status stream stopped.
    StatusTimeout,
}

/// Integrity and protocol counters.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct DriverCounters {
    /// Command frames sent.
    pub frames_sent: u64,
    /// Status frames accepted.
    pub frames_accepted: u64,
    /// Frames with a wrong checksum.
    pub checksum_errors: u64,
    /// Frames whose alive counter did not advance by one.
    pub counter_jumps: u64,
    /// Frames that did not decode (unknown id, short).
    pub decode_errors: u64,
    /// Times the status stream went silent.
    pub status_timeouts: u64,
    /// Cycles where enable was wanted but refused.
    pub enable_refused: u64,
    /// Command frames that could not be encoded (a parameter outside the DBC range).
    pub encode_errors: u64,
}

/// The driver.
#[derive(Debug, Clone)]
pub struct MoveboxDriver {
    db: Arc<Database>,
    p: DriverParams,
    alive: BTreeMap<&'static str, u8>,
    last_alive_in: BTreeMap<u32, u8>,
    status: BoxStatus,
    last_status_s: Option<f64>,
    timed_out: bool,
    cycle: u64,
    counters: DriverCounters,
}

impl MoveboxDriver {
    /// A driver speaking the protocol of `db`.
    pub fn new(db: Arc<Database>, p: DriverParams) -> Self {
        Self {
            db,
            p,
            alive: BTreeMap::new(),
            last_alive_in: BTreeMap::new(),
            status: BoxStatus::default(),
            last_status_s: None,
            timed_out: false,
            cycle: 0,
            counters: DriverCounters::default(),
        }
    }

    /// The box's last reported state.
    pub fn status(&self) -> &BoxStatus {
        &self.status
    }

    /// Counters.
    pub fn counters(&self) -> &DriverCounters {
        &self.counters
    }

    /// The health at `now_s` (also counts a status time-out once).
    pub fn health(&mut self, now_s: f64) -> Health {
        let Some(last) = self.last_status_s else {
            return Health::Starting;
        };
        if now_s - last > self.p.status_timeout_ms as f64 / 1000.0 {
            if !self.timed_out {
                self.timed_out = true;
                self.counters.status_timeouts += 1;
            }
            return Health::StatusTimeout;
        }
        match self.status.control_mode {
            ControlMode::DriverOverride => Health::DriverOverride,
            ControlMode::SafeState => Health::Fault(format!("safe state ({})", self.status.faults.names().join(", "))),
            _ if self.status.faults.any() => Health::Fault(self.status.faults.names().join(", ")),
            _ => Health::Ok,
        }
    }

    fn next_alive(&mut self, message: &'static str) -> u8 {
        let a = self.alive.entry(message).or_insert(15);
        *a = (*a + 1) & 0x0F;
        *a
    }

    /// The command frames of this cycle. Enable is sent only while the box
    /// is healthy (fresh status, no fault, no override).
    pub fn frames(&mut self, now_s: f64, cmd: &DbwCommand) -> Vec<CanFrame> {
        let allowed = self.health(now_s) == Health::Ok;
        if cmd.enable && !allowed {
            self.counters.enable_refused += 1;
        }
        let en = if cmd.enable && allowed { 1.0 } else { 0.0 };
        // Values beyond the protocol's range are clamped to it here, before
        // encoding: the codec refuses out-of-range values instead of wrapping.
        let steer = cmd.steering_rad.clamp(-10.0, 10.0);
        let accel = cmd.accel_mps2.clamp(-10.0, 10.0);
        let mut out = Vec::with_capacity(3);
        let a = self.next_alive(movebox::STEER_CMD);
        let steer_frame = self.db.encode_with_integrity(
            movebox::STEER_CMD,
            &[
                ("STEER_ENABLE", en),
                ("STEER_MODE", 0.0),
                ("STEER_ANGLE_TARGET", if steer.is_finite() { steer } else { 0.0 }),
                ("STEER_RATE_LIMIT", self.p.steer_rate_limit_radps),
            ],
            a,
        );
        let a = self.next_alive(movebox::LONG_CMD);
        let long_frame = self.db.encode_with_integrity(
            movebox::LONG_CMD,
            &[
                ("LONG_ENABLE", en),
                ("LONG_MODE", 0.0),
                // A non-finite demand brakes hard rather than disappearing.
                ("ACCEL_TARGET", if accel.is_finite() { accel } else { -6.0 }),
                ("GEAR_REQUEST", cmd.gear),
            ],
            a,
        );
        for f in [steer_frame, long_frame] {
            match f {
                Ok(f) => out.push(f),
                Err(_) => self.counters.encode_errors += 1,
            }
        }
        if self.cycle.is_multiple_of(self.p.body_every_cycles.max(1) as u64) {
            let a = self.next_alive(movebox::BODY_CMD);
            let b = |x: bool| if x { 1.0 } else { 0.0 };
            match self.db.encode_with_integrity(
                movebox::BODY_CMD,
                &[("HAZARD_LIGHTS", b(cmd.hazard)), ("HORN", b(cmd.horn))],
                a,
            ) {
                Ok(f) => out.push(f),
                Err(_) => self.counters.encode_errors += 1,
            }
        }
        self.cycle += 1;
        self.counters.frames_sent += out.len() as u64;
        out
    }

    /// Takes in one frame from the bus.
    pub fn on_frame(&mut self, now_s: f64, f: &CanFrame) {
        let decoded = match self.db.decode(f) {
            Ok(d) => d,
            Err(_) => {
                self.counters.decode_errors += 1;
                return;
            }
        };
        // Our own command ids echo on real buses and are not status.
        if matches!(
            decoded.message.as_str(),
            movebox::STEER_CMD | movebox::LONG_CMD | movebox::BODY_CMD | movebox::SIM_DRIVER_INPUT
        ) {
            return;
        }
        let alive = match self.db.check_integrity(f) {
            Ok(a) => a,
            Err(_) => {
                self.counters.checksum_errors += 1;
                return;
            }
        };
        if let Some(prev) = self.last_alive_in.insert(f.id, alive) {
            if !counter_advanced(prev, alive) {
                self.counters.counter_jumps += 1;
            }
        }
        self.counters.frames_accepted += 1;
        let g = |n: &str| decoded.get(n).unwrap_or(0.0);
        let s = &mut self.status;
        match decoded.message.as_str() {
            movebox::STATUS => {
                s.control_mode = ControlMode::from_raw(g("CONTROL_MODE")).unwrap_or(ControlMode::SafeState);
                s.gear = g("GEAR");
                s.steer_enabled = g("STEER_ENABLED") > 0.5;
                s.long_enabled = g("LONG_ENABLED") > 0.5;
                s.driver_engage = g("DRIVER_ENGAGE") > 0.5;
                s.faults = Faults {
                    counter: g("FAULT_COUNTER") > 0.5,
                    checksum: g("FAULT_CHECKSUM") > 0.5,
                    timeout: g("FAULT_TIMEOUT") > 0.5,
                    range: g("FAULT_RANGE") > 0.5,
                    actuator: g("FAULT_ACTUATOR") > 0.5,
                };
                self.last_status_s = Some(now_s);
                self.timed_out = false;
            }
            movebox::STEER_STATUS => {
                s.steer_angle_rad = g("STEER_ANGLE");
                s.steer_rate_radps = g("STEER_RATE");
            }
            movebox::WHEEL_SPEEDS => {
                s.wheel_speeds_mps = [
                    g("WHEEL_SPEED_FL"),
                    g("WHEEL_SPEED_FR"),
                    g("WHEEL_SPEED_RL"),
                    g("WHEEL_SPEED_RR"),
                ];
            }
            movebox::MOTION_STATUS => {
                s.long_accel_mps2 = g("LONG_ACCEL");
                s.yaw_rate_radps = g("YAW_RATE");
            }
            _ => {}
        }
    }
}
