//! Motion planning: T-MPC++ (topology-driven parallel trajectory
//! optimisation) and its baselines.
//!
//! - [`reference`]: the route centreline and the road corridor.
//! - [`prediction`]: constant-velocity Gaussian predictions of the actors.
//! - [`guidance`]: visibility-PRM in (x, y, t) and homotopy classes.
//! - [`mpc`]: chance-constrained MPC on the kinematic bicycle, SQP on clarabel.
//! - [`shield`]: shared control: an operator's command rolled forward against
//!   the predictions, braked when it would meet a pedestrian or cyclist.
//!
//! Everything here is pure and deterministic: no I/O, no clock. The only
//! threads are the planner's own scoped workers, whose results are collected
//! in slot order, so the outcome does not depend on scheduling.
pub mod autoware;
pub mod guidance;
pub mod mpc;
pub mod pass_ahead;
pub mod plan;
pub mod prediction;
pub mod reference;
pub mod shield;
pub mod tmpc;

pub use plan::{Candidate, Plan, Planner, PlanningInput, Trajectory};
pub use prediction::{actors_from_objects, predict, ActorState, Cov2, Prediction, PredictionParams};
pub use reference::Reference;

/// The planning horizon.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Horizon {
    /// Number of steps N.
    pub steps: usize,
    /// Step length, s.
    pub dt_s: f64,
}

/// Which planner drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerKind {
    /// T-MPC++: P guided planners plus the non-guided fallback.
    Tmpc,
    /// T-MPC: guided planners only.
    TmpcNofallback,
    /// One non-guided chance-constrained MPC.
    Lmpcc,
    /// Rule-based: follow the path, brake for obstacles in the corridor.
    Autoware,
    /// The foundation's pure-pursuit path tracker, no obstacle handling.
    Tracker,
}

impl PlannerKind {
    /// Name as in the configuration and the experiment tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tmpc => "tmpc",
            Self::TmpcNofallback => "tmpc-nofallback",
            Self::Lmpcc => "lmpcc",
            Self::Autoware => "autoware",
            Self::Tracker => "tracker",
        }
    }
}

impl std::str::FromStr for PlannerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [
            Self::Tmpc,
            Self::TmpcNofallback,
            Self::Lmpcc,
            Self::Autoware,
            Self::Tracker,
        ]
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| format!("unknown planner {s:?} (tmpc, tmpc-nofallback, lmpcc, autoware, tracker)"))
    }
}

/// `[planning.decision]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DecisionParams {
    /// Guided planners P.
    pub guided_planners: usize,
    /// Run the non-guided fallback planner too.
    pub fallback: bool,
    /// Cost factor for the class chosen last cycle.
    pub consistency_discount: f64,
    /// A plan may pass ahead of a moving pedestrian or cyclist (cross its
    /// path before it does) only at up to this multiple of the reference
    /// speed; 0 turns the rule off ([`pass_ahead`]).
    pub pass_ahead_speed_factor: f64,
}
