//! The `[wake]` section: how the paced stages (registration, the gate, the output) wait for
//! their input.
//!
//! Every key has a default, so `[wake]` may be empty or absent.

use serde::Deserialize;

use crate::Check;

/// How a stage waits for its next input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WakeMode {
    /// Sleep until the input's notification (one futex call each way): costs nothing while
    /// waiting. The default.
    Event,
    /// Sleep until shortly before the next input is due (the acquisition period after the
    /// last arrival), poll the input without system calls for a bounded window, then fall
    /// back to the event wait. Spends `window_us` of CPU per period per stage: for a machine
    /// with a core per stage (docs/ARCHITECTURE.md, "Wake-ups and time").
    LowLatency,
}

/// The `[wake]` section as written: a key left out follows `acquisition.period_us`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct RawWakeConfig {
    mode: Option<WakeMode>,
    lead_us: Option<u32>,
    window_us: Option<u32>,
}

/// The `[wake]` section, its defaults resolved against the acquisition period.
#[derive(Debug, Clone, PartialEq)]
pub struct WakeConfig {
    /// `event` or `low-latency`.
    pub mode: WakeMode,
    /// Low-latency: start polling this long before the next input is due, µs,
    /// 0..=acquisition.period_us. Default: a twentieth of the period (100 at 2 ms).
    pub lead_us: u32,
    /// Low-latency: poll for at most this long before falling back to the event wait, µs,
    /// 1..=acquisition.period_us. Default: three twentieths of the period (300 at 2 ms).
    pub window_us: u32,
}

/// The default lead, a twentieth of the period: polling starts in the last 5 % of it.
pub fn default_lead_us(period_us: u32) -> u32 {
    period_us / 20
}

/// The default window, three twentieths of the period (at least 1 µs): a poller spends at
/// most 15 % of a core.
pub fn default_window_us(period_us: u32) -> u32 {
    (period_us.saturating_mul(3) / 20).max(1)
}

impl RawWakeConfig {
    /// The section with every key left out derived from `period_us`: a default that follows
    /// another key must follow it, or changing only the period would be refused for a key the
    /// user never wrote.
    pub(crate) fn resolve(&self, period_us: u32) -> WakeConfig {
        WakeConfig {
            mode: self.mode.unwrap_or(WakeMode::Event),
            lead_us: self.lead_us.unwrap_or_else(|| default_lead_us(period_us)),
            window_us: self
                .window_us
                .unwrap_or_else(|| default_window_us(period_us)),
        }
    }
}

impl WakeConfig {
    pub(crate) fn validate(&self, period_us: u32, check: &mut Check) {
        let period = i64::from(period_us);
        check.int_range("wake.lead_us", i64::from(self.lead_us), 0, period);
        check.int_range("wake.window_us", i64::from(self.window_us), 1, period);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_period_and_written_keys_stay() {
        let empty = RawWakeConfig::default();
        let at_2ms = empty.resolve(2000);
        assert_eq!(
            (at_2ms.mode, at_2ms.lead_us, at_2ms.window_us),
            (WakeMode::Event, 100, 300)
        );
        let at_250us = empty.resolve(250);
        assert_eq!((at_250us.lead_us, at_250us.window_us), (12, 37));
        assert_eq!(empty.resolve(5).window_us, 1);
        let written = RawWakeConfig {
            mode: Some(WakeMode::LowLatency),
            lead_us: Some(7),
            window_us: None,
        };
        let w = written.resolve(250);
        assert_eq!(
            (w.mode, w.lead_us, w.window_us),
            (WakeMode::LowLatency, 7, 37)
        );
    }
}
