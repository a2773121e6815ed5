//! Autonomous driving with a planner: predictions from the objects, plan
//! requests at the replanning rate, and the trajectory tracker in between.
//!
//! Pure and stepped with explicit time like the algorithms it combines. It
//! hands out [`PlanRequest`]s for a planner that runs elsewhere and takes
//! the plans back with [`Autonomy::accept`]; [`crate::plan_loop`] is the
//! one loop that does both around a planner inline or on a thread.
use crate::control::{ActuatorCommand, TrajectoryTracker, TrajectoryTrackerParams};
use crate::planning::actors_from_objects;
use crate::planning::autoware::{AutowareParams, AutowarePlanner};
use crate::planning::guidance::GuidanceParams;
use crate::planning::mpc::model::State;
use crate::planning::mpc::{EgoGeometry, MpcParams};
use crate::planning::tmpc::TmpcPlanner;
use crate::planning::{
    predict, DecisionParams, Horizon, Plan, Planner, PlannerKind, PlanningInput, Prediction, PredictionParams,
    Reference,
};
use crate::sim::EgoParams;
use tandem_common::geometry::Vec2;
use tandem_types::{EgoState, Object};

/// `[planning]` of `config/vehicle.toml`: the planning loop (planner, rate,
/// lead) and the parameters of the planners and the tracker it runs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlanningConfig {
    /// The planner `vehicle run` drives with.
    pub planner: PlannerKind,
    /// Replanning rate, Hz.
    pub replan_hz: f64,
    /// How far ahead of its request a plan starts, ms: the planner plans
    /// from where the car will be when the plan can take over (its compute
    /// time later), and the obstacles from where they will be. 0: from the
    /// request instant.
    pub plan_lead_ms: f64,
    /// Horizon.
    pub horizon: Horizon,
    /// Predictions.
    pub prediction: PredictionParams,
    /// Every MPC slot.
    pub mpc: MpcParams,
    /// Parallel planners and decision.
    pub decision: DecisionParams,
    /// The guidance planner.
    pub guidance: GuidanceParams,
    /// The rule-based baseline.
    pub autoware: AutowareParams,
    /// Following the plan between replans.
    pub tracking: TrajectoryTrackerParams,
}

/// The ego body from the simulator's (or the car's) parameters.
pub fn ego_geometry(e: &EgoParams) -> EgoGeometry {
    EgoGeometry {
        wheelbase_m: e.wheelbase_m,
        length_m: e.length_m,
        width_m: e.width_m,
        rear_overhang_m: e.rear_overhang_m,
    }
}

/// Builds the planner `kind` (`None` for the path tracker). `workers`
/// threads solve the parallel MPCs.
pub fn make_planner(
    kind: PlannerKind,
    cfg: &PlanningConfig,
    ego: EgoGeometry,
    workers: usize,
) -> Option<Box<dyn Planner>> {
    let d = cfg.decision;
    let tmpc = |name, decision: DecisionParams| -> Box<dyn Planner> {
        Box::new(TmpcPlanner::new(
            name,
            cfg.horizon,
            cfg.mpc,
            cfg.guidance,
            decision,
            ego,
            workers,
        ))
    };
    match kind {
        PlannerKind::Tmpc => Some(tmpc("tmpc", DecisionParams { fallback: true, ..d })),
        PlannerKind::TmpcNofallback => Some(tmpc("tmpc-nofallback", DecisionParams { fallback: false, ..d })),
        PlannerKind::Lmpcc => Some(tmpc(
            "lmpcc",
            DecisionParams {
                guided_planners: 0,
                fallback: true,
                ..d
            },
        )),
        PlannerKind::Autoware => Some(Box::new(AutowarePlanner::new(cfg.autoware, cfg.horizon, ego))),
        PlannerKind::Tracker => None,
    }
}

/// What a planner needs for one cycle, owned (it may cross threads).
#[derive(Debug, Clone)]
pub struct PlanRequest {
    /// Planning time, s.
    pub t_s: f64,
    /// Ego state.
    pub x0: State,
    /// Predictions.
    pub obstacles: Vec<Prediction>,
}

/// Planner-driven autonomy.
pub struct Autonomy {
    cfg: PlanningConfig,
    tracker: TrajectoryTracker,
    reference: Reference,
    reference_speed_mps: f64,
    stop_s_m: Option<f64>,
    plan: Option<Plan>,
    /// The predictions the plan being driven was planned around.
    driving: Vec<Prediction>,
    next_plan_t_s: f64,
    progress_m: f64,
    pending: bool,
    /// Last reset (start, or a hand-back): plans requested before it are
    /// dropped, and without a plan since, the plan age counts from it.
    reset_t_s: f64,
}

