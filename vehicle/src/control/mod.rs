//! Tracking control: turns a reference path and speed into actuator targets.
//!
//! This first controller is pure pursuit for steering plus a speed PI; the
//! T-MPC++ planner replaces the path source later, not this interface.
pub mod path_tracker;
pub mod speed_pi;

pub use path_tracker::{PathTracker, TrackerParams};
pub use speed_pi::{SpeedPi, SpeedPiParams};

/// Targets for the actuators (drive-by-wire or the simulated vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorCommand {
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
    /// Longitudinal acceleration, m/s²; negative brakes.
    pub accel_mps2: f64,
}
