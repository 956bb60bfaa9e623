//! One dynreg set for one round: `dynreg up --output null` (or `variable`, against the
//! simulated controller, for the tracking round) from a binary folder, registered and armed
//! as `scripts/demo.sh` does, stopped with `dynreg down`.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use dynreg_messages::ProcessKind;
use dynreg_supervision::{LaunchError, Launcher, RunDir};

use crate::error::{BenchError, io};
use crate::procs;
use crate::set_plan::SetPlan;

/// What every set of a run is started with.
#[derive(Debug, Clone)]
pub struct PipelineOptions {
    /// The folder of `dynreg` and the stage binaries.
    pub bin_dir: PathBuf,
    /// The cell configuration (absolute).
    pub config: PathBuf,
    /// The simulated digitizer's motion profile.
    pub profile: String,
    /// The measured binaries' plan with the null sink.
    pub plan: SetPlan,
    /// Their plan in variable mode (with the simulated controller), for the tracking round.
    pub tracking_plan: Option<SetPlan>,
}

/// What the set's output drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// The null sink (the latency rounds: nothing beyond the output).
    Null,
    /// Variable mode against dynreg-sim-rc8 (the tracking round: the truth is recorded).
    Variable,
}

impl Output {
    /// Its `--output` name.
    pub fn name(self) -> &'static str {
        match self {
            Output::Null => "null",
            Output::Variable => "variable",
        }
    }
}

/// A running set.
pub struct PipelineSet {
    options: PipelineOptions,
    plan: SetPlan,
    up: Child,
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

    /// Starts `dynreg up` in `run_dir` with the null sink and the acquisition at
    /// `period_us`, and waits until every stage with a heartbeat reports.
    pub fn start(
        options: &PipelineOptions,
        run_dir: &Path,
        instance: &str,
        period_us: u32,
    ) -> Result<PipelineSet, BenchError> {
        Self::start_with(
            options,
            Output::Null,
            &options.profile,
            run_dir,
            instance,
            period_us,
        )
    }

    /// As [`PipelineSet::start`], with the output and the profile named.
    pub fn start_with(
        options: &PipelineOptions,
        output: Output,
        profile: &str,
        run_dir: &Path,
        instance: &str,
        period_us: u32,
    ) -> Result<PipelineSet, BenchError> {
        let plan = match output {
            Output::Null => options.plan.clone(),
            Output::Variable => options.tracking_plan.clone().ok_or_else(|| {
                BenchError::Step("no variable-mode plan was read for the tracking round".into())
            })?,
        };
        fs::create_dir_all(run_dir).map_err(io(run_dir))?;
        let launcher = Launcher::new(&options.bin_dir, RunDir::new(run_dir));
        let extra: Vec<String> = [
            "--output",
            output.name(),
            "--",
            "--source",
            "sim",
            "--profile",
        ]
        .iter()
        .map(|a| (*a).to_owned())
        .chain([
            profile.to_owned(),
            "--period-us".to_owned(),
            period_us.to_string(),
        ])
        .collect();
        let mut up = launcher.supervisor(&options.config, instance, &extra);
        up.env.push(("DYNREG_INSTANCE".into(), instance.to_owned()));
        let up = up
            .spawn()
            .map_err(|e| match e {
                LaunchError::Spawn { program, source } => BenchError::Spawn { program, source },
                other => BenchError::Step(other.to_string()),
            })?
            .into_child();
        let set = PipelineSet {
            options: options.clone(),
            plan,
            up,
            run_dir: run_dir.to_owned(),
            instance: instance.to_owned(),
            stopped: false,
        };
        let stages = &set.plan.heartbeats;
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
        // The capture needs a still jaw: a sinusoid is still only near its turning points,
        // so ask often (as scripts/lib.sh does), for long enough on a busy host.
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while std::time::Instant::now() < deadline {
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
            std::thread::sleep(Duration::from_millis(20));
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
        self.up.id()
    }

    /// The plan this set was started with.
    pub fn plan(&self) -> &SetPlan {
        &self.plan
    }

    /// The run folder.
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// Stops the set (`dynreg down`) and waits for the supervisor.
    pub fn stop(mut self) -> Result<(), BenchError> {
        self.stopped = true;
        let down = procs::output(self.dynreg().arg("down").arg("--run").arg(&self.run_dir))?;
        let exited = procs::wait_for(&mut self.up, Duration::from_secs(15))?;
        if !down.status.success() || exited.is_none() {
            procs::kill(&mut self.up);
            return Err(BenchError::Step(format!(
                "dynreg down of {} failed: {}",
                self.run_dir.display(),
                procs::last_line(&down.stdout)
            )));
        }
        Ok(())
    }
}

impl Drop for PipelineSet {
    fn drop(&mut self) {
        if !self.stopped {
            let _ = procs::output(self.dynreg().arg("down").arg("--run").arg(&self.run_dir));
            if procs::wait_for(&mut self.up, Duration::from_secs(10))
                .ok()
                .flatten()
                .is_none()
            {
                procs::kill(&mut self.up);
            }
        }
    }
}
