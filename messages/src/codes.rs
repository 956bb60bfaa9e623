//! Typed views of the `u32` codes and bit sets carried on the wire.

use core::fmt;

/// Defines a `u32`-coded enum with a checked conversion and a stable lowercase name.
macro_rules! wire_enum {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $code),+
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The variant for a wire code, or `None` for an unknown code.
            pub fn from_code(code: u32) -> Option<Self> {
                match code {
                    $($code => Some($name::$variant),)+
                    _ => None,
                }
            }

            /// The wire code.
            pub fn code(self) -> u32 {
                self as u32
            }

            /// The stable name used on the command line, in logs and in recordings.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }

            /// The variant with this [`name`](Self::name).
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.name() == name)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

wire_enum! {
    /// Which acquisition source produced a sample.
    Source {
        /// A simulated digitizer driven by a motion profile.
        Sim = 1 => "sim",
        /// A real (or emulated) MicroScribe over serial HCI.
        Microscribe = 2 => "microscribe",
        /// A recording played back.
        Replay = 3 => "replay",
    }
}

wire_enum! {
    /// The gate's state.
    GateState {
        /// Nothing moves until an operator arms.
        Disarmed = 1 => "disarmed",
        /// The robot follows the target.
        Tracking = 2 => "tracking",
        /// The robot is told to stay at the last safe pose.
        Holding = 3 => "holding",
        /// Latched: nothing moves until an operator resets with the cause gone.
        Faulted = 4 => "faulted",
    }
}

wire_enum! {
    /// How the gate follows the jaw.
    GateMode {
        /// Follow continuously within speed, acceleration and step limits.
        Track = 1 => "track",
        /// Hold on motion; resume from the new pose once the jaw has been still.
        StopAndReplan = 2 => "stop-and-replan",
    }
}

wire_enum! {
    /// How the output stage talks to the robot.
    OutputMode {
        /// No robot: commands are stamped and mirrored as feedback (lag runs).
        Null = 1 => "null",
        /// The paper's way: overwrite the P-type variable P0 every cycle.
        Variable = 2 => "variable",
        /// DENSO b-CAP slave mode: slvMove on the controller's 8 ms cycle.
        Slave = 3 => "slave",
    }
}

wire_enum! {
    /// Where a [`DigitizerModel`](crate::DigitizerModel)'s table came from.
    ModelOrigin {
        /// `[digitizer]` of the configuration (a simulated arm, or a pinned table).
        Configured = 1 => "configured",
        /// The arm's own parameters, read at connect.
        Arm = 2 => "arm",
        /// A recording, played back.
        Recording = 3 => "recording",
    }
}

wire_enum! {
    /// The output stage's link to the robot.
    OutputStatus {
        /// Not commanding (nothing allowed yet, or shut down).
        Idle = 1 => "idle",
        /// Connected and commanding.
        Ok = 2 => "ok",
        /// Connecting or reconnecting.
        Connecting = 3 => "connecting",
        /// The controller answered with an error.
        ControllerError = 4 => "controller-error",
        /// The link is lost (timeout, closed socket).
        LinkLost = 5 => "link-lost",
    }
}

wire_enum! {
    /// Why the output refused a command (`Feedback::refusal`; 0 = not refused). A refused
    /// command moves nothing; the gate re-approaches from the feedback's reference pose.
    OutputRefusal {
        /// A pose value, joint or the DENSO P is NaN or infinite.
        NotFinite = 1 => "not-finite",
        /// The gate stamped it longer ago than `output.max_command_age_ms`.
        TooOld = 2 => "too-old",
        /// Stamped in the future, or not stamped (0).
        BadStamp = 3 => "bad-stamp",
        /// Farther from the last pose sent than the step and speed limits allow.
        StepFromSent = 4 => "step-from-sent",
        /// After a (re)connect: farther from the robot's actual pose than one step.
        StepFromActual = 5 => "step-from-actual",
        /// After a (re)connect: the robot's actual pose has not been read back yet.
        NoActualPose = 6 => "no-actual-pose",
        /// The command's FIG is not the arm's (another shoulder, elbow or wrist branch, or
        /// FIG −1: the controller would choose), or names bits no figure has.
        FigMismatch = 7 => "fig-mismatch",
        /// A joint of the command (its inverse kinematics in its FIG, nearest the last
        /// joints sent) moves faster than `output.max_joint_speed_deg_s` allows.
        JointStep = 8 => "joint-step",
        /// The command has no inverse solution within the robot's joint limits (in its FIG).
        JointLimit = 9 => "joint-limit",
        /// The flange position leaves the output's own workspace box (`output.envelope`).
        OutsideEnvelope = 10 => "outside-envelope",
        /// The commands on the wire would travel faster than `gate.max_speed_*` over some
        /// window (the sliding bound, with its fixed tolerance spent).
        SpeedBound = 11 => "speed-bound",
        /// The arm's joints and figure are not known (nothing read back): joint space
        /// cannot be vetted, nothing is sent.
        UnknownJoints = 12 => "unknown-joints",
    }
}

