//! `dynreg up` / `dynreg down` / `dynreg up --dry-run`: start the set, supervise it, stop it in
//! order. What runs and the rules are `dynreg_supervision`'s (the plan, the restart
//! policy); this file starts, watches and stops the processes.
//!
//! A run folder holds everything of one run:
//! ```text
//! runs/<date>-<time>-<instance>/
//!   supervisor.pid   the `dynreg up` process (removed when it stops cleanly)
//!   instance         the instance name
//!   config.toml      the configuration the run was started with (a copy)
//!   acquisition.args the acquisition's arguments, one per line; rewriting it swaps the source
//!   events.log       starts, exits (with code and meaning), hangs, restarts, the stop
//!   logs/<stage>.log each process's stdout and stderr
//!   pids/<stage>.pid each running process's pid
//! runs/current -> the newest run folder
//! ```
//! Each stage runs in its own process group so that a Ctrl-C on the terminal reaches only the
//! supervisor, which then stops the stages upstream first (the plan's stop order). Each is
//! started with `DYNREG_SUPERVISOR_PID` (see `dynreg_runtime::parent`): if the supervisor
//! dies, however it dies, every stage gets SIGTERM and stops cleanly. The stages are spawned
//! from this (main) thread: Linux sends that signal when the thread that forked ends.

use std::fs;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, bail};
use dynreg_messages::service::{Instance, Topic};
use dynreg_messages::{OutputMode, ProcessKind, StageStatus, qos};
use dynreg_runtime::parent::SUPERVISOR_PID_ENV;
use dynreg_runtime::signals::Shutdown;
use dynreg_runtime::{PolledSubscriber, Ports, now_ns};
use dynreg_supervision::exits::{PidFd, wait_any_exit};
use dynreg_supervision::{
    AfterExit, Exit, Plan, PlanOptions, PlannedStage, RestartPolicy, RunDir, RunProcess,
    SimRc8Choice, StageLife, Watch,
};

/// `dynreg up` options.
#[derive(Debug, Clone, clap::Args)]
pub struct UpArgs {
    #[command(flatten)]
    pub set: SetArgs,
    /// Where run folders are created.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Use exactly this run folder (created if missing).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Directory of the dynreg binaries (default: beside this `dynreg`).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Arguments for the acquisition after `--`, e.g. `-- --source sim --profile jerk`
    /// (default: what the configuration says).
    #[arg(last = true)]
    pub acquisition: Vec<String>,
    /// Start nothing: print the stages `up` would start (binary, arguments), in start order.
    #[arg(long)]
    pub dry_run: bool,
    /// With `--dry-run`: only the names of the stages that send heartbeats, comma-separated
    /// (what `dynreg status --wait-for` takes).
    #[arg(long, requires = "dry_run", conflicts_with = "json")]
    pub heartbeats: bool,
    /// With `--dry-run`: JSON.
    #[arg(long, requires = "dry_run")]
    pub json: bool,
}

/// What decides the stage plan: shared by `up` and `up --dry-run`.
#[derive(Debug, Clone, clap::Args)]
pub struct SetArgs {
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    pub config: PathBuf,
    /// The instance (prefix of every service); default `$DYNREG_INSTANCE` or `dynreg`.
    #[arg(long)]
    pub instance: Option<String>,
    /// Record to this MCAP file (default: `<run folder>/recording.mcap`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Do not start the recorder.
    #[arg(long)]
    pub no_record: bool,
    /// Start the simulated controller: `auto` (when the output talks b-CAP to a loopback
    /// address), `yes` or `no`.
    #[arg(long, default_value = "auto")]
    pub sim_rc8: SimRc8Choice,
    /// Output mode override for `dynreg-denso-output` (`null`, `variable`, `slave`).
    #[arg(long)]
    pub output: Option<String>,
}

impl SetArgs {
    /// The configuration (checked), the instance and the plan for run folder `dir`.
    fn plan(&self, dir: &Path) -> anyhow::Result<(dynreg_config::CellConfig, Instance, Plan)> {
        let instance = Instance::resolve(self.instance.as_deref())?;
        let cell =
            dynreg_config::CellConfig::load(&self.config).map_err(|e| anyhow::anyhow!("{e}"))?;
        let output =
            match &self.output {
                None => None,
                Some(name) => Some(OutputMode::from_name(name).with_context(|| {
                    format!("--output {name:?}: expected null, variable or slave")
                })?),
            };
        let config = self
            .config
            .canonicalize()
            .with_context(|| format!("cannot find {}", self.config.display()))?;
        let options = PlanOptions {
            config,
            instance: instance.clone(),
            run_dir: dir.to_owned(),
            record: self.record.clone(),
            no_record: self.no_record,
            sim_rc8: self.sim_rc8,
            output,
            igtl: cell.igtl.enabled,
            foxglove: cell.foxglove.enabled,
        };
        let plan = Plan::new(&cell.output, &options);
        Ok((cell, instance, plan))
    }
}

