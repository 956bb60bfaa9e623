//! The gate's answers to operator requests, typed: each variant carries its data, maps to the
//! wire [`ReplyCode`] and says itself in words ([`fmt::Display`], the reply's message), like
//! MoveIt Servo's status codes and their message map.

use core::fmt;

use dynreg_config::commissioning::NotCommissioned;
use dynreg_messages::{ControlOp, GateMode, GateState, OutputStatus, Reasons, ReplyCode};

/// Why the robot's pose is not known well enough to arm from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseUnknown {
    /// No feedback from the output yet.
    NoFeedback,
    /// The output's newest feedback has this status (code), not `ok`.
    OutputNotOk {
        /// The [`OutputStatus`] code.
        status: u32,
    },
    /// The newest feedback carries neither a reference nor an actual pose.
    NoPose,
    /// The pose has no read time (`t_feedback_ns` = 0) or one in the future.
    Unstamped,
    /// The pose was read longer ago than `arm_pose_max_age_ms`.
    TooOld {
        /// Its age, ns.
        age_ns: u64,
        /// The bound, ns.
        limit_ns: u64,
    },
    /// Neither the arm's joints nor its figure were read back: the arming figure would be a
    /// guess.
    NoJoints,
}

impl fmt::Display for PoseUnknown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseUnknown::NoFeedback => f.write_str("no feedback from the output"),
            PoseUnknown::OutputNotOk { status } => match OutputStatus::from_code(*status) {
                Some(s) => write!(f, "the output is {s}"),
                None => write!(f, "the output reports unknown status {status}"),
            },
            PoseUnknown::NoPose => f.write_str("the output reports no pose"),
            PoseUnknown::Unstamped => f.write_str("the output's pose has no valid read time"),
            PoseUnknown::TooOld { age_ns, limit_ns } => write!(
                f,
                "the output's pose is {:.0} ms old (limit {:.0} ms)",
                *age_ns as f64 * 1e-6,
                *limit_ns as f64 * 1e-6
            ),
            PoseUnknown::NoJoints => {
                f.write_str("the output reports neither the arm's joints nor its figure")
            }
        }
    }
}

/// A fault's cause that is still there (why a reset is refused).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PersistingCause {
    /// `stale-fault`: no fresh target; the newest is this old (`None`: none received).
    NoFreshTarget {
        /// Age of the newest fresh target, ns.
        age_ns: Option<u64>,
    },
    /// `encoder-jump`: the digitizer has not delivered a continuous sample since.
    EncoderJump,
    /// `two-sessions`: this many sessions still publish.
    TwoSessions {
        /// Sessions that delivered within `session_overlap_ms`.
        live: usize,
    },
    /// `feedback-mismatch`: the robot still moves on its own.
    RobotMoving,
    /// `feedback-mismatch`: no fresh feedback (within `output_timeout_ms`): a silent output
    /// says nothing about the robot being at rest.
    OutputSilent {
        /// Age of the newest feedback, ns (`None`: none received).
        age_ns: Option<u64>,
    },
    /// `controller-error`: the output is not back (`ok`) yet.
    ControllerNotOk {
        /// The newest feedback's [`OutputStatus`] code (`None`: the output is silent).
        status: Option<u32>,
    },
}

impl PersistingCause {
    /// The fault bit the cause belongs to.
    pub fn reason(&self) -> Reasons {
        match self {
            PersistingCause::NoFreshTarget { .. } => Reasons::STALE_FAULT,
            PersistingCause::EncoderJump => Reasons::ENCODER_JUMP,
            PersistingCause::TwoSessions { .. } => Reasons::TWO_SESSIONS,
            PersistingCause::RobotMoving | PersistingCause::OutputSilent { .. } => {
                Reasons::FEEDBACK_MISMATCH
            }
            PersistingCause::ControllerNotOk { .. } => Reasons::CONTROLLER_ERROR,
        }
    }
}

