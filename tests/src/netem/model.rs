//! The per-direction link model, pure and deterministic: given a packet's
//! arrival time and size, decide whether it is lost and when it leaves.
//!
//! Order of the stages, as in a real path: outage (the link is down: lost),
//! random loss (Bernoulli or Gilbert–Elliott bursts), the bottleneck queue
//! (token-bucket rate or a mahimahi trace of delivery opportunities, with a
//! bounded queue: tail drop), then propagation delay plus jitter. Without
//! reordering a packet never leaves before the one in front of it.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random loss.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Loss {
    /// No random loss.
    None,
    /// Each packet lost with probability `p`.
    Bernoulli {
        /// Loss probability.
        p: f64,
    },
    /// Two-state Markov bursts: per packet, good→bad with `p_good_bad`,
    /// bad→good with `p_bad_good`; loss probability `loss_good` / `loss_bad`.
    GilbertElliott {
        /// Good → bad transition probability per packet.
        p_good_bad: f64,
        /// Bad → good transition probability per packet.
        p_bad_good: f64,
        /// Loss probability in the good state.
        loss_good: f64,
        /// Loss probability in the bad state.
        loss_bad: f64,
    },
}

/// The bottleneck.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Rate {
    /// No rate limit.
    Unlimited,
    /// Token bucket at `mbps` with `burst_bytes` of tokens.
    TokenBucket {
        /// Rate, Mbit/s.
        mbps: f64,
        /// Bucket depth, bytes.
        burst_bytes: f64,
    },
    /// A rate that falls linearly from `start_mbps` to `end_mbps` over
    /// `over_s` seconds, then holds (token bucket, `burst_bytes`).
    Ramp {
        /// Initial rate, Mbit/s.
        start_mbps: f64,
        /// Final rate, Mbit/s.
        end_mbps: f64,
        /// Duration of the ramp, s.
        over_s: f64,
        /// Bucket depth, bytes.
        burst_bytes: f64,
    },
    /// mahimahi trace: each line a millisecond at which 1500 bytes may
    /// cross (one full packet, or several smaller ones, as in mahimahi's
    /// link queue); the trace repeats.
    Trace {
        /// Trace file (resolved by the profile loader).
        file: std::path::PathBuf,
    },
}

/// The shape of the jitter: every draw has zero mean and unit standard
/// deviation before it is scaled by `jitter_ms` and clipped at ±3σ (the
/// names and shapes of netem's delay distributions).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JitterDistribution {
    /// Gaussian.
    #[default]
    Normal,
    /// Flat over ±√3σ.
    Uniform,
    /// Pareto with shape 3, shifted to zero mean: most packets a little
    /// early, a long tail of late ones (a scheduler's bursts).
    Pareto,
    /// netem's mix: ¼ normal + ¾ Pareto, rescaled to unit σ.
    ParetoNormal,
}

/// Shape of the Pareto draws: the lowest whose variance is finite.
const PARETO_SHAPE: f64 = 3.0;

impl JitterDistribution {
    /// One zero-mean, unit-σ draw.
    pub fn sample(self, rng: &mut impl Rng) -> f64 {
        let normal =
            |rng: &mut dyn rand::RngCore| -> f64 { rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng) };
        // Pareto(shape a, scale 1): mean a/(a-1), variance a/((a-1)²(a-2)).
        let pareto = |rng: &mut dyn rand::RngCore| -> f64 {
            let a = PARETO_SHAPE;
            let u: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
            let x = u.powf(-1.0 / a);
            let (mean, var) = (a / (a - 1.0), a / ((a - 1.0).powi(2) * (a - 2.0)));
            (x - mean) / var.sqrt()
        };
        match self {
            Self::Normal => normal(rng),
            Self::Uniform => (rng.gen::<f64>() * 2.0 - 1.0) * 3f64.sqrt(),
            Self::Pareto => pareto(rng),
            Self::ParetoNormal => {
                let (n, p) = (normal(rng), pareto(rng));
                (0.25 * n + 0.75 * p) / (0.25f64.powi(2) + 0.75f64.powi(2)).sqrt()
            }
        }
    }
}

