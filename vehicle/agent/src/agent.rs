//! Runtime wiring of the vehicle agent: Zenoh session, liveliness, the
//! command subscriber and grant/status queryables (decoded in Zenoh's
//! callbacks and handed to the [`VehicleCore`] at once), and the physics
//! loop that steps the core and publishes state and diagnostics.
use crate::autonomy::{ego_geometry, make_planner, Autonomy};
use crate::config::Backend;
use crate::config::VehicleConfig;
use crate::core::VehicleCore;
use crate::dbw::bus::CanBus;
use crate::dbw::can_vehicle::CanVehicle;
use crate::dbw::dbc::Database;
use crate::dbw::driver::MoveboxDriver;
use crate::dbw::sim_link::SimDbwLink;
use crate::dbw::CanFrame;
use crate::media::{
    self,
    scene::{Scene, SceneFeed},
};
use crate::plan_loop::PlanLoop;
use crate::planning::Reference;
use crate::sim::sensors::camera::{GroundRaster, GroundRasterParams};
use crate::teleop::TokenBucket;
use crate::world::{World, WorldOptions};
use anyhow::Context;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tandem_common::codec::{self, header};
use tandem_common::msg::{
    mode_name, AssistanceRequest, Diagnostics, DriveCommand, GrantReply, GrantRequest, Mode, ObstaclePoints, PlanSet,
    TrackedObjects, VehicleState,
};
use tandem_common::sync::lock;
use tandem_common::{keys, session, time::wall_ns};
use tracing::{debug, info, warn};
use zenoh::Wait;

/// How the agent is started.
#[derive(Debug, Clone)]
pub struct AgentOptions {
    /// Loaded configuration.
    pub config: VehicleConfig,
    /// Zenoh listen endpoints replacing the JSON5 file's.
    pub listen: Vec<String>,
    /// Zenoh connect endpoints replacing the JSON5 file's.
    pub connect: Vec<String>,
    /// Stop once the goal is reached.
    pub exit_at_goal: bool,
    /// Stop after this long.
    pub duration_s: Option<f64>,
    /// Seed of the grant tokens (default: from the OS).
    pub seed: Option<u64>,
    /// Scenario choice and simulation seed.
    pub world: WorldOptions,
    /// The localization map (a PCD) for `ego = "ndt-ekf"`; `None`: a
    /// mapping drive of the scenario at start.
    pub map: Option<std::path::PathBuf>,
}

/// What the run did, printed at exit.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// Vehicle id.
    pub vehicle: String,
    /// Scenario run.
    pub scenario: String,
    /// Simulation seed.
    pub sim_seed: u64,
    /// Contacts between the ego and any object.
    pub collisions: Vec<crate::sim::collision::CollisionEvent>,
    /// Minimum distance from the ego footprint to each object class, m.
    pub min_distance_m: std::collections::BTreeMap<String, f64>,
    /// Every SafeStop: reason, last command, entry and standstill times (vehicle clock).
    pub safe_stops: Vec<crate::core::SafeStopRecord>,
    /// Drive-by-wire counters and the box's last mode and faults (empty when off).
    pub dbw: std::collections::BTreeMap<String, u64>,
    /// Wall time the agent ran, s.
    pub duration_s: f64,
    /// Distance driven, m.
    pub distance_m: f64,
    /// Route progress at the end, m.
    pub progress_m: f64,
    /// Route length, m.
    pub route_length_m: f64,
    /// Whether the goal was reached.
    pub goal_reached: bool,
    /// Mode changes as `t_s from -> to (reason)`.
    pub mode_changes: Vec<String>,
    /// Remote commands applied.
    pub commands_applied: u64,
    /// Remote commands rejected, by reason (non-zero only).
    pub commands_rejected: std::collections::BTreeMap<String, u64>,
    /// Undecodable samples by key and reason.
    pub decode_errors: std::collections::BTreeMap<String, u64>,
    /// Command latency (tower send → actuator), ms.
    pub command_latency_p50_ms: f64,
    /// 99th percentile, ms.
    pub command_latency_p99_ms: f64,
    /// Maximum, ms.
    pub command_latency_max_ms: f64,
    /// Physics cycles that started more than half a period late.
    pub deadline_misses: u64,
    /// What the autonomy was fed (`[autonomy]`, oracles named).
    pub inputs: String,
    /// The perception thread's counters (absent when the objects are not
    /// perceived).
    pub perception: Option<PerceptionSummary>,
    /// The localizer's counts, time per scan and, on the simulated world,
    /// the estimate's errors against its ego (`ego = "ndt-ekf"`; refreshed
    /// once a second, so the last second may be missing).
    pub localization: Option<crate::localize::LocalizationReport>,
    /// Gaps between consecutive applied commands, at the sender and at arrival.
    pub command_gaps: crate::core::CommandGaps,
    /// Commands and grant requests dropped at the rate bounds.
    pub rate_limited: u64,
    /// What the shield did with the remote commands (absent when off).
    pub shield: Option<crate::core::ShieldReport>,
    /// Every assistance request: reason, when raised, accepted (by whom),
    /// first remote command, closed (how), autonomy moving again (vehicle clock).
    pub assistance: Vec<crate::assist::AssistanceRecord>,
    /// Media sessions offered to towers.
    pub media_sessions: u64,
    /// Media signalling samples rejected, by reason.
    pub media_rejected: std::collections::BTreeMap<String, u64>,
    /// Keyframe requests from the towers (a loss NACK did not repair).
    pub media_keyframe_requests: u64,
    /// Keyframes those requests forced.
    pub media_keyframes_forced: u64,
}

