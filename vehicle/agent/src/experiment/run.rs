//! One experiment run: a planner driving one seeded scenario to its goal.
use crate::autonomy::{ego_geometry, make_planner, Autonomy};
use crate::config::VehicleConfig;
use crate::experiment::escape::{escape, set_off_time, Escape, EscapeParams, PoseSample};
use crate::inputs::{InputError, InputFeed, ObjectInput};
use crate::plan_loop::{Computed, PlanLoop};
use crate::planning::{Plan, PlannerKind, Prediction, Reference};
use crate::sim::actors::ActorClass;
use crate::sim::collision::Footprint;
use crate::sim::SimWorld;
use crate::world::{World, WorldError, WorldOptions};
use std::collections::BTreeMap;
use tandem_common::geometry::Vec2;
use tandem_common::stats::quantile;
use tandem_perception::mot::{ClearMot, MotObject, MotSummary};
use tandem_types::{Object, ObjectClass};

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The scenario or its map.
    #[error(transparent)]
    World(#[from] WorldError),
    /// An autonomy input the world cannot give.
    #[error(transparent)]
    Input(#[from] InputError),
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
    /// The localization map could not be made.
    #[error("the localization map: {0}")]
    Localization(String),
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
    /// Keep the trajectories (for plots); a run with a collision keeps its
    /// trajectory anyway.
    pub keep_trajectories: bool,
    /// When a plan starts to drive after it was requested.
    pub compute_delay: ComputeDelay,
}

pub use crate::plan_loop::ComputeDelay;

/// Which planner output was driving the car.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActiveOutput {
    /// No plan yet (the car brakes).
    NoPlan,
    /// A guided MPC's plan.
    Guided,
    /// The non-guided MPC's plan (T-MPC++'s fallback; LMPCC's only MPC).
    Unguided,
    /// Nothing was feasible: the braking trajectory.
    Braking,
    /// Nothing was feasible and braking would meet a walker's path: the
    /// previous plan continued, or an infeasible candidate's rollout.
    Committed,
    /// The rule-based planner's plan.
    Rule,
}

impl ActiveOutput {
    /// What `plan` of `planner` is.
    pub fn of(plan: Option<&Plan>, planner: PlannerKind) -> Self {
        match plan {
            None => Self::NoPlan,
            Some(p) if p.committed => Self::Committed,
            Some(p) if p.braking => Self::Braking,
            Some(_) if planner == PlannerKind::Autoware => Self::Rule,
            Some(p) if p.chosen().is_some_and(|c| c.guided) => Self::Guided,
            Some(_) => Self::Unguided,
        }
    }

    /// Name in the CSV and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Self::NoPlan => "no-plan",
            Self::Guided => "guided",
            Self::Unguided => "unguided",
            Self::Braking => "braking",
            Self::Committed => "committed",
            Self::Rule => "rule",
        }
    }
}

/// Ego speed above which a contact counts as the ego's doing, m/s.
pub const MOVING_SPEED_MPS: f64 = 0.1;

/// One contact, classified.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CollisionRecord {
    /// Simulated time, s.
    pub t_s: f64,
    /// Object id.
    pub object_id: u32,
    /// Object class.
    pub object_class: &'static str,
    /// Ego speed, m/s.
    pub ego_speed_mps: f64,
    /// Ego speed above [`MOVING_SPEED_MPS`].
    pub moving: bool,
    /// The planner output driving at contact.
    pub output: ActiveOutput,
    /// Homotopy class label of the chosen candidate ("" when none).
    pub homotopy_class: String,
    /// Age of the plan driving, from its request, s.
    pub plan_age_s: f64,
    /// Distance between the object's true position at contact and where the
    /// driving plan's prediction put it at that time, m (NaN when the plan
    /// did not predict it; with tracked inputs, the nearest track's
    /// prediction within [`TRACK_MATCH_M`], NaN: no track predicted there).
    pub prediction_error_m: f64,
    /// How long the object had been moving since it last set off (stepped
    /// off the kerb or walked on after a pause), s.
    pub moving_for_s: f64,
    /// The first manoeuvre along the lane that, from the object's set-off
    /// on, would have kept the ego clear of every object's true path
    /// ([`escape`](crate::experiment::escape)); `None`: unavoidable,
    /// `Unknown`: not classified.
    pub escape: Escape,
}

