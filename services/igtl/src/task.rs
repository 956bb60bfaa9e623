//! The server's logic without sockets or shared memory, built like a copper-rs task:
//! [`IgtlTask::new`] with its configuration, then [`IgtlTask::process`] on every tick with
//! what arrived (the pipeline's newest payloads, the clients' messages) and the time; it
//! says what to send and what to forward. A pure function of its input and `now`, tested
//! with a mock clock.
//!
//! What it sends, at most once per period (`[igtl] rate_hz`), each only when a newer sample
//! arrived since the last period (a stopped pipeline shows as a still pose and the STATUS):
//! - the implant target `T_D0_implant` (registration's `Target`), device `ImplantTarget`;
//! - the commanded drill tip `T_D0_D6 · T_D6_tool` of the gate's newest command that lets
//!   the robot move, device `DrillCommanded`;
//! - the actual drill tip `T_D0_D6_actual · T_D6_tool` (the output's feedback), device
//!   `DrillActual`;
//! - the gate's state as a STATUS, device `GateStatus`, when it changes, every second, and
//!   at once to a new client ([`crate::status`]).
//!
//! All in the robot base D0, mm. `MESSAGE_ID` is the low 32 bits of the payload's `seq`;
//! `TIMESTAMP` the Unix time of its stamp (`t_sample_ns`, `t_gate_send_ns`, `t_feedback_ns`).
//!
//! A TRANSFORM received for the plan device (`ImplantPlan`) is a plan-update request: the
//! newest one is forwarded to registration at most every [`PLAN_MIN_INTERVAL_NS`]
//! (3D Slicer sends one per edit while a node is dragged), carrying the client's TCP peer
//! ([`PlanUpdate::request`]). Registration vets it: refused unless `[igtl] accept_plans` is
//! on, refused beyond `max_plan_change_mm` / `_deg`, otherwise kept as a proposal that no
//! target uses until an operator accepts it at the console (`dynreg plan accept`). Its
//! answer goes back to that client as a STATUS of the plan device. Nothing else a client
//! sends has any effect.

#![allow(non_snake_case)]

use dynreg_kinematics::{Pose, pose};
use dynreg_messages::{
    Command, ControlOp, ControlReply, ControlRequest, Feedback, GateMode, GateState, Peer,
    PoseRows, ProcessKind, Reasons, ReplyCode, StageStatus, Target, TargetFlags,
};

use crate::frame::Frame;
use crate::poses::{matrix_from_rows, rows_from_matrix};
use crate::status::{GateKnown, code, gate_status};
use crate::wire::{Content, DeviceName, Message, Name, Status, timestamp_from_unix_ns};

/// A connected client, as the socket layer numbers them.
pub type ClientId = u64;

/// The shortest time between two plan updates forwarded to registration.
pub const PLAN_MIN_INTERVAL_NS: u64 = 200_000_000;

/// After this long without a command or a gate heartbeat, the gate's state is unknown.
pub const GATE_SILENT_AFTER_NS: u64 = 500_000_000;

/// The STATUS is repeated this often even when nothing changes.
pub const STATUS_REPEAT_NS: u64 = 1_000_000_000;

/// The device names (`[igtl.devices]`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Devices {
    /// `T_D0_implant`.
    pub target: DeviceName,
    /// The commanded drill tip.
    pub commanded: DeviceName,
    /// The actual drill tip.
    pub actual: DeviceName,
    /// The gate's STATUS.
    pub status: DeviceName,
    /// The plan a client sends (`T_M6_implant`).
    pub plan: DeviceName,
}

/// What the task is made with.
#[derive(Debug, Clone)]
pub struct TaskConfig {
    /// Device names.
    pub devices: Devices,
    /// The period of the streams, ns (1 / `rate_hz`).
    pub period_ns: u64,
    /// `T_D6_tool`: the drill tip in the wrist frame (`[cell]`).
    pub T_D6_tool: Pose,
    /// Whether a plan TRANSFORM is forwarded to registration at all.
    pub plan_updates: bool,
}

