//! Synthetic cabin sound tied to the vehicle's speed: what the tower hears
//! when no microphone is configured. Pure and deterministic by seed: the
//! caller asks for the next block of samples and gives the current speed.
//!
//! Two sources, summed and saturated to mono S16:
//! - **engine**: the firing frequency and three harmonics. The firing
//!   frequency rises linearly with speed (a continuously variable
//!   transmission, as in the Prius class: no gear steps). One phase
//!   accumulator carries across calls, so blocks join without a click.
//! - **road noise**: white Gaussian noise through a two-pole low-pass, its
//!   RMS proportional to speed (tyre and road noise dominate a cabin at
//!   urban speeds and sit at low frequencies).
//!
//! Within a block the speed ramps linearly from the previous call's value to
//! the new one, so a speed step neither clicks nor changes pitch abruptly.
//!
//! Known limits: no load dependence (accelerating sounds like cruising), no
//! wind noise, no idle-stop of a hybrid (the engine always runs), no spatial
//! or cabin resonance model.
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Parameters of the synthetic cabin sound (levels as fractions of full scale).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct CabinAudioParams {
    /// Output sample rate, Hz.
    pub sample_rate_hz: u32,
    /// Engine firing frequency at standstill, Hz.
    pub idle_engine_hz: f64,
    /// Rise of the firing frequency with speed, Hz per m/s.
    pub engine_hz_per_mps: f64,
    /// Peak amplitude of the firing-frequency tone at standstill, fraction of full scale.
    pub engine_level: f64,
    /// Rise of that amplitude with speed, fraction of full scale per m/s.
    pub engine_level_per_mps: f64,
    /// Amplitudes of the firing frequency and its 2nd, 3rd and 4th
    /// harmonics, relative to the firing-frequency tone.
    pub harmonic_levels: [f64; 4],
    /// RMS of the road noise, fraction of full scale per m/s.
    pub road_noise_rms_per_mps: f64,
    /// Corner frequency of each of the road noise's two one-pole low-passes, Hz.
    pub road_noise_cutoff_hz: f64,
}

impl Default for CabinAudioParams {
    fn default() -> Self {
        Self {
            // Opus's native rate: no resampling before the encoder.
            sample_rate_hz: 48_000,
            // A four-stroke four-cylinder engine fires twice per revolution:
            // 800 rpm idle → 800 / 60 · 2 ≈ 27 Hz.
            idle_engine_hz: 27.0,
            // ≈ 2000 rpm (67 Hz) at 10 m/s, ≈ 4400 rpm (147 Hz) at 30 m/s.
            engine_hz_per_mps: 4.0,
            engine_level: 0.12,
            engine_level_per_mps: 0.004,
            harmonic_levels: [1.0, 0.5, 0.25, 0.12],
            // 0.05 RMS at 10 m/s, 0.15 at 30 m/s: peaks stay below full scale.
            road_noise_rms_per_mps: 0.005,
            road_noise_cutoff_hz: 300.0,
        }
    }
}

/// Parameters that cannot make sound.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CabinAudioError {
    /// A field is out of range.
    #[error("cabin audio: {field} = {value} {why}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The range it must be in.
        why: &'static str,
    },
}

/// Harmonics at or above this fraction of the sample rate are left out:
/// they would alias (the Nyquist limit is 0.5).
const MAX_TONE_FRACTION_OF_RATE: f64 = 0.45;
/// Full scale of S16.
const FULL_SCALE: f64 = 32767.0;

impl CabinAudioParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), CabinAudioError> {
        let invalid = |field, value, why| Err(CabinAudioError::Invalid { field, value, why });
        let rate = f64::from(self.sample_rate_hz);
        if self.sample_rate_hz == 0 {
            return invalid("sample_rate_hz", rate, "must be positive");
        }
        if !(self.idle_engine_hz.is_finite() && self.idle_engine_hz > 0.0) {
            return invalid("idle_engine_hz", self.idle_engine_hz, "must be positive");
        }
        if !(self.road_noise_cutoff_hz > 0.0 && self.road_noise_cutoff_hz < 0.5 * rate) {
            return invalid(
                "road_noise_cutoff_hz",
                self.road_noise_cutoff_hz,
                "must be between 0 and half the sample rate",
            );
        }
        let non_negative = [
            ("engine_hz_per_mps", self.engine_hz_per_mps),
            ("engine_level", self.engine_level),
            ("engine_level_per_mps", self.engine_level_per_mps),
            ("road_noise_rms_per_mps", self.road_noise_rms_per_mps),
        ]
        .into_iter()
        .chain(self.harmonic_levels.iter().map(|v| ("harmonic_levels", *v)));
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return invalid(field, value, "must be finite and not negative");
            }
        }
        Ok(())
    }
}

