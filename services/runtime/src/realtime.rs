//! Real-time scheduling for the pipeline stages, where the machine allows it (`[realtime]`,
//! on by default; docs/realtime.md).
//!
//! On a shared machine a normally scheduled stage can wait several milliseconds for a core,
//! longer than the gate's hold time; measured here, `SCHED_FIFO` kept the set's e2e p99 near
//! 150 µs beside two CPU-bound processes against 1.2-1.5 ms without it. Every stage sleeps
//! between samples, so a real-time stage does not starve the machine, and the kernel's RT
//! throttling (`kernel.sched_rt_runtime_us`, which `dynreg host-check` checks) bounds one
//! that spins: the supervisor, at normal priority, still runs and kills it as hung.
//!
//! A refusal (no privilege, a container without `CAP_SYS_NICE`) is not an error: the stage
//! runs normally, says so once in its log and in every heartbeat (`StageStatus.scheduling`).

use dynreg_config::realtime::RealtimeConfig;
use dynreg_messages::Scheduling;

/// `DYNREG_REALTIME`: `1` asks for real-time whatever `[realtime] enabled` says, `0` turns it
/// off (a test or a bench run that compares both).
pub const REALTIME_ENV: &str = "DYNREG_REALTIME";
/// `DYNREG_RT_PRIORITY`: the priority the supervisor hands over from the process plan.
pub const RT_PRIORITY_ENV: &str = "DYNREG_RT_PRIORITY";

/// How a process ended up scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scheduled {
    /// Normal, real-time, or real-time refused.
    pub scheduling: Scheduling,
    /// The `SCHED_FIFO` priority (0 when not real-time).
    pub priority: u32,
    /// Whether its memory is locked.
    pub memory_locked: bool,
}

impl Scheduled {
    /// A process that never asks (the recorder, the viewers, the tools).
    pub const NORMAL: Scheduled = Scheduled {
        scheduling: Scheduling::Normal,
        priority: 0,
        memory_locked: false,
    };
}

/// Whether real-time is asked for: `DYNREG_REALTIME` when set to 0 or 1, else `enabled`.
pub fn wanted(env: Option<&str>, enabled: bool) -> bool {
    match env.map(str::trim) {
        Some("1") => true,
        Some("0") => false,
        _ => enabled,
    }
}

/// A stage made ready for real time at normal priority, not yet real-time: what
/// [`prepare`] did, and the priority [`Prepared::enter`] will ask for.
///
/// Why two steps: a stage's start (locking and pre-faulting its memory, mapping its ports'
/// segments into locked memory, building its logic) costs tens of milliseconds of CPU in
/// the kernel. Done at `SCHED_FIFO`, it held a CPU against the running stages of equal
/// priority: starting a second set, or restarting one stage, stalled the running
/// acquisition for up to 99 ms (docs/realtime.md, "whose miss"). So a stage starts at
/// normal priority and enters real time when its loop begins.
#[derive(Debug)]
#[must_use = "a prepared stage runs at normal priority until it enters real time"]
pub struct Prepared {
    stage: &'static str,
    /// The `SCHED_FIFO` priority to ask for (`None`: real time not wanted).
    priority: Option<i32>,
    memory_locked: bool,
}

/// Prepares this process for real time as `config` says for a stage of `priority` (1..=99;
/// the plan's, replaced by `DYNREG_RT_PRIORITY` when the supervisor set it), at normal
/// priority: the minimal timer slack, the CPUs of `[realtime] cpus`, and locked,
/// pre-faulted memory (present and future: the ports opened after it are mapped locked).
pub fn prepare(stage: &'static str, priority: i32, config: &RealtimeConfig) -> Prepared {
    let priority = std::env::var(RT_PRIORITY_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<i32>().ok())
        .unwrap_or(priority)
        .clamp(1, 99);
    let env = std::env::var(REALTIME_ENV).ok();
    if !wanted(env.as_deref(), config.enabled) {
        tracing::info!(stage, "normal scheduling ([realtime] enabled = false)");
        return Prepared {
            stage,
            priority: None,
            memory_locked: false,
        };
    }
    // The default 50 µs timer slack would be added to every timed wait.
    // SAFETY: prctl with PR_SET_TIMERSLACK takes one integer argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    if !config.cpus.is_empty() {
        pin(stage, &config.cpus);
    }
    let memory_locked = config.lock_memory && lock_memory(stage);
    Prepared {
        stage,
        priority: Some(priority),
        memory_locked,
    }
}

impl Prepared {
    /// A process that never asks (the recorder, the viewers, the tools).
    pub const NORMAL: Prepared = Prepared {
        stage: "",
        priority: None,
        memory_locked: false,
    };