wire_enum! {
    /// What an operator request did, typed (`ControlReply::code`); the reply's message says
    /// it in words with the details. Codes 1-99 are acceptances, 100 and up refusals.
    ReplyCode {
        /// Disarmed → Tracking (or Holding until a hold reason clears).
        Armed = 1 => "armed",
        /// Already armed with this registration: nothing changed.
        AlreadyArmed = 2 => "already-armed",
        /// An operator hold (or a registration change) was released.
        Released = 3 => "released",
        /// Holding at the last safe pose until arm.
        Held = 4 => "held",
        /// Disarmed.
        Disarmed = 5 => "disarmed",
        /// Was not armed: nothing changed.
        AlreadyDisarmed = 6 => "already-disarmed",
        /// Faulted → Disarmed.
        Reset = 7 => "reset",
        /// Not faulted: nothing to reset.
        NotFaulted = 8 => "not-faulted",
        /// The gate mode was set.
        ModeSet = 9 => "mode-set",
        /// A query: the state, unchanged.
        Report = 10 => "report",
        /// A registration was captured and saved.
        Registered = 11 => "registered",
        /// The treatment-plan step was selected.
        PlanStepSet = 12 => "plan-step-set",
        /// A plan from the network (`plan-update` with `[igtl] accept_plans` on) was kept as
        /// a proposal: nothing uses it until an operator accepts it (`dynreg plan accept`).
        PlanProposed = 31 => "plan-proposed",
        /// `plan-show`: the pending proposal (or that there is none), unchanged.
        PlanShown = 32 => "plan-shown",
        /// `plan-refuse`: the operator refused the proposal; it was dropped.
        ProposalRefused = 33 => "proposal-refused",
        /// The plan placement (`T_M6_implant`) was replaced by a `plan-update`.
        PlanUpdated = 30 => "plan-updated",
        /// A `calibration-pose` was accepted: the calibration target moves there.
        CalibrationMoving = 40 => "calibration-moving",
        /// A `calibration-pose` with `arg` 0: the calibration ended.
        CalibrationEnded = 41 => "calibration-ended",
        /// Refused: the gate is faulted.
        Faulted = 100 => "faulted",
        /// Refused: no target, or none fresh.
        NoFreshTarget = 101 => "no-fresh-target",
        /// Refused: the newest target carries no registration.
        NotRegistered = 102 => "not-registered",
        /// Refused: the newest target's registration is not the one the operator named.
        RegistrationMismatch = 103 => "registration-mismatch",
        /// Refused: the robot's pose is unknown or too old to start from.
        RobotPoseUnknown = 104 => "robot-pose-unknown",
        /// Refused: the robot's pose is not a safe start (unreachable, outside the workspace).
        UnsafeStart = 105 => "unsafe-start",
        /// Refused: disarmed, nothing to hold.
        NotArmed = 106 => "not-armed",
        /// Refused: a fault's cause persists.
        CausePersists = 107 => "cause-persists",
        /// Refused: unknown gate mode.
        UnknownMode = 108 => "unknown-mode",
        /// Refused: the request belongs to the other control service.
        WrongService = 109 => "wrong-service",
        /// Refused: unknown request code.
        UnknownRequest = 110 => "unknown-request",
        /// Refused: the gate is tracking (registering now would move the target under it).
        Tracking = 111 => "tracking",
        /// Refused: registration cannot be captured now (no joints, no robot pose, ...).
        CannotRegister = 112 => "cannot-register",
        /// Refused: the plan step does not exist.
        UnknownPlanStep = 113 => "unknown-plan-step",
        /// Refused: the registration could not be saved.
        StoreFailed = 114 => "store-failed",
        /// Refused (`register`): no robot pose, or the newest is not the arm's pose now (the
        /// output's status is not `ok`, or the pose is older than
        /// `[registration.capture] robot_max_age_ms`, unstamped or stamped in the future).
        RobotPoseStale = 115 => "robot-pose-stale",
        /// Refused (`register`): the newest digitizer sample is older than
        /// `[registration.capture] sample_max_age_ms` (or unstamped, or in the future).
        DigitizerStale = 116 => "digitizer-stale",
        /// Refused (`register`): the newest digitizer sample carries a quality flag or gave no
        /// jaw pose (its session's model unknown, not finite).
        DigitizerDegraded = 117 => "digitizer-degraded",
        /// Refused (`register`): the jaw has not stayed still (`still_mm` / `still_deg`) for
        /// `[registration.capture] still_ms`.
        JawMoving = 118 => "jaw-moving",
        /// Refused (`arm`): the newest target comes from a synthetic source (`sim`, `replay`)
        /// and the output is neither the null sink nor a controller the configuration names
        /// as simulated (`[output] controller = "simulated"`).
        NotLiveSource = 119 => "not-live-source",
        /// Refused: a `plan-update` whose pose is not a rigid transform (non-finite values,
        /// or a rotation that is not orthonormal), or that carries no pose.
        /// Refused: a plan step asked for while the gate tracks. A move along the plan is an
        /// operator move: hold (or disarm), select the step, then arm the new registration.
        StepWhileTracking = 120 => "step-while-tracking",
        /// Refused: a plan from the network while `[igtl] accept_plans` is off.
        PlansNotAccepted = 121 => "plans-not-accepted",
        /// Refused: a proposed plan moves the implant farther than `[igtl]
        /// max_plan_change_mm` / `max_plan_change_deg` from the plan in use.
        PlanChangeTooLarge = 122 => "plan-change-too-big",
        /// Refused: `plan-accept` / `plan-refuse` / `plan-show` of a proposal that is not the
        /// pending one (none pending, or another id).
        NoSuchProposal = 123 => "no-such-proposal",
        /// Refused: a `plan-accept` while the gate tracks (the target would move under it).
        AcceptWhileTracking = 124 => "accept-tracking",
        /// Refused: a plan step while registration was restarted in the middle of a move
        /// along the plan: where the drill is on the way is unknown; register again.
        MoveInterrupted = 125 => "move-interrupted",
        /// Refused: a `plan-update` whose pose is not a rigid transform (non-finite values,
        /// or a rotation that is not orthonormal), or that carries no pose.
        NotRigid = 130 => "not-rigid",
        /// Refused: a `calibration-pose` that registration will not send (no or no rigid pose,
        /// the gate tracking another registration, no robot pose, outside the workspace,
        /// unreachable, too far); the message says which.
        PoseRefused = 140 => "pose-refused",
        /// Refused: arming a real controller whose configured cell has no passing
        /// commissioning record (`dynreg commission robot`, docs/commissioning.md).
        NotCommissioned = 150 => "not-commissioned",
    }
}

