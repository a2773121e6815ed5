//! Passing ahead of a walker who has set off: only at a calm speed.
//!
//! A plan that crosses a moving pedestrian's path before the pedestrian does
//! is a race. When the MPC wins it by speeding up past the reference speed,
//! the pass is feasible by a small chance margin that the next cycles often
//! lose, and the braking trajectory that follows stops the car in the
//! walker's path (issue 17: every contact left on `crossing-gap`). The
//! decision therefore admits a pass ahead of a moving obstacle only when the
//! plan stays at or below `factor` × the reference speed until it is past:
//! a pass that needs more is left to the yield classes.
use super::mpc::model::ix;
use super::{Prediction, Trajectory};
use tandem_common::geometry::Vec2;

/// Below this speed, m/s, an obstacle has not set off.
pub const MOVING_MPS: f64 = 0.3;

/// Closest approach, beyond both radii, within which the plan passes the
/// obstacle rather than merely driving past it at a distance, metres.
pub const PASS_RANGE_M: f64 = 1.5;

/// The obstacle the plan `trajectory` passes ahead of faster than `max_speed_mps`,
/// if any. The body centre is `centre_offset_m` ahead of the rear axle and
/// bounded by a disc of `ego_radius_m`; the trajectory and the predictions
/// share their time grid (step k at the same time).
pub fn hurried_pass(
    trajectory: &Trajectory,
    obstacles: &[Prediction],
    centre_offset_m: f64,
    ego_radius_m: f64,
    max_speed_mps: f64,
) -> Option<u32> {
    let centres = trajectory.points(centre_offset_m);
    obstacles
        .iter()
        .filter(|o| o.dynamic)
        .find(|o| {
            let Some(k) = closest_step(&centres, &o.mean) else {
                return false;
            };
            let velocity = velocity_of(o, trajectory.dt_s);
            let offset = centres[k].minus(o.mean[k]);
            let near = offset.norm() < ego_radius_m + o.radius_m + PASS_RANGE_M;
            let ahead = offset.dot(velocity) > 0.0;
            let fastest = trajectory.states[..=k].iter().map(|x| x[ix::V]).fold(0.0_f64, f64::max);
            velocity.norm() >= MOVING_MPS && near && ahead && fastest > max_speed_mps
        })
        .map(|o| o.id)
}

/// Step of the closest approach between the ego centres and an obstacle's
/// mean path, over the steps both have.
fn closest_step(centres: &[Vec2], mean: &[Vec2]) -> Option<usize> {
    centres
        .iter()
        .zip(mean)
        .map(|(c, m)| c.minus(*m).norm())
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

/// The predicted velocity over the first step, m/s.
fn velocity_of(o: &Prediction, dt_s: f64) -> Vec2 {
    match (o.mean.first(), o.mean.get(1)) {
        (Some(a), Some(b)) if dt_s > 0.0 => b.minus(*a).scale(1.0 / dt_s),
        _ => Vec2::new(0.0, 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Cov2;

    const DT: f64 = 0.2;
    const N: usize = 35;

    /// The ego along +x from x = 0 at `v` m/s.
    fn straight(v: f64) -> Trajectory {
        Trajectory {
            t0_s: 0.0,
            dt_s: DT,
            states: (0..=N).map(|k| [v * k as f64 * DT, 0.0, 0.0, v, 0.0, 0.0]).collect(),
            inputs: vec![],
        }
    }

    /// A walker from (x, y0) at `vy` m/s across the lane.
    fn walker(id: u32, x: f64, y0: f64, vy: f64) -> Prediction {
        Prediction {
            id,
            radius_m: 0.3,
            dynamic: true,
            mean: (0..=N).map(|k| Vec2::new(x, y0 + vy * k as f64 * DT)).collect(),
            cov: vec![Cov2::isotropic(0.1); N + 1],
        }
    }

    #[test]
    fn a_fast_pass_ahead_of_a_walker_is_hurried_a_calm_one_is_not() {
        // Walker 3 m below the lane, 8 m ahead, walking up at 0.5 m/s: the
        // ego reaches x = 8 at 2.7 s (3 m/s) or 4 s (2 m/s), the walker still
        // 1.7 m or 1 m short of the lane centre: ahead of it either way.
        let w = [walker(7, 8.0, -3.0, 0.5)];
        assert_eq!(hurried_pass(&straight(3.0), &w, 0.0, 1.0, 2.2), Some(7));
        assert_eq!(hurried_pass(&straight(2.0), &w, 0.0, 1.0, 2.2), None, "at a calm speed");
        assert_eq!(
            hurried_pass(&straight(2.0), &w, 0.0, 1.0, 1.9),
            Some(7),
            "the speed is the reason"
        );
    }

    #[test]
    fn passing_behind_a_walker_or_a_standing_one_is_not_hurried() {
        // The walker started on the lane: by the time the ego arrives it is
        // past, the ego passes behind it.
        let behind = [walker(1, 8.0, 0.5, 1.0)];
        assert_eq!(hurried_pass(&straight(3.0), &behind, 0.0, 1.0, 2.2), None);
        let standing = [walker(2, 8.0, -2.0, 0.0)];
        assert_eq!(hurried_pass(&straight(3.0), &standing, 0.0, 1.0, 2.2), None);
        let far = [walker(3, 8.0, -12.0, 1.0)];
        assert_eq!(
            hurried_pass(&straight(3.0), &far, 0.0, 1.0, 2.2),
            None,
            "never near the ego"
        );
    }
}
