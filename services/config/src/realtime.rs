//! `[realtime]`: how the pipeline stages (acquisition, registration, the gate, the output)
//! are scheduled. Every key has a default, so the section may be absent: real-time is on
//! where the machine allows it (docs/realtime.md).

use serde::Deserialize;

use crate::Check;

/// `[realtime]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// Ask for `SCHED_FIFO` at the process plan's priorities (gate 30, output 25,
    /// acquisition and registration 20). A refusal is one warning, and the stage runs at
    /// normal priority, saying so in its heartbeat. Default true. The recorder, the viewers
    /// and the tools are never real-time.
    pub enabled: bool,
    /// With `enabled`: lock the stage's memory (`mlockall`) and pre-fault its stack before
    /// the first sample, when the process may (`CAP_IPC_LOCK`, or `RLIMIT_MEMLOCK`
    /// unlimited). Default true.
    pub lock_memory: bool,
    /// With `enabled`: the CPUs the pipeline stages may run on (each 0..=1023); empty (the
    /// default): any.
    pub cpus: Vec<u32>,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            lock_memory: true,
            cpus: Vec::new(),
        }
    }
}

impl RealtimeConfig {
    pub(crate) fn validate(&self, check: &mut Check) {
        for (i, cpu) in self.cpus.iter().enumerate() {
            check.int_range(&format!("realtime.cpus[{i}]"), i64::from(*cpu), 0, 1023);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_absent_section_is_real_time_with_locked_memory_on_any_cpu() {
        let c: RealtimeConfig = toml::from_str("").unwrap();
        assert_eq!(c, RealtimeConfig::default());
        assert!(c.enabled && c.lock_memory && c.cpus.is_empty());
        let off: RealtimeConfig = toml::from_str("enabled = false").unwrap();
        assert!(!off.enabled);
        assert!(toml::from_str::<RealtimeConfig>("priority = 40").is_err());
    }
}
