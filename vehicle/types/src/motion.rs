//! How the vehicle moved over one control cycle, as its interface reports it.
use crate::{ActuatorCommand, EgoState};

/// What one control cycle of the vehicle interface gave back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleMotion {
    /// Actuator targets for a simulated ego: the simulated world moves it.
    Actuate(ActuatorCommand),
    /// The vehicle moved by itself (a real car, or one behind a bus): its
    /// measured motion.
    Measured(EgoState),
}
