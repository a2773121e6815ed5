//! The vehicle's media service: WebRTC signalling with the towers over
//! Zenoh, one peer connection per tower, the feeds while anyone watches, and
//! the congestion controller's estimate turned into encoder settings.
//!
//! A tower asks (`MediaRequest` on `media/<tid>/to_vehicle`); the vehicle
//! checks the tower is allowed, starts the feeds if they are not running,
//! replaces any earlier connection of that tower (so a restarted tower, or
//! one that lost its video and asks again, gets a fresh ICE session), and
//! answers with an offer on `media/<tid>/to_tower`. Feeds stop a grace
//! period after the last tower went away.
use super::audio_feed::AudioFeed;
use super::config::MediaConfig;
use super::congestion::QualityLadder;
use super::peer::TowerPeer;
use super::scene::SceneFeed;
use super::video_feed::VideoFeed;
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tandem_common::codec::{self, header};
use tandem_common::msg::{media_signal::Body, CameraCalibration, CameraStats, MediaSignal, MediaStats};
use tandem_common::sync::lock;
use tandem_common::{keys, session, time::wall_ns};
use tandem_sim::sensors::camera::GroundRaster;
use tracing::{info, warn};
use webrtc::peer_connection::RTCPeerConnectionState;

/// Feeds keep running this long after the last tower left, so a tower
/// restart does not pay the encoder start-up again.
const FEED_GRACE: Duration = Duration::from_secs(10);
/// A connection without an answer, or not connected, this long is dropped.
const SETUP_TIMEOUT: Duration = Duration::from_secs(10);
/// Control period of the quality ladder.
const CONTROL_PERIOD: Duration = Duration::from_millis(200);

/// The pinhole model and mount of each camera in `wanted` (all when empty)
/// whose calibration is known: the synthetic cameras, and capture devices
/// with a configured `mount`.
fn calibrations(cfg: &MediaConfig, wanted: &[String]) -> Vec<CameraCalibration> {
    cfg.cameras
        .iter()
        .filter(|c| wanted.is_empty() || wanted.contains(&c.name))
        .filter_map(super::video_feed::pinhole_params)
        .map(|p| super::video_feed::calibration(&p))
        .collect()
}

/// Counters of the media service, for the diagnostics.
#[derive(Debug, Default, Clone)]
pub struct MediaCounters {
    /// Signalling samples rejected, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Sessions offered.
    pub sessions: u64,
    /// Keyframe requests from the towers' decoders, valid ones.
    pub keyframe_requests: u64,
    /// Keyframes they forced (the rest fell within
    /// `keyframe_request_min_interval_ms` of the last).
    pub keyframes_forced: u64,
}

/// A running media service; stops when dropped.
pub struct MediaService {
    task: tokio::task::JoinHandle<()>,
    counters: Arc<Mutex<MediaCounters>>,
}

impl MediaService {
    /// Counters so far.
    pub fn counters(&self) -> MediaCounters {
        lock(&self.counters).clone()
    }
}

impl Drop for MediaService {
    fn drop(&mut self) {
        self.task.abort();
    }
}

struct Feeds {
    video: Vec<VideoFeed>,
    audio: Option<AudioFeed>,
    ladder: QualityLadder,
    started: Instant,
}

struct State {
    z: zenoh::Session,
    vid: String,
    cfg: MediaConfig,
    raster: Option<Arc<GroundRaster>>,
    scene: Arc<SceneFeed>,
    feeds: Option<Feeds>,
    idle_since: Option<Instant>,
    peers: HashMap<String, TowerPeer>,
    publishers: HashMap<String, (zenoh::pubsub::Publisher<'static>, zenoh::pubsub::Publisher<'static>)>,
    counters: Arc<Mutex<MediaCounters>>,
}

