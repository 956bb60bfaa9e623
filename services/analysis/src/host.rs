//! The host's own timing, measured without dynreg: how late a bare periodic sleeper wakes up
//! and how much CPU time the hypervisor took away (`steal` in `/proc/stat`).
//!
//! A pipeline stage can never be more punctual than the host lets a bare sleeper be, so the
//! lag report's tail means little without this baseline beside it (`dynreg host-jitter`).

use serde::Serialize;

use crate::dist::{Dist, LagStats};

/// What [`measure`] measures.
#[derive(Debug, Clone, Copy)]
pub struct HostJitterOptions {
    /// The sleeper's period, ns (the pipeline's is 2 ms).
    pub period_ns: u64,
    /// How long to measure, ns.
    pub duration_ns: u64,
}

/// How punctually this host woke a bare absolute-deadline sleeper (`dynreg host-jitter --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HostJitter {
    /// The period, µs.
    pub period_us: f64,
    /// Wake-ups measured.
    pub wakeups: u64,
    /// How late each wake-up came after its deadline, µs.
    pub late_us: LagStats,
    /// Wake-ups more than 1 ms late.
    pub late_over_1ms: u64,
    /// Wake-ups more than 5 ms late.
    pub late_over_5ms: u64,
    /// Wake-ups more than 20 ms late.
    pub late_over_20ms: u64,
    /// Deadlines that passed entirely while the sleeper was not running (skipped, as the
    /// pipeline's clock skips them).
    pub skipped_periods: u64,
    /// CPU time the hypervisor stole from this machine during the measurement, summed over
    /// CPUs, ms (`None` where `/proc/stat` has no steal column).
    pub steal_ms: Option<f64>,
    /// The measurement's wall-clock length, ms.
    pub elapsed_ms: f64,
}

/// The `steal` jiffies of the aggregate `cpu` line of `/proc/stat` text.
pub fn parse_steal_jiffies(proc_stat: &str) -> Option<u64> {
    let line = proc_stat.lines().find(|l| l.starts_with("cpu "))?;
    // cpu user nice system idle iowait irq softirq steal ...
    line.split_whitespace().nth(8)?.parse().ok()
}

/// CPU time stolen by the hypervisor since boot, ns, summed over CPUs.
pub fn steal_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let jiffies = parse_steal_jiffies(&text)?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    let hz = if hz > 0 { hz as u64 } else { 100 };
    Some(jiffies.saturating_mul(1_000_000_000) / hz)
}

/// Sleeps to absolute deadlines one period apart for the configured time and records how
/// late each wake-up came. Blocks for `duration_ns`.
pub fn measure(options: HostJitterOptions) -> HostJitter {
    use dynreg_runtime::clock::{now_ns, sleep_until_ns};
    let period = options.period_ns.max(1);
    let steal_before = steal_ns();
    let start = now_ns();
    let end = start + options.duration_ns;
    let mut late = Dist::new();
    let (mut over1, mut over5, mut over20, mut skipped) = (0, 0, 0, 0);
    let mut deadline = start + period;
    while deadline <= end {
        sleep_until_ns(deadline);
        let now = now_ns();
        let l = now.saturating_sub(deadline);
        late.add(l);
        over1 += u64::from(l > 1_000_000);
        over5 += u64::from(l > 5_000_000);
        over20 += u64::from(l > 20_000_000);
        deadline += period;
        if now >= deadline {
            // Keep the phase, skip what passed: a burst of catch-up wake-ups would measure
            // nothing.
            let behind = (now - deadline) / period + 1;
            skipped += behind;
            deadline += behind * period;
        }
    }
    let elapsed = now_ns() - start;
    HostJitter {
        period_us: period as f64 / 1000.0,
        wakeups: late.count(),
        late_us: late.stats(),
        late_over_1ms: over1,
        late_over_5ms: over5,
        late_over_20ms: over20,
        skipped_periods: skipped,
        steal_ms: match (steal_before, steal_ns()) {
            (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 / 1e6),
            _ => None,
        },
        elapsed_ms: elapsed as f64 / 1e6,
    }
}

impl HostJitter {
    /// The measurement for a person.
    pub fn to_text(&self) -> String {
        let l = &self.late_us;
        let f = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.0}"));
        format!(
            "host wake-up lateness of a bare {:.0} µs sleeper over {:.1} s ({} wake-ups)\n\
             late (µs)   p50 {}  p90 {}  p99 {}  p99.9 {}  max {}\n\
             late wake-ups   >1 ms {}  >5 ms {}  >20 ms {};  {} periods skipped\n\
             steal       {}\n",
            self.period_us,
            self.elapsed_ms / 1000.0,
            self.wakeups,
            f(l.p50),
            f(l.p90),
            f(l.p99),
            f(l.p999),
            f(l.max),
            self.late_over_1ms,
            self.late_over_5ms,
            self.late_over_20ms,
            self.skipped_periods,
            match self.steal_ms {
                Some(ms) => format!(
                    "{ms:.0} ms of CPU taken by the hypervisor ({:.1} % of one CPU)",
                    100.0 * ms / self.elapsed_ms.max(1e-9)
                ),
                None => "not reported by this kernel".to_owned(),
            }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_steal_column_is_the_eighth_number_of_the_cpu_line() {
        let text = "cpu  1483273 176747 163399 352484 3659 0 10126 25012 0 0\n\
                    cpu0 741636 88373 81699 176242 1829 0 5063 12506 0 0\n";
        assert_eq!(parse_steal_jiffies(text), Some(25012));
    }

    #[test]
    fn old_kernels_without_steal_give_none() {
        assert_eq!(parse_steal_jiffies("cpu  1 2 3 4 5 6 7\n"), None);
        assert_eq!(parse_steal_jiffies("intr 1 2 3\n"), None);
        assert_eq!(parse_steal_jiffies("cpu  1 2 3 4 5 6 7 x\n"), None);
    }

    #[test]
    fn a_short_measurement_counts_every_period_once() {
        let period = 1_000_000;
        let r = measure(HostJitterOptions {
            period_ns: period,
            duration_ns: 50 * period,
        });
        // Every deadline is either woken for or skipped, never both, never lost.
        assert_eq!(r.wakeups + r.skipped_periods, 50);
        assert!(r.late_us.max.unwrap() >= r.late_us.p50.unwrap());
        assert!(r.elapsed_ms >= 50.0);
        assert!(r.late_over_20ms <= r.late_over_5ms && r.late_over_5ms <= r.late_over_1ms);
    }
}
