//! One WebRTC peer connection from the vehicle to one tower.
//!
//! The vehicle offers: one video track per camera (stream id = vehicle id,
//! track id = camera name) and the cabin audio track. Send-side congestion
//! control is GCC over TWCC feedback; the estimator is wrapped so the media
//! service can read its target. NACKs are answered from the send history.
//! Candidates are gathered before the offer leaves (host candidates on the
//! bound interfaces are immediate), so one offer and one answer suffice.
use super::audio_feed::AudioFeed;
use super::config::MediaConfig;
use super::queue_delay::QueueDelayController;
use super::video_feed::{EncodedFrame, FeedControl, VideoFeed};
use rtc::interceptor::{BandwidthEstimator, EstimatorStats, Gcc, PacketReport, Registry};
use rtc::media::Sample;
use rtc::media_stream::MediaStreamTrack;
use rtc::peer_connection::configuration::interceptor_registry::{
    configure_congestion_control, register_default_interceptors, CongestionFeedback,
};
use rtc::peer_connection::configuration::RTCConfigurationBuilder;
use rtc::peer_connection::sdp::RTCSessionDescription;
use rtc::rtp_transceiver::rtp_sender::{RTCRtpCodingParameters, RTCRtpEncodingParameters, RtpCodecKind};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tandem_common::media::webrtc::{gathered_local_sdp, media_engine, opus_parameters};
use tandem_common::sync::lock;
use tokio::sync::broadcast;
use tracing::{debug, info};
use webrtc::media_stream::track_local::static_sample::TrackLocalStaticSample;
use webrtc::media_stream::track_local::TrackLocal;
use webrtc::media_stream::Track;
use webrtc::peer_connection::{
    PeerConnection, PeerConnectionBuilder, PeerConnectionEventHandler, RTCIceGatheringState, RTCPeerConnectionState,
};

/// Host candidates are immediate; this bounds a stuck gathering.
const GATHERING_WAIT: Duration = Duration::from_secs(3);

/// Why a peer connection could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    /// webrtc-rs refused a step.
    #[error("WebRTC {step}: {reason}")]
    WebRtc {
        /// The step (offer, answer, …).
        step: &'static str,
        /// webrtc-rs's message.
        reason: String,
    },
    /// ICE gathering did not complete in time, or left no description.
    #[error("{0}")]
    Gathering(String),
}

fn webrtc_err(step: &'static str) -> impl Fn(webrtc::error::Error) -> PeerError {
    move |e| PeerError::WebRtc {
        step,
        reason: e.to_string(),
    }
}

/// GCC's loss half and our queueing-delay half (see `queue_delay`), the
/// lower of the two, published after each update for the media service.
struct PublishingEstimator {
    gcc: Gcc,
    queue: QueueDelayController,
    min_bps: f64,
    max_bps: f64,
    target_bps: Arc<AtomicU64>,
    queue_delay_us: Arc<AtomicU64>,
    /// Packets reported and lost since the last debug line, and when it was.
    reported: (u64, u64, Option<Instant>),
}

impl PublishingEstimator {
    fn publish(&self) {
        self.target_bps.store(self.target_bitrate() as u64, Ordering::Relaxed);
        self.queue_delay_us
            .store((self.queue.queue_delay_ms() * 1e3) as u64, Ordering::Relaxed);
    }
}

impl BandwidthEstimator for PublishingEstimator {
    fn on_reports(&mut self, now: Instant, reports: &[PacketReport]) {
        self.gcc.on_reports(now, reports);
        let cuts = self.queue.cuts();
        self.queue.on_reports(now, reports);
        if self.queue.cuts() > cuts {
            debug!(
                queue_ms = format!("{:.0}", self.queue.queue_delay_ms()),
                cap_kbps = format!("{:.0}", self.queue.cap_bps() / 1e3),
                "queueing delay: rate cut"
            );
        }
        self.reported.0 += reports.len() as u64;
        self.reported.1 += reports.iter().filter(|r| !r.arrived).count() as u64;
        let (n, lost, since) = self.reported;
        if since.is_none_or(|t| now.saturating_duration_since(t) >= Duration::from_secs(1)) {
            if since.is_some() {
                debug!(
                    target_kbps = format!("{:.0}", self.target_bitrate() / 1e3),
                    loss_half_kbps = format!("{:.0}", self.gcc.loss_based_bitrate() / 1e3),
                    queue_ms = format!("{:.0}", self.queue.queue_delay_ms()),
                    delivered_kbps = format!("{:.0}", self.queue.delivered_bps().unwrap_or(0.0) / 1e3),
                    reported = n,
                    lost = lost,
                    "congestion control"
                );
            }
            self.reported = (0, 0, Some(now));
        }
        self.publish();
    }
    fn target_bitrate(&self) -> f64 {
        self.gcc
            .target_bitrate()
            .min(self.queue.cap_bps())
            .clamp(self.min_bps, self.max_bps)
    }
    fn handle_timeout(&mut self, now: Instant) {
        self.gcc.handle_timeout(now);
        self.publish();
    }
    fn poll_timeout(&self) -> Option<Instant> {
        self.gcc.poll_timeout()
    }
    fn stats(&self) -> EstimatorStats {
        let mut stats = self.gcc.stats();
        stats.delay_based_bitrate = Some(self.queue.cap_bps().min(self.max_bps));
        stats
    }
}

