//! The operator's sound: the vehicle's cabin audio mixed with the station's
//! alerts, played on the default sound device and/or recorded to WAV.
//!
//! One pipeline for the station's lifetime, so an alert sounds with no
//! audio track (media off, the link down, before the first session) and a
//! recording is what the operator heard. A silent live source keeps the
//! mixer's clock running; the decoded cabin audio and each alert join it
//! through their own appsrc.
use gstreamer as gst;
use gstreamer::prelude::*;
use serde::Deserialize;
use std::path::Path;
use tandem_common::media::gst::{GstError, Pipeline};

/// The mixer's sample rate, Hz (Opus decodes at 48 kHz).
pub const RATE_HZ: u32 = 48_000;

/// Raw audio every branch carries: 16-bit mono at [`RATE_HZ`].
const CAPS: &str = "audio/x-raw,format=S16LE,layout=interleaved,rate=48000,channels=1";

/// Why the operator is being alerted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alert {
    /// A vehicle asks for remote assistance.
    AssistanceRequested,
}

/// `[media.alert]`: the chime of an alert.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlertParams {
    /// Sound alerts at all (the terminal bell and the banner stay).
    pub enabled: bool,
    /// Peak level of each tone, dBFS (negative).
    pub level_dbfs: f64,
    /// The two tones of one chime, high then low, Hz.
    pub tones_hz: [f64; 2],
    /// Length of each tone, ms.
    pub tone_ms: u32,
    /// Silence after each tone, ms.
    pub gap_ms: u32,
    /// Chimes per alert.
    pub repeats: u32,
}

impl AlertParams {
    /// Checks the fields; the error names the field (under `media.alert`).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let f = |field: &str, msg: &str| Err((format!("media.alert.{field}"), msg.to_owned()));
        if !(self.level_dbfs > -60.0 && self.level_dbfs <= 0.0) {
            return f("level_dbfs", "must be in (-60, 0] dBFS");
        }
        if self.tones_hz.iter().any(|t| !(*t >= 100.0 && *t <= 8000.0)) {
            return f("tones_hz", "each must be 100 to 8000 Hz");
        }
        if !(20..=2000).contains(&self.tone_ms) {
            return f("tone_ms", "must be 20 to 2000 ms");
        }
        if self.gap_ms > 2000 {
            return f("gap_ms", "must be at most 2000 ms");
        }
        if !(1..=10).contains(&self.repeats) {
            return f("repeats", "must be 1 to 10");
        }
        Ok(())
    }

    /// How long one alert sounds, s.
    pub fn duration_s(&self) -> f64 {
        f64::from(2 * self.repeats * (self.tone_ms + self.gap_ms)) * 1e-3
    }
}

/// The samples of one alert at [`RATE_HZ`]: `repeats` × (high tone, gap,
/// low tone, gap), each tone faded in and out over 5 ms so it does not click.
pub fn chime(p: &AlertParams) -> Vec<i16> {
    let per_ms = f64::from(RATE_HZ) * 1e-3;
    let (tone, gap) = (
        (f64::from(p.tone_ms) * per_ms) as usize,
        (f64::from(p.gap_ms) * per_ms) as usize,
    );
    let fade = (5.0 * per_ms) as usize;
    let peak = 32767.0 * 10f64.powf(p.level_dbfs / 20.0);
    let mut out = Vec::with_capacity(2 * p.repeats as usize * (tone + gap));
    for _ in 0..p.repeats {
        for hz in p.tones_hz {
            let w = std::f64::consts::TAU * hz / f64::from(RATE_HZ);
            out.extend((0..tone).map(|i| {
                let edge = i.min(tone - 1 - i).min(fade) as f64 / fade as f64;
                let envelope = 0.5 - 0.5 * (std::f64::consts::PI * edge).cos();
                (peak * envelope * (w * i as f64).sin()).round() as i16
            }));
            out.extend(std::iter::repeat_n(0, gap));
        }
    }
    out
}

/// The amplitude of the `hz` component of `x` (at [`RATE_HZ`]), dB
/// relative to full scale (Goertzel): a sine of peak level L dBFS that
/// fills `x` measures L.
pub fn tone_dbfs(x: &[i16], hz: f64) -> f64 {
    let w = std::f64::consts::TAU * hz / f64::from(RATE_HZ);
    let (mut s1, mut s2) = (0.0, 0.0);
    for v in x {
        let s = f64::from(*v) / 32768.0 + 2.0 * w.cos() * s1 - s2;
        s2 = s1;
        s1 = s;
    }
    let power = s1 * s1 + s2 * s2 - 2.0 * w.cos() * s1 * s2;
    10.0 * (power / (x.len().max(1) as f64 / 2.0).powi(2)).max(1e-12).log10()
}

