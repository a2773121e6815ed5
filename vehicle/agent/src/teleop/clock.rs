//! The tower's clock offset, estimated on the vehicle from the messages the
//! two sides already exchange (NTP's four timestamps, RFC 5905 §8):
//!
//! - `t1`: the vehicle's monotonic clock when it published a state,
//! - `t2`: the tower's wall clock when that state arrived,
//! - `t3`: the tower's wall clock when it sent the command echoing both,
//! - `t4`: the vehicle's monotonic clock when the command arrived.
//!
//! offset θ = ((t2 − t1) + (t3 − t4)) / 2 (tower clock minus vehicle clock),
//! round trip δ = (t4 − t1) − (t3 − t2). Whatever the split of δ between the
//! two directions, the true offset lies in θ ± δ/2, so the sample with the
//! smallest δ in a window is the best estimate and δ/2 its uncertainty (the
//! min-RTT filter). A sample whose interval does not overlap the estimate's
//! cannot be explained by delay: one of the clocks stepped. The window then
//! restarts from that sample, and until its uncertainty is back under the
//! configured bound the vehicle takes no command.
//!
//! Only the vehicle's monotonic clock is used on its side, so a step of the
//! vehicle's wall clock changes nothing here.
use std::collections::VecDeque;

/// Clock-offset estimation parameters (`[core.clock]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ClockParams {
    /// Samples older than this are forgotten, s.
    pub window_s: f64,
    /// Control is refused while the estimate's uncertainty exceeds this, ms.
    pub max_uncertainty_ms: f64,
    /// Drift both clocks may accumulate against each other, parts per million
    /// (widens an old sample's interval; crystal oscillators stay within 100).
    pub drift_ppm: f64,
}

/// One exchange.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    /// Vehicle time of receipt (t4), s.
    at_s: f64,
    /// θ, ns.
    offset_ns: i64,
    /// δ, ns (never negative).
    rtt_ns: i64,
}

/// The estimate in force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockEstimate {
    /// Tower clock minus vehicle monotonic clock, ns.
    pub offset_ns: i64,
    /// Half-width of the interval the true offset lies in, s.
    pub uncertainty_s: f64,
}

/// What adding a sample did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleOutcome {
    /// Consistent with the estimate (or the first one).
    Accepted,
    /// Inconsistent with the estimate: a clock stepped; the window restarted.
    Stepped,
    /// Not an exchange (no echo, or times that cannot be: rejected).
    Invalid,
}

/// Min-RTT filter over a sliding window of exchanges with one tower.
#[derive(Debug, Clone)]
pub struct ClockSync {
    p: ClockParams,
    samples: VecDeque<Sample>,
    steps: u64,
}

/// Largest number of samples kept (50 Hz commands over a 30 s window fit).
const CAPACITY: usize = 2048;

fn ns(s: f64) -> i64 {
    (s * 1e9).round() as i64
}

impl ClockSync {
    /// No samples yet.
    pub fn new(p: ClockParams) -> Self {
        Self {
            p,
            samples: VecDeque::new(),
            steps: 0,
        }
    }

    /// Clock steps detected so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Adds the exchange (`t1_s`, `t2_ns`, `t3_ns`, `t4_s`).
    pub fn add(&mut self, t1_s: f64, t2_ns: u64, t3_ns: u64, t4_s: f64) -> SampleOutcome {
        // A receipt time of 0 means the tower has seen no state yet.
        if !(t1_s >= 0.0 && t1_s <= t4_s) || t2_ns == 0 || t3_ns < t2_ns {
            return SampleOutcome::Invalid;
        }
        let (t1, t4) = (ns(t1_s), ns(t4_s));
        let (t2, t3) = (t2_ns as i64, t3_ns as i64);
        let rtt_ns = (t4 - t1) - (t3 - t2);
        if rtt_ns < 0 {
            // The tower held the state longer than the whole exchange took.
            return SampleOutcome::Invalid;
        }
        let offset_ns = ((t2 - t1) + (t3 - t4)) / 2;
        let s = Sample {
            at_s: t4_s,
            offset_ns,
            rtt_ns,
        };
        self.forget_before(t4_s - self.p.window_s);
        let outcome = match self.estimate(t4_s) {
            Some(e) => {
                let gap_s = (offset_ns - e.offset_ns).abs() as f64 * 1e-9;
                if gap_s > e.uncertainty_s + rtt_ns as f64 * 0.5e-9 {
                    self.samples.clear();
                    self.steps += 1;
                    SampleOutcome::Stepped
                } else {
                    SampleOutcome::Accepted
                }
            }
            None => SampleOutcome::Accepted,
        };
        if self.samples.len() == CAPACITY {
            self.samples.pop_front();
        }
        self.samples.push_back(s);
        outcome
    }

    fn forget_before(&mut self, t_s: f64) {
        while self.samples.front().is_some_and(|s| s.at_s < t_s) {
            self.samples.pop_front();
        }
    }

    /// The estimate at vehicle time `now_s`: the window's sample of least
    /// uncertainty (its half round trip plus the drift since it was taken).
    pub fn estimate(&self, now_s: f64) -> Option<ClockEstimate> {
        self.samples
            .iter()
            .filter(|s| s.at_s >= now_s - self.p.window_s)
            .map(|s| ClockEstimate {
                offset_ns: s.offset_ns,
                uncertainty_s: s.rtt_ns as f64 * 0.5e-9 + (now_s - s.at_s).max(0.0) * self.p.drift_ppm * 1e-6,
            })
            .min_by(|a, b| a.uncertainty_s.total_cmp(&b.uncertainty_s))
    }

