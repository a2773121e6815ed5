//! When the autonomy needs a human: each trigger is a condition on what
//! the autonomy sees (its objects, its ego estimate, its plans) that must
//! hold for its configured time. Evaluated while `Autonomous`; while a
//! request is open, the same conditions decide whether its cause cleared.
use super::{AssistParams, Reason};
use tandem_common::geometry::Polyline;
use tandem_types::{Object, ObjectClass};

/// Speed below which a pedestrian or cyclist counts as standing, m/s.
const STANDING_MPS: f64 = 0.3;

/// What a plan that just took over says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanVerdict {
    /// It has a feasible candidate (it is not the braking fallback).
    pub feasible: bool,
    /// It drives on (its speed rises above `moving_speed_mps` within its horizon).
    pub moves: bool,
}

/// One step's view, as the core has it.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Vehicle time, s.
    pub t_s: f64,
    /// Measured speed, m/s.
    pub speed_mps: f64,
    /// Arc length along the route, m.
    pub progress_m: f64,
    /// At the goal (within tolerance): standing there is not being stuck.
    pub at_goal: bool,
    /// The route.
    pub path: &'a Polyline,
    /// What the autonomy plans around.
    pub objects: &'a [Object],
    /// The EKF's position uncertainty, 1-sigma along its worst axis, m
    /// (`None` on the oracle or before the first estimate).
    pub position_std_m: Option<f64>,
    /// A plan took over in this step.
    pub plan: Option<PlanVerdict>,
}

/// A trigger that fired: why, for the operator, and what blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Trigger {
    /// Why.
    pub reason: Reason,
    /// For the operator.
    pub detail: String,
    /// Ids of the objects on the path ahead.
    pub blocking: Vec<u32>,
    /// The stretch of route they cover, arc length, m.
    pub stretch: Option<(f64, f64)>,
}

/// An object on the path ahead: where along and across the route.
#[derive(Debug, Clone, Copy)]
struct OnPath<'a> {
    object: &'a Object,
    s_m: f64,
    /// Lateral offset of the centre, m, positive left.
    lateral_m: f64,
    /// Its speed across the route, m/s, positive left.
    lateral_speed_mps: f64,
    radius_m: f64,
}

/// Persistence timers and the last plan's verdict.
#[derive(Debug, Clone)]
pub struct Monitor {
    params: AssistParams,
    /// Progress anchor of the stuck timer: (time, arc length).
    anchor: Option<(f64, f64)>,
    infeasible_run: u32,
    last_plan: Option<PlanVerdict>,
    since: [Option<f64>; 3],
    clear_since: Option<f64>,
}

/// Indices of the persistence timers.
const LOC: usize = 0;
const UNKNOWN: usize = 1;
const TRACK: usize = 2;

impl Monitor {
    /// A monitor with `params`.
    pub fn new(params: AssistParams) -> Self {
        Self {
            params,
            anchor: None,
            infeasible_run: 0,
            last_plan: None,
            since: [None; 3],
            clear_since: None,
        }
    }

    /// The thresholds.
    pub fn params(&self) -> &AssistParams {
        &self.params
    }

    /// Forgets every timer (a mode change: what held before no longer counts).
    pub fn reset(&mut self) {
        *self = Self::new(self.params);
    }

    /// One autonomous step: the first trigger that fires, by priority
    /// (localization, then the path ahead, then progress).
    pub fn observe(&mut self, o: &Observation) -> Option<Trigger> {
        let ahead = self.on_path(o);
        if let Some(v) = o.plan {
            self.last_plan = Some(v);
            self.infeasible_run = if v.feasible { 0 } else { self.infeasible_run + 1 };
        }
        let p = self.params;
        let std = o.position_std_m.filter(|s| *s > p.max_position_std_m);
        if let Some(s) = self.persisted(LOC, std.is_some(), o.t_s) {
            let std = std.unwrap_or_default();
            return Some(trigger(
                Reason::LocalizationUncertain,
                format!("position uncertain by {std:.2} m (1-sigma) for {s:.1} s"),
                &[],
            ));
        }
        let unknown = self.unknown_ahead(&ahead, o.progress_m);
        if self.persisted(UNKNOWN, !unknown.is_empty(), o.t_s).is_some() {
            let d = unknown
                .iter()
                .map(|a| a.s_m - o.progress_m)
                .fold(f64::INFINITY, f64::min);
            return Some(trigger(
                Reason::UnknownObjectOnPath,
                format!("unclassified object on the path {d:.0} m ahead"),
                &ahead,
            ));
        }
        let uncertain = self.uncertain_tracks(&ahead);
        if self.persisted(TRACK, !uncertain.is_empty(), o.t_s).is_some() {
            return Some(trigger(
                Reason::UncertainTrack,
                format!("{} track(s) on the path too uncertain to plan around", uncertain.len()),
                &ahead,
            ));
        }
        if self.infeasible_run >= p.infeasible_plans {
            return Some(trigger(
                Reason::NoFeasiblePlan,
                format!("no feasible plan for {} plans in a row", self.infeasible_run),
                &ahead,
            ));
        }
        self.stuck(o, &ahead)
    }

