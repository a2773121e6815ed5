//! Glass-to-glass measurement at the tower and its report.
//!
//! Every decoded picture carries the vehicle's capture time in its pixel
//! code; the tower's wall clock at decode minus that time is the
//! glass-to-glass latency (exact when both run on one machine, as in the
//! tests; across machines it includes their clock offset, so synchronise
//! them with PTP or chrony first). Sequence numbers in the code count frames
//! lost between encoder and screen.
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;
use tandem_common::media::pixel_code::PixelStamp;
use tandem_common::stats::LatencyRecorder;

/// One second of one camera.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Second {
    /// Seconds since the meter started.
    pub t_s: f64,
    /// Frames decoded in this second.
    pub frames: u64,
    /// Median latency of those frames, ms (0: none).
    pub latency_p50_ms: f64,
    /// RTP payload received, kbit/s.
    pub kbps: f64,
    /// The vehicle's encoder target for this camera, kbit/s (last stats).
    pub target_kbps: f64,
    /// The vehicle's congestion estimate, all cameras, kbit/s (last stats).
    pub estimate_kbps: f64,
    /// The standing queue the vehicle measures on the path, ms (last stats).
    pub queue_delay_ms: f64,
}

/// Measurements of one camera.
#[derive(Debug)]
pub struct CameraMeter {
    /// Camera name.
    pub name: String,
    start: Instant,
    latency: LatencyRecorder,
    decoded: u64,
    unreadable: u64,
    missing: u64,
    span: u64,
    last_seq: Option<u16>,
    rtp_bytes: u64,
    rtp_packets: u64,
    last_frame: Option<Instant>,
    longest_gap_s: f64,
    longest_gap_end_s: f64,
    second: (u64, LatencyRecorder, u64),
    timeline: Vec<Second>,
    /// Latest sender statistics: frames sent and our decoded count then.
    sent_at_stats: Option<(u64, u64)>,
    last_target_kbps: f64,
    last_estimate_kbps: f64,
    last_queue_delay_ms: f64,
    /// Keyframe requests sent to the vehicle.
    pub keyframe_requests: u64,
    /// Median of the last completed second, for the overlay, ms.
    pub recent_latency_ms: f64,
}

