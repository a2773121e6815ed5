//! `[media]`: cameras, microphone, encoder and congestion-control bounds.
use super::queue_delay::QueueDelayConfig;
use serde::Deserialize;
use std::path::PathBuf;
use tandem_common::media::webrtc::VideoCodec;

/// Media streaming to the towers.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediaConfig {
    /// Offer media to towers that ask (else media requests are refused).
    pub enabled: bool,
    /// Towers allowed to receive media; empty: any tower that asks.
    pub towers: Vec<String>,
    /// Local UDP addresses WebRTC binds (`0.0.0.0:0`: every interface
    /// except loopback, fresh ports).
    pub bind_addrs: Vec<String>,
    /// Video codec.
    pub codec: VideoCodec,
    /// x264 `speed-preset` (ultrafast … medium).
    pub x264_speed_preset: String,
    /// Encoder threads per camera (x264 `threads`; 0: x264 decides).
    pub encoder_threads: u32,
    /// A keyframe at least this often, s (and at every new session).
    pub keyframe_interval_s: f64,
    /// A tower's keyframe request (its decoder lost a packet NACK did not
    /// repair) forces a keyframe at most this often per camera, ms.
    pub keyframe_request_min_interval_ms: u32,
    /// Encoder rate-control buffer, ms: small keeps every frame near the
    /// average size, so a capped link never sees a burst (x264 `vbv-buf-capacity`,
    /// VP8 `buffer-size`).
    pub encoder_vbv_ms: u32,
    /// Congestion control: the estimate for all cameras together.
    pub bitrate: BitrateConfig,
    /// The delay half of congestion control (GCC's own reads no gradual queue).
    pub queue_delay: QueueDelayConfig,
    /// Cameras, in index order (the index travels in the pixel code).
    pub cameras: Vec<CameraConfig>,
    /// The cabin microphone.
    pub audio: AudioConfig,
    /// Statistics to the tower (`media/<tid>/stats`), Hz.
    pub stats_hz: f64,
}

/// Bounds of the congestion controller and the encoders.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BitrateConfig {
    /// Estimate at session start, all cameras together, kbit/s.
    pub start_kbps: u32,
    /// Lowest estimate, all cameras together, kbit/s.
    pub min_kbps: u32,
    /// Highest estimate, all cameras together, kbit/s.
    pub max_kbps: u32,
    /// Lowest encoder target per camera, kbit/s: below it the quality
    /// ladder steps down (half frame rate, then half resolution).
    pub camera_floor_kbps: u32,
    /// Highest encoder target per camera, kbit/s.
    pub camera_max_kbps: u32,
    /// A step back up needs this factor above the floor of the level above.
    pub step_up_factor: f64,
    /// Time the estimate must stay past a step threshold, s.
    pub step_hold_s: f64,
    /// Share of the estimate the video encoders aim at: the pacer sends at
    /// exactly the estimate, so audio, retransmissions and RTP/SRTP
    /// overhead need the rest.
    pub video_fraction: f64,
    /// Most the sender may be ahead of the estimate before it skips frames
    /// (and resumes at a fresh keyframe), ms of the estimate: bounds the
    /// pacer's queue, so video is never seconds old.
    pub max_backlog_ms: u32,
}

/// One camera.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Name, shown at the tower (one key chunk: `[A-Za-z0-9_-]`).
    pub name: String,
    /// Frame width, px (a multiple of 40 keeps the pixel code exact).
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// Frames per second.
    pub fps: u32,
    /// Where the pictures come from.
    pub source: CameraSource,
}

/// Where a camera's pictures come from.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CameraSource {
    /// Rendered from the simulated world through this pinhole at this mount.
    Synthetic(CameraMount),
    /// A V4L2 capture device.
    V4l2 {
        /// Device node, e.g. `/dev/video0`.
        device: PathBuf,
        /// Its mount and field of view, if calibrated: sent to the towers,
        /// which draw the objects into its picture.
        #[serde(default)]
        mount: Option<CameraMount>,
    },
    /// Any GStreamer source description producing raw video, e.g.
    /// `videotestsrc is-live=true pattern=ball`.
    Gst {
        /// gst-launch syntax, without the caps and sink (Tandem adds them).
        pipeline: String,
        /// See `V4l2::mount`.
        #[serde(default)]
        mount: Option<CameraMount>,
    },
}