    /// While a request for `reason` is open: whether its cause has been gone
    /// for `clear_after_s`. The hard causes never clear by themselves.
    pub fn cleared(&mut self, reason: Reason, o: &Observation) -> bool {
        if let Some(v) = o.plan {
            self.last_plan = Some(v);
        }
        let ahead = self.on_path(o);
        let p = self.params;
        let gone = match reason {
            Reason::PlanStale | Reason::LocalizationLost => false,
            Reason::Stuck => {
                ahead.iter().all(|a| moving(a.object)) && self.last_plan.is_none_or(|v| v.feasible && v.moves)
            }
            Reason::NoFeasiblePlan => self.last_plan.is_some_and(|v| v.feasible),
            Reason::LocalizationUncertain => o.position_std_m.is_none_or(|s| s < 0.8 * p.max_position_std_m),
            Reason::UnknownObjectOnPath => self.unknown_ahead(&ahead, o.progress_m).is_empty(),
            Reason::UncertainTrack => self.uncertain_tracks(&ahead).is_empty(),
        };
        if !gone {
            self.clear_since = None;
            return false;
        }
        let since = *self.clear_since.get_or_insert(o.t_s);
        o.t_s - since >= p.clear_after_s
    }

    /// The stuck trigger: no progress for `stuck_after_s`, not at the goal,
    /// and nobody on the path who is about to leave it.
    fn stuck(&mut self, o: &Observation, ahead: &[OnPath]) -> Option<Trigger> {
        let p = self.params;
        let waiting = ahead.iter().any(|a| self.clears_soon(a));
        let (t0, s0) = *self.anchor.get_or_insert((o.t_s, o.progress_m));
        if o.at_goal || waiting || o.progress_m > s0 + p.stuck_progress_m {
            self.anchor = Some((o.t_s, o.progress_m));
            return None;
        }
        let still_s = o.t_s - t0;
        if still_s < p.stuck_after_s {
            return None;
        }
        let detail = match ahead.len() {
            0 => format!("no progress for {still_s:.1} s, nothing on the path"),
            n => format!("no progress for {still_s:.1} s; {n} object(s) on the path ahead"),
        };
        Some(trigger(Reason::Stuck, detail, ahead))
    }

