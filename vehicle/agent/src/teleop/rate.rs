//! A token bucket per key, checked before any decoding: a flood of
//! commands (from anyone: the key is open until the security issue lands)
//! costs one comparison per sample and never reaches the core's lock.
//!
//! The bound is generous against the legitimate rate (50 Hz commands from
//! the one holder), so it only ever drops a flood; while a flood lasts the
//! holder's commands are dropped with it and the deadman stops the car,
//! which is the safe outcome.

/// Rate bound of one key (`[agent.rate_bounds]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RateBound {
    /// Sustained samples per second let through.
    pub rate_hz: f64,
    /// Samples let through at once after a quiet spell.
    pub burst: f64,
}

/// Token bucket with explicit time.
#[derive(Debug, Clone)]
pub struct TokenBucket {
    bound: RateBound,
    tokens: f64,
    last_s: f64,
    dropped: u64,
}

impl TokenBucket {
    /// Full bucket at time 0.
    pub fn new(bound: RateBound) -> Self {
        Self {
            bound,
            tokens: bound.burst,
            last_s: 0.0,
            dropped: 0,
        }
    }

    /// Whether a sample arriving at `now_s` may pass; counts it when not.
    pub fn admit(&mut self, now_s: f64) -> bool {
        let dt = (now_s - self.last_s).max(0.0);
        self.last_s = self.last_s.max(now_s);
        self.tokens = (self.tokens + dt * self.bound.rate_hz).min(self.bound.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            self.dropped += 1;
            false
        }
    }

    /// Samples refused so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_the_legitimate_rate_and_bounds_a_flood() {
        let mut b = TokenBucket::new(RateBound {
            rate_hz: 200.0,
            burst: 50.0,
        });
        // 50 Hz for 10 s: all pass.
        assert!((0..500).all(|i| b.admit(i as f64 * 0.02)));
        // 10,000 per second for 1 s: about the rate plus what is left of the burst.
        let passed = (0..10_000).filter(|i| b.admit(10.0 + *i as f64 * 1e-4)).count();
        assert!((200..=260).contains(&passed), "{passed}");
        assert_eq!(b.dropped(), 10_000 - passed as u64);
    }

    #[test]
    fn time_going_backwards_adds_nothing() {
        let mut b = TokenBucket::new(RateBound {
            rate_hz: 1.0,
            burst: 1.0,
        });
        assert!(b.admit(5.0));
        assert!(!b.admit(1.0));
        assert!(!b.admit(5.5));
        assert!(b.admit(6.0));
    }
}
