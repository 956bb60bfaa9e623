//! `dynreg-operator`: the operator's page, a process of the set off the hot path
//! (docs/operator.md).
//!
//! It reads the heartbeats (`<instance>/status`), `target` and `feedback` with polled
//! subscribers into fixed rings ([`snapshot::Heard`], [`plots::Plots`]), publishes a JSON
//! document of the cell's state a few times a second, and serves one page (plain HTML, CSS
//! and JavaScript built in, the plots drawn by the page) and that document over HTTP on
//! `[operator] bind` (loopback, 8480) from threads of its own ([`server`]). Its two buttons
//! send the gate Hold and Disarm ([`control`]); nothing it serves starts motion
//! ([`guard`]).

#![deny(missing_docs)]

pub mod control;
pub mod guard;
pub mod plots;
pub mod process;
pub mod series;
pub mod server;
pub mod snapshot;
pub mod words;
