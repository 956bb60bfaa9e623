//! The process runner: what every stage process does around its own logic, in one place.
//!
//! A process's `main` parses its arguments and hands them to [`run`] with its kind and its
//! body; the body gets a [`Start`] to load the configuration with ([`Start::config`]) and
//! to open the process ([`Start::open`]: shutdown, real-time priority, ports, heartbeat),
//! in the order its logic needs: a stage that builds its logic from the configuration does
//! so before any port is open, so a refused configuration leaves nothing behind.

use std::path::Path;
use std::process::ExitCode;

use dynreg_config::CellConfig;
use dynreg_config::realtime::RealtimeConfig;
use dynreg_config::wake::WakeMode;
use dynreg_messages::ProcessKind;
use dynreg_messages::service::Instance;

use crate::args::ProcessArgs;
use crate::exit::{ExitReason, Failure, run_process};
use crate::heartbeat::Heartbeat;
use crate::ports::Ports;
use crate::realtime::{Prepared, Scheduled};
use crate::signals::Shutdown;
use crate::wake::Pacing;

/// Runs the process `kind`: tracing set up, tied to the supervisor ([`run_process`]), then
/// `body`; its outcome becomes the exit code (a failure is logged and printed once).
pub fn run(
    kind: ProcessKind,
    args: ProcessArgs,
    body: impl FnOnce(Start) -> Result<ExitReason, Failure>,
) -> ExitCode {
    crate::trace::init(kind.name(), args.log_json);
    run_process(kind.name(), || body(Start { kind, args }))
}

/// A process before it has opened anything: its kind and common arguments.
#[derive(Debug)]
pub struct Start {
    kind: ProcessKind,
    args: ProcessArgs,
}

impl Start {
    /// A start for `kind` with `args` (tests; a process gets one from [`run`]).
    pub fn new(kind: ProcessKind, args: ProcessArgs) -> Self {
        Self { kind, args }
    }

    /// Which process this is.
    pub fn kind(&self) -> ProcessKind {
        self.kind
    }

    /// The configuration file given (`--config`).
    pub fn config_path(&self) -> &Path {
        &self.args.config
    }

    /// The cell configuration, loaded and checked; refused: exit 2 ([`ExitReason::Config`]).
    pub fn config(&self) -> Result<CellConfig, Failure> {
        CellConfig::load(&self.args.config).map_err(|e| Failure::new(ExitReason::Config, e))
    }

    /// The instance (`--instance`, else `$DYNREG_INSTANCE`, else the default).
    pub fn instance(&self) -> Result<Instance, Failure> {
        Ok(self.args.instance()?)
    }

    /// Opens a process that is never real-time (the recorder, the viewers): the
    /// SIGINT/SIGTERM handler, the ports under this process's node name, the heartbeat.
    pub fn open(&self) -> Result<Process, Failure> {
        self.open_scheduled(None)
    }

    /// Opens a pipeline stage: as [`Start::open`], prepared for real time as `[realtime]`
    /// says ([`crate::realtime::prepare`]: locked memory, timer slack, CPUs) before its
    /// ports are opened, so they are mapped into locked memory. It is still normally
    /// scheduled: the stage calls [`enter_realtime`] with [`Process::realtime`] once it has
    /// opened everything, as its loop begins, and the heartbeat says how it ended up.
    pub fn open_realtime(&self, realtime: &RealtimeConfig) -> Result<Process, Failure> {
        self.open_scheduled(Some(realtime))
    }

    fn open_scheduled(&self, realtime: Option<&RealtimeConfig>) -> Result<Process, Failure> {
        let instance = self.instance()?;
        let shutdown = Shutdown::install()?;
        let realtime = match (self.kind.realtime_priority(), realtime) {
            (Some(priority), Some(config)) => {
                crate::realtime::prepare(self.kind.name(), priority, config)
            }
            _ => Prepared::NORMAL,
        };
        let ports = Ports::new(instance.clone(), self.kind.name())?;
        // Its status says `normal` (the default) until the stage enters real time.
        let heartbeat = Heartbeat::new(&ports, self.kind)?;
        Ok(Process {
            kind: self.kind,
            instance,
            shutdown,
            ports,
            heartbeat,
            realtime,
        })
    }
}

/// An open process: what its loop works with.
#[derive(Debug)]
pub struct Process {
    /// Which process this is.
    pub kind: ProcessKind,
    /// Its instance (service prefix).
    pub instance: Instance,
    /// Its stop flag (a signal or a request).
    pub shutdown: Shutdown,
    /// Its iceoryx2 node and services.
    pub ports: Ports,
    /// Its status on `<instance>/status`.
    pub heartbeat: Heartbeat,
    /// Real time as prepared at the open, not yet entered ([`enter_realtime`]).
    pub realtime: Prepared,
}

/// Enters real time as prepared at the open ([`Prepared::enter`]) and says in the
/// heartbeat how the stage ended up scheduled. A stage calls it once, after its ports and
/// logic are open, as its loop begins: everything before ran at normal priority, so a
/// starting or restarting stage never holds a CPU against the running ones.
pub fn enter_realtime(realtime: Prepared, heartbeat: &mut Heartbeat) -> Scheduled {
    let scheduled = realtime.enter();
    let status = heartbeat.status_mut();
    status.scheduling = scheduled.scheduling.code();
    status.rt_priority = scheduled.priority;
    scheduled
}

/// How a stage paced by the pipeline's samples waits for them (`[wake]`): the event wait,
/// or the opt-in low-latency poll before each sample is due (one sample period,
/// `[acquisition] period_us`, after the last).
pub fn pacing(config: &CellConfig) -> Pacing {
    Pacing::new(
        config.wake.mode == WakeMode::LowLatency,
        config.acquisition.period_us,
        config.wake.lead_us,
        config.wake.window_us,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> ProcessArgs {
        ProcessArgs {
            config: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml"),
            instance: Some("runner-test".into()),
            log_json: false,
        }
    }

    #[test]
    fn a_configuration_that_cannot_be_loaded_is_exit_2_naming_the_file() {
        let args = ProcessArgs {
            config: "/nonexistent/dynreg.toml".into(),
            ..shipped()
        };
        let e = Start::new(ProcessKind::Safety, args).config().unwrap_err();
        assert_eq!(e.reason, ExitReason::Config);
        assert!(
            e.message.contains("/nonexistent/dynreg.toml"),
            "{}",
            e.message
        );
    }

    #[test]
    fn a_bad_instance_is_refused_before_anything_opens() {
        let args = ProcessArgs {
            instance: Some("no/slashes here".into()),
            ..shipped()
        };
        let e = Start::new(ProcessKind::Igtl, args).open().unwrap_err();
        assert_eq!(e.reason, ExitReason::Config);
    }

    #[test]
    fn the_pacing_follows_wake() {
        let mut config = Start::new(ProcessKind::Safety, shipped()).config().unwrap();
        config.wake.mode = WakeMode::Event;
        assert_eq!(pacing(&config), Pacing::Event);
        config.wake.mode = WakeMode::LowLatency;
        config.acquisition.period_us = 2000;
        config.wake.lead_us = 100;
        config.wake.window_us = 300;
        assert_eq!(
            pacing(&config),
            Pacing::LowLatency {
                period_ns: 2_000_000,
                lead_ns: 100_000,
                window_ns: 300_000
            }
        );
    }
}