    /// The objects whose footprint reaches into the corridor ahead.
    fn on_path<'a>(&self, o: &Observation<'a>) -> Vec<OnPath<'a>> {
        let p = self.params;
        let (from, to) = (o.progress_m, o.progress_m + p.lookahead_m);
        o.objects
            .iter()
            .filter_map(|obj| {
                let pr = o.path.project(obj.pose.p, Some((0.5 * (from + to), p.lookahead_m)));
                let radius_m = obj.footprint.bounding_radius_m();
                let inside = pr.s + radius_m >= from
                    && pr.s - radius_m <= to
                    && pr.lateral.abs() - radius_m <= p.corridor_half_width_m;
                let normal = pr.heading + std::f64::consts::FRAC_PI_2;
                inside.then_some(OnPath {
                    object: obj,
                    s_m: pr.s,
                    lateral_m: pr.lateral,
                    lateral_speed_mps: obj.velocity.x * normal.cos() + obj.velocity.y * normal.sin(),
                    radius_m,
                })
            })
            .collect()
    }

    /// A pedestrian or cyclist who, at their velocity across the route,
    /// leaves the corridor within `crossing_clear_s`.
    fn clears_soon(&self, a: &OnPath) -> bool {
        if !moving(a.object) || a.lateral_speed_mps.abs() < 1e-3 {
            return false;
        }
        let edge = self.params.corridor_half_width_m + a.radius_m;
        let to_go = edge - a.lateral_m * a.lateral_speed_mps.signum();
        to_go / a.lateral_speed_mps.abs() <= self.params.crossing_clear_s
    }

    /// The unclassified objects on the path within `unknown_ahead_m` of `progress_m`.
    fn unknown_ahead<'a>(&self, ahead: &[OnPath<'a>], progress_m: f64) -> Vec<OnPath<'a>> {
        ahead
            .iter()
            .filter(|a| a.object.class == ObjectClass::Unknown && a.s_m - progress_m <= self.params.unknown_ahead_m)
            .copied()
            .collect()
    }

    fn uncertain_tracks<'a>(&self, ahead: &[OnPath<'a>]) -> Vec<OnPath<'a>> {
        ahead
            .iter()
            .filter(|a| {
                a.object
                    .uncertainty
                    .is_some_and(|u| worst_std_m(u.position_cov) > self.params.max_track_std_m)
            })
            .copied()
            .collect()
    }

    /// How long condition `i` has held at `t_s`, once that is at least
    /// `persist_s` (`None` otherwise; a false condition restarts it).
    fn persisted(&mut self, i: usize, holds: bool, t_s: f64) -> Option<f64> {
        if !holds {
            self.since[i] = None;
            return None;
        }
        let held = t_s - *self.since[i].get_or_insert(t_s);
        (held >= self.params.persist_s).then_some(held)
    }
}

/// A pedestrian or cyclist walking or riding (standing ones block like obstacles).
fn moving(o: &Object) -> bool {
    o.class.is_dynamic() && o.velocity.norm() >= STANDING_MPS
}

/// 1-sigma along the worst axis of a 2-D covariance (xx, xy, yy), m.
pub fn worst_std_m([xx, xy, yy]: [f64; 3]) -> f64 {
    let mean = 0.5 * (xx + yy);
    let r = (0.25 * (xx - yy).powi(2) + xy * xy).sqrt();
    (mean + r).max(0.0).sqrt()
}

