//! Chance-constrained model-predictive contouring control (LMPCC) on the
//! kinematic bicycle, solved by sequential quadratic programming with
//! clarabel.
//!
//! One [`Mpc`] is one planner slot: it keeps its last solution to warm-start
//! the next cycle (real-time iteration: a few SQP iterations per cycle from
//! the shifted previous solution or a guidance trajectory). Guided slots
//! linearise every obstacle constraint about their guidance trajectory,
//! which is the homotopy constraint: the half-plane that separates the
//! obstacle from the guidance trajectory keeps the plan on that side.
//!
//! Soft constraints carry one slack per stage (metres) shared by the road
//! and obstacle rows; its maximum is reported and a plan whose slack exceeds
//! `slack_tolerance_m` is infeasible.
pub mod chance;
pub mod model;
pub mod qp;

use crate::{Horizon, Prediction, Reference, Trajectory};
use clarabel::solver::DefaultSettings;
use model::{ix, Bicycle, Input, State, NU, NX};
use qp::QpBuilder;
use tandem_common::geometry::Vec2;

/// Parameters of one MPC (`[planning.mpc]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MpcParams {
    /// Discs covering the ego body along its centreline.
    pub discs: usize,
    /// Speed bounds, m/s.
    pub max_speed_mps: f64,
    /// Acceleration bound, m/s².
    pub max_accel_mps2: f64,
    /// Deceleration bound (positive), m/s².
    pub max_decel_mps2: f64,
    /// Road-wheel angle bound, rad: the drive-by-wire box's
    /// `dbw.ecu_emulator.max_steering_rad`, filled in by
    /// the agent's `VehicleConfig::load`.
    #[serde(skip_deserializing, default = "tandem_common::config::set_at_load")]
    pub max_steering_rad: f64,
    /// Steering-rate bound, rad/s.
    pub max_steering_rate_radps: f64,
    /// Weight of the squared contouring (lateral) error, 1/m².
    pub w_contour: f64,
    /// Weight of the squared lag error, 1/m².
    pub w_lag: f64,
    /// Weight of the squared speed error, s²/m².
    pub w_velocity: f64,
    /// Weight of the squared acceleration, s⁴/m².
    pub w_accel: f64,
    /// Weight of the squared steering rate, s²/rad².
    pub w_steering_rate: f64,
    /// Weight of the squared road-wheel angle, 1/rad².
    pub w_steering: f64,
    /// Multiplier of the contouring and lag weights at the last stage
    /// (terminal / path-preview term).
    pub terminal_factor: f64,
    /// Linear slack weight, 1/m.
    pub w_slack_linear: f64,
    /// Quadratic slack weight, 1/m².
    pub w_slack_quadratic: f64,
    /// A plan using more slack than this is infeasible, m.
    pub slack_tolerance_m: f64,
    /// Risk ε of each chance constraint.
    pub risk: f64,
    /// Most obstacles constrained (nearest first).
    pub max_obstacles: usize,
    /// Obstacles further than this from the ego now are ignored, m.
    pub obstacle_range_m: f64,
    /// Obstacle rows the iterate clears by more than this are left out of
    /// the QP unless its solution violates them (exact screening), m.
    pub obstacle_screen_m: f64,
    /// SQP iterations per cycle.
    pub sqp_iterations: usize,
    /// SQP stops early when no state moves more than this, (SI units).
    pub sqp_tolerance: f64,
    /// Interior-point iteration limit per QP.
    pub qp_max_iterations: u32,
    /// Comfortable deceleration of the speed profile towards a stop point, m/s².
    pub stop_decel_mps2: f64,
    /// Deceleration of the braking trajectory, m/s².
    pub brake_decel_mps2: f64,
    /// Decelerations tried when nothing is feasible, as fractions of
    /// `brake_decel_mps2` (the safest braking trajectory is driven).
    pub braking_decel_fractions: [f64; 3],
    /// Steering rate of the turning braking trajectories, rad/s.
    pub braking_steering_rate_radps: f64,
}

/// The ego body the planner protects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoGeometry {
    /// Wheelbase, m.
    pub wheelbase_m: f64,
    /// Body length, m.
    pub length_m: f64,
    /// Body width, m.
    pub width_m: f64,
    /// Rear overhang (rear axle to rear bumper), m.
    pub rear_overhang_m: f64,
}

impl EgoGeometry {
    /// Offset of the body centre ahead of the rear axle, m.
    pub fn centre_offset_m(&self) -> f64 {
        0.5 * self.length_m - self.rear_overhang_m
    }

