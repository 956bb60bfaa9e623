//! `dynreg-operator`: the operator's page in a browser (docs/operator.md).

use std::net::SocketAddr;
use std::process::ExitCode;

use clap::Parser;
use dynreg_operator::process::{KIND, Listen};
use dynreg_runtime::args::ProcessArgs;

/// The operator's page: the gate's state and reasons, the registration and calibration in
/// use, each stage's health, live plots, and HOLD and DISARM, over HTTP on loopback.
#[derive(Debug, Parser)]
#[command(name = "dynreg-operator", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// The address and port to serve on (default: `[operator] bind`; port 0: any free one,
    /// logged and shown in `dynreg status`).
    #[arg(long)]
    bind: Option<SocketAddr>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let listen = Listen { bind: args.bind };
    dynreg_runtime::process::run(KIND, args.process, |start| {
        dynreg_operator::process::run(start, &listen)
    })
}
