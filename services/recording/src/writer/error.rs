//! Why recording failed, and which failures are the storage's (exit 7: a restart cannot
//! cure them).

use std::path::{Path, PathBuf};

use crate::segments::MAX_SEGMENT;

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file exists and overwriting was not asked for.
    #[error("{path}: already exists (refusing to overwrite a recording)")]
    Exists {
        /// The path.
        path: PathBuf,
    },
    /// The file (or its folder) could not be created.
    #[error("{path}: cannot create: {source}")]
    Create {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP writer failed (usually an I/O error: disk full, file removed).
    #[error("{path}: cannot write: {}", describe_mcap(.source))]
    Write {
        /// The path.
        path: PathBuf,
        /// Why.
        source: mcap::McapError,
    },
    /// A payload could not be encoded as JSON (cannot happen for the wire types).
    #[error("{topic}: cannot encode message: {source}")]
    Encode {
        /// The channel.
        topic: String,
        /// Why.
        source: serde_json::Error,
    },
    /// The options are unusable.
    #[error("invalid recorder options: {0}")]
    Options(String),
    /// Every segment name of a base path is taken.
    #[error("{base}: all {MAX_SEGMENT} segment names are taken")]
    SegmentsExhausted {
        /// The base path (`recording.mcap`).
        base: PathBuf,
    },
    /// The data could not be synced to the disk.
    #[error("{path}: cannot sync to disk: {source}")]
    Sync {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl RecordError {
    /// True when the storage itself failed: the folder cannot be created or written, the
    /// disk is full or gone. Restarting the recorder cannot cure that; an operator must.
    pub fn is_storage(&self) -> bool {
        match self {
            RecordError::Create { .. }
            | RecordError::Sync { .. }
            | RecordError::SegmentsExhausted { .. } => true,
            RecordError::Write { source, .. } => matches!(source, mcap::McapError::Io(_)),
            RecordError::Exists { .. } | RecordError::Encode { .. } | RecordError::Options(_) => {
                false
            }
        }
    }
}

impl RecordError {
    /// The error with the file's name instead of its whole path, the cause first kept: for
    /// a heartbeat's 64-byte `detail` (the log line has the full path).
    pub fn brief(&self) -> String {
        let name = |p: &Path| {
            p.file_name().map_or_else(
                || p.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        };
        match self {
            RecordError::Exists { path } => format!("{}: already exists", name(path)),
            RecordError::Create { path, source } => {
                format!("{}: cannot create: {source}", name(path))
            }
            RecordError::Write { path, source } => {
                format!("{}: cannot write: {}", name(path), describe_mcap(source))
            }
            RecordError::Sync { path, source } => {
                format!("{}: cannot sync: {source}", name(path))
            }
            RecordError::SegmentsExhausted { base } => {
                format!("{}: all segment names taken", name(base))
            }
            other => other.to_string(),
        }
    }
}

/// The MCAP error with its I/O cause, which the MCAP error's own message leaves out.
fn describe_mcap(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io.to_string(),
        other => other.to_string(),
    }
}
