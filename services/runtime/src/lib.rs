//! The process runtime every dynreg stage shares:
//!
//! - [`ports`]: every iceoryx2 service opened through one place with the QoS of
//!   [`dynreg_messages::qos`], publishers that notify an event per sample, subscribers with
//!   a listener, the operator control services;
//! - [`wake`]: event-driven wake-ups (listeners in a WaitSet) with a timeout, so a stage sleeps
//!   until input arrives and still notices stale inputs;
//! - [`clock`]: `CLOCK_MONOTONIC` time and an absolute-deadline periodic clock;
//! - [`signals`]: clean shutdown on SIGINT / SIGTERM;
//! - [`trace`]: tracing set up once (env filter, optional JSON);
//! - [`exit`]: exit codes that say why a process stopped;
//! - [`heartbeat`]: the stage status heartbeat with its rate measurement;
//! - [`parent`]: a stage started by the supervisor stops when the supervisor dies;
//! - [`process`]: the runner every stage process's `main` hands its logic to.
#![deny(missing_docs)]

pub mod args;
pub mod clock;
pub mod exit;
pub mod futex_event;
pub mod heartbeat;
pub mod parent;
pub mod ports;
pub mod process;
pub mod realtime;
pub mod service_type;
pub mod signals;
pub mod trace;
pub mod wake;

pub use clock::{PeriodicClock, now_ns};
pub use exit::{ExitReason, Failure, exit_meaning, run_process};
pub use ports::{
    ControlClient, ControlServer, PolledSubscriber, PortHolder, Ports, PortsError, TopicPublisher,
    TopicSubscriber,
};
pub use signals::Shutdown;
