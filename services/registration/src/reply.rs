//! Registration's answers to operator requests: one typed variant per outcome, with the data
//! it reports, its wire [`ReplyCode`] and its message (`Display`). Tests match the variants;
//! the wire carries the code and the message.

use std::fmt;

use dynreg_messages::{ControlOp, ControlReply, ModelOrigin, ReplyCode, Text};

use crate::proposal::{Change, Proposal, Sender};

/// What a registration in use is, as the operator is told.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_snake_case)]
pub struct Summary {
    /// The registration's id (`dynreg arm --registration` takes it back, in hex).
    pub id: u64,
    /// Translation of `T_implant_tool`, mm.
    pub T_implant_tool_mm: [f64; 3],
    /// The selected plan step (0 = the captured relation).
    pub plan_step: u32,
    /// Reloaded from disk by a restarted registration.
    pub reloaded: bool,
    /// The digitizer model it was captured with (`None`: a version 1 save).
    pub model_id: Option<u64>,
    /// That model's origin, when a session with it is known.
    pub origin: Option<ModelOrigin>,
    /// The calibration in use ([`crate::calibration::CalibrationInUse::id`]; `None`: the
    /// nominal `[cell]`).
    pub calibration: Option<u64>,
    /// A move along the plan pending or under way: (the step it goes to, the drill tip's
    /// distance still to go in mm, whether it has started).
    pub moving_to: Option<(u32, f64, bool)>,
}

/// A move along the plan, as the operator is told when selecting it.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveSummary {
    /// The step it goes to (0 = the captured relation).
    pub step: u32,
    /// Its name from the plan.
    pub name: String,
    /// The step's depth below the implant site, mm (negative: above it).
    pub depth_mm: f64,
    /// The distance the drill tip will travel relative to the jaw, mm.
    pub distance_mm: f64,
    /// The rotation it will turn, degrees.
    pub angle_deg: f64,
    /// How long it takes at the feed, s.
    pub duration_s: f64,
    /// The feed, mm/s.
    pub feed_mm_s: f64,
    /// The new registration id: the gate holds until an operator arms exactly it.
    pub id: u64,
    /// The registration's id before.
    pub previous: u64,
    /// Selected with a capture (`register --plan-step`).
    pub captured: bool,
}

impl fmt::Display for MoveSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // The id first: the message is cut at 120 bytes.
        write!(
            f,
            "registration {:016x}: arm it to feed to step {} {} depth {:.1} mm, {:.1} mm {:.1} deg at {} mm/s ({:.0} s)",
            self.id,
            self.step,
            self.name,
            self.depth_mm,
            self.distance_mm,
            self.angle_deg,
            self.feed_mm_s,
            self.duration_s
        )
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.T_implant_tool_mm;
        // The id first: the message is cut at 120 bytes, the id must survive, and the
        // calibration (short; the log names its files) with it.
        write!(f, "registration {:016x}", self.id)?;
        if let Some(c) = self.calibration {
            write!(f, ", cal {:08x}", c >> 32)?;
        }
        write!(
            f,
            ", T_implant_tool ({x:.2}, {y:.2}, {z:.2}) mm, plan step {}",
            self.plan_step
        )?;
        if self.reloaded {
            f.write_str(", reloaded")?;
        }
        match self.model_id {
            Some(m) => write!(f, ", model {:08x}", m >> 32)?,
            None => f.write_str(", model unknown")?,
        }
        if let Some(o) = self.origin {
            write!(f, " ({o})")?;
        }
        match self.moving_to {
            Some((step, mm, true)) => write!(f, ", moving to step {step}: {mm:.1} mm to go")?,
            Some((step, mm, false)) => write!(f, ", step {step} pending ({mm:.1} mm): arm")?,
            None => {}
        }
        Ok(())
    }
}

