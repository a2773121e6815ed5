//! The virtual operator: a simulated human driver at the tower, so demos and
//! tests drive remotely without a person. It steers towards a look-ahead
//! point on the route (pure pursuit, a classic driver model), at a lateral
//! offset if asked, and works the pedals proportionally to the speed error.
//! It sees only what the tower receives (the vehicle's state and assistance
//! messages), and that late by its perception latency.
//!
//! Asked for help, it answers after its reaction time, passes the blocked
//! stretch on the opposing lane (the route at `assist.pass_offset_m`, with
//! tapers in and out), returns to the lane and hands back; a refused
//! hand-back is tried again while it drives on in the lane.
use super::{DriverInput, InputSource, OperatorRequest};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use tandem_common::geometry::{Polyline, Pose2, Vec2};
use tandem_common::msg::{AssistanceRequest, AssistanceStatus, Mode, VehicleState};
use tandem_common::tracking::{PurePursuit, PurePursuitParams};

/// Virtual-operator parameters (`[virtual_operator]` in `config/tower.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualOperatorParams {
    /// Speed the operator drives at, m/s.
    pub speed_mps: f64,
    /// Lateral offset from the lane centre, metres, positive left.
    pub lateral_offset_m: f64,
    /// Pedal gain, (m/s²) per (m/s) of speed error.
    pub pedal_gain_per_s: f64,
    /// Largest acceleration asked for, m/s².
    pub max_accel_mps2: f64,
    /// Largest deceleration asked for (positive), m/s².
    pub max_decel_mps2: f64,
    /// Steering model.
    pub pursuit: PurePursuitParams,
    /// Answering assistance requests.
    pub assist: AssistDriving,
}

/// How the virtual operator answers a request (`[virtual_operator.assist]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssistDriving {
    /// From seeing a request to accepting it, s.
    pub reaction_time_s: f64,
    /// The state the operator acts on is this old, s.
    pub perception_latency_s: f64,
    /// Lateral offset of the passing line (the opposing lane's centre), m, positive left.
    pub pass_offset_m: f64,
    /// Length of each lane change, m.
    pub pass_taper_m: f64,
    /// Kept on the passing line beyond the blocked stretch, m.
    pub pass_margin_m: f64,
    /// Speed while passing, m/s.
    pub pass_speed_mps: f64,
    /// Back in the lane within this lateral error before handing back, m.
    pub hand_back_lateral_m: f64,
    /// A refused hand-back is asked again after this long, s.
    pub hand_back_retry_s: f64,
}

/// What the operator is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Task {
    /// Not driving, or driving the route (control taken without a request).
    Route,
    /// Passing the stretch `[from, to]` of its path (arc length, m), then
    /// handing back.
    Pass { from_s_m: f64, to_s_m: f64 },
}

/// The virtual operator.
#[derive(Debug, Clone)]
pub struct VirtualOperator {
    params: VirtualOperatorParams,
    path: Polyline,
    pursuit: PurePursuit,
    /// An open request seen, and when.
    seen: Option<(AssistanceRequest, Instant)>,
    /// The request answered (accepted once, never twice).
    answered: Option<u64>,
    /// The stretch of the answered request on our path.
    stretch: Option<(f64, f64)>,
    task: Task,
    held: bool,
    /// States as received, with their receipt: the operator sees them late.
    delay: VecDeque<(Instant, VehicleState)>,
    pending: Vec<OperatorRequest>,
    next_hand_back: Option<Instant>,
}

impl VirtualOperator {
    /// Drives along `path`.
    pub fn new(params: VirtualOperatorParams, path: Polyline) -> Self {
        Self {
            params,
            pursuit: PurePursuit::new(params.pursuit),
            path,
            seen: None,
            answered: None,
            stretch: None,
            task: Task::Route,
            held: false,
            delay: VecDeque::new(),
            pending: Vec::new(),
            next_hand_back: None,
        }
    }

    /// The state `perception_latency_s` old (the oldest kept before that).
    fn perceived(&mut self, now: Instant, state: Option<&VehicleState>) -> Option<VehicleState> {
        if let Some(s) = state {
            if self.delay.back().is_none_or(|(_, b)| b.t_s != s.t_s) {
                self.delay.push_back((now, s.clone()));
            }
        }
        let latency = Duration::from_secs_f64(self.params.assist.perception_latency_s);
        while self.delay.len() > 1 && self.delay[1].0 + latency <= now {
            self.delay.pop_front();
        }
        self.delay.front().map(|(_, s)| s.clone())
    }

