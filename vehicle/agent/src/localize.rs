//! Localization in the loop (`[autonomy] ego = "ndt-ekf"`): each step's
//! LiDAR scans (deskewed with the measured twist, moved to the rear-axle
//! frame), wheel-odometry speed and gyro yaw rate, and GNSS fixes go to the
//! [`Localizer`] of `tandem-localization`; the controllers drive on its
//! estimate. Beside it runs the baseline a car without a map would have:
//! the same EKF fed GNSS positions and the twist only (no NDT), so the
//! report shows what NDT adds, in the GNSS canyon above all.
//!
//! The map is a PCD file (`[localization] map`) or, when that is empty, the
//! scenario's own map made by a mapping drive at start (`vehicle map
//! build` writes the same to a file).
use crate::map_build::{mapping_drive, DEFAULT_LEAF_M, DEFAULT_MAX_RANGE_M, DEFAULT_SPEED_MPS};
use crate::world::{World, WorldOptions};
use anyhow::Context;
use nalgebra::{Matrix2, Vector2, Vector3};
use std::path::Path;
use tandem_common::geometry::{wrap_angle, Pose2, Vec2};
use tandem_common::stats::LatencyRecorder;
use tandem_localization::ekf::{Ekf, EkfState};
use tandem_localization::{Fix, LocalizationParams, Localizer, LocalizerState, LocalizerStats, NdtMap};
use tandem_perception::deskew::{self, Mount, TwistEstimator};
use tandem_perception::StaticMap;
use tandem_types::{EgoState, GnssFix, LidarScan, SensorFrame};

/// The map's points (map frame, m): `file` if given, else a mapping drive
/// of the world of `opts`.
pub fn map_points(
    cfg: &crate::config::VehicleConfig,
    opts: &WorldOptions,
    file: Option<&Path>,
) -> anyhow::Result<Vec<Vector3<f64>>> {
    Ok(match file {
        Some(f) => {
            let cloud = tandem_pointcloud::read(f, None).with_context(|| f.display().to_string())?;
            tandem_localization::ndt::points_of(&cloud)
        }
        None => {
            let mut w = World::load(&cfg.world, cfg.sim, opts)?;
            let drive = mapping_drive(&mut w, DEFAULT_SPEED_MPS, DEFAULT_MAX_RANGE_M)?;
            tandem_localization::downsample::voxel_downsample(&drive.points, DEFAULT_LEAF_M)
        }
    })
}

/// The NDT map: `file` if given, else a mapping drive of the world of `opts`.
pub fn load_map(
    cfg: &crate::config::VehicleConfig,
    opts: &WorldOptions,
    file: Option<&Path>,
) -> anyhow::Result<NdtMap> {
    NdtMap::build(&map_points(cfg, opts, file)?, cfg.localization.map).context("the localization map")
}

/// What a run takes from the point-cloud map: the localizer for
/// `ego = "ndt-ekf"` and the compare-map filter's static map for
/// `objects = "lidar"`.
#[derive(Debug, Default)]
pub struct MapPriors {
    /// The localizer on the map's NDT voxels.
    pub localization: Option<LocalizationFeed>,
    /// The map's occupied cubes.
    pub static_map: Option<std::sync::Arc<StaticMap>>,
}

/// The priors `cfg`'s `[autonomy]` needs, from the map of `map_file` or a
/// mapping drive of the world of `opts` (none needed: no map is made).
pub fn priors(
    cfg: &crate::config::VehicleConfig,
    opts: &WorldOptions,
    map_file: Option<&Path>,
) -> anyhow::Result<MapPriors> {
    let localize = cfg.autonomy.ego == crate::inputs::EgoInput::NdtEkf;
    let filter = cfg.autonomy.objects == crate::inputs::ObjectInput::Lidar;
    if !localize && !filter {
        return Ok(MapPriors::default());
    }
    let started = std::time::Instant::now();
    let points = map_points(cfg, opts, map_file)?;
    let localization = match localize {
        true => {
            let map = NdtMap::build(&points, cfg.localization.map).context("the localization map")?;
            Some(LocalizationFeed::new(cfg, map)?)
        }
        false => None,
    };
    let static_map = filter.then(|| {
        std::sync::Arc::new(StaticMap::new(
            points.iter().map(|p| [p.x, p.y, p.z]),
            cfg.perception.map_filter,
        ))
    });
    tracing::info!(
        map = %map_file.map_or_else(|| "a mapping drive of the scenario".into(), |f| f.display().to_string()),
        points = points.len(),
        localization = localize,
        compare_map_filter = filter,
        ms = format!("{:.0}", started.elapsed().as_secs_f64() * 1e3),
        "point-cloud map ready"
    );
    Ok(MapPriors {
        localization,
        static_map,
    })
}

