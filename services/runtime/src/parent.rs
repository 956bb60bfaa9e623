//! A supervised stage does not outlive its supervisor.
//!
//! `dynreg up` starts every stage with [`SUPERVISOR_PID_ENV`] set to its own pid. A stage
//! that finds it asks Linux for SIGTERM when its parent dies (`PR_SET_PDEATHSIG`), then
//! checks that its parent is still that pid: a supervisor that died between the fork and
//! the `prctl` would otherwise go unnoticed (the stage would have been re-parented already).
//! SIGTERM is the ordinary clean stop ([`crate::signals`]): the gate and the output command
//! a hold on the way out, the recorder finishes its file.
//!
//! Only when the variable is set: a stage started by hand from a shell, or by a tool that
//! spawns from short-lived threads (Linux sends the signal when the *thread* that forked
//! dies, not the process), keeps today's behaviour. The supervisor spawns from its main
//! thread, which lives as long as the supervisor.

/// The environment variable naming the supervisor's pid.
pub const SUPERVISOR_PID_ENV: &str = "DYNREG_SUPERVISOR_PID";

/// Why a stage cannot run under the supervisor it was started by.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParentError {
    /// The variable is not a pid.
    #[error("{SUPERVISOR_PID_ENV}={0:?} is not a process id")]
    NotAPid(String),
    /// The supervisor died before the stage could tie itself to it.
    #[error("the supervisor {expected} is gone (the parent is now {actual}); not running")]
    Gone {
        /// The supervisor's pid, from the variable.
        expected: u32,
        /// The parent now.
        actual: u32,
    },
    /// `prctl(PR_SET_PDEATHSIG)` failed.
    #[error("cannot ask for a signal on the supervisor's death: {0}")]
    Prctl(String),
}

/// Ties this process to the supervisor named by [`SUPERVISOR_PID_ENV`], if any: returns the
/// supervisor's pid, `None` when not supervised.
pub fn exit_with_supervisor() -> Result<Option<u32>, ParentError> {
    let Some(value) = std::env::var_os(SUPERVISOR_PID_ENV) else {
        return Ok(None);
    };
    let text = value.to_string_lossy().into_owned();
    let pid: u32 = text
        .trim()
        .parse()
        .ok()
        .filter(|p| *p > 1)
        .ok_or(ParentError::NotAPid(text))?;
    exit_with(pid)?;
    Ok(Some(pid))
}

/// True once the supervisor `expected` is no longer this process's parent, or is exiting (it
/// died: the whole set is stopping at once, not in the supervisor's order).
///
/// The parent alone does not tell: Linux sends the death signal when the *thread* that
/// forked exits, and while a killed supervisor's other threads are still exiting its
/// children are handed to one of them, so `getppid()` still names the supervisor for a
/// moment. Its main thread is a zombie then, which [`process_running`] sees.
pub fn supervisor_gone(expected: u32) -> bool {
    // SAFETY: getppid(2) cannot fail.
    (unsafe { libc::getppid() }) as u32 != expected || !process_running(expected)
}

/// True while process `pid` exists and its main thread has not exited: a zombie (exited,
/// not yet reaped, or whose other threads are still exiting) has said its last word and
/// counts as gone. A process of another user counts as running.
pub fn process_running(pid: u32) -> bool {
    let Ok(pid_t) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if pid_t <= 0 {
        return false;
    }
    // SAFETY: kill(2) with signal 0 sends nothing; it only checks that the process exists.
    if unsafe { libc::kill(pid_t, 0) } != 0 {
        // ESRCH: gone. EPERM: it exists, another user's.
        return std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name (which may hold spaces).
        Ok(stat) => !matches!(
            stat.rsplit_once(')')
                .and_then(|(_, rest)| rest.trim_start().chars().next()),
            Some('Z' | 'X')
        ),
        Err(_) => false,
    }
}

/// Asks for SIGTERM when the parent dies, then checks that the parent is `expected`.
pub fn exit_with(expected: u32) -> Result<(), ParentError> {
    // SAFETY: prctl(2) with PR_SET_PDEATHSIG and a valid signal number; no pointers.
    let rc = unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        )
    };
    if rc != 0 {
        return Err(ParentError::Prctl(
            std::io::Error::last_os_error().to_string(),
        ));
    }
    // SAFETY: getppid(2) cannot fail.
    let actual = unsafe { libc::getppid() } as u32;
    if actual != expected {
        return Err(ParentError::Gone { expected, actual });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_runs_until_it_exits_and_a_zombie_is_gone() {
        assert!(process_running(std::process::id()));
        let mut child = std::process::Command::new("sh")
            .args(["-c", "exit 0"])
            .spawn()
            .unwrap();
        let pid = child.id();
        // Not reaped yet: a zombie once it exited, and that counts as gone.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while process_running(pid) {
            assert!(std::time::Instant::now() < deadline, "sh never exited");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(supervisor_gone(pid));
        child.wait().unwrap();
        assert!(!process_running(pid));
        assert!(!process_running(0) && !process_running(u32::MAX));
    }

    #[test]
    fn a_parent_that_is_not_ours_is_refused() {
        // SAFETY: getppid(2) cannot fail.
        let parent = unsafe { libc::getppid() } as u32;
        assert_eq!(exit_with(parent), Ok(()));
        assert!(!supervisor_gone(parent));
        assert!(supervisor_gone(parent + 1));
        assert_eq!(
            exit_with(parent + 1),
            Err(ParentError::Gone {
                expected: parent + 1,
                actual: parent
            })
        );
        // Undo the death signal for the rest of this test process.
        // SAFETY: as in exit_with, with signal 0 (none).
        unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, 0 as libc::c_ulong, 0, 0, 0) };
    }
}