/// One direction's parameters.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DirectionParams {
    /// One-way propagation delay, ms.
    pub delay_ms: f64,
    /// Jitter: standard deviation, ms (clipped at ±3σ and at zero total
    /// delay).
    pub jitter_ms: f64,
    /// Its shape (default `normal`).
    #[serde(default)]
    pub jitter_distribution: JitterDistribution,
    /// Whether jitter may reorder packets.
    pub reorder: bool,
    /// Random loss.
    pub loss: Loss,
    /// Bottleneck rate.
    pub rate: Rate,
    /// Bottleneck queue, packets (tail drop beyond).
    pub queue_packets: usize,
}

/// A scheduled outage: the link drops everything from `start_s` for
/// `duration_s`, again every `every_s` if set.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Outage {
    /// Start, seconds after the link came up.
    pub start_s: f64,
    /// Length, seconds.
    pub duration_s: f64,
    /// Repeat period, seconds.
    pub every_s: Option<f64>,
}

impl Outage {
    /// Whether the link is down at `t_s`.
    pub fn covers(&self, t_s: f64) -> bool {
        if t_s < self.start_s {
            return false;
        }
        let since = t_s - self.start_s;
        let phase = match self.every_s {
            Some(p) if p > 0.0 => since % p,
            _ => since,
        };
        phase < self.duration_s
    }

    /// The `[start, end)` windows, seconds after the link came up, of the
    /// link's outages that start before `until_s`.
    pub fn windows(&self, until_s: f64) -> Vec<[f64; 2]> {
        let mut out = Vec::new();
        let mut start = self.start_s;
        while start < until_s {
            out.push([start, start + self.duration_s]);
            match self.every_s {
                Some(p) if p > 0.0 => start += p,
                _ => break,
            }
        }
        out
    }
}

/// Why a packet was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub enum Drop {
    /// During an outage.
    Outage,
    /// Random loss.
    Random,
    /// The bottleneck queue was full.
    Queue,
}

/// What happens to a packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Lost.
    Lost(Drop),
    /// Leaves the link at this time, seconds.
    Deliver(f64),
}

/// One direction of the link.
#[derive(Debug)]
pub struct Direction {
    p: DirectionParams,
    outages: Vec<Outage>,
    trace_ms: Vec<u64>,
    rng: ChaCha8Rng,
    bad_state: bool,
    tokens: f64,
    last_refill_s: f64,
    bottleneck_free_s: f64,
    trace_next: usize,
    /// Bytes the opportunity `trace_next` can still carry.
    trace_left: usize,
    trace_backlog: Vec<f64>,
    last_delivery_s: f64,
}

/// What one trace opportunity carries, bytes (mahimahi's `PACKET_SIZE`).
const TRACE_OPPORTUNITY_BYTES: usize = 1500;

impl Direction {
    /// A direction with `outages`, `trace_ms` (the trace's opportunities,
    /// empty unless the rate is a trace) and `seed`.
    pub fn new(p: DirectionParams, outages: Vec<Outage>, trace_ms: Vec<u64>, seed: u64) -> Self {
        let burst = match p.rate {
            Rate::TokenBucket { burst_bytes, .. } | Rate::Ramp { burst_bytes, .. } => burst_bytes,
            _ => 0.0,
        };
        Self {
            p,
            outages,
            trace_ms,
            rng: ChaCha8Rng::seed_from_u64(seed),
            bad_state: false,
            tokens: burst,
            last_refill_s: 0.0,
            bottleneck_free_s: 0.0,
            trace_next: 0,
            trace_left: TRACE_OPPORTUNITY_BYTES,
            trace_backlog: Vec::new(),
            last_delivery_s: 0.0,
        }
    }