/// Errors of an estimate against the truth, accumulated.
#[derive(Debug, Clone, Copy, Default)]
struct Errors {
    n: usize,
    lateral_sq: f64,
    lateral_max: f64,
    longitudinal_sq: f64,
    yaw_sq: f64,
}

impl Errors {
    fn add(&mut self, estimate: Pose2, truth: Pose2) {
        let d = estimate.p.minus(truth.p);
        let (s, c) = truth.yaw.sin_cos();
        let lon = d.x * c + d.y * s;
        let lat = -d.x * s + d.y * c;
        self.n += 1;
        self.lateral_sq += lat * lat;
        self.lateral_max = self.lateral_max.max(lat.abs());
        self.longitudinal_sq += lon * lon;
        self.yaw_sq += wrap_angle(estimate.yaw - truth.yaw).powi(2);
    }

    fn report(&self, lost_s: f64) -> ErrorReport {
        let rms = |sq: f64| (sq / self.n.max(1) as f64).sqrt();
        ErrorReport {
            samples: self.n,
            lateral_rms_m: rms(self.lateral_sq),
            lateral_max_m: self.lateral_max,
            longitudinal_rms_m: rms(self.longitudinal_sq),
            yaw_rms_deg: rms(self.yaw_sq).to_degrees(),
            lost_s,
        }
    }
}

/// Accuracy of an estimate over a run, against the simulator's truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorReport {
    /// Steps compared.
    pub samples: usize,
    /// Error across the true heading, RMS, m.
    pub lateral_rms_m: f64,
    /// ... largest, m.
    pub lateral_max_m: f64,
    /// Error along the true heading, RMS, m.
    pub longitudinal_rms_m: f64,
    /// Heading error, RMS, degrees.
    pub yaw_rms_deg: f64,
    /// Time without a usable estimate (before the first one, or lost), s.
    pub lost_s: f64,
}

/// The `localization` object of a run summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LocalizationReport {
    /// `ndt-ekf`.
    pub ego: &'static str,
    /// NDT + EKF against the truth (the figures of the run).
    #[serde(flatten)]
    pub ndt_ekf: ErrorReport,
    /// The EKF on GNSS and the twist alone, against the truth (`None`
    /// without the baseline: the agent).
    pub gnss_odometry: Option<ErrorReport>,
    /// The used NDT matches themselves, against the truth at the end of
    /// their step (the scan's end lies within it).
    pub ndt_matches: ErrorReport,
    /// The localizer's counts.
    pub scans: LocalizerStats,
    /// When the first usable estimate came, s.
    pub initialised_at_s: Option<f64>,
    /// NDT voxels of the map.
    pub map_voxels: usize,
    /// Wall time per scan (downsampling, match or search, EKF update), ms:
    /// p50, p99, max. A benchmark figure only in a release build on an
    /// otherwise idle machine.
    pub scan_ms: [f64; 3],
}

/// The localizer's output at one time: what the autonomy drives on and the
/// vehicle publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time of the estimate (the latest step taken in), s.
    pub t_s: f64,
    /// Where the localizer stands.
    pub state: LocalizerState,
    /// The EKF's state.
    pub ekf: EkfState,
    /// Its covariance of x, y and yaw: xx, xy, yy (m²), yaw (rad²).
    pub pose_cov: [f64; 4],
    /// Nearest-voxel transformation likelihood of the latest match (0
    /// before one).
    pub nvtl: f64,
    /// When the latest NDT match was used (or started the estimate), s.
    pub last_match_t_s: f64,
}

impl Estimate {
    /// The ego state at `t_s`: the estimate moved on at its own speed and
    /// yaw rate (at most [`MAX_EXTRAPOLATION_S`]), with the rest of
    /// `measured`.
    pub fn ego_at(&self, t_s: f64, measured: &EgoState) -> EgoState {
        let dt = (t_s - self.t_s).clamp(0.0, MAX_EXTRAPOLATION_S);
        let s = &self.ekf;
        let yaw_mid = s.yaw_rad + 0.5 * s.wz_radps * dt;
        let moved = EkfState {
            x_m: s.x_m + s.vx_mps * dt * yaw_mid.cos(),
            y_m: s.y_m + s.vx_mps * dt * yaw_mid.sin(),
            yaw_rad: wrap_angle(s.yaw_rad + s.wz_radps * dt),
            ..*s
        };
        ego_of(&moved, measured)
    }
}

/// The longest an estimate is moved on to the present, s: the perception
/// thread is at most a few steps behind; beyond that the estimate is stale.
pub const MAX_EXTRAPOLATION_S: f64 = 0.2;

