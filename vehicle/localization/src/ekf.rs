//! The pose/twist EKF, after Autoware's `ekf_localizer`: state x, y, yaw,
//! yaw bias, longitudinal velocity and yaw rate; a prediction every `1 /
//! predict_rate_hz`; updates with poses (NDT) and twists (wheel odometry +
//! IMU yaw rate), each gated by its Mahalanobis distance.
//!
//! **Delay compensation.** The state is augmented with the last
//! `extend_state_step` predicted states (Autoware: 50 steps of 20 ms, 1 s),
//! with all their cross covariances. A pose stamped `d` seconds ago updates
//! the past state it belongs to, and through the cross covariances the
//! present one, which is what an update at the right time followed by the
//! predictions since would have given (exactly so for a linear model).
//!
//! **Motion model** (Autoware's): `x += vx cos(yaw + bias) dt`,
//! `y += vx sin(yaw + bias) dt`, `yaw += wz dt`; bias, vx and wz are random
//! walks with standard deviations `proc_stddev_*_c · dt` per step. The yaw
//! bias takes up the difference between where the car points (NDT's yaw)
//! and where it goes (a mounting error or slip).
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Matrix6, Vector2, Vector3, Vector6};
use serde::Deserialize;

/// Indices of the state.
const X: usize = 0;
const Y: usize = 1;
const YAW: usize = 2;
const BIAS: usize = 3;
const VX: usize = 4;
const WZ: usize = 5;
/// Dimension of one state.
const N: usize = 6;

/// `[localization.ekf]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EkfParams {
    /// Predictions per second (Autoware: 50).
    pub predict_rate_hz: f64,
    /// Past states kept for delayed measurements (Autoware: 50, i.e. 1 s at
    /// 50 Hz).
    pub extend_state_step: usize,
    /// Random walk of vx, m/s per second (Autoware: 10.0).
    pub proc_stddev_vx_c: f64,
    /// Random walk of wz, rad/s per second (Autoware: 5.0).
    pub proc_stddev_wz_c: f64,
    /// Random walk of yaw, rad per second (Autoware: 0.005).
    pub proc_stddev_yaw_c: f64,
    /// Random walk of the yaw bias, rad per second (Autoware: 0.001).
    pub proc_stddev_yaw_bias_c: f64,
    /// Largest Mahalanobis distance of a pose that is used (Autoware: 49.5).
    pub pose_gate_dist: f64,
    /// Largest Mahalanobis distance of a twist that is used (Autoware: 46.1).
    pub twist_gate_dist: f64,
}

/// The estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfState {
    /// Position, m (map frame).
    pub x_m: f64,
    /// See `x_m`.
    pub y_m: f64,
    /// Heading, rad in (−π, π].
    pub yaw_rad: f64,
    /// Yaw bias, rad.
    pub yaw_bias_rad: f64,
    /// Longitudinal velocity, m/s.
    pub vx_mps: f64,
    /// Yaw rate, rad/s.
    pub wz_radps: f64,
}

impl EkfState {
    fn vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.x_m,
            self.y_m,
            self.yaw_rad,
            self.yaw_bias_rad,
            self.vx_mps,
            self.wz_radps,
        )
    }

    fn from_vector(v: &[f64]) -> Self {
        Self {
            x_m: v[X],
            y_m: v[Y],
            yaw_rad: v[YAW],
            yaw_bias_rad: v[BIAS],
            vx_mps: v[VX],
            wz_radps: v[WZ],
        }
    }
}

/// A pose measurement: position and heading, with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMeasurement {
    /// When the scan it comes from was taken, s (the filter's clock).
    pub stamp_s: f64,
    /// x, y (m) and yaw (rad).
    pub pose: Vector3<f64>,
    /// Covariance of (x, y, yaw).
    pub covariance: Matrix3<f64>,
}

/// A twist measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistMeasurement {
    /// When it was measured, s.
    pub stamp_s: f64,
    /// vx (m/s) and wz (rad/s).
    pub twist: Vector2<f64>,
    /// Covariance of (vx, wz).
    pub covariance: Matrix2<f64>,
}

