//! A simulated object-list detector: a stand-in for CenterPoint (Yin, Zhou
//! & Krähenbühl, "Center-based 3D Object Detection and Tracking", CVPR
//! 2021), the learned LiDAR detector of this stack's perception, named as
//! simulated. It reports class-labelled 3-D boxes in the vehicle frame (x
//! forward from the rear axle, y left) with Gaussian noise on position, size
//! and yaw.
//!
//! An object within `range_m` (from the rear axle) is reported when both
//! 1. the LiDAR of `[sim.sensors.lidar]` would return at least
//!    `min_lidar_returns` points from it (occlusion and sparsity, below), and
//! 2. a draw against its class's recall succeeds: `recall_near` at zero
//!    range, falling linearly to `recall_far_factor · recall_near` at
//!    `range_m`.
//!
//! False positives: a Poisson number per frame and class, uniformly over the
//! disc of `range_m` around the rear axle, with a random yaw, a nominal box of
//! the class and a score below [`FALSE_POSITIVE_MAX_SCORE`].
//!
//! # Calibration: what is published, what is derived
//!
//! **Published.** CenterPoint's per-class AP on nuScenes, arXiv:2006.11275v2,
//! Appendix C, Table 13 ("nuScenes performance across classes"), row "Ours":
//! the single CenterPoint-Voxel model whose mAP 58.0 / NDS 65.5 is the
//! paper's nuScenes *test*-set result of Table 2. AP, %: car 84.6,
//! pedestrian 83.4, bicycle 28.7, motorcycle 53.7, traffic cone 76.7,
//! barrier 70.9 (truck 51.0, bus 60.2, trailer 53.2, construction vehicle
//! 17.5). The paper gives no recall, precision or per-range figure for
//! nuScenes.
//! nuScenes AP (devkit `eval/detection/algo.py`, `calc_ap`) is the area under
//! the precision-recall curve sampled at 101 recall points, over recall above
//! 0.1, of the precision less 0.1 clipped at 0, normalised by 0.9; averaged
//! over centre-distance match thresholds 0.5, 1, 2 and 4 m; ground truth
//! within the class range (car 50 m; pedestrian, bicycle, motorcycle 40 m;
//! cone and barrier 30 m) holding at least one LiDAR or radar point.
//!
//! **Derived** (this module's rule; none of these figures is published):
//! - *Operating point.* The detector is taken to run at one score threshold
//!   with a rectangular precision-recall curve (precision P up to recall R,
//!   nothing beyond) at its break-even point P = R. nuScenes AP is then
//!   ((R − 0.1)/0.9)², so R = P = 0.1 + 0.9·√AP: car 0.928, pedestrian 0.922,
//!   bicycle 0.582, motorcycle 0.760, barrier 0.858, cone 0.888.
//! - *Classes.* Cyclist ← nuScenes bicycle (of whose annotations only 2,791 of
//!   11,737 carry a rider, by the attribute counts in CenterPoint's
//!   `det3d/datasets/nuscenes/nusc_common.py`: a ridden bicycle may well be
//!   found more often; motorcycle would give 0.80 below). Other (barrier,
//!   cone, wall, unknown) ← the mean of barrier and cone, 0.873.
//! - *Near recall.* R is read as the mean, over objects spread uniformly in
//!   area within the class's nuScenes range D, of the linear profile above:
//!   `recall_near = R / (1 − (1 − recall_far_factor)·(2/3)·D/range_m)`.
//!   With the factor 0.9 and `range_m` 50: car 0.994, pedestrian 0.974,
//!   cyclist 0.615, other 0.909.
//! - *False positives.* Precision P means (1 − P)/P false boxes per true one;
//!   for a reference scene of n_c class-c objects within range, λ_c = n_c·R·
//!   (1 − P)/P = n_c·(1 − R) per frame. With n = 4 pedestrians, 1 cyclist,
//!   2 cars, 2 others (a priori: the order of the shipped crossing and
//!   urban-crowd scenarios): 0.31, 0.42, 0.14 and 0.25.
//!
//! **A priori** (no published figure): `recall_far_factor` 0.9 (the steep
//! loss with range is the return count's; the previous 0.98 → 0.70 profile
//! could not average the car's 0.928 over 0-50 m), `min_lidar_returns` 5
//! (the Waymo split CenterPoint reports, LEVEL_1 above five points), the
//! reference scene n_c and the false-positive score bound.
//!
//! # Occlusion
//!
//! [`SimulatedObjectDetector::expected_lidar_returns`], pure geometry from
//! the LiDAR's parameters: the azimuth arc an object's footprint subtends
//! from the sensor (its mount on the ego at the frame's pose), less the parts
//! in which another object's footprint is nearer (2-D arcs; the nearer of two
//! disjoint convex footprints is the same over their whole common arc, so one
//! ray cast at its middle decides), divided by the column step, times the
//! beams whose ray meets the object's height band (ground at z = 0, sensor at
//! `mount_z_m`) between entering and leaving the footprint on the arc's middle
//! ray, within the LiDAR's range limits; times (1 − `dropout_probability`).
//! Every object of the list occludes, in range or not; a footprint holding
//! the sensor counts as seen. The geometry holds whether or not the LiDAR is
//! itself simulated. With the shipped 32 × 1024 LiDAR a lone pedestrian
//! falls below 5 returns at about 39 m (one beam on it at 60 m: 1.6 returns).
//!
//! # Determinism
//!
//! Every object takes the same draws every frame, in range, visible or not;
//! false positives come from a stream of their own (stream 1 of the same
//! seed), so their number never shifts the objects' draws.
//!
//! # Known limits
//!
//! No class confusion; no field-of-view limit (360°, as the LiDAR); no
//! temporally correlated misses (each frame draws afresh). Occlusion is 2-D:
//! an occluder hides its whole arc whatever its height (a cone hides those
//! columns of the car behind it; behind a 1.5 m car a pedestrian counts 0
//! returns where the ray-cast roof LiDAR sees about 5 on its head), only
//! objects of the list occlude (not the ego's own body, buildings off the
//! list or the road), and the count is an expectation from one revolution,
//! not the simulated scan's points (CenterPoint on nuScenes stacks ten
//! sweeps). The published recall includes objects with one to
//! four points, while this detector drops every object under
//! `min_lidar_returns` on top of the recall draw: sparse objects are missed
//! more often than the published average. Recall is measured from the rear
//! axle, occlusion from the sensor. False positives ignore the scene: no
//! duplicates next to true objects, none tied to clutter.
use crate::actors::{ActorClass, ObjectTruth};
use crate::collision::Footprint;
use crate::sensors::lidar::LidarParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};
use std::f64::consts::{PI, TAU};
use tandem_common::geometry::{wrap_angle, Pose2, Vec2};
pub use tandem_types::sensors::{Detection, DetectionFrame};

