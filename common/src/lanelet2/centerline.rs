//! Lanelet centrelines, computed the way Lanelet2 computes `Lanelet::centerline()`.
//!
//! The centreline is a greedy zip of the two bounds: it starts at the midpoint
//! of the first left and first right vertex and then repeatedly advances one
//! of the two bounds by one or more vertices. For each bound it looks, among
//! that bound's vertices after its current one, for the vertex closest to the
//! *current vertex of the other bound* that is admissible, and it takes the
//! side whose admissible vertex is closer (the left one on a tie). The new
//! centreline vertex is the midpoint of the pair (new vertex, other bound's
//! current vertex). A candidate is admissible when
//! - the step from the last centreline vertex to the new midpoint crosses
//!   neither bound, and does not leave the lanelet backwards through its entry
//!   (first right → first left vertex) or forwards through its exit (last left
//!   → last right vertex);
//! - the link between the two paired bound vertices touches each bound only at
//!   its own end on that bound.
//!
//! It stops when neither bound has an admissible vertex left and, unless both
//! bounds ended on their last vertex, appends the midpoint of the two last
//! vertices. So every vertex is the midpoint of one left and one right bound
//! vertex, the first and last vertices are the midpoints of the bounds' ends,
//! and the number of vertices is at most `left.len() + right.len() - 1`. When
//! both bounds start at the same point (a lanelet closed at its start) the
//! first left vertex is skipped, as Lanelet2 does.
//!
//! Source: the algorithm of `calculateCenterline` in Lanelet2's
//! `lanelet2_core/src/Lanelet.cpp` (FZI, BSD-3-Clause), reimplemented here from
//! its description; the loader orients the bounds before (see the parent
//! module). Checked against the `lanelet2` Python package by
//! `tests/python/test_lanelet2_crosscheck.py`.
//!
//! [`align`] orients the bounds the way Lanelet2's loader does, by the side
//! each bound is on rather than the direction its way is drawn in.
//!
//! Known limits:
//! - The step to the final midpoint ends on the exit line, so whether it
//!   counts as leaving through the exit is decided by rounding: by the last
//!   bits of the coordinates. We evaluate it with the same arithmetic as
//!   Lanelet2, so the result is Lanelet2's only for bit-identical coordinates
//!   (the loader's projection gives them). With coordinates off by 1e-9 m,
//!   16 of the 371 centrelines of the Lanelet2 mapping example came out
//!   different, one 0.5 m shorter.
//! - 2D only: Lanelet2 also averages the heights, we have none.
//! - Candidates at exactly equal distance are tried in bound order; Lanelet2
//!   tries them in the (unspecified) order of its R-tree, so exact ties could
//!   pick a different vertex.
//! - "The same point" means equal coordinates here; Lanelet2 compares point
//!   identity (two distinct nodes at identical coordinates differ there).
//! - Intersections use plain `f64` orientation tests (touching counts as
//!   intersecting); Boost.Geometry may decide nearly collinear cases
//!   differently.
//! - The cost is O(n² log n) per lanelet in the number of bound vertices,
//!   fine for map bounds of tens to hundreds of vertices; the result is not
//!   resampled or smoothed.
use crate::geometry::Vec2;

/// Centreline between `left` and `right` (both oriented in driving direction).
/// Empty when either bound is empty.
pub fn compute(left: &[Vec2], right: &[Vec2]) -> Vec<Vec2> {
    if left.is_empty() || right.is_empty() {
        return Vec::new();
    }
    let corridor = Corridor::new(left, right);
    let mut centre = vec![midpoint(left[0], right[0])];
    // Current vertex on each bound.
    let (mut li, mut ri) = (0usize, 0usize);
    if left[0] == right[0] && left.len() > 1 {
        li = 1;
    }
    loop {
        let last = *centre.last().expect("starts with one vertex");
        let on_left = corridor.closest_partner(Side::Left, li + 1, right[ri], last);
        let on_right = corridor.closest_partner(Side::Right, ri + 1, left[li], last);
        match (on_left, on_right) {
            (Some((i, dl)), r) if r.is_none_or(|(_, dr)| dl <= dr) => li = i,
            (_, Some((i, _))) => ri = i,
            _ => break,
        }
        centre.push(midpoint(left[li], right[ri]));
    }
    if !(li == left.len() - 1 && ri == right.len() - 1) {
        centre.push(midpoint(left[left.len() - 1], right[right.len() - 1]));
    }
    centre
}