/// The localizer wired to a sensor frame stream.
#[derive(Debug)]
pub struct LocalizationFeed {
    localizer: Localizer,
    /// Whether the GNSS + odometry baseline runs beside it (evaluation).
    with_baseline: bool,
    baseline: Option<Ekf>,
    last_nvtl: f64,
    last_match_t_s: f64,
    params: LocalizationParams,
    twist: TwistEstimator,
    mount: Mount,
    mount_z_m: f64,
    antenna_x_m: f64,
    map_voxels: usize,
    errors: Errors,
    baseline_errors: Errors,
    lost_s: f64,
    baseline_lost_s: f64,
    last_t_s: Option<f64>,
    /// Time of the latest step taken in, s.
    last_t_s_in: f64,
    initialised_at_s: Option<f64>,
    /// This step's used NDT poses, compared with the truth in `record`.
    step_matches: Vec<Pose2>,
    match_errors: Errors,
    /// Wall time of each scan's downsampling, search or match and update
    /// (a histogram: the agent runs for hours, and reports every second).
    scan_time: LatencyRecorder,
}

impl LocalizationFeed {
    /// A feed on `map` for a car with the LiDAR and GNSS antenna of `cfg`.
    pub fn new(cfg: &crate::config::VehicleConfig, map: NdtMap) -> anyhow::Result<Self> {
        let lidar = &cfg.sim.sensors.lidar;
        let antenna_x_m = cfg.sim.sensors.gnss.antenna_x_m;
        let map_voxels = map.voxels().len();
        Ok(Self {
            localizer: Localizer::new(map, cfg.localization, antenna_x_m)?,
            with_baseline: true,
            baseline: None,
            last_nvtl: 0.0,
            last_match_t_s: 0.0,
            params: cfg.localization,
            twist: TwistEstimator::default(),
            mount: Mount {
                x_m: lidar.mount_x_m,
                y_m: lidar.mount_y_m,
            },
            mount_z_m: lidar.mount_z_m,
            antenna_x_m,
            map_voxels,
            errors: Errors::default(),
            baseline_errors: Errors::default(),
            lost_s: 0.0,
            baseline_lost_s: 0.0,
            last_t_s: None,
            last_t_s_in: 0.0,
            initialised_at_s: None,
            step_matches: Vec::new(),
            match_errors: Errors::default(),
            scan_time: LatencyRecorder::default(),
        })
    }

    /// Without the GNSS + odometry baseline (the agent: it is an
    /// evaluation aid, and costs an EKF).
    pub fn without_baseline(mut self) -> Self {
        self.with_baseline = false;
        self
    }

    /// Takes in one step's sensors.
    pub fn observe(&mut self, frame: &SensorFrame) {
        let twist = self.twist.update(frame.odometry.as_ref(), &frame.imu);
        self.observe_parts(frame.t_s, twist, frame.gnss.as_ref(), &frame.lidar);
    }

    /// Takes in the step that ended at `t_s`: the twist measured over it
    /// (odometry and IMU), its GNSS fix and its LiDAR scans.
    pub fn observe_parts(&mut self, t_s: f64, twist: deskew::Twist, gnss: Option<&GnssFix>, scans: &[LidarScan]) {
        let t = t_s;
        self.last_t_s_in = t;
        self.localizer.predict_to(t);
        let _ = self.localizer.on_twist(t, twist.speed_mps, twist.yaw_rate_radps);
        if let Some(f) = gnss {
            self.localizer.on_gnss(Fix {
                t_s: f.t_s,
                xy: Vector2::new(f.x_m, f.y_m),
                std_m: f.std_m,
            });
        }
        for scan in scans {
            let cloud = deskew::deskew(scan, Some(twist), self.mount);
            let points: Vec<Vector3<f64>> = cloud
                .returns()
                .map(|p| {
                    Vector3::new(
                        p.x as f64 + self.mount.x_m,
                        p.y as f64 + self.mount.y_m,
                        p.z as f64 + self.mount_z_m,
                    )
                })
                .collect();
            let started = std::time::Instant::now();
            let outcome = self.localizer.on_scan(deskew::end_time_s(scan), &points);
            self.scan_time.record_s(started.elapsed().as_secs_f64());
            use tandem_localization::ScanOutcome as O;
            if let O::Used(m) | O::Initialised(m) | O::Rejected(m, _) | O::Unusable(m) = &outcome {
                self.last_nvtl = m.nvtl;
            }
            if let O::Used(_) | O::Initialised(_) = &outcome {
                self.last_match_t_s = t;
            }
            if let O::Used(m) = outcome {
                self.step_matches.push(Pose2 {
                    p: Vec2::new(m.params[0], m.params[1]),
                    yaw: tandem_localization::localizer::heading(&m.pose),
                });
            }
        }
        if self.initialised_at_s.is_none() && self.localizer.state() == LocalizerState::Tracking {
            self.initialised_at_s = Some(t);
        }
        if self.with_baseline {
            self.baseline_step(t, twist, gnss);
        }
    }