/// A camera's mount and field of view: an undistorted pinhole (distortion is
/// not modelled) at a mount in the rear-axle frame (x forward, y left, z
/// up). A synthetic camera renders through it; a capture device's is its
/// calibration, which the towers' overlay takes.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Forward of the rear axle, m.
    pub x_m: f64,
    /// To the left, m.
    pub y_m: f64,
    /// Above the ground, m.
    pub z_m: f64,
    /// Heading relative to the vehicle, degrees (left positive).
    pub yaw_deg: f64,
    /// Down tilt, degrees.
    pub pitch_deg: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
}

/// The cabin microphone.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AudioConfig {
    /// Send audio.
    pub enabled: bool,
    /// Where the sound comes from.
    pub source: AudioSource,
    /// Opus bitrate, kbit/s.
    pub bitrate_kbps: u32,
    /// Opus frame, ms (10, 20, 40 or 60).
    pub frame_ms: u32,
}

/// Where the cabin sound comes from.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum AudioSource {
    /// Engine and road noise synthesised from the vehicle's speed.
    Synthetic,
    /// An ALSA capture device (`default`, `hw:1,0`, …).
    Alsa {
        /// ALSA device name.
        device: String,
    },
    /// The PulseAudio (or PipeWire-pulse) default source.
    Pulse,
    /// Any GStreamer source description producing raw audio.
    Gst {
        /// gst-launch syntax, without caps and sink.
        pipeline: String,
    },
}

