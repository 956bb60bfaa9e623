//! `dynreg-bench-udp source|relay|sink`: one process of the benchmark's UDP baseline chain
//! (dynreg_bench::udp). Started by `dynreg-bench`; wiring only.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use dynreg_bench::udp;

/// One process of the UDP baseline chain.
#[derive(Debug, Parser)]
#[command(name = "dynreg-bench-udp", version)]
struct Args {
    /// The pipeline's configuration: its `[realtime]` (on or off, the CPUs, locked memory)
    /// schedules this process as it does the stage in its place. Without it: the defaults.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    role: Role,
}

#[derive(Debug, Subcommand)]
enum Role {
    /// Stamps and sends a sample every period, then the end marker; writes its record.
    Source {
        /// The first relay's port on 127.0.0.1.
        #[arg(long)]
        to: u16,
        /// Payload bytes.
        #[arg(long)]
        size: usize,
        /// Sample period, µs.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        period_us: u32,
        /// How long to send, s.
        #[arg(long)]
        seconds: f64,
        /// Where to write `seq t_sample_ns` per sample.
        #[arg(long)]
        record: PathBuf,
    },
    /// Forwards every packet (prints `port N` first).
    Relay {
        /// The next process's port on 127.0.0.1.
        #[arg(long)]
        to: u16,
        /// Payload bytes sent on.
        #[arg(long)]
        size: usize,
    },
    /// Stamps every arrival (prints `port N` first); writes its record at the end marker.
    Sink {
        /// Where to write `seq t_sample_ns t_arrival_ns` per sample.
        #[arg(long)]
        record: PathBuf,
    },
}

fn run(args: Args) -> Result<(), udp::UdpError> {
    let realtime = udp::realtime_of(args.config.as_deref())?;
    // Scheduled as the pipeline stage it stands in for (`dynreg-bench` passes that stage's
    // priority; `DYNREG_REALTIME=0` turns it off for both chains).
    let name = match &args.role {
        Role::Source { .. } => "source",
        Role::Relay { .. } => "relay",
        Role::Sink { .. } => "sink",
    };
    // Its start is a socket and a buffer: entered at once (a stage enters after opening
    // its ports, whose mapping is the costly part).
    let _ = dynreg_runtime::realtime::prepare(name, udp::stand_in_for(name), &realtime).enter();
    match args.role {
        Role::Source {
            to,
            size,
            period_us,
            seconds,
            record,
        } => udp::run_source(to, size, u64::from(period_us) * 1000, seconds, &record),
        Role::Relay { to, size } => udp::run_relay(&udp::bind_and_announce()?, to, size),
        Role::Sink { record } => udp::run_sink(&udp::bind_and_announce()?, &record),
    }
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dynreg-bench-udp: error: {e}");
            ExitCode::FAILURE
        }
    }
}
