//! Runtime wiring of the tower station: discovery through liveliness, state
//! of every vehicle, a status line per vehicle with the round-trip time of a
//! status query, the control grant and drive commands at the command rate
//! from the chosen input source.
//!
//! The command path (input → grant → command) runs on its own thread and
//! single-threaded runtime: media, WebRTC and the status probes share the
//! main runtime and must never delay a command.
use crate::config::{CommandExecutor, TowerConfig};
use crate::input::{DriverInput, InputSource, OperatorRequest};
use crate::media::audio_out::{Alert, AudioOut};
use crate::media::client::{MediaClient, MediaClientOptions};
use anyhow::anyhow;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tandem_common::codec::{self, header};
use tandem_common::msg::{
    assistance_reason_name, assistance_status_name, grant_request::Action, mode_name, AssistanceRequest,
    AssistanceStatus, DriveCommand, GrantReply, GrantRequest, Mode, ObstaclePoints, Status, TrackedObjects,
    VehicleState,
};
use tandem_common::stats::LatencyRecorder;
use tandem_common::sync::lock;
use tandem_common::{keys, session, time::wall_ns};
use tracing::{info, warn};
use zenoh::sample::SampleKind;

/// How the station is started.
pub struct StationOptions {
    /// Loaded configuration.
    pub config: TowerConfig,
    /// Zenoh connect endpoints replacing the JSON5 file's.
    pub connect: Vec<String>,
    /// Zenoh listen endpoints replacing the JSON5 file's.
    pub listen: Vec<String>,
    /// Vehicle to drive (default: the first discovered).
    pub vehicle: Option<String>,
    /// Driving source; None only watches.
    pub input: Option<Box<dyn InputSource>>,
    /// Request control this long after discovery (None: only on request).
    pub acquire_after_s: Option<f64>,
    /// Release control this long after it was granted.
    pub release_after_s: Option<f64>,
    /// On release, hand back to autonomy (otherwise the vehicle stops and holds).
    pub resume_autonomy: bool,
    /// Exit once control was released.
    pub exit_after_release: bool,
    /// Exit after this long.
    pub duration_s: Option<f64>,
    /// Test only: send drive commands without holding the grant (token 0),
    /// to check that the vehicle rejects them.
    pub send_without_grant: bool,
    /// Ask again on our own when control was lost (unattended sources).
    pub auto_reacquire: bool,
    /// Line ending for the status lines (`\r\n` in raw terminal mode).
    pub line_end: &'static str,
    /// Never open windows or sound devices (video is still decoded and measured).
    pub headless: bool,
    /// Record every camera and the cabin audio into this directory.
    pub record_dir: Option<std::path::PathBuf>,
    /// Write the media latency report into this directory.
    pub media_report_dir: Option<std::path::PathBuf>,
    /// Keep the bird's-eye view of the vehicle's objects in this PNG.
    pub bev_png: Option<std::path::PathBuf>,
}

/// What the station did, printed at exit.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct StationSummary {
    /// Tower id.
    pub tower: String,
    /// Vehicle driven.
    pub vehicle: String,
    /// Time from start to discovering the vehicle, ms.
    pub discovery_ms: f64,
    /// Drive commands sent.
    pub commands_sent: u64,
    /// Grants obtained.
    pub grants: u64,
    /// Refusals by reason.
    pub refusals: BTreeMap<String, u64>,
    /// Round-trip time of status queries, ms.
    pub rtt_p50_ms: f64,
    /// 99th percentile, ms.
    pub rtt_p99_ms: f64,
    /// Maximum, ms.
    pub rtt_max_ms: f64,
    /// Round-trip probes answered.
    pub rtt_samples: u64,
    /// State samples that could not be decoded (rejected, not shown).
    pub state_decode_errors: u64,
    /// The planner the vehicle reported.
    pub planner: String,
    /// State samples per chosen plan class shown.
    pub plan_classes: BTreeMap<String, u64>,
    /// Video and audio received (None: media off).
    pub media: Option<crate::media::report::MediaReport>,
    /// Times the tower found it had lost control, by cause.
    pub losses: BTreeMap<String, u64>,
    /// Times sending paused because the vehicle's state went stale (dead downlink).
    pub paused_stale_state: u64,
    /// Objects messages received from the vehicle.
    pub objects_received: u64,
    /// Objects samples that could not be decoded (rejected, not shown).
    pub objects_decode_errors: u64,
    /// Of the objects messages, those that carried the simulator's truth.
    pub objects_oracle: u64,
    /// Obstacle points messages received (the vehicle perceives with LiDAR).
    pub points_received: u64,
    /// Points samples that could not be decoded or were malformed (rejected).
    pub points_decode_errors: u64,
    /// Bird's-eye views written.
    pub bev_written: u64,
    /// Every assistance request seen, of any vehicle.
    pub assistance: Vec<AssistanceSeen>,
    /// Assistance messages that could not be decoded (rejected, not shown).
    pub assistance_decode_errors: u64,
}

/// An assistance request as this tower saw it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct AssistanceSeen {
    /// Vehicle id.
    pub vehicle: String,
    /// Request id.
    pub request_id: u64,
    /// Why (`stuck`, ...).
    pub reason: String,
    /// For the operator.
    pub detail: String,
    /// The vehicle's send stamp to this tower's receipt of the first
    /// message, ms (both wall clocks: meaningful on one machine or with
    /// synchronised clocks).
    pub shown_after_ms: f64,
    /// Its status as last seen (`open`, `accepted`, `cancelled`, `closed`).
    pub status: String,
    /// The tower that accepted it.
    pub accepted_by: String,
}

/// A state sample as received: the state, when (monotonic), and when on the
/// tower's wall clock (echoed in commands for the vehicle's clock estimate).
#[derive(Debug, Clone)]
struct Received {
    state: VehicleState,
    at: Instant,
    wall_ns: u64,
}

#[derive(Default)]
struct Seen {
    states: HashMap<String, Received>,
    /// The driven vehicle's latest objects.
    objects: Option<TrackedObjects>,
    /// The driven vehicle's latest obstacle returns.
    points: Option<ObstaclePoints>,
    points_received: u64,
    points_decode_errors: u64,
    objects_received: u64,
    objects_decode_errors: u64,
    objects_oracle: u64,
    bev_written: u64,
    alive: BTreeMap<String, bool>,
    /// Each vehicle's latest assistance message.
    assist: HashMap<String, AssistanceRequest>,
    assist_seen: Vec<AssistanceSeen>,
    assist_decode_errors: u64,
    decode_errors: u64,
    planner: String,
    plan_classes: BTreeMap<String, u64>,
}

