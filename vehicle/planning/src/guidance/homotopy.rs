//! Homotopy classes of trajectories in (x, y, t) by winding angles.
//!
//! An obstacle's predicted motion is a curve in (x, y, t); a trajectory over
//! the same times winds around it by the accumulated angle of the vector
//! from the obstacle to the trajectory. Per obstacle, the class is which side
//! the trajectory passes it on, or that it does not pass it at all within the
//! horizon (|winding| below a threshold), as in T-MPC++ (de Groot et al.,
//! IEEE T-RO 2024, "non-passing" classes).
//!
//! Convention: positive winding is counter-clockwise. Passing an obstacle on
//! its left (the obstacle ends up on the ego's right) turns the vector from
//! the obstacle to the ego clockwise: [`Side::Left`] is a negative winding.
use crate::Prediction;
use tandem_common::geometry::Vec2;

/// How a trajectory passes one obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Ord, PartialOrd)]
pub enum Side {
    /// The ego passes to the left of the obstacle (clockwise winding).
    Left,
    /// The ego passes to the right of the obstacle (counter-clockwise winding).
    Right,
    /// The ego does not pass the obstacle within the horizon: |winding| is
    /// below the pass threshold (behind it, far from it, or following it).
    NotPassed,
}

impl Side {
    /// The side a winding angle (radians, positive counter-clockwise) means.
    pub fn from_winding(winding_rad: f64, pass_threshold_rad: f64) -> Side {
        if winding_rad <= -pass_threshold_rad {
            Side::Left
        } else if winding_rad >= pass_threshold_rad {
            Side::Right
        } else {
            Side::NotPassed
        }
    }

    /// One-character tag: `L`, `R` or `-`.
    pub fn tag(self) -> char {
        match self {
            Side::Left => 'L',
            Side::Right => 'R',
            Side::NotPassed => '-',
        }
    }
}

/// A homotopy class: the side of every obstacle, sorted by obstacle id.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct HomotopyClass {
    /// (obstacle id, side), sorted by id, one entry per obstacle.
    pub sides: Vec<(u32, Side)>,
}

impl HomotopyClass {
    /// Short human string, e.g. `"L3 R5 -7"`; `"free"` without obstacles.
    pub fn label(&self) -> String {
        if self.sides.is_empty() {
            return "free".to_string();
        }
        let parts: Vec<String> = self.sides.iter().map(|(id, s)| format!("{}{id}", s.tag())).collect();
        parts.join(" ")
    }

    /// The side of obstacle `id`; [`Side::NotPassed`] for an obstacle the
    /// class does not mention.
    pub fn side_of(&self, id: u32) -> Side {
        match self.sides.binary_search_by_key(&id, |(i, _)| *i) {
            Ok(i) => self.sides[i].1,
            Err(_) => Side::NotPassed,
        }
    }

    /// True if no obstacle is passed.
    pub fn passes_nothing(&self) -> bool {
        self.sides.iter().all(|(_, s)| *s == Side::NotPassed)
    }

    /// Same topology, treating an obstacle missing from one class as not
    /// passed: an actor that appears or disappears far away does not change
    /// the class. This is the match used to keep class ids across cycles.
    pub fn same_topology(&self, other: &HomotopyClass) -> bool {
        let (mut i, mut j) = (0, 0);
        let (a, b) = (&self.sides, &other.sides);
        while i < a.len() || j < b.len() {
            let (sa, sb) = match (a.get(i), b.get(j)) {
                (Some(x), Some(y)) if x.0 == y.0 => {
                    i += 1;
                    j += 1;
                    (x.1, y.1)
                }
                (Some(x), Some(y)) if x.0 < y.0 => {
                    i += 1;
                    (x.1, Side::NotPassed)
                }
                (Some(x), None) => {
                    i += 1;
                    (x.1, Side::NotPassed)
                }
                (_, Some(y)) => {
                    j += 1;
                    (Side::NotPassed, y.1)
                }
                (None, None) => unreachable!("loop condition"),
            };
            if sa != sb {
                return false;
            }
        }
        true
    }
}

