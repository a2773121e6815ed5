//! The tracker's motion models and the extended Kalman filter they share
//! (the module doc of `track.rs` describes them for a reader of the
//! tracker).
//!
//! Every state starts with the position (x, y), so a position measurement
//! is the same linear `H = [I₂ 0]` for every model. Process noise is a
//! white input held constant over each step (Bar-Shalom's discrete white
//! noise), so a σ is per step: the filter sub-steps any interval into steps
//! of at most `max_step_s`, and a prediction at 0.2 s steps grows like the
//! tracker's at 0.1 s.
use nalgebra::{Matrix2, Matrix4, RowVector2, SMatrix, SVector, Vector2, Vector4, Vector5};

/// Largest slip angle the bicycle model keeps, radians (Autoware's 30°):
/// the kinematic model stops describing a rolling vehicle beyond it, and
/// near ±90° its yaw rate v·sin β / l_r would be that of a crab walk.
const MAX_SLIP_RAD: f64 = std::f64::consts::FRAC_PI_6;

/// Below this |ω·h| the arc terms are evaluated by their Taylor series: the
/// closed forms divide by ω and cancel catastrophically near 0.
const SERIES_BELOW_RAD: f64 = 1e-2;

/// A motion model on an `N`-dimensional state whose first two entries are
/// the world position.
pub(crate) trait Motion<const N: usize> {
    /// The state `h` seconds ahead without noise, and the step's Jacobian.
    fn step(&self, x: &SVector<f64, N>, h: f64) -> (SVector<f64, N>, SMatrix<f64, N, N>);
    /// Covariance of the process noise over one step of `h` from `x`.
    fn noise(&self, x: &SVector<f64, N>, h: f64) -> SMatrix<f64, N, N>;
    /// World-frame velocity at `x`, m/s, and its Jacobian.
    fn velocity(&self, x: &SVector<f64, N>) -> (Vector2<f64>, SMatrix<f64, 2, N>);
    /// Bring the state back into the model's domain (wrap the yaw, limit
    /// the slip); the default does nothing.
    fn normalise(&self, _x: &mut SVector<f64, N>) {}
}

/// Constant velocity on (x, y, vx, vy), driven by white acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cv {
    /// Acceleration σ per axis, m/s².
    pub accel_sigma_mps2: f64,
}

/// Constant turn rate and velocity on (x, y, yaw, v, ω): the object moves
/// along its heading (yaw) at speed v and turns at ω. White acceleration
/// on the speed and white angular acceleration on the yaw rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Ctrv {
    /// Speed acceleration σ, m/s².
    pub speed_accel_sigma_mps2: f64,
    /// Yaw-rate acceleration σ, rad/s².
    pub yaw_accel_sigma_radps2: f64,
}

/// Autoware's kinematic bicycle on (x, y, yaw, v, β): the body's centre
/// moves at speed v along the course yaw + β, and the body turns at
/// v·sin β / l_r (`rear_length_m`, centre to rear axle). Noise: white
/// acceleration on v, white rates on β and on the yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bicycle {
    /// Speed acceleration σ, m/s².
    pub speed_accel_sigma_mps2: f64,
    /// Slip-angle rate σ, rad/s.
    pub slip_rate_sigma_radps: f64,
    /// Yaw-rate σ beyond the model's own, rad/s.
    pub yaw_rate_sigma_radps: f64,
    /// Centre to rear axle, metres.
    pub rear_length_m: f64,
}

/// The model a track runs, with its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Model {
    /// Constant velocity.
    Cv(Cv),
    /// Constant turn rate and velocity.
    Ctrv(Ctrv),
    /// Kinematic bicycle.
    Bicycle(Bicycle),
}

