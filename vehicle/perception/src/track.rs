//! Multi-object tracking: measured object positions in the world frame in,
//! tracks with stable ids, velocities, covariances and predictions out.
//!
//! - **Models**: one extended Kalman filter per track, its motion model
//!   chosen by the track's class as in Autoware's `multi_object_tracker`
//!   ([`MotionModel::of`]; the models are in `track/motion.rs`):
//!   - *Pedestrian*: CTRV on (x, y, yaw, v, ω): the walker moves along its
//!     yaw at speed v and turns at ω. White acceleration on v
//!     (`speed_accel_sigma_pedestrian_mps2`) and on ω
//!     (`yaw_accel_sigma_pedestrian_radps2`). The arc is written as
//!     v·h·R(yaw)·(sin θ/θ, (1 − cos θ)/θ), θ = ω·h, with Taylor series near
//!     θ = 0: the straight line is its limit, with no division by ω.
//!   - *Car, Cyclist*: Autoware's kinematic bicycle on (x, y, yaw, v, β): the
//!     box centre moves at v along yaw + β and the body turns at
//!     v·sin β / l_r, l_r = max(`rear_length_ratio` × measured length, the
//!     class's `rear_length_min_*_m`). White acceleration on v, white rates
//!     on β and on the yaw (`*_vehicle_*`). β is kept within ±30°.
//!   - *Unknown and the rest* (barriers, cones, walls): constant velocity on
//!     (x, y, vx, vy) with white acceleration `accel_sigma_other_mps2`.
//!
//!   The noise is discrete white noise, held over each step, and every
//!   interval is cut into equal steps of at most `max_step_s` (the frame
//!   period; Autoware's `dt_max`), so the covariance grows per second the
//!   same for the tracker and for [`Track::predict`]. v is signed, so a
//!   heading off by π is a negative speed, not a wrong track.
//! - **Measurements**: positions (x, y) with the σ each carries (`detector_sigma_m`, `cluster_sigma_m`) per
//!   axis, for every model. The measured yaw only initialises the heading of
//!   a standing object (below); it is not fused, because a cluster's
//!   L-shape yaw is ambiguous by 90° and also updates car tracks (as an
//!   `Unknown` measurement), and a detector's yaw can flip by π.
//! - **Standing and moving**: a pedestrian, car or cyclist track runs its
//!   heading model only while it moves: from `heading_model_min_speed_mps`
//!   with its heading known within `initial_yaw_sigma_rad`, back to
//!   constant velocity (with its class's acceleration σ) below half that
//!   speed. At v ≈ 0 a heading model's position does not depend on the yaw,
//!   so the EKF cannot learn a heading: a walker who sets off sideways to
//!   its measured yaw would be followed late, and a standing one's
//!   uncertainty would grow along its yaw only.
//! - **Birth and model change**: a new track starts at the measured
//!   position with zero velocity (σ `initial_velocity_sigma_mps` per axis)
//!   in constant velocity. When the class or the speed changes the model,
//!   the state goes through (x, y, vx, vy), covariances mapped by the
//!   Jacobians: yaw = atan2(vy, vx) and
//!   v = |v| if that heading's σ is below `initial_yaw_sigma_rad`, else
//!   (standing) the measured yaw with that σ and v the velocity along it;
//!   ω (σ `initial_yaw_rate_sigma_radps`) and β (σ `initial_slip_sigma_rad`)
//!   start at 0. Position and velocity carry over; ω and β do not.
//! - **Association**: minimum total distance matching (Kuhn–Munkres from the
//!   `pathfinding` crate) between predicted tracks and measurements, a pair
//!   admitted within the track's class gate (Autoware's maximum-distance
//!   gates: car 2.0 m, bicycle 3.0 m, pedestrian 2.0 m, unknown 6.0 m).
//!   A measurement of another class may still update a track (the class
//!   follows the latest classified measurement; an `Unknown` one, a cluster
//!   no detection explained, keeps the track's class), since the
//!   detector's class is noisy.
//! - **Life**: an unmatched measurement starts a tentative track; it is
//!   confirmed after `birth_hits` hits within its first `birth_window`
//!   updates, else dropped; a track unseen for `death_after_s` is deleted.
//!   Ids count up from 1 and are never reused.
//! - **Out**: per track its position, world velocity and their covariances
//!   (Jacobian-mapped for CTRV and bicycle), and [`Track::predict`]: the
//!   filter run ahead without measurements, positions and their covariances.
//!
//! Limits: the EKF linearises at its mean; the switch between constant
//! velocity and a heading model is hard (no IMM), so a walker near the
//! switching speed changes model, and its ω or β restarts at 0. A prediction is the
//! filtering model run open loop: its covariance is what that model says,
//! not a calibrated forecast of intent.
//!
//! Deterministic: the same measurement sequence gives the same tracks.
mod motion;

use motion::{Bicycle, Ctrv, Cv, Filter, Model, Prior};
use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};
use pathfinding::prelude::{kuhn_munkres_min, Matrix};
use tandem_types::ObjectClass;

