//! `[media]`: how the tower receives, shows and measures the vehicle's media.
use serde::Deserialize;

/// Media reception.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediaConfig {
    /// Ask the vehicle for media once it is discovered.
    pub enabled: bool,
    /// Local UDP addresses WebRTC binds (`0.0.0.0:0`: every interface
    /// except loopback).
    pub bind_addrs: Vec<String>,
    /// Camera names wanted; empty: all the vehicle has.
    pub cameras: Vec<String>,
    /// Receive the cabin audio.
    pub audio: bool,
    /// RTP jitter buffer with no round trip measured yet, and its floor, ms:
    /// room for NACK retransmissions and reordering. In-order packets pass
    /// at once; a gap waits this long for its resend.
    pub jitter_buffer_ms: u32,
    /// The jitter buffer grows by this many times the measured round trip
    /// to the vehicle (a resend arrives one round trip plus the NACK
    /// interval and the jitter after the gap).
    pub jitter_buffer_rtt_factor: f64,
    /// Ceiling of the round-trip-sized jitter buffer, ms.
    pub jitter_buffer_max_ms: u32,
    /// No offer this long after a request: ask again, s.
    pub request_timeout_s: f64,
    /// Connected but no decoded frame for this long: ask again with a fresh
    /// session (ICE restart), s.
    pub stall_timeout_s: f64,
    /// The vehicle's state silent this long, then heard again (the link is
    /// back after an outage): ask for media at once instead of waiting for
    /// the next request or stall timeout, s.
    pub rejoin_after_silence_s: f64,
    /// At most one keyframe request per camera this often, ms (a decoder
    /// asks at every gap until the keyframe, a round trip later, arrives).
    pub keyframe_request_interval_ms: u32,
    /// Windows: `auto` (when a display exists) or `none`.
    pub display: Display,
    /// Audio output: `auto` (the default sound device) or `none`.
    pub audio_output: Display,
    /// Pango font of the overlay.
    pub overlay_font: String,
    /// Overlay text colour, 0xAARRGGBB.
    pub overlay_argb: u32,
    /// The report is rewritten this often while running, s.
    pub report_interval_s: f64,
    /// `[media.alert]`: the chime on the operator's sound output.
    pub alert: super::audio_out::AlertParams,
}

/// Whether to open an output device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Display {
    /// When one exists (`DISPLAY`/`WAYLAND_DISPLAY` set for windows).
    Auto,
    /// Never.
    None,
}

impl MediaConfig {
    /// The jitter buffer for a smoothed round trip of `rtt_ms` (none yet:
    /// the floor), rounded to 10 ms so small RTT changes do not reconfigure
    /// the decoders, ms.
    pub fn jitter_buffer_for_rtt(&self, rtt_ms: Option<f64>) -> u32 {
        let extra = rtt_ms.filter(|r| r.is_finite() && *r > 0.0).unwrap_or(0.0) * self.jitter_buffer_rtt_factor;
        let ms = (f64::from(self.jitter_buffer_ms) + extra).min(f64::from(self.jitter_buffer_max_ms));
        ((ms / 10.0).round() * 10.0) as u32
    }

    /// Checks the fields; the error names the field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let f = |field: &str, msg: &str| Err((format!("media.{field}"), msg.to_owned()));
        if self.jitter_buffer_ms > 2000 {
            return f("jitter_buffer_ms", "must be at most 2000 ms");
        }
        if !(self.jitter_buffer_rtt_factor >= 0.0 && self.jitter_buffer_rtt_factor <= 10.0) {
            return f("jitter_buffer_rtt_factor", "must be in [0, 10]");
        }
        if self.jitter_buffer_max_ms < self.jitter_buffer_ms || self.jitter_buffer_max_ms > 5000 {
            return f("jitter_buffer_max_ms", "must be in [jitter_buffer_ms, 5000] ms");
        }
        if !(self.request_timeout_s > 0.0 && self.request_timeout_s <= 60.0) {
            return f("request_timeout_s", "must be in (0, 60] s");
        }
        if !(self.stall_timeout_s > 0.0 && self.stall_timeout_s <= 60.0) {
            return f("stall_timeout_s", "must be in (0, 60] s");
        }
        if !(self.rejoin_after_silence_s > 0.0 && self.rejoin_after_silence_s <= 60.0) {
            return f("rejoin_after_silence_s", "must be in (0, 60] s");
        }
        if !(10..=10_000).contains(&self.keyframe_request_interval_ms) {
            return f("keyframe_request_interval_ms", "must be 10 to 10000 ms");
        }
        if self.report_interval_s.is_nan() || self.report_interval_s <= 0.0 {
            return f("report_interval_s", "must be positive");
        }
        self.alert.validate()?;
        for c in &self.cameras {
            if tandem_common::keys::validate_id(c).is_err() {
                return f("cameras", "names are [A-Za-z0-9_-]{1,64}");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    fn shipped() -> super::MediaConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tower.toml");
        crate::config::TowerConfig::load(&p, &[]).expect("config").media
    }

    #[test]
    fn the_jitter_buffer_follows_the_round_trip_within_its_bounds() {
        let c = shipped();
        let base = c.jitter_buffer_ms;
        assert_eq!(c.jitter_buffer_for_rtt(None), base, "no round trip yet: the floor");
        assert_eq!(c.jitter_buffer_for_rtt(Some(f64::NAN)), base);
        let edge = c.jitter_buffer_for_rtt(Some(95.0));
        assert_eq!(
            f64::from(edge),
            ((f64::from(base) + c.jitter_buffer_rtt_factor * 95.0) / 10.0).round() * 10.0
        );
        assert!(edge > base && edge.is_multiple_of(10), "{edge}");
        assert_eq!(c.jitter_buffer_for_rtt(Some(1e6)), c.jitter_buffer_max_ms, "capped");
    }
}
