//! The emulator on a pseudo-terminal: the driver opens the slave side like a serial port.
//!
//! The master side is ours. We also keep the slave open ourselves, so a driver closing and
//! reopening the port (a reconnect) does not hang the master up; bytes written while nobody
//! reads pile up in the tty's buffer and, once it is full, are dropped, like a real arm
//! streaming into a dead line. A driver flushes its input after opening anyway.
//!
//! Unplugging closes both sides (the device node `/dev/pts/N` vanishes and the driver's reads
//! fail, as when a USB-serial adapter is pulled), removes the `--link` symlink, and after the
//! configured time opens a new pty and points the symlink at it. The arm keeps its state
//! across the pull (a real arm on its own supply keeps streaming into the void), so the driver
//! must cope with an arm still in session when it comes back.

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags};
use nix::sys::termios;

use crate::Emulator;

/// Errors of the pty layer.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// openpty, termios or fcntl failed.
    #[error("cannot set up a pseudo-terminal: {0}")]
    Pty(#[source] nix::Error),
    /// The `--link` symlink could not be made.
    #[error("cannot create the link {path}: {source}")]
    Link {
        /// The link path.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The emulator thread could not be started.
    #[error("cannot start the emulator thread: {0}")]
    Thread(#[source] io::Error),
}

/// How the emulator sits on its pty.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PtyOptions {
    /// A symlink to (re)point at the current slave device.
    pub link: Option<PathBuf>,
    /// Unplug at `.0` since start, for `.1`.
    pub unplug: Option<(Duration, Duration)>,
}

struct Pty {
    master: OwnedFd,
    _slave: OwnedFd,
    path: PathBuf,
}

fn open_pty(link: Option<&Path>) -> Result<Pty, PtyError> {
    let pair = nix::pty::openpty(None, None).map_err(PtyError::Pty)?;
    let mut t = termios::tcgetattr(pair.slave.as_fd()).map_err(PtyError::Pty)?;
    termios::cfmakeraw(&mut t);
    termios::tcsetattr(pair.slave.as_fd(), termios::SetArg::TCSANOW, &t).map_err(PtyError::Pty)?;
    let flags = fcntl(pair.master.as_fd(), FcntlArg::F_GETFL).map_err(PtyError::Pty)?;
    fcntl(
        pair.master.as_fd(),
        FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
    )
    .map_err(PtyError::Pty)?;
    let path = nix::unistd::ttyname(pair.slave.as_fd()).map_err(PtyError::Pty)?;
    if let Some(link) = link {
        // atomically: a new symlink beside it, renamed over the old one
        let tmp = link.with_extension("dynreg-emu-tmp");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&path, &tmp)
            .and_then(|()| std::fs::rename(&tmp, link))
            .map_err(|source| PtyError::Link {
                path: link.to_owned(),
                source,
            })?;
    }
    Ok(Pty {
        master: pair.master,
        _slave: pair.slave,
        path,
    })
}

/// Faults asked for while running (the binary sets them from signals): each flag is
/// cleared when acted on.
#[derive(Debug, Clone, Copy)]
pub struct Triggers<'a> {
    /// Unplug now, for `unplug_for`.
    pub unplug: &'a AtomicBool,
    /// How long a triggered unplug lasts.
    pub unplug_for: Duration,
    /// Send `garbage_bytes` random bytes before the next data packet.
    pub garbage: &'a AtomicBool,
    /// The size of a triggered burst.
    pub garbage_bytes: usize,
}

/// Runs `emulator` on a pty until `stop` is set. `on_device` is called with the slave path
/// each time a pty is opened (at start and after each replug).
pub fn run(
    emulator: Emulator,
    options: &PtyOptions,
    stop: &AtomicBool,
    on_device: impl FnMut(&Path),
) -> Result<(), PtyError> {
    let never = AtomicBool::new(false);
    let triggers = Triggers {
        unplug: &never,
        unplug_for: Duration::ZERO,
        garbage: &never,
        garbage_bytes: 0,
    };
    run_triggered(emulator, options, stop, &triggers, on_device)
}

