//! The supervisor's event log: starts, exits, hangs, restarts and the stop, one stamped line
//! each, in the run folder's `events.log` and on stdout.

use std::fs;
use std::io::Write;

use dynreg_supervision::RunDir;

use crate::wall_clock::wall_stamp;

/// The run folder and its event log.
pub struct Run {
    pub dir: RunDir,
    events: fs::File,
}

impl Run {
    /// Opens (appends to) `events.log` of `dir`.
    pub fn open(dir: RunDir) -> std::io::Result<Run> {
        let events = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.events_log())?;
        Ok(Run { dir, events })
    }

    /// Logs one event.
    pub fn event(&mut self, line: &str) {
        let stamp = wall_stamp();
        let _ = writeln!(self.events, "{stamp} {line}");
        // Not println!: a closed terminal must not panic the supervisor.
        let _ = writeln!(std::io::stdout(), "{stamp} {line}");
    }
}
