//! The run: start the set, register and arm it on the moving profile, inject the schedule's
//! faults one after the other, after each one get the set tracking again as an operator
//! would (arm when the gate is disarmed or stays held), then stop it and compute the table
//! from what it left.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dynreg_config::CellConfig;
use dynreg_messages::ProcessKind;
use dynreg_messages::service::{ControlService, Instance};
use dynreg_messages::{ControlOp, GateState, ReplyCode};
use dynreg_runtime::now_ns;

use dynreg_supervision::RunDir;

use crate::read;
use crate::schedule::{self, FaultKind, Process, STOP_MS};
use crate::set::{Set, SetFiles};
use crate::table::{self, Injection, Limits, Table};

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Inject for about this long (whole rounds; at least one).
    pub seconds: u64,
    /// The output folder (the run folder is `<out>/run`).
    pub out: PathBuf,
    /// The schedule's seed.
    pub seed: u64,
    /// The binaries.
    pub bin_dir: PathBuf,
    /// The cell configuration to copy.
    pub config: PathBuf,
    /// The motion profile (a name in the configuration's `profiles/`).
    pub profile: String,
}

/// Tracking commands after a fault that count as "tracking again" (0.5 s at 500 Hz), the
/// newest one tracking: the next fault comes only after it.
pub const RESUMED_AFTER: usize = 250;
/// How long the set may take to track again after a fault (a restarted supervisor starts
/// every stage: in the debug build on a loaded host, seconds).
pub const RESUME_DEADLINE: Duration = Duration::from_secs(60);
/// Armed again at most this often.
const ARM_EVERY: Duration = Duration::from_millis(500);
/// A hold this long with nothing clearing it is ended by an operator: `disarm`, `arm`.
const RELEASE_HOLD_AFTER_NS: u64 = 3_000_000_000;

/// The suite's result: the table and where it was written.
#[derive(Debug)]
pub struct Report {
    /// The table.
    pub table: Table,
    /// `<out>/faults.json`.
    pub json: PathBuf,
}