/// `dynreg up --dry-run`: the stages `dynreg up` would start, in start order (the run
/// folder is `--run`, else `runs/<instance>`, for display only).
fn dry_run(args: &UpArgs) -> anyhow::Result<ExitCode> {
    let instance = Instance::resolve(args.set.instance.as_deref())?;
    let dir = args
        .run
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(instance.as_str()));
    let (_, _, plan) = args.set.plan(&dir)?;
    if args.heartbeats {
        let names: Vec<&str> = plan.with_heartbeat().map(|s| s.kind.name()).collect();
        println!("{}", names.join(","));
    } else if args.json {
        let stages: Vec<serde_json::Value> = plan
            .stages()
            .iter()
            .map(|s| {
                serde_json::json!({
                    "stage": s.kind.name(),
                    "binary": s.kind.binary(),
                    "args": s.args,
                    "heartbeat": s.kind.has_heartbeat(),
                    "realtime_priority": s.kind.realtime_priority(),
                    "source_args": s.kind.takes_source_args(),
                })
            })
            .collect();
        let stop: Vec<&str> = ProcessKind::stop_order()
            .filter(|k| plan.get(*k).is_some())
            .map(ProcessKind::name)
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "output_mode": plan.output_mode().name(),
                "start": stages,
                "stop": stop,
            }))?
        );
    } else {
        println!("start order (stopped in reverse):");
        for (i, s) in plan.stages().iter().enumerate() {
            let source = if s.kind.takes_source_args() {
                " + acquisition.args"
            } else {
                ""
            };
            println!(
                "{} {:<13} {} {}{source}",
                i + 1,
                s.kind.name(),
                s.kind.binary(),
                s.args.join(" ")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn bin_dir(args: &UpArgs) -> anyhow::Result<PathBuf> {
    if let Some(dir) = &args.bin_dir {
        return Ok(dir.clone());
    }
    let exe = std::env::current_exe().context("cannot find the dynreg executable")?;
    Ok(exe
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".")))
}

fn wall_stamp() -> String {
    let secs = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    // UTC date and time from the epoch, without a date library.
    let days = secs / 86_400;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// Howard Hinnant's days-to-civil algorithm (proleptic Gregorian, UTC).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// The run folder and its event log.
struct Run {
    dir: RunDir,
    events: fs::File,
}

impl Run {
    fn event(&mut self, line: &str) {
        let stamp = wall_stamp();
        let _ = writeln!(self.events, "{stamp} {line}");
        // Not println!: a closed terminal must not panic the supervisor.
        let _ = writeln!(std::io::stdout(), "{stamp} {line}");
    }

    fn logs(&self) -> PathBuf {
        self.dir.path().join("logs")
    }
}

/// One planned stage under supervision.
struct Supervised {
    planned: PlannedStage,
    program: PathBuf,
    child: Option<Child>,
    /// Readable once `child` has exited (cleared with `child`): the loop sleeps on it.
    exit_fd: Option<PidFd>,
    started: Instant,
    life: StageLife,
    /// Started once already (the simulated controller's port is waited for only then).
    ever_started: bool,
}

/// The supervised set. Dropping it stops every stage still running (stop order): whatever
/// way `up` leaves after the first start (an error, a panic), nothing it started is left
/// running on its own.
struct Set {
    run: Run,
    stages: Vec<Supervised>,
    stop_grace: Duration,
}

impl Set {
    fn stop_all(&mut self) {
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
        if self.stages.iter().any(|s| s.child.is_some()) {
            self.run
                .event("stopping the set (the supervisor is leaving)");
            self.stop_all();
        }
    }
}

pub fn up(args: UpArgs) -> anyhow::Result<ExitCode> {
    if args.dry_run {
        return dry_run(&args);
    }
    let instance = Instance::resolve(args.set.instance.as_deref())?;
    let config_text = fs::read_to_string(&args.set.config)
        .with_context(|| format!("cannot read {}", args.set.config.display()))?;
    let bins = bin_dir(&args)?;
    let dir = match &args.run {
        Some(dir) => dir.clone(),
        None => args
            .runs
            .join(format!("{}-{}", wall_stamp(), instance.as_str())),
    };
    fs::create_dir_all(dir.join("logs"))
        .and_then(|_| fs::create_dir_all(dir.join("pids")))
        .with_context(|| format!("cannot create the run folder {}", dir.display()))?;
    let dir = dir.canonicalize()?;
    let (cell, instance, plan) = args.set.plan(&dir)?;
    for stage in plan.stages() {
        let program = stage.program(&bins);
        if !program.exists() {
            bail!(
                "{} not found (build first: cargo build --release)",
                program.display()
            );
        }
    }
    let run_dir = RunDir::new(&dir);
    fs::write(
        run_dir.supervisor_pid_file(),
        format!("{}\n", std::process::id()),
    )?;
    fs::write(dir.join("instance"), format!("{instance}\n"))?;
    fs::write(dir.join("config.toml"), &config_text)?;
    let args_file = dir.join("acquisition.args");
    write_args_file(&args_file, &args.acquisition)?;
    if args.run.is_none() {
        let current = args.runs.join("current");
        let _ = fs::remove_file(&current);
        if let Some(name) = dir.file_name() {
            let _ = std::os::unix::fs::symlink(name, &current);
        }
    }
    let events = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("events.log"))?;
    let run = Run {
        dir: run_dir,
        events,
    };
    println!("run folder: {}", dir.display());

    let shutdown = Shutdown::install()?;
    // Heartbeats tell a hung stage from a working one.
    let ports = Ports::new(instance.clone(), "supervisor")?;
    let status =
        ports.polled_subscriber::<StageStatus>(Topic::Status, qos::STAGE_SUBSCRIBER_BUFFER)?;
    let policy = RestartPolicy::from_config(&cell.supervisor);
    let stages = plan
        .stages()
        .iter()
        .map(|planned| Supervised {
            program: planned.program(&bins),
            planned: planned.clone(),
            child: None,
            exit_fd: None,
            started: Instant::now(),
            life: StageLife::new(policy, planned.kind.has_heartbeat()),
            ever_started: false,
        })
        .collect();
    let mut set = Set {
        run,
        stages,
        stop_grace: Duration::from_millis(u64::from(cell.supervisor.stop_grace_ms)),
    };

    // From the first start on, every way out goes through the stop below (or `Set`'s drop).
    let outcome = supervise(&mut set, &shutdown, &status, &args_file);
    match &outcome {
        Ok(()) => set.run.event("stopping the set"),
        Err(e) => set.run.event(&format!("stopping the set: {e:#}")),
    }
    set.stop_all();
    set.run.event("stopped");
    let _ = fs::remove_file(set.run.dir.supervisor_pid_file());
    outcome.map(|()| ExitCode::SUCCESS)
}

/// How late the loop may wake (beyond the sleep it asked for) before the time counts as the
/// supervisor's own stall, excused from every stage's silence.
const OWN_STALL: Duration = Duration::from_millis(100);
/// The longest the loop sleeps: heartbeats, hung stages, the acquisition's arguments and a
/// shutdown are checked at least this often. A child's exit and a restart's due time wake it
/// at once.
const TICK: Duration = Duration::from_millis(20);

fn supervise(
    set: &mut Set,
    shutdown: &Shutdown,
    status: &PolledSubscriber<StageStatus>,
    args_file: &Path,
) -> anyhow::Result<()> {
    let mut args_mtime = mtime(args_file);
    let mut last_tick = now_ns();
    let mut asked = TICK;
    loop {
        if shutdown.requested() {
            return Ok(());
        }
        let now = now_ns();
        let gap = Duration::from_nanos(now.saturating_sub(last_tick));
        last_tick = now;
        if gap > asked + OWN_STALL {
            for s in set.stages.iter_mut() {
                s.life.excuse(gap - asked);
            }
        }
        status.drain(|beat| {
            let Some(stage) = ProcessKind::from_code(beat.stage) else {
                return;
            };
            if let Some(s) = set.stages.iter_mut().find(|s| s.planned.kind == stage) {
                s.life.heartbeat(beat.pid, now);
            }
        })?;

        // A rewritten acquisition.args swaps the acquisition source.
        let m = mtime(args_file);
        if m != args_mtime {
            args_mtime = m;
            if let Some(acq) = set
                .stages
                .iter_mut()
                .find(|s| s.planned.kind.takes_source_args())
            {
                let extra = read_args_file(args_file)?;
                set.run
                    .event(&format!("acquisition: swapping to {}", extra.join(" ")));
                stop_stage(&mut set.run, acq, Duration::from_secs(3));
                acq.life.rearm();
            }
        }

        for i in 0..set.stages.len() {
            let stage = &mut set.stages[i];
            let name = stage.planned.kind.name();
            if let Some(child) = stage.child.as_mut() {
                if let Watch::Hung { silent, heard } = stage.life.watch(now_ns()) {
                    let what = if heard {
                        "no heartbeat"
                    } else {
                        "no first heartbeat"
                    };
                    set.run.event(&format!(
                        "{name}: hung ({what} for {} ms); killing pid {} (SIGKILL)",
                        silent.as_millis(),
                        child.id()
                    ));
                    let _ = child.kill();
                    let status = child.wait().context("waiting for a killed stage")?;
                    reap(&mut set.run, stage, Exit::from_status(status))?;
                } else if let Some(status) = child.try_wait()? {
                    reap(&mut set.run, stage, Exit::from_status(status))?;
                }
            } else if stage.life.start_due(now_ns()) {
                let extra = if stage.planned.kind.takes_source_args() {
                    read_args_file(args_file)?
                } else {
                    Vec::new()
                };
                start(&mut set.run, stage, &extra)?;
                if !stage.ever_started
                    && stage.child.is_some()
                    && let Some(address) = &stage.planned.listens_on
                {
                    wait_for_port(address, Duration::from_secs(5));
                }
                stage.ever_started = true;
            }
        }
        asked = sleep_until_due(set);
    }
}

/// Sleeps until a child exits, the next restart falls due, or one `TICK`; returns the
/// sleep it asked for (a stall is judged against it).
fn sleep_until_due(set: &Set) -> Duration {
    let now = now_ns();
    let due = set
        .stages
        .iter()
        .filter(|s| s.child.is_none())
        .filter_map(|s| s.life.next_start_ns())
        .min()
        .map(|at| Duration::from_nanos(at.saturating_sub(now)));
    let timeout = due.map_or(TICK, |d| d.min(TICK));
    let fds = set.stages.iter().filter_map(|s| s.exit_fd.as_ref());
    if wait_any_exit(fds, timeout).is_err() {
        // A failed ppoll (it cannot on valid descriptors) degrades to the plain tick.
        std::thread::sleep(timeout);
    }
    timeout
}

/// A stage's process ended: log it and apply the policy. Repeated shared-memory failures
/// end supervision with an error (the caller stops the set).
fn reap(run: &mut Run, stage: &mut Supervised, exit: Exit) -> anyhow::Result<()> {
    let name = stage.planned.kind.name();
    let ran = stage.started.elapsed().as_secs_f64();
    stage.child = None;
    stage.exit_fd = None;
    let _ = fs::remove_file(run.dir.pid_file(stage.planned.kind));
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

fn write_args_file(path: &Path, args: &[String]) -> anyhow::Result<()> {
    let tmp = path.with_extension("args.tmp");
    let mut text = String::new();
    for a in args {
        text.push_str(a);
        text.push('\n');
    }
    fs::write(&tmp, text)?;
    fs::rename(&tmp, path)?;
    Ok(())
}

fn read_args_file(path: &Path) -> anyhow::Result<Vec<String>> {
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(str::to_owned)
        .collect())
}

fn mtime(path: &Path) -> Option<SystemTime> {
    fs::metadata(path).and_then(|m| m.modified()).ok()
}

fn start(run: &mut Run, stage: &mut Supervised, extra: &[String]) -> anyhow::Result<()> {
    let kind = stage.planned.kind;
    let log_path = run.logs().join(format!("{}.log", kind.name()));
    let log = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    let mut command = Command::new(&stage.program);
    command
        .args(&stage.planned.args)
        .args(extra)
        .env(SUPERVISOR_PID_ENV, std::process::id().to_string())
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        // Own process group: a terminal Ctrl-C reaches the supervisor only, which stops
        // the stages in order.
        .process_group(0);
    if let Some(priority) = kind.realtime_priority() {
        command.env("DYNREG_RT_PRIORITY", priority.to_string());
    }
    match command.spawn() {
        Ok(child) => {
            let pid = child.id();
            stage.child = Some(child);
            // Without a pidfd (a kernel before 5.3) the exit is seen on the next tick.
            stage.exit_fd = PidFd::open(pid).ok();
            stage.started = Instant::now();
            stage.life.started(pid, now_ns());
            fs::write(run.dir.pid_file(kind), format!("{pid}\n"))?;
            run.event(&format!(
                "{}: started pid {pid}: {} {}",
                kind.name(),
                stage.program.display(),
                stage
                    .planned
                    .args
                    .iter()
                    .chain(extra)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(" ")
            ));
        }
        Err(e) => {
            let after = stage.life.spawn_failed(now_ns());
            run.event(&format!(
                "{}: cannot start: {e}; retry in {} ms",
                kind.name(),
                after.as_millis()
            ));
        }
    }
    Ok(())
}

fn stop_stage(run: &mut Run, stage: &mut Supervised, grace: Duration) {
    stage.exit_fd = None;
    let Some(mut child) = stage.child.take() else {
        return;
    };
    let name = stage.planned.kind.name();
    let pid = child.id() as libc::pid_t;
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let deadline = Instant::now() + grace;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
            _ => break None,
        }
    };
    match status {
        Some(status) => run.event(&format!("{name}: stopped ({})", Exit::from_status(status))),
        None => {
            let _ = child.kill();
            let _ = child.wait();
            run.event(&format!(
                "{name}: did not stop within {} ms; killed",
                grace.as_millis()
            ));
        }
    }
    let _ = fs::remove_file(run.dir.pid_file(stage.planned.kind));
}