    /// Whether the link is down at `t_s`.
    pub fn in_outage(&self, t_s: f64) -> bool {
        self.outages.iter().any(|o| o.covers(t_s))
    }

    fn random_loss(&mut self) -> bool {
        match self.p.loss {
            Loss::None => false,
            Loss::Bernoulli { p } => self.rng.gen::<f64>() < p,
            Loss::GilbertElliott {
                p_good_bad,
                p_bad_good,
                loss_good,
                loss_bad,
            } => {
                let flip = self.rng.gen::<f64>();
                self.bad_state = if self.bad_state {
                    flip >= p_bad_good
                } else {
                    flip < p_good_bad
                };
                let p = if self.bad_state { loss_bad } else { loss_good };
                self.rng.gen::<f64>() < p
            }
        }
    }

    /// When the packet leaves the bottleneck, or `None` if its queue is full.
    fn bottleneck(&mut self, t_s: f64, bytes: usize) -> Option<f64> {
        let (mbps, burst) = match &self.p.rate {
            Rate::Unlimited => return Some(t_s),
            Rate::TokenBucket { mbps, burst_bytes } => (*mbps, *burst_bytes),
            Rate::Ramp {
                start_mbps,
                end_mbps,
                over_s,
                burst_bytes,
            } => {
                let f = (t_s / over_s.max(1e-9)).clamp(0.0, 1.0);
                (start_mbps + (end_mbps - start_mbps) * f, *burst_bytes)
            }
            Rate::Trace { .. } => return self.trace_slot(t_s, bytes),
        };
        let rate_bps = mbps * 1e6 / 8.0;
        // Serialisation behind what is already queued, with burst credit.
        let start = self.bottleneck_free_s.max(t_s);
        self.tokens = (self.tokens + (start - self.last_refill_s).max(0.0) * rate_bps).min(burst);
        self.last_refill_s = start;
        let queued_s = start - t_s;
        if queued_s * rate_bps > (self.p.queue_packets * 1500) as f64 {
            return None;
        }
        let need = bytes as f64 - self.tokens;
        let leave = if need <= 0.0 {
            self.tokens -= bytes as f64;
            start
        } else {
            self.tokens = 0.0;
            start + need / rate_bps
        };
        self.bottleneck_free_s = leave;
        self.last_refill_s = self.last_refill_s.max(leave);
        Some(leave)
    }

    /// When a `bytes` long packet arriving at `t_s` has crossed: the trace
    /// opportunity that carries its last byte. Each opportunity carries
    /// 1500 bytes, shared by small packets and split across a large one's
    /// opportunities (mahimahi's byte accounting); one that passes with
    /// nothing queued is lost.
    fn trace_slot(&mut self, t_s: f64, bytes: usize) -> Option<f64> {
        if self.trace_ms.is_empty() {
            return Some(t_s);
        }
        let at = |i: usize| opportunity_ms(&self.trace_ms, i) as f64 / 1000.0;
        // Packets still waiting for an opportunity form the queue.
        self.trace_backlog.retain(|&d| d > t_s);
        if self.trace_backlog.len() >= self.p.queue_packets {
            return None;
        }
        if at(self.trace_next) < t_s {
            while at(self.trace_next) < t_s {
                self.trace_next += 1;
            }
            self.trace_left = TRACE_OPPORTUNITY_BYTES;
        }
        let mut need = bytes.max(1);
        loop {
            let take = need.min(self.trace_left);
            need -= take;
            self.trace_left -= take;
            let here = at(self.trace_next);
            if self.trace_left == 0 {
                self.trace_next += 1;
                self.trace_left = TRACE_OPPORTUNITY_BYTES;
            }
            if need == 0 {
                self.trace_backlog.push(here);
                return Some(here);
            }
        }
    }

