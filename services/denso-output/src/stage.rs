//! The output stage without its ports: the gate's commands, the link's events and the clock
//! in; what goes to the [`RobotLink`] and the feedback out. The process shell (`main.rs`)
//! only moves commands from iceoryx2 in and feedback out.
//!
//! Per wake-up the shell calls [`OutputStage::on_wake`] (the link's connection, a deferred
//! slave-mode cycle, the idle read-back of the actual pose), then [`OutputStage::on_commands`]
//! with the batch of commands that arrived, then [`OutputStage::on_idle`] (a feedback without
//! a command when none went out for a while); before exiting [`OutputStage::final_hold`].
//!
//! Rules (docs/output.md gives each with its key and what clears it):
//! - only a batch's newest command can be sent ([`crate::batch`]); the older ones are answered
//!   SUPERSEDED; when the newest says nothing may move, nothing is sent;
//! - before the link sees a command it is vetted ([`crate::vet`]) against the
//!   [`Reference`]: the last pose sent on this connection, or, after a (re)connect and at
//!   start, the robot's actual pose read back (the newest one, until something is sent);
//!   a refused command moves nothing and its feedback says why;
//! - every command gets exactly one feedback (sent, superseded, refused, not moving, or
//!   deferred to the controller's next cycle and answered when that comes); every feedback
//!   carries the output's status, the robot's newest actual pose and the reference when known;
//! - while nothing is commanded the actual pose is read back every `actual_refresh_ms`, and
//!   a feedback without a command (SYNTHETIC, `command_count` 0) goes out when no feedback
//!   did for that long;
//! - before exiting the output commands a hold at the reference (variable: P0; slave: leaves
//!   slave mode) and says so in a last feedback (SYNTHETIC | FINAL_HOLD).

use dynreg_config::CellConfig;
use dynreg_config::output::OutputConfig;
use dynreg_kinematics::denso::{FIG_AUTO, denso_p_to_pose};
use dynreg_kinematics::ik::{FIG_ALL_BITS, RobotIk};
use dynreg_kinematics::pose;
use dynreg_messages::{
    Command, Feedback, GateState, HeaderFlags, OutputMode, OutputRefusal, OutputStatus,
};

use crate::batch::{Disposition, disposition};
use crate::link::{
    ActualPose, Hold, LinkCommand, LinkError, LinkReply, LinkState, Outcome, PollEvent, RobotLink,
    Skip,
};
use crate::vet::{self, ArmModel, Detail, Reference, Refused, VetLimits, Vetted};

/// What the stage is built from.
#[derive(Debug, Clone)]
pub struct OutputSettings {
    /// The link's mode (reported in feedback).
    pub mode: OutputMode,
    /// The vetting limits.
    pub limits: VetLimits,
    /// Read the actual pose back when it is older than this, and publish a feedback without a
    /// command when none went out for this long, ns (`output.actual_refresh_ms`).
    pub actual_refresh_ns: u64,
    /// The robot joint space is vetted in (and whether the link sends joints: slave mode
    /// with J values, their forward kinematics is then the pose vetted and sent).
    pub arm: ArmModel,
}

impl OutputSettings {
    /// The settings of `output` (which may differ from `cell.output` by command-line
    /// overrides) in `cell`. Fails when the robot's table has no closed-form inverse.
    pub fn from_config(
        cell: &CellConfig,
        output: &OutputConfig,
    ) -> Result<OutputSettings, dynreg_kinematics::ik::IkError> {
        let mode = output.mode.0;
        let sends_joints = mode == OutputMode::Slave && output.slave_mode & 0xF == 2;
        Ok(OutputSettings {
            mode,
            limits: VetLimits::from_config(&cell.gate, output),
            actual_refresh_ns: u64::from(output.actual_refresh_ms) * 1_000_000,
            arm: ArmModel {
                ik: RobotIk::new(cell.robot_chain())?,
                sends_joints,
                home_q: cell.robot_home_rad(),
            },
        })
    }
}

/// Something the shell logs or counts in its heartbeat.
#[derive(Debug)]
pub enum Event {
    /// The link came up (first connect or a reconnect).
    Connected,
    /// The link failed (it reconnects by itself).
    LinkFailed(LinkError),
    /// A run of refusals began, or its code changed (not repeated for every command).
    Refusing(Refused),
    /// A command passed vetting after `refused` refusals in a row.
    Resumed {
        /// How many were refused.
        refused: u64,
    },
    /// The final hold was commanded (or could not be).
    FinalHold(Hold),
    /// A controller error (slave mode dropped, an error code, motors off): the link is held
    /// off (no reconnect, no motors on, no slave mode) and nothing is sent until a gate
    /// command that lets nothing move, issued after the error, acknowledges it.
    ControllerErrorLatched,
    /// The gate acknowledged the controller error (a `faulted` or `disarmed` command issued
    /// after it): the link may reconnect; motion needs the gate's reset and arm.
    ControllerErrorAcknowledged,
}

