//! Delay-based back-off on the queueing delay the path adds.
//!
//! webrtc-rs 0.21's GCC compares the Kalman-filtered delay gradient of one
//! 5 ms arrival group with a 6–600 ms threshold, without the upstream
//! scaling by the number of deltas, so a queue that grows at tens of
//! milliseconds per second never reads as overuse: on a 1.2 Mbit/s
//! bottleneck its delay half climbed to 5 Mbit/s while the queue stood at
//! 500 ms, and only loss brought it down (to the floor, with frozen video).
//! Its loss half works and is kept; this controller supplies the missing
//! delay half and the estimate is the lower of the two.
//!
//! From TWCC packet reports (departure on our clock, arrival on the
//! receiver's) it keeps the one-way delay of each packet relative to the
//! lowest seen over a window (`base_window_s`), so the clock offset between
//! the two machines cancels, and smooths the lowest per feedback batch (the
//! standing queue, not one frame's serialisation). Above `high_ms` it caps
//! the rate at `decrease_factor` × the rate the receiver is getting, at most
//! once per `hold_ms`; below `low_ms` the cap grows, additively near the
//! rate of the last cut (the known ceiling, so the queue builds slowly and
//! is caught before the bottleneck drops packets) and by `increase_per_s`
//! past it, but never beyond 1.5 × the delivered rate, so an
//! application-limited sender does not build credit it has not tested. Pure and clock-free: every
//! instant is a parameter.
use rtc::interceptor::PacketReport;
use serde::Deserialize;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Thresholds and rates of the queueing-delay controller.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueueDelayConfig {
    /// Standing queue above which the rate is cut, ms.
    pub high_ms: f64,
    /// Standing queue below which the rate may grow, ms.
    pub low_ms: f64,
    /// Cut to this fraction of the delivered rate.
    pub decrease_factor: f64,
    /// Growth of the cap per second while the queue is low (0.05 = 5 %/s).
    pub increase_per_s: f64,
    /// Near the rate the last cut was made at (within `ceiling_margin` of
    /// it), growth is additive instead: this fraction of that rate per s,
    /// so the known ceiling is approached slowly rather than overrun.
    pub near_ceiling_increase_per_s: f64,
    /// How far past that rate the cap must get before growth is
    /// multiplicative again (the path has improved), fraction.
    pub ceiling_margin: f64,
    /// Least time between two cuts (the previous one must show), ms.
    pub hold_ms: f64,
    /// Window of the base (queue-free) one-way delay, s.
    pub base_window_s: f64,
    /// Window of the delivered rate, on the receiver's clock, ms.
    pub rate_window_ms: f64,
    /// Weight of a new feedback batch in the smoothed queue delay (0..1].
    pub smoothing: f64,
}

impl Default for QueueDelayConfig {
    fn default() -> Self {
        Self {
            high_ms: 60.0,
            low_ms: 25.0,
            decrease_factor: 0.85,
            increase_per_s: 0.05,
            near_ceiling_increase_per_s: 0.02,
            ceiling_margin: 0.15,
            hold_ms: 500.0,
            base_window_s: 30.0,
            rate_window_ms: 500.0,
            smoothing: 0.3,
        }
    }
}

/// One slot of the base-delay window: the lowest delay sent in it.
#[derive(Debug, Clone, Copy)]
struct Slot {
    start_s: f64,
    min_ms: f64,
}

/// The delay half of the vehicle's congestion control (module docs).
#[derive(Debug, Clone)]
pub struct QueueDelayController {
    cfg: QueueDelayConfig,
    origin: Option<Instant>,
    base: VecDeque<Slot>,
    queue_ms: Option<f64>,
    arrivals: VecDeque<(Duration, usize)>,
    cap_bps: Option<f64>,
    /// The delivered rate at the last cut, until the cap grows well past it.
    ceiling_bps: Option<f64>,
    last_cut: Option<Instant>,
    last_update: Option<Instant>,
    cuts: u64,
}

/// Slot length of the base-delay window, s.
const SLOT_S: f64 = 1.0;

impl QueueDelayController {
    /// A controller with no cap until the queue first grows.
    pub fn new(cfg: QueueDelayConfig) -> Self {
        Self {
            cfg,
            origin: None,
            base: VecDeque::new(),
            queue_ms: None,
            arrivals: VecDeque::new(),
            cap_bps: None,
            ceiling_bps: None,
            last_cut: None,
            last_update: None,
            cuts: 0,
        }
    }

    /// The cap on the estimate, bit/s (`f64::INFINITY` before the first cut).
    pub fn cap_bps(&self) -> f64 {
        self.cap_bps.unwrap_or(f64::INFINITY)
    }

    /// The smoothed standing queue, ms (0 before any report).
    pub fn queue_delay_ms(&self) -> f64 {
        self.queue_ms.unwrap_or(0.0)
    }

    /// How often the rate was cut.
    pub fn cuts(&self) -> u64 {
        self.cuts
    }

