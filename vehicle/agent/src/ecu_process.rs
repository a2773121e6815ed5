//! `vehicle ecu-emulator`: the box side of the drive-by-wire as its own
//! process on a CAN bus, standing in for a car: the Movebox ECU emulator
//! (`tandem_dbw::ecu`) in front of the simulated car's ego dynamics
//! (`[sim.ego]`). The agent with `[vehicle] backend = "can"` drives it over
//! the bus exactly as it would drive a car with a Movebox.
//!
//! Each cycle (`agent.physics_hz` on the wall clock): every frame received
//! since the last cycle goes to the emulator, its actuator targets move the
//! ego, and the status frames (mode, steering, wheel speeds, motion) go out.
//! The emulated safety driver (`SIM_DRIVER_INPUT`, from `vehicle can send`)
//! works as on the agent's in-process chain.
use crate::can_tools::open;
use crate::config::VehicleConfig;
use crate::dbw::bus::{drain, BusConfig};
use crate::dbw::dbc::Database;
use crate::dbw::ecu::{EcuCounters, EcuEmulator};
use crate::sim::ego::Ego;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tandem_common::geometry::Pose2;

/// What the emulator did, printed as JSON when it stops.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EcuReport {
    /// Bus it ran on.
    pub bus: String,
    /// Wall time it ran, s.
    pub duration_s: f64,
    /// Control cycles run.
    pub cycles: u64,
    /// Frames received from the bus.
    pub frames_received: u64,
    /// Status frames sent.
    pub frames_sent: u64,
    /// Receive or send errors.
    pub bus_errors: u64,
    /// Cycles in the emulator's `Autonomous` mode (commands applied).
    pub autonomous_cycles: u64,
    /// Distance the emulated car drove, m.
    pub distance_m: f64,
    /// Its top speed, m/s.
    pub max_speed_mps: f64,
    /// The emulator's own counters (command checks).
    pub ecu: EcuCounters,
}

/// Runs the emulator on `bus` until `stop` is set or `duration` passes.
pub fn run(
    cfg: &VehicleConfig,
    bus: &BusConfig,
    duration: Option<Duration>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<EcuReport> {
    let db = Arc::new(Database::load(&cfg.dbw.dbc)?);
    let mut bus = open(bus)?;
    let mut ecu = EcuEmulator::new(db, cfg.dbw.ecu_emulator);
    let e = cfg.sim.ego;
    let mut ego = Ego::new(e, Pose2::default(), 0.0);
    let dt = 1.0 / cfg.agent.physics_hz;
    let start = Instant::now();
    let mut report = EcuReport {
        bus: bus.name(),
        duration_s: 0.0,
        cycles: 0,
        frames_received: 0,
        frames_sent: 0,
        bus_errors: 0,
        autonomous_cycles: 0,
        distance_m: 0.0,
        max_speed_mps: 0.0,
        ecu: EcuCounters::default(),
    };
    tracing::info!(bus = %report.bus, hz = cfg.agent.physics_hz, "ECU emulator running");
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| start.elapsed() < d) {
        let now = start.elapsed().as_secs_f64();
        let d = drain(bus.as_mut(), |f| ecu.on_frame(now, f));
        report.frames_received += d.frames;
        if d.errors > 0 {
            report.bus_errors += d.errors;
            tracing::debug!(errors = d.errors, "malformed frames dropped");
        }
        let cmd = ecu.actuators(now, ego.state());
        if ecu.mode() == crate::dbw::movebox::ControlMode::Autonomous {
            report.autonomous_cycles += 1;
        }
        let before = ego.state().pose.p;
        ego.step(dt, cmd);
        let s = *ego.state();
        report.distance_m += s.pose.p.dist(before);
        report.max_speed_mps = report.max_speed_mps.max(s.speed_mps);
        for f in ecu.status_frames(&s, s.wheel_speeds(e.track_m, e.wheelbase_m)) {
            match bus.send(&f) {
                Ok(()) => report.frames_sent += 1,
                Err(_) => report.bus_errors += 1,
            }
        }
        report.cycles += 1;
        // Paced on the wall clock: the next cycle at its slot, never bunched.
        let next = Duration::from_secs_f64(report.cycles as f64 * dt);
        if let Some(wait) = next.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    report.duration_s = start.elapsed().as_secs_f64();
    report.ecu = ecu.counters().clone();
    Ok(report)
}