/// What one call produced: feedback to publish and events to log, in order.
#[derive(Debug, Default)]
pub struct StageOutput {
    /// Feedback, in the order made.
    pub feedback: Vec<Feedback>,
    /// Events, in the order they happened.
    pub events: Vec<Event>,
}

impl StageOutput {
    /// Empty, with room for a batch (no allocation on the 2 ms path).
    pub fn with_capacity(n: usize) -> StageOutput {
        StageOutput {
            feedback: Vec::with_capacity(n),
            events: Vec::with_capacity(8),
        }
    }

    /// Forgets what was published.
    pub fn clear(&mut self) {
        self.feedback.clear();
        self.events.clear();
    }
}

/// A command the link keeps for the controller's next cycle (slave mode).
#[derive(Debug, Clone, Copy)]
struct Pending {
    command: Command,
    vetted: Vetted,
}

/// The output stage's state.
#[derive(Debug)]
pub struct OutputStage {
    s: OutputSettings,
    reference: Reference,
    /// The link was up when last looked at.
    up: bool,
    /// When the stage last saw the link go down: an actual pose read before belongs to an
    /// old connection.
    down_since_ns: u64,
    pending: Option<Pending>,
    status: OutputStatus,
    last_hresult: i32,
    /// The code of the current run of refusals, and its length.
    refusing: Option<(OutputRefusal, u64)>,
    last_feedback_ns: u64,
    last_read_attempt_ns: u64,
    refusals: u64,
    /// Since when a controller error is latched (output clock), until the gate acknowledges.
    controller_error_since: Option<u64>,
}

impl OutputStage {
    /// A stage with `settings`; the reference is unknown until the link is up.
    pub fn new(settings: OutputSettings) -> OutputStage {
        OutputStage {
            s: settings,
            reference: Reference::Unknown,
            up: false,
            down_since_ns: 0,
            pending: None,
            status: OutputStatus::Connecting,
            last_hresult: 0,
            refusing: None,
            last_feedback_ns: 0,
            last_read_attempt_ns: 0,
            refusals: 0,
            controller_error_since: None,
        }
    }

    /// The pose the next command's step is measured from.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The output's status (the link's, a failure kept until it is up again).
    pub fn status(&self) -> OutputStatus {
        self.status
    }

    /// The mode.
    pub fn mode(&self) -> OutputMode {
        self.s.mode
    }

    /// Commands refused since start.
    pub fn refusals(&self) -> u64 {
        self.refusals
    }

    /// The code of the refusal run in progress, if the last vetted command was refused.
    pub fn refusing(&self) -> Option<OutputRefusal> {
        self.refusing.map(|(c, _)| c)
    }

    /// Whether a controller error is latched (nothing connects or is sent until the gate
    /// acknowledges it).
    pub fn controller_error_latched(&self) -> bool {
        self.controller_error_since.is_some()
    }

    /// Starts connecting the link.
    pub fn start(
        &mut self,
        link: &mut dyn RobotLink,
        clock: &dyn Fn() -> u64,
        out: &mut StageOutput,
    ) {
        let now = clock();
        if let Err(e) = link.connect(now) {
            self.failed(link, e, now, out);
        }
        self.observe(link, now, out);
    }

    /// Every wake-up, before the commands: progresses the link (connection, a due slave-mode
    /// cycle with the deferred command) and reads the actual pose back when it is older than
    /// `actual_refresh_ms`.
    pub fn on_wake(
        &mut self,
        link: &mut dyn RobotLink,
        clock: &dyn Fn() -> u64,
        out: &mut StageOutput,
    ) {
        let first = out.feedback.len();
        let now = clock();
        // A deferred command that aged past the bound waiting for its cycle is not sent.
        if let Some(p) = self.pending
            && now.saturating_sub(p.command.header.timeline.t_gate_send_ns)
                > self.s.limits.max_age_ns
        {
            self.pending = None;
            link.discard_pending();
            let refused = Refused {
                code: OutputRefusal::TooOld,
                detail: Detail::Stamp {
                    t_gate_send_ns: p.command.header.timeline.t_gate_send_ns,
                    now_ns: now,
                },
            };
            self.refuse(link, &p.command, refused, now, out);
        }
        match link.poll(now) {
            Ok(PollEvent::Idle) => {}
            Ok(PollEvent::Connected) => {
                out.events.push(Event::Connected);
                self.connected(link);
            }
            Ok(PollEvent::Sent(reply)) => self.deferred_sent(&reply, link, now, out),
            Err(e) => self.failed(link, e, now, out),
        }
        self.observe(link, now, out);
        self.refresh(link, clock, false, out);
        self.seal(&mut out.feedback[first..]);
    }