impl std::fmt::Debug for Autonomy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Autonomy")
            .field("next_plan_t_s", &self.next_plan_t_s)
            .finish()
    }
}

impl Autonomy {
    /// Autonomy along `reference` at `reference_speed_mps`, stopping at
    /// `stop_s_m` if given.
    pub fn new(cfg: PlanningConfig, reference: Reference, reference_speed_mps: f64, stop_s_m: Option<f64>) -> Self {
        Self {
            tracker: TrajectoryTracker::new(cfg.tracking),
            cfg,
            reference,
            reference_speed_mps,
            stop_s_m,
            plan: None,
            driving: Vec::new(),
            next_plan_t_s: 0.0,
            progress_m: 0.0,
            pending: false,
            reset_t_s: 0.0,
        }
    }

    /// The reference.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The last plan.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// The predictions the plan being driven was planned around.
    pub fn driving_predictions(&self) -> &[Prediction] {
        &self.driving
    }

    /// Forgets the plan (after a mode change), and finds the ego at `ego` on the whole route again.
    pub fn reset(&mut self, t_s: f64, ego: Vec2) {
        self.plan = None;
        self.driving.clear();
        self.next_plan_t_s = t_s;
        self.pending = false;
        self.reset_t_s = t_s;
        self.progress_m = self.reference.path.project(ego, None).s;
    }

    /// A plan is due at `t_s` (and none is being computed).
    pub fn due(&self, t_s: f64) -> bool {
        t_s + 1e-9 >= self.next_plan_t_s && !self.pending
    }

    /// The request for a plan at `t_s`, when one is due. It plans for
    /// `t_s + planning.plan_lead_ms`: the ego state forecast along the plan
    /// being driven (offset by the present tracking error), the actors moved
    /// on at their velocities.
    pub fn request(&mut self, t_s: f64, ego: &EgoState, objects: &[Object]) -> Option<PlanRequest> {
        if !self.due(t_s) {
            return None;
        }
        self.next_plan_t_s = t_s + 1.0 / self.cfg.replan_hz;
        self.progress_m = self.reference.path.project(ego.pose.p, Some((self.progress_m, 10.0))).s;
        let lead = self.lead_s();
        let now = model_state(ego, self.progress_m);
        let x0 = forecast(self.plan.as_ref(), now, t_s, lead, self.cfg.mpc.brake_decel_mps2);
        let mut actors = actors_from_objects(objects, &self.cfg.prediction);
        for a in actors.iter_mut().filter(|a| a.dynamic) {
            a.advance(lead);
        }
        let obstacles = predict(
            &actors,
            self.cfg.horizon.steps,
            self.cfg.horizon.dt_s,
            &self.cfg.prediction,
        );
        Some(PlanRequest {
            t_s: t_s + lead,
            x0,
            obstacles,
        })
    }

    fn lead_s(&self) -> f64 {
        self.cfg.plan_lead_ms * 1e-3
    }

    /// Marks a request as handed out: no new one until [`Autonomy::accept`].
    pub fn mark_pending(&mut self) {
        self.pending = true;
    }

    /// Runs `planner` on `req` (the same code inline or on a thread).
    pub fn run(
        planner: &mut dyn Planner,
        reference: &Reference,
        speed: f64,
        stop: Option<f64>,
        req: &PlanRequest,
    ) -> Plan {
        planner.plan(&PlanningInput {
            t_s: req.t_s,
            x0: req.x0,
            reference,
            reference_speed_mps: speed,
            stop_s_m: stop,
            obstacles: &req.obstacles,
        })
    }

    /// Reference speed and stop point (for [`Autonomy::run`] elsewhere).
    pub fn targets(&self) -> (f64, Option<f64>) {
        (self.reference_speed_mps, self.stop_s_m)
    }

    /// A plan computed elsewhere around `obstacles`; whether it takes over.
    /// One requested before the last reset was planned for a vehicle that
    /// has moved on since: dropped.
    pub fn accept(&mut self, plan: Plan, obstacles: Vec<Prediction>) -> bool {
        if plan.trajectory.t0_s - self.lead_s() + 1e-9 < self.reset_t_s {
            return false;
        }
        self.pending = false;
        self.plan = Some(plan);
        self.driving = obstacles;
        true
    }