/// One tick's input.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// Now, `CLOCK_MONOTONIC` ns (the clock of every stamp on the wire).
    pub now_ns: u64,
    /// Now, Unix time ns (for OpenIGTLink's timestamps).
    pub unix_ns: u64,
    /// Targets received since the last tick, oldest first.
    pub targets: &'a [Target],
    /// Commands received since the last tick.
    pub commands: &'a [Command],
    /// Feedback received since the last tick.
    pub feedback: &'a [Feedback],
    /// Heartbeats received since the last tick.
    pub heartbeats: &'a [StageStatus],
    /// Messages the clients sent since the last tick.
    pub received: &'a [(ClientId, Message)],
    /// Clients connected since the last tick.
    pub new_clients: &'a [ClientId],
}

/// Why a client's message had no effect.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ignored {
    /// A plan TRANSFORM while `[igtl] plan_updates` is false.
    PlanUpdatesOff,
    /// A newer plan from the same or another client replaced it before it was forwarded.
    Superseded,
    /// Not the plan device, or not a TRANSFORM: dynreg takes nothing else from a client.
    NotAPlan {
        /// The message's type.
        type_name: String,
        /// Its device name.
        device: String,
    },
}

/// What the shell logs.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// A plan TRANSFORM arrived (forwarded when [`Output::plan_update`] carries it).
    PlanReceived {
        /// From whom.
        client: ClientId,
    },
    /// A client's message was not acted on.
    Ignored {
        /// From whom.
        client: ClientId,
        /// Why.
        why: Ignored,
    },
    /// A pipeline pose that is not rigid: not sent.
    BadPose {
        /// Which stream.
        device: DeviceName,
        /// What was wrong.
        detail: String,
    },
}

/// A plan-update for registration: `T_M6_implant` as the client sent it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanUpdate {
    /// Who sent it (the answer goes back there).
    pub client: ClientId,
    /// The pose, row-major, mm.
    pub pose: PoseRows,
}

impl PlanUpdate {
    /// The plan-update request for registration: the pose, and who sent it (`peer`, the
    /// client's TCP address when it is still connected; `pid`/`uid` this process's), so
    /// registration logs, answers and records the sender.
    pub fn request(
        &self,
        peer: Option<std::net::SocketAddr>,
        pid: u32,
        uid: u32,
        token: u64,
    ) -> ControlRequest {
        ControlRequest {
            op: ControlOp::PlanUpdate.code(),
            token,
            pid,
            uid,
            pose: self.pose,
            has_pose: 1,
            peer: peer.map(Peer::of).unwrap_or_default(),
            ..ControlRequest::default()
        }
    }
}

/// One tick's output.
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// Frames for every client.
    pub broadcast: Vec<Frame>,
    /// Frames for one client.
    pub to_client: Vec<(ClientId, Frame)>,
    /// A plan-update to forward to registration now.
    pub plan_update: Option<PlanUpdate>,
    /// What happened, for the log.
    pub notes: Vec<Note>,
}

impl Output {
    /// Empties it for the next tick (keeps the allocations).
    pub fn clear(&mut self) {
        self.broadcast.clear();
        self.to_client.clear();
        self.plan_update = None;
        self.notes.clear();
    }
}

/// Registration's answer to a forwarded plan-update.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanAnswer {
    /// It answered.
    Reply(ControlReply),
    /// It did not (not running, or too slow): the text says why.
    NoAnswer(String),
}

/// The newest payload of a stream and whether it is new since the last period.
#[derive(Debug, Clone, Copy)]
struct Newest<T> {
    value: Option<T>,
    fresh: bool,
}

impl<T> Default for Newest<T> {
    fn default() -> Self {
        Self {
            value: None,
            fresh: false,
        }
    }
}

impl<T: Copy> Newest<T> {
    fn offer(&mut self, v: T) {
        self.value = Some(v);
        self.fresh = true;
    }

    fn take_fresh(&mut self) -> Option<T> {
        let fresh = core::mem::take(&mut self.fresh);
        self.value.filter(|_| fresh)
    }
}

#[derive(Debug, Clone, Copy)]
struct HeardGate {
    state: Option<GateState>,
    mode: Option<GateMode>,
    reasons: Reasons,
    at_ns: u64,
}

