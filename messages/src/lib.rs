//! The wire of dynreg: every payload that crosses a process boundary, the service names and
//! the quality of service every process must open them with.
//!
//! Payloads are `#[repr(C)]`, fixed size and [`ZeroCopySend`] with an explicit type name, so a
//! process written in any language can open the same services. Enumerations travel as plain
//! `u32` codes (an out-of-range discriminant read from shared memory would be undefined
//! behaviour for a Rust enum); the typed views live beside them ([`Source`], [`GateState`],
//! [`GateMode`], [`Reasons`], ...).
//!
//! All times are `CLOCK_MONOTONIC` nanoseconds, all lengths millimetres, all angles radians,
//! except where a field name says otherwise (`_deg`).
//!
//! [`model`] turns a kinematic chain into the [`DigitizerModel`] acquisition publishes and
//! back into the chain registration computes with, so both use one conversion.
#![deny(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

mod codes;
pub mod model;
mod process;
pub mod qos;
pub mod service;
mod text;
mod truth;

pub use codes::*;
pub use text::Text;
pub use truth::{CompensationFlags, Truth, TruthKind};

/// Most joints any arm on the wire may have (the MicroScribe has up to 7 angles, the robot 6).
pub const MAX_JOINTS: usize = 8;

/// A rigid pose as the top three rows of its homogeneous matrix, row-major:
/// `[r11, r12, r13, x, r21, r22, r23, y, r31, r32, r33, z]`, translation in mm.
pub type PoseRows = [f64; 12];

/// The identity pose in [`PoseRows`] layout.
pub const POSE_IDENTITY: PoseRows = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];

/// When each stage touched a sample, in `CLOCK_MONOTONIC` nanoseconds (0 = not reached).
///
/// Every stage fills its own slots and copies the rest, so the last payload of a sample
/// carries its whole history. End-to-end lag is `t_out_sent_ns - t_sample_ns`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.Timeline")]
pub struct Timeline {
    /// Encoder read completed (for the MicroScribe: the last byte of the data packet arrived).
    pub t_sample_ns: u64,
    /// Acquisition handed the sample to shared memory.
    pub t_acq_send_ns: u64,
    /// Registration received it.
    pub t_reg_recv_ns: u64,
    /// Registration published the target computed from it.
    pub t_reg_send_ns: u64,
    /// The safety gate received the target.
    pub t_gate_recv_ns: u64,
    /// The safety gate published its command.
    pub t_gate_send_ns: u64,
    /// The output stage received the command.
    pub t_out_recv_ns: u64,
    /// The output stage handed the command to the socket (or, for `null`, finished with it).
    pub t_out_sent_ns: u64,
    /// The controller's reply arrived (0 when there is none).
    pub t_out_ack_ns: u64,
}

impl Timeline {
    /// The slot names, in pipeline order; the recording and `dynreg lag` use exactly these.
    pub const SLOT_NAMES: [&'static str; 9] = [
        "t_sample_ns",
        "t_acq_send_ns",
        "t_reg_recv_ns",
        "t_reg_send_ns",
        "t_gate_recv_ns",
        "t_gate_send_ns",
        "t_out_recv_ns",
        "t_out_sent_ns",
        "t_out_ack_ns",
    ];

    /// The slots in the order of [`Timeline::SLOT_NAMES`].
    pub fn slots(&self) -> [u64; 9] {
        [
            self.t_sample_ns,
            self.t_acq_send_ns,
            self.t_reg_recv_ns,
            self.t_reg_send_ns,
            self.t_gate_recv_ns,
            self.t_gate_send_ns,
            self.t_out_recv_ns,
            self.t_out_sent_ns,
            self.t_out_ack_ns,
        ]
    }

    /// End-to-end lag, encoder read to command on the wire, when both ends were stamped.
    pub fn end_to_end_ns(&self) -> Option<u64> {
        (self.t_sample_ns != 0 && self.t_out_sent_ns >= self.t_sample_ns)
            .then(|| self.t_out_sent_ns - self.t_sample_ns)
    }

    /// True when every stamped slot is no earlier than the stamped slot before it
    /// (`t_out_ack_ns` included; unstamped slots are skipped).
    pub fn is_monotonic(&self) -> bool {
        let mut last = 0;
        for t in self.slots() {
            if t == 0 {
                continue;
            }
            if t < last {
                return false;
            }
            last = t;
        }
        true
    }
}

