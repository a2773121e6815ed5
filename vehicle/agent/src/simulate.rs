//! `vehicle simulate`: runs a scenario headless in simulated time, as fast
//! as the machine allows, and reports what happened and how fast it ran;
//! `vehicle simulate --bench` measures the simulator for `BENCHMARKS.md`.
use crate::config::VehicleConfig;
use crate::headless::drive;
use crate::sim::sensors::Lidar;
use crate::world::{World, WorldError, WorldOptions};
use std::collections::BTreeMap;
use std::time::Instant;
use tandem_common::stats::{quantile, sorted};

/// The outcome of one headless run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimReport {
    /// Scenario.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Objects in the world.
    pub objects: usize,
    /// LiDAR configuration, `beams x columns`, or `off`.
    pub lidar: String,
    /// Simulated seconds.
    pub sim_time_s: f64,
    /// Wall seconds.
    pub wall_time_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Whether the ego stopped at the goal.
    pub goal_reached: bool,
    /// Contacts between the ego and objects.
    pub collisions: Vec<crate::sim::collision::CollisionEvent>,
    /// Minimum distance to each object class, metres.
    pub min_distance_m: BTreeMap<String, f64>,
    /// LiDAR scans produced.
    pub lidar_scans: usize,
    /// LiDAR returns per scan, mean.
    pub lidar_returns_per_scan: f64,
    /// The ego state the controllers drove on.
    pub ego: String,
    /// Localization against the truth (with `ego = "ndt-ekf"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localization: Option<crate::localize::LocalizationReport>,
}

/// Runs the scenario of `opts` headless for at most `max_time_s`, the path
/// tracker driving on `[autonomy] ego`: the truth, or NDT + EKF on `map`
/// (a PCD; `None`: a mapping drive of the scenario first).
pub fn run(
    cfg: &VehicleConfig,
    opts: &WorldOptions,
    max_time_s: f64,
    map: Option<&std::path::Path>,
) -> anyhow::Result<SimReport> {
    use crate::inputs::EgoInput;
    match cfg.autonomy.ego {
        EgoInput::SimTruth => Ok(run_on_truth(cfg, opts, max_time_s)?),
        EgoInput::NdtEkf => run_localized(cfg, opts, max_time_s, map),
    }
}

/// The path tracker on the NDT + EKF estimate; standing still until the
/// first estimate.
fn run_localized(
    cfg: &VehicleConfig,
    opts: &WorldOptions,
    max_time_s: f64,
    map: Option<&std::path::Path>,
) -> anyhow::Result<SimReport> {
    use crate::control::PathTracker;
    use crate::localize::LocalizationFeed;
    use tandem_localization::LocalizerState;
    tracing::info!("ego: ndt-ekf (NDT on the map, EKF with the twist); building the map");
    let map = crate::localize::load_map(cfg, opts, map)?;
    let mut feed = LocalizationFeed::new(cfg, map)?;
    let w = World::load(&cfg.world, cfg.sim, opts)?;
    let mut params = cfg.core.autonomy;
    params.speed_mps = w.scenario.reference_speed_mps;
    let mut sim = w.sim;
    let objects = sim.objects().len();
    let (mut scans, mut returns) = (0usize, 0usize);
    let dt = 1.0 / cfg.agent.physics_hz;
    let path = sim.path_to_goal();
    let mut tracker = PathTracker::new(params);
    let mut goal_reached = false;
    let t0 = Instant::now();
    while sim.t_s() < max_time_s - 0.5 * dt && !sim.timed_out() {
        let measured = *sim.ego();
        let command = match feed
            .ego(&measured)
            .filter(|_| feed.state() != LocalizerState::Uninitialised)
        {
            Some(e) => {
                let out = tracker.step(dt, &path, e.pose, e.speed_mps);
                if out.at_goal && measured.speed_mps < 0.05 {
                    goal_reached = true;
                    break;
                }
                out.command
            }
            None => tandem_types::ActuatorCommand {
                steering_rad: 0.0,
                accel_mps2: -cfg.core.autonomy.stop_decel_mps2,
            },
        };
        let obs = sim.step(dt, command);
        scans += obs.sensors.lidar.len();
        returns += obs.sensors.lidar.iter().map(|s| s.returns()).sum::<usize>();
        feed.observe(&obs.sensors);
        feed.record(sim.t_s(), sim.ego());
    }
    let wall = t0.elapsed().as_secs_f64();
    let l = &cfg.sim.sensors.lidar;
    Ok(SimReport {
        scenario: w.scenario.name,
        seed: w.seed,
        objects,
        lidar: format!("{}x{}", l.beams, l.columns),
        sim_time_s: sim.t_s(),
        wall_time_s: wall,
        real_time_factor: sim.t_s() / wall.max(1e-9),
        goal_reached,
        collisions: sim.monitor().events().to_vec(),
        min_distance_m: sim.monitor().min_distance_by_class(),
        lidar_scans: scans,
        lidar_returns_per_scan: returns as f64 / scans.max(1) as f64,
        ego: "ndt-ekf".into(),
        localization: Some(feed.report()),
    })
}

