//! One camera: pictures in, encoded access units out.
//!
//! A feed thread takes each picture from its source (rendered from the
//! simulated world, or pulled from a V4L2/GStreamer capture pipeline),
//! stamps the capture time into it as a pixel code, and pushes it into the
//! encoder pipeline (`appsrc → videoscale → x264enc/vp8enc → appsink`). The
//! appsink callback hands every access unit to the sessions through a
//! broadcast channel: a session that falls behind loses frames, never the
//! feed. Bitrate, the quality-ladder level and keyframe requests arrive
//! through [`FeedControl`].
use super::config::{CameraConfig, CameraMount, CameraSource, MediaConfig};
use super::congestion::LEVELS;
use super::scene::SceneFeed;
use bytes::Bytes;
use gstreamer as gst;
use gstreamer::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tandem_common::media::gst::{GstError, Pipeline};
use tandem_common::media::pixel_code::{self, PixelStamp};
use tandem_common::media::webrtc::VideoCodec;
use tandem_common::sync::lock;
use tandem_common::time::wall_ns;
use tandem_sim::sensors::camera::{CameraParams, CameraRenderer, GroundRaster};
use tokio::sync::broadcast;
use tracing::{debug, warn};

/// One encoded access unit.
#[derive(Debug, Clone)]
pub struct EncodedFrame {
    /// H.264 byte-stream access unit or one VP8 frame.
    pub data: Bytes,
    /// Frame interval at the current level.
    pub duration: Duration,
    /// An IDR / key frame: a new session starts at one.
    pub keyframe: bool,
}

/// Settings the media service changes while the feed runs.
#[derive(Debug)]
pub struct FeedControl {
    bitrate_bps: AtomicU64,
    level: AtomicUsize,
    keyframe: AtomicBool,
    /// When a tower's request last forced a keyframe.
    requested: std::sync::Mutex<Option<std::time::Instant>>,
}

impl FeedControl {
    /// Sets the encoder target and ladder level.
    pub fn set(&self, bitrate_bps: u64, level: usize) {
        self.bitrate_bps.store(bitrate_bps, Ordering::Relaxed);
        self.level.store(level.min(LEVELS.len() - 1), Ordering::Relaxed);
    }

    /// Asks for a keyframe with headers as soon as possible.
    pub fn request_keyframe(&self) {
        self.keyframe.store(true, Ordering::Relaxed);
    }

    /// A tower's keyframe request: forces one unless a request forced one
    /// less than `min_interval` ago (a lossy link must not turn the stream
    /// into keyframes). Returns whether it did.
    pub fn request_keyframe_at_most_every(&self, min_interval: std::time::Duration) -> bool {
        let now = std::time::Instant::now();
        let mut last = lock(&self.requested);
        if last.is_some_and(|t| now.duration_since(t) < min_interval) {
            return false;
        }
        *last = Some(now);
        self.request_keyframe();
        true
    }
}

/// Counters of one feed.
#[derive(Debug, Default)]
pub struct FeedCounters {
    /// Pictures taken from the source.
    pub captured: AtomicU64,
    /// Access units out of the encoder.
    pub encoded: AtomicU64,
    /// Encoded bytes.
    pub bytes: AtomicU64,
    /// Pictures skipped: the source was late, or the ladder halved the rate.
    pub dropped: AtomicU64,
    /// Encoder target, bit/s.
    pub bitrate_bps: AtomicU64,
    /// Encoded width, px.
    pub width_px: AtomicU32,
    /// Encoded height, px.
    pub height_px: AtomicU32,
    /// Frame rate at the current level, frames/s.
    pub fps: AtomicU32,
}