/// Where `predictions` put object `id` at `t_s`, for a plan requested at
/// `t0_s` with steps of `dt_s` (linear between steps, clamped to the horizon).
/// With tracked inputs the predictions carry track ids, not the simulator's:
/// then the prediction nearest to the object's true position `truth` at
/// `t_s` stands for it, if within [`TRACK_MATCH_M`] (a walker the perception
/// lost, or predicted further off, has none).
fn predicted_at(predictions: &[Prediction], id: u32, truth: Vec2, t0_s: f64, dt_s: f64, t_s: f64) -> Option<Vec2> {
    let at = |p: &Prediction| -> Option<Vec2> {
        let last = p.mean.len().checked_sub(1)?;
        let k = ((t_s - t0_s) / dt_s).max(0.0);
        let (i, f) = (k.floor() as usize, k.fract());
        if i >= last {
            return Some(p.mean[last]);
        }
        Some(p.mean[i].scale(1.0 - f).plus(p.mean[i + 1].scale(f)))
    };
    if let Some(p) = predictions.iter().find(|p| p.id == id) {
        return at(p);
    }
    predictions
        .iter()
        .filter(|p| p.id >= crate::inputs::TRACK_ID0)
        .filter_map(at)
        .filter(|q| q.dist(truth) <= TRACK_MATCH_M)
        .min_by(|a, b| a.dist(truth).total_cmp(&b.dist(truth)))
}

/// A track's prediction this close to an object's true position at contact
/// is taken as that object's, m.
pub const TRACK_MATCH_M: f64 = 2.0;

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
    /// The planner output driving.
    pub output: ActiveOutput,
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
    /// Of the braking cycles, those that drove the previous plan on.
    pub committed_cycles: usize,
    /// Largest slack of a chosen plan, m.
    pub max_chosen_slack_m: f64,
    /// The compute delay model, as in the reports.
    pub compute_delay: String,
    /// What the autonomy was fed ([`AutonomyInputs::tag`](crate::inputs::AutonomyInputs::tag)).
    pub inputs: String,
    /// Localization error across the true heading, RMS, m (NaN on the
    /// `sim-truth` ego).
    pub localization_lateral_rms_m: f64,
    /// ... largest, m.
    pub localization_lateral_max_m: f64,
    /// Heading error, RMS, degrees.
    pub localization_yaw_rms_deg: f64,
    /// Time without a usable estimate, s.
    pub localization_lost_s: f64,
    /// The whole localization report (with `ego = "ndt-ekf"`).
    #[serde(skip)]
    pub localization: Option<crate::localize::LocalizationReport>,
    /// CLEAR-MOT of the pedestrian tracks against the ground truth (only
    /// for the tracked inputs; evaluation code, reads the truth).
    #[serde(skip)]
    pub tracking: Option<MotSummary>,
    /// Every contact, classified (not in the CSV; `collisions.csv`).
    #[serde(skip)]
    pub contacts: Vec<CollisionRecord>,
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

/// The plan cycle, at debug level: where it started, and every slot.
fn log_plan(c: &Computed) {
    let plan = &c.plan;
    tracing::debug!(
        t_s = c.requested_t_s,
        x0_s_m = c.x0[5],
        v_mps = c.x0[3],
        chosen = ?plan.chosen,
        braking = plan.braking,
        committed = plan.committed,
        candidates = %plan
            .candidates
            .iter()
            .map(|c| format!(
                "{}{}:{}:{}:{:.1}",
                if c.guided { "g" } else { "f" },
                c.slot,
                c.class_label,
                if c.feasible { "ok" } else { "infeasible" },
                c.cost
            ))
            .collect::<Vec<_>>()
            .join(" "),
        "plan"
    );
}