/// Highest score of a false positive (scores are uniform below it).
pub const FALSE_POSITIVE_MAX_SCORE: f64 = 0.3;

/// One value per detector class group.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PerClass {
    /// Pedestrians.
    pub pedestrian: f64,
    /// Cyclists with their bicycles.
    pub cyclist: f64,
    /// Cars.
    pub car: f64,
    /// Barriers, cones, walls and unknown objects.
    pub other: f64,
}

impl PerClass {
    /// The value of `class`'s group.
    pub fn of(&self, class: ActorClass) -> f64 {
        match class {
            ActorClass::Pedestrian => self.pedestrian,
            ActorClass::Cyclist => self.cyclist,
            ActorClass::Car => self.car,
            ActorClass::Barrier | ActorClass::Cone | ActorClass::Wall | ActorClass::Unknown => self.other,
        }
    }
}

/// Detector parameters (`[sim.sensors.detector]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorParams {
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Detection range from the rear axle, metres.
    pub range_m: f64,
    /// Position noise per axis, metres (1σ).
    pub position_noise_m: f64,
    /// Size noise per dimension, metres (1σ).
    pub size_noise_m: f64,
    /// Yaw noise, radians (1σ).
    pub yaw_noise_rad: f64,
    /// Probability of reporting a visible object at zero range, per class.
    pub recall_near: PerClass,
    /// Recall at `range_m` as a fraction of `recall_near` (linear in between).
    pub recall_far_factor: f64,
    /// Fewest expected LiDAR returns (occluded parts taken off) an object
    /// needs to be reported; 0 turns occlusion off.
    pub min_lidar_returns: f64,
    /// Mean number of false positives per frame, per class (Poisson).
    pub false_positives_per_frame: PerClass,
}

/// The simulated detector.
#[derive(Debug, Clone)]
pub struct SimulatedObjectDetector {
    p: DetectorParams,
    lidar: LidarParams,
    elevations_rad: Vec<f64>,
    /// Per-object draws: a fixed number per object and frame.
    rng: ChaCha8Rng,
    /// False positives, a stream of their own.
    fp_rng: ChaCha8Rng,
    next_s: f64,
}

fn size_of(o: &ObjectTruth) -> [f64; 3] {
    match o.footprint {
        Footprint::Disc { radius_m } => [2.0 * radius_m, 2.0 * radius_m, o.height_m],
        Footprint::Box {
            half_length_m,
            half_width_m,
        } => [2.0 * half_length_m, 2.0 * half_width_m, o.height_m],
    }
}

/// Nominal box (length, width, height) of a false positive of `class`: the
/// shipped simulator's sizes, fixed here (a false box need not match them).
fn nominal_size(class: ActorClass) -> [f64; 3] {
    match class {
        ActorClass::Pedestrian => [0.6, 0.6, 1.75],
        ActorClass::Cyclist => [1.8, 0.6, 1.7],
        ActorClass::Car => [4.5, 1.8, 1.5],
        ActorClass::Cone => [0.4, 0.4, 0.75],
        _ => [2.0, 0.4, 1.0],
    }
}

/// A footprint as the sensor sees it in the plane.
#[derive(Debug, Clone, Copy)]
struct Silhouette {
    /// Azimuth of the arc's clockwise edge, radians.
    start: f64,
    /// Arc width, radians, below π.
    width: f64,
    /// The sensor stands inside the footprint: no arc.
    contains_sensor: bool,
}

