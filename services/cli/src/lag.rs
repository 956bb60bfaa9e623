//! `dynreg lag FILE|RUN_FOLDER... [--json] [--period-us N] [--window SECS] [--late N]`: the lag report of a recording,
//! its segments read as one, from the recording alone (see docs/recording.md for every
//! field of `--json`).

use std::process::ExitCode;

use dynreg_analysis::lag::{LagOptions, analyze_files};

/// Arguments of `dynreg lag`.
#[derive(Debug, clap::Args)]
pub struct LagArgs {
    /// The recording (.mcap), complete or cut off by a killed recorder; a run folder (its
    /// `recording.mcap`, `recording-001.mcap`, ...) or several files are read in order as one.
    #[arg(required = true, num_args = 1..)]
    pub files: Vec<std::path::PathBuf>,
    /// Print the report as one JSON object (fields documented in docs/recording.md).
    #[arg(long)]
    pub json: bool,
    /// The nominal acquisition period in µs: the deadline and the jitter reference (default:
    /// each session's as its acquisition recorded it; 2000 when the recording does not say,
    /// with a note).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub period_us: Option<u64>,
    /// Also report per window of this many seconds (loss and end-to-end lag per window, on
    /// the acquisition's clock): what a soak prints.
    #[arg(long, value_name = "SECS", value_parser = clap::value_parser!(u64).range(1..=86_400))]
    pub window: Option<u64>,
    /// Also list the first N end-to-end lags above the period one by one, each split into
    /// its hops, with the largest named: which stage held a late sample, and when (its
    /// `CLOCK_MONOTONIC` stamp, to set against a trace).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub late: Option<u64>,
}

/// Runs `dynreg lag`.
pub fn run(args: LagArgs) -> anyhow::Result<ExitCode> {
    let options = LagOptions {
        period_ns: args.period_us.map(|us| us * 1000),
        window_ns: args.window.map(|s| s * 1_000_000_000),
        late: args.late.map_or(0, |n| n as usize),
        ..LagOptions::default()
    };
    let report = analyze_files(&args.files, options)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}