/// Where alerts of `p` sound in a recording `x`: the start of each run of
/// tone-long windows in which either tone stands within 12 dB of its
/// level, s from the start of `x`.
pub fn find_chimes(x: &[i16], p: &AlertParams) -> Vec<f64> {
    let win = (f64::from(p.tone_ms) * 48.0) as usize;
    let hop = win / 3;
    let mut starts = Vec::new();
    let mut last_on: Option<f64> = None;
    let mut i = 0;
    while i + win <= x.len() {
        let t = i as f64 / f64::from(RATE_HZ);
        let on = p
            .tones_hz
            .iter()
            .any(|hz| tone_dbfs(&x[i..i + win], *hz) > p.level_dbfs - 12.0);
        if on {
            // A chime's own gaps are shorter than one tone.
            if last_on.is_none_or(|l| t - l > 2.0 * f64::from(p.tone_ms + p.gap_ms) * 1e-3) {
                starts.push(t);
            }
            last_on = Some(t);
        }
        i += hop;
    }
    starts
}

/// The running output; stops (without finishing a recording) when dropped.
pub struct AudioOut {
    pipeline: Pipeline,
    cabin: gstreamer_app::AppSrc,
    alert: gstreamer_app::AppSrc,
    chime: Vec<u8>,
    params: AlertParams,
}

impl std::fmt::Debug for AudioOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AudioOut")
            .field("alert", &self.params)
            .finish_non_exhaustive()
    }
}

impl AudioOut {
    /// Starts the mixer; `play` opens the default sound device, `record`
    /// writes WAV. With neither there is nothing to hear: `Ok(None)`.
    pub fn start(play: bool, record: Option<&Path>, params: AlertParams) -> Result<Option<Self>, GstError> {
        if !play && record.is_none() {
            return Ok(None);
        }
        // The aggregator's latency leaves room for the decoder's 20 ms
        // buffers arriving a little late.
        let mut d = format!(
            "audiomixer name=mix latency=40000000 ! {CAPS} ! tee name=out \
             audiotestsrc is-live=true wave=silence samplesperbuffer=480 ! {CAPS} ! mix. \
             appsrc name=cabin is-live=true format=time do-timestamp=true block=false max-bytes=0 caps={CAPS} ! queue ! mix. \
             appsrc name=alert is-live=true format=time do-timestamp=true block=false max-bytes=0 caps={CAPS} ! queue ! mix."
        );
        if play {
            d += " out. ! queue ! autoaudiosink sync=false";
        }
        if let Some(p) = record {
            d += &format!(" out. ! queue ! wavenc ! filesink location=\"{}\"", p.display());
        }
        let pipeline = Pipeline::parse("operator sound", &d)?;
        let (cabin, alert) = (pipeline.app_src("cabin")?, pipeline.app_src("alert")?);
        pipeline.play()?;
        let chime = chime(&params).iter().flat_map(|s| s.to_le_bytes()).collect();
        Ok(Some(Self {
            pipeline,
            cabin,
            alert,
            chime,
            params,
        }))
    }

    /// Sounds `why` now (unless alerts are disabled).
    pub fn alert(&self, why: Alert) -> Result<(), GstError> {
        if !self.params.enabled {
            return Ok(());
        }
        tracing::debug!(?why, seconds = self.params.duration_s(), "alert sounded");
        self.pipeline.push(&self.alert, self.chime.clone())
    }

    /// Mixes decoded cabin audio in (S16LE mono at [`RATE_HZ`]).
    pub fn push_cabin(&self, pcm: Vec<u8>) -> Result<(), GstError> {
        self.pipeline.push(&self.cabin, pcm)
    }

