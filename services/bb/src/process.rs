//! This process's identity, as a request to another process carries it (the server logs
//! and records who asked).

/// A process's pid and uid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// The process id.
    pub pid: u32,
    /// The real user id.
    pub uid: u32,
}

impl Identity {
    /// This process's.
    pub fn this_process() -> Self {
        Self {
            pid: std::process::id(),
            // SAFETY: getuid has no preconditions and cannot fail.
            uid: unsafe { libc::getuid() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_this_pid_and_the_owner_of_its_proc_entry() {
        use std::os::unix::fs::MetadataExt;
        let me = Identity::this_process();
        assert_eq!(me.pid, std::process::id());
        let proc_entry = std::fs::metadata(format!("/proc/{}", me.pid)).unwrap();
        assert_eq!(me.uid, proc_entry.uid());
    }
}
