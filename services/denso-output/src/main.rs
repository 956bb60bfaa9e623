//! `dynreg-denso-output`: gate commands to the robot over b-CAP (`variable` or `slave`
//! mode) or to a `null` sink, and the robot's actual pose back as feedback. The logic is
//! the library's `OutputStage`, its process `dynreg_denso_output::process`.

use std::process::ExitCode;

use clap::Parser;
use dynreg_denso_output::process::Overrides;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// Robot output of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-denso-output", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// `null`, `variable` or `slave` (default: the configuration's `output.mode`).
    #[arg(long)]
    mode: Option<String>,
    /// The controller's address (default: the configuration's `output.address`).
    #[arg(long)]
    address: Option<String>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let overrides = Overrides {
        mode: args.mode,
        address: args.address,
    };
    dynreg_runtime::process::run(ProcessKind::Output, args.process, |start| {
        dynreg_denso_output::process::run(start, &overrides)
    })
}
