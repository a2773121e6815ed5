//! Speed PI controller with acceleration output and integrator clamping.

/// Speed PI gains and limits.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedPiParams {
    /// Proportional gain, (m/s²) per (m/s).
    pub kp_per_s: f64,
    /// Integral gain, (m/s²) per (m/s·s).
    pub ki_per_s2: f64,
    /// Integrator contribution bound, m/s².
    pub integral_limit_mps2: f64,
    /// Largest acceleration output, m/s².
    pub max_accel_mps2: f64,
    /// Largest deceleration output (positive), m/s².
    pub max_decel_mps2: f64,
}

/// Speed PI state.
#[derive(Debug, Clone)]
pub struct SpeedPi {
    params: SpeedPiParams,
    integral: f64,
}

impl SpeedPi {
    /// New controller with a zero integrator.
    pub fn new(params: SpeedPiParams) -> Self {
        Self { params, integral: 0.0 }
    }

    /// Acceleration towards `target_mps` from `speed_mps` after `dt_s`,
    /// within the output limits. The integrator stops while the output is
    /// saturated in the direction of the error (anti-windup), so a long
    /// full-throttle start does not overshoot the target speed.
    pub fn step(&mut self, dt_s: f64, target_mps: f64, speed_mps: f64) -> f64 {
        let p = &self.params;
        let e = target_mps - speed_mps;
        let unclamped = p.kp_per_s * e + self.integral;
        let saturated = (unclamped > p.max_accel_mps2 && e > 0.0) || (unclamped < -p.max_decel_mps2 && e < 0.0);
        if !saturated {
            let lim = p.integral_limit_mps2;
            self.integral = (self.integral + p.ki_per_s2 * e * dt_s).clamp(-lim, lim);
        }
        (p.kp_per_s * e + self.integral).clamp(-p.max_decel_mps2, p.max_accel_mps2)
    }

    /// Clears the integrator (after a mode change).
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_on_a_point_mass_without_overshoot() {
        let mut pi = SpeedPi::new(SpeedPiParams {
            kp_per_s: 1.2,
            ki_per_s2: 0.3,
            integral_limit_mps2: 1.0,
            max_accel_mps2: 2.0,
            max_decel_mps2: 5.0,
        });
        let (mut v, mut peak) = (0.0f64, 0.0f64);
        for _ in 0..3000 {
            let a = pi.step(0.01, 4.0, v) - 0.1; // 0.1 m/s² drag
            v += a * 0.01;
            peak = peak.max(v);
        }
        assert!((v - 4.0).abs() < 0.02, "v {v}");
        assert!(peak < 4.0 * 1.05, "overshoot to {peak}");
    }
}
