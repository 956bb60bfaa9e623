//! The summary `strace -c` writes (calls and errors per system call), and per sample.
//!
//! The table's columns are right-aligned under their headings and `errors` is blank when
//! there were none, so the numbers are read by the column their heading ends at, not by
//! position in the line.

use std::collections::BTreeMap;

use serde::Serialize;

/// Calls and failed calls of one system call.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Calls {
    /// How many times it was called.
    pub calls: u64,
    /// How many of those returned an error (EAGAIN, ETIMEDOUT, ...).
    pub errors: u64,
}

/// One `strace -c` summary.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SyscallCounts {
    /// Per system call name.
    pub by_name: BTreeMap<String, Calls>,
    /// The `total` line.
    pub total: Calls,
}

/// Why a summary could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StraceError {
    /// No heading line with `calls` and `syscall`.
    #[error("no strace -c heading (\"calls ... syscall\") in the output")]
    NoHeading,
    /// A row whose calls column is not a number.
    #[error("strace -c row {row:?}: the calls column is not a number")]
    BadRow {
        /// The row.
        row: String,
    },
}

/// The token of `line` that ends exactly at byte `end` (right-aligned under a heading).
fn column_at(line: &str, end: usize) -> Option<&str> {
    let head = line.get(..end)?;
    if line[end..]
        .chars()
        .next()
        .is_some_and(|c| !c.is_whitespace())
    {
        return None;
    }
    let token = head.rsplit(' ').next()?;
    (!token.is_empty()).then_some(token)
}

/// Parses the text of `strace -c -o FILE` (or its stderr). Lines before the heading
/// (attach and detach notices) are ignored.
pub fn parse(text: &str) -> Result<SyscallCounts, StraceError> {
    let mut lines = text.lines();
    let heading = lines
        .by_ref()
        .find(|l| l.contains("calls") && l.contains("syscall"))
        .ok_or(StraceError::NoHeading)?;
    let end_of = |word: &str| heading.find(word).map(|i| i + word.len());
    let calls_end = end_of(" calls").ok_or(StraceError::NoHeading)?;
    let errors_end = end_of(" errors");
    let mut counts = SyscallCounts::default();
    for line in lines {
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('-') {
            continue;
        }
        let Some(name) = trimmed.split_whitespace().last() else {
            continue;
        };
        let calls = column_at(line, calls_end)
            .and_then(|t| t.parse::<u64>().ok())
            .ok_or_else(|| StraceError::BadRow { row: line.into() })?;
        let errors = errors_end
            .and_then(|e| column_at(line, e))
            .and_then(|t| t.parse::<u64>().ok())
            .unwrap_or(0);
        let c = Calls { calls, errors };
        if name == "total" {
            counts.total = c;
        } else {
            counts.by_name.insert(name.to_owned(), c);
        }
    }
    if counts.total.calls == 0 && !counts.by_name.is_empty() {
        // An strace that printed no total line: sum the rows.
        counts.total = counts
            .by_name
            .values()
            .fold(Calls::default(), |a, c| Calls {
                calls: a.calls + c.calls,
                errors: a.errors + c.errors,
            });
    }
    Ok(counts)
}

/// System calls per sample: the total and each call, most frequent first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerSample {
    /// Samples through the stage in the traced window.
    pub samples: u64,
    /// All calls / samples.
    pub total: f64,
    /// Failed calls / samples.
    pub errors: f64,
    /// `(name, calls per sample, errors per sample)`, most calls first.
    pub by_name: Vec<(String, f64, f64)>,
}

impl SyscallCounts {
    /// Divides by `samples` (`None` when there were none).
    pub fn per_sample(&self, samples: u64) -> Option<PerSample> {
        if samples == 0 {
            return None;
        }
        let n = samples as f64;
        let mut by_name: Vec<(String, f64, f64)> = self
            .by_name
            .iter()
            .map(|(k, c)| (k.clone(), c.calls as f64 / n, c.errors as f64 / n))
            .collect();
        by_name.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        Some(PerSample {
            samples,
            total: self.total.calls as f64 / n,
            errors: self.total.errors as f64 / n,
            by_name,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // strace 6.1 on this machine (`strace -c -f -o FILE ls /`), cut.
    const STRACE_6_1: &str = "\
% time     seconds  usecs/call     calls    errors syscall
------ ----------- ----------- --------- --------- ----------------
  0.00    0.000000           0         7           read
  0.00    0.000000           0         2         2 ioctl
  0.00    0.000000           0        34        13 openat
 61.20    0.004100          12       341       300 recvfrom
------ ----------- ----------- --------- --------- ----------------
100.00    0.006700           1       384       315 total
";

    #[test]
    fn calls_and_errors_are_read_by_column() {
        let c = parse(STRACE_6_1).unwrap();
        assert_eq!(
            c.by_name["read"],
            Calls {
                calls: 7,
                errors: 0
            }
        );
        assert_eq!(
            c.by_name["ioctl"],
            Calls {
                calls: 2,
                errors: 2
            }
        );
        assert_eq!(
            c.by_name["recvfrom"],
            Calls {
                calls: 341,
                errors: 300
            }
        );
        assert_eq!(
            c.total,
            Calls {
                calls: 384,
                errors: 315
            }
        );
        assert_eq!(c.by_name.len(), 4);
    }

    #[test]
    fn an_older_total_line_without_usecs_per_call_reads_the_same() {
        let text = "\
strace: Process 4242 attached with 3 threads
strace: Process 4242 detached
% time     seconds  usecs/call     calls    errors syscall
------ ----------- ----------- --------- --------- ----------------
100.00    0.000100           2        50        12 epoll_wait
------ ----------- ----------- --------- --------- ----------------
100.00    0.000100                    50        12 total
";
        let c = parse(text).unwrap();
        assert_eq!(
            c.total,
            Calls {
                calls: 50,
                errors: 12
            }
        );
        assert_eq!(
            c.by_name["epoll_wait"],
            Calls {
                calls: 50,
                errors: 12
            }
        );
    }

    #[test]
    fn no_heading_and_garbled_rows_are_errors() {
        assert_eq!(
            parse("strace: attach: ptrace(PTRACE_SEIZE, 1): Operation not permitted\n"),
            Err(StraceError::NoHeading)
        );
        let garbled = "\
% time     seconds  usecs/call     calls    errors syscall
------ ----------- ----------- --------- --------- ----------------
  0.00    0.000000           0       abc           read
";
        assert!(matches!(parse(garbled), Err(StraceError::BadRow { .. })));
    }

    #[test]
    fn per_sample_divides_and_sorts_most_frequent_first() {
        let c = parse(STRACE_6_1).unwrap();
        let p = c.per_sample(10).unwrap();
        assert_eq!(p.samples, 10);
        assert!((p.total - 38.4).abs() < 1e-9);
        assert!((p.errors - 31.5).abs() < 1e-9);
        assert_eq!(p.by_name[0].0, "recvfrom");
        assert!((p.by_name[0].1 - 34.1).abs() < 1e-9);
        assert!((p.by_name[0].2 - 30.0).abs() < 1e-9);
        assert_eq!(p.by_name[1].0, "openat");
        assert!(c.per_sample(0).is_none());
    }
}
