//! Supervision of a dynreg set, as a library the supervisor (`dynreg up`, `dynreg down`),
//! the scripts (through `dynreg plan`) and the system tests share:
//!
//! - [`plan`]: the stage plan, which processes a set runs, their binaries, arguments,
//!   real-time priorities, and the start and stop order, declared once;
//! - [`policy`]: the restart policy (backoff, exit codes not restarted, repeated
//!   shared-memory failures, hung stages), pure and driven by the caller's clock;
//! - [`process`]: which processes of a run folder are alive;
//! - [`exits`]: sleeping until a child exits (pidfds), so a death is seen at once.
//!
//! Starting and stopping processes is the supervisor's (services/cli/src/supervisor.rs);
//! nothing here starts one.
#![deny(missing_docs)]

pub mod exits;
pub mod plan;
pub mod policy;
pub mod process;

pub use plan::{Plan, PlanOptions, PlannedStage, SimRc8Choice};
pub use policy::{AfterExit, Exit, RestartPolicy, StageLife, Watch};
pub use process::{ProcessState, RunDir, RunProcess};
