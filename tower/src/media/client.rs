//! The tower's side of the media: asks the vehicle, answers its offer,
//! decodes every track, and asks again when video stalls.
//!
//! Recovery is always a fresh request with a new session id: the vehicle
//! replaces its peer connection for this tower (new ICE credentials, new
//! candidates), so a link loss, a vehicle-side failure or a tower restart
//! all heal the same way.
use super::audio_decoder::AudioDecoder;
use super::audio_out::AudioOut;
use super::camera_overlay::{Pinhole, WorldSource};
use super::config::{Display, MediaConfig};
use super::decoder::{CameraDecoder, DecoderOptions};
use super::report::{AudioReport, CameraMeter, MediaReport};
use rtc::interceptor::Registry;
use rtc::peer_connection::configuration::interceptor_registry::register_default_interceptors;
use rtc::peer_connection::configuration::RTCConfigurationBuilder;
use rtc::peer_connection::sdp::RTCSessionDescription;
use rtc::rtp_transceiver::rtp_sender::RtpCodecKind;
use rtc::shared::marshal::Marshal;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tandem_common::codec::{self, header};
use tandem_common::media::webrtc::{gathered_local_sdp, receiving_media_engine, video_codec_of_mime};
use tandem_common::msg::{media_signal::Body, CameraCalibration, MediaRequest, MediaSignal, MediaStats};
use tandem_common::sync::lock;
use tandem_common::{keys, session, time::wall_ns};
use tracing::{debug, info, warn};
use webrtc::media_stream::track_remote::{TrackRemote, TrackRemoteEvent};
use webrtc::peer_connection::{
    PeerConnection, PeerConnectionBuilder, PeerConnectionEventHandler, RTCIceGatheringState, RTCPeerConnectionState,
};

/// Host candidates are immediate; this bounds a stuck gathering.
const GATHERING_WAIT: Duration = Duration::from_secs(3);

/// How the client runs.
#[derive(Debug, Clone)]
pub struct MediaClientOptions {
    /// `[media]` of the tower config.
    pub config: MediaConfig,
    /// Vehicle id.
    pub vehicle: String,
    /// Tower id.
    pub tower: String,
    /// Never open windows or sound devices.
    pub headless: bool,
    /// Record every camera (Matroska) here.
    pub record_dir: Option<PathBuf>,
    /// The operator's sound (played and/or recorded), which the cabin
    /// audio joins; none: the audio is decoded and measured only.
    pub sound: Option<Arc<AudioOut>>,
    /// Write the latency report here (periodically and at the end).
    pub report_dir: Option<PathBuf>,
    /// The latest vehicle state and objects, drawn into the camera windows.
    pub world: Option<WorldSource>,
}

/// What every task of the client shares.
struct Shared {
    opts: MediaClientOptions,
    window: bool,
    meters: Mutex<BTreeMap<String, Arc<Mutex<CameraMeter>>>>,
    decoders: Mutex<BTreeMap<String, Arc<CameraDecoder>>>,
    /// The cameras' calibrations of the vehicle's latest offer.
    calibrations: Mutex<BTreeMap<String, CameraCalibration>>,
    audio: Arc<Mutex<AudioReport>>,
    overlay: Mutex<String>,
    report: Mutex<MediaReport>,
    /// Smoothed round trip to the vehicle, ms (None until measured).
    rtt_ms: Mutex<Option<f64>>,
    /// The decoders' jitter buffer now, ms.
    jitter_buffer_ms: std::sync::atomic::AtomicU32,
    /// Into the client's loop (decoders asking for keyframes).
    incoming: tokio::sync::mpsc::Sender<Incoming>,
}

impl Shared {
    fn meter(&self, name: &str) -> Arc<Mutex<CameraMeter>> {
        lock(&self.meters)
            .entry(name.to_owned())
            .or_insert_with(|| Arc::new(Mutex::new(CameraMeter::new(name))))
            .clone()
    }

    fn report(&self) -> MediaReport {
        let mut r = lock(&self.report).clone();
        r.cameras = lock(&self.meters).values().map(|m| lock(m).report()).collect();
        r.audio = lock(&self.audio).clone();
        r
    }
}

