//! NDT scan matching: the point-to-distribution form of Magnusson (2009),
//! as PCL's `NormalDistributionsTransform` and Autoware's `ndt_omp`
//! implement it.
//!
//! Each scan point `x`, moved by the pose `p`, scores against every map
//! voxel whose mean lies within one resolution of it:
//! `s = −d1 · exp(−d2/2 · x'ᵀ Σ⁻¹ x')`, `x' = T(x, p) − μ`, with `d1`, `d2`
//! fitted to a normal plus a uniform outlier share (`outlier_ratio`).
//! Newton's method maximises the sum with the analytic gradient and
//! Hessian, each step's length chosen by the More–Thuente line search and
//! capped at `step_size_m`. It stops when a step is shorter than
//! `transformation_epsilon_m` (Autoware's rule; PCL 1.13 compares the
//! *squared translation* of the step with the epsilon instead, see the
//! README) or after `max_iterations`.
use crate::line_search::LineSearch;
use crate::map::NdtMap;
use crate::pose::{self, PoseParams, RotationDerivatives};
use nalgebra::{Isometry3, Matrix3, Matrix6, Vector3, Vector6};
use rayon::prelude::*;
use serde::Deserialize;

/// Which score decides whether a match converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScoreKind {
    /// Nearest-voxel transformation likelihood: the mean over matched
    /// points of the best voxel's score (Autoware's default).
    Nvtl,
    /// Transform probability: the summed score over all scan points.
    TransformProbability,
}

/// `[localization.ndt]`: the matcher.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NdtParams {
    /// Longest Newton step in the 6-D parameter space (m and rad mixed, as
    /// PCL and Autoware define it): 0.1.
    pub step_size_m: f64,
    /// A step shorter than this ends the optimisation: 0.01.
    pub transformation_epsilon_m: f64,
    /// Newton iterations at most: 30.
    pub max_iterations: usize,
    /// Share of scan points assumed not to belong to the map: 0.55.
    pub outlier_ratio: f64,
    /// Which score judges convergence.
    pub converged_score: ScoreKind,
    /// NVTL a converged match needs: 2.3.
    pub converged_nvtl: f64,
    /// Transform probability a converged match needs: 3.0.
    pub converged_transform_probability: f64,
    /// Finite scan points a match needs.
    pub min_scan_points: usize,
    /// Threads over the scan points (1 = on the caller's thread).
    pub threads: usize,
}

/// How a match ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatchStatus {
    /// The steps shrank below the epsilon and the score passed.
    Converged,
    /// Still moving after `max_iterations`: not used.
    IterationLimit,
    /// The optimum's score is below the threshold: not used.
    LowScore,
}

/// A match of one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct NdtMatch {
    /// The scan's pose in the map frame.
    pub pose: Isometry3<f64>,
    /// The same as [`PoseParams`].
    pub params: PoseParams,
    /// Laplace approximation of the pose covariance, the inverse of the
    /// negated score Hessian at the optimum (order x, y, z, roll, pitch,
    /// yaw), when that is positive definite.
    pub covariance: Option<Matrix6<f64>>,
    /// Nearest-voxel transformation likelihood at the optimum.
    pub nvtl: f64,
    /// Transform probability at the optimum.
    pub transform_probability: f64,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Score evaluations (line-search trials included).
    pub evaluations: usize,
    /// Scan points with at least one voxel near them at the optimum.
    pub matched_points: usize,
    /// Finite scan points used.
    pub scan_points: usize,
    /// How it ended.
    pub status: MatchStatus,
}

impl NdtMatch {
    /// Converged with a passing score: fit to update the estimate.
    pub fn is_usable(&self) -> bool {
        self.status == MatchStatus::Converged
    }
}

/// Why a scan could not be matched at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NdtError {
    /// A parameter is outside its range.
    #[error("[localization.ndt] {field} = {value} is out of range ({expected})")]
    BadParameter {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The scan has too few finite points.
    #[error("the scan has {finite} finite points, a match needs {min}")]
    TooFewPoints {
        /// Finite points.
        finite: usize,
        /// `min_scan_points`.
        min: usize,
    },
    /// The initial guess is not finite.
    #[error("the initial guess is not a finite pose")]
    BadGuess,
    /// At the initial guess no scan point is near a map voxel.
    #[error("no scan point lies near the map at the initial guess ({points} points)")]
    NoOverlap {
        /// Finite points.
        points: usize,
    },
    /// The worker threads could not be started.
    #[error("NDT worker threads: {0}")]
    Threads(String),
}

