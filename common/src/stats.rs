//! Latency summaries over an HDR histogram (microsecond resolution).
use hdrhistogram::Histogram;

/// Records latencies in microseconds from 1 µs to 60 s.
#[derive(Debug, Clone)]
pub struct LatencyRecorder {
    hist: Histogram<u64>,
}

impl Default for LatencyRecorder {
    fn default() -> Self {
        Self {
            hist: Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid histogram bounds"),
        }
    }
}

impl LatencyRecorder {
    /// Records one latency in seconds (negative values, from clock skew,
    /// count as 1 µs).
    pub fn record_s(&mut self, seconds: f64) {
        let us = (seconds * 1e6).round().clamp(1.0, 60_000_000.0) as u64;
        self.hist.saturating_record(us);
    }
    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.hist.len()
    }
    /// Quantile in milliseconds.
    pub fn quantile_ms(&self, q: f64) -> f64 {
        self.hist.value_at_quantile(q) as f64 / 1000.0
    }
    /// Maximum in milliseconds.
    pub fn max_ms(&self) -> f64 {
        self.hist.max() as f64 / 1000.0
    }
    /// Summary as the wire message.
    pub fn summary(&self) -> crate::msg::LatencySummary {
        crate::msg::LatencySummary {
            count: self.count(),
            p50_ms: self.quantile_ms(0.5),
            p99_ms: self.quantile_ms(0.99),
            max_ms: self.max_ms(),
        }
    }
    /// Clears all samples.
    pub fn reset(&mut self) {
        self.hist.reset();
    }
}