enum Control {
    Idle { next_try: Instant },
    Held { token: u64, seq: u64, since: Instant },
}

/// Why the tower decided it no longer drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Loss {
    /// The vehicle left Remote (deadman, grant expiry, safety driver...).
    ModeLeft,
    /// The vehicle names another holder.
    HolderChanged,
    /// The vehicle has applied none of our commands sent this long ago.
    CommandsNotApplied,
}

impl Loss {
    fn as_str(self) -> &'static str {
        match self {
            Loss::ModeLeft => "vehicle left remote mode",
            Loss::HolderChanged => "another holder",
            Loss::CommandsNotApplied => "commands not applied (token no longer accepted)",
        }
    }
}

/// The overlay line of the video windows: what a remote driver needs at a glance.
fn overlay_text(s: &VehicleState, rtt: Option<Duration>, assist: Option<&AssistanceRequest>) -> String {
    let mut assist = assist_banner(assist).map(|b| format!("   {b}")).unwrap_or_default();
    if s.shield_active {
        assist.push_str("   SHIELD BRAKING");
    }
    format!(
        "{:.1} km/h  {}  rtt {}{assist}",
        s.speed_mps * 3.6,
        mode_name(s.mode),
        rtt.map(|d| format!("{:.0} ms", d.as_secs_f64() * 1e3))
            .unwrap_or_else(|| "timeout".into()),
    )
}

/// The line an operator must not miss while a vehicle asks for help:
/// `ASSISTANCE REQUESTED #3: stuck (no progress ...)`, or who took it.
fn assist_banner(r: Option<&AssistanceRequest>) -> Option<String> {
    let r = r?;
    let reason = assistance_reason_name(r.reason);
    match AssistanceStatus::try_from(r.status).unwrap_or_default() {
        AssistanceStatus::Open => Some(format!(
            "ASSISTANCE REQUESTED #{}: {reason} ({})",
            r.request_id, r.detail
        )),
        AssistanceStatus::Accepted => Some(format!(
            "ASSISTANCE #{} ({reason}) taken by {}",
            r.request_id, r.accepted_by
        )),
        _ => None,
    }
}

/// The clock exchange to echo from the newest state: (its vehicle clock, our
/// wall clock at its receipt); zeros before the first state.
fn echo(state: Option<&Received>) -> (f64, u64) {
    state.map_or((0.0, 0), |r| (r.state.clock_t_s, r.wall_ns))
}

/// Sends one grant request and waits for the reply.
#[allow(clippy::too_many_arguments)]
async fn grant_request(
    z: &zenoh::Session,
    vid: &str,
    tid: &str,
    action: Action,
    token: u64,
    resume_autonomy: bool,
    state: Option<&Received>,
    timeout: Duration,
) -> anyhow::Result<GrantReply> {
    let req = grant_msg(tid, action, token, resume_autonomy, state);
    ask_grant(z, vid, &req, timeout).await
}

/// A grant request stamped now, echoing the newest state's clock.
fn grant_msg(tid: &str, action: Action, token: u64, resume_autonomy: bool, state: Option<&Received>) -> GrantRequest {
    let (echo_clock_t_s, echo_received_ns) = echo(state);
    GrantRequest {
        header: Some(header(tid, wall_ns())),
        action: action as i32,
        grant_token: token,
        resume_autonomy,
        echo_clock_t_s,
        echo_received_ns,
        assistance_request_id: 0,
    }
}

/// Sends `req` and waits for the reply.
async fn ask_grant(z: &zenoh::Session, vid: &str, req: &GrantRequest, timeout: Duration) -> anyhow::Result<GrantReply> {
    let replies = z
        .get(keys::control_grant(vid).key)
        .payload(codec::encode(req))
        .encoding(session::encoding::<GrantRequest>())
        .timeout(timeout)
        .await
        .map_err(|e| anyhow!("grant query: {e}"))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|_| anyhow!("no grant reply within {} ms", timeout.as_millis()))?;
    match reply.result() {
        Ok(sample) => {
            let enc = session::encoding_str(sample.encoding());
            codec::decode::<GrantReply>(&sample.payload().to_bytes(), Some(&enc))
                .map_err(|e| anyhow!("grant reply: {e}"))
        }
        Err(e) => Err(anyhow!(
            "grant query error reply: {}",
            e.payload().try_to_string().unwrap_or_default()
        )),
    }
}

/// Stamps and publishes one drive command, counting it in `sent`.
async fn send_command(
    publisher: &zenoh::pubsub::Publisher<'_>,
    tid: &str,
    token: u64,
    seq: u64,
    input: DriverInput,
    state: Option<&Received>,
    sent: &std::sync::atomic::AtomicU64,
) {
    let (echo_clock_t_s, echo_received_ns) = echo(state);
    let cmd = DriveCommand {
        header: Some(header(tid, wall_ns())),
        grant_token: token,
        seq,
        steering_rad: input.steering_rad,
        accel_mps2: input.accel_mps2,
        gear: input.gear as i32,
        echo_clock_t_s,
        echo_received_ns,
    };
    if let Err(e) = session::put(publisher, &cmd).await {
        warn!(error = %e, "command publication failed");
    }
    sent.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
}

/// Queries the vehicle's status; returns it with the round-trip time.
async fn probe_status(z: &zenoh::Session, vid: &str, timeout: Duration) -> Option<(Status, Duration)> {
    let t0 = Instant::now();
    let replies = z.get(keys::status(vid).key).timeout(timeout).await.ok()?;
    let reply = replies.recv_async().await.ok()?;
    let rtt = t0.elapsed();
    let sample = reply.result().ok()?;
    let enc = session::encoding_str(sample.encoding());
    codec::decode::<Status>(&sample.payload().to_bytes(), Some(&enc))
        .ok()
        .map(|s| (s, rtt))
}

