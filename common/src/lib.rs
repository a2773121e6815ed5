//! Shared contracts of the Tandem vehicle agent and tower station.
//!
//! - [`msg`]: the wire messages, generated from `proto/tandem/v1/*.proto`.
//! - [`codec`]: the one way to encode and decode them, with typed errors.
//! - [`keys`]: every Zenoh key expression, each with its [`qos`] preset.
//! - [`config`]: TOML configuration with command-line overrides.
//! - [`session`]: Zenoh configuration from `config/zenoh/*.json5` and
//!   publishers declared with the key's QoS.
//! - [`geometry`], [`lanelet2`], [`tracking`]: pure geometry, the Lanelet2 map
//!   loader and the pure-pursuit path follower used by vehicle and tower.
//! - [`stats`]: latency summaries.
//! - [`plot`]: the font set-up of every plot.
//! - [`media`]: the latency pixel code, the WebRTC codec set and GStreamer pipelines.
pub mod cli;
pub mod codec;
pub mod config;
pub mod geometry;
pub mod keys;
pub mod lanelet2;
pub mod media;
pub mod msg;
pub mod plot;
pub mod qos;
pub mod session;
pub mod stats;
pub mod time;
pub mod tracking;
