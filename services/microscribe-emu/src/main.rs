//! `dynreg-microscribe-emu`: a MicroScribe on a pseudo-terminal, speaking HCI, moved by the
//! same motion profiles as the simulated acquisition source.
//!
//! The first line on stdout is `device /dev/pts/N` (again after each replug); open that path,
//! or the `--link` symlink, as the arm's serial port. The DH table and encoder resolutions
//! come from the configuration's `[digitizer]`, encoded into the wire's units exactly as the
//! arm's own memory would hold them. A real cable pull is the device vanishing: `--unplug-*`
//! closes the pty (reads fail, the node disappears), removes the link, and after the given
//! time opens a new pty behind the same link; the arm itself keeps its state (still in
//! session and streaming), as a powered arm would.
//!
//! At run time (the fault suite, `dynreg-faults`): SIGUSR1 unplugs for `--signal-unplug-ms`,
//! SIGUSR2 sends a burst of `--signal-garbage-bytes` random bytes before the next packet.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dynreg_microscribe_emu::options::Options;

/// A MicroScribe on a pseudo-terminal.
#[derive(Debug, Parser)]
#[command(name = "dynreg-microscribe-emu", version)]
struct Args {
    /// The cell configuration (the digitizer's DH table, resolutions, home pose).
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    /// The motion profile: a file, or a name in the configuration's `profiles/` folder
    /// (default: the configuration's `acquisition.profile`, else still).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Create (and keep pointing) a symlink at the current pty here.
    #[arg(long)]
    link: Option<PathBuf>,
    /// The serial number the arm reports.
    #[arg(long, default_value = "EMU-0001")]
    serial: String,
    /// Insert 1..=3 random bytes before every N-th data packet.
    #[arg(long, value_name = "N")]
    garbage_every: Option<u32>,
    /// Drop every N-th byte of data packets.
    #[arg(long, value_name = "N")]
    drop_every: Option<u32>,
    /// Stop answering this many ms after start ...
    #[arg(long, value_name = "T", requires = "stall_ms")]
    stall_after_ms: Option<u64>,
    /// ... for this many ms.
    #[arg(long, value_name = "D", requires = "stall_after_ms")]
    stall_ms: Option<u64>,
    /// Unplug (close the pty) this many ms after start ...
    #[arg(long, value_name = "T", requires = "unplug_ms")]
    unplug_after_ms: Option<u64>,
    /// ... and replug (a new pty behind --link) after this many ms.
    #[arg(long, value_name = "D", requires = "unplug_after_ms")]
    unplug_ms: Option<u64>,
    /// How long SIGUSR1 unplugs the arm, ms.
    #[arg(long, value_name = "D", default_value_t = 500)]
    signal_unplug_ms: u64,
    /// How many random bytes SIGUSR2 sends before the next data packet.
    #[arg(long, value_name = "N", default_value_t = 64)]
    signal_garbage_bytes: usize,
}

impl Args {
    fn into_options(self) -> Options {
        Options {
            config: self.config,
            profile: self.profile,
            link: self.link,
            serial: self.serial,
            garbage_every: self.garbage_every,
            drop_every: self.drop_every,
            stall_after_ms: self.stall_after_ms,
            stall_ms: self.stall_ms,
            unplug_after_ms: self.unplug_after_ms,
            unplug_ms: self.unplug_ms,
            signal_unplug_ms: self.signal_unplug_ms,
            signal_garbage_bytes: self.signal_garbage_bytes,
        }
    }
}

fn main() -> ExitCode {
    let options = Args::parse().into_options();
    match dynreg_microscribe_emu::process::run(&options) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dynreg-microscribe-emu: {}", with_causes(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and each of its causes, joined by `: `.
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}
