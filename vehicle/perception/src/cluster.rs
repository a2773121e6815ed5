//! Euclidean clustering of the obstacle points, voxel-grid accelerated, as
//! Autoware's `voxel_grid_based_euclidean_cluster`.
//!
//! The obstacle returns are reduced to one centroid per occupied voxel of
//! `voxel_leaf_m` across and unbounded in height (a column, as in Autoware);
//! the centroids are clustered by Euclidean distance
//! (`tolerance_m`, in the ground plane unless `use_height`), neighbours found
//! with an R*-tree (`rstar`); each cluster takes every return of its voxels
//! and is kept with `min_points..=max_points` returns (Autoware's defaults:
//! 0.7 m, 0.3 m, 10, 3000). Deterministic: voxels are visited in key order.
//!
//! Limits: clusters larger than `max_points` (building fronts, long walls)
//! are dropped, as in Autoware; two objects closer than the tolerance merge.
use super::ground::PointClass;
use rstar::primitives::GeomWithData;
use rstar::RTree;
use tandem_pointcloud::PointCloud;

/// `[perception.cluster]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ClusterParams {
    /// Distance within which two voxels join one cluster, metres (0.7).
    pub tolerance_m: f32,
    /// Voxel edge, metres (0.3).
    pub voxel_leaf_m: f32,
    /// Fewest returns of a kept cluster (10).
    pub min_points: usize,
    /// Most returns of a kept cluster (3000).
    pub max_points: usize,
    /// Measure the tolerance in 3-D instead of the ground plane (false).
    pub use_height: bool,
}

/// Indices into `points` of each Euclidean cluster: points joined by chains
/// of neighbours closer than `tolerance` (inclusive), clusters with
/// `min..=max` points, each sorted, ordered by their first index. The same
/// definition as PCL's `EuclideanClusterExtraction`.
pub fn euclidean_clusters<const D: usize>(
    points: &[[f32; D]],
    tolerance: f32,
    min: usize,
    max: usize,
) -> Vec<Vec<usize>>
where
    [f32; D]: rstar::Point<Scalar = f32>,
{
    let tree = RTree::bulk_load(
        points
            .iter()
            .enumerate()
            .map(|(i, p)| GeomWithData::new(*p, i))
            .collect::<Vec<_>>(),
    );
    let r2 = tolerance * tolerance;
    let mut seen = vec![false; points.len()];
    let mut clusters = Vec::new();
    for start in 0..points.len() {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let mut members = vec![start];
        let mut next = 0;
        while next < members.len() {
            let q = points[members[next]];
            next += 1;
            for n in tree.locate_within_distance(q, r2) {
                if !seen[n.data] {
                    seen[n.data] = true;
                    members.push(n.data);
                }
            }
        }
        if (min..=max).contains(&members.len()) {
            members.sort_unstable();
            clusters.push(members);
        }
    }
    clusters
}

/// A voxel's integer key: its column in the ground plane.
type Voxel = (i32, i32);

