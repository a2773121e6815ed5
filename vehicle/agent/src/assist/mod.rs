//! Remote assistance on the vehicle: when the autonomy needs a human
//! ([`triggers`]), and the request it keeps open until a tower answers or
//! the cause clears ([`request`]). [pure]: the core feeds the time and what
//! the autonomy sees; the agent publishes the request.
//!
//! Design note: `vehicle/agent/src/assist/README.md`.
pub mod request;
pub mod triggers;

pub use request::{Assistance, AssistanceRecord, Closing};
pub use triggers::{Monitor, Observation, PlanVerdict, Trigger};

use tandem_common::msg::AssistanceReason;

/// `[core.assistance]` in `config/vehicle.toml`: each trigger's threshold.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AssistParams {
    /// Stuck: this long without `stuck_progress_m` of route progress while
    /// autonomous, s.
    pub stuck_after_s: f64,
    /// Progress that counts as moving on, m.
    pub stuck_progress_m: f64,
    /// A pedestrian or cyclist on the path who leaves it within this long
    /// (at their velocity) is waited for, not reported, s.
    pub crossing_clear_s: f64,
    /// No feasible plan for this many plans in a row (at 10 Hz: 3 s).
    pub infeasible_plans: u32,
    /// The EKF's position uncertainty (1-sigma along its worst axis)
    /// beyond this, m.
    pub max_position_std_m: f64,
    /// A track on the path with a position uncertainty (1-sigma, worst
    /// axis) beyond this, m.
    pub max_track_std_m: f64,
    /// The path ahead: this far along the route from the rear axle, m.
    pub lookahead_m: f64,
    /// ... and this far either side of the route, from the object's edge, m.
    pub corridor_half_width_m: f64,
    /// An unclassified object on the path triggers within this distance, m.
    pub unknown_ahead_m: f64,
    /// The perception and localization triggers must hold this long, s.
    pub persist_s: f64,
    /// A request is cancelled once its cause has been gone this long, s.
    pub clear_after_s: f64,
    /// An open request is sent again at this interval, s.
    pub repeat_s: f64,
    /// Hand-back to autonomy only this close to the route (rear axle), m.
    pub max_hand_back_lateral_m: f64,
    /// ... and with a heading this close to the route's, degrees.
    pub max_hand_back_heading_deg: f64,
    /// Autonomy counts as moving again after a hand-back above this speed, m/s.
    pub moving_speed_mps: f64,
}

/// Why the vehicle asks for help, typed (the wire's [`AssistanceReason`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// No progress for `stuck_after_s` while autonomous.
    Stuck,
    /// `infeasible_plans` plans in a row without a feasible candidate.
    NoFeasiblePlan,
    /// The plan-age watchdog fired (the vehicle is in SafeStop).
    PlanStale,
    /// The localizer lost its NDT match for too long (SafeStop).
    LocalizationLost,
    /// The EKF's position uncertainty is beyond `max_position_std_m`.
    LocalizationUncertain,
    /// An unclassified object on the path within `unknown_ahead_m`.
    UnknownObjectOnPath,
    /// A track on the path uncertain beyond `max_track_std_m`.
    UncertainTrack,
}

impl Reason {
    /// Every reason, for exhaustive tests.
    pub const ALL: [Reason; 7] = [
        Reason::Stuck,
        Reason::NoFeasiblePlan,
        Reason::PlanStale,
        Reason::LocalizationLost,
        Reason::LocalizationUncertain,
        Reason::UnknownObjectOnPath,
        Reason::UncertainTrack,
    ];

    /// On the wire.
    pub fn wire(self) -> AssistanceReason {
        match self {
            Reason::Stuck => AssistanceReason::Stuck,
            Reason::NoFeasiblePlan => AssistanceReason::NoFeasiblePlan,
            Reason::PlanStale => AssistanceReason::PlanStale,
            Reason::LocalizationLost => AssistanceReason::LocalizationLost,
            Reason::LocalizationUncertain => AssistanceReason::LocalizationUncertain,
            Reason::UnknownObjectOnPath => AssistanceReason::UnknownObjectOnPath,
            Reason::UncertainTrack => AssistanceReason::UncertainTrack,
        }
    }

    /// Stable name (the wire's, as `tandem_common::msg::assistance_reason_name`).
    pub fn as_str(self) -> &'static str {
        tandem_common::msg::assistance_reason_name(self.wire() as i32)
    }

    /// The hard causes: the vehicle is in SafeStop (the plan-age watchdog,
    /// the localizer lost), which only a tower's grant or the safety driver
    /// leaves; the others hold in `AssistanceRequested` and may clear by
    /// themselves.
    pub fn holds_in_safe_stop(self) -> bool {
        matches!(self, Reason::PlanStale | Reason::LocalizationLost)
    }
}
