//! The embedded simulated vehicle: the default backend of the agent when no
//! hardware is configured.
//!
//! Stepped with explicit time; no I/O, no clock.
pub mod bicycle;

pub use bicycle::{BicycleParams, BicycleState, KinematicBicycle};
