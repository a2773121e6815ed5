use super::*;
use crate::assist::{triggers::worst_std_m, Closing, Observation, Reason, Trigger};
use tandem_common::geometry::wrap_angle;

/// The triggers are assessed at this interval (the objects and the plans
/// change at 10 Hz), s.
const ASSESS_PERIOD_S: f64 = 0.1;

impl<S: SensorSource> VehicleCore<S> {
    /// Assesses the assistance triggers (`Autonomous`) or whether the open
    /// request's cause cleared (`AssistanceRequested`), at most every
    /// [`ASSESS_PERIOD_S`]; marks when autonomy moves again after a hand-back.
    pub(super) fn assess_assistance(&mut self, now_s: f64) {
        let mode = self.mode();
        if now_s - self.assessed_t_s < ASSESS_PERIOD_S - 1e-9
            || !matches!(mode, Mode::Autonomous | Mode::AssistanceRequested)
        {
            return;
        }
        self.assessed_t_s = now_s;
        // Before the first estimate the car stands by design, not stuck.
        let Some(ego) = self.feed.ego(&self.sensors, &self.ego) else {
            return;
        };
        let objects = self.feed.objects(&self.sensors, &ego);
        let progress_m = self.path.project(ego.pose.p, Some((self.progress_m, 10.0))).s;
        let remaining_m = self.path.length() - progress_m;
        let obs = Observation {
            t_s: now_s,
            speed_mps: self.ego.speed_mps,
            progress_m,
            at_goal: self.goal_reached || remaining_m <= self.params.autonomy.goal_tolerance_m,
            path: &self.path,
            objects: &objects,
            position_std_m: self.position_std_m(),
            plan: self.plan_verdict.take(),
        };
        self.assist.standing(now_s, self.standstill());
        match mode {
            Mode::Autonomous => {
                if let Some(t) = self.assist.monitor.observe(&obs) {
                    self.ask_for_help(t, ego.pose, progress_m);
                }
                self.assist.autonomy_speed(now_s, self.ego.speed_mps);
            }
            _ => {
                let reason = self.assist.active().map(|(_, r)| r);
                if let Some(r) = reason.filter(|r| self.assist.monitor.cleared(*r, &obs)) {
                    self.raise(Event::AssistanceCleared, Some(r.as_str()), None);
                }
            }
        }
    }

    /// The EKF's position uncertainty, 1-sigma along its worst axis, m.
    fn position_std_m(&self) -> Option<f64> {
        self.feed.estimate().map(|e| {
            let [xx, xy, yy, _] = e.pose_cov;
            worst_std_m([xx, xy, yy])
        })
    }

    /// Opens a request for `t`, the vehicle at `pose` and `progress_m`: a
    /// soft cause holds in `AssistanceRequested`; a hard one (already in
    /// SafeStop) keeps it.
    pub(super) fn ask_for_help(&mut self, t: Trigger, pose: tandem_common::geometry::Pose2, progress_m: f64) {
        if !t.reason.holds_in_safe_stop() {
            let detail = format!("{}: {}", t.reason.as_str(), t.detail);
            self.raise(Event::AssistanceNeeded, Some(&detail), None);
        }
        let (reason, detail) = (t.reason, t.detail.clone());
        let id = self.assist.raise(self.t_s, t, pose, progress_m, self.mode());
        tracing::warn!(request = id, reason = reason.as_str(), detail, "ASSISTANCE REQUESTED");
    }

    /// A hard stop of the watchdog (`PlanStale`, `LocalizationLost`) that
    /// just put the car in SafeStop: ask for help from there.
    pub(super) fn ask_from_safe_stop(&mut self, reason: Reason, detail: &str) {
        let pose = self.ego.pose;
        let t = Trigger {
            reason,
            detail: detail.to_owned(),
            blocking: Vec::new(),
            stretch: None,
        };
        self.ask_for_help(t, pose, self.progress_m);
    }

    /// What the request being worked on does when the mode changes to `to`
    /// by `event`: accepted at a grant (by the acquire), ended at a return
    /// to autonomy or the safety driver's take-over. Every change restarts
    /// the triggers' timers.
    pub(super) fn assistance_on_mode(&mut self, event: Event, to: Mode) {
        self.assist.monitor.reset();
        let how = match (to, event) {
            (Mode::Manual, _) => Closing::Driver,
            (Mode::Autonomous, Event::AssistanceCleared) => Closing::Cancelled,
            (Mode::Autonomous, Event::ReleasedToAutonomy) => Closing::HandedBack,
            (Mode::Autonomous, _) => Closing::Resumed,
            _ => {
                self.assist.holding_in(to);
                return;
            }
        };
        self.assist.close(self.t_s, how);
    }

    /// Whether autonomy can take over from the operator now: localized
    /// (tracking, within the uncertainty bound), on the route (position and
    /// heading) and, with a planner, driving a fresh feasible plan (planned
    /// in the shadow of the remote driving).
    pub(super) fn hand_back_check(&self) -> Result<(), Refusal> {
        let p = self.params.assistance;
        let ego = self.feed.ego(&self.sensors, &self.ego).ok_or(Refusal::NotLocalized)?;
        let too_uncertain = self.position_std_m().is_some_and(|s| s > p.max_position_std_m);
        if self.localization_lost_s().is_some() || too_uncertain {
            return Err(Refusal::NotLocalized);
        }
        let on = self.path.project(ego.pose.p, None);
        let heading_off_deg = wrap_angle(ego.pose.yaw - on.heading).abs().to_degrees();
        if on.lateral.abs() > p.max_hand_back_lateral_m || heading_off_deg > p.max_hand_back_heading_deg {
            return Err(Refusal::OffRoute(format!(
                "{:.1} m from the route, heading {heading_off_deg:.0}° off",
                on.lateral.abs()
            )));
        }
        if let Some(l) = &self.autonomy {
            let limit_s = self.params.max_plan_age_ms as f64 * 1e-3;
            let a = l.autonomy();
            let fresh = a.plan().is_some_and(|plan| !plan.braking) && a.plan_age_s(self.t_s) <= limit_s;
            if !(l.alive() && fresh) {
                return Err(Refusal::NoFeasiblePlan);
            }
        }
        Ok(())
    }

    /// The request being worked on as a message, when one is due (a change,
    /// or an open request's repeat), stamped `stamp_ns`.
    pub fn assistance_msg(&mut self, stamp_ns: u64) -> Option<tandem_common::msg::AssistanceRequest> {
        self.assist.message(self.t_s, stamp_ns, &self.id)
    }

    /// Every assistance request so far, with its times.
    pub fn assistance_records(&self) -> &[crate::assist::AssistanceRecord] {
        self.assist.records()
    }

    /// The request being worked on (open or accepted): (id, reason).
    pub fn assistance_active(&self) -> Option<(u64, Reason)> {
        self.assist.active()
    }
}