/// The path tracker on the simulator's true ego state.
fn run_on_truth(cfg: &VehicleConfig, opts: &WorldOptions, max_time_s: f64) -> Result<SimReport, WorldError> {
    let w = World::load(&cfg.world, cfg.sim, opts)?;
    let mut tracker = cfg.core.autonomy;
    tracker.speed_mps = w.scenario.reference_speed_mps;
    let mut sim = w.sim;
    let objects = sim.objects().len();
    let (mut scans, mut returns) = (0usize, 0usize);
    let t0 = Instant::now();
    let dt = 1.0 / cfg.agent.physics_hz;
    let out = drive(&mut sim, tracker, dt, max_time_s, |_, o| {
        scans += o.sensors.lidar.len();
        returns += o.sensors.lidar.iter().map(|s| s.returns()).sum::<usize>();
    });
    let wall = t0.elapsed().as_secs_f64();
    let l = &cfg.sim.sensors.lidar;
    let min_distance_m = sim.monitor().min_distance_by_class();
    Ok(SimReport {
        scenario: w.scenario.name,
        seed: w.seed,
        objects,
        lidar: if l.enabled {
            format!("{}x{}", l.beams, l.columns)
        } else {
            "off".into()
        },
        sim_time_s: out.sim_time_s,
        wall_time_s: wall,
        real_time_factor: out.sim_time_s / wall.max(1e-9),
        goal_reached: out.goal_reached,
        collisions: sim.monitor().events().to_vec(),
        min_distance_m,
        lidar_scans: scans,
        lidar_returns_per_scan: returns as f64 / scans.max(1) as f64,
        ego: "sim-truth (ORACLE: simulator ground truth)".into(),
        localization: None,
    })
}

/// Ray-cast time of full LiDAR revolutions in `scenario`'s world at time
/// zero, fired at once from a standing ego: (p50, p95, max) milliseconds
/// over `n` scans, and the returns per scan.
pub fn lidar_scan_times(
    cfg: &VehicleConfig,
    opts: &WorldOptions,
    n: usize,
) -> Result<(f64, f64, f64, usize), WorldError> {
    let w = World::load(&cfg.world, cfg.sim, opts)?;
    let objects = w.sim.objects();
    let scene: Vec<_> = objects.iter().map(crate::sim::world::scene_object).collect();
    let p = cfg.sim.sensors.lidar;
    let period = 1.0 / p.rate_hz;
    let ego = w.sim.ego().pose;
    let mut lidar = Lidar::new(p, 1, 0.0);
    let mut times = Vec::with_capacity(n);
    let mut returns = 0;
    for k in 0..n {
        let (t0, t1) = (k as f64 * period - 1e-9, (k + 1) as f64 * period - 1e-9);
        let start = Instant::now();
        let scans = lidar.fire(t0, t1, ego, ego, &scene);
        times.push(start.elapsed().as_secs_f64() * 1000.0);
        returns = scans.first().map(|s| s.returns()).unwrap_or(returns);
    }
    let times = sorted(times);
    let q = |f: f64| quantile(&times, f);
    Ok((q(0.5), q(0.95), q(1.0), returns))
}
