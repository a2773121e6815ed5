//! The in-process contracts every vehicle subsystem speaks: pure data, no
//! behaviour beyond what the data itself defines. The simulator, the
//! planners, the controllers and the drive-by-wire chain depend on this crate
//! and not on each other, so none of them has to import another to exchange
//! a value.
//!
//! - [`EgoState`]: the ego vehicle's motion, measured or simulated.
//! - [`ActuatorCommand`]: road-wheel angle and acceleration targets.
//! - [`Object`]: an object around the vehicle, its [`ObjectClass`] and
//!   [`Footprint`].
//! - [`Trajectory`] over the planning model's [`State`] and [`Input`].
//! - [`sensors`]: sensor data ([`SensorFrame`]) and its [`SensorSource`].
//! - [`VehicleMotion`]: how the vehicle moved over a control cycle.
pub mod actuator;
pub mod ego;
pub mod motion;
pub mod object;
pub mod sensors;
pub mod trajectory;

pub use actuator::ActuatorCommand;
pub use ego::EgoState;
pub use motion::VehicleMotion;
pub use object::{Footprint, Object, ObjectClass, Uncertainty};
pub use sensors::{
    Detection, DetectionFrame, FixQuality, GnssFix, ImuSample, LidarScan, OdometrySample, SensorFrame, SensorSource,
};
pub use trajectory::{ix, Input, State, Trajectory, NU, NX};