/// The header every pipeline payload starts with.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.Header")]
pub struct Header {
    /// Sample number, set once by acquisition (starts at 1 per session) and copied downstream.
    pub seq: u64,
    /// Random id chosen when an acquisition process starts: a swap or restart is visible.
    pub session: u64,
    /// Which acquisition source produced the sample: a [`Source`] code.
    pub source: u32,
    /// [`HeaderFlags`] bits.
    pub flags: u32,
    /// When each stage touched this sample.
    pub timeline: Timeline,
}

/// One reading of the digitizer's encoders (`dynreg/joints`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.JointSample")]
pub struct JointSample {
    /// The common header.
    pub header: Header,
    /// How many entries of `q_rad` and `counts` are valid.
    pub n_joints: u32,
    /// Button and pedal bits as the device reports them.
    pub buttons: u32,
    /// [`SampleQuality`] bits: what the source knows is wrong with this sample.
    pub quality: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Joint angles, radians, after counts-per-revolution scaling (not yet DH offset or sign).
    pub q_rad: [f64; MAX_JOINTS],
    /// Raw unwrapped encoder counts, so a recording keeps what the device said.
    pub counts: [i64; MAX_JOINTS],
    /// The device's own timestamp, unwrapped, in ns (0 when the device has none).
    pub device_time_ns: u64,
}

/// The flange target registration computed for one sample (`dynreg/target`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[allow(non_snake_case)]
#[type_name("dynreg.Target")]
pub struct Target {
    /// The common header (copied from the joint sample).
    pub header: Header,
    /// `T_D0_D6*`: the flange pose that keeps the registered tool-in-implant relation.
    pub T_D0_D6: PoseRows,
    /// `T_D0_implant`: where the implant site (the jaw) is now, in the robot base.
    pub T_D0_implant: PoseRows,
    /// The digitizer joints the target was computed from (radians, as in the sample).
    pub q_digitizer_rad: [f64; MAX_JOINTS],
    /// Identity of the registration in use (0 = not registered: `T_D0_D6` is meaningless).
    pub registration_id: u64,
    /// [`TargetFlags`] bits.
    pub flags: u32,
    /// Index of the treatment-plan step applied (0 = the captured relation itself).
    pub plan_step: u32,
    /// [`SampleQuality`] bits of the joint sample the target was computed from (copied by
    /// registration): the gate holds on a sample that is not a fresh good reading.
    /// Recordings made before this field read it as 0.
    #[serde(default)]
    pub quality: u32,
    /// While a move along the plan is pending or under way ([`TargetFlags::PLANNED_MOVE`]):
    /// how far the drill tip still has to travel relative to the jaw, µm (0 otherwise).
    /// Recordings made before this field read it as 0.
    #[serde(default)]
    pub plan_remaining_um: u32,
    /// `T_D0_D6*` computed from the measured jaw pose, before any latency compensation: with
    /// compensation off (or not applied to this sample) equal to `T_D0_D6`. Recordings made
    /// before this field read it as the identity.
    #[serde(default = "pose_identity")]
    pub T_D0_D6_measured: PoseRows,
    /// [`CompensationFlags`] bits: what the latency compensation did (docs/tracking.md).
    #[serde(default)]
    pub compensation: u32,
    /// How far ahead `T_D0_D6` was predicted, µs of the sample's time (0 = not predicted).
    #[serde(default)]
    pub horizon_us: u32,
}

/// What the gate lets the robot do for one sample (`dynreg/command`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[allow(non_snake_case)]
#[type_name("dynreg.Command")]
pub struct Command {
    /// The common header (copied from the target; see [`HeaderFlags::SYNTHETIC`]).
    pub header: Header,
    /// [`GateState`] code after this decision.
    pub state: u32,
    /// [`GateMode`] code.
    pub mode: u32,
    /// [`Reasons`] bits active for this decision (why it holds, faults or limits).
    pub reasons: u32,
    /// Non-zero when the output may move the robot to `T_D0_D6` (state Tracking, or Holding
    /// at the last safe pose); zero means "send nothing".
    pub motion_allowed: u32,
    /// The flange pose to command: the target, or the last safe pose while holding.
    pub T_D0_D6: PoseRows,
    /// The same pose as a DENSO P value: X, Y, Z (mm), RX, RY, RZ (degrees).
    pub p_denso: [f64; 6],
    /// DENSO figure of the chosen inverse-kinematics branch.
    pub fig: i32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Robot joints of the inverse-kinematics solution checked, radians, in the controller's joint
    /// convention (the chain input: DH θ = sign · q + offset).
    pub q_robot_rad: [f64; 6],
    /// Counts the gate's commands, including synthetic ones (seq repeats while holding).
    pub command_count: u64,
    /// Registration the command was computed under.
    pub registration_id: u64,
}