    /// One wake-up's batch of commands, in arrival order.
    pub fn on_commands(
        &mut self,
        link: &mut dyn RobotLink,
        batch: &[Command],
        clock: &dyn Fn() -> u64,
        out: &mut StageOutput,
    ) {
        let first = out.feedback.len();
        for (i, command) in batch.iter().enumerate() {
            let t_recv = clock();
            let mut stamped = *command;
            stamped.header.timeline.t_out_recv_ns = t_recv;
            self.acknowledge(link, command, out);
            let latched = self.controller_error_since.is_some();
            match disposition(batch, i) {
                Disposition::Send if latched => {
                    // A controller error is latched: nothing reaches the controller until
                    // the gate has seen it (answered unsent; the status says why).
                    self.supersede_pending(link, t_recv, out);
                    link.discard_pending();
                    self.publish(
                        link,
                        Some(&stamped),
                        None,
                        HeaderFlags::empty(),
                        None,
                        t_recv,
                        out,
                    );
                }
                Disposition::NoMotion => {
                    // Nothing may move: nothing is sent, nor anything deferred before.
                    self.supersede_pending(link, t_recv, out);
                    self.publish(
                        link,
                        Some(&stamped),
                        None,
                        HeaderFlags::empty(),
                        None,
                        t_recv,
                        out,
                    );
                }
                Disposition::Superseded => {
                    self.publish(
                        link,
                        Some(&stamped),
                        None,
                        HeaderFlags::SUPERSEDED,
                        None,
                        t_recv,
                        out,
                    );
                }
                Disposition::Send => self.send(link, stamped, clock, out),
            }
        }
        self.seal(&mut out.feedback[first..]);
    }

    /// Feedback made in one call is published together after it: each carries the reference
    /// as it is then (a batch's superseded commands are answered before its newest is sent;
    /// a gate re-seating at their reference would be a step behind).
    fn seal(&self, feedback: &mut [Feedback]) {
        let (valid, rows) = match self.reference.pose() {
            Some(p) => (1, pose::to_rows(p)),
            None => (0, dynreg_messages::POSE_IDENTITY),
        };
        for fb in feedback {
            fb.reference_valid = valid;
            fb.T_D0_D6_reference = rows;
        }
    }

    /// After the commands: a feedback without a command (SYNTHETIC, `command_count` 0) when
    /// no feedback went out for `actual_refresh_ms`, so the gate and registration keep
    /// hearing the robot's pose and the output's status while nothing is commanded. Last call
    /// of a wake-up: every feedback in `out` (the wake-up's, published together after this)
    /// gets the reference as it is now.
    pub fn on_idle(
        &mut self,
        link: &mut dyn RobotLink,
        clock: &dyn Fn() -> u64,
        out: &mut StageOutput,
    ) {
        let now = clock();
        if now.saturating_sub(self.last_feedback_ns) >= self.s.actual_refresh_ns {
            self.publish(link, None, None, HeaderFlags::SYNTHETIC, None, now, out);
        }
        self.seal(&mut out.feedback);
    }

