//! Operator requests: arm (optionally exactly one registration), hold, disarm, reset (only
//! once the fault's cause is gone), mode, query; each answered with a [`GateReply`].

use dynreg_config::commissioning::Permit;
use dynreg_kinematics::pose::translation_distance_mm;
use dynreg_messages::{ControlOp, ControlReply, ControlRequest, GateMode, Reasons, Text};

use super::output::StartPose;
use super::reply::{GateReply, PersistingCause, PoseUnknown};
use super::{Gate, MAX_FUTURE_STAMP_NS, ROBOT_REASONS, SafePose, without};

impl Gate {
    /// Carry out an operator request (see [`ControlOp`]); `Arm` arms the newest target's
    /// registration (use [`Gate::request`] to name one). Register and PlanStep belong to
    /// registration and are refused here.
    pub fn control(&mut self, op: ControlOp, arg: u32, now_ns: u64) -> GateReply {
        let reply = match op {
            ControlOp::Arm => self.arm(0, now_ns),
            ControlOp::Hold => self.hold(),
            ControlOp::Reset => self.reset(now_ns),
            ControlOp::Disarm => self.disarm(),
            ControlOp::SetMode => self.set_mode(arg),
            ControlOp::Query => GateReply::Report {
                summary: self.summary(now_ns),
            },
            ControlOp::Register
            | ControlOp::PlanStep
            | ControlOp::PlanUpdate
            | ControlOp::PlanShow
            | ControlOp::PlanAccept
            | ControlOp::PlanRefuse
            | ControlOp::CalibrationPose => GateReply::WrongService { op },
        };
        self.refresh_state(now_ns);
        reply
    }

    /// A wire request: as [`Gate::control`], with `registration_id` for `Arm` (0 = the
    /// newest target's); unknown op codes are refused.
    pub fn request(&mut self, req: &ControlRequest, now_ns: u64) -> GateReply {
        match ControlOp::from_code(req.op) {
            Some(ControlOp::Arm) => {
                let reply = self.arm(req.registration_id, now_ns);
                self.refresh_state(now_ns);
                reply
            }
            Some(op) => self.control(op, req.arg, now_ns),
            None => GateReply::UnknownRequest { code: req.op },
        }
    }

    /// The wire reply to a request with `token`: the code, the state after it, and a
    /// message that always says which registration is armed.
    pub fn reply(&self, reply: &GateReply, token: u64) -> ControlReply {
        let armed = self.registration_id();
        let message = if reply.names_registration() {
            reply.to_string()
        } else if armed != 0 {
            format!("{reply}; armed: registration {armed:016x}")
        } else {
            format!("{reply}; not armed")
        };
        ControlReply {
            accepted: u32::from(reply.is_accepted()),
            code: reply.code().code(),
            state: self.state.code(),
            reasons: self.reasons.bits(),
            mode: self.mode.code(),
            token,
            registration_id: armed,
            message: Text::new(&message),
            ..ControlReply::default()
        }
    }

    /// [`Gate::request`] answered on the wire.
    pub fn control_request(&mut self, req: &ControlRequest, now_ns: u64) -> ControlReply {
        let reply = self.request(req, now_ns);
        self.reply(&reply, req.token)
    }

    /// Where the robot is, as the output's newest feedback says, if that is fresh enough to
    /// arm from: status `ok`, a pose, read no longer than `arm_pose_max_age_ms` ago.
    fn robot_start(&self, now_ns: u64) -> Result<StartPose, PoseUnknown> {
        let w = &self.output;
        if w.arrival_ns.is_none() {
            return Err(PoseUnknown::NoFeedback);
        }
        if !w.ok() {
            return Err(PoseUnknown::OutputNotOk { status: w.status });
        }
        let start = w.start.ok_or(PoseUnknown::NoPose)?;
        let t = start.t_feedback_ns;
        if t == 0 || t > now_ns.saturating_add(MAX_FUTURE_STAMP_NS) {
            return Err(PoseUnknown::Unstamped);
        }
        let age_ns = now_ns.saturating_sub(t);
        if age_ns > self.p.arm_pose_max_age_ns {
            return Err(PoseUnknown::TooOld {
                age_ns,
                limit_ns: self.p.arm_pose_max_age_ns,
            });
        }
        Ok(start)
    }