/// The robot's reply to a command (`dynreg/feedback`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[allow(non_snake_case)]
#[type_name("dynreg.Feedback")]
pub struct Feedback {
    /// The header of the command this answers, with the output's timeline slots stamped.
    pub header: Header,
    /// [`OutputMode`] code of the output stage.
    pub output_mode: u32,
    /// [`OutputStatus`] code.
    pub status: u32,
    /// The controller's HRESULT for the last call (0 = S_OK).
    pub hresult: i32,
    /// Non-zero when `T_D0_D6_actual` and friends hold a pose read back from the robot.
    pub pose_valid: u32,
    /// The robot's actual flange pose, read back (or mirrored by the `null` sink).
    pub T_D0_D6_actual: PoseRows,
    /// The same as a DENSO P value: X, Y, Z (mm), RX, RY, RZ (degrees).
    pub p_actual: [f64; 6],
    /// The robot's actual joints, radians, controller joint convention, when known.
    pub q_actual_rad: [f64; 6],
    /// When the actual pose was read (monotonic ns).
    pub t_feedback_ns: u64,
    /// The command count this feedback answers.
    pub command_count: u64,
    /// [`OutputRefusal`] code: why the output refused to send this command (0 = not
    /// refused). A refused command moved nothing. Recordings made before this field read 0.
    #[serde(default)]
    pub refusal: u32,
    /// Non-zero when `T_D0_D6_reference` is valid.
    #[serde(default)]
    pub reference_valid: u32,
    /// The pose the output measures the next command's step from: the last pose it sent,
    /// or, after a (re)connect, the robot's actual pose read back. After a refusal the gate
    /// re-approaches from here.
    #[serde(default = "pose_identity")]
    pub T_D0_D6_reference: PoseRows,
    /// Non-zero when `q_actual_rad` holds the robot's joints read back (or mirrored by the
    /// `null` sink). Zero: the joints are unknown, whatever `q_actual_rad` holds; nothing may
    /// take them for the arm's. Recordings made before this field read 0.
    #[serde(default)]
    pub joints_valid: u32,
    /// The arm's DENSO figure (FIG) as read back with the actual pose (or computed from the
    /// joints read back); −1 when unknown. Recordings made before this field read −1.
    #[serde(default = "fig_unknown")]
    pub fig_actual: i32,
    /// When the output published this feedback (monotonic ns). The gate times the output's
    /// silence from here, not from when it next looked: it reads feedback only when a target
    /// wakes it. 0 in recordings made before this field (the gate then uses its arrival).
    #[serde(default)]
    pub t_published_ns: u64,
}

fn fig_unknown() -> i32 {
    -1
}

fn pose_identity() -> PoseRows {
    POSE_IDENTITY
}

