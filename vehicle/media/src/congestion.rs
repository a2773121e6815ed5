//! From the congestion controller's estimate to encoder settings.
//!
//! GCC (delay-based and loss-based, fed by TWCC) estimates what the path
//! carries for all cameras together. Each camera gets an equal share,
//! clamped to its bounds. When the share stays below the per-camera floor,
//! the [`QualityLadder`] steps down: first half the frame rate (a remote
//! driver keeps the full field of view), then half the resolution. It steps
//! back up only when the share has been comfortably above the floor of the
//! level above for a while, so a noisy estimate does not flap.
use super::config::BitrateConfig;

/// One rung of the ladder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Level {
    /// Divides the configured frame rate.
    pub fps_divisor: u32,
    /// Divides the configured width and height.
    pub size_divisor: u32,
}

/// Rungs, best first.
pub const LEVELS: [Level; 3] = [
    Level {
        fps_divisor: 1,
        size_divisor: 1,
    },
    Level {
        fps_divisor: 2,
        size_divisor: 1,
    },
    Level {
        fps_divisor: 2,
        size_divisor: 2,
    },
];

/// Per-camera encoder target and ladder level, from the total estimate.
#[derive(Debug, Clone)]
pub struct QualityLadder {
    cfg: BitrateConfig,
    level: usize,
    /// Since when the share has asked for a step, and which way.
    pending: Option<(f64, bool)>,
}

/// What the encoders should do now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderTarget {
    /// Per-camera bitrate, bit/s.
    pub bitrate_bps: u64,
    /// Index into [`LEVELS`].
    pub level: usize,
}

impl QualityLadder {
    /// Starts at the best level.
    pub fn new(cfg: BitrateConfig) -> Self {
        Self {
            cfg,
            level: 0,
            pending: None,
        }
    }

    /// The floor of `level`, bit/s: each step down halves what the encoder needs.
    fn floor_bps(&self, level: usize) -> f64 {
        f64::from(self.cfg.camera_floor_kbps) * 1000.0 / f64::from(1u32 << level)
    }

    /// The video budget per camera, bit/s, out of the total estimate.
    pub fn share_bps(&self, estimate_bps: f64, cameras: usize) -> f64 {
        estimate_bps * self.cfg.video_fraction / cameras.max(1) as f64
    }

    /// Updates with the total estimate `estimate_bps` for `cameras` cameras at time `t_s`.
    pub fn update(&mut self, t_s: f64, estimate_bps: f64, cameras: usize) -> EncoderTarget {
        let share = self.share_bps(estimate_bps, cameras);
        let down = self.level + 1 < LEVELS.len() && share < self.floor_bps(self.level);
        let up = self.level > 0 && share > self.cfg.step_up_factor * self.floor_bps(self.level - 1);
        match (down, up) {
            (true, _) | (_, true) => {
                let dir_down = down;
                match self.pending {
                    Some((since, d)) if d == dir_down => {
                        if t_s - since >= self.cfg.step_hold_s {
                            self.level = if dir_down { self.level + 1 } else { self.level - 1 };
                            self.pending = None;
                        }
                    }
                    _ => self.pending = Some((t_s, dir_down)),
                }
            }
            _ => self.pending = None,
        }
        let lo = self.share_bps(f64::from(self.cfg.min_kbps) * 1000.0, cameras);
        let hi = f64::from(self.cfg.camera_max_kbps) * 1000.0;
        EncoderTarget {
            bitrate_bps: share.clamp(lo.min(hi), hi) as u64,
            level: self.level,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> BitrateConfig {
        BitrateConfig {
            start_kbps: 1500,
            min_kbps: 150,
            max_kbps: 9000,
            camera_floor_kbps: 300,
            camera_max_kbps: 2500,
            step_up_factor: 1.5,
            step_hold_s: 1.0,
            video_fraction: 0.75,
            max_backlog_ms: 300,
        }
    }

    #[test]
    fn share_is_split_and_clamped() {
        let mut l = QualityLadder::new(cfg());
        let t = l.update(0.0, 4_000_000.0, 3);
        assert_eq!(
            t,
            EncoderTarget {
                bitrate_bps: 1_000_000,
                level: 0
            }
        );
        assert_eq!(l.update(0.1, 30e6, 3).bitrate_bps, 2_500_000);
    }

    #[test]
    fn steps_down_after_the_hold_and_back_up_with_hysteresis() {
        let mut l = QualityLadder::new(cfg());
        // 3 cameras at 600 kbit/s total: 200 kbit/s each, below the 300 floor.
        assert_eq!(l.update(0.0, 800e3, 3).level, 0);
        assert_eq!(l.update(0.5, 800e3, 3).level, 0);
        assert_eq!(l.update(1.0, 800e3, 3).level, 1);
        // 200 > 150 (floor of level 1): stays.
        assert_eq!(l.update(5.0, 800e3, 3).level, 1);
        // 100 kbit/s each: below 150, held for 1 s: half resolution.
        l.update(6.0, 400e3, 3);
        assert_eq!(l.update(7.1, 400e3, 3).level, 2);
        // Recovers to 400 each (> 1.5 × 150): level 1 after the hold, not at once.
        assert_eq!(l.update(8.0, 1.6e6, 3).level, 2);
        assert_eq!(l.update(9.0, 1.6e6, 3).level, 1);
        // 400 is not > 1.5 × 300: stays at level 1.
        assert_eq!(l.update(20.0, 1.6e6, 3).level, 1);
        assert_eq!(l.update(21.0, 2e6, 3).level, 1);
        assert_eq!(l.update(22.0, 2e6, 3).level, 0);
    }

    #[test]
    fn a_flapping_estimate_does_not_step() {
        let mut l = QualityLadder::new(cfg());
        for i in 0..40 {
            let e = if i % 2 == 0 { 800e3 } else { 1.6e6 };
            assert_eq!(l.update(i as f64 * 0.3, e, 3).level, 0);
        }
    }
}