/// Runs the station until the duration, a quit request, release (with
/// `exit_after_release`) or Ctrl-C.
///
/// Stages: open the session (refusing a duplicate id), observe the
/// vehicles, discover the one to drive, start media, start the status
/// lines, run the command path, summarise.
pub async fn run(mut opts: StationOptions) -> anyhow::Result<StationSummary> {
    let cfg = opts.config.clone();
    let tid = cfg.station.id.clone();
    let start = Instant::now();
    let z = open_session(&cfg, &opts).await?;
    let _alive = z
        .liveliness()
        .declare_token(keys::tower_alive(&tid))
        .await
        .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let _observers = observe_vehicles(&z, &seen).await?;
    let mut summary = StationSummary {
        tower: tid.clone(),
        ..Default::default()
    };
    let vid = discover_vehicle(&seen, opts.vehicle.as_deref(), opts.duration_s, start).await?;
    summary.vehicle = vid.clone();
    summary.discovery_ms = start.elapsed().as_secs_f64() * 1000.0;
    info!(vehicle = %vid, after_ms = format!("{:.0}", summary.discovery_ms), "vehicle discovered");
    let discovered = Instant::now();
    wait_until_not_named_holder(
        &seen,
        &vid,
        &tid,
        Duration::from_millis(cfg.station.duplicate_id_wait_ms),
    )
    .await?;
    let _objects = observe_objects(&z, &vid, &seen).await?;
    let _points = observe_points(&z, &vid, &seen).await?;
    let bev_task = opts
        .bev_png
        .clone()
        .map(|out| tokio::spawn(keep_bev(out, vid.clone(), seen.clone())));
    let bev_window = open_bev_window(&cfg.bev, opts.headless, &seen, &vid);
    let sound = start_sound(&cfg.media, opts.headless, opts.record_dir.as_deref());
    let media = if cfg.media.enabled {
        let mopts = MediaClientOptions {
            config: cfg.media.clone(),
            vehicle: vid.clone(),
            tower: tid.clone(),
            headless: opts.headless,
            record_dir: opts.record_dir.clone(),
            sound: sound.clone(),
            report_dir: opts.media_report_dir.clone(),
            world: Some(world_source(&seen, &vid)),
        };
        Some(Arc::new(MediaClient::start(z.clone(), mopts).await?))
    } else {
        None
    };
    let _assist = observe_assistance(&z, &seen, media.clone(), sound.clone(), opts.line_end).await?;
    let rtt = Arc::new(Mutex::new(LatencyRecorder::default()));
    let sent = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let status = StatusLines {
        z: z.clone(),
        seen: seen.clone(),
        rtt: rtt.clone(),
        sent: sent.clone(),
        media: media.clone(),
        period: Duration::from_secs_f64(1.0 / cfg.station.status_hz),
        line_end: opts.line_end,
        tid: tid.clone(),
    };
    let status_task = tokio::spawn(status.run());

    let ctl = Controller {
        z: z.clone(),
        vid: vid.clone(),
        tid: tid.clone(),
        seen: seen.clone(),
        sent: sent.clone(),
        timeout: Duration::from_millis(cfg.station.grant_timeout_ms),
        retry: Duration::from_millis(cfg.station.grant_retry_ms),
        max_state_age: Duration::from_millis(cfg.station.max_state_age_ms),
        lost_after: Duration::from_millis(cfg.station.commands_lost_after_ms),
        command_period: Duration::from_secs_f64(1.0 / cfg.station.command_hz),
    };
    let opts_ctl = ControlOptions {
        input: opts.input.take(),
        acquire_after_s: opts.acquire_after_s,
        release_after_s: opts.release_after_s,
        resume_autonomy: opts.resume_autonomy,
        exit_after_release: opts.exit_after_release,
        duration_s: opts.duration_s.map(|d| (d - start.elapsed().as_secs_f64()).max(0.0)),
        send_without_grant: opts.send_without_grant,
        auto_reacquire: opts.auto_reacquire,
        discovered,
    };
    let outcome = run_controller(cfg.station.command_executor, ctl, opts_ctl).await?;
    summary.grants = outcome.grants;
    summary.refusals = outcome.refusals;
    summary.losses = outcome.losses;
    summary.paused_stale_state = outcome.paused;
    status_task.abort();
    for t in bev_task.into_iter().chain(bev_window) {
        t.abort();
        let _ = t.await;
    }
    if let Some(out) = &opts.bev_png {
        if write_bev(out, &vid, &seen) {
            summary.bev_written += 1;
        }
    }
    if let Some(m) = media {
        match Arc::try_unwrap(m) {
            Ok(m) => summary.media = Some(m.stop().await),
            Err(m) => summary.media = Some(m.report()),
        }
    }
    if let Some(s) = sound {
        s.finish(Duration::from_secs(2));
    }
    let r = lock(&rtt).clone();
    summary.rtt_p50_ms = r.quantile_ms(0.5);
    summary.rtt_p99_ms = r.quantile_ms(0.99);
    summary.rtt_max_ms = r.max_ms();
    summary.rtt_samples = r.count();
    summary.commands_sent = sent.load(std::sync::atomic::Ordering::Relaxed);
    {
        let g = lock(&seen);
        summary.state_decode_errors = g.decode_errors;
        summary.planner.clone_from(&g.planner);
        summary.plan_classes.clone_from(&g.plan_classes);
        summary.objects_received = g.objects_received;
        summary.objects_decode_errors = g.objects_decode_errors;
        summary.points_received = g.points_received;
        summary.points_decode_errors = g.points_decode_errors;
        summary.objects_oracle = g.objects_oracle;
        summary.bev_written += g.bev_written;
        summary.assistance.clone_from(&g.assist_seen);
        summary.assistance_decode_errors = g.assist_decode_errors;
    }
    z.close().await.ok();
    Ok(summary)
}

/// Stage 1: the Zenoh session, under an id no live tower has.
async fn open_session(cfg: &TowerConfig, opts: &StationOptions) -> anyhow::Result<zenoh::Session> {
    let zcfg = session::zenoh_config(&cfg.station.zenoh_config, &opts.listen, &opts.connect)?;
    info!(
        config = %cfg.station.zenoh_config.display(),
        connect = ?opts.connect,
        "opening the Zenoh session (waits for the reliable link to the vehicle)"
    );
    let z = zenoh::open(zcfg)
        .await
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    wait_for_unique_id(
        &z,
        &cfg.station.id,
        Duration::from_millis(cfg.station.duplicate_id_wait_ms),
    )
    .await?;
    Ok(z)
}

