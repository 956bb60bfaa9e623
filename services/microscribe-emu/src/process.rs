//! The `dynreg-microscribe-emu` process: the settings' arm on a pseudo-terminal until
//! SIGINT/SIGTERM, `device PATH` on stdout for each pty opened; SIGUSR1 unplugs the arm,
//! SIGUSR2 sends a burst of line noise (the fault suite's drills).

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nix::sys::signal::Signal;

use crate::Emulator;
use crate::options::{Options, OptionsError};
use crate::pty::{self, PtyError};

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

/// Why the process stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// The command line cannot be run.
    #[error(transparent)]
    Options(#[from] OptionsError),
    /// The SIGINT/SIGTERM handler cannot be installed.
    #[error("cannot install the signal handler")]
    Shutdown(#[source] ctrlc::Error),
    /// The SIGUSR1 or SIGUSR2 handler cannot be installed.
    #[error("cannot install the {signal} handler")]
    Signal {
        /// The signal.
        signal: Signal,
        /// Why.
        source: nix::Error,
    },
    /// The pseudo-terminal failed.
    #[error(transparent)]
    Pty(#[from] PtyError),
}

/// Runs the emulator until SIGINT/SIGTERM.
pub fn run(options: &Options) -> Result<(), ProcessError> {
    let settings = options.load()?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .map_err(ProcessError::Shutdown)?;
    }
    install_fault_signals()?;
    let triggers = pty::Triggers {
        unplug: &UNPLUG,
        unplug_for: settings.signal_unplug,
        garbage: &GARBAGE,
        garbage_bytes: settings.signal_garbage_bytes,
    };
    let emulator = Emulator::new(settings.spec, Box::new(settings.motion), settings.faults);
    pty::run_triggered(emulator, &settings.pty, &stop, &triggers, |path| {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "device {}", path.display());
        let _ = out.flush();
    })?;
    Ok(())
}

/// SIGUSR1 and SIGUSR2 set their flags (system calls they interrupt are restarted).
fn install_fault_signals() -> Result<(), ProcessError> {
    use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, sigaction};
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::SA_RESTART,
        SigSet::empty(),
    );
    for signal in [Signal::SIGUSR1, Signal::SIGUSR2] {
        // SAFETY: the handler only stores to atomics.
        unsafe { sigaction(signal, &action) }
            .map_err(|source| ProcessError::Signal { signal, source })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_command_line_is_refused_before_any_pty_or_handler() {
        let options = Options {
            config: "/nonexistent/dynreg.toml".into(),
            profile: None,
            link: None,
            serial: "EMU-0001".into(),
            garbage_every: None,
            drop_every: None,
            stall_after_ms: None,
            stall_ms: None,
            unplug_after_ms: None,
            unplug_ms: None,
            signal_unplug_ms: 500,
            signal_garbage_bytes: 64,
        };
        let e = run(&options).unwrap_err();
        assert!(matches!(e, ProcessError::Options(_)), "{e:?}");
        assert!(e.to_string().contains("/nonexistent/dynreg.toml"), "{e}");
    }

    #[test]
    fn the_fault_signals_set_their_flags() {
        install_fault_signals().unwrap();
        UNPLUG.store(false, Ordering::SeqCst);
        GARBAGE.store(false, Ordering::SeqCst);
        nix::sys::signal::raise(Signal::SIGUSR2).unwrap();
        assert!(GARBAGE.load(Ordering::SeqCst));
        assert!(!UNPLUG.load(Ordering::SeqCst));
        nix::sys::signal::raise(Signal::SIGUSR1).unwrap();
        assert!(UNPLUG.load(Ordering::SeqCst));
    }
}