/// Score, gradient and Hessian of the NDT objective at one pose.
#[derive(Debug, Clone, Copy, Default)]
struct Derivatives {
    score: f64,
    gradient: Vector6<f64>,
    hessian: Matrix6<f64>,
    /// Sum over matched points of their best voxel's score.
    nearest_sum: f64,
    matched: usize,
}

impl std::ops::AddAssign for Derivatives {
    fn add_assign(&mut self, o: Self) {
        self.score += o.score;
        self.gradient += o.gradient;
        self.hessian += o.hessian;
        self.nearest_sum += o.nearest_sum;
        self.matched += o.matched;
    }
}

/// Points per parallel work item; partial sums are added in chunk order, so
/// the result does not depend on the thread count.
const CHUNK: usize = 256;

/// A matcher against one map.
pub struct NdtMatcher {
    map: NdtMap,
    params: NdtParams,
    d1: f64,
    d2: f64,
    pool: Option<rayon::ThreadPool>,
}

impl std::fmt::Debug for NdtMatcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NdtMatcher")
            .field("voxels", &self.map.voxels().len())
            .field("params", &self.params)
            .finish()
    }
}

/// Magnusson's (2009, eq. 6.8) fit of `−d1 · exp(−d2/2 · q)` to the
/// log-likelihood of a normal plus a uniform share over a voxel.
fn gauss_constants(outlier_ratio: f64, resolution: f64) -> (f64, f64) {
    let c1 = 10.0 * (1.0 - outlier_ratio);
    let c2 = outlier_ratio / resolution.powi(3);
    let d3 = -c2.ln();
    let d1 = -(c1 + c2).ln() - d3;
    let d2 = -2.0 * ((-(c1 * (-0.5f64).exp() + c2).ln() - d3) / d1).ln();
    (d1, d2)
}

