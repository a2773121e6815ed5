//! The NDT map: the map cloud cut into cubic voxels, each holding the mean
//! and the (regularised) covariance of its points, and a lookup of the
//! voxels whose mean lies within one resolution of a point.
//!
//! Voxels follow PCL's `VoxelGridCovariance`: a voxel needs
//! `min_points_per_voxel` points; its covariance is the sample covariance
//! (divided by n − 1); eigenvalues below `min_eigenvalue_ratio` × the
//! largest are raised to it, so a flat wall or the road still has an
//! invertible covariance; a voxel whose covariance is not positive is
//! dropped.
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rustc_hash::FxHashMap;
use serde::Deserialize;

/// `[localization.map]`: how the map cloud becomes voxels.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapParams {
    /// Voxel edge, m (Autoware's `resolution`: 2.0).
    pub resolution_m: f64,
    /// Points a voxel needs to hold a distribution (PCL: 6).
    pub min_points_per_voxel: usize,
    /// Smallest eigenvalue of a voxel's covariance as a share of its largest
    /// (PCL: 0.01).
    pub min_eigenvalue_ratio: f64,
}

/// One voxel's normal distribution.
#[derive(Debug, Clone, PartialEq)]
pub struct Voxel {
    /// Mean of the voxel's points, m (map frame).
    pub mean: Vector3<f64>,
    /// Regularised covariance, m².
    pub covariance: Matrix3<f64>,
    /// Its inverse, 1/m².
    pub inverse_covariance: Matrix3<f64>,
    /// How many map points it holds.
    pub points: usize,
}

/// Why a map could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapError {
    /// A parameter is outside its range.
    #[error("[localization.map] {field} = {value} is out of range ({expected})")]
    BadParameter {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// No voxel has enough finite points.
    #[error("the map has no voxel with {min} or more finite points ({points} points)")]
    NoVoxels {
        /// Finite points given.
        points: usize,
        /// `min_points_per_voxel`.
        min: usize,
    },
}

/// The voxelised map.
#[derive(Debug, Clone)]
pub struct NdtMap {
    params: MapParams,
    voxels: Vec<Voxel>,
    /// For each cell next to (or holding) a voxel: the voxels in its 27-cell
    /// neighbourhood, a range into `candidates`.
    neighbourhoods: FxHashMap<[i32; 3], (u32, u32)>,
    candidates: Vec<u32>,
    min: Vector3<f64>,
    max: Vector3<f64>,
}

fn cell_of(p: &Vector3<f64>, resolution: f64) -> [i32; 3] {
    [0, 1, 2].map(|k| (p[k] / resolution).floor() as i32)
}