    /// The estimate when it is good enough to take commands by.
    pub fn usable(&self, now_s: f64) -> Option<ClockEstimate> {
        self.estimate(now_s)
            .filter(|e| e.uncertainty_s * 1e3 <= self.p.max_uncertainty_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: ClockParams = ClockParams {
        window_s: 10.0,
        max_uncertainty_ms: 50.0,
        drift_ppm: 100.0,
    };
    /// Tower wall clock at vehicle time 0, ns.
    const OFFSET: i64 = 1_700_000_000_000_000_000;

    /// An exchange at vehicle time `t` with one-way delays `down` (state) and
    /// `up` (command), the tower holding the state `hold` s, its clock
    /// `off` ns ahead of the vehicle's.
    fn exchange(c: &mut ClockSync, t: f64, down: f64, hold: f64, up: f64, off: i64) -> SampleOutcome {
        let t2 = (off + ns(t + down)) as u64;
        let t3 = (off + ns(t + down + hold)) as u64;
        c.add(t, t2, t3, t + down + hold + up)
    }

    #[test]
    fn symmetric_delay_gives_the_offset() {
        let mut c = ClockSync::new(P);
        assert_eq!(
            exchange(&mut c, 1.0, 0.010, 0.005, 0.010, OFFSET),
            SampleOutcome::Accepted
        );
        let e = c.usable(1.025).unwrap();
        assert!((e.offset_ns - OFFSET).abs() < 1_000, "{e:?}");
        assert!((e.uncertainty_s - 0.010).abs() < 1e-6, "{e:?}");
    }

    #[test]
    fn min_rtt_sample_wins_and_the_truth_stays_inside() {
        let mut c = ClockSync::new(P);
        let delays = [(0.040, 0.080), (0.012, 0.011), (0.090, 0.010), (0.030, 0.200)];
        for (i, (down, up)) in delays.iter().enumerate() {
            assert_eq!(
                exchange(&mut c, 1.0 + i as f64 * 0.02, *down, 0.003, *up, OFFSET),
                SampleOutcome::Accepted
            );
            let e = c.estimate(1.5).unwrap();
            assert!(((e.offset_ns - OFFSET).abs() as f64) * 1e-9 <= e.uncertainty_s, "{e:?}");
        }
        let e = c.estimate(1.5).unwrap();
        assert!((e.uncertainty_s - 0.0115).abs() < 1e-4, "the 23 ms round trip: {e:?}");
    }

    #[test]
    fn asymmetric_delay_is_bounded_not_hidden() {
        // 300 ms up, nothing down: the estimate is off by 150 ms, and says so.
        let mut c = ClockSync::new(P);
        exchange(&mut c, 1.0, 0.0, 0.0, 0.300, OFFSET);
        let e = c.estimate(1.3).unwrap();
        assert!(((e.offset_ns - OFFSET) as f64 * 1e-9 + 0.150).abs() < 1e-6, "{e:?}");
        assert!((e.uncertainty_s - 0.150).abs() < 1e-6);
        assert!(c.usable(1.3).is_none(), "150 ms is beyond the 50 ms bound");
    }

    #[test]
    fn a_clock_step_restarts_the_window() {
        for step in [2_000_000_000i64, -2_000_000_000] {
            let mut c = ClockSync::new(P);
            for i in 0..50 {
                exchange(&mut c, 1.0 + i as f64 * 0.02, 0.010, 0.002, 0.010, OFFSET);
            }
            assert_eq!(
                exchange(&mut c, 2.0, 0.010, 0.002, 0.010, OFFSET + step),
                SampleOutcome::Stepped
            );
            assert_eq!(c.steps(), 1);
            let e = c.usable(2.03).unwrap();
            assert!((e.offset_ns - OFFSET - step).abs() < 1_000, "{e:?}");
            assert_eq!(
                exchange(&mut c, 2.02, 0.012, 0.002, 0.030, OFFSET + step),
                SampleOutcome::Accepted
            );
        }
    }

    #[test]
    fn old_samples_leave_the_window_and_drift_widens_them() {
        let mut c = ClockSync::new(P);
        exchange(&mut c, 1.0, 0.001, 0.0, 0.001, OFFSET);
        let fresh = c.estimate(1.002).unwrap().uncertainty_s;
        let later = c.estimate(9.0).unwrap().uncertainty_s;
        assert!(later > fresh + 7.9 * 100e-6, "{fresh} {later}");
        assert!(c.estimate(11.1).is_none(), "outside the 10 s window");
    }

    #[test]
    fn impossible_exchanges_are_invalid() {
        let mut c = ClockSync::new(P);
        assert_eq!(c.add(0.0, 0, 6, 1.0), SampleOutcome::Invalid, "no echo");
        assert_eq!(c.add(2.0, 5, 6, 1.0), SampleOutcome::Invalid, "echo from the future");
        assert_eq!(c.add(1.0, 7, 6, 2.0), SampleOutcome::Invalid, "sent before received");
        assert_eq!(
            c.add(1.0, 1_000_000_000, 3_000_000_000, 1.5),
            SampleOutcome::Invalid,
            "held 2 s in a 0.5 s exchange"
        );
        assert!(c.estimate(2.0).is_none());
    }
}