    /// Ends the stream and waits up to `timeout` for it to drain, so the
    /// WAV file's header gets its length.
    pub fn finish(&self, timeout: std::time::Duration) {
        self.pipeline.inner().send_event(gst::event::Eos::new());
        if let Some(bus) = self.pipeline.inner().bus() {
            let _ = bus.timed_pop_filtered(
                gst::ClockTime::from_nseconds(timeout.as_nanos() as u64),
                &[gst::MessageType::Eos, gst::MessageType::Error],
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};
    use tone_dbfs as tone_db;

    fn params() -> AlertParams {
        AlertParams {
            enabled: true,
            level_dbfs: -12.0,
            tones_hz: [880.0, 660.0],
            tone_ms: 180,
            gap_ms: 60,
            repeats: 2,
        }
    }

    #[test]
    fn a_chime_is_its_two_tones_at_its_level_for_its_length() {
        let p = params();
        let c = chime(&p);
        assert_eq!(c.len() as f64, (p.duration_s() * f64::from(RATE_HZ)).round());
        let tone = (f64::from(p.tone_ms) * 48.0) as usize;
        let peak = c.iter().map(|s| s.unsigned_abs()).max().unwrap();
        assert!((20.0 * (f64::from(peak) / 32767.0).log10() - p.level_dbfs).abs() < 0.1);
        let (high, low) = (&c[..tone], &c[tone + 60 * 48..2 * tone + 60 * 48]);
        assert!(tone_db(high, 880.0) > tone_db(high, 660.0) + 20.0);
        assert!(tone_db(low, 660.0) > tone_db(low, 880.0) + 20.0);
        assert!(c[tone..tone + 60 * 48].iter().all(|s| *s == 0), "the gap is silent");
        assert!(c[0].abs() < 50 && c[tone - 1].abs() < 200, "faded: no click");
        assert!(p.validate().is_ok());
        let bad = AlertParams { tone_ms: 5, ..p };
        assert_eq!(bad.validate().unwrap_err().0, "media.alert.tone_ms");
    }

    /// The recording holds what the operator heard: the cabin's sound
    /// before and under the chime, and the chime from when it was sounded,
    /// mixed on top, once; none of it before or after. Real time, about 3 s.
    #[test]
    fn an_alert_is_mixed_into_the_cabin_audio_from_when_it_sounds() {
        let dir = std::env::temp_dir().join(format!("tandem-alert-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let wav = dir.join("cabin.wav");
        let out = AudioOut::start(false, Some(&wav), params())
            .unwrap()
            .expect("recording");
        // The cabin: a 300 Hz hum at -20 dBFS, 20 ms a buffer as the
        // decoder delivers it, paced in real time.
        let (hum_hz, hum) = (300.0, 0.1 * 32767.0);
        let started = Instant::now();
        let mut n = 0usize;
        let mut alerted_at_s = None;
        while started.elapsed() < Duration::from_millis(2800) {
            let pcm: Vec<u8> = (0..960)
                .flat_map(|i| {
                    let t = (n + i) as f64 / f64::from(RATE_HZ);
                    ((hum * (std::f64::consts::TAU * hum_hz * t).sin()) as i16).to_le_bytes()
                })
                .collect();
            n += 960;
            out.push_cabin(pcm).unwrap();
            if alerted_at_s.is_none() && started.elapsed() >= Duration::from_millis(1000) {
                alerted_at_s = Some(started.elapsed().as_secs_f64());
                out.alert(Alert::AssistanceRequested).unwrap();
            }
            let next = Duration::from_secs_f64(n as f64 / f64::from(RATE_HZ));
            std::thread::sleep(next.saturating_sub(started.elapsed()));
        }
        out.finish(Duration::from_secs(3));
        drop(out);
        let samples: Vec<i16> = hound::WavReader::open(&wav)
            .expect("a finished WAV file")
            .into_samples::<i16>()
            .collect::<Result<_, _>>()
            .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let secs = samples.len() as f64 / f64::from(RATE_HZ);
        assert!((2.3..4.0).contains(&secs), "{secs:.2} s recorded");
        let window = |from_s: f64, to_s: f64| {
            let i = |s: f64| ((s * f64::from(RATE_HZ)) as usize).min(samples.len());
            &samples[i(from_s)..i(to_s)]
        };
        // The recording starts within a few tens of ms of the first push:
        // before 0.9 s nothing but the hum; from 1.1 s, while the chime
        // (0.96 s at these parameters) plays, both tones over it.
        let before = window(0.2, 0.9);
        assert!(tone_db(before, hum_hz) > -25.0, "hum {:.1} dB", tone_db(before, hum_hz));
        assert!(
            tone_db(before, 880.0) < -60.0,
            "no chime yet: {:.1} dB",
            tone_db(before, 880.0)
        );
        let during = window(1.1, 1.9);
        let (a, b) = (tone_db(during, 880.0), tone_db(during, 660.0));
        assert!(a > -30.0 && b > -30.0, "chime {a:.1} / {b:.1} dB");
        assert!(tone_db(during, hum_hz) > -25.0, "the cabin goes on under the chime");
        let after = window(alerted_at_s.unwrap() + 1.2, secs - 0.1);
        assert!(
            tone_db(after, 880.0) < -60.0,
            "one alert, then quiet: {:.1} dB",
            tone_db(after, 880.0)
        );
        let found = find_chimes(&samples, &params());
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(
            (found[0] - alerted_at_s.unwrap()).abs() < 0.2,
            "{found:?} against {alerted_at_s:?}"
        );
    }
}
