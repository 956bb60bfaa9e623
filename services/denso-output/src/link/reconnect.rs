//! The reconnect policy: exponential backoff the loop polls without blocking.

use std::time::Duration;

use dynreg_bb::Backoff;

/// When the next connection attempt may start: at once the first time, then after `min`,
/// doubling after each failure up to `max`; a success resets it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reconnect {
    backoff: Backoff,
    next_ns: u64,
    failures: u32,
}

impl Reconnect {
    /// A policy with delays from `min` to `max` (`max` below `min` is raised to `min`; a zero
    /// `min` becomes 1 ms so a failing controller is never hammered).
    pub fn new(min: Duration, max: Duration) -> Self {
        let min = min.max(Duration::from_millis(1));
        Self {
            backoff: Backoff::new(min, max.max(min)),
            next_ns: 0,
            failures: 0,
        }
    }

    /// True when an attempt may start at `now_ns`.
    pub fn due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_ns
    }

    /// When the next attempt may start (monotonic ns; 0 = at once).
    pub fn next_attempt_ns(&self) -> u64 {
        self.next_ns
    }

    /// Records a failed attempt (or a lost connection) at `now_ns`: the next attempt waits the
    /// current delay, which then doubles (up to the maximum).
    pub fn failed(&mut self, now_ns: u64) {
        let delay = self.backoff.next_delay();
        self.next_ns = now_ns.saturating_add(u64::try_from(delay.as_nanos()).unwrap_or(u64::MAX));
        self.failures = self.failures.saturating_add(1);
    }

    /// Records a successful connection: the next failure waits the minimum again.
    pub fn succeeded(&mut self) {
        self.backoff.reset();
        self.failures = 0;
    }

    /// Failures since the last success.
    pub fn failures(&self) -> u32 {
        self.failures
    }

    /// The delay the next failure will wait.
    pub fn current_delay(&self) -> Duration {
        self.backoff.current()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn backoff_doubles_up_to_the_maximum_and_resets() {
        let mut r = Reconnect::new(Duration::from_millis(100), Duration::from_millis(350));
        assert!(r.due(0), "the first attempt is immediate");
        r.failed(1000 * MS);
        assert!(!r.due(1099 * MS));
        assert!(r.due(1100 * MS));
        r.failed(1100 * MS);
        assert_eq!(r.next_attempt_ns(), 1300 * MS);
        r.failed(1300 * MS);
        assert_eq!(r.next_attempt_ns(), 1650 * MS, "capped at 350 ms");
        r.failed(1650 * MS);
        assert_eq!(r.next_attempt_ns(), 2000 * MS);
        assert_eq!(r.failures(), 4);
        r.succeeded();
        assert_eq!(r.failures(), 0);
        r.failed(5000 * MS);
        assert_eq!(r.next_attempt_ns(), 5100 * MS);
    }

    #[test]
    fn degenerate_settings_are_made_safe() {
        let mut r = Reconnect::new(Duration::ZERO, Duration::ZERO);
        r.failed(0);
        assert_eq!(r.next_attempt_ns(), MS);
        r.failed(u64::MAX - 10);
        assert_eq!(r.next_attempt_ns(), u64::MAX);
    }
}