/// What converting a constant-velocity state to a model with a heading
/// cannot take from that state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Prior {
    /// Heading to use when the velocity gives none (a standing object),
    /// radians.
    pub yaw_rad: f64,
    /// Its σ, radians; also the largest σ a heading taken from the velocity
    /// may have.
    pub yaw_sigma_rad: f64,
    /// σ of the yaw rate of a new CTRV state (its mean is 0), rad/s.
    pub yaw_rate_sigma_radps: f64,
    /// σ of the slip angle of a new bicycle state (its mean is 0), rad.
    pub slip_sigma_rad: f64,
}

/// An extended Kalman filter: a model, a mean and its covariance.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Ekf<M, const N: usize> {
    /// The motion model and its parameters.
    pub model: M,
    /// State mean, in the model's order.
    pub mean: SVector<f64, N>,
    /// Its covariance.
    pub cov: SMatrix<f64, N, N>,
}

/// A track's filter, whichever its model.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Filter {
    /// On (x, y, vx, vy).
    Cv(Ekf<Cv, 4>),
    /// On (x, y, yaw, v, ω).
    Ctrv(Ekf<Ctrv, 5>),
    /// On (x, y, yaw, v, β).
    Bicycle(Ekf<Bicycle, 5>),
}

/// `$body` with `$f` bound to the filter inside any variant.
macro_rules! each {
    ($filter:expr, $f:ident => $body:expr) => {
        match $filter {
            Filter::Cv($f) => $body,
            Filter::Ctrv($f) => $body,
            Filter::Bicycle($f) => $body,
        }
    };
}

impl Filter {
    /// A filter of `model` from a constant-velocity mean and covariance on
    /// (x, y, vx, vy).
    pub fn from_cv(model: Model, mean: &Vector4<f64>, cov: &Matrix4<f64>, prior: &Prior) -> Self {
        match model {
            Model::Cv(m) => Filter::Cv(Ekf {
                model: m,
                mean: *mean,
                cov: *cov,
            }),
            Model::Ctrv(m) => {
                let (mean, cov) = polar_from_cv(mean, cov, prior, prior.yaw_rate_sigma_radps);
                Filter::Ctrv(Ekf { model: m, mean, cov })
            }
            Model::Bicycle(m) => {
                // polar_from_cv gives (x, y, course, v, β); the state holds
                // yaw = course − β, so β's doubt is the body's, not the
                // course's, and the velocity keeps its covariance.
                let (mean, cov) = polar_from_cv(mean, cov, prior, prior.slip_sigma_rad);
                let mut t = SMatrix::<f64, 5, 5>::identity();
                t[(2, 4)] = -1.0;
                Filter::Bicycle(Ekf {
                    model: m,
                    mean: t * mean,
                    cov: t * cov * t.transpose(),
                })
            }
        }
    }

    /// This filter running `model`: the same state with the new parameters
    /// if the model is the same kind, else the state converted through
    /// (x, y, vx, vy), which keeps position, velocity and their covariance.
    pub fn with_model(&self, model: Model, prior: &Prior) -> Self {
        match (self, model) {
            (Filter::Cv(f), Model::Cv(m)) => Filter::Cv(Ekf { model: m, ..f.clone() }),
            (Filter::Ctrv(f), Model::Ctrv(m)) => Filter::Ctrv(Ekf { model: m, ..f.clone() }),
            (Filter::Bicycle(f), Model::Bicycle(m)) => Filter::Bicycle(Ekf { model: m, ..f.clone() }),
            _ => {
                let (mean, cov) = self.to_cv();
                Self::from_cv(model, &mean, &cov, prior)
            }
        }
    }

    /// Which model this filter runs.
    pub fn model_kind(&self) -> super::MotionModel {
        match self {
            Filter::Cv(_) => super::MotionModel::ConstantVelocity,
            Filter::Ctrv(_) => super::MotionModel::Ctrv,
            Filter::Bicycle(_) => super::MotionModel::Bicycle,
        }
    }

    /// Mean and covariance on (x, y, vx, vy), Jacobian-mapped.
    pub fn to_cv(&self) -> (Vector4<f64>, Matrix4<f64>) {
        each!(self, f => f.to_cv())
    }

