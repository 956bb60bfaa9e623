//! The simulated set the suite runs: the MicroScribe emulator on a pseudo-terminal (the
//! driver's child) and `dynreg up` in variable mode against the simulated controller, with
//! the acquisition reading the emulator. Operator requests and what the gate decides are
//! seen over the set's own shared memory, as `dynreg` sees them.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::bail;
use dynreg_config::CellConfig;
use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{
    Command, ControlOp, ControlReply, ControlRequest, GateState, OutputMode, ProcessKind,
    StageStatus,
};
use dynreg_runtime::{Ports, TopicSubscriber, now_ns};
use dynreg_supervision::{
    Launch, Launched, Launcher, ParentDeath, Plan, PlanOptions, RunDir, Stopped,
};

/// The output mode the suite's set runs: against the simulated controller.
const OUTPUT: OutputMode = OutputMode::Variable;

/// Where the set's files go and which binaries run it.
#[derive(Debug, Clone)]
pub struct SetFiles {
    /// The binaries (`dynreg`, `dynreg-microscribe-emu`, the stages).
    pub bin_dir: PathBuf,
    /// The configuration (a copy with its own controller port).
    pub config: PathBuf,
    /// The run folder.
    pub run: PathBuf,
    /// The suite's output folder (logs of the driver's children).
    pub out: PathBuf,
    /// The instance.
    pub instance: Instance,
    /// The emulator's motion profile.
    pub profile: String,
}

impl SetFiles {
    /// The emulated arm's pty link (what the acquisition opens).
    pub fn link(&self) -> PathBuf {
        self.run.join("microscribe")
    }
}

/// Spawns `launch` with its output in `log`, as a child that gets SIGTERM when the driver
/// dies (so nothing outlives a killed suite). Called from the main thread: Linux sends the
/// signal when the spawning thread ends.
fn spawn_child(mut launch: Launch, log: PathBuf) -> anyhow::Result<Launched> {
    launch.log = log;
    launch.parent_death = ParentDeath::Signal;
    Ok(launch.spawn()?)
}

/// What the driver watches of the gate.
#[derive(Debug, Default)]
pub struct GateView {
    /// The newest command seen.
    pub latest: Option<Command>,
    /// When it arrived (driver's clock, ns).
    pub latest_seen_ns: u64,
    /// Tracking commands sent after the mark (brief holds in between do not reset it: on
    /// this host a late sample holds the gate for a few ms several times a minute).
    pub tracking_run: usize,
    /// True when the newest command tracks.
    pub latest_tracks: bool,
    /// Commands before this gate stamp are not counted.
    pub mark_ns: u64,
    /// Since when the gate holds without a break (ns), if it does.
    pub holding_since_ns: Option<u64>,
}

/// The running set.
pub struct Set {
    /// Its files.
    pub files: SetFiles,
    launcher: Launcher,
    /// The stages of the plan that send heartbeats (what a start waits for).
    heartbeats: Vec<ProcessKind>,
    emulator: Option<Launched>,
    up: Option<Launched>,
    ports: Ports,
    commands: TopicSubscriber<Command>,
    status: TopicSubscriber<StageStatus>,
    /// The newest heartbeat per stage: (pid, when it arrived).
    beats: HashMap<u32, (u32, u64)>,
    /// The gate as seen.
    pub gate: GateView,
}

