//! Watching the output: is it there (fresh feedback, by arrival, with status `ok`), did it
//! refuse a command, and where does it measure the next step from (its reference pose).
//!
//! While armed, the gate holds with `output-lost` when the output is silent for
//! `output_timeout_ms` or reports a status other than `ok`, and with `output-refused` when
//! it refused a command. Before anything moves again, the last safe pose is re-seated at the
//! output's reference pose (`T_D0_D6_reference`, or the actual pose when the output has no
//! reference) and the next step starts from rest, so every command after a loss or a
//! refusal is a bounded step from what the output measures from. The re-seat is applied at
//! the next decision with the newest feedback's pose: a burst of feedback (an output
//! catching up) re-seats once, at its newest.
//!
//! The actual pose is also judged against the commands (`feedback`: the lag-aware mismatch
//! fault).

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_rows;
use dynreg_messages::{Feedback, HeaderFlags, OutputRefusal, OutputStatus, Reasons};

use super::feedback::{RobotReport, Verdict};
use super::{Gate, SafePose};

/// A pose the output reported to start from: its reference pose (or the actual one).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StartPose {
    pub pose: Pose,
    /// The robot's actual joints, when the output read them back (`joints_valid`) and they
    /// are finite (an IK seed). Never zeros taken for joints.
    pub q: Option<[f64; 6]>,
    /// The arm's FIG read back with the pose (`fig_actual`), when known.
    pub fig: Option<i32>,
    /// When the output read the robot's pose (`t_feedback_ns`; 0 = not said).
    pub t_feedback_ns: u64,
}

/// Why the output counts as lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Lost {
    /// No feedback for `output_timeout_ms`.
    Silent,
    /// The newest feedback's status (code) is not `ok`.
    Status(u32),
}

/// An output refusal awaiting the output's confirmation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Refused {
    /// The [`OutputRefusal`] code.
    pub code: u32,
    /// The command count of the last command before the re-seat (None until re-seated):
    /// a later command that reached the wire without refusal clears the refusal.
    pub confirm_after: Option<u64>,
}

/// What the gate knows about the output.
#[derive(Debug, Clone, Default)]
pub(crate) struct OutputWatch {
    /// Arrival (gate clock) of the newest feedback.
    pub arrival_ns: Option<u64>,
    /// Status code of the newest feedback (0 = none yet).
    pub status: u32,
    /// The newest feedback reported `link-lost`, `controller-error` or an unknown status
    /// (`output-fault`, cleared by `ok`).
    pub fault: bool,
    /// The pose the newest feedback says the output measures from.
    pub start: Option<StartPose>,
    /// Armed and the output lost.
    pub lost: Option<Lost>,
    /// Armed and a command refused.
    pub refused: Option<Refused>,
    /// A re-seat to apply at the next decision.
    pub reseat: Option<StartPose>,
    /// The last re-seat was refused by the robot checks (why).
    pub reseat_blocked: Option<Reasons>,
    /// Re-seats done, and the latest's pose.
    pub reseats: u64,
    pub last_reseat: Option<Pose>,
}

impl OutputWatch {
    /// Forget what belongs to an arming (lost, refused, pending re-seats).
    pub fn disarmed(&mut self) {
        self.lost = None;
        self.refused = None;
        self.reseat = None;
        self.reseat_blocked = None;
    }

    /// The newest feedback says `ok`.
    pub fn ok(&self) -> bool {
        self.status == OutputStatus::Ok.code()
    }
}

/// A status code's name (the code itself when unknown).
pub(crate) fn status_name(code: u32) -> String {
    OutputStatus::from_code(code).map_or_else(|| format!("status {code}"), |s| s.to_string())
}

/// A refusal code's name (the code itself when unknown).
pub(crate) fn refusal_name(code: u32) -> String {
    OutputRefusal::from_code(code).map_or_else(|| format!("refusal {code}"), |r| r.to_string())
}