    /// What the receiver is getting, bit/s, over the rate window.
    pub fn delivered_bps(&self) -> Option<f64> {
        let (first, _) = self.arrivals.front()?;
        let (last, _) = self.arrivals.back()?;
        // A short span overstates the rate of one burst.
        let span = (*last - *first).as_secs_f64().max(self.cfg.rate_window_ms / 4000.0);
        let bytes: usize = self.arrivals.iter().skip(1).map(|(_, b)| b).sum();
        Some(bytes as f64 * 8.0 / span)
    }

    /// Takes one feedback batch received at `now`.
    pub fn on_reports(&mut self, now: Instant, reports: &[PacketReport]) {
        let mut batch_min: Option<f64> = None;
        for r in reports {
            let Some(arrival) = r.arrival.filter(|_| r.arrived) else {
                continue;
            };
            let origin = *self.origin.get_or_insert(r.departure);
            let sent_s = signed_secs(r.departure, origin);
            let owd_ms = (arrival.as_secs_f64() - sent_s) * 1e3;
            self.note_base(sent_s, owd_ms);
            batch_min = Some(batch_min.map_or(owd_ms, |m: f64| m.min(owd_ms)));
            self.arrivals.push_back((arrival, r.size));
        }
        if let Some(&(newest, _)) = self.arrivals.back() {
            let window = Duration::from_secs_f64(self.cfg.rate_window_ms / 1000.0);
            while self
                .arrivals
                .front()
                .is_some_and(|(a, _)| newest.saturating_sub(*a) > window)
            {
                self.arrivals.pop_front();
            }
        }
        let Some(batch_min) = batch_min else {
            return;
        };
        let base = self.base.iter().map(|s| s.min_ms).fold(f64::INFINITY, f64::min);
        let q = (batch_min - base).max(0.0);
        let a = self.cfg.smoothing;
        let queue = self.queue_ms.map_or(q, |old| old + a * (q - old));
        self.queue_ms = Some(queue);
        let dt = self
            .last_update
            .map_or(0.0, |t| now.saturating_duration_since(t).as_secs_f64().min(1.0));
        self.last_update = Some(now);
        let Some(delivered) = self.delivered_bps() else {
            return;
        };
        if queue > self.cfg.high_ms {
            let rested = self
                .last_cut
                .is_none_or(|t| now.saturating_duration_since(t).as_secs_f64() * 1e3 >= self.cfg.hold_ms);
            if rested {
                let cut = self.cfg.decrease_factor * delivered;
                self.cap_bps = Some(self.cap_bps.map_or(cut, |c| c.min(cut)));
                self.ceiling_bps = Some(delivered);
                self.last_cut = Some(now);
                self.cuts += 1;
            }
        } else if queue < self.cfg.low_ms {
            if let Some(cap) = self.cap_bps {
                let grown = match self.ceiling_bps {
                    Some(ceiling) if cap < ceiling * (1.0 + self.cfg.ceiling_margin) => {
                        cap + self.cfg.near_ceiling_increase_per_s * ceiling * dt
                    }
                    _ => {
                        self.ceiling_bps = None;
                        cap * (1.0 + self.cfg.increase_per_s).powf(dt)
                    }
                };
                self.cap_bps = Some(grown.min(cap.max(1.5 * delivered)));
            }
        }
    }

    fn note_base(&mut self, sent_s: f64, owd_ms: f64) {
        match self.base.back_mut() {
            Some(slot) if sent_s < slot.start_s + SLOT_S => slot.min_ms = slot.min_ms.min(owd_ms),
            _ => self.base.push_back(Slot {
                start_s: sent_s,
                min_ms: owd_ms,
            }),
        }
        while self
            .base
            .front()
            .is_some_and(|s| sent_s - s.start_s > self.cfg.base_window_s)
        {
            self.base.pop_front();
        }
    }
}

