//! Operating a running set: `up`, `down`, `status`, and the operator requests `arm`, `hold`,
//! `reset`, `disarm`, `register`, `mode`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::bail;
use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{
    ControlOp, ControlReply, ControlRequest, GateMode, GateState, Health, OutputMode, OutputStatus,
    Reasons, SampleQuality, Source, Stage, StageStatus,
};
use dynreg_runtime::{Ports, now_ns};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::supervisor;

/// Options every operator command shares.
#[derive(Debug, Clone, clap::Args)]
pub struct Target {
    /// The instance (prefix of every service); default `$DYNREG_INSTANCE` or `dynreg`.
    #[arg(long, global = true)]
    pub instance: Option<String>,
}

impl Target {
    fn instance(&self) -> anyhow::Result<Instance> {
        Ok(Instance::resolve(self.instance.as_deref())?)
    }
}

#[derive(Debug, clap::Subcommand)]
pub enum OpsCommand {
    /// Start the whole set from a configuration and supervise it (restart crashed stages
    /// with backoff) until SIGINT/SIGTERM; `scripts/start.sh` runs this in the background.
    Up(supervisor::UpArgs),
    /// Stop the set started by `up` (the run folder's supervisor, and any stage it left
    /// behind); exits 1 while any process of the run is still alive.
    Down(DownArgs),
    /// The stages `up` would start (binary, arguments), in start order; `--heartbeats`
    /// prints the names `status --wait-for` takes.
    Plan(supervisor::PlanArgs),
    /// Each stage's pid, liveness, rate, input age and state, and the gate's reasons.
    Status(StatusArgs),
    /// Arm the gate: Disarmed (or operator Holding) → Tracking.
    Arm(Target),
    /// Hold the robot at its last safe pose.
    Hold(Target),
    /// Leave Faulted (refused while the cause persists).
    Reset(Target),
    /// Disarm the gate.
    Disarm(Target),
    /// Capture the registration from the current jaw pose and the robot's reported pose.
    Register(RegisterArgs),
    /// Set the gate mode: `track` or `stop-and-replan`.
    Mode(ModeArgs),
}

#[derive(Debug, clap::Args)]
pub struct DownArgs {
    /// The run folder (default: `runs/current`).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Seconds to wait for the set to stop.
    #[arg(long, default_value_t = 15)]
    pub timeout_s: u64,
}

#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    #[command(flatten)]
    pub target: Target,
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
}

#[derive(Debug, clap::Args)]
pub struct RegisterArgs {
    #[command(flatten)]
    pub target: Target,
    /// The treatment-plan step to use (0 = keep the captured relation).
    #[arg(long, default_value_t = 0)]
    pub plan_step: u32,
}

#[derive(Debug, clap::Args)]
pub struct ModeArgs {
    #[command(flatten)]
    pub target: Target,
    /// `track` or `stop-and-replan`.
    pub mode: String,
}

pub fn run(command: OpsCommand) -> anyhow::Result<ExitCode> {
    match command {
        OpsCommand::Up(args) => supervisor::up(args),
        OpsCommand::Down(args) => supervisor::down(args.run, Duration::from_secs(args.timeout_s)),
        OpsCommand::Plan(args) => supervisor::plan(args),
        OpsCommand::Status(args) => status(args),
        OpsCommand::Arm(t) => control(&t, ControlService::Gate, ControlOp::Arm, 0),
        OpsCommand::Hold(t) => control(&t, ControlService::Gate, ControlOp::Hold, 0),
        OpsCommand::Reset(t) => control(&t, ControlService::Gate, ControlOp::Reset, 0),
        OpsCommand::Disarm(t) => control(&t, ControlService::Gate, ControlOp::Disarm, 0),
        OpsCommand::Register(a) => control(
            &a.target,
            ControlService::Registration,
            ControlOp::Register,
            a.plan_step,
        ),
        OpsCommand::Mode(a) => {
            let Some(mode) = GateMode::from_name(&a.mode) else {
                bail!(
                    "unknown mode {:?}: expected track or stop-and-replan",
                    a.mode
                );
            };
            control(
                &a.target,
                ControlService::Gate,
                ControlOp::SetMode,
                mode.code(),
            )
        }
    }
}

