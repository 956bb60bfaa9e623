//! An exponential backoff: each delay twice the one before, up to a maximum; a reset starts
//! it over. Pure (no clock): the caller adds the delay to its own `now`.

use core::time::Duration;

/// Delays `first`, `2·first`, `4·first`, ... capped at `max` (a `max` below `first` caps
/// every delay after the first); [`reset`](Backoff::reset) starts over at `first`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    first: Duration,
    max: Duration,
    delay: Duration,
}

impl Backoff {
    /// A backoff whose first delay is `first`, growing up to `max`.
    pub fn new(first: Duration, max: Duration) -> Self {
        Self {
            first,
            max,
            delay: first,
        }
    }

    /// The delay to wait now; the next one doubles (up to the maximum).
    pub fn next_delay(&mut self) -> Duration {
        let now = self.delay;
        self.delay = self.delay.saturating_mul(2).min(self.max);
        now
    }

    /// The delay [`next_delay`](Backoff::next_delay) will return.
    pub fn current(&self) -> Duration {
        self.delay
    }

    /// Starts over: the next delay is the first again.
    pub fn reset(&mut self) {
        self.delay = self.first;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn delays_double_up_to_the_maximum_and_reset() {
        let mut b = Backoff::new(ms(200), ms(5000));
        let delays: Vec<u128> = (0..8).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(delays, [200, 400, 800, 1600, 3200, 5000, 5000, 5000]);
        assert_eq!(b.current(), ms(5000));
        b.reset();
        assert_eq!(b.current(), ms(200));
        assert_eq!(b.next_delay(), ms(200));
    }

    #[test]
    fn a_maximum_below_the_first_caps_the_later_delays() {
        let mut b = Backoff::new(ms(300), ms(100));
        assert_eq!(b.next_delay(), ms(300));
        assert_eq!(b.next_delay(), ms(100));
        assert_eq!(b.next_delay(), ms(100));
    }

    #[test]
    fn huge_delays_saturate_instead_of_overflowing() {
        let mut b = Backoff::new(Duration::MAX, Duration::MAX);
        assert_eq!(b.next_delay(), Duration::MAX);
        assert_eq!(b.next_delay(), Duration::MAX);
    }
}