/// Registration's answer to one operator request.
#[derive(Debug, Clone, PartialEq)]
#[allow(non_snake_case)]
pub enum Reply {
    /// `register`: captured and saved; the new registration.
    Registered(Summary),
    /// `plan-step` (or `register` with a plan step): a move along the plan to the step,
    /// under a new registration id the operator must arm.
    StepSelected(MoveSummary),
    /// `plan-step` refused: the gate is tracking. A move along the plan is an operator move:
    /// hold, select, arm the new id.
    StepWhileTracking {
        /// The registration the gate tracks.
        armed_registration: u64,
        /// The step asked for.
        step: u32,
    },
    /// `plan-step` refused: registration was restarted in the middle of a move along the
    /// plan; register again.
    MoveInterrupted,
    /// `query`: the registration in use, if any.
    Report(Option<Summary>),
    /// `register` refused: the gate is tracking; registering now would move the target
    /// under the robot. Hold or disarm first.
    Tracking {
        /// The registration the gate tracks with (from its newest command).
        armed_registration: u64,
    },
    /// `register` refused: no valid digitizer sample yet.
    NoDigitizerSample,
    /// `register` refused: the data is not fresh or valid enough to capture from (a stale
    /// robot pose or link down, a stale or flagged digitizer sample, a moving jaw).
    CaptureRefused(crate::capture::CaptureRefusal),
    /// `register` refused: the capture's mathematics failed.
    CaptureFailed(String),
    /// `register` or `plan-step` refused: no such plan step.
    UnknownPlanStep {
        /// The step asked for.
        step: u32,
        /// How many the plan has.
        configured: usize,
    },
    /// `plan-step` refused: nothing is registered.
    NotRegistered,
    /// `register` refused: the registration could not be saved (not resumable, not used).
    StoreFailed(String),
    /// `plan-accept`: the placement replaced; the registration in use (if any) has a new id.
    PlanUpdated {
        /// Translation of the new `T_M6_implant`, mm.
        T_M6_implant_mm: [f64; 3],
        /// The registration's id before (0: none).
        previous: u64,
        /// Its id now (0: none).
        now: u64,
        /// The proposal accepted and who sent it.
        proposal: Option<(u32, Sender)>,
    },
    /// `plan-update` refused: `[igtl] accept_plans` is off.
    PlansNotAccepted {
        /// Who sent it.
        sender: Sender,
    },
    /// `plan-update` (or `plan-accept`) refused: beyond `[igtl] max_plan_change_mm` / `_deg`.
    PlanChangeTooLarge {
        /// What it would change.
        change: Change,
        /// The bound, mm.
        max_mm: f64,
        /// The bound, degrees.
        max_deg: f64,
        /// Who sent it.
        sender: Sender,
    },
    /// `plan-update`: kept as the pending proposal; nothing uses it until accepted.
    PlanProposed {
        /// The proposal's id (`dynreg plan accept ID`).
        id: u32,
        /// What it would change.
        change: Change,
        /// Who sent it.
        sender: Sender,
    },
    /// `plan-show`: line `line` (0 the change and the sender, 1 before, 2 after) of the
    /// pending proposal, or that none is pending.
    ProposalShown {
        /// The pending proposal.
        proposal: Option<Proposal>,
        /// Which line.
        line: u32,
    },
    /// `plan-refuse`: dropped.
    ProposalRefused {
        /// Its id.
        id: u32,
    },
    /// `plan-accept` / `plan-refuse` refused: no proposal with that id is pending.
    NoSuchProposal {
        /// The id asked for.
        asked: u32,
        /// The one pending, if any.
        pending: Option<u32>,
    },
    /// `plan-accept` refused: the gate is tracking; hold or disarm first.
    AcceptWhileTracking {
        /// The registration the gate tracks.
        armed_registration: u64,
    },
    /// `plan-update` refused: no pose, or not a rigid transform.
    NotRigid(String),
    /// `calibration-pose`: accepted, the calibration target moves there.
    CalibrationMoving(crate::calibration_pose::Accepted),
    /// `calibration-pose` with `arg` 0: ended (`false`: none was running).
    CalibrationEnded(bool),
    /// `calibration-pose` refused.
    PoseRefused(crate::calibration_pose::PoseRefusal),
    /// A request that belongs to the gate.
    WrongService(ControlOp),
    /// An unknown request code.
    UnknownRequest(u32),
}

