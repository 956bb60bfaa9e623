//! The process plan of the binaries measured, read from their own `dynreg up --dry-run
//! --json`: which processes the benchmark measures, waits for and restarts, in which order.

use std::path::Path;
use std::process::Command;

use dynreg_messages::ProcessKind;
use dynreg_supervision::process::SUPERVISOR_BINARY;

use crate::error::BenchError;
use crate::procs;

/// The process plan of the measured binaries, from their own `dynreg up --dry-run --json`
/// (a binary folder of another checkout may plan another set).
#[derive(Debug, Clone, PartialEq)]
pub struct SetPlan {
    /// The processes measured, in the plan's stop order (upstream first, the recorder last):
    /// every planned one but the viewers beside the sample's path (OpenIGTLink, Foxglove).
    pub measured: Vec<ProcessKind>,
    /// The planned processes with a heartbeat, comma-separated (what `dynreg status
    /// --wait-for` takes).
    pub heartbeats: String,
    /// Every binary the set runs (`dynreg` and the plan's).
    pub binaries: Vec<String>,
}

impl SetPlan {
    /// The plan `dynreg up --dry-run --json --output OUTPUT` prints for `config` (`null`: the
    /// latency rounds; `variable`: the tracking round, with the simulated controller).
    pub fn read(bin_dir: &Path, config: &Path, output: &str) -> Result<SetPlan, BenchError> {
        let dynreg = bin_dir.join(SUPERVISOR_BINARY);
        if !dynreg.is_file() {
            return Err(BenchError::Missing(dynreg));
        }
        let out = procs::output(
            Command::new(&dynreg)
                .args(["up", "--dry-run", "--json", "--instance", "bench"])
                .arg("--config")
                .arg(config)
                .args(["--output", output]),
        )?;
        if !out.status.success() {
            return Err(BenchError::Step(format!(
                "dynreg up --dry-run failed: {}",
                procs::last_line(&out.stderr)
            )));
        }
        SetPlan::parse(&String::from_utf8_lossy(&out.stdout))
    }

    /// The plan from the dry run's JSON.
    pub fn parse(json: &str) -> Result<SetPlan, BenchError> {
        let value: serde_json::Value = serde_json::from_str(json)?;
        let bad = |what: &str| BenchError::Step(format!("dynreg up --dry-run --json: {what}"));
        let kind = |v: &serde_json::Value| {
            v.as_str()
                .and_then(ProcessKind::from_name)
                .ok_or_else(|| bad(&format!("unknown process {v}")))
        };
        let start = value["start"]
            .as_array()
            .ok_or_else(|| bad("no start list"))?;
        let mut heartbeats = Vec::new();
        let mut binaries = vec![SUPERVISOR_BINARY.to_owned()];
        for stage in start {
            let k = kind(&stage["stage"])?;
            if stage["heartbeat"].as_bool().unwrap_or(k.has_heartbeat()) {
                heartbeats.push(k.name());
            }
            binaries.push(k.binary().to_owned());
        }
        let stop = value["stop"]
            .as_array()
            .ok_or_else(|| bad("no stop list"))?;
        let mut measured = Vec::new();
        for v in stop {
            let k = kind(v)?;
            if !matches!(
                k,
                ProcessKind::Igtl | ProcessKind::Foxglove | ProcessKind::Operator
            ) {
                measured.push(k);
            }
        }
        Ok(SetPlan {
            measured,
            heartbeats: heartbeats.join(","),
            binaries,
        })
    }

    /// The order of the restart measurement: the measured processes upstream first, but the
    /// gate after the others whose "first sent" needs an armed gate (it restarts disarmed),
    /// and the recorder last (its restart starts a new segment).
    pub fn restart_order(&self) -> Vec<ProcessKind> {
        let mut order: Vec<ProcessKind> = self
            .measured
            .iter()
            .copied()
            .filter(|k| !matches!(k, ProcessKind::Safety | ProcessKind::Recorder))
            .collect();
        for last in [ProcessKind::Safety, ProcessKind::Recorder] {
            if self.measured.contains(&last) {
                order.push(last);
            }
        }
        order
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DRY_RUN: &str = r#"{
      "output_mode": "null",
      "start": [
        {"stage": "recorder", "binary": "dynreg-recorder", "heartbeat": true},
        {"stage": "denso-output", "binary": "dynreg-denso-output", "heartbeat": true},
        {"stage": "safety", "binary": "dynreg-safety", "heartbeat": true},
        {"stage": "registration", "binary": "dynreg-registration", "heartbeat": true},
        {"stage": "acquisition", "binary": "dynreg-acquisition", "heartbeat": true},
        {"stage": "igtl", "binary": "dynreg-igtl", "heartbeat": true}
      ],
      "stop": ["igtl", "acquisition", "registration", "safety", "denso-output", "recorder"]
    }"#;

    #[test]
    fn the_plan_gives_the_measured_processes_the_heartbeats_and_the_restart_order() {
        let plan = SetPlan::parse(DRY_RUN).unwrap();
        assert_eq!(
            plan.measured,
            [
                ProcessKind::Acquisition,
                ProcessKind::Registration,
                ProcessKind::Safety,
                ProcessKind::Output,
                ProcessKind::Recorder
            ]
        );
        assert_eq!(
            plan.heartbeats,
            "recorder,denso-output,safety,registration,acquisition,igtl"
        );
        assert_eq!(plan.binaries[0], "dynreg");
        assert!(plan.binaries.contains(&"dynreg-igtl".to_owned()));
        assert_eq!(
            plan.restart_order(),
            [
                ProcessKind::Acquisition,
                ProcessKind::Registration,
                ProcessKind::Output,
                ProcessKind::Safety,
                ProcessKind::Recorder
            ]
        );
        assert!(SetPlan::parse(r#"{"start": [{"stage": "gate"}], "stop": []}"#).is_err());
        assert!(SetPlan::parse("{}").is_err());
    }
}
