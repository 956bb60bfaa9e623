//! Waiting for a stage's exit without polling: a pidfd per child (Linux ≥ 5.3) becomes
//! readable when the process ends, so the supervisor sleeps in one `ppoll` until the first
//! of its children exits or its own deadline comes, instead of noticing a death on its next
//! 20 ms tick.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::Duration;

/// A process file descriptor for one child.
#[derive(Debug)]
pub struct PidFd(OwnedFd);

impl PidFd {
    /// Opens a pidfd for `pid` (a child of this process, not yet reaped: its pid cannot have
    /// been reused).
    pub fn open(pid: u32) -> io::Result<PidFd> {
        let pid = libc::pid_t::try_from(pid)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "pid out of range"))?;
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        let fd = i32::try_from(fd).map_err(|_| io::Error::other("pidfd out of range"))?;
        // SAFETY: the descriptor was just returned to us and nothing else owns it.
        Ok(PidFd(unsafe { OwnedFd::from_raw_fd(fd) }))
    }
}

/// Sleeps until one of `children` has exited or `timeout` has passed; returns whether an
/// exit woke it. A signal ends the wait early (the caller re-checks its flags), reported as
/// no exit.
pub fn wait_any_exit<'a>(
    children: impl IntoIterator<Item = &'a PidFd>,
    timeout: Duration,
) -> io::Result<bool> {
    let mut fds: Vec<libc::pollfd> = children
        .into_iter()
        .map(|p| libc::pollfd {
            fd: p.0.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ts = libc::timespec {
        tv_sec: libc::time_t::try_from(timeout.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    // SAFETY: `fds` is a valid array of `fds.len()` pollfds, `ts` a valid timespec, and a
    // null signal mask keeps the current one.
    let n = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if n < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(e)
        };
    }
    Ok(n > 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;
    use std::time::Instant;

    #[test]
    fn an_exit_ends_the_wait_before_the_timeout() {
        let mut child = Command::new("sleep").arg("0.05").spawn().unwrap();
        let fd = PidFd::open(child.id()).unwrap();
        let t0 = Instant::now();
        assert!(wait_any_exit([&fd], Duration::from_secs(30)).unwrap());
        assert!(t0.elapsed() < Duration::from_secs(30));
        assert!(child.try_wait().unwrap().is_some(), "readable means exited");
    }

    #[test]
    fn without_an_exit_the_wait_lasts_its_timeout() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let fd = PidFd::open(child.id()).unwrap();
        let t0 = Instant::now();
        assert!(!wait_any_exit([&fd], Duration::from_millis(30)).unwrap());
        assert!(t0.elapsed() >= Duration::from_millis(30));
        assert!(child.try_wait().unwrap().is_none());
        child.kill().unwrap();
        child.wait().unwrap();
    }

    #[test]
    fn with_no_children_it_is_a_plain_sleep() {
        let t0 = Instant::now();
        assert!(!wait_any_exit([], Duration::from_millis(10)).unwrap());
        assert!(t0.elapsed() >= Duration::from_millis(10));
    }
}
