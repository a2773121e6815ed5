//! LiDAR perception: the single-scan stages of the paper's pipeline (de
//! Groot et al., Sec. "Perception", after Autoware) — ground removal,
//! Euclidean clustering, shape estimation — then the merge of the
//! detector's boxes with the clusters, and the tracker. Pure, deterministic, I/O-free;
//! nothing here knows the simulator. Design note: `README.md`.
pub mod bev;
pub mod cluster;
pub mod deskew;
pub mod detector;
pub mod eval;
pub mod ground;
pub mod map_filter;
pub mod merge;
pub mod mot;
pub mod shape;
pub mod track;

pub use bev::BevParams;
pub use cluster::ClusterParams;
pub use detector::{DetectorError, ObjectDetector};
pub use ground::{GroundParams, PointClass};
pub use map_filter::{MapFilterParams, StaticMap};
pub use merge::{merge, min_cost_matching, MergeParams, Merged, Source};
pub use shape::{Rect, ShapeParams, Shaped, SizeClass};
use tandem_pointcloud::PointCloud;
pub use track::{Measurement, Track, Tracker, TrackerParams};

/// `[perception]`: the parameters of every stage.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionParams {
    /// Ground removal.
    pub ground: GroundParams,
    /// Clustering.
    pub cluster: ClusterParams,
    /// Shape estimation.
    pub shape: ShapeParams,
    /// Merge of the detector's boxes with the clusters.
    pub merge: MergeParams,
    /// Multi-object tracking.
    pub tracking: TrackerParams,
    /// The thinned obstacle returns for the tower's bird's-eye view.
    pub bev: BevParams,
    /// The compare-map filter (with a map).
    pub map_filter: MapFilterParams,
}

/// Why a scan could not be perceived.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PerceptionError {
    /// The cloud holds no returns (empty, or only NaN / origin points).
    #[error("the cloud has no returns ({points} points, none finite and off the origin)")]
    NoReturns {
        /// Points in the cloud.
        points: usize,
    },
}

/// What one scan gives.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanObjects {
    /// Class of every input point (same order).
    pub labels: Vec<PointClass>,
    /// The clusters, as indices into the cloud.
    pub clusters: Vec<Vec<usize>>,
    /// Their shapes (same order).
    pub objects: Vec<Shaped>,
}

impl ScanObjects {
    /// Points of `class`.
    pub fn count(&self, class: PointClass) -> usize {
        self.labels.iter().filter(|l| **l == class).count()
    }
}

/// Ground removal, clustering and shapes on one scan.
pub fn perceive_scan(cloud: &PointCloud, p: &PerceptionParams) -> Result<ScanObjects, PerceptionError> {
    if cloud.returns().next().is_none() {
        return Err(PerceptionError::NoReturns { points: cloud.len() });
    }
    let labels = ground::classify(cloud, &p.ground);
    let clusters = cluster::cluster(cloud, &labels, &p.cluster);
    let objects = clusters.iter().map(|c| shape::estimate(cloud, c, &p.shape)).collect();
    Ok(ScanObjects {
        labels,
        clusters,
        objects,
    })
}

/// `[perception]` of `config/vehicle.toml`, where the parameters are
/// defined (tests only).
#[cfg(test)]
pub(crate) fn configured() -> PerceptionParams {
    let text = include_str!("../../../config/vehicle.toml");
    let mut doc: toml::Table = toml::from_str(text).expect("config/vehicle.toml parses");
    doc.remove("perception")
        .expect("a [perception] section")
        .try_into()
        .expect("[perception] fits")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_pointcloud::Point;

    #[test]
    fn empty_and_nan_clouds_are_errors() {
        let p = configured();
        assert_eq!(
            perceive_scan(&PointCloud::default(), &p),
            Err(PerceptionError::NoReturns { points: 0 })
        );
        let nan = PointCloud::unorganised(vec![Point::at(f32::NAN, 0.0, 0.0), Point::at(0.0, f32::INFINITY, 1.0)]);
        assert_eq!(perceive_scan(&nan, &p), Err(PerceptionError::NoReturns { points: 2 }));
    }

    #[test]
    fn nan_points_among_returns_are_ignored() {
        let mut pts: Vec<Point> = (0..40).map(|i| Point::at(6.0, -1.0 + 0.05 * i as f32, -0.5)).collect();
        pts.push(Point::at(f32::NAN, f32::NAN, f32::NAN));
        let out = perceive_scan(&PointCloud::unorganised(pts), &configured()).unwrap();
        assert_eq!(out.labels[40], PointClass::NoReturn);
        assert_eq!(out.clusters.len(), 1);
        assert_eq!(out.clusters[0].len(), 40);
    }

    #[test]
    fn the_same_cloud_gives_the_same_objects() {
        let pts: Vec<Point> = (0..500)
            .map(|i| {
                let f = i as f32;
                Point::at(
                    4.0 + (f * 0.37) % 20.0,
                    -5.0 + (f * 0.61) % 10.0,
                    -1.73 + (f * 0.13) % 1.5,
                )
            })
            .collect();
        let cloud = PointCloud::unorganised(pts);
        let p = configured();
        assert_eq!(perceive_scan(&cloud, &p), perceive_scan(&cloud, &p));
    }
}