/// Which bounds to reverse so that both run in the driving direction, decided
/// like Lanelet2's OSM loader (`geometry::align`): the left bound is reversed
/// unless the middle vertex of the right bound lies strictly right of it, then
/// the right bound is reversed unless the middle vertex of the (possibly
/// reversed) left bound lies strictly left of it. The drawn direction of the
/// ways does not matter, only which side each bound is on. Returns
/// `(reverse_left, reverse_right)`.
pub fn align(left: &[Vec2], right: &[Vec2]) -> (bool, bool) {
    if left.is_empty() || right.is_empty() || (left.len() <= 1 && right.len() <= 1) {
        return (false, false);
    }
    let middle = |b: &[Vec2]| {
        if b.len() > 2 {
            b[b.len() / 2]
        } else {
            midpoint(b[0], b[b.len() - 1])
        }
    };
    let reverse_left = left.len() > 1 && signed_distance(left, middle(right)) >= 0.0;
    let left: Vec<Vec2> = if reverse_left {
        left.iter().rev().copied().collect()
    } else {
        left.to_vec()
    };
    let reverse_right = right.len() > 1 && signed_distance(right, middle(&left)) <= 0.0;
    (reverse_left, reverse_right)
}

/// Distance from `p` to the polyline `line`, positive when `p` is left of it
/// (Lanelet2's `signedDistance`): the side is taken at the first closest
/// segment; where the closest point is that segment's end vertex, the side of
/// the corner (the next segment) decides when the two segments disagree.
fn signed_distance(line: &[Vec2], p: Vec2) -> f64 {
    if line.len() == 1 {
        return line[0].dist(p);
    }
    let left_of = |a: Vec2, b: Vec2, q: Vec2| orient(a, b, q) > 0.0;
    // (distance, segment index, closest point is the segment's end)
    let mut best: Option<(f64, usize, bool)> = None;
    for (i, w) in line.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let (v, u) = (b.minus(a), p.minus(a));
        let c1 = u.dot(v);
        let c2 = v.dot(v);
        let (q, at_end) = if c1 <= 0.0 {
            (a, false)
        } else if c2 <= c1 {
            (b, true)
        } else {
            (a.plus(v.scale(c1 / c2)), false)
        };
        let d = p.dist(q);
        if best.is_none_or(|(bd, _, _)| d < bd) {
            best = Some((d, i, at_end || q == b));
        }
    }
    let (d, i, at_end) = best.expect("at least one segment");
    let (a, b) = (line[i], line[i + 1]);
    let mut is_left = left_of(a, b, p);
    if at_end {
        // The first vertex equal to b, as Lanelet2 looks it up.
        if let Some(&next) = line.iter().position(|&x| x == b).and_then(|k| line.get(k + 1)) {
            if is_left != left_of(b, next, p) && is_left == left_of(a, b, next) {
                is_left = !is_left;
            }
        }
    }
    if is_left {
        d
    } else {
        -d
    }
}