/// The OpenIGTLink server's state.
#[derive(Debug)]
pub struct IgtlTask {
    config: TaskConfig,
    target: Newest<Target>,
    commanded: Newest<Command>,
    actual: Newest<Feedback>,
    from_commands: Option<HeardGate>,
    from_heartbeats: Option<HeardGate>,
    next_due_ns: u64,
    last_status: Option<(u16, i64, String)>,
    last_status_ns: u64,
    /// Commands since the last STATUS, and how many of them the limiter slowed.
    commands_since_status: u64,
    limited_since_status: u64,
    status_to_new: Vec<ClientId>,
    pending_plan: Option<PlanUpdate>,
    last_forward_ns: Option<u64>,
    messages_sent: u64,
}

impl IgtlTask {
    /// A task with `config`.
    pub fn new(config: TaskConfig) -> Self {
        Self {
            config,
            target: Newest::default(),
            commanded: Newest::default(),
            actual: Newest::default(),
            from_commands: None,
            from_heartbeats: None,
            next_due_ns: 0,
            last_status: None,
            last_status_ns: 0,
            commands_since_status: 0,
            limited_since_status: 0,
            status_to_new: Vec::new(),
            pending_plan: None,
            last_forward_ns: None,
            messages_sent: 0,
        }
    }

    /// Messages produced so far (each broadcast frame counts once).
    pub fn messages_sent(&self) -> u64 {
        self.messages_sent
    }

    /// One tick: takes in `input`, fills `output` (which the caller cleared).
    pub fn process(&mut self, input: &Input<'_>, output: &mut Output) {
        let now = input.now_ns;
        for t in input.targets {
            // A target without a valid implant pose (no digitizer model, bad joints) says
            // nothing about where the jaw is.
            let flags = TargetFlags(t.flags);
            if !flags.intersects(TargetFlags::NO_MODEL | TargetFlags::INVALID_INPUT) {
                self.target.offer(*t);
            }
        }
        for c in input.commands {
            self.commands_since_status += 1;
            if Reasons(c.reasons).intersects(Reasons::LIMITER) {
                self.limited_since_status += 1;
            }
            self.from_commands = Some(HeardGate {
                state: GateState::from_code(c.state),
                mode: GateMode::from_code(c.mode),
                reasons: Reasons(c.reasons),
                at_ns: now,
            });
            // Only a command that lets the robot move has a meaningful pose.
            if c.motion_allowed != 0 {
                self.commanded.offer(*c);
            }
        }
        for f in input.feedback {
            if f.pose_valid != 0 {
                self.actual.offer(*f);
            }
        }
        for h in input.heartbeats {
            if h.stage == ProcessKind::Safety.code() {
                self.from_heartbeats = Some(HeardGate {
                    state: GateState::from_code(h.state),
                    mode: GateMode::from_code(h.mode),
                    reasons: Reasons(h.reasons),
                    at_ns: now,
                });
            }
        }
        self.status_to_new.extend_from_slice(input.new_clients);
        self.take_plans(input, output);
        if now < self.next_due_ns {
            return;
        }
        // Keep the phase; after a stall start afresh rather than burst.
        self.next_due_ns =
            if self.next_due_ns == 0 || now >= self.next_due_ns + self.config.period_ns {
                now + self.config.period_ns
            } else {
                self.next_due_ns + self.config.period_ns
            };
        self.stream(input, output);
        self.status(input, output);
    }