/// A running camera feed; stops when dropped.
pub struct VideoFeed {
    /// Camera name.
    pub name: String,
    /// Camera index (in the pixel code).
    pub index: u8,
    /// Control handle.
    pub control: Arc<FeedControl>,
    /// Counters.
    pub counters: Arc<FeedCounters>,
    frames: broadcast::Sender<Arc<EncodedFrame>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Where the thread gets pictures.
enum Source {
    Synthetic {
        renderer: Box<CameraRenderer>,
        raster: Arc<GroundRaster>,
        scene: Arc<SceneFeed>,
    },
    Capture(Pipeline),
}

fn encoder_description(cfg: &MediaConfig, cam: &CameraConfig, bitrate_bps: u64) -> String {
    let (w, h, fps) = (cam.width_px, cam.height_px, cam.fps);
    let key_int = ((cfg.keyframe_interval_s * f64::from(fps)).round() as u32).max(1);
    let kbps = (bitrate_bps / 1000).max(1);
    let encoder = match cfg.codec {
        VideoCodec::H264 => format!(
            "x264enc name=enc tune=zerolatency speed-preset={preset} bitrate={kbps} key-int-max={key_int} \
             threads={threads} bframes=0 b-adapt=false vbv-buf-capacity={vbv} \
             ! video/x-h264,stream-format=byte-stream,alignment=au,profile=constrained-baseline",
            preset = cfg.x264_speed_preset,
            threads = cfg.encoder_threads,
            vbv = cfg.encoder_vbv_ms,
        ),
        VideoCodec::Vp8 => format!(
            "vp8enc name=enc deadline=1 cpu-used=8 end-usage=cbr target-bitrate={bps} keyframe-max-dist={key_int} \
             lag-in-frames=0 threads={threads} buffer-size={vbv} buffer-initial-size={vbv} error-resilient=default",
            bps = kbps * 1000,
            threads = cfg.encoder_threads.max(1),
            vbv = cfg.encoder_vbv_ms,
        ),
    };
    format!(
        "appsrc name=src is-live=true format=time do-timestamp=true block=false max-bytes=0 \
         caps=video/x-raw,format=RGB,width={w},height={h},framerate={fps}/1 \
         ! videoscale ! capsfilter name=size caps=video/x-raw,width={w},height={h} \
         ! videoconvert ! video/x-raw,format=I420 ! {encoder} \
         ! appsink name=sink sync=false max-buffers=8 drop=false"
    )
}

fn capture_description(cam: &CameraConfig) -> Option<String> {
    let src = match &cam.source {
        CameraSource::Synthetic(_) => return None,
        CameraSource::V4l2 { device, .. } => format!("v4l2src device={}", device.display()),
        CameraSource::Gst { pipeline, .. } => pipeline.clone(),
    };
    Some(format!(
        "{src} ! videoconvert ! videoscale ! video/x-raw,format=RGB,width={w},height={h} \
         ! appsink name=sink sync=false max-buffers=1 drop=true",
        w = cam.width_px,
        h = cam.height_px
    ))
}

/// The synthetic camera's parameters from its config entry.
pub fn camera_params(cam: &CameraConfig) -> Option<CameraParams> {
    match &cam.source {
        CameraSource::Synthetic(m) => Some(pinhole_at(cam, m)),
        _ => None,
    }
}

/// The pinhole model and mount of any camera whose calibration is known: a
/// synthetic camera's own, a capture device's configured `mount`.
pub fn pinhole_params(cam: &CameraConfig) -> Option<CameraParams> {
    match &cam.source {
        CameraSource::Synthetic(m) => Some(pinhole_at(cam, m)),
        CameraSource::V4l2 { mount, .. } | CameraSource::Gst { mount, .. } => {
            mount.as_ref().map(|m| pinhole_at(cam, m))
        }
    }
}

/// Camera `cam` through the pinhole at mount `m`.
fn pinhole_at(cam: &CameraConfig, m: &CameraMount) -> CameraParams {
    CameraParams {
        name: cam.name.clone(),
        x_m: m.x_m,
        y_m: m.y_m,
        z_m: m.z_m,
        yaw_deg: m.yaw_deg,
        pitch_deg: m.pitch_deg,
        hfov_deg: m.hfov_deg,
        width_px: cam.width_px,
        height_px: cam.height_px,
    }
}

/// What the vehicle tells a tower of a camera `p` (with its media offer):
/// its pinhole model and mount.
pub fn calibration(p: &CameraParams) -> tandem_common::msg::CameraCalibration {
    tandem_common::msg::CameraCalibration {
        name: p.name.clone(),
        x_m: p.x_m,
        y_m: p.y_m,
        z_m: p.z_m,
        yaw_deg: p.yaw_deg,
        pitch_deg: p.pitch_deg,
        hfov_deg: p.hfov_deg,
        width_px: p.width_px,
        height_px: p.height_px,
    }
}

/// Why a feed did not start.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    /// A GStreamer pipeline failed.
    #[error(transparent)]
    Gst(#[from] GstError),
    /// The synthetic camera refused its parameters.
    #[error("camera {name}: {reason}")]
    Camera {
        /// Camera name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A synthetic camera without a simulated world.
    #[error("camera {0}: a synthetic camera needs the simulated world")]
    NoWorld(String),
}

impl VideoFeed {
    /// Starts camera `index` of `cfg`; synthetic cameras render `raster`
    /// and the scene from `scene`.
    pub fn start(
        cfg: &MediaConfig,
        index: usize,
        raster: Option<Arc<GroundRaster>>,
        scene: Arc<SceneFeed>,
        start_bitrate_bps: u64,
    ) -> Result<Self, FeedError> {
        let cam = cfg.cameras[index].clone();
        let source = match camera_params(&cam) {
            Some(p) => Source::Synthetic {
                renderer: Box::new(CameraRenderer::new(&p).map_err(|e| FeedError::Camera {
                    name: cam.name.clone(),
                    reason: e.to_string(),
                })?),
                raster: raster.ok_or_else(|| FeedError::NoWorld(cam.name.clone()))?,
                scene,
            },
            None => {
                let desc = capture_description(&cam).unwrap_or_default();
                let p = Pipeline::parse(&format!("camera {} capture", cam.name), &desc)?;
                p.play()?;
                Source::Capture(p)
            }
        };
        let encoder = Pipeline::parse(
            &format!("camera {} encoder", cam.name),
            &encoder_description(cfg, &cam, start_bitrate_bps),
        )?;
        let (frames, _) = broadcast::channel(16);
        let counters = Arc::new(FeedCounters::default());
        counters.bitrate_bps.store(start_bitrate_bps, Ordering::Relaxed);
        counters.width_px.store(cam.width_px, Ordering::Relaxed);
        counters.height_px.store(cam.height_px, Ordering::Relaxed);
        counters.fps.store(cam.fps, Ordering::Relaxed);
        let control = Arc::new(FeedControl {
            bitrate_bps: AtomicU64::new(start_bitrate_bps),
            level: AtomicUsize::new(0),
            keyframe: AtomicBool::new(false),
            requested: std::sync::Mutex::new(None),
        });
        let sink = encoder.app_sink("sink")?;
        {
            let (tx, counters, control) = (frames.clone(), counters.clone(), control.clone());
            let fps = cam.fps;
            sink.set_callbacks(
                gstreamer_app::AppSinkCallbacks::builder()
                    .new_sample(move |s| {
                        let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                        let Some(buffer) = sample.buffer() else {
                            return Ok(gst::FlowSuccess::Ok);
                        };
                        let Ok(map) = buffer.map_readable() else {
                            return Ok(gst::FlowSuccess::Ok);
                        };
                        let level = LEVELS[control.level.load(Ordering::Relaxed)];
                        let frame = EncodedFrame {
                            data: Bytes::copy_from_slice(map.as_slice()),
                            duration: Duration::from_secs_f64(f64::from(level.fps_divisor) / f64::from(fps)),
                            keyframe: !buffer.flags().contains(gst::BufferFlags::DELTA_UNIT),
                        };
                        counters.encoded.fetch_add(1, Ordering::Relaxed);
                        counters.bytes.fetch_add(frame.data.len() as u64, Ordering::Relaxed);
                        // No receiver (between sessions) is not an error.
                        let _ = tx.send(Arc::new(frame));
                        Ok(gst::FlowSuccess::Ok)
                    })
                    .build(),
            );
        }
        encoder.play()?;
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (stop, control, counters) = (stop.clone(), control.clone(), counters.clone());
            let codec = cfg.codec;
            std::thread::Builder::new()
                .name(format!("camera-{}", cam.name))
                .spawn(move || {
                    let mut t = FeedThread {
                        cam,
                        index: index as u8,
                        codec,
                        source,
                        encoder,
                        control,
                        counters,
                        stop,
                        level: 0,
                        bitrate_bps: start_bitrate_bps,
                        seq: 0,
                    };
                    if let Err(e) = t.run() {
                        warn!(camera = %t.cam.name, error = %e, "camera feed stopped");
                    }
                })
                .map_err(|e| FeedError::Camera {
                    name: cfg.cameras[index].name.clone(),
                    reason: format!("spawning the feed thread: {e}"),
                })?
        };
        Ok(Self {
            name: cfg.cameras[index].name.clone(),
            index: index as u8,
            control,
            counters,
            frames,
            stop,
            thread: Some(thread),
        })
    }

    /// A receiver of the encoded access units from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<EncodedFrame>> {
        self.frames.subscribe()
    }
}

