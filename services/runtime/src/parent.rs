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

/// The supervisor's pid named by [`SUPERVISOR_PID_ENV`], without tying this process to it
/// (see [`exit_with_supervisor`]); `None` when unset or not a pid.
pub fn supervisor_pid() -> Option<u32> {
    std::env::var(SUPERVISOR_PID_ENV)
        .ok()?
        .trim()
        .parse()
        .ok()
        .filter(|p| *p > 1)
}

/// True once the supervisor `expected` is no longer this process's parent (it died: the
/// whole set is stopping at once, not in the supervisor's order).
pub fn supervisor_gone(expected: u32) -> bool {
    // SAFETY: getppid(2) cannot fail.
    (unsafe { libc::getppid() }) as u32 != expected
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
