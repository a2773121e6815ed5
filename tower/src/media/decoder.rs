//! One camera at the tower: RTP packets in, pictures measured, shown and
//! recorded.
//!
//! `appsrc (RTP) → rtpjitterbuffer → depayloader → tee`; the depayloader
//! asks upstream for a keyframe when a gap survives the jitter buffer (a
//! loss NACK did not repair), and that request goes to the vehicle.
//! - `→ decoder → RGB → tee → appsink`: every picture's pixel code is read
//!   in the streaming thread (no copy, no queue that could drop a frame
//!   unseen), and `→ textoverlay → overlaycomposition → ximagesink` when a
//!   display exists (the status text, and the vehicle's objects drawn by
//!   [`camera_overlay`] when the vehicle sent the camera's calibration);
//! - `→ matroskamux → filesink` when recording (the encoded stream as sent,
//!   no re-encode).
use super::camera_overlay::{self, Pinhole, WorldSource};
use super::report::CameraMeter;
use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_video as gst_video;
use std::path::Path;
use std::sync::{Arc, Mutex};
use tandem_common::media::gst::{GstError, Pipeline};
use tandem_common::media::pixel_code;
use tandem_common::media::webrtc::VideoCodec;
use tandem_common::sync::lock;
use tandem_common::time::wall_ns;

/// How a decoder shows and keeps what it decodes.
#[derive(Debug, Clone)]
pub struct DecoderOptions {
    /// RTP jitter buffer, ms.
    pub jitter_buffer_ms: u32,
    /// Open a window with the overlay.
    pub window: bool,
    /// Pango font of the overlay.
    pub overlay_font: String,
    /// Overlay colour, 0xAARRGGBB.
    pub overlay_argb: u32,
    /// Record the encoded stream to this Matroska file.
    pub record: Option<std::path::PathBuf>,
    /// Draw the vehicle's objects into the window: the camera's model and
    /// where the latest pose and objects come from.
    pub boxes: Option<(Pinhole, WorldSource)>,
}

/// A running camera decoder; stops when dropped.
pub struct CameraDecoder {
    pipeline: Pipeline,
    src: gstreamer_app::AppSrc,
    jitter_buffer: gst::Element,
    overlay: Option<gst::Element>,
}

fn description(codec: VideoCodec, pt: u8, o: &DecoderOptions) -> String {
    let (depay, decode) = match codec {
        VideoCodec::H264 => ("rtph264depay request-keyframe=true ! h264parse", "avdec_h264"),
        VideoCodec::Vp8 => ("rtpvp8depay request-keyframe=true", "vp8dec"),
    };
    let mut d = format!(
        "appsrc name=src is-live=true format=time do-timestamp=true block=false max-bytes=0 \
         caps=application/x-rtp,media=video,clock-rate=90000,encoding-name={enc},payload={pt} \
         ! rtpjitterbuffer name=jb latency={jb} ! {depay} ! tee name=es \
         es. ! queue ! {decode} ! videoconvert ! video/x-raw,format=RGB ! tee name=raw \
         raw. ! queue max-size-buffers=4 ! appsink name=measure sync=false max-buffers=4 drop=false",
        enc = codec.encoding_name(),
        jb = o.jitter_buffer_ms,
    );
    if o.window {
        d += &format!(
            " raw. ! queue max-size-buffers=2 leaky=downstream ! textoverlay name=overlay valignment=bottom \
             halignment=left line-alignment=left font-desc=\"{font}\" color={argb} ! overlaycomposition name=boxes \
             ! videoconvert ! ximagesink sync=false",
            font = o.overlay_font,
            argb = o.overlay_argb
        );
    }
    if let Some(path) = &o.record {
        let parse = if codec == VideoCodec::H264 { "h264parse ! " } else { "" };
        d += &format!(
            " es. ! queue ! {parse}matroskamux streamable=true ! filesink location=\"{}\"",
            path.display()
        );
    }
    d
}

/// Has `element` (an `overlaycomposition`) draw the objects of `world` as
/// `cam` sees them over every frame; a frame is left as it is when there is
/// nothing to draw or drawing failed (logged once).
fn draw_boxes(element: &gst::Element, cam: Pinhole, world: WorldSource) {
    let warned = std::sync::atomic::AtomicBool::new(false);
    element.connect("draw", false, move |args| {
        let none = || Some(None::<gst_video::VideoOverlayComposition>.to_value());
        let Some(sample) = args.get(1).and_then(|a| a.get::<gst::Sample>().ok()) else {
            return none();
        };
        let Some((w, h)) = sample.caps().and_then(|c| {
            let st = c.structure(0)?;
            Some((st.get::<i32>("width").ok()?, st.get::<i32>("height").ok()?))
        }) else {
            return none();
        };
        let Some((state, objects)) = world.latest() else {
            return none();
        };
        let (w, h) = (w.max(1) as u32, h.max(1) as u32);
        let outlines = camera_overlay::project(&cam, &state, &objects, w, h);
        if outlines.is_empty() {
            return none();
        }
        match camera_overlay::draw(&outlines, w, h).and_then(|p| composition(p).map_err(|e| e.to_string())) {
            Ok(c) => Some(Some(c).to_value()),
            Err(e) => {
                if !warned.swap(true, std::sync::atomic::Ordering::Relaxed) {
                    tracing::warn!(error = %e, "drawing the objects into the camera picture");
                }
                none()
            }
        }
    });
}