impl NdtMatcher {
    /// A matcher of scans against `map`.
    pub fn new(map: NdtMap, params: NdtParams) -> Result<Self, NdtError> {
        check(&params)?;
        let (d1, d2) = gauss_constants(params.outlier_ratio, map.params().resolution_m);
        let pool = if params.threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(params.threads)
                    .thread_name(|i| format!("ndt-{i}"))
                    .build()
                    .map_err(|e| NdtError::Threads(e.to_string()))?,
            )
        } else {
            None
        };
        Ok(Self {
            map,
            params,
            d1,
            d2,
            pool,
        })
    }

    /// The map.
    pub fn map(&self) -> &NdtMap {
        &self.map
    }

    /// The parameters.
    pub fn params(&self) -> &NdtParams {
        &self.params
    }

    /// Registers `scan` (points in the frame whose pose is sought, m; the
    /// caller downsamples it) from the initial guess `guess`.
    pub fn align(&self, scan: &[Vector3<f64>], guess: &Isometry3<f64>) -> Result<NdtMatch, NdtError> {
        let finite: Vec<Vector3<f64>> = scan
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .copied()
            .collect();
        if finite.len() < self.params.min_scan_points.max(1) {
            return Err(NdtError::TooFewPoints {
                finite: finite.len(),
                min: self.params.min_scan_points,
            });
        }
        let mut p = pose::params(guess);
        if !p.iter().all(|v| v.is_finite()) {
            return Err(NdtError::BadGuess);
        }
        let mut d = self.derivatives(&finite, &p);
        if d.matched == 0 {
            return Err(NdtError::NoOverlap { points: finite.len() });
        }
        let search = LineSearch::default();
        let eps = self.params.transformation_epsilon_m;
        let mut iterations = 0;
        let mut evaluations = 1;
        let mut settled = false;
        while iterations < self.params.max_iterations {
            let Some(delta) = newton_step(&d) else {
                settled = true;
                break;
            };
            let length = delta.norm();
            let mut dir = delta / length;
            // Minimise φ = −score along `dir`; reverse a non-descent direction
            // (an indefinite Hessian far from the optimum), as PCL does.
            let mut dphi0 = -d.gradient.dot(&dir);
            if dphi0 > 0.0 {
                dir = -dir;
                dphi0 = -dphi0;
            }
            if dphi0 == 0.0 {
                settled = true;
                break;
            }
            let mut last = d;
            let step = search.search(-d.score, dphi0, length, eps / 2.0, self.params.step_size_m, |a| {
                last = self.derivatives(&finite, &(p + dir * a));
                (-last.score, -last.gradient.dot(&dir))
            });
            evaluations += step.evaluations;
            iterations += 1;
            p += dir * step.a;
            d = last;
            if step.a < eps {
                settled = true;
                break;
            }
        }
        let nvtl = if d.matched > 0 {
            d.nearest_sum / d.matched as f64
        } else {
            0.0
        };
        let transform_probability = d.score / finite.len() as f64;
        let score_ok = match self.params.converged_score {
            ScoreKind::Nvtl => nvtl >= self.params.converged_nvtl,
            ScoreKind::TransformProbability => transform_probability >= self.params.converged_transform_probability,
        };
        let status = match (settled, score_ok) {
            (false, _) => MatchStatus::IterationLimit,
            (true, false) => MatchStatus::LowScore,
            (true, true) => MatchStatus::Converged,
        };
        let covariance = (-d.hessian).cholesky().map(|c| c.inverse());
        Ok(NdtMatch {
            pose: pose::isometry(&p),
            params: p,
            covariance,
            nvtl,
            transform_probability,
            iterations,
            evaluations,
            matched_points: d.matched,
            scan_points: finite.len(),
            status,
        })
    }

    /// The objective's score alone at `pose` (for checks and plots).
    pub fn score(&self, scan: &[Vector3<f64>], pose: &Isometry3<f64>) -> f64 {
        self.derivatives(scan, &pose::params(pose)).score
    }

    fn derivatives(&self, scan: &[Vector3<f64>], p: &PoseParams) -> Derivatives {
        let rot = RotationDerivatives::at(p);
        let t = Vector3::new(p[0], p[1], p[2]);
        let chunk = |c: &[Vector3<f64>]| {
            let mut acc = Derivatives::default();
            for x in c {
                self.accumulate(&rot, &t, x, &mut acc);
            }
            acc
        };
        let parts: Vec<Derivatives> = match &self.pool {
            Some(pool) => pool.install(|| scan.par_chunks(CHUNK).map(chunk).collect()),
            None => scan.chunks(CHUNK).map(chunk).collect(),
        };
        let mut total = Derivatives::default();
        for part in parts {
            total += part;
        }
        total
    }

    /// Adds one scan point's terms (Magnusson 2009, eqs. 6.10–6.13). The
    /// point Jacobian is `[I | A]` with `A` the three angular columns, so
    /// the Hessian is built from 3×3 blocks.
    #[inline]
    fn accumulate(&self, rot: &RotationDerivatives, t: &Vector3<f64>, x: &Vector3<f64>, acc: &mut Derivatives) {
        let moved = rot.r * x + t;
        let mut best: Option<f64> = None;
        // Built only for points that meet a voxel.
        let mut angular: Option<(Matrix3<f64>, PointHessian)> = None;
        let (d1, d2) = (self.d1, self.d2);
        self.map.for_each_near(&moved, |v| {
            let xd = moved - v.mean;
            let c = &v.inverse_covariance;
            let cx: Vector3<f64> = c * xd;
            let e = (-0.5 * d2 * xd.dot(&cx)).exp();
            if !e.is_finite() {
                return;
            }
            let s = -d1 * e;
            acc.score += s;
            best = Some(best.map_or(s, |b: f64| b.max(s)));
            let (a, h) = angular.get_or_insert_with(|| {
                let cols = rot.point_jacobian(x);
                (Matrix3::from_columns(&cols[3..]), rot.point_hessian(x))
            });
            let w = d1 * d2 * e;
            // x'ᵀ Σ⁻¹ ∂T/∂p: the translation part is Σ⁻¹x' itself.
            let g_ang: Vector3<f64> = a.transpose() * cx;
            let ca: Matrix3<f64> = c * *a;
            let tt = c - d2 * cx * cx.transpose();
            let tr = ca - d2 * cx * g_ang.transpose();
            let mut rr = a.transpose() * ca - d2 * g_ang * g_ang.transpose();
            for i in 0..3 {
                for j in 0..3 {
                    rr[(i, j)] += cx.dot(&h[i][j]);
                }
            }
            acc.gradient.fixed_rows_mut::<3>(0).axpy(w, &cx, 1.0);
            acc.gradient.fixed_rows_mut::<3>(3).axpy(w, &g_ang, 1.0);
            let mut block = |r: usize, c: usize, m: Matrix3<f64>| {
                let mut view = acc.hessian.fixed_view_mut::<3, 3>(r, c);
                view += m * w;
            };
            block(0, 0, tt);
            block(0, 3, tr);
            block(3, 0, tr.transpose());
            block(3, 3, rr);
        });
        if let Some(b) = best {
            acc.nearest_sum += b;
            acc.matched += 1;
        }
    }
}

