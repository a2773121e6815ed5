//! Vehicle video and cabin audio at the tower.
//!
//! - [`config`]: `[media]` of `tower.toml`.
//! - [`decoder`]: one camera's RTP → GStreamer decode → latency read-out,
//!   window with overlay, recording.
//! - [`camera_overlay`]: the vehicle's objects projected into a camera's
//!   picture through the calibration the vehicle sent.
//! - [`audio_decoder`]: the cabin audio track: RTP, Opus decode, level.
//! - [`audio_out`]: the operator's sound: the cabin audio and the alerts
//!   mixed, played and/or recorded.
//! - [`report`]: glass-to-glass latency, frame rate, loss and bitrate per
//!   camera over time; JSON, Markdown and a plot.
//! - [`client`]: signalling with the vehicle over Zenoh and the peer
//!   connection; asks again when video stalls.
pub mod audio_decoder;
pub mod audio_out;
pub mod camera_overlay;
pub mod client;
pub mod config;
pub mod decoder;
pub mod report;

pub use config::MediaConfig;