fn ms(age_ns: &Option<u64>) -> String {
    match age_ns {
        None => "none received".to_string(),
        Some(a) => format!("newest {:.0} ms old", *a as f64 * 1e-6),
    }
}

impl fmt::Display for PersistingCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.reason())?;
        match self {
            PersistingCause::NoFreshTarget { age_ns } => {
                write!(f, "no fresh target ({})", ms(age_ns))
            }
            PersistingCause::EncoderJump => f.write_str("no continuous sample since"),
            PersistingCause::TwoSessions { live } => write!(f, "{live} sessions publishing"),
            PersistingCause::RobotMoving => f.write_str("the robot still moves on its own"),
            PersistingCause::OutputSilent { age_ns } => {
                write!(f, "no fresh feedback ({})", ms(age_ns))
            }
            PersistingCause::ControllerNotOk { status: None } => {
                f.write_str("the output is silent")
            }
            PersistingCause::ControllerNotOk {
                status: Some(status),
            } => match OutputStatus::from_code(*status) {
                Some(s) => write!(f, "the output is {s}, not ok"),
                None => write!(f, "the output reports unknown status {status}"),
            },
        }
    }
}

/// What the gate did with an operator request, or why it refused it.
#[derive(Debug, Clone, PartialEq)]
pub enum GateReply {
    /// Disarmed → armed with this registration (tracking, or holding until `holding`
    /// clears; approaching the target `approach_mm` away when it is farther than a step).
    Armed {
        /// The registration armed.
        registration_id: u64,
        /// Distance to the target when the first command is an approach, mm.
        approach_mm: Option<f64>,
        /// What the target itself holds on (robot checks), empty when nothing.
        holding: Reasons,
    },
    /// Already armed with this registration: nothing changed.
    AlreadyArmed {
        /// The registration armed.
        registration_id: u64,
    },
    /// Armed already: an operator hold or a registration change was released.
    Released {
        /// What was released (`operator-hold`, `not-registered`).
        released: Reasons,
        /// The registration armed now.
        registration_id: u64,
        /// The registration armed before (the same when unchanged).
        previous_registration: u64,
    },
    /// Holding at the last safe pose until `arm`.
    Held {
        /// The registration armed.
        registration_id: u64,
    },
    /// Disarmed (it was armed with this registration).
    Disarmed {
        /// The registration that was armed.
        registration_id: u64,
    },
    /// Was not armed: nothing changed.
    AlreadyDisarmed,
    /// Faulted → disarmed; these faults were cleared.
    Reset {
        /// The faults cleared.
        cleared: Reasons,
    },
    /// Not faulted: nothing to reset.
    NotFaulted {
        /// The state.
        state: GateState,
    },
    /// The mode was set.
    ModeSet {
        /// The new mode.
        mode: GateMode,
    },
    /// A query: the gate's one-line summary.
    Report {
        /// State, reasons, mode, registration, holds, the latest detail.
        summary: String,
    },
    /// Refused: faulted; reset first.
    Faulted {
        /// The latched faults.
        fault: Reasons,
    },
    /// Refused: no target received yet.
    NoTarget,
    /// Refused: the newest fresh target is too old.
    NoFreshTarget {
        /// Its age, ns.
        age_ns: u64,
    },
    /// Refused: the newest target carries no registration.
    NotRegistered,
    /// Refused: the operator named another registration than the newest target carries.
    RegistrationMismatch {
        /// The registration the operator named.
        requested: u64,
        /// The registration of the newest target.
        newest: u64,
    },
    /// Refused: the robot's pose is not known well enough to start from.
    RobotPoseUnknown(PoseUnknown),
    /// Refused: the newest target comes from a synthetic source and the output is neither
    /// the null sink nor a controller the configuration names as simulated.
    NotLiveSource {
        /// The target's [`Source`](dynreg_messages::Source) code.
        source: u32,
        /// The newest feedback's [`OutputMode`](dynreg_messages::OutputMode) code (0: none).
        output_mode: u32,
    },
    /// Refused: the robot's pose is not a safe start.
    UnsafeStart {
        /// What the robot checks found there.
        reasons: Reasons,
    },
    /// Refused: disarmed, nothing to hold.
    NotArmed,
    /// Refused: these fault causes persist.
    CausePersists {
        /// Every persisting cause.
        causes: Vec<PersistingCause>,
    },
    /// Refused: unknown gate mode code.
    UnknownMode {
        /// The code received.
        code: u32,
    },
    /// Refused: the request belongs to registration's control service.
    WrongService {
        /// The request.
        op: ControlOp,
    },
    /// Refused: unknown request code.
    UnknownRequest {
        /// The code received.
        code: u32,
    },
    /// Refused: the configuration names a real controller and the configured cell has no
    /// passing commissioning record (docs/commissioning.md); the variant says what is missing.
    NotCommissioned(NotCommissioned),
}