/// `t - origin` in seconds, negative when `t` is earlier.
fn signed_secs(t: Instant, origin: Instant) -> f64 {
    match t.checked_duration_since(origin) {
        Some(d) => d.as_secs_f64(),
        None => -origin.duration_since(t).as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sender at `send_bps` into a bottleneck of `link_bps` with `prop_ms`
    /// propagation delay, as TWCC would report it, batched every 100 ms.
    /// The sender follows the controller's cap (min with `send_bps`).
    struct Path {
        epoch: Instant,
        link_bps: f64,
        prop_ms: f64,
        /// Receiver clock offset, ms (the two machines' clocks differ).
        offset_ms: f64,
        busy_until_s: f64,
        id: u64,
        /// Where the next run starts, s.
        now_s: f64,
    }

    impl Path {
        fn new(link_bps: f64) -> Self {
            Self {
                epoch: Instant::now(),
                link_bps,
                prop_ms: 20.0,
                offset_ms: 12_345.0,
                busy_until_s: 0.0,
                id: 0,
                now_s: 0.0,
            }
        }

        /// Sends at `rate_bps` for 100 ms from `t_s` in 1200-byte packets
        /// and returns their reports.
        fn batch(&mut self, t_s: f64, rate_bps: f64) -> Vec<PacketReport> {
            let size = 1200usize;
            let n = (rate_bps * 0.1 / (size as f64 * 8.0)).round().max(1.0) as usize;
            (0..n)
                .map(|i| {
                    let sent = t_s + 0.1 * i as f64 / n as f64;
                    let start = sent.max(self.busy_until_s);
                    self.busy_until_s = start + size as f64 * 8.0 / self.link_bps;
                    let arrival_s = self.busy_until_s + (self.prop_ms + self.offset_ms) / 1e3;
                    self.id += 1;
                    PacketReport {
                        ssrc: 1,
                        id: self.id,
                        rtp_sequence_number: self.id as u16,
                        is_twcc: true,
                        twcc_sequence_number: self.id as u16,
                        size,
                        arrived: true,
                        departure: self.epoch + Duration::from_secs_f64(sent),
                        arrival: Some(Duration::from_secs_f64(arrival_s)),
                        ecn: Default::default(),
                    }
                })
                .collect()
        }

        fn run(&mut self, c: &mut QueueDelayController, seconds: f64, want_bps: f64) -> Vec<(f64, f64)> {
            let mut out = Vec::new();
            let mut t = self.now_s;
            let end = t + seconds;
            while t < end {
                let rate = want_bps.min(c.cap_bps());
                let reports = self.batch(t, rate);
                // Feedback arrives a round trip after the batch.
                c.on_reports(self.epoch + Duration::from_secs_f64(t + 0.15), &reports);
                out.push((rate, c.queue_delay_ms()));
                t += 0.1;
            }
            self.now_s = t;
            out
        }
    }

    #[test]
    fn a_path_with_room_is_never_capped() {
        let mut path = Path::new(5e6);
        let mut c = QueueDelayController::new(QueueDelayConfig::default());
        let trace = path.run(&mut c, 20.0, 2e6);
        assert_eq!(c.cuts(), 0);
        assert!(c.cap_bps().is_infinite());
        assert!(trace.iter().all(|(_, q)| *q < 5.0), "{trace:?}");
    }

    #[test]
    fn a_sender_above_the_bottleneck_settles_below_it_with_a_short_queue() {
        let link = 1.2e6;
        let mut path = Path::new(link);
        let mut c = QueueDelayController::new(QueueDelayConfig::default());
        let trace = path.run(&mut c, 60.0, 3e6);
        assert!(c.cuts() >= 1);
        let tail = &trace[trace.len() - 300..];
        let mean_rate = tail.iter().map(|(r, _)| r).sum::<f64>() / tail.len() as f64;
        let worst_queue = tail.iter().map(|(_, q)| *q).fold(0.0, f64::max);
        eprintln!(
            "mean {mean_rate:.0} bit/s, worst queue {worst_queue:.1} ms, {} cuts",
            c.cuts()
        );
        assert!(mean_rate < link, "mean {mean_rate:.0} over a {link:.0} link");
        assert!(mean_rate > 0.75 * link, "mean {mean_rate:.0}: the link is left idle");
        // Caught at `high_ms` plus a feedback round, well before a 200 ms
        // bottleneck queue would drop.
        assert!(worst_queue < 120.0, "queue reached {worst_queue:.0} ms");
    }

    #[test]
    fn the_cap_grows_back_when_the_link_does() {
        let mut path = Path::new(1e6);
        let mut c = QueueDelayController::new(QueueDelayConfig::default());
        path.run(&mut c, 20.0, 4e6);
        let low = c.cap_bps();
        assert!(low < 1.3e6, "{low}");
        path.link_bps = 4e6;
        path.run(&mut c, 40.0, 3e6);
        assert!(c.cap_bps() > 2.0 * low, "{} from {low}", c.cap_bps());
    }

    #[test]
    fn an_app_limited_sender_does_not_build_credit() {
        let mut path = Path::new(1e6);
        let mut c = QueueDelayController::new(QueueDelayConfig::default());
        path.run(&mut c, 20.0, 4e6);
        let cut = c.cap_bps();
        // The encoder only wants 300 kbit/s now: 60 s of an empty queue must
        // not grow the cap (5 %/s would make it 18×), as nothing tested it.
        path.run(&mut c, 60.0, 3e5);
        assert!(c.cap_bps() <= cut * 1.01, "{} from {cut}", c.cap_bps());
    }

    #[test]
    fn lost_packets_and_empty_batches_change_nothing() {
        let mut c = QueueDelayController::new(QueueDelayConfig::default());
        let mut path = Path::new(1e6);
        let mut lost = path.batch(0.0, 1e6);
        for r in &mut lost {
            r.arrived = false;
            r.arrival = None;
        }
        c.on_reports(path.epoch, &lost);
        c.on_reports(path.epoch, &[]);
        assert_eq!(c.queue_delay_ms(), 0.0);
        assert!(c.delivered_bps().is_none());
        assert!(c.cap_bps().is_infinite());
    }
}