/// What the perception thread did over the run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PerceptionSummary {
    /// Scans perceived.
    pub scans: u64,
    /// Scans dropped because a newer one was waiting.
    pub scans_dropped: u64,
    /// Wall time of each LiDAR stage (deskew → track, and the whole scan):
    /// p50, p99, max and share, ms.
    pub stages: Vec<crate::perceiver::StageTime>,
    /// Confirmed tracks at the end.
    pub objects_at_end: usize,
}

type Shared = Arc<Mutex<VehicleCore>>;

/// The synthetic cameras see the world at this rate (their frame rate).
const SCENE_HZ: f64 = 30.0;

/// Runs the agent until the goal (with `exit_at_goal`), the duration, or a
/// termination signal. Stages: load the world, build the core (planner,
/// vehicle backend), open the session, serve control, start media, declare
/// the publishers, run the control loop, summarise.
pub async fn run(opts: AgentOptions) -> anyhow::Result<RunSummary> {
    let cfg = &opts.config;
    let vid = cfg.agent.id.clone();
    let world = load_world(cfg, &opts.world)?;
    let raster = match cfg.media.enabled {
        true => Some(Arc::new(
            GroundRaster::from_map(&world.map, &GroundRasterParams::default())
                .context("building the synthetic cameras' ground raster")?,
        )),
        false => None,
    };
    let (scenario_name, sim_seed) = (world.scenario.name.clone(), world.seed);
    // The same world, seed and scenery as the one driven.
    let mapped = WorldOptions {
        seed: Some(world.seed),
        ..opts.world.clone()
    };
    let mut priors = crate::localize::priors(cfg, &mapped, opts.map.as_deref()).context("the point-cloud map")?;
    priors.localization = priors.localization.map(|l| l.without_baseline());
    let (vehicle_core, external_bus) = build_core(cfg, world, priors, opts.seed.unwrap_or_else(rand::random))?;
    let core: Shared = Arc::new(Mutex::new(vehicle_core));
    let clock = Instant::now();

    let zcfg = session::zenoh_config(&cfg.agent.zenoh_config, &opts.listen, &opts.connect)?;
    let z = zenoh::open(zcfg)
        .await
        .map_err(|e| anyhow::anyhow!("opening the Zenoh session: {e}"))?;
    let _alive = z
        .liveliness()
        .declare_token(keys::vehicle_alive(&vid))
        .await
        .map_err(|e| anyhow::anyhow!("declaring liveliness: {e}"))?;
    let control = ControlEndpoints::serve(&z, &core, cfg, clock).await?;
    let scene = SceneFeed::shared();
    let media = if cfg.media.enabled {
        Some(media::service::spawn(z.clone(), &vid, cfg.media.clone(), raster, scene.clone()).await?)
    } else {
        None
    };
    let publishers = Publishers::declare(&z, &vid).await?;
    info!(vehicle = %vid, "vehicle agent running");

    let mut io = LoopIo {
        core: &core,
        control: &control,
        publishers: &publishers,
        external_bus,
        scene: &scene,
        clock,
    };
    control_loop(&mut io, cfg, &opts).await?;
    drop(control);
    let mut summary = summarise(&lock(&core), &vid, clock.elapsed().as_secs_f64());
    if let Some(m) = media {
        let c = m.counters();
        summary.media_sessions = c.sessions;
        summary.media_rejected = c.rejected;
        summary.media_keyframe_requests = c.keyframe_requests;
        summary.media_keyframes_forced = c.keyframes_forced;
    }
    summary.scenario = scenario_name;
    summary.sim_seed = sim_seed;
    z.close().await.ok();
    Ok(summary)
}