/// `p` as an overlay composition of one full-frame rectangle.
fn composition(p: camera_overlay::OverlayPicture) -> Result<gst_video::VideoOverlayComposition, gst::glib::BoolError> {
    let (w, h) = (p.width, p.height);
    let mut buffer = gst::Buffer::from_mut_slice(p.bgra);
    if let Some(b) = buffer.get_mut() {
        gst_video::VideoMeta::add(
            b,
            gst_video::VideoFrameFlags::empty(),
            gst_video::VideoFormat::Bgra,
            w,
            h,
        )?;
    }
    let rect = gst_video::VideoOverlayRectangle::new_raw(
        &buffer,
        0,
        0,
        w,
        h,
        gst_video::VideoOverlayFormatFlags::PREMULTIPLIED_ALPHA,
    );
    gst_video::VideoOverlayComposition::new([&rect])
}

impl CameraDecoder {
    /// Starts a decoder for camera `name`, measuring into `meter`;
    /// `keyframe_wanted` runs (in a streaming thread) whenever the decoder
    /// needs a keyframe to go on.
    pub fn start(
        name: &str,
        codec: VideoCodec,
        pt: u8,
        o: &DecoderOptions,
        meter: Arc<Mutex<CameraMeter>>,
        keyframe_wanted: impl Fn() + Send + Sync + 'static,
    ) -> Result<Self, GstError> {
        if let Some(dir) = o.record.as_deref().and_then(Path::parent) {
            let _ = std::fs::create_dir_all(dir);
        }
        let pipeline = Pipeline::parse(&format!("camera {name} decoder"), &description(codec, pt, o))?;
        let src = pipeline.app_src("src")?;
        let overlay = if o.window {
            if let Some((cam, world)) = &o.boxes {
                draw_boxes(&pipeline.element("boxes")?, cam.clone(), world.clone());
            }
            Some(pipeline.element("overlay")?)
        } else {
            None
        };
        pipeline.app_sink("measure")?.set_callbacks(
            gstreamer_app::AppSinkCallbacks::builder()
                .new_sample(move |s| {
                    let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                    let now_us = wall_ns() / 1000;
                    let size = sample.caps().and_then(|c| {
                        let st = c.structure(0)?;
                        Some((st.get::<i32>("width").ok()?, st.get::<i32>("height").ok()?))
                    });
                    let stamp = match (sample.buffer().and_then(|b| b.map_readable().ok()), size) {
                        (Some(map), Some((w, h))) => {
                            let (w, h) = (w as usize, h as usize);
                            // RGB rows are padded to 4 bytes.
                            let stride = (w * 3).div_ceil(4) * 4;
                            pixel_code::read_rgb(map.as_slice(), w, h, stride).ok()
                        }
                        _ => None,
                    };
                    lock(&meter).on_frame(stamp, now_us);
                    Ok(gst::FlowSuccess::Ok)
                })
                .build(),
        );
        // The depayloader's GstForceKeyUnit travels upstream to appsrc, which
        // has no encoder to give it to: it is caught here.
        if let Some(pad) = src.static_pad("src") {
            pad.add_probe(gst::PadProbeType::EVENT_UPSTREAM, move |_, info| {
                let is_key_request = info.event().is_some_and(|e| {
                    e.type_() == gst::EventType::CustomUpstream
                        && e.structure().is_some_and(|s| s.name() == "GstForceKeyUnit")
                });
                if is_key_request {
                    keyframe_wanted();
                }
                gst::PadProbeReturn::Ok
            });
        }
        let jitter_buffer = pipeline.element("jb")?;
        pipeline.play()?;
        Ok(Self {
            pipeline,
            src,
            jitter_buffer,
            overlay,
        })
    }

    /// Feeds one marshalled RTP packet.
    pub fn push_rtp(&self, packet: Vec<u8>) -> Result<(), GstError> {
        self.pipeline.push(&self.src, packet)
    }

    /// Resizes the RTP jitter buffer while playing (how long a gap waits for
    /// its resend), ms.
    pub fn set_jitter_buffer_ms(&self, ms: u32) {
        self.jitter_buffer.set_property("latency", ms);
    }

    /// Replaces the overlay text (no-op without a window).
    pub fn set_overlay(&self, text: &str) {
        if let Some(o) = &self.overlay {
            o.set_property("text", text);
        }
    }

    /// Ends the stream so a recording is finalised, waiting up to `timeout`.
    pub fn finish(&self, timeout: std::time::Duration) {
        let _ = self.src.end_of_stream();
        if let Some(bus) = self.pipeline.inner().bus() {
            let _ = bus.timed_pop_filtered(
                gst::ClockTime::from_nseconds(timeout.as_nanos() as u64),
                &[gst::MessageType::Eos, gst::MessageType::Error],
            );
        }
    }
}