/// `[perception.tracking]`. The defaults are those of `config/vehicle.toml`,
/// chosen a priori (not tuned): walkers at about 1.3 m/s who turn now and
/// then, cars and cyclists in urban traffic, 10 Hz frames.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerParams {
    /// Association gate of a car track, metres (2.0, Autoware).
    pub gate_car_m: f64,
    /// Association gate of a cyclist track, metres (3.0, Autoware).
    pub gate_bicycle_m: f64,
    /// Association gate of a pedestrian track, metres (2.0, Autoware).
    pub gate_pedestrian_m: f64,
    /// Association gate of any other track, metres (6.0, Autoware).
    pub gate_unknown_m: f64,
    /// Position noise per axis of a detector's box, metres, 1σ (0.15: the
    /// simulated detector's).
    pub detector_sigma_m: f64,
    /// Position noise per axis of a LiDAR cluster's centre (and of a
    /// pedestrian detection placed on its cluster), metres, 1σ (0.15, as the
    /// detector's: 0.08, the MOTP of LiDAR walker tracks on tuning seeds,
    /// was tried and judged worse on the crossing's tuning seeds;
    /// `BENCHMARKS.md`).
    pub cluster_sigma_m: f64,
    /// Velocity σ per axis of a new track, m/s (1.5: walking pace unknown).
    pub initial_velocity_sigma_mps: f64,
    /// σ of the heading of a standing object taken from its measured yaw,
    /// radians; a heading from the velocity is used once it is better known
    /// (1.0: a standing walker may set off anywhere ahead of its shoulders).
    pub initial_yaw_sigma_rad: f64,
    /// σ of the yaw rate of a new CTRV state, rad/s (0.5: a walker's turn of
    /// 90° in 3 s).
    pub initial_yaw_rate_sigma_radps: f64,
    /// σ of the slip angle of a new bicycle state, rad (0.1: a car rarely
    /// starts in a tight turn; β reaches about 0.25 at full lock).
    pub initial_slip_sigma_rad: f64,
    /// White acceleration σ of constant-velocity tracks (unknown and static
    /// classes), m/s² per axis (2.0: anything up to a car's 0.2 g).
    pub accel_sigma_other_mps2: f64,
    /// White acceleration σ of a pedestrian's speed, m/s² (1.0: a walker
    /// reaches 1.3 m/s within about a second).
    pub speed_accel_sigma_pedestrian_mps2: f64,
    /// White angular acceleration σ of a pedestrian's yaw rate, rad/s²
    /// (0.5: v·σ ≈ 0.65 m/s² of lateral acceleration at 1.3 m/s; a brisk
    /// 90° turn is a 2–3σ manoeuvre, so turns are occasional).
    pub yaw_accel_sigma_pedestrian_radps2: f64,
    /// White acceleration σ of a car's or cyclist's speed, m/s² (2.0: urban
    /// braking and pulling away, 0.2 g).
    pub speed_accel_sigma_vehicle_mps2: f64,
    /// White slip-rate σ of cars and cyclists, rad/s (0.1: at 8 m/s and
    /// l_r = 1.35 m the lateral acceleration v²·sin β / l_r can change by
    /// about 1.5 m/s², Autoware's 0.15 g, within a second).
    pub slip_rate_sigma_vehicle_radps: f64,
    /// White yaw-rate σ of cars and cyclists beyond the bicycle's own, rad/s
    /// (0.05, about 3°/s: the body's yaw is not exactly its wheels' and
    /// the box centre is not the model's reference point).
    pub yaw_rate_sigma_vehicle_radps: f64,
    /// l_r (box centre to rear axle) as a fraction of the measured length
    /// (0.3: a 4.5 m car with a 2.7 m wheelbase and 0.9 m rear overhang has
    /// its rear axle 1.35 m behind the centre; a 1.8 m bicycle 0.5 m).
    pub rear_length_ratio: f64,
    /// Least l_r of a car, metres (1.0, Autoware's: a car seen end on is
    /// measured short).
    pub rear_length_min_car_m: f64,
    /// Least l_r of a cyclist, metres (0.3).
    pub rear_length_min_cyclist_m: f64,
    /// Longest prediction step, seconds (0.1: the frame period, at which the
    /// noise σs above are meant).
    pub max_step_s: f64,
    /// A pedestrian, car or cyclist track runs its heading model (CTRV,
    /// bicycle) once it moves at least this fast with its heading known
    /// within `initial_yaw_sigma_rad`, and constant velocity again below half
    /// of it, m/s (0.5). A heading model cannot learn a heading at
    /// standstill (at v = 0 the position does not depend on the yaw), so a
    /// standing walker who sets off sideways to its measured yaw would be
    /// followed late.
    pub heading_model_min_speed_mps: f64,
    /// Hits that confirm a track (M)...
    pub birth_hits: u32,
    /// ...within its first this many updates (N).
    pub birth_window: u32,
    /// A track unseen this long is deleted, seconds.
    pub death_after_s: f64,
}

/// One measured object, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Class as measured.
    pub class: ObjectClass,
    /// Footprint centre, metres.
    pub position: [f64; 2],
    /// Length, width, height, metres.
    pub size: [f64; 3],
    /// Heading, radians.
    pub yaw: f64,
    /// Position noise per axis of what measured it, metres, 1σ
    /// (`detector_sigma_m` or `cluster_sigma_m`).
    pub sigma_m: f64,
}

/// The motion model a track runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionModel {
    /// Constant velocity on (x, y, vx, vy).
    ConstantVelocity,
    /// Constant turn rate and velocity on (x, y, yaw, v, ω).
    Ctrv,
    /// Kinematic bicycle on (x, y, yaw, v, slip angle β).
    Bicycle,
}

impl MotionModel {
    /// The model of a class: CTRV for pedestrians, the bicycle for cars and
    /// cyclists, constant velocity for the rest.
    pub fn of(class: ObjectClass) -> Self {
        match class {
            ObjectClass::Pedestrian => Self::Ctrv,
            ObjectClass::Car | ObjectClass::Cyclist => Self::Bicycle,
            _ => Self::ConstantVelocity,
        }
    }
}

/// A track's predicted position at one future step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Mean position, metres.
    pub position: [f64; 2],
    /// Its covariance, m².
    pub cov: Matrix2<f64>,
}

/// A tracked object.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Stable id, from 1.
    pub id: u32,
    /// Class of the latest classified measurement (`Unknown` if none).
    pub class: ObjectClass,
    /// Size of the latest measurement.
    pub size: [f64; 3],
    /// Heading of the latest measurement, radians.
    pub yaw: f64,
    /// Confirmed (M of N hits).
    pub confirmed: bool,
    filter: Filter,
    max_step_s: f64,
    hits: u32,
    updates: u32,
    last_seen_s: f64,
}

impl Track {
    /// Position, metres.
    pub fn position(&self) -> [f64; 2] {
        self.filter.position().into()
    }

    /// World-frame velocity (vx, vy), m/s.
    pub fn velocity(&self) -> [f64; 2] {
        self.filter.velocity().into()
    }

    /// Position covariance, m².
    pub fn position_cov(&self) -> Matrix2<f64> {
        self.filter.position_cov()
    }

    /// World-frame velocity covariance, (m/s)² (mapped through the
    /// velocity's Jacobian for CTRV and the bicycle).
    pub fn velocity_cov(&self) -> Matrix2<f64> {
        self.filter.velocity_cov()
    }

    /// The motion model the track runs.
    pub fn model(&self) -> MotionModel {
        self.filter.model_kind()
    }