impl NdtMap {
    /// Voxelises `points` (map frame, m); non-finite points are skipped.
    pub fn build(points: &[Vector3<f64>], params: MapParams) -> Result<Self, MapError> {
        check(params)?;
        let res = params.resolution_m;
        let mut cells: FxHashMap<[i32; 3], (usize, Vector3<f64>, Matrix3<f64>)> = FxHashMap::default();
        let mut finite = 0;
        for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
            finite += 1;
            let e = cells
                .entry(cell_of(p, res))
                .or_insert((0, Vector3::zeros(), Matrix3::zeros()));
            e.0 += 1;
            e.1 += p;
            e.2 += p * p.transpose();
        }
        // Sorted cells: the voxel order, and so every sum over voxels, does
        // not depend on the hash map's.
        let mut keys: Vec<_> = cells.keys().copied().collect();
        keys.sort_unstable();
        let mut voxels = Vec::new();
        for key in keys {
            let (n, sum, sum_sq) = cells[&key];
            if n < params.min_points_per_voxel {
                continue;
            }
            if let Some(v) = distribution(n, sum, sum_sq, params.min_eigenvalue_ratio) {
                voxels.push(v);
            }
        }
        if voxels.is_empty() {
            return Err(MapError::NoVoxels {
                points: finite,
                min: params.min_points_per_voxel,
            });
        }
        let (neighbourhoods, candidates) = neighbourhoods(&voxels, res);
        let mut min = Vector3::repeat(f64::INFINITY);
        let mut max = Vector3::repeat(f64::NEG_INFINITY);
        for v in &voxels {
            min = min.inf(&v.mean);
            max = max.sup(&v.mean);
        }
        Ok(Self {
            params,
            voxels,
            neighbourhoods,
            candidates,
            min,
            max,
        })
    }

    /// The parameters it was built with.
    pub fn params(&self) -> &MapParams {
        &self.params
    }

    /// The voxels, in cell order.
    pub fn voxels(&self) -> &[Voxel] {
        &self.voxels
    }

    /// The bounds of the voxel means, m.
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.min, self.max)
    }

    /// Calls `f` with every voxel whose mean lies within one resolution of
    /// `p` (PCL's `radiusSearch` over the voxel means, exactly: a mean that
    /// close lies in one of the 27 cells around `p`'s).
    #[inline]
    pub fn for_each_near(&self, p: &Vector3<f64>, mut f: impl FnMut(&Voxel)) {
        let res = self.params.resolution_m;
        let Some(&(start, end)) = self.neighbourhoods.get(&cell_of(p, res)) else {
            return;
        };
        let r2 = res * res;
        for &i in &self.candidates[start as usize..end as usize] {
            let v = &self.voxels[i as usize];
            if (v.mean - p).norm_squared() <= r2 {
                f(v);
            }
        }
    }

    /// Heap bytes held by the map (voxels and lookup).
    pub fn memory_bytes(&self) -> usize {
        self.voxels.capacity() * std::mem::size_of::<Voxel>()
            + self.candidates.capacity() * 4
            + self.neighbourhoods.capacity() * (std::mem::size_of::<([i32; 3], (u32, u32))>() + 1)
    }
}

fn check(p: MapParams) -> Result<(), MapError> {
    let bad = |field, value, expected| Err(MapError::BadParameter { field, value, expected });
    if !(p.resolution_m.is_finite() && p.resolution_m > 0.0) {
        return bad("resolution_m", p.resolution_m, "> 0");
    }
    if p.min_points_per_voxel < 3 {
        return bad("min_points_per_voxel", p.min_points_per_voxel as f64, ">= 3");
    }
    if !(p.min_eigenvalue_ratio > 0.0 && p.min_eigenvalue_ratio <= 1.0) {
        return bad("min_eigenvalue_ratio", p.min_eigenvalue_ratio, "in (0, 1]");
    }
    Ok(())
}

/// A voxel's distribution from its sums, or `None` when its covariance is
/// not positive (all points on one spot) or not invertible.
fn distribution(n: usize, sum: Vector3<f64>, sum_sq: Matrix3<f64>, ratio: f64) -> Option<Voxel> {
    let nf = n as f64;
    let mean = sum / nf;
    let cov = (sum_sq - sum * mean.transpose()) / (nf - 1.0);
    let eig = SymmetricEigen::new(cov);
    let largest = eig.eigenvalues.max();
    if largest <= 0.0 || eig.eigenvalues.min() < -1e-12 * largest.max(1.0) {
        return None;
    }
    let floor = ratio * largest;
    let values = eig.eigenvalues.map(|l| l.max(floor));
    let v = eig.eigenvectors;
    let covariance = v * Matrix3::from_diagonal(&values) * v.transpose();
    let inverse_covariance = v * Matrix3::from_diagonal(&values.map(|l| 1.0 / l)) * v.transpose();
    inverse_covariance.iter().all(|x| x.is_finite()).then_some(Voxel {
        mean,
        covariance,
        inverse_covariance,
        points: n,
    })
}

type Neighbourhoods = (FxHashMap<[i32; 3], (u32, u32)>, Vec<u32>);

