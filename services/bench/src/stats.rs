//! Latency percentiles (hdrhistogram) and the pipeline / baseline ratio table.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Latencies in nanoseconds, 1 ns to 60 s at 3 significant digits (0.1 % resolution).
#[derive(Debug, Clone)]
pub struct Latencies {
    hist: Histogram<u64>,
}

const HIGHEST_NS: u64 = 60_000_000_000;

impl Default for Latencies {
    fn default() -> Self {
        Self::new()
    }
}

impl Latencies {
    /// An empty set.
    pub fn new() -> Self {
        // Bounds 1..60 s with 3 digits are always valid; a failure here would be a bug in
        // these constants, so fall back to an auto-resizing histogram rather than panic.
        let hist = Histogram::new_with_bounds(1, HIGHEST_NS, 3)
            .or_else(|_| Histogram::new(3))
            .unwrap_or_else(|_| Histogram::new(2).expect("hdrhistogram accepts 2 digits"));
        Self { hist }
    }

    /// Adds one latency; values above 60 s are clamped to 60 s (and still counted).
    pub fn record_ns(&mut self, ns: u64) {
        let _ = self.hist.record(ns.clamp(1, HIGHEST_NS));
    }

    /// Adds every latency of `other`.
    pub fn merge(&mut self, other: &Latencies) {
        let _ = self.hist.add(&other.hist);
    }

    /// How many latencies were recorded.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// How many latencies exceed `limit_ns` (a deadline: the sample period), at the
    /// histogram's 0.1 % resolution.
    pub fn count_above_ns(&self, limit_ns: u64) -> u64 {
        if self.hist.is_empty() || self.hist.max() <= limit_ns {
            return 0;
        }
        self.hist
            .count_between(limit_ns.saturating_add(1), HIGHEST_NS)
    }

    /// p50, p90, p99, p99.9 and max in µs (`None` when empty).
    pub fn summary(&self) -> Option<Summary> {
        if self.hist.is_empty() {
            return None;
        }
        let us = |ns: u64| ns as f64 / 1000.0;
        Some(Summary {
            samples: self.hist.len(),
            p50: us(self.hist.value_at_quantile(0.50)),
            p90: us(self.hist.value_at_quantile(0.90)),
            p99: us(self.hist.value_at_quantile(0.99)),
            p999: us(self.hist.value_at_quantile(0.999)),
            max: us(self.hist.max()),
        })
    }
}

/// The percentiles of a set of latencies, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Summary {
    /// How many latencies.
    pub samples: u64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

/// The column names of a [`Summary`], in table order.
pub const COLUMNS: [&str; 5] = ["p50", "p90", "p99", "p99.9", "max"];

impl Summary {
    /// The values in [`COLUMNS`] order.
    pub fn values(&self) -> [f64; 5] {
        [self.p50, self.p90, self.p99, self.p999, self.max]
    }

    /// `self / baseline` per column (`None` where the baseline is 0).
    pub fn ratio_to(&self, baseline: &Summary) -> Ratios {
        let r = |a: f64, b: f64| (b > 0.0).then(|| a / b);
        Ratios {
            p50: r(self.p50, baseline.p50),
            p90: r(self.p90, baseline.p90),
            p99: r(self.p99, baseline.p99),
            p999: r(self.p999, baseline.p999),
            max: r(self.max, baseline.max),
        }
    }
}

/// Pipeline / baseline per percentile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Ratios {
    /// At the median.
    pub p50: Option<f64>,
    /// At p90.
    pub p90: Option<f64>,
    /// At p99.
    pub p99: Option<f64>,
    /// At p99.9.
    pub p999: Option<f64>,
    /// Of the maxima.
    pub max: Option<f64>,
}

impl Ratios {
    /// The values in [`COLUMNS`] order.
    pub fn values(&self) -> [Option<f64>; 5] {
        [self.p50, self.p90, self.p99, self.p999, self.max]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_one_to_a_thousand_microseconds() {
        let mut l = Latencies::new();
        for us in 1..=1000u64 {
            l.record_ns(us * 1000);
        }
        let s = l.summary().unwrap();
        assert_eq!(s.samples, 1000);
        // 3 significant digits: within 0.1 %.
        for (got, want) in [
            (s.p50, 500.0),
            (s.p90, 900.0),
            (s.p99, 990.0),
            (s.p999, 999.0),
        ] {
            assert!((got - want).abs() <= want * 0.001, "{got} vs {want}");
        }
        assert!((s.max - 1000.0).abs() <= 1.0);
    }

    #[test]
    fn an_empty_set_has_no_summary_and_merging_adds_counts() {
        let mut a = Latencies::new();
        assert!(a.summary().is_none());
        let mut b = Latencies::new();
        b.record_ns(5_000);
        b.record_ns(7_000);
        a.merge(&b);
        a.merge(&b);
        assert_eq!(a.len(), 4);
        assert!((a.summary().unwrap().max - 7.0).abs() < 0.01);
    }

    #[test]
    fn values_beyond_the_range_are_clamped_not_lost() {
        let mut l = Latencies::new();
        l.record_ns(0);
        l.record_ns(u64::MAX);
        assert_eq!(l.len(), 2);
        assert!(l.summary().unwrap().max >= 59_000_000.0);
    }

    #[test]
    fn ratios_divide_per_column_and_skip_a_zero_baseline() {
        let base = Summary {
            samples: 10,
            p50: 50.0,
            p90: 100.0,
            p99: 200.0,
            p999: 0.0,
            max: 400.0,
        };
        let pipe = Summary {
            samples: 10,
            p50: 100.0,
            p90: 150.0,
            p99: 300.0,
            p999: 500.0,
            max: 200.0,
        };
        let r = pipe.ratio_to(&base);
        assert_eq!(
            r.values(),
            [Some(2.0), Some(1.5), Some(1.5), None, Some(0.5)]
        );
    }
}
