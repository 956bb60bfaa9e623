//! `dynreg-recorder --out FILE.mcap`: every sample of every service to an MCAP file, or,
//! when FILE exists (a restarted recorder), to its next segment (`FILE-001.mcap`, ...).
//! The process is `dynreg_recorder::process`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dynreg_messages::ProcessKind;
use dynreg_recorder::process::Output;
use dynreg_runtime::args::ProcessArgs;

/// Recorder of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-recorder", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// The MCAP file to write; when it exists, the recording continues in the next free
    /// segment (`recording-001.mcap`, `recording-002.mcap`, ...), unless --overwrite.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing file instead of starting a new segment.
    #[arg(long)]
    overwrite: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let out = Output {
        path: args.out,
        overwrite: args.overwrite,
    };
    dynreg_runtime::process::run(ProcessKind::Recorder, args.process, |start| {
        dynreg_recorder::process::run(start, &out)
    })
}