    /// `n` disc centres (offsets ahead of the rear axle, m) and the common
    /// radius that covers the body rectangle.
    pub fn discs(&self, n: usize) -> (Vec<f64>, f64) {
        let n = n.max(1);
        let seg = self.length_m / n as f64;
        let offs = (0..n).map(|i| -self.rear_overhang_m + (i as f64 + 0.5) * seg).collect();
        let r = ((0.5 * seg).powi(2) + (0.5 * self.width_m).powi(2)).sqrt();
        (offs, r)
    }
}

/// One planning problem.
#[derive(Debug, Clone, Copy)]
pub struct MpcProblem<'a> {
    /// Current state (its `s` is the ego's progress along the reference).
    pub x0: State,
    /// Reference path and road corridor.
    pub reference: &'a Reference,
    /// Reference speed, m/s.
    pub reference_speed_mps: f64,
    /// Arc length to come to a stop at, if any, m.
    pub stop_s_m: Option<f64>,
    /// Obstacle predictions over the horizon.
    pub obstacles: &'a [Prediction],
    /// Guidance trajectory (body-centre positions at k = 0..=N) for a
    /// guided slot: warm start and homotopy linearisation.
    pub guidance: Option<&'a [Vec2]>,
    /// Warm-start from the guidance even when a previous solution exists
    /// (the slot's class changed).
    pub reinitialise: bool,
}

/// The result of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSolution {
    /// States at k = 0..=N (the nonlinear rollout of `inputs` from x0).
    pub states: Vec<State>,
    /// Inputs at k = 0..N−1.
    pub inputs: Vec<Input>,
    /// Objective value (without slack terms).
    pub cost: f64,
    /// Largest slack used, m.
    pub max_slack_m: f64,
    /// Largest difference between the QP states and the rollout (dynamics
    /// defect of the last linearisation).
    pub dynamics_defect: f64,
    /// Every QP solved and the slack within tolerance.
    pub feasible: bool,
    /// SQP iterations run.
    pub sqp_iterations: usize,
    /// Clarabel's solve time of each QP, s.
    pub qp_times_s: Vec<f64>,
    /// Why it is infeasible, if it is.
    pub failure: Option<String>,
    /// Smallest clearance margin along the plan over all obstacle chance
    /// constraints: aᵀ(p − μ) − r − κ√(aᵀΣa), m (infinite without obstacles).
    pub min_margin_m: f64,
}

/// One MPC planner slot.
#[derive(Debug, Clone)]
pub struct Mpc {
    params: MpcParams,
    horizon: Horizon,
    model: Bicycle,
    disc_offsets: Vec<f64>,
    disc_radius_m: f64,
    centre_offset_m: f64,
    kappa: f64,
    last: Option<MpcSolution>,
}

/// One inequality row gᵀx ≤ b, sparse.
type Row = (Vec<(usize, f64)>, f64);

/// How far a left-out obstacle row may be exceeded before it is added
/// (solver tolerance), m.
const SCREEN_TOLERANCE: f64 = 1e-6;

fn dot(g: &[(usize, f64)], x: &[f64]) -> f64 {
    g.iter().map(|&(i, v)| v * x[i]).sum()
}

/// Variable layout: states, inputs, slacks.
#[derive(Debug, Clone, Copy)]
struct Layout {
    n: usize,
}

impl Layout {
    fn x(&self, k: usize, i: usize) -> usize {
        k * NX + i
    }
    fn u(&self, k: usize, j: usize) -> usize {
        NX * (self.n + 1) + k * NU + j
    }
    fn slack(&self, k: usize) -> usize {
        NX * (self.n + 1) + NU * self.n + (k - 1)
    }
    fn len(&self) -> usize {
        NX * (self.n + 1) + NU * self.n + self.n
    }
    /// The variable vector of states `xs` and inputs `us`, slacks at zero.
    fn pack(&self, xs: &[State], us: &[Input]) -> Vec<f64> {
        let mut v = vec![0.0; self.len()];
        for (k, x) in xs.iter().enumerate() {
            for (i, xi) in x.iter().enumerate() {
                v[self.x(k, i)] = *xi;
            }
        }
        for (k, u) in us.iter().enumerate() {
            for (j, uj) in u.iter().enumerate() {
                v[self.u(k, j)] = *uj;
            }
        }
        v
    }
}

fn heading_vec(psi: f64) -> (Vec2, Vec2) {
    (Vec2::new(psi.cos(), psi.sin()), Vec2::new(-psi.sin(), psi.cos()))
}