    /// Propagate over `dt_s` in steps of at most `max_step_s`.
    pub fn predict(&mut self, dt_s: f64, max_step_s: f64) {
        each!(self, f => f.predict(dt_s, max_step_s))
    }

    /// Update with the position `z` measured with covariance `r`.
    pub fn correct(&mut self, z: Vector2<f64>, r: Matrix2<f64>) {
        each!(self, f => f.correct(z, r))
    }

    /// Position, metres.
    pub fn position(&self) -> Vector2<f64> {
        each!(self, f => f.mean.fixed_rows::<2>(0).into_owned())
    }

    /// Position covariance, m².
    pub fn position_cov(&self) -> Matrix2<f64> {
        each!(self, f => f.cov.fixed_view::<2, 2>(0, 0).into_owned())
    }

    /// World velocity, m/s.
    pub fn velocity(&self) -> Vector2<f64> {
        each!(self, f => f.model.velocity(&f.mean).0)
    }

    /// World velocity covariance, (m/s)², Jacobian-mapped.
    pub fn velocity_cov(&self) -> Matrix2<f64> {
        each!(self, f => {
            let (_, j) = f.model.velocity(&f.mean);
            j * f.cov * j.transpose()
        })
    }
}

impl<M: Motion<N>, const N: usize> Ekf<M, N> {
    /// Propagate over `dt_s` (nothing if not positive) in equal steps of at
    /// most `max_step_s`: mean through the model, covariance through its
    /// Jacobian plus the noise of each step.
    pub fn predict(&mut self, dt_s: f64, max_step_s: f64) {
        if dt_s <= 0.0 {
            return;
        }
        let n = substeps(dt_s, max_step_s);
        let h = dt_s / n as f64;
        for _ in 0..n {
            let (mut mean, f) = self.model.step(&self.mean, h);
            let q = self.model.noise(&self.mean, h);
            self.model.normalise(&mut mean);
            self.mean = mean;
            let p = f * self.cov * f.transpose() + q;
            self.cov = (p + p.transpose()) * 0.5;
        }
    }

    /// Kalman update with the position `z` of covariance `r` (skipped if the
    /// innovation covariance is singular).
    pub fn correct(&mut self, z: Vector2<f64>, r: Matrix2<f64>) {
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h[(0, 0)] = 1.0;
        h[(1, 1)] = 1.0;
        let innovation = z - h * self.mean;
        let s = h * self.cov * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k = self.cov * h.transpose() * s_inv;
        self.mean += k * innovation;
        self.model.normalise(&mut self.mean);
        // Joseph form: stays symmetric and positive definite.
        let i_kh = SMatrix::<f64, N, N>::identity() - k * h;
        self.cov = i_kh * self.cov * i_kh.transpose() + k * r * k.transpose();
    }

    fn to_cv(&self) -> (Vector4<f64>, Matrix4<f64>) {
        let (v, jv) = self.model.velocity(&self.mean);
        let mut j = SMatrix::<f64, 4, N>::zeros();
        j[(0, 0)] = 1.0;
        j[(1, 1)] = 1.0;
        j.fixed_view_mut::<2, N>(2, 0).copy_from(&jv);
        let mean = Vector4::new(self.mean[0], self.mean[1], v.x, v.y);
        (mean, j * self.cov * j.transpose())
    }
}

/// Steps of at most `max_step_s` covering `dt_s` (at least one). A frame
/// interval that is the step up to rounding is one step, not two.
pub(crate) fn substeps(dt_s: f64, max_step_s: f64) -> usize {
    if max_step_s <= 0.0 {
        return 1;
    }
    ((dt_s / max_step_s) - 1e-6).ceil().max(1.0) as usize
}