/// Stage 1: the simulated world of the scenario.
fn load_world(cfg: &VehicleConfig, opts: &WorldOptions) -> anyhow::Result<World> {
    let world = World::load(&cfg.world, cfg.sim, opts).context("loading the simulated world")?;
    info!(
        scenario = %world.scenario.name,
        map = %world.scenario.map.display(),
        lanelets = world.map.lanelets.len(),
        route = ?world.sim.route(),
        length_m = format!("{:.1}", world.sim.path_to_goal().length()),
        objects = world.sim.objects().len(),
        sim_seed = world.seed,
        "simulated world loaded"
    );
    Ok(world)
}

/// Stage 2: the core over the world, with its planner, its autonomy inputs
/// and its vehicle backend; the external CAN bus the simulated chain mirrors
/// to, if any.
fn build_core(
    cfg: &VehicleConfig,
    world: World,
    priors: crate::localize::MapPriors,
    grant_seed: u64,
) -> anyhow::Result<(VehicleCore, Option<Box<dyn CanBus>>)> {
    let map_name = world
        .scenario
        .map
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut params = cfg.core;
    params.autonomy.speed_mps = world.scenario.reference_speed_mps;
    let speed = world.scenario.reference_speed_mps;
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let goal_s = world.sim.goal_s_m();
    info!(inputs = %cfg.autonomy.describe(), "autonomy inputs");
    // Perception (and the simulated LiDAR's ray casting) runs on a thread of
    // its own: tens of ms a scan would miss the 100 Hz loop's deadlines.
    let mut core = VehicleCore::new(&cfg.agent.id, &map_name, params, world.sim, grant_seed)
        .with_threaded_inputs(
            cfg.autonomy,
            crate::inputs::FeedParams::of(cfg).with_static_map(priors.static_map),
            priors.localization,
        )
        .context("[autonomy] in the vehicle configuration")?;
    // The planner runs on its own thread (it takes up to tens of ms; the
    // physics and control loop must not wait for it).
    let kind = cfg.planning.planner;
    let workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    if cfg.remote.shield == crate::config::ShieldMode::On {
        let shield = crate::planning::shield::Shield::new(cfg.remote.shield_rollout, ego_geometry(&cfg.sim.ego));
        core = core.with_shield(shield, cfg.planning.prediction);
        info!(
            horizon_s = cfg.remote.shield_rollout.horizon_s,
            "shared control: the shield filters remote commands"
        );
    } else {
        warn!("shared control off: remote commands are applied as validated ([remote] shield = \"off\")");
    }
    if let Some(planner) = make_planner(kind, &cfg.planning, ego_geometry(&cfg.sim.ego), workers) {
        let autonomy = Autonomy::new(cfg.planning, reference, speed, Some(goal_s));
        let plan_loop = PlanLoop::threaded(autonomy, planner).context("starting the planner thread")?;
        core = core.with_planner(plan_loop, kind.name());
        info!(planner = kind.name(), workers, "motion planner running");
    }
    attach_vehicle(cfg, core)
}