impl Mpc {
    /// A planner slot.
    pub fn new(params: MpcParams, horizon: Horizon, ego: EgoGeometry) -> Self {
        let (disc_offsets, disc_radius_m) = ego.discs(params.discs);
        Self {
            params,
            horizon,
            model: Bicycle {
                wheelbase_m: ego.wheelbase_m,
            },
            disc_offsets,
            disc_radius_m,
            centre_offset_m: ego.centre_offset_m(),
            kappa: chance::probit(1.0 - params.risk),
            last: None,
        }
    }

    /// Parameters.
    pub fn params(&self) -> &MpcParams {
        &self.params
    }

    /// Forgets the warm start.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Radius of each ego disc, m.
    pub fn disc_radius_m(&self) -> f64 {
        self.disc_radius_m
    }

    /// Disc centre offsets ahead of the rear axle, m.
    pub fn disc_offsets_m(&self) -> &[f64] {
        &self.disc_offsets
    }

    /// The model.
    pub fn model(&self) -> &Bicycle {
        &self.model
    }

    /// Φ⁻¹(1 − ε).
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    fn v_ref(&self, pb: &MpcProblem, s: f64) -> f64 {
        let v = pb.reference_speed_mps.min(self.params.max_speed_mps);
        match pb.stop_s_m {
            Some(stop) => v.min((2.0 * self.params.stop_decel_mps2 * (stop - s).max(0.0)).sqrt()),
            None => v,
        }
    }

    /// Initial guess from a guidance trajectory of body-centre points.
    fn guess_from_guidance(&self, pb: &MpcProblem, g: &[Vec2]) -> (Vec<State>, Vec<Input>) {
        let n = self.horizon.steps;
        let dt = self.horizon.dt_s;
        let mut xs = vec![pb.x0; n + 1];
        let mut hint = pb.x0[ix::S];
        for k in 1..=n {
            let i = k.min(g.len() - 1);
            let d = g[i].minus(g[i - 1]);
            let psi = if d.norm() > 1e-3 {
                unwrap_near(d.y.atan2(d.x), xs[k - 1][ix::PSI])
            } else {
                xs[k - 1][ix::PSI]
            };
            let (h, _) = heading_vec(psi);
            let p = g[i].minus(h.scale(self.centre_offset_m));
            let s = pb.reference.path.project(p, Some((hint, 20.0))).s;
            hint = s;
            xs[k] = [p.x, p.y, psi, d.norm() / dt, 0.0, s];
        }
        for k in 1..n {
            let dpsi = xs[k + 1][ix::PSI] - xs[k][ix::PSI];
            let v = xs[k][ix::V].max(0.1);
            xs[k][ix::DELTA] = (self.model.wheelbase_m * dpsi / (v * dt))
                .atan()
                .clamp(-self.params.max_steering_rad, self.params.max_steering_rad);
        }
        let us = (0..n)
            .map(|k| {
                [
                    ((xs[k + 1][ix::V] - xs[k][ix::V]) / dt)
                        .clamp(-self.params.max_decel_mps2, self.params.max_accel_mps2),
                    (xs[k + 1][ix::DELTA] - xs[k][ix::DELTA]) / dt,
                ]
            })
            .collect();
        (xs, us)
    }

    /// Shifted previous solution, or a rollout along the reference.
    fn guess_default(&self, pb: &MpcProblem) -> (Vec<State>, Vec<Input>) {
        let n = self.horizon.steps;
        if let Some(last) = &self.last {
            if last.feasible {
                let mut us: Vec<Input> = last.inputs[1..].to_vec();
                us.push(*last.inputs.last().unwrap_or(&[0.0, 0.0]));
                let mut xs: Vec<State> = last.states[1..].to_vec();
                let tail = self.model.step(
                    xs.last().expect("states"),
                    us.last().expect("inputs"),
                    self.horizon.dt_s,
                );
                xs.push(tail);
                xs[0] = pb.x0;
                return (xs, us);
            }
        }
        // Along the reference at the reference speed, reached at max accel.
        let dt = self.horizon.dt_s;
        let mut pts = Vec::with_capacity(n + 1);
        let (mut s, mut v) = (pb.x0[ix::S], pb.x0[ix::V]);
        let lat0 = pb
            .reference
            .path
            .project(Vec2::new(pb.x0[0], pb.x0[1]), Some((s, 5.0)))
            .lateral;
        for k in 0..=n {
            let (h, _) = heading_vec(pb.reference.path.heading_at(s));
            let lat = lat0 * (1.0 - k as f64 / n as f64);
            pts.push(
                pb.reference
                    .path
                    .frenet_to_xy(s, lat)
                    .plus(h.scale(self.centre_offset_m)),
            );
            let vr = self.v_ref(pb, s);
            v = (v + (vr - v).clamp(-self.params.max_decel_mps2 * dt, self.params.max_accel_mps2 * dt)).max(0.0);
            s += v * dt;
        }
        pts[0] = Vec2::new(pb.x0[0], pb.x0[1]).plus(heading_vec(pb.x0[ix::PSI]).0.scale(self.centre_offset_m));
        self.guess_from_guidance(pb, &pts)
    }

