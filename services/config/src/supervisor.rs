//! The `[supervisor]` section: how `dynreg up` watches and restarts the stages.
//!
//! Every key has a default, so `[supervisor]` may be empty or absent.

use serde::Deserialize;

use dynreg_messages::qos::HEARTBEAT_PERIOD_NS;

use crate::Check;

/// The heartbeat period, ms.
const HEARTBEAT_PERIOD_MS: u32 = (HEARTBEAT_PERIOD_NS / 1_000_000) as u32;

/// The default hang timeout for a gate that faults after `fault_after_ms` without input:
/// the longer of 1 s and `fault_after_ms` plus two heartbeat periods. A stage stopped for
/// less than `fault_after_ms` (a host stall the gate rides out with a hold) has then not
/// missed its heartbeats long enough to look hung: killing it would start a new acquisition
/// session, which disarms the gate, and an operator would have to re-arm after a stall the
/// set should have ridden out by itself.
pub fn default_heartbeat_timeout_ms(fault_after_ms: f64) -> u32 {
    let floor = fault_after_ms.max(0.0).ceil().min(f64::from(u32::MAX / 2)) as u32;
    (floor + 2 * HEARTBEAT_PERIOD_MS).max(1000)
}

/// The `[supervisor]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// A running stage whose heartbeat (every 100 ms) has not been heard for this long is
    /// hung: killed and restarted like a crashed one, ms, 500..=60000. Left out, it follows
    /// `gate.fault_after_ms` ([`default_heartbeat_timeout_ms`]: 1200 ms for the shipped 1 s);
    /// written, it must exceed `gate.fault_after_ms` by a heartbeat period. Resolved by
    /// [`SupervisorConfig::resolve`]; as written in `written_heartbeat_timeout_ms`.
    #[serde(skip)]
    pub heartbeat_timeout_ms: u32,
    /// `heartbeat_timeout_ms` as written (`None`: left out).
    #[serde(rename = "heartbeat_timeout_ms")]
    pub written_heartbeat_timeout_ms: Option<u32>,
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
            written_heartbeat_timeout_ms: None,
            start_timeout_ms: 10_000,
            backoff_min_ms: 200,
            backoff_max_ms: 5000,
            ipc_failures_to_stop: 3,
            stop_grace_ms: 5000,
        }
    }
}

impl SupervisorConfig {
    /// Resolves the hang timeout against the gate's `fault_after_ms`: as written, or the
    /// default that follows it.
    pub(crate) fn resolve(&mut self, fault_after_ms: f64) {
        self.heartbeat_timeout_ms = self
            .written_heartbeat_timeout_ms
            .unwrap_or_else(|| default_heartbeat_timeout_ms(fault_after_ms));
    }

    pub(crate) fn validate(&self, fault_after_ms: f64, check: &mut Check) {
        let ms = |v: u32| i64::from(v);
        check.int_range(
            "supervisor.heartbeat_timeout_ms",
            ms(self.heartbeat_timeout_ms),
            500,
            60_000,
        );
        if self.written_heartbeat_timeout_ms.is_some() {
            check.require(
                "supervisor.heartbeat_timeout_ms",
                f64::from(self.heartbeat_timeout_ms)
                    > fault_after_ms + f64::from(HEARTBEAT_PERIOD_MS),
                format!(
                    "expected above gate.fault_after_ms ({fault_after_ms} ms) plus the \
                     {HEARTBEAT_PERIOD_MS} ms heartbeat period, found {} ms: a stage stopped \
                     for less than fault_after_ms (a host stall the gate rides out with a \
                     hold) would be killed as hung, and its restart disarms the gate \
                     (leave the key out: it follows fault_after_ms)",
                    self.heartbeat_timeout_ms
                ),
            );
        }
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

    fn parse_with(text: &str, fault_after_ms: f64) -> Result<SupervisorConfig, String> {
        let mut c: SupervisorConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        c.resolve(fault_after_ms);
        let mut check = Check::new(Path::new("test.toml"));
        c.validate(fault_after_ms, &mut check);
        check.finish().map_err(|e| e.to_string())?;
        Ok(c)
    }

    fn parse(text: &str) -> Result<SupervisorConfig, String> {
        parse_with(text, 100.0)
    }

    #[test]
    fn an_empty_section_is_the_defaults() {
        let c = parse("").unwrap();
        assert_eq!(c, SupervisorConfig::default());
        assert_eq!(c.heartbeat_timeout_ms, 1000);
    }

    #[test]
    fn the_hang_timeout_follows_the_gates_fault_bound() {
        // The shipped gate faults after 1 s without input: a stage stopped for 0.99 s must not
        // look hung (its last heartbeat may be 100 ms older than the stop).
        assert_eq!(parse_with("", 1000.0).unwrap().heartbeat_timeout_ms, 1200);
        assert_eq!(parse_with("", 2500.0).unwrap().heartbeat_timeout_ms, 2700);
        assert_eq!(parse_with("", 100.0).unwrap().heartbeat_timeout_ms, 1000);
        // Written, it stays, and must leave the gate's bound room.
        let c = parse_with("heartbeat_timeout_ms = 1500", 1000.0).unwrap();
        assert_eq!(c.heartbeat_timeout_ms, 1500);
        let e = parse_with("heartbeat_timeout_ms = 1000", 1000.0).unwrap_err();
        assert!(
            e.contains("supervisor.heartbeat_timeout_ms")
                && e.contains("gate.fault_after_ms (1000 ms)")
                && e.contains("found 1000 ms"),
            "{e}"
        );
        assert!(parse_with("heartbeat_timeout_ms = 1101", 1000.0).is_ok());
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
