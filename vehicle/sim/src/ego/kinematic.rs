//! Kinematic bicycle model about the rear axle: no tyre slip, the path
//! curvature is `tan(δ) / L`. Valid at low lateral acceleration; the default
//! ego model for planning experiments at pedestrian speeds.
//!
//! State: rear-axle position and yaw, speed. Inputs: the road-wheel angle
//! and longitudinal acceleration that the [actuators](super::actuators)
//! deliver. Forward driving only: braking stops at zero speed and holds.
use super::EgoState;
use tandem_common::geometry::{wrap_angle, Vec2};

/// Advances `s` by `dt_s` with road-wheel angle `steering_rad` and
/// acceleration `accel_mps2`; midpoint integration.
pub fn step(s: &mut EgoState, wheelbase_m: f64, max_speed_mps: f64, dt_s: f64, steering_rad: f64, accel_mps2: f64) {
    let v0 = s.speed_mps;
    let v1 = (v0 + accel_mps2 * dt_s).clamp(0.0, max_speed_mps);
    let v_mid = 0.5 * (v0 + v1);
    let yaw_rate = v_mid * steering_rad.tan() / wheelbase_m;
    let yaw_mid = s.pose.yaw + 0.5 * yaw_rate * dt_s;
    s.pose.p = s
        .pose
        .p
        .plus(Vec2::new(yaw_mid.cos(), yaw_mid.sin()).scale(v_mid * dt_s));
    s.pose.yaw = wrap_angle(s.pose.yaw + yaw_rate * dt_s);
    s.accel_mps2 = (v1 - v0) / dt_s;
    s.lateral_accel_mps2 = v_mid * yaw_rate;
    s.lateral_speed_mps = 0.0;
    s.yaw_rate_radps = yaw_rate;
    s.speed_mps = v1;
    s.steering_rad = steering_rad;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_a_circle_of_the_expected_radius() {
        let mut s = EgoState {
            speed_mps: 3.0,
            ..Default::default()
        };
        let steer: f64 = 0.2;
        for _ in 0..500 {
            step(&mut s, 2.7, 15.0, 0.01, steer, 0.0);
        }
        let radius = s.speed_mps / s.yaw_rate_radps;
        assert!((radius - 2.7 / steer.tan()).abs() < 1e-9, "radius {radius}");
        // The rear axle stays on that circle: centre at (0, R).
        let r = 2.7 / steer.tan();
        assert!((s.pose.p.dist(Vec2::new(0.0, r)) - r).abs() < 1e-3);
    }

    #[test]
    fn braking_stops_and_holds_at_zero() {
        let mut s = EgoState {
            speed_mps: 2.0,
            ..Default::default()
        };
        for _ in 0..200 {
            step(&mut s, 2.7, 15.0, 0.01, 0.0, -6.0);
        }
        assert_eq!(s.speed_mps, 0.0);
        assert!(s.pose.p.x > 0.0 && s.pose.p.x < 0.5);
    }
}
