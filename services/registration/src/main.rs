//! `dynreg-registration`: joint samples in, flange targets out (see the library).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// Registration stage of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-registration", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Where the captured registration is saved and reloaded from (none: not persisted).
    #[arg(long)]
    store: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    dynreg_runtime::process::run(ProcessKind::Registration, args.process, |start| {
        dynreg_registration::process::run(start, args.store)
    })
}
