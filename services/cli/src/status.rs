//! `dynreg status`: what runs in one instance, from iceoryx2's node list, the stages'
//! heartbeats, the ports of the single-writer topics and the run folder.
//!
//! - the registration to arm (`dynreg arm --registration ID`, the id in full);
//! - who holds the one publisher of each single-writer topic (target, command, feedback) and
//!   the one server of each control service: node name and pid, flagged when it is not the
//!   stage that should (a process that took it first keeps the real stage out);
//! - each stage's pid, liveness, health, rate, input age and state;
//! - from the run folder (`--run`, default `runs/current` when it is this instance's): each
//!   stage's last supervisor event (`exited with code 3 (...)`) and the last error line of its
//!   log, so a stage refused its publisher or server shows why.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::bail;
use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{
    Command, Feedback, GateMode, GateState, Health, OutputMode, OutputStatus, ProcessKind, Reasons,
    SampleQuality, Source, StageStatus, Target,
};
use dynreg_runtime::ports::Svc;
use dynreg_runtime::ports::{ipc_config, node_name};
use dynreg_runtime::{PortHolder, Ports, now_ns};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use dynreg_supervision::RunDir;

use crate::request::registration_text;

/// `dynreg status` options.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    #[command(flatten)]
    pub target: crate::instance_args::InstanceArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Wait until every named stage reports healthy (e.g. `--wait-for acquisition,safety`),
    /// up to `--timeout-s`.
    #[arg(long, value_delimiter = ',')]
    pub wait_for: Vec<String>,
    /// Seconds to wait with `--wait-for`.
    #[arg(long, default_value_t = 20)]
    pub timeout_s: u64,
    /// The run folder whose events and logs to read (default: `runs/current`, when it is
    /// this instance's).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// The configuration whose commissioning to show (docs/commissioning.md).
    #[arg(long, default_value = "config/dynreg.toml")]
    pub config: PathBuf,
}

/// Everything `status` reports (the `--json` document).
#[derive(Debug, Clone, serde::Serialize)]
struct Report {
    instance: String,
    /// The registration registration uses now: what `dynreg arm --registration` takes.
    registration_to_arm: Option<String>,
    /// The registration the gate's commands carry, when it is armed.
    gate_armed_with: Option<String>,
    /// The one publisher of each single-writer topic, the one server of each control service.
    writers: Vec<Writer>,
    /// The run folder read, if any.
    run: Option<String>,
    /// Whether the configured cell may be armed: `passed <date> ...`, `not commissioned: ...`
    /// or `simulated controller ...` (docs/commissioning.md).
    commissioned: String,
    stages: Vec<StageView>,
}

/// Who holds a port that admits one.
#[derive(Debug, Clone, serde::Serialize)]
struct Writer {
    /// `target`, `command`, `feedback` (publishers), `control/gate`, `control/registration`
    /// (servers).
    service: String,
    /// The stage that should hold it.
    expected: String,
    /// Who does: `dynreg.<instance>.<stage> (pid N)`, as iceoryx2 lists them.
    holders: Vec<String>,
    /// True when exactly the expected stage holds it (or nobody does).
    ok: bool,
}

/// What `status` knows of one stage.
#[derive(Debug, Clone, serde::Serialize)]
struct StageView {
    stage: String,
    pid: Option<u32>,
    alive: bool,
    health: String,
    rate_hz: f64,
    /// % of one core over the heartbeats heard (their CPU clock), when two were heard.
    cpu_pct: Option<f64>,
    /// How it is scheduled: `normal`, `fifo 30`, `refused` (asked for real-time, refused).
    scheduling: String,
    input_age_ms: Option<f64>,
    heartbeat_age_ms: Option<f64>,
    samples: u64,
    errors: u64,
    state: String,
    reasons: Vec<&'static str>,
    session: String,
    registration: String,
    detail: String,
    /// The supervisor's last event for the stage other than a start (`events.log`): its last
    /// exit, hang or stop.
    last_event: Option<String>,
    /// The last error line of the stage's log (`logs/<stage>.log`).
    last_error: Option<String>,
}

