//! Latency distributions: the histogram every tsm-rt measurement records into and the
//! percentiles read from it (summary.json's and bench.json's percentile objects).

use serde::{Deserialize, Serialize};

/// A histogram for ns values from 1 ns to 100 s at 3 significant digits (0.1 %); larger values
/// are clamped by `saturating_record`.
pub fn new_histogram() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid histogram bounds")
}

/// Percentiles of a latency distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Maximum.
    pub max: u64,
    /// Number of samples (a p99.99 needs well over 10⁴ to mean anything).
    #[serde(default)]
    pub count: u64,
}

impl Percentiles {
    /// The six figures in order p50, p90, p99, p99.9, p99.99, max.
    pub fn values(&self) -> [u64; 6] {
        [self.p50, self.p90, self.p99, self.p999, self.p9999, self.max]
    }

    /// Whether p50 ≤ p90 ≤ p99 ≤ p99.9 ≤ p99.99 ≤ max.
    pub fn ordered(&self) -> bool {
        self.values().windows(2).all(|w| w[0] <= w[1])
    }

    /// The percentiles of an hdrhistogram.
    pub fn of(h: &hdrhistogram::Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50: h.value_at_quantile(0.50),
            p90: h.value_at_quantile(0.90),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            p9999: h.value_at_quantile(0.9999),
            max: h.max(),
            count: h.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_histogram_are_ordered() {
        let mut h = new_histogram();
        for v in 0..100_000u64 {
            h.saturating_record(v * 7 % 10_007);
        }
        h.saturating_record(u64::MAX);
        let q = Percentiles::of(&h);
        assert!(q.ordered(), "{q:?}");
        assert_eq!(q.count, 100_001);
        assert_eq!(Percentiles::of(&new_histogram()), Percentiles::default());
    }
}