fn silhouette(sensor: Vec2, o: &ObjectTruth) -> Silhouette {
    let d = o.pose.p.minus(sensor);
    let centre = d.y.atan2(d.x);
    match o.footprint {
        Footprint::Disc { radius_m } => {
            let dist = d.norm();
            if dist <= radius_m {
                return Silhouette {
                    start: 0.0,
                    width: TAU,
                    contains_sensor: true,
                };
            }
            let half = (radius_m / dist).asin();
            Silhouette {
                start: centre - half,
                width: 2.0 * half,
                contains_sensor: false,
            }
        }
        Footprint::Box {
            half_length_m,
            half_width_m,
        } => {
            let (c, s) = (o.pose.yaw.cos(), o.pose.yaw.sin());
            let (lx, ly) = (c * -d.x + s * -d.y, -s * -d.x + c * -d.y);
            if lx.abs() <= half_length_m && ly.abs() <= half_width_m {
                return Silhouette {
                    start: 0.0,
                    width: TAU,
                    contains_sensor: true,
                };
            }
            // Seen from outside, a convex footprint spans less than π and its
            // centre lies inside that arc: corner angles relative to the
            // centre's direction are unambiguous.
            let (mut lo, mut hi) = (0.0f64, 0.0f64);
            for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                let (ax, ay) = (sx * half_length_m, sy * half_width_m);
                let corner = Vec2::new(d.x + c * ax - s * ay, d.y + s * ax + c * ay);
                let rel = wrap_angle(corner.y.atan2(corner.x) - centre);
                lo = lo.min(rel);
                hi = hi.max(rel);
            }
            Silhouette {
                start: centre + lo,
                width: hi - lo,
                contains_sensor: false,
            }
        }
    }
}

/// Where the ray from `origin` along the unit vector `u` enters and leaves
/// `o`'s footprint (horizontal distances, the entry clamped at 0).
fn ray_footprint(origin: Vec2, u: Vec2, o: &ObjectTruth) -> Option<(f64, f64)> {
    let d = origin.minus(o.pose.p);
    let (t0, t1) = match o.footprint {
        Footprint::Disc { radius_m } => {
            let b = d.dot(u);
            let disc = b * b - (d.dot(d) - radius_m * radius_m);
            if disc < 0.0 {
                return None;
            }
            (-b - disc.sqrt(), -b + disc.sqrt())
        }
        Footprint::Box {
            half_length_m,
            half_width_m,
        } => {
            // Slabs in the box frame.
            let (c, s) = (o.pose.yaw.cos(), o.pose.yaw.sin());
            let (ox, oy) = (c * d.x + s * d.y, -s * d.x + c * d.y);
            let (ux, uy) = (c * u.x + s * u.y, -s * u.x + c * u.y);
            let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
            for (q, v, h) in [(ox, ux, half_length_m), (oy, uy, half_width_m)] {
                if v.abs() < 1e-15 {
                    if q.abs() > h {
                        return None;
                    }
                } else {
                    let (a, b) = ((-h - q) / v, (h - q) / v);
                    t0 = t0.max(a.min(b));
                    t1 = t1.min(a.max(b));
                }
            }
            (t0, t1)
        }
    };
    (t1 >= t0.max(0.0)).then_some((t0.max(0.0), t1))
}

/// Length of the union of intervals, each within one arc.
fn union_length(mut pieces: Vec<(f64, f64)>) -> f64 {
    pieces.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut total = 0.0;
    let mut current: Option<(f64, f64)> = None;
    for (lo, hi) in pieces {
        match current {
            Some((clo, chi)) if lo <= chi => current = Some((clo, chi.max(hi))),
            _ => {
                if let Some((clo, chi)) = current {
                    total += chi - clo;
                }
                current = Some((lo, hi));
            }
        }
    }
    total + current.map_or(0.0, |(lo, hi)| hi - lo)
}

impl SimulatedObjectDetector {
    /// A detector on the LiDAR `lidar` (its geometry decides occlusion),
    /// seeded by `seed`, first frame at `t0_s`.
    pub fn new(p: DetectorParams, lidar: LidarParams, seed: u64, t0_s: f64) -> Self {
        let mut fp_rng = ChaCha8Rng::seed_from_u64(seed);
        fp_rng.set_stream(1);
        let elevations_rad = super::lidar::elevations(&lidar);
        Self {
            p,
            lidar,
            elevations_rad,
            rng: ChaCha8Rng::seed_from_u64(seed),
            fp_rng,
            next_s: t0_s,
        }
    }

    /// Parameters.
    pub fn params(&self) -> &DetectorParams {
        &self.p
    }

    /// Probability of reporting a visible object of `class` at `range_m`
    /// from the rear axle (0 beyond the detection range).
    pub fn recall(&self, class: ActorClass, range_m: f64) -> f64 {
        if range_m > self.p.range_m {
            return 0.0;
        }
        let near = self.p.recall_near.of(class);
        (near * (1.0 - (1.0 - self.p.recall_far_factor) * range_m / self.p.range_m)).clamp(0.0, 1.0)
    }

    fn sensor_at(&self, ego: Pose2) -> Vec2 {
        let (c, s) = (ego.yaw.cos(), ego.yaw.sin());
        Vec2::new(
            ego.p.x + c * self.lidar.mount_x_m - s * self.lidar.mount_y_m,
            ego.p.y + s * self.lidar.mount_x_m + c * self.lidar.mount_y_m,
        )
    }

