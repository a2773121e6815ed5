//! The localizer: NDT poses and the twist fused by the EKF, initialised
//! from GNSS, re-initialised when lost.
//!
//! - **Start-up.** The first scan after a GNSS fix is matched from a search
//!   over poses around the fix (`init_yaw_steps` headings × five positions
//!   within the fix's accuracy, about Autoware's 200 particles): each is
//!   scored once, the best `init_candidates` are matched, and the best
//!   usable match starts the EKF. GNSS gives no heading, hence the search.
//!   A match that slid further than `max_search_offset_m` from the fix is
//!   a wrong one and is not used (on a featureless stretch NDT slides).
//! - **Tracking.** Each scan is matched from the EKF's prediction at the
//!   scan's time; a usable match updates the EKF with the configured pose
//!   covariance (Autoware's fixed `output_pose_covariance`); twists update
//!   it at their rate.
//! - **Lost.** After `lost_after_scans` unusable matches in a row the
//!   estimate is *lost*: the EKF keeps dead-reckoning on the twist, and each
//!   later scan is matched from a search around that estimate (or around a
//!   fresh GNSS fix) until one is usable again.
use crate::ekf::{Ekf, EkfState, PoseMeasurement, Rejection, TwistMeasurement};
use crate::ndt::{NdtError, NdtMatch, NdtMatcher};
use crate::{downsample::voxel_downsample, pose, LocalizationParams, NdtMap};
use nalgebra::{Isometry3, Matrix2, Matrix3, Matrix6, Vector2, Vector3, Vector6};
use serde::Deserialize;

/// `[localization.localizer]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalizerParams {
    /// Headings tried at start-up and after a loss (evenly over 360°).
    pub init_yaw_steps: usize,
    /// Best-scored poses of the search that are matched.
    pub init_candidates: usize,
    /// Unusable matches in a row after which the estimate is lost.
    pub lost_after_scans: usize,
    /// 1σ of an NDT position handed to the EKF, m (Autoware: 0.15).
    pub pose_sigma_m: f64,
    /// 1σ of an NDT heading handed to the EKF, rad (Autoware: 0.025).
    pub pose_yaw_sigma_rad: f64,
    /// 1σ of the measured speed, m/s.
    pub twist_speed_sigma_mps: f64,
    /// 1σ of the measured yaw rate, rad/s.
    pub twist_yaw_rate_sigma_radps: f64,
    /// A GNSS fix older than this does not start the search, s.
    pub gnss_max_age_s: f64,
    /// A search's match farther than this (plus the search's spread) from
    /// where the search was centred is a wrong one: NDT slid along
    /// featureless ground or locked onto look-alike structure, m.
    pub max_search_offset_m: f64,
}

/// Where the localizer stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LocalizerState {
    /// No estimate yet: waiting for a GNSS fix and a scan.
    Uninitialised,
    /// NDT matches are updating the estimate.
    Tracking,
    /// Too many unusable matches: dead-reckoning, searching.
    Lost,
}

/// What became of one scan.
#[derive(Debug, Clone, PartialEq)]
pub enum ScanOutcome {
    /// Waiting for a GNSS fix to start from.
    NoFix,
    /// The search found a pose: the estimate starts (or restarts) there.
    Initialised(NdtMatch),
    /// The search found nothing usable.
    SearchFailed,
    /// Matched and used.
    Used(NdtMatch),
    /// Matched, but the EKF refused it.
    Rejected(NdtMatch, Rejection),
    /// Matched without convergence or with a low score: not used.
    Unusable(NdtMatch),
    /// Not matched at all (too few points, no overlap).
    Failed(NdtError),
}

/// Counts for the run summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct LocalizerStats {
    /// Scans given.
    pub scans: usize,
    /// NDT poses the EKF used.
    pub used: usize,
    /// Poses the EKF's gate refused.
    pub rejected: usize,
    /// Matches not converged or scoring low.
    pub unusable: usize,
    /// Scans not matched at all.
    pub failed: usize,
    /// Start-ups and re-initialisations.
    pub initialisations: usize,
    /// Times the estimate was lost.
    pub losses: usize,
}

/// A GNSS fix as the localizer takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Time, s.
    pub t_s: f64,
    /// Antenna position, m.
    pub xy: Vector2<f64>,
    /// Reported 1σ, m.
    pub std_m: f64,
}

/// The localizer.
#[derive(Debug)]
pub struct Localizer {
    matcher: NdtMatcher,
    params: LocalizationParams,
    ekf: Option<Ekf>,
    state: LocalizerState,
    bad_in_a_row: usize,
    fix: Option<Fix>,
    antenna_x_m: f64,
    stats: LocalizerStats,
}

