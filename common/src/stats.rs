//! Latency summaries over an HDR histogram (microsecond resolution), and
//! exact nearest-rank quantiles of small sample sets.
use hdrhistogram::Histogram;

/// Nearest-rank quantile `q` in [0, 1] of `sorted` (ascending): the sample at
/// index `round((n − 1)·q)`; NaN when empty. Exact, unlike the histogram.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// Sorts `v` ascending (NaN last) and returns it, for [`quantile`].
pub fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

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
    /// Mean in milliseconds (0 when empty).
    pub fn mean_ms(&self) -> f64 {
        self.hist.mean() / 1000.0
    }
    /// Maximum in milliseconds.
    pub fn max_ms(&self) -> f64 {
        self.hist.max() as f64 / 1000.0
    }
    /// Summary as the wire message.
    #[cfg(feature = "wire")]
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v = sorted(vec![4.0, 1.0, 3.0, 2.0, 5.0]);
        assert_eq!(v, [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert_eq!(quantile(&v, 0.99), 5.0);
        assert_eq!(quantile(&v, 0.6), 3.0, "index round(4 * 0.6) = 2");
        assert!(quantile(&[], 0.5).is_nan());
    }
}
