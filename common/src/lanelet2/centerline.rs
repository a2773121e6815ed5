//! Lanelet centrelines.
//!
//! Placeholder until the Lanelet2-compatible algorithm lands: the mean of
//! both bounds resampled by arc length.
use crate::geometry::{Polyline, Vec2};

/// Centreline between `left` and `right` (both oriented in driving direction).
pub fn compute(left: &[Vec2], right: &[Vec2]) -> Vec<Vec2> {
    let (Ok(l), Ok(r)) = (Polyline::new(left.to_vec()), Polyline::new(right.to_vec())) else {
        return Vec::new();
    };
    let n = ((l.length().max(r.length()) / 0.5).ceil() as usize + 1).max(2);
    l.resample(n)
        .into_iter()
        .zip(r.resample(n))
        .map(|(a, b)| a.plus(b).scale(0.5))
        .collect()
}