    fn take_plans(&mut self, input: &Input<'_>, output: &mut Output) {
        for (client, message) in input.received {
            match &message.content {
                Content::Transform(m) if message.device == self.config.devices.plan => {
                    if !self.config.plan_updates {
                        output.notes.push(Note::Ignored {
                            client: *client,
                            why: Ignored::PlanUpdatesOff,
                        });
                        let status = Status {
                            code: code::CONFIG_ERROR,
                            subcode: 0,
                            error_name: Name::new("plan-updates-off").unwrap_or_default(),
                            message: "plan updates are off ([igtl] plan_updates = false)".into(),
                        };
                        let frame = frame_of(&self.config.devices.plan, &status, input.unix_ns);
                        output.to_client.push((*client, frame));
                        continue;
                    }
                    if let Some(old) = self.pending_plan.take() {
                        output.notes.push(Note::Ignored {
                            client: old.client,
                            why: Ignored::Superseded,
                        });
                    }
                    output.notes.push(Note::PlanReceived { client: *client });
                    self.pending_plan = Some(PlanUpdate {
                        client: *client,
                        pose: rows_from_matrix(m),
                    });
                }
                // A client's question for the state (the standard query): answered at the
                // next status, to it alone.
                Content::Other { type_name, .. } if type_name.as_str() == "GET_STATUS" => {
                    self.status_to_new.push(*client);
                }
                other => output.notes.push(Note::Ignored {
                    client: *client,
                    why: Ignored::NotAPlan {
                        type_name: other.type_name().to_owned(),
                        device: message.device.as_str().to_owned(),
                    },
                }),
            }
        }
        let now = input.now_ns;
        let may_forward = self
            .last_forward_ns
            .is_none_or(|t| now >= t + PLAN_MIN_INTERVAL_NS);
        if may_forward && let Some(plan) = self.pending_plan.take() {
            self.last_forward_ns = Some(now);
            output.plan_update = Some(plan);
        }
    }

    /// The STATUS frame (of the plan device) that tells the client registration's answer.
    pub fn plan_answer(&self, answer: &PlanAnswer, unix_ns: u64) -> Frame {
        let status = match answer {
            PlanAnswer::Reply(reply) => {
                let code_of = ReplyCode::from_code(reply.code);
                let status_code = match code_of {
                    Some(c) if c.is_accepted() => code::OK,
                    Some(ReplyCode::Tracking) => code::NOT_READY,
                    Some(ReplyCode::NotRigid | ReplyCode::PlanChangeTooLarge) => code::INVALID,
                    Some(ReplyCode::PlansNotAccepted) => code::DISABLED,
                    _ => code::UNKNOWN_ERROR,
                };
                Status {
                    code: status_code,
                    subcode: i64::from(reply.code),
                    error_name: Name::new(code_of.map_or("unknown-reply", |c| c.name()))
                        .unwrap_or_default(),
                    message: reply.message.as_str().to_owned(),
                }
            }
            PlanAnswer::NoAnswer(why) => Status {
                code: code::TIME_OUT,
                subcode: 0,
                error_name: Name::new("no-answer").unwrap_or_default(),
                message: why.replace('\0', " "),
            },
        };
        let message = Message {
            version: 2,
            device: self.config.devices.plan.clone(),
            timestamp: timestamp_from_unix_ns(unix_ns),
            message_id: 0,
            content: Content::Status(status),
        };
        frame(&message)
    }

