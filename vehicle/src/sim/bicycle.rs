//! Kinematic bicycle model with rate-limited steering and bounded
//! acceleration, integrated at the physics rate (100 Hz by default).
//!
//! State: rear-axle position (x, y), yaw, speed, road-wheel angle.
//! Inputs: target road-wheel angle and target longitudinal acceleration.
//! Forward driving only: braking stops at zero speed and holds.
use crate::control::ActuatorCommand;
use tandem_common::geometry::{wrap_angle, Pose2, Vec2};

/// Vehicle parameters (Prius-class defaults in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct BicycleParams {
    /// Wheelbase, metres.
    pub wheelbase_m: f64,
    /// Largest road-wheel angle, radians.
    pub max_steering_rad: f64,
    /// Largest road-wheel angle rate, radians per second.
    pub max_steering_rate_radps: f64,
    /// Largest forward acceleration, m/s².
    pub max_accel_mps2: f64,
    /// Largest braking deceleration (positive), m/s².
    pub max_decel_mps2: f64,
    /// Top speed, m/s.
    pub max_speed_mps: f64,
}

/// Ground truth of the simulated vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BicycleState {
    /// Rear-axle pose.
    pub pose: Pose2,
    /// Speed, m/s (never negative).
    pub speed_mps: f64,
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
    /// Acceleration applied in the last step, m/s².
    pub accel_mps2: f64,
    /// Yaw rate in the last step, rad/s.
    pub yaw_rate_radps: f64,
}

/// The kinematic bicycle.
#[derive(Debug, Clone)]
pub struct KinematicBicycle {
    params: BicycleParams,
    state: BicycleState,
}

impl KinematicBicycle {
    /// Starts at `pose`, at rest, wheels straight.
    pub fn new(params: BicycleParams, pose: Pose2) -> Self {
        Self {
            params,
            state: BicycleState {
                pose,
                ..Default::default()
            },
        }
    }

    /// Current state.
    pub fn state(&self) -> &BicycleState {
        &self.state
    }

    /// Parameters.
    pub fn params(&self) -> &BicycleParams {
        &self.params
    }

    /// Advances by `dt_s` seconds under `cmd`.
    pub fn step(&mut self, dt_s: f64, cmd: ActuatorCommand) {
        let p = &self.params;
        let s = &mut self.state;
        let target = if cmd.steering_rad.is_finite() {
            cmd.steering_rad
        } else {
            s.steering_rad
        };
        let target = target.clamp(-p.max_steering_rad, p.max_steering_rad);
        let max_d = p.max_steering_rate_radps * dt_s;
        s.steering_rad += (target - s.steering_rad).clamp(-max_d, max_d);

        let a = if cmd.accel_mps2.is_finite() {
            cmd.accel_mps2
        } else {
            -p.max_decel_mps2
        };
        let a = a.clamp(-p.max_decel_mps2, p.max_accel_mps2);
        let v0 = s.speed_mps;
        let v1 = (v0 + a * dt_s).clamp(0.0, p.max_speed_mps);
        s.accel_mps2 = (v1 - v0) / dt_s;
        // Midpoint integration of the kinematic bicycle.
        let v_mid = 0.5 * (v0 + v1);
        let yaw_rate = v_mid * s.steering_rad.tan() / p.wheelbase_m;
        let yaw_mid = s.pose.yaw + 0.5 * yaw_rate * dt_s;
        s.pose.p = s
            .pose
            .p
            .plus(Vec2::new(yaw_mid.cos(), yaw_mid.sin()).scale(v_mid * dt_s));
        s.pose.yaw = wrap_angle(s.pose.yaw + yaw_rate * dt_s);
        s.yaw_rate_radps = yaw_rate;
        s.speed_mps = v1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> BicycleParams {
        BicycleParams {
            wheelbase_m: 2.7,
            max_steering_rad: 0.6,
            max_steering_rate_radps: 0.8,
            max_accel_mps2: 2.0,
            max_decel_mps2: 6.0,
            max_speed_mps: 15.0,
        }
    }

    #[test]
    fn drives_a_circle_of_the_expected_radius() {
        let mut car = KinematicBicycle::new(params(), Pose2::default());
        let steer = 0.2;
        for _ in 0..300 {
            car.step(
                0.01,
                ActuatorCommand {
                    steering_rad: steer,
                    accel_mps2: 1.0,
                },
            );
        }
        // Hold 3 m/s and measure curvature from yaw rate.
        for _ in 0..100 {
            let a = 3.0 - car.state().speed_mps;
            car.step(
                0.01,
                ActuatorCommand {
                    steering_rad: steer,
                    accel_mps2: a * 5.0,
                },
            );
        }
        let s = car.state();
        let radius = s.speed_mps / s.yaw_rate_radps;
        assert!((radius - 2.7 / steer.tan()).abs() < 0.05, "radius {radius}");
    }

    #[test]
    fn braking_stops_and_holds_at_zero() {
        let mut car = KinematicBicycle::new(params(), Pose2::default());
        for _ in 0..200 {
            car.step(
                0.01,
                ActuatorCommand {
                    steering_rad: 0.0,
                    accel_mps2: 2.0,
                },
            );
        }
        for _ in 0..200 {
            car.step(
                0.01,
                ActuatorCommand {
                    steering_rad: 0.0,
                    accel_mps2: -6.0,
                },
            );
        }
        assert_eq!(car.state().speed_mps, 0.0);
    }

    #[test]
    fn steering_is_rate_limited_and_non_finite_inputs_are_safe() {
        let mut car = KinematicBicycle::new(params(), Pose2::default());
        car.step(
            0.1,
            ActuatorCommand {
                steering_rad: 0.5,
                accel_mps2: f64::NAN,
            },
        );
        assert!((car.state().steering_rad - 0.08).abs() < 1e-12);
        assert_eq!(car.state().speed_mps, 0.0);
    }
}