    fn arm(&mut self, requested: u64, now_ns: u64) -> GateReply {
        if !self.fault.is_empty() {
            return GateReply::Faulted { fault: self.fault };
        }
        // A real controller is armed only for a commissioned cell (docs/commissioning.md).
        // Checked on arming from Disarmed only: the record is a file, read here and never
        // while the gate tracks.
        if !self.armed
            && let Some(permit) = &self.commissioning
            && let Permit::Refused(why) = permit.evaluate()
        {
            return GateReply::NotCommissioned(why);
        }
        // A synthetic source is refused whatever the freshness of its last sample: the
        // refusal an operator sees names the cause that persists, not a passing stall.
        if self.latest.is_some() && !self.source_trackable(self.last_source) {
            return GateReply::NotLiveSource {
                source: self.last_source,
                output_mode: self.output_mode,
            };
        }
        let age = self.input_age_ns(now_ns);
        let Some(latest) = self.latest.filter(|_| age < self.p.hold_after_ns) else {
            return if age == u64::MAX {
                GateReply::NoTarget
            } else {
                GateReply::NoFreshTarget { age_ns: age }
            };
        };
        if !latest.registered {
            return GateReply::NotRegistered;
        }
        if requested != 0 && requested != latest.registration_id {
            return GateReply::RegistrationMismatch {
                requested,
                newest: latest.registration_id,
            };
        }
        if self.armed {
            // An operator's arm releases what only an operator may release: a hold, a new
            // registration, a relation that jumped (the plan-jump rule).
            let operator = Reasons::OPERATOR_HOLD | Reasons::NOT_REGISTERED | Reasons::PLAN_JUMP;
            let released = Reasons(self.latched.0 & operator.0);
            self.latched.remove(operator);
            let previous_registration = self.armed_registration;
            self.armed_registration = latest.registration_id;
            return if released.is_empty() && previous_registration == latest.registration_id {
                GateReply::AlreadyArmed {
                    registration_id: latest.registration_id,
                }
            } else {
                GateReply::Released {
                    released,
                    registration_id: latest.registration_id,
                    previous_registration,
                }
            };
        }
        // Where the robot is: where the output measures the next step from.
        let start = match self.robot_start(now_ns) {
            Ok(s) => s,
            Err(why) => return GateReply::RobotPoseUnknown(why),
        };
        // The arming figure is the arm's: seeded at its joints read back, or held to the
        // branch of the FIG read back with its pose; never from unknown joints.
        let (seed, branch) = match (start.q, start.fig) {
            (Some(q), fig) => (q, fig),
            (None, Some(fig)) => {
                let near = self.safe.map_or(self.home_q, |s| s.q);
                match self.robot.joints_in_fig(&start.pose, fig, &near) {
                    Some(q) => (q, Some(fig)),
                    None => {
                        return GateReply::UnsafeStart {
                            reasons: Reasons::UNREACHABLE,
                        };
                    }
                }
            }
            (None, None) => return GateReply::RobotPoseUnknown(PoseUnknown::NoJoints),
        };
        let check = self.robot.check(&start.pose, &seed, branch);
        if check
            .reasons
            .intersects(Reasons::UNREACHABLE | Reasons::OUTSIDE_WORKSPACE)
        {
            return GateReply::UnsafeStart {
                reasons: check.reasons,
            };
        }
        let origin = start.pose;
        self.safe = Some(SafePose {
            pose: origin,
            q: check.q,
            fig: check.fig,
            registration_id: latest.registration_id,
        });
        self.armed = true;
        self.disarmed_by = None;
        self.armed_registration = latest.registration_id;
        self.latched = Reasons::empty();
        self.rest();
        self.feedback.clear_commands();
        self.output.disarmed();
        self.jaw.set_reference(&latest.implant);
        self.last_command_ns = Some(now_ns);
        // The target was checked with the seed of the moment; check it in the armed figure.
        let target_check = self.robot.check(&latest.flange, &check.q, Some(check.fig));
        self.last_transient = without(self.last_transient, ROBOT_REASONS) | target_check.reasons;
        if let Some(l) = self.latest.as_mut() {
            l.check = target_check;
        }
        let approach_mm = (!self.within_step(&origin, &latest.flange))
            .then(|| translation_distance_mm(&origin, &latest.flange));
        GateReply::Armed {
            registration_id: latest.registration_id,
            approach_mm,
            holding: target_check.reasons,
        }
    }