/// The vehicle backend: the simulated ego actuated directly, through the
/// simulated drive-by-wire chain, or a car on a CAN bus.
fn attach_vehicle(cfg: &VehicleConfig, core: VehicleCore) -> anyhow::Result<(VehicleCore, Option<Box<dyn CanBus>>)> {
    let database = || -> anyhow::Result<Arc<Database>> {
        Ok(Arc::new(
            Database::load(&cfg.dbw.dbc).context("loading the drive-by-wire CAN database")?,
        ))
    };
    if cfg.vehicle.backend == Backend::Can {
        let bus = cfg
            .dbw
            .bus
            .open()
            .context("opening the drive-by-wire CAN bus")?
            .context("vehicle.backend = \"can\" needs an external bus")?;
        let name = bus.name();
        let start = core.ego().pose;
        let car = CanVehicle::new(MoveboxDriver::new(database()?, cfg.dbw.driver), bus, start);
        info!(
            bus = %name,
            "vehicle backend: can (commands on the bus; speed, steering, yaw rate and mode from the box's status \
             frames, pose dead-reckoned; the simulated world follows that motion, so ego \"sim-truth\" is this estimate)"
        );
        return Ok((core.with_vehicle(Box::new(car)), None));
    }
    if !cfg.dbw.enabled {
        return Ok((core, None));
    }
    let e = &cfg.sim.ego;
    let link = SimDbwLink::new(
        database()?,
        cfg.dbw.driver,
        cfg.dbw.ecu_emulator,
        e.track_m,
        e.wheelbase_m,
    );
    let external_bus = cfg.dbw.bus.open().context("opening the drive-by-wire CAN bus")?;
    info!(
        dbc = %cfg.dbw.dbc.display(),
        bus = external_bus.as_ref().map(|b| b.name()).unwrap_or_else(|| "in-process".into()),
        "drive-by-wire: driver → CAN → ECU emulator"
    );
    Ok((core.with_drive_by_wire(link), external_bus))
}

/// Stage 3: the control keys, served from Zenoh's callbacks: drive commands
/// and grant requests (each behind its rate bound, before decoding) and the
/// status query. Dropping it undeclares them.
struct ControlEndpoints {
    cmd_bound: Arc<Mutex<TokenBucket>>,
    grant_bound: Arc<Mutex<TokenBucket>>,
    _commands: zenoh::pubsub::Subscriber<()>,
    _grants: zenoh::query::Queryable<()>,
    _status: zenoh::query::Queryable<()>,
}

impl ControlEndpoints {
    async fn serve(z: &zenoh::Session, core: &Shared, cfg: &VehicleConfig, clock: Instant) -> anyhow::Result<Self> {
        let vid = &cfg.agent.id;
        let cmd_bound = Arc::new(Mutex::new(TokenBucket::new(cfg.agent.rate_bounds.command)));
        let grant_bound = Arc::new(Mutex::new(TokenBucket::new(cfg.agent.rate_bounds.grant)));
        Ok(Self {
            _commands: subscribe_commands(z, vid, core.clone(), cmd_bound.clone(), clock).await?,
            _grants: serve_grants(z, vid, core.clone(), grant_bound.clone(), clock).await?,
            _status: serve_status(z, vid, core.clone()).await?,
            cmd_bound,
            grant_bound,
        })
    }

    /// Samples dropped at the rate bounds so far.
    fn dropped(&self) -> u64 {
        lock(&self.cmd_bound).dropped() + lock(&self.grant_bound).dropped()
    }
}