    /// Solves `pb`, warm-started, and keeps the solution for the next cycle.
    pub fn solve(&mut self, pb: &MpcProblem) -> MpcSolution {
        let (mut xs, mut us) = match pb.guidance {
            Some(g)
                if g.len() >= 2
                    && (self.last.is_none() || pb.reinitialise || !self.last.as_ref().is_some_and(|l| l.feasible)) =>
            {
                self.guess_from_guidance(pb, g)
            }
            _ => self.guess_default(pb),
        };
        xs[0] = pb.x0;
        let obstacles = self.select_obstacles(pb);
        let mut qp_times = Vec::new();
        let mut failure = None;
        let mut iters = 0;
        let mut max_slack: f64 = 0.0;
        let mut qp_states = xs.clone();
        for _ in 0..self.params.sqp_iterations.max(1) {
            iters += 1;
            let (qp, lay, rows) = self.build(pb, &obstacles, &xs, &us);
            let sol = self.solve_screened(qp, rows, &lay.pack(&xs, &us), &mut qp_times);
            if !sol.ok() {
                failure = Some(format!("QP {:?}", sol.status));
                break;
            }
            let mut change: f64 = 0.0;
            for (k, x) in xs.iter_mut().enumerate() {
                for (i, xi) in x.iter_mut().enumerate() {
                    let v = sol.x[lay.x(k, i)];
                    change = change.max((v - *xi).abs());
                    *xi = v;
                }
            }
            for (k, u) in us.iter_mut().enumerate() {
                for (j, uj) in u.iter_mut().enumerate() {
                    *uj = sol.x[lay.u(k, j)];
                }
            }
            max_slack = (1..=self.horizon.steps)
                .map(|k| sol.x[lay.slack(k)])
                .fold(0.0, f64::max);
            qp_states = xs.clone();
            if change < self.params.sqp_tolerance {
                break;
            }
        }
        // The plan is the nonlinear rollout of the inputs, clipped to bounds.
        for u in us.iter_mut() {
            u[0] = u[0].clamp(-self.params.max_decel_mps2, self.params.max_accel_mps2);
            u[1] = u[1].clamp(
                -self.params.max_steering_rate_radps,
                self.params.max_steering_rate_radps,
            );
        }
        let states = self.model.rollout(&pb.x0, &us, self.horizon.dt_s);
        let defect = states
            .iter()
            .zip(&qp_states)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        if failure.is_none() && max_slack > self.params.slack_tolerance_m {
            failure = Some(format!("slack {max_slack:.3} m"));
        }
        let min_margin_m = self.min_margin(pb, &obstacles, &states);
        let cost = self.cost(pb, &states, &us);
        let sol = MpcSolution {
            feasible: failure.is_none(),
            states,
            inputs: us,
            cost,
            max_slack_m: max_slack,
            dynamics_defect: defect,
            sqp_iterations: iters,
            qp_times_s: qp_times,
            failure,
            min_margin_m,
        };
        self.last = Some(sol.clone());
        sol
    }