/// Why a localizer could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizerError {
    /// The matcher's parameters.
    #[error(transparent)]
    Ndt(#[from] NdtError),
    /// A `[localization.localizer]` parameter.
    #[error("[localization.localizer] {0}")]
    BadParameter(&'static str),
}

impl Localizer {
    /// A localizer on `map`; `antenna_x_m` is where the GNSS antenna sits
    /// ahead of the rear axle.
    pub fn new(map: NdtMap, params: LocalizationParams, antenna_x_m: f64) -> Result<Self, LocalizerError> {
        let l = &params.localizer;
        if l.init_yaw_steps == 0 || l.init_candidates == 0 || l.lost_after_scans == 0 {
            return Err(LocalizerError::BadParameter(
                "init_yaw_steps, init_candidates and lost_after_scans must be at least 1",
            ));
        }
        if !(l.pose_sigma_m > 0.0
            && l.pose_yaw_sigma_rad > 0.0
            && l.twist_speed_sigma_mps > 0.0
            && l.twist_yaw_rate_sigma_radps > 0.0)
        {
            return Err(LocalizerError::BadParameter("every *_sigma_* must be positive"));
        }
        Ok(Self {
            matcher: NdtMatcher::new(map, params.ndt)?,
            params,
            ekf: None,
            state: LocalizerState::Uninitialised,
            bad_in_a_row: 0,
            fix: None,
            antenna_x_m,
            stats: LocalizerStats::default(),
        })
    }

    /// Where it stands.
    pub fn state(&self) -> LocalizerState {
        self.state
    }

    /// The counts so far.
    pub fn stats(&self) -> LocalizerStats {
        self.stats
    }

    /// The estimate and its covariance, once initialised.
    pub fn estimate(&self) -> Option<(EkfState, Matrix6<f64>)> {
        self.ekf.as_ref().map(|e| (e.state(), e.covariance()))
    }

    /// Predicts the estimate up to `t_s`.
    pub fn predict_to(&mut self, t_s: f64) {
        if let Some(e) = &mut self.ekf {
            e.predict_to(t_s);
        }
    }

    /// A measured speed and yaw rate at `t_s`.
    pub fn on_twist(&mut self, t_s: f64, speed_mps: f64, yaw_rate_radps: f64) -> Result<(), Rejection> {
        let l = &self.params.localizer;
        let cov = Matrix2::from_diagonal(&Vector2::new(
            l.twist_speed_sigma_mps.powi(2),
            l.twist_yaw_rate_sigma_radps.powi(2),
        ));
        match &mut self.ekf {
            Some(e) => e.update_twist(&TwistMeasurement {
                stamp_s: t_s,
                twist: Vector2::new(speed_mps, yaw_rate_radps),
                covariance: cov,
            }),
            None => Ok(()),
        }
    }

    /// A GNSS fix (kept to start or restart from).
    pub fn on_gnss(&mut self, fix: Fix) {
        if fix.xy.iter().all(|v| v.is_finite()) && fix.std_m.is_finite() {
            self.fix = Some(fix);
        }
    }

    /// A scan taken at `t_s`, its points in the rear-axle frame at that
    /// time (deskewed), m.
    pub fn on_scan(&mut self, t_s: f64, points: &[Vector3<f64>]) -> ScanOutcome {
        self.stats.scans += 1;
        let scan = voxel_downsample(points, self.params.scan_leaf_m);
        let outcome = match (self.state, &self.ekf) {
            (LocalizerState::Tracking, Some(e)) => {
                let s = e.state();
                self.track(t_s, &scan, &level_pose(s.x_m, s.y_m, s.yaw_rad))
            }
            _ => self.search(t_s, &scan),
        };
        match &outcome {
            ScanOutcome::Used(_) => self.stats.used += 1,
            ScanOutcome::Rejected(..) => self.stats.rejected += 1,
            ScanOutcome::Unusable(_) => self.stats.unusable += 1,
            ScanOutcome::Failed(_) => self.stats.failed += 1,
            ScanOutcome::Initialised(_) => self.stats.initialisations += 1,
            ScanOutcome::NoFix | ScanOutcome::SearchFailed => {}
        }
        if self.state == LocalizerState::Tracking {
            let bad = !matches!(outcome, ScanOutcome::Used(_) | ScanOutcome::Initialised(_));
            self.bad_in_a_row = if bad { self.bad_in_a_row + 1 } else { 0 };
            if self.bad_in_a_row >= self.params.localizer.lost_after_scans {
                self.state = LocalizerState::Lost;
                self.stats.losses += 1;
            }
        }
        outcome
    }

    fn pose_measurement(&self, t_s: f64, m: &NdtMatch) -> PoseMeasurement {
        let l = &self.params.localizer;
        let p = &m.params;
        PoseMeasurement {
            stamp_s: t_s,
            pose: Vector3::new(p[0], p[1], heading(&m.pose)),
            covariance: Matrix3::from_diagonal(&Vector3::new(
                l.pose_sigma_m.powi(2),
                l.pose_sigma_m.powi(2),
                l.pose_yaw_sigma_rad.powi(2),
            )),
        }
    }

    fn track(&mut self, t_s: f64, scan: &[Vector3<f64>], guess: &Isometry3<f64>) -> ScanOutcome {
        match self.matcher.align(scan, guess) {
            Err(e) => ScanOutcome::Failed(e),
            Ok(m) if !m.is_usable() => ScanOutcome::Unusable(m),
            Ok(m) => {
                let z = self.pose_measurement(t_s, &m);
                let ekf = self.ekf.as_mut().expect("tracking has an estimate");
                match ekf.update_pose(&z) {
                    Ok(()) => ScanOutcome::Used(m),
                    Err(r) => ScanOutcome::Rejected(m, r),
                }
            }
        }
    }

    /// The search around a fresh fix, else around the dead-reckoned
    /// estimate.
    fn search(&mut self, t_s: f64, scan: &[Vector3<f64>]) -> ScanOutcome {
        let l = self.params.localizer;
        let fresh = self.fix.filter(|f| (t_s - f.t_s).abs() <= l.gnss_max_age_s);
        let (centre, spread, yaws): (Vector2<f64>, f64, Vec<f64>) = match (fresh, &self.ekf) {
            (Some(f), _) => (f.xy, f.std_m.clamp(0.5, 3.0), yaw_grid(l.init_yaw_steps)),
            (None, Some(e)) => {
                let s = e.state();
                // Around the estimate: its heading and its neighbours only.
                let step = std::f64::consts::TAU / l.init_yaw_steps as f64;
                (
                    Vector2::new(s.x_m, s.y_m),
                    1.0,
                    vec![s.yaw_rad - step, s.yaw_rad, s.yaw_rad + step],
                )
            }
            (None, None) => return ScanOutcome::NoFix,
        };
        let antenna = if fresh.is_some() { self.antenna_x_m } else { 0.0 };
        let mut candidates: Vec<(f64, Isometry3<f64>)> = Vec::new();
        for &yaw in &yaws {
            let (s, c) = yaw.sin_cos();
            // The rear axle behind the antenna, for this heading.
            let axle = centre - Vector2::new(c, s) * antenna;
            for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
                let guess = level_pose(axle.x + dx * spread, axle.y + dy * spread, yaw);
                candidates.push((self.matcher.score(scan, &guess), guess));
            }
        }
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        let gate_m = l.max_search_offset_m + spread + antenna;
        let best = candidates
            .iter()
            .take(l.init_candidates)
            .filter_map(|(_, g)| self.matcher.align(scan, g).ok())
            .filter(NdtMatch::is_usable)
            .filter(|m| Vector2::new(m.params[0], m.params[1]).metric_distance(&centre) <= gate_m)
            .max_by(|a, b| a.nvtl.total_cmp(&b.nvtl));
        let Some(m) = best else {
            return ScanOutcome::SearchFailed;
        };
        let p = &m.params;
        let state = EkfState {
            x_m: p[0],
            y_m: p[1],
            yaw_rad: heading(&m.pose),
            yaw_bias_rad: 0.0,
            vx_mps: self.ekf.as_ref().map_or(0.0, |e| e.state().vx_mps),
            wz_radps: self.ekf.as_ref().map_or(0.0, |e| e.state().wz_radps),
        };
        let z = self.pose_measurement(t_s, &m);
        let mut cov = Matrix6::zeros();
        cov.fixed_view_mut::<3, 3>(0, 0).copy_from(&z.covariance);
        for (k, v) in INITIAL_UNMEASURED_VARIANCE.into_iter().enumerate() {
            cov[(3 + k, 3 + k)] = v;
        }
        match Ekf::new(self.params.ekf, t_s, state, cov) {
            Ok(e) => {
                self.ekf = Some(e);
                self.state = LocalizerState::Tracking;
                self.bad_in_a_row = 0;
                ScanOutcome::Initialised(m)
            }
            Err(_) => ScanOutcome::SearchFailed,
        }
    }
}