fn wait_for_port(address: &str, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if std::net::TcpStream::connect(address).is_ok() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends `signal` to `pid`.
fn signal(pid: u32, signal: libc::c_int) {
    // SAFETY: kill(2) on a pid read from the run folder and checked to run the expected
    // dynreg binary (`dynreg_supervision::process`).
    unsafe { libc::kill(pid as libc::pid_t, signal) };
}

/// Waits until `p` no longer runs or `deadline` passes; true when it is gone.
fn wait_gone(p: &RunProcess, binary: &str, deadline: Instant) -> bool {
    loop {
        if !dynreg_supervision::process::state(p.pid, binary).alive() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn alive_stages(run: &RunDir) -> anyhow::Result<Vec<RunProcess>> {
    Ok(run
        .stages()
        .map_err(anyhow::Error::msg)?
        .into_iter()
        .filter(|p| p.state.alive())
        .collect())
}

fn list(processes: &[RunProcess]) -> String {
    processes
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// `dynreg down`: stop the run's set and say what is left. SIGTERM to the supervisor, which
/// stops its stages in order; a supervisor that is gone (killed) is reported, and stages it
/// left behind are stopped here, upstream first. Exit 0 only when no process of the run
/// (the supervisor, any stage its `pids/` files name) is alive when it returns.
pub fn down(run: Option<PathBuf>, timeout: Duration) -> anyhow::Result<ExitCode> {
    let dir = run.unwrap_or_else(|| PathBuf::from("runs/current"));
    let run = RunDir::new(&dir);
    let deadline = Instant::now() + timeout;
    let binary = dynreg_supervision::process::SUPERVISOR_BINARY;
    match run.supervisor().map_err(anyhow::Error::msg)? {
        Some(sup) if sup.state.alive() => {
            signal(sup.pid, libc::SIGTERM);
            if !wait_gone(&sup, binary, deadline) {
                let mut alive = vec![sup.clone()];
                alive.extend(alive_stages(&run)?);
                println!(
                    "the supervisor {} did not stop within {} s; still alive: {}",
                    sup.pid,
                    timeout.as_secs(),
                    list(&alive)
                );
                return Ok(ExitCode::FAILURE);
            }
            println!(
                "stopped the set of {} (supervisor {})",
                dir.display(),
                sup.pid
            );
        }
        Some(sup) => {
            println!(
                "supervisor {} is not running ({}): it did not stop the set itself",
                sup.pid,
                match &sup.state {
                    dynreg_supervision::ProcessState::Zombie => "exited, not reaped".to_owned(),
                    dynreg_supervision::ProcessState::Other { exe } =>
                        format!("its pid now runs {exe}"),
                    _ => "gone".to_owned(),
                }
            );
            let _ = fs::remove_file(&sup.file);
        }
        None => println!("no supervisor in {}", dir.display()),
    }
    let orphans = alive_stages(&run)?;
    if !orphans.is_empty() {
        println!(
            "stages still alive: {}; stopping them (SIGTERM, upstream first)",
            list(&orphans)
        );
        for p in &orphans {
            signal(p.pid, libc::SIGTERM);
            let binary = ProcessKind::from_name(&p.name).map_or("", ProcessKind::binary);
            wait_gone(p, binary, deadline);
        }
    }
    // Pid files of processes that are gone say nothing any more.
    for p in run.stages().map_err(anyhow::Error::msg)? {
        if !p.state.alive() {
            let _ = fs::remove_file(&p.file);
        }
    }
    let left = alive_stages(&run)?;
    if left.is_empty() {
        println!("no process of the run is alive");
        Ok(ExitCode::SUCCESS)
    } else {
        println!("still alive: {}", list(&left));
        Ok(ExitCode::FAILURE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_are_right() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_800), (2026, 12, 13));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
    }
}