    /// The fate of a `bytes` long packet arriving at `t_s`.
    pub fn on_packet(&mut self, t_s: f64, bytes: usize) -> Verdict {
        if self.in_outage(t_s) {
            return Verdict::Lost(Drop::Outage);
        }
        if self.random_loss() {
            return Verdict::Lost(Drop::Random);
        }
        let Some(leave) = self.bottleneck(t_s, bytes) else {
            return Verdict::Lost(Drop::Queue);
        };
        let j = if self.p.jitter_ms > 0.0 {
            let n = self.p.jitter_distribution.sample(&mut self.rng);
            n.clamp(-3.0, 3.0) * self.p.jitter_ms
        } else {
            0.0
        };
        let mut at = leave + ((self.p.delay_ms + j).max(0.0)) / 1000.0;
        if !self.p.reorder {
            at = at.max(self.last_delivery_s);
        }
        self.last_delivery_s = self.last_delivery_s.max(at);
        Verdict::Deliver(at)
    }
}

/// The time of the `i`th delivery opportunity of a non-empty trace that
/// repeats with the period of its last timestamp, ms.
fn opportunity_ms(trace_ms: &[u64], i: usize) -> u64 {
    let n = trace_ms.len();
    (i / n) as u64 * trace_ms[n - 1] + trace_ms[i % n]
}

/// The `q` quantile of how long a packet arriving at a whole millisecond in
/// the trace's first `secs` waits for its next delivery opportunity, ms (an
/// empty link: the cellular scheduler's own gaps).
pub fn trace_wait_quantile_ms(trace_ms: &[u64], secs: f64, q: f64) -> f64 {
    if trace_ms.last().is_none_or(|&p| p == 0) {
        return 0.0;
    }
    let at = |i: usize| opportunity_ms(trace_ms, i);
    let end = (secs * 1000.0).max(1.0) as u64;
    let mut next = 0;
    let mut waits: Vec<u64> = (0..end)
        .map(|t| {
            while at(next) < t {
                next += 1;
            }
            at(next) - t
        })
        .collect();
    waits.sort_unstable();
    let k = ((q * waits.len() as f64).ceil() as usize).clamp(1, waits.len()) - 1;
    waits[k] as f64
}