/// A running media client.
pub struct MediaClient {
    shared: Arc<Shared>,
    task: tokio::task::JoinHandle<()>,
    stop: Arc<AtomicBool>,
    done: tokio::sync::oneshot::Receiver<()>,
}

impl MediaClient {
    /// Starts asking `opts.vehicle` for media on session `z`.
    pub async fn start(z: zenoh::Session, opts: MediaClientOptions) -> anyhow::Result<Self> {
        let window = !opts.headless
            && opts.config.display == Display::Auto
            && (std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some());
        let (tx, rx) = tokio::sync::mpsc::channel::<Incoming>(64);
        let shared = Arc::new(Shared {
            incoming: tx.clone(),
            window,
            meters: Mutex::new(BTreeMap::new()),
            decoders: Mutex::new(BTreeMap::new()),
            calibrations: Mutex::new(BTreeMap::new()),
            audio: Arc::new(Mutex::new(AudioReport::default())),
            overlay: Mutex::new(String::new()),
            rtt_ms: Mutex::new(None),
            jitter_buffer_ms: std::sync::atomic::AtomicU32::new(opts.config.jitter_buffer_for_rtt(None)),
            report: Mutex::new(MediaReport {
                vehicle: opts.vehicle.clone(),
                tower: opts.tower.clone(),
                ..Default::default()
            }),
            opts,
        });
        let (vid, tid) = (shared.opts.vehicle.clone(), shared.opts.tower.clone());
        let signals = {
            let tx = tx.clone();
            z.declare_subscriber(keys::media_to_tower(&vid, &tid).key)
                .callback(move |s| {
                    let enc = session::encoding_str(s.encoding());
                    match codec::decode::<MediaSignal>(&s.payload().to_bytes(), Some(&enc)) {
                        Ok(m) => {
                            let _ = tx.try_send(Incoming::Signal(m));
                        }
                        Err(e) => warn!(error = %e, "undecodable media signal from the vehicle"),
                    }
                })
                .await
                .map_err(|e| anyhow::anyhow!("declaring the media signal subscriber: {e}"))?
        };
        // The vehicle's 50 Hz state tells when the link is back after an
        // outage, seconds before a request or stall timeout would.
        let heard = {
            let silence = Duration::from_secs_f64(shared.opts.config.rejoin_after_silence_s);
            let last: Mutex<Option<Instant>> = Mutex::new(None);
            let tx = tx.clone();
            z.declare_subscriber(keys::state(&vid).key)
                .callback(move |_| {
                    let now = Instant::now();
                    if lock(&last).replace(now).is_some_and(|t| now - t >= silence) {
                        let _ = tx.try_send(Incoming::VehicleBack);
                    }
                })
                .await
                .map_err(|e| anyhow::anyhow!("declaring the vehicle state subscriber: {e}"))?
        };
        let stats = z
            .declare_subscriber(keys::media_stats(&vid, &tid).key)
            .callback(move |s| {
                let enc = session::encoding_str(s.encoding());
                if let Ok(m) = codec::decode::<MediaStats>(&s.payload().to_bytes(), Some(&enc)) {
                    let _ = tx.try_send(Incoming::Stats(m));
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("declaring the media stats subscriber: {e}"))?;
        let publisher = session::declare_publisher(&z, &keys::media_to_vehicle(&vid, &tid))
            .await
            .map_err(|e| anyhow::anyhow!("declaring the media signal publisher: {e}"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let (done_tx, done) = tokio::sync::oneshot::channel();
        let task = {
            let (shared, stop) = (shared.clone(), stop.clone());
            tokio::spawn(async move {
                let _keep = (signals, stats, heard);
                let mut c = Client {
                    shared,
                    publisher,
                    rx,
                    session: None,
                    first_request: None,
                    keyframe_asked: BTreeMap::new(),
                };
                c.run(&stop).await;
                let _ = done_tx.send(());
            })
        };
        Ok(Self {
            shared,
            task,
            stop,
            done,
        })
    }

    /// A round trip measured to the vehicle: sizes the decoders' jitter
    /// buffers (`jitter_buffer_rtt_factor`).
    pub fn set_rtt(&self, rtt: Duration) {
        let ms = rtt.as_secs_f64() * 1e3;
        let mut r = lock(&self.shared.rtt_ms);
        // Smoothed: one slow probe should not resize every decoder.
        *r = Some(r.map_or(ms, |old| 0.7 * old + 0.3 * ms));
    }

    /// Replaces the overlay's text (speed, mode, round-trip time, …); the
    /// client adds each camera's name and video latency.
    pub fn set_overlay(&self, text: String) {
        *lock(&self.shared.overlay) = text;
    }

    /// Everything measured so far.
    pub fn report(&self) -> MediaReport {
        self.shared.report()
    }

    /// Says goodbye to the vehicle, finalises recordings and writes the report.
    pub async fn stop(mut self) -> MediaReport {
        self.stop.store(true, Ordering::Relaxed);
        if tokio::time::timeout(Duration::from_secs(3), &mut self.done)
            .await
            .is_err()
        {
            self.task.abort();
        }
        let decoders: Vec<_> = std::mem::take(&mut *lock(&self.shared.decoders))
            .into_values()
            .collect();
        for d in decoders {
            d.finish(Duration::from_millis(500));
        }
        let r = self.shared.report();
        if let Some(dir) = &self.shared.opts.report_dir {
            if let Err(e) = r.write(dir) {
                warn!(error = %e, "writing the media report");
            }
        }
        r
    }
}

enum Incoming {
    Signal(MediaSignal),
    Stats(MediaStats),
    /// The vehicle's state came back after `rejoin_after_silence_s` of
    /// silence: the link is back.
    VehicleBack,
    /// This camera's decoder waits for a keyframe.
    KeyframeWanted(String),
}

struct Session {
    id: u64,
    requested: Instant,
    pc: Option<Arc<dyn PeerConnection>>,
    answered: Option<Instant>,
    state: Arc<Mutex<RTCPeerConnectionState>>,
}

struct Client {
    shared: Arc<Shared>,
    publisher: zenoh::pubsub::Publisher<'static>,
    rx: tokio::sync::mpsc::Receiver<Incoming>,
    session: Option<Session>,
    first_request: Option<Instant>,
    /// When each camera's last keyframe request went out.
    keyframe_asked: BTreeMap<String, Instant>,
}

struct Events {
    shared: Arc<Shared>,
    gathered: tokio::sync::watch::Sender<bool>,
    state: Arc<Mutex<RTCPeerConnectionState>>,
    requested: Instant,
}

#[async_trait::async_trait]
impl PeerConnectionEventHandler for Events {
    async fn on_ice_gathering_state_change(&self, state: RTCIceGatheringState) {
        if state == RTCIceGatheringState::Complete {
            let _ = self.gathered.send(true);
        }
    }

    async fn on_connection_state_change(&self, state: RTCPeerConnectionState) {
        info!(state = %state, "media peer connection");
        *lock(&self.state) = state;
    }

    async fn on_track(&self, track: Arc<dyn TrackRemote>) {
        let shared = self.shared.clone();
        let requested = self.requested;
        tokio::spawn(async move { pump(shared, track, requested).await });
    }
}

/// What camera `name`'s window draws the vehicle's objects with: its
/// calibration from the offer and the station's latest state and objects
/// (`None` without either, or for a calibration that describes no camera).
fn boxes(shared: &Shared, name: &str) -> Option<(Pinhole, WorldSource)> {
    let world = shared.opts.world.clone()?;
    let calibration = lock(&shared.calibrations).get(name).cloned();
    match calibration.as_ref().map(Pinhole::new) {
        Some(Some(cam)) => Some((cam, world)),
        Some(None) => {
            warn!(
                camera = name,
                ?calibration,
                "the vehicle's calibration of this camera describes no camera"
            );
            None
        }
        None => {
            debug!(
                camera = name,
                "no calibration of this camera: its window shows no objects"
            );
            None
        }
    }
}

/// Moves one track's RTP packets into its decoder.
async fn pump(shared: Arc<Shared>, track: Arc<dyn TrackRemote>, requested: Instant) {
    let kind = track.kind().await;
    let name = track.track_id().await;
    let ssrc = track.ssrcs().await.first().copied();
    let mime = match ssrc {
        Some(s) => track.codec(s).await.map(|c| c.mime_type).unwrap_or_default(),
        None => String::new(),
    };
    info!(track = %name, kind = %kind, mime = %mime, "media track");
    let o = &shared.opts;
    let mut first = true;
    if kind == RtpCodecKind::Audio {
        let out = match AudioDecoder::start(o.config.jitter_buffer_ms, o.sound.clone(), shared.audio.clone()) {
            Ok(a) => a,
            Err(e) => {
                warn!(error = %e, "cabin audio decoder");
                return;
            }
        };
        while let Some(ev) = track.poll().await {
            if let TrackRemoteEvent::OnRtpPacket(p) = ev {
                lock(&shared.audio).packets += 1;
                if let Ok(b) = p.marshal() {
                    if let Err(e) = out.push_rtp(b.to_vec()) {
                        warn!(error = %e, "cabin audio");
                        return;
                    }
                }
            }
        }
        return;
    }
    let Some(codec) = video_codec_of_mime(&mime) else {
        warn!(track = %name, mime = %mime, "unsupported video codec");
        return;
    };
    let meter = shared.meter(&name);
    let mut decoder: Option<Arc<CameraDecoder>> = None;
    while let Some(ev) = track.poll().await {
        let TrackRemoteEvent::OnRtpPacket(p) = ev else { continue };
        lock(&meter).on_packet(p.payload.len());
        if decoder.is_none() {
            let opts = DecoderOptions {
                jitter_buffer_ms: shared.jitter_buffer_ms.load(Ordering::Relaxed),
                window: shared.window,
                overlay_font: o.config.overlay_font.clone(),
                overlay_argb: o.config.overlay_argb,
                record: o.record_dir.as_ref().map(|d| d.join(format!("{name}.mkv"))),
                boxes: boxes(&shared, &name),
            };
            let (tx, camera) = (shared.incoming.clone(), name.clone());
            let wanted = move || {
                let _ = tx.try_send(Incoming::KeyframeWanted(camera.clone()));
            };
            match CameraDecoder::start(&name, codec, p.header.payload_type, &opts, meter.clone(), wanted) {
                Ok(d) => {
                    let d = Arc::new(d);
                    lock(&shared.decoders).insert(name.clone(), d.clone());
                    decoder = Some(d);
                }
                Err(e) => {
                    warn!(camera = %name, error = %e, "video decoder");
                    return;
                }
            }
        }
        if first {
            first = false;
            debug!(camera = %name, after_ms = requested.elapsed().as_millis() as u64, "first video packet");
        }
        if let (Some(d), Ok(b)) = (&decoder, p.marshal()) {
            if let Err(e) = d.push_rtp(b.to_vec()) {
                warn!(camera = %name, error = %e, "video decoder failed");
                lock(&shared.decoders).remove(&name);
                return;
            }
        }
    }
    debug!(camera = %name, "media track ended");
}

impl Client {
    async fn send(&self, session_id: u64, body: Body) {
        let m = MediaSignal {
            header: Some(header(&self.shared.opts.tower, wall_ns())),
            session_id,
            body: Some(body),
            cameras: Vec::new(),
        };
        if let Err(e) = session::put(&self.publisher, &m).await {
            warn!(error = %e, "media signal publication failed");
        }
    }

    async fn request(&mut self, why: &str) {
        if let Some(old) = self.session.take() {
            if let Some(pc) = old.pc {
                let _ = pc.close().await;
            }
        }
        // Old decoders belong to the old session's tracks.
        lock(&self.shared.decoders).clear();
        let id = rand::random::<u64>();
        info!(session = id, why, "requesting media from the vehicle");
        self.first_request.get_or_insert_with(Instant::now);
        lock(&self.shared.report).sessions_requested += 1;
        self.session = Some(Session {
            id,
            requested: Instant::now(),
            pc: None,
            answered: None,
            state: Arc::new(Mutex::new(RTCPeerConnectionState::New)),
        });
        let c = &self.shared.opts.config;
        self.send(
            id,
            Body::Request(MediaRequest {
                cameras: c.cameras.clone(),
                audio: c.audio,
            }),
        )
        .await;
    }

    async fn answer(&mut self, offer_sdp: String) -> anyhow::Result<()> {
        let Some(s) = self.session.as_mut() else { return Ok(()) };
        let mut engine = receiving_media_engine()?;
        let registry = register_default_interceptors(Registry::new(), &mut engine)?;
        let (gathered_tx, gathered) = tokio::sync::watch::channel(false);
        let events = Events {
            shared: self.shared.clone(),
            gathered: gathered_tx,
            state: s.state.clone(),
            requested: s.requested,
        };
        let pc = PeerConnectionBuilder::new()
            .with_configuration(RTCConfigurationBuilder::new().build())
            .with_media_engine(engine)
            .with_setting_engine(tandem_common::media::webrtc::setting_engine())
            .with_interceptor_registry(registry)
            .with_handler(Arc::new(events))
            .with_udp_addrs(self.shared.opts.config.bind_addrs.clone())
            .build()
            .await?;
        let pc: Arc<dyn PeerConnection> = Arc::new(pc);
        pc.set_remote_description(RTCSessionDescription::offer(offer_sdp)?)
            .await?;
        let answer = pc.create_answer(None).await?;
        pc.set_local_description(answer).await?;
        let sdp = gathered_local_sdp(pc.as_ref(), gathered, GATHERING_WAIT)
            .await
            .map_err(|e| anyhow::anyhow!(e))?;
        s.pc = Some(pc);
        s.answered = Some(Instant::now());
        let id = s.id;
        self.send(id, Body::AnswerSdp(sdp)).await;
        Ok(())
    }

    async fn run(&mut self, stop: &AtomicBool) {
        self.request("start").await;
        let mut tick = tokio::time::interval(Duration::from_millis(200));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut last_report = Instant::now();
        let mut first_frames_noted = false;
        loop {
            tokio::select! {
                m = self.rx.recv() => match m {
                    Some(Incoming::Signal(m)) => self.on_signal(m).await,
                    Some(Incoming::Stats(st)) => self.on_stats(&st),
                    Some(Incoming::VehicleBack) => self.request("link back").await,
                    Some(Incoming::KeyframeWanted(camera)) => self.ask_keyframe(camera).await,
                    None => break,
                },
                _ = tick.tick() => {}
            }
            if stop.load(Ordering::Relaxed) {
                if let Some(s) = self.session.take() {
                    self.send(s.id, Body::ByeReason("tower shutting down".into())).await;
                    if let Some(pc) = s.pc {
                        let _ = pc.close().await;
                    }
                }
                return;
            }
            let cfg = self.shared.opts.config.clone();
            let Some(s) = &self.session else {
                self.request("no session").await;
                continue;
            };
            let state = *lock(&s.state);
            let since_frame = {
                let meters = lock(&self.shared.meters);
                meters
                    .values()
                    .filter_map(|m| lock(m).since_last_frame())
                    .fold(None, |a: Option<f64>, t| Some(a.map_or(t, |a| a.min(t))))
            };
            // Time since the session could last have delivered a frame.
            let quiet_s = match (s.answered, since_frame) {
                (Some(a), Some(f)) => f.min(a.elapsed().as_secs_f64()),
                (Some(a), None) => a.elapsed().as_secs_f64(),
                (None, _) => 0.0,
            };
            if s.answered.is_none() && s.requested.elapsed().as_secs_f64() > cfg.request_timeout_s {
                self.request("no offer").await;
            } else if matches!(state, RTCPeerConnectionState::Failed | RTCPeerConnectionState::Closed) {
                self.request("connection failed").await;
            } else if s.answered.is_some() && quiet_s > cfg.stall_timeout_s.max(cfg.request_timeout_s) {
                self.request("video stalled").await;
            } else if !first_frames_noted {
                let meters = lock(&self.shared.meters);
                if !meters.is_empty() && meters.values().all(|m| lock(m).decoded() > 0) {
                    first_frames_noted = true;
                    let t = s.requested.elapsed().as_secs_f64();
                    info!(after_s = format!("{t:.2}"), "video from every camera");
                    lock(&self.shared.report).first_frame_s.push(t);
                }
            }
            self.update_overlays();
            self.size_jitter_buffers(&cfg);
            if let Some(dir) = &self.shared.opts.report_dir {
                if last_report.elapsed().as_secs_f64() >= cfg.report_interval_s {
                    last_report = Instant::now();
                    if let Err(e) = self.shared.report().write(dir) {
                        warn!(error = %e, "writing the media report");
                    }
                }
            }
        }
    }

    async fn on_signal(&mut self, m: MediaSignal) {
        let Some(s) = &self.session else { return };
        if m.session_id != s.id {
            debug!(got = m.session_id, want = s.id, "media signal of another session");
            return;
        }
        match m.body {
            Some(Body::OfferSdp(sdp)) if s.pc.is_none() => {
                *lock(&self.shared.calibrations) = m.cameras.into_iter().map(|c| (c.name.clone(), c)).collect();
                if let Err(e) = self.answer(sdp).await {
                    warn!(error = %e, "answering the vehicle's offer");
                }
            }
            Some(Body::ByeReason(r)) => {
                warn!(reason = %r, "the vehicle closed the media session");
                if let Some(s) = self.session.as_mut() {
                    // Ask again after the request timeout, not at once.
                    s.answered = None;
                    s.requested = Instant::now();
                    if let Some(pc) = s.pc.take() {
                        let _ = pc.close().await;
                    }
                }
            }
            _ => {}
        }
    }

    /// Passes a decoder's keyframe request to the vehicle, at most one per
    /// camera every `keyframe_request_interval_ms` (a keyframe needs a round
    /// trip to arrive; the depayloader asks at every gap meanwhile).
    async fn ask_keyframe(&mut self, camera: String) {
        let Some(id) = self.session.as_ref().filter(|s| s.pc.is_some()).map(|s| s.id) else {
            return;
        };
        let every = Duration::from_millis(u64::from(self.shared.opts.config.keyframe_request_interval_ms));
        let now = Instant::now();
        if self.keyframe_asked.get(&camera).is_some_and(|&t| now - t < every) {
            return;
        }
        self.keyframe_asked.insert(camera.clone(), now);
        lock(&self.shared.meter(&camera)).keyframe_requests += 1;
        debug!(camera = %camera, "asking the vehicle for a keyframe");
        self.send(id, Body::KeyframeCamera(camera)).await;
    }

    fn on_stats(&mut self, st: &MediaStats) {
        if self.session.as_ref().map(|s| s.id) != Some(st.session_id) {
            return;
        }
        for c in &st.cameras {
            if let Some(m) = lock(&self.shared.meters).get(&c.name) {
                lock(m).on_sender_stats(c.frames_sent, c.target_bitrate_bps, st.estimate_bps, st.queue_delay_ms);
            }
        }
    }

    /// Resizes every decoder's jitter buffer when the round trip moved it.
    fn size_jitter_buffers(&self, cfg: &MediaConfig) {
        let want = cfg.jitter_buffer_for_rtt(*lock(&self.shared.rtt_ms));
        let was = self.shared.jitter_buffer_ms.swap(want, Ordering::Relaxed);
        if want != was {
            info!(from_ms = was, to_ms = want, "jitter buffer resized to the round trip");
            for d in lock(&self.shared.decoders).values() {
                d.set_jitter_buffer_ms(want);
            }
            lock(&self.shared.report).jitter_buffer_ms = want;
        }
    }

    fn update_overlays(&self) {
        if !self.shared.window {
            return;
        }
        let base = lock(&self.shared.overlay).clone();
        for (name, d) in lock(&self.shared.decoders).iter() {
            let lat = lock(&self.shared.meter(name)).recent_latency_ms;
            d.set_overlay(&format!("{name}  video {lat:.0} ms\n{base}"));
        }
    }
}
