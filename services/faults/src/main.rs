//! `dynreg-faults [--seconds N] [--out DIR] [--seed N] [--bin-dir DIR] [--config FILE]
//! [--profile NAME] [--rejudge]`: the fault suite (docs/faults.md). Exit 0 when every invariant held, 1
//! when one broke, 2 for a refused command line, 4 when the set could not be run.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// The fault suite: inject faults into a running simulated set and judge what reached the
/// robot.
#[derive(Debug, Parser)]
#[command(name = "dynreg-faults", version)]
struct Args {
    /// Inject for about this many seconds (whole rounds of every fault; at least one).
    #[arg(long, default_value_t = 60)]
    seconds: u64,
    /// The output folder: the run folder (`run/`), the table (`faults.json`, `faults.txt`),
    /// the injections and the logs.
    #[arg(long, default_value = "runs/faults")]
    out: PathBuf,
    /// The schedule's seed (the order of the faults in each round).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The dynreg binaries (default: beside this one).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// The cell configuration (copied, with its own controller port).
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    /// The MicroScribe emulator's motion profile.
    #[arg(long, default_value = "sinusoid")]
    profile: String,
    /// Do not run: judge the run already in --out again (its injections and recordings).
    #[arg(long)]
    rejudge: bool,
}

fn main() -> ExitCode {
    run(Args::parse())
}

fn run(args: Args) -> ExitCode {
    let rejudge = args.rejudge;
    let bin_dir = match args.bin_dir.clone().or_else(|| {
        std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(PathBuf::from))
    }) {
        Some(dir) => dir,
        None => {
            eprintln!("dynreg-faults: cannot find the binaries: pass --bin-dir");
            return ExitCode::from(2);
        }
    };
    let options = dynreg_faults::Options {
        seconds: args.seconds,
        out: args.out,
        seed: args.seed,
        bin_dir,
        config: args.config,
        profile: args.profile,
    };
    let result = if rejudge {
        dynreg_faults::rejudge(&options)
    } else {
        dynreg_faults::run(&options)
    };
    match result {
        Ok(report) => {
            print!("{}", report.table.to_text());
            println!("table: {}", report.json.display());
            if report.table.passed() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("dynreg-faults: {e:#}");
            ExitCode::from(4)
        }
    }
}
