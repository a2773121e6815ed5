//! The Tandem Remote Control Tower station.
//!
//! - [`input`]: driving sources (keyboard, script, virtual operator).
//! - [`station`]: runtime wiring (discovery, status, grant, commands).
//! - [`config`]: reads `config/tower.toml`.
pub mod config;
pub mod input;
pub mod station;
