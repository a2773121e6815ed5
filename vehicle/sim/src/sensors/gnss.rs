//! GNSS receiver: position of the antenna with white noise, a slowly
//! wandering bias (first-order Gauss–Markov), random dropouts, and degraded
//! zones (urban canyons near buildings) where the noise grows and fixes drop
//! more often.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tandem_common::geometry::{Pose2, Vec2};
use tandem_common::lanelet2::point_in_polygon;
pub use tandem_types::sensors::{FixQuality, GnssFix};

/// GNSS parameters (`[sim.sensors.gnss]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GnssParams {
    /// Fix rate, Hz.
    pub rate_hz: f64,
    /// White position noise per axis, metres (1σ).
    pub noise_m: f64,
    /// Stationary standard deviation of the bias per axis, metres.
    pub bias_m: f64,
    /// Correlation time of the bias, seconds.
    pub bias_time_constant_s: f64,
    /// Probability that a fix is missing.
    pub dropout_probability: f64,
    /// Noise multiplier inside degraded zones.
    pub degraded_noise_factor: f64,
    /// Dropout probability inside degraded zones.
    pub degraded_dropout_probability: f64,
    /// Antenna ahead of the rear axle, metres.
    pub antenna_x_m: f64,
}

/// A region of degraded reception (an urban canyon).
#[derive(Debug, Clone, PartialEq)]
pub struct GnssDegradedZone {
    /// Its outline in the plane.
    pub polygon: Vec<Vec2>,
    /// A constant offset of every fix inside (multipath), metres; its
    /// direction is drawn per zone.
    pub multipath_bias_m: f64,
    /// No fix at all inside.
    pub outage: bool,
}

/// The receiver.
#[derive(Debug, Clone)]
pub struct Gnss {
    p: GnssParams,
    zones: Vec<GnssDegradedZone>,
    /// Each zone's multipath offset.
    multipath: Vec<Vec2>,
    bias: Vec2,
    rng: ChaCha8Rng,
    next_s: f64,
}

impl Gnss {
    /// A receiver with degraded `zones` (polygons), seeded by `seed`.
    pub fn new(p: GnssParams, zones: Vec<GnssDegradedZone>, seed: u64, t0_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let bias = Vec2::new(StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng)).scale(p.bias_m);
        // Its own stream, so zones without multipath keep the draws above.
        let mut mp = ChaCha8Rng::seed_from_u64(seed ^ 0x6d75_6c74_6970_6174);
        let multipath = zones
            .iter()
            .map(|z| {
                let a: f64 = mp.gen_range(0.0..std::f64::consts::TAU);
                Vec2::new(a.cos(), a.sin()).scale(z.multipath_bias_m)
            })
            .collect();
        Self {
            p,
            zones,
            multipath,
            bias,
            rng,
            next_s: t0_s,
        }
    }

    /// Fixes due up to `t_s` with the vehicle at `ego` (rear axle).
    pub fn sample(&mut self, t_s: f64, ego: Pose2) -> Option<GnssFix> {
        if t_s + 1e-9 < self.next_s {
            return None;
        }
        let period = 1.0 / self.p.rate_hz;
        self.next_s += period;
        let a = ego
            .p
            .plus(Vec2::new(ego.yaw.cos(), ego.yaw.sin()).scale(self.p.antenna_x_m));
        let zone = self.zones.iter().position(|z| point_in_polygon(a, &z.polygon));
        let degraded = zone.is_some();
        // Gauss–Markov bias: exact discretisation of dx = -x/τ dt + σ√(2/τ) dW.
        let phi = (-period / self.p.bias_time_constant_s).exp();
        let q = self.p.bias_m * (1.0 - phi * phi).sqrt();
        let w = Vec2::new(
            StandardNormal.sample(&mut self.rng),
            StandardNormal.sample(&mut self.rng),
        );
        self.bias = self.bias.scale(phi).plus(w.scale(q));
        let n = Vec2::new(
            StandardNormal.sample(&mut self.rng),
            StandardNormal.sample(&mut self.rng),
        );
        let u: f64 = self.rng.gen();
        let (factor, drop_p, quality) = if degraded {
            (
                self.p.degraded_noise_factor,
                self.p.degraded_dropout_probability,
                FixQuality::Degraded,
            )
        } else {
            (1.0, self.p.dropout_probability, FixQuality::Nominal)
        };
        if u < drop_p || zone.is_some_and(|z| self.zones[z].outage) {
            return None;
        }
        let sigma = self.p.noise_m * factor;
        let multipath = zone.map_or(Vec2::default(), |z| self.multipath[z]);
        let m = a.plus(self.bias.scale(factor)).plus(multipath).plus(n.scale(sigma));
        Some(GnssFix {
            t_s,
            x_m: m.x,
            y_m: m.y,
            // The receiver does not know about the multipath offset.
            std_m: (sigma * sigma + (self.p.bias_m * factor).powi(2)).sqrt(),
            quality,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> GnssParams {
        GnssParams {
            rate_hz: 10.0,
            noise_m: 0.02,
            bias_m: 0.05,
            bias_time_constant_s: 60.0,
            dropout_probability: 0.0,
            degraded_noise_factor: 20.0,
            degraded_dropout_probability: 0.3,
            antenna_x_m: 1.0,
        }
    }

    fn errors(zone: bool) -> (f64, usize) {
        let zones = if zone { vec![square(0.0, false)] } else { vec![] };
        let mut g = Gnss::new(params(), zones, 4, 0.0);
        let (mut sq, mut n) = (0.0, 0);
        for k in 0..2000 {
            if let Some(f) = g.sample(k as f64 * 0.1, Pose2::default()) {
                sq += (f.x_m - 1.0).powi(2) + f.y_m.powi(2);
                n += 1;
            }
        }
        ((sq / n as f64).sqrt(), n)
    }

    fn square(multipath_bias_m: f64, outage: bool) -> GnssDegradedZone {
        GnssDegradedZone {
            polygon: vec![
                Vec2::new(-10.0, -10.0),
                Vec2::new(10.0, -10.0),
                Vec2::new(10.0, 10.0),
                Vec2::new(-10.0, 10.0),
            ],
            multipath_bias_m,
            outage,
        }
    }

    /// A multipath zone offsets every fix by its bias; an outage zone gives
    /// none.
    #[test]
    fn canyons_offset_or_lose_the_fixes() {
        let mean_offset = |z: GnssDegradedZone| {
            let mut g = Gnss::new(params(), vec![z], 4, 0.0);
            let fixes: Vec<_> = (0..1000)
                .filter_map(|k| g.sample(k as f64 * 0.1, Pose2::default()))
                .collect();
            let n = fixes.len() as f64;
            let mean = fixes.iter().fold(Vec2::default(), |a, f| {
                a.plus(Vec2::new(f.x_m - 1.0, f.y_m).scale(1.0 / n))
            });
            (fixes.len(), mean.norm())
        };
        let (n, offset) = mean_offset(square(4.0, false));
        assert!(n > 500);
        assert!((offset - 4.0).abs() < 1.0, "mean offset {offset} m");
        assert_eq!(mean_offset(square(0.0, true)).0, 0);
    }

    #[test]
    fn accuracy_degrades_inside_zones() {
        let (open, n_open) = errors(false);
        let (urban, n_urban) = errors(true);
        assert_eq!(n_open, 2000);
        assert!(open < 0.2, "open-sky rms {open}");
        assert!(urban > 5.0 * open, "urban rms {urban} vs open {open}");
        assert!(
            (1200..1600).contains(&n_urban),
            "{n_urban} fixes of 2000 with 30 % dropouts"
        );
    }
}