/// Stage 2: which vehicles are alive and their latest states, into `seen`.
/// Dropping the pair undeclares the subscribers.
async fn observe_vehicles(
    z: &zenoh::Session,
    seen: &Arc<Mutex<Seen>>,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, zenoh::pubsub::Subscriber<()>)> {
    let live = {
        let seen = seen.clone();
        z.liveliness()
            .declare_subscriber(keys::all_vehicles_alive())
            .history(true)
            .callback(move |s| {
                if let Some(vid) = keys::vehicle_id_from_alive(s.key_expr().as_str()) {
                    let up = s.kind() == SampleKind::Put;
                    lock(&seen).alive.insert(vid.to_owned(), up);
                }
            })
            .await
            .map_err(|e| anyhow!("declaring the liveliness subscriber: {e}"))?
    };
    let seen = seen.clone();
    let states = z
        .declare_subscriber(keys::all_states())
        .callback(move |s| {
            let enc = session::encoding_str(s.encoding());
            let mut g = lock(&seen);
            match codec::decode::<VehicleState>(&s.payload().to_bytes(), Some(&enc)) {
                Ok(st) => {
                    if let Some(vid) = keys::vehicle_id_from_key(s.key_expr().as_str()) {
                        if !st.plan_class.is_empty() && g.plan_classes.len() < 256 {
                            *g.plan_classes.entry(st.plan_class.clone()).or_insert(0) += 1;
                        }
                        g.planner.clone_from(&st.planner);
                        let r = Received {
                            state: st,
                            at: Instant::now(),
                            wall_ns: wall_ns(),
                        };
                        g.states.insert(vid.to_owned(), r);
                    }
                }
                Err(_) => g.decode_errors += 1,
            }
        })
        .await
        .map_err(|e| anyhow!("declaring the state subscriber: {e}"))?;
    Ok((live, states))
}

/// The driven vehicle's objects (`tandem/v/<vid>/objects`), latest kept.
async fn observe_objects(
    z: &zenoh::Session,
    vid: &str,
    seen: &Arc<Mutex<Seen>>,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let seen = seen.clone();
    z.declare_subscriber(keys::objects(vid).key)
        .callback(move |s| {
            let enc = session::encoding_str(s.encoding());
            let mut g = lock(&seen);
            match codec::decode::<TrackedObjects>(&s.payload().to_bytes(), Some(&enc)) {
                Ok(o) => {
                    g.objects_received += 1;
                    g.objects_oracle += o.oracle as u64;
                    g.objects = Some(o);
                }
                Err(_) => g.objects_decode_errors += 1,
            }
        })
        .await
        .map_err(|e| anyhow!("declaring the objects subscriber: {e}"))
}

/// The driven vehicle's obstacle returns (`tandem/v/<vid>/points`), latest
/// kept.
async fn observe_points(
    z: &zenoh::Session,
    vid: &str,
    seen: &Arc<Mutex<Seen>>,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let seen = seen.clone();
    z.declare_subscriber(keys::points(vid).key)
        .callback(move |s| {
            let enc = session::encoding_str(s.encoding());
            let mut g = lock(&seen);
            match codec::decode::<ObstaclePoints>(&s.payload().to_bytes(), Some(&enc)) {
                Ok(p) if p.dx_cm.len() == p.dy_cm.len() => {
                    g.points_received += 1;
                    g.points = Some(p);
                }
                // A pair count that does not match is malformed too.
                _ => g.points_decode_errors += 1,
            }
        })
        .await
        .map_err(|e| anyhow!("declaring the points subscriber: {e}"))
}

/// The operator's sound output (cabin audio and alerts): the default
/// sound device unless headless or `media.audio_output = "none"`, and
/// `cabin.wav` in the recording directory. One that fails to open is
/// logged; a failed sound device still leaves the recording.
fn start_sound(
    cfg: &crate::media::MediaConfig,
    headless: bool,
    record_dir: Option<&std::path::Path>,
) -> Option<Arc<AudioOut>> {
    let play = !headless && cfg.audio_output == crate::media::config::Display::Auto;
    let record = record_dir.map(|d| {
        if let Err(e) = std::fs::create_dir_all(d) {
            warn!(dir = %d.display(), error = %e, "creating the recording directory");
        }
        d.join("cabin.wav")
    });
    let started = AudioOut::start(play, record.as_deref(), cfg.alert).or_else(|e| {
        warn!(error = %e, "the sound device did not open: alerts and cabin audio are recorded only");
        AudioOut::start(false, record.as_deref(), cfg.alert)
    });
    match started {
        Ok(s) => s.map(Arc::new),
        Err(e) => {
            warn!(error = %e, "the operator's sound output");
            None
        }
    }
}

/// Every vehicle's assistance requests (`tandem/v/*/assist`): a new one is
/// said at once (a warning, a line with the terminal bell, the chime on
/// the operator's sound output, the video overlay's banner), and so is each
/// change of its status; the latest kept per vehicle.
async fn observe_assistance(
    z: &zenoh::Session,
    seen: &Arc<Mutex<Seen>>,
    media: Option<Arc<MediaClient>>,
    sound: Option<Arc<AudioOut>>,
    line_end: &'static str,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let seen = seen.clone();
    z.declare_subscriber(keys::all_assist())
        .callback(move |s| {
            let enc = session::encoding_str(s.encoding());
            let Some(vid) = keys::vehicle_id_from_key(s.key_expr().as_str()).map(str::to_owned) else {
                return;
            };
            let mut g = lock(&seen);
            let r = match codec::decode::<AssistanceRequest>(&s.payload().to_bytes(), Some(&enc)) {
                Ok(r) if r.request_id != 0 => r,
                _ => {
                    g.assist_decode_errors += 1;
                    return;
                }
            };
            let before = g
                .assist
                .get(&vid)
                .filter(|b| b.request_id == r.request_id)
                .map(|b| b.status);
            if before != Some(r.status) {
                announce(&mut g, &vid, &r, before.is_none(), line_end, sound.as_deref());
                if let (Some(m), Some(st)) = (&media, g.states.get(&vid)) {
                    m.set_overlay(overlay_text(&st.state, None, Some(&r)));
                }
            }
            g.assist.insert(vid, r);
        })
        .await
        .map_err(|e| anyhow!("declaring the assistance subscriber: {e}"))
}