impl ReplyCode {
    /// True for the codes that mean the request was carried out.
    pub fn is_accepted(self) -> bool {
        self.code() < 100
    }
}

wire_enum! {
    /// Which process of a set: a heartbeat's sender, a process of the plan, a fault's
    /// victim. Its start order, binary and priority are in `process.rs`.
    ProcessKind {
        /// `dynreg-acquisition`.
        Acquisition = 1 => "acquisition",
        /// `dynreg-registration`.
        Registration = 2 => "registration",
        /// `dynreg-safety`.
        Safety = 3 => "safety",
        /// `dynreg-denso-output`.
        Output = 4 => "denso-output",
        /// `dynreg-recorder`.
        Recorder = 5 => "recorder",
        /// `dynreg-igtl`: the OpenIGTLink server (3D Slicer).
        Igtl = 8 => "igtl",
        /// `dynreg-foxglove`: the live view for the Foxglove app.
        Foxglove = 9 => "foxglove",
        /// `dynreg-sim-rc8`: the simulated controller (no heartbeat: its liveness is its
        /// process).
        SimRc8 = 10 => "sim-rc8",
        /// `dynreg-operator`: the operator's page in a browser.
        Operator = 11 => "operator",
    }
}

wire_enum! {
    /// How a process is scheduled (`StageStatus.scheduling`; docs/realtime.md).
    Scheduling {
        /// Normal priority: real-time is off (`[realtime] enabled = false`), or the process
        /// is not a pipeline stage (the recorder, the viewers).
        Normal = 1 => "normal",
        /// `SCHED_FIFO` at `StageStatus.rt_priority`.
        Fifo = 2 => "fifo",
        /// `SCHED_FIFO` was asked for and refused: normal priority.
        Refused = 3 => "refused",
    }
}