/// As [`run`], with faults triggered at run time by `triggers`.
pub fn run_triggered(
    mut emulator: Emulator,
    options: &PtyOptions,
    stop: &AtomicBool,
    triggers: &Triggers<'_>,
    mut on_device: impl FnMut(&Path),
) -> Result<(), PtyError> {
    let start = Instant::now();
    let mut pty = Some(open_pty(options.link.as_deref())?);
    if let Some(p) = &pty {
        on_device(&p.path);
    }
    let mut unplugged = false;
    let mut out = Vec::new();
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        let now = start.elapsed();
        if triggers.garbage.swap(false, Ordering::SeqCst) {
            emulator.garbage_burst(triggers.garbage_bytes);
        }
        let scheduled = match options.unplug {
            Some((at, len)) if !unplugged && now >= at => {
                unplugged = true;
                Some(len)
            }
            _ => None,
        };
        let unplug = scheduled.or_else(|| {
            triggers
                .unplug
                .swap(false, Ordering::SeqCst)
                .then_some(triggers.unplug_for)
        });
        if let Some(len) = unplug {
            drop(pty.take()); // closes master and slave: the device vanishes
            if let Some(link) = &options.link {
                let _ = std::fs::remove_file(link);
            }
            let back = Instant::now() + len;
            while !stop.load(Ordering::Relaxed) && Instant::now() < back {
                std::thread::sleep(Duration::from_millis(5));
                // the arm keeps running (and streaming into nothing) meanwhile
                out.clear();
                emulator.poll(start.elapsed(), &mut out);
            }
            let p = open_pty(options.link.as_deref())?;
            on_device(&p.path);
            pty = Some(p);
            continue;
        }
        let Some(p) = &pty else { break };
        // wake for input, or for the next streamed packet, or every 20 ms to check `stop`
        let wait = emulator
            .next_due()
            .map(|d| d.saturating_sub(now))
            .unwrap_or(Duration::from_millis(20))
            .min(Duration::from_millis(20));
        let mut fds = [PollFd::new(p.master.as_fd(), PollFlags::POLLIN)];
        let ts = nix::sys::time::TimeSpec::from_duration(wait);
        let ready = nix::poll::ppoll(&mut fds, Some(ts), None).unwrap_or(0);
        let now = start.elapsed();
        if ready > 0 {
            match nix::unistd::read(p.master.as_fd(), &mut buf) {
                Ok(n) if n > 0 => emulator.receive(&buf[..n], now, &mut out),
                Ok(_) | Err(nix::Error::EAGAIN) | Err(nix::Error::EINTR) => {}
                // EIO: no slave opener (cannot happen while we hold it); don't spin
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
        emulator.poll(now, &mut out);
        if !out.is_empty() {
            // non-blocking: when the tty buffer is full (nobody reading) the rest is dropped
            let _ = nix::unistd::write(p.master.as_fd(), &out);
            out.clear();
        }
    }
    if let Some(link) = &options.link
        && pty.is_some()
    {
        let _ = std::fs::remove_file(link);
    }
    Ok(())
}

/// An emulator running on its own thread (for tests and embedding).
pub struct RunningEmulator {
    stop: Arc<AtomicBool>,
    device: Arc<Mutex<Option<PathBuf>>>,
    devices_opened: Arc<Mutex<u32>>,
    thread: Option<JoinHandle<Result<(), PtyError>>>,
}

impl RunningEmulator {
    /// Starts `emulator` on a pty in a thread; returns once the first slave path is known.
    pub fn spawn(emulator: Emulator, options: PtyOptions) -> Result<Self, PtyError> {
        let stop = Arc::new(AtomicBool::new(false));
        let device = Arc::new(Mutex::new(None));
        let devices_opened = Arc::new(Mutex::new(0u32));
        let (tx, rx) = std::sync::mpsc::channel::<Result<(), String>>();
        let thread = {
            let stop = Arc::clone(&stop);
            let device = Arc::clone(&device);
            let opened = Arc::clone(&devices_opened);
            std::thread::Builder::new()
                .name("microscribe-emu".into())
                .spawn(move || {
                    let tx2 = tx.clone();
                    let r = run(emulator, &options, &stop, |path| {
                        if let Ok(mut d) = device.lock() {
                            *d = Some(path.to_owned());
                        }
                        if let Ok(mut n) = opened.lock() {
                            *n += 1;
                        }
                        let _ = tx2.send(Ok(()));
                    });
                    if let Err(e) = &r {
                        let _ = tx.send(Err(e.to_string()));
                    }
                    r
                })
                .map_err(PtyError::Thread)?
        };
        match rx.recv_timeout(Duration::from_secs(5)) {
            Ok(Ok(())) => {}
            Ok(Err(message)) => {
                return Err(PtyError::Thread(io::Error::other(message)));
            }
            Err(_) => {
                return Err(PtyError::Thread(io::Error::other("no pty within 5 s")));
            }
        }
        Ok(RunningEmulator {
            stop,
            device,
            devices_opened,
            thread: Some(thread),
        })
    }

    /// The current slave device path.
    pub fn device(&self) -> Option<PathBuf> {
        self.device.lock().ok().and_then(|d| d.clone())
    }

    /// How many ptys were opened so far (1 + replugs).
    pub fn devices_opened(&self) -> u32 {
        self.devices_opened.lock().map(|n| *n).unwrap_or(0)
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) -> Result<(), PtyError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(PtyError::Thread(io::Error::other(
                "emulator thread panicked",
            ))),
            None => Ok(()),
        }
    }
}

impl Drop for RunningEmulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