impl CameraMeter {
    /// A new meter.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            start: Instant::now(),
            latency: LatencyRecorder::default(),
            decoded: 0,
            unreadable: 0,
            missing: 0,
            span: 0,
            last_seq: None,
            rtp_bytes: 0,
            rtp_packets: 0,
            last_frame: None,
            longest_gap_s: 0.0,
            longest_gap_end_s: 0.0,
            second: (0, LatencyRecorder::default(), 0),
            timeline: Vec::new(),
            sent_at_stats: None,
            last_target_kbps: 0.0,
            last_estimate_kbps: 0.0,
            last_queue_delay_ms: 0.0,
            keyframe_requests: 0,
            recent_latency_ms: 0.0,
        }
    }

    fn roll(&mut self, now: Instant) {
        let sec = now.duration_since(self.start).as_secs();
        while (self.timeline.len() as u64) < sec {
            let (frames, lat, bytes) = std::mem::take(&mut self.second);
            let p50 = if frames > 0 { lat.quantile_ms(0.5) } else { 0.0 };
            if frames > 0 {
                self.recent_latency_ms = p50;
            }
            self.timeline.push(Second {
                t_s: self.timeline.len() as f64,
                frames,
                latency_p50_ms: p50,
                kbps: bytes as f64 * 8.0 / 1000.0,
                target_kbps: self.last_target_kbps,
                estimate_kbps: self.last_estimate_kbps,
                queue_delay_ms: self.last_queue_delay_ms,
            });
        }
    }

    /// One RTP packet of `bytes` payload arrived.
    pub fn on_packet(&mut self, bytes: usize) {
        self.roll(Instant::now());
        self.rtp_packets += 1;
        self.rtp_bytes += bytes as u64;
        self.second.2 += bytes as u64;
    }

    /// A picture was decoded; `stamp` is its pixel code (None: unreadable).
    pub fn on_frame(&mut self, stamp: Option<PixelStamp>, now_us: u64) {
        let now = Instant::now();
        self.roll(now);
        if let Some(prev) = self.last_frame {
            let gap = now.duration_since(prev).as_secs_f64();
            if gap > self.longest_gap_s {
                self.longest_gap_s = gap;
                self.longest_gap_end_s = now.duration_since(self.start).as_secs_f64();
            }
        }
        self.last_frame = Some(now);
        let Some(s) = stamp else {
            self.unreadable += 1;
            return;
        };
        self.decoded += 1;
        match self.last_seq {
            None => self.span = 1,
            Some(last) => {
                let d = s.seq.wrapping_sub(last);
                // A repeat or an old frame (d ≥ 2¹⁵) moves nothing.
                if d > 0 && d < 0x8000 {
                    self.span += u64::from(d);
                    self.missing += u64::from(d - 1);
                }
            }
        }
        if self.last_seq.is_none_or(|l| {
            let d = s.seq.wrapping_sub(l);
            d > 0 && d < 0x8000
        }) {
            self.last_seq = Some(s.seq);
        }
        let latency_s = now_us.saturating_sub(s.capture_us_near(now_us)) as f64 / 1e6;
        self.latency.record_s(latency_s);
        self.second.0 += 1;
        self.second.1.record_s(latency_s);
    }

    /// The vehicle's statistics for this camera arrived.
    /// `queue_delay_ms` is the standing queue the vehicle measures.
    pub fn on_sender_stats(&mut self, frames_sent: u64, target_bps: u64, estimate_bps: u64, queue_delay_ms: f64) {
        self.sent_at_stats = Some((frames_sent, self.decoded + self.unreadable));
        self.last_target_kbps = target_bps as f64 / 1000.0;
        self.last_estimate_kbps = estimate_bps as f64 / 1000.0;
        self.last_queue_delay_ms = queue_delay_ms;
    }

    /// Time since the last decoded picture (None: none yet).
    pub fn since_last_frame(&self) -> Option<f64> {
        self.last_frame.map(|t| t.elapsed().as_secs_f64())
    }

    /// Pictures decoded with a readable code.
    pub fn decoded(&self) -> u64 {
        self.decoded
    }

    /// The report of this camera so far.
    pub fn report(&self) -> CameraReport {
        let elapsed = self.start.elapsed().as_secs_f64();
        let active = self
            .timeline
            .iter()
            .position(|s| s.frames > 0)
            .map(|i| elapsed - i as f64)
            .unwrap_or(0.0);
        CameraReport {
            name: self.name.clone(),
            frames_decoded: self.decoded,
            frames_unreadable: self.unreadable,
            frames_missing: self.missing,
            frames_expected: self.span,
            decoded_ratio: if self.span > 0 {
                self.decoded as f64 / self.span as f64
            } else {
                0.0
            },
            frames_sent_by_vehicle: self.sent_at_stats.map(|s| s.0).unwrap_or(0),
            frames_decoded_at_vehicle_stats: self.sent_at_stats.map(|s| s.1).unwrap_or(0),
            fps_received: if active > 0.0 {
                self.decoded as f64 / active
            } else {
                0.0
            },
            latency_p50_ms: self.latency.quantile_ms(0.5),
            latency_p95_ms: self.latency.quantile_ms(0.95),
            latency_max_ms: self.latency.max_ms(),
            longest_gap_ms: self.longest_gap_s * 1000.0,
            longest_gap_end_s: self.longest_gap_end_s,
            keyframe_requests: self.keyframe_requests,
            rtp_packets: self.rtp_packets,
            mean_kbps: if elapsed > 0.0 {
                self.rtp_bytes as f64 * 8.0 / 1000.0 / elapsed
            } else {
                0.0
            },
            timeline: self.timeline.clone(),
        }
    }
}

