//! Voxel-grid downsampling of a scan before matching: one point, the
//! centroid, per occupied cube of `leaf_m`.
use nalgebra::Vector3;
use rustc_hash::FxHashMap;

/// The centroids of the occupied `leaf_m` cubes, in cell order
/// (deterministic). Non-finite points are skipped.
pub fn voxel_downsample(points: &[Vector3<f64>], leaf_m: f64) -> Vec<Vector3<f64>> {
    // Sums per cell in a hash map, then only the occupied cells sorted: a
    // dense scan has ten times more points than cells.
    let mut cells: FxHashMap<[i64; 3], (Vector3<f64>, u32)> = FxHashMap::default();
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        let key = [0, 1, 2].map(|k| (p[k] / leaf_m).floor() as i64);
        let e = cells.entry(key).or_insert((Vector3::zeros(), 0));
        e.0 += p;
        e.1 += 1;
    }
    let mut occupied: Vec<_> = cells.into_iter().collect();
    occupied.sort_unstable_by_key(|(k, _)| *k);
    occupied.into_iter().map(|(_, (sum, n))| sum / n as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_centroid_per_cell_and_nan_skipped() {
        let pts = [
            Vector3::new(0.1, 0.1, 0.1),
            Vector3::new(0.3, 0.1, 0.1),
            Vector3::new(1.5, 0.0, 0.0),
            Vector3::new(f64::NAN, 0.0, 0.0),
        ];
        let out = voxel_downsample(&pts, 1.0);
        assert_eq!(out, vec![Vector3::new(0.2, 0.1, 0.1), Vector3::new(1.5, 0.0, 0.0)]);
    }
}
