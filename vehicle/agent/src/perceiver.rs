//! The perceiving inputs of the autonomy (`[autonomy] objects = "detector"`
//! or `"lidar"`): sensor data in, tracked objects in the world frame out.
//!
//! - `detector`: the sensor source's detector boxes, tracked.
//! - `lidar`: each scan deskewed with the twist odometry and IMU measured, ground removed,
//!   clustered and shaped (`tandem-perception`); the clusters merged with
//!   the detector frame of the same revolution (minimum-cost flow:
//!   matched clusters take the detection's class and box, unmatched
//!   clusters are `Unknown`, unmatched detections stay), and the merged
//!   objects tracked. Without a detector every cluster is `Unknown`.
//!
//! A [`Perceiver`] is plain state; [`crate::perception_thread`] runs one on
//! a thread of its own for the real-time agent, experiments call it inline
//! (deterministic, in simulated time).
use std::time::Instant;
use tandem_common::geometry::{Pose2, Vec2};
use tandem_common::stats::LatencyRecorder;
use tandem_perception::deskew::{deskew, end_time_s, Mount, Twist};
use tandem_perception::{bev, cluster, ground, merge, shape, Measurement, PerceptionParams, StaticMap, Track, Tracker};
use tandem_types::{DetectionFrame, EgoState, Footprint, LidarScan, Object, ObjectClass, Uncertainty};

/// What the perceiving inputs need: the stages' parameters, where the
/// LiDAR sits on the vehicle (its extrinsic calibration) and, with a map,
/// the static map the compare-map filter takes out of every scan.
#[derive(Debug, Clone)]
pub struct FeedParams {
    /// `[perception]`.
    pub perception: PerceptionParams,
    /// The LiDAR's position in the rear-axle frame.
    pub lidar_mount: Mount,
    /// The static map (`None`: every obstacle return is clustered).
    pub static_map: Option<std::sync::Arc<StaticMap>>,
}

impl FeedParams {
    /// From the configuration: `[perception]`, and the LiDAR mount of
    /// `[sim.sensors.lidar]` (the one place the mount is defined).
    pub fn of(cfg: &crate::config::VehicleConfig) -> Self {
        let l = &cfg.sim.sensors.lidar;
        Self {
            perception: cfg.perception,
            lidar_mount: Mount {
                x_m: l.mount_x_m,
                y_m: l.mount_y_m,
            },
            static_map: None,
        }
    }

    /// With the compare-map filter on `map`.
    pub fn with_static_map(mut self, map: Option<std::sync::Arc<StaticMap>>) -> Self {
        self.static_map = map;
        self
    }
}

/// Which sensor the tracker is fed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Percept {
    /// The detector's boxes.
    Detector,
    /// LiDAR clusters.
    Lidar,
}

/// Ids of tracks start here, apart from the simulator's and the detector's.
pub const TRACK_ID0: u32 = 2_000_000;

/// The perceiving state: the tracker and what feeds it.
#[derive(Debug, Clone)]
pub struct Perceiver {
    from: Percept,
    params: FeedParams,
    tracker: Tracker,
    /// The latest detector frame not yet merged with a scan: its time and
    /// its boxes in the world frame.
    detections: Option<(f64, Vec<Measurement>)>,
    times: StageTimes,
    points: ScanPoints,
}

/// The thinned obstacle returns of the latest scan, world frame, for the
/// tower's bird's-eye view.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScanPoints {
    /// Vehicle time of the scan's end, seconds.
    pub t_s: f64,
    /// The sensor's position then, world frame, metres.
    pub origin: Vec2,
    /// The points, world frame, metres.
    pub points: Vec<Vec2>,
    /// Obstacle returns before thinning.
    pub returns: usize,
    /// Per point: on the static map (the compare-map filter's); empty
    /// without a map.
    pub on_map: Vec<bool>,
}

/// The stages of a LiDAR scan, in order, as [`StageTimes`] names them.
pub const STAGES: [&str; 7] = ["deskew", "ground", "clusters", "shapes", "merge", "track", "whole"];

/// Wall time of each stage over the scans perceived, in [`STAGES`] order
/// (`whole` is the scan from deskew to track). Diagnostics only: wall time
/// is not deterministic, so nothing decides on it.
#[derive(Debug, Clone, Default)]
pub struct StageTimes {
    stages: [LatencyRecorder; 7],
}

/// One stage's times over a run, ms.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StageTime {
    /// The stage (one of [`STAGES`]).
    pub stage: &'static str,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Longest, ms.
    pub max_ms: f64,
    /// Share of the whole scan's mean time, percent.
    pub share_pct: f64,
}