/// Why a measurement was not used. The estimate is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// A value or its covariance is not finite, or the covariance is not
    /// positive definite.
    #[error("the measurement or its covariance is not finite and positive")]
    Invalid,
    /// Older than the kept past.
    #[error("stamped {delay_s:.3} s ago, more than the {kept_s:.3} s kept")]
    TooOld {
        /// How old.
        delay_s: f64,
        /// The kept past.
        kept_s: f64,
    },
    /// Stamped after the filter's time by more than one step.
    #[error("stamped {ahead_s:.3} s after the filter's time")]
    FromTheFuture {
        /// By how much.
        ahead_s: f64,
    },
    /// Outside the gate.
    #[error("Mahalanobis distance {distance:.1} beyond the gate {gate:.1}")]
    Gate {
        /// Its Mahalanobis distance.
        distance: f64,
        /// The gate.
        gate: f64,
    },
}

/// Why a filter could not be made.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EkfError {
    /// A parameter is outside its range.
    #[error("[localization.ekf] {field} = {value} is out of range ({expected})")]
    BadParameter {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The initial state or covariance is not finite or not positive.
    #[error("the initial state or covariance is not finite and positive definite")]
    BadInitialState,
}

/// The filter.
#[derive(Debug, Clone)]
pub struct Ekf {
    params: EkfParams,
    dt: f64,
    /// The present state followed by the kept past ones, newest first.
    x: DVector<f64>,
    p: DMatrix<f64>,
    /// Time of the present state, s.
    time_s: f64,
    /// Predictions so far (how much of the past is filled).
    steps: usize,
}

