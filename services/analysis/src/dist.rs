//! A lag distribution: an HDR histogram with the exact minimum, maximum and mean beside it
//! ([`Dist`]), and what a report prints of it ([`LagStats`]). Shared by the lag report, its
//! windows and the host-jitter measurement.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Distribution of one lag, microseconds (`null` in JSON when there was no value).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LagStats {
    /// Values measured.
    pub count: u64,
    /// Exact minimum.
    pub min: Option<f64>,
    /// Exact mean.
    pub mean: Option<f64>,
    /// Median (histogram, within 0.1 %).
    pub p50: Option<f64>,
    /// 90th percentile.
    pub p90: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// 99.9th percentile.
    pub p999: Option<f64>,
    /// Exact maximum.
    pub max: Option<f64>,
}

/// A lag histogram with exact min, max and mean beside it.
pub(crate) struct Dist {
    hist: Histogram<u64>,
    min: u64,
    pub(crate) max: u64,
    sum: u128,
}

impl Dist {
    pub(crate) fn new() -> Self {
        Self {
            // 3 significant digits, auto-resizing from 1 ns: creation cannot fail.
            hist: Histogram::new(3).unwrap_or_else(|_| unreachable_histogram()),
            min: u64::MAX,
            max: 0,
            sum: 0,
        }
    }

    pub(crate) fn add(&mut self, ns: u64) {
        if self.hist.record(ns).is_err() {
            self.hist.saturating_record(ns);
        }
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
        self.sum += u128::from(ns);
    }

    pub(crate) fn count(&self) -> u64 {
        self.hist.len()
    }

    pub(crate) fn quantile_us(&self, q: f64) -> Option<f64> {
        // The histogram answers with the top of a bucket; never report above the exact
        // maximum (or below the minimum), still within the 0.1 % precision.
        (self.count() > 0)
            .then(|| self.hist.value_at_quantile(q).clamp(self.min, self.max) as f64 / 1000.0)
    }

    pub(crate) fn stats(&self) -> LagStats {
        let n = self.count();
        let some = |v: u64| (n > 0).then_some(v as f64 / 1000.0);
        LagStats {
            count: n,
            min: some(self.min),
            mean: (n > 0).then(|| self.sum as f64 / n as f64 / 1000.0),
            p50: self.quantile_us(0.50),
            p90: self.quantile_us(0.90),
            p99: self.quantile_us(0.99),
            p999: self.quantile_us(0.999),
            max: some(self.max),
        }
    }
}

fn unreachable_histogram() -> Histogram<u64> {
    // Histogram::new(3) only fails for sigfig > 5; keep a bounded fallback anyway.
    Histogram::new_with_bounds(1, 1 << 40, 2).unwrap_or_else(|_| std::process::abort())
}