    /// The passing line's offset at arc length `s_m`.
    fn offset_at(&self, s_m: f64) -> f64 {
        let Task::Pass { from_s_m, to_s_m } = self.task else {
            return self.params.lateral_offset_m;
        };
        let a = &self.params.assist;
        let (start, end) = (from_s_m - a.pass_taper_m, to_s_m + a.pass_margin_m);
        let share = if s_m < from_s_m {
            (s_m - start) / a.pass_taper_m
        } else if s_m <= end {
            1.0
        } else {
            1.0 - (s_m - end) / a.pass_taper_m
        };
        self.params.lateral_offset_m + share.clamp(0.0, 1.0) * a.pass_offset_m
    }

    /// The blocked stretch of `r` on our path: its arc lengths are on the
    /// vehicle's route, moved onto ours through where the vehicle stood.
    fn stretch_on_our_path(&self, r: &AssistanceRequest) -> (f64, f64) {
        let pose = r.pose.unwrap_or_default();
        let shift = self.path.project(Vec2::new(pose.x_m, pose.y_m), None).s - r.route_progress_m;
        let (from, to) = match r.blocked_to_s_m > r.blocked_from_s_m {
            true => (r.blocked_from_s_m, r.blocked_to_s_m),
            // Nothing named: pass what lies just ahead.
            false => (r.route_progress_m + 5.0, r.route_progress_m + 15.0),
        };
        (from + shift, to + shift)
    }

    /// After the pass, back in the lane: hand back (again after a refusal).
    fn maybe_hand_back(&mut self, now: Instant, s: &VehicleState, progress_m: f64, lateral_m: f64) {
        let Task::Pass { to_s_m, .. } = self.task else {
            return;
        };
        let a = self.params.assist;
        let passed = progress_m > to_s_m + a.pass_margin_m + a.pass_taper_m;
        let due = self.next_hand_back.is_none_or(|t| now >= t);
        if passed && lateral_m.abs() <= a.hand_back_lateral_m && s.mode == Mode::Remote as i32 && due {
            self.pending.push(OperatorRequest::ReleaseToAutonomy);
            self.next_hand_back = Some(now + Duration::from_secs_f64(a.hand_back_retry_s));
        }
    }
}

