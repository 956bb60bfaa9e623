//! The fault suite (`dynreg-faults`, `scripts/faults.sh`): the simulated set armed on a
//! moving profile, faults injected on a seeded schedule (kill and stop of every process, a
//! controller disconnect, a MicroScribe unplug and garbage burst), and one table computed
//! from the recordings, the controller's motion log and the injections. docs/faults.md
//! defines every column and invariant.
#![deny(missing_docs)]

pub mod driver;
pub mod read;
pub mod schedule;
pub mod set;
pub mod table;

pub use driver::{Options, Report, rejudge, run};
pub use schedule::{FaultKind, Process};
pub use table::{Inputs, Limits, Table, Violation, compute};
