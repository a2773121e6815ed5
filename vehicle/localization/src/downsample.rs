//! Voxel-grid downsampling of a scan before matching: one point, the
//! centroid, per occupied cube of `leaf_m`.
use nalgebra::Vector3;

/// The centroids of the occupied `leaf_m` cubes, in cell order
/// (deterministic). Non-finite points are skipped.
pub fn voxel_downsample(points: &[Vector3<f64>], leaf_m: f64) -> Vec<Vector3<f64>> {
    let mut keyed: Vec<([i64; 3], usize)> = points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
        .map(|(i, p)| ([0, 1, 2].map(|k| (p[k] / leaf_m).floor() as i64), i))
        .collect();
    keyed.sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let key = keyed[i].0;
        let mut sum = Vector3::zeros();
        let mut n = 0.0;
        while i < keyed.len() && keyed[i].0 == key {
            sum += points[keyed[i].1];
            n += 1.0;
            i += 1;
        }
        out.push(sum / n);
    }
    out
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