/// Runs one scenario with one planner to the goal or the time-out, through
/// the agent's plan loop ([`PlanLoop::tick`]) with the planner inline: each
/// plan takes over once the compute delay has passed in simulated time (the
/// previous plan drives meanwhile).
pub fn run_one(cfg: &VehicleConfig, opts: &RunOptions) -> Result<RunResult, ExperimentError> {
    let world_opts = WorldOptions {
        scenario: Some(opts.scenario.clone()),
        pedestrians: Some(opts.pedestrians),
        seed: Some(opts.seed),
        overrides: vec![],
    };
    let w = World::load(&cfg.world, cfg.sim, &world_opts)?;
    // The scenery differs per seed: each run maps its own world first.
    let priors =
        crate::localize::priors(cfg, &world_opts, None).map_err(|e| ExperimentError::Localization(format!("{e:#}")))?;
    let mut sim = w.sim;
    let dt = 1.0 / cfg.agent.physics_hz;
    let goal_s = sim.goal_s_m();
    let path = sim.path().clone();
    let reference = Reference::new(path.clone(), sim.boundaries(), 1.0);
    let speed = w.scenario.reference_speed_mps;
    let ego = ego_geometry(&cfg.sim.ego);
    let planner = make_planner(opts.planner, &cfg.planning, ego, opts.workers).ok_or(ExperimentError::NoPlanner)?;
    // The route continues past the goal: drive through it, stop at the end.
    let stop = Some(path.length() - 1.0);
    let autonomy = Autonomy::new(cfg.planning, reference, speed, stop);
    let mut plan_loop = PlanLoop::inline(autonomy, planner, opts.compute_delay);
    let params = crate::inputs::FeedParams::of(cfg).with_static_map(priors.static_map);
    let mut feed = InputFeed::new(cfg.autonomy, params, &sim, priors.localization)?;
    let (mut planner_ms, mut qp_ms) = (Vec::new(), Vec::new());
    let (mut braking, mut fallback, mut committed, mut cycles, mut max_slack) = (0, 0, 0, 0, 0.0f64);
    let mut trace = Vec::new();
    let mut contacts = Vec::new();
    let mut progress = path.project(sim.ego().pose.p, None).s;
    let mut distance = 0.0;
    let mut reached_t = None;
    let horizon_dt = cfg.planning.horizon.dt_s;
    // Ground-truth histories for the hindsight classification of contacts.
    let mut ego_track: Vec<PoseSample> = Vec::new();
    let mut object_tracks: BTreeMap<u32, (Footprint, Vec<PoseSample>)> = BTreeMap::new();
    let tracked = matches!(cfg.autonomy.objects, ObjectInput::Detector | ObjectInput::Lidar);
    let mut mot = tracked.then(|| ClearMot::new(MOT_THRESHOLD_M));
    let mot_every = (cfg.agent.physics_hz / MOT_RATE_HZ).round().max(1.0) as u64;
    while !sim.timed_out() {
        let t = sim.t_s();
        let tick = match feed.ego(&sim, sim.ego()) {
            Some(ego_state) => plan_loop.tick(t, &ego_state, || feed.objects(&sim, &ego_state)),
            // Not localized yet: stand.
            None => {
                plan_loop.reset(t, sim.ego().pose.p);
                crate::plan_loop::Tick::standing(cfg.core.autonomy.stop_decel_mps2)
            }
        };
        if let Some(c) = &tick.computed {
            let plan = &c.plan;
            planner_ms.push(c.wall_ms);
            qp_ms.extend(plan.qp_times_s.iter().map(|s| s * 1e3));
            cycles += 1;
            braking += plan.braking as usize;
            committed += plan.committed as usize;
            if let Some(c) = plan.chosen() {
                fallback +=
                    (!c.guided && opts.planner != PlannerKind::Lmpcc && opts.planner != PlannerKind::Autoware) as usize;
                max_slack = max_slack.max(c.max_slack_m);
            }
            log_plan(c);
        }
        let before = sim.ego().pose.p;
        let obs = sim.step(dt, tick.command);
        let measured = *sim.ego();
        feed.observe(&obs.sensors, &sim, &measured);
        feed.record_truth(&measured);
        let seen_from = feed.ego(&sim, &measured).unwrap_or(measured);
        let now = *sim.ego();
        let autonomy = plan_loop.autonomy();
        let output = ActiveOutput::of(autonomy.plan(), opts.planner);
        for e in &obs.collisions {
            let plan = autonomy.plan();
            let truth = sim
                .objects()
                .into_iter()
                .find(|o| o.id == e.object_id)
                .map(|o| o.pose.p);
            let predicted = plan.zip(truth).and_then(|(p, truth)| {
                predicted_at(
                    autonomy.driving_predictions(),
                    e.object_id,
                    truth,
                    p.trajectory.t0_s,
                    horizon_dt,
                    e.t_s,
                )
            });
            contacts.push(CollisionRecord {
                t_s: e.t_s,
                object_id: e.object_id,
                object_class: e.class.as_str(),
                ego_speed_mps: e.ego_speed_mps,
                moving: e.ego_speed_mps > MOVING_SPEED_MPS,
                output,
                homotopy_class: plan
                    .and_then(|p| p.chosen())
                    .map(|c| c.class_label.clone())
                    .unwrap_or_default(),
                plan_age_s: autonomy.plan_age_s(e.t_s),
                prediction_error_m: match (truth, predicted) {
                    (Some(a), Some(b)) => a.dist(b),
                    _ => f64::NAN,
                },
                moving_for_s: f64::NAN,
                escape: Escape::Unknown,
            });
        }
        ego_track.push(PoseSample {
            t_s: sim.t_s(),
            pose: now.pose,
            speed_mps: now.speed_mps,
        });
        for o in sim.objects() {
            object_tracks
                .entry(o.id)
                .or_insert_with(|| (o.footprint, Vec::new()))
                .1
                .push(PoseSample {
                    t_s: sim.t_s(),
                    pose: o.pose,
                    speed_mps: o.velocity.norm(),
                });
        }
        if let Some(m) = mot
            .as_mut()
            .filter(|_| ((sim.t_s() / dt).round() as u64).is_multiple_of(mot_every))
        {
            let (truth, tracks) = pedestrians_near(&sim, &feed.objects(&sim, &seen_from), now.pose.p);
            m.frame(sim.t_s(), &truth, &tracks);
        }
        distance += now.pose.p.dist(before);
        progress = path.project(now.pose.p, Some((progress, 10.0))).s;
        if ((sim.t_s() / dt).round() as u64).is_multiple_of(5) {
            trace.push(TraceSample {
                t_s: sim.t_s(),
                ego: now.pose.p,
                speed_mps: now.speed_mps,
                pedestrians: sim.pedestrians().iter().map(|p| p.position).collect(),
                output,
            });
        }
        if progress >= goal_s {
            reached_t = Some(sim.t_s());
            break;
        }
    }
    // The measured delay varies per cycle: take the run's largest.
    let reaction_delay_s = match opts.compute_delay {
        ComputeDelay::Measured => planner_ms.iter().copied().fold(0.0, f64::max) / 1e3,
        d => d.of(0.0),
    };
    let escape_params = EscapeParams {
        reaction_s: 1.0 / cfg.planning.replan_hz + reaction_delay_s,
        brake_decel_mps2: cfg.planning.mpc.max_decel_mps2,
        accel_mps2: cfg.planning.mpc.max_accel_mps2,
        max_speed_mps: cfg.planning.mpc.max_speed_mps,
        length_m: cfg.sim.ego.length_m,
        width_m: cfg.sim.ego.width_m,
        rear_overhang_m: cfg.sim.ego.rear_overhang_m,
    };
    for c in &mut contacts {
        if let Some((footprint, track)) = object_tracks.get(&c.object_id) {
            let others: Vec<(&Footprint, &[PoseSample])> = object_tracks
                .iter()
                .filter(|(id, _)| **id != c.object_id)
                .map(|(_, (f, t))| (f, t.as_slice()))
                .collect();
            c.moving_for_s = c.t_s - set_off_time(track, c.t_s);
            c.escape = escape(&ego_track, track, &others, footprint, c.t_s, &escape_params);
        }
    }
    if !opts.keep_trajectories && contacts.is_empty() {
        trace = Vec::new();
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
    let loc_report = feed.localization_report();
    let loc = loc_report.as_ref();
    Ok(RunResult {
        planner: opts.planner.name().into(),
        pedestrians: opts.pedestrians,
        seed: opts.seed,
        duration_s: duration,
        reached: reached_t.is_some(),
        collisions,
        first_collision_ego_speed_mps: contacts.first().map(|c| c.ego_speed_mps).unwrap_or(f64::NAN),
        first_collision_t_s: contacts.first().map(|c| c.t_s).unwrap_or(f64::NAN),
        avg_speed_mps: distance / reached_t.unwrap_or(sim.t_s()).max(1e-9),
        min_pedestrian_distance_m: min_ped,
        planner_p50_ms: quantile(&sorted, 0.5),
        planner_p99_ms: quantile(&sorted, 0.99),
        planner_max_ms: sorted.last().copied().unwrap_or(f64::NAN),
        cycles,
        braking_cycles: braking,
        fallback_cycles: fallback,
        committed_cycles: committed,
        max_chosen_slack_m: max_slack,
        compute_delay: opts.compute_delay.describe(),
        inputs: cfg.autonomy.tag(),
        localization_lateral_rms_m: loc.map_or(f64::NAN, |l| l.ndt_ekf.lateral_rms_m),
        localization_lateral_max_m: loc.map_or(f64::NAN, |l| l.ndt_ekf.lateral_max_m),
        localization_yaw_rms_deg: loc.map_or(f64::NAN, |l| l.ndt_ekf.yaw_rms_deg),
        localization_lost_s: loc.map_or(f64::NAN, |l| l.ndt_ekf.lost_s),
        localization: loc.cloned(),
        tracking: mot.map(|m| m.summary()),
        contacts,
        planner_ms,
        qp_ms,
        trace,
    })
}

/// CLEAR-MOT matches within this centre distance, metres (nuScenes'
/// tracking threshold).
pub const MOT_THRESHOLD_M: f64 = 2.0;
/// Pedestrians within this range of the ego are references, metres (the
/// stretch the planner's 7 s horizon covers at the reference speed, with a
/// margin).
pub const MOT_RANGE_M: f64 = 30.0;
/// CLEAR-MOT frames per second (the LiDAR rate).
pub const MOT_RATE_HZ: f64 = 10.0;

/// The true pedestrians within [`MOT_RANGE_M`] of `ego` and the tracks of
/// pedestrians (by class) within the same range, for CLEAR-MOT.
fn pedestrians_near(sim: &SimWorld, objects: &[Object], ego: Vec2) -> (Vec<MotObject>, Vec<MotObject>) {
    let near = |p: Vec2| p.dist(ego) <= MOT_RANGE_M;
    let of = |id: u32, p: Vec2, v: Vec2| MotObject {
        id,
        position: [p.x, p.y],
        velocity: [v.x, v.y],
    };
    let truth = sim
        .objects()
        .iter()
        .filter(|o| o.class == ActorClass::Pedestrian && near(o.pose.p))
        .map(|o| of(o.id, o.pose.p, o.velocity))
        .collect();
    let tracks = objects
        .iter()
        .filter(|o| o.class == ObjectClass::Pedestrian && near(o.pose.p))
        .map(|o| of(o.id, o.pose.p, o.velocity))
        .collect();
    (truth, tracks)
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
            committed_cycles: 0,
            max_chosen_slack_m: 0.0,
            compute_delay: ComputeDelay::Zero.describe(),
            inputs: crate::inputs::AutonomyInputs::default().tag(),
            localization_lateral_rms_m: f64::NAN,
            localization_lateral_max_m: f64::NAN,
            localization_yaw_rms_deg: f64::NAN,
            localization_lost_s: f64::NAN,
            localization: None,
            tracking: None,
            contacts: Vec::new(),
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

#[cfg(test)]
mod prediction_tests {
    use super::*;
    use crate::inputs::TRACK_ID0;
    use crate::planning::Cov2;

    #[test]
    fn the_prediction_at_contact_is_interpolated_between_steps_and_clamped() {
        let p = Prediction {
            id: 3,
            radius_m: 0.3,
            dynamic: true,
            mean: vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(2.0, 2.0)],
            cov: vec![Cov2::default(); 3],
        };
        let far = Vec2::new(50.0, 50.0);
        let at = |t| predicted_at(std::slice::from_ref(&p), 3, far, 10.0, 0.2, t).expect("predicted");
        assert!(at(10.1).dist(Vec2::new(0.5, 0.0)) < 1e-9);
        assert!(at(10.3).dist(Vec2::new(1.5, 1.0)) < 1e-9);
        assert!(at(99.0).dist(Vec2::new(2.0, 2.0)) < 1e-9);
        assert!(predicted_at(&[p], 4, Vec2::new(0.5, 0.0), 10.0, 0.2, 10.1).is_none());
    }

    /// Tracks carry their own ids: the one whose prediction is nearest the
    /// object, within the match distance, stands for it.
    #[test]
    fn with_tracks_the_nearest_prediction_within_the_match_distance_stands_for_the_object() {
        let track = |id, x: f64| Prediction {
            id,
            radius_m: 0.3,
            dynamic: true,
            mean: vec![Vec2::new(x, 0.0), Vec2::new(x + 1.0, 0.0)],
            cov: vec![Cov2::default(); 2],
        };
        let tracks = [track(TRACK_ID0 + 1, 0.0), track(TRACK_ID0 + 2, 3.0)];
        let near = predicted_at(&tracks, 17, Vec2::new(3.2, 0.4), 10.0, 0.2, 10.0).expect("matched");
        assert!(near.dist(Vec2::new(3.0, 0.0)) < 1e-9);
        assert!(predicted_at(&tracks, 17, Vec2::new(8.0, 0.0), 10.0, 0.2, 10.0).is_none());
        // A simulator id is never matched by distance.
        assert!(predicted_at(&[track(5, 0.0)], 17, Vec2::new(0.1, 0.0), 10.0, 0.2, 10.0).is_none());
    }
}