/// A copy of the configuration with a free controller port, beside the repository's
/// profiles.
fn prepare_config(config: &Path, out: &Path) -> anyhow::Result<PathBuf> {
    let text =
        fs::read_to_string(config).with_context(|| format!("cannot read {}", config.display()))?;
    let cell = CellConfig::load(config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let address = cell.output.address.clone();
    if !text.contains(&format!("\"{address}\"")) {
        bail!(
            "{}: output.address {address:?} is not written as one string the suite can replace",
            config.display()
        );
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let text = text.replace(&format!("\"{address}\""), &format!("\"127.0.0.1:{port}\""));
    let dir = out.join("config");
    fs::create_dir_all(&dir)?;
    let copy = dir.join("dynreg.toml");
    fs::write(&copy, text)?;
    let profiles = dir.join("profiles");
    let source = config
        .canonicalize()?
        .parent()
        .map(|p| p.join("profiles"))
        .context("the configuration has no folder")?;
    let _ = fs::remove_file(&profiles);
    std::os::unix::fs::symlink(source, &profiles)?;
    Ok(copy)
}

/// Runs the suite.
pub fn run(options: &Options) -> anyhow::Result<Report> {
    fs::create_dir_all(&options.out)
        .with_context(|| format!("cannot create {}", options.out.display()))?;
    let out = options.out.canonicalize()?;
    // A new run each time: the suite's own files only.
    let run_dir = out.join("run");
    if run_dir.exists() {
        fs::remove_dir_all(&run_dir)?;
    }
    for f in [
        "up.log",
        "microscribe-emu.log",
        "injections.jsonl",
        "faults.json",
        "faults.txt",
    ] {
        let _ = fs::remove_file(out.join(f));
    }
    fs::create_dir_all(&run_dir)?;
    let config = prepare_config(&options.config, &out)?;
    let cell = CellConfig::load(&config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let instance = Instance::new(&format!("faults{}", std::process::id()))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let files = SetFiles {
        bin_dir: options.bin_dir.clone(),
        config,
        run: run_dir.clone(),
        out: out.clone(),
        instance,
        profile: options.profile.clone(),
    };
    let mut log = fs::File::create(out.join("injections.jsonl"))?;
    println!("faults: run folder {}", run_dir.display());
    let mut set = Set::start(files)?;
    arm_first(&mut set)?;
    let started = Instant::now();
    let mut injections = Vec::new();
    let mut round = 0;
    while round == 0 || started.elapsed() < Duration::from_secs(options.seconds) {
        let kinds = schedule::round(options.seed, round);
        let in_round = kinds.len();
        for (i, kind) in kinds.into_iter().enumerate() {
            let injection = inject(&mut set, kind)?;
            // How far the suite is: the round's injections, and the time it runs for (a
            // round once begun is finished, so the last one may run past it).
            println!(
                "faults: {:<22} resumed {:<14} [round {}, {} of {in_round}; {}]",
                injection.kind,
                match injection.resumed_ns {
                    Some(t) => format!("after {:.0} ms", (t - injection.t_ns) as f64 / 1e6),
                    None => "NEVER".into(),
                },
                round + 1,
                i + 1,
                dynreg_bb::progress::of_time(
                    started.elapsed().as_secs_f64(),
                    options.seconds as f64
                ),
            );
            writeln!(log, "{}", serde_json::to_string(&injection)?)?;
            let resumed = injection.resumed_ns.is_some();
            injections.push(injection);
            if !resumed {
                // The set is not tracking: the rest would measure nothing.
                break;
            }
        }
        if injections.last().is_some_and(|i| i.resumed_ns.is_none()) {
            break;
        }
        round += 1;
    }
    let end_ns = now_ns();
    set.stop()?;
    judge(&out, &cell, injections, end_ns, options, round.max(1))
}

/// The table of a suite already run in `out` (its `injections.jsonl` and `run/`), judged
/// again: for a changed table, without running the set again.
pub fn rejudge(options: &Options) -> anyhow::Result<Report> {
    let out = options.out.canonicalize()?;
    let cell =
        CellConfig::load(&out.join("config/dynreg.toml")).map_err(|e| anyhow::anyhow!("{e}"))?;
    let text = fs::read_to_string(out.join("injections.jsonl"))?;
    let injections: Vec<Injection> = text
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()?;
    // The run ended when its recorder stopped: after the last target on the wire.
    let wire = dynreg_sim_rc8::motion_log::read(&RunDir::new(out.join("run")).motion_log())?;
    let end_ns = wire.last().map_or(0, |w| w.t_ns + 1);
    judge(&out, &cell, injections, end_ns, options, 0)
}

fn judge(
    out: &Path,
    cell: &CellConfig,
    injections: Vec<Injection>,
    end_ns: u64,
    options: &Options,
    round: u32,
) -> anyhow::Result<Report> {
    let run_dir = out.join("run");
    let inputs = read::inputs(&run_dir, injections, end_ns)?;
    let limits = limits(cell)?;
    let table = table::compute(&inputs, &limits);
    let json = out.join("faults.json");
    let lost = read::lost_summary(&run_dir)?;
    fs::write(
        &json,
        serde_json::to_string_pretty(&serde_json::json!({
            "seed": options.seed,
            "seconds": options.seconds,
            "rounds": round,
            "profile": options.profile,
            "table": table,
            "lag_lost": lost,
        }))?,
    )?;
    fs::write(out.join("faults.txt"), table.to_text())?;
    Ok(Report { table, json })
}

/// The bounds of the table from the configuration.
pub fn limits(cell: &CellConfig) -> anyhow::Result<Limits> {
    let home = cell
        .robot_chain()
        .fk(&cell.robot_home_rad())
        .map_err(|e| anyhow::anyhow!("the robot's home pose: {e}"))?;
    Ok(Limits {
        max_step_mm: cell.gate.max_step_mm,
        max_step_rad: cell.gate.max_step_deg.to_radians(),
        home,
        period_ns: dynreg_messages::qos::SAMPLE_PERIOD_NS,
        flush_interval_ns: u64::from(cell.recorder.flush_interval_ms) * 1_000_000,
        hold_deadline_ns: 1_000_000_000,
        quiet_ns: 100_000_000,
        max_command_age_ns: u64::from(cell.output.max_command_age_ms) * 1_000_000,
    })
}

/// Registers (retrying while the stages start) and arms that registration, then waits until
/// the set tracks.
fn arm_first(set: &mut Set) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(60);
    let id = loop {
        if let Some(reply) = set.request(ControlService::Registration, ControlOp::Register, 0)?
            && reply.accepted != 0
        {
            break reply.registration_id;
        }
        if Instant::now() > deadline {
            bail!("registration was refused for 60 s (see the run's logs/registration.log)");
        }
        // `register` waits for a still jaw ([registration.capture] still_ms): on the
        // sinusoid a window of a few hundred ms near its turning points, so ask often.
        std::thread::sleep(Duration::from_millis(20));
    };
    println!("faults: registered {id:016x}");
    set.mark();
    match recover(set, Instant::now() + RESUME_DEADLINE)? {
        (Some(_), _) => Ok(()),
        (None, _) => bail!("the set never tracked after the first arm"),
    }
}

/// Injects `kind` and gets the set tracking again.
fn inject(set: &mut Set, kind: FaultKind) -> anyhow::Result<Injection> {
    set.poll()?;
    let pid_of = |set: &Set, p: Process| {
        set.pid(p.kind())
            .with_context(|| format!("{}: no running process to inject into", p.name()))
    };
    let signal = |pid: u32, sig: libc::c_int| {
        // SAFETY: kill(2) on a pid of the run (read from its pid files just now) or the
        // driver's own child.
        unsafe { libc::kill(pid as libc::pid_t, sig) };
    };
    let t_ns;
    let released_ns;
    match kind {
        FaultKind::Kill(Process::Supervisor) => {
            t_ns = now_ns();
            set.kill_supervisor(Duration::from_secs(10))?;
            released_ns = now_ns();
            set.start_up()?;
        }
        FaultKind::Kill(p) => {
            let pid = pid_of(set, p)?;
            t_ns = now_ns();
            signal(pid, libc::SIGKILL);
            released_ns = t_ns;
        }
        FaultKind::Stop(p) => {
            let pid = pid_of(set, p)?;
            t_ns = now_ns();
            signal(pid, libc::SIGSTOP);
            // The sleep is the fault (a stall of STOP_MS), not a wait for something.
            std::thread::sleep(Duration::from_millis(STOP_MS));
            signal(pid, libc::SIGCONT);
            released_ns = now_ns();
        }
        FaultKind::ControllerDisconnect => {
            let pid = pid_of(set, Process::Stage(ProcessKind::SimRc8))?;
            t_ns = now_ns();
            signal(pid, libc::SIGUSR1);
            released_ns = t_ns;
        }
        FaultKind::MicroscribeUnplug | FaultKind::MicroscribeGarbage => {
            let pid = set.emulator_pid().context("the emulator is not running")?;
            let sig = if kind == FaultKind::MicroscribeUnplug {
                libc::SIGUSR1
            } else {
                libc::SIGUSR2
            };
            t_ns = now_ns();
            signal(pid, sig);
            released_ns = t_ns;
        }
    }
    set.mark();
    set.gate.mark_ns = released_ns.max(t_ns);
    let (resumed_ns, rearms) = recover(set, Instant::now() + RESUME_DEADLINE)?;
    Ok(Injection {
        kind: kind.name(),
        t_ns,
        released_ns,
        resumed_ns,
        rearms,
    })
}

/// Gets the set tracking again (as an operator would: arm when the gate is disarmed, reset
/// and arm when it is faulted, disarm and arm when a hold lasts 3 s) until
/// [`RESUMED_AFTER`] Tracking commands were sent after the mark and the newest tracks, or
/// `deadline`. Returns when it tracked again (the first of those commands' arrival) and how
/// often an `arm` changed the gate.
fn recover(set: &mut Set, deadline: Instant) -> anyhow::Result<(Option<u64>, u32)> {
    let mut rearms = 0;
    let mut last_arm: Option<Instant> = None;
    let mut first_tracking: Option<u64> = None;
    loop {
        set.poll()?;
        let now = now_ns();
        if set.gate.tracking_run > 0 && first_tracking.is_none() {
            first_tracking = Some(now);
        }
        if set.gate.tracking_run >= RESUMED_AFTER && set.gate.latest_tracks {
            return Ok((first_tracking, rearms));
        }
        if Instant::now() > deadline {
            return Ok((None, rearms));
        }
        let fresh = now.saturating_sub(set.gate.latest_seen_ns) < 200_000_000;
        let may_arm = last_arm.is_none_or(|t| t.elapsed() >= ARM_EVERY);
        if let (true, true, Some(latest)) = (fresh, may_arm, set.gate.latest) {
            let state = GateState::from_code(latest.state);
            let stuck = set
                .gate
                .holding_since_ns
                .is_some_and(|t| now.saturating_sub(t) > RELEASE_HOLD_AFTER_NS);
            let act = match state {
                Some(GateState::Disarmed) => true,
                Some(GateState::Faulted) => {
                    let _ = set.request(ControlService::Gate, ControlOp::Reset, 0)?;
                    true
                }
                // A hold nothing clears (a new session whose target never comes back within
                // a step of the last safe pose, on a jaw that never stands still): disarm
                // and arm again, which starts from the robot's pose with a bounded approach.
                Some(GateState::Holding) if stuck => {
                    let _ = set.request(ControlService::Gate, ControlOp::Disarm, 0)?;
                    true
                }
                _ => false,
            };
            if act {
                last_arm = Some(Instant::now());
                if arm(set)? {
                    rearms += 1;
                    set.gate.holding_since_ns = None;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Arms the registration in use (as `dynreg arm --registration ID` with the id `dynreg
/// status` shows); true when accepted.
fn arm(set: &Set) -> anyhow::Result<bool> {
    let Some(query) = set.request(ControlService::Registration, ControlOp::Query, 0)? else {
        return Ok(false);
    };
    if query.registration_id == 0 {
        return Ok(false);
    }
    // Only what changed the gate counts (not `already-armed`).
    Ok(set
        .request(ControlService::Gate, ControlOp::Arm, query.registration_id)?
        .and_then(|r| ReplyCode::from_code(r.code))
        .is_some_and(|c| matches!(c, ReplyCode::Armed | ReplyCode::Released)))
}