    /// Age at `t_s` of the plan being driven, from the time it was requested
    /// (without a plan since the last reset: from that reset), s.
    pub fn plan_age_s(&self, t_s: f64) -> f64 {
        t_s - self
            .plan
            .as_ref()
            .map_or(self.reset_t_s, |p| p.trajectory.t0_s - self.lead_s())
    }

    /// Arc length along the route the last request started from, m.
    pub fn progress_m(&self) -> f64 {
        self.progress_m
    }

    /// Tracks the current plan.
    pub fn track(&self, t_s: f64, ego: &EgoState) -> ActuatorCommand {
        match &self.plan {
            Some(p) => self.tracker.command(&p.trajectory, t_s, ego.pose, ego.speed_mps),
            None => ActuatorCommand {
                steering_rad: ego.steering_rad,
                accel_mps2: -self.cfg.mpc.brake_decel_mps2,
            },
        }
    }
}

/// `ego` at route arc length `s_m` as the planning model's state.
pub fn model_state(ego: &EgoState, s_m: f64) -> State {
    [
        ego.pose.p.x,
        ego.pose.p.y,
        ego.pose.yaw,
        ego.speed_mps,
        ego.steering_rad,
        s_m,
    ]
}

/// The ego state `lead_s` after `t_s`, from the state `now`: along `plan`
/// (what the tracker will follow meanwhile) shifted by the present error to
/// it; without a plan, braking straight at `brake_decel_mps2` (what
/// [`Autonomy::track`] commands then).
fn forecast(plan: Option<&Plan>, now: State, t_s: f64, lead_s: f64, brake_decel_mps2: f64) -> State {
    use crate::planning::mpc::model::ix;
    if lead_s <= 0.0 {
        return now;
    }
    match plan {
        Some(p) => {
            let (a, b) = (p.trajectory.state_at(t_s), p.trajectory.state_at(t_s + lead_s));
            let mut x = now;
            for i in [ix::X, ix::Y, ix::PSI, ix::DELTA, ix::S] {
                x[i] = now[i] + (b[i] - a[i]);
            }
            x[ix::V] = (now[ix::V] + (b[ix::V] - a[ix::V])).max(0.0);
            x
        }
        None => {
            let v = now[ix::V];
            let t = lead_s.min(v / brake_decel_mps2.max(1e-9));
            let d = v * t - 0.5 * brake_decel_mps2 * t * t;
            let mut x = now;
            x[ix::X] += d * now[ix::PSI].cos();
            x[ix::Y] += d * now[ix::PSI].sin();
            x[ix::S] += d;
            x[ix::V] = (v - brake_decel_mps2 * t).max(0.0);
            x
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::Trajectory;

    fn plan_straight(v: f64) -> Plan {
        let states = (0..=10)
            .map(|k| [v * 0.2 * k as f64, 0.0, 0.0, v, 0.0, v * 0.2 * k as f64])
            .collect();
        Plan {
            trajectory: Trajectory {
                t0_s: 1.0,
                dt_s: 0.2,
                states,
                inputs: vec![[0.0, 0.0]; 10],
            },
            chosen: None,
            braking: false,
            committed: false,
            candidates: vec![],
            qp_times_s: vec![],
            guidance_paths: 0,
        }
    }

    #[test]
    fn the_forecast_follows_the_plan_from_where_the_car_is() {
        let p = plan_straight(2.0);
        // The car is 0.3 m left of the plan, 0.2 s into it.
        let now = [0.4, 0.3, 0.0, 2.0, 0.0, 0.4];
        let x = forecast(Some(&p), now, 1.2, 0.1, 4.0);
        assert!((x[0] - 0.6).abs() < 1e-9 && (x[1] - 0.3).abs() < 1e-9, "{x:?}");
        assert!((x[5] - 0.6).abs() < 1e-9);
        assert_eq!(forecast(Some(&p), now, 1.2, 0.0, 4.0), now);
    }

    #[test]
    fn without_a_plan_the_forecast_brakes_to_a_stop_and_no_further() {
        let now = [0.0, 0.0, 0.0, 0.2, 0.0, 5.0];
        let x = forecast(None, now, 0.0, 0.1, 4.0);
        // Stops after 0.05 s and 5 mm.
        assert!(x[3].abs() < 1e-12);
        assert!((x[0] - 0.005).abs() < 1e-9 && (x[5] - 5.005).abs() < 1e-9, "{x:?}");
    }
}