/// The obstacle returns of `cloud` (`labels` from the ground filter) grouped
/// into clusters: indices into the cloud, each sorted.
pub fn cluster(cloud: &PointCloud, labels: &[PointClass], p: &ClusterParams) -> Vec<Vec<usize>> {
    let leaf = p.voxel_leaf_m.max(1e-3);
    let key = |v: f32| (v / leaf).floor() as i32;
    // (voxel, point) sorted: the voxels in key order, each one's points in
    // index order (a sort, not a map of vectors: this stage runs per scan).
    let mut keyed: Vec<(Voxel, usize)> = cloud
        .points
        .iter()
        .zip(labels)
        .enumerate()
        .filter(|(_, (_, l))| **l == PointClass::Obstacle)
        // A voxel is a whole column, as Autoware's (its voxel grid is 0.3 m
        // across and 100 km high, `use_height` or not): a wall is one voxel
        // per column, not one per 0.3 m of its height.
        .map(|(i, (pt, _))| ((key(pt.x), key(pt.y)), i))
        .collect();
    keyed.sort_unstable();
    let members: Vec<&[(Voxel, usize)]> = keyed.chunk_by(|a, b| a.0 == b.0).collect();
    let centroid = |voxel: &&[(Voxel, usize)]| {
        let n = voxel.len() as f32;
        let s = voxel.iter().fold([0.0_f32; 3], |a, &(_, i)| {
            let q = cloud.points[i];
            [a[0] + q.x, a[1] + q.y, a[2] + q.z]
        });
        [s[0] / n, s[1] / n, s[2] / n]
    };
    // In the ground plane the tree is 2-D: fewer coordinates per test.
    let voxel_clusters = if p.use_height {
        euclidean_clusters(
            &members.iter().map(centroid).collect::<Vec<_>>(),
            p.tolerance_m,
            1,
            usize::MAX,
        )
    } else {
        let flat: Vec<[f32; 2]> = members.iter().map(centroid).map(|c| [c[0], c[1]]).collect();
        euclidean_clusters(&flat, p.tolerance_m, 1, usize::MAX)
    };
    voxel_clusters
        .into_iter()
        .map(|vs| {
            let mut pts: Vec<usize> = vs.iter().flat_map(|&v| members[v].iter().map(|&(_, i)| i)).collect();
            pts.sort_unstable();
            pts
        })
        .filter(|pts| (p.min_points..=p.max_points).contains(&pts.len()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use tandem_pointcloud::Point;

    fn blob(cx: f32, cy: f32, n: usize) -> Vec<Point> {
        (0..n)
            .map(|i| {
                let a = i as f32 * 2.399; // golden angle: an even disc
                let r = 0.2 * ((i as f32 + 0.5) / n as f32).sqrt();
                Point::at(cx + r * a.cos(), cy + r * a.sin(), -0.8 + 0.01 * (i % 100) as f32)
            })
            .collect()
    }

    fn cloud_of(parts: Vec<Vec<Point>>) -> (PointCloud, Vec<PointClass>) {
        let pts: Vec<Point> = parts.into_iter().flatten().collect();
        let labels = vec![PointClass::Obstacle; pts.len()];
        (PointCloud::unorganised(pts), labels)
    }

    #[test]
    fn two_pedestrians_a_third_of_a_metre_apart_are_one_cluster_at_autoware_defaults() {
        // Bodies of 0.4 m: surfaces 0.3 m apart put the nearest column
        // centroids well within the 0.7 m tolerance. Autoware's defaults
        // merge them; a tolerance below the gap separates them; a metre
        // apart they are two at the defaults too.
        let (cloud, labels) = cloud_of(vec![blob(5.0, 0.0, 60), blob(5.0, 0.7, 60)]);
        assert_eq!(cluster(&cloud, &labels, &crate::configured().cluster).len(), 1);
        let (apart, apart_labels) = cloud_of(vec![blob(5.0, 0.0, 60), blob(5.0, 1.4, 60)]);
        assert_eq!(cluster(&apart, &apart_labels, &crate::configured().cluster).len(), 2);
        let tight = ClusterParams {
            tolerance_m: 0.3,
            voxel_leaf_m: 0.1,
            ..crate::configured().cluster
        };
        let split = cluster(&cloud, &labels, &tight);
        assert_eq!(split.len(), 2);
        assert_eq!(split[0], (0..60).collect::<Vec<_>>());
        assert_eq!(split[1], (60..120).collect::<Vec<_>>());
    }

    #[test]
    fn size_limits_and_ground_points_are_respected() {
        let (cloud, mut labels) = cloud_of(vec![blob(5.0, 0.0, 60), blob(10.0, 0.0, 5), blob(15.0, 0.0, 60)]);
        // The third blob is ground.
        for l in &mut labels[65..] {
            *l = PointClass::Ground;
        }
        let c = cluster(&cloud, &labels, &crate::configured().cluster);
        assert_eq!(
            c,
            vec![(0..60).collect::<Vec<_>>()],
            "the 5-point blob is under min_points"
        );
        let small_max = ClusterParams {
            max_points: 50,
            ..crate::configured().cluster
        };
        assert!(cluster(&cloud, &labels, &small_max).is_empty());
    }

    #[test]
    fn plain_euclidean_clusters_match_a_brute_force_flood_fill() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let pts: Vec<[f32; 3]> = (0..150)
                .map(|_| {
                    [
                        rng.gen_range(0.0..10.0),
                        rng.gen_range(0.0..10.0),
                        rng.gen_range(0.0..1.0),
                    ]
                })
                .collect();
            let tol = 0.6;
            let got = euclidean_clusters(&pts, tol, 1, usize::MAX);
            // Brute force: union-find over all pairs.
            let mut parent: Vec<usize> = (0..pts.len()).collect();
            fn find(p: &mut [usize], i: usize) -> usize {
                let mut r = i;
                while p[r] != r {
                    r = p[r];
                }
                p[i] = r;
                r
            }
            for i in 0..pts.len() {
                for j in i + 1..pts.len() {
                    let d2: f32 = (0..3).map(|k| (pts[i][k] - pts[j][k]).powi(2)).sum();
                    if d2 <= tol * tol {
                        let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                        parent[a.max(b)] = a.min(b);
                    }
                }
            }
            let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
            for i in 0..pts.len() {
                let r = find(&mut parent, i);
                groups.entry(r).or_default().push(i);
            }
            let want: Vec<Vec<usize>> = groups.into_values().collect();
            assert_eq!(got, want);
        }
    }
}
