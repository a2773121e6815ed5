//! Cyclists as kinematic bicycle agents following a path (the route's
//! reference path offset to the cycling position), steered by pure pursuit
//! and holding a desired speed with bounded acceleration.
use tandem_common::geometry::{wrap_angle, Polyline, Pose2, Vec2};
use tandem_common::tracking::{PurePursuit, PurePursuitParams};

/// Cyclist parameters (`[sim.cyclists]` in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CyclistParams {
    /// Bicycle wheelbase, metres.
    pub wheelbase_m: f64,
    /// Footprint length (bicycle), metres.
    pub length_m: f64,
    /// Footprint width (handlebar), metres.
    pub width_m: f64,
    /// Height with rider, metres.
    pub height_m: f64,
    /// Largest acceleration and deceleration, m/s².
    pub max_accel_mps2: f64,
    /// Largest steering angle, radians.
    pub max_steering_rad: f64,
    /// Pure-pursuit look-ahead, metres.
    pub lookahead_m: f64,
}

/// One cyclist.
#[derive(Debug, Clone)]
pub struct Cyclist {
    /// Object id.
    pub id: u32,
    /// Rear-wheel pose.
    pub pose: Pose2,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Desired speed, m/s.
    pub desired_speed_mps: f64,
    /// Time it sets off, seconds.
    pub start_time_s: f64,
    /// Lateral offset from the path it follows, metres (positive left).
    pub offset_m: f64,
    /// Whether it has reached the end of its path.
    pub finished: bool,
    pursuit: PurePursuit,
}

impl Cyclist {
    /// A cyclist at arc length `s_m` and lateral offset `offset_m` of `path`.
    pub fn new(
        id: u32,
        p: &CyclistParams,
        path: &Polyline,
        s_m: f64,
        offset_m: f64,
        desired_speed_mps: f64,
        start_time_s: f64,
    ) -> Self {
        Self {
            id,
            pose: Pose2 {
                p: path.frenet_to_xy(s_m, offset_m),
                yaw: path.heading_at(s_m),
            },
            speed_mps: 0.0,
            desired_speed_mps,
            start_time_s,
            offset_m,
            finished: false,
            pursuit: PurePursuit::new(PurePursuitParams {
                wheelbase_m: p.wheelbase_m,
                lookahead_min_m: p.lookahead_m,
                lookahead_gain_s: 0.0,
                max_steering_rad: p.max_steering_rad,
            }),
        }
    }

    /// Centre of the footprint.
    pub fn centre(&self, p: &CyclistParams) -> Pose2 {
        let h = 0.5 * p.wheelbase_m;
        Pose2 {
            p: self
                .pose
                .p
                .plus(Vec2::new(self.pose.yaw.cos(), self.pose.yaw.sin()).scale(h)),
            yaw: self.pose.yaw,
        }
    }

    /// Velocity over ground, m/s.
    pub fn velocity(&self) -> Vec2 {
        Vec2::new(self.pose.yaw.cos(), self.pose.yaw.sin()).scale(self.speed_mps)
    }

    /// Advances by `dt_s` at time `t_s` along `path`.
    pub fn step(&mut self, p: &CyclistParams, path: &Polyline, t_s: f64, dt_s: f64) {
        if t_s < self.start_time_s {
            return;
        }
        let out = self.pursuit.steer(path, self.pose, self.speed_mps, self.offset_m);
        let target = if out.remaining_m < 1.0 {
            self.finished = true;
            0.0
        } else {
            self.desired_speed_mps
        };
        let dv = (target - self.speed_mps).clamp(-p.max_accel_mps2 * dt_s, p.max_accel_mps2 * dt_s);
        let v = (self.speed_mps + dv).max(0.0);
        let yaw_rate = v * out.steering_rad.tan() / p.wheelbase_m;
        let yaw_mid = self.pose.yaw + 0.5 * yaw_rate * dt_s;
        self.pose.p = self
            .pose
            .p
            .plus(Vec2::new(yaw_mid.cos(), yaw_mid.sin()).scale(v * dt_s));
        self.pose.yaw = wrap_angle(self.pose.yaw + yaw_rate * dt_s);
        self.speed_mps = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_its_offset_path_at_the_desired_speed() {
        let p = CyclistParams {
            wheelbase_m: 1.1,
            length_m: 1.8,
            width_m: 0.6,
            height_m: 1.7,
            max_accel_mps2: 1.0,
            max_steering_rad: 0.6,
            lookahead_m: 3.0,
        };
        // An L-shaped path: 30 m east, then 30 m north.
        let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(30.0, 0.0), Vec2::new(30.0, 30.0)]).unwrap();
        let mut c = Cyclist::new(1, &p, &path, 0.0, -1.0, 4.0, 0.5);
        let mut max_err: f64 = 0.0;
        for k in 0..2000 {
            c.step(&p, &path, k as f64 * 0.01, 0.01);
            if k > 800 && !c.finished {
                let pr = path.project(c.pose.p, None);
                if pr.s > 40.0 && pr.s < 55.0 {
                    max_err = max_err.max((pr.lateral + 1.0).abs());
                }
            }
        }
        assert!(c.finished, "reached the end: {:?}", c.pose);
        assert!(max_err < 0.3, "lateral error after the corner {max_err} m");
    }
}