pub fn run(args: StatusArgs) -> anyhow::Result<ExitCode> {
    let instance = Instance::resolve(args.target.instance.as_deref())?;
    let run_dir = run_folder(args.run.as_deref(), &instance);
    let deadline = Instant::now() + Duration::from_secs(args.timeout_s);
    loop {
        let mut report = collect(&instance, run_dir.as_deref())?;
        report.commissioned = commissioned(&args.config);
        let waiting: Vec<&String> = args
            .wait_for
            .iter()
            .filter(|want| {
                !report.stages.iter().any(|v| {
                    &v.stage == *want
                        && v.alive
                        && (v.health == Health::Ok.name() || v.health == Health::Degraded.name())
                })
            })
            .collect();
        if waiting.is_empty() || Instant::now() >= deadline {
            let mut out = std::io::stdout().lock();
            let printed = if args.json {
                writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
            } else {
                print_report(&mut out, &report)
            };
            match printed {
                // `dynreg status | head`: the reader has what it wanted.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                    return Ok(ExitCode::SUCCESS);
                }
                other => other?,
            }
            if !waiting.is_empty() {
                bail!(
                    "timed out after {} s waiting for {}",
                    args.timeout_s,
                    waiting
                        .iter()
                        .map(|s| s.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            return Ok(ExitCode::SUCCESS);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `--run`, else `runs/current` when its `instance` file names this instance.
fn run_folder(explicit: Option<&Path>, instance: &Instance) -> Option<PathBuf> {
    if let Some(dir) = explicit {
        return Some(dir.to_owned());
    }
    let current = PathBuf::from("runs").join(dynreg_supervision::run_dir::CURRENT);
    let name = std::fs::read_to_string(RunDir::new(&current).instance_file()).ok()?;
    (name.trim() == instance.as_str()).then_some(current)
}

fn collect(instance: &Instance, run_dir: Option<&Path>) -> anyhow::Result<Report> {
    // Liveness from iceoryx2's node list: a node whose process died is reported Dead.
    let prefix = format!("dynreg.{}.", instance.as_str());
    let mut nodes: Vec<(String, u32, bool)> = Vec::new();
    // dynreg's own service type and root: the stages' nodes are listed there.
    Node::<Svc>::list(ipc_config(), |state| {
        let (details, alive) = match &state {
            NodeState::Alive(view) => (view.details().clone(), true),
            NodeState::Dead(view) => (view.details().clone(), false),
            _ => (None, false),
        };
        if let Some(details) = details {
            let name = details.name().to_string();
            if let Some(stage) = name.strip_prefix(&prefix) {
                nodes.push((stage.to_owned(), details.process_id().value() as u32, alive));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("cannot list iceoryx2 nodes: {e:?}"))?;

    let ports = Ports::new(instance.clone(), &format!("status-{}", std::process::id()))?;
    let writers = writers(&ports, instance)?;

    // Heartbeats come every 100 ms: listen a little longer than two periods to hear every
    // live stage.
    let subscriber = ports.polled_subscriber::<StageStatus>(Topic::Status, 256)?;
    // (oldest, newest) heartbeat heard per process: two give its CPU share.
    let mut heard: Vec<(StageStatus, StageStatus)> = Vec::new();
    let until = Instant::now() + Duration::from_millis(250);
    while Instant::now() < until {
        subscriber.drain(|s| {
            match heard
                .iter_mut()
                .find(|(l, _)| l.stage == s.stage && l.pid == s.pid)
            {
                Some((oldest, newest)) => {
                    if s.beat > newest.beat {
                        *newest = *s;
                    }
                    if s.beat < oldest.beat {
                        *oldest = *s;
                    }
                }
                None => heard.push((*s, *s)),
            }
        })?;
        std::thread::sleep(Duration::from_millis(20));
    }
    let now = now_ns();
    let events = run_dir
        .map(|d| std::fs::read_to_string(RunDir::new(d).events_log()).unwrap_or_default())
        .unwrap_or_default();
    let mut stages = Vec::new();
    let newest_beat = |stage: ProcessKind| {
        heard
            .iter()
            .filter(|(s, _)| s.stage == stage.code())
            .filter(|(_, b)| nodes.iter().any(|(_, pid, alive)| *alive && *pid == b.pid))
            .max_by_key(|(_, b)| b.t_ns)
            .copied()
    };
    let mut registration_to_arm = None;
    let mut gate_armed_with = None;
    // The processes with a heartbeat (the simulated controller has none: it is watched as a
    // process by the supervisor, not here).
    for stage in ProcessKind::ALL.iter().filter(|k| k.has_heartbeat()) {
        let node = nodes
            .iter()
            .find(|(n, _, alive)| n == stage.name() && *alive);
        // The newest heartbeat of a live process wins.
        let beat = newest_beat(*stage);
        if let Some((_, b)) = beat
            && b.registration_id != 0
        {
            match stage {
                ProcessKind::Registration => {
                    registration_to_arm = Some(registration_text(b.registration_id))
                }
                ProcessKind::Safety
                    if matches!(
                        GateState::from_code(b.state),
                        Some(GateState::Tracking | GateState::Holding)
                    ) =>
                {
                    gate_armed_with = Some(registration_text(b.registration_id))
                }
                _ => {}
            }
        }
        let mut view = stage_view(
            *stage,
            beat.as_ref(),
            node.map(|n| n.1),
            node.is_some(),
            now,
        );
        view.last_event = last_event(&events, stage.name());
        view.last_error = run_dir.and_then(|d| last_error(&RunDir::new(d).log(stage.name())));
        stages.push(view);
    }
    Ok(Report {
        instance: instance.as_str().to_owned(),
        registration_to_arm,
        gate_armed_with,
        writers,
        run: run_dir.map(|d| d.display().to_string()),
        commissioned: String::new(),
        stages,
    })
}

/// The commissioning of the cell `config` configures, as the gate judges it before arming.
fn commissioned(config: &Path) -> String {
    match dynreg_config::CellConfig::load(config) {
        Ok(cell) => dynreg_config::commissioning::ArmPermit::from_cell(&cell)
            .evaluate()
            .to_string(),
        Err(e) => format!("unknown ({e})"),
    }
}

/// The holders of every port that admits one, against the stage that should hold it.
fn writers(ports: &Ports, instance: &Instance) -> anyhow::Result<Vec<Writer>> {
    let judge = |service: &str, expected: ProcessKind, holders: Vec<PortHolder>| {
        let want = node_name(instance, expected.name());
        let ok = holders.is_empty()
            || (holders.len() == 1 && holders[0].node.as_deref() == Some(want.as_str()));
        Writer {
            service: service.to_owned(),
            expected: expected.name().to_owned(),
            holders: holders.iter().map(|h| h.to_string()).collect(),
            ok,
        }
    };
    Ok(vec![
        judge(
            Topic::Target.suffix(),
            ProcessKind::Registration,
            ports.publishers::<Target>(Topic::Target)?,
        ),
        judge(
            Topic::Command.suffix(),
            ProcessKind::Safety,
            ports.publishers::<Command>(Topic::Command)?,
        ),
        judge(
            Topic::Feedback.suffix(),
            ProcessKind::Output,
            ports.publishers::<Feedback>(Topic::Feedback)?,
        ),
        judge(
            ControlService::Gate.suffix(),
            ProcessKind::Safety,
            ports.servers(ControlService::Gate)?,
        ),
        judge(
            ControlService::Registration.suffix(),
            ProcessKind::Registration,
            ports.servers(ControlService::Registration)?,
        ),
    ])
}

/// The supervisor's last line about `stage` in `events.log` other than a start: its last
/// exit, hang or stop (a restarted stage's "started" line would hide why it restarted).
fn last_event(events: &str, stage: &str) -> Option<String> {
    let needle = format!(" {stage}: ");
    let start = format!(" {stage}: started ");
    events
        .lines()
        .rev()
        .find(|l| l.contains(&needle) && !l.contains(&start))
        .map(|l| l.trim().to_owned())
}

/// The last error line a stage wrote to its log: the one line `run_process` prints before a
/// failing process exits (`dynreg-<stage>: error: ...`), or a logged ERROR.
fn last_error(log: &Path) -> Option<String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut file = std::fs::File::open(log).ok()?;
    // The tail is enough: the error line is among a process's last.
    let len = file.metadata().ok()?.len();
    file.seek(SeekFrom::Start(len.saturating_sub(64 * 1024)))
        .ok()?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes).ok()?;
    let text = String::from_utf8_lossy(&bytes);
    text.lines()
        .rev()
        .find(|l| l.contains(": error: ") || l.contains(" ERROR "))
        .map(|l| l.trim().to_owned())
}

fn stage_view(
    stage: ProcessKind,
    beat: Option<&(StageStatus, StageStatus)>,
    pid: Option<u32>,
    alive: bool,
    now: u64,
) -> StageView {
    let Some((oldest, b)) = beat else {
        return StageView {
            stage: stage.name().into(),
            pid,
            alive,
            health: if alive { "silent" } else { "not running" }.into(),
            rate_hz: 0.0,
            cpu_pct: None,
            scheduling: "-".into(),
            input_age_ms: None,
            heartbeat_age_ms: None,
            samples: 0,
            errors: 0,
            state: String::new(),
            reasons: Vec::new(),
            session: String::new(),
            registration: String::new(),
            detail: String::new(),
            last_event: None,
            last_error: None,
        };
    };
    let (state, reasons) = match stage {
        ProcessKind::Safety => (
            GateState::from_code(b.state).map_or("?".into(), |s| {
                let mode = GateMode::from_code(b.mode).map_or("?", |m| m.name());
                format!("{s} ({mode})")
            }),
            Reasons(b.reasons).names(),
        ),
        ProcessKind::Output => (
            format!(
                "{} {}",
                OutputMode::from_code(b.mode).map_or("?", |m| m.name()),
                OutputStatus::from_code(b.state).map_or("?", |s| s.name())
            ),
            Vec::new(),
        ),
        ProcessKind::Acquisition => (
            Source::from_code(b.mode).map_or("?", |s| s.name()).into(),
            SampleQuality(b.reasons).names(),
        ),
        _ => (String::new(), Vec::new()),
    };
    StageView {
        stage: stage.name().into(),
        pid: pid.or(Some(b.pid)),
        alive,
        health: Health::from_code(b.health).map_or("?", |h| h.name()).into(),
        rate_hz: b.rate_hz,
        cpu_pct: b.cpu_share_pct(oldest),
        scheduling: b.scheduling_text(),
        input_age_ms: b.input_age_ms(),
        heartbeat_age_ms: Some(now.saturating_sub(b.t_ns) as f64 / 1e6),
        samples: b.samples,
        errors: b.errors,
        state,
        reasons,
        session: if b.session != 0 {
            format!("{:016x}", b.session)
        } else {
            String::new()
        },
        registration: if b.registration_id != 0 {
            registration_text(b.registration_id)
        } else {
            String::new()
        },
        detail: b.detail.as_str().to_owned(),
        last_event: None,
        last_error: None,
    }
}

fn print_report(out: &mut impl Write, report: &Report) -> std::io::Result<()> {
    writeln!(out, "instance {}", report.instance)?;
    match &report.registration_to_arm {
        Some(id) => writeln!(
            out,
            "registration to arm: {id} (dynreg arm --registration {id})"
        )?,
        None => writeln!(out, "registration to arm: none (dynreg register first)")?,
    }
    if let Some(id) = &report.gate_armed_with {
        writeln!(out, "gate armed with:     {id}")?;
    }
    writeln!(out, "commissioned:        {}", report.commissioned)?;
    writeln!(out, "single writers (one publisher or server each):")?;
    for w in &report.writers {
        let who = if w.holders.is_empty() {
            "nobody".to_owned()
        } else {
            w.holders.join(", ")
        };
        let flag = if w.ok {
            String::new()
        } else {
            format!("  <- NOT {}: it keeps the real stage out", w.expected)
        };
        writeln!(out, "  {:<21} {who}{flag}", w.service)?;
    }
    writeln!(
        out,
        "{:<13} {:>7} {:<5} {:<11} {:>8} {:>6} {:<8} {:>10} {:>9}  state",
        "stage", "pid", "alive", "health", "rate Hz", "cpu %", "sched", "input ms", "samples"
    )?;
    for v in &report.stages {
        let pid = v.pid.map_or("-".into(), |p| p.to_string());
        let age = v.input_age_ms.map_or("-".into(), |a| format!("{a:.1}"));
        let cpu = v.cpu_pct.map_or("-".into(), |c| format!("{c:.1}"));
        let mut state = v.state.clone();
        if !v.reasons.is_empty() {
            state.push_str(&format!(" [{}]", v.reasons.join(", ")));
        }
        if !v.registration.is_empty() {
            state.push_str(&format!(" reg {}", v.registration));
        }
        if !v.detail.is_empty() {
            state.push_str(&format!(" — {}", v.detail));
        }
        writeln!(
            out,
            "{:<13} {:>7} {:<5} {:<11} {:>8.1} {:>6} {:<8} {:>10} {:>9}  {}",
            v.stage,
            pid,
            if v.alive { "yes" } else { "no" },
            v.health,
            v.rate_hz,
            cpu,
            v.scheduling,
            age,
            v.samples,
            state.trim()
        )?;
    }
    let mut header = false;
    for v in &report.stages {
        if v.last_event.is_none() && v.last_error.is_none() {
            continue;
        }
        if !header {
            writeln!(
                out,
                "last events ({}):",
                report.run.as_deref().unwrap_or("run folder")
            )?;
            header = true;
        }
        if let Some(e) = &v.last_event {
            writeln!(out, "  {:<13} {e}", v.stage)?;
        }
        if let Some(e) = &v.last_error {
            writeln!(out, "  {:<13} last error: {e}", v.stage)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_event_of_each_stage_is_found() {
        let events = "2026-12-15T14:00:00Z safety: started pid 10: dynreg-safety\n\
                      2026-12-15T14:00:01Z safety: exited with code 3 (shared memory (iceoryx2) failure) after 0.1 s; restart in 200 ms\n\
                      2026-12-15T14:00:01Z safety: started pid 12: dynreg-safety\n\
                      2026-12-15T14:00:01Z denso-output: started pid 11: dynreg-denso-output\n";
        assert_eq!(
            last_event(events, "safety").as_deref(),
            Some(
                "2026-12-15T14:00:01Z safety: exited with code 3 (shared memory (iceoryx2) failure) after 0.1 s; restart in 200 ms"
            )
        );
        assert!(last_event(events, "registration").is_none());
        assert!(
            last_event(events, "denso-output").is_none(),
            "a start is no event"
        );
    }

    #[test]
    fn the_last_error_line_of_a_log_is_found() {
        let dir = std::env::temp_dir().join(format!("dynreg-status-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("safety.log");
        std::fs::write(
            &log,
            "INFO running\n\
             dynreg-safety: error: cannot create a publisher on \"x/command\": it admits 1 and dynreg.x.safety (pid 7) holds it\n\
             INFO stopped\n",
        )
        .unwrap();
        let e = last_error(&log).unwrap();
        assert!(e.contains("it admits 1 and dynreg.x.safety (pid 7)"), "{e}");
        assert!(last_error(&dir.join("missing.log")).is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
