//! Wheel odometry: the four wheel speeds from the vehicle's motion, each
//! with a fixed scale error (tyre radius) and white noise, plus the
//! measured road-wheel angle.
//!
//! Wheel speeds: the rear wheels move at `v ∓ r·track/2`; the front wheels
//! along their steered direction, `√((v ∓ r·track/2)² + (r·L)²)`.
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::ego::EgoState;
pub use tandem_types::sensors::OdometrySample;

/// Odometry parameters (`[sim.sensors.odometry]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryParams {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// White noise per wheel speed, m/s (1σ).
    pub speed_noise_mps: f64,
    /// Scale error per wheel, fraction (1σ, fixed per run).
    pub scale_error: f64,
    /// Steering angle noise, radians (1σ).
    pub steering_noise_rad: f64,
    /// Track width, metres: `sim.ego.track_m`, filled in by
    /// the agent's `VehicleConfig::load`.
    #[serde(skip_deserializing, default = "tandem_common::config::set_at_load")]
    pub track_m: f64,
    /// Wheelbase, metres: `sim.ego.wheelbase_m`, filled in at load.
    #[serde(skip_deserializing, default = "tandem_common::config::set_at_load")]
    pub wheelbase_m: f64,
}

/// The wheel-speed sensors.
#[derive(Debug, Clone)]
pub struct Odometry {
    p: OdometryParams,
    rng: ChaCha8Rng,
    scale: [f64; 4],
    next_s: f64,
}

impl Odometry {
    /// Sensors seeded by `seed`, first sample at `t0_s`.
    pub fn new(p: OdometryParams, seed: u64, t0_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scale = [0; 4].map(|_| {
            let n: f64 = StandardNormal.sample(&mut rng);
            1.0 + n * p.scale_error
        });
        Self {
            p,
            rng,
            scale,
            next_s: t0_s,
        }
    }

    /// The sample due up to `t_s`, if any.
    pub fn sample(&mut self, t_s: f64, ego: &EgoState) -> Option<OdometrySample> {
        if t_s + 1e-9 < self.next_s {
            return None;
        }
        self.next_s += 1.0 / self.p.rate_hz;
        let truth = ego.wheel_speeds(self.p.track_m, self.p.wheelbase_m);
        let mut out = [0.0; 4];
        for i in 0..4 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            out[i] = (truth[i] * self.scale[i] + n * self.p.speed_noise_mps).max(0.0);
        }
        let n: f64 = StandardNormal.sample(&mut self.rng);
        Some(OdometrySample {
            t_s,
            wheel_speeds_mps: out,
            steering_rad: ego.steering_rad + n * self.p.steering_noise_rad,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outer_wheels_turn_faster_in_a_left_turn() {
        let p = OdometryParams {
            rate_hz: 50.0,
            speed_noise_mps: 0.0,
            scale_error: 0.0,
            steering_noise_rad: 0.0,
            track_m: 1.53,
            wheelbase_m: 2.7,
        };
        let mut o = Odometry::new(p, 1, 0.0);
        let ego = EgoState {
            speed_mps: 5.0,
            yaw_rate_radps: 0.5,
            ..Default::default()
        };
        let s = o.sample(0.0, &ego).unwrap();
        let [fl, fr, rl, rr] = s.wheel_speeds_mps;
        assert!((rl - (5.0 - 0.5 * 0.765)).abs() < 1e-12 && (rr - (5.0 + 0.5 * 0.765)).abs() < 1e-12);
        assert!(fr > rr && fl > rl, "front wheels run on larger circles");
        assert!(o.sample(0.01, &ego).is_none(), "50 Hz");
        assert!(o.sample(0.02, &ego).is_some());
    }
}