impl Gate {
    /// Note the output's feedback: its status, refusal and reference pose, and the robot's
    /// actual pose against the commands (lag-aware).
    pub fn on_feedback(&mut self, fb: &Feedback, now_ns: u64) {
        let status = OutputStatus::from_code(fb.status);
        let ok = status == Some(OutputStatus::Ok);
        // Feedback is read when a target wakes the gate, up to a period after it was
        // published: its silence is timed from the publication. A stamp from the future
        // counts as now; one from the past only brings the deadline closer.
        let arrival = match fb.t_published_ns {
            0 => now_ns,
            t => t.min(now_ns),
        };
        // A silence no decision saw (no target, no tick in it) is a loss all the same.
        let gap = self
            .output
            .arrival_ns
            .is_some_and(|t| arrival.saturating_sub(t) >= self.p.output_timeout_ns);
        self.output_mode = fb.output_mode;
        let w = &mut self.output;
        if self.armed && gap {
            w.lost = Some(Lost::Silent);
        }
        // Never moved back: feedback read out of order cannot make the output look silent.
        w.arrival_ns = Some(w.arrival_ns.map_or(arrival, |t| t.max(arrival)));
        w.status = fb.status;
        match status {
            Some(OutputStatus::Ok) => w.fault = false,
            Some(OutputStatus::LinkLost | OutputStatus::ControllerError) | None => w.fault = true,
            Some(OutputStatus::Idle | OutputStatus::Connecting) => {}
        }

        let actual = (fb.pose_valid != 0)
            .then(|| from_rows(&fb.T_D0_D6_actual).ok())
            .flatten();
        let reference = (fb.reference_valid != 0)
            .then(|| from_rows(&fb.T_D0_D6_reference).ok())
            .flatten();
        // Unknown joints are unknown: only joints the output says it read back.
        let q = (fb.joints_valid != 0 && fb.q_actual_rad.iter().all(|v| v.is_finite()))
            .then_some(fb.q_actual_rad);
        let fig = (0..=dynreg_kinematics::ik::FIG_ALL_BITS)
            .contains(&fb.fig_actual)
            .then_some(fb.fig_actual);
        let start = reference.or(actual).map(|pose| StartPose {
            pose,
            q,
            fig,
            t_feedback_ns: fb.t_feedback_ns,
        });
        w.start = start;

        if self.armed {
            if !ok {
                w.lost = Some(Lost::Status(fb.status));
                w.reseat = None;
            } else if w.lost.is_some()
                && let Some(s) = start
            {
                // The output is back: re-seat where it measures from (the newest wins).
                w.reseat = Some(s);
            }
            if fb.refusal != 0 {
                // A refused command moved nothing; the output measures the next step from
                // its reference. Hold and re-seat there.
                w.refused = Some(Refused {
                    code: fb.refusal,
                    confirm_after: None,
                });
                if ok && let Some(s) = start {
                    w.reseat = Some(s);
                }
            } else if let Some(r) = w.refused
                && let Some(after) = r.confirm_after
                && ok
                && fb.command_count > after
                && fb.header.timeline.t_out_sent_ns != 0
                && !HeaderFlags(fb.header.flags).contains(HeaderFlags::SUPERSEDED)
            {
                // A command issued after the re-seat reached the wire: the gate and the
                // output agree again.
                w.refused = None;
            }
        }

        if status == Some(OutputStatus::ControllerError) {
            // Slave mode dropped, an error code, motors off: a person acknowledges it
            // (`reset`), in every state; the output stays down until the gate has seen it.
            self.last_controller_error = Some(fb.hresult);
            self.latch_fault(Reasons::CONTROLLER_ERROR);
        }
        if self.output.fault {
            return;
        }
        let Some(pose) = actual else {
            return;
        };
        let t_ns = if fb.t_feedback_ns != 0 && fb.t_feedback_ns <= now_ns {
            fb.t_feedback_ns
        } else {
            now_ns
        };
        let report = RobotReport { pose, q, t_ns };
        let verdict = self.feedback.judge(&report, &self.p.feedback);
        if let Verdict::Disagrees {
            for_ns,
            off_mm,
            off_rad,
        } = verdict
            && self.armed
            && for_ns >= self.p.feedback.timeout_ns
        {
            self.last_mismatch = Some((off_mm, off_rad));
            self.latch_fault(Reasons::FEEDBACK_MISMATCH);
        }
    }

    /// Whether no feedback arrived within `output_timeout_ms` of `now_ns`.
    pub(crate) fn output_silent(&self, now_ns: u64) -> bool {
        self.output
            .arrival_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.p.output_timeout_ns)
    }

    /// Before every decision: is the output lost, and is a re-seat due?
    pub(crate) fn watch_output(&mut self, now_ns: u64) {
        if !self.armed {
            self.output.disarmed();
            return;
        }
        if self.output_silent(now_ns) {
            self.output.lost = Some(Lost::Silent);
            self.output.reseat = None;
            return;
        }
        if !self.output.ok() {
            self.output.lost = Some(Lost::Status(self.output.status));
            self.output.reseat = None;
            return;
        }
        let Some(start) = self.output.reseat.take() else {
            return;
        };
        match self.reseat_at(&start) {
            Ok(()) => {
                self.output.lost = None;
                self.output.reseat_blocked = None;
                if let Some(r) = self.output.refused.as_mut() {
                    r.confirm_after = Some(self.command_count);
                }
            }
            // Stay lost / refused; the next feedback brings another pose to try.
            Err(why) => self.output.reseat_blocked = Some(why),
        }
    }

    /// Move the last safe pose to where the output measures from, in the armed figure, and
    /// stand: the next tracking step starts from rest (a bounded approach when the target is
    /// farther than a step).
    fn reseat_at(&mut self, start: &StartPose) -> Result<(), Reasons> {
        let (seed, branch) = match self.safe {
            Some(s) => (start.q.unwrap_or(s.q), Some(s.fig)),
            None => (start.q.unwrap_or(self.home_q), None),
        };
        let check = self.robot.check(&start.pose, &seed, branch);
        if check
            .reasons
            .intersects(Reasons::UNREACHABLE | Reasons::OUTSIDE_WORKSPACE)
        {
            return Err(check.reasons);
        }
        self.safe = Some(SafePose {
            pose: start.pose,
            q: check.q,
            fig: check.fig,
            registration_id: self.armed_registration,
        });
        self.rest();
        self.output.reseats += 1;
        self.output.last_reseat = Some(start.pose);
        Ok(())
    }
}