impl GateReply {
    /// The wire code.
    pub fn code(&self) -> ReplyCode {
        match self {
            GateReply::Armed { .. } => ReplyCode::Armed,
            GateReply::AlreadyArmed { .. } => ReplyCode::AlreadyArmed,
            GateReply::Released { .. } => ReplyCode::Released,
            GateReply::Held { .. } => ReplyCode::Held,
            GateReply::Disarmed { .. } => ReplyCode::Disarmed,
            GateReply::AlreadyDisarmed => ReplyCode::AlreadyDisarmed,
            GateReply::Reset { .. } => ReplyCode::Reset,
            GateReply::NotFaulted { .. } => ReplyCode::NotFaulted,
            GateReply::ModeSet { .. } => ReplyCode::ModeSet,
            GateReply::Report { .. } => ReplyCode::Report,
            GateReply::Faulted { .. } => ReplyCode::Faulted,
            GateReply::NoTarget | GateReply::NoFreshTarget { .. } => ReplyCode::NoFreshTarget,
            GateReply::NotRegistered => ReplyCode::NotRegistered,
            GateReply::RegistrationMismatch { .. } => ReplyCode::RegistrationMismatch,
            GateReply::RobotPoseUnknown(_) => ReplyCode::RobotPoseUnknown,
            GateReply::UnsafeStart { .. } => ReplyCode::UnsafeStart,
            GateReply::NotLiveSource { .. } => ReplyCode::NotLiveSource,
            GateReply::NotArmed => ReplyCode::NotArmed,
            GateReply::CausePersists { .. } => ReplyCode::CausePersists,
            GateReply::UnknownMode { .. } => ReplyCode::UnknownMode,
            GateReply::WrongService { .. } => ReplyCode::WrongService,
            GateReply::UnknownRequest { .. } => ReplyCode::UnknownRequest,
            GateReply::NotCommissioned(_) => ReplyCode::NotCommissioned,
        }
    }

    /// Whether the request was carried out.
    pub fn is_accepted(&self) -> bool {
        self.code().is_accepted()
    }

    /// Whether the message already names the registration armed.
    pub(crate) fn names_registration(&self) -> bool {
        matches!(
            self,
            GateReply::Armed { .. }
                | GateReply::AlreadyArmed { .. }
                | GateReply::Released { .. }
                | GateReply::Held { .. }
                | GateReply::Report { .. }
        )
    }
}

