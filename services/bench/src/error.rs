//! Why a benchmark run failed: one line naming what and where.

use std::path::PathBuf;

/// A failure of the runner.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A program could not be started.
    #[error("cannot start {program}: {source}")]
    Spawn {
        /// The program.
        program: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A program is missing from the binary folder.
    #[error(
        "{0} not found (build first: cargo build --release -p dynreg-bench and the stages, or pass --bin-dir)"
    )]
    Missing(PathBuf),
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A step of the run did not happen in time or failed; the text says which and where
    /// its log is.
    #[error("{0}")]
    Step(String),
    /// A baseline process failed.
    #[error("baseline: {0}")]
    Udp(#[from] crate::udp::UdpError),
    /// A recording could not be read.
    #[error("recording: {0}")]
    Recording(#[from] dynreg_recording::read::ReadError),
    /// The report could not be written.
    #[error("report: {0}")]
    Json(#[from] serde_json::Error),
    /// The plot could not be drawn.
    #[error("plot {path}: {message}")]
    Plot {
        /// The PNG.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
}

/// `map_err` helper for I/O on `path`.
pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> BenchError {
    let path = path.into();
    move |source| BenchError::Io { path, source }
}