/// For every cell within one cell of a voxel's mean: the voxels that can
/// lie within one resolution of a point in it.
fn neighbourhoods(voxels: &[Voxel], res: f64) -> Neighbourhoods {
    // A mean within `res` of a point lies in a cell at most one away from
    // the point's cell in each axis.
    let mut lists: FxHashMap<[i32; 3], Vec<u32>> = FxHashMap::default();
    for (i, v) in voxels.iter().enumerate() {
        let c = cell_of(&v.mean, res);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    lists
                        .entry([c[0] + dx, c[1] + dy, c[2] + dz])
                        .or_default()
                        .push(i as u32);
                }
            }
        }
    }
    let mut keys: Vec<_> = lists.keys().copied().collect();
    keys.sort_unstable();
    let mut index = FxHashMap::default();
    index.reserve(keys.len());
    let mut candidates = Vec::new();
    for k in keys {
        let start = candidates.len() as u32;
        candidates.extend_from_slice(&lists[&k]);
        index.insert(k, (start, candidates.len() as u32));
    }
    (index, candidates)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn params() -> MapParams {
        crate::configured().map
    }

    #[test]
    fn voxel_statistics_match_a_brute_force_computation() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let points: Vec<Vector3<f64>> = (0..5000)
            .map(|_| {
                Vector3::new(
                    rng.gen_range(-9.0..9.0),
                    rng.gen_range(-9.0..9.0),
                    rng.gen_range(0.0..3.0),
                )
            })
            .collect();
        let p = params();
        let map = NdtMap::build(&points, p).unwrap();
        assert!(map.voxels().len() > 50);
        for v in map.voxels() {
            let cell = cell_of(&v.mean, p.resolution_m);
            let inside: Vec<_> = points.iter().filter(|q| cell_of(q, p.resolution_m) == cell).collect();
            assert_eq!(inside.len(), v.points);
            let n = inside.len() as f64;
            let mean = inside.iter().fold(Vector3::zeros(), |a, q| a + *q) / n;
            let cov = inside
                .iter()
                .fold(Matrix3::zeros(), |a, q| a + (*q - mean) * (*q - mean).transpose())
                / (n - 1.0);
            assert!((mean - v.mean).norm() < 1e-9);
            // Uniform points in a cube: well conditioned, so no regularisation.
            assert!((cov - v.covariance).norm() < 1e-9, "{cov} vs {}", v.covariance);
            assert!((v.covariance * v.inverse_covariance - Matrix3::identity()).norm() < 1e-9);
        }
    }

    #[test]
    fn a_flat_voxel_is_regularised_and_a_single_spot_dropped() {
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Vector3::new(0.1 + 0.15 * i as f64, 0.1 + 0.15 * j as f64, 0.5));
            }
        }
        // Another cell: ten copies of one point.
        pts.extend(std::iter::repeat_n(Vector3::new(5.0, 5.0, 0.5), 10));
        let map = NdtMap::build(&pts, params()).unwrap();
        assert_eq!(map.voxels().len(), 1);
        let v = &map.voxels()[0];
        let eig = SymmetricEigen::new(v.covariance).eigenvalues;
        assert!((eig.min() / eig.max() - params().min_eigenvalue_ratio).abs() < 1e-9);
    }

    #[test]
    fn the_neighbour_lookup_is_a_radius_search() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let points: Vec<Vector3<f64>> = (0..3000)
            .map(|_| {
                Vector3::new(
                    rng.gen_range(-6.0..6.0),
                    rng.gen_range(-6.0..6.0),
                    rng.gen_range(-1.0..1.0),
                )
            })
            .collect();
        let map = NdtMap::build(&points, params()).unwrap();
        let r = map.params().resolution_m;
        for _ in 0..500 {
            let q = Vector3::new(
                rng.gen_range(-8.0..8.0),
                rng.gen_range(-8.0..8.0),
                rng.gen_range(-3.0..3.0),
            );
            let mut found = Vec::new();
            map.for_each_near(&q, |v| found.push(v.mean));
            let brute: Vec<_> = map
                .voxels()
                .iter()
                .filter(|v| (v.mean - q).norm() <= r)
                .map(|v| v.mean)
                .collect();
            assert_eq!(found, brute);
        }
    }

    #[test]
    fn bad_parameters_and_empty_maps_are_errors() {
        let mut p = params();
        p.resolution_m = 0.0;
        assert!(matches!(
            NdtMap::build(&[Vector3::zeros()], p),
            Err(MapError::BadParameter {
                field: "resolution_m",
                ..
            })
        ));
        let nan = vec![Vector3::repeat(f64::NAN); 100];
        assert!(matches!(
            NdtMap::build(&nan, params()),
            Err(MapError::NoVoxels { points: 0, .. })
        ));
        assert!(matches!(NdtMap::build(&[], params()), Err(MapError::NoVoxels { .. })));
    }
}