impl StageTimes {
    fn record(&mut self, stage: usize, since: Instant) -> Instant {
        let now = Instant::now();
        self.stages[stage].record_s((now - since).as_secs_f64());
        now
    }

    /// Scans timed.
    pub fn scans(&self) -> u64 {
        self.stages[6].count()
    }

    /// Each stage's percentiles and share; empty before the first scan.
    pub fn summary(&self) -> Vec<StageTime> {
        if self.scans() == 0 {
            return Vec::new();
        }
        let whole = self.stages[6].mean_ms().max(1e-9);
        STAGES
            .iter()
            .zip(&self.stages)
            .map(|(stage, r)| StageTime {
                stage,
                p50_ms: r.quantile_ms(0.5),
                p99_ms: r.quantile_ms(0.99),
                max_ms: r.max_ms(),
                share_pct: 100.0 * r.mean_ms() / whole,
            })
            .collect()
    }
}

impl Perceiver {
    /// A perceiver tracking what `from` gives.
    pub fn new(from: Percept, params: FeedParams) -> Self {
        Self {
            from,
            tracker: Tracker::new(params.perception.tracking),
            params,
            detections: None,
            times: StageTimes::default(),
            points: ScanPoints::default(),
        }
    }

    /// Whether it perceives LiDAR scans.
    pub fn takes_lidar(&self) -> bool {
        self.from == Percept::Lidar
    }

    /// Takes in the detections and scans of one step; `ego` is the
    /// autonomy's ego state at the end of the step (detections and scans are
    /// relative to it), `twist` the one measured by odometry and IMU (it
    /// deskews the scans).
    pub fn observe(&mut self, detections: Option<&DetectionFrame>, scans: &[LidarScan], ego: &EgoState, twist: Twist) {
        match self.from {
            Percept::Detector => {
                if let Some(d) = detections {
                    self.tracker.update(
                        d.t_s,
                        &measurements(d, ego.pose, self.params.perception.tracking.detector_sigma_m),
                    );
                }
            }
            Percept::Lidar => {
                if let Some(d) = detections {
                    self.detections = Some((
                        d.t_s,
                        measurements(d, ego.pose, self.params.perception.tracking.detector_sigma_m),
                    ));
                }
                for scan in scans {
                    let started = Instant::now();
                    let t_s = end_time_s(scan);
                    let (clusters, points) = lidar_measurements(scan, ego, twist, &self.params, &mut self.times);
                    self.points = ScanPoints { t_s, ..points };
                    let merging = Instant::now();
                    let m = &self.params.perception.merge;
                    let boxes = match self.detections.take() {
                        Some((t, boxes)) if (t - t_s).abs() <= m.max_time_offset_s => boxes,
                        other => {
                            self.detections = other;
                            Vec::new()
                        }
                    };
                    let merged: Vec<Measurement> =
                        merge(&boxes, &clusters, m).into_iter().map(|o| o.measurement).collect();
                    let tracking = self.times.record(4, merging);
                    self.tracker.update(t_s, &merged);
                    self.times.record(5, tracking);
                    self.times.record(6, started);
                }
            }
        }
    }

    /// The confirmed tracks as the planner's objects.
    pub fn objects(&self) -> Vec<Object> {
        self.tracker.confirmed().map(object_of_track).collect()
    }

    /// The thinned obstacle returns of the latest scan (empty before one).
    pub fn points(&self) -> &ScanPoints {
        &self.points
    }

    /// Scans perceived so far.
    pub fn scans(&self) -> u64 {
        self.times.scans()
    }

    /// The stages' wall times so far (not deterministic: diagnostics only).
    pub fn stage_times(&self) -> &StageTimes {
        &self.times
    }
}

/// A point in the vehicle frame of `ego` (x forward, y left) in the world.
pub(crate) fn to_world(ego: Pose2, centre: [f64; 3]) -> Vec2 {
    let (c, s) = (ego.yaw.cos(), ego.yaw.sin());
    let [x, y, _] = centre;
    Vec2::new(ego.p.x + c * x - s * y, ego.p.y + s * x + c * y)
}

/// The boxes of a detector frame as tracker measurements, world frame,
/// each with the detector's position noise `sigma_m`.
fn measurements(frame: &DetectionFrame, ego: Pose2, sigma_m: f64) -> Vec<Measurement> {
    frame
        .detections
        .iter()
        .map(|d| {
            let p = to_world(ego, d.centre_m);
            Measurement {
                class: d.class,
                position: [p.x, p.y],
                size: d.size_m,
                yaw: ego.yaw + d.yaw_rad,
                sigma_m,
            }
        })
        .collect()
}

