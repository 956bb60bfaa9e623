//! The benchmark of issue 11: the pipeline (`dynreg up --output null`) against a baseline of
//! the same shape written with blocking UDP on loopback (4 processes, 3 hops, the pipeline's
//! payload sizes, the same rate), interleaved in one run so that their ratios compare;
//! then system calls per sample per stage (strace), a rate sweep and restart-to-first-sample
//! per stage, and a tracking round (variable mode against the simulated controller: the drill
//! tip against the truth under the same load). `scripts/bench.sh` runs it; the README's
//! Benchmarks section shows its table.
//!
//! End-to-end lag is measured the same way on both sides: the sink's arrival stamp minus the
//! source's `CLOCK_MONOTONIC` stamp (for the pipeline `t_out_sent_ns − t_sample_ns`, read
//! from the recording as `dynreg lag` reads it; a sample the gate held counts with
//! `t_out_recv_ns`, where `dynreg lag` leaves it out).
//!
//! The pure parts (percentiles and ratios, `/proc/PID/stat`, `strace -c`, the supervisor's
//! restart lines, windows of a trace) are tested here; the timed parts are the benchmark.
#![deny(missing_docs)]

pub mod baseline;
pub mod error;
pub mod events;
pub mod host;
pub mod pipeline;
pub mod plot;
pub mod procs;
pub mod procstat;
pub mod recorded;
pub mod report;
pub mod runner;
pub mod set_plan;
pub mod stats;
pub mod strace;
pub mod trace;
pub mod tracking;
pub mod udp;

pub use error::BenchError;
pub use report::Report;
pub use runner::{Options, Runner};