/// Parses a mahimahi trace: one millisecond timestamp per line.
pub fn parse_trace(text: &str) -> Result<Vec<u64>, String> {
    let mut v = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        let t: u64 = l
            .parse()
            .map_err(|_| format!("line {}: {l:?} is not a millisecond count", i + 1))?;
        if v.last().is_some_and(|&p| t < p) {
            return Err(format!("line {}: timestamps must not decrease", i + 1));
        }
        v.push(t);
    }
    if v.is_empty() {
        return Err("empty trace".into());
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> DirectionParams {
        DirectionParams {
            delay_ms: 10.0,
            jitter_ms: 0.0,
            jitter_distribution: JitterDistribution::Normal,
            reorder: false,
            loss: Loss::None,
            rate: Rate::Unlimited,
            queue_packets: 100,
        }
    }

    fn deliver(v: Verdict) -> f64 {
        match v {
            Verdict::Deliver(t) => t,
            Verdict::Lost(d) => panic!("lost: {d:?}"),
        }
    }

    #[test]
    fn outage_windows_repeat_until_the_end_and_agree_with_covers() {
        let o = Outage {
            start_s: 2.0,
            duration_s: 0.3,
            every_s: Some(9.0),
        };
        assert_eq!(o.windows(20.0), vec![[2.0, 2.3], [11.0, 11.3]]);
        for [a, b] in o.windows(20.0) {
            assert!(o.covers(a) && o.covers(0.5 * (a + b)) && !o.covers(b + 1e-9));
        }
        let once = Outage {
            start_s: 15.0,
            duration_s: 10.0,
            every_s: None,
        };
        assert_eq!(once.windows(30.0), vec![[15.0, 25.0]]);
        assert!(once.windows(15.0).is_empty());
    }

    #[test]
    fn every_jitter_distribution_has_zero_mean_and_unit_sigma() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (d, sigma_tol) in [
            (JitterDistribution::Normal, 0.02),
            (JitterDistribution::Uniform, 0.02),
            // Shape 3: finite variance, infinite fourth moment, so the
            // sample σ converges slowly.
            (JitterDistribution::Pareto, 0.15),
            (JitterDistribution::ParetoNormal, 0.15),
        ] {
            let mut x: Vec<f64> = (0..200_000).map(|_| d.sample(&mut rng)).collect();
            let n = x.len() as f64;
            let mean = x.iter().sum::<f64>() / n;
            let sigma = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
            assert!(mean.abs() < 0.02, "{d:?}: mean {mean}");
            assert!((sigma - 1.0).abs() < sigma_tol, "{d:?}: sigma {sigma}");
            x.sort_by(f64::total_cmp);
            let (p1, p99) = (x[2_000], x[198_000]);
            match d {
                JitterDistribution::Normal => assert!((p1 + 2.33).abs() < 0.1 && (p99 - 2.33).abs() < 0.1),
                JitterDistribution::Uniform => assert!(x[0] >= -3f64.sqrt() && x[199_999] <= 3f64.sqrt()),
                // Never much early, often very late.
                JitterDistribution::Pareto => assert!(x[0] >= -0.578 && p99 > 3.0, "{} {p99}", x[0]),
                JitterDistribution::ParetoNormal => assert!(p99 > -2.0 * p1, "{p1} {p99}"),
            }
        }
    }

    #[test]
    fn delay_and_jitter_without_reordering() {
        let mut d = Direction::new(
            DirectionParams {
                jitter_ms: 5.0,
                ..params()
            },
            vec![],
            vec![],
            1,
        );
        let mut last = 0.0;
        let mut sum = 0.0;
        for k in 0..2000 {
            let t = k as f64 * 0.001;
            let at = deliver(d.on_packet(t, 100));
            assert!(at >= last, "reordered");
            assert!(at - t >= 0.0 && at - t <= 0.010 + 0.015 + 0.005, "{}", at - t);
            last = at;
            sum += at - t;
        }
        // Keeping order holds a packet behind any slower one before it, so
        // the mean rises above the base delay.
        let mean_ms = sum / 2000.0 * 1000.0;
        assert!((10.0..20.0).contains(&mean_ms), "{mean_ms}");
        // Allowing reordering, the mean is the base delay.
        let mut r = Direction::new(
            DirectionParams {
                jitter_ms: 5.0,
                reorder: true,
                ..params()
            },
            vec![],
            vec![],
            1,
        );
        let mean_ms: f64 = (0..2000)
            .map(|k| deliver(r.on_packet(k as f64 * 0.001, 100)) - k as f64 * 0.001)
            .sum::<f64>()
            / 2.0;
        assert!((mean_ms - 10.0).abs() < 0.5, "{mean_ms}");
    }

    #[test]
    fn bernoulli_and_burst_losses_have_their_rates() {
        let mut b = Direction::new(
            DirectionParams {
                loss: Loss::Bernoulli { p: 0.02 },
                ..params()
            },
            vec![],
            vec![],
            2,
        );
        let lost = (0..100_000)
            .filter(|k| matches!(b.on_packet(*k as f64 * 1e-4, 100), Verdict::Lost(_)))
            .count();
        assert!((1700..2300).contains(&lost), "{lost}");
        // Gilbert–Elliott: mean loss = π_bad · loss_bad; losses come in runs.
        let mut g = Direction::new(
            DirectionParams {
                loss: Loss::GilbertElliott {
                    p_good_bad: 0.01,
                    p_bad_good: 0.2,
                    loss_good: 0.0,
                    loss_bad: 0.8,
                },
                ..params()
            },
            vec![],
            vec![],
            3,
        );
        let seq: Vec<bool> = (0..100_000)
            .map(|k| matches!(g.on_packet(k as f64 * 1e-4, 100), Verdict::Lost(_)))
            .collect();
        let rate = seq.iter().filter(|x| **x).count() as f64 / seq.len() as f64;
        let expect = 0.01 / (0.01 + 0.2) * 0.8;
        assert!((rate - expect).abs() < 0.01, "{rate} vs {expect}");
        let pairs = seq.windows(2).filter(|w| w[0] && w[1]).count() as f64;
        let p_follow = pairs / seq.iter().filter(|x| **x).count() as f64;
        assert!(p_follow > 0.5, "bursty: P(loss | loss) {p_follow}");
    }

    #[test]
    fn token_bucket_caps_the_rate_and_the_queue_drops_the_excess() {
        let mut d = Direction::new(
            DirectionParams {
                rate: Rate::TokenBucket {
                    mbps: 1.2,
                    burst_bytes: 3000.0,
                },
                queue_packets: 10,
                ..params()
            },
            vec![],
            vec![],
            4,
        );
        // 2.4 Mbit/s offered for 1 s (1500-byte packets every 5 ms).
        let (mut delivered, mut dropped, mut last) = (0, 0, 0.0);
        for k in 0..200 {
            match d.on_packet(k as f64 * 0.005, 1500) {
                Verdict::Deliver(t) => {
                    delivered += 1;
                    last = t;
                }
                Verdict::Lost(Drop::Queue) => dropped += 1,
                Verdict::Lost(x) => panic!("{x:?}"),
            }
        }
        // 1.2 Mbit/s carries 100 packets per second: about half get through.
        assert!((95..=115).contains(&delivered), "{delivered}");
        assert_eq!(delivered + dropped, 200);
        assert!(
            last < 1.0 + 0.010 + 10.0 * 0.01 + 0.01,
            "queue bounded: last out at {last}"
        );
    }

    #[test]
    fn trace_opportunities_pace_packets_and_outages_drop_everything() {
        let trace = parse_trace("1\n1\n5\n10\n").unwrap();
        let mut d = Direction::new(
            DirectionParams {
                delay_ms: 0.0,
                rate: Rate::Trace { file: "trace".into() },
                ..params()
            },
            vec![Outage {
                start_s: 0.5,
                duration_s: 0.1,
                every_s: Some(1.0),
            }],
            trace,
            5,
        );
        let t: Vec<f64> = (0..5).map(|_| deliver(d.on_packet(0.0, 1500))).collect();
        // Opportunities at 1, 1, 5, 10 ms, then the trace repeats: 11, 11 ms.
        assert_eq!(t, vec![0.001, 0.001, 0.005, 0.010, 0.011]);
        // 1500 bytes per opportunity, shared and split: at 0.2005 s the passed
        // opportunities are gone; the next ones are at 0.201, 0.201, 0.205.
        let t: Vec<f64> = [100, 1000, 1000, 1000, 200]
            .into_iter()
            .map(|b| deliver(d.on_packet(0.2005, b)))
            .collect();
        assert_eq!(t, vec![0.201, 0.201, 0.201, 0.205, 0.205]);
        assert_eq!(d.on_packet(0.55, 100), Verdict::Lost(Drop::Outage));
        assert_eq!(d.on_packet(1.55, 100), Verdict::Lost(Drop::Outage));
        assert!(matches!(d.on_packet(0.65, 100), Verdict::Deliver(_)));
        let trace = parse_trace("1\n1\n5\n10\n").unwrap();
        // Arrivals at 0..9 ms wait 1, 0, 3, 2, 1, 0, 4, 3, 2, 1 ms.
        assert_eq!(trace_wait_quantile_ms(&trace, 0.01, 1.0), 4.0);
        assert_eq!(trace_wait_quantile_ms(&trace, 0.01, 0.5), 1.0);
        assert!(parse_trace("3\n2\n").is_err() && parse_trace("x").is_err() && parse_trace("").is_err());
    }
}
