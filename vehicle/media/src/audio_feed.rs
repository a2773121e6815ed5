//! The cabin microphone: PCM in, Opus packets out.
//!
//! The synthetic source renders engine and road noise from the simulated
//! vehicle's speed in real time ([`tandem_sim::cabin_audio`]) and pushes it
//! into `appsrc → audioconvert → opusenc → appsink`; a real microphone is an
//! ALSA, PulseAudio or any GStreamer source in front of the same encoder.
use super::config::{AudioSource, MediaConfig};
use super::scene::SceneFeed;
use super::video_feed::{EncodedFrame, FeedError};
use bytes::Bytes;
use gstreamer as gst;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tandem_common::media::gst::Pipeline;
use tandem_sim::cabin_audio::{CabinAudio, CabinAudioParams};
use tokio::sync::broadcast;
use tracing::warn;

/// A running microphone feed; stops when dropped.
pub struct AudioFeed {
    /// Opus packets produced.
    pub packets: Arc<AtomicU64>,
    frames: broadcast::Sender<Arc<EncodedFrame>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    _pipeline: Arc<Pipeline>,
}

/// Seed stream of the synthetic cabin sound (independent of the world's streams).
const AUDIO_SEED: u64 = 0xCAB1_A0D1;

impl AudioFeed {
    /// Starts the configured microphone.
    pub fn start(cfg: &MediaConfig, scene: Arc<SceneFeed>) -> Result<Self, FeedError> {
        let a = &cfg.audio;
        let params = CabinAudioParams::default();
        let rate = params.sample_rate_hz;
        let encoder = format!(
            "audioconvert ! audioresample ! audio/x-raw,rate=48000,channels=1 \
             ! opusenc name=enc bitrate={bps} frame-size={frame} audio-type=generic \
             ! appsink name=sink sync=false max-buffers=16 drop=false",
            bps = a.bitrate_kbps * 1000,
            frame = a.frame_ms
        );
        let src = match &a.source {
            AudioSource::Synthetic => format!(
                "appsrc name=src is-live=true format=time do-timestamp=true block=false \
                 caps=audio/x-raw,format=S16LE,rate={rate},channels=1,layout=interleaved"
            ),
            AudioSource::Alsa { device } => format!("alsasrc device={device}"),
            AudioSource::Pulse => "pulsesrc".to_owned(),
            AudioSource::Gst { pipeline } => pipeline.clone(),
        };
        let pipeline = Arc::new(Pipeline::parse("microphone", &format!("{src} ! {encoder}"))?);
        let (frames, _) = broadcast::channel(64);
        let packets = Arc::new(AtomicU64::new(0));
        let frame = Duration::from_millis(u64::from(a.frame_ms));
        {
            let (tx, packets) = (frames.clone(), packets.clone());
            pipeline.app_sink("sink")?.set_callbacks(
                gstreamer_app::AppSinkCallbacks::builder()
                    .new_sample(move |s| {
                        let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                        if let Some(map) = sample.buffer().and_then(|b| b.map_readable().ok()) {
                            packets.fetch_add(1, Ordering::Relaxed);
                            let _ = tx.send(Arc::new(EncodedFrame {
                                data: Bytes::copy_from_slice(map.as_slice()),
                                duration: frame,
                                keyframe: true,
                            }));
                        }
                        Ok(gst::FlowSuccess::Ok)
                    })
                    .build(),
            );
        }
        pipeline.play()?;
        let stop = Arc::new(AtomicBool::new(false));
        let thread = match a.source {
            AudioSource::Synthetic => {
                let src = pipeline.app_src("src")?;
                let (stop, pipeline) = (stop.clone(), pipeline.clone());
                let mut synth = CabinAudio::new(params, AUDIO_SEED);
                let n = (rate as u64 * u64::from(a.frame_ms) / 1000) as usize;
                Some(
                    std::thread::Builder::new()
                        .name("microphone".into())
                        .spawn(move || {
                            let mut next = Instant::now();
                            let mut pcm = vec![0i16; n];
                            while !stop.load(Ordering::Relaxed) {
                                let now = Instant::now();
                                if now < next {
                                    std::thread::sleep(next - now);
                                } else if now > next + 5 * frame {
                                    // Stalled: resume at real time rather than burst.
                                    next = now;
                                }
                                next += frame;
                                synth.fill(scene.latest().speed_mps, &mut pcm);
                                let bytes: Vec<u8> = pcm.iter().flat_map(|s| s.to_le_bytes()).collect();
                                if src.push_buffer(gst::Buffer::from_mut_slice(bytes)).is_err() {
                                    warn!("the Opus encoder refused audio");
                                    break;
                                }
                                if let Some(e) = pipeline.take_error() {
                                    warn!(error = %e, "microphone pipeline");
                                    break;
                                }
                            }
                            let _ = src.end_of_stream();
                        })
                        .map_err(|e| FeedError::Camera {
                            name: "microphone".into(),
                            reason: e.to_string(),
                        })?,
                )
            }
            _ => None,
        };
        Ok(Self {
            packets,
            frames,
            stop,
            thread,
            _pipeline: pipeline,
        })
    }

    /// A receiver of the Opus packets from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<EncodedFrame>> {
        self.frames.subscribe()
    }
}

impl Drop for AudioFeed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