/// The cabin sound generator.
#[derive(Debug, Clone)]
pub struct CabinAudio {
    params: CabinAudioParams,
    rng: ChaCha8Rng,
    /// Phase of the firing frequency, cycles in [0, 1).
    phase_cycles: f64,
    /// Speed at the end of the last block, m/s (`None` before the first).
    last_speed_mps: Option<f64>,
    /// States of the two low-pass stages.
    low_pass: [f64; 2],
    /// Coefficient of each one-pole stage.
    alpha: f64,
    /// Gain that brings the filtered unit-variance noise back to unit RMS.
    noise_gain: f64,
}

impl CabinAudio {
    /// A generator drawing its road noise from `seed`.
    ///
    /// # Panics
    /// If `params` fail [`CabinAudioParams::validate`]; use
    /// [`try_new`](Self::try_new) for parameters from a file.
    pub fn new(params: CabinAudioParams, seed: u64) -> Self {
        match Self::try_new(params, seed) {
            Ok(a) => a,
            Err(e) => panic!("{e}"),
        }
    }

    /// A generator drawing its road noise from `seed`, or why `params` cannot be used.
    pub fn try_new(params: CabinAudioParams, seed: u64) -> Result<Self, CabinAudioError> {
        params.validate()?;
        let rate = f64::from(params.sample_rate_hz);
        let alpha = 1.0 - (-std::f64::consts::TAU * params.road_noise_cutoff_hz / rate).exp();
        // Two identical one-pole stages: impulse response h[n] = α²(n+1)βⁿ,
        // β = 1 − α, so Σh² = α⁴(1 + β²)/(1 − β²)³ (closed form of Σ(n+1)²xⁿ).
        let b2 = (1.0 - alpha).powi(2);
        let energy = alpha.powi(4) * (1.0 + b2) / (1.0 - b2).powi(3);
        Ok(Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(seed),
            phase_cycles: 0.0,
            last_speed_mps: None,
            low_pass: [0.0; 2],
            alpha,
            noise_gain: 1.0 / energy.sqrt(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &CabinAudioParams {
        &self.params
    }

    /// Fills `out` with the next mono S16 samples at `speed_mps` (its
    /// magnitude; not finite counts as standstill), ramping from the previous
    /// call's speed. Values beyond full scale saturate.
    pub fn fill(&mut self, speed_mps: f64, out: &mut [i16]) {
        let target = if speed_mps.is_finite() { speed_mps.abs() } else { 0.0 };
        let start = self.last_speed_mps.unwrap_or(target);
        self.last_speed_mps = Some(target);
        let p = self.params;
        let rate = f64::from(p.sample_rate_hz);
        let n = out.len();
        for (k, sample) in out.iter_mut().enumerate() {
            let v = start + (target - start) * (k + 1) as f64 / n as f64;
            let f = p.idle_engine_hz + p.engine_hz_per_mps * v;
            let level = p.engine_level + p.engine_level_per_mps * v;
            let mut engine = 0.0;
            for (h, a) in p.harmonic_levels.iter().enumerate() {
                let order = (h + 1) as f64;
                if order * f < MAX_TONE_FRACTION_OF_RATE * rate {
                    engine += a * (std::f64::consts::TAU * order * self.phase_cycles).sin();
                }
            }
            self.phase_cycles = (self.phase_cycles + f / rate).fract();

            let white: f64 = StandardNormal.sample(&mut self.rng);
            self.low_pass[0] += self.alpha * (white - self.low_pass[0]);
            self.low_pass[1] += self.alpha * (self.low_pass[0] - self.low_pass[1]);
            let road = p.road_noise_rms_per_mps * v * self.noise_gain * self.low_pass[1];

            let x = (level * engine + road) * FULL_SCALE;
            *sample = x.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SECOND: usize = 48_000;

    fn block(audio: &mut CabinAudio, speed_mps: f64, n: usize) -> Vec<i16> {
        let mut out = vec![0; n];
        audio.fill(speed_mps, &mut out);
        out
    }

    fn rms(x: &[i16]) -> f64 {
        (x.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
    }

    /// Power at `hz` (Goertzel).
    fn goertzel(x: &[i16], hz: f64, rate: f64) -> f64 {
        let w = 2.0 * (std::f64::consts::TAU * hz / rate).cos();
        let (mut s1, mut s2) = (0.0, 0.0);
        for v in x {
            let s = f64::from(*v) + w * s1 - s2;
            s2 = s1;
            s1 = s;
        }
        s1 * s1 + s2 * s2 - w * s1 * s2
    }

    /// The strongest frequency between 10 and 400 Hz, 1 Hz steps.
    fn dominant_hz(x: &[i16]) -> f64 {
        (10..=400)
            .map(f64::from)
            .max_by(|a, b| goertzel(x, *a, 48_000.0).total_cmp(&goertzel(x, *b, 48_000.0)))
            .unwrap()
    }

    #[test]
    fn cabin_audio_is_deterministic_by_seed() {
        let p = CabinAudioParams::default();
        let (mut a, mut b, mut c) = (CabinAudio::new(p, 3), CabinAudio::new(p, 3), CabinAudio::new(p, 4));
        let x = block(&mut a, 12.0, 4800);
        assert_eq!(x, block(&mut b, 12.0, 4800));
        assert_ne!(x, block(&mut c, 12.0, 4800), "another seed, other road noise");
    }

    #[test]
    fn cabin_audio_is_louder_at_speed() {
        let p = CabinAudioParams::default();
        let still = rms(&block(&mut CabinAudio::new(p, 1), 0.0, SECOND));
        let moving = rms(&block(&mut CabinAudio::new(p, 1), 10.0, SECOND));
        assert!(moving > 1.3 * still, "RMS {moving} at 10 m/s vs {still} at rest");
        assert!(still > 0.0, "the engine idles");
    }

    #[test]
    fn cabin_audio_pitch_rises_with_speed() {
        let p = CabinAudioParams::default();
        let mut last = 0.0;
        for v in [0.0, 5.0, 10.0, 20.0] {
            let mut a = CabinAudio::new(p, 9);
            let f = dominant_hz(&block(&mut a, v, SECOND / 2));
            let expected = p.idle_engine_hz + p.engine_hz_per_mps * v;
            assert!((f - expected).abs() <= 2.0, "{v} m/s: {f} Hz, firing at {expected} Hz");
            assert!(f > last, "{v} m/s: {f} Hz not above {last} Hz");
            last = f;
        }
    }

    #[test]
    fn cabin_audio_blocks_join_without_a_jump() {
        // Constant speed: any block split gives the same samples.
        let p = CabinAudioParams::default();
        let whole = block(&mut CabinAudio::new(p, 5), 8.0, 4800);
        let mut split = CabinAudio::new(p, 5);
        let parts: Vec<i16> = [480, 1000, 7, 3313]
            .iter()
            .flat_map(|n| block(&mut split, 8.0, *n))
            .collect();
        assert_eq!(whole, parts);

        // Changing speed, engine only: the step across a block boundary is no
        // larger than the steps inside the blocks.
        let tone = CabinAudioParams {
            road_noise_rms_per_mps: 0.0,
            ..p
        };
        let mut a = CabinAudio::new(tone, 5);
        let mut x = Vec::new();
        let mut boundaries = Vec::new();
        for v in [0.0, 3.0, 9.0, 15.0, 4.0, 20.0] {
            boundaries.push(x.len());
            x.extend(block(&mut a, v, 960));
        }
        let step = |k: usize| (i32::from(x[k]) - i32::from(x[k - 1])).abs();
        let inside = (1..x.len())
            .filter(|k| !boundaries.contains(k))
            .map(step)
            .max()
            .unwrap();
        for k in boundaries.into_iter().skip(1) {
            assert!(step(k) <= inside, "step {} at sample {k} vs {inside} inside", step(k));
        }
    }

    #[test]
    fn cabin_audio_saturates_instead_of_wrapping() {
        let loud = CabinAudioParams {
            engine_level: 10.0,
            harmonic_levels: [1.0, 0.0, 0.0, 0.0],
            road_noise_rms_per_mps: 0.0,
            ..Default::default()
        };
        let x = block(&mut CabinAudio::new(loud, 1), 0.0, SECOND / 10);
        assert_eq!(x.iter().max(), Some(&i16::MAX));
        assert_eq!(x.iter().min(), Some(&i16::MIN));
        // A wrap would jump by nearly 65536 in one sample; the clipped 27 Hz
        // sine moves at most ≈ 10 · 2π · 27 / 48000 · 32767 ≈ 1160 per sample.
        assert!(x.windows(2).all(|w| (i32::from(w[1]) - i32::from(w[0])).abs() < 2000));
    }

    #[test]
    fn cabin_audio_rejects_bad_params_and_odd_speeds() {
        let ok = CabinAudioParams::default();
        for bad in [
            CabinAudioParams {
                sample_rate_hz: 0,
                ..ok
            },
            CabinAudioParams {
                road_noise_cutoff_hz: 24_000.0,
                ..ok
            },
            CabinAudioParams {
                idle_engine_hz: 0.0,
                ..ok
            },
            CabinAudioParams {
                engine_level: f64::NAN,
                ..ok
            },
            CabinAudioParams {
                harmonic_levels: [1.0, -0.5, 0.0, 0.0],
                ..ok
            },
        ] {
            assert!(CabinAudio::try_new(bad, 0).is_err(), "{bad:?}");
        }
        let mut a = CabinAudio::new(ok, 0);
        let x = block(&mut a, f64::NAN, 480);
        assert!(x.iter().any(|v| *v != 0), "not finite: idles");
        block(&mut a, -5.0, 480);
        block(&mut a, 5.0, 0); // an empty block is fine
        let p: CabinAudioParams = toml::from_str("engine_level = 0.2").unwrap();
        assert_eq!(p.engine_level, 0.2);
        assert_eq!(p.sample_rate_hz, 48_000);
        assert!(toml::from_str::<CabinAudioParams>("volume = 1").is_err());
    }
}