impl Drop for VideoFeed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct FeedThread {
    cam: CameraConfig,
    index: u8,
    codec: VideoCodec,
    source: Source,
    encoder: Pipeline,
    control: Arc<FeedControl>,
    counters: Arc<FeedCounters>,
    stop: Arc<AtomicBool>,
    level: usize,
    bitrate_bps: u64,
    seq: u16,
}

impl FeedThread {
    fn run(&mut self) -> Result<(), GstError> {
        let src = self.encoder.app_src("src")?;
        let (w, h) = (self.cam.width_px as usize, self.cam.height_px as usize);
        let stride = w * 3;
        let period = Duration::from_secs_f64(1.0 / f64::from(self.cam.fps));
        let mut next = Instant::now();
        let mut n: u64 = 0;
        while !self.stop.load(Ordering::Relaxed) {
            let mut frame = vec![0u8; stride * h];
            let captured = match &mut self.source {
                Source::Synthetic {
                    renderer,
                    raster,
                    scene,
                } => {
                    let now = Instant::now();
                    if now < next {
                        std::thread::sleep(next - now);
                    } else if now > next + period {
                        // Late by more than a frame: skip, do not burst.
                        let late = ((now - next).as_secs_f64() / period.as_secs_f64()) as u64;
                        self.counters.dropped.fetch_add(late, Ordering::Relaxed);
                        next += period * late as u32;
                    }
                    next += period;
                    let s = scene.latest();
                    if let Err(e) = renderer.render(raster, s.ego, &s.objects, &mut frame) {
                        debug!(error = %e, "render");
                        continue;
                    }
                    true
                }
                Source::Capture(p) => {
                    p.check()?;
                    let sink = p.app_sink("sink")?;
                    match sink.try_pull_sample(gst::ClockTime::from_mseconds(100)) {
                        Some(sample) => match sample.buffer().and_then(|b| b.map_readable().ok()) {
                            Some(m) if m.len() >= stride * h => {
                                frame.copy_from_slice(&m[..stride * h]);
                                true
                            }
                            _ => false,
                        },
                        None => false,
                    }
                }
            };
            if !captured {
                continue;
            }
            let capture_us = wall_ns() / 1000;
            self.counters.captured.fetch_add(1, Ordering::Relaxed);
            n += 1;
            self.apply_control(&src);
            let level = LEVELS[self.level];
            if !n.is_multiple_of(u64::from(level.fps_divisor)) {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let stamp = PixelStamp {
                capture_us,
                seq: self.seq,
                camera: self.index,
            };
            self.seq = self.seq.wrapping_add(1);
            if let Err(e) = pixel_code::stamp_rgb(&mut frame, w, h, stride, &stamp) {
                debug!(error = %e, "pixel code");
            }
            self.encoder.push(&src, frame)?;
        }
        let _ = src.end_of_stream();
        Ok(())
    }

    /// Applies bitrate, level and keyframe requests before the next push.
    fn apply_control(&mut self, src: &gstreamer_app::AppSrc) {
        let level = self.control.level.load(Ordering::Relaxed);
        if level != self.level {
            self.level = level;
            let l = LEVELS[level];
            let (w, h, fps) = (self.cam.width_px, self.cam.height_px, self.cam.fps);
            let (sw, sh) = (w / l.size_divisor, h / l.size_divisor);
            src.set_caps(Some(
                &gst::Caps::builder("video/x-raw")
                    .field("format", "RGB")
                    .field("width", w as i32)
                    .field("height", h as i32)
                    .field("framerate", gst::Fraction::new(fps as i32, l.fps_divisor as i32))
                    .build(),
            ));
            if let Ok(size) = self.encoder.element("size") {
                size.set_property(
                    "caps",
                    gst::Caps::builder("video/x-raw")
                        .field("width", sw as i32)
                        .field("height", sh as i32)
                        .build(),
                );
            }
            self.counters.width_px.store(sw, Ordering::Relaxed);
            self.counters.height_px.store(sh, Ordering::Relaxed);
            self.counters.fps.store(fps / l.fps_divisor, Ordering::Relaxed);
            debug!(camera = %self.cam.name, level, width = sw, height = sh, "quality level");
        }
        let bitrate = self.control.bitrate_bps.load(Ordering::Relaxed);
        // Re-targeting costs the encoder a reconfiguration: skip changes under 5 %.
        if bitrate.abs_diff(self.bitrate_bps) * 20 > self.bitrate_bps {
            self.bitrate_bps = bitrate;
            if let Ok(enc) = self.encoder.element("enc") {
                match self.codec {
                    VideoCodec::H264 => enc.set_property("bitrate", ((bitrate / 1000).max(1)) as u32),
                    VideoCodec::Vp8 => enc.set_property("target-bitrate", bitrate.min(i32::MAX as u64) as i32),
                }
            }
            self.counters.bitrate_bps.store(bitrate, Ordering::Relaxed);
        }
        if self.control.keyframe.swap(false, Ordering::Relaxed) {
            let ev = gstreamer_video::DownstreamForceKeyUnitEvent::builder()
                .all_headers(true)
                .build();
            src.send_event(ev);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(source: &str) -> CameraConfig {
        toml::from_str(&format!(
            "name = \"cam\"\nwidth_px = 640\nheight_px = 360\nfps = 30\nsource = {source}\n"
        ))
        .expect("camera entry")
    }

    /// A capture device with a configured mount offers the calibration a
    /// synthetic camera with the same mount offers; without one it offers
    /// none.
    #[test]
    fn a_mounted_capture_device_is_calibrated_as_a_synthetic_camera() {
        let mount = "x_m = 1.9, y_m = 0.1, z_m = 1.45, yaw_deg = 5.0, pitch_deg = 8.0, hfov_deg = 75.0";
        let synthetic = camera(&format!("{{ kind = \"synthetic\", {mount} }}"));
        let v4l2 = camera(&format!(
            "{{ kind = \"v4l2\", device = \"/dev/video0\", mount = {{ {mount} }} }}"
        ));
        let gst = camera(&format!(
            "{{ kind = \"gst\", pipeline = \"videotestsrc is-live=true\", mount = {{ {mount} }} }}"
        ));
        let want = calibration(&pinhole_params(&synthetic).unwrap());
        assert_eq!(calibration(&pinhole_params(&v4l2).unwrap()), want);
        assert_eq!(calibration(&pinhole_params(&gst).unwrap()), want);
        // Only the synthetic one is rendered from the world.
        assert!(camera_params(&v4l2).is_none());
        assert!(pinhole_params(&camera("{ kind = \"v4l2\", device = \"/dev/video0\" }")).is_none());
    }
}
