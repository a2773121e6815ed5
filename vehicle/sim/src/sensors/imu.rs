//! IMU: specific force and angular rate in the vehicle frame (x forward,
//! y left, z up) with white noise, a turn-on bias plus a random-walk bias,
//! and road-roughness vibration.
//!
//! Vibration: the vertical body motion is a damped oscillator (natural
//! frequency `vibration_frequency_hz`, damping ratio `vibration_damping`)
//! driven by white noise whose strength grows with speed
//! (`roughness_mps2_per_mps`); its vertical acceleration adds to the specific
//! force and its rate, over half the wheelbase, to the pitch rate.
//!
//! Known limits: the kinematics are the rear axle's (no lever-arm terms), no
//! roll or pitch from cornering and braking, no scale-factor errors.
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::ego::EgoState;
pub use tandem_types::sensors::ImuSample;

/// Standard gravity, m/s².
const G_MPS2: f64 = 9.806_65;

/// IMU parameters (`[sim.sensors.imu]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ImuParams {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Accelerometer white noise, m/s² (1σ per sample).
    pub accel_noise_mps2: f64,
    /// Gyroscope white noise, rad/s (1σ per sample).
    pub gyro_noise_radps: f64,
    /// Accelerometer turn-on bias, m/s² (1σ).
    pub accel_bias_mps2: f64,
    /// Gyroscope turn-on bias, rad/s (1σ).
    pub gyro_bias_radps: f64,
    /// Accelerometer bias random walk, m/s² per √s.
    pub accel_bias_walk_mps2_per_sqrt_s: f64,
    /// Gyroscope bias random walk, rad/s per √s.
    pub gyro_bias_walk_radps_per_sqrt_s: f64,
    /// Body vibration natural frequency, Hz.
    pub vibration_frequency_hz: f64,
    /// Body vibration damping ratio.
    pub vibration_damping: f64,
    /// Vibration excitation per unit speed, m/s² per m/s.
    pub roughness_mps2_per_mps: f64,
    /// Wheelbase for the pitch-rate lever, metres: `sim.ego.wheelbase_m`,
    /// filled in by the agent's `VehicleConfig::load`.
    #[serde(skip_deserializing, default = "tandem_common::config::set_at_load")]
    pub wheelbase_m: f64,
}

/// The IMU.
#[derive(Debug, Clone)]
pub struct Imu {
    p: ImuParams,
    rng: ChaCha8Rng,
    accel_bias: [f64; 3],
    gyro_bias: [f64; 3],
    /// Vibration state: vertical displacement and rate.
    z: f64,
    zdot: f64,
    next_s: f64,
}

fn normal3(rng: &mut ChaCha8Rng, s: f64) -> [f64; 3] {
    let mut v = [0.0; 3];
    for x in &mut v {
        let n: f64 = StandardNormal.sample(rng);
        *x = n * s;
    }
    v
}

impl Imu {
    /// An IMU seeded by `seed`, first sample at `t0_s`.
    pub fn new(p: ImuParams, seed: u64, t0_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let accel_bias = normal3(&mut rng, p.accel_bias_mps2);
        let gyro_bias = normal3(&mut rng, p.gyro_bias_radps);
        Self {
            p,
            rng,
            accel_bias,
            gyro_bias,
            z: 0.0,
            zdot: 0.0,
            next_s: t0_s,
        }
    }

    /// Samples due up to `t_s` for the vehicle state `ego` (held over the step).
    pub fn sample(&mut self, t_s: f64, ego: &EgoState) -> Vec<ImuSample> {
        let period = 1.0 / self.p.rate_hz;
        let mut out = Vec::new();
        while self.next_s <= t_s + 1e-9 {
            let t = self.next_s;
            self.next_s += period;
            let w = 2.0 * std::f64::consts::PI * self.p.vibration_frequency_hz;
            let drive: f64 = StandardNormal.sample(&mut self.rng);
            let excitation = drive * self.p.roughness_mps2_per_mps * ego.speed_mps;
            let zddot = -2.0 * self.p.vibration_damping * w * self.zdot - w * w * self.z + excitation;
            // Semi-implicit Euler: stable for the oscillator at IMU rates.
            self.zdot += zddot * period;
            self.z += self.zdot * period;
            let walk_a = normal3(&mut self.rng, self.p.accel_bias_walk_mps2_per_sqrt_s * period.sqrt());
            let walk_g = normal3(&mut self.rng, self.p.gyro_bias_walk_radps_per_sqrt_s * period.sqrt());
            for i in 0..3 {
                self.accel_bias[i] += walk_a[i];
                self.gyro_bias[i] += walk_g[i];
            }
            let na = normal3(&mut self.rng, self.p.accel_noise_mps2);
            let ng = normal3(&mut self.rng, self.p.gyro_noise_radps);
            let f = [ego.accel_mps2, ego.lateral_accel_mps2, G_MPS2 + zddot];
            let r = [0.0, self.zdot / (0.5 * self.p.wheelbase_m), ego.yaw_rate_radps];
            out.push(ImuSample {
                t_s: t,
                specific_force_mps2: [0, 1, 2].map(|i| f[i] + self.accel_bias[i] + na[i]),
                angular_rate_radps: [0, 1, 2].map(|i| r[i] + self.gyro_bias[i] + ng[i]),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ImuParams {
        ImuParams {
            rate_hz: 200.0,
            accel_noise_mps2: 0.02,
            gyro_noise_radps: 0.001,
            accel_bias_mps2: 0.0,
            gyro_bias_radps: 0.0,
            accel_bias_walk_mps2_per_sqrt_s: 0.0,
            gyro_bias_walk_radps_per_sqrt_s: 0.0,
            vibration_frequency_hz: 1.5,
            vibration_damping: 0.3,
            roughness_mps2_per_mps: 0.05,
            wheelbase_m: 2.7,
        }
    }

    fn vertical_std(speed: f64) -> f64 {
        let mut imu = Imu::new(params(), 2, 0.0);
        let ego = EgoState {
            speed_mps: speed,
            yaw_rate_radps: 0.1,
            accel_mps2: 1.0,
            ..Default::default()
        };
        let mut zs = Vec::new();
        let mut t = 0.0;
        for _ in 0..2000 {
            t += 0.01;
            for s in imu.sample(t, &ego) {
                zs.push(s.specific_force_mps2[2]);
                assert!((s.specific_force_mps2[0] - 1.0).abs() < 0.1);
                assert!((s.angular_rate_radps[2] - 0.1).abs() < 0.01);
            }
        }
        assert_eq!(zs.len(), 4001, "200 Hz from 0 to 20 s inclusive");
        let mean = zs.iter().sum::<f64>() / zs.len() as f64;
        assert!((mean - G_MPS2).abs() < 0.05, "reads +g at rest: {mean}");
        (zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / zs.len() as f64).sqrt()
    }

    #[test]
    fn reads_gravity_and_motion_and_vibrates_with_speed() {
        let still = vertical_std(0.0);
        let moving = vertical_std(10.0);
        assert!((still - 0.02).abs() < 0.005, "noise only at standstill: {still}");
        assert!(moving > 3.0 * still, "road vibration at 10 m/s: {moving} vs {still}");
    }
}
