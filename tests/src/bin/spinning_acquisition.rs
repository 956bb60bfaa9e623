//! A test-only acquisition that gets stuck on the CPU when told to: the real acquisition
//! (`dynreg_acquisition::process`, the same arguments, its real-time priority from
//! `[realtime]`) on the main thread, and a second thread that waits for the file
//! `spin-now` beside the configuration's folder, takes it (so a restart runs normally), then
//! busy-loops at the main thread's `SCHED_FIFO` priority on the main thread's CPU. Equal
//! FIFO priority never preempts a running thread, so the stage's loop, and with it the
//! heartbeat, stops: a stuck real-time stage, with no fault hook in a production binary.
//! tests/spin.rs swaps it in for `dynreg-acquisition` through `dynreg up --bin-dir`.
//!
//! It spins on the last CPU (tests/spin.rs pins its witness there too).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use dynreg_acquisition::source_select::SourceArgs;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// The arguments `dynreg up` gives the acquisition in tests/spin.rs.
#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    #[arg(long)]
    source: Option<String>,
    #[arg(long)]
    profile: Option<String>,
}

/// The trigger file for the configuration at `config` (`<set>/config/dynreg.toml`):
/// `<set>/spin-now`.
fn trigger(config: &Path) -> PathBuf {
    config
        .parent()
        .and_then(Path::parent)
        .unwrap_or(Path::new("."))
        .join("spin-now")
}

fn tid() -> libc::pid_t {
    // SAFETY: gettid has no preconditions.
    unsafe { libc::gettid() }
}

/// Pins the thread `tid` (0: the calling one) to `cpu`.
fn pin(tid: libc::pid_t, cpu: usize) -> std::io::Result<()> {
    // SAFETY: cpu_set_t is plain data written only by CPU_ZERO/CPU_SET within it; the
    // kernel reads it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Waits for the trigger, then spins forever at `main`'s policy and priority on `cpu`.
fn spin_when_told(trigger: PathBuf, main: libc::pid_t, cpu: usize) {
    let taken = trigger.with_extension("taken");
    while std::fs::rename(&trigger, &taken).is_err() {
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: plain syscalls on threads of this process; sched_param is written by the kernel.
    let (policy, priority) = unsafe {
        let mut param = libc::sched_param { sched_priority: 0 };
        libc::sched_getparam(main, &mut param);
        (libc::sched_getscheduler(main), param)
    };
    let pinned = pin(main, cpu).and_then(|()| pin(0, cpu));
    // SAFETY: as above, on the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, policy, &priority) };
    eprintln!(
        "spinning-acquisition: spinning on CPU {cpu} at policy {policy} priority {} \
         (pin: {pinned:?}, setscheduler: {rc})",
        priority.sched_priority
    );
    loop {
        std::hint::spin_loop();
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    let cpu = std::thread::available_parallelism().map_or(0, |n| n.get() - 1);
    let main_tid = tid();
    let trigger = trigger(&args.process.config);
    std::thread::spawn(move || spin_when_told(trigger, main_tid, cpu));
    let source = SourceArgs {
        source: args.source,
        profile: args.profile,
        period_us: None,
        port: None,
        baud: None,
        true_t_d0_m0: None,
        point_noise_mm: 0.05,
        pivot_about: None,
        true_stylus_tip: None,
        touch_plan: None,
        true_t_m0_ct: None,
        speed: 1.0,
        input: None,
    };
    dynreg_runtime::process::run(ProcessKind::Acquisition, args.process, |start| {
        dynreg_acquisition::process::run(start, &source)
    })
}