/// Signed angle from `a` to `b`, in (-π, π]; 0 if either is zero.
fn angle_between(a: Vec2, b: Vec2) -> f64 {
    if a.dot(a) == 0.0 || b.dot(b) == 0.0 {
        return 0.0;
    }
    a.cross(b).atan2(a.dot(b))
}

/// Winding angle of `path` around `obstacle`, both sampled at the same times
/// (k = 0..): the sum of the wrapped increments of the angle of
/// `path[k] - obstacle[k]`, radians, positive counter-clockwise. An
/// `obstacle` shorter than `path` holds its last position; an empty one
/// gives 0.
pub fn winding_angle(path: &[Vec2], obstacle: &[Vec2]) -> f64 {
    let Some(&last) = obstacle.last() else {
        return 0.0;
    };
    let rel = |k: usize| path[k].minus(*obstacle.get(k).unwrap_or(&last));
    (1..path.len()).map(|k| angle_between(rel(k - 1), rel(k))).sum()
}

/// Winding angle of a piecewise-linear (x, y, t) path, given as (time,
/// position) vertices with increasing times, around an obstacle whose mean
/// `obstacle[k]` is at time `k * dt_s` and linear in between (held beyond the
/// last sample). Exact: the relative vector is linear between consecutive
/// breakpoints (path vertices and obstacle knots), and a straight piece
/// subtends less than π.
pub fn winding_angle_timed(path: &[(f64, Vec2)], obstacle: &[Vec2], dt_s: f64) -> f64 {
    if obstacle.is_empty() || path.len() < 2 {
        return 0.0;
    }
    let mut total = 0.0;
    for w in path.windows(2) {
        let ((ta, pa), (tb, pb)) = (w[0], w[1]);
        let mut prev = pa.minus(obstacle_at(obstacle, dt_s, ta));
        visit_breakpoints(obstacle, dt_s, ta, tb, |t, o| {
            let u = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
            let r = pa.plus(pb.minus(pa).scale(u)).minus(o);
            total += angle_between(prev, r);
            prev = r;
            true
        });
    }
    total
}

/// Obstacle mean at time `t`: linear between samples `k * dt_s`, clamped to
/// the first and last sample. `mean` must not be empty.
pub(crate) fn obstacle_at(mean: &[Vec2], dt_s: f64, t: f64) -> Vec2 {
    let n = mean.len();
    if n == 1 || dt_s <= 0.0 {
        return mean[0];
    }
    let x = (t / dt_s).clamp(0.0, (n - 1) as f64);
    let i = (x.floor() as usize).min(n - 2);
    let u = x - i as f64;
    mean[i].plus(mean[i + 1].minus(mean[i]).scale(u))
}

/// Visits the breakpoints of (ta, tb] for an obstacle with samples `mean`
/// at `k * dt_s`: each sample time strictly inside, with the sample, then
/// `tb` with the interpolated mean. Stops early, returning false, when `f`
/// does. `mean` must not be empty.
pub(crate) fn visit_breakpoints(
    mean: &[Vec2],
    dt_s: f64,
    ta: f64,
    tb: f64,
    mut f: impl FnMut(f64, Vec2) -> bool,
) -> bool {
    if dt_s > 0.0 && mean.len() > 1 {
        let mut k = (ta / dt_s).floor().max(0.0) as usize + 1;
        while k < mean.len() {
            let t = k as f64 * dt_s;
            if t >= tb {
                break;
            }
            if t > ta && !f(t, mean[k]) {
                return false;
            }
            k += 1;
        }
    }
    f(tb, obstacle_at(mean, dt_s, tb))
}