    /// Before exiting: commands a hold on the wire at the reference (variable mode: P0 = the
    /// last pose sent, or the actual pose when nothing was sent on this connection; slave
    /// mode: leaving slave mode halts the arm; null: mirrored), shuts the link down and
    /// publishes a last feedback (SYNTHETIC, and FINAL_HOLD when the hold was commanded).
    pub fn final_hold(
        &mut self,
        link: &mut dyn RobotLink,
        clock: &dyn Fn() -> u64,
        out: &mut StageOutput,
    ) {
        let now = clock();
        self.observe(link, now, out);
        self.supersede_pending(link, now, out);
        if self.up && self.reference == Reference::Unknown {
            self.refresh(link, clock, true, out);
        }
        let now = clock();
        let hold = link.final_hold(self.reference.p(), now);
        let (held, reply) = match hold {
            Ok(h) => {
                out.events.push(Event::FinalHold(h));
                match h {
                    Hold::Written(r) => (true, Some(r)),
                    Hold::OnShutdown => (true, None),
                    Hold::NotConnected | Hold::NoPose => (false, None),
                }
            }
            Err(e) => {
                self.failed(link, e, now, out);
                (false, None)
            }
        };
        link.shutdown();
        self.up = false;
        self.status = OutputStatus::Idle;
        let mut flags = HeaderFlags::SYNTHETIC;
        if held {
            flags.insert(HeaderFlags::FINAL_HOLD);
        }
        let now = clock();
        self.publish(link, None, reply.as_ref(), flags, None, now, out);
    }

    fn send(
        &mut self,
        link: &mut dyn RobotLink,
        command: Command,
        clock: &dyn Fn() -> u64,
        out: &mut StageOutput,
    ) {
        let t_recv = command.header.timeline.t_out_recv_ns;
        let now = clock();
        let vetted = match vet::vet(&command, &self.reference, &self.s.limits, &self.s.arm, now) {
            Ok(v) => v,
            Err(refused) => {
                self.refuse(link, &command, refused, now, out);
                return;
            }
        };
        if let Some((_, refused)) = self.refusing.take() {
            out.events.push(Event::Resumed { refused });
        }
        let link_command = LinkCommand {
            p: vetted.p,
            q_rad: command.q_robot_rad,
            count: command.command_count,
            t_cmd_ns: command.header.timeline.t_gate_send_ns,
        };
        match link.send(&link_command, now) {
            Ok(Outcome::Sent(reply)) => {
                // The link replaced whatever it had deferred.
                self.supersede_pending(link, t_recv, out);
                self.sent(&command, &vetted, &reply);
                self.update_status(link);
                self.publish(
                    link,
                    Some(&command),
                    Some(&reply),
                    HeaderFlags::empty(),
                    None,
                    now,
                    out,
                );
            }
            Ok(Outcome::Deferred) => {
                self.supersede_pending(link, t_recv, out);
                self.pending = Some(Pending { command, vetted });
            }
            Ok(Outcome::Skipped(skip)) => {
                // The link's own rule: nothing went out. Reported as a refusal, so the gate
                // re-approaches as for the output's own.
                let code = match skip {
                    Skip::Stale => OutputRefusal::TooOld,
                    Skip::NotConnected => OutputRefusal::NoActualPose,
                };
                let refused = Refused {
                    code,
                    detail: Detail::Skipped(skip),
                };
                self.refuse(link, &command, refused, now, out);
            }
            Err(e) => {
                self.supersede_pending(link, t_recv, out);
                self.failed(link, e, now, out);
                self.observe(link, now, out);
                self.publish(
                    link,
                    Some(&command),
                    None,
                    HeaderFlags::empty(),
                    None,
                    now,
                    out,
                );
            }
        }
    }

    fn refuse(
        &mut self,
        link: &mut dyn RobotLink,
        command: &Command,
        refused: Refused,
        now: u64,
        out: &mut StageOutput,
    ) {
        // Nothing older may go out after a refusal either.
        self.supersede_pending(link, now, out);
        link.discard_pending();
        self.refusals += 1;
        match &mut self.refusing {
            Some((code, n)) if *code == refused.code => *n += 1,
            _ => {
                self.refusing = Some((refused.code, 1));
                out.events.push(Event::Refusing(refused));
            }
        }
        self.publish(
            link,
            Some(command),
            None,
            HeaderFlags::empty(),
            Some(refused.code),
            now,
            out,
        );
    }

    /// A command went out: it is the reference now, and it spent its distance of the
    /// sliding bound at the moment it went out (never earlier than it was vetted).
    fn sent(&mut self, command: &Command, vetted: &Vetted, reply: &LinkReply) {
        let t_out = reply.t_sent_ns.max(vetted.budget.t_ns);
        self.reference = Reference::Sent {
            pose: vetted.pose,
            p: vetted.p,
            joints: vetted.joints,
            t_gate_send_ns: command.header.timeline.t_gate_send_ns,
            t_sent_ns: reply.t_sent_ns,
            budget: vetted.budget.after(&self.s.limits, t_out, &vetted.spend),
        };
        self.last_hresult = reply.hresult.0;
    }