async fn subscribe_commands(
    z: &zenoh::Session,
    vid: &str,
    core: Shared,
    bound: Arc<Mutex<TokenBucket>>,
    clock: Instant,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    z.declare_subscriber(keys::control_cmd(vid).key)
        .callback(move |sample| {
            let now_s = clock.elapsed().as_secs_f64();
            if !lock(&bound).admit(now_s) {
                return;
            }
            let enc = session::encoding_str(sample.encoding());
            let bytes = sample.payload().to_bytes();
            let mut c = lock(&core);
            match codec::decode::<DriveCommand>(&bytes, Some(&enc)) {
                Ok(cmd) => {
                    if let Err(r) = c.on_drive_command(now_s, &cmd) {
                        debug!(reason = r.as_str(), seq = cmd.seq, "drive command rejected");
                    }
                }
                Err(e) => {
                    debug!(error = %e, "undecodable drive command");
                    c.count_decode_error("control/cmd", e.reason());
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring the command subscriber: {e}"))
}

async fn serve_grants(
    z: &zenoh::Session,
    vid: &str,
    core: Shared,
    bound: Arc<Mutex<TokenBucket>>,
    clock: Instant,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    let vid = vid.to_owned();
    z.declare_queryable(keys::control_grant(&vid).key)
        .callback(move |query| {
            let now_s = clock.elapsed().as_secs_f64();
            if !lock(&bound).admit(now_s) {
                // No reply: the asker times out, as on a lost query.
                return;
            }
            let decoded = match query.payload() {
                Some(p) => {
                    codec::decode::<GrantRequest>(&p.to_bytes(), query.encoding().map(session::encoding_str).as_deref())
                }
                None => Err(codec::DecodeError::Malformed("empty grant request".into())),
            };
            let mut reply = grant_reply(&mut lock(&core), now_s, decoded);
            reply.header = Some(header(&vid, wall_ns()));
            if let Err(e) = query
                .reply(query.key_expr().clone(), codec::encode(&reply))
                .encoding(session::encoding::<GrantReply>())
                .wait()
            {
                warn!(error = %e, "grant reply failed");
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring the grant queryable: {e}"))
}

/// The core's answer at `now_s` to a (possibly undecodable) grant request,
/// logged.
fn grant_reply(c: &mut VehicleCore, now_s: f64, decoded: Result<GrantRequest, codec::DecodeError>) -> GrantReply {
    match decoded {
        Ok(req) => {
            let out = c.on_grant_request(now_s, &req);
            let tower = req.header.map(|h| h.source_id).unwrap_or_default();
            match &out.refusal {
                None => info!(
                    tower,
                    action = req.action,
                    mode = mode_name(out.reply.mode),
                    "grant request served"
                ),
                Some(r) => info!(tower, action = req.action, reason = %r, "grant request refused"),
            }
            out.reply
        }
        Err(e) => {
            c.count_decode_error("control/grant", e.reason());
            c.count_grant_refusal("malformed");
            GrantReply {
                reason: format!("malformed request: {e}"),
                mode: c.mode() as i32,
                ..Default::default()
            }
        }
    }
}

async fn serve_status(z: &zenoh::Session, vid: &str, core: Shared) -> anyhow::Result<zenoh::query::Queryable<()>> {
    z.declare_queryable(keys::status(vid).key)
        .callback(move |query| {
            let status = lock(&core).status_msg(wall_ns());
            if let Err(e) = query
                .reply(query.key_expr().clone(), codec::encode(&status))
                .encoding(session::encoding::<tandem_common::msg::Status>())
                .wait()
            {
                warn!(error = %e, "status reply failed");
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring the status queryable: {e}"))
}

/// Stage 5: the vehicle's publishers.
struct Publishers {
    state: zenoh::pubsub::Publisher<'static>,
    plan: zenoh::pubsub::Publisher<'static>,
    objects: zenoh::pubsub::Publisher<'static>,
    points: zenoh::pubsub::Publisher<'static>,
    diag: zenoh::pubsub::Publisher<'static>,
    assist: zenoh::pubsub::Publisher<'static>,
}

impl Publishers {
    async fn declare(z: &zenoh::Session, vid: &str) -> anyhow::Result<Self> {
        let declare = |what: &'static str, key| async move {
            session::declare_publisher(z, &key)
                .await
                .map_err(|e| anyhow::anyhow!("declaring the {what} publisher: {e}"))
        };
        Ok(Self {
            state: declare("state", keys::state(vid)).await?,
            plan: declare("plan", keys::plan(vid)).await?,
            objects: declare("objects", keys::objects(vid)).await?,
            points: declare("points", keys::points(vid)).await?,
            diag: declare("diagnostics", keys::diag(vid)).await?,
            assist: declare("assistance", keys::assist(vid)).await?,
        })
    }
}

/// What the control loop works with.
struct LoopIo<'a> {
    core: &'a Shared,
    control: &'a ControlEndpoints,
    publishers: &'a Publishers,
    external_bus: Option<Box<dyn CanBus>>,
    scene: &'a SceneFeed,
    clock: Instant,
}

/// What one cycle of the core produced, published after the core's lock is
/// released.
struct CycleOut {
    state: Option<VehicleState>,
    objects: Option<TrackedObjects>,
    points: Option<ObstaclePoints>,
    diag: Option<Diagnostics>,
    plan: Option<PlanSet>,
    assist: Option<AssistanceRequest>,
    goal: bool,
    mode: Mode,
    traffic: Vec<CanFrame>,
}

/// Stage 6: the physics and control loop at `agent.physics_hz`, until the
/// goal (with `exit_at_goal`), the duration, or a signal.
async fn control_loop(io: &mut LoopIo<'_>, cfg: &VehicleConfig, opts: &AgentOptions) -> anyhow::Result<()> {
    let period = Duration::from_secs_f64(1.0 / cfg.agent.physics_hz);
    let every = |hz: f64| (cfg.agent.physics_hz / hz).round().max(1.0) as u64;
    let (state_every, diag_every, scene_every) = (every(cfg.agent.state_hz), every(cfg.agent.diag_hz), every(SCENE_HZ));
    let objects_every = every(cfg.agent.objects_hz);
    let points_every = every(cfg.agent.points_hz);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last = io.clock.elapsed().as_secs_f64();
    let mut last_mode = lock(io.core).mode();
    let mut n: u64 = 0;
    let mut planner_dead_logged = false;
    let mut collisions_seen = 0;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = tokio::signal::ctrl_c() => { info!("interrupted"); break; }
            _ = term.recv() => { info!("terminated"); break; }
        }
        n += 1;
        let now = io.clock.elapsed().as_secs_f64();
        // Physics follows the wall clock; a late cycle integrates the real gap.
        let dt = (now - last).clamp(1e-4, 5.0 * period.as_secs_f64());
        let out = {
            let mut c = lock(io.core);
            if now - last > 1.5 * period.as_secs_f64() && n > 1 {
                c.count_deadline_miss();
            }
            if let Some(bus) = io.external_bus.as_mut() {
                inject_external(&mut c, bus.as_mut());
            }
            c.set_rate_limited(io.control.dropped());
            c.step(now, dt);
            if !c.planner_alive() && !planner_dead_logged {
                warn!("the planner thread stopped: autonomy is stopped");
                planner_dead_logged = true;
            }
            collisions_seen = log_collisions(&c, collisions_seen);
            if io.scene.wanted() && n.is_multiple_of(scene_every) {
                let e = c.ego();
                io.scene.publish(Scene {
                    ego: e.pose,
                    speed_mps: e.speed_mps,
                    objects: c.sim().objects(),
                });
            }
            let stamp = wall_ns();
            CycleOut {
                plan: if c.take_new_plan() { c.plan_msg(stamp) } else { None },
                state: n.is_multiple_of(state_every).then(|| c.state_msg(stamp)),
                objects: n.is_multiple_of(objects_every).then(|| c.objects_msg(stamp)),
                points: n.is_multiple_of(points_every).then(|| c.points_msg(stamp)).flatten(),
                diag: n.is_multiple_of(diag_every).then(|| c.diagnostics_msg(stamp)),
                assist: c.assistance_msg(stamp),
                goal: c.goal_reached(),
                mode: c.mode(),
                traffic: match (io.external_bus.is_some(), c.dbw_mut()) {
                    (true, Some(l)) => l.drain_traffic(),
                    _ => Vec::new(),
                },
            }
        };
        last = now;
        if let Some(bus) = io.external_bus.as_mut() {
            for f in &out.traffic {
                if let Err(e) = bus.send(f) {
                    warn!(error = %e, "mirroring to the external CAN bus");
                    break;
                }
            }
        }
        if out.mode != last_mode {
            info!(
                from = mode_name(last_mode as i32),
                to = mode_name(out.mode as i32),
                "mode change"
            );
            last_mode = out.mode;
        }
        publish(io, &out).await;
        if opts.exit_at_goal && out.goal {
            info!("goal reached");
            break;
        }
        if opts.duration_s.is_some_and(|d| now >= d) {
            break;
        }
    }
    Ok(())
}

/// Frames from the external bus (fault injection, the emulated safety
/// driver) join the in-process bus this cycle.
fn inject_external(c: &mut VehicleCore, bus: &mut dyn CanBus) {
    loop {
        match bus.try_recv() {
            Ok(Some(f)) => {
                if let Some(l) = c.dbw_mut() {
                    l.inject(f);
                }
            }
            Ok(None) => break,
            Err(e) => {
                c.count_decode_error("dbw-bus", "malformed");
                debug!(error = %e, "external CAN bus");
                break;
            }
        }
    }
}

/// Logs the contacts after the first `seen`; how many there are now.
fn log_collisions(c: &VehicleCore, seen: usize) -> usize {
    let events = c.sim().monitor().events();
    for e in events.iter().skip(seen) {
        warn!(
            t_s = format!("{:.2}", e.t_s),
            object = e.object_id,
            class = e.class.as_str(),
            relative_speed_mps = format!("{:.2}", e.relative_speed_mps),
            "collision"
        );
    }
    events.len()
}

async fn publish(io: &LoopIo<'_>, out: &CycleOut) {
    if let Some(a) = &out.assist {
        if let Err(e) = session::put(&io.publishers.assist, a).await {
            warn!(error = %e, "assistance request publication failed");
        }
    }
    if let Some(p) = &out.plan {
        if let Err(e) = session::put(&io.publishers.plan, p).await {
            warn!(error = %e, "plan publication failed");
        }
    }
    if let Some(p) = &out.points {
        if let Err(e) = session::put(&io.publishers.points, p).await {
            warn!(error = %e, "points publication failed");
        }
    }
    if let Some(o) = &out.objects {
        if let Err(e) = session::put(&io.publishers.objects, o).await {
            warn!(error = %e, "objects publication failed");
        }
    }
    if let Some(mut s) = out.state.clone() {
        // The clock the towers echo: as close to the send as we can stamp.
        s.clock_t_s = io.clock.elapsed().as_secs_f64();
        if let Err(e) = session::put(&io.publishers.state, &s).await {
            warn!(error = %e, "state publication failed");
        }
    }
    if let Some(d) = &out.diag {
        if let Err(e) = session::put(&io.publishers.diag, d).await {
            warn!(error = %e, "diagnostics publication failed");
        }
    }
}

fn summarise(c: &VehicleCore, vid: &str, duration_s: f64) -> RunSummary {
    let st = c.status_msg(0);
    let d = st.diagnostics.clone().unwrap_or_default();
    let s = st.state.clone().unwrap_or_default();
    let lat = d.command_latency.unwrap_or_default();
    let monitor = c.sim().monitor();
    let min_distance_m = monitor.min_distance_by_class();
    RunSummary {
        vehicle: vid.to_owned(),
        scenario: String::new(),
        sim_seed: 0,
        collisions: monitor.events().to_vec(),
        min_distance_m,
        dbw: d.dbw.iter().map(|c| (c.name.clone(), c.count)).collect(),
        safe_stops: c.safe_stops().to_vec(),
        duration_s,
        distance_m: st.distance_m,
        progress_m: s.route_progress_m,
        route_length_m: s.route_length_m,
        goal_reached: s.goal_reached,
        mode_changes: st
            .mode_changes
            .iter()
            .map(|m| {
                format!(
                    "{:.2}s {} -> {} ({})",
                    m.t_s,
                    mode_name(m.from),
                    mode_name(m.to),
                    m.reason
                )
            })
            .collect(),
        commands_applied: d.commands_applied,
        commands_rejected: d
            .rejected_commands
            .iter()
            .filter(|c| c.count > 0)
            .map(|c| (c.name.clone(), c.count))
            .collect(),
        decode_errors: d.decode_errors.iter().map(|c| (c.name.clone(), c.count)).collect(),
        command_latency_p50_ms: lat.p50_ms,
        command_latency_p99_ms: lat.p99_ms,
        command_latency_max_ms: lat.max_ms,
        deadline_misses: d.deadline_misses,
        inputs: c.inputs().describe(),
        perception: c.perceived().map(|p| PerceptionSummary {
            scans: p.scans,
            scans_dropped: p.scans_dropped,
            stages: p.stages.clone(),
            objects_at_end: p.objects.len(),
        }),
        localization: c.localization_report(),
        command_gaps: c.command_gaps().clone(),
        rate_limited: d.commands_rate_limited,
        assistance: c.assistance_records().to_vec(),
        shield: c.shield_report().cloned(),
        media_sessions: 0,
        media_rejected: Default::default(),
        media_keyframe_requests: 0,
        media_keyframes_forced: 0,
    }
}