impl MediaConfig {
    /// Checks the fields; the error names the field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let f = |field: &str, msg: String| Err((format!("media.{field}"), msg));
        let b = &self.bitrate;
        if !(b.min_kbps > 0 && b.min_kbps <= b.start_kbps && b.start_kbps <= b.max_kbps) {
            return f(
                "bitrate.start_kbps",
                "needs 0 < min_kbps <= start_kbps <= max_kbps".into(),
            );
        }
        if !(b.camera_floor_kbps > 0 && b.camera_floor_kbps <= b.camera_max_kbps) {
            return f(
                "bitrate.camera_floor_kbps",
                "needs 0 < camera_floor_kbps <= camera_max_kbps".into(),
            );
        }
        if !(b.video_fraction > 0.0 && b.video_fraction <= 1.0) {
            return f("bitrate.video_fraction", "must be in (0, 1]".into());
        }
        if !(50..=5000).contains(&b.max_backlog_ms) {
            return f("bitrate.max_backlog_ms", "must be 50 to 5000 ms".into());
        }
        if b.step_up_factor < 1.0 || b.step_hold_s < 0.0 {
            return f(
                "bitrate.step_up_factor",
                "needs step_up_factor >= 1 and step_hold_s >= 0".into(),
            );
        }
        let q = &self.queue_delay;
        if !(q.low_ms > 0.0 && q.low_ms < q.high_ms && q.high_ms <= 2000.0) {
            return f("queue_delay.high_ms", "needs 0 < low_ms < high_ms <= 2000".into());
        }
        if !(q.decrease_factor > 0.0 && q.decrease_factor < 1.0) {
            return f("queue_delay.decrease_factor", "must be in (0, 1)".into());
        }
        if !(q.increase_per_s > 0.0 && q.increase_per_s <= 1.0) {
            return f("queue_delay.increase_per_s", "must be in (0, 1]".into());
        }
        if !(q.near_ceiling_increase_per_s > 0.0 && q.near_ceiling_increase_per_s <= 1.0 && q.ceiling_margin >= 0.0) {
            return f(
                "queue_delay.near_ceiling_increase_per_s",
                "needs near_ceiling_increase_per_s in (0, 1] and ceiling_margin >= 0".into(),
            );
        }
        if !(q.smoothing > 0.0 && q.smoothing <= 1.0) {
            return f("queue_delay.smoothing", "must be in (0, 1]".into());
        }
        if !(q.hold_ms >= 0.0 && q.base_window_s >= 1.0 && q.rate_window_ms >= 50.0) {
            return f(
                "queue_delay.base_window_s",
                "needs hold_ms >= 0, base_window_s >= 1 and rate_window_ms >= 50".into(),
            );
        }
        if !(self.keyframe_interval_s > 0.0 && self.keyframe_interval_s <= 60.0) {
            return f("keyframe_interval_s", "must be in (0, 60] s".into());
        }
        if !(10..=10_000).contains(&self.keyframe_request_min_interval_ms) {
            return f("keyframe_request_min_interval_ms", "must be 10 to 10000 ms".into());
        }
        if !(10..=2000).contains(&self.encoder_vbv_ms) {
            return f("encoder_vbv_ms", "must be 10 to 2000 ms".into());
        }
        if !(self.stats_hz > 0.0 && self.stats_hz <= 50.0) {
            return f("stats_hz", "must be in (0, 50] Hz".into());
        }
        if self.cameras.len() > tandem_common::media::pixel_code::MAX_CAMERAS {
            return f(
                "cameras",
                format!(
                    "at most {} cameras (the pixel code's camera field)",
                    tandem_common::media::pixel_code::MAX_CAMERAS
                ),
            );
        }
        for (i, c) in self.cameras.iter().enumerate() {
            if tandem_common::keys::validate_id(&c.name).is_err() {
                return f(
                    &format!("cameras[{i}].name"),
                    format!("{:?} is not [A-Za-z0-9_-]{{1,64}}", c.name),
                );
            }
            if self.cameras[..i].iter().any(|o| o.name == c.name) {
                return f(&format!("cameras[{i}].name"), format!("{:?} is used twice", c.name));
            }
            if !(160..=3840).contains(&c.width_px) || !(90..=2160).contains(&c.height_px) {
                return f(
                    &format!("cameras[{i}].width_px"),
                    "size must be 160x90 to 3840x2160".into(),
                );
            }
            if c.width_px % 4 != 0 || c.height_px % 4 != 0 {
                return f(
                    &format!("cameras[{i}].width_px"),
                    "width and height must be multiples of 4 (the lowest step halves them)".into(),
                );
            }
            if !(1..=120).contains(&c.fps) {
                return f(&format!("cameras[{i}].fps"), format!("{} is not in 1..=120", c.fps));
            }
            if let CameraSource::V4l2 { mount: Some(m), .. } | CameraSource::Gst { mount: Some(m), .. } = &c.source {
                if !(m.hfov_deg > 0.0 && m.hfov_deg < 180.0) {
                    return f(
                        &format!("cameras[{i}].source.mount.hfov_deg"),
                        format!("{} is not in (0, 180)", m.hfov_deg),
                    );
                }
                if !(-90.0..=90.0).contains(&m.pitch_deg)
                    || ![m.x_m, m.y_m, m.z_m, m.yaw_deg].iter().all(|v| v.is_finite())
                {
                    return f(
                        &format!("cameras[{i}].source.mount"),
                        "pitch_deg must be in [-90, 90] and the rest finite".into(),
                    );
                }
            }
        }
        if ![10, 20, 40, 60].contains(&self.audio.frame_ms) {
            return f(
                "audio.frame_ms",
                format!("{} is not 10, 20, 40 or 60", self.audio.frame_ms),
            );
        }
        if !(6..=510).contains(&self.audio.bitrate_kbps) {
            return f("audio.bitrate_kbps", "Opus takes 6 to 510 kbit/s".into());
        }
        for t in &self.towers {
            if tandem_common::keys::validate_id(t).is_err() {
                return f("towers", format!("{t:?} is not a tower id"));
            }
        }
        Ok(())
    }
}