impl Motion<4> for Cv {
    fn step(&self, x: &Vector4<f64>, h: f64) -> (Vector4<f64>, Matrix4<f64>) {
        let mut f = Matrix4::identity();
        f[(0, 2)] = h;
        f[(1, 3)] = h;
        (f * x, f)
    }

    fn noise(&self, _x: &Vector4<f64>, h: f64) -> Matrix4<f64> {
        // Per axis: an acceleration a held over h moves the position a·h²/2
        // and the velocity a·h.
        let g = SMatrix::<f64, 4, 2>::new(h * h / 2.0, 0.0, 0.0, h * h / 2.0, h, 0.0, 0.0, h);
        g * g.transpose() * self.accel_sigma_mps2.powi(2)
    }

    fn velocity(&self, x: &Vector4<f64>) -> (Vector2<f64>, SMatrix<f64, 2, 4>) {
        let j = SMatrix::<f64, 2, 4>::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        (Vector2::new(x[2], x[3]), j)
    }
}

impl Motion<5> for Ctrv {
    fn step(&self, x: &Vector5<f64>, h: f64) -> (Vector5<f64>, SMatrix<f64, 5, 5>) {
        let (yaw, v, w) = (x[2], x[3], x[4]);
        let a = arc(v, yaw, w, h);
        let next = Vector5::new(x[0] + a.d.x, x[1] + a.d.y, yaw + w * h, v, w);
        let mut f = SMatrix::<f64, 5, 5>::identity();
        f.fixed_view_mut::<2, 1>(0, 2).copy_from(&a.d_phi);
        f.fixed_view_mut::<2, 1>(0, 3).copy_from(&a.d_v);
        f.fixed_view_mut::<2, 1>(0, 4).copy_from(&a.d_w);
        f[(2, 4)] = h;
        (next, f)
    }

    fn noise(&self, x: &Vector5<f64>, h: f64) -> SMatrix<f64, 5, 5> {
        // Columns: the speed's acceleration (along the heading), the yaw
        // rate's acceleration.
        let (c, s, h2) = (x[2].cos(), x[2].sin(), h * h / 2.0);
        let g = SMatrix::<f64, 5, 2>::from_columns(&[
            Vector5::new(h2 * c, h2 * s, 0.0, h, 0.0),
            Vector5::new(0.0, 0.0, h2, 0.0, h),
        ]);
        let sigma = Matrix2::from_diagonal(&Vector2::new(
            self.speed_accel_sigma_mps2.powi(2),
            self.yaw_accel_sigma_radps2.powi(2),
        ));
        g * sigma * g.transpose()
    }

    fn velocity(&self, x: &Vector5<f64>) -> (Vector2<f64>, SMatrix<f64, 2, 5>) {
        polar_velocity(x[3], x[2], false)
    }

    fn normalise(&self, x: &mut Vector5<f64>) {
        x[2] = wrap(x[2]);
    }
}

impl Motion<5> for Bicycle {
    fn step(&self, x: &Vector5<f64>, h: f64) -> (Vector5<f64>, SMatrix<f64, 5, 5>) {
        let (yaw, v, beta) = (x[2], x[3], x[4]);
        let lr = self.rear_length_m;
        // The centre moves on an arc: course yaw + β turning at w. Autoware
        // uses the second-order expansion of this arc; the arc is exact.
        let w = v * beta.sin() / lr;
        let (w_v, w_beta) = (beta.sin() / lr, v * beta.cos() / lr);
        let a = arc(v, yaw + beta, w, h);
        let next = Vector5::new(x[0] + a.d.x, x[1] + a.d.y, yaw + w * h, v, beta);
        let mut f = SMatrix::<f64, 5, 5>::identity();
        f.fixed_view_mut::<2, 1>(0, 2).copy_from(&a.d_phi);
        f.fixed_view_mut::<2, 1>(0, 3).copy_from(&(a.d_v + a.d_w * w_v));
        f.fixed_view_mut::<2, 1>(0, 4).copy_from(&(a.d_phi + a.d_w * w_beta));
        f[(2, 3)] = h * w_v;
        f[(2, 4)] = h * w_beta;
        (next, f)
    }

