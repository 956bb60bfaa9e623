//! Analysis of recordings: reading them back ([`read`]), the lag report ([`lag`]), the
//! series `dynreg plot` draws ([`tracking`]) and the joint stream the replay source plays
//! ([`replay`]), and the host's own wake-up lateness to compare them with ([`host`]).
//!
//! Everything works from the recording alone, complete or cut off at the tail by a killed
//! recorder. The format is described in `docs/recording.md` and written by
//! `dynreg_recorder::writer`.
#![deny(missing_docs)]

pub mod host;
pub mod lag;
pub mod read;
pub mod replay;
pub mod segments;
pub mod synthetic;
pub mod tracking;

pub use lag::{LagError, LagOptions, LagReport, analyze_file, analyze_files};
pub use read::{Entry, ReadError, Recording, RecordingReader, Stamped, Tail};