/// A stage's heartbeat (`dynreg/status`), published at least every 100 ms.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.StageStatus")]
pub struct StageStatus {
    /// [`Stage`] code.
    pub stage: u32,
    /// The process id.
    pub pid: u32,
    /// When this heartbeat was sent (monotonic ns).
    pub t_ns: u64,
    /// Heartbeat counter of this process.
    pub beat: u64,
    /// The acquisition session the stage last saw.
    pub session: u64,
    /// Stage-specific state: the [`GateState`] code for the gate, an [`OutputStatus`] for the
    /// output, 0 elsewhere.
    pub state: u32,
    /// Active [`Reasons`] (the gate), or [`SampleQuality`] bits (acquisition).
    pub reasons: u32,
    /// [`GateMode`] for the gate, [`OutputMode`] for the output, [`Source`] for acquisition.
    pub mode: u32,
    /// [`Health`] code.
    pub health: u32,
    /// Samples handled since start.
    pub samples: u64,
    /// Periods that came too late and were skipped (acquisition's clock).
    pub late_periods: u64,
    /// Errors since start.
    pub errors: u64,
    /// The last seq handled.
    pub last_seq: u64,
    /// Measured sample rate over the last second, Hz.
    pub rate_hz: f64,
    /// Age of the newest input at heartbeat time, ns (`u64::MAX` when none yet).
    pub input_age_ns: u64,
    /// Registration in use (registration and gate), 0 elsewhere.
    pub registration_id: u64,
    /// Holds begun since start (the gate).
    pub holds: u64,
    /// CPU time this process has used since it started, ns (`CLOCK_PROCESS_CPUTIME_ID`):
    /// two heartbeats give its CPU share over the time between them. Recordings made
    /// before this field read it as 0.
    #[serde(default)]
    pub cpu_ns: u64,
    /// The nominal period of the samples this stage produces, ns: acquisition's configured
    /// sample period (a MicroScribe's whole-tick streaming period); 0 for the stages that
    /// follow their input. The lag report measures deadlines and jitter from it. Recordings
    /// made before this field read it as 0.
    #[serde(default)]
    pub period_ns: u64,
    /// A short human-readable note (UTF-8), e.g. the last error.
    pub detail: Text<64>,
    /// [`Scheduling`] code: normal, `SCHED_FIFO`, or refused (0 in recordings made before
    /// this field).
    #[serde(default)]
    pub scheduling: u32,
    /// The `SCHED_FIFO` priority when `scheduling` is `fifo`, else 0.
    #[serde(default)]
    pub rt_priority: u32,
}

/// An operator request (`dynreg/control/gate` and `dynreg/control/registration`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.ControlRequest")]
pub struct ControlRequest {
    /// [`ControlOp`] code.
    pub op: u32,
    /// Operation argument: a [`GateMode`] code for `SetMode`, a plan step for `Register`.
    pub arg: u32,
    /// Caller's token, echoed in the reply.
    pub token: u64,
    /// For `Arm`: the registration the operator means to arm (the id `dynreg status` and
    /// `dynreg register` print); the gate refuses when its newest target carries another.
    /// 0 = whichever the newest target carries (the reply names it).
    #[serde(default)]
    pub registration_id: u64,
    /// The requesting process's pid (as it reports itself; logged by the server).
    #[serde(default)]
    pub pid: u32,
    /// The requesting process's uid (as it reports itself; logged by the server).
    #[serde(default)]
    pub uid: u32,
    /// A pose the request carries (ops that take one say which frame it is, e.g. a plan
    /// placement or a calibration pose). Read only when `has_pose` is non-zero, so a request
    /// without one (all zeros) is never taken for a pose.
    #[serde(default)]
    pub pose: PoseRows,
    /// Non-zero when `pose` was set by the requester.
    #[serde(default)]
    pub has_pose: u32,
    /// Reserved, zero.
    #[serde(default)]
    pub reserved: u32,
    /// The network peer the request came from, for a requester that relays one (dynreg-igtl
    /// fills in the OpenIGTLink client's address and port); none for a local operator.
    /// Recorded with the request ([`RequestRecord`]). Requests from before this field read
    /// none.
    #[serde(default)]
    pub peer: Peer,
}

impl ControlRequest {
    /// A request for `op` with `token`, signed with this process's pid and uid (the server
    /// logs and records who asked); every other field zero, to be set by the caller.
    pub fn from_this_process(op: ControlOp, token: u64) -> Self {
        Self {
            op: op.code(),
            token,
            ..Self::default()
        }
        .signed_by_this_process()
    }

    /// This request with `pid` and `uid` set to this process's.
    pub fn signed_by_this_process(self) -> Self {
        let me = dynreg_bb::Identity::this_process();
        Self {
            pid: me.pid,
            uid: me.uid,
            ..self
        }
    }
}

/// The answer to a [`ControlRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.ControlReply")]
pub struct ControlReply {
    /// Non-zero when the request was carried out; zero for a refusal.
    pub accepted: u32,
    /// [`ReplyCode`]: what happened, typed (the message says it in words).
    #[serde(default)]
    pub code: u32,
    /// Reserved, zero.
    #[serde(default)]
    pub reserved: u32,
    /// [`GateState`] code after the request (gate), 0 from registration.
    pub state: u32,
    /// Active [`Reasons`] after the request.
    pub reasons: u32,
    /// [`GateMode`] code after the request.
    pub mode: u32,
    /// The echoed token.
    pub token: u64,
    /// Registration in use after the request.
    pub registration_id: u64,
    /// What happened, or why it was refused.
    pub message: Text<120>,
}