    fn noise(&self, x: &Vector5<f64>, h: f64) -> SMatrix<f64, 5, 5> {
        // Columns: the speed's acceleration (along the course), the slip
        // rate, the yaw rate.
        let course = x[2] + x[4];
        let (c, s, h2) = (course.cos(), course.sin(), h * h / 2.0);
        let g = SMatrix::<f64, 5, 3>::from_columns(&[
            Vector5::new(h2 * c, h2 * s, 0.0, h, 0.0),
            Vector5::new(0.0, 0.0, 0.0, 0.0, h),
            Vector5::new(0.0, 0.0, h, 0.0, 0.0),
        ]);
        let sigma = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
            self.speed_accel_sigma_mps2.powi(2),
            self.slip_rate_sigma_radps.powi(2),
            self.yaw_rate_sigma_radps.powi(2),
        ));
        g * sigma * g.transpose()
    }

    fn velocity(&self, x: &Vector5<f64>) -> (Vector2<f64>, SMatrix<f64, 2, 5>) {
        polar_velocity(x[3], x[2] + x[4], true)
    }

    fn normalise(&self, x: &mut Vector5<f64>) {
        x[2] = wrap(x[2]);
        x[4] = x[4].clamp(-MAX_SLIP_RAD, MAX_SLIP_RAD);
    }
}

/// Velocity v·(cos φ, sin φ) of a state (…, yaw, v, ·) and its Jacobian; φ
/// is the yaw, plus the slip in entry 4 if `course_has_slip`.
fn polar_velocity<const N: usize>(v: f64, phi: f64, course_has_slip: bool) -> (Vector2<f64>, SMatrix<f64, 2, N>) {
    let (c, s) = (phi.cos(), phi.sin());
    let d_phi = Vector2::new(-v * s, v * c);
    let mut j = SMatrix::<f64, 2, N>::zeros();
    j.fixed_view_mut::<2, 1>(0, 2).copy_from(&d_phi);
    j.fixed_view_mut::<2, 1>(0, 3).copy_from(&Vector2::new(c, s));
    if course_has_slip {
        j.fixed_view_mut::<2, 1>(0, 4).copy_from(&d_phi);
    }
    (Vector2::new(v * c, v * s), j)
}

/// A (x, y, vx, vy) Gaussian as (x, y, yaw, v, 0) with `last_sigma` on the
/// last entry (the yaw rate or the slip, zero-mean, independent).
///
/// The yaw is the velocity's direction if that is known to within
/// `prior.yaw_sigma_rad`, mapped by the Jacobian of atan2; otherwise (a
/// standing object) it is `prior.yaw_rad` with that σ, independent of the
/// rest. v is the velocity along the yaw either way, so for a moving object
/// v·(cos yaw, sin yaw) is the velocity exactly.
fn polar_from_cv(
    mean: &Vector4<f64>,
    cov: &Matrix4<f64>,
    prior: &Prior,
    last_sigma: f64,
) -> (Vector5<f64>, SMatrix<f64, 5, 5>) {
    let vel = Vector2::new(mean[2], mean[3]);
    let vel_cov = cov.fixed_view::<2, 2>(2, 2).into_owned();
    let (yaw, d_yaw, yaw_var) = heading(vel, &vel_cov, prior);
    let u = RowVector2::new(yaw.cos(), yaw.sin());
    // d v / d vel = u + (vel · u⊥) d yaw / d vel, and vel · u⊥ is 0 on the
    // atan2 branch while d yaw / d vel is 0 on the other.
    let mut j = SMatrix::<f64, 5, 4>::zeros();
    j[(0, 0)] = 1.0;
    j[(1, 1)] = 1.0;
    j.fixed_view_mut::<1, 2>(2, 2).copy_from(&d_yaw);
    j.fixed_view_mut::<1, 2>(3, 2).copy_from(&u);
    let mut p = j * cov * j.transpose();
    p[(2, 2)] += yaw_var;
    p[(4, 4)] += last_sigma * last_sigma;
    let m = Vector5::new(mean[0], mean[1], wrap(yaw), (u * vel)[0], 0.0);
    (m, p)
}