/// Sends one operator request and prints the answer; a refusal exits 1.
fn control(
    target: &Target,
    service: ControlService,
    op: ControlOp,
    arg: u32,
) -> anyhow::Result<ExitCode> {
    let reply = request(&target.instance()?, service, op, arg)?;
    println!("{}", describe_reply(op, &reply, service));
    Ok(if reply.accepted != 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// One request-reply exchange with a stage.
pub fn request(
    instance: &Instance,
    service: ControlService,
    op: ControlOp,
    arg: u32,
) -> anyhow::Result<ControlReply> {
    let ports = Ports::new(instance.clone(), &format!("cli-{}", std::process::id()))?;
    let client = ports.control_client(service)?;
    let token = now_ns();
    let reply = client.request(
        ControlRequest {
            op: op.code(),
            arg,
            token,
            ..Default::default()
        },
        Duration::from_secs(3),
    )?;
    Ok(reply)
}

fn describe_reply(op: ControlOp, reply: &ControlReply, service: ControlService) -> String {
    let verdict = if reply.accepted != 0 { "ok" } else { "refused" };
    let mut line = format!("{op}: {verdict}");
    if service == ControlService::Gate {
        let state = GateState::from_code(reply.state).map_or("unknown", |s| s.name());
        let mode = GateMode::from_code(reply.mode).map_or("unknown", |m| m.name());
        line.push_str(&format!(
            "; state {state}, mode {mode}, reasons {}",
            Reasons(reply.reasons)
        ));
    }
    if reply.registration_id != 0 {
        line.push_str(&format!("; registration {:016x}", reply.registration_id));
    }
    if !reply.message.as_str().is_empty() {
        line.push_str(&format!(": {}", reply.message));
    }
    line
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
    input_age_ms: Option<f64>,
    heartbeat_age_ms: Option<f64>,
    samples: u64,
    errors: u64,
    state: String,
    reasons: Vec<&'static str>,
    session: String,
    registration: String,
    detail: String,
}

fn status(args: StatusArgs) -> anyhow::Result<ExitCode> {
    let instance = args.target.instance()?;
    let deadline = Instant::now() + Duration::from_secs(args.timeout_s);
    loop {
        let views = collect_status(&instance)?;
        let waiting: Vec<&String> = args
            .wait_for
            .iter()
            .filter(|want| {
                !views.iter().any(|v| {
                    &v.stage == *want
                        && v.alive
                        && (v.health == Health::Ok.name() || v.health == Health::Degraded.name())
                })
            })
            .collect();
        if waiting.is_empty() || Instant::now() >= deadline {
            if args.json {
                println!("{}", serde_json::to_string_pretty(&views)?);
            } else {
                print_table(&instance, &views);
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

fn collect_status(instance: &Instance) -> anyhow::Result<Vec<StageView>> {
    // Liveness from iceoryx2's node list: a node whose process died is reported Dead.
    let prefix = format!("dynreg.{}.", instance.as_str());
    let mut nodes: Vec<(String, u32, bool)> = Vec::new();
    Node::<ipc::Service>::list(Config::global_config(), |state| {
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

    // Heartbeats come every 100 ms: listen a little longer than two periods to hear every
    // live stage.
    let ports = Ports::new(instance.clone(), &format!("status-{}", std::process::id()))?;
    let subscriber = ports.subscriber::<StageStatus>(Topic::Status, 256)?;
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
    let mut views = Vec::new();
    for stage in Stage::ALL {
        let beats: Vec<&(StageStatus, StageStatus)> = heard
            .iter()
            .filter(|(s, _)| s.stage == stage.code())
            .collect();
        let node = nodes
            .iter()
            .find(|(n, _, alive)| n == stage.name() && *alive);
        // The newest heartbeat of a live process wins.
        let beat = beats
            .iter()
            .filter(|(_, b)| nodes.iter().any(|(_, pid, alive)| *alive && *pid == b.pid))
            .max_by_key(|(_, b)| b.t_ns)
            .copied();
        let alive = node.is_some();
        views.push(stage_view(*stage, beat, node.map(|n| n.1), alive, now));
    }
    Ok(views)
}

fn stage_view(
    stage: Stage,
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
            input_age_ms: None,
            heartbeat_age_ms: None,
            samples: 0,
            errors: 0,
            state: String::new(),
            reasons: Vec::new(),
            session: String::new(),
            registration: String::new(),
            detail: String::new(),
        };
    };
    let (state, reasons) = match stage {
        Stage::Safety => (
            GateState::from_code(b.state).map_or("?".into(), |s| {
                let mode = GateMode::from_code(b.mode).map_or("?", |m| m.name());
                format!("{s} ({mode})")
            }),
            Reasons(b.reasons).names(),
        ),
        Stage::Output => (
            format!(
                "{} {}",
                OutputMode::from_code(b.mode).map_or("?", |m| m.name()),
                OutputStatus::from_code(b.state).map_or("?", |s| s.name())
            ),
            Vec::new(),
        ),
        Stage::Acquisition => (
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
        input_age_ms: (b.input_age_ns != u64::MAX).then(|| b.input_age_ns as f64 / 1e6),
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
            format!("{:016x}", b.registration_id)
        } else {
            String::new()
        },
        detail: b.detail.as_str().to_owned(),
    }
}

fn print_table(instance: &Instance, views: &[StageView]) {
    println!("instance {instance}");
    println!(
        "{:<13} {:>7} {:<5} {:<11} {:>8} {:>6} {:>10} {:>9}  state",
        "stage", "pid", "alive", "health", "rate Hz", "cpu %", "input ms", "samples"
    );
    for v in views {
        let pid = v.pid.map_or("-".into(), |p| p.to_string());
        let age = v.input_age_ms.map_or("-".into(), |a| format!("{a:.1}"));
        let cpu = v.cpu_pct.map_or("-".into(), |c| format!("{c:.1}"));
        let mut state = v.state.clone();
        if !v.reasons.is_empty() {
            state.push_str(&format!(" [{}]", v.reasons.join(", ")));
        }
        if !v.registration.is_empty() {
            state.push_str(&format!(" reg {}", &v.registration[..8]));
        }
        if !v.detail.is_empty() {
            state.push_str(&format!(" — {}", v.detail));
        }
        println!(
            "{:<13} {:>7} {:<5} {:<11} {:>8.1} {:>6} {:>10} {:>9}  {}",
            v.stage,
            pid,
            if v.alive { "yes" } else { "no" },
            v.health,
            v.rate_hz,
            cpu,
            age,
            v.samples,
            state.trim()
        );
    }
}