    /// The filter run `steps` times `dt_s` ahead of the tracker's latest
    /// update, without measurements: the position mean (through the motion
    /// model) and covariance (through its Jacobians plus the process noise)
    /// after each step k = 1..=steps.
    pub fn predict(&self, dt_s: f64, steps: usize) -> Vec<Prediction> {
        let mut f = self.filter.clone();
        (0..steps)
            .map(|_| {
                f.predict(dt_s, self.max_step_s);
                Prediction {
                    position: f.position().into(),
                    cov: f.position_cov(),
                }
            })
            .collect()
    }

    /// Take measurement `m`: class rule, model switch, Kalman update.
    fn absorb(&mut self, m: &Measurement, p: &TrackerParams) {
        // An unclassified measurement (a cluster no detection explained) does
        // not undo the class a detection gave the track.
        if m.class != ObjectClass::Unknown || self.class == ObjectClass::Unknown {
            self.class = m.class;
        }
        let kind = kind_now(self.class, &self.filter, p);
        self.filter = self
            .filter
            .with_model(model(kind, self.class, m.size[0], p), &prior(m, p));
        self.filter.correct(Vector2::from(m.position), measurement_cov(m));
        self.size = m.size;
        self.yaw = m.yaw;
    }
}

/// The model a track of `class` runs now, given its filter: its class's
/// heading model while it moves with a known heading, constant velocity
/// while it stands (see `heading_model_min_speed_mps`; half the speed to
/// leave the heading model, so a track does not flip at the threshold).
fn kind_now(class: ObjectClass, filter: &Filter, p: &TrackerParams) -> MotionModel {
    let target = MotionModel::of(class);
    if target == MotionModel::ConstantVelocity {
        return target;
    }
    let vel = filter.velocity();
    let speed = vel.norm();
    if filter.model_kind() != MotionModel::ConstantVelocity {
        return if speed >= 0.5 * p.heading_model_min_speed_mps {
            target
        } else {
            MotionModel::ConstantVelocity
        };
    }
    // σ² of the heading atan2(vy, vx): the velocity's variance across itself
    // over speed².
    let across = Vector2::new(-vel.y, vel.x) / speed.max(1e-9).powi(2);
    let heading_var = (across.transpose() * filter.velocity_cov() * across)[0];
    if speed >= p.heading_model_min_speed_mps && heading_var < p.initial_yaw_sigma_rad.powi(2) {
        target
    } else {
        MotionModel::ConstantVelocity
    }
}

/// The model `kind` for a track of `class`, with its parameters;
/// `length_m` sets the bicycle's l_r. A standing walker or vehicle runs
/// constant velocity with its class's acceleration noise.
fn model(kind: MotionModel, class: ObjectClass, length_m: f64, p: &TrackerParams) -> Model {
    let rear_min = match class {
        ObjectClass::Cyclist => p.rear_length_min_cyclist_m,
        _ => p.rear_length_min_car_m,
    };
    match kind {
        MotionModel::ConstantVelocity => Model::Cv(Cv {
            accel_sigma_mps2: match MotionModel::of(class) {
                MotionModel::Ctrv => p.speed_accel_sigma_pedestrian_mps2,
                MotionModel::Bicycle => p.speed_accel_sigma_vehicle_mps2,
                MotionModel::ConstantVelocity => p.accel_sigma_other_mps2,
            },
        }),
        MotionModel::Ctrv => Model::Ctrv(Ctrv {
            speed_accel_sigma_mps2: p.speed_accel_sigma_pedestrian_mps2,
            yaw_accel_sigma_radps2: p.yaw_accel_sigma_pedestrian_radps2,
        }),
        MotionModel::Bicycle => Model::Bicycle(Bicycle {
            speed_accel_sigma_mps2: p.speed_accel_sigma_vehicle_mps2,
            slip_rate_sigma_radps: p.slip_rate_sigma_vehicle_radps,
            yaw_rate_sigma_radps: p.yaw_rate_sigma_vehicle_radps,
            rear_length_m: (p.rear_length_ratio * length_m).max(rear_min),
        }),
    }
}

/// What a conversion to a model with a heading takes from the measurement
/// and the parameters.
fn prior(m: &Measurement, p: &TrackerParams) -> Prior {
    Prior {
        yaw_rad: m.yaw,
        yaw_sigma_rad: p.initial_yaw_sigma_rad,
        yaw_rate_sigma_radps: p.initial_yaw_rate_sigma_radps,
        slip_sigma_rad: p.initial_slip_sigma_rad,
    }
}

fn measurement_cov(m: &Measurement) -> Matrix2<f64> {
    Matrix2::identity() * m.sigma_m.powi(2)
}

/// The tracker.
#[derive(Debug, Clone)]
pub struct Tracker {
    p: TrackerParams,
    tracks: Vec<Track>,
    next_id: u32,
    t_s: Option<f64>,
}

impl Tracker {
    /// An empty tracker.
    pub fn new(p: TrackerParams) -> Self {
        Self {
            p,
            tracks: Vec::new(),
            next_id: 1,
            t_s: None,
        }
    }

    /// Every live track, tentative ones included, in id order.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The confirmed tracks.
    pub fn confirmed(&self) -> impl Iterator<Item = &Track> {
        self.tracks.iter().filter(|t| t.confirmed)
    }

    fn gate(&self, class: ObjectClass) -> f64 {
        match class {
            ObjectClass::Car => self.p.gate_car_m,
            ObjectClass::Cyclist => self.p.gate_bicycle_m,
            ObjectClass::Pedestrian => self.p.gate_pedestrian_m,
            _ => self.p.gate_unknown_m,
        }
    }

    /// One frame of measurements taken at `t_s` (non-decreasing; an older
    /// frame is ignored).
    pub fn update(&mut self, t_s: f64, measurements: &[Measurement]) {
        let dt = match self.t_s {
            Some(t) if t_s < t => return,
            Some(t) => t_s - t,
            None => 0.0,
        };
        self.t_s = Some(t_s);
        for t in &mut self.tracks {
            t.filter.predict(dt, t.max_step_s);
        }
        let pairs = self.associate(measurements);
        let mut used = vec![false; measurements.len()];
        let p = self.p;
        for (ti, track) in self.tracks.iter_mut().enumerate() {
            track.updates += 1;
            if let Some(mi) = pairs[ti] {
                used[mi] = true;
                track.absorb(&measurements[mi], &p);
                track.hits += 1;
                track.last_seen_s = t_s;
            }
            if !track.confirmed && track.hits >= p.birth_hits && track.updates <= p.birth_window {
                track.confirmed = true;
            }
        }
        self.tracks.retain(|t| {
            let expired = t_s - t.last_seen_s > p.death_after_s;
            let stillborn = !t.confirmed && t.updates >= p.birth_window;
            !expired && !stillborn
        });
        for (m, _) in measurements.iter().zip(&used).filter(|(_, u)| !**u) {
            let id = self.next_id;
            self.next_id += 1;
            self.tracks.push(new_track(id, m, t_s, &p));
        }
    }

