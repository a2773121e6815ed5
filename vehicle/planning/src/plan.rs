//! What every planner takes and returns.
use super::mpc::model::State;
use super::{Prediction, Reference};
pub use tandem_types::Trajectory;

/// One planning cycle's input.
#[derive(Debug, Clone, Copy)]
pub struct PlanningInput<'a> {
    /// Planning time, s.
    pub t_s: f64,
    /// Ego state: rear axle x, y, heading, speed, road-wheel angle, and
    /// progress along the reference.
    pub x0: State,
    /// Reference path and corridor.
    pub reference: &'a Reference,
    /// Reference speed, m/s.
    pub reference_speed_mps: f64,
    /// Arc length to stop at, if any, m.
    pub stop_s_m: Option<f64>,
    /// Predicted obstacles.
    pub obstacles: &'a [Prediction],
}

/// One planner slot's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Slot index (guided slots first, the fallback last).
    pub slot: usize,
    /// Guided by a guidance trajectory (else the non-guided planner).
    pub guided: bool,
    /// Homotopy class id (stable across cycles), if known.
    pub class_id: Option<u64>,
    /// Human label of the class.
    pub class_label: String,
    /// Objective value.
    pub cost: f64,
    /// Solved within tolerance.
    pub feasible: bool,
    /// Largest slack used, m.
    pub max_slack_m: f64,
    /// Why it failed, if it did.
    pub failure: Option<String>,
    /// The trajectory.
    pub trajectory: Trajectory,
}

/// A planning cycle's decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The trajectory to drive.
    pub trajectory: Trajectory,
    /// Index of the chosen candidate; `None` with `braking`.
    pub chosen: Option<usize>,
    /// Nothing was feasible: the braking trajectory (or, with `committed`,
    /// the previous plan continued).
    pub braking: bool,
    /// Nothing was feasible and every braking trajectory would meet an
    /// obstacle's predicted path sooner than a way on (the previous plan
    /// continued, or an infeasible candidate's rollout): that is driven.
    pub committed: bool,
    /// Every slot's result.
    pub candidates: Vec<Candidate>,
    /// Clarabel's solve time of every QP this cycle, s.
    pub qp_times_s: Vec<f64>,
    /// Guidance trajectories found.
    pub guidance_paths: usize,
}

impl Plan {
    /// The chosen candidate.
    pub fn chosen(&self) -> Option<&Candidate> {
        self.chosen.and_then(|i| self.candidates.get(i))
    }

    /// Label of the chosen class ("braking" when braking).
    pub fn class_label(&self) -> String {
        match self.chosen() {
            Some(c) => c.class_label.clone(),
            None if self.committed => "committed".into(),
            None if self.braking => "braking".into(),
            None => String::new(),
        }
    }
}

/// A motion planner.
pub trait Planner: Send {
    /// Name as in the experiment tables.
    fn name(&self) -> &'static str;
    /// One planning cycle.
    fn plan(&mut self, input: &PlanningInput) -> Plan;
    /// Forgets everything carried between cycles.
    fn reset(&mut self);
}