fn trigger(reason: Reason, detail: String, ahead: &[OnPath]) -> Trigger {
    let stretch = ahead.iter().fold(None, |acc: Option<(f64, f64)>, a| {
        let (lo, hi) = (a.s_m - a.radius_m, a.s_m + a.radius_m);
        Some(acc.map_or((lo, hi), |(l, h)| (l.min(lo), h.max(hi))))
    });
    Trigger {
        reason,
        detail,
        blocking: ahead.iter().map(|a| a.object.id).collect(),
        stretch,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::geometry::{Pose2, Vec2};
    use tandem_types::{Footprint, Uncertainty};

    fn params() -> AssistParams {
        AssistParams {
            stuck_after_s: 10.0,
            stuck_progress_m: 0.5,
            crossing_clear_s: 3.0,
            infeasible_plans: 30,
            max_position_std_m: 0.5,
            max_track_std_m: 2.0,
            lookahead_m: 30.0,
            corridor_half_width_m: 1.5,
            unknown_ahead_m: 15.0,
            persist_s: 1.0,
            clear_after_s: 2.0,
            repeat_s: 1.0,
            max_hand_back_lateral_m: 1.0,
            max_hand_back_heading_deg: 30.0,
            moving_speed_mps: 0.5,
        }
    }

    fn road() -> Polyline {
        Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(200.0, 0.0)]).unwrap()
    }

    fn object(id: u32, class: ObjectClass, x: f64, y: f64, vy: f64) -> Object {
        Object {
            id,
            class,
            pose: Pose2 {
                p: Vec2::new(x, y),
                yaw: 0.0,
            },
            velocity: Vec2::new(0.0, vy),
            footprint: Footprint::Disc { radius_m: 0.3 },
            height_m: 1.0,
            uncertainty: None,
        }
    }

    /// Steps `m` from `t0` for `secs` at 10 Hz with the car standing at
    /// `progress` and `objects` around; the first trigger and when.
    fn stand(
        m: &mut Monitor,
        t0: f64,
        secs: f64,
        objects: &[Object],
        std: Option<f64>,
        plan: Option<PlanVerdict>,
    ) -> Option<(f64, Trigger)> {
        let path = road();
        (1..=(secs * 10.0).round() as usize).find_map(|i| {
            let t_s = t0 + i as f64 * 0.1;
            let o = Observation {
                t_s,
                speed_mps: 0.0,
                progress_m: 20.0,
                at_goal: false,
                path: &path,
                objects,
                position_std_m: std,
                plan,
            };
            m.observe(&o).map(|t| (t_s, t))
        })
    }

    #[test]
    fn standing_still_with_a_barrier_ahead_is_stuck_after_the_time_with_what_blocks() {
        let mut m = Monitor::new(params());
        let barrier = object(7, ObjectClass::Barrier, 28.0, 0.5, 0.0);
        let far = object(8, ObjectClass::Barrier, 60.0, 0.0, 0.0);
        let beside = object(9, ObjectClass::Car, 25.0, 4.0, 0.0);
        let (t, trig) = stand(&mut m, 0.0, 12.0, &[barrier, far, beside], None, None).expect("stuck");
        assert!((t - 10.1).abs() < 0.05, "fired at {t}");
        assert_eq!(trig.reason, Reason::Stuck);
        assert_eq!(
            trig.blocking,
            vec![7],
            "only the barrier on the path within the look-ahead"
        );
        let (lo, hi) = trig.stretch.unwrap();
        assert!((lo - 27.7).abs() < 1e-6 && (hi - 28.3).abs() < 1e-6, "{lo} {hi}");
    }

    #[test]
    fn a_pedestrian_about_to_clear_the_path_is_waited_for_but_one_standing_on_it_is_not() {
        // Walking across at 1.2 m/s from the centre: out of the corridor in 1.5 s.
        let walking = object(3, ObjectClass::Pedestrian, 25.0, 0.0, 1.2);
        let mut m = Monitor::new(params());
        assert!(stand(&mut m, 0.0, 15.0, &[walking], None, None).is_none());
        // Crossing very slowly (0.4 m/s: 4.5 s to clear): not about to clear.
        let slow = object(3, ObjectClass::Pedestrian, 25.0, 0.0, 0.4);
        let mut m = Monitor::new(params());
        assert!(stand(&mut m, 0.0, 15.0, &[slow], None, None).is_some());
        let standing = object(3, ObjectClass::Pedestrian, 25.0, 0.0, 0.0);
        let mut m = Monitor::new(params());
        let (_, t) = stand(&mut m, 0.0, 15.0, &[standing], None, None).unwrap();
        assert_eq!((t.reason, t.blocking), (Reason::Stuck, vec![3]));
    }

    #[test]
    fn progress_or_the_goal_restart_the_stuck_timer() {
        let path = road();
        let mut m = Monitor::new(params());
        let obs = |t_s: f64, progress_m: f64, at_goal: bool| Observation {
            t_s,
            speed_mps: 0.1,
            progress_m,
            at_goal,
            path: &path,
            objects: &[],
            position_std_m: None,
            plan: None,
        };
        // Creeping 0.06 m/s: 0.6 m every 10 s, so never stuck.
        for i in 0..300 {
            let t = i as f64 * 0.1;
            assert!(m.observe(&obs(t, 10.0 + 0.006 * i as f64, false)).is_none(), "{t}");
        }
        let mut m = Monitor::new(params());
        for i in 0..300 {
            assert!(m.observe(&obs(i as f64 * 0.1, 190.0, true)).is_none());
        }
    }

    #[test]
    fn infeasible_plans_in_a_row_trigger_and_a_feasible_one_restarts_the_count() {
        let infeasible = Some(PlanVerdict {
            feasible: false,
            moves: false,
        });
        let mut m = Monitor::new(params());
        let (t, trig) = stand(&mut m, 0.0, 5.0, &[], None, infeasible).unwrap();
        assert_eq!(trig.reason, Reason::NoFeasiblePlan);
        assert!((t - 3.0).abs() < 0.05, "30 plans at 10 Hz: {t}");
        let mut m = Monitor::new(params());
        assert!(stand(&mut m, 0.0, 2.9, &[], None, infeasible).is_none());
        let feasible = Some(PlanVerdict {
            feasible: true,
            moves: true,
        });
        assert!(stand(&mut m, 2.9, 0.1, &[], None, feasible).is_none());
        assert!(
            stand(&mut m, 3.0, 2.9, &[], None, infeasible).is_none(),
            "counted from 0 again"
        );
    }

    #[test]
    fn an_uncertain_position_triggers_once_it_persists() {
        let mut m = Monitor::new(params());
        assert!(stand(&mut m, 0.0, 0.9, &[], Some(0.8), None).is_none());
        assert!(
            stand(&mut m, 0.9, 0.1, &[], Some(0.3), None).is_none(),
            "a good estimate restarts it"
        );
        let (t, trig) = stand(&mut m, 1.0, 3.0, &[], Some(0.8), None).unwrap();
        assert_eq!(trig.reason, Reason::LocalizationUncertain);
        assert!((t - 2.1).abs() < 0.05, "{t}");
        assert!(trig.detail.contains("0.80 m"), "{}", trig.detail);
    }

    #[test]
    fn an_unknown_object_close_on_the_path_triggers_and_one_further_or_beside_does_not() {
        let near = object(4, ObjectClass::Unknown, 30.0, 1.0, 0.0);
        let (_, trig) = stand(&mut Monitor::new(params()), 0.0, 2.0, &[near], None, None).unwrap();
        assert_eq!((trig.reason, trig.blocking), (Reason::UnknownObjectOnPath, vec![4]));
        let far = object(4, ObjectClass::Unknown, 40.0, 0.0, 0.0);
        let beside = object(5, ObjectClass::Unknown, 25.0, -2.5, 0.0);
        assert!(stand(&mut Monitor::new(params()), 0.0, 2.0, &[far, beside], None, None).is_none());
    }

    #[test]
    fn a_track_too_uncertain_on_the_path_triggers() {
        let mut ped = object(6, ObjectClass::Pedestrian, 30.0, 0.0, 0.0);
        ped.uncertainty = Some(Uncertainty {
            position_cov: [1.0, 0.0, 2.5 * 2.5],
            velocity_cov: [0.0; 3],
        });
        let (_, trig) = stand(&mut Monitor::new(params()), 0.0, 2.0, &[ped], None, None).unwrap();
        assert_eq!((trig.reason, trig.blocking), (Reason::UncertainTrack, vec![6]));
        ped.uncertainty.as_mut().unwrap().position_cov = [1.0, 0.0, 1.0];
        assert!(stand(&mut Monitor::new(params()), 0.0, 2.0, &[ped], None, None).is_none());
    }

    /// The car standing at 20 m at `t_s`.
    fn standing<'a>(path: &'a Polyline, t_s: f64, objects: &'a [Object], plan: Option<PlanVerdict>) -> Observation<'a> {
        Observation {
            t_s,
            speed_mps: 0.0,
            progress_m: 20.0,
            at_goal: false,
            path,
            objects,
            position_std_m: None,
            plan,
        }
    }

    #[test]
    fn a_stuck_request_clears_once_the_path_is_free_and_the_plan_moves_for_the_time() {
        let path = road();
        let blocked = [object(7, ObjectClass::Barrier, 28.0, 0.5, 0.0)];
        let go = Some(PlanVerdict {
            feasible: true,
            moves: true,
        });
        let mut m = Monitor::new(params());
        assert!(!m.cleared(Reason::Stuck, &standing(&path, 0.0, &blocked, go)));
        assert!(!m.cleared(Reason::Stuck, &standing(&path, 1.0, &[], go)));
        assert!(!m.cleared(Reason::Stuck, &standing(&path, 2.9, &[], None)));
        assert!(m.cleared(Reason::Stuck, &standing(&path, 3.0, &[], None)), "2 s free");
        // A plan that would still not move keeps it open.
        let mut m = Monitor::new(params());
        let stay = Some(PlanVerdict {
            feasible: true,
            moves: false,
        });
        assert!(!m.cleared(Reason::Stuck, &standing(&path, 0.0, &[], stay)));
        assert!(!m.cleared(Reason::Stuck, &standing(&path, 5.0, &[], None)));
        // The hard causes never clear by themselves.
        let mut m = Monitor::new(params());
        assert!(!m.cleared(Reason::PlanStale, &standing(&path, 0.0, &[], go)));
        assert!(!m.cleared(Reason::PlanStale, &standing(&path, 9.0, &[], go)));
    }

    #[test]
    fn worst_axis_std_of_a_covariance() {
        assert!((worst_std_m([4.0, 0.0, 1.0]) - 2.0).abs() < 1e-12);
        assert!((worst_std_m([1.0, 1.0, 1.0]) - 2f64.sqrt()).abs() < 1e-12);
    }
}
