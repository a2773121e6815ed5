//! The ego vehicle's motion.
use tandem_common::geometry::Pose2;

/// Motion of the ego vehicle: the simulator's ground truth, or what a real
/// car's status frames and sensors report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoState {
    /// Rear-axle pose.
    pub pose: Pose2,
    /// Longitudinal speed, m/s (never negative).
    pub speed_mps: f64,
    /// Lateral speed of the rear axle, m/s, positive left (0 for the kinematic model).
    pub lateral_speed_mps: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Longitudinal acceleration over the last step, m/s².
    pub accel_mps2: f64,
    /// Lateral acceleration over the last step, m/s², positive left.
    pub lateral_accel_mps2: f64,
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
}

impl EgoState {
    /// Wheel speeds FL, FR, RL, RR of a vehicle with this motion, m/s, for
    /// the given track and wheelbase (metres).
    pub fn wheel_speeds(&self, track_m: f64, wheelbase_m: f64) -> [f64; 4] {
        let (v, r) = (self.speed_mps, self.yaw_rate_radps);
        let half = 0.5 * track_m;
        [
            (v - r * half).hypot(r * wheelbase_m),
            (v + r * half).hypot(r * wheelbase_m),
            v - r * half,
            v + r * half,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_speeds_split_by_the_yaw_rate() {
        let straight = EgoState {
            speed_mps: 5.0,
            ..Default::default()
        };
        assert_eq!(straight.wheel_speeds(1.5, 2.7), [5.0; 4]);
        let left = EgoState {
            speed_mps: 5.0,
            yaw_rate_radps: 0.5,
            ..Default::default()
        };
        let w = left.wheel_speeds(1.5, 2.7);
        assert!(
            w[1] > w[0] && w[3] > w[2],
            "outer (right) wheels faster in a left turn: {w:?}"
        );
        assert!((w[2] - (5.0 - 0.375)).abs() < 1e-12);
    }
}
