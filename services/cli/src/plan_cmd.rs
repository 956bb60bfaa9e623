//! `dynreg plan show|accept|refuse`: the treatment-plan proposals that came from the network
//! (`[igtl] accept_plans`, docs/slicer.md). A plan 3D Slicer sends is never a target until
//! an operator has read the change and the sender here and accepted it; accepting gives the
//! registration a new id that must then be armed (`dynreg arm --registration ID`).
//!
//! (The stages `dynreg up` would start are `dynreg up --dry-run`.)

use std::process::ExitCode;
use std::time::Duration;

use anyhow::bail;
use dynreg_messages::service::ControlService;
use dynreg_messages::{ControlOp, ReplyCode};

use crate::instance_args::InstanceArgs;
use crate::request::{self, accepted, describe_reply, registration_text};

const TIMEOUT: Duration = Duration::from_secs(3);

#[derive(Debug, clap::Subcommand)]
pub enum PlanCommand {
    /// The pending proposal: the sender (TCP peer), the change (mm, degrees), the implant's
    /// position and axis before and after.
    Show(InstanceArgs),
    /// Make proposal ID the plan in use (refused while the gate tracks); arm the new
    /// registration id it prints.
    Accept(ProposalArgs),
    /// Drop proposal ID.
    Refuse(ProposalArgs),
}

#[derive(Debug, clap::Args)]
pub struct ProposalArgs {
    #[command(flatten)]
    pub target: InstanceArgs,
    /// The proposal's id, as `dynreg plan show` prints it.
    pub id: u32,
}

pub fn run(command: PlanCommand) -> anyhow::Result<ExitCode> {
    match command {
        PlanCommand::Show(t) => show(&t),
        PlanCommand::Accept(a) => {
            let instance = a.target.instance()?;
            let reply = request::request(
                &instance,
                ControlService::Registration,
                ControlOp::PlanAccept,
                a.id,
                0,
                TIMEOUT,
            )?;
            println!(
                "{}",
                describe_reply(ControlOp::PlanAccept, &reply, ControlService::Registration)
            );
            if accepted(&reply) && reply.registration_id != 0 {
                println!(
                    "arm it with: dynreg arm --registration {}",
                    registration_text(reply.registration_id)
                );
            }
            Ok(exit(accepted(&reply)))
        }
        PlanCommand::Refuse(a) => {
            let instance = a.target.instance()?;
            let reply = request::request(
                &instance,
                ControlService::Registration,
                ControlOp::PlanRefuse,
                a.id,
                0,
                TIMEOUT,
            )?;
            println!(
                "{}",
                describe_reply(ControlOp::PlanRefuse, &reply, ControlService::Registration)
            );
            Ok(exit(accepted(&reply)))
        }
    }
}

fn exit(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// The three lines of `plan-show` (the change and the sender, before, after); they must
/// name one proposal (a newer one arriving meanwhile is said, not mixed in).
fn show(target: &InstanceArgs) -> anyhow::Result<ExitCode> {
    let instance = target.instance()?;
    let mut lines = Vec::new();
    for line in 0..3u32 {
        let reply = request::request(
            &instance,
            ControlService::Registration,
            ControlOp::PlanShow,
            line,
            0,
            TIMEOUT,
        )?;
        if ReplyCode::from_code(reply.code) != Some(ReplyCode::PlanShown) {
            bail!(
                "{}",
                describe_reply(ControlOp::PlanShow, &reply, ControlService::Registration)
            );
        }
        let text = reply.message.as_str().to_owned();
        if line == 0 && text.starts_with("no plan proposal") {
            println!("{text}");
            return Ok(ExitCode::SUCCESS);
        }
        lines.push(text);
    }
    let id_of = |l: &str| l.split_whitespace().nth(1).map(str::to_owned);
    if lines.iter().any(|l| id_of(l) != id_of(&lines[0])) {
        bail!("the proposal changed while it was shown: run dynreg plan show again");
    }
    for l in &lines {
        println!("{l}");
    }
    if let Some(id) = id_of(&lines[0]) {
        println!("accept: dynreg plan accept {id}   refuse: dynreg plan refuse {id}");
    }
    Ok(ExitCode::SUCCESS)
}