/// One row of a modified-DH table on the wire (the fields of `dynreg_kinematics::DhRow`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.DhRow")]
pub struct DhRowWire {
    /// α_{i-1}, rad.
    pub alpha_rad: f64,
    /// a_{i-1}, mm.
    pub a_mm: f64,
    /// d_i, mm.
    pub d_mm: f64,
    /// Added to `sign · q` to give θ_i, rad.
    pub theta_offset_rad: f64,
    /// +1 or −1.
    pub sign: f64,
    /// The MicroScribe's BETA tilt, rad (meaningful when `has_beta` is non-zero).
    pub beta_rad: f64,
    /// Lowest joint value, rad (meaningful when `has_limits` is non-zero).
    pub min_rad: f64,
    /// Highest joint value, rad.
    pub max_rad: f64,
    /// Non-zero when the row has a BETA tilt.
    pub has_beta: u32,
    /// Non-zero when the row has joint limits.
    pub has_limits: u32,
}

/// The digitizer's kinematic model that one acquisition session's joint samples are to be
/// read with (`dynreg/digitizer`): the arm's own table read at connect, or the configured
/// one. Acquisition publishes it before its first sample and again with every heartbeat, so
/// a restarted registration learns it within one heartbeat period; registration computes no
/// target from a sample whose session has no model.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.DigitizerModel")]
pub struct DigitizerModel {
    /// The common header: `session` and `source` of the samples it applies to; `seq` is the
    /// last sample sent before it (0 before the first); `t_acq_send_ns` is when it was sent.
    pub header: Header,
    /// Identifies the table (a hash of the rows, never 0): a saved registration remembers
    /// the model it was captured with.
    pub model_id: u64,
    /// [`ModelOrigin`] code.
    pub origin: u32,
    /// Rows in use (at most [`MAX_JOINTS`]).
    pub n_joints: u32,
    /// The DH rows, digitizer base to tip.
    pub rows: [DhRowWire; MAX_JOINTS],
    /// Encoder counts per revolution per joint (0 = no encoder on that joint).
    pub counts_per_rev: [u32; MAX_JOINTS],
    /// The device: product, model and serial as the arm reports them ("configured" for
    /// a table from the configuration).
    pub device: Text<64>,
}

impl DigitizerModel {
    /// The id of a table: FNV-1a over the bits of every row field, never 0.
    pub fn compute_id(rows: &[DhRowWire]) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut mix = |bits: u64| {
            for b in bits.to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        mix(rows.len() as u64);
        for r in rows {
            for v in [
                r.alpha_rad,
                r.a_mm,
                r.d_mm,
                r.theta_offset_rad,
                r.sign,
                if r.has_beta != 0 { r.beta_rad } else { 0.0 },
            ] {
                // +0.0 and -0.0 are the same table.
                mix((v + 0.0).to_bits());
            }
            mix(u64::from(r.has_beta != 0));
        }
        h.max(1)
    }

    /// The rows in use.
    pub fn rows(&self) -> &[DhRowWire] {
        &self.rows[..(self.n_joints as usize).min(MAX_JOINTS)]
    }
}

impl Default for DigitizerModel {
    fn default() -> Self {
        Self {
            header: Header::default(),
            model_id: 0,
            origin: 0,
            n_joints: 0,
            rows: [DhRowWire::default(); MAX_JOINTS],
            counts_per_rev: [0; MAX_JOINTS],
            device: Text::default(),
        }
    }
}

// Layout is part of the wire: a change here must be a deliberate, visible one.
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<Timeline>() == 72 && align_of::<Timeline>() == 8);
    assert!(size_of::<Header>() == 96 && align_of::<Header>() == 8);
    assert!(size_of::<JointSample>() == 96 + 16 + 64 + 64 + 8);
    assert!(size_of::<Target>() == 96 + 96 + 96 + 64 + 16 + 8 + 96 + 8);
    assert!(size_of::<Truth>() == 96 + 16 + 96 + 64 && align_of::<Truth>() == 8);
    assert!(size_of::<Command>() == 96 + 16 + 96 + 48 + 8 + 48 + 16);
    assert!(size_of::<Feedback>() == 96 + 16 + 96 + 48 + 48 + 16 + 8 + 96 + 8 + 8);
    assert!(size_of::<StageStatus>() == 8 + 24 + 16 + 32 + 32 + 16 + 64 + 8);
    assert!(size_of::<ControlRequest>() == 32 + 96 + 8 + 24);
    assert!(size_of::<ControlReply>() == 16 + 8 + 16 + 120);
    assert!(size_of::<DhRowWire>() == 64 + 8);
    assert!(size_of::<DigitizerModel>() == 96 + 16 + 8 * 72 + 32 + 64);
    assert!(align_of::<DigitizerModel>() == 8);
    assert!(align_of::<JointSample>() == 8 && align_of::<Target>() == 8);
    assert!(align_of::<Command>() == 8 && align_of::<Feedback>() == 8);
    assert!(align_of::<StageStatus>() == 8 && align_of::<ControlReply>() == 8);
};