/// The homotopy class of `path` (sampled at k = 0..=N, the times of the
/// obstacle means) among `obstacles`.
pub fn classify(path: &[Vec2], obstacles: &[Prediction], pass_threshold_rad: f64) -> HomotopyClass {
    let mut sides: Vec<(u32, Side)> = obstacles
        .iter()
        .map(|o| {
            let w = winding_angle(path, &o.mean);
            (o.id, Side::from_winding(w, pass_threshold_rad))
        })
        .collect();
    sides.sort_by_key(|(id, _)| *id);
    sides.dedup_by_key(|(id, _)| *id);
    HomotopyClass { sides }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn line(a: Vec2, b: Vec2, n: usize) -> Vec<Vec2> {
        (0..=n).map(|k| a.plus(b.minus(a).scale(k as f64 / n as f64))).collect()
    }

    #[test]
    fn winding_of_a_straight_pass_is_about_minus_pi_on_the_left() {
        // Ego along y = +1 from x = -50 to x = 50, obstacle at the origin.
        let path = line(Vec2::new(-50.0, 1.0), Vec2::new(50.0, 1.0), 100);
        let obs = vec![Vec2::new(0.0, 0.0)];
        let w = winding_angle(&path, &obs);
        assert!((w + PI).abs() < 0.05, "{w}");
        assert_eq!(Side::from_winding(w, 0.8), Side::Left);
        let path = line(Vec2::new(-50.0, -1.0), Vec2::new(50.0, -1.0), 100);
        assert_eq!(Side::from_winding(winding_angle(&path, &obs), 0.8), Side::Right);
    }

    #[test]
    fn timed_winding_matches_the_sampled_one_on_a_fine_grid() {
        let obs: Vec<Vec2> = (0..=35).map(|k| Vec2::new(10.0, -3.0 + 0.2 * k as f64)).collect();
        let path = [
            (0.0, Vec2::new(0.0, 0.0)),
            (2.3, Vec2::new(11.0, 2.0)),
            (7.0, Vec2::new(35.0, 0.0)),
        ];
        let exact = winding_angle_timed(&path, &obs, 0.2);
        // Sample the path finely and compare.
        let n = 3500;
        let sample = |t: f64| {
            let (i, u) = if t <= 2.3 { (0, t / 2.3) } else { (1, (t - 2.3) / 4.7) };
            path[i].1.plus(path[i + 1].1.minus(path[i].1).scale(u))
        };
        let p: Vec<Vec2> = (0..=n).map(|k| sample(7.0 * k as f64 / n as f64)).collect();
        let o: Vec<Vec2> = (0..=n)
            .map(|k| obstacle_at(&obs, 0.2, 7.0 * k as f64 / n as f64))
            .collect();
        let sampled = winding_angle(&p, &o);
        assert!((exact - sampled).abs() < 1e-9, "{exact} vs {sampled}");
    }

    #[test]
    fn breakpoints_are_the_inner_knots_then_the_end() {
        let mean: Vec<Vec2> = (0..=35).map(|k| Vec2::new(k as f64, 0.0)).collect();
        let mut v = Vec::new();
        visit_breakpoints(&mean, 0.2, 0.3, 1.0, |t, o| {
            v.push((t, o.x));
            true
        });
        assert_eq!(v.len(), 4);
        assert!((v[0].0 - 0.4).abs() < 1e-12 && (v[0].1 - 2.0).abs() < 1e-12);
        assert!((v[2].0 - 0.8).abs() < 1e-12 && v[3] == (1.0, 5.0));
        v.clear();
        visit_breakpoints(&mean, 0.2, 0.4, 0.5, |t, o| {
            v.push((t, o.x));
            true
        });
        assert_eq!(v, vec![(0.5, 2.5)]);
        // Beyond the last sample the obstacle holds its position.
        v.clear();
        let completed = visit_breakpoints(&mean, 0.2, 6.9, 8.0, |t, o| {
            v.push((t, o.x));
            t < 7.5
        });
        assert!(!completed && v.len() == 2 && v[1] == (8.0, 35.0), "{v:?}");
    }

    #[test]
    fn same_topology_ignores_unmentioned_not_passed_obstacles() {
        let a = HomotopyClass {
            sides: vec![(3, Side::Left), (7, Side::NotPassed)],
        };
        let b = HomotopyClass {
            sides: vec![(3, Side::Left), (9, Side::NotPassed)],
        };
        let c = HomotopyClass {
            sides: vec![(3, Side::Left), (9, Side::Right)],
        };
        assert!(a.same_topology(&b) && b.same_topology(&a));
        assert!(!a.same_topology(&c) && !c.same_topology(&a));
        assert_eq!(a.label(), "L3 -7");
        assert_eq!(HomotopyClass::default().label(), "free");
        assert_eq!(c.side_of(9), Side::Right);
        assert_eq!(c.side_of(4), Side::NotPassed);
    }
}
