//! `dynreg-foxglove`: the live view for the Foxglove app, an optional process of the set off
//! the hot path (docs/foxglove.md).
//!
//! It reads `<instance>/target`, `command` and `feedback` with polled subscribers (no
//! publisher ever wakes it, and dynreg's publishers drop a full subscriber's oldest sample
//! rather than wait: a stalled view never slows the pipeline), turns them into the cell's
//! frames ([`dynreg_recording::frames`], the same as the recording's `dynreg/tf`) and the
//! feedback at 50 Hz ([`view::LiveView`]), and serves them with the Foxglove SDK's WebSocket
//! server ([`server::LiveServer`]), on `[foxglove] bind:port` (loopback, 8765). It writes
//! nothing to the pipeline.

#![deny(missing_docs)]

pub mod process;
pub mod server;
pub mod view;

pub use server::{LiveServer, ServeError};
pub use view::{Input, LiveView, Publication, ViewChannel};
