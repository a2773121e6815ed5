//! Actuator targets.

/// Targets for the actuators (drive-by-wire or the simulated vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorCommand {
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
    /// Longitudinal acceleration, m/s²; negative brakes.
    pub accel_mps2: f64,
}
