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

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
use dynreg_config::CellConfig;
use dynreg_microscribe_emu::pty::{self, PtyOptions};
use dynreg_microscribe_emu::{ArmSpec, Emulator, Faults, JointMotion, N_ANGLES};
use dynreg_motion::{JointGenerator, Profile};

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

/// Set by SIGUSR1 (unplug) and SIGUSR2 (garbage burst); cleared by the pty loop.
static UNPLUG: AtomicBool = AtomicBool::new(false);
static GARBAGE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(signal: nix::libc::c_int) {
    // Only atomic stores: async-signal-safe.
    match signal {
        nix::libc::SIGUSR1 => UNPLUG.store(true, Ordering::SeqCst),
        nix::libc::SIGUSR2 => GARBAGE.store(true, Ordering::SeqCst),
        _ => {}
    }
}

fn install_fault_signals() -> anyhow::Result<()> {
    use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::SA_RESTART,
        SigSet::empty(),
    );
    for signal in [Signal::SIGUSR1, Signal::SIGUSR2] {
        // SAFETY: the handler only stores to atomics.
        unsafe { sigaction(signal, &action) }
            .with_context(|| format!("cannot install the {signal} handler"))?;
    }
    Ok(())
}

/// The profile through the digitizer's inverse kinematics, reported as the counts the
/// generator quantised (noise included), so the emulator's own rounding reproduces them.
struct ProfileMotion {
    generator: JointGenerator,
    counts_per_rev: Vec<u32>,
    last: [f64; N_ANGLES],
    failures: u64,
}

impl JointMotion for ProfileMotion {
    fn joints_at(&mut self, t_s: f64) -> [f64; N_ANGLES] {
        match self.generator.joints_at(t_s) {
            Ok(r) => {
                for i in 0..N_ANGLES.min(r.n) {
                    let cpr = self.counts_per_rev.get(i).copied().unwrap_or(0);
                    self.last[i] = if cpr > 0 {
                        r.counts[i] as f64 * std::f64::consts::TAU / f64::from(cpr)
                    } else {
                        r.q_rad[i]
                    };
                }
            }
            Err(e) => {
                // the jaw left what the arm can follow: the arm stays where it was
                self.failures += 1;
                if self.failures.is_power_of_two() {
                    eprintln!(
                        "dynreg-microscribe-emu: profile at {t_s:.3} s: {e} (arm held; {} times)",
                        self.failures
                    );
                }
            }
        }
        self.last
    }
}

fn spec_from(cell: &CellConfig, serial: &str) -> anyhow::Result<ArmSpec> {
    let chain = cell.digitizer_chain();
    let rows = chain.rows();
    if rows.len() != 6 {
        bail!(
            "{}: digitizer.dh: the HCI protocol carries exactly 6 rows, the table has {}",
            cell.file().display(),
            rows.len()
        );
    }
    if let Some(i) = rows
        .iter()
        .enumerate()
        .position(|(i, r)| r.beta_rad.is_some() && i != dynreg_hci::BETA_ROW)
    {
        bail!(
            "{}: digitizer.dh[{i}].beta_deg: the HCI protocol carries BETA only on row {} (the elbow)",
            cell.file().display(),
            dynreg_hci::BETA_ROW
        );
    }
    let table: [(f64, f64, f64); 6] =
        std::array::from_fn(|i| (rows[i].alpha_rad, rows[i].a_mm, rows[i].d_mm));
    let cpr = cell.counts_per_rev();
    let counts: [u32; 6] = std::array::from_fn(|i| cpr.get(i).copied().unwrap_or(0));
    let mut spec = ArmSpec::from_table(&table, rows[dynreg_hci::BETA_ROW].beta_rad, counts)
        .with_context(|| {
            format!(
                "{}: digitizer: the table does not fit the HCI wire",
                cell.file().display()
            )
        })?;
    spec.serial_number = serial.to_owned();
    Ok(spec)
}

fn run(args: Args) -> anyhow::Result<()> {
    let cell = CellConfig::load(&args.config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let spec = spec_from(&cell, &args.serial)?;
    let profile_arg = args
        .profile
        .as_ref()
        .map(|p| dynreg_motion::profile_path(&args.config, &p.to_string_lossy()));
    let profile = match profile_arg.or_else(|| cell.profile_path()) {
        Some(p) => Profile::load(&p).map_err(|e| anyhow::anyhow!("{e}"))?,
        None => Profile::still(),
    };
    let home = cell.digitizer_home_rad();
    let generator = JointGenerator::new(
        cell.digitizer_chain(),
        cell.counts_per_rev(),
        cell.T_M6_implant(),
        &home,
        profile,
    )
    .map_err(|e| anyhow::anyhow!("{}: digitizer: {e}", cell.file().display()))?;
    let mut last = [0.0; N_ANGLES];
    for (slot, q) in last.iter_mut().zip(&home) {
        *slot = *q;
    }
    let motion = ProfileMotion {
        generator,
        counts_per_rev: cell.counts_per_rev().to_vec(),
        last,
        failures: 0,
    };
    let faults = Faults {
        garbage_every: args.garbage_every,
        drop_every: args.drop_every,
        stall: args
            .stall_after_ms
            .zip(args.stall_ms)
            .map(|(t, d)| (Duration::from_millis(t), Duration::from_millis(d))),
    };
    let options = PtyOptions {
        link: args.link.clone(),
        unplug: args
            .unplug_after_ms
            .zip(args.unplug_ms)
            .map(|(t, d)| (Duration::from_millis(t), Duration::from_millis(d))),
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("cannot install the signal handler")?;
    }
    install_fault_signals()?;
    let triggers = pty::Triggers {
        unplug: &UNPLUG,
        unplug_for: Duration::from_millis(args.signal_unplug_ms),
        garbage: &GARBAGE,
        garbage_bytes: args.signal_garbage_bytes,
    };
    let emulator = Emulator::new(spec, Box::new(motion), faults);
    pty::run_triggered(emulator, &options, &stop, &triggers, |path| {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "device {}", path.display());
        let _ = out.flush();
    })?;
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dynreg-microscribe-emu: {e:#}");
            ExitCode::FAILURE
        }
    }
}
