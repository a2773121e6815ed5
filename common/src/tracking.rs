//! Pure-pursuit path following on a [`Polyline`], shared by the vehicle's
//! path-tracking controller and the tower's virtual operator (a driver model:
//! humans steer towards a look-ahead point much like pure pursuit).
use crate::geometry::{wrap_angle, Polyline, Pose2, Vec2};

/// Pure-pursuit parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PurePursuitParams {
    /// Wheelbase, metres.
    pub wheelbase_m: f64,
    /// Look-ahead distance at standstill, metres.
    pub lookahead_min_m: f64,
    /// Look-ahead growth with speed, seconds (look-ahead = min + gain·v).
    pub lookahead_gain_s: f64,
    /// Largest road-wheel angle commanded, radians.
    pub max_steering_rad: f64,
}

/// Output of one pure-pursuit evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PursuitOutput {
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
    /// Arc length of the ego's projection on the path, metres.
    pub progress_m: f64,
    /// Lateral offset from the path, metres, positive left.
    pub lateral_error_m: f64,
    /// Metres of path left ahead of the ego.
    pub remaining_m: f64,
}

/// Pure pursuit with a progress hint so the projection never jumps back.
#[derive(Debug, Clone)]
pub struct PurePursuit {
    params: PurePursuitParams,
    progress_hint: Option<f64>,
}

impl PurePursuit {
    /// New follower.
    pub fn new(params: PurePursuitParams) -> Self {
        Self {
            params,
            progress_hint: None,
        }
    }

    /// Steering towards the look-ahead point on `path` from `pose` at `speed_mps`.
    /// `offset_m` shifts the followed line laterally (positive left).
    pub fn steer(&mut self, path: &Polyline, pose: Pose2, speed_mps: f64, offset_m: f64) -> PursuitOutput {
        let pr = path.project(pose.p, self.progress_hint.map(|s| (s, 10.0)));
        self.progress_hint = Some(pr.s);
        let ld = self.params.lookahead_min_m + self.params.lookahead_gain_s * speed_mps.max(0.0);
        let s_t = pr.s + ld;
        let mut target = path.point_at(s_t);
        if s_t > path.length() {
            // Past the end: extend along the final heading so the car stays straight.
            let h = path.heading_at(path.length());
            target = target.plus(Vec2::new(h.cos(), h.sin()).scale(s_t - path.length()));
        }
        if offset_m != 0.0 {
            let h = path.heading_at(s_t.min(path.length()));
            target = target.plus(Vec2::new(-h.sin(), h.cos()).scale(offset_m));
        }
        let d = target.minus(pose.p);
        let alpha = wrap_angle(d.y.atan2(d.x) - pose.yaw);
        let dist = d.norm().max(1e-3);
        let steer = (2.0 * self.params.wheelbase_m * alpha.sin() / dist).atan();
        PursuitOutput {
            steering_rad: steer.clamp(-self.params.max_steering_rad, self.params.max_steering_rad),
            progress_m: pr.s,
            lateral_error_m: pr.lateral,
            remaining_m: (path.length() - pr.s).max(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> PurePursuitParams {
        PurePursuitParams {
            wheelbase_m: 2.7,
            lookahead_min_m: 4.0,
            lookahead_gain_s: 0.5,
            max_steering_rad: 0.6,
        }
    }

    #[test]
    fn steers_towards_the_path() {
        let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(100.0, 0.0)]).unwrap();
        let mut pp = PurePursuit::new(params());
        let right_of_path = Pose2 {
            p: Vec2::new(10.0, -1.0),
            yaw: 0.0,
        };
        let out = pp.steer(&path, right_of_path, 3.0, 0.0);
        assert!(out.steering_rad > 0.0, "steer left back to the path");
        assert!((out.lateral_error_m + 1.0).abs() < 1e-9);
        let on_path = Pose2 {
            p: Vec2::new(20.0, 0.0),
            yaw: 0.0,
        };
        assert!(pp.steer(&path, on_path, 3.0, 0.0).steering_rad.abs() < 1e-9);
    }
}
