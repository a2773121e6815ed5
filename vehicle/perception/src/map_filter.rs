//! The compare-map filter (Autoware's `compare_map_segmentation`, its
//! voxel-based form): obstacle returns that lie on the static point-cloud
//! map (facades, poles, trees, parked cars the mapping run saw) are
//! relabelled [`PointClass::Static`], so that only what the map does not
//! hold is clustered and tracked.
//!
//! The map's points are binned into cubes of edge `distance_m`; a return
//! is static when its own cube or one of the 26 around it holds a map
//! point, that is, when a map point lies within `distance_m` of it along
//! every axis (up to 2 × `distance_m` away at the cube corners, as in
//! Autoware). The return must be in the map frame: the caller moves it
//! there with the ego estimate, so a localization error larger than
//! `distance_m` leaves structure in the scan.
//!
//! Limits: whatever stands within `distance_m` of mapped structure loses
//! those returns (a walker touching a pole keeps the rest of the body); a
//! parked car that has left since the mapping run leaves nothing to
//! filter, one parked since is an obstacle, as it should be.
use crate::ground::PointClass;
use rustc_hash::FxHashSet;

/// `[perception.map_filter]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MapFilterParams {
    /// Returns this close to a map point along every axis are the map's, m
    /// (Autoware's distance_threshold: 0.5).
    pub distance_m: f64,
}

/// The static map as occupied cubes.
#[derive(Debug, Clone, Default)]
pub struct StaticMap {
    cell_m: f64,
    cells: FxHashSet<[i32; 3]>,
}

impl StaticMap {
    /// The map of `points` (map frame, m) for the filter of `params`; a
    /// non-positive or non-finite distance gives an empty map (nothing is
    /// filtered), as do non-finite points.
    pub fn new(points: impl IntoIterator<Item = [f64; 3]>, params: MapFilterParams) -> Self {
        let cell_m = params.distance_m;
        let mut cells = FxHashSet::default();
        if cell_m.is_finite() && cell_m > 0.0 {
            for p in points {
                if let Some(k) = key(p, cell_m) {
                    cells.insert(k);
                }
            }
        }
        Self { cell_m, cells }
    }

    /// Occupied cubes.
    pub fn cells(&self) -> usize {
        self.cells.len()
    }

    /// Whether `p` (map frame) lies on the map.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let Some(k) = key(p, self.cell_m) else { return false };
        if self.cells.contains(&k) {
            return true;
        }
        (-1..=1).any(|dx| (-1..=1).any(|dy| (-1..=1).any(|dz| self.cells.contains(&[k[0] + dx, k[1] + dy, k[2] + dz]))))
    }

    /// Relabels as [`PointClass::Static`] the obstacle returns of `points`
    /// (map frame, the same order as `labels`) that lie on the map; returns
    /// how many.
    pub fn filter(&self, points: impl IntoIterator<Item = [f64; 3]>, labels: &mut [PointClass]) -> usize {
        let mut n = 0;
        for (p, l) in points.into_iter().zip(labels.iter_mut()) {
            if *l == PointClass::Obstacle && self.contains(p) {
                *l = PointClass::Static;
                n += 1;
            }
        }
        n
    }
}

fn key(p: [f64; 3], cell_m: f64) -> Option<[i32; 3]> {
    let k = p.map(|v| (v / cell_m).floor());
    k.iter()
        .all(|v| v.is_finite() && v.abs() < i32::MAX as f64)
        .then(|| k.map(|v| v as i32))
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: MapFilterParams = MapFilterParams { distance_m: 0.3 };

    /// A wall of map points at x = 10; returns on the wall are static,
    /// a walker 1 m in front of it is not, one 0.2 m off it is.
    #[test]
    fn returns_on_the_map_are_static_and_the_rest_stay() {
        let wall = (0..50).flat_map(|i| (0..20).map(move |j| [10.0, -5.0 + 0.2 * i as f64, 0.2 * j as f64]));
        let map = StaticMap::new(wall, P);
        assert!(map.cells() > 100);
        let scan = [
            [10.05, 0.33, 1.0],
            [9.0, 0.0, 1.0],
            [9.8, 1.0, 1.5],
            [9.0, 0.0, 0.0],
            [f64::NAN, 0.0, 1.0],
        ];
        let mut labels = [
            PointClass::Obstacle,
            PointClass::Obstacle,
            PointClass::Obstacle,
            PointClass::Ground,
            PointClass::Obstacle,
        ];
        assert_eq!(map.filter(scan, &mut labels), 2);
        assert_eq!(
            labels,
            [
                PointClass::Static,
                PointClass::Obstacle,
                PointClass::Static,
                PointClass::Ground,
                PointClass::Obstacle
            ]
        );
    }

    /// Against a brute-force check: static exactly when a map point lies
    /// within one cube along every axis of the return's cube.
    #[test]
    fn agrees_with_brute_force() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let map_points: Vec<[f64; 3]> = (0..300)
            .map(|_| {
                [
                    rng.gen_range(-5.0..5.0),
                    rng.gen_range(-5.0..5.0),
                    rng.gen_range(0.0..3.0),
                ]
            })
            .collect();
        let map = StaticMap::new(map_points.iter().copied(), P);
        let cube = |p: [f64; 3]| p.map(|v| (v / P.distance_m).floor() as i64);
        for _ in 0..2000 {
            let q = [
                rng.gen_range(-6.0..6.0),
                rng.gen_range(-6.0..6.0),
                rng.gen_range(-0.5..3.5),
            ];
            let kq = cube(q);
            let brute = map_points.iter().any(|m| {
                let km = cube(*m);
                (0..3).all(|i| (km[i] - kq[i]).abs() <= 1)
            });
            assert_eq!(map.contains(q), brute, "{q:?}");
        }
    }

    #[test]
    fn an_empty_or_degenerate_map_filters_nothing() {
        let mut labels = [PointClass::Obstacle];
        assert_eq!(StaticMap::default().filter([[0.0; 3]], &mut labels), 0);
        let none = StaticMap::new([[0.0; 3]], MapFilterParams { distance_m: 0.0 });
        assert_eq!(none.filter([[0.0; 3]], &mut labels), 0);
        assert_eq!(labels, [PointClass::Obstacle]);
    }
}
