//! The safety gate: the only process whose output may move the robot
#![deny(missing_docs)]

pub mod gate;
pub mod process;