    /// Switches this process, every thread of it, to `SCHED_FIFO` at the prepared priority,
    /// when real time is wanted: call it once everything is open, as the loop begins
    /// (threads started at the open, such as the MicroScribe reader, switch too; threads
    /// started later inherit it). A refusal is one warning, and the stage runs on at normal
    /// priority.
    pub fn enter(self) -> Scheduled {
        let Some(priority) = self.priority else {
            return Scheduled::NORMAL;
        };
        let stage = self.stage;
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: plain syscall on this process (pid 0) with a valid sched_param.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            let e = std::io::Error::last_os_error();
            tracing::warn!(
                stage,
                priority,
                "real-time scheduling refused ({e}); running with normal priority (docs/realtime.md)"
            );
            return Scheduled {
                scheduling: Scheduling::Refused,
                priority: 0,
                memory_locked: self.memory_locked,
            };
        }
        // The policy is per thread: the others follow the one that was granted it. One that
        // ended meanwhile is not an error.
        let others = other_threads();
        for &tid in &others {
            // SAFETY: as above, for a thread of this process.
            if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
                let e = std::io::Error::last_os_error();
                if e.raw_os_error() != Some(libc::ESRCH) {
                    tracing::warn!(stage, tid, "a thread stays normally scheduled ({e})");
                }
            }
        }
        let memory_locked = self.memory_locked;
        tracing::info!(
            stage,
            priority,
            memory_locked,
            threads = others.len() + 1,
            "running with SCHED_FIFO"
        );
        Scheduled {
            scheduling: Scheduling::Fifo,
            priority: priority as u32,
            memory_locked,
        }
    }
}

/// The ids of this process's threads other than the calling one (`/proc/self/task`).
fn other_threads() -> Vec<libc::pid_t> {
    // SAFETY: gettid takes no arguments.
    let me = unsafe { libc::gettid() };
    std::fs::read_dir("/proc/self/task")
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<libc::pid_t>().ok())
                .filter(|&tid| tid != me)
                .collect()
        })
        .unwrap_or_default()
}

fn pin(stage: &str, cpus: &[u32]) {
    let cpus: Vec<usize> = cpus.iter().map(|&c| c as usize).collect();
    if let Err(e) = dynreg_bb::cpus::pin(&cpus) {
        tracing::warn!(
            stage,
            ?cpus,
            "[realtime] cpus refused ({e}); running on any CPU"
        );
    }
}

/// Locks the process's memory, present and future, when it may, and pre-faults the stack:
/// a page faulted in or swapped out at run time is a stall. Without `CAP_IPC_LOCK` and an
/// unlimited `RLIMIT_MEMLOCK` it does nothing (one warning): with a limit, every later
/// mapping (iceoryx2's segments) would count against it and could fail.
fn lock_memory(stage: &str) -> bool {
    use dynreg_bb::privileges::{CAP_IPC_LOCK, has, soft_limit, this_process_capabilities};
    let unlimited = soft_limit(libc::RLIMIT_MEMLOCK) == Some(u64::MAX);
    if !(unlimited || has(this_process_capabilities(), CAP_IPC_LOCK)) {
        tracing::warn!(
            stage,
            "memory not locked: no CAP_IPC_LOCK and RLIMIT_MEMLOCK is limited (docs/realtime.md)"
        );
        return false;
    }
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        let e = std::io::Error::last_os_error();
        tracing::warn!(stage, "memory not locked ({e})");
        return false;
    }
    prefault_stack();
    true
}

/// Touches 256 KiB of stack now, so that the loop's deepest call finds its pages present.
#[inline(never)]
fn prefault_stack() {
    let mut stack = [0u8; 256 * 1024];
    for i in (0..stack.len()).step_by(4096) {
        // SAFETY: a volatile write inside the array, so the compiler keeps every touch.
        unsafe { std::ptr::write_volatile(stack.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&stack);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_other_threads_are_listed_without_the_caller() {
        let (ready, wait) = std::sync::mpsc::channel();
        let (done, finish) = std::sync::mpsc::channel::<()>();
        let helper = std::thread::spawn(move || {
            // SAFETY: gettid takes no arguments.
            ready.send(unsafe { libc::gettid() }).unwrap();
            let _ = finish.recv();
        });
        let helper_tid = wait.recv().unwrap();
        let others = other_threads();
        // SAFETY: gettid takes no arguments.
        let me = unsafe { libc::gettid() };
        assert!(
            others.contains(&helper_tid),
            "{others:?} lacks {helper_tid}"
        );
        assert!(!others.contains(&me));
        done.send(()).unwrap();
        helper.join().unwrap();
    }

    #[test]
    fn a_stage_with_real_time_off_is_prepared_normal_and_enters_nothing() {
        let off = RealtimeConfig {
            enabled: false,
            ..RealtimeConfig::default()
        };
        let prepared = prepare("test", 20, &off);
        assert_eq!(prepared.enter(), Scheduled::NORMAL);
    }

    #[test]
    fn the_environment_overrides_the_configuration_either_way() {
        assert!(wanted(None, true));
        assert!(!wanted(None, false));
        assert!(wanted(Some("1"), false));
        assert!(!wanted(Some("0"), true));
        assert!(
            wanted(Some("yes"), true),
            "anything else: the configuration"
        );
        assert!(!wanted(Some(""), false));
    }
}
