//! The decision: the state the flags and reasons imply, the pose to command (a limited step
//! toward the target, the last safe pose, or nothing), the command itself; from a target, or
//! from the timer (stale input, the output lost, a request's state change, the final hold).

use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::pose_to_denso_p;
use dynreg_kinematics::pose::{rotation_distance_rad, to_rows, translation_distance_mm};
use dynreg_messages::{Command, GateState, HeaderFlags, Reasons};

use super::robot::PoseCheck;
use super::{Decision, Gate, HOLD_REASONS, SafePose, without};

/// The output watch's reasons: a change in them is a state change the timer announces.
const OUTPUT_WATCH: Reasons = Reasons(Reasons::OUTPUT_LOST.0 | Reasons::OUTPUT_REFUSED.0);

impl Gate {
    /// Call on every wake-up (at least once per period while no target arrives, and by
    /// [`Gate::next_deadline_ns`]): detects stale input and a lost output, and returns a
    /// synthetic decision when one is due (see the module doc).
    pub fn on_tick(&mut self, now_ns: u64) -> Option<Decision> {
        let fault_before = self.fault;
        self.watch_output(now_ns);
        let age = self.input_age_ns(now_ns);
        let stale = self.armed && self.fault.is_empty() && age >= self.p.hold_after_ns;
        if self.armed && self.fault.is_empty() && age >= self.p.fault_after_ns {
            self.latch_fault(Reasons::STALE_FAULT);
        }
        let mut transient = without(
            self.last_transient,
            Reasons::SPEED_LIMIT | Reasons::ACCEL_LIMIT | Reasons::APPROACHING,
        );
        if stale {
            transient.insert(Reasons::STALE_INPUT);
        }
        // Due: a state change the last command did not carry (a request, a fault latched
        // here or by feedback, the output lost or back), or the stale-input repeat.
        let (state, reasons) = self.derive(transient);
        let changed = self.fault != fault_before
            || self.emitted_state != Some(self.state)
            || (state == GateState::Faulted && self.emitted_state != Some(state))
            || Reasons(reasons.0 & OUTPUT_WATCH.0) != self.emitted_output;
        let due = self
            .last_decision_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.p.hold_repeat_ns);
        if !(changed || (stale && due)) {
            return None;
        }
        Some(self.decide(now_ns, transient, None, true))
    }

    /// The last command before the process exits: nothing may move (`motion_allowed = 0`),
    /// flagged [`HeaderFlags::FINAL_HOLD`] and synthetic. The gate is disarmed by it (a
    /// latched fault stays).
    pub fn final_hold(&mut self, now_ns: u64) -> Decision {
        if self.fault.is_empty() {
            self.drop_arming();
        }
        let transient = without(
            self.last_transient,
            Reasons::SPEED_LIMIT | Reasons::ACCEL_LIMIT | Reasons::APPROACHING,
        );
        let mut d = self.decide(now_ns, transient, None, true);
        d.command.header.flags |= HeaderFlags::FINAL_HOLD.bits();
        d
    }

    pub(crate) fn within_step(&self, a: &Pose, b: &Pose) -> bool {
        translation_distance_mm(a, b) <= self.p.lin.max_step
            && rotation_distance_rad(a, b) <= self.p.rot.max_step
    }

    /// IK seed and figure: the last safe solution while armed (continuity, same FIG);
    /// otherwise the robot's reported joints, the last safe ones or home, any figure.
    pub(crate) fn ik_seed(&self) -> ([f64; 6], Option<i32>) {
        match (self.armed, self.safe) {
            (true, Some(s)) => (s.q, Some(s.fig)),
            _ => {
                let q = self
                    .feedback
                    .latest
                    .and_then(|r| r.q)
                    .or(self.safe.map(|s| s.q))
                    .unwrap_or(self.home_q);
                (q, None)
            }
        }
    }

    /// A new continuity chain (a session swap, a reconnected device): forget the previous
    /// sample and the jaw's history; while armed, hold until the new chain has settled.
    pub(crate) fn begin_session(&mut self) {
        self.prev = None;
        self.jaw.reset();
        self.step_since_ns = None;
        self.latched
            .remove(Reasons::STEP_LIMIT | Reasons::JAW_MOTION);
        if self.armed {
            self.latched.insert(Reasons::NEW_SESSION);
            self.new_session_samples = 0;
        }
    }

    pub(crate) fn latch_fault(&mut self, reason: Reasons) {
        self.fault.insert(reason);
        self.drop_arming();
    }

    pub(crate) fn drop_arming(&mut self) {
        self.armed = false;
        self.armed_registration = 0;
        self.latched = Reasons::empty();
        self.rest();
        self.feedback.clear_commands();
        self.output.disarmed();
    }

    /// The command stands still: forget speeds and any approach in progress.
    pub(crate) fn rest(&mut self) {
        self.limiter.stop();
        self.approaching = false;
        self.from_rest = true;
    }

    /// The state the flags and `transient` reasons imply.
    pub(crate) fn derive(&self, transient: Reasons) -> (GateState, Reasons) {
        let mut reasons = transient | self.latched | self.fault;
        if self.output.fault {
            reasons.insert(Reasons::OUTPUT_FAULT);
        }
        if self.armed {
            if self.output.lost.is_some() {
                reasons.insert(Reasons::OUTPUT_LOST);
            }
            if self.output.refused.is_some() {
                reasons.insert(Reasons::OUTPUT_REFUSED);
            }
        }
        let state = if !self.fault.is_empty() {
            GateState::Faulted
        } else if !self.armed {
            reasons.insert(Reasons::NOT_ARMED);
            GateState::Disarmed
        } else if reasons.intersects(HOLD_REASONS) || self.safe.is_none() {
            GateState::Holding
        } else {
            GateState::Tracking
        };
        (state, reasons)
    }

    pub(crate) fn set_state(&mut self, state: GateState, now_ns: u64) {
        if state == GateState::Holding && self.state != GateState::Holding {
            self.holds.count += 1;
            self.holds.current_since = Some(now_ns);
        } else if state != GateState::Holding
            && let Some(since) = self.holds.current_since.take()
        {
            self.holds.total_ns += now_ns.saturating_sub(since);
        }
        self.state = state;
    }

    pub(crate) fn refresh_state(&mut self, now_ns: u64) {
        let (state, reasons) = self.derive(self.last_transient);
        self.set_state(state, now_ns);
        self.reasons = reasons;
    }

    /// Make the decision: state, the pose to command, the full command.
    pub(crate) fn decide(
        &mut self,
        now_ns: u64,
        transient: Reasons,
        target: Option<(Pose, PoseCheck)>,
        synthetic: bool,
    ) -> Decision {
        let previous_state = self.state;
        let (mut state, mut reasons) = self.derive(transient);
        // The pose, joints and figure to report, whether motion is allowed, under which
        // registration.
        let mut out: Option<(Pose, [f64; 6], i32, u64)> = None;
        let mut motion = false;

        if state == GateState::Tracking
            && let Some(safe) = self.safe
        {
            match target {
                Some((goal, goal_check)) => {
                    if self.from_rest {
                        self.approaching = !self.within_step(&safe.pose, &goal);
                        self.from_rest = false;
                    }
                    let dt_ns = self
                        .last_command_ns
                        .map_or(0, |t| now_ns.saturating_sub(t))
                        .min(self.p.hold_after_ns);
                    let step = self.limiter.step(
                        &safe.pose,
                        &goal,
                        dt_ns as f64 * 1e-9,
                        self.target_speed,
                        &self.p.lin,
                        &self.p.rot,
                    );
                    let check = if step.fraction >= 1.0 {
                        goal_check
                    } else {
                        self.robot.check(&step.pose, &safe.q, Some(safe.fig))
                    };
                    if check.is_ok() {
                        reasons |= step.reasons;
                        if self.approaching {
                            if step.fraction >= 1.0 {
                                self.approaching = false;
                            } else {
                                reasons.insert(Reasons::APPROACHING);
                            }
                        }
                        let registration_id = self
                            .latest
                            .map_or(safe.registration_id, |l| l.registration_id);
                        self.safe = Some(SafePose {
                            pose: step.pose,
                            q: check.q,
                            fig: check.fig,
                            registration_id,
                        });
                        out = Some((step.pose, check.q, check.fig, registration_id));
                        motion = true;
                    } else {
                        // The way there is blocked even though the target is fine: hold.
                        reasons |= check.reasons;
                        state = GateState::Holding;
                    }
                }
                None => {
                    // No new target (a synthetic decision): stand at the last safe pose.
                    out = Some((safe.pose, safe.q, safe.fig, safe.registration_id));
                    motion = true;
                    self.rest();
                }
            }
        } else if state == GateState::Tracking {
            state = GateState::Holding;
        }

        if state != GateState::Tracking {
            self.rest();
        }
        if state == GateState::Holding
            && let Some(s) = self.safe
        {
            out = Some((s.pose, s.q, s.fig, s.registration_id));
            motion = true;
        }
        if motion {
            self.last_command_ns = Some(now_ns);
            if let Some((pose, ..)) = &out {
                self.feedback.commanded(now_ns, pose);
            }
        }
        if out.is_none() {
            // Disarmed / Faulted (or holding before any safe pose): report, send nothing.
            out = match (self.safe, target) {
                (Some(s), _) => Some((s.pose, s.q, s.fig, s.registration_id)),
                (None, Some((goal, c))) => Some((
                    goal,
                    c.q,
                    c.fig,
                    self.latest.map_or(0, |l| l.registration_id),
                )),
                (None, None) => None,
            };
        }

        self.set_state(state, now_ns);
        self.reasons = reasons;
        if !synthetic {
            self.last_transient = transient;
        }
        self.emitted_state = Some(state);
        self.emitted_output = Reasons(reasons.0 & OUTPUT_WATCH.0);
        self.last_decision_ns = Some(now_ns);
        self.command_count += 1;

        let mut header = self.last_header;
        if synthetic {
            header.flags |= HeaderFlags::SYNTHETIC.bits();
        }
        let mut command = Command {
            header,
            state: state.code(),
            mode: self.mode.code(),
            reasons: reasons.bits(),
            motion_allowed: u32::from(motion),
            command_count: self.command_count,
            ..Command::default()
        };
        if let Some((pose, q, fig, registration_id)) = out {
            let p = pose_to_denso_p(&pose, fig);
            command.T_D0_D6 = to_rows(&pose);
            command.p_denso = [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg];
            command.fig = fig;
            command.q_robot_rad = q;
            command.registration_id = registration_id;
        }
        Decision {
            command,
            previous_state,
        }
    }
}
