//! `dynreg-foxglove`: the live view for the Foxglove app (docs/foxglove.md).

use std::net::IpAddr;
use std::process::ExitCode;

use clap::Parser;
use dynreg_foxglove::process::Listen;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// The live view of dynreg for the Foxglove app: the cell's frames over the Foxglove SDK's
/// WebSocket server.
#[derive(Debug, Parser)]
#[command(name = "dynreg-foxglove", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// The address to listen on (default: `[foxglove] bind`).
    #[arg(long)]
    bind: Option<IpAddr>,
    /// The port (default: `[foxglove] port`; 0: any free one, logged).
    #[arg(long)]
    port: Option<u16>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let listen = Listen {
        bind: args.bind,
        port: args.port,
    };
    dynreg_runtime::process::run(ProcessKind::Foxglove, args.process, |start| {
        dynreg_foxglove::process::run(start, &listen)
    })
}