/// The report of one camera.
#[derive(Debug, Clone, Serialize)]
pub struct CameraReport {
    /// Camera name.
    pub name: String,
    /// Pictures decoded whose pixel code was read.
    pub frames_decoded: u64,
    /// Pictures decoded whose pixel code could not be read.
    pub frames_unreadable: u64,
    /// Sequence numbers never seen between the first and last decoded.
    pub frames_missing: u64,
    /// Frames the encoder produced from the first to the last decoded.
    pub frames_expected: u64,
    /// `frames_decoded / frames_expected`.
    pub decoded_ratio: f64,
    /// The vehicle's count of frames sent to us, at its last statistics.
    pub frames_sent_by_vehicle: u64,
    /// Our decoded count when those statistics arrived.
    pub frames_decoded_at_vehicle_stats: u64,
    /// Decoded frames per second since the first one.
    pub fps_received: f64,
    /// Glass-to-glass latency, median, ms.
    pub latency_p50_ms: f64,
    /// 95th percentile, ms.
    pub latency_p95_ms: f64,
    /// Maximum, ms.
    pub latency_max_ms: f64,
    /// Longest time between two decoded pictures (a freeze), ms.
    pub longest_gap_ms: f64,
    /// When that freeze ended, s since the camera's meter started.
    pub longest_gap_end_s: f64,
    /// Keyframe requests sent to the vehicle (a loss NACK did not repair).
    pub keyframe_requests: u64,
    /// RTP packets received.
    pub rtp_packets: u64,
    /// Mean received bitrate, kbit/s.
    pub mean_kbps: f64,
    /// Per second.
    pub timeline: Vec<Second>,
}

/// The cabin audio at the tower.
#[derive(Debug, Clone, Default, Serialize)]
pub struct AudioReport {
    /// Opus packets received.
    pub packets: u64,
    /// Decoded samples.
    pub samples: u64,
    /// RMS level of the decoded sound per second, dBFS.
    pub level_dbfs: Vec<f64>,
}

/// Everything the tower measured.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MediaReport {
    /// Vehicle.
    pub vehicle: String,
    /// Tower.
    pub tower: String,
    /// Sessions requested (1 + re-requests after stalls or restarts).
    pub sessions_requested: u64,
    /// Seconds from the first request to the first decoded frame of every
    /// camera, per session.
    pub first_frame_s: Vec<f64>,
    /// Per camera.
    pub cameras: Vec<CameraReport>,
    /// Cabin audio.
    pub audio: AudioReport,
    /// The decoders' jitter buffer at the end, sized to the round trip, ms
    /// (0: never resized from the floor).
    pub jitter_buffer_ms: u32,
}

