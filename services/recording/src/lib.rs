//! The recording format, in one place: the MCAP writer ([`writer::McapWriter`]), the reader
//! ([`read`]), a run's segments ([`segments`]) and the joint stream the replay source plays
//! ([`replay`]).
//!
//! The recorder process writes with it, acquisition replays with it and analysis reads with
//! it, so none of them depends on another for the format. The format is described in
//! `docs/recording.md`.
#![deny(missing_docs)]

pub mod frames;
pub mod fuzz;
pub mod read;
pub mod replay;
pub mod segments;
pub mod writer;

pub use fuzz::fuzz_decode;
pub use read::{Entry, ReadError, Recording, RecordingReader, Stamped, Tail};
