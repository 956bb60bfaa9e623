//! `dynreg-bench`: the pipeline against the UDP baseline in one run (dynreg_bench::runner).
//! `scripts/bench.sh` runs it; wiring only.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dynreg_bench::{BenchError, Options, Runner};

/// The pipeline (null sink) against a UDP chain of its shape, interleaved in one run.
#[derive(Debug, Parser)]
#[command(name = "dynreg-bench", version)]
struct Args {
    /// Folder of the dynreg binaries to measure (`dynreg`, `dynreg-acquisition`, ...).
    #[arg(long)]
    bin_dir: PathBuf,
    /// The baseline's `dynreg-bench-udp` (default: beside this program).
    #[arg(long)]
    udp_bin: Option<PathBuf>,
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    /// The simulated digitizer's motion profile (as `scripts/demo.sh`).
    #[arg(long, default_value = "slow-drift")]
    profile: String,
    /// Where bench.json, bench.png, bench.txt and rounds/ go.
    #[arg(long)]
    out: PathBuf,
    /// What is measured, e.g. the commit (printed and written).
    #[arg(long, default_value = "")]
    label: String,
    /// Latency rounds per side (interleaved: baseline, pipeline, baseline, ...).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Measured seconds per latency round.
    #[arg(long, default_value_t = 10.0)]
    round_seconds: f64,
    /// Seconds run before each measured window.
    #[arg(long, default_value_t = 2.0)]
    warmup_seconds: f64,
    /// strace seconds per stage (0: skip the system call rounds).
    #[arg(long, default_value_t = 3.0)]
    strace_seconds: f64,
    /// The strace binary.
    #[arg(long, default_value = "/usr/bin/strace")]
    strace: PathBuf,
    /// Sweep periods in µs, comma-separated (empty: no sweep).
    #[arg(long, value_delimiter = ',', default_value = "2000,1000,500,250")]
    sweep_periods_us: Vec<u32>,
    /// Measured seconds per sweep round.
    #[arg(long, default_value_t = 5.0)]
    sweep_seconds: f64,
    /// Skip restart-to-first-sample.
    #[arg(long)]
    no_restarts: bool,
    /// Measured seconds of the tracking round (variable mode against dynreg-sim-rc8 on the
    /// configuration's `output.address`, which must be free; 0: none).
    #[arg(long, default_value_t = 10.0)]
    tracking_seconds: f64,
    /// The simulated jaw's profile in the tracking round.
    #[arg(long, default_value = "sinusoid")]
    tracking_profile: String,
}

fn run(args: Args) -> Result<(), BenchError> {
    let udp_bin = match args.udp_bin {
        Some(p) => p,
        None => std::env::current_exe()
            .map_err(dynreg_bench::error::io("the running dynreg-bench"))?
            .with_file_name("dynreg-bench-udp"),
    };
    let options = Options {
        bin_dir: args.bin_dir,
        udp_bin,
        config: args.config,
        profile: args.profile,
        out: args.out,
        label: args.label,
        rounds: args.rounds,
        round_seconds: args.round_seconds,
        warmup_seconds: args.warmup_seconds,
        strace_seconds: args.strace_seconds,
        strace: args.strace,
        sweep_periods_us: args
            .sweep_periods_us
            .into_iter()
            .filter(|p| *p > 0)
            .collect(),
        sweep_seconds: args.sweep_seconds,
        restarts: !args.no_restarts,
        tracking_seconds: args.tracking_seconds,
        tracking_profile: args.tracking_profile,
    };
    let report = Runner::new(options)?.run()?;
    print!("{}", report.to_text());
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dynreg-bench: error: {e}");
            ExitCode::FAILURE
        }
    }
}
