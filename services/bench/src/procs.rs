//! Starting, waiting for and stopping the processes of a round. Only processes this runner
//! started are ever signalled, by their own pid.

use std::path::Path;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use crate::error::BenchError;

/// How often a wait with a deadline looks again.
const POLL: Duration = Duration::from_millis(20);

/// Starts `command`, naming `program` in the error.
pub fn spawn(command: &mut Command) -> Result<Child, BenchError> {
    command.spawn().map_err(|source| BenchError::Spawn {
        program: command.get_program().into(),
        source,
    })
}

/// Runs `command` to completion with its output captured.
pub fn output(command: &mut Command) -> Result<Output, BenchError> {
    command
        .stdin(Stdio::null())
        .output()
        .map_err(|source| BenchError::Spawn {
            program: command.get_program().into(),
            source,
        })
}

/// Waits until `child` exits or `limit` passes (`None`: still running).
pub fn wait_for(child: &mut Child, limit: Duration) -> Result<Option<ExitStatus>, BenchError> {
    let deadline = Instant::now() + limit;
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Ok(Some(status)),
            Ok(None) if Instant::now() >= deadline => return Ok(None),
            Ok(None) => std::thread::sleep(POLL),
            Err(e) => {
                return Err(BenchError::Step(format!(
                    "waiting for pid {}: {e}",
                    child.id()
                )));
            }
        }
    }
}

/// Kills and reaps `child` if it still runs (SIGKILL to its own pid).
pub fn kill(child: &mut Child) {
    if let Ok(None) = child.try_wait() {
        let _ = child.kill();
        let _ = child.wait();
    }
}

/// Sends `signal` to `pid` (a process of this run).
pub fn signal(pid: u32, signal: libc::c_int) -> bool {
    // SAFETY: kill(2) has no memory preconditions.
    unsafe { libc::kill(pid as libc::pid_t, signal) == 0 }
}

/// Waits until `condition` holds or `limit` passes; returns whether it held.
pub fn wait_until(limit: Duration, mut condition: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + limit;
    loop {
        if condition() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(POLL);
    }
}

/// The pid a pid file names (`None`: no file or no number).
pub fn read_pid(path: &Path) -> Option<u32> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// The last non-empty line of an output (where a tool says what went wrong), for an error.
pub fn last_line(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes)
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_owned()
}