struct Events {
    state: Arc<Mutex<RTCPeerConnectionState>>,
    gathered: tokio::sync::watch::Sender<bool>,
    keyframes: Vec<Arc<FeedControl>>,
    tower: String,
}

#[async_trait::async_trait]
impl PeerConnectionEventHandler for Events {
    async fn on_ice_gathering_state_change(&self, state: RTCIceGatheringState) {
        if state == RTCIceGatheringState::Complete {
            let _ = self.gathered.send(true);
        }
    }

    async fn on_connection_state_change(&self, state: RTCPeerConnectionState) {
        info!(tower = %self.tower, state = %state, "media peer connection");
        if state == RTCPeerConnectionState::Connected {
            // The decoder at the tower needs a keyframe with headers to start.
            for k in &self.keyframes {
                k.request_keyframe();
            }
        }
        *lock(&self.state) = state;
    }
}

/// Sent counters of one track.
#[derive(Debug, Default)]
pub struct TrackCounters {
    /// Samples handed to the packetiser.
    pub frames: AtomicU64,
    /// Their bytes.
    pub bytes: AtomicU64,
    /// Frames not sent: waiting for a keyframe, or over the budget.
    pub skipped: AtomicU64,
}

/// One tower's peer connection.
pub struct TowerPeer {
    /// The tower's session id for this connection.
    pub session_id: u64,
    pc: Arc<dyn PeerConnection>,
    estimate_bps: Arc<AtomicU64>,
    queue_delay_us: Arc<AtomicU64>,
    state: Arc<Mutex<RTCPeerConnectionState>>,
    /// Per camera, in feed order: (camera name, counters).
    pub video: Vec<(String, Arc<TrackCounters>)>,
    /// Audio packets sent.
    pub audio: Arc<TrackCounters>,
    tracks: Vec<PendingTrack>,
    /// The backlog guard's budget per video track, from the estimate.
    budget: Budget,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    /// When the offer was made.
    pub created: Instant,
}

/// A track added to the offer, sending once the answer is in.
struct PendingTrack {
    track: Arc<TrackLocalStaticSample>,
    sender: Arc<dyn webrtc::rtp_transceiver::RtpSender>,
    rx: broadcast::Receiver<Arc<EncodedFrame>>,
    counters: Arc<TrackCounters>,
    /// Video: starts at a keyframe, and is held to the budget.
    video: Option<Arc<FeedControl>>,
}

/// What the backlog guard of each video track needs to know.
#[derive(Clone)]
struct Budget {
    estimate_bps: Arc<AtomicU64>,
    audio_bps: f64,
    video_tracks: usize,
    max_backlog_s: f64,
}

impl Budget {
    /// How fast the pacer drains this track: it releases at the whole
    /// estimate, which the video tracks share once audio has its part.
    /// (The encoders aim lower, at `video_fraction`, and that headroom is
    /// what absorbs a keyframe; modelling the drain at the encoders' own
    /// target left none, and a keyframe then chained skips into freezes.)
    fn track_bps(&self) -> f64 {
        let estimate = self.estimate_bps.load(Ordering::Relaxed) as f64;
        (estimate - self.audio_bps).max(0.5 * estimate) / self.video_tracks.max(1) as f64
    }
}

fn sample_track(
    vid: &str,
    id: &str,
    kind: RtpCodecKind,
    codec: rtc::rtp_transceiver::rtp_sender::RTCRtpCodecParameters,
) -> Result<Arc<TrackLocalStaticSample>, PeerError> {
    let track = MediaStreamTrack::new(
        vid.to_owned(),
        id.to_owned(),
        id.to_owned(),
        kind,
        vec![RTCRtpEncodingParameters {
            rtp_coding_parameters: RTCRtpCodingParameters {
                ssrc: Some(rand::random::<u32>()),
                ..Default::default()
            },
            codec: codec.rtp_codec,
            ..Default::default()
        }],
    );
    Ok(Arc::new(
        TrackLocalStaticSample::new(Instant::now(), track).map_err(webrtc_err("track"))?,
    ))
}

