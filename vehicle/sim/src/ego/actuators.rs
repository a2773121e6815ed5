//! Steering and longitudinal actuators of the simulated vehicle: limits,
//! rate limit and first-order lags between the commanded targets and what
//! reaches the road.
//!
//! Steering: the target road-wheel angle is clamped to the mechanical limit,
//! followed with a first-order lag, and the resulting change is clamped to
//! the rate limit. Longitudinal: the demanded acceleration is clamped to the
//! envelope and followed with the powertrain lag when driving (demand ≥ 0)
//! or the brake lag when braking.
//!
//! Non-finite targets never reach the vehicle: a non-finite steering target
//! holds the current angle and a non-finite acceleration brakes fully.
use tandem_types::ActuatorCommand;

/// Actuator limits and lags (`[sim.ego.actuators]` in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    /// Largest road-wheel angle, radians.
    pub max_steering_rad: f64,
    /// Largest road-wheel angle rate, radians per second.
    pub max_steering_rate_radps: f64,
    /// Steering first-order lag time constant, seconds (0: none).
    pub steering_time_constant_s: f64,
    /// Largest forward acceleration, m/s².
    pub max_accel_mps2: f64,
    /// Largest braking deceleration (positive), m/s².
    pub max_decel_mps2: f64,
    /// Powertrain first-order lag time constant, seconds (0: none).
    pub powertrain_time_constant_s: f64,
    /// Brake first-order lag time constant, seconds (0: none).
    pub brake_time_constant_s: f64,
}

/// Actuator state: what currently reaches the road.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Actuators {
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
    /// Longitudinal acceleration demand reaching the wheels, m/s².
    pub accel_mps2: f64,
}

/// Exact discretisation of a first-order lag over `dt_s`.
fn lag(current: f64, target: f64, tau_s: f64, dt_s: f64) -> f64 {
    if tau_s <= 0.0 {
        return target;
    }
    target + (current - target) * (-dt_s / tau_s).exp()
}

impl Actuators {
    /// Advances the actuators by `dt_s` towards `cmd`.
    pub fn step(&mut self, p: &ActuatorParams, dt_s: f64, cmd: ActuatorCommand) {
        let target = if cmd.steering_rad.is_finite() {
            cmd.steering_rad.clamp(-p.max_steering_rad, p.max_steering_rad)
        } else {
            self.steering_rad
        };
        let lagged = lag(self.steering_rad, target, p.steering_time_constant_s, dt_s);
        let max_d = p.max_steering_rate_radps * dt_s;
        self.steering_rad += (lagged - self.steering_rad).clamp(-max_d, max_d);

        let demand = if cmd.accel_mps2.is_finite() {
            cmd.accel_mps2
        } else {
            -p.max_decel_mps2
        };
        let demand = demand.clamp(-p.max_decel_mps2, p.max_accel_mps2);
        let tau = if demand < 0.0 {
            p.brake_time_constant_s
        } else {
            p.powertrain_time_constant_s
        };
        self.accel_mps2 = lag(self.accel_mps2, demand, tau, dt_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ActuatorParams {
        ActuatorParams {
            max_steering_rad: 0.5,
            max_steering_rate_radps: 0.8,
            steering_time_constant_s: 0.1,
            max_accel_mps2: 2.0,
            max_decel_mps2: 6.0,
            powertrain_time_constant_s: 0.25,
            brake_time_constant_s: 0.1,
        }
    }

    fn run(a: &mut Actuators, secs: f64, cmd: ActuatorCommand) {
        for _ in 0..(secs / 0.01).round() as usize {
            a.step(&params(), 0.01, cmd);
        }
    }

    #[test]
    fn steering_is_rate_limited_then_lags_into_the_target() {
        let mut a = Actuators::default();
        let cmd = ActuatorCommand {
            steering_rad: 0.4,
            accel_mps2: 0.0,
        };
        run(&mut a, 0.1, cmd);
        // Far from the target the rate limit binds: 0.8 rad/s for 0.1 s.
        assert!((a.steering_rad - 0.08).abs() < 1e-9, "{}", a.steering_rad);
        run(&mut a, 2.0, cmd);
        assert!((a.steering_rad - 0.4).abs() < 1e-3);
        run(
            &mut a,
            2.0,
            ActuatorCommand {
                steering_rad: 9.0,
                ..cmd
            },
        );
        assert!((a.steering_rad - 0.5).abs() < 1e-3, "clamped to the limit");
    }

    #[test]
    fn powertrain_and_brake_lags_reach_63_percent_after_one_time_constant() {
        let mut a = Actuators::default();
        run(
            &mut a,
            0.25,
            ActuatorCommand {
                steering_rad: 0.0,
                accel_mps2: 1.0,
            },
        );
        assert!(
            (a.accel_mps2 - (1.0 - (-1.0f64).exp())).abs() < 1e-9,
            "{}",
            a.accel_mps2
        );
        let mut a = Actuators::default();
        run(
            &mut a,
            0.1,
            ActuatorCommand {
                steering_rad: 0.0,
                accel_mps2: -3.0,
            },
        );
        assert!(
            (a.accel_mps2 + 3.0 * (1.0 - (-1.0f64).exp())).abs() < 1e-9,
            "{}",
            a.accel_mps2
        );
    }

    #[test]
    fn non_finite_targets_hold_steering_and_brake() {
        let mut a = Actuators {
            steering_rad: 0.2,
            accel_mps2: 1.0,
        };
        run(
            &mut a,
            1.0,
            ActuatorCommand {
                steering_rad: f64::NAN,
                accel_mps2: f64::INFINITY,
            },
        );
        assert_eq!(a.steering_rad, 0.2);
        assert!((a.accel_mps2 + 6.0).abs() < 1e-3);
    }
}
