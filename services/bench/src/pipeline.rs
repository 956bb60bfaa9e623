//! One dynreg set for one round: `dynreg up --output null` from a binary folder, registered
//! and armed as `scripts/demo.sh` does, stopped with `dynreg down`.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use dynreg_messages::ProcessKind;
use dynreg_supervision::process::SUPERVISOR_BINARY;
use dynreg_supervision::{LaunchError, Launched, Launcher, RunDir};

use crate::error::{BenchError, io};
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
    /// The plan `dynreg up --dry-run --json --output null` prints for `config`.
    pub fn read(bin_dir: &Path, config: &Path) -> Result<SetPlan, BenchError> {
        let dynreg = bin_dir.join(SUPERVISOR_BINARY);
        if !dynreg.is_file() {
            return Err(BenchError::Missing(dynreg));
        }
        let out = procs::output(
            Command::new(&dynreg)
                .args(["up", "--dry-run", "--json", "--instance", "bench"])
                .arg("--config")
                .arg(config)
                .args(["--output", "null"]),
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
            if !matches!(k, ProcessKind::Igtl | ProcessKind::Foxglove) {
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

/// What every set of a run is started with.
#[derive(Debug, Clone)]
pub struct PipelineOptions {
    /// The folder of `dynreg` and the stage binaries.
    pub bin_dir: PathBuf,
    /// The cell configuration (absolute).
    pub config: PathBuf,
    /// The simulated digitizer's motion profile.
    pub profile: String,
    /// The measured binaries' plan.
    pub plan: SetPlan,
}

/// A running set.
pub struct PipelineSet {
    options: PipelineOptions,
    up: Launched,
    run_dir: PathBuf,
    instance: String,
    stopped: bool,
}

impl PipelineSet {
    fn dynreg(&self) -> Command {
        let mut c = Command::new(self.options.bin_dir.join("dynreg"));
        c.env("DYNREG_INSTANCE", &self.instance)
            .stdin(Stdio::null());
        c
    }

    /// Starts `dynreg up` in `run_dir` with the acquisition at `period_us`, and waits until
    /// every stage with a heartbeat reports.
    pub fn start(
        options: &PipelineOptions,
        run_dir: &Path,
        instance: &str,
        period_us: u32,
    ) -> Result<PipelineSet, BenchError> {
        fs::create_dir_all(run_dir).map_err(io(run_dir))?;
        let launcher = Launcher::new(&options.bin_dir, RunDir::new(run_dir));
        let extra: Vec<String> = ["--output", "null", "--", "--source", "sim", "--profile"]
            .iter()
            .map(|a| (*a).to_owned())
            .chain([
                options.profile.clone(),
                "--period-us".to_owned(),
                period_us.to_string(),
            ])
            .collect();
        let mut up = launcher.supervisor(&options.config, instance, &extra);
        up.env.push(("DYNREG_INSTANCE".into(), instance.to_owned()));
        let up = up.spawn().map_err(|e| match e {
            LaunchError::Spawn { program, source } => BenchError::Spawn { program, source },
            other => BenchError::Step(other.to_string()),
        })?;
        let set = PipelineSet {
            options: options.clone(),
            up,
            run_dir: run_dir.to_owned(),
            instance: instance.to_owned(),
            stopped: false,
        };
        let stages = &options.plan.heartbeats;
        let ready = procs::output(set.dynreg().args([
            "status",
            "--instance",
            instance,
            "--wait-for",
            stages,
            "--timeout-s",
            "30",
        ]))?;
        if !ready.status.success() {
            return Err(BenchError::Step(format!(
                "the set in {} did not come up ({}); see its logs/ and supervisor.log",
                run_dir.display(),
                procs::last_line(&ready.stderr)
            )));
        }
        Ok(set)
    }

    /// Captures a registration and arms exactly it (the gate then tracks and the output's
    /// null sink "sends" every command); returns its id.
    pub fn register_and_arm(&self) -> Result<String, BenchError> {
        let mut last = String::new();
        for _ in 0..50 {
            let out = procs::output(self.dynreg().arg("register"))?;
            let text = String::from_utf8_lossy(&out.stdout);
            let id = text.lines().find_map(|l| {
                l.strip_prefix("arm it with: dynreg arm --registration ")
                    .map(|id| id.trim().to_owned())
            });
            if let (true, Some(id)) = (out.status.success(), id) {
                let arm = procs::output(self.dynreg().args(["arm", "--registration", &id]))?;
                if arm.status.success() {
                    return Ok(id);
                }
                last = procs::last_line(&arm.stdout);
            } else {
                last = format!(
                    "{} {}",
                    procs::last_line(&out.stdout),
                    procs::last_line(&out.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Err(BenchError::Step(format!(
            "could not register and arm the set in {}: {last}",
            self.run_dir.display()
        )))
    }

    /// Arms `registration` again (after a restarted gate came back disarmed).
    pub fn arm(&self, registration: &str) -> bool {
        procs::output(self.dynreg().args(["arm", "--registration", registration]))
            .is_ok_and(|o| o.status.success())
    }

    /// The pid of a stage now (from its pid file).
    pub fn pid(&self, stage: ProcessKind) -> Option<u32> {
        procs::read_pid(&RunDir::new(&self.run_dir).pid_file(stage))
    }

    /// The supervisor's pid.
    pub fn supervisor_pid(&self) -> u32 {
        self.up.pid()
    }

    /// The measured binaries' plan.
    pub fn plan(&self) -> &SetPlan {
        &self.options.plan
    }

    /// The run folder.
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// Stops the set (`dynreg down`) and waits for the supervisor.
    pub fn stop(mut self) -> Result<(), BenchError> {
        self.stopped = true;
        let down = procs::output(self.dynreg().arg("down").arg("--run").arg(&self.run_dir))?;
        let exited = wait_for(&mut self.up, Duration::from_secs(15))?;
        if !down.status.success() || exited.is_none() {
            kill(&mut self.up);
            return Err(BenchError::Step(format!(
                "dynreg down of {} failed: {}",
                self.run_dir.display(),
                procs::last_line(&down.stdout)
            )));
        }
        Ok(())
    }
}

/// Waits until the supervisor exits or `limit` passes (`None`: still running).
fn wait_for(up: &mut Launched, limit: Duration) -> Result<Option<ExitStatus>, BenchError> {
    let deadline = Instant::now() + limit;
    loop {
        match up.try_wait() {
            Ok(Some(status)) => return Ok(Some(status)),
            Ok(None) if Instant::now() >= deadline => return Ok(None),
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => {
                return Err(BenchError::Step(format!(
                    "waiting for pid {}: {e}",
                    up.pid()
                )));
            }
        }
    }
}

/// Kills and reaps the supervisor if it still runs.
fn kill(up: &mut Launched) {
    if up.running() {
        // SIGKILL to its own pid, then reaped.
        up.signal(libc::SIGKILL);
        let _ = wait_for(up, Duration::from_secs(5));
    }
}

impl Drop for PipelineSet {
    fn drop(&mut self) {
        if !self.stopped {
            let _ = procs::output(self.dynreg().arg("down").arg("--run").arg(&self.run_dir));
            if wait_for(&mut self.up, Duration::from_secs(10))
                .ok()
                .flatten()
                .is_none()
            {
                kill(&mut self.up);
            }
        }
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