/// Starts the service on the agent's Zenoh session.
pub async fn spawn(
    z: zenoh::Session,
    vid: &str,
    cfg: MediaConfig,
    raster: Option<Arc<GroundRaster>>,
    scene: Arc<SceneFeed>,
) -> anyhow::Result<MediaService> {
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(String, Vec<u8>, String)>(64);
    let counters = Arc::new(Mutex::new(MediaCounters::default()));
    let sub = {
        let counters = counters.clone();
        z.declare_subscriber(keys::media_to_vehicle_all(vid))
            .callback(move |s| {
                let Some(tid) = keys::tower_id_from_media_key(s.key_expr().as_str()) else {
                    return;
                };
                let item = (
                    tid.to_owned(),
                    s.payload().to_bytes().into_owned(),
                    session::encoding_str(s.encoding()),
                );
                if tx.try_send(item).is_err() {
                    count(&counters, "queue_full");
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("declaring the media signalling subscriber: {e}"))?
    };
    let mut st = State {
        z,
        vid: vid.to_owned(),
        cfg,
        raster,
        scene,
        feeds: None,
        idle_since: None,
        peers: HashMap::new(),
        publishers: HashMap::new(),
        counters: counters.clone(),
    };
    let task = tokio::spawn(async move {
        let _sub = sub;
        let mut tick = tokio::time::interval(CONTROL_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let stats_every = ((1.0 / st.cfg.stats_hz) / CONTROL_PERIOD.as_secs_f64())
            .round()
            .max(1.0) as u64;
        let mut n = 0u64;
        loop {
            tokio::select! {
                m = rx.recv() => match m {
                    Some((tid, bytes, enc)) => st.on_signal(&tid, &bytes, &enc).await,
                    None => break,
                },
                _ = tick.tick() => {
                    n += 1;
                    st.control(n.is_multiple_of(stats_every)).await;
                }
            }
        }
    });
    Ok(MediaService { task, counters })
}

fn count(counters: &Mutex<MediaCounters>, reason: &str) {
    *lock(counters).rejected.entry(reason.to_owned()).or_insert(0) += 1;
}

impl State {
    async fn send(&mut self, tid: &str, msg: MediaSignal) {
        let Some((to_tower, _)) = self.publisher(tid).await else {
            return;
        };
        if let Err(e) = session::put(to_tower, &msg).await {
            warn!(tower = tid, error = %e, "media signalling publication failed");
        }
    }

    async fn publisher(
        &mut self,
        tid: &str,
    ) -> Option<&(zenoh::pubsub::Publisher<'static>, zenoh::pubsub::Publisher<'static>)> {
        if !self.publishers.contains_key(tid) {
            let a = session::declare_publisher(&self.z, &keys::media_to_tower(&self.vid, tid)).await;
            let b = session::declare_publisher(&self.z, &keys::media_stats(&self.vid, tid)).await;
            match (a, b) {
                (Ok(a), Ok(b)) => {
                    self.publishers.insert(tid.to_owned(), (a, b));
                }
                (Err(e), _) | (_, Err(e)) => {
                    warn!(tower = tid, error = %e, "declaring the media publishers");
                    return None;
                }
            }
        }
        self.publishers.get(tid)
    }

    fn signal(&self, session_id: u64, body: Body) -> MediaSignal {
        MediaSignal {
            header: Some(header(&self.vid, wall_ns())),
            session_id,
            body: Some(body),
            cameras: Vec::new(),
        }
    }

    async fn on_signal(&mut self, tid: &str, bytes: &[u8], enc: &str) {
        if keys::validate_id(tid).is_err() {
            count(&self.counters, "bad_tower_id");
            return;
        }
        let msg = match codec::decode::<MediaSignal>(bytes, Some(enc)) {
            Ok(m) => m,
            Err(e) => {
                warn!(tower = tid, error = %e, "undecodable media signal");
                count(&self.counters, e.reason());
                return;
            }
        };
        let sid = msg.session_id;
        match msg.body {
            Some(Body::Request(req)) => {
                if !self.cfg.enabled {
                    count(&self.counters, "media_disabled");
                    let m = self.signal(sid, Body::ByeReason("media is disabled on this vehicle".into()));
                    self.send(tid, m).await;
                    return;
                }
                if !self.cfg.towers.is_empty() && !self.cfg.towers.iter().any(|t| t == tid) {
                    count(&self.counters, "not_authorised");
                    warn!(tower = tid, "media request from a tower that is not allowed");
                    let m = self.signal(sid, Body::ByeReason("tower not allowed".into()));
                    self.send(tid, m).await;
                    return;
                }
                if let Some(old) = self.peers.remove(tid) {
                    info!(tower = tid, old = old.session_id, new = sid, "media session replaced");
                    old.close().await;
                }
                if let Err(e) = self.ensure_feeds(&req.cameras) {
                    warn!(error = %e, "media feeds did not start");
                    let m = self.signal(sid, Body::ByeReason(format!("media feeds did not start: {e}")));
                    self.send(tid, m).await;
                    return;
                }
                let Some(feeds) = &self.feeds else { return };
                let audio = if req.audio { feeds.audio.as_ref() } else { None };
                match TowerPeer::offer(&self.cfg, &self.vid, tid, sid, &feeds.video, &req.cameras, audio).await {
                    Ok((peer, sdp)) => {
                        self.peers.insert(tid.to_owned(), peer);
                        lock(&self.counters).sessions += 1;
                        info!(tower = tid, session = sid, "media offer sent");
                        let mut m = self.signal(sid, Body::OfferSdp(sdp));
                        m.cameras = calibrations(&self.cfg, &req.cameras);
                        self.send(tid, m).await;
                    }
                    Err(e) => {
                        warn!(tower = tid, error = %e, "media offer failed");
                        let m = self.signal(sid, Body::ByeReason(format!("offer failed: {e}")));
                        self.send(tid, m).await;
                    }
                }
            }
            Some(Body::AnswerSdp(sdp)) => match self.peers.get_mut(tid) {
                Some(p) if p.session_id == sid => {
                    if let Err(e) = p.accept_answer(sdp).await {
                        warn!(tower = tid, error = %e, "media answer rejected");
                        count(&self.counters, "bad_answer");
                        if let Some(p) = self.peers.remove(tid) {
                            p.close().await;
                        }
                    } else {
                        info!(tower = tid, session = sid, "media answer accepted");
                    }
                }
                _ => count(&self.counters, "stale_session"),
            },
            Some(Body::ByeReason(reason)) => {
                if let Some(p) = self.peers.remove(tid) {
                    info!(tower = tid, reason, "media session closed by the tower");
                    p.close().await;
                }
            }
            Some(Body::KeyframeCamera(camera)) => {
                let current = self.peers.get(tid).is_some_and(|p| p.session_id == sid);
                let feed = self
                    .feeds
                    .as_ref()
                    .and_then(|f| f.video.iter().find(|v| v.name == camera));
                match (current, feed) {
                    (false, _) => count(&self.counters, "stale_session"),
                    (true, None) => count(&self.counters, "unknown_camera"),
                    (true, Some(feed)) => {
                        let min = Duration::from_millis(u64::from(self.cfg.keyframe_request_min_interval_ms));
                        let forced = feed.control.request_keyframe_at_most_every(min);
                        let mut c = lock(&self.counters);
                        c.keyframe_requests += 1;
                        c.keyframes_forced += u64::from(forced);
                    }
                }
            }
            Some(Body::OfferSdp(_)) | None => count(&self.counters, "unexpected_signal"),
        }
    }

    /// Starts the feeds of the cameras in `wanted` (all when empty) that are
    /// not running yet, and the microphone: only what some tower watches
    /// costs an encoder.
    fn ensure_feeds(&mut self, wanted: &[String]) -> anyhow::Result<()> {
        if self.feeds.is_none() {
            let audio = if self.cfg.audio.enabled {
                Some(AudioFeed::start(&self.cfg, self.scene.clone())?)
            } else {
                None
            };
            self.feeds = Some(Feeds {
                video: Vec::new(),
                audio,
                ladder: QualityLadder::new(self.cfg.bitrate),
                started: Instant::now(),
            });
            self.scene.set_wanted(true);
        }
        let Some(feeds) = self.feeds.as_mut() else {
            return Ok(());
        };
        let missing: Vec<usize> = (0..self.cfg.cameras.len())
            .filter(|&i| {
                let name = &self.cfg.cameras[i].name;
                (wanted.is_empty() || wanted.contains(name)) && !feeds.video.iter().any(|f| &f.name == name)
            })
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        let n = (feeds.video.len() + missing.len()).max(1) as f64;
        let start = (f64::from(self.cfg.bitrate.start_kbps) * 1000.0 * self.cfg.bitrate.video_fraction / n) as u64;
        for i in missing {
            feeds.video.push(VideoFeed::start(
                &self.cfg,
                i,
                self.raster.clone(),
                self.scene.clone(),
                start,
            )?);
        }
        // Camera index order, as in the config.
        feeds.video.sort_by_key(|f| f.index);
        info!(
            cameras = feeds.video.len(),
            audio = feeds.audio.is_some(),
            "media feeds running"
        );
        Ok(())
    }

    async fn control(&mut self, publish_stats: bool) {
        // Drop connections that failed, closed or never came up.
        let dead: Vec<String> = self
            .peers
            .iter()
            .filter(|(_, p)| {
                matches!(
                    p.state(),
                    RTCPeerConnectionState::Failed | RTCPeerConnectionState::Closed
                ) || (p.state() != RTCPeerConnectionState::Connected && p.created.elapsed() > SETUP_TIMEOUT)
            })
            .map(|(t, _)| t.clone())
            .collect();
        for t in dead {
            if let Some(p) = self.peers.remove(&t) {
                warn!(tower = %t, state = %p.state(), "media session dropped");
                p.close().await;
            }
        }
        if self.peers.is_empty() {
            let since = *self.idle_since.get_or_insert_with(Instant::now);
            if self.feeds.is_some() && since.elapsed() > FEED_GRACE {
                info!("media feeds stopped: no tower watching");
                self.feeds = None;
                self.scene.set_wanted(false);
            }
            return;
        }
        self.idle_since = None;
        let Some(feeds) = self.feeds.as_mut() else { return };
        // The weakest tower's estimate drives the shared encoders.
        let estimate = self.peers.values().map(|p| p.estimate_bps()).min().unwrap_or(0);
        let t_s = feeds.started.elapsed().as_secs_f64();
        let target = feeds.ladder.update(t_s, estimate as f64, feeds.video.len());
        for f in &feeds.video {
            f.control.set(target.bitrate_bps, target.level);
        }
        if !publish_stats {
            return;
        }
        let msgs: Vec<(String, MediaStats)> = self
            .peers
            .iter()
            .map(|(tid, p)| {
                let cameras = feeds
                    .video
                    .iter()
                    .map(|f| {
                        let c = &f.counters;
                        let sent = p.video.iter().find(|(n, _)| *n == f.name).map(|(_, c)| c.clone());
                        CameraStats {
                            name: f.name.clone(),
                            frames_captured: c.captured.load(Ordering::Relaxed),
                            frames_sent: sent.as_ref().map(|s| s.frames.load(Ordering::Relaxed)).unwrap_or(0),
                            bytes_sent: sent.as_ref().map(|s| s.bytes.load(Ordering::Relaxed)).unwrap_or(0),
                            target_bitrate_bps: c.bitrate_bps.load(Ordering::Relaxed),
                            width_px: c.width_px.load(Ordering::Relaxed),
                            height_px: c.height_px.load(Ordering::Relaxed),
                            fps: f64::from(c.fps.load(Ordering::Relaxed)),
                            frames_dropped: c.dropped.load(Ordering::Relaxed)
                                + sent.as_ref().map(|s| s.skipped.load(Ordering::Relaxed)).unwrap_or(0),
                        }
                    })
                    .collect();
                (
                    tid.clone(),
                    MediaStats {
                        header: Some(header(&self.vid, wall_ns())),
                        session_id: p.session_id,
                        estimate_bps: p.estimate_bps(),
                        cameras,
                        audio_packets_sent: p.audio.frames.load(Ordering::Relaxed),
                        connection_state: p.state().to_string(),
                        queue_delay_ms: p.queue_delay_ms(),
                    },
                )
            })
            .collect();
        for (tid, m) in msgs {
            if let Some((_, stats)) = self.publisher(&tid).await {
                if let Err(e) = session::put(stats, &m).await {
                    warn!(tower = %tid, error = %e, "media stats publication failed");
                }
            }
        }
    }
}
