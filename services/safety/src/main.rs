//! `dynreg-safety`: the gate between registration and the robot (see the library).

use std::process::ExitCode;

use clap::Parser;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// Safety gate of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-safety", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dynreg_runtime::process::run(
        ProcessKind::Safety,
        args.process,
        dynreg_safety::process::run,
    )
}
