//! `dynreg-foxglove`: the live view for the Foxglove app (docs/foxglove.md).

use std::net::IpAddr;
use std::process::ExitCode;

use clap::Parser;
use dynreg_foxglove::stage::{Listen, run};
use dynreg_runtime::{run_process, trace};

/// The live view of dynreg for the Foxglove app: the cell's frames over the Foxglove SDK's
/// WebSocket server.
#[derive(Debug, Parser)]
#[command(name = "dynreg-foxglove", version)]
struct Args {
    #[command(flatten)]
    stage: dynreg_runtime::args::ProcessArgs,
    /// The address to listen on (default: `[foxglove] bind`).
    #[arg(long)]
    bind: Option<IpAddr>,
    /// The port (default: `[foxglove] port`; 0: any free one, logged).
    #[arg(long)]
    port: Option<u16>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    trace::init("foxglove", args.stage.log_json);
    let listen = Listen {
        bind: args.bind,
        port: args.port,
    };
    run_process("foxglove", || run(&args.stage, &listen))
}
