//! `dynreg-igtl`: the OpenIGTLink server (see the library). Wiring only: the process is
//! `dynreg_igtl::process`, its logic the pure `IgtlTask`.

use std::process::ExitCode;

use clap::Parser;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// OpenIGTLink server of dynreg: 3D Slicer sees the jaw, the plan and the drill.
#[derive(Debug, Parser)]
#[command(name = "dynreg-igtl", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dynreg_runtime::process::run(ProcessKind::Igtl, args.process, dynreg_igtl::process::run)
}
