//! A run's recording as its segments: a restarted recorder continues in `recording-001.mcap`,
//! `recording-002.mcap`, ... beside `recording.mcap`. Here are the segments' names
//! ([`segment_path`], [`segment_number`], [`next_segment`], [`recording_file_name`]) and
//! the readers' view: a run folder or files, read in segment order as one recording.

use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use dynreg_messages::service::Instance;

use crate::read::ReadError;
use crate::writer::ClockAnchor;

/// The base name of a run's recording (`dynreg up` writes `<run folder>/recording.mcap`).
pub const RECORDING_BASE: &str = "recording.mcap";

/// The files to read, in order: a folder stands for its segments of `recording.mcap` in
/// segment order (other files, a recovered copy `recording.recovered.mcap` included, are
/// left out); a file stands for itself. A folder without a segment is an error.
pub fn recording_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, ReadError> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            files.extend(folder_segments(input)?);
        } else {
            files.push(input.clone());
        }
    }
    Ok(files)
}

fn folder_segments(dir: &Path) -> Result<Vec<PathBuf>, ReadError> {
    let io = |source| ReadError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let name = entry.file_name();
        if let Some(n) = name
            .to_str()
            .and_then(|name| segment_number(RECORDING_BASE, name))
        {
            found.push((n, entry.path()));
        }
    }
    if found.is_empty() {
        return Err(ReadError::NoSegments {
            path: dir.to_owned(),
        });
    }
    found.sort();
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

/// How the inputs are named in a report: the paths as given, joined by spaces.
pub fn describe(inputs: &[PathBuf]) -> String {
    let names: Vec<String> = inputs.iter().map(|p| p.display().to_string()).collect();
    names.join(" ")
}

/// The highest segment number: `recording-999.mcap`.
pub const MAX_SEGMENT: u32 = 999;

/// The path of segment `n` of the recording `base`: `n` = 0 is `base` itself
/// (`recording.mcap`), then `recording-001.mcap`, `recording-002.mcap`, ... (three digits, so
/// the names sort in segment order up to [`MAX_SEGMENT`]).
pub fn segment_path(base: &Path, n: u32) -> PathBuf {
    if n == 0 {
        return base.to_owned();
    }
    let stem = base.file_stem().unwrap_or_default().to_string_lossy();
    let name = match base.extension() {
        Some(ext) => format!("{stem}-{n:03}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{n:03}"),
    };
    base.with_file_name(name)
}

/// The segment number of the file called `name` if it is a segment of a recording whose
/// base name is `base_name` (`recording.mcap` → 0, `recording-007.mcap` → 7).
pub fn segment_number(base_name: &str, name: &str) -> Option<u32> {
    if name == base_name {
        return Some(0);
    }
    let (stem, ext) = match base_name.rsplit_once('.') {
        Some((stem, ext)) => (stem, Some(ext)),
        None => (base_name, None),
    };
    let rest = name.strip_prefix(stem)?.strip_prefix('-')?;
    let digits = match ext {
        Some(ext) => rest.strip_suffix(ext)?.strip_suffix('.')?,
        None => rest,
    };
    if digits.len() < 3 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok().filter(|n| *n >= 1 && *n <= MAX_SEGMENT)
}

/// The segment to write next for `base`: one past the highest existing segment (the first
/// free name on a normal run), so a later segment never sorts before an earlier one even if
/// an operator removed `recording.mcap`.
pub fn next_segment(base: &Path) -> Result<u32, std::io::Error> {
    let dir = match base.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(d) => d,
        None => Path::new("."),
    };
    let Some(base_name) = base.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Ok(0);
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut next = 0;
    for entry in entries {
        let entry = entry?;
        let name = entry.file_name();
        let Ok(name) = std::str::from_utf8(name.as_bytes()) else {
            continue;
        };
        if let Some(n) = segment_number(&base_name, name) {
            next = next.max(n + 1);
        }
    }
    Ok(next)
}

/// A file name for a recording started at `anchor`: `<instance>-YYYYMMDDTHHMMSSZ.mcap`.
pub fn recording_file_name(instance: &Instance, anchor: &ClockAnchor) -> String {
    format!(
        "{}-{}.mcap",
        instance.as_str(),
        dynreg_bb::Utc::from_unix_ns(anchor.realtime_unix_ns).basic()
    )
}
