//! The Tandem Remote Control Tower station.
//!
//! - [`input`]: driving sources (keyboard, script, virtual operator).
//! - [`media`]: vehicle video and audio over WebRTC: decode, show, measure.
//! - [`station`]: runtime wiring (discovery, status, grant, commands).
//! - [`bev`], [`bev_window`]: the bird's-eye view of what the vehicle
//!   plans around, as PNG and as a live window.
//! - [`config`]: reads `config/tower.toml`.
pub mod bev;
pub mod bev_window;
pub mod config;
pub mod input;
pub mod media;
pub mod station;