    /// Expected LiDAR returns from each of `objects` in one revolution, the
    /// rear axle at `ego`, the others occluding (see the module doc).
    pub fn expected_lidar_returns(&self, ego: Pose2, objects: &[ObjectTruth]) -> Vec<f64> {
        let sensor = self.sensor_at(ego);
        let sil: Vec<Silhouette> = objects.iter().map(|o| silhouette(sensor, o)).collect();
        (0..objects.len())
            .map(|i| self.returns_of(i, sensor, objects, &sil))
            .collect()
    }

    fn returns_of(&self, i: usize, sensor: Vec2, objects: &[ObjectTruth], sil: &[Silhouette]) -> f64 {
        let si = sil[i];
        if si.contains_sensor {
            // Around the sensor itself: nothing to say; seen.
            return f64::INFINITY;
        }
        let mid = si.start + 0.5 * si.width;
        let Some((t_in, t_out)) = ray_footprint(sensor, Vec2::new(mid.cos(), mid.sin()), &objects[i]) else {
            return 0.0;
        };
        let beams = self.beams_on(t_in, t_out, objects[i].height_m);
        if beams == 0 {
            return 0.0;
        }
        let mut hidden = Vec::new();
        for (j, sj) in sil.iter().enumerate() {
            if j == i || sj.contains_sensor {
                continue;
            }
            // The common arc, in [0, si.width] from si.start (both arcs < π:
            // one piece at most).
            let s = (sj.start - si.start).rem_euclid(TAU);
            let (lo, hi) = if s < si.width {
                (s, si.width.min(s + sj.width))
            } else if s + sj.width > TAU {
                (0.0, si.width.min(s + sj.width - TAU))
            } else {
                continue;
            };
            if hi <= lo {
                continue;
            }
            let a = si.start + 0.5 * (lo + hi);
            let u = Vec2::new(a.cos(), a.sin());
            if let (Some((tj, _)), Some((ti, _))) = (
                ray_footprint(sensor, u, &objects[j]),
                ray_footprint(sensor, u, &objects[i]),
            ) {
                if tj < ti {
                    hidden.push((lo, hi));
                }
            }
        }
        let visible = (si.width - union_length(hidden)).max(0.0);
        let columns = visible / (TAU / self.lidar.columns as f64);
        columns * beams as f64 * (1.0 - self.lidar.dropout_probability)
    }

    /// Beams whose ray, between horizontal distances `t_in` and `t_out`,
    /// passes through heights 0..`height_m` within the LiDAR's range limits.
    fn beams_on(&self, t_in: f64, t_out: f64, height_m: f64) -> usize {
        let z0 = self.lidar.mount_z_m;
        self.elevations_rad
            .iter()
            .filter(|&&el| {
                let k = el.tan();
                let z_in = z0 + t_in * k;
                // First horizontal distance at which the ray is inside the band.
                let t_hit = if (0.0..=height_m).contains(&z_in) {
                    t_in
                } else if z_in > height_m && k < 0.0 {
                    // Over the front edge, down onto the top.
                    (height_m - z0) / k
                } else {
                    // Into the ground first, or over the object.
                    return false;
                };
                let slant = t_hit / el.cos();
                t_hit <= t_out && slant >= self.lidar.min_range_m && slant <= self.lidar.max_range_m
            })
            .count()
    }

