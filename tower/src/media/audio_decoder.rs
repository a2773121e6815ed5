//! The cabin audio track at the tower: RTP in, Opus decoded, its level
//! measured, and the sound handed to the operator's [`AudioOut`].
use super::audio_out::AudioOut;
use super::report::AudioReport;
use gstreamer as gst;
use std::sync::{Arc, Mutex};
use tandem_common::media::gst::{GstError, Pipeline};
use tandem_common::media::webrtc::{OPUS_CLOCK_RATE_HZ, OPUS_PAYLOAD_TYPE};
use tandem_common::sync::lock;

/// A running cabin audio decoder; stops when dropped.
pub struct AudioDecoder {
    pipeline: Pipeline,
    src: gstreamer_app::AppSrc,
}

impl AudioDecoder {
    /// Starts decoding into `out` (none: measured only).
    pub fn start(
        jitter_buffer_ms: u32,
        out: Option<Arc<AudioOut>>,
        report: Arc<Mutex<AudioReport>>,
    ) -> Result<Self, GstError> {
        let d = format!(
            "appsrc name=src is-live=true format=time do-timestamp=true block=false max-bytes=0 \
             caps=application/x-rtp,media=audio,clock-rate={OPUS_CLOCK_RATE_HZ},encoding-name=OPUS,payload={OPUS_PAYLOAD_TYPE} \
             ! rtpjitterbuffer latency={jitter_buffer_ms} ! rtpopusdepay ! opusdec ! audioconvert ! audioresample \
             ! audio/x-raw,format=S16LE,rate={},channels=1 ! appsink name=pcm sync=false",
            super::audio_out::RATE_HZ
        );
        let pipeline = Pipeline::parse("cabin audio", &d)?;
        let src = pipeline.app_src("src")?;
        // One RMS value per second of sound.
        let mut acc = (0f64, 0u64);
        pipeline.app_sink("pcm")?.set_callbacks(
            gstreamer_app::AppSinkCallbacks::builder()
                .new_sample(move |s| {
                    let sample = s.pull_sample().map_err(|_| gst::FlowError::Eos)?;
                    let Some(map) = sample.buffer().and_then(|b| b.map_readable().ok()) else {
                        return Ok(gst::FlowSuccess::Ok);
                    };
                    {
                        let mut r = lock(&report);
                        for c in map.as_slice().chunks_exact(2) {
                            let v = f64::from(i16::from_le_bytes([c[0], c[1]])) / 32768.0;
                            acc.0 += v * v;
                            acc.1 += 1;
                            r.samples += 1;
                            if acc.1 == 48_000 {
                                let rms = (acc.0 / acc.1 as f64).sqrt().max(1e-9);
                                r.level_dbfs.push(20.0 * rms.log10());
                                acc = (0.0, 0);
                            }
                        }
                    }
                    if let Some(o) = &out {
                        if let Err(e) = o.push_cabin(map.as_slice().to_vec()) {
                            tracing::warn!(error = %e, "the operator's sound output");
                            return Err(gst::FlowError::Error);
                        }
                    }
                    Ok(gst::FlowSuccess::Ok)
                })
                .build(),
        );
        pipeline.play()?;
        Ok(Self { pipeline, src })
    }

    /// Feeds one marshalled RTP packet.
    pub fn push_rtp(&self, packet: Vec<u8>) -> Result<(), GstError> {
        self.pipeline.push(&self.src, packet)
    }
}
