//! Nonlinear single-track ("bicycle") model with Fiala brush tyres and a
//! friction circle per axle.
//!
//! States at the centre of gravity: position, yaw, body velocities `vx`,
//! `vy` and yaw rate `r`. Inputs: road-wheel angle and the longitudinal
//! acceleration demand, turned into axle forces `m·a` (drive on the front
//! axle, braking split by `brake_front_share`). Each axle's lateral force
//! follows Fiala's brush model with the lateral capacity left by the
//! longitudinal force, `sqrt((μ·Fz)² − Fx²)`.
//!
//! Integrated with RK4 in substeps of at most `max_substep_s`. The slip
//! angles are singular at standstill, so below `blend_low_mps` the lateral
//! states follow the kinematic model and between `blend_low_mps` and
//! `blend_high_mps` they are blended linearly into the dynamic ones.
//!
//! Known limits: static axle loads (no load transfer), no aerodynamic drag
//! or rolling resistance (the drive-by-wire box regulates acceleration), no
//! combined-slip longitudinal tyre model (the longitudinal force is applied
//! as demanded up to the axle's friction limit), forward driving only.
use super::EgoState;
use tandem_common::geometry::{wrap_angle, Pose2, Vec2};

/// Standard gravity, m/s².
const G_MPS2: f64 = 9.806_65;

/// Single-track parameters (`[sim.ego.single_track]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SingleTrackParams {
    /// Vehicle mass with driver, kg.
    pub mass_kg: f64,
    /// Yaw moment of inertia, kg·m².
    pub yaw_inertia_kgm2: f64,
    /// Centre of gravity to front axle, metres.
    pub cg_to_front_m: f64,
    /// Front axle cornering stiffness (both tyres), N/rad.
    pub front_cornering_stiffness_npr: f64,
    /// Rear axle cornering stiffness (both tyres), N/rad.
    pub rear_cornering_stiffness_npr: f64,
    /// Tyre-road friction coefficient.
    pub friction: f64,
    /// Share of the braking force on the front axle, 0..1.
    pub brake_front_share: f64,
    /// Below this speed the lateral states are kinematic, m/s.
    pub blend_low_mps: f64,
    /// Above this speed they are fully dynamic, m/s.
    pub blend_high_mps: f64,
    /// Largest integration substep, seconds.
    pub max_substep_s: f64,
}

impl SingleTrackParams {
    /// The understeer gradient `m/L·(b/Cf − a/Cr)` in rad per m/s² of
    /// lateral acceleration, for wheelbase `l_m`.
    pub fn understeer_gradient(&self, l_m: f64) -> f64 {
        let a = self.cg_to_front_m;
        let b = l_m - a;
        self.mass_kg / l_m * (b / self.front_cornering_stiffness_npr - a / self.rear_cornering_stiffness_npr)
    }
}