/// Says a new request (with the chime on `sound`), or a change of its
/// status, and records it.
fn announce(
    g: &mut Seen,
    vid: &str,
    r: &AssistanceRequest,
    new: bool,
    line_end: &'static str,
    sound: Option<&AudioOut>,
) {
    use std::io::Write;
    let (reason, status) = (assistance_reason_name(r.reason), assistance_status_name(r.status));
    let open = r.status == AssistanceStatus::Open as i32;
    if new && g.assist_seen.len() < 1024 {
        let shown_after_ms = r
            .header
            .as_ref()
            .map_or(f64::NAN, |h| (wall_ns() as f64 - h.stamp_ns as f64) * 1e-6);
        g.assist_seen.push(AssistanceSeen {
            vehicle: vid.to_owned(),
            request_id: r.request_id,
            reason: reason.to_owned(),
            detail: r.detail.clone(),
            shown_after_ms,
            ..Default::default()
        });
    }
    if new && open {
        warn!(vehicle = vid, request = r.request_id, reason, detail = %r.detail, "ASSISTANCE REQUESTED");
        // The bell: an operator looking away hears it (headless too).
        print!(
            "\x07[{vid}] ASSISTANCE REQUESTED #{}: {reason} ({}){line_end}",
            r.request_id, r.detail
        );
        let _ = std::io::stdout().flush();
        if let Some(Err(e)) = sound.map(|out| out.alert(Alert::AssistanceRequested)) {
            warn!(error = %e, "the assistance alert did not sound");
        }
    } else {
        info!(vehicle = vid, request = r.request_id, status, accepted_by = %r.accepted_by, "assistance request");
        if r.status == AssistanceStatus::Accepted as i32 {
            print!(
                "[{vid}] assistance #{} taken by {}{line_end}",
                r.request_id, r.accepted_by
            );
            let _ = std::io::stdout().flush();
        }
    }
    if let Some(rec) = g
        .assist_seen
        .iter_mut()
        .rev()
        .find(|a| a.vehicle == vid && a.request_id == r.request_id)
    {
        rec.status = status.to_owned();
        rec.accepted_by.clone_from(&r.accepted_by);
    }
}

/// The live bird's-eye view window, when wanted and it opens (a failure is
/// logged: the station drives on without it).
fn open_bev_window(
    cfg: &crate::config::BevConfig,
    headless: bool,
    seen: &Arc<Mutex<Seen>>,
    vid: &str,
) -> Option<tokio::task::JoinHandle<()>> {
    use crate::bev_window::{self, BevWindow};
    if !bev_window::wanted(cfg, headless) {
        return None;
    }
    let window = match BevWindow::open() {
        Ok(w) => w,
        Err(e) => {
            warn!(error = %e, "the bird's-eye view window did not open");
            return None;
        }
    };
    info!(hz = cfg.window_hz, "bird's-eye view window open");
    let (seen, vid) = (seen.clone(), vid.to_owned());
    let view: bev_window::ViewSource = Arc::new(move || bev_view(&seen, &vid));
    Some(tokio::spawn(bev_window::run(window, cfg.window_hz, view)))
}

/// The latest state and objects of `vid`, for the camera windows.
fn world_source(seen: &Arc<Mutex<Seen>>, vid: &str) -> crate::media::camera_overlay::WorldSource {
    let (seen, vid) = (seen.clone(), vid.to_owned());
    crate::media::camera_overlay::WorldSource(Arc::new(move || {
        let g = lock(&seen);
        Some((g.states.get(&vid)?.state.clone(), g.objects.clone()?))
    }))
}

/// Writes the bird's-eye view of `vid`'s latest objects to `out`; whether
/// one was written (nothing received yet, or the write failed: logged).
fn write_bev(out: &std::path::Path, vid: &str, seen: &Mutex<Seen>) -> bool {
    let Some((state, objects, points)) = bev_view(seen, vid) else {
        return false;
    };
    match crate::bev::write_png(out, state.as_ref(), &objects, points.as_ref()) {
        Ok(()) => true,
        Err(e) => {
            warn!(error = %e, "writing the bird's-eye view");
            false
        }
    }
}

/// What the bird's-eye view of `vid` draws: its latest state, objects and
/// points (`None` before the first objects message). The PNG and the live
/// window both take it from here.
fn bev_view(seen: &Mutex<Seen>, vid: &str) -> Option<(Option<VehicleState>, TrackedObjects, Option<ObstaclePoints>)> {
    let g = lock(seen);
    let objects = g.objects.clone()?;
    Some((g.states.get(vid).map(|r| r.state.clone()), objects, g.points.clone()))
}

/// Rewrites the bird's-eye view every second.
async fn keep_bev(out: std::path::PathBuf, vid: String, seen: Arc<Mutex<Seen>>) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tick.tick().await;
        let (o, v, s) = (out.clone(), vid.clone(), seen.clone());
        // Drawing takes tens of ms: off the async workers.
        let wrote = tokio::task::spawn_blocking(move || write_bev(&o, &v, &s))
            .await
            .unwrap_or(false);
        if wrote {
            lock(&seen).bev_written += 1;
        }
    }
}

