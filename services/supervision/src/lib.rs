//! Supervision of a dynreg set, as a library the supervisor (`dynreg up`, `dynreg down`),
//! the scripts (through `dynreg up --dry-run`), the system tests, the fault suite and the
//! benchmark share:
//!
//! - [`plan`]: the process plan, which processes a set runs, their binaries, arguments,
//!   real-time priorities, and the start and stop order, declared once;
//! - [`launcher`]: starting a planned process (its log, pid file, real-time priority and
//!   parent death) and stopping it with grace;
//! - [`run_dir`]: the run folder's layout, every file of one run named once;
//! - [`policy`]: the restart policy (backoff, exit codes not restarted, repeated
//!   shared-memory failures, hung stages), pure and driven by the caller's clock;
//! - [`process`]: which processes of a run folder are alive;
//! - [`exits`]: sleeping until a child exits (pidfds), so a death is seen at once.
//!
//! The supervision loop itself (restarts, heartbeats, the event log) is `dynreg up`'s
//! (services/cli/src/up.rs).
#![deny(missing_docs)]

pub mod exits;
pub mod launcher;
pub mod plan;
pub mod policy;
pub mod process;
pub mod run_dir;

pub use launcher::{Launch, LaunchError, Launched, Launcher, ParentDeath, Stopped, wait_listening};
pub use plan::{Plan, PlanOptions, PlannedStage, SimRc8Choice};
pub use policy::{AfterExit, Exit, RestartPolicy, StageLife, Watch};
pub use process::{ProcessState, RunProcess};
pub use run_dir::RunDir;