    /// For each track, the measurement it takes (if any).
    fn associate(&self, ms: &[Measurement]) -> Vec<Option<usize>> {
        let (nt, nm) = (self.tracks.len(), ms.len());
        if nt == 0 || nm == 0 {
            return vec![None; nt];
        }
        // Millimetres, so the weights are integers (Kuhn–Munkres needs Ord).
        let mm = |d: f64| (d * 1000.0).round() as i64;
        let far = mm(1e6);
        // Columns: the measurements, then one "unmatched" column per track
        // costing its gate, so a pair beyond the gate never pays off.
        let mut w = Matrix::new(nt, nm + nt, far);
        for (ti, t) in self.tracks.iter().enumerate() {
            let gate = self.gate(t.class);
            let [x, y] = t.position();
            for (mi, m) in ms.iter().enumerate() {
                let d = (x - m.position[0]).hypot(y - m.position[1]);
                if d <= gate {
                    w[(ti, mi)] = mm(d);
                }
            }
            w[(ti, nm + ti)] = mm(gate);
        }
        let (_, cols) = kuhn_munkres_min(&w);
        cols.into_iter().map(|c| (c < nm).then_some(c)).collect()
    }
}

/// A track at `m`'s position, standing (so in constant velocity until it
/// moves, see [`kind_now`]).
fn new_track(id: u32, m: &Measurement, t_s: f64, p: &TrackerParams) -> Track {
    let mean = Vector4::new(m.position[0], m.position[1], 0.0, 0.0);
    let (pos, vel) = (m.sigma_m.powi(2), p.initial_velocity_sigma_mps.powi(2));
    let cov = Matrix4::from_diagonal(&Vector4::new(pos, pos, vel, vel));
    Track {
        id,
        class: m.class,
        size: m.size,
        yaw: m.yaw,
        confirmed: p.birth_hits <= 1,
        filter: Filter::from_cv(
            model(MotionModel::ConstantVelocity, m.class, m.size[0], p),
            &mean,
            &cov,
            &prior(m, p),
        ),
        max_step_s: p.max_step_s,
        hits: 1,
        updates: 1,
        last_seen_s: t_s,
    }
}

