//! Camera video and cabin audio from the vehicle to its towers over WebRTC.
//!
//! - [`config`]: `[media]` of `vehicle.toml`.
//! - [`scene`]: the snapshot of the simulated world the synthetic camera and
//!   microphone read, written by the physics loop.
//! - [`video_feed`]: one camera: source (synthetic render, V4L2 or any
//!   GStreamer source), latency pixel code, encoder (x264 zerolatency or VP8).
//! - [`audio_feed`]: the cabin microphone: synthetic engine and road noise or
//!   ALSA/PulseAudio, Opus.
//! - [`congestion`]: the GCC estimate split into per-camera encoder targets,
//!   with frame-rate and resolution steps below the bitrate floor.
//! - [`queue_delay`]: the delay half of congestion control, from the
//!   standing queue the path adds (webrtc-rs GCC's does not react to it).
//! - [`peer`]: one WebRTC peer connection to one tower.
//! - [`service`]: Zenoh signalling, peer lifetimes and statistics.
//!
//! See `README.md` next to this file for the design note.
pub mod audio_feed;
pub mod config;
pub mod congestion;
pub mod peer;
pub mod queue_delay;
pub mod scene;
pub mod service;
pub mod video_feed;

pub use config::MediaConfig;