impl Reply {
    /// The wire code.
    pub fn code(&self) -> ReplyCode {
        match self {
            Reply::Registered(_) => ReplyCode::Registered,
            Reply::StepSelected(_) => ReplyCode::PlanStepSet,
            Reply::StepWhileTracking { .. } => ReplyCode::StepWhileTracking,
            Reply::MoveInterrupted => ReplyCode::MoveInterrupted,
            Reply::Report(_) => ReplyCode::Report,
            Reply::Tracking { .. } => ReplyCode::Tracking,
            Reply::NoDigitizerSample | Reply::CaptureFailed(_) => ReplyCode::CannotRegister,
            Reply::CaptureRefused(why) => why.code(),
            Reply::UnknownPlanStep { .. } => ReplyCode::UnknownPlanStep,
            Reply::NotRegistered => ReplyCode::NotRegistered,
            Reply::StoreFailed(_) => ReplyCode::StoreFailed,
            Reply::PlanUpdated { .. } => ReplyCode::PlanUpdated,
            Reply::PlansNotAccepted { .. } => ReplyCode::PlansNotAccepted,
            Reply::PlanChangeTooLarge { .. } => ReplyCode::PlanChangeTooLarge,
            Reply::PlanProposed { .. } => ReplyCode::PlanProposed,
            Reply::ProposalShown { .. } => ReplyCode::PlanShown,
            Reply::ProposalRefused { .. } => ReplyCode::ProposalRefused,
            Reply::NoSuchProposal { .. } => ReplyCode::NoSuchProposal,
            Reply::AcceptWhileTracking { .. } => ReplyCode::AcceptWhileTracking,
            Reply::NotRigid(_) => ReplyCode::NotRigid,
            Reply::CalibrationMoving(_) => ReplyCode::CalibrationMoving,
            Reply::CalibrationEnded(_) => ReplyCode::CalibrationEnded,
            Reply::PoseRefused(_) => ReplyCode::PoseRefused,
            Reply::WrongService(_) => ReplyCode::WrongService,
            Reply::UnknownRequest(_) => ReplyCode::UnknownRequest,
        }
    }

    /// True when the request was carried out.
    pub fn is_accepted(&self) -> bool {
        self.code().is_accepted()
    }

    /// The reply on the wire; `registration_id` is the registration in use after it.
    pub fn to_wire(&self, registration_id: u64) -> ControlReply {
        ControlReply {
            accepted: self.is_accepted() as u32,
            code: self.code().code(),
            registration_id,
            message: Text::new(&self.to_string()),
            ..ControlReply::default()
        }
    }
}

