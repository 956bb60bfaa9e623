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

/// The `[wake]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WakeConfig {
    /// `event` or `low-latency`.
    pub mode: WakeMode,
    /// Low-latency: start polling this long before the next input is due, µs,
    /// 0..=acquisition.period_us.
    pub lead_us: u32,
    /// Low-latency: poll for at most this long before falling back to the event wait, µs,
    /// 1..=acquisition.period_us.
    pub window_us: u32,
}

impl Default for WakeConfig {
    fn default() -> Self {
        Self {
            mode: WakeMode::Event,
            lead_us: 100,
            window_us: 300,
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
