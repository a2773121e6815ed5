//! The Tandem vehicle agent.
//!
//! Pure, deterministic algorithms stepped with explicit time:
//! - [`sim`]: the embedded simulated vehicle (kinematic bicycle).
//! - [`control`]: path tracking (pure pursuit + speed PI).
//! - [`teleop`]: control grant, command validation, staged deadman.
//! - [`modes`]: operating modes.
//! - [`core`]: all of the above combined into one steppable core.
//!
//! Wiring: [`agent`] connects the core to Zenoh and the clock; [`world`]
//! loads the map; [`config`] reads `config/vehicle.toml`.
pub mod agent;
pub mod config;
pub mod control;
pub mod core;
pub mod modes;
pub mod sim;
pub mod teleop;
pub mod world;