    /// The link sent its deferred command on the controller's cycle.
    fn deferred_sent(
        &mut self,
        reply: &LinkReply,
        link: &mut dyn RobotLink,
        now: u64,
        out: &mut StageOutput,
    ) {
        match self.pending.take() {
            Some(p) if p.command.command_count == reply.count => {
                self.sent(&p.command, &p.vetted, reply);
                self.update_status(link);
                self.publish(
                    link,
                    Some(&p.command),
                    Some(reply),
                    HeaderFlags::empty(),
                    None,
                    now,
                    out,
                );
            }
            other => {
                // The link sent something this stage did not hand it last: what the robot
                // got is not known, so neither is the reference (the next read-back sets it).
                if let Some(p) = other {
                    self.publish(
                        link,
                        Some(&p.command),
                        None,
                        HeaderFlags::SUPERSEDED,
                        None,
                        now,
                        out,
                    );
                }
                self.reference = Reference::Unknown;
            }
        }
    }

    /// Answers the deferred command, if any, as superseded (a newer one replaced it, or
    /// nothing may move now).
    fn supersede_pending(&mut self, link: &dyn RobotLink, now: u64, out: &mut StageOutput) {
        if let Some(p) = self.pending.take() {
            self.publish(
                link,
                Some(&p.command),
                None,
                HeaderFlags::SUPERSEDED,
                None,
                now,
                out,
            );
        }
    }

    fn failed(&mut self, link: &mut dyn RobotLink, e: LinkError, now: u64, out: &mut StageOutput) {
        self.status = e.status();
        let controller_error = self.status == OutputStatus::ControllerError;
        out.events.push(Event::LinkFailed(e));
        if controller_error {
            // A person acknowledges a controller error: hold the link off (it does not
            // reconnect, turn the motors on or re-enter slave mode by itself) until the gate
            // says it has seen the error.
            link.hold_off(true);
            if self.controller_error_since.is_none() {
                out.events.push(Event::ControllerErrorLatched);
            }
            self.controller_error_since = Some(now);
        }
    }

    /// A gate command that lets nothing move (state `faulted` or `disarmed`) issued after
    /// the latched controller error says the gate has seen it: the link may reconnect.
    /// Motion needs the gate's consent from then on (its reset and arm).
    fn acknowledge(&mut self, link: &mut dyn RobotLink, command: &Command, out: &mut StageOutput) {
        let Some(since) = self.controller_error_since else {
            return;
        };
        let stops = command.motion_allowed == 0
            && matches!(
                GateState::from_code(command.state),
                Some(GateState::Faulted | GateState::Disarmed)
            );
        if stops && command.header.timeline.t_gate_send_ns > since {
            self.controller_error_since = None;
            link.hold_off(false);
            self.status = link.state().status();
            out.events.push(Event::ControllerErrorAcknowledged);
        }
    }

    /// Notices the link going up or down between events.
    fn observe(&mut self, link: &mut dyn RobotLink, now: u64, out: &mut StageOutput) {
        let up = link.state() == LinkState::Up;
        if up && !self.up {
            self.connected(link);
        } else if !up && self.up {
            self.up = false;
            self.down_since_ns = now;
            self.reference = Reference::Unknown;
            self.update_status(link);
            // A deferred command dies with the connection (the link never sends a command
            // older than its connection): answered unsent, with the status that says why.
            if let Some(p) = self.pending.take() {
                self.publish(
                    link,
                    Some(&p.command),
                    None,
                    HeaderFlags::empty(),
                    None,
                    now,
                    out,
                );
            }
        }
        self.update_status(link);
    }

    /// The link is up (again): the reference is the robot's actual pose read back on this
    /// connection, or unknown until one is.
    fn connected(&mut self, link: &dyn RobotLink) {
        self.up = true;
        self.reference = self.actual_reference(link.actual());
        self.update_status(link);
    }

    fn actual_reference(&self, actual: Option<ActualPose>) -> Reference {
        match actual {
            Some(a) if a.t_ns >= self.down_since_ns => match denso_p_to_pose(&a.p) {
                Ok(pose) => Reference::Actual {
                    pose,
                    p: a.p,
                    joints: self.s.arm.joints_of_actual(&pose, a.p.fig, a.q_rad),
                    t_read_ns: a.t_ns,
                },
                Err(_) => Reference::Unknown,
            },
            _ => Reference::Unknown,
        }
    }