#[cfg(test)]
mod tests {
    use super::motion::{wrap, Ekf, Motion};
    use super::*;
    use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector5};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal, StandardNormal};

    const DT: f64 = 0.1;

    fn params() -> TrackerParams {
        crate::configured().tracking
    }

    fn walker_at(x: f64, y: f64) -> Measurement {
        Measurement {
            class: ObjectClass::Pedestrian,
            position: [x, y],
            size: [0.5, 0.5, 1.7],
            yaw: 0.0,
            sigma_m: params().detector_sigma_m,
        }
    }

    fn seen(class: ObjectClass, x: SVector<f64, 2>, yaw: f64, length: f64) -> Measurement {
        Measurement {
            class,
            position: [x[0], x[1]],
            size: [length, 0.5 * length, 1.5],
            yaw,
            sigma_m: params().detector_sigma_m,
        }
    }

    /// Two-sided 95 % bounds of the mean of `runs` independent χ²(`dof`)
    /// NEES values: runs · mean ~ χ²(runs · dof), whose quantiles come from
    /// the Wilson–Hilferty approximation χ²_k(p) ≈ k (1 − 2/(9k) + z_p
    /// √(2/(9k)))³ (the cube root of a χ²/k is nearly normal; within 0.1 %
    /// for k ≥ 40). Averaging each run over time as well only narrows the
    /// spread (the steps are correlated, not independent), so the bounds
    /// are conservative for a run-and-time average.
    fn chi2_mean_bounds(dof: usize, runs: usize) -> (f64, f64) {
        let k = (dof * runs) as f64;
        let quantile = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
        (quantile(-1.959_964) / runs as f64, quantile(1.959_964) / runs as f64)
    }

    #[test]
    fn the_chi2_bounds_match_the_tables() {
        // χ²(80): 2.5 % 57.153, 97.5 % 106.629 (tables), over 20 runs.
        let (lo, hi) = chi2_mean_bounds(4, 20);
        assert!(
            (lo - 57.153 / 20.0).abs() < 0.01 && (hi - 106.629 / 20.0).abs() < 0.01,
            "{lo} {hi}"
        );
    }

    /// A draw of N(0, `cov`) (`cov` positive semi-definite).
    fn draw<const N: usize>(cov: &SMatrix<f64, N, N>, rng: &mut ChaCha8Rng) -> SVector<f64, N> {
        // Dynamic: nalgebra's eigen decomposition wants a typenum size.
        let eig = DMatrix::from_column_slice(N, N, cov.as_slice()).symmetric_eigen();
        let z = DVector::from_fn(N, |i, _| {
            let n: f64 = StandardNormal.sample(rng);
            n * eig.eigenvalues[i].max(0.0).sqrt()
        });
        SVector::from_column_slice((eig.eigenvectors * z).as_slice())
    }

    /// The truth one step on: the model's mean step plus its own process
    /// noise, drawn at the true state.
    fn simulate<M: Motion<N>, const N: usize>(m: &M, x: &SVector<f64, N>, rng: &mut ChaCha8Rng) -> SVector<f64, N> {
        let mut next = m.step(x, DT).0 + draw(&m.noise(x, DT), rng);
        m.normalise(&mut next);
        next
    }

    /// The track's mean and covariance, whichever the model.
    fn state(t: &Track) -> (DVector<f64>, DMatrix<f64>) {
        fn dynamic<M, const N: usize>(f: &Ekf<M, N>) -> (DVector<f64>, DMatrix<f64>) {
            (
                DVector::from_column_slice(f.mean.as_slice()),
                DMatrix::from_column_slice(N, N, f.cov.as_slice()),
            )
        }
        match &t.filter {
            Filter::Cv(f) => dynamic(f),
            Filter::Ctrv(f) => dynamic(f),
            Filter::Bicycle(f) => dynamic(f),
        }
    }

    /// NEES of `e` under `cov`.
    fn nees_of(e: &DVector<f64>, cov: &DMatrix<f64>) -> f64 {
        (e.transpose() * cov.clone().try_inverse().unwrap() * e)[(0, 0)]
    }

    /// The NEES of a track against the truth `x` of model `m`: of the
    /// position, of position and world velocity (what the planner reads),
    /// and of the model's full state.
    fn nees<M: Motion<N>, const N: usize>(t: &Track, m: &M, x: &SVector<f64, N>) -> Nees {
        let (mean, cov) = state(t);
        // A track that stood still meanwhile runs constant velocity: its
        // state is not the model's (NaN, so a mean over it fails loudly).
        let full = if mean.len() == N {
            let mut e = DVector::from_column_slice(x.as_slice()) - mean;
            if N == 5 {
                e[2] = wrap(e[2]);
            }
            nees_of(&e, &cov)
        } else {
            f64::NAN
        };
        let (cv_mean, cv_cov) = t.filter.to_cv();
        let v = m.velocity(x).0;
        let truth = Vector4::new(x[0], x[1], v.x, v.y);
        let kin = DVector::from_column_slice((truth - cv_mean).as_slice());
        let kin_cov = DMatrix::from_column_slice(4, 4, cv_cov.as_slice());
        Nees {
            position: nees_of(&kin.rows(0, 2).into_owned(), &kin_cov.view((0, 0), (2, 2)).into_owned()),
            kinematic: nees_of(&kin, &kin_cov),
            full,
            min_speed_mps: 0.0,
        }
    }

    /// NEES values of one run, each averaged over its steps.
    #[derive(Debug, Default, Clone, Copy)]
    struct Nees {
        /// Position, 2 degrees of freedom.
        position: f64,
        /// Position and world velocity, 4.
        kinematic: f64,
        /// The model's state, N.
        full: f64,
        /// The truth's least speed over the run, m/s.
        min_speed_mps: f64,
    }

    /// Per run, the NEES of `runs` targets of `class` drawn from
    /// `truth_model` from `x0`, measured with detector_sigma_m at 10 Hz,
    /// averaged over the 200 steps after a 100-step settling.
    fn monte_carlo<M: Motion<N>, const N: usize>(
        truth_model: &M,
        x0: SVector<f64, N>,
        class: ObjectClass,
        length: f64,
        runs: u64,
    ) -> Vec<Nees> {
        let p = params();
        let noise = Normal::new(0.0, p.detector_sigma_m).unwrap();
        let run = |seed: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut tr = Tracker::new(p);
            let mut x = x0;
            let mut sum = Nees {
                min_speed_mps: f64::INFINITY,
                ..Nees::default()
            };
            for k in 0..300 {
                let z = SVector::<f64, 2>::new(x[0] + noise.sample(&mut rng), x[1] + noise.sample(&mut rng));
                tr.update(k as f64 * DT, &[seen(class, z, 0.0, length)]);
                assert_eq!(
                    tr.tracks().len(),
                    1,
                    "seed {seed} step {k}: the target keeps its one track"
                );
                if k >= 100 {
                    let e = nees(&tr.tracks()[0], truth_model, &x);
                    sum.position += e.position / 200.0;
                    sum.kinematic += e.kinematic / 200.0;
                    sum.full += e.full / 200.0;
                }
                sum.min_speed_mps = sum.min_speed_mps.min(truth_model.velocity(&x).0.norm());
                x = simulate(truth_model, &x, &mut rng);
            }
            sum
        };
        (0..runs).map(|r| run(100 + r)).collect()
    }

    /// Asserts that the mean of `what` over `runs` lies within the 95 %
    /// bounds of `dof` degrees of freedom.
    fn assert_within(label: &str, runs: &[&Nees], what: fn(&Nees) -> f64, dof: usize) {
        let mean = runs.iter().map(|r| what(r)).sum::<f64>() / runs.len() as f64;
        let (lo, hi) = chi2_mean_bounds(dof, runs.len());
        eprintln!(
            "{label}: mean NEES {mean:.3} over {} runs, bounds [{lo:.3}, {hi:.3}]",
            runs.len()
        );
        assert!(
            (lo..=hi).contains(&mean),
            "{label}: mean NEES {mean:.3} outside [{lo:.3}, {hi:.3}]"
        );
    }

    #[test]
    fn constant_velocity_is_consistent_on_its_own_model() {
        // An unknown object at 1 m/s along x, white acceleration of
        // accel_sigma_other_mps2.
        let p = params();
        let m = Cv {
            accel_sigma_mps2: p.accel_sigma_other_mps2,
        };
        let runs = monte_carlo(&m, Vector4::new(0.0, 0.0, 1.0, 0.0), ObjectClass::Unknown, 1.0, 20);
        let all: Vec<&Nees> = runs.iter().collect();
        assert_within("CV position", &all, |r| r.position, 2);
        assert_within("CV state", &all, |r| r.full, 4);
    }

    fn pedestrian_model(p: &TrackerParams) -> Ctrv {
        Ctrv {
            speed_accel_sigma_mps2: p.speed_accel_sigma_pedestrian_mps2,
            yaw_accel_sigma_radps2: p.yaw_accel_sigma_pedestrian_radps2,
        }
    }

    #[test]
    fn ctrv_is_consistent_walking_straight_and_turning() {
        // Walkers at 1.3 m/s, straight (ω = 0) and turning (ω = 0.3 rad/s),
        // their speed and yaw rate random-walking with the model's noise.
        // The position NEES is checked over every run. Velocity and the full
        // state only over runs whose walker keeps walking (≥ 0.5 m/s
        // throughout): through a standstill the heading is unobservable and
        // the linearised velocity covariance has no spread across it (a
        // documented limit; the selection is on the truth alone).
        let p = params();
        let m = pedestrian_model(&p);
        for (what, w) in [("CTRV straight", 0.0), ("CTRV turning", 0.3)] {
            let runs = monte_carlo(
                &m,
                Vector5::new(0.0, 0.0, 0.0, 1.3, w),
                ObjectClass::Pedestrian,
                0.5,
                60,
            );
            let all: Vec<&Nees> = runs.iter().collect();
            let walking: Vec<&Nees> = runs.iter().filter(|r| r.min_speed_mps >= 0.5).collect();
            assert!(walking.len() >= 15, "{what}: {} walking runs", walking.len());
            assert_within(&format!("{what} position, all"), &all, |r| r.position, 2);
            assert_within(&format!("{what} position, walking"), &walking, |r| r.position, 2);
            assert_within(
                &format!("{what} position and velocity, walking"),
                &walking,
                |r| r.kinematic,
                4,
            );
            assert_within(&format!("{what} state, walking"), &walking, |r| r.full, 5);
            // Walkers who slow down and stand: the track falls back to
            // constant velocity and stays consistent.
            let stopping: Vec<&Nees> = runs.iter().filter(|r| r.min_speed_mps < 0.5).collect();
            assert!(stopping.len() >= 15, "{what}: {} slowing runs", stopping.len());
            assert_within(
                &format!("{what} position and velocity, slowing down"),
                &stopping,
                |r| r.kinematic,
                4,
            );
        }
    }

    #[test]
    fn the_bicycle_is_consistent_driving_straight() {
        // A 4.5 m car at 8 m/s, β = 0: l_r = 0.3 · 4.5 = 1.35 m.
        let p = params();
        let m = Bicycle {
            speed_accel_sigma_mps2: p.speed_accel_sigma_vehicle_mps2,
            slip_rate_sigma_radps: p.slip_rate_sigma_vehicle_radps,
            yaw_rate_sigma_radps: p.yaw_rate_sigma_vehicle_radps,
            rear_length_m: (p.rear_length_ratio * 4.5).max(p.rear_length_min_car_m),
        };
        assert_eq!(
            model(MotionModel::Bicycle, ObjectClass::Car, 4.5, &p),
            Model::Bicycle(m),
            "the tracker runs this model"
        );
        let runs = monte_carlo(&m, Vector5::new(0.0, 0.0, 0.0, 8.0, 0.0), ObjectClass::Car, 4.5, 20);
        let all: Vec<&Nees> = runs.iter().collect();
        assert_within("bicycle position", &all, |r| r.position, 2);
        assert_within("bicycle position and velocity", &all, |r| r.kinematic, 4);
        assert_within("bicycle state", &all, |r| r.full, 5);
    }

    /// Position RMSE and RMSE of the 2 s prediction of walkers on a circle
    /// of 4 m at 1.3 m/s measured as `class`, by `tracker`'s parameters.
    fn circle_errors(p: TrackerParams, class: ObjectClass) -> (f64, f64) {
        let (r, v) = (4.0, 1.3);
        let w = v / r;
        let truth = |t: f64| [r * (w * t).cos(), r * (w * t).sin()];
        let noise = Normal::new(0.0, p.detector_sigma_m).unwrap();
        let (mut se, mut se_pred, mut n, mut n_pred) = (0.0, 0.0, 0, 0);
        for run in 0..10 {
            let mut rng = ChaCha8Rng::seed_from_u64(run);
            let mut tr = Tracker::new(p);
            for k in 0..400 {
                let t = k as f64 * DT;
                let [x, y] = truth(t);
                let z = SVector::<f64, 2>::new(x + noise.sample(&mut rng), y + noise.sample(&mut rng));
                tr.update(t, &[seen(class, z, w * t + std::f64::consts::FRAC_PI_2, 0.5)]);
                if k < 50 {
                    continue;
                }
                let track = &tr.tracks()[0];
                let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
                (se, n) = (se + d(track.position(), [x, y]), n + 1);
                let ahead = track.predict(0.2, 10).last().unwrap().position;
                (se_pred, n_pred) = (se_pred + d(ahead, truth(t + 2.0)), n_pred + 1);
            }
        }
        ((se / n as f64).sqrt(), (se_pred / n_pred as f64).sqrt())
    }

    #[test]
    fn a_walker_on_a_circle_is_tracked_and_predicted_better_by_ctrv_than_by_cv() {
        // The CV filter with the pedestrian's speed σ (1 m/s², what
        // pedestrians had before CTRV), fed the same walk as unknown.
        let p = params();
        let cv = TrackerParams {
            accel_sigma_other_mps2: p.speed_accel_sigma_pedestrian_mps2,
            ..p
        };
        let (ctrv_rmse, ctrv_pred) = circle_errors(p, ObjectClass::Pedestrian);
        let (cv_rmse, cv_pred) = circle_errors(cv, ObjectClass::Unknown);
        eprintln!(
            "circle: RMSE CTRV {ctrv_rmse:.3} m, CV {cv_rmse:.3} m; 2 s ahead CTRV {ctrv_pred:.3} m, CV {cv_pred:.3} m"
        );
        assert!(ctrv_rmse < cv_rmse, "RMSE CTRV {ctrv_rmse} vs CV {cv_rmse}");
        assert!(ctrv_pred < 0.5 * cv_pred, "2 s ahead: CTRV {ctrv_pred} vs CV {cv_pred}");
    }

    /// A track of `class` after 5 s on a straight walk, its filter's mean
    /// replaced by `mean` (the covariance stays a tracked one).
    fn tracked(class: ObjectClass, length: f64, mean: &[f64]) -> Track {
        let mut tr = Tracker::new(params());
        for k in 0..50 {
            let t = k as f64 * DT;
            tr.update(t, &[seen(class, SVector::<f64, 2>::new(t, 0.0), 0.0, length)]);
        }
        let mut track = tr.tracks()[0].clone();
        match &mut track.filter {
            Filter::Cv(f) => f.mean.copy_from_slice(mean),
            Filter::Ctrv(f) => f.mean.copy_from_slice(mean),
            Filter::Bicycle(f) => f.mean.copy_from_slice(mean),
        }
        track
    }

    /// The predictions at 0.2 s steps match `truth(t)` and each covariance
    /// contains the one before (the difference is positive semi-definite)
    /// with a larger trace.
    fn assert_prediction(track: &Track, truth: impl Fn(f64) -> [f64; 2]) {
        let pr = track.predict(0.2, 20);
        assert_eq!(pr.len(), 20);
        let mut before = track.position_cov();
        for (k, p) in pr.iter().enumerate() {
            let want = truth(0.2 * (k + 1) as f64);
            let err = (p.position[0] - want[0]).hypot(p.position[1] - want[1]);
            assert!(
                err < 1e-9,
                "{:?} step {}: {:?} vs {want:?}",
                track.model(),
                k + 1,
                p.position
            );
            let grown = p.cov - before;
            assert!(
                grown.symmetric_eigen().eigenvalues.min() > -1e-12,
                "step {}: {grown}",
                k + 1
            );
            assert!(grown.trace() > 0.0);
            before = p.cov;
        }
        // The same horizon in 0.1 s steps gives the same covariance.
        let fine = track.predict(0.1, 40);
        assert!((fine[39].cov - pr[19].cov).abs().max() < 1e-9);
    }

    #[test]
    fn predictions_follow_the_models_and_their_covariance_grows() {
        use std::f64::consts::FRAC_PI_4 as YAW;
        let (x0, y0, v) = (1.0, 2.0, 1.3);
        let line = |t: f64| [x0 + v * t * YAW.cos(), y0 + v * t * YAW.sin()];
        let circle = |w: f64, course: f64| {
            move |t: f64| {
                let r = v / w;
                [
                    x0 + r * ((course + w * t).sin() - course.sin()),
                    y0 + r * (course.cos() - (course + w * t).cos()),
                ]
            }
        };
        let cv = tracked(ObjectClass::Unknown, 1.0, &[x0, y0, v * YAW.cos(), v * YAW.sin()]);
        assert_prediction(&cv, line);
        let ped = ObjectClass::Pedestrian;
        assert_prediction(&tracked(ped, 0.5, &[x0, y0, YAW, v, 0.0]), line);
        assert_prediction(&tracked(ped, 0.5, &[x0, y0, YAW, v, 0.4]), circle(0.4, YAW));
        // A 4.5 m car (l_r = 1.35 m) with β = 0.1 turns at v·sin β / l_r
        // along the course yaw + β.
        let car = ObjectClass::Car;
        assert_prediction(&tracked(car, 4.5, &[x0, y0, YAW, v, 0.0]), line);
        let w = v * 0.1f64.sin() / 1.35;
        assert_prediction(&tracked(car, 4.5, &[x0, y0, YAW - 0.1, v, 0.1]), circle(w, YAW));
    }

    #[test]
    fn classes_pick_their_models_once_they_move() {
        let mut tr = Tracker::new(params());
        let classes = [
            ObjectClass::Pedestrian,
            ObjectClass::Cyclist,
            ObjectClass::Car,
            ObjectClass::Barrier,
            ObjectClass::Unknown,
        ];
        let frame = |t: f64| -> Vec<Measurement> {
            classes
                .iter()
                .enumerate()
                .map(|(i, c)| Measurement {
                    class: *c,
                    ..walker_at(20.0 * i as f64 + 1.3 * t, 0.0)
                })
                .collect()
        };
        use MotionModel::*;
        tr.update(0.0, &frame(0.0));
        let models: Vec<_> = tr.tracks().iter().map(Track::model).collect();
        assert_eq!(models, [ConstantVelocity; 5], "standing at birth");
        for k in 1..20 {
            tr.update(k as f64 * DT, &frame(k as f64 * DT));
        }
        let models: Vec<_> = tr.tracks().iter().map(Track::model).collect();
        assert_eq!(models, [Ctrv, Bicycle, Bicycle, ConstantVelocity, ConstantVelocity]);
        // Standing again: back to constant velocity.
        for k in 20..60 {
            tr.update(k as f64 * DT, &frame(19.0 * DT));
        }
        let models: Vec<_> = tr.tracks().iter().map(Track::model).collect();
        assert_eq!(models, [ConstantVelocity; 5], "standing again");
    }

    #[test]
    fn a_walker_who_sets_off_sideways_to_its_measured_yaw_is_followed() {
        // Measured facing +x, walking +y at 1.2 m/s from its first frame (a
        // detector's yaw is not the walking direction).
        let mut tr = Tracker::new(params());
        for k in 0..30 {
            let t = k as f64 * DT;
            tr.update(t, &[walker_at(10.0, -3.0 + 1.2 * t)]);
        }
        let t = &tr.tracks()[0];
        let [vx, vy] = t.velocity();
        assert!((vy - 1.2).abs() < 0.15 && vx.abs() < 0.15, "{:?}", t.velocity());
        assert_eq!(t.model(), MotionModel::Ctrv);
    }

    #[test]
    fn a_model_change_keeps_position_velocity_and_their_covariances() {
        // A moving unknown track, converted along CV → CTRV → bicycle → CV.
        let p = params();
        let cv = tracked(ObjectClass::Unknown, 1.0, &[3.0, 1.0, 0.9, -0.6]);
        let m = walker_at(3.0, 1.0);
        let mut f = cv.filter.clone();
        for class in [ObjectClass::Pedestrian, ObjectClass::Car, ObjectClass::Unknown] {
            f = f.with_model(model(MotionModel::of(class), class, 4.0, &p), &prior(&m, &p));
            let (dv, dvc) = (
                f.velocity() - cv.filter.velocity(),
                f.velocity_cov() - cv.filter.velocity_cov(),
            );
            assert!(dv.norm() < 1e-12 && dvc.abs().max() < 1e-12, "{class:?}: {dv} {dvc}");
            assert!((f.position_cov() - cv.filter.position_cov()).abs().max() < 1e-15);
        }
        let (Filter::Cv(a), Filter::Cv(b)) = (&f, &cv.filter) else {
            panic!("back to CV: {f:?}");
        };
        assert!(
            (a.mean - b.mean).norm() < 1e-12 && (a.cov - b.cov).abs().max() < 1e-12,
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn a_standing_object_takes_its_measured_yaw() {
        let p = params();
        let m = Measurement {
            yaw: 2.0,
            ..walker_at(0.0, 0.0)
        };
        let t = new_track(1, &m, 0.0, &p);
        assert_eq!(t.model(), MotionModel::ConstantVelocity, "standing at birth");
        let f = t
            .filter
            .with_model(model(MotionModel::Ctrv, m.class, 0.6, &p), &prior(&m, &p));
        let Filter::Ctrv(f) = &f else {
            panic!("{f:?}");
        };
        assert_eq!((f.mean[2], f.mean[3]), (2.0, 0.0));
        assert!((f.cov[(2, 2)] - p.initial_yaw_sigma_rad.powi(2)).abs() < 1e-12);
        assert!((f.cov[(3, 3)] - p.initial_velocity_sigma_mps.powi(2)).abs() < 1e-12);
        assert!((f.cov[(4, 4)] - p.initial_yaw_rate_sigma_radps.powi(2)).abs() < 1e-12);
    }

    #[test]
    fn an_unknown_track_turning_pedestrian_keeps_its_velocity() {
        // A walker at (1.1, 0.5) m/s tracked as unknown for 3 s; then the
        // detector classes it. Its twin stays unknown, so the two differ
        // only by the model switch before the frame's update (exact, see
        // above) and the EKF's linearisation of that update: it moves
        // (yaw, v) linearly while the velocity is v·(cos yaw, sin yaw), an
        // error of about v·δyaw²/2 = 0.01 m/s for this frame's 0.16 m/s
        // correction (δyaw ≈ 0.14 rad).
        let p = params();
        let noise = Normal::new(0.0, p.detector_sigma_m).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut tr, mut twin) = (Tracker::new(p), Tracker::new(p));
        for k in 0..=30 {
            let t = k as f64 * DT;
            let (x, y) = (1.1 * t + noise.sample(&mut rng), 0.5 * t + noise.sample(&mut rng));
            let unknown = Measurement {
                class: ObjectClass::Unknown,
                ..walker_at(x, y)
            };
            twin.update(t, &[unknown]);
            tr.update(t, &[if k < 30 { unknown } else { walker_at(x, y) }]);
        }
        let (track, twin) = (&tr.tracks()[0], &twin.tracks()[0]);
        assert_eq!(
            (track.id, track.class, track.model()),
            (1, ObjectClass::Pedestrian, MotionModel::Ctrv)
        );
        assert_eq!(twin.model(), MotionModel::ConstantVelocity);
        let (after, cv) = (Vector2::from(track.velocity()), Vector2::from(twin.velocity()));
        assert!((after - cv).norm() < 0.03, "{after} vs the twin's {cv}");
        assert!((Vector2::from(track.position()) - Vector2::from(twin.position())).norm() < 1e-3);
        let dc = (track.velocity_cov() - twin.velocity_cov()).abs().max();
        assert!(
            dc < 0.1 * twin.velocity_cov().trace(),
            "{} vs {}",
            track.velocity_cov(),
            twin.velocity_cov()
        );
    }

    #[test]
    fn the_same_frames_give_the_same_tracks() {
        let run = || {
            let mut tr = Tracker::new(params());
            for k in 0..40 {
                let t = k as f64 * DT;
                let car = Measurement {
                    class: ObjectClass::Car,
                    ..walker_at(10.0 - 3.0 * t, 2.0)
                };
                tr.update(t, &[walker_at(t, 0.1 * t), car]);
            }
            tr.tracks().to_vec()
        };
        let (a, b) = (run(), run());
        assert_eq!(a.len(), 2);
        assert_eq!(a, b);
    }

    #[test]
    fn a_walker_seen_with_noise_gets_its_velocity() {
        // Constant velocity (1.2, -0.4) m/s at 10 Hz, σ = detector_sigma_m.
        let p = params();
        let noise = Normal::new(0.0, p.detector_sigma_m).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut tr = Tracker::new(p);
        for k in 0..100 {
            let t = k as f64 * 0.1;
            let (x, y) = (1.2 * t, 5.0 - 0.4 * t);
            tr.update(t, &[walker_at(x + noise.sample(&mut rng), y + noise.sample(&mut rng))]);
        }
        assert_eq!(tr.tracks().len(), 1, "one walker, one track");
        assert_eq!(tr.tracks()[0].id, 1);
        let v = tr.tracks()[0].velocity();
        assert!((v[0] - 1.2).abs() < 0.2 && (v[1] + 0.4).abs() < 0.2, "{v:?}");
    }

    #[test]
    fn tracks_are_born_after_m_of_n_and_die_unseen() {
        let p = params();
        let mut tr = Tracker::new(p);
        for k in 0..p.birth_hits {
            assert_eq!(tr.confirmed().count(), 0, "not before {} hits", p.birth_hits);
            tr.update(k as f64 * 0.1, &[walker_at(3.0, 0.0)]);
        }
        assert_eq!(tr.confirmed().count(), 1);
        // A single false positive never confirms.
        tr.update(0.5, &[walker_at(3.0, 0.0), walker_at(20.0, 20.0)]);
        let mut t = 0.6;
        while t < 0.6 + p.death_after_s + 0.2 {
            tr.update(t, &[]);
            t += 0.1;
        }
        assert!(tr.tracks().is_empty(), "{:?}", tr.tracks());
    }

    #[test]
    fn two_crossing_walkers_keep_their_ids() {
        // Two walkers 3 m apart walking towards each other's lines at
        // 1 m/s, passing 1 m apart: the ids stay with the walkers.
        let mut tr = Tracker::new(params());
        for k in 0..60 {
            let t = k as f64 * 0.1;
            tr.update(t, &[walker_at(t, 0.0), walker_at(6.0 - t, 1.0)]);
        }
        let c: Vec<&Track> = tr.confirmed().collect();
        assert_eq!(c.len(), 2);
        let a = c.iter().find(|t| t.id == 1).unwrap();
        assert!(a.velocity()[0] > 0.5 && (a.position()[1]).abs() < 0.3, "{a:?}");
    }

    #[test]
    fn an_unclassified_measurement_keeps_the_tracks_class() {
        let mut tr = Tracker::new(params());
        tr.update(0.0, &[walker_at(3.0, 0.0)]);
        let unknown = Measurement {
            class: ObjectClass::Unknown,
            ..walker_at(3.05, 0.0)
        };
        tr.update(0.1, &[unknown]);
        assert_eq!(tr.tracks()[0].class, ObjectClass::Pedestrian);
        let car = Measurement {
            class: ObjectClass::Car,
            ..walker_at(3.1, 0.0)
        };
        tr.update(0.2, &[car]);
        assert_eq!(tr.tracks()[0].class, ObjectClass::Car, "a classified one changes it");
        let mut fresh = Tracker::new(params());
        fresh.update(0.0, &[unknown]);
        assert_eq!(fresh.tracks()[0].class, ObjectClass::Unknown);
    }
}
