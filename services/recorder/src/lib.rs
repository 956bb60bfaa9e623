//! The recorder's logic, apart from its command line (`main.rs`):
//!
//! - [`process`]: the process: the file created, the drain timer, the finish;
//! - [`inputs`]: a subscriber per recorded topic and [`inputs::Inputs::drain_all`], which
//!   moves everything buffered into the file;
//! - [`stop`]: how the recorder finishes after a stop request: only after the stages it
//!   records have exited (bounded), so when the whole set stops at once (the supervisor
//!   died) their last words, the gate's and the output's final holds, are in the file;
//! - [`calibration`]: the calibration files in use, for the recording's metadata;
//! - [`frames`]: the cell's frames for Foxglove, recorded beside their payloads.
#![deny(missing_docs)]

pub mod calibration;
pub mod frames;
pub mod inputs;
pub mod process;
pub mod stop;
