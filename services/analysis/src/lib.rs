//! Analysis of recordings: the lag report ([`lag`]) and its per-window form ([`window`]), the series `dynreg plot` draws
//! ([`tracking`]), synthetic recordings to test them with ([`synthetic`]), and the host's own
//! wake-up lateness to compare them with ([`host`]; beside a measurement, [`witness`]) and the
//! deployment facts that decide it ([`host_check`]); the lag distribution they share
//! ([`dist`]).
//!
//! Everything works from the recording alone, complete or cut off at the tail by a killed
//! recorder. The format (writer, reader, segments) is `dynreg_recording`'s, described in
//! `docs/recording.md`.
#![deny(missing_docs)]

pub mod dist;
pub mod host;
pub mod host_check;
pub mod lag;
pub mod synthetic;
pub mod tracking;
pub mod window;
pub mod witness;

pub use lag::{LagError, LagOptions, LagReport, PeriodSource, analyze_file, analyze_files};
