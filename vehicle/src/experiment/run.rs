//! One experiment run: a planner driving one seeded scenario to its goal.
use crate::autonomy::{ego_geometry, make_planner, Autonomy};
use crate::config::VehicleConfig;
use crate::planning::{PlannerKind, Reference};
use crate::sim::actors::ActorClass;
use crate::world::{World, WorldError, WorldOptions};
use std::time::Instant;
use tandem_common::geometry::Vec2;

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The scenario or its map.
    #[error(transparent)]
    World(#[from] WorldError),
    /// `tracker` is not a planner.
    #[error("the experiment compares planners; `tracker` is the path tracker without obstacle handling")]
    NoPlanner,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Scenario name or path.
    pub scenario: String,
    /// Pedestrians (replaces the scenario's count).
    pub pedestrians: usize,
    /// World seed.
    pub seed: u64,
    /// Planner.
    pub planner: PlannerKind,
    /// Worker threads of the parallel MPCs.
    pub workers: usize,
    /// Keep the trajectories (for plots).
    pub keep_trajectories: bool,
}

/// One sample of a run for plots: time, ego position and speed, and the
/// pedestrians' positions.
#[derive(Debug, Clone)]
pub struct TraceSample {
    /// Simulated time, s.
    pub t_s: f64,
    /// Ego rear-axle position, m.
    pub ego: Vec2,
    /// Ego speed, m/s.
    pub speed_mps: f64,
    /// Pedestrian positions, m.
    pub pedestrians: Vec<Vec2>,
}

/// The outcome of one run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunResult {
    /// Planner name.
    pub planner: String,
    /// Pedestrians.
    pub pedestrians: usize,
    /// Seed.
    pub seed: u64,
    /// Time to reach the goal, s (NaN when it did not).
    pub duration_s: f64,
    /// Reached the goal before the scenario's time-out.
    pub reached: bool,
    /// Contacts with any object.
    pub collisions: usize,
    /// Ego speed at the first contact, m/s (NaN without one).
    pub first_collision_ego_speed_mps: f64,
    /// Time of the first contact, s (NaN without one).
    pub first_collision_t_s: f64,
    /// Distance driven over the duration, m/s.
    pub avg_speed_mps: f64,
    /// Smallest distance between the ego body and a pedestrian, m.
    pub min_pedestrian_distance_m: f64,
    /// Planner wall time per cycle, ms: median.
    pub planner_p50_ms: f64,
    /// Planner wall time per cycle, ms: 99th percentile.
    pub planner_p99_ms: f64,
    /// Planner wall time per cycle, ms: maximum.
    pub planner_max_ms: f64,
    /// Planning cycles.
    pub cycles: usize,
    /// Cycles that ended in the braking trajectory.
    pub braking_cycles: usize,
    /// Cycles in which the non-guided fallback was chosen.
    pub fallback_cycles: usize,
    /// Largest slack of a chosen plan, m.
    pub max_chosen_slack_m: f64,
    /// Every cycle's planner wall time, ms (not in the CSV).
    #[serde(skip)]
    pub planner_ms: Vec<f64>,
    /// Every QP's solve time, ms (not in the CSV).
    #[serde(skip)]
    pub qp_ms: Vec<f64>,
    /// Trace for the plots (not in the CSV).
    #[serde(skip)]
    pub trace: Vec<TraceSample>,
}