wire_enum! {
    /// A stage's own verdict on its health.
    Health {
        /// Starting up, no input yet.
        Starting = 1 => "starting",
        /// Working.
        Ok = 2 => "ok",
        /// Working with problems (stale or garbled input, retries).
        Degraded = 3 => "degraded",
        /// Not working.
        Failed = 4 => "failed",
        /// Shutting down.
        Stopping = 5 => "stopping",
    }
}

wire_enum! {
    /// Operator requests.
    ControlOp {
        /// Disarmed → Tracking (gate).
        Arm = 1 => "arm",
        /// Anything → Holding at the last safe pose (gate).
        Hold = 2 => "hold",
        /// Faulted → Disarmed once the cause is gone (gate).
        Reset = 3 => "reset",
        /// Capture the registration from the current jaw and robot poses (registration).
        Register = 4 => "register",
        /// Change the gate mode to the [`GateMode`] in `arg` (gate).
        SetMode = 5 => "mode",
        /// Report the state without changing it (both).
        Query = 6 => "query",
        /// Disarm (gate).
        Disarm = 7 => "disarm",
        /// Select the treatment-plan step in `arg` (registration).
        PlanStep = 8 => "plan-step",
        /// Replace the plan placement `T_M6_implant` with `ControlRequest.pose` (registration;
        /// refused while the gate tracks). Sent by `dynreg-igtl` for a plan from 3D Slicer.
        PlanUpdate = 30 => "plan-update",
        /// `dynreg plan show` (registration): the pending plan proposal; `arg` 0 the change
        /// and the sender, 1 the plan in use (before), 2 the proposal (after).
        PlanShow = 31 => "plan-show",
        /// `dynreg plan accept ID` (registration): the proposal `arg` becomes the plan in use,
        /// under a new registration id that must be armed; refused while the gate tracks.
        PlanAccept = 32 => "plan-accept",
        /// `dynreg plan refuse ID` (registration): the proposal `arg` is dropped.
        PlanRefuse = 33 => "plan-refuse",
        /// `dynreg calibrate base` (registration): `arg` 1 moves the calibration target
        /// slowly to the flange pose `ControlRequest.pose` under the calibration's own
        /// registration id; `arg` 0 ends the calibration.
        CalibrationPose = 40 => "calibration-pose",
    }
}

/// `ControlOp::PlanStep`'s `arg` for the step after the one selected (or moved to).
pub const PLAN_STEP_NEXT: u32 = u32::MAX;
/// `ControlOp::PlanStep`'s `arg` for the step before the one selected (or moved to).
pub const PLAN_STEP_PREV: u32 = u32::MAX - 1;