/// The clusters of one scan as measurements, world frame, unclassified:
/// deskewed with the measured `twist`, the ground filter at the scan's own mount
/// height; and the scan's thinned obstacle returns (time left at 0). Each
/// stage's time goes into `times`.
fn lidar_measurements(
    scan: &LidarScan,
    ego: &EgoState,
    twist: Twist,
    p: &FeedParams,
    times: &mut StageTimes,
) -> (Vec<Measurement>, ScanPoints) {
    let t = Instant::now();
    let cloud = deskew(scan, Some(twist), p.lidar_mount);
    let t = times.record(0, t);
    // A scan without a single return (a blinded sensor) measures nothing.
    if cloud.returns().next().is_none() {
        return (Vec::new(), ScanPoints::default());
    }
    let params = &p.perception;
    let ground = ground::GroundParams {
        sensor_height_m: scan.mount_z_m as f32,
        ..params.ground
    };
    let mut labels = ground::classify(&cloud, &ground);
    if let Some(map) = &p.static_map {
        // Into the map frame with the ego estimate (level: the map's ground is z = 0).
        let (c, s) = (ego.pose.yaw.cos(), ego.pose.yaw.sin());
        let (mx, my, mz) = (p.lidar_mount.x_m, p.lidar_mount.y_m, scan.mount_z_m);
        let world = cloud.points.iter().map(|q| {
            let (x, y) = (q.x as f64 + mx, q.y as f64 + my);
            [
                ego.pose.p.x + c * x - s * y,
                ego.pose.p.y + s * x + c * y,
                q.z as f64 + mz,
            ]
        });
        map.filter(world, &mut labels);
    }
    let t = times.record(1, t);
    let clusters = cluster::cluster(&cloud, &labels, &params.cluster);
    let t = times.record(2, t);
    let shapes: Vec<_> = clusters
        .iter()
        .map(|c| shape::estimate(&cloud, c, &params.shape))
        .collect();
    times.record(3, t);
    let sensor = Pose2 {
        p: to_world(ego.pose, [p.lidar_mount.x_m, p.lidar_mount.y_m, 0.0]),
        yaw: ego.pose.yaw,
    };
    let thinned = bev::thin_labelled(&cloud, &labels, &params.bev);
    let points = ScanPoints {
        t_s: 0.0,
        origin: sensor.p,
        points: thinned
            .iter()
            .map(|(q, _)| to_world(sensor, [q[0] as f64, q[1] as f64, 0.0]))
            .collect(),
        returns: labels
            .iter()
            .filter(|l| matches!(l, ground::PointClass::Obstacle | ground::PointClass::Static))
            .count(),
        on_map: match p.static_map {
            Some(_) => thinned.iter().map(|(_, on)| *on).collect(),
            None => Vec::new(),
        },
    };
    let measurements = shapes
        .iter()
        .map(|o| {
            let c = to_world(sensor, [o.rect.center[0], o.rect.center[1], 0.0]);
            Measurement {
                class: ObjectClass::Unknown,
                position: [c.x, c.y],
                size: [o.rect.length, o.rect.width, o.z_range[1] - o.z_range[0]],
                yaw: ego.pose.yaw + o.rect.yaw,
                sigma_m: params.tracking.cluster_sigma_m,
            }
        })
        .collect();
    (measurements, points)
}

/// A confirmed track as the planner's object: pedestrians and cyclists as
/// discs of their measured size, the rest as boxes.
fn object_of_track(t: &Track) -> Object {
    let [x, y] = t.position();
    let [vx, vy] = t.velocity();
    let [l, w, h] = t.size;
    let footprint = if t.class.is_dynamic() {
        Footprint::Disc {
            radius_m: 0.5 * l.max(w),
        }
    } else {
        Footprint::Box {
            half_length_m: 0.5 * l,
            half_width_m: 0.5 * w,
        }
    };
    Object {
        id: TRACK_ID0 + t.id,
        class: t.class,
        pose: Pose2 {
            p: Vec2::new(x, y),
            yaw: t.yaw,
        },
        velocity: Vec2::new(vx, vy),
        footprint,
        height_m: h,
        uncertainty: Some(Uncertainty {
            position_cov: sym(t.position_cov()),
            velocity_cov: sym(t.velocity_cov()),
        }),
    }
}

/// (xx, xy, yy) of a 2×2 covariance.
fn sym(c: impl std::ops::Index<(usize, usize), Output = f64>) -> [f64; 3] {
    [c[(0, 0)], c[(0, 1)], c[(1, 1)]]
}