    fn n(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// The frame due up to `t_s`, if any, seen from `ego` (rear axle).
    pub fn sample(&mut self, t_s: f64, ego: Pose2, objects: &[ObjectTruth]) -> Option<DetectionFrame> {
        if t_s + 1e-9 < self.next_s {
            return None;
        }
        self.next_s += 1.0 / self.p.rate_hz;
        let (c, s) = (ego.yaw.cos(), ego.yaw.sin());
        let sensor = self.sensor_at(ego);
        let sil: Vec<Silhouette> = objects.iter().map(|o| silhouette(sensor, o)).collect();
        let mut detections = Vec::new();
        for (i, o) in objects.iter().enumerate() {
            let d = o.pose.p.minus(ego.p);
            let range = d.norm();
            // Draw for every object so the stream does not depend on ranges
            // or visibility.
            let u: f64 = self.rng.gen();
            let noise = [self.n(), self.n(), self.n(), self.n(), self.n(), self.n()];
            let recall = self.recall(o.class, range);
            if u >= recall || self.returns_of(i, sensor, objects, &sil) < self.p.min_lidar_returns {
                continue;
            }
            let size = size_of(o);
            let pn = self.p.position_noise_m;
            let sn = self.p.size_noise_m;
            detections.push(Detection {
                class: o.class,
                centre_m: [
                    c * d.x + s * d.y + noise[0] * pn,
                    -s * d.x + c * d.y + noise[1] * pn,
                    0.5 * size[2],
                ],
                size_m: [
                    (size[0] + noise[2] * sn).max(0.1),
                    (size[1] + noise[3] * sn).max(0.1),
                    (size[2] + noise[4] * sn).max(0.1),
                ],
                yaw_rad: wrap_angle(o.pose.yaw - ego.yaw + noise[5] * self.p.yaw_noise_rad),
                score: recall.clamp(0.05, 1.0),
                truth_id: Some(o.id),
            });
        }
        self.false_positives(&mut detections);
        Some(DetectionFrame { t_s, detections })
    }

    fn false_positives(&mut self, out: &mut Vec<Detection>) {
        let fp = self.p.false_positives_per_frame;
        for (class, mean) in [
            (ActorClass::Pedestrian, fp.pedestrian),
            (ActorClass::Cyclist, fp.cyclist),
            (ActorClass::Car, fp.car),
            (ActorClass::Barrier, fp.other),
        ] {
            let k = match Poisson::new(mean) {
                Ok(d) if mean > 0.0 => d.sample(&mut self.fp_rng) as usize,
                _ => 0,
            };
            for _ in 0..k {
                let r = self.p.range_m * self.fp_rng.gen::<f64>().sqrt();
                let a = self.fp_rng.gen::<f64>() * TAU;
                let yaw = self.fp_rng.gen::<f64>() * TAU - PI;
                let score = FALSE_POSITIVE_MAX_SCORE * self.fp_rng.gen::<f64>();
                // The other group's false positives: barriers and cones alike.
                let class = if class == ActorClass::Barrier && self.fp_rng.gen::<bool>() {
                    ActorClass::Cone
                } else {
                    class
                };
                let size = nominal_size(class);
                out.push(Detection {
                    class,
                    centre_m: [r * a.cos(), r * a.sin(), 0.5 * size[2]],
                    size_m: size,
                    yaw_rad: yaw,
                    score,
                    truth_id: None,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::lidar::Lidar;

    /// `[sim.sensors.*]` of the shipped `config/vehicle.toml`, and the
    /// shipped pedestrian's radius and height.
    fn shipped() -> (DetectorParams, LidarParams, f64, f64) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml");
        let v: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
        let sim = &v["sim"];
        let det = sim["sensors"]["detector"].clone().try_into().unwrap();
        let lidar = sim["sensors"]["lidar"].clone().try_into().unwrap();
        let ped = &sim["pedestrians"];
        (
            det,
            lidar,
            ped["radius_m"].as_float().unwrap(),
            ped["height_m"].as_float().unwrap(),
        )
    }

    fn all(v: f64) -> PerClass {
        PerClass {
            pedestrian: v,
            cyclist: v,
            car: v,
            other: v,
        }
    }

    fn params() -> DetectorParams {
        DetectorParams {
            rate_hz: 10.0,
            range_m: 40.0,
            position_noise_m: 0.1,
            size_noise_m: 0.05,
            yaw_noise_rad: 0.05,
            recall_near: all(1.0),
            recall_far_factor: 1.0,
            min_lidar_returns: 5.0,
            false_positives_per_frame: all(0.0),
        }
    }

    /// A simple LiDAR for hand-checked counts: 11 beams 2° apart over ±10°,
    /// 3600 columns (0.1°), at the rear axle 1 m up, no dropout.
    fn simple_lidar() -> LidarParams {
        LidarParams {
            enabled: true,
            beams: 11,
            columns: 3600,
            rate_hz: 10.0,
            lower_fov_deg: -10.0,
            upper_fov_deg: 10.0,
            min_range_m: 0.5,
            max_range_m: 120.0,
            range_noise_m: 0.0,
            dropout_probability: 0.0,
            mount_x_m: 0.0,
            mount_y_m: 0.0,
            mount_z_m: 1.0,
        }
    }

    fn disc(id: u32, class: ActorClass, x: f64, y: f64, radius_m: f64, height_m: f64) -> ObjectTruth {
        ObjectTruth {
            id,
            class,
            pose: Pose2 {
                p: Vec2::new(x, y),
                yaw: 0.0,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Disc { radius_m },
            height_m,
            uncertainty: None,
        }
    }

    fn car(id: u32, x: f64, y: f64, yaw: f64) -> ObjectTruth {
        ObjectTruth {
            id,
            class: ActorClass::Car,
            pose: Pose2 {
                p: Vec2::new(x, y),
                yaw,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Box {
                half_length_m: 2.25,
                half_width_m: 0.9,
            },
            height_m: 1.5,
            uncertainty: None,
        }
    }

    fn ped(id: u32, x: f64, y: f64) -> ObjectTruth {
        disc(id, ActorClass::Pedestrian, x, y, 0.3, 1.75)
    }

    fn frames(det: &mut SimulatedObjectDetector, ego: Pose2, objects: &[ObjectTruth], n: usize) -> Vec<DetectionFrame> {
        let t0 = det.next_s;
        (0..n)
            .map(|k| det.sample(t0 + k as f64 * 0.1, ego, objects).expect("10 Hz"))
            .collect()
    }

    fn seen(frames: &[DetectionFrame], id: u32) -> usize {
        frames
            .iter()
            .filter(|f| f.detections.iter().any(|d| d.truth_id == Some(id)))
            .count()
    }

    #[test]
    fn returns_match_a_hand_count() {
        let det = SimulatedObjectDetector::new(params(), simple_lidar(), 1, 0.0);
        // A disc of radius 0.5, 2 m tall, its near side 10 m away: heights
        // 1 + 10 tan(el) in [0, 2] for |el| ≤ 5.71°, the beams at -4, -2, 0,
        // 2 and 4°; the arc 2 asin(0.5 / 10.5) over 0.1° columns.
        let o = disc(1, ActorClass::Barrier, 10.5, 0.0, 0.5, 2.0);
        let expect = 5.0 * (2.0 * (0.5f64 / 10.5).asin()).to_degrees() / 0.1;
        let got = det.expected_lidar_returns(Pose2::default(), &[o])[0];
        assert!((got - expect).abs() < 1e-9, "{got} vs {expect}");
        // Turned and moved, the same geometry gives the same count.
        let ego = Pose2 {
            p: Vec2::new(-3.0, 7.0),
            yaw: 2.0,
        };
        let o2 = disc(
            1,
            ActorClass::Barrier,
            -3.0 + 10.5 * 2f64.cos(),
            7.0 + 10.5 * 2f64.sin(),
            0.5,
            2.0,
        );
        let got = det.expected_lidar_returns(ego, &[o2])[0];
        assert!((got - expect).abs() < 1e-9, "{got} vs {expect}");
        // Dropout scales the expectation.
        let lossy = LidarParams {
            dropout_probability: 0.2,
            ..simple_lidar()
        };
        let det = SimulatedObjectDetector::new(params(), lossy, 1, 0.0);
        let got = det.expected_lidar_returns(Pose2::default(), &[o])[0];
        assert!((got - 0.8 * expect).abs() < 1e-9, "{got}");
    }

    #[test]
    fn an_object_behind_a_larger_nearer_one_is_hidden_and_seen_alone() {
        let (_, lidar, _, _) = shipped();
        let mut det = SimulatedObjectDetector::new(params(), lidar, 3, 0.0);
        // Sensor at x = 1.2: a car broadside at 10 m, a pedestrian 8 m behind it.
        let hidden = ped(2, 19.2, 0.0);
        let scene = [car(1, 11.2, 0.0, std::f64::consts::FRAC_PI_2), hidden];
        let r = det.expected_lidar_returns(Pose2::default(), &scene);
        assert!(r[0] > 100.0, "car {}", r[0]);
        assert_eq!(r[1], 0.0, "pedestrian behind the car");
        let f = frames(&mut det, Pose2::default(), &scene, 50);
        assert_eq!(seen(&f, 1), 50);
        assert_eq!(seen(&f, 2), 0, "never reported behind the car");
        let alone = det.expected_lidar_returns(Pose2::default(), &[hidden])[0];
        assert!(alone > 15.0, "alone {alone}");
        let f = frames(&mut det, Pose2::default(), &[hidden], 50);
        assert_eq!(seen(&f, 2), 50, "alone, always reported");
        // Half behind the car's edge (0.9 m half-width, seen end on from
        // 10 m): partly visible, fewer returns than alone.
        let scene = [car(1, 11.2, 0.0, 0.0), ped(2, 19.2, 1.83)];
        let part = det.expected_lidar_returns(Pose2::default(), &scene)[1];
        let full = det.expected_lidar_returns(Pose2::default(), &scene[1..])[0];
        assert!(part > 0.0 && part < 0.8 * full, "{part} of {full}");
        // A pedestrian in front of the car occludes part of it, never the reverse.
        let scene = [car(1, 11.2, 0.0, std::f64::consts::FRAC_PI_2), ped(2, 6.2, 0.0)];
        let r = det.expected_lidar_returns(Pose2::default(), &scene);
        let car_alone = det.expected_lidar_returns(Pose2::default(), &scene[..1])[0];
        let ped_alone = det.expected_lidar_returns(Pose2::default(), &scene[1..])[0];
        assert!(r[0] < car_alone && r[0] > 0.5 * car_alone, "{} of {car_alone}", r[0]);
        assert_eq!(r[1], ped_alone);
    }

    #[test]
    fn a_far_small_object_gets_fewer_returns_than_a_near_one() {
        let (_, lidar, radius, height) = shipped();
        let det = SimulatedObjectDetector::new(params(), lidar, 3, 0.0);
        let at = |x: f64| {
            let o = disc(1, ActorClass::Pedestrian, lidar.mount_x_m + x, 0.0, radius, height);
            det.expected_lidar_returns(Pose2::default(), &[o])[0]
        };
        let r: Vec<f64> = [5.0, 10.0, 20.0, 30.0, 45.0].iter().map(|&x| at(x)).collect();
        assert!(r.windows(2).all(|w| w[0] > w[1]), "{r:?}");
        // A cone is smaller than a pedestrian at the same place.
        let cone = disc(1, ActorClass::Cone, lidar.mount_x_m + 10.0, 0.0, 0.2, 0.75);
        assert!(det.expected_lidar_returns(Pose2::default(), &[cone])[0] < r[1]);
    }

    #[test]
    fn a_walker_at_60_m_is_missed_with_the_shipped_32_beam_lidar() {
        let (_, lidar, radius, height) = shipped();
        assert_eq!((lidar.beams, lidar.columns), (32, 1024), "the shipped LiDAR changed");
        let p = DetectorParams {
            range_m: 80.0,
            ..params()
        };
        let mut det = SimulatedObjectDetector::new(p, lidar, 3, 0.0);
        let walker = disc(7, ActorClass::Pedestrian, lidar.mount_x_m + 60.0, 0.0, radius, height);
        // Beams 45° / 31 = 1.45° apart: at 59.7 m heights 0..1.75 m lie
        // between -1.82° and -0.14°, where only the beam at -0.73° passes;
        // the 0.6 m walker spans 0.57°, 1.63 columns of 0.35°: 1.6 returns.
        let el = |i: f64| (lidar.lower_fov_deg + i * (lidar.upper_fov_deg - lidar.lower_fov_deg) / 31.0).to_radians();
        let near = 60.0 - radius;
        let in_band = |e: f64| (0.0..=height).contains(&(lidar.mount_z_m + near * e.tan()));
        assert_eq!((0..32).filter(|&i| in_band(el(i as f64))).count(), 1);
        let expect = (2.0 * (radius / 60.0).asin()) / (TAU / 1024.0) * (1.0 - lidar.dropout_probability);
        let got = det.expected_lidar_returns(Pose2::default(), &[walker])[0];
        assert!((got - expect).abs() < 1e-9 && got < 5.0, "{got} vs {expect}");
        assert_eq!(seen(&frames(&mut det, Pose2::default(), &[walker], 50), 7), 0);
        // At 25 m three beams and 3.9 columns: enough.
        let closer = disc(7, ActorClass::Pedestrian, lidar.mount_x_m + 25.0, 0.0, radius, height);
        let got = det.expected_lidar_returns(Pose2::default(), &[closer])[0];
        assert!(got > 5.0, "{got}");
        assert_eq!(seen(&frames(&mut det, Pose2::default(), &[closer], 50), 7), 50);
    }

    #[test]
    fn expected_returns_agree_with_the_ray_cast_lidar() {
        let (_, shipped_lidar, _, _) = shipped();
        let lidar = LidarParams {
            range_noise_m: 0.0,
            dropout_probability: 0.0,
            ..shipped_lidar
        };
        let det = SimulatedObjectDetector::new(params(), lidar, 3, 0.0);
        let ego = Pose2::default();
        let ray_cast = |scene: &[ObjectTruth]| {
            let mut l = Lidar::new(lidar, 1, 0.0);
            let objects: Vec<_> = scene.iter().map(crate::world::scene_object).collect();
            let scan = l
                .fire(-1e-9, 0.1 - 1e-9, ego, ego, &objects)
                .pop()
                .expect("one revolution");
            assert_eq!(scan.elevations_rad, det.elevations_rad, "the same beam layout");
            scene
                .iter()
                .map(|o| scan.labels.iter().filter(|&&l| l == o.id).count() as f64)
                .collect::<Vec<f64>>()
        };
        // A 3 m wall broadside at 10 m hides the pedestrian behind it.
        let wall = ObjectTruth {
            id: 1,
            class: ActorClass::Wall,
            pose: Pose2 {
                p: Vec2::new(11.2, 0.0),
                yaw: std::f64::consts::FRAC_PI_2,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Box {
                half_length_m: 5.0,
                half_width_m: 0.15,
            },
            height_m: 3.0,
            uncertainty: None,
        };
        let scene = [wall, ped(2, 19.2, 0.0), ped(3, 1.2, 15.0), car(4, -8.0, -9.0, 0.4)];
        let expected = det.expected_lidar_returns(ego, &scene);
        let got = ray_cast(&scene);
        for ((o, e), g) in scene.iter().zip(&expected).zip(&got) {
            let tol = if o.class == ActorClass::Pedestrian { 0.35 } else { 0.15 };
            assert!(
                (g - e).abs() <= tol * e.max(1.0),
                "object {}: ray cast {g}, expected {e}",
                o.id
            );
        }
        assert_eq!((expected[1], got[1]), (0.0, 0.0));
        // Known limit: occlusion is 2-D. Behind a 1.5 m car the model hides
        // the pedestrian entirely; the roof-high LiDAR still sees its head.
        let scene = [car(1, 11.2, 0.0, std::f64::consts::FRAC_PI_2), ped(2, 19.2, 0.0)];
        let expected = det.expected_lidar_returns(ego, &scene);
        let got = ray_cast(&scene);
        assert!(
            (got[0] - expected[0]).abs() <= 0.15 * expected[0],
            "car {} vs {}",
            got[0],
            expected[0]
        );
        assert_eq!(expected[1], 0.0);
        assert!(got[1] > 0.0 && got[1] < 10.0, "head over the roof: {}", got[1]);
    }

    #[test]
    fn per_class_recall_matches_the_configured_values() {
        let p = DetectorParams {
            range_m: 50.0,
            recall_near: PerClass {
                pedestrian: 0.95,
                cyclist: 0.6,
                car: 0.99,
                other: 0.9,
            },
            recall_far_factor: 0.8,
            ..params()
        };
        let mut det = SimulatedObjectDetector::new(p, simple_lidar(), 11, 0.0);
        // Spread around the sensor so none hides another, at 10 and 40 m.
        let classes = [
            ActorClass::Pedestrian,
            ActorClass::Cyclist,
            ActorClass::Car,
            ActorClass::Cone,
        ];
        let mut objects = Vec::new();
        for (k, class) in classes.iter().enumerate() {
            for (j, r) in [10.0, 40.0].iter().enumerate() {
                let a = (2 * k + j) as f64 * TAU / 8.0;
                objects.push(disc(
                    (10 * k + j + 1) as u32,
                    *class,
                    r * a.cos(),
                    r * a.sin(),
                    1.0,
                    1.8,
                ));
            }
        }
        for r in det.expected_lidar_returns(Pose2::default(), &objects) {
            assert!(r >= 5.0, "all visible: {r}");
        }
        let n = 4000;
        let f = frames(&mut det, Pose2::default(), &objects, n);
        for o in &objects {
            let range = o.pose.p.norm();
            let q = det.recall(o.class, range);
            let want = p.recall_near.of(o.class) * (1.0 - 0.2 * range / 50.0);
            assert!((q - want).abs() < 1e-12);
            let k = seen(&f, o.id) as f64;
            let sd = (n as f64 * q * (1.0 - q)).sqrt();
            assert!(
                (k - n as f64 * q).abs() < 4.0 * sd + 1.0,
                "{:?} at {range} m: {k}/{n}, recall {q}",
                o.class
            );
        }
    }

    #[test]
    fn false_positives_per_frame_match_their_poisson_means() {
        let p = DetectorParams {
            false_positives_per_frame: PerClass {
                pedestrian: 0.3,
                cyclist: 0.4,
                car: 0.15,
                other: 0.25,
            },
            ..params()
        };
        let mut det = SimulatedObjectDetector::new(p, simple_lidar(), 17, 0.0);
        let n = 5000;
        let f = frames(&mut det, Pose2::default(), &[], n);
        let count = |classes: &[ActorClass]| -> Vec<usize> {
            f.iter()
                .map(|fr| fr.detections.iter().filter(|d| classes.contains(&d.class)).count())
                .collect()
        };
        for (classes, mean) in [
            (&[ActorClass::Pedestrian][..], 0.3),
            (&[ActorClass::Cyclist][..], 0.4),
            (&[ActorClass::Car][..], 0.15),
            (&[ActorClass::Barrier, ActorClass::Cone][..], 0.25),
        ] {
            let c = count(classes);
            let total: usize = c.iter().sum();
            let expect = n as f64 * mean;
            assert!(
                (total as f64 - expect).abs() < 5.0 * expect.sqrt(),
                "{classes:?}: {total} for {expect}"
            );
            // Poisson: frames without any at e^-λ.
            let zeros = c.iter().filter(|&&k| k == 0).count() as f64 / n as f64;
            assert!((zeros - (-mean).exp()).abs() < 0.03, "{classes:?}: {zeros}");
        }
        for d in f.iter().flat_map(|fr| &fr.detections) {
            assert!(d.truth_id.is_none() && d.score < FALSE_POSITIVE_MAX_SCORE);
            assert!(d.centre_m[0].hypot(d.centre_m[1]) <= p.range_m);
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_frames_and_the_stream_ignores_ranges() {
        let p = DetectorParams {
            recall_near: all(0.7),
            recall_far_factor: 0.5,
            false_positives_per_frame: all(0.3),
            ..params()
        };
        let scene = [ped(1, 5.0, 3.0), ped(2, -20.0, 8.0), car(3, 30.0, -10.0, 0.3)];
        let ego = Pose2::default();
        let run = |scene: &[ObjectTruth], seed: u64| {
            let mut det = SimulatedObjectDetector::new(p, simple_lidar(), seed, 0.0);
            frames(&mut det, ego, scene, 200)
        };
        assert_eq!(run(&scene, 9), run(&scene, 9));
        assert_ne!(run(&scene, 9), run(&scene, 10));
        // Moving object 2 out of range changes nothing for the others.
        let mut moved = scene;
        moved[1] = ped(2, -90.0, 8.0);
        let keep = |f: Vec<DetectionFrame>| -> Vec<Vec<Detection>> {
            f.into_iter()
                .map(|fr| fr.detections.into_iter().filter(|d| d.truth_id != Some(2)).collect())
                .collect()
        };
        assert_eq!(keep(run(&scene, 9)), keep(run(&moved, 9)));
    }

    #[test]
    fn reports_near_objects_with_noise_and_range_dependent_recall() {
        let p = DetectorParams {
            recall_near: all(1.0),
            recall_far_factor: 0.5,
            false_positives_per_frame: all(0.05),
            ..params()
        };
        let (_, lidar, _, _) = shipped();
        let mut det = SimulatedObjectDetector::new(p, lidar, 5, 0.0);
        let objects = [ped(1, 1.0, 5.0), ped(2, 30.0, 2.0), ped(3, 60.0, 2.0)];
        // Ego turned left 90°: the object at (1, 5) is 5 m ahead, 1 m to the right.
        let ego = Pose2 {
            p: Vec2::default(),
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let (mut near, mut far, mut fp, mut err) = (0, 0, 0, 0.0);
        let frames = 1000;
        for k in 0..frames {
            let f = det.sample(k as f64 * 0.1, ego, &objects).expect("10 Hz");
            for d in &f.detections {
                match d.truth_id {
                    Some(1) => {
                        near += 1;
                        err += (d.centre_m[0] - 5.0).powi(2) + (d.centre_m[1] + 1.0).powi(2);
                    }
                    Some(2) => far += 1,
                    Some(3) => panic!("beyond range"),
                    _ => fp += 1,
                }
            }
        }
        assert!(near > 850, "near object seen {near}/{frames}");
        assert!(
            (560..740).contains(&far),
            "30 m object: recall 1 - 0.5 * 30 / 40 = 0.625, seen {far}/{frames}"
        );
        assert!((130..280).contains(&fp), "false positives {fp} for 200");
        let rms = (err / near as f64 / 2.0).sqrt();
        assert!((rms - 0.1).abs() < 0.02, "position rms {rms}");
    }
}
