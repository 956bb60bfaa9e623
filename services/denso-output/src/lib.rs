//! Robot output: commands to a DENSO controller over b-CAP (variable or slave mode) or a null sink
#![deny(missing_docs)]

pub mod batch;
pub mod link;
pub mod process;
pub mod stage;
pub mod vet;