    /// The nearest `max_obstacles` within range.
    fn select_obstacles<'a>(&self, pb: &MpcProblem<'a>) -> Vec<&'a Prediction> {
        let p0 = Vec2::new(pb.x0[0], pb.x0[1]);
        let mut v: Vec<(f64, &Prediction)> = pb
            .obstacles
            .iter()
            .filter(|o| !o.mean.is_empty())
            .map(|o| (o.mean.iter().map(|m| m.dist(p0)).fold(f64::INFINITY, f64::min), o))
            .filter(|(d, _)| *d <= self.params.obstacle_range_m)
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.id.cmp(&b.1.id)));
        v.into_iter().take(self.params.max_obstacles).map(|(_, o)| o).collect()
    }

    /// Disc centre j at state x: position and its Jacobian w.r.t. (x, y, ψ).
    fn disc(&self, x: &State, off: f64) -> (Vec2, Vec2) {
        let (h, hp) = heading_vec(x[ix::PSI]);
        (Vec2::new(x[0], x[1]).plus(h.scale(off)), hp.scale(off))
    }

    /// Linearisation point of disc `off` at step k: on the guidance for
    /// guided slots, else on the current iterate.
    fn disc_anchor(&self, pb: &MpcProblem, xs: &[State], k: usize, off: f64) -> Vec2 {
        match pb.guidance {
            Some(g) if g.len() > k => {
                let a = g[k.saturating_sub(1).min(g.len() - 2)];
                let b = g[(k.max(1)).min(g.len() - 1)];
                let d = b.minus(a);
                let h = if d.norm() > 1e-3 {
                    d.scale(1.0 / d.norm())
                } else {
                    heading_vec(xs[k][ix::PSI]).0
                };
                g[k].plus(h.scale(off - self.centre_offset_m))
            }
            _ => self.disc(&xs[k], off).0,
        }
    }

    /// The QP of one SQP iteration about (`xs`, `us`), without its obstacle
    /// rows, and the obstacle rows (gᵀx ≤ b) apart, for screening.
    fn build(&self, pb: &MpcProblem, obs: &[&Prediction], xs: &[State], us: &[Input]) -> (QpBuilder, Layout, Vec<Row>) {
        let n = self.horizon.steps;
        let dt = self.horizon.dt_s;
        let p = &self.params;
        let lay = Layout { n };
        let mut qp = QpBuilder::new(lay.len());
        let mut obstacle_rows = Vec::with_capacity(n * self.disc_offsets.len() * obs.len());
        // Initial state.
        for i in 0..NX {
            qp.eq(vec![(lay.x(0, i), 1.0)], pb.x0[i]);
        }
        // Dynamics, linearised about the iterate.
        for k in 0..n {
            let (a, b) = self.model.jacobians(&xs[k], &us[k], dt);
            let f = self.model.step(&xs[k], &us[k], dt);
            for i in 0..NX {
                let mut row = vec![(lay.x(k + 1, i), 1.0)];
                let mut rhs = f[i];
                for j in 0..NX {
                    if a[i][j] != 0.0 {
                        row.push((lay.x(k, j), -a[i][j]));
                        rhs -= a[i][j] * xs[k][j];
                    }
                }
                for j in 0..NU {
                    if b[i][j] != 0.0 {
                        row.push((lay.u(k, j), -b[i][j]));
                        rhs -= b[i][j] * us[k][j];
                    }
                }
                qp.eq(row, rhs);
            }
        }
        // Input bounds and cost.
        for k in 0..n {
            let (ua, uw) = (lay.u(k, 0), lay.u(k, 1));
            qp.le(vec![(ua, 1.0)], p.max_accel_mps2);
            qp.le(vec![(ua, -1.0)], p.max_decel_mps2);
            qp.le(vec![(uw, 1.0)], p.max_steering_rate_radps);
            qp.le(vec![(uw, -1.0)], p.max_steering_rate_radps);
            qp.add_square(p.w_accel, &[(ua, 1.0)], 0.0);
            qp.add_square(p.w_steering_rate, &[(uw, 1.0)], 0.0);
        }
        for k in 1..=n {
            let x = &xs[k];
            let (iv, id, sl) = (lay.x(k, ix::V), lay.x(k, ix::DELTA), lay.slack(k));
            qp.le(vec![(iv, 1.0)], p.max_speed_mps);
            qp.le(vec![(iv, -1.0)], 0.0);
            qp.le(vec![(id, 1.0)], p.max_steering_rad);
            qp.le(vec![(id, -1.0)], p.max_steering_rad);
            qp.le(vec![(sl, -1.0)], 0.0);
            qp.add_linear(sl, p.w_slack_linear);
            qp.add_square(p.w_slack_quadratic, &[(sl, 1.0)], 0.0);
            qp.add_square(p.w_steering, &[(id, 1.0)], 0.0);
            // Contouring and lag about the reference at the iterate's s.
            let sb = x[ix::S];
            let r = pb.reference.path.point_at(sb);
            let (t, nrm) = heading_vec(pb.reference.path.heading_at(sb));
            let tf = if k == n { p.terminal_factor } else { 1.0 };
            let (ixx, iy, is) = (lay.x(k, ix::X), lay.x(k, ix::Y), lay.x(k, ix::S));
            qp.add_square(p.w_contour * tf, &[(ixx, nrm.x), (iy, nrm.y)], -nrm.dot(r));
            qp.add_square(p.w_lag * tf, &[(ixx, t.x), (iy, t.y), (is, -1.0)], -t.dot(r) + sb);
            qp.add_square(p.w_velocity, &[(iv, 1.0)], -self.v_ref(pb, sb));
            // Road: every disc between the edges (lateral about r, along n).
            let (right, left) = pb.reference.bounds_at(sb);
            let ipsi = lay.x(k, ix::PSI);
            for &off in &self.disc_offsets {
                let (c, dc) = self.disc(x, off);
                // lateral(x) ≈ nᵀ(c + dc (ψ − ψ̄) − r)
                let g = [(ixx, nrm.x), (iy, nrm.y), (ipsi, nrm.dot(dc))];
                let c0 = nrm.dot(c.minus(Vec2::new(x[0], x[1]))) - nrm.dot(dc) * x[ix::PSI] - nrm.dot(r);
                let mut up: Vec<(usize, f64)> = g.to_vec();
                up.push((sl, -1.0));
                qp.le(up, left - self.disc_radius_m - c0);
                let mut lo: Vec<(usize, f64)> = g.iter().map(|&(i, v)| (i, -v)).collect();
                lo.push((sl, -1.0));
                qp.le(lo, -(right + self.disc_radius_m) + c0);
                // Obstacles: aᵀ(c(x) − μ) + σ ≥ r + κ√(aᵀΣa).
                for o in obs {
                    let kk = k.min(o.mean.len() - 1);
                    let mu = o.mean[kk];
                    let anchor = self.disc_anchor(pb, xs, k, off);
                    let cov = &o.cov[kk.min(o.cov.len() - 1)];
                    let rr = o.radius_m + self.disc_radius_m;
                    let mut a = chance::normal(mu, anchor, nrm);
                    if pb.guidance.is_none() && anchor.dist(mu) < chance::margin(a, cov, rr, self.kappa) {
                        // The iterate runs through the obstacle: a normal from
                        // its centre would ask the plan to stay behind and get
                        // ahead at once. Push sideways instead, to the side the
                        // iterate is on (left on a tie).
                        a = if nrm.dot(anchor.minus(mu)) >= 0.0 {
                            nrm
                        } else {
                            nrm.scale(-1.0)
                        };
                    }
                    let need = chance::margin(a, cov, rr, self.kappa);
                    let cc = c.minus(Vec2::new(x[0], x[1])).minus(dc.scale(x[ix::PSI]));
                    // −aᵀ(p + cc + dc ψ) − σ ≤ −aᵀμ − need
                    obstacle_rows.push((
                        vec![(ixx, -a.x), (iy, -a.y), (ipsi, -a.dot(dc)), (sl, -1.0)],
                        a.dot(cc) - a.dot(mu) - need,
                    ));
                }
            }
        }
        (qp, lay, obstacle_rows)
    }

    /// Solves the QP of one SQP iteration by constraint generation: obstacle
    /// rows the iterate clears by more than `obstacle_screen_m` are left out;
    /// any the solution then violates are added and the QP solved again. A
    /// convex QP's optimum that satisfies the left-out rows is the optimum
    /// with them, so this is exact, only faster (most rows are far away).
    fn solve_screened(
        &self,
        mut qp: QpBuilder,
        rows: Vec<Row>,
        iterate: &[f64],
        qp_times: &mut Vec<f64>,
    ) -> qp::QpSolution {
        let screen = self.params.obstacle_screen_m;
        let mut left_out: Vec<Row> = Vec::new();
        for (g, b) in rows {
            if b - dot(&g, iterate) > screen {
                left_out.push((g, b));
            } else {
                qp.le(g, b);
            }
        }
        loop {
            let sol = qp.solve(DefaultSettings::<f64> {
                verbose: false,
                max_iter: self.params.qp_max_iterations,
                presolve_enable: false,
                ..Default::default()
            });
            qp_times.push(sol.solve_time_s);
            if !sol.ok() || left_out.is_empty() {
                return sol;
            }
            let before = left_out.len();
            left_out.retain(|(g, b)| {
                let violated = dot(g, &sol.x) > b + SCREEN_TOLERANCE;
                if violated {
                    qp.le(g.clone(), *b);
                }
                !violated
            });
            if left_out.len() == before {
                return sol;
            }
        }
    }

    /// Smallest chance-constraint margin along `states` (normals from the
    /// obstacle mean to each disc: the true separation, not a linearisation).
    fn min_margin(&self, _pb: &MpcProblem, obs: &[&Prediction], states: &[State]) -> f64 {
        let mut m = f64::INFINITY;
        for (k, x) in states.iter().enumerate().skip(1) {
            for &off in &self.disc_offsets {
                let c = self.disc(x, off).0;
                for o in obs {
                    let kk = k.min(o.mean.len() - 1);
                    let a = chance::normal(o.mean[kk], c, Vec2::new(0.0, 1.0));
                    let need = chance::margin(
                        a,
                        &o.cov[kk.min(o.cov.len() - 1)],
                        o.radius_m + self.disc_radius_m,
                        self.kappa,
                    );
                    m = m.min(a.dot(c.minus(o.mean[kk])) - need);
                }
            }
        }
        m
    }

    /// The objective (without slack) of a trajectory.
    pub fn cost(&self, pb: &MpcProblem, xs: &[State], us: &[Input]) -> f64 {
        let p = &self.params;
        let n = xs.len() - 1;
        let mut j = 0.0;
        for u in us {
            j += p.w_accel * u[0] * u[0] + p.w_steering_rate * u[1] * u[1];
        }
        for (k, x) in xs.iter().enumerate().skip(1) {
            let pt = Vec2::new(x[0], x[1]);
            let pr = pb.reference.path.project(pt, Some((x[ix::S], 10.0)));
            let tf = if k == n { p.terminal_factor } else { 1.0 };
            let lag = pr.s - x[ix::S];
            j += tf * (p.w_contour * pr.lateral * pr.lateral + p.w_lag * lag * lag);
            let dv = x[ix::V] - self.v_ref(pb, x[ix::S]);
            j += p.w_velocity * dv * dv + p.w_steering * x[ix::DELTA] * x[ix::DELTA];
        }
        j
    }

    /// A braking trajectory from `x0`: full deceleration to standstill,
    /// steering held straight at its current angle.
    pub fn braking(&self, x0: &State) -> (Vec<State>, Vec<Input>) {
        self.braking_with(x0, self.params.brake_decel_mps2, 0.0)
    }

    /// Braking to standstill at `decel_mps2` while turning the wheel at
    /// `steering_rate_radps` (held within its bound).
    fn braking_with(&self, x0: &State, decel_mps2: f64, steering_rate_radps: f64) -> (Vec<State>, Vec<Input>) {
        let dt = self.horizon.dt_s;
        let mut us = Vec::with_capacity(self.horizon.steps);
        let (mut v, mut delta) = (x0[ix::V], x0[ix::DELTA]);
        for _ in 0..self.horizon.steps {
            let a = if v > 0.0 { -decel_mps2.min(v / dt) } else { 0.0 };
            v = (v + a * dt).max(0.0);
            let max = self.params.max_steering_rad;
            let rate = if v > 0.0 {
                ((delta + steering_rate_radps * dt).clamp(-max, max) - delta) / dt
            } else {
                0.0
            };
            delta += rate * dt;
            us.push([a, rate]);
        }
        (self.model.rollout(x0, &us, dt), us)
    }

    /// Of the braking trajectories (`brake_decel_mps2` times each of
    /// `braking_decel_fractions`, the wheel held or turned either way at
    /// `braking_steering_rate_radps`), the one that stays clear of the
    /// obstacles' mean predictions longest, then by the widest clearance;
    /// a trajectory leaving the road loses to one that stays on it. Every
    /// one ends at standstill: when nothing is feasible the vehicle still
    /// stops, but not where a walking pedestrian's path is about to be
    /// (their constant-velocity paths are not assumed to yield).
    pub fn safest_braking(&self, pb: &MpcProblem) -> (Vec<State>, Vec<Input>) {
        let obs = self.select_obstacles(pb);
        let p = &self.params;
        let mut best = self.braking(&pb.x0);
        let mut best_score = self.braking_score(pb, &obs, &best.0);
        for &f in &p.braking_decel_fractions {
            for rate in [0.0, p.braking_steering_rate_radps, -p.braking_steering_rate_radps] {
                let t = self.braking_with(&pb.x0, p.brake_decel_mps2 * f, rate);
                let score = self.braking_score(pb, &obs, &t.0);
                if better(score, best_score) {
                    (best, best_score) = (t, score);
                }
            }
        }
        best
    }

    /// When nothing is feasible at `t_s`: the safest braking trajectory,
    /// unless it meets an obstacle's mean prediction and a way on stays
    /// clear longer (or meets none): the previous plan continued from the
    /// present state (its inputs from now on, braking once they run out),
    /// or one of this cycle's `infeasible` candidate trajectories (rollouts
    /// of their inputs: dynamically feasible, only short of the chance
    /// margins). A pass under way is completed, and a walker stepping into
    /// the side of the car is driven away from, rather than braked for in
    /// its path. The flag says a way on won over braking.
    pub fn safest_recovery(
        &self,
        pb: &MpcProblem,
        t_s: f64,
        previous: Option<&Trajectory>,
        infeasible: &[&Trajectory],
    ) -> (Vec<State>, Vec<Input>, bool) {
        let (bs, bu) = self.safest_braking(pb);
        let obs = self.select_obstacles(pb);
        let braking = self.braking_score(pb, &obs, &bs);
        if braking.1 == bs.len() {
            return (bs, bu, false);
        }
        let mut ways: Vec<(Vec<State>, Vec<Input>)> = Vec::new();
        if let Some(prev) = previous {
            ways.push(self.continued(pb, t_s, prev));
        }
        for c in infeasible {
            if c.states.len() == bs.len() && c.inputs.len() == bu.len() {
                ways.push((c.states.clone(), c.inputs.clone()));
            }
        }
        let mut best: Option<(BrakingScore, usize)> = None;
        for (i, (xs, _)) in ways.iter().enumerate() {
            let score = self.braking_score(pb, &obs, xs);
            // Only on the road, and only when it meets a walker later than braking does.
            if !score.0 || score.1 <= braking.1 {
                continue;
            }
            if best.is_none_or(|(b, _)| better(score, b)) {
                best = Some((score, i));
            }
        }
        match best {
            Some((_, i)) => {
                let (xs, us) = ways.swap_remove(i);
                (xs, us, true)
            }
            None => (bs, bu, false),
        }
    }

    /// `prev`'s inputs from `t_s` on, applied from the present state, then
    /// braking once they run out.
    fn continued(&self, pb: &MpcProblem, t_s: f64, prev: &Trajectory) -> (Vec<State>, Vec<Input>) {
        let dt = self.horizon.dt_s;
        let t_end = prev.t0_s + prev.inputs.len() as f64 * dt;
        let mut us = Vec::with_capacity(self.horizon.steps);
        let mut v = pb.x0[ix::V];
        for k in 0..self.horizon.steps {
            let t = t_s + k as f64 * dt;
            let u = if t + 1e-9 < t_end {
                prev.input_at(t)
            } else {
                [
                    if v > 0.0 {
                        -self.params.brake_decel_mps2.min(v / dt)
                    } else {
                        0.0
                    },
                    0.0,
                ]
            };
            v = (v + u[0] * dt).max(0.0);
            us.push(u);
        }
        (self.model.rollout(&pb.x0, &us, dt), us)
    }

    /// (stays on the road, steps before the first contact with a mean
    /// prediction, least clearance in m) of a trajectory.
    fn braking_score(&self, pb: &MpcProblem, obs: &[&Prediction], xs: &[State]) -> (bool, usize, f64) {
        let mut on_road = true;
        let mut first_contact = xs.len();
        let mut least = f64::INFINITY;
        for (k, x) in xs.iter().enumerate().skip(1) {
            let (right, left) = pb.reference.bounds_at(x[ix::S]);
            let r = pb.reference.path.point_at(x[ix::S]);
            let (_, nrm) = heading_vec(pb.reference.path.heading_at(x[ix::S]));
            for &off in &self.disc_offsets {
                let c = self.disc(x, off).0;
                let lat = nrm.dot(c.minus(r));
                if lat + self.disc_radius_m > left || lat - self.disc_radius_m < right {
                    on_road = false;
                }
                for o in obs {
                    let mu = o.mean[k.min(o.mean.len() - 1)];
                    let d = c.dist(mu) - o.radius_m - self.disc_radius_m;
                    least = least.min(d);
                    if d < 0.0 {
                        first_contact = first_contact.min(k);
                    }
                }
            }
        }
        (on_road, first_contact, least)
    }
}

/// (stays on the road, steps before the first contact, least clearance in m).
type BrakingScore = (bool, usize, f64);

/// Whether braking score `a` beats `b`: on the road first, then later
/// contact, then wider clearance (1 cm steps, so noise keeps the order).
fn better(a: (bool, usize, f64), b: (bool, usize, f64)) -> bool {
    let q = |x: f64| (x * 100.0).floor();
    (a.0, a.1, q(a.2)) > (b.0, b.1, q(b.2))
}

/// `a` shifted by whole turns to lie within π of `near`.
fn unwrap_near(a: f64, near: f64) -> f64 {
    near + tandem_common::geometry::wrap_angle(a - near)
}