impl Set {
    /// Starts the emulator and `dynreg up`, and waits for every stage's heartbeat.
    pub fn start(files: SetFiles) -> anyhow::Result<Set> {
        let cell = CellConfig::load(&files.config).map_err(|e| anyhow::anyhow!("{e}"))?;
        let plan = Plan::new(
            &cell.output,
            &PlanOptions {
                output: Some(OUTPUT),
                ..PlanOptions::new(
                    &cell,
                    files.config.clone(),
                    files.instance.clone(),
                    files.run.clone(),
                )
            },
        );
        let heartbeats = plan.with_heartbeat().map(|s| s.kind).collect();
        let launcher = Launcher::new(&files.bin_dir, RunDir::new(&files.run));
        let emu = launcher.tool(
            "microscribe-emu",
            "dynreg-microscribe-emu",
            vec![
                "--config".into(),
                files.config.display().to_string(),
                "--profile".into(),
                files.profile.clone(),
                "--link".into(),
                files.link().display().to_string(),
            ],
        );
        let emulator = spawn_child(emu, files.out.join("microscribe-emu.log"))?;
        let deadline = Instant::now() + Duration::from_secs(10);
        while !files.link().exists() {
            if Instant::now() > deadline {
                bail!(
                    "the MicroScribe emulator made no pty link within 10 s (see {})",
                    files.out.join("microscribe-emu.log").display()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let ports = Ports::new(files.instance.clone(), "faults")?;
        let commands = ports.subscriber::<Command>(Topic::Command, 16_384)?;
        let status = ports.subscriber::<StageStatus>(Topic::Status, 1024)?;
        let mut set = Set {
            files,
            launcher,
            heartbeats,
            emulator: Some(emulator),
            up: None,
            ports,
            commands,
            status,
            beats: HashMap::new(),
            gate: GateView::default(),
        };
        set.start_up()?;
        Ok(set)
    }

    /// Starts `dynreg up` in the run folder (again, after its kill: the recording continues
    /// in the next segment, the registration is reloaded from the run folder), and waits
    /// until every stage sent a heartbeat from a process started since.
    pub fn start_up(&mut self) -> anyhow::Result<()> {
        let f = &self.files;
        let extra = [
            "--output",
            OUTPUT.name(),
            "--",
            "--source",
            "microscribe",
            "--port",
        ]
        .map(String::from)
        .into_iter()
        .chain([f.link().display().to_string()])
        .collect::<Vec<_>>();
        let mut up = self
            .launcher
            .supervisor(&f.config, f.instance.as_str(), &extra);
        up.env.push(("RUST_LOG".into(), "info".into()));
        let since = now_ns();
        self.up = Some(spawn_child(up, f.out.join("up.log"))?);
        self.wait_for_heartbeats(since, Duration::from_secs(60))
    }

    /// Waits until every stage sent a heartbeat that arrived after `since_ns`.
    pub fn wait_for_heartbeats(&mut self, since_ns: u64, timeout: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll()?;
            let missing: Vec<ProcessKind> = self
                .heartbeats
                .iter()
                .copied()
                .filter(|s| self.beats.get(&s.code()).is_none_or(|b| b.1 <= since_ns))
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if Instant::now() > deadline {
                bail!(
                    "no heartbeat of {missing:?} within {timeout:?} (see {})",
                    self.files.out.join("up.log").display()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Reads every command and heartbeat that arrived.
    pub fn poll(&mut self) -> anyhow::Result<()> {
        let now = now_ns();
        let gate = &mut self.gate;
        self.commands.drain(|c| {
            gate.latest = Some(*c);
            gate.latest_seen_ns = now;
            let tracking = c.state == GateState::Tracking.code() && c.motion_allowed != 0;
            if c.header.timeline.t_gate_send_ns > gate.mark_ns && tracking {
                gate.tracking_run += 1;
            }
            gate.latest_tracks = tracking;
            if c.state == GateState::Holding.code() {
                gate.holding_since_ns.get_or_insert(now);
            } else {
                gate.holding_since_ns = None;
            }
        })?;
        let beats = &mut self.beats;
        self.status.drain(|s| {
            beats.insert(s.stage, (s.pid, now));
        })?;
        Ok(())
    }

    /// Counts Tracking commands from now on only.
    pub fn mark(&mut self) {
        self.gate.mark_ns = now_ns();
        self.gate.tracking_run = 0;
    }

    /// One operator request; `Ok(None)` when nobody answered within a second.
    pub fn request(
        &self,
        service: ControlService,
        op: ControlOp,
        registration_id: u64,
    ) -> anyhow::Result<Option<ControlReply>> {
        let client = self.ports.control_client(service)?;
        let request = ControlRequest {
            registration_id,
            ..ControlRequest::from_this_process(op, now_ns())
        };
        Ok(client.request(request, Duration::from_secs(1)).ok())
    }

    /// The pid of a process of the run (`None`: the supervisor) from its pid file.
    pub fn pid(&self, stage: Option<ProcessKind>) -> Option<u32> {
        let run = self.launcher.run_dir();
        match stage {
            None => run.supervisor().ok().flatten().map(|p| p.pid),
            Some(kind) => run
                .stages()
                .ok()?
                .into_iter()
                .find(|p| p.name == kind.name() && p.state.alive())
                .map(|p| p.pid),
        }
    }

    /// The emulator's pid.
    pub fn emulator_pid(&self) -> Option<u32> {
        self.emulator.as_ref().map(Launched::pid)
    }

    /// Kills the supervisor with SIGKILL, reaps it, and waits until every stage it started
    /// is gone (they get SIGTERM from Linux and stop cleanly, the gate and the output
    /// holding first).
    pub fn kill_supervisor(&mut self, timeout: Duration) -> anyhow::Result<()> {
        if let Some(up) = self.up.take() {
            let _ = up.kill();
        }
        let run = self.launcher.run_dir();
        let deadline = Instant::now() + timeout;
        loop {
            let alive: Vec<String> = run
                .stages()
                .map_err(anyhow::Error::msg)?
                .into_iter()
                .filter(|p| p.state.alive())
                .map(|p| p.to_string())
                .collect();
            if alive.is_empty() {
                return Ok(());
            }
            if Instant::now() > deadline {
                bail!("still alive {timeout:?} after the supervisor's kill: {alive:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Stops the set (SIGTERM to `dynreg up`, which stops the stages in order) and the
    /// emulator.
    pub fn stop(mut self) -> anyhow::Result<()> {
        let result = self.stop_up();
        if let Some(emu) = self.emulator.take() {
            emu.stop(Duration::from_secs(5));
        }
        result
    }

    fn stop_up(&mut self) -> anyhow::Result<()> {
        let Some(up) = self.up.take() else {
            return Ok(());
        };
        if up.stop(Duration::from_secs(30)) == Stopped::Killed {
            bail!("dynreg up did not stop within 30 s of SIGTERM (killed)");
        }
        Ok(())
    }
}

impl Drop for Set {
    fn drop(&mut self) {
        let _ = self.stop_up();
        if let Some(emu) = self.emulator.take() {
            emu.stop(Duration::from_secs(5));
        }
    }
}