/// Fiala lateral force for slip angle `alpha` (rad), cornering stiffness
/// `c` (N/rad) and lateral capacity `f_max` (N). Sign: opposes the slip.
pub fn fiala_lateral_force(alpha: f64, c: f64, f_max: f64) -> f64 {
    if f_max <= 0.0 {
        return 0.0;
    }
    let z = alpha.tan();
    let z_sl = 3.0 * f_max / c;
    if z.abs() >= z_sl {
        return -f_max * alpha.signum();
    }
    -c * z + c * c / (3.0 * f_max) * z.abs() * z - c.powi(3) / (27.0 * f_max * f_max) * z.powi(3)
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct X {
    x: f64,
    y: f64,
    yaw: f64,
    vx: f64,
    vy: f64,
    r: f64,
}

impl X {
    fn add(self, d: X, h: f64) -> X {
        X {
            x: self.x + d.x * h,
            y: self.y + d.y * h,
            yaw: self.yaw + d.yaw * h,
            vx: self.vx + d.vx * h,
            vy: self.vy + d.vy * h,
            r: self.r + d.r * h,
        }
    }
}

/// The single-track model.
#[derive(Debug, Clone)]
pub struct SingleTrack {
    p: SingleTrackParams,
    l_m: f64,
    max_speed_mps: f64,
    x: X,
    steering_rad: f64,
    accel_mps2: f64,
    lateral_accel_mps2: f64,
}

impl SingleTrack {
    /// Starts from the rear-axle state `s` (no lateral slip).
    pub fn new(p: SingleTrackParams, wheelbase_m: f64, max_speed_mps: f64, s: &EgoState) -> Self {
        let b = wheelbase_m - p.cg_to_front_m;
        let (c, sn) = (s.pose.yaw.cos(), s.pose.yaw.sin());
        Self {
            p,
            l_m: wheelbase_m,
            max_speed_mps,
            x: X {
                x: s.pose.p.x + b * c,
                y: s.pose.p.y + b * sn,
                yaw: s.pose.yaw,
                vx: s.speed_mps,
                vy: 0.0,
                r: 0.0,
            },
            steering_rad: 0.0,
            accel_mps2: 0.0,
            lateral_accel_mps2: 0.0,
        }
    }

    fn b(&self) -> f64 {
        self.l_m - self.p.cg_to_front_m
    }

    /// Axle forces: (front Fx, front Fy, rear Fx, rear Fy), tyre frames.
    fn axle_forces(&self, x: &X, delta: f64, accel: f64) -> [f64; 4] {
        let p = &self.p;
        let (a, b) = (p.cg_to_front_m, self.b());
        let fz_f = p.mass_kg * G_MPS2 * b / self.l_m;
        let fz_r = p.mass_kg * G_MPS2 * a / self.l_m;
        let fx = p.mass_kg * accel;
        let (fx_f, fx_r) = if fx >= 0.0 {
            (fx, 0.0)
        } else {
            (fx * p.brake_front_share, fx * (1.0 - p.brake_front_share))
        };
        let cap_f = p.friction * fz_f;
        let cap_r = p.friction * fz_r;
        let fx_f = fx_f.clamp(-cap_f, cap_f);
        let fx_r = fx_r.clamp(-cap_r, cap_r);
        let fy_max_f = (cap_f * cap_f - fx_f * fx_f).max(0.0).sqrt();
        let fy_max_r = (cap_r * cap_r - fx_r * fx_r).max(0.0).sqrt();
        let vx = x.vx.max(1e-3);
        let alpha_f = (x.vy + a * x.r).atan2(vx) - delta;
        let alpha_r = (x.vy - b * x.r).atan2(vx);
        [
            fx_f,
            fiala_lateral_force(alpha_f, p.front_cornering_stiffness_npr, fy_max_f),
            fx_r,
            fiala_lateral_force(alpha_r, p.rear_cornering_stiffness_npr, fy_max_r),
        ]
    }

    fn derivative(&self, x: &X, delta: f64, accel: f64) -> X {
        let p = &self.p;
        let (a, b) = (p.cg_to_front_m, self.b());
        let [fx_f, fy_f, fx_r, fy_r] = self.axle_forces(x, delta, accel);
        let (cd, sd) = (delta.cos(), delta.sin());
        let fx_body = fx_f * cd - fy_f * sd + fx_r;
        let fy_body = fx_f * sd + fy_f * cd + fy_r;
        let mz = a * (fx_f * sd + fy_f * cd) - b * fy_r;
        let (cy, sy) = (x.yaw.cos(), x.yaw.sin());
        X {
            x: x.vx * cy - x.vy * sy,
            y: x.vx * sy + x.vy * cy,
            yaw: x.r,
            vx: fx_body / p.mass_kg + x.vy * x.r,
            vy: fy_body / p.mass_kg - x.vx * x.r,
            r: mz / p.yaw_inertia_kgm2,
        }
    }

    /// Advances by `dt_s` with road-wheel angle `delta` and acceleration
    /// demand `accel`.
    pub fn step(&mut self, dt_s: f64, delta: f64, accel: f64) {
        let n = (dt_s / self.p.max_substep_s).ceil().max(1.0) as usize;
        let h = dt_s / n as f64;
        let vx0 = self.x.vx;
        let mut lat_acc = 0.0;
        for _ in 0..n {
            let x = self.x;
            let k1 = self.derivative(&x, delta, accel);
            let k2 = self.derivative(&x.add(k1, 0.5 * h), delta, accel);
            let k3 = self.derivative(&x.add(k2, 0.5 * h), delta, accel);
            let k4 = self.derivative(&x.add(k3, h), delta, accel);
            let mut next = x;
            for (k, w) in [(k1, 1.0), (k2, 2.0), (k3, 2.0), (k4, 1.0)] {
                next = next.add(k, w * h / 6.0);
            }
            // Forward only: braking stops at zero and holds.
            next.vx = next.vx.clamp(0.0, self.max_speed_mps);
            // Kinematic lateral states at low speed, blended in.
            let b = self.b();
            let kin_r = next.vx * delta.tan() / self.l_m;
            let kin_vy = kin_r * b;
            let w = ((next.vx - self.p.blend_low_mps) / (self.p.blend_high_mps - self.p.blend_low_mps)).clamp(0.0, 1.0);
            next.vy = w * next.vy + (1.0 - w) * kin_vy;
            next.r = w * next.r + (1.0 - w) * kin_r;
            next.yaw = wrap_angle(next.yaw);
            lat_acc = (next.vy - x.vy) / h + next.vx * next.r;
            self.x = next;
        }
        self.steering_rad = delta;
        self.accel_mps2 = (self.x.vx - vx0) / dt_s;
        self.lateral_accel_mps2 = lat_acc;
    }

    /// Body sideslip-free view at the rear axle, as [`EgoState`].
    pub fn ego_state(&self) -> EgoState {
        let b = self.b();
        let (c, s) = (self.x.yaw.cos(), self.x.yaw.sin());
        EgoState {
            pose: Pose2 {
                p: Vec2::new(self.x.x - b * c, self.x.y - b * s),
                yaw: self.x.yaw,
            },
            speed_mps: self.x.vx,
            lateral_speed_mps: self.x.vy - b * self.x.r,
            yaw_rate_radps: self.x.r,
            accel_mps2: self.accel_mps2,
            lateral_accel_mps2: self.lateral_accel_mps2,
            steering_rad: self.steering_rad,
        }
    }

    /// Speed over ground of the centre of gravity, m/s.
    pub fn cg_speed_mps(&self) -> f64 {
        self.x.vx.hypot(self.x.vy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ego::kinematic;

    /// Prius-class values as shipped in `config/vehicle.toml`.
    fn prius() -> SingleTrackParams {
        SingleTrackParams {
            mass_kg: 1450.0,
            yaw_inertia_kgm2: 2500.0,
            cg_to_front_m: 1.13,
            front_cornering_stiffness_npr: 110_000.0,
            rear_cornering_stiffness_npr: 130_000.0,
            friction: 0.9,
            brake_front_share: 0.65,
            blend_low_mps: 0.5,
            blend_high_mps: 1.5,
            max_substep_s: 0.002,
        }
    }

    /// Drives at `v` with road-wheel angle `delta` until steady; returns the model.
    fn steady(v: f64, delta: f64) -> SingleTrack {
        let s0 = EgoState {
            speed_mps: v,
            ..Default::default()
        };
        let mut m = SingleTrack::new(prius(), 2.7, 40.0, &s0);
        for _ in 0..2000 {
            let a = 2.0 * (v - m.x.vx);
            m.step(0.01, delta, a);
        }
        m
    }

    #[test]
    fn fiala_is_linear_at_small_slip_and_saturates() {
        let f = fiala_lateral_force(1e-4, 100_000.0, 5000.0);
        assert!((f + 10.0).abs() < 0.01, "{f}");
        assert_eq!(fiala_lateral_force(0.5, 100_000.0, 5000.0), -5000.0);
        assert_eq!(fiala_lateral_force(-0.5, 100_000.0, 5000.0), 5000.0);
        // Continuous at the sliding limit.
        let z_sl = (3.0f64 * 5000.0 / 100_000.0).atan();
        let below = fiala_lateral_force(z_sl - 1e-9, 100_000.0, 5000.0);
        assert!((below + 5000.0).abs() < 1e-3, "{below}");
    }

    #[test]
    fn steady_state_cornering_matches_the_understeer_gradient() {
        let l = 2.7;
        let k = prius().understeer_gradient(l);
        assert!(k > 0.0, "Prius-class parameters understeer");
        for (v, delta) in [(10.0, 0.03), (15.0, 0.02), (20.0, 0.015)] {
            let m = steady(v, delta);
            let r = m.x.r;
            let speed = m.cg_speed_mps();
            let radius = speed / r;
            let ay = speed * r;
            let k_meas = (delta - l / radius) / ay;
            assert!(
                (k_meas - k).abs() < 0.1 * k,
                "v {v}: measured {k_meas:.5} rad/(m/s²), expected {k:.5} (a_y {ay:.2} m/s²)"
            );
        }
    }

    #[test]
    fn agrees_with_the_kinematic_model_at_low_speed() {
        // 2 m/s on a 27 m radius: 0.15 m/s² lateral, where the understeer
        // angle K·a_y is under 0.5 % of the steering angle.
        let delta: f64 = 0.1;
        let m = steady(2.0, delta);
        let mut k = EgoState {
            speed_mps: 2.0,
            ..Default::default()
        };
        kinematic::step(&mut k, 2.7, 40.0, 0.01, delta, 0.0);
        let rel = (m.x.r - k.yaw_rate_radps).abs() / k.yaw_rate_radps;
        assert!(rel < 0.01, "yaw rate {} vs kinematic {}", m.x.r, k.yaw_rate_radps);
        // Over 10 s (20 m) from the same start, the rear-axle paths stay within 0.2 m.
        let start = EgoState {
            speed_mps: 2.0,
            ..Default::default()
        };
        let mut dynamic = SingleTrack::new(prius(), 2.7, 40.0, &start);
        let mut kin = start;
        for _ in 0..1000 {
            dynamic.step(0.01, delta, 0.0);
            kinematic::step(&mut kin, 2.7, 40.0, 0.01, delta, 0.0);
        }
        let d = dynamic.ego_state().pose.p.dist(kin.pose.p);
        assert!(d < 0.2, "paths differ by {d} m");
    }

    #[test]
    fn friction_circle_limits_lateral_acceleration() {
        // Full lock at 15 m/s: lateral acceleration cannot exceed μ·g.
        let m = steady(15.0, 0.3);
        let ay = m.cg_speed_mps() * m.x.r;
        assert!(ay <= 0.9 * G_MPS2 + 0.05, "a_y {ay}");
        assert!(ay > 0.6 * G_MPS2, "a_y {ay}: the tyres should be near saturation");
    }

    #[test]
    fn brakes_to_standstill_and_holds() {
        let s0 = EgoState {
            speed_mps: 10.0,
            ..Default::default()
        };
        let mut m = SingleTrack::new(prius(), 2.7, 40.0, &s0);
        for _ in 0..500 {
            m.step(0.01, 0.0, -6.0);
        }
        let s = m.ego_state();
        assert_eq!(s.speed_mps, 0.0);
        // v²/(2a) = 8.33 m.
        assert!((s.pose.p.x - 100.0 / 12.0).abs() < 0.1, "{}", s.pose.p.x);
    }
}