impl Default for JointSample {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_joints: 0,
            buttons: 0,
            quality: 0,
            reserved: 0,
            q_rad: [0.0; MAX_JOINTS],
            counts: [0; MAX_JOINTS],
            device_time_ns: 0,
        }
    }
}

impl Default for Target {
    fn default() -> Self {
        Self {
            header: Header::default(),
            T_D0_D6: POSE_IDENTITY,
            T_D0_implant: POSE_IDENTITY,
            q_digitizer_rad: [0.0; MAX_JOINTS],
            registration_id: 0,
            flags: 0,
            plan_step: 0,
            quality: 0,
            plan_remaining_um: 0,
            T_D0_D6_measured: POSE_IDENTITY,
            compensation: 0,
            horizon_us: 0,
        }
    }
}

impl Default for Command {
    fn default() -> Self {
        Self {
            header: Header::default(),
            state: GateState::Disarmed as u32,
            mode: GateMode::Track as u32,
            reasons: 0,
            motion_allowed: 0,
            T_D0_D6: POSE_IDENTITY,
            p_denso: [0.0; 6],
            fig: -1,
            reserved: 0,
            q_robot_rad: [0.0; 6],
            command_count: 0,
            registration_id: 0,
        }
    }
}

impl Default for Feedback {
    fn default() -> Self {
        Self {
            header: Header::default(),
            output_mode: OutputMode::Null as u32,
            status: OutputStatus::Idle as u32,
            hresult: 0,
            pose_valid: 0,
            T_D0_D6_actual: POSE_IDENTITY,
            p_actual: [0.0; 6],
            q_actual_rad: [0.0; 6],
            t_feedback_ns: 0,
            command_count: 0,
            refusal: 0,
            reference_valid: 0,
            T_D0_D6_reference: POSE_IDENTITY,
            joints_valid: 0,
            fig_actual: -1,
            t_published_ns: 0,
        }
    }
}

impl StageStatus {
    /// The process's CPU share, % of one core, between an `earlier` heartbeat of the same
    /// process and this one; `None` when no time passed or either carries no CPU time.
    pub fn cpu_share_pct(&self, earlier: &Self) -> Option<f64> {
        (self.t_ns > earlier.t_ns && earlier.cpu_ns != 0 && self.cpu_ns != 0).then(|| {
            self.cpu_ns.saturating_sub(earlier.cpu_ns) as f64 * 100.0
                / (self.t_ns - earlier.t_ns) as f64
        })
    }

    /// How it is scheduled, as `dynreg status` and the operator page show it: `fifo 30`,
    /// `normal`, `refused`, or `?` for a code this build does not know.
    pub fn scheduling_text(&self) -> String {
        match Scheduling::from_code(self.scheduling) {
            Some(Scheduling::Fifo) => format!("fifo {}", self.rt_priority),
            Some(s) => s.name().into(),
            None => "?".into(),
        }
    }

    /// The age of its newest input when it sent this heartbeat, ms (`None`: no input yet).
    pub fn input_age_ms(&self) -> Option<f64> {
        (self.input_age_ns != u64::MAX).then(|| self.input_age_ns as f64 / 1e6)
    }
}

impl Default for StageStatus {
    fn default() -> Self {
        Self {
            stage: 0,
            pid: 0,
            t_ns: 0,
            beat: 0,
            session: 0,
            state: 0,
            reasons: 0,
            mode: 0,
            health: Health::Starting as u32,
            samples: 0,
            late_periods: 0,
            errors: 0,
            last_seq: 0,
            rate_hz: 0.0,
            input_age_ns: u64::MAX,
            registration_id: 0,
            holds: 0,
            cpu_ns: 0,
            period_ns: 0,
            detail: Text::default(),
            scheduling: Scheduling::Normal as u32,
            rt_priority: 0,
        }
    }
}

