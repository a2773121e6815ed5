//! The Autoware-like rule-based baseline: follow the lane centre, shift
//! around static obstacles when the road has room, and stop before anything
//! predicted to be in the ego's corridor when the ego gets there.
//!
//! Tuned as the paper did, to avoid when it can: small lateral margins and
//! a check of the pedestrians' predicted positions at the ego's arrival
//! time, so a pedestrian about to leave the corridor does not stop the car.
use super::mpc::model::{ix, Bicycle, Input, State};
use super::mpc::EgoGeometry;
use super::plan::{Candidate, Plan, Planner, PlanningInput, Trajectory};
use super::Horizon;
use tandem_common::geometry::wrap_angle;

/// `[planning.autoware]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AutowareParams {
    /// Lateral margin beyond the ego's half width and the obstacle radius, m.
    pub lateral_margin_m: f64,
    /// Longitudinal margin around the ego body in the arrival check, m.
    pub longitudinal_margin_m: f64,
    /// Gap kept between the front bumper and the obstacle when stopping, m.
    pub stop_margin_m: f64,
    /// How far ahead in time the corridor is checked, s.
    pub check_horizon_s: f64,
    /// Deceleration of the stop profile, m/s².
    pub decel_mps2: f64,
    /// Acceleration limit, m/s².
    pub max_accel_mps2: f64,
    /// Obstacles slower than this are avoided by a lateral shift, m/s.
    pub static_speed_mps: f64,
    /// Extra lateral clearance of the avoidance shift, m.
    pub avoid_margin_m: f64,
    /// Distance over which the shift ramps in and out, m.
    pub avoid_ramp_m: f64,
    /// Pure-pursuit look-ahead: minimum, m.
    pub lookahead_min_m: f64,
    /// Pure-pursuit look-ahead: speed gain, s.
    pub lookahead_gain_s: f64,
    /// Road-wheel angle limit, rad: the drive-by-wire box's
    /// `dbw.ecu_emulator.max_steering_rad`, filled in by
    /// the agent's `VehicleConfig::load`.
    #[serde(skip_deserializing, default = "tandem_common::config::set_at_load")]
    pub max_steering_rad: f64,
    /// Steering-rate limit, rad/s.
    pub max_steering_rate_radps: f64,
}

/// The rule-based planner.
#[derive(Debug, Clone)]
pub struct AutowarePlanner {
    params: AutowareParams,
    horizon: Horizon,
    ego: EgoGeometry,
    model: Bicycle,
}

/// A lateral shift of the path over [s0, s1] (ramps included).
#[derive(Debug, Clone, Copy)]
struct Shift {
    s_in: f64,
    s_out: f64,
    offset_m: f64,
    ramp_m: f64,
}

impl Shift {
    fn at(&self, s: f64) -> f64 {
        let up = ((s - (self.s_in - self.ramp_m)) / self.ramp_m).clamp(0.0, 1.0);
        let down = (((self.s_out + self.ramp_m) - s) / self.ramp_m).clamp(0.0, 1.0);
        self.offset_m * up.min(down)
    }
}

impl AutowarePlanner {
    /// New planner.
    pub fn new(params: AutowareParams, horizon: Horizon, ego: EgoGeometry) -> Self {
        Self {
            params,
            horizon,
            ego,
            model: Bicycle {
                wheelbase_m: ego.wheelbase_m,
            },
        }
    }

    fn lateral_at(shifts: &[Shift], s: f64) -> f64 {
        shifts
            .iter()
            .map(|sh| sh.at(s))
            .fold(0.0, |a, b| if b.abs() > a.abs() { b } else { a })
    }
}

