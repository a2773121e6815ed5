//! Plane geometry: points, poses, angle wrapping and arc-length polylines.

/// A point or vector in the map's local metric frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec2 {
    /// x in metres.
    pub x: f64,
    /// y in metres.
    pub y: f64,
}

impl Vec2 {
    /// New point.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// Difference `self - o`.
    pub fn minus(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
    /// Sum `self + o`.
    pub fn plus(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
    /// Scaled by `k`.
    pub fn scale(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
    /// Dot product.
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z of the cross product.
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Euclidean norm.
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }
    /// Distance to `o`.
    pub fn dist(self, o: Vec2) -> f64 {
        self.minus(o).norm()
    }
}

/// Position and heading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// Position in metres.
    pub p: Vec2,
    /// Heading in radians, counter-clockwise from +x.
    pub yaw: f64,
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// Projection of a point onto a [`Polyline`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Arc length of the closest point, metres.
    pub s: f64,
    /// Signed lateral offset, metres, positive left of the direction of travel.
    pub lateral: f64,
    /// Closest point on the polyline.
    pub point: Vec2,
    /// Heading of the polyline there, radians.
    pub heading: f64,
}

/// A polyline with cumulative arc length, the form of every reference path.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    points: Vec<Vec2>,
    s: Vec<f64>,
}

/// A polyline needs at least two distinct points.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("a polyline needs at least two distinct points")]
pub struct DegeneratePolyline;

impl Polyline {
    /// Builds a polyline, dropping consecutive duplicate points.
    pub fn new(points: Vec<Vec2>) -> Result<Self, DegeneratePolyline> {
        let mut pts: Vec<Vec2> = Vec::with_capacity(points.len());
        for p in points {
            if !(p.x.is_finite() && p.y.is_finite()) {
                continue;
            }
            if pts.last().is_none_or(|l| l.dist(p) > 1e-6) {
                pts.push(p);
            }
        }
        if pts.len() < 2 {
            return Err(DegeneratePolyline);
        }
        let mut s = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        s.push(0.0);
        for w in pts.windows(2) {
            acc += w[0].dist(w[1]);
            s.push(acc);
        }
        Ok(Self { points: pts, s })
    }

    /// The vertices.
    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    /// Total length in metres.
    pub fn length(&self) -> f64 {
        *self.s.last().expect("at least two points")
    }

    fn segment_at(&self, s: f64) -> usize {
        match self.s.binary_search_by(|v| v.total_cmp(&s)) {
            Ok(i) => i.min(self.points.len() - 2),
            Err(i) => i.saturating_sub(1).min(self.points.len() - 2),
        }
    }

    /// Point at arc length `s` (clamped to the ends).
    pub fn point_at(&self, s: f64) -> Vec2 {
        let s = s.clamp(0.0, self.length());
        let i = self.segment_at(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let seg = self.s[i + 1] - self.s[i];
        let t = if seg > 0.0 { (s - self.s[i]) / seg } else { 0.0 };
        a.plus(b.minus(a).scale(t))
    }

    /// The polyline from its start to arc length `s_end` (the whole line if
    /// `s_end` is beyond its end; at least its first segment).
    pub fn truncated(&self, s_end: f64) -> Polyline {
        if s_end >= self.length() {
            return self.clone();
        }
        let i = self.segment_at(s_end.max(1e-6));
        let mut pts = self.points[..=i].to_vec();
        pts.push(self.point_at(s_end.max(1e-6)));
        Polyline::new(pts).unwrap_or_else(|_| self.clone())
    }

    /// The point at arc length `s` offset `lateral` metres to the left of the
    /// direction of travel (a Frenet coordinate pair to x/y).
    pub fn frenet_to_xy(&self, s: f64, lateral: f64) -> Vec2 {
        let h = self.heading_at(s);
        self.point_at(s).plus(Vec2::new(-h.sin(), h.cos()).scale(lateral))
    }

    /// Heading at arc length `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        let i = self.segment_at(s.clamp(0.0, self.length()));
        let d = self.points[i + 1].minus(self.points[i]);
        d.y.atan2(d.x)
    }

    /// Closest point to `p`. With `hint` (a previous `s`) and `window` metres,
    /// only segments within `hint ± window` are searched, which keeps the
    /// projection on the right branch of paths that come close to themselves.
    pub fn project(&self, p: Vec2, hint: Option<(f64, f64)>) -> Projection {
        let (lo, hi) = match hint {
            Some((s, w)) => (s - w, s + w),
            None => (f64::NEG_INFINITY, f64::INFINITY),
        };
        let mut best: Option<(f64, Projection)> = None;
        for i in 0..self.points.len() - 1 {
            if self.s[i + 1] < lo || self.s[i] > hi {
                continue;
            }
            let (a, b) = (self.points[i], self.points[i + 1]);
            let d = b.minus(a);
            let len2 = d.dot(d);
            let t = if len2 > 0.0 {
                (p.minus(a).dot(d) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = a.plus(d.scale(t));
            let dist = p.dist(q);
            if best.as_ref().is_none_or(|(bd, _)| dist < *bd) {
                let lateral = d.cross(p.minus(a)).signum() * dist;
                best = Some((
                    dist,
                    Projection {
                        s: self.s[i] + t * len2.sqrt(),
                        lateral,
                        point: q,
                        heading: d.y.atan2(d.x),
                    },
                ));
            }
        }
        match best {
            Some((_, pr)) => pr,
            None => self.project(p, None),
        }
    }

    /// Resamples at `n >= 2` points equally spaced in arc length.
    pub fn resample(&self, n: usize) -> Vec<Vec2> {
        let n = n.max(2);
        (0..n)
            .map(|i| self.point_at(self.length() * i as f64 / (n - 1) as f64))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_angles() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }

    #[test]
    fn polyline_length_point_and_projection() {
        let pl = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(10.0, 0.0), Vec2::new(10.0, 10.0)]).unwrap();
        assert!((pl.length() - 20.0).abs() < 1e-12);
        assert_eq!(pl.point_at(15.0), Vec2::new(10.0, 5.0));
        let pr = pl.project(Vec2::new(5.0, 1.0), None);
        assert!((pr.s - 5.0).abs() < 1e-12 && (pr.lateral - 1.0).abs() < 1e-12);
        let pr = pl.project(Vec2::new(11.0, 5.0), None);
        assert!((pr.s - 15.0).abs() < 1e-12 && (pr.lateral + 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_polyline_is_an_error() {
        assert!(Polyline::new(vec![Vec2::new(1.0, 1.0), Vec2::new(1.0, 1.0)]).is_err());
    }
}
