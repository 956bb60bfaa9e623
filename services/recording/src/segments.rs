//! A run's recording as its segments: a restarted recorder continues in `recording-001.mcap`,
//! `recording-002.mcap`, ... beside `recording.mcap` (the names are
//! [`crate::writer::segment_path`]'s). The readers take a run folder or files and
//! read the segments in order as one recording.

use std::path::{Path, PathBuf};

use crate::writer::segment_number;

use crate::read::ReadError;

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
