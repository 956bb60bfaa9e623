//! The stage heartbeat on `dynreg/status`, with the rate measured over the last second.

use dynreg_messages::service::Topic;
use dynreg_messages::{Health, ProcessKind, StageStatus, Text, qos};

use crate::ports::{Ports, PortsError, TopicPublisher};

/// How old the newest input is at `now_ns`, for [`StageStatus::input_age_ns`]: `u64::MAX`
/// while none has arrived (`newest_ns` 0).
pub fn input_age_ns(newest_ns: u64, now_ns: u64) -> u64 {
    match newest_ns {
        0 => u64::MAX,
        t => now_ns.saturating_sub(t),
    }
}

/// Publishes a [`StageStatus`] at least every [`qos::HEARTBEAT_PERIOD_NS`].
#[derive(Debug)]
pub struct Heartbeat {
    publisher: TopicPublisher<StageStatus>,
    status: StageStatus,
    last_sent_ns: u64,
    rate: RateWindow,
}

/// Samples per second over one-second windows; until the first window closes, over the
/// time so far (once 200 ms have passed), so a fresh stage does not read 0 Hz for a second.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RateWindow {
    start_ns: u64,
    samples: u64,
    closed_one: bool,
    rate_hz: f64,
}

impl RateWindow {
    /// Counts `n` samples.
    pub fn count(&mut self, n: u64) {
        self.samples += n;
    }

    /// The rate at `now_ns` (closing the window when a second has passed).
    pub fn rate_at(&mut self, now_ns: u64) -> f64 {
        if self.start_ns == 0 {
            self.start_ns = now_ns;
        }
        let window = now_ns.saturating_sub(self.start_ns);
        if window >= 1_000_000_000 {
            self.rate_hz = self.samples as f64 * 1e9 / window as f64;
            self.start_ns = now_ns;
            self.samples = 0;
            self.closed_one = true;
        } else if !self.closed_one && window >= 200_000_000 {
            self.rate_hz = self.samples as f64 * 1e9 / window as f64;
        }
        self.rate_hz
    }
}

impl Heartbeat {
    /// A heartbeat for `stage` from this process.
    pub fn new(ports: &Ports, stage: ProcessKind) -> Result<Self, PortsError> {
        let publisher = ports.publisher::<StageStatus>(Topic::Status)?;
        let status = StageStatus {
            stage: stage.code(),
            pid: std::process::id(),
            ..StageStatus::default()
        };
        Ok(Self {
            publisher,
            status,
            last_sent_ns: 0,
            rate: RateWindow::default(),
        })
    }

    /// The status to be sent next; the stage updates its fields as it works.
    pub fn status_mut(&mut self) -> &mut StageStatus {
        &mut self.status
    }

    /// Counts one handled sample.
    pub fn count_sample(&mut self, seq: u64, session: u64) {
        self.status.samples += 1;
        self.status.last_seq = seq;
        self.status.session = session;
        self.rate.count(1);
    }

    /// Counts `n` handled messages that carry no sample number (the recorder's).
    pub fn count_messages(&mut self, n: u64) {
        self.status.samples += n;
        self.rate.count(n);
    }

    /// Sets the input age from the newest input's time ([`input_age_ns`]).
    pub fn set_input_age(&mut self, newest_ns: u64, now_ns: u64) {
        self.status.input_age_ns = input_age_ns(newest_ns, now_ns);
    }

    /// Counts one error and keeps its text as the status detail.
    pub fn count_error(&mut self, detail: &str) {
        self.status.errors += 1;
        self.status.detail = Text::new(detail);
    }

    /// Sets the health and a short detail.
    pub fn set_health(&mut self, health: Health, detail: &str) {
        self.status.health = health.code();
        self.status.detail = Text::new(detail);
    }

    /// True when [`Heartbeat::maybe_send`] would send now (so costly status text is made
    /// only then, not on every 2 ms wake-up).
    pub fn due(&self, now_ns: u64) -> bool {
        self.last_sent_ns == 0 || now_ns >= self.last_sent_ns + qos::HEARTBEAT_PERIOD_NS
    }

    /// Sends when a heartbeat period has passed since the last one. Returns whether it sent.
    pub fn maybe_send(&mut self, now_ns: u64) -> Result<bool, PortsError> {
        if self.last_sent_ns != 0 && now_ns < self.last_sent_ns + qos::HEARTBEAT_PERIOD_NS {
            return Ok(false);
        }
        self.send_now(now_ns)?;
        Ok(true)
    }

    /// Sends now.
    pub fn send_now(&mut self, now_ns: u64) -> Result<(), PortsError> {
        self.status.rate_hz = self.rate.rate_at(now_ns);
        self.status.beat += 1;
        self.status.t_ns = now_ns;
        self.status.cpu_ns = crate::clock::process_cpu_ns();
        self.publisher.send(self.status)?;
        self.last_sent_ns = now_ns;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{RateWindow, input_age_ns};

    #[test]
    fn the_input_age_is_unbounded_until_an_input_arrives_and_never_negative() {
        assert_eq!(input_age_ns(0, 5_000), u64::MAX);
        assert_eq!(input_age_ns(1_000, 5_000), 4_000);
        // A stamp taken after `now` (read on another core) is no age, not a wrap.
        assert_eq!(input_age_ns(6_000, 5_000), 0);
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn the_rate_is_provisional_until_the_first_second_then_per_window() {
        let mut r = RateWindow::default();
        assert_eq!(r.rate_at(1_000 * MS), 0.0);
        r.count(50);
        // 100 ms in: too short to say.
        assert_eq!(r.rate_at(1_100 * MS), 0.0);
        r.count(50);
        // 250 ms in, 100 samples: 400 Hz provisional.
        assert!((r.rate_at(1_250 * MS) - 400.0).abs() < 1e-9);
        r.count(400);
        // The first full second: 500 samples.
        assert!((r.rate_at(2_000 * MS) - 500.0).abs() < 1e-9);
        // Later windows are whole seconds: the rate holds until the next closes.
        r.count(10);
        assert!((r.rate_at(2_500 * MS) - 500.0).abs() < 1e-9);
        r.count(10);
        assert!((r.rate_at(3_000 * MS) - 20.0).abs() < 1e-9);
    }
}