    /// Reads the actual pose back when the newest is older than `actual_refresh_ms` (or
    /// `force`d), at most once per `actual_refresh_ms`; before anything is sent on this
    /// connection the newest actual pose is the reference.
    fn refresh(
        &mut self,
        link: &mut dyn RobotLink,
        clock: &dyn Fn() -> u64,
        force: bool,
        out: &mut StageOutput,
    ) {
        if !self.up {
            return;
        }
        let now = clock();
        let refresh = self.s.actual_refresh_ns;
        let stale = link
            .actual()
            .is_none_or(|a| now.saturating_sub(a.t_ns) >= refresh);
        let may = now.saturating_sub(self.last_read_attempt_ns) >= refresh;
        if !(force || (stale && may)) {
            return;
        }
        self.last_read_attempt_ns = now;
        match link.read_actual(now) {
            Ok(Some(a)) => {
                if matches!(
                    self.reference,
                    Reference::Unknown | Reference::Actual { .. }
                ) {
                    self.reference = self.actual_reference(Some(a));
                }
            }
            Ok(None) => {}
            Err(e) => {
                self.failed(link, e, now, out);
                self.observe(link, now, out);
            }
        }
    }

    fn update_status(&mut self, link: &dyn RobotLink) {
        let link_status = link.state().status();
        if self.controller_error_since.is_some() {
            self.status = OutputStatus::ControllerError;
            return;
        }
        self.status = match self.status {
            // A failure stays the status until the link is up again.
            OutputStatus::ControllerError | OutputStatus::LinkLost
                if link_status != OutputStatus::Ok =>
            {
                self.status
            }
            _ => link_status,
        };
    }

    /// Makes one feedback: for `command` (None: a feedback without a command), with what the
    /// link replied, the extra header `flags` and the refusal.
    #[allow(clippy::too_many_arguments)]
    fn publish(
        &mut self,
        link: &dyn RobotLink,
        command: Option<&Command>,
        reply: Option<&LinkReply>,
        flags: HeaderFlags,
        refusal: Option<OutputRefusal>,
        now: u64,
        out: &mut StageOutput,
    ) {
        let mut fb = Feedback {
            output_mode: self.s.mode.code(),
            status: self.status.code(),
            hresult: self.last_hresult,
            refusal: refusal.map_or(0, OutputRefusal::code),
            ..Feedback::default()
        };
        if let Some(c) = command {
            fb.header = c.header;
            fb.command_count = c.command_count;
        }
        fb.header.flags |= flags.bits();
        let actual = match reply {
            Some(r) => {
                fb.header.timeline.t_out_sent_ns = r.t_sent_ns;
                fb.header.timeline.t_out_ack_ns = r.t_ack_ns;
                fb.hresult = r.hresult.0;
                r.actual.or_else(|| link.actual())
            }
            None => link.actual(),
        };
        actual_fields(&mut fb, actual, &self.s.arm.ik);
        if let Some(p) = self.reference.pose() {
            fb.reference_valid = 1;
            fb.T_D0_D6_reference = pose::to_rows(p);
        }
        fb.t_published_ns = now;
        self.last_feedback_ns = now;
        out.feedback.push(fb);
    }
}

/// The actual-pose fields of a feedback: the joints only when read back (`joints_valid`),
/// the FIG read with the pose (or the joints' own), −1 when unknown.
#[allow(non_snake_case)]
fn actual_fields(fb: &mut Feedback, actual: Option<ActualPose>, ik: &RobotIk) {
    fb.joints_valid = 0;
    fb.fig_actual = FIG_AUTO;
    let Some(actual) = actual else {
        fb.pose_valid = 0;
        return;
    };
    let Ok(T_D0_D6) = denso_p_to_pose(&actual.p) else {
        fb.pose_valid = 0;
        return;
    };
    fb.pose_valid = 1;
    fb.T_D0_D6_actual = pose::to_rows(&T_D0_D6);
    fb.p_actual = [
        actual.p.x_mm,
        actual.p.y_mm,
        actual.p.z_mm,
        actual.p.rx_deg,
        actual.p.ry_deg,
        actual.p.rz_deg,
    ];
    let q = actual.q_rad.filter(|q| q.iter().all(|v| v.is_finite()));
    if let Some(q) = q {
        fb.q_actual_rad = q;
        fb.joints_valid = 1;
    }
    fb.fig_actual = if (0..=FIG_ALL_BITS).contains(&actual.p.fig) {
        actual.p.fig
    } else {
        q.map_or(FIG_AUTO, |q| ik.fig_of(&q))
    };
    fb.t_feedback_ns = actual.t_ns;
}