impl TowerPeer {
    /// Builds the connection for `tower` with the tracks of `feeds` (those
    /// named in `cameras`, all when empty) and `audio`, and returns it with
    /// the offer SDP.
    pub async fn offer(
        cfg: &MediaConfig,
        vid: &str,
        tower: &str,
        session_id: u64,
        feeds: &[VideoFeed],
        cameras: &[String],
        audio: Option<&AudioFeed>,
    ) -> Result<(Self, String), PeerError> {
        let mut engine = media_engine(cfg.codec).map_err(webrtc_err("media engine"))?;
        let estimate_bps = Arc::new(AtomicU64::new(u64::from(cfg.bitrate.start_kbps) * 1000));
        let b = cfg.bitrate;
        let queue_delay_us = Arc::new(AtomicU64::new(0));
        let (min_bps, max_bps) = (f64::from(b.min_kbps) * 1000.0, f64::from(b.max_kbps) * 1000.0);
        let estimator = PublishingEstimator {
            gcc: Gcc::new(f64::from(b.start_kbps) * 1000.0, min_bps, max_bps),
            queue: QueueDelayController::new(cfg.queue_delay),
            min_bps,
            max_bps,
            target_bps: estimate_bps.clone(),
            queue_delay_us: queue_delay_us.clone(),
            reported: (0, 0, None),
        };
        let registry = configure_congestion_control(Registry::new(), estimator, CongestionFeedback::Twcc, &mut engine)
            .map_err(webrtc_err("congestion control"))?;
        let registry = register_default_interceptors(registry, &mut engine).map_err(webrtc_err("interceptors"))?;
        let chosen: Vec<&VideoFeed> = feeds
            .iter()
            .filter(|f| cameras.is_empty() || cameras.contains(&f.name))
            .collect();
        let state = Arc::new(Mutex::new(RTCPeerConnectionState::New));
        let (gathered_tx, gathered) = tokio::sync::watch::channel(false);
        let events = Events {
            state: state.clone(),
            gathered: gathered_tx,
            keyframes: chosen.iter().map(|f| f.control.clone()).collect(),
            tower: tower.to_owned(),
        };
        let pc = PeerConnectionBuilder::new()
            .with_configuration(RTCConfigurationBuilder::new().build())
            .with_media_engine(engine)
            .with_setting_engine(tandem_common::media::webrtc::setting_engine())
            .with_interceptor_registry(registry)
            .with_handler(Arc::new(events))
            .with_udp_addrs(cfg.bind_addrs.clone())
            .build()
            .await
            .map_err(webrtc_err("peer connection"))?;
        let pc: Arc<dyn PeerConnection> = Arc::new(pc);
        let mut tracks = Vec::new();
        let mut video = Vec::new();
        for f in &chosen {
            let t = sample_track(vid, &f.name, RtpCodecKind::Video, cfg.codec.parameters())?;
            let sender = pc
                .add_track(t.clone() as Arc<dyn TrackLocal>)
                .await
                .map_err(webrtc_err("add video track"))?;
            let counters = Arc::new(TrackCounters::default());
            video.push((f.name.clone(), counters.clone()));
            tracks.push(PendingTrack {
                track: t,
                sender,
                rx: f.subscribe(),
                counters,
                video: Some(f.control.clone()),
            });
        }
        let audio_counters = Arc::new(TrackCounters::default());
        if let Some(a) = audio {
            let t = sample_track(vid, "cabin", RtpCodecKind::Audio, opus_parameters())?;
            let sender = pc
                .add_track(t.clone() as Arc<dyn TrackLocal>)
                .await
                .map_err(webrtc_err("add audio track"))?;
            tracks.push(PendingTrack {
                track: t,
                sender,
                rx: a.subscribe(),
                counters: audio_counters.clone(),
                video: None,
            });
        }
        let budget = Budget {
            estimate_bps: estimate_bps.clone(),
            audio_bps: if audio.is_some() {
                f64::from(cfg.audio.bitrate_kbps) * 1000.0
            } else {
                0.0
            },
            video_tracks: chosen.len(),
            max_backlog_s: f64::from(b.max_backlog_ms) / 1000.0,
        };
        let offer = pc.create_offer(None).await.map_err(webrtc_err("create offer"))?;
        pc.set_local_description(offer)
            .await
            .map_err(webrtc_err("set local description"))?;
        let sdp = gathered_local_sdp(pc.as_ref(), gathered, GATHERING_WAIT)
            .await
            .map_err(PeerError::Gathering)?;
        Ok((
            Self {
                session_id,
                pc,
                estimate_bps,
                queue_delay_us,
                state,
                video,
                audio: audio_counters,
                tracks,
                budget,
                tasks: Vec::new(),
                created: Instant::now(),
            },
            sdp,
        ))
    }