/// Defines a `u32` bit set with named bits.
macro_rules! wire_bits {
    ($(#[$meta:meta])* $name:ident { $($(#[$bmeta:meta])* $bit:ident = $value:literal => $text:literal),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        pub struct $name(pub u32);

        impl $name {
            $($(#[$bmeta])* pub const $bit: $name = $name($value);)+

            /// Every named bit with its name.
            pub const NAMED: &'static [($name, &'static str)] = &[$(($name::$bit, $text)),+];

            /// No bit set.
            pub const fn empty() -> Self {
                $name(0)
            }

            /// The raw bits.
            pub const fn bits(self) -> u32 {
                self.0
            }

            /// True when no bit is set.
            pub const fn is_empty(self) -> bool {
                self.0 == 0
            }

            /// True when every bit of `other` is set in `self`.
            pub const fn contains(self, other: $name) -> bool {
                self.0 & other.0 == other.0
            }

            /// True when any bit of `other` is set in `self`.
            pub const fn intersects(self, other: $name) -> bool {
                self.0 & other.0 != 0
            }

            /// Sets the bits of `other`.
            pub fn insert(&mut self, other: $name) {
                self.0 |= other.0;
            }

            /// Clears the bits of `other`.
            pub fn remove(&mut self, other: $name) {
                self.0 &= !other.0;
            }

            /// The names of the set bits, in bit order.
            pub fn names(self) -> Vec<&'static str> {
                Self::NAMED
                    .iter()
                    .filter(|(b, _)| self.contains(*b))
                    .map(|(_, n)| *n)
                    .collect()
            }
        }

        impl core::ops::BitOr for $name {
            type Output = $name;
            fn bitor(self, rhs: $name) -> $name {
                $name(self.0 | rhs.0)
            }
        }

        impl core::ops::BitOrAssign for $name {
            fn bitor_assign(&mut self, rhs: $name) {
                self.0 |= rhs.0;
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                if self.is_empty() {
                    return f.write_str("none");
                }
                f.write_str(&self.names().join(","))
            }
        }
    };
}

wire_bits! {
    /// Flags of the common [`Header`](crate::Header).
    HeaderFlags {
        /// Not produced by a fresh sample: a hold repeated by the gate's timer, say.
        /// Lag analysis skips these.
        SYNTHETIC = 0x1 => "synthetic",
        /// Set by the output on feedback for a command it did not send because a newer one
        /// replaced it before the controller's next cycle (slave mode runs at 8 ms, samples
        /// arrive every 2 ms). Not a loss; lag analysis counts these apart.
        SUPERSEDED = 0x2 => "superseded",
        /// Set by the output on its last feedback before it exits: it commanded a hold on the
        /// wire (variable mode: P0 = its reference pose; slave mode: left slave mode; null:
        /// mirrored). Always with SYNTHETIC (it answers no command).
        FINAL_HOLD = 0x4 => "final-hold",
    }
}

wire_bits! {
    /// What an acquisition source knows is wrong with a sample.
    SampleQuality {
        /// Bytes were discarded before this packet (re-synchronised on the header bit).
        RESYNCED = 0x1 => "resynced",
        /// The device stopped answering; this sample is a repeat of the last good one.
        DEVICE_STALE = 0x2 => "device-stale",
        /// An encoder reported an impossible value.
        OUT_OF_RANGE = 0x4 => "out-of-range",
        /// The device reconnected since the previous sample.
        RECONNECTED = 0x8 => "reconnected",
    }
}

wire_bits! {
    /// Flags of a [`Target`](crate::Target).
    TargetFlags {
        /// A registration is in use and `T_D0_D6` is meaningful.
        REGISTERED = 0x1 => "registered",
        /// The digitizer's forward kinematics produced a non-finite pose.
        INVALID_INPUT = 0x2 => "invalid-input",
        /// The registration was reloaded from disk by a restarted process.
        RELOADED = 0x4 => "reloaded",
        /// No digitizer model is known for the sample's session yet: nothing was computed.
        NO_MODEL = 0x8 => "no-digitizer-model",
        /// A move along the plan (`dynreg step`) is under way or waits for the gate to track
        /// its registration: the tool-in-implant relation changes at `[plan] feed_mm_s`.
        /// `Target::plan_remaining_um` says how far the drill tip still has to go.
        PLANNED_MOVE = 0x10 => "planned-move",
        /// A `dynreg calibrate base` target: a fixed robot trajectory, not a relation to the
        /// jaw (the gate's plan-feed rule does not apply to it).
        CALIBRATION_MOVE = 0x20 => "calibration-move",
    }
}

