//! The embedded simulated world: the default backend of the vehicle agent
//! when no hardware is configured, and the ground of every headless
//! experiment.
//!
//! - [`world`]: [`SimWorld`], stepped with explicit time; no I/O, no clock.
//! - [`scenario`]: scenario files (`config/scenarios/*.toml`).
//! - [`ego`]: the ego vehicle (actuators, kinematic or single-track dynamics).
//! - [`actors`]: pedestrians (social force) and cyclists.
//! - [`collision`]: exact footprint collision checking and minimum distances.
//! - [`sensors`]: LiDAR, GNSS, IMU, wheel odometry, simulated object detector,
//!   synthetic camera images.
//! - [`cabin_audio`]: synthetic cabin sound tied to speed.
pub mod actors;
pub mod cabin_audio;
pub mod collision;
pub mod ego;
pub mod scenario;
pub mod sensors;
pub mod world;

pub use ego::{Ego, EgoModel, EgoParams, EgoState};
pub use scenario::Scenario;
pub use world::{Observations, SimError, SimParams, SimWorld};
