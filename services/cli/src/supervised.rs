//! The set under supervision: each planned stage with its process (started through the
//! plan's launcher), its life under the restart policy, and starting, reaping and stopping
//! one.

use std::time::Duration;

use anyhow::bail;
use dynreg_messages::ProcessKind;
use dynreg_runtime::now_ns;
use dynreg_supervision::exits::PidFd;
use dynreg_supervision::{
    AfterExit, Exit, LaunchError, Launched, Launcher, PlannedStage, StageLife, Stopped,
};

use crate::event_log::Run;

/// One planned stage under supervision.
pub struct Supervised {
    pub planned: PlannedStage,
    pub process: Option<Launched>,
    /// Readable once `process` has exited (cleared with `process`): the loop sleeps on it.
    pub exit_fd: Option<PidFd>,
    pub life: StageLife,
    /// Started once already (the simulated controller's port is waited for only then).
    pub ever_started: bool,
}

/// The supervised set. Dropping it stops every stage still running (stop order): whatever
/// way `up` leaves after the first start (an error, a panic), nothing it started is left
/// running on its own.
pub struct Set {
    pub run: Run,
    pub launcher: Launcher,
    pub stages: Vec<Supervised>,
    pub stop_grace: Duration,
}

impl Set {
    /// Stops every stage in the plan's stop order.
    pub fn stop_all(&mut self) {
        for kind in ProcessKind::stop_order() {
            if let Some(i) = self.stages.iter().position(|s| s.planned.kind == kind) {
                let grace = self.stop_grace;
                stop_stage(&mut self.run, &mut self.stages[i], grace);
            }
        }
    }
}

impl Drop for Set {
    fn drop(&mut self) {
        if self.stages.iter().any(|s| s.process.is_some()) {
            self.run
                .event("stopping the set (the supervisor is leaving)");
            self.stop_all();
        }
    }
}

/// Starts `stage` with `extra` arguments after the plan's; a failed exec is the policy's
/// (retried after a backoff), a log or pid file that cannot be written ends supervision.
pub fn start(
    run: &mut Run,
    launcher: &Launcher,
    stage: &mut Supervised,
    extra: &[String],
) -> anyhow::Result<()> {
    let name = stage.planned.kind.name();
    let launch = launcher.planned(&stage.planned, extra);
    match launch.spawn() {
        Ok(process) => {
            let pid = process.pid();
            // Without a pidfd (a kernel before 5.3) the exit is seen on the next tick.
            stage.exit_fd = PidFd::open(pid).ok();
            stage.process = Some(process);
            stage.life.started(pid, now_ns());
            run.event(&format!(
                "{name}: started pid {pid}: {}",
                launch.command_line()
            ));
        }
        Err(LaunchError::Spawn { source, .. }) => {
            let after = stage.life.spawn_failed(now_ns());
            run.event(&format!(
                "{name}: cannot start: {source}; retry in {} ms",
                after.as_millis()
            ));
        }
        Err(e) => return Err(e.into()),
    }
    Ok(())
}

/// Stops `stage` with `grace` (SIGTERM, then SIGKILL) and logs how it ended.
pub fn stop_stage(run: &mut Run, stage: &mut Supervised, grace: Duration) {
    stage.exit_fd = None;
    let Some(process) = stage.process.take() else {
        return;
    };
    let name = stage.planned.kind.name();
    match process.stop(grace) {
        Stopped::Exited(status) => {
            run.event(&format!("{name}: stopped ({})", Exit::from_status(status)))
        }
        Stopped::Killed => run.event(&format!(
            "{name}: did not stop within {} ms; killed",
            grace.as_millis()
        )),
    }
}

/// A stage's process ended (`ran`: for how long): log it and apply the policy. Repeated
/// shared-memory failures end supervision with an error (the caller stops the set).
pub fn reap(
    run: &mut Run,
    stage: &mut Supervised,
    exit: Exit,
    ran: Duration,
) -> anyhow::Result<()> {
    let name = stage.planned.kind.name();
    let ran = ran.as_secs_f64();
    stage.process = None;
    stage.exit_fd = None;
    match stage.life.exited(exit, now_ns()) {
        AfterExit::Restart { after } => run.event(&format!(
            "{name}: {exit} after {ran:.1} s; restart in {} ms",
            after.as_millis()
        )),
        AfterExit::Park { .. } => {
            run.event(&format!("{name}: {exit} after {ran:.1} s; not restarted"))
        }
        AfterExit::StopTheSet { ipc_failures } => {
            run.event(&format!("{name}: {exit} after {ran:.1} s"));
            bail!(
                "{name} could not open its shared memory {ipc_failures} times in a row \
                 (another process may hold its topic: see logs/{name}.log)"
            );
        }
    }
    Ok(())
}
