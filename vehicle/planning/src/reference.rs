//! The reference the planners follow: the route's centreline and the road
//! corridor around it, as lateral bounds sampled along the path.
use tandem_common::geometry::{Polyline, Vec2};
use tandem_common::lanelet2::RoadBoundaries;

/// Reference path with its road corridor.
#[derive(Debug, Clone)]
pub struct Reference {
    /// Centreline of the ego lane along the route, to the goal.
    pub path: Polyline,
    /// Bound samples every `spacing_m` from s = 0: (right, left) lateral
    /// offsets of the road edges, metres, positive left.
    bounds: Vec<(f64, f64)>,
    spacing_m: f64,
}

impl Reference {
    /// Corridor between the road `boundaries`, sampled every `spacing_m`.
    pub fn new(path: Polyline, boundaries: &RoadBoundaries, spacing_m: f64) -> Self {
        let spacing_m = spacing_m.max(0.1);
        let n = (path.length() / spacing_m).ceil() as usize + 1;
        let (mut hl, mut hr) = (None, None);
        let bounds = (0..n)
            .map(|i| {
                let s = (i as f64 * spacing_m).min(path.length());
                let c = path.point_at(s);
                let l = boundaries.left.project(c, hl.map(|h| (h, 30.0)));
                let r = boundaries.right.project(c, hr.map(|h| (h, 30.0)));
                hl = Some(l.s);
                hr = Some(r.s);
                let lat = |p: Vec2| path.project(p, Some((s, 5.0))).lateral;
                (lat(r.point), lat(l.point))
            })
            .collect();
        Self {
            path,
            bounds,
            spacing_m,
        }
    }

    /// A straight corridor of constant bounds (tests and synthetic cases).
    pub fn with_constant_bounds(path: Polyline, right_m: f64, left_m: f64) -> Self {
        Self {
            path,
            bounds: vec![(right_m, left_m)],
            spacing_m: f64::INFINITY,
        }
    }

    /// (right, left) road-edge offsets at arc length `s`, metres, positive
    /// left; linear between samples, clamped at the ends.
    pub fn bounds_at(&self, s: f64) -> (f64, f64) {
        if self.bounds.len() == 1 || !self.spacing_m.is_finite() {
            return self.bounds[0];
        }
        let x = (s / self.spacing_m).clamp(0.0, (self.bounds.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.bounds.len() - 2);
        let t = x - i as f64;
        let (a, b) = (self.bounds[i], self.bounds[i + 1]);
        (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_of_a_straight_road() {
        let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(50.0, 0.0)]).unwrap();
        let b = RoadBoundaries {
            left: Polyline::new(vec![Vec2::new(-5.0, 5.25), Vec2::new(60.0, 5.25)]).unwrap(),
            right: Polyline::new(vec![Vec2::new(-5.0, -1.75), Vec2::new(60.0, -1.75)]).unwrap(),
        };
        let r = Reference::new(path, &b, 1.0);
        for s in [0.0, 12.3, 49.9, 80.0] {
            let (lo, hi) = r.bounds_at(s);
            assert!((lo + 1.75).abs() < 1e-9 && (hi - 5.25).abs() < 1e-9, "{s}: {lo} {hi}");
        }
    }
}
