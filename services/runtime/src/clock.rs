//! Monotonic time and the absolute-deadline periodic clock.

// The clocks are building blocks (dynreg-bb); re-exported so stages keep one import.
pub use dynreg_bb::clock::{now_ns, process_cpu_ns};

/// Sleeps until the absolute monotonic time `deadline_ns` (returns at once if it has passed).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec, null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        // EINTR: a signal arrived; the caller checks for shutdown after each tick anyway,
        // but an absolute deadline makes resuming the sleep exact.
        if rc != libc::EINTR {
            return;
        }
        if crate::signals::Shutdown::requested_global() {
            return;
        }
    }
}

/// One period boundary reached by [`PeriodicClock::wait_next`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this tick was scheduled for.
    pub deadline_ns: u64,
    /// Periods skipped because the caller came back too late (0 when on time).
    pub skipped: u64,
}

/// A periodic clock on absolute deadlines: period k ends at `start + k·period`, so jitter
/// never accumulates. A caller that comes back more than a period late has the missed
/// periods counted and skipped: the clock never bursts to catch up. The periods before the
/// first wait are skipped uncounted: a process still opening its ports after it made its
/// clock was not woken late (counting them put 120-180 "skipped periods" into every loaded
/// benchmark round's lag report, whose sample intervals had none).
#[derive(Debug, Clone)]
pub struct PeriodicClock {
    period_ns: u64,
    next_ns: u64,
    late_periods: u64,
    waited: bool,
}

impl PeriodicClock {
    /// A clock whose first tick is one period from `start_ns`.
    ///
    /// `period_ns` must be positive; zero is treated as 1 ns.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            next_ns: start_ns + period_ns,
            late_periods: 0,
            waited: false,
        }
    }

    /// The period.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Periods skipped since the first wait.
    pub fn late_periods(&self) -> u64 {
        self.late_periods
    }

    /// The next deadline, given the current time: advances past any deadline already missed
    /// by more than a period and counts it. Pure (no sleeping), so it is testable.
    pub fn advance(&mut self, now_ns: u64) -> Tick {
        let mut skipped = 0;
        if now_ns >= self.next_ns + self.period_ns {
            // Came back after at least one whole further period: skip the missed deadlines,
            // keep the phase.
            let behind = (now_ns - self.next_ns) / self.period_ns;
            skipped = behind;
            self.next_ns += behind * self.period_ns;
        }
        if !self.waited {
            // Before the first wait nobody was waiting: not late, only not started.
            self.waited = true;
            skipped = 0;
        }
        self.late_periods += skipped;
        let tick = Tick {
            deadline_ns: self.next_ns,
            skipped,
        };
        self.next_ns += self.period_ns;
        tick
    }

    /// Sleeps until the next deadline and returns it.
    pub fn wait_next(&mut self) -> Tick {
        let tick = self.advance(now_ns());
        sleep_until_ns(tick.deadline_ns);
        tick
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_ticks_are_one_period_apart() {
        let mut c = PeriodicClock::new(2_000_000, 1_000);
        let a = c.advance(1_500);
        let b = c.advance(a.deadline_ns + 10);
        assert_eq!(a.deadline_ns, 2_001_000);
        assert_eq!(b.deadline_ns, 4_001_000);
        assert_eq!(a.skipped + b.skipped, 0);
    }

    #[test]
    fn late_periods_are_counted_and_skipped_never_burst() {
        let mut c = PeriodicClock::new(2_000_000, 0);
        assert_eq!(c.advance(0).deadline_ns, 2_000_000);
        // The caller returns at 9.5 ms: deadlines 4 and 6 ms are skipped, the one at 8 ms
        // (the latest passed) fires at once, and the phase is kept.
        let t = c.advance(9_500_000);
        assert_eq!(t.skipped, 2);
        assert_eq!(t.deadline_ns, 8_000_000);
        let next = c.advance(9_600_000);
        assert_eq!(next.deadline_ns, 10_000_000);
        assert_eq!(next.skipped, 0);
        assert_eq!(c.late_periods(), 2);
    }

    #[test]
    fn the_periods_before_the_first_wait_are_not_counted_late() {
        // Made at 0, first waited on at 100.5 ms (the process was opening its ports).
        let mut c = PeriodicClock::new(2_000_000, 0);
        let first = c.advance(100_500_000);
        assert_eq!(first.skipped, 0);
        assert_eq!(first.deadline_ns, 100_000_000, "the phase is kept");
        assert_eq!(c.late_periods(), 0);
        // From then on a late return counts.
        let t = c.advance(106_500_000);
        assert_eq!(t.skipped, 2);
        assert_eq!(c.late_periods(), 2);
    }

    #[test]
    fn wait_next_sleeps_to_the_deadline() {
        let start = now_ns();
        let mut c = PeriodicClock::new(1_000_000, start);
        let t = c.wait_next();
        assert!(now_ns() >= t.deadline_ns);
    }
}