    /// The baseline EKF: started where the localizer first started, then
    /// GNSS positions and the twist only.
    fn baseline_step(&mut self, t: f64, twist: deskew::Twist, gnss: Option<&GnssFix>) {
        if self.baseline.is_none() {
            // From the localizer's estimate and covariance when it starts.
            if let (Some(at), Some((s, cov))) = (self.initialised_at_s, self.localizer.estimate()) {
                self.baseline = Ekf::new(self.params.ekf, at, s, cov).ok();
            }
        }
        let Some(b) = &mut self.baseline else { return };
        b.predict_to(t);
        let l = &self.params.localizer;
        let _ = b.update_twist(&tandem_localization::TwistMeasurement {
            stamp_s: t,
            twist: Vector2::new(twist.speed_mps, twist.yaw_rate_radps),
            covariance: Matrix2::from_diagonal(&Vector2::new(
                l.twist_speed_sigma_mps.powi(2),
                l.twist_yaw_rate_sigma_radps.powi(2),
            )),
        });
        if let Some(f) = gnss {
            let yaw = b.state().yaw_rad;
            let axle = Vector2::new(
                f.x_m - self.antenna_x_m * yaw.cos(),
                f.y_m - self.antenna_x_m * yaw.sin(),
            );
            let var = f.std_m.max(0.01).powi(2);
            let _ = b.update_position(f.t_s, axle, Matrix2::from_diagonal(&Vector2::new(var, var)));
        }
    }

    /// The localizer's state.
    pub fn state(&self) -> LocalizerState {
        self.localizer.state()
    }

    /// The ego state to drive on: the estimate's pose, speed and yaw rate
    /// with the rest of `measured`; `None` before the first estimate.
    pub fn ego(&self, measured: &EgoState) -> Option<EgoState> {
        let (s, _) = self.localizer.estimate()?;
        Some(ego_of(&s, measured))
    }

    /// The estimate after the latest step; `None` before the first one.
    pub fn estimate(&self) -> Option<Estimate> {
        let (s, p) = self.localizer.estimate()?;
        Some(Estimate {
            t_s: self.last_t_s_in,
            state: self.localizer.state(),
            ekf: s,
            pose_cov: [p[(0, 0)], p[(0, 1)], p[(1, 1)], p[(2, 2)]],
            nvtl: self.last_nvtl,
            last_match_t_s: self.last_match_t_s,
        })
    }

    /// Compares the estimates with the truth at the end of a step.
    pub fn record(&mut self, t_s: f64, truth: &EgoState) {
        let dt = self.last_t_s.map_or(0.0, |t0| t_s - t0);
        self.last_t_s = Some(t_s);
        // A scan ends within the step: its match against the step's end.
        for m in self.step_matches.drain(..) {
            self.match_errors.add(m, truth.pose);
        }
        match (self.localizer.estimate(), self.localizer.state()) {
            (Some((s, _)), LocalizerState::Tracking) => self.errors.add(pose_of(&s), truth.pose),
            (Some((s, _)), _) => {
                self.errors.add(pose_of(&s), truth.pose);
                self.lost_s += dt;
            }
            (None, _) => self.lost_s += dt,
        }
        match &self.baseline {
            Some(b) => self.baseline_errors.add(pose_of(&b.state()), truth.pose),
            None => self.baseline_lost_s += dt,
        }
    }

    /// The summary.
    pub fn report(&self) -> LocalizationReport {
        LocalizationReport {
            ego: "ndt-ekf",
            ndt_ekf: self.errors.report(self.lost_s),
            gnss_odometry: self
                .with_baseline
                .then(|| self.baseline_errors.report(self.baseline_lost_s)),
            ndt_matches: self.match_errors.report(0.0),
            scans: self.localizer.stats(),
            initialised_at_s: self.initialised_at_s,
            map_voxels: self.map_voxels,
            scan_ms: [
                self.scan_time.quantile_ms(0.5),
                self.scan_time.quantile_ms(0.99),
                self.scan_time.max_ms(),
            ],
        }
    }
}

fn pose_of(s: &EkfState) -> Pose2 {
    Pose2 {
        p: Vec2::new(s.x_m, s.y_m),
        yaw: s.yaw_rad,
    }
}

fn ego_of(s: &EkfState, measured: &EgoState) -> EgoState {
    EgoState {
        pose: pose_of(s),
        speed_mps: s.vx_mps.max(0.0),
        yaw_rate_radps: s.wz_radps,
        ..*measured
    }
}