/// `∂²T(x)/∂angle_i∂angle_j` of one point.
type PointHessian = [[Vector3<f64>; 3]; 3];

/// Newton's step `H Δ = −g` for the score (a maximum: H negative definite
/// near it), solved by SVD so a singular Hessian gives the least-squares
/// step; `None` when the step is zero or not finite.
fn newton_step(d: &Derivatives) -> Option<Vector6<f64>> {
    let svd = d.hessian.svd(true, true);
    let delta = svd.solve(&(-d.gradient), 1e-12).ok()?;
    let n = delta.norm();
    (n.is_finite() && n > 0.0).then_some(delta)
}

fn check(p: &NdtParams) -> Result<(), NdtError> {
    let bad = |field, value, expected| Err(NdtError::BadParameter { field, value, expected });
    if !(p.step_size_m.is_finite() && p.step_size_m > 0.0) {
        return bad("step_size_m", p.step_size_m, "> 0");
    }
    if !(p.transformation_epsilon_m > 0.0 && p.transformation_epsilon_m < p.step_size_m * 2.0) {
        return bad(
            "transformation_epsilon_m",
            p.transformation_epsilon_m,
            "in (0, 2 step_size_m)",
        );
    }
    if p.max_iterations == 0 {
        return bad("max_iterations", 0.0, ">= 1");
    }
    if !(p.outlier_ratio > 0.0 && p.outlier_ratio < 1.0) {
        return bad("outlier_ratio", p.outlier_ratio, "in (0, 1)");
    }
    if p.threads == 0 {
        return bad("threads", 0.0, ">= 1");
    }
    Ok(())
}

