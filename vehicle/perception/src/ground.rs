//! Ground removal: a ray-based scan ground filter after Autoware's
//! `scan_ground_filter` (classic mode), with its published defaults.
//!
//! The returns are binned into rays of `radial_divider_deg` azimuth and each
//! ray is walked outwards by ground distance, keeping the last ground point.
//! A return is
//! - not ground when it rises above the sensor's ground plane more steeply
//!   than `global_slope_max_deg` seen from the sensor's foot;
//! - else, within `split_points_distance_m` of the ray's last ground point,
//!   ground if it is less than `split_height_m` above it (the bottom of a
//!   kerb or a tyre stays ground; such a point does not become the new
//!   reference, so a wall does not chain upwards);
//! - else ground if reached from the last ground point at a slope of at
//!   most `local_slope_max_deg` (a ramp, a crowned road), or below it.
//!
//! Autoware's `non_ground_height_threshold` belongs to its grid mode (height
//! over a ground estimated per grid cell), which is not built here.
//!
//! Why this filter: it is the one the paper's Autoware stack runs, it needs
//! no plane fit, so it holds on slopes and crowned roads, and it is linear in
//! the points after the per-ray sort. Limits: it assumes the sensor's height
//! above the ground at its foot (`sensor_height_m`) and a sensor roughly
//! level; a ray that starts on a kerb or a car beside the sensor is judged
//! from the sensor's ground plane, not from a ground it has not yet seen.
use tandem_pointcloud::PointCloud;

/// `[perception.ground]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GroundParams {
    /// Height of the sensor origin above the ground at its foot, metres.
    pub sensor_height_m: f32,
    /// Azimuth width of a ray, degrees (Autoware: 1.0).
    pub radial_divider_deg: f32,
    /// Steepest rise from the sensor's foot that is still ground, degrees (10).
    pub global_slope_max_deg: f32,
    /// Steepest rise from the last ground point that is still ground, degrees (13).
    pub local_slope_max_deg: f32,
    /// Within this ground distance of the last ground point, metres (0.2)...
    pub split_points_distance_m: f32,
    /// ...a return less than this above it is ground, metres (0.2).
    pub split_height_m: f32,
}

/// What a point of the input cloud is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PointClass {
    /// Not a return (NaN or the origin).
    NoReturn,
    /// Ground.
    Ground,
    /// Above the ground: an obstacle or structure.
    Obstacle,
    /// Above the ground, on the static map (`map_filter`): structure the map
    /// holds, neither clustered nor tracked.
    Static,
}