    fn hold(&mut self) -> GateReply {
        if !self.fault.is_empty() {
            return GateReply::Faulted { fault: self.fault };
        }
        if !self.armed {
            return GateReply::NotArmed;
        }
        self.latched.insert(Reasons::OPERATOR_HOLD);
        GateReply::Held {
            registration_id: self.armed_registration,
        }
    }

    fn disarm(&mut self) -> GateReply {
        if !self.fault.is_empty() {
            return GateReply::Faulted { fault: self.fault };
        }
        if !self.armed {
            return GateReply::AlreadyDisarmed;
        }
        let registration_id = self.armed_registration;
        self.drop_arming();
        GateReply::Disarmed { registration_id }
    }

    fn reset(&mut self, now_ns: u64) -> GateReply {
        if self.fault.is_empty() {
            return GateReply::NotFaulted { state: self.state };
        }
        let causes = self.persisting_fault_causes(now_ns);
        if !causes.is_empty() {
            return GateReply::CausePersists { causes };
        }
        let cleared = self.fault;
        self.fault = Reasons::empty();
        self.last_mismatch = None;
        self.last_controller_error = None;
        self.last_jump = None;
        self.drop_arming();
        GateReply::Reset { cleared }
    }

    fn set_mode(&mut self, arg: u32) -> GateReply {
        let Some(mode) = GateMode::from_code(arg) else {
            return GateReply::UnknownMode { code: arg };
        };
        if mode != self.mode
            && mode == GateMode::StopAndReplan
            && let Some(pose) = self.jaw.latest().copied()
        {
            // Displacement counts from where the jaw is when the mode starts.
            self.jaw.set_reference(&pose);
        }
        self.mode = mode;
        GateReply::ModeSet { mode }
    }

    /// The latched faults whose cause is still there.
    fn persisting_fault_causes(&self, now_ns: u64) -> Vec<PersistingCause> {
        let age = self.input_age_ns(now_ns);
        let fresh = age < self.p.hold_after_ns;
        let age_ns = (age != u64::MAX).then_some(age);
        let mut causes = Vec::new();
        if self.fault.contains(Reasons::STALE_FAULT) && !fresh {
            causes.push(PersistingCause::NoFreshTarget { age_ns });
        }
        if self.fault.contains(Reasons::ENCODER_JUMP) && (self.last_sample_jumped || !fresh) {
            causes.push(PersistingCause::EncoderJump);
        }
        if self.fault.contains(Reasons::TWO_SESSIONS) {
            let live = self.sessions.live(now_ns, self.p.session_overlap_ns);
            if live > 1 {
                causes.push(PersistingCause::TwoSessions { live });
            }
        }
        if self.fault.contains(Reasons::CONTROLLER_ERROR) {
            // The output must be back: connected and commanding (it reconnects only once
            // it has seen the gate faulted, and enters slave mode only then).
            if self.output_silent(now_ns) {
                causes.push(PersistingCause::ControllerNotOk { status: None });
            } else if !self.output.ok() {
                causes.push(PersistingCause::ControllerNotOk {
                    status: Some(self.output.status),
                });
            }
        }
        if self.fault.contains(Reasons::FEEDBACK_MISMATCH) {
            // Rest must be seen: a silent output says nothing about the robot.
            if self.output_silent(now_ns) {
                let age = self.output_age_ns(now_ns);
                causes.push(PersistingCause::OutputSilent {
                    age_ns: (age != u64::MAX).then_some(age),
                });
            } else if !self.feedback.robot_at_rest(now_ns, &self.p.feedback) {
                causes.push(PersistingCause::RobotMoving);
            }
        }
        causes
    }
}
