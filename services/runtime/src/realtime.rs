//! Real-time scheduling for the pipeline stages, when the system allows it.
//!
//! On a shared two-core machine a normally scheduled stage can wait several milliseconds for
//! a core, which is longer than the gate's hold time. `SCHED_FIFO` lets a stage that wakes
//! (a sample arrived, a stale-input tick) run at once. Every stage sleeps between samples, so
//! a real-time stage never starves the machine. Refusal (no privilege, a container without
//! `CAP_SYS_NICE`) is not an error: the stage runs normally and says so.

/// Asks for `SCHED_FIFO` at `priority` (1..=99) for the whole process when
/// `DYNREG_REALTIME=1` is set (off by default: see docs/ARCHITECTURE.md, "Scheduling").
/// Returns whether it was granted. Under `dynreg up` the plan's priority, passed in
/// `DYNREG_RT_PRIORITY`, replaces `priority` (the process runner passes
/// `ProcessKind::realtime_priority`, the same number, for a process started by hand).
pub fn request(stage: &str, priority: i32) -> bool {
    let priority = std::env::var("DYNREG_RT_PRIORITY")
        .ok()
        .and_then(|v| v.trim().parse::<i32>().ok())
        .unwrap_or(priority);
    if !std::env::var("DYNREG_REALTIME").is_ok_and(|v| v == "1") {
        tracing::debug!(
            stage,
            "normal scheduling (set DYNREG_REALTIME=1 to ask for SCHED_FIFO)"
        );
        return false;
    }
    let param = libc::sched_param {
        sched_priority: priority.clamp(1, 99),
    };
    // SAFETY: plain syscall on this process (pid 0) with a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        tracing::info!(stage, priority, "running with SCHED_FIFO");
        true
    } else {
        let e = std::io::Error::last_os_error();
        tracing::warn!(
            stage,
            "real-time scheduling refused ({e}); running with normal priority"
        );
        false
    }
}