impl Planner for AutowarePlanner {
    fn name(&self) -> &'static str {
        "autoware"
    }

    fn reset(&mut self) {}

    fn plan(&mut self, input: &PlanningInput) -> Plan {
        let p = self.params;
        let path = &input.reference.path;
        let x0 = input.x0;
        let s0 = x0[ix::S];
        let half_w = 0.5 * self.ego.width_m;
        let front = self.ego.length_m - self.ego.rear_overhang_m;
        let back = self.ego.rear_overhang_m;
        let v_ref = input.reference_speed_mps;
        // 1. Static obstacles in the lane: shift around them if the road allows.
        let mut shifts = Vec::new();
        let mut stop_s = input.stop_s_m.unwrap_or(f64::INFINITY);
        for o in input.obstacles {
            let (Some(m0), Some(m1)) = (o.mean.first(), o.mean.last()) else {
                continue;
            };
            let t_h = self.horizon.steps as f64 * self.horizon.dt_s;
            if o.dynamic && m0.dist(*m1) / t_h > p.static_speed_mps {
                continue;
            }
            let pr = path.project(*m0, Some((s0, 60.0)));
            if pr.s < s0 - back || pr.s > s0 + 60.0 {
                continue;
            }
            let need = half_w + o.radius_m + p.lateral_margin_m;
            if pr.lateral.abs() >= need {
                continue;
            }
            let (right, left) = input.reference.bounds_at(pr.s);
            // Pass on the left if the road has room, else on the right, else stop.
            let clear = o.radius_m + half_w + p.avoid_margin_m;
            let (to_left, to_right) = (pr.lateral + clear, pr.lateral - clear);
            let offset = if to_left + half_w <= left {
                Some(to_left)
            } else if to_right - half_w >= right {
                Some(to_right)
            } else {
                None
            };
            match offset {
                Some(offset_m) => shifts.push(Shift {
                    s_in: pr.s - o.radius_m - front,
                    s_out: pr.s + o.radius_m + back,
                    offset_m,
                    ramp_m: p.avoid_ramp_m,
                }),
                None => stop_s = stop_s.min(pr.s - o.radius_m - p.stop_margin_m - front),
            }
        }
        // 2. Moving obstacles: where will they be when the ego gets there?
        let v_plan = x0[ix::V].max(v_ref).max(0.5);
        let steps = (p.check_horizon_s / self.horizon.dt_s).ceil() as usize;
        for o in input.obstacles {
            for k in 0..=steps.min(o.mean.len().saturating_sub(1)) {
                let t = k as f64 * self.horizon.dt_s;
                let pr = path.project(o.mean[k], Some((s0, 60.0)));
                if pr.s < s0 {
                    continue;
                }
                let lat = pr.lateral - Self::lateral_at(&shifts, pr.s);
                if lat.abs() >= half_w + o.radius_m + p.lateral_margin_m {
                    continue;
                }
                let s_ego = s0 + v_plan * t;
                let lo = s_ego - back - p.longitudinal_margin_m - o.radius_m;
                let hi = s_ego + front + p.longitudinal_margin_m + o.radius_m;
                if pr.s >= lo && pr.s <= hi {
                    stop_s = stop_s.min(pr.s - o.radius_m - p.stop_margin_m - front);
                    break;
                }
            }
        }
        // 3. Roll the kinematic model out along the (shifted) path.
        let dt = self.horizon.dt_s;
        let mut xs: Vec<State> = vec![x0];
        let mut us: Vec<Input> = Vec::with_capacity(self.horizon.steps);
        for _ in 0..self.horizon.steps {
            let x = *xs.last().expect("state");
            let s = path
                .project(tandem_common::geometry::Vec2::new(x[0], x[1]), Some((x[ix::S], 5.0)))
                .s;
            let look = p.lookahead_min_m + p.lookahead_gain_s * x[ix::V];
            let target = path.frenet_to_xy(s + look, Self::lateral_at(&shifts, s + look));
            let alpha = wrap_angle((target.y - x[1]).atan2(target.x - x[0]) - x[ix::PSI]);
            let delta = (2.0 * self.ego.wheelbase_m * alpha.sin() / look)
                .atan()
                .clamp(-p.max_steering_rad, p.max_steering_rad);
            let omega = ((delta - x[ix::DELTA]) / dt).clamp(-p.max_steering_rate_radps, p.max_steering_rate_radps);
            let gap = (stop_s - s).max(0.0);
            let v_target = v_ref.min((2.0 * p.decel_mps2 * gap).sqrt());
            let a = ((v_target - x[ix::V]) / dt).clamp(-p.decel_mps2.max(3.0), p.max_accel_mps2);
            let a = if x[ix::V] + a * dt < 0.0 { -x[ix::V] / dt } else { a };
            let u = [a, omega];
            xs.push(self.model.step(&x, &u, dt));
            us.push(u);
        }
        let trajectory = Trajectory {
            t0_s: input.t_s,
            dt_s: dt,
            states: xs,
            inputs: us,
        };
        let stopping = stop_s.is_finite() && input.stop_s_m.is_none_or(|g| stop_s < g);
        Plan {
            trajectory: trajectory.clone(),
            chosen: Some(0),
            braking: false,
            committed: false,
            candidates: vec![Candidate {
                slot: 0,
                guided: false,
                class_id: None,
                class_label: if stopping {
                    "stop".into()
                } else if shifts.is_empty() {
                    "follow".into()
                } else {
                    "avoid".into()
                },
                cost: 0.0,
                feasible: true,
                max_slack_m: 0.0,
                failure: None,
                trajectory,
            }],
            qp_times_s: Vec::new(),
            guidance_paths: 0,
        }
    }
}
