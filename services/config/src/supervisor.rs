//! The `[supervisor]` section: how `dynreg up` watches and restarts the stages.
//!
//! Every key has a default, so `[supervisor]` may be empty or absent.

use serde::Deserialize;

use crate::Check;

/// The `[supervisor]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// A running stage whose heartbeat (every 100 ms) has not been heard for this long is
    /// hung: killed and restarted like a crashed one, ms, 500..=60000. Above a 300 ms stop
    /// and the ~200 ms host stalls of a shared VM, with the heartbeat period on top.
    pub heartbeat_timeout_ms: u32,
    /// A started stage must send its first heartbeat within this, ms, 1000..=120000 (it
    /// loads its configuration and opens shared memory first).
    pub start_timeout_ms: u32,
    /// The first restart's delay, ms, 10..=10000; it doubles per restart.
    pub backoff_min_ms: u32,
    /// The longest restart delay, ms, backoff_min_ms..=60000.
    pub backoff_max_ms: u32,
    /// A stage that exits with code 3 (shared memory refused, e.g. another process holds
    /// the one publisher slot of its topic) this many times in a row stops the whole set,
    /// 1..=100.
    pub ipc_failures_to_stop: u32,
    /// How long a stage may take to stop after SIGTERM before it is killed, ms, 100..=60000.
    pub stop_grace_ms: u32,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            heartbeat_timeout_ms: 1000,
            start_timeout_ms: 10_000,
            backoff_min_ms: 200,
            backoff_max_ms: 5000,
            ipc_failures_to_stop: 3,
            stop_grace_ms: 5000,
        }
    }
}

impl SupervisorConfig {
    pub(crate) fn validate(&self, check: &mut Check) {
        let ms = |v: u32| i64::from(v);
        check.int_range(
            "supervisor.heartbeat_timeout_ms",
            ms(self.heartbeat_timeout_ms),
            500,
            60_000,
        );
        check.int_range(
            "supervisor.start_timeout_ms",
            ms(self.start_timeout_ms),
            1000,
            120_000,
        );
        check.int_range(
            "supervisor.backoff_min_ms",
            ms(self.backoff_min_ms),
            10,
            10_000,
        );
        check.int_range(
            "supervisor.backoff_max_ms",
            ms(self.backoff_max_ms),
            ms(self.backoff_min_ms),
            60_000,
        );
        check.int_range(
            "supervisor.ipc_failures_to_stop",
            ms(self.ipc_failures_to_stop),
            1,
            100,
        );
        check.int_range(
            "supervisor.stop_grace_ms",
            ms(self.stop_grace_ms),
            100,
            60_000,
        );
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn parse(text: &str) -> Result<SupervisorConfig, String> {
        let c: SupervisorConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut check = Check::new(Path::new("test.toml"));
        c.validate(&mut check);
        check.finish().map_err(|e| e.to_string())?;
        Ok(c)
    }

    #[test]
    fn an_empty_section_is_the_defaults() {
        let c = parse("").unwrap();
        assert_eq!(c, SupervisorConfig::default());
        assert_eq!(c.heartbeat_timeout_ms, 1000);
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = parse("heartbeat_timeout_ms = 300").unwrap_err();
        assert!(
            e.contains("supervisor.heartbeat_timeout_ms") && e.contains("500 to 60000"),
            "{e}"
        );
        let e = parse("backoff_min_ms = 1000\nbackoff_max_ms = 500").unwrap_err();
        assert!(e.contains("supervisor.backoff_max_ms"), "{e}");
        let e = parse("ipc_failures_to_stop = 0").unwrap_err();
        assert!(e.contains("supervisor.ipc_failures_to_stop"), "{e}");
        assert!(
            parse("restart = true")
                .unwrap_err()
                .contains("unknown field")
        );
    }
}