/// Heading of a velocity: (yaw, d yaw / d vel, extra yaw variance).
fn heading(vel: Vector2<f64>, vel_cov: &Matrix2<f64>, prior: &Prior) -> (f64, RowVector2<f64>, f64) {
    let speed = vel.norm();
    if speed > 0.0 {
        // σ² of atan2 is the velocity's variance across itself over speed².
        let across = RowVector2::new(-vel.y, vel.x) / (speed * speed);
        let var = (across * vel_cov * across.transpose())[0];
        if var < prior.yaw_sigma_rad.powi(2) {
            return (vel.y.atan2(vel.x), across, 0.0);
        }
    }
    (prior.yaw_rad, RowVector2::zeros(), prior.yaw_sigma_rad.powi(2))
}

/// An angle in (−π, π].
pub(crate) fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// The displacement over an arc and its partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Arc {
    /// Displacement, metres.
    pub d: Vector2<f64>,
    /// ∂d/∂v.
    pub d_v: Vector2<f64>,
    /// ∂d/∂φ (the initial course).
    pub d_phi: Vector2<f64>,
    /// ∂d/∂w (the turn rate).
    pub d_w: Vector2<f64>,
}

/// Moving at speed `v` from course `phi`, turning at `w`, for `h` seconds:
/// d = v·h·R(φ)·(sin θ/θ, (1 − cos θ)/θ) with θ = w·h, which is
/// v·h·(cos φ, sin φ) at θ = 0 and has no division by w.
pub(crate) fn arc(v: f64, phi: f64, w: f64, h: f64) -> Arc {
    let [s, c, ds, dc] = arc_terms(w * h);
    let (cp, sp) = (phi.cos(), phi.sin());
    let rot = |a: f64, b: f64| Vector2::new(cp * a - sp * b, sp * a + cp * b);
    let d = rot(s, c) * (v * h);
    Arc {
        d,
        d_v: rot(s, c) * h,
        d_phi: Vector2::new(-d.y, d.x),
        d_w: rot(ds, dc) * (v * h * h),
    }
}

