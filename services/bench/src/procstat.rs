//! CPU time of a process from `/proc/PID/stat`: user + system time of all its threads, in
//! clock ticks, and the share of one core it used over a window.

use serde::Serialize;

/// User and system CPU time of a process, in clock ticks (`sysconf(_SC_CLK_TCK)`, 100 on
/// Linux: 10 ms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CpuTicks {
    /// `utime`, field 14.
    pub user: u64,
    /// `stime`, field 15.
    pub system: u64,
}

impl CpuTicks {
    /// User + system.
    pub fn total(&self) -> u64 {
        self.user + self.system
    }

    /// What was used from `earlier` to `self` (0 if the counters went backwards: another
    /// process took the pid).
    pub fn since(&self, earlier: &CpuTicks) -> CpuTicks {
        CpuTicks {
            user: self.user.saturating_sub(earlier.user),
            system: self.system.saturating_sub(earlier.system),
        }
    }
}

/// Why a stat line could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StatError {
    /// No `(comm)` in the line.
    #[error("no \"(comm)\" in the stat line")]
    NoComm,
    /// Fewer fields than `stime` needs.
    #[error("the stat line has {0} fields after the command name, stime needs 13")]
    TooShort(usize),
    /// `utime` or `stime` is not a number.
    #[error("field {field} is not a number: {value:?}")]
    NotANumber {
        /// 1-based field number (proc(5)).
        field: usize,
        /// What was there.
        value: String,
    },
}

/// Parses the text of `/proc/PID/stat`. The command name (field 2) is in parentheses and may
/// itself hold spaces and parentheses, so the fields are counted after the *last* `)`.
pub fn parse_stat(line: &str) -> Result<CpuTicks, StatError> {
    let close = line.rfind(')').ok_or(StatError::NoComm)?;
    let rest: Vec<&str> = line[close + 1..].split_whitespace().collect();
    // rest[0] is field 3 (state): field n is rest[n - 3].
    if rest.len() < 13 {
        return Err(StatError::TooShort(rest.len()));
    }
    let field = |n: usize| {
        rest[n - 3]
            .parse::<u64>()
            .map_err(|_| StatError::NotANumber {
                field: n,
                value: rest[n - 3].to_owned(),
            })
    };
    Ok(CpuTicks {
        user: field(14)?,
        system: field(15)?,
    })
}

/// Reads `/proc/PID/stat` (`None` when the process is gone or the line is unreadable).
pub fn read(pid: u32) -> Option<CpuTicks> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat(&text).ok()
}

/// Context switches in one `/proc/PID/task/TID/status`: `voluntary_ctxt_switches` (it slept:
/// one per wake-up) plus `nonvoluntary_ctxt_switches` (it was preempted). `None` without both.
pub fn parse_switches(status: &str) -> Option<u64> {
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name)?.trim().parse::<u64>().ok())
    };
    Some(field("voluntary_ctxt_switches:")? + field("nonvoluntary_ctxt_switches:")?)
}

/// Context switches of every thread of process `pid` so far (`None` when it is gone): a
/// stage woken once per sample and never preempted makes one per sample. A thread that ends
/// between the listing and its read is left out (its switches are gone with it).
pub fn read_switches(pid: u32) -> Option<u64> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    let mut total = 0;
    for task in tasks.flatten() {
        let Ok(text) = std::fs::read_to_string(task.path().join("status")) else {
            continue;
        };
        total += parse_switches(&text)?;
    }
    Some(total)
}

/// Clock ticks per second.
pub fn ticks_per_second() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as u64 } else { 100 }
}

/// `ticks` used over `window_ns` as a percentage of one core.
pub fn percent_of_core(ticks: u64, ticks_per_second: u64, window_ns: u64) -> f64 {
    if window_ns == 0 || ticks_per_second == 0 {
        return 0.0;
    }
    let cpu_s = ticks as f64 / ticks_per_second as f64;
    100.0 * cpu_s / (window_ns as f64 / 1e9)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utime_and_stime_are_fields_14_and_15() {
        let line = "20913 (cat) R 20904 20904 13990 0 -1 4194304 101 0 0 0 7 3 0 0 20 0 1 0 \
                    1129315 3133440 410 18446744073709551615 0 0 0 0 0 0 0 0 0 0 17 1 0 0 0 0 0";
        assert_eq!(parse_stat(line), Ok(CpuTicks { user: 7, system: 3 }));
    }

    #[test]
    fn a_command_name_with_spaces_and_parentheses_does_not_shift_the_fields() {
        let line = "42 (dynreg (a) b) S 1 42 42 0 -1 4194304 5 0 0 0 1234 567 0 0 20 0 3 0 9 1 1 1";
        assert_eq!(
            parse_stat(line),
            Ok(CpuTicks {
                user: 1234,
                system: 567
            })
        );
    }

    #[test]
    fn truncated_or_garbled_lines_are_errors() {
        assert_eq!(parse_stat("42 cat R 1 2"), Err(StatError::NoComm));
        assert_eq!(parse_stat("42 (cat) R 1 2 3"), Err(StatError::TooShort(4)));
        assert_eq!(
            parse_stat("42 (cat) R 1 2 3 4 5 6 7 8 9 10 x 3"),
            Err(StatError::NotANumber {
                field: 14,
                value: "x".into()
            })
        );
    }

    #[test]
    fn switches_are_voluntary_plus_preempted_and_need_both_lines() {
        let status = "Name:\tdynreg-safety\nState:\tS (sleeping)\n\
                      voluntary_ctxt_switches:\t5003\nnonvoluntary_ctxt_switches:\t12\n";
        assert_eq!(parse_switches(status), Some(5015));
        assert_eq!(parse_switches("voluntary_ctxt_switches:\t5003\n"), None);
        assert_eq!(
            parse_switches("voluntary_ctxt_switches: x\nnonvoluntary_ctxt_switches: 1"),
            None
        );
        // This very process has a status with both lines.
        assert!(read_switches(std::process::id()).is_some());
        assert_eq!(read_switches(u32::MAX), None);
    }

    #[test]
    fn share_of_a_core_over_a_window() {
        // 25 ticks of 10 ms in 10 s = 0.25 s / 10 s = 2.5 %.
        assert!((percent_of_core(25, 100, 10_000_000_000) - 2.5).abs() < 1e-9);
        assert_eq!(percent_of_core(5, 100, 0), 0.0);
        let a = CpuTicks {
            user: 10,
            system: 5,
        };
        let b = CpuTicks {
            user: 14,
            system: 6,
        };
        assert_eq!(b.since(&a).total(), 5);
        assert_eq!(a.since(&b).total(), 0);
    }
}