/// The returns of a cloud as points for matching.
pub fn points_of(cloud: &tandem_pointcloud::PointCloud) -> Vec<Vector3<f64>> {
    cloud
        .points
        .iter()
        .filter(|p| p.is_return())
        .map(|p| Vector3::new(p.x as f64, p.y as f64, p.z as f64))
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::downsample::voxel_downsample;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A street: road, two facades with recesses, poles, a parked box.
    pub(crate) fn street(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                let x: f64 = rng.gen_range(-25.0..25.0);
                match rng.gen_range(0..10) {
                    0..=3 => Vector3::new(x, rng.gen_range(-8.0..8.0), 0.02 * x.sin()),
                    4 | 5 => {
                        let recess = if (x / 6.0).floor() as i64 % 2 == 0 { 0.0 } else { 1.0 };
                        Vector3::new(x, 8.0 + recess, rng.gen_range(0.0..6.0))
                    }
                    6 | 7 => Vector3::new(x, -8.0 - 0.5 * (x / 4.0).cos(), rng.gen_range(0.0..6.0)),
                    8 => {
                        let pole = (rng.gen_range(-4..4) * 6) as f64 + 1.5;
                        let a = rng.gen_range(0.0..std::f64::consts::TAU);
                        Vector3::new(pole + 0.15 * a.cos(), 5.5 + 0.15 * a.sin(), rng.gen_range(0.0..4.0))
                    }
                    _ => {
                        // A parked car, 4.5 × 1.8 × 1.5 m, its sides.
                        let s = rng.gen_range(0.0..1.0);
                        let h = rng.gen_range(0.0..1.5);
                        if rng.gen_bool(0.5) {
                            Vector3::new(3.0 + 4.5 * s, -4.0 + 1.8 * rng.gen_range(0..2) as f64, h)
                        } else {
                            Vector3::new(3.0 + 4.5 * rng.gen_range(0..2) as f64, -4.0 + 1.8 * s, h)
                        }
                    }
                }
            })
            .collect()
    }

    pub(crate) fn matcher(points: &[Vector3<f64>], threads: usize) -> NdtMatcher {
        let mut p = crate::configured();
        p.ndt.threads = threads;
        NdtMatcher::new(NdtMap::build(points, p.map).unwrap(), p.ndt).unwrap()
    }

    fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
        pose::isometry(&Vector6::new(x, y, z, roll, pitch, yaw))
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let map_pts = street(&mut rng, 40_000);
        let m = matcher(&map_pts, 1);
        let scan: Vec<_> = street(&mut rng, 2000);
        let p = Vector6::new(0.3, -0.2, 0.05, 0.01, -0.02, 0.04);
        let d = m.derivatives(&scan, &p);
        assert!(d.matched > 1500);
        let h = 1e-6;
        for i in 0..6 {
            let mut a = p;
            let mut b = p;
            a[i] += h;
            b[i] -= h;
            let (da, db) = (m.derivatives(&scan, &a), m.derivatives(&scan, &b));
            let g = (da.score - db.score) / (2.0 * h);
            assert!(
                (g - d.gradient[i]).abs() <= 1e-5 * d.gradient.norm().max(1.0),
                "gradient {i}: analytic {} vs numeric {g}",
                d.gradient[i]
            );
            let col = (da.gradient - db.gradient) / (2.0 * h);
            for j in 0..6 {
                assert!(
                    (col[j] - d.hessian[(j, i)]).abs() <= 1e-4 * d.hessian.norm().max(1.0),
                    "hessian ({j}, {i}): analytic {} vs numeric {}",
                    d.hessian[(j, i)],
                    col[j]
                );
            }
        }
    }

    #[test]
    fn recovers_a_known_transform_of_a_synthetic_street() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let map_pts = street(&mut rng, 60_000);
        let m = matcher(&map_pts, 2);
        let truth = pose(0.5, -0.3, 0.05, 0.005, -0.01, 0.035);
        // The scan: map-frame points seen from `truth`, with noise.
        let inv = truth.inverse();
        let scan_map = street(&mut rng, 20_000);
        let scan: Vec<_> = scan_map
            .iter()
            .map(|p| inv * nalgebra::Point3::from(*p + Vector3::new(rng.gen_range(-0.02..0.02), 0.0, 0.0)))
            .map(|p| p.coords)
            .collect();
        let scan = voxel_downsample(&scan, crate::configured().scan_leaf_m);
        let r = m.align(&scan, &Isometry3::identity()).unwrap();
        let err = r.pose.inverse() * truth;
        assert!(
            err.translation.vector.norm() < 0.05 && err.rotation.angle() < 0.2f64.to_radians(),
            "error {} m, {}°, {r:?}",
            err.translation.vector.norm(),
            err.rotation.angle().to_degrees()
        );
        assert_eq!(r.status, MatchStatus::Converged, "{r:?}");
        assert!(r.covariance.is_some());
        // One thread or two: the same bits.
        let one = matcher(&map_pts, 1).align(&scan, &Isometry3::identity()).unwrap();
        assert_eq!(one, r);
    }

    #[test]
    fn bad_scans_are_reported_never_a_jump() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let map_pts = street(&mut rng, 30_000);
        let m = matcher(&map_pts, 1);
        let guess = pose(0.5, 0.0, 0.0, 0.0, 0.0, 0.1);
        assert!(matches!(
            m.align(&[], &guess),
            Err(NdtError::TooFewPoints { finite: 0, .. })
        ));
        let few: Vec<_> = street(&mut rng, 50);
        assert!(matches!(
            m.align(&few, &guess),
            Err(NdtError::TooFewPoints { finite: 50, .. })
        ));
        let nan = vec![Vector3::repeat(f64::NAN); 5000];
        assert!(matches!(
            m.align(&nan, &guess),
            Err(NdtError::TooFewPoints { finite: 0, .. })
        ));
        // A scan of somewhere the map does not cover.
        let far: Vec<_> = street(&mut rng, 3000)
            .iter()
            .map(|p| p + Vector3::new(500.0, 0.0, 0.0))
            .collect();
        assert!(matches!(m.align(&far, &guess), Err(NdtError::NoOverlap { .. })));
        // NaN points among good ones are dropped, not fatal.
        let mut mixed = voxel_downsample(&street(&mut rng, 20_000), 1.0);
        let good = mixed.len();
        mixed.extend(std::iter::repeat_n(Vector3::new(f64::NAN, 1.0, 1.0), 100));
        let r = m.align(&mixed, &guess).unwrap();
        assert_eq!(r.scan_points, good);
        let bad_guess = pose(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert!(matches!(m.align(&mixed, &bad_guess), Err(NdtError::BadGuess)));
        // A scan of a flat plane only: no score worth using.
        let plane: Vec<_> = (0..4000)
            .map(|_| Vector3::new(rng.gen_range(-20.0..20.0), rng.gen_range(-20.0..20.0), 3.0))
            .collect();
        if let Ok(r) = m.align(&plane, &guess) {
            assert!(!r.is_usable(), "{r:?}");
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let p = crate::configured();
        let map = NdtMap::build(&street(&mut rng, 5000), p.map).unwrap();
        let mut n = p.ndt;
        n.outlier_ratio = 1.5;
        assert!(matches!(
            NdtMatcher::new(map, n),
            Err(NdtError::BadParameter {
                field: "outlier_ratio",
                ..
            })
        ));
    }
}
