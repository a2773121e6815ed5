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
//! - [`sync`]: the poison-tolerant mutex lock every thread uses.
//!
//! Features: with none, the crate is pure and I/O-free (config, geometry,
//! lanelet2, tracking, stats, time, sync), which is all the algorithm crates
//! may use; `wire` adds msg, codec, keys, qos and session (Zenoh), `media`
//! the media contracts (GStreamer, WebRTC), `cli` the command-line pieces,
//! `plot` the plot set-up.
#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "wire")]
pub mod codec;
pub mod config;
pub mod geometry;
#[cfg(feature = "wire")]
pub mod keys;
pub mod lanelet2;
#[cfg(feature = "media")]
pub mod media;
#[cfg(feature = "wire")]
pub mod msg;
#[cfg(feature = "plot")]
pub mod plot;
#[cfg(feature = "wire")]
pub mod qos;
#[cfg(feature = "wire")]
pub mod session;
pub mod stats;
pub mod sync;
pub mod time;
pub mod tracking;