/// Quantile `q` of sorted `v` (nearest rank), NaN when empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Runs one scenario with one planner to the goal or the time-out.
pub fn run_one(cfg: &VehicleConfig, opts: &RunOptions) -> Result<RunResult, ExperimentError> {
    let w = World::load(
        &cfg.world,
        cfg.sim,
        &WorldOptions {
            scenario: Some(opts.scenario.clone()),
            pedestrians: Some(opts.pedestrians),
            seed: Some(opts.seed),
            overrides: vec![],
        },
    )?;
    let mut sim = w.sim;
    let dt = 1.0 / cfg.agent.physics_hz;
    let goal_s = sim.goal_s_m();
    let path = sim.path().clone();
    let reference = Reference::new(path.clone(), sim.boundaries(), 1.0);
    let speed = w.scenario.reference_speed_mps;
    let ego = ego_geometry(&cfg.sim.ego);
    let mut planner = make_planner(opts.planner, &cfg.planning, ego, opts.workers).ok_or(ExperimentError::NoPlanner)?;
    // The route continues past the goal: drive through it, stop at the end.
    let stop = Some(path.length() - 1.0);
    let mut autonomy = Autonomy::new(cfg.planning, None, reference.clone(), speed, stop);
    let (mut planner_ms, mut qp_ms) = (Vec::new(), Vec::new());
    let (mut braking, mut fallback, mut cycles, mut max_slack) = (0, 0, 0, 0.0f64);
    let mut trace = Vec::new();
    let mut progress = path.project(sim.ego().pose.p, None).s;
    let mut distance = 0.0;
    let mut reached_t = None;
    while !sim.timed_out() {
        let t = sim.t_s();
        let ego_state = *sim.ego();
        let req = if autonomy.due(t) {
            autonomy.request(t, &ego_state, &sim.objects())
        } else {
            None
        };
        if let Some(req) = req {
            let start = Instant::now();
            let plan = Autonomy::run(planner.as_mut(), &reference, speed, stop, &req);
            planner_ms.push(start.elapsed().as_secs_f64() * 1e3);
            qp_ms.extend(plan.qp_times_s.iter().map(|s| s * 1e3));
            cycles += 1;
            braking += plan.braking as usize;
            if let Some(c) = plan.chosen() {
                fallback +=
                    (!c.guided && opts.planner != PlannerKind::Lmpcc && opts.planner != PlannerKind::Autoware) as usize;
                max_slack = max_slack.max(c.max_slack_m);
            }
            autonomy.accept(plan);
        }
        let cmd = autonomy.track(t, &ego_state);
        let before = sim.ego().pose.p;
        sim.step(dt, cmd);
        let now = *sim.ego();
        distance += now.pose.p.dist(before);
        progress = path.project(now.pose.p, Some((progress, 10.0))).s;
        if opts.keep_trajectories && ((sim.t_s() / dt).round() as u64).is_multiple_of(5) {
            trace.push(TraceSample {
                t_s: sim.t_s(),
                ego: now.pose.p,
                speed_mps: now.speed_mps,
                pedestrians: sim.pedestrians().iter().map(|p| p.position).collect(),
            });
        }
        if progress >= goal_s {
            reached_t = Some(sim.t_s());
            break;
        }
    }
    let collisions = sim.monitor().events().len();
    let min_ped = sim
        .monitor()
        .min_distance_by_class()
        .get(ActorClass::Pedestrian.as_str())
        .copied()
        .unwrap_or(f64::INFINITY);
    let mut sorted = planner_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let duration = reached_t.unwrap_or(f64::NAN);
    Ok(RunResult {
        planner: opts.planner.name().into(),
        pedestrians: opts.pedestrians,
        seed: opts.seed,
        duration_s: duration,
        reached: reached_t.is_some(),
        collisions,
        first_collision_ego_speed_mps: sim
            .monitor()
            .events()
            .first()
            .map(|e| e.ego_speed_mps)
            .unwrap_or(f64::NAN),
        first_collision_t_s: sim.monitor().events().first().map(|e| e.t_s).unwrap_or(f64::NAN),
        avg_speed_mps: distance / reached_t.unwrap_or(sim.t_s()).max(1e-9),
        min_pedestrian_distance_m: min_ped,
        planner_p50_ms: quantile(&sorted, 0.5),
        planner_p99_ms: quantile(&sorted, 0.99),
        planner_max_ms: sorted.last().copied().unwrap_or(f64::NAN),
        cycles,
        braking_cycles: braking,
        fallback_cycles: fallback,
        max_chosen_slack_m: max_slack,
        planner_ms,
        qp_ms,
        trace,
    })
}
