//! Exit codes that say why a process stopped. Scripts and `dynreg status` read them.

use std::process::ExitCode;

/// Why a stage stopped. The numeric codes are stable and documented in the README.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ExitReason {
    /// Stopped on SIGINT / SIGTERM or by request, after releasing its resources.
    Stopped = 0,
    /// The configuration (file or command line) was refused.
    Config = 2,
    /// Shared memory (iceoryx2) could not be set up or failed.
    Ipc = 3,
    /// The device or controller link could not be opened (and retrying was not possible).
    Device = 4,
    /// An input file (a recording, a profile) could not be used.
    Input = 5,
    /// The stage reached the end of its input (a replay finished).
    EndOfInput = 6,
    /// The recording's storage failed: its folder cannot be created or written, or the
    /// disk is full. A restart cannot cure it; an operator must.
    Storage = 7,
    /// Anything else.
    Internal = 10,
}

impl ExitReason {
    /// The process exit code.
    pub fn code(self) -> ExitCode {
        ExitCode::from(self as u8)
    }
}

/// A stage's reason to stop with an error: the exit reason and one line for a person.
#[derive(Debug)]
pub struct Failure {
    /// The exit code to use.
    pub reason: ExitReason,
    /// What went wrong, and where.
    pub message: String,
}

impl Failure {
    /// A failure for `reason` described by `message`.
    pub fn new(reason: ExitReason, message: impl core::fmt::Display) -> Self {
        Self {
            reason,
            message: message.to_string(),
        }
    }
}

impl From<crate::ports::PortsError> for Failure {
    fn from(e: crate::ports::PortsError) -> Self {
        Failure::new(ExitReason::Ipc, e)
    }
}

impl From<crate::signals::SignalError> for Failure {
    fn from(e: crate::signals::SignalError) -> Self {
        Failure::new(ExitReason::Internal, e)
    }
}

impl From<dynreg_messages::service::InvalidInstance> for Failure {
    fn from(e: dynreg_messages::service::InvalidInstance) -> Self {
        Failure::new(ExitReason::Config, e)
    }
}

impl From<crate::parent::ParentError> for Failure {
    fn from(e: crate::parent::ParentError) -> Self {
        let reason = match e {
            crate::parent::ParentError::NotAPid(_) => ExitReason::Config,
            // Nobody is left to read the code: the stage simply does not start.
            crate::parent::ParentError::Gone { .. } => ExitReason::Stopped,
            crate::parent::ParentError::Prctl(_) => ExitReason::Internal,
        };
        Failure::new(reason, e)
    }
}

impl ExitReason {
    /// The reason an exit code stands for, if it is one of dynreg's.
    pub fn from_code(code: i32) -> Option<Self> {
        Some(match code {
            0 => ExitReason::Stopped,
            2 => ExitReason::Config,
            3 => ExitReason::Ipc,
            4 => ExitReason::Device,
            5 => ExitReason::Input,
            6 => ExitReason::EndOfInput,
            7 => ExitReason::Storage,
            10 => ExitReason::Internal,
            _ => return None,
        })
    }

    /// A few words for a person (the README's table of exit codes).
    pub fn meaning(self) -> &'static str {
        match self {
            ExitReason::Stopped => "stopped",
            ExitReason::Config => "configuration refused",
            ExitReason::Ipc => "shared memory (iceoryx2) failure",
            ExitReason::Device => "device or controller link failure",
            ExitReason::Input => "input file unusable",
            ExitReason::EndOfInput => "end of input",
            ExitReason::Storage => "recording storage failure (disk full or unwritable)",
            ExitReason::Internal => "internal error",
        }
    }
}

/// What a process's exit code means, for a person; `crashed` for a code dynreg never uses.
pub fn exit_meaning(code: i32) -> &'static str {
    ExitReason::from_code(code).map_or("crashed", ExitReason::meaning)
}

/// Runs a stage's body and turns its outcome into the exit code, logging a failure as one
/// error line (and printing it to stderr for whoever started the process).
///
/// First, a stage started by `dynreg up` ties itself to the supervisor
/// ([`crate::parent::exit_with_supervisor`]): it gets SIGTERM (a clean stop) when the
/// supervisor dies, and does not start at all when the supervisor is already gone.
pub fn run_process(stage: &str, body: impl FnOnce() -> Result<ExitReason, Failure>) -> ExitCode {
    let outcome = match crate::parent::exit_with_supervisor() {
        Ok(_) => body(),
        Err(e) => Err(Failure::from(e)),
    };
    match outcome {
        Ok(reason) => {
            tracing::info!(stage, "stopped");
            reason.code()
        }
        Err(failure) => {
            tracing::error!(stage, code = failure.reason as u8, "{}", failure.message);
            eprintln!("dynreg-{stage}: error: {}", failure.message);
            failure.reason.code()
        }
    }
}