fn midpoint(a: Vec2, b: Vec2) -> Vec2 {
    a.plus(b).scale(0.5)
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// A closed segment.
type Seg = (Vec2, Vec2);

/// z of `(b - a) × (p - a)`: positive when `p` is left of `a → b`.
fn orient(a: Vec2, b: Vec2, p: Vec2) -> f64 {
    b.minus(a).cross(p.minus(a))
}

/// `p`, collinear with `a`–`b`, lies within their bounding box.
fn within_box(a: Vec2, b: Vec2, p: Vec2) -> bool {
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

/// Closed segments intersect (touching and collinear overlap included).
fn intersects(s: Seg, t: Seg) -> bool {
    let (d1, d2) = (orient(t.0, t.1, s.0), orient(t.0, t.1, s.1));
    let (d3, d4) = (orient(s.0, s.1, t.0), orient(s.0, s.1, t.1));
    let opposite = |a: f64, b: f64| (a > 0.0 && b < 0.0) || (a < 0.0 && b > 0.0);
    if opposite(d1, d2) && opposite(d3, d4) {
        return true;
    }
    (d1 == 0.0 && within_box(t.0, t.1, s.0))
        || (d2 == 0.0 && within_box(t.0, t.1, s.1))
        || (d3 == 0.0 && within_box(s.0, s.1, t.0))
        || (d4 == 0.0 && within_box(s.0, s.1, t.1))
}

/// The two bounds and the lanelet's entry and exit lines.
struct Corridor<'a> {
    left: &'a [Vec2],
    right: &'a [Vec2],
    /// First right → first left vertex: "left of" it is before the lanelet.
    entry: Seg,
    /// Last left → last right vertex: "left of" it is past the lanelet.
    exit: Seg,
}

impl<'a> Corridor<'a> {
    fn new(left: &'a [Vec2], right: &'a [Vec2]) -> Self {
        Self {
            left,
            right,
            entry: (right[0], left[0]),
            exit: (left[left.len() - 1], right[right.len() - 1]),
        }
    }

    fn bound(&self, side: Side) -> &'a [Vec2] {
        match side {
            Side::Left => self.left,
            Side::Right => self.right,
        }
    }

    fn segments(&self, side: Side) -> impl Iterator<Item = Seg> + 'a {
        self.bound(side).windows(2).map(|w| (w[0], w[1]))
    }

    /// The centreline step `step` would cross a bound, or leave through the
    /// entry or the exit. Bound segments starting where the step starts (a
    /// closed lanelet's tip) do not count.
    fn step_blocked(&self, step: Seg) -> bool {
        let crosses_bound = |side| self.segments(side).any(|b| intersects(b, step) && b.0 != step.0);
        let leaves = |cap: Seg| intersects(step, cap) && orient(cap.0, cap.1, step.1) > 0.0;
        crosses_bound(Side::Left) || crosses_bound(Side::Right) || leaves(self.entry) || leaves(self.exit)
    }

    /// The segment `link` touches the bound `side` anywhere but at a bound
    /// segment that has `link.1` as an end point.
    fn link_touches(&self, side: Side, link: Seg) -> bool {
        self.segments(side)
            .any(|b| intersects(b, link) && b.0 != link.1 && b.1 != link.1)
    }

    /// Among the vertices of bound `side` from index `first` on, the one
    /// closest to `anchor` (the other bound's current vertex) that is
    /// admissible after the centreline vertex `last`, with its distance to
    /// `anchor`.
    fn closest_partner(&self, side: Side, first: usize, anchor: Vec2, last: Vec2) -> Option<(usize, f64)> {
        let pts = self.bound(side);
        let other = match side {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        };
        let mut order: Vec<(f64, usize)> = (first..pts.len()).map(|i| (pts[i].dist(anchor), i)).collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        order.into_iter().find_map(|(d, i)| {
            let cand = pts[i];
            let admissible = !self.step_blocked((last, midpoint(anchor, cand)))
                && !self.link_touches(side, (anchor, cand))
                && !self.link_touches(other, (cand, anchor));
            admissible.then_some((i, d))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    fn length(p: &[Vec2]) -> f64 {
        p.windows(2).map(|w| w[0].dist(w[1])).sum()
    }

    #[test]
    fn straight_lane_alternates_the_bounds() {
        let left: Vec<Vec2> = (0..=4).map(|i| v(5.0 * i as f64, 1.75)).collect();
        let right: Vec<Vec2> = (0..=4).map(|i| v(5.0 * i as f64, -1.75)).collect();
        let c = compute(&left, &right);
        // One bound advances at a time (the left first on a tie), so between
        // the opposite pairs lie the midpoints of the diagonal pairs.
        let want: Vec<Vec2> = (0..=8).map(|i| v(2.5 * i as f64, 0.0)).collect();
        assert_eq!(c, want);
        assert!((length(&c) - 20.0).abs() < 1e-12);
    }

    #[test]
    fn different_node_counts_advance_the_denser_bound() {
        let left = [v(0.0, 1.0), v(10.0, 1.0)];
        let right: Vec<Vec2> = (0..=4).map(|i| v(2.5 * i as f64, -1.0)).collect();
        let c = compute(&left, &right);
        // Worked by hand: the right bound twice, then the left end (now the
        // closer one), then the right end, closer to the left end than (7.5, -1).
        let want = [v(0.0, 0.0), v(1.25, 0.0), v(2.5, 0.0), v(7.5, 0.0), v(10.0, 0.0)];
        assert_eq!(c, want);
        // Swapped densities give the mirrored pairing, same length.
        let (l2, r2): (Vec<Vec2>, Vec<Vec2>) = (
            right.iter().map(|p| v(p.x, -p.y)).collect(),
            left.iter().map(|p| v(p.x, -p.y)).collect(),
        );
        assert!((length(&compute(&l2, &r2)) - 10.0).abs() < 1e-12);
    }

    /// A left-hand quarter turn about the origin: the left bound is the inner
    /// arc, with fewer vertices than the outer one.
    fn quarter_turn(n_inner: usize, n_outer: usize) -> (Vec<Vec2>, Vec<Vec2>) {
        let arc = |r: f64, n: usize| -> Vec<Vec2> {
            (0..n)
                .map(|i| {
                    let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::FRAC_PI_2 * i as f64 / (n - 1) as f64;
                    v(r * a.cos(), r * a.sin())
                })
                .collect()
        };
        (arc(5.0, n_inner), arc(8.5, n_outer))
    }

    #[test]
    fn curved_lane_stays_between_the_bounds() {
        for (ni, no) in [(10, 10), (7, 23), (23, 7), (2, 40)] {
            let (left, right) = quarter_turn(ni, no);
            let c = compute(&left, &right);
            assert_eq!(c[0], midpoint(left[0], right[0]));
            assert_eq!(*c.last().unwrap(), midpoint(left[ni - 1], right[no - 1]));
            assert!(c.len() < ni + no, "{} vertices", c.len());
            let mut last_angle = f64::NEG_INFINITY;
            for p in &c {
                // A 2-vertex inner bound is a chord, inside the radius-5 arc.
                let inner = if ni > 2 {
                    5.0
                } else {
                    5.0 * std::f64::consts::FRAC_1_SQRT_2
                };
                let r = p.norm();
                assert!(
                    (inner - 1e-9..=8.5 + 1e-9).contains(&r),
                    "{ni}/{no}: {p:?} outside the lane"
                );
                let a = p.y.atan2(p.x);
                assert!(a >= last_angle - 1e-12, "{ni}/{no}: centreline runs backwards at {p:?}");
                last_angle = a;
            }
            // Each step stays inside: it crosses neither bound.
            let corridor = Corridor::new(&left, &right);
            for w in c.windows(2) {
                for side in [Side::Left, Side::Right] {
                    assert!(
                        corridor.segments(side).all(|b| !intersects(b, (w[0], w[1]))),
                        "{ni}/{no}: step {w:?} crosses a bound"
                    );
                }
            }
            if ni > 2 {
                let mid_arc = std::f64::consts::FRAC_PI_2 * 6.75;
                let len = length(&c);
                assert!(
                    (len - mid_arc).abs() < 0.05 * mid_arc,
                    "{ni}/{no}: {len} m vs {mid_arc} m"
                );
            }
        }
        // Equal, evenly spaced vertices: each step covers half a chord of one
        // bound, so the length is that of the polygon of radius 6.75.
        let (left, right) = quarter_turn(10, 10);
        let chord = 2.0 * 6.75 * (std::f64::consts::FRAC_PI_2 / 18.0).sin();
        assert!((length(&compute(&left, &right)) - 9.0 * chord).abs() < 1e-9);
    }

    #[test]
    fn lanelet_closed_at_its_start() {
        let tip = v(0.0, 0.0);
        let left = [tip, v(5.0, 1.0), v(10.0, 1.5)];
        let right = [tip, v(5.0, -1.0), v(10.0, -1.6)];
        let c = compute(&left, &right);
        // The first left vertex is skipped: the first step pairs left[1] with right[1].
        let want = [tip, v(5.0, 0.0), v(7.5, 0.25), v(10.0, -0.05)];
        assert_eq!(c.len(), want.len(), "{c:?}");
        assert!(c.iter().zip(want).all(|(a, b)| a.dist(b) < 1e-12), "{c:?}");
    }

    #[test]
    fn degenerate_bounds() {
        assert!(compute(&[], &[v(0.0, 0.0)]).is_empty());
        let c = compute(&[v(0.0, 1.0)], &[v(0.0, -1.0)]);
        assert_eq!(c, vec![v(0.0, 0.0)]);
    }

    #[test]
    fn segment_intersection_counts_touching() {
        let s = (v(0.0, 0.0), v(2.0, 0.0));
        assert!(intersects(s, (v(1.0, -1.0), v(1.0, 1.0))));
        assert!(intersects(s, (v(2.0, 0.0), v(3.0, 1.0))), "shared end point");
        assert!(intersects(s, (v(1.0, 0.0), v(3.0, 0.0))), "collinear overlap");
        assert!(!intersects(s, (v(2.5, 0.0), v(3.0, 0.0))), "collinear apart");
        assert!(!intersects(s, (v(0.0, 1.0), v(2.0, 1.0))), "parallel");
    }
}