    fn stream(&mut self, input: &Input<'_>, output: &mut Output) {
        let tool = self.config.T_D6_tool;
        if let Some(t) = self.target.take_fresh() {
            let device = self.config.devices.target.clone();
            let stamp = t.header.timeline.t_sample_ns;
            self.transform(
                input,
                output,
                device,
                &t.T_D0_implant,
                None,
                t.header.seq,
                stamp,
            );
        }
        if let Some(c) = self.commanded.take_fresh() {
            let device = self.config.devices.commanded.clone();
            let stamp = c.header.timeline.t_gate_send_ns;
            self.transform(
                input,
                output,
                device,
                &c.T_D0_D6,
                Some(tool),
                c.header.seq,
                stamp,
            );
        }
        if let Some(f) = self.actual.take_fresh() {
            let device = self.config.devices.actual.clone();
            self.transform(
                input,
                output,
                device,
                &f.T_D0_D6_actual,
                Some(tool),
                f.header.seq,
                f.t_feedback_ns,
            );
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn transform(
        &mut self,
        input: &Input<'_>,
        output: &mut Output,
        device: DeviceName,
        rows: &PoseRows,
        then: Option<Pose>,
        seq: u64,
        stamp_ns: u64,
    ) {
        let rows = match then {
            None => *rows,
            Some(T_D6_tool) => match pose::from_rows(rows) {
                Ok(T_D0_D6) => pose::to_rows(&(T_D0_D6 * T_D6_tool)),
                Err(e) => {
                    output.notes.push(Note::BadPose {
                        device,
                        detail: e.to_string(),
                    });
                    return;
                }
            },
        };
        if rows.iter().any(|v| !v.is_finite()) {
            output.notes.push(Note::BadPose {
                device,
                detail: "non-finite value".into(),
            });
            return;
        }
        let message = Message {
            version: 2,
            device,
            timestamp: timestamp_from_unix_ns(unix_of(input, stamp_ns)),
            message_id: seq as u32,
            content: Content::Transform(matrix_from_rows(&rows)),
        };
        output.broadcast.push(frame(&message));
        self.messages_sent += 1;
    }

    fn gate_known(&self, now_ns: u64) -> GateKnown {
        let newest = [self.from_commands, self.from_heartbeats]
            .into_iter()
            .flatten()
            .max_by_key(|h| h.at_ns);
        match newest {
            Some(h) if now_ns.saturating_sub(h.at_ns) < GATE_SILENT_AFTER_NS => GateKnown::Heard {
                state: h.state,
                mode: h.mode,
                reasons: h.reasons,
            },
            Some(h) => GateKnown::Silent {
                for_ns: now_ns.saturating_sub(h.at_ns),
            },
            None => GateKnown::Silent { for_ns: u64::MAX },
        }
    }

    fn status(&mut self, input: &Input<'_>, output: &mut Output) {
        let now = input.now_ns;
        let status = gate_status(self.gate_known(now));
        let key = (
            status.code,
            status.subcode,
            status.error_name.as_str().to_owned(),
        );
        let changed = self.last_status.as_ref() != Some(&key);
        let repeat = now >= self.last_status_ns + STATUS_REPEAT_NS;
        if changed || repeat {
            let mut status = status;
            if self.commands_since_status > 0 {
                let share =
                    100.0 * self.limited_since_status as f64 / self.commands_since_status as f64;
                let since_ms = now.saturating_sub(self.last_status_ns) / 1_000_000;
                status.message = if self.last_status_ns == 0 {
                    format!("{}; limiter {share:.0}% of the commands", status.message)
                } else {
                    format!(
                        "{}; limiter {share:.0}% of the commands in the last {since_ms} ms",
                        status.message
                    )
                };
            }
            self.commands_since_status = 0;
            self.limited_since_status = 0;
            output
                .broadcast
                .push(self.frame_status(&status, input.unix_ns));
            self.messages_sent += 1;
            self.last_status = Some(key);
            self.last_status_ns = now;
            self.status_to_new.clear();
        } else {
            for client in self.status_to_new.drain(..) {
                output.to_client.push((
                    client,
                    frame_of(&self.config.devices.status, &status, input.unix_ns),
                ));
            }
        }
    }

    fn frame_status(&self, status: &Status, unix_ns: u64) -> Frame {
        frame_of(&self.config.devices.status, status, unix_ns)
    }
}

fn frame_of(device: &DeviceName, status: &Status, unix_ns: u64) -> Frame {
    let message = Message {
        version: 2,
        device: device.clone(),
        timestamp: timestamp_from_unix_ns(unix_ns),
        message_id: 0,
        content: Content::Status(status.clone()),
    };
    frame(&message)
}

/// `message` in both header versions. Only a content the encoder refuses fails (a STATUS
/// message with a NUL, a device name too long): dynreg builds neither, and an empty frame
/// is queued for no client rather than corrupting its stream.
fn frame(message: &Message) -> Frame {
    Frame::encode(message).unwrap_or_else(|_| Frame::empty())
}

/// The Unix time of monotonic stamp `t_ns` (now when unstamped or in the future).
fn unix_of(input: &Input<'_>, t_ns: u64) -> u64 {
    if t_ns == 0 || t_ns > input.now_ns {
        input.unix_ns
    } else {
        input.unix_ns.saturating_sub(input.now_ns - t_ns)
    }
}
