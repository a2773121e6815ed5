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
    /// A repeat of a run did not reproduce it.
    #[error("{planner} with {pedestrians} pedestrians, seed {seed}: a repeat differs ({what}); the run is not deterministic")]
    NotRepeatable {
        /// Planner name.
        planner: String,
        /// Pedestrians.
        pedestrians: usize,
        /// Seed.
        seed: u64,
        /// What differed.
        what: &'static str,
    },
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

impl RunResult {
    /// Folds in a repeat of the same run: it must have driven identically
    /// (same cycles, QPs, duration and closest approach, bit for bit), and
    /// every cycle and QP keeps the faster of the two wall times.
    pub fn keep_fastest(&mut self, again: &RunResult) -> Result<(), ExperimentError> {
        let differs = |what| ExperimentError::NotRepeatable {
            planner: self.planner.clone(),
            pedestrians: self.pedestrians,
            seed: self.seed,
            what,
        };
        if again.cycles != self.cycles || again.planner_ms.len() != self.planner_ms.len() {
            return Err(differs("planning cycles"));
        }
        if again.qp_ms.len() != self.qp_ms.len() {
            return Err(differs("QPs solved"));
        }
        if again.duration_s.to_bits() != self.duration_s.to_bits()
            || again.min_pedestrian_distance_m.to_bits() != self.min_pedestrian_distance_m.to_bits()
            || again.collisions != self.collisions
        {
            return Err(differs("outcome"));
        }
        for (a, b) in self.planner_ms.iter_mut().zip(&again.planner_ms) {
            *a = a.min(*b);
        }
        for (a, b) in self.qp_ms.iter_mut().zip(&again.qp_ms) {
            *a = a.min(*b);
        }
        let mut sorted = self.planner_ms.clone();
        sorted.sort_by(f64::total_cmp);
        self.planner_p50_ms = quantile(&sorted, 0.5);
        self.planner_p99_ms = quantile(&sorted, 0.99);
        self.planner_max_ms = sorted.last().copied().unwrap_or(f64::NAN);
        Ok(())
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cycle_ms: &[f64], duration_s: f64) -> RunResult {
        RunResult {
            planner: "tmpc".into(),
            pedestrians: 4,
            seed: 1,
            duration_s,
            reached: true,
            collisions: 0,
            first_collision_ego_speed_mps: f64::NAN,
            first_collision_t_s: f64::NAN,
            avg_speed_mps: 1.9,
            min_pedestrian_distance_m: 0.5,
            planner_p50_ms: f64::NAN,
            planner_p99_ms: f64::NAN,
            planner_max_ms: f64::NAN,
            cycles: cycle_ms.len(),
            braking_cycles: 0,
            fallback_cycles: 0,
            max_chosen_slack_m: 0.0,
            planner_ms: cycle_ms.to_vec(),
            qp_ms: cycle_ms.iter().map(|c| c / 2.0).collect(),
            trace: Vec::new(),
        }
    }

    #[test]
    fn repeats_keep_each_cycles_fastest_time() {
        let mut a = run(&[10.0, 80.0, 12.0], 19.5);
        a.keep_fastest(&run(&[11.0, 9.0, 60.0], 19.5)).expect("identical runs");
        assert_eq!(a.planner_ms, vec![10.0, 9.0, 12.0]);
        assert_eq!(a.qp_ms, vec![5.0, 4.5, 6.0]);
        assert_eq!(a.planner_max_ms, 12.0);
        assert_eq!(a.planner_p50_ms, 10.0);
    }

    #[test]
    fn a_repeat_that_drove_differently_is_an_error() {
        let mut a = run(&[10.0, 11.0], 19.5);
        let e = a.keep_fastest(&run(&[10.0, 11.0, 12.0], 19.5)).unwrap_err();
        assert!(e.to_string().contains("planning cycles"), "{e}");
        let e = a.keep_fastest(&run(&[10.0, 11.0], 19.6)).unwrap_err();
        assert!(e.to_string().contains("outcome"), "{e}");
    }
}