/// Labels every point of `cloud` (same order and length).
pub fn classify(cloud: &PointCloud, p: &GroundParams) -> Vec<PointClass> {
    let mut labels = vec![PointClass::NoReturn; cloud.len()];
    let rays = (360.0 / p.radial_divider_deg.max(0.01)).ceil() as usize;
    let mut by_ray: Vec<Vec<(f32, usize)>> = vec![Vec::new(); rays];
    for (i, pt) in cloud.points.iter().enumerate() {
        if !pt.is_return() {
            continue;
        }
        let az = pt.y.atan2(pt.x).to_degrees().rem_euclid(360.0);
        let ray = ((az / p.radial_divider_deg) as usize).min(rays - 1);
        by_ray[ray].push((pt.range_xy(), i));
    }
    let global_max = p.global_slope_max_deg.to_radians().tan();
    let local_max = p.local_slope_max_deg.to_radians().tan();
    for ray in &mut by_ray {
        ray.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        // Height is measured from the ground at the sensor's foot.
        let (mut ground_r, mut ground_h) = (0.0_f32, 0.0_f32);
        for &(r, i) in ray.iter() {
            let h = cloud.points[i].z + p.sensor_height_m;
            let (rise, run) = (h - ground_h, r - ground_r);
            let ground = if h > global_max * r {
                false
            } else if run < p.split_points_distance_m {
                rise < p.split_height_m
            } else {
                rise <= local_max * run
            };
            let class = if ground {
                // Only a point on the slope moves the reference: stacked
                // near points (a wall's foot) must not climb it.
                if rise <= local_max * run {
                    (ground_r, ground_h) = (r, h);
                }
                PointClass::Ground
            } else {
                PointClass::Obstacle
            };
            labels[i] = class;
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_pointcloud::Point;

    /// A flat ground grid at -h with a 1.5 m tall box and a far gentle ramp.
    fn scene(h: f32, slope_deg: f32) -> (PointCloud, Vec<bool>) {
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        let tan = slope_deg.to_radians().tan();
        // A 0.1 m grid: a ray of 1° holds a ground point every few tens of
        // centimetres at the box, as a 64-beam scan's rings do there.
        for ix in -100..=200 {
            for iy in -80..=80 {
                let (x, y) = (ix as f32 * 0.1, iy as f32 * 0.1);
                if x.hypot(y) < 2.0 {
                    continue;
                }
                // Ground rises along +x from x = 10 m at `slope_deg`.
                let z = -h + (x - 10.0).max(0.0) * tan;
                pts.push(Point::at(x, y, z));
                truth.push(false);
            }
        }
        // A box 8–10 m ahead on the flat, 1.5 m tall, its faces sampled.
        for iz in 1..=15 {
            for iy in -8..=8 {
                let (y, z) = (iy as f32 * 0.1, -h + iz as f32 * 0.1);
                pts.push(Point::at(8.0, y, z));
                truth.push(true);
            }
        }
        (PointCloud::unorganised(pts), truth)
    }

    #[test]
    fn a_box_on_the_flat_is_kept_and_a_gentle_ramp_is_ground() {
        let (cloud, truth) = scene(1.73, 6.0);
        let labels = classify(&cloud, &crate::configured().ground);
        // Box returns from 0.3 m up are all kept (the measure);
        // lower ones may count as ground, as the bottom of a tyre does.
        let high = |p: &Point| p.z + 1.73 >= 0.3 - 1e-4;
        let obstacle_kept = truth
            .iter()
            .zip(&labels)
            .zip(&cloud.points)
            .filter(|((t, l), p)| **t && high(p) && **l == PointClass::Obstacle)
            .count();
        let ground_removed = truth
            .iter()
            .zip(&labels)
            .filter(|(t, l)| !**t && **l == PointClass::Ground)
            .count();
        let n_obstacle = truth.iter().zip(&cloud.points).filter(|(t, p)| **t && high(p)).count();
        let n_ground = truth.iter().filter(|t| !**t).count();
        assert!(obstacle_kept == n_obstacle, "{obstacle_kept}/{n_obstacle}");
        // The ramp starts 10 m out at 6°, under both slope limits; the
        // ground in the box's shadow is judged from before the box.
        assert!(
            ground_removed as f64 >= 0.98 * n_ground as f64,
            "{ground_removed}/{n_ground}"
        );
    }

    #[test]
    fn a_steep_rise_is_not_ground() {
        // 25° is above the local limit of 13°: the wall-like rise is kept.
        let (cloud, truth) = scene(1.73, 25.0);
        let labels = classify(&cloud, &crate::configured().ground);
        let high_on_ramp = cloud
            .points
            .iter()
            .zip(&labels)
            .zip(&truth)
            .filter(|((p, _), t)| !**t && p.x > 13.0 && p.y.abs() < 2.0)
            .filter(|((_, l), _)| **l == PointClass::Obstacle)
            .count();
        assert!(high_on_ramp > 100, "{high_on_ramp} ramp points kept as obstacle");
    }

    #[test]
    fn non_returns_stay_non_returns() {
        let cloud = PointCloud::unorganised(vec![
            Point::at(f32::NAN, 1.0, 0.0),
            Point::at(0.0, 0.0, 0.0),
            Point::at(5.0, 0.0, -1.73),
        ]);
        let labels = classify(&cloud, &crate::configured().ground);
        assert_eq!(
            labels,
            vec![PointClass::NoReturn, PointClass::NoReturn, PointClass::Ground]
        );
    }
}