impl fmt::Display for Reply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reply::Registered(s) => write!(f, "captured {s}"),
            Reply::StepSelected(m) if m.captured => write!(f, "captured; {m}"),
            Reply::StepSelected(m) => write!(f, "{m}"),
            Reply::StepWhileTracking {
                armed_registration,
                step,
            } => write!(
                f,
                "plan step {step} refused: the gate is armed ({armed_registration:016x}) and not held: dynreg hold first"
            ),
            Reply::MoveInterrupted => f.write_str(
                "registration restarted mid plan move: where the drill is is unknown, register again",
            ),
            Reply::Report(Some(s)) => write!(f, "{s}"),
            Reply::Report(None) => f.write_str("not registered"),
            Reply::Tracking { armed_registration } => write!(
                f,
                "the gate is tracking (registration {armed_registration:016x}): hold or disarm first"
            ),
            Reply::NoDigitizerSample => f.write_str("no valid digitizer sample yet"),
            Reply::CaptureFailed(e) => write!(f, "capture failed: {e}"),
            Reply::CaptureRefused(why) => write!(f, "not captured: {why}"),
            Reply::UnknownPlanStep { step, configured } => {
                write!(
                    f,
                    "plan step {step} does not exist ({configured} configured)"
                )
            }
            Reply::NotRegistered => f.write_str("not registered"),
            Reply::StoreFailed(e) => f.write_str(e),
            Reply::PlanUpdated {
                T_M6_implant_mm: [x, y, z],
                previous,
                now,
                proposal,
            } => {
                // The new id first: the message is cut at 120 bytes.
                if *now != 0 {
                    write!(f, "registration {now:016x} (was {previous:016x}): arm it; ")?;
                }
                if let Some((id, sender)) = proposal {
                    write!(f, "proposal {id} from {sender}: ")?;
                }
                write!(f, "T_M6_implant ({x:.2}, {y:.2}, {z:.2}) mm")
            }
            Reply::PlansNotAccepted { sender } => write!(
                f,
                "plan from {sender} refused: [igtl] accept_plans is off"
            ),
            Reply::PlanChangeTooLarge {
                change: c,
                max_mm,
                max_deg,
                sender,
            } => write!(
                f,
                "plan from {sender} refused: moves {:.2} mm, turns {:.2} deg (at most {max_mm} mm, {max_deg} deg)",
                c.moved_mm, c.turned_deg
            ),
            Reply::PlanProposed { id, change: c, sender } => write!(
                f,
                "proposal {id} from {sender} kept, not used: moves {:.2} mm, turns {:.2} deg; dynreg plan show",
                c.moved_mm, c.turned_deg
            ),
            Reply::ProposalShown { proposal: None, .. } => f.write_str("no plan proposal pending"),
            Reply::ProposalShown {
                proposal: Some(p),
                line,
            } => {
                let c = &p.change;
                let v = |a: &[f64; 3]| format!("({:.2}, {:.2}, {:.2})", a[0], a[1], a[2]);
                let u = |a: &[f64; 3]| format!("({:.4}, {:.4}, {:.4})", a[0], a[1], a[2]);
                match line {
                    1 => write!(
                        f,
                        "proposal {} before: implant {} mm, axis {}",
                        p.id,
                        v(&c.before_mm),
                        u(&c.before_axis)
                    ),
                    2 => write!(
                        f,
                        "proposal {} after:  implant {} mm, axis {}",
                        p.id,
                        v(&c.after_mm),
                        u(&c.after_axis)
                    ),
                    _ => write!(
                        f,
                        "proposal {} from {} (pid {} uid {}): moves {:.2} mm, turns {:.2} deg, axis {:.2} deg",
                        p.id,
                        p.sender,
                        p.sender.pid,
                        p.sender.uid,
                        c.moved_mm,
                        c.turned_deg,
                        c.axis_deg
                    ),
                }
            }
            Reply::ProposalRefused { id } => write!(f, "proposal {id} refused and dropped"),
            Reply::NoSuchProposal { asked, pending } => match pending {
                Some(p) => write!(f, "no proposal {asked}: the pending one is {p}"),
                None => write!(f, "no proposal {asked}: none is pending"),
            },
            Reply::AcceptWhileTracking { armed_registration } => write!(
                f,
                "the gate is tracking (registration {armed_registration:016x}): hold or disarm first"
            ),
            Reply::NotRigid(e) => write!(f, "not a rigid transform: {e}"),
            Reply::CalibrationMoving(a) => write!(
                f,
                "calibration {:016x}: moving {:.1} mm in {:.1} s (arm exactly this id)",
                a.id, a.distance_mm, a.duration_s
            ),
            Reply::CalibrationEnded(true) => f.write_str("calibration ended"),
            Reply::CalibrationEnded(false) => f.write_str("no calibration was running"),
            Reply::PoseRefused(r) => write!(f, "calibration pose refused: {r}"),
            Reply::WrongService(op) => {
                write!(f, "{op} is not a registration request (ask the gate)")
            }
            Reply::UnknownRequest(code) => write!(f, "unknown request code {code}"),
        }
    }
}