// ---- The audit trail (issue 18): control requests and their replies, recorded. ----

/// A network peer (address and port) a request was relayed from; `family` 0 = none.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.Peer")]
pub struct Peer {
    /// The address: IPv4 in the first 4 bytes, or IPv6 in all 16.
    pub addr: [u8; 16],
    /// The port.
    pub port: u16,
    /// 0 = no peer, 4 = IPv4, 6 = IPv6.
    pub family: u16,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Peer {
    /// The peer at `addr`.
    pub fn of(addr: std::net::SocketAddr) -> Self {
        let mut peer = Peer {
            port: addr.port(),
            ..Peer::default()
        };
        match addr.ip() {
            std::net::IpAddr::V4(ip) => {
                peer.addr[..4].copy_from_slice(&ip.octets());
                peer.family = 4;
            }
            std::net::IpAddr::V6(ip) => {
                peer.addr = ip.octets();
                peer.family = 6;
            }
        }
        peer
    }

    /// The address and port, `None` when there is no peer (or the family is unknown).
    pub fn socket_addr(&self) -> Option<std::net::SocketAddr> {
        let ip = match self.family {
            4 => std::net::IpAddr::from([self.addr[0], self.addr[1], self.addr[2], self.addr[3]]),
            6 => std::net::IpAddr::from(self.addr),
            _ => return None,
        };
        Some(std::net::SocketAddr::new(ip, self.port))
    }
}

/// One control request as its server answered it (`<instance>/requests`): what was asked,
/// by whom (the pid iceoryx2 records for the client's node, the uid it reports, the network
/// peer a relay names) and what it was told. Every control server publishes one per request
/// from the one helper that answers requests (`dynreg_runtime::ControlServer::serve`), so
/// no operation can go unrecorded; the recorder writes them to the recording's `requests`
/// channel.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.RequestRecord")]
pub struct RequestRecord {
    /// When the reply was sent, monotonic ns.
    pub t_ns: u64,
    /// Counts the requests this server process answered (1 = its first): a lost record is
    /// a gap.
    pub seq: u64,
    /// Which control service answered: 1 gate, 2 registration
    /// ([`service::ControlService::code`]).
    pub service: u32,
    /// The pid of the server that answered.
    pub server_pid: u32,
    /// The request as served (its `pid` is the one iceoryx2 records for the client's node).
    pub request: ControlRequest,
    /// The reply sent.
    pub reply: ControlReply,
}

const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<Peer>() == 24);
    assert!(size_of::<RequestRecord>() == 24 + 160 + 160 && align_of::<RequestRecord>() == 8);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heartbeat_says_its_scheduling_and_input_age_as_people_read_them() {
        let mut b = StageStatus {
            scheduling: Scheduling::Fifo.code(),
            rt_priority: 30,
            ..StageStatus::default()
        };
        assert_eq!(b.scheduling_text(), "fifo 30");
        b.scheduling = Scheduling::Refused.code();
        assert_eq!(b.scheduling_text(), "refused");
        b.scheduling = 99;
        assert_eq!(b.scheduling_text(), "?");
        assert_eq!(b.input_age_ms(), None);
        b.input_age_ns = 2_500_000;
        assert_eq!(b.input_age_ms(), Some(2.5));
    }

    #[test]
    fn a_request_from_this_process_carries_its_pid_and_uid() {
        let me = dynreg_bb::Identity::this_process();
        let r = ControlRequest::from_this_process(ControlOp::Arm, 42);
        assert_eq!((r.op, r.token), (ControlOp::Arm.code(), 42));
        assert_eq!((r.pid, r.uid), (me.pid, me.uid));
        assert_eq!(
            ControlRequest {
                pid: 0,
                uid: 0,
                ..r
            },
            ControlRequest {
                op: ControlOp::Arm.code(),
                token: 42,
                ..ControlRequest::default()
            },
            "nothing else is set"
        );
        let signed = ControlRequest {
            arg: 3,
            ..ControlRequest::default()
        }
        .signed_by_this_process();
        assert_eq!((signed.arg, signed.pid, signed.uid), (3, me.pid, me.uid));
    }
}