/// Stage 3: the vehicle to drive: `wanted`, or the first one alive; an
/// error when none is by `duration_s` after `start`.
async fn discover_vehicle(
    seen: &Mutex<Seen>,
    wanted: Option<&str>,
    duration_s: Option<f64>,
    start: Instant,
) -> anyhow::Result<String> {
    loop {
        let found = {
            let g = lock(seen);
            match wanted {
                Some(v) => g.alive.get(v).copied().unwrap_or(false).then(|| v.to_owned()),
                None => g.alive.iter().find(|(_, up)| **up).map(|(v, _)| v.clone()),
            }
        };
        if let Some(v) = found {
            return Ok(v);
        }
        if duration_s.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
            return Err(anyhow!(
                "no vehicle discovered within {:?} s",
                duration_s.unwrap_or_default()
            ));
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// Stage 5: the status lines and round-trip probes, on their own task.
struct StatusLines {
    z: zenoh::Session,
    seen: Arc<Mutex<Seen>>,
    rtt: Arc<Mutex<LatencyRecorder>>,
    sent: Arc<std::sync::atomic::AtomicU64>,
    media: Option<Arc<MediaClient>>,
    period: Duration,
    line_end: &'static str,
    tid: String,
}

impl StatusLines {
    async fn run(self) {
        let mut tick = tokio::time::interval(self.period);
        loop {
            tick.tick().await;
            let vids: Vec<String> = lock(&self.seen)
                .alive
                .iter()
                .filter(|(_, up)| **up)
                .map(|(v, _)| v.clone())
                .collect();
            for v in vids {
                let probe = probe_status(&self.z, &v, Duration::from_millis(500)).await;
                if let Some((_, d)) = &probe {
                    lock(&self.rtt).record_s(d.as_secs_f64());
                    if let Some(m) = &self.media {
                        m.set_rtt(*d);
                    }
                }
                if let Some(m) = &self.media {
                    let g = lock(&self.seen);
                    if let Some(r) = g.states.get(&v) {
                        m.set_overlay(overlay_text(
                            &r.state,
                            probe.as_ref().map(|(_, d)| *d),
                            g.assist.get(&v),
                        ));
                    }
                }
                let line = self.line(&v, probe.as_ref().map(|(_, d)| *d));
                print!("{line}{}", self.line_end);
                if self.line_end != "\n" {
                    use std::io::Write;
                    let _ = std::io::stdout().flush();
                }
            }
        }
    }

    /// One vehicle's status line.
    fn line(&self, v: &str, rtt: Option<Duration>) -> String {
        let tid = &self.tid;
        let g = lock(&self.seen);
        match g.states.get(v) {
            Some(Received { state: s, at, .. }) => {
                let p = s.pose.unwrap_or_default();
                let mut assist = assist_banner(g.assist.get(v))
                    .map(|b| format!("  {b}"))
                    .unwrap_or_default();
                if s.shield_active {
                    assist.push_str(&format!("  SHIELD BRAKING ({} so far)", s.shield_interventions));
                }
                format!(
                    "[{tid}] {v}: {:<10} {:5.2} m/s  x {:7.2} y {:7.2}  plan {}{} {}  rtt {}  grant {}  progress {:.0}/{:.0} m  sent {}  (state {} ms old){assist}",
                    mode_name(s.mode),
                    s.speed_mps,
                    p.x_m,
                    p.y_m,
                    if s.planner.is_empty() { "-" } else { &s.planner },
                    if s.planner_ok { "" } else { " (PLANNER STALE)" },
                    if s.plan_class.is_empty() { "-" } else { &s.plan_class },
                    rtt.map(|d| format!("{:.2} ms", d.as_secs_f64() * 1e3)).unwrap_or_else(|| "timeout".into()),
                    if s.grant_holder.is_empty() { "-" } else { &s.grant_holder },
                    s.route_progress_m,
                    s.route_length_m,
                    self.sent.load(std::sync::atomic::Ordering::Relaxed),
                    at.elapsed().as_millis()
                )
            }
            None => format!("[{tid}] {v}: alive, no state yet"),
        }
    }
}

/// Stage 6: the command path, on its own thread and runtime (or, for
/// measurement, on the shared one).
async fn run_controller(
    executor: CommandExecutor,
    ctl: Controller,
    opts: ControlOptions,
) -> anyhow::Result<ControlOutcome> {
    match executor {
        CommandExecutor::OwnThread => {
            let (done_tx, done_rx) = tokio::sync::oneshot::channel();
            let thread = std::thread::Builder::new()
                .name("tower-control".into())
                .spawn(move || {
                    let out = tokio::runtime::Builder::new_current_thread()
                        .enable_all()
                        .build()
                        .map_err(anyhow::Error::from)
                        .and_then(|rt| rt.block_on(ctl.run(opts)));
                    let _ = done_tx.send(out);
                })?;
            let outcome = done_rx.await.map_err(|_| anyhow!("the control thread panicked"))??;
            let _ = thread.join();
            Ok(outcome)
        }
        CommandExecutor::Shared => {
            warn!("station.command_executor = shared: the command loop shares the media runtime (measurement only)");
            tokio::spawn(ctl.run(opts))
                .await
                .map_err(|_| anyhow!("the control task panicked"))?
        }
    }
}

/// Refuses to run a second tower under an id that is already alive. A
/// tower killed less than a Zenoh lease ago still looks alive: wait up to
/// `wait` for its token to go before giving up.
async fn wait_for_unique_id(z: &zenoh::Session, tid: &str, wait: Duration) -> anyhow::Result<()> {
    let key = keys::tower_alive(tid);
    let deadline = Instant::now() + wait;
    let mut told = false;
    loop {
        let replies = z
            .liveliness()
            .get(&key)
            .timeout(Duration::from_millis(300))
            .await
            .map_err(|e| anyhow!("liveliness query: {e}"))?;
        let mut alive = false;
        while let Ok(r) = replies.recv_async().await {
            alive |= r.result().is_ok();
        }
        if !alive {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(anyhow!(
                "another tower with id {tid:?} is alive on this key space: give this station its own id (--id)"
            ));
        }
        if !told {
            warn!(
                tower = tid,
                "another tower with this id is alive; waiting for it to leave"
            );
            told = true;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Whether tower `tid` lost control, judged on a state received more than
/// a settling time after the grant (`since`), and on the sequence numbers
/// it sent (`sent_log`, oldest first): the newest command sent `lost_after`
/// before the state arrived should have been applied by then.
fn loss(
    tid: &str,
    lost_after: Duration,
    r: &Received,
    since: Instant,
    sent_log: &std::collections::VecDeque<(Instant, u64)>,
) -> Option<Loss> {
    if r.at <= since + Duration::from_millis(300) {
        return None;
    }
    if r.state.mode != Mode::Remote as i32 {
        return Some(Loss::ModeLeft);
    }
    if r.state.grant_holder != tid {
        return Some(Loss::HolderChanged);
    }
    let due = sent_log
        .iter()
        .rev()
        .find(|(t, _)| *t + lost_after <= r.at)
        .map(|(_, seq)| *seq);
    match due {
        Some(seq) if r.state.last_cmd_seq < seq => Some(Loss::CommandsNotApplied),
        _ => None,
    }
}

/// Refuses to run while the vehicle names this tower's id as its grant
/// holder: another station with our id drives it (the liveliness check above
/// cannot see a peer that only the vehicle links to). A predecessor killed
/// a moment ago holds the grant until it lapses: wait up to `wait` for that.
async fn wait_until_not_named_holder(seen: &Mutex<Seen>, vid: &str, tid: &str, wait: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + wait;
    // The first state after discovery, at most a second away.
    let first = Instant::now() + Duration::from_secs(1);
    let mut told = false;
    loop {
        let holder = lock(seen).states.get(vid).map(|r| r.state.grant_holder.clone());
        match holder {
            Some(h) if h == tid => {
                if Instant::now() >= deadline {
                    return Err(anyhow!(
                        "another tower with id {tid:?} holds the grant of {vid}: give this station its own id (--id)"
                    ));
                }
                if !told {
                    warn!(
                        tower = tid,
                        vehicle = vid,
                        "the vehicle names this id as its grant holder; waiting for that grant to end"
                    );
                    told = true;
                }
            }
            Some(_) => return Ok(()),
            None if Instant::now() >= first => return Ok(()),
            None => {}
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// What the command path needs from the station.
struct Controller {
    z: zenoh::Session,
    vid: String,
    tid: String,
    seen: Arc<Mutex<Seen>>,
    sent: Arc<std::sync::atomic::AtomicU64>,
    timeout: Duration,
    retry: Duration,
    max_state_age: Duration,
    lost_after: Duration,
    command_period: Duration,
}

/// The driving options, moved onto the control thread.
struct ControlOptions {
    input: Option<Box<dyn InputSource>>,
    acquire_after_s: Option<f64>,
    release_after_s: Option<f64>,
    resume_autonomy: bool,
    exit_after_release: bool,
    duration_s: Option<f64>,
    send_without_grant: bool,
    auto_reacquire: bool,
    discovered: Instant,
}

/// What the command path did.
#[derive(Default)]
struct ControlOutcome {
    grants: u64,
    refusals: BTreeMap<String, u64>,
    losses: BTreeMap<String, u64>,
    paused: u64,
}

impl Controller {
    async fn run(self, mut opts: ControlOptions) -> anyhow::Result<ControlOutcome> {
        let (vid, tid) = (self.vid.clone(), self.tid.clone());
        let cmd_pub = session::declare_publisher(&self.z, &keys::control_cmd(&vid))
            .await
            .map_err(|e| anyhow!("declaring the command publisher: {e}"))?;
        let start = Instant::now();
        let mut out = ControlOutcome::default();
        let mut control = Control::Idle {
            next_try: Instant::now(),
        };
        let mut want_control = false;
        // Token of the grant we hold or last held: the proof a re-acquire needs.
        let mut last_token = 0u64;
        let mut sent_log = std::collections::VecDeque::new();
        let mut paused = false;
        let mut unauth_seq = 0u64;
        // The assistance request an acquire answers (0: none).
        let mut answering = 0u64;
        // Stop and hold answering a request: release to hold once granted.
        let mut hold_after_grant = false;
        let mut pending_hold: Option<()> = None;
        // A refused release is asked again no sooner than this.
        let mut next_release = Instant::now();
        let mut tick = tokio::time::interval(self.command_period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        // One stream for the whole loop: a Ctrl-C that arrives while a grant
        // request is awaited is kept for the next select (a fresh
        // `ctrl_c()` per iteration would miss it and the station hang on).
        let mut interrupt = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = interrupt.recv() => { info!("interrupted"); break; }
            }
            if opts.duration_s.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
                break;
            }
            let (state, assist) = {
                let g = lock(&self.seen);
                (g.states.get(&vid).cloned(), g.assist.get(&vid).cloned())
            };
            let open_id = assist
                .as_ref()
                .filter(|r| r.status == AssistanceStatus::Open as i32)
                .map(|r| r.request_id);
            let mut quit = false;
            // Some(resume autonomy?) when the operator asks to give control back.
            let mut release = pending_hold.take().map(|_| false);
            if let Some(input) = opts.input.as_mut() {
                if let Some(r) = &assist {
                    input.assistance(r);
                }
                for r in input.requests() {
                    let held = matches!(control, Control::Held { .. });
                    match r {
                        OperatorRequest::Acquire => (want_control, answering) = (true, 0),
                        OperatorRequest::AcceptAssistance | OperatorRequest::StopAndHold if !held => match open_id {
                            Some(id) => {
                                (want_control, answering) = (true, id);
                                hold_after_grant = r == OperatorRequest::StopAndHold;
                            }
                            None => info!(vehicle = %vid, "no open assistance request to answer"),
                        },
                        OperatorRequest::AcceptAssistance => {}
                        OperatorRequest::StopAndHold => release = Some(false),
                        OperatorRequest::ReleaseToAutonomy => release = Some(true),
                        OperatorRequest::Quit => quit = true,
                    }
                }
            }
            if quit {
                break;
            }
            if opts
                .acquire_after_s
                .is_some_and(|a| opts.discovered.elapsed().as_secs_f64() >= a)
                && matches!(control, Control::Idle { .. })
            {
                want_control = true;
            }

            if opts.send_without_grant {
                if let Some(input) = opts.input.as_mut() {
                    unauth_seq += 1;
                    let i = input.sample(
                        opts.discovered.elapsed().as_secs_f64(),
                        state.as_ref().map(|r| &r.state),
                    );
                    send_command(&cmd_pub, &tid, 0, unauth_seq, i, state.as_ref(), &self.sent).await;
                }
                continue;
            }

            match &mut control {
                Control::Idle { next_try } => {
                    if want_control && Instant::now() >= *next_try && opts.input.is_some() {
                        let mut req = grant_msg(&tid, Action::Acquire, last_token, false, state.as_ref());
                        req.assistance_request_id = answering;
                        match ask_grant(&self.z, &vid, &req, self.timeout).await {
                            Ok(r) if r.granted => {
                                info!(vehicle = %vid, assistance_request = answering, "control granted");
                                out.grants += 1;
                                last_token = r.grant_token;
                                sent_log.clear();
                                control = Control::Held {
                                    token: r.grant_token,
                                    seq: 0,
                                    since: Instant::now(),
                                };
                                if let Some(input) = opts.input.as_mut() {
                                    input.control_changed(true);
                                }
                                if std::mem::take(&mut hold_after_grant) {
                                    pending_hold = Some(());
                                }
                                answering = 0;
                            }
                            Ok(r) => {
                                warn!(vehicle = %vid, reason = %r.reason, holder = %r.holder, "control refused");
                                *out.refusals.entry(r.reason.clone()).or_insert(0) += 1;
                                *next_try = Instant::now() + self.retry;
                                if answering != 0 && (!r.holder.is_empty() || r.reason.contains("no longer open")) {
                                    // Another tower took it, or it cleared: nothing to answer.
                                    info!(vehicle = %vid, request = answering, holder = %r.holder, "assistance request not ours to answer");
                                    (want_control, answering, hold_after_grant) = (false, 0, false);
                                }
                            }
                            Err(e) => {
                                warn!(vehicle = %vid, error = %e, "grant request failed");
                                *out.refusals.entry("no_reply".into()).or_insert(0) += 1;
                                *next_try = Instant::now() + self.retry;
                            }
                        }
                    }
                }
                Control::Held { token, seq, since } => {
                    let held_s = since.elapsed().as_secs_f64();
                    let timed = opts.release_after_s.is_some_and(|r| held_s >= r) && Instant::now() >= next_release;
                    let release = release.or(timed.then_some(opts.resume_autonomy));
                    if let Some(resume) = release {
                        let r = grant_request(
                            &self.z,
                            &vid,
                            &tid,
                            Action::Release,
                            *token,
                            resume,
                            state.as_ref(),
                            self.timeout,
                        )
                        .await;
                        match r {
                            Ok(r) if !r.reason.is_empty() => {
                                // The vehicle keeps us in control (off the
                                // route, no plan...): drive on, ask again later.
                                warn!(vehicle = %vid, reason = %r.reason, "release refused: still driving");
                                *out.refusals.entry(format!("release: {}", r.reason)).or_insert(0) += 1;
                                next_release = Instant::now() + self.retry;
                                if let Some(input) = opts.input.as_mut() {
                                    input.release_refused(&r.reason);
                                }
                            }
                            other => {
                                match other {
                                    Ok(r) => info!(vehicle = %vid, mode = mode_name(r.mode), "control released"),
                                    Err(e) => warn!(vehicle = %vid, error = %e, "release failed"),
                                }
                                want_control = false;
                                if let Some(input) = opts.input.as_mut() {
                                    input.control_changed(false);
                                }
                                if opts.exit_after_release {
                                    break;
                                }
                                control = Control::Idle {
                                    next_try: Instant::now(),
                                };
                                continue;
                            }
                        }
                    }
                    if let Some(loss) = state
                        .as_ref()
                        .and_then(|r| loss(&tid, self.lost_after, r, *since, &sent_log))
                    {
                        let s = &state.as_ref().expect("checked").state;
                        warn!(
                            vehicle = %vid,
                            cause = loss.as_str(),
                            mode = mode_name(s.mode),
                            holder = %s.grant_holder,
                            "CONTROL LOST: no longer sending commands"
                        );
                        *out.losses.entry(loss.as_str().into()).or_insert(0) += 1;
                        want_control = opts.auto_reacquire;
                        if let Some(input) = opts.input.as_mut() {
                            input.control_changed(false);
                        }
                        control = Control::Idle {
                            next_try: Instant::now(),
                        };
                        continue;
                    }
                    // A dead downlink: the operator drives blind. Stop sending
                    // (the vehicle's deadman takes over) until state returns.
                    let stale = state.as_ref().is_none_or(|r| r.at.elapsed() > self.max_state_age);
                    if stale != paused {
                        paused = stale;
                        if stale {
                            out.paused += 1;
                            warn!(
                                vehicle = %vid,
                                max_state_age_ms = self.max_state_age.as_millis() as u64,
                                "VEHICLE STATE STALE: not sending commands"
                            );
                        } else {
                            info!(vehicle = %vid, "vehicle state fresh again: sending");
                        }
                    }
                    if stale {
                        continue;
                    }
                    let Some(input) = opts.input.as_mut() else {
                        continue;
                    };
                    let i = input.sample(held_s, state.as_ref().map(|r| &r.state));
                    *seq += 1;
                    send_command(&cmd_pub, &tid, *token, *seq, i, state.as_ref(), &self.sent).await;
                    sent_log.push_back((Instant::now(), *seq));
                    while sent_log.len() > 512 {
                        sent_log.pop_front();
                    }
                    if input.finished(held_s) {
                        opts.release_after_s = Some(0.0);
                    }
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    fn received(at: Instant, mode: Mode, holder: &str, last_cmd_seq: u64) -> Received {
        Received {
            state: VehicleState {
                mode: mode as i32,
                grant_holder: holder.into(),
                last_cmd_seq,
                ..Default::default()
            },
            at,
            wall_ns: 1,
        }
    }

    #[test]
    fn loss_is_seen_from_mode_holder_and_unapplied_commands() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let after = Duration::from_millis(500);
        let log: VecDeque<(Instant, u64)> = (0..50).map(|i| (ms(400 + 20 * i), i + 1)).collect();
        let r = |at, mode, holder: &str, seq| received(at, mode, holder, seq);
        // Settling: states right after the grant may predate it.
        assert_eq!(loss("rct", after, &r(ms(200), Mode::Autonomous, "", 0), t0, &log), None);
        assert_eq!(
            loss("rct", after, &r(ms(400), Mode::SafeStop, "rct", 0), t0, &log),
            Some(Loss::ModeLeft)
        );
        assert_eq!(
            loss("rct", after, &r(ms(400), Mode::Remote, "other", 0), t0, &log),
            Some(Loss::HolderChanged)
        );
        // At 1200 ms the command sent at 700 ms (seq 16) is due.
        assert_eq!(
            loss("rct", after, &r(ms(1200), Mode::Remote, "rct", 40), t0, &log),
            None
        );
        assert_eq!(
            loss("rct", after, &r(ms(1200), Mode::Remote, "rct", 16), t0, &log),
            None
        );
        assert_eq!(
            loss("rct", after, &r(ms(1200), Mode::Remote, "rct", 15), t0, &log),
            Some(Loss::CommandsNotApplied),
            "the token is no longer accepted"
        );
    }
}
