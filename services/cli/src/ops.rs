//! Operating a running set: `up`, `down`, `status`, and the operator requests `arm`, `hold`,
//! `reset`, `disarm`, `register`, `mode` (sent by [`crate::request`]; `status` is
//! [`crate::status`]).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::bail;
use dynreg_messages::service::ControlService;
use dynreg_messages::{ControlOp, GateMode};

use crate::instance_args::InstanceArgs;
use crate::request;

#[derive(Debug, clap::Subcommand)]
pub enum OpsCommand {
    /// Start the whole set from a configuration and supervise it (restart crashed stages
    /// with backoff) until SIGINT/SIGTERM; `scripts/start.sh` runs this in the background.
    Up(crate::set_args::UpArgs),
    /// Stop the set started by `up` (the run folder's supervisor, and any stage it left
    /// behind); exits 1 while any process of the run is still alive.
    Down(DownArgs),
    /// Treatment-plan proposals from the network (`[igtl] accept_plans`): `show`, `accept
    /// ID`, `refuse ID`. (The stages `up` would start: `dynreg up --dry-run`.)
    #[command(subcommand)]
    Plan(crate::plan_cmd::PlanCommand),
    /// Each stage's pid, liveness, rate, input age and state, and the gate's reasons.
    Status(crate::status::StatusArgs),
    /// Arm the gate with the registration named: Disarmed (or Holding) → Tracking.
    Arm(ArmArgs),
    /// Hold the robot at its last safe pose.
    Hold(InstanceArgs),
    /// Leave Faulted (refused while the cause persists).
    Reset(InstanceArgs),
    /// Disarm the gate.
    Disarm(InstanceArgs),
    /// Capture the registration from the current jaw pose and the robot's reported pose.
    Register(RegisterArgs),
    /// Set the gate mode: `track` or `stop-and-replan`.
    Mode(ModeArgs),
    /// Move along the treatment plan: `next`, `prev` or a step number (0 = the captured
    /// relation). Refused while the gate tracks: hold first; the move then runs at
    /// `[plan] feed_mm_s` once the new registration id is armed (docs/gate.md).
    Step(StepArgs),
}

#[derive(Debug, clap::Args)]
pub struct StepArgs {
    #[command(flatten)]
    pub target: InstanceArgs,
    /// `next`, `prev`, or the step number (1 = the first `[[plan.steps]]`).
    #[arg(value_parser = parse_step)]
    pub step: u32,
}

/// `next` | `prev` | a step number, as `ControlOp::PlanStep`'s argument.
fn parse_step(text: &str) -> Result<u32, String> {
    match text {
        "next" => Ok(dynreg_messages::PLAN_STEP_NEXT),
        "prev" => Ok(dynreg_messages::PLAN_STEP_PREV),
        n => match n.parse::<u32>() {
            Ok(k) if k < dynreg_messages::PLAN_STEP_PREV => Ok(k),
            _ => Err(format!("{n:?}: expected next, prev or a step number")),
        },
    }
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
pub struct ArmArgs {
    #[command(flatten)]
    pub target: InstanceArgs,
    /// The registration to arm, as `dynreg register` and `dynreg status` print it (16 hex
    /// digits). The gate refuses when its newest target carries another; without it,
    /// nothing is armed and the registration in use is named.
    #[arg(long, value_name = "ID", value_parser = crate::request::parse_registration_id)]
    pub registration: Option<u64>,
}

#[derive(Debug, clap::Args)]
pub struct RegisterArgs {
    #[command(flatten)]
    pub target: InstanceArgs,
    /// The treatment-plan step to use (0 = keep the captured relation).
    #[arg(long, default_value_t = 0)]
    pub plan_step: u32,
}

#[derive(Debug, clap::Args)]
pub struct ModeArgs {
    #[command(flatten)]
    pub target: InstanceArgs,
    /// `track` or `stop-and-replan`.
    pub mode: String,
}

pub fn run(command: OpsCommand) -> anyhow::Result<ExitCode> {
    match command {
        OpsCommand::Up(args) => crate::up::up(args),
        OpsCommand::Down(args) => crate::down::down(args.run, Duration::from_secs(args.timeout_s)),
        OpsCommand::Plan(c) => crate::plan_cmd::run(c),
        OpsCommand::Status(args) => crate::status::run(args),
        OpsCommand::Arm(a) => request::arm(&a.target.instance()?, a.registration),
        OpsCommand::Hold(t) => control(&t, ControlService::Gate, ControlOp::Hold, 0),
        OpsCommand::Reset(t) => control(&t, ControlService::Gate, ControlOp::Reset, 0),
        OpsCommand::Disarm(t) => control(&t, ControlService::Gate, ControlOp::Disarm, 0),
        OpsCommand::Register(a) => control(
            &a.target,
            ControlService::Registration,
            ControlOp::Register,
            a.plan_step,
        ),
        OpsCommand::Step(a) => control(
            &a.target,
            ControlService::Registration,
            ControlOp::PlanStep,
            a.step,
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

fn control(
    target: &InstanceArgs,
    service: ControlService,
    op: ControlOp,
    arg: u32,
) -> anyhow::Result<ExitCode> {
    request::control(&target.instance()?, service, op, arg)
}