impl MediaReport {
    /// Writes `media-report.json`, `media-report.md` and `media-latency.png` into `dir`.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join("media-report.json"), serde_json::to_string_pretty(self)?)?;
        std::fs::write(dir.join("media-report.md"), self.markdown())?;
        if let Err(e) = self.plot(&dir.join("media-latency.png")) {
            tracing::warn!(error = %e, "media plot");
        }
        Ok(())
    }

    /// A Markdown table, one row per camera.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Media: {} → {}\n\n| camera | decoded | missing | ratio | fps | g2g p50 ms | p95 ms | max ms | longest gap ms | kbit/s |\n|---|---|---|---|---|---|---|---|---|---|\n",
            self.vehicle, self.tower
        );
        for c in &self.cameras {
            s += &format!(
                "| {} | {} | {} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | {:.0} |\n",
                c.name,
                c.frames_decoded,
                c.frames_missing,
                c.decoded_ratio,
                c.fps_received,
                c.latency_p50_ms,
                c.latency_p95_ms,
                c.latency_max_ms,
                c.longest_gap_ms,
                c.mean_kbps
            );
        }
        s += &format!("\nAudio: {} Opus packets.\n", self.audio.packets);
        s
    }

    fn plot(&self, out: &Path) -> Result<(), Box<dyn std::error::Error>> {
        tandem_common::plot::register_font()?;
        let root = BitMapBackend::new(out, (1200, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let (top, bottom) = root.split_vertically(350);
        let t_max = self.cameras.iter().map(|c| c.timeline.len()).max().unwrap_or(1).max(1) as f64;
        let lat_max = self
            .cameras
            .iter()
            .flat_map(|c| c.timeline.iter().map(|s| s.latency_p50_ms))
            .fold(10.0f64, f64::max)
            * 1.1;
        let kbps_max = self
            .cameras
            .iter()
            .flat_map(|c| c.timeline.iter().map(|s| s.kbps.max(s.estimate_kbps)))
            .fold(100.0f64, f64::max)
            * 1.1;
        let colours = [
            RGBColor(31, 119, 180),
            RGBColor(255, 127, 14),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
        ];
        let mut lat = ChartBuilder::on(&top)
            .caption("glass-to-glass latency, median per second", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, 0.0..lat_max)?;
        lat.configure_mesh().x_desc("t [s]").y_desc("ms").draw()?;
        for (i, c) in self.cameras.iter().enumerate() {
            let col = colours[i % colours.len()];
            lat.draw_series(LineSeries::new(
                c.timeline
                    .iter()
                    .filter(|s| s.frames > 0)
                    .map(|s| (s.t_s, s.latency_p50_ms)),
                col.stroke_width(2),
            ))?
            .label(c.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        }
        lat.configure_series_labels()
            .background_style(WHITE)
            .border_style(BLACK)
            .draw()?;
        let mut br = ChartBuilder::on(&bottom)
            .caption(
                "received bitrate per camera; dashed: the vehicle's congestion estimate (all cameras)",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, 0.0..kbps_max)?;
        br.configure_mesh().x_desc("t [s]").y_desc("kbit/s").draw()?;
        for (i, c) in self.cameras.iter().enumerate() {
            let col = colours[i % colours.len()];
            br.draw_series(LineSeries::new(
                c.timeline.iter().map(|s| (s.t_s, s.kbps)),
                col.stroke_width(2),
            ))?;
        }
        if let Some(c) = self.cameras.first() {
            br.draw_series(DashedLineSeries::new(
                c.timeline.iter().map(|s| (s.t_s, s.estimate_kbps)),
                6,
                4,
                BLACK.stroke_width(1),
            ))?;
        }
        root.present()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamp(seq: u16, capture_us: u64) -> Option<PixelStamp> {
        Some(PixelStamp {
            capture_us,
            seq,
            camera: 0,
        })
    }

    #[test]
    fn gaps_wraps_and_repeats_are_counted_right() {
        let mut m = CameraMeter::new("front");
        m.on_frame(stamp(65_534, 1_000), 11_000);
        m.on_frame(stamp(65_535, 2_000), 12_000);
        m.on_frame(stamp(2, 3_000), 13_000); // 0 and 1 lost across the wrap
        m.on_frame(stamp(2, 3_000), 13_000); // repeat: decoded, not a new span
        m.on_frame(None, 14_000);
        let r = m.report();
        assert_eq!(r.frames_expected, 5);
        assert_eq!(r.frames_missing, 2);
        assert_eq!(r.frames_decoded, 4);
        assert_eq!(r.frames_unreadable, 1);
        assert!((r.latency_p50_ms - 10.0).abs() < 0.1, "{}", r.latency_p50_ms);
    }

    #[test]
    fn report_writes_json_markdown_and_plot() {
        let mut m = CameraMeter::new("front");
        for i in 0..30u16 {
            m.on_packet(1200);
            m.on_frame(stamp(i, 1_000), 41_000);
        }
        let r = MediaReport {
            vehicle: "v".into(),
            tower: "t".into(),
            cameras: vec![m.report()],
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("tandem-media-report-{}", std::process::id()));
        r.write(&dir).unwrap();
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("media-report.json")).unwrap()).unwrap();
        assert_eq!(j["cameras"][0]["frames_decoded"], 30);
        assert!(std::fs::read_to_string(dir.join("media-report.md"))
            .unwrap()
            .contains("| front | 30 |"));
        assert!(std::fs::metadata(dir.join("media-latency.png")).unwrap().len() > 1000);
        let _ = std::fs::remove_dir_all(dir);
    }
}
