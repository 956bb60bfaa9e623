//! Building blocks below every dynreg crate (as iceoryx2's `bb`): small helpers each
//! written once, with std and libc only, so any layer may use them.
//!
//! - [`clock`]: `CLOCK_MONOTONIC` (the time base of every timeline), the process's CPU time,
//!   and wall-clock Unix time;
//! - [`utc`]: a Unix time as a UTC calendar date and time, and its text forms;
//! - [`cpus`]: the CPUs a thread may run on, and pinning it;
//! - [`backoff`]: an exponential backoff (doubling delays up to a maximum);
//! - [`numbers`]: comma-separated number arguments (`x,y,z,rx,ry,rz` poses, joint lists);
//! - [`privileges`]: this process's resource limits and capabilities;
//! - [`process`]: this process's identity (pid and uid), as requests carry it;
//! - [`progress`]: how far long work is, and the time left, in words.

pub mod backoff;
pub mod clock;
pub mod cpus;
pub mod numbers;
pub mod privileges;
pub mod process;
pub mod progress;
pub mod utc;

pub use backoff::Backoff;
pub use numbers::NumbersError;
pub use process::Identity;
pub use utc::Utc;