    /// Applies the tower's answer and starts sending.
    pub async fn accept_answer(&mut self, sdp: String) -> Result<(), PeerError> {
        let answer = RTCSessionDescription::answer(sdp).map_err(webrtc_err("parse answer"))?;
        self.pc
            .set_remote_description(answer)
            .await
            .map_err(webrtc_err("set remote description"))?;
        for t in self.tracks.drain(..) {
            // The payload type the answer negotiated for this track's sender.
            let pt = t
                .sender
                .get_parameters()
                .await
                .ok()
                .and_then(|p| p.rtp_parameters.codecs.first().map(|c| c.payload_type));
            let Some(pt) = pt else {
                debug!("no negotiated codec: the tower did not accept this track");
                continue;
            };
            self.tasks
                .push(tokio::spawn(send_track(t, pt, self.state.clone(), self.budget.clone())));
        }
        Ok(())
    }

    /// The congestion controller's current estimate, bit/s.
    pub fn estimate_bps(&self) -> u64 {
        self.estimate_bps.load(Ordering::Relaxed)
    }

    /// The standing queue the path adds, ms (smoothed, from TWCC).
    pub fn queue_delay_ms(&self) -> f64 {
        self.queue_delay_us.load(Ordering::Relaxed) as f64 / 1e3
    }

    /// The connection state.
    pub fn state(&self) -> RTCPeerConnectionState {
        *lock(&self.state)
    }

    /// Closes the connection.
    pub async fn close(self) {
        for t in &self.tasks {
            t.abort();
        }
        if let Err(e) = self.pc.close().await {
            debug!(error = %e, "closing the media peer connection");
        }
    }
}

/// Packetises every frame of one feed onto one track, starting at a
/// keyframe. Video is held to its share of the estimate: the pacer sends at
/// the estimate and queues the rest, so a sender ahead of it by more than
/// `max_backlog_s` skips frames until the next keyframe (asked for at once)
/// instead of letting the queue, and the latency, grow.
async fn send_track(t: PendingTrack, pt: u8, state: Arc<Mutex<RTCPeerConnectionState>>, budget: Budget) {
    let PendingTrack {
        track,
        mut rx,
        counters,
        video,
        ..
    } = t;
    let is_video = video.is_some();
    let Some(ssrc) = track.ssrcs().await.first().copied() else {
        return;
    };
    // Nothing can be protected before DTLS is up: wait for the connection.
    while *lock(&state) != RTCPeerConnectionState::Connected {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // Frames queued while connecting are stale.
    rx = rx.resubscribe();
    let mut started = !is_video;
    // Bits sent ahead of the budget (negative: under it), and when last updated.
    let mut ahead_bits = 0.0f64;
    let mut last = Instant::now();
    let mut last_key_request: Option<Instant> = None;
    loop {
        let frame = match rx.recv().await {
            Ok(f) => f,
            // Fell behind: the newest frames matter, the lost ones are gone.
            Err(broadcast::error::RecvError::Lagged(n)) => {
                debug!(skipped = n, "media track fell behind its feed");
                continue;
            }
            Err(broadcast::error::RecvError::Closed) => return,
        };
        if is_video {
            let now = Instant::now();
            let rate = budget.track_bps();
            ahead_bits = (ahead_bits - rate * now.duration_since(last).as_secs_f64()).max(-rate * budget.max_backlog_s);
            last = now;
            let limit = rate * budget.max_backlog_s;
            if started && !frame.keyframe && ahead_bits > limit {
                // Skipping breaks the reference chain: resume at a keyframe.
                started = false;
                debug!(
                    ahead_ms = format!("{:.0}", ahead_bits / rate.max(1.0) * 1e3),
                    "sender ahead of the estimate: skipping to a keyframe"
                );
            }
            if !started {
                // Resume once the pacer's queue has drained to half the
                // limit, so the keyframe does not at once push it over again
                // (which chained skips into a 1 s freeze); ask for that
                // keyframe only then, for the same reason.
                let drained = ahead_bits <= 0.5 * limit;
                if !(frame.keyframe && drained) {
                    counters.skipped.fetch_add(1, Ordering::Relaxed);
                    if drained && last_key_request.is_none_or(|t| t.elapsed() > Duration::from_millis(300)) {
                        if let Some(c) = &video {
                            c.request_keyframe();
                        }
                        last_key_request = Some(now);
                    }
                    continue;
                }
            }
        }
        started = true;
        ahead_bits += frame.data.len() as f64 * 8.0;
        let sample = Sample {
            data: frame.data.clone(),
            duration: frame.duration,
            ..Sample::new(Instant::now())
        };
        match track.sample_writer(ssrc, pt).write_sample(&sample).await {
            Ok(()) => {
                counters.frames.fetch_add(1, Ordering::Relaxed);
                counters.bytes.fetch_add(frame.data.len() as u64, Ordering::Relaxed);
            }
            Err(e) => debug!(error = %e, "write sample"),
        }
    }
}