/// sin θ/θ, (1 − cos θ)/θ and their derivatives in θ.
pub(crate) fn arc_terms(th: f64) -> [f64; 4] {
    if th.abs() < SERIES_BELOW_RAD {
        // Taylor series; the first omitted terms are below 1e-15 here.
        let t2 = th * th;
        return [
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            th * (0.5 - t2 / 24.0 + t2 * t2 / 720.0),
            th * (-1.0 / 3.0 + t2 / 30.0 - t2 * t2 / 840.0),
            0.5 - t2 / 8.0 + t2 * t2 / 144.0,
        ];
    }
    let (s, c) = th.sin_cos();
    // 1 − cos θ = 2 sin²(θ/2) without the cancellation.
    let one_minus_c = 2.0 * (th / 2.0).sin().powi(2);
    [
        s / th,
        one_minus_c / th,
        (th * c - s) / (th * th),
        (th * s - one_minus_c) / (th * th),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctrv() -> Ctrv {
        Ctrv {
            speed_accel_sigma_mps2: 1.0,
            yaw_accel_sigma_radps2: 0.5,
        }
    }

    fn bicycle() -> Bicycle {
        Bicycle {
            speed_accel_sigma_mps2: 2.0,
            slip_rate_sigma_radps: 0.1,
            yaw_rate_sigma_radps: 0.05,
            rear_length_m: 1.35,
        }
    }

    /// Central differences of `f` at `x`, column by column.
    fn numeric_jacobian<const R: usize, const N: usize>(
        f: impl Fn(&SVector<f64, N>) -> SVector<f64, R>,
        x: &SVector<f64, N>,
    ) -> SMatrix<f64, R, N> {
        let mut j = SMatrix::<f64, R, N>::zeros();
        for i in 0..N {
            let e = 1e-6;
            let (mut a, mut b) = (*x, *x);
            a[i] += e;
            b[i] -= e;
            j.set_column(i, &((f(&a) - f(&b)) / (2.0 * e)));
        }
        j
    }

    fn assert_jacobians<M: Motion<5>>(m: &M, x: &Vector5<f64>) {
        let h = 0.1;
        let (_, f) = m.step(x, h);
        let fd = numeric_jacobian(|x| m.step(x, h).0, x);
        assert!((f - fd).abs().max() < 1e-7, "step {x:?}: {f} vs {fd}");
        let (_, jv) = m.velocity(x);
        let fd = numeric_jacobian(|x| m.velocity(x).0, x);
        assert!((jv - fd).abs().max() < 1e-7, "velocity {x:?}: {jv} vs {fd}");
    }

    #[test]
    fn the_jacobians_are_the_derivatives_of_the_models() {
        // Turning, straight, just either side of the series switch, standing.
        for w in [0.8, 0.0, 0.99e-1, 1.01e-1, -0.3] {
            assert_jacobians(&ctrv(), &Vector5::new(1.0, -2.0, 0.7, 1.3, w));
            assert_jacobians(&ctrv(), &Vector5::new(1.0, -2.0, 0.7, 0.0, w));
        }
        for beta in [0.2, 0.0, 1e-3, -0.1] {
            assert_jacobians(&bicycle(), &Vector5::new(3.0, 4.0, -2.5, 8.0, beta));
            assert_jacobians(&bicycle(), &Vector5::new(3.0, 4.0, -2.5, 0.0, beta));
        }
    }

    #[test]
    fn the_arc_has_the_straight_limit_and_no_jump_at_the_series_switch() {
        let straight = arc(1.3, 0.4, 0.0, 0.1);
        let expected = Vector2::new(0.4f64.cos(), 0.4f64.sin()) * 0.13;
        assert!((straight.d - expected).norm() < 1e-15);
        for w in [1e-300, 1e-15, -1e-12] {
            assert!((arc(1.3, 0.4, w, 0.1).d - expected).norm() < 1e-12);
        }
        // Either side of θ = SERIES_BELOW_RAD, the terms agree to rounding.
        let (below, above) = (arc_terms(SERIES_BELOW_RAD * (1.0 - 1e-12)), arc_terms(SERIES_BELOW_RAD));
        for (a, b) in below.iter().zip(&above) {
            assert!((a - b).abs() < 1e-13, "{below:?} vs {above:?}");
        }
        // A quarter circle of radius 2 m: exact.
        let w = 0.5;
        let quarter = arc(1.0, 0.0, w, std::f64::consts::FRAC_PI_2 / w);
        assert!((quarter.d - Vector2::new(2.0, 2.0)).norm() < 1e-12, "{:?}", quarter.d);
    }

    #[test]
    fn a_frame_interval_is_one_step() {
        assert_eq!(substeps(0.1 + 1e-15, 0.1), 1);
        assert_eq!(substeps(0.2, 0.1), 2);
        assert_eq!(substeps(0.25, 0.1), 3);
        assert_eq!(substeps(0.05, 0.1), 1);
    }

    #[test]
    fn the_slip_stays_within_its_limit_and_the_yaw_wraps() {
        let b = bicycle();
        let mut x = Vector5::new(0.0, 0.0, 3.5, 5.0, 0.9);
        b.normalise(&mut x);
        assert!((x[4] - MAX_SLIP_RAD).abs() < 1e-15);
        assert!((x[2] - (3.5 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