impl fmt::Display for GateReply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GateReply::Armed {
                registration_id,
                approach_mm,
                holding,
            } => {
                write!(f, "armed with registration {registration_id:016x}")?;
                if !holding.is_empty() {
                    write!(f, "; holding: target {holding}")
                } else if let Some(mm) = approach_mm {
                    write!(f, "; approaching the target {mm:.1} mm away")
                } else {
                    Ok(())
                }
            }
            GateReply::AlreadyArmed { registration_id } => {
                write!(f, "already armed with registration {registration_id:016x}")
            }
            GateReply::Released {
                released,
                registration_id,
                previous_registration,
            } => {
                write!(
                    f,
                    "released {released}; armed with registration {registration_id:016x}"
                )?;
                if previous_registration != registration_id {
                    write!(f, " (was {previous_registration:016x})")?;
                }
                Ok(())
            }
            GateReply::Held { registration_id } => write!(
                f,
                "holding at the last safe pose until arm (registration {registration_id:016x})"
            ),
            GateReply::Disarmed { registration_id } => {
                write!(
                    f,
                    "disarmed (was armed with registration {registration_id:016x})"
                )
            }
            GateReply::AlreadyDisarmed => f.write_str("already disarmed"),
            GateReply::Reset { cleared } => write!(f, "reset ({cleared}): disarmed; arm to resume"),
            GateReply::NotFaulted { state } => write!(f, "not faulted ({state}): nothing to reset"),
            GateReply::ModeSet { mode } => write!(f, "mode {mode}"),
            GateReply::Report { summary } => f.write_str(summary),
            GateReply::Faulted { fault } => {
                write!(f, "faulted ({fault}): nothing moves; reset first")
            }
            GateReply::NoTarget => f.write_str("no target received yet: is registration running?"),
            GateReply::NoFreshTarget { age_ns } => write!(
                f,
                "no fresh target: the newest is {:.1} ms old",
                *age_ns as f64 * 1e-6
            ),
            GateReply::NotRegistered => f.write_str("not registered: register first"),
            GateReply::RegistrationMismatch { requested, newest } => write!(
                f,
                "registration {requested:016x} asked, the target carries {newest:016x}: check status"
            ),
            GateReply::RobotPoseUnknown(why) => write!(f, "robot pose unknown: {why}"),
            GateReply::NotLiveSource {
                source,
                output_mode,
            } => {
                let source = dynreg_messages::Source::from_code(*source)
                    .map_or_else(|| format!("source {source}"), |s| s.to_string());
                let output = dynreg_messages::OutputMode::from_code(*output_mode)
                    .map_or_else(|| "unknown".to_string(), |m| m.to_string());
                write!(
                    f,
                    "not live: {source} samples are synthetic and the output ({output}) drives a \
                     controller not named as simulated ([output] controller = \"simulated\")"
                )
            }
            GateReply::UnsafeStart { reasons } => {
                write!(f, "the robot's pose is not a safe start ({reasons})")
            }
            GateReply::NotArmed => f.write_str("disarmed: nothing moves; arm first"),
            GateReply::CausePersists { causes } => {
                f.write_str("reset refused: ")?;
                for (i, c) in causes.iter().enumerate() {
                    if i > 0 {
                        f.write_str("; ")?;
                    }
                    write!(f, "{c}")?;
                }
                Ok(())
            }
            GateReply::UnknownMode { code } => write!(f, "unknown gate mode code {code}"),
            GateReply::WrongService { op } => {
                write!(f, "`{op}` is a registration request, not the gate's")
            }
            GateReply::UnknownRequest { code } => write!(f, "unknown request code {code}"),
            GateReply::NotCommissioned(why) => write!(f, "not commissioned: {why}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_accept_exactly_the_acceptances() {
        let accepted = [
            GateReply::Armed {
                registration_id: 1,
                approach_mm: None,
                holding: Reasons::empty(),
            },
            GateReply::AlreadyDisarmed,
            GateReply::ModeSet {
                mode: GateMode::Track,
            },
        ];
        let refused = [
            GateReply::NoTarget,
            GateReply::RegistrationMismatch {
                requested: 1,
                newest: 2,
            },
            GateReply::RobotPoseUnknown(PoseUnknown::NoFeedback),
            GateReply::CausePersists { causes: vec![] },
        ];
        assert!(accepted.iter().all(GateReply::is_accepted));
        assert!(!refused.iter().any(GateReply::is_accepted));
        assert_eq!(
            GateReply::RobotPoseUnknown(PoseUnknown::NoFeedback).code(),
            ReplyCode::RobotPoseUnknown
        );
    }
}