wire_bits! {
    /// Why the gate holds, faults or limits: one bit per rule, carried in every command.
    Reasons {
        /// No target within the hold timeout.
        STALE_INPUT = 0x1 => "stale-input",
        /// No target within the fault timeout.
        STALE_FAULT = 0x2 => "stale-fault",
        /// A digitizer joint moved more in one period than the arm can.
        ENCODER_JUMP = 0x4 => "encoder-jump",
        /// NaN, infinite or out-of-range values in the input.
        INVALID_VALUE = 0x8 => "invalid-value",
        /// The jaw moved (displacement or speed above threshold, debounced).
        JAW_MOTION = 0x10 => "jaw-motion",
        /// The target stepped further than the per-cycle limit.
        STEP_LIMIT = 0x20 => "step-limit",
        /// Cartesian speed limit reached (the command was slowed).
        SPEED_LIMIT = 0x40 => "speed-limit",
        /// Cartesian acceleration limit reached (the command was slowed).
        ACCEL_LIMIT = 0x80 => "accel-limit",
        /// The target is unreachable by the robot.
        UNREACHABLE = 0x100 => "unreachable",
        /// The target is within the margin of a joint limit.
        NEAR_JOINT_LIMIT = 0x200 => "near-joint-limit",
        /// The target is within the margin of a singularity.
        NEAR_SINGULARITY = 0x400 => "near-singularity",
        /// Two acquisition sessions publish at once.
        TWO_SESSIONS = 0x800 => "two-sessions",
        /// The robot's feedback disagrees with the commands.
        FEEDBACK_MISMATCH = 0x1000 => "feedback-mismatch",
        /// No registration, or registration and gate disagree.
        NOT_REGISTERED = 0x2000 => "not-registered",
        /// The operator asked to hold.
        OPERATOR_HOLD = 0x4000 => "operator-hold",
        /// Not armed by an operator.
        NOT_ARMED = 0x8000 => "not-armed",
        /// The output reported a lost link or a controller error.
        OUTPUT_FAULT = 0x10000 => "output-fault",
        /// Approaching the released target through a bounded approach (stop-and-replan).
        APPROACHING = 0x20000 => "approaching",
        /// The acquisition session changed.
        NEW_SESSION = 0x40000 => "new-session",
        /// The target is outside the configured workspace box.
        OUTSIDE_WORKSPACE = 0x80000 => "outside-workspace",
        /// No fresh feedback from the output within `output_timeout_ms`, or the output is
        /// not connected: nobody confirms what reaches the robot.
        OUTPUT_LOST = 0x100000 => "output-lost",
        /// The output refused a command (see `Feedback::refusal`): the gate re-approaches
        /// from the output's reference pose.
        OUTPUT_REFUSED = 0x200000 => "output-refused",
        /// The sample is not a fresh good reading (its quality flags: device-stale,
        /// resynced, out-of-range). A repeated stamp is not fresh either: it ends in
        /// `stale-input` `hold_after_ms` after the last new reading.
        DEGRADED_SAMPLE = 0x400000 => "degraded-sample",
        /// The output reported a controller error (slave mode dropped, an error code, motors
        /// off): latched, needs `reset` by an operator once the output is `ok` again.
        CONTROLLER_ERROR = 0x0080_0000 => "controller-error",
        /// The sample comes from a synthetic source (`sim`, `replay`, an unknown source code)
        /// while the output drives a controller not named as simulated: never tracked.
        NOT_LIVE_SOURCE = 0x0100_0000 => "not-live-source",
        /// The target carries a move along the plan (`TargetFlags::PLANNED_MOVE`): the
        /// drill is fed along the plan at `[plan] feed_mm_s` (informational).
        PLANNED_MOVE = 0x0200_0000 => "planned-move",
        /// The tool-in-implant relation of the targets (`T_D0_implant⁻¹ · T_D0_D6_measured`)
        /// changed faster than `[plan] feed_mm_s` / `feed_deg_s` under one registration: a
        /// plan step that would be a jump. Hold until an operator arms again.
        PLAN_JUMP = 0x0400_0000 => "plan-jump",
    }
}

impl Reasons {
    /// The limiter's bits: the gate slowed a command (speed, acceleration). They change
    /// from one sample to the next while tracking, so a display of the gate's state leaves
    /// them out and shows the limiter's activity apart, at a low rate.
    pub const LIMITER: Reasons = Reasons(Reasons::SPEED_LIMIT.0 | Reasons::ACCEL_LIMIT.0);
}