impl InputSource for VirtualOperator {
    fn name(&self) -> &'static str {
        "virtual-operator"
    }

    fn sample(&mut self, _t_s: f64, state: Option<&VehicleState>) -> DriverInput {
        let now = Instant::now();
        let Some(s) = self.perceived(now, state) else {
            return DriverInput {
                accel_mps2: -self.params.max_decel_mps2.min(1.0),
                ..Default::default()
            };
        };
        let pose = s.pose.unwrap_or_default();
        let pose = Pose2 {
            p: Vec2::new(pose.x_m, pose.y_m),
            yaw: pose.yaw_rad,
        };
        let p = self.params;
        let lookahead_m = p.pursuit.lookahead_min_m + p.pursuit.lookahead_gain_s * s.speed_mps.max(0.0);
        let here = self.path.project(pose.p, None);
        let offset = self.offset_at(here.s + lookahead_m);
        let out = self.pursuit.steer(&self.path, pose, s.speed_mps, offset);
        let speed = match self.task {
            Task::Pass { .. } => p.assist.pass_speed_mps,
            Task::Route => p.speed_mps,
        };
        self.maybe_hand_back(now, &s, out.progress_m, out.lateral_error_m);
        // Slow down towards the end of the route like a driver would.
        let target = speed.min((2.0 * 1.0 * (out.remaining_m - 1.0).max(0.0)).sqrt());
        let accel = (p.pedal_gain_per_s * (target - s.speed_mps)).clamp(-p.max_decel_mps2, p.max_accel_mps2);
        DriverInput {
            steering_rad: out.steering_rad,
            accel_mps2: accel,
            ..Default::default()
        }
    }

    fn requests(&mut self) -> Vec<OperatorRequest> {
        let react = Duration::from_secs_f64(self.params.assist.reaction_time_s);
        let due = self
            .seen
            .as_ref()
            .filter(|(r, at)| !self.held && self.answered != Some(r.request_id) && at.elapsed() >= react)
            .map(|(r, _)| r.clone());
        if let Some(r) = due {
            self.answered = Some(r.request_id);
            self.stretch = Some(self.stretch_on_our_path(&r));
            self.pending.push(OperatorRequest::AcceptAssistance);
        }
        std::mem::take(&mut self.pending)
    }

    fn assistance(&mut self, r: &AssistanceRequest) {
        let open = r.status == AssistanceStatus::Open as i32;
        let known = self.seen.as_ref().is_some_and(|(s, _)| s.request_id == r.request_id);
        match (open, known) {
            (true, false) => self.seen = Some((r.clone(), Instant::now())),
            // Taken by another tower, or cleared: nothing to answer.
            (false, true) => self.seen = None,
            _ => {}
        }
    }

    fn control_changed(&mut self, held: bool) {
        self.held = held;
        self.next_hand_back = None;
        self.task = match (held, self.stretch.take()) {
            (true, Some((from_s_m, to_s_m))) => Task::Pass { from_s_m, to_s_m },
            _ => Task::Route,
        };
    }

    fn release_refused(&mut self, reason: &str) {
        tracing::info!(reason, "virtual operator: hand-back refused, driving on in the lane");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TowerConfig;
    use tandem_common::lanelet2::LaneletMap;
    use tandem_common::msg::{AssistanceReason, Pose2D};

    /// The shipped operator on `blocked-lane`'s route of the town map.
    fn operator() -> (VirtualOperator, Polyline) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let cfg = TowerConfig::load(&root.join("config/tower.toml"), &[]).unwrap();
        let map = LaneletMap::load(&root.join("config/maps/tandem_town.osm"), None).unwrap();
        let (_, path) = map.route_or_longest(&[2001, 2002, 2003, 2004]).unwrap();
        let mut params = cfg.virtual_operator.params;
        params.assist.perception_latency_s = 0.0;
        params.assist.reaction_time_s = 0.0;
        (VirtualOperator::new(params, path.clone()), path)
    }

    fn state_at(path: &Polyline, s: f64, lateral: f64, speed: f64, t_s: f64) -> VehicleState {
        let p = path.frenet_to_xy(s, lateral);
        VehicleState {
            t_s,
            pose: Some(Pose2D {
                x_m: p.x,
                y_m: p.y,
                yaw_rad: path.heading_at(s),
            }),
            speed_mps: speed,
            mode: Mode::Remote as i32,
            ..Default::default()
        }
    }

    fn request(path: &Polyline, id: u64, at_s: f64) -> AssistanceRequest {
        let p = path.frenet_to_xy(at_s, 0.0);
        AssistanceRequest {
            request_id: id,
            reason: AssistanceReason::Stuck as i32,
            status: AssistanceStatus::Open as i32,
            route_progress_m: at_s,
            pose: Some(Pose2D {
                x_m: p.x,
                y_m: p.y,
                yaw_rad: 0.0,
            }),
            blocked_from_s_m: 30.0,
            blocked_to_s_m: 47.0,
            ..Default::default()
        }
    }

    #[test]
    fn answers_an_open_request_once_then_drives_out_past_the_stretch_and_back_and_hands_back() {
        let (mut vo, path) = operator();
        let r = request(&path, 4, 20.0);
        vo.assistance(&r);
        assert_eq!(vo.requests(), vec![OperatorRequest::AcceptAssistance]);
        assert!(vo.requests().is_empty(), "answered once");
        vo.control_changed(true);
        // Standing at the request: it drives off, steering left towards
        // the opposing lane.
        let i = vo.sample(0.0, Some(&state_at(&path, 20.0, 0.0, 0.0, 1.0)));
        assert!(i.accel_mps2 > 0.5, "{i:?}");
        assert!(
            vo.offset_at(30.0) > 3.4 && vo.offset_at(50.0) > 3.4,
            "on the opposing lane along the stretch"
        );
        assert!(
            vo.offset_at(15.0) < 0.1 && vo.offset_at(70.0) < 0.1,
            "in the lane before and after"
        );
        let i = vo.sample(0.1, Some(&state_at(&path, 25.0, 0.5, 2.5, 1.1)));
        assert!(i.steering_rad > 0.05, "steers out: {i:?}");
        assert!(vo.requests().is_empty(), "no hand-back on the way");
        // Along the stretch and past it (the driver sees the car move on):
        // no hand-back until back in the lane beyond it, then one, and not
        // again before the retry time.
        for (i, s) in (26..=63).enumerate() {
            let lateral = if s < 60 { 3.5 } else { 0.1 };
            vo.sample(
                0.2 + 0.1 * i as f64,
                Some(&state_at(&path, s as f64, lateral, 2.5, 1.2 + 0.1 * i as f64)),
            );
            assert!(vo.requests().is_empty(), "no hand-back at {s} m");
        }
        vo.sample(5.0, Some(&state_at(&path, 65.0, 0.1, 2.5, 6.0)));
        assert_eq!(vo.requests(), vec![OperatorRequest::ReleaseToAutonomy]);
        vo.sample(5.1, Some(&state_at(&path, 65.3, 0.1, 2.5, 6.1)));
        assert!(vo.requests().is_empty(), "not before the retry time");
    }

    #[test]
    fn a_request_taken_by_another_tower_is_not_answered() {
        let (mut vo, path) = operator();
        vo.params.assist.reaction_time_s = 10.0;
        let mut r = request(&path, 5, 20.0);
        vo.assistance(&r);
        r.status = AssistanceStatus::Accepted as i32;
        vo.assistance(&r);
        vo.params.assist.reaction_time_s = 0.0;
        assert!(vo.requests().is_empty());
    }
}
