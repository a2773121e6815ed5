//! The obstacle returns of a scan thinned for a bird's-eye view: one return
//! per `cell_m` square cell of the ground plane (the first in cloud order),
//! at most `max_points` (the nearest cells to the sensor first), so a
//! teleoperator sees walls, kerbs and bodies at a bounded message size.
//! Deterministic; positions in the sensor frame.
use crate::PointClass;
use std::collections::BTreeMap;
use tandem_pointcloud::PointCloud;

/// `[perception.bev]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct BevParams {
    /// Cell edge, metres (0.2).
    pub cell_m: f32,
    /// Most points kept, nearest cells first (2000).
    pub max_points: usize,
}

/// The obstacle returns of `cloud` (`labels` from the ground filter, those
/// on the static map included), one per occupied cell, nearest first, at
/// most `p.max_points`: (x, y) in the sensor frame, metres.
pub fn thin(cloud: &PointCloud, labels: &[PointClass], p: &BevParams) -> Vec<[f32; 2]> {
    thin_labelled(cloud, labels, p).into_iter().map(|(q, _)| q).collect()
}

/// [`thin`], each point with whether it lies on the static map (its cell's
/// first return is [`PointClass::Static`]).
pub fn thin_labelled(cloud: &PointCloud, labels: &[PointClass], p: &BevParams) -> Vec<([f32; 2], bool)> {
    let cell = p.cell_m.max(0.01);
    let mut first: BTreeMap<(i32, i32), ([f32; 2], bool)> = BTreeMap::new();
    for (pt, l) in cloud.points.iter().zip(labels) {
        // Structure on the map stays in the view: the operator sees the street.
        if matches!(l, PointClass::Obstacle | PointClass::Static) {
            let key = ((pt.x / cell).floor() as i32, (pt.y / cell).floor() as i32);
            first.entry(key).or_insert(([pt.x, pt.y], *l == PointClass::Static));
        }
    }
    let mut out: Vec<([f32; 2], bool)> = first.into_values().collect();
    // Stable: equal ranges keep key order.
    out.sort_by(|(a, _), (b, _)| a[0].hypot(a[1]).total_cmp(&b[0].hypot(b[1])));
    out.truncate(p.max_points);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_pointcloud::Point;

    #[test]
    fn one_return_per_cell_nearest_first_within_the_cap() {
        // A wall 10 m ahead sampled every 5 cm, a far post, ground between.
        let mut pts: Vec<Point> = (0..40).map(|i| Point::at(10.0, -1.0 + 0.05 * i as f32, 0.0)).collect();
        pts.push(Point::at(30.0, 0.0, 0.5));
        pts.push(Point::at(5.0, 0.0, -1.7));
        let mut labels = vec![PointClass::Obstacle; pts.len()];
        labels[41] = PointClass::Ground;
        let cloud = PointCloud::unorganised(pts);
        let p = BevParams {
            cell_m: 0.2,
            max_points: 100,
        };
        let got = thin(&cloud, &labels, &p);
        // 2 m of wall in 0.2 m cells: 10 cells, plus the post; no ground.
        assert_eq!(got.len(), 11, "{got:?}");
        assert_eq!(got[10], [30.0, 0.0], "the far post is last");
        assert!(got.iter().all(|q| q[0] != 5.0), "ground is not drawn");
        let capped = thin(&cloud, &labels, &BevParams { max_points: 3, ..p });
        assert_eq!(capped.len(), 3);
        assert!(capped.iter().all(|q| q[0] == 10.0), "the nearest cells are kept");
        assert_eq!(thin(&cloud, &labels, &p), got, "deterministic");
    }
}
