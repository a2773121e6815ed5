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

    /// Acceleration towards `target_mps` from `speed_mps` after `dt_s`.
    pub fn step(&mut self, dt_s: f64, target_mps: f64, speed_mps: f64) -> f64 {
        let e = target_mps - speed_mps;
        let lim = self.params.integral_limit_mps2;
        self.integral = (self.integral + self.params.ki_per_s2 * e * dt_s).clamp(-lim, lim);
        self.params.kp_per_s * e + self.integral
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
    fn converges_on_a_point_mass() {
        let mut pi = SpeedPi::new(SpeedPiParams {
            kp_per_s: 1.0,
            ki_per_s2: 0.3,
            integral_limit_mps2: 1.0,
        });
        let mut v = 0.0;
        for _ in 0..2000 {
            let a = pi.step(0.01, 4.0, v).clamp(-5.0, 2.0) - 0.1; // 0.1 m/s² drag
            v += a * 0.01;
        }
        assert!((v - 4.0).abs() < 0.02, "v {v}");
    }
}
