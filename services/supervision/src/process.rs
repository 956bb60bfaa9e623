//! Which processes of a run are alive, from the run folder's pid files and `/proc`.
//!
//! A pid file may outlive its process (a killed supervisor removes nothing) and a pid may
//! be reused, so a process counts as the run's only while it exists, is not a zombie
//! (exited, not yet reaped: its parent is gone) and runs the binary the file is named after.

use std::fs;
use std::path::{Path, PathBuf};

/// The supervisor's executable.
pub const SUPERVISOR_BINARY: &str = "dynreg";

/// What `/proc` says of a pid.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ProcessState {
    /// Running (or stopped by a signal: still there).
    Running,
    /// Exited, waiting to be reaped.
    Zombie,
    /// No such process.
    Gone,
    /// The pid now belongs to another program.
    Other {
        /// Its executable's file name.
        exe: String,
    },
}

impl ProcessState {
    /// True when the process still runs the expected program.
    pub fn alive(&self) -> bool {
        *self == ProcessState::Running
    }
}

/// The state of `pid`, expected to run the executable `binary` (a file name).
pub fn state(pid: u32, binary: &str) -> ProcessState {
    let proc_dir = PathBuf::from(format!("/proc/{pid}"));
    let Ok(stat) = fs::read_to_string(proc_dir.join("stat")) else {
        return ProcessState::Gone;
    };
    // `pid (comm) S ...`: comm may hold spaces and parentheses; the state follows the last ')'.
    let state = stat
        .rfind(')')
        .and_then(|i| stat[i + 1..].trim_start().chars().next());
    if matches!(state, Some('Z' | 'X')) {
        return ProcessState::Zombie;
    }
    // The executable, when readable (same user); a rebuilt binary reads "name (deleted)".
    if let Ok(exe) = fs::read_link(proc_dir.join("exe"))
        && let Some(name) = exe.file_name()
    {
        let name = name.to_string_lossy();
        let name = name.trim_end_matches(" (deleted)");
        if name != binary {
            return ProcessState::Other {
                exe: name.to_owned(),
            };
        }
    }
    ProcessState::Running
}

/// A process of the run, as its pid file names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunProcess {
    /// `supervisor` or the stage's name.
    pub name: String,
    /// The pid the file holds.
    pub pid: u32,
    /// Its state now.
    pub state: ProcessState,
    /// The pid file.
    pub file: PathBuf,
}

impl core::fmt::Display for RunProcess {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} (pid {})", self.name, self.pid)
    }
}

pub(crate) fn read_process(
    name: &str,
    binary: &str,
    file: &Path,
) -> Result<Option<RunProcess>, String> {
    let text = match fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("cannot read {}: {e}", file.display())),
    };
    let pid: u32 = text
        .trim()
        .parse()
        .map_err(|_| format!("{}: not a pid: {:?}", file.display(), text.trim()))?;
    Ok(Some(RunProcess {
        name: name.to_owned(),
        pid,
        state: state(pid, binary),
        file: file.to_owned(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn own_binary() -> String {
        std::env::current_exe()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn this_process_runs_and_a_pid_of_another_program_is_not_ours() {
        let me = std::process::id();
        assert_eq!(state(me, &own_binary()), ProcessState::Running);
        assert!(matches!(
            state(me, "dynreg-safety"),
            ProcessState::Other { .. }
        ));
        // Beyond the kernel's pid_max (at most 2^22).
        assert_eq!(state(u32::MAX - 1, "dynreg"), ProcessState::Gone);
    }
}
