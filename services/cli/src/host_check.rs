//! `dynreg host-check [--json]`: the deployment facts of this machine that decide the lag
//! (real-time kernel, RT throttling, priorities, memory locking, CPUs and their isolation,
//! frequency governor, idle states, swap, clock source, huge pages), each with what to
//! change; docs/realtime.md says how to prepare a cell PC.

use std::path::Path;
use std::process::ExitCode;

use dynreg_analysis::host_check::{Limits, host_check, to_text};

/// Arguments of `dynreg host-check`.
#[derive(Debug, clap::Args)]
pub struct HostCheckArgs {
    /// Print the checks as one JSON array.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dynreg host-check`: exits 0 whatever it finds (a fact to change is advice, not a
/// failure: the set runs on a development machine too).
pub fn run(args: HostCheckArgs) -> anyhow::Result<ExitCode> {
    let root = Path::new("/");
    let checks = host_check(root, Limits::of_this_process(root));
    if args.json {
        println!("{}", serde_json::to_string_pretty(&checks)?);
    } else {
        print!("{}", to_text(&checks));
    }
    Ok(ExitCode::SUCCESS)
}