/// Initial variances of the states a match does not give: yaw bias
/// (rad²), speed ((m/s)²) and yaw rate ((rad/s)²); the twist updates
/// settle the last two within a few steps.
const INITIAL_UNMEASURED_VARIANCE: [f64; 3] = [1e-4, 1.0, 0.1];

/// A pose on the ground plane.
pub fn level_pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    pose::isometry(&Vector6::new(x, y, 0.0, 0.0, 0.0, yaw))
}

/// The heading of a pose: where its x axis points in the plane.
pub fn heading(p: &Isometry3<f64>) -> f64 {
    let x = p.rotation * Vector3::x();
    x.y.atan2(x.x)
}

fn yaw_grid(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| -std::f64::consts::PI + std::f64::consts::TAU * k as f64 / n as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ndt::tests::street;
    use nalgebra::Point3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn localizer(rng: &mut ChaCha8Rng) -> Localizer {
        let p = crate::configured();
        Localizer::new(NdtMap::build(&street(rng, 80_000), p.map).unwrap(), p, 1.2).unwrap()
    }

    /// What the car at `truth` sees of the street, in its rear-axle frame.
    fn scan_at(rng: &mut ChaCha8Rng, truth: &Isometry3<f64>) -> Vec<Vector3<f64>> {
        let inv = truth.inverse();
        street(rng, 20_000)
            .into_iter()
            .filter(|p| (p.xy() - truth.translation.vector.xy()).norm() < 20.0)
            .map(|p| (inv * Point3::from(p)).coords)
            .collect()
    }

    fn fix_at(truth: &Isometry3<f64>, t_s: f64, error: Vector2<f64>) -> Fix {
        let yaw = heading(truth);
        let antenna = truth.translation.vector.xy() + Vector2::new(yaw.cos(), yaw.sin()) * 1.2;
        Fix {
            t_s,
            xy: antenna + error,
            std_m: 1.0,
        }
    }

    /// From a GNSS fix 1 m off and no heading, the search finds the pose;
    /// a scan of somewhere else is not used; enough of them in a row lose
    /// the estimate, and the next good scan with a fix finds it again.
    #[test]
    fn starts_from_gnss_loses_and_recovers() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut loc = localizer(&mut rng);
        let truth = level_pose(2.0, 0.5, 2.6);
        let scan = scan_at(&mut rng, &truth);
        assert_eq!(loc.on_scan(0.0, &scan), ScanOutcome::NoFix);
        loc.on_gnss(fix_at(&truth, 0.05, Vector2::new(0.8, -0.6)));
        let outcome = loc.on_scan(0.1, &scan);
        assert!(matches!(outcome, ScanOutcome::Initialised(_)), "{outcome:?}");
        let (s, _) = loc.estimate().unwrap();
        let err = (Vector2::new(s.x_m, s.y_m) - truth.translation.vector.xy()).norm();
        assert!(err < 0.1, "{err} m off: {s:?}");
        assert!((s.yaw_rad - 2.6).abs() < 0.5f64.to_radians(), "{s:?}");
        assert_eq!(loc.state(), LocalizerState::Tracking);
        // Standing still: the next scan is used.
        loc.predict_to(0.2);
        assert!(matches!(
            loc.on_scan(0.2, &scan_at(&mut rng, &truth)),
            ScanOutcome::Used(_)
        ));
        // Scans of a place the map does not know.
        let nowhere: Vec<_> = (0..3000)
            .map(|_| {
                Vector3::new(
                    rng.gen_range(-20.0..20.0),
                    rng.gen_range(-20.0..20.0),
                    rng.gen_range(0.0..0.3),
                )
            })
            .map(|p| p + Vector3::new(300.0, 0.0, 0.0))
            .collect();
        let lost_after = crate::configured().localizer.lost_after_scans;
        for k in 0..lost_after {
            let t = 0.3 + 0.1 * k as f64;
            loc.predict_to(t);
            assert!(!matches!(loc.on_scan(t, &nowhere), ScanOutcome::Used(_)));
        }
        assert_eq!(loc.state(), LocalizerState::Lost);
        assert_eq!(loc.stats().losses, 1);
        let t = 0.3 + 0.1 * lost_after as f64;
        loc.predict_to(t);
        loc.on_gnss(fix_at(&truth, t, Vector2::new(-0.5, 0.4)));
        let outcome = loc.on_scan(t, &scan_at(&mut rng, &truth));
        assert!(matches!(outcome, ScanOutcome::Initialised(_)), "{outcome:?}");
        assert_eq!(loc.state(), LocalizerState::Tracking);
        assert_eq!(loc.stats().initialisations, 2);
    }
}