fn wrap(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

impl Ekf {
    /// A filter at `state` with covariance `covariance` at time `time_s`.
    pub fn new(params: EkfParams, time_s: f64, state: EkfState, covariance: Matrix6<f64>) -> Result<Self, EkfError> {
        check(&params)?;
        let v = state.vector();
        if !v.iter().all(|x| x.is_finite()) || covariance.cholesky().is_none() || !time_s.is_finite() {
            return Err(EkfError::BadInitialState);
        }
        let dim = N * (params.extend_state_step + 1);
        let mut x = DVector::zeros(dim);
        let mut p = DMatrix::zeros(dim, dim);
        // Every past slot starts as the initial state, fully correlated.
        for i in 0..=params.extend_state_step {
            x.rows_mut(N * i, N).copy_from(&v);
            for j in 0..=params.extend_state_step {
                p.view_mut((N * i, N * j), (N, N)).copy_from(&covariance);
            }
        }
        Ok(Self {
            params,
            dt: 1.0 / params.predict_rate_hz,
            x,
            p,
            time_s,
            steps: 0,
        })
    }

    /// The prediction step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Time of the estimate, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The present estimate.
    pub fn state(&self) -> EkfState {
        EkfState::from_vector(self.x.rows(0, N).as_slice())
    }

    /// Covariance of the present estimate (order x, y, yaw, bias, vx, wz).
    pub fn covariance(&self) -> Matrix6<f64> {
        self.p.fixed_view::<N, N>(0, 0).into_owned()
    }

    /// One prediction of `dt()`: the present state moves on, and becomes
    /// the newest past one.
    pub fn predict(&mut self) {
        let dt = self.dt;
        let s = self.x.rows(0, N).into_owned();
        let heading = s[YAW] + s[BIAS];
        let (sin, cos) = heading.sin_cos();
        let mut next = s.clone();
        next[X] += s[VX] * cos * dt;
        next[Y] += s[VX] * sin * dt;
        next[YAW] = wrap(s[YAW] + s[WZ] * dt);
        let mut f = Matrix6::<f64>::identity();
        f[(X, YAW)] = -s[VX] * sin * dt;
        f[(X, BIAS)] = -s[VX] * sin * dt;
        f[(X, VX)] = cos * dt;
        f[(Y, YAW)] = s[VX] * cos * dt;
        f[(Y, BIAS)] = s[VX] * cos * dt;
        f[(Y, VX)] = sin * dt;
        f[(YAW, WZ)] = dt;
        let q = Matrix6::from_diagonal(&Vector6::new(
            0.0,
            0.0,
            (self.params.proc_stddev_yaw_c * dt).powi(2),
            (self.params.proc_stddev_yaw_bias_c * dt).powi(2),
            (self.params.proc_stddev_vx_c * dt).powi(2),
            (self.params.proc_stddev_wz_c * dt).powi(2),
        ));
        let dim = self.x.len();
        let keep = dim - N;
        // The past shifts one slot back; the oldest falls off.
        let old_x = self.x.rows(0, keep).into_owned();
        self.x.rows_mut(N, keep).copy_from(&old_x);
        self.x.rows_mut(0, N).copy_from(&next);
        let old_p = self.p.view((0, 0), (keep, keep)).into_owned();
        self.p.view_mut((N, N), (keep, keep)).copy_from(&old_p);
        let p00: Matrix6<f64> = old_p.fixed_view::<N, N>(0, 0).into_owned();
        let cross = f * old_p.view((0, 0), (N, keep));
        self.p.view_mut((0, N), (N, keep)).copy_from(&cross);
        self.p.view_mut((N, 0), (keep, N)).copy_from(&cross.transpose());
        self.p
            .fixed_view_mut::<N, N>(0, 0)
            .copy_from(&(f * p00 * f.transpose() + q));
        self.time_s += dt;
        self.steps += 1;
    }

    /// Predicts until the estimate's time reaches `time_s` (within half a
    /// step).
    pub fn predict_to(&mut self, time_s: f64) {
        while self.time_s + 0.5 * self.dt <= time_s {
            self.predict();
        }
    }

    /// The past slot a measurement stamped `stamp_s` belongs to.
    fn slot(&self, stamp_s: f64) -> Result<usize, Rejection> {
        let delay = self.time_s - stamp_s;
        if delay < -self.dt {
            return Err(Rejection::FromTheFuture { ahead_s: -delay });
        }
        let k = (delay.max(0.0) / self.dt).round() as usize;
        let kept = self.params.extend_state_step.min(self.steps);
        if k > kept {
            return Err(Rejection::TooOld {
                delay_s: delay,
                kept_s: kept as f64 * self.dt,
            });
        }
        Ok(k)
    }

    /// Updates with a pose; on a rejection the estimate is unchanged.
    pub fn update_pose(&mut self, m: &PoseMeasurement) -> Result<(), Rejection> {
        valid(m.pose.as_slice(), &m.covariance)?;
        let k = self.slot(m.stamp_s)?;
        let rows = [N * k + X, N * k + Y, N * k + YAW];
        let predicted = Vector3::new(self.x[rows[0]], self.x[rows[1]], self.x[rows[2]]);
        let mut innovation = m.pose - predicted;
        innovation[2] = wrap(innovation[2]);
        self.update(
            &rows,
            innovation.as_slice(),
            m.covariance.as_slice(),
            self.params.pose_gate_dist,
        )
    }

    /// Updates with a position alone (a GNSS fix moved to the rear axle);
    /// on a rejection the estimate is unchanged.
    pub fn update_position(
        &mut self,
        stamp_s: f64,
        xy: Vector2<f64>,
        covariance: Matrix2<f64>,
    ) -> Result<(), Rejection> {
        valid(xy.as_slice(), &covariance)?;
        let k = self.slot(stamp_s)?;
        let rows = [N * k + X, N * k + Y];
        let innovation = Vector2::new(xy[0] - self.x[rows[0]], xy[1] - self.x[rows[1]]);
        self.update(
            &rows,
            innovation.as_slice(),
            covariance.as_slice(),
            self.params.pose_gate_dist,
        )
    }

    /// Updates with a twist; on a rejection the estimate is unchanged.
    pub fn update_twist(&mut self, m: &TwistMeasurement) -> Result<(), Rejection> {
        valid(m.twist.as_slice(), &m.covariance)?;
        let k = self.slot(m.stamp_s)?;
        let rows = [N * k + VX, N * k + WZ];
        let innovation = Vector2::new(m.twist[0] - self.x[rows[0]], m.twist[1] - self.x[rows[1]]);
        self.update(
            &rows,
            innovation.as_slice(),
            m.covariance.as_slice(),
            self.params.twist_gate_dist,
        )
    }

    /// The Kalman update of the state entries `rows` (observed directly)
    /// with `innovation` and measurement covariance `r` (column-major).
    fn update(&mut self, rows: &[usize], innovation: &[f64], r: &[f64], gate: f64) -> Result<(), Rejection> {
        let m = rows.len();
        let y = DVector::from_column_slice(innovation);
        let pht = DMatrix::from_fn(self.x.len(), m, |i, j| self.p[(i, rows[j])]);
        let s = DMatrix::from_fn(m, m, |i, j| pht[(rows[i], j)]) + DMatrix::from_column_slice(m, m, r);
        let Some(chol) = s.clone().cholesky() else {
            return Err(Rejection::Invalid);
        };
        let s_inv_y = chol.solve(&y);
        let distance = y.dot(&s_inv_y).sqrt();
        if distance.is_nan() || distance > gate {
            return Err(Rejection::Gate { distance, gate });
        }
        let k = &pht * chol.inverse();
        self.x += &k * &y;
        // Joseph-free form P − K S Kᵀ, symmetrised.
        self.p -= &k * &pht.transpose();
        let sym = (&self.p + self.p.transpose()) * 0.5;
        self.p = sym;
        for i in 0..=self.params.extend_state_step {
            self.x[N * i + YAW] = wrap(self.x[N * i + YAW]);
        }
        Ok(())
    }
}

fn valid<const M: usize>(values: &[f64], cov: &nalgebra::SMatrix<f64, M, M>) -> Result<(), Rejection> {
    let finite = values.iter().chain(cov.iter()).all(|v| v.is_finite());
    if !finite || cov.cholesky().is_none() {
        return Err(Rejection::Invalid);
    }
    Ok(())
}

fn check(p: &EkfParams) -> Result<(), EkfError> {
    let bad = |field, value, expected| Err(EkfError::BadParameter { field, value, expected });
    if !(p.predict_rate_hz.is_finite() && p.predict_rate_hz > 0.0) {
        return bad("predict_rate_hz", p.predict_rate_hz, "> 0");
    }
    if p.extend_state_step == 0 || p.extend_state_step > 500 {
        return bad("extend_state_step", p.extend_state_step as f64, "in 1..=500");
    }
    for (field, v) in [
        ("proc_stddev_vx_c", p.proc_stddev_vx_c),
        ("proc_stddev_wz_c", p.proc_stddev_wz_c),
        ("proc_stddev_yaw_c", p.proc_stddev_yaw_c),
        ("proc_stddev_yaw_bias_c", p.proc_stddev_yaw_bias_c),
        ("pose_gate_dist", p.pose_gate_dist),
        ("twist_gate_dist", p.twist_gate_dist),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return bad(field, v, ">= 0");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn params() -> EkfParams {
        crate::configured().ekf
    }

    fn start() -> EkfState {
        EkfState {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.3,
            yaw_bias_rad: 0.0,
            vx_mps: 5.0,
            wz_radps: 0.05,
        }
    }

    fn p0() -> Matrix6<f64> {
        Matrix6::from_diagonal(&Vector6::new(0.25, 0.25, 0.01, 1e-4, 0.25, 0.01))
    }

    fn pose_at(stamp_s: f64, z: Vector3<f64>, sigma: f64) -> PoseMeasurement {
        PoseMeasurement {
            stamp_s,
            pose: z,
            covariance: Matrix3::from_diagonal(&Vector3::new(sigma * sigma, sigma * sigma, (sigma * 0.05).powi(2))),
        }
    }

    /// χ²(dof) quantile q by Wilson–Hilferty (accurate for dof ≥ 30).
    fn chi2_quantile(dof: f64, z: f64) -> f64 {
        let a = 2.0 / (9.0 * dof);
        dof * (1.0 - a + z * a.sqrt()).powi(3)
    }

    /// Truth moves by the filter's own model and noise; poses at 10 Hz and
    /// twists at 50 Hz with known noise. The run-averaged NEES of the full
    /// state lies inside its two-sided 95 % χ² bounds.
    #[test]
    fn nees_lies_inside_its_chi_square_bounds() {
        let mut p = params();
        p.proc_stddev_vx_c = 1.0;
        p.proc_stddev_wz_c = 0.3;
        p.extend_state_step = 10;
        let runs = 50;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut nees_sum = 0.0;
        let mut samples = 0usize;
        let (pose_sigma, vx_sigma, wz_sigma) = (0.1, 0.05, 0.01);
        for _ in 0..runs {
            let chol = p0().cholesky().unwrap().l();
            let mut truth = start().vector() + chol * Vector6::from_fn(|_, _| unit.sample(&mut rng));
            let mut ekf = Ekf::new(p, 0.0, start(), p0()).unwrap();
            let dt = ekf.dt();
            for step in 1..=500 {
                let heading = truth[YAW] + truth[BIAS];
                truth[X] += truth[VX] * heading.cos() * dt;
                truth[Y] += truth[VX] * heading.sin() * dt;
                truth[YAW] += truth[WZ] * dt;
                truth[BIAS] += p.proc_stddev_yaw_bias_c * dt * unit.sample(&mut rng);
                truth[VX] += p.proc_stddev_vx_c * dt * unit.sample(&mut rng);
                truth[WZ] += p.proc_stddev_wz_c * dt * unit.sample(&mut rng);
                truth[YAW] += p.proc_stddev_yaw_c * dt * unit.sample(&mut rng);
                ekf.predict();
                let twist = TwistMeasurement {
                    stamp_s: ekf.time_s(),
                    twist: Vector2::new(
                        truth[VX] + vx_sigma * unit.sample(&mut rng),
                        truth[WZ] + wz_sigma * unit.sample(&mut rng),
                    ),
                    covariance: Matrix2::from_diagonal(&Vector2::new(vx_sigma * vx_sigma, wz_sigma * wz_sigma)),
                };
                ekf.update_twist(&twist).unwrap();
                if step % 5 == 0 {
                    let m = pose_at(ekf.time_s(), Vector3::zeros(), pose_sigma);
                    let noise = m.covariance.cholesky().unwrap().l() * Vector3::from_fn(|_, _| unit.sample(&mut rng));
                    let z = Vector3::new(truth[X], truth[Y], wrap(truth[YAW])) + noise;
                    ekf.update_pose(&PoseMeasurement { pose: z, ..m }).unwrap();
                }
                if step % 50 == 0 {
                    let mut e = truth - ekf.state().vector();
                    e[YAW] = wrap(e[YAW]);
                    nees_sum += e.dot(&(ekf.covariance().try_inverse().unwrap() * e));
                    samples += 1;
                }
            }
        }
        let times = samples / runs;
        let mean = nees_sum / samples as f64;
        // The mean over runs at one time is χ²(6·runs)/runs; over `times`
        // times it is no wider.
        let dof = (N * runs) as f64;
        let (lo, hi) = (
            chi2_quantile(dof, -1.96) / runs as f64,
            chi2_quantile(dof, 1.96) / runs as f64,
        );
        assert!(
            lo < mean && mean < hi,
            "mean NEES {mean:.2} outside [{lo:.2}, {hi:.2}] ({times} times)"
        );
    }

    /// A pose that arrives 0.3 s late updates the state it belongs to: the
    /// present estimate is what an update on time would have given.
    #[test]
    fn a_late_pose_gives_the_estimate_of_an_update_on_time() {
        let p = params();
        let mut on_time = Ekf::new(p, 0.0, start(), p0()).unwrap();
        for _ in 0..25 {
            on_time.predict();
        }
        let mut late = on_time.clone();
        let stamp = on_time.time_s();
        let m = pose_at(stamp, Vector3::new(6.3, 2.1, 0.33), 0.1);
        on_time.update_pose(&m).unwrap();
        let twist = |t: f64| TwistMeasurement {
            stamp_s: t,
            twist: Vector2::new(5.2, 0.04),
            covariance: Matrix2::from_diagonal(&Vector2::new(0.01, 1e-4)),
        };
        for _ in 0..15 {
            on_time.predict();
            late.predict();
            on_time.update_twist(&twist(on_time.time_s())).unwrap();
            late.update_twist(&twist(late.time_s())).unwrap();
        }
        late.update_pose(&m).unwrap();
        let (a, b) = (on_time.state(), late.state());
        let dp = ((a.x_m - b.x_m).powi(2) + (a.y_m - b.y_m).powi(2)).sqrt();
        assert!(dp < 0.01, "positions differ by {dp} m: {a:?} vs {b:?}");
        assert!(
            wrap(a.yaw_rad - b.yaw_rad).abs() < 0.05f64.to_radians(),
            "{a:?} vs {b:?}"
        );
        assert!((a.vx_mps - b.vx_mps).abs() < 0.01);
        let (ca, cb) = (on_time.covariance(), late.covariance());
        assert!((ca - cb).norm() < 0.05 * ca.norm(), "{ca} vs {cb}");
    }

    /// An outlier, a NaN, a bad covariance, a too-old and a future
    /// measurement are rejected and leave the estimate as it was.
    #[test]
    fn bad_measurements_are_rejected_and_change_nothing() {
        let mut ekf = Ekf::new(params(), 0.0, start(), p0()).unwrap();
        // A filter in use: twists every step, a pose every 0.1 s.
        for step in 1..=100 {
            ekf.predict();
            let t = ekf.time_s();
            let twist = TwistMeasurement {
                stamp_s: t,
                twist: Vector2::new(5.0, 0.05),
                covariance: Matrix2::from_diagonal(&Vector2::new(0.01, 1e-4)),
            };
            ekf.update_twist(&twist).unwrap();
            if step % 5 == 0 {
                let s = ekf.state();
                ekf.update_pose(&pose_at(t, Vector3::new(s.x_m, s.y_m, s.yaw_rad), 0.1))
                    .unwrap();
            }
        }
        let before = (ekf.state(), ekf.covariance());
        let t = ekf.time_s();
        let s = ekf.state();
        let far = pose_at(t, Vector3::new(s.x_m + 30.0, s.y_m, s.yaw_rad), 0.05);
        assert!(matches!(ekf.update_pose(&far), Err(Rejection::Gate { .. })));
        let nan = pose_at(t, Vector3::new(f64::NAN, 0.0, 0.0), 0.1);
        assert_eq!(ekf.update_pose(&nan), Err(Rejection::Invalid));
        let mut singular = pose_at(t, Vector3::new(s.x_m, s.y_m, s.yaw_rad), 0.1);
        singular.covariance = Matrix3::zeros();
        assert_eq!(ekf.update_pose(&singular), Err(Rejection::Invalid));
        let old = pose_at(t - 1.5, Vector3::new(s.x_m, s.y_m, s.yaw_rad), 0.1);
        assert!(matches!(ekf.update_pose(&old), Err(Rejection::TooOld { .. })));
        let future = pose_at(t + 0.5, Vector3::new(s.x_m, s.y_m, s.yaw_rad), 0.1);
        assert!(matches!(ekf.update_pose(&future), Err(Rejection::FromTheFuture { .. })));
        let twist = TwistMeasurement {
            stamp_s: t,
            twist: Vector2::new(f64::INFINITY, 0.0),
            covariance: Matrix2::identity(),
        };
        assert_eq!(ekf.update_twist(&twist), Err(Rejection::Invalid));
        assert_eq!((ekf.state(), ekf.covariance()), before);
    }

    #[test]
    fn bad_parameters_and_initial_states_are_errors() {
        let mut p = params();
        p.predict_rate_hz = 0.0;
        assert!(matches!(
            Ekf::new(p, 0.0, start(), p0()),
            Err(EkfError::BadParameter {
                field: "predict_rate_hz",
                ..
            })
        ));
        assert_eq!(
            Ekf::new(params(), 0.0, start(), Matrix6::zeros()).unwrap_err(),
            EkfError::BadInitialState
        );
    }
}
