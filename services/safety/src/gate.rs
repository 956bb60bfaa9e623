//! The gate: for every target it decides track, hold or fault, and it is the one place through
//! which a pose reaches the robot.
//!
//! A pure library: no IPC, no clock. Time comes in as `CLOCK_MONOTONIC` nanoseconds with
//! every call, so a test (or a replay) drives it exactly as the process does.
//!
//! # Driving it (the process's loop)
//! ```text
//! let mut gate = Gate::new(&cell.gate, robot_ik, home_q)?;
//! loop {
//!     wait for target / feedback / control, or the wake-up timeout (≈ one period)
//!     for each target:   publish gate.on_target(&target, now).command   (stamp t_gate_*)
//!     for each feedback: gate.on_feedback(&fb, now)
//!     for each request:  reply with gate.control_request(&req, now)
//!     then, every wake-up: if let Some(d) = gate.on_tick(now) { publish d.command }
//! }
//! ```
//! [`Gate::on_tick`] returns a synthetic decision ([`HeaderFlags::SYNTHETIC`], the last
//! header's seq) when the state changed without a target (an operator request, a stale
//! fault) and, while armed with stale input, every `hold_repeat_ms` so the output keeps
//! being told to hold. The gate fills every field of the [`Command`] except the timeline
//! stamps, which are the process's (`t_gate_recv_ns`, `t_gate_send_ns`).
//!
//! # States and reasons
//! - `Disarmed`: nothing moves (`motion_allowed = 0`, reason `not-armed`) until
//!   [`ControlOp::Arm`]; arming is refused without a fresh registered target, with a fault
//!   latched, or when the robot's pose is unknown (no feedback and nothing commanded yet).
//! - `Tracking`: the command moves from the last safe pose toward the target through the
//!   rate limiter (`speed-limit`, `accel-limit` while it limits; `approaching` on a bounded
//!   approach after arming or a hold when the target is more than one step away).
//! - `Holding`: any hold reason is active; the command repeats the last safe pose
//!   (`motion_allowed = 1`), never anything new. Hold reasons that clear by themselves:
//!   `stale-input`, `invalid-value`, `unreachable`, `near-joint-limit`, `near-singularity`,
//!   `outside-workspace`, `not-registered` (no registration in the target), `output-fault`
//!   (until feedback says `ok`); latched holds with a release condition: `jaw-motion` (jaw
//!   still / followable for `still_time_ms`), `step-limit` (no further jump for
//!   `still_time_ms`), `new-session` (the new session has settled), `not-registered` (a
//!   different registration id: until it comes back or the operator re-arms),
//!   `operator-hold` (until [`ControlOp::Arm`]).
//! - `Faulted`: latched, `motion_allowed = 0`: `stale-fault`, `encoder-jump`,
//!   `two-sessions`, `feedback-mismatch`. Only [`ControlOp::Reset`] leaves it (to
//!   `Disarmed`), and only once the cause is gone; otherwise the reset is refused naming it.
//!   Data-integrity faults (`encoder-jump`, `two-sessions`) latch in every state; loop faults
//!   (`stale-fault`, `feedback-mismatch`) only while armed.
//!
//! Every command carries all reasons active for its decision; docs/gate.md lists each rule
//! with its config key and what clears it.
//!
//! # Modes
//! `track` follows the jaw within the limits and holds only on jaw speed above
//! `motion_speed_*`; `stop-and-replan` (the seed paper's procedure) also holds as soon as the
//! jaw has moved more than `motion_displacement_*` from the pose at arming / the last
//! release, and releases the target from the new pose once the jaw has been still for
//! `still_time_ms`, through a bounded approach.
//!
//! # Cost
//! [`Gate::on_target`] allocates nothing: the inverse kinematics, the Jacobian and its
//! conditioning, the limiter and the histories all live on the stack or in buffers sized at
//! [`Gate::new`].

mod feedback;
mod input;
mod jaw;
mod limiter;
mod robot;

use std::fmt::Write as _;
use std::path::Path;

use dynreg_config::Check;
pub use dynreg_config::gate::GateConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::pose_to_denso_p;
use dynreg_kinematics::ik::RobotIk;
use dynreg_kinematics::pose::{rotation_distance_rad, to_rows, translation_distance_mm};
use dynreg_messages::{
    Command, ControlOp, ControlReply, ControlRequest, Feedback, GateMode, GateState, Header,
    HeaderFlags, MAX_JOINTS, OutputStatus, PoseRows, Reasons, Target, TargetFlags, Text,
};

use feedback::{FeedbackLimits, FeedbackMonitor, RobotReport, Verdict};
pub use input::{InvalidInput, WhichPose};
use input::{SessionEvent, Sessions};
use jaw::{JawLimits, JawMonitor};
use limiter::{AxisLimits, Limiter};
use robot::{PoseCheck, Robot, RobotLimits};

/// Reasons that make an armed gate hold.
pub const HOLD_REASONS: Reasons = Reasons(
    Reasons::STALE_INPUT.0
        | Reasons::INVALID_VALUE.0
        | Reasons::JAW_MOTION.0
        | Reasons::STEP_LIMIT.0
        | Reasons::UNREACHABLE.0
        | Reasons::NEAR_JOINT_LIMIT.0
        | Reasons::NEAR_SINGULARITY.0
        | Reasons::OUTSIDE_WORKSPACE.0
        | Reasons::NOT_REGISTERED.0
        | Reasons::OPERATOR_HOLD.0
        | Reasons::OUTPUT_FAULT.0
        | Reasons::NEW_SESSION.0,
);

/// Reasons the robot checks give.
const ROBOT_REASONS: Reasons = Reasons(
    Reasons::UNREACHABLE.0
        | Reasons::NEAR_JOINT_LIMIT.0
        | Reasons::NEAR_SINGULARITY.0
        | Reasons::OUTSIDE_WORKSPACE.0,
);

/// Reasons that fault the gate (latched).
pub const FAULT_REASONS: Reasons = Reasons(
    Reasons::STALE_FAULT.0
        | Reasons::ENCODER_JUMP.0
        | Reasons::TWO_SESSIONS.0
        | Reasons::FEEDBACK_MISMATCH.0,
);

/// `a` without the bits of `b`.
fn without(a: Reasons, b: Reasons) -> Reasons {
    Reasons(a.0 & !b.0)
}

/// Why a gate could not be built.
#[derive(Debug, thiserror::Error)]
pub enum GateError {
    /// The `[gate]` configuration is out of range or inconsistent (one line naming the key).
    #[error("{0}")]
    Config(#[from] dynreg_config::ConfigError),
    /// The home joints are not finite or outside the robot's joint limits.
    #[error("robot home joints: {0}")]
    Home(dynreg_kinematics::KinematicsError),
}

/// One decision: the command to publish, fully filled except the timeline stamps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The command (state, mode, reasons, motion_allowed, pose, DENSO P, FIG, joints,
    /// command count, registration id, the target's header).
    pub command: Command,
    /// The state before this decision (a transition when it differs from the command's).
    pub previous_state: GateState,
}

impl Decision {
    /// The state after this decision.
    pub fn state(&self) -> GateState {
        GateState::from_code(self.command.state).unwrap_or(GateState::Faulted)
    }

    /// The reasons carried.
    pub fn reasons(&self) -> Reasons {
        Reasons(self.command.reasons)
    }

    /// Whether the output may move the robot to the command's pose.
    pub fn motion_allowed(&self) -> bool {
        self.command.motion_allowed != 0
    }

    /// Whether this decision came from the timer rather than a target.
    pub fn is_synthetic(&self) -> bool {
        HeaderFlags(self.command.header.flags).contains(HeaderFlags::SYNTHETIC)
    }
}

/// The answer to an operator request.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutcome {
    /// Whether the request was carried out.
    pub accepted: bool,
    /// What happened, or why it was refused.
    pub message: String,
    /// The state after the request.
    pub state: GateState,
    /// The reasons after the request.
    pub reasons: Reasons,
    /// The mode after the request.
    pub mode: GateMode,
    /// The registration the gate is armed with (0 when disarmed).
    pub registration_id: u64,
}

impl ControlOutcome {
    /// The wire reply to a request with `token`.
    pub fn reply(&self, token: u64) -> ControlReply {
        ControlReply {
            accepted: u32::from(self.accepted),
            state: self.state.code(),
            reasons: self.reasons.bits(),
            mode: self.mode.code(),
            token,
            registration_id: self.registration_id,
            message: Text::new(&self.message),
            ..ControlReply::default()
        }
    }
}

/// How often and how long the gate has held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HoldStats {
    /// Holds begun (entries into `Holding`).
    pub count: u64,
    /// Time spent in finished holds, ns.
    pub total_ns: u64,
    /// When the current hold began, if holding now.
    pub current_since: Option<u64>,
}

impl HoldStats {
    /// Total hold time including the current hold up to `now_ns`.
    pub fn total_ns_at(&self, now_ns: u64) -> u64 {
        self.total_ns + self.current_since.map_or(0, |s| now_ns.saturating_sub(s))
    }
}

/// The thresholds in internal units (ns, mm, rad).
#[derive(Debug, Clone, Copy)]
struct Params {
    hold_after_ns: u64,
    fault_after_ns: u64,
    hold_repeat_ns: u64,
    max_sample_age_ns: u64,
    max_joint_step_rad: f64,
    max_abs_position_mm: f64,
    jaw: JawLimits,
    still_time_ns: u64,
    lin: AxisLimits,
    rot: AxisLimits,
    session_overlap_ns: u64,
    feedback: FeedbackLimits,
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms * 1e6).round() as u64
}

impl Params {
    fn from_config(c: &GateConfig) -> Params {
        Params {
            hold_after_ns: ms_to_ns(c.hold_after_ms),
            fault_after_ns: ms_to_ns(c.fault_after_ms),
            hold_repeat_ns: ms_to_ns(c.hold_repeat_ms),
            max_sample_age_ns: ms_to_ns(c.max_sample_age_ms),
            max_joint_step_rad: c.max_joint_step_deg.to_radians(),
            max_abs_position_mm: c.max_abs_position_mm,
            jaw: JawLimits {
                window_ns: ms_to_ns(c.speed_window_ms),
                motion_speed_mm_s: c.motion_speed_mm_s,
                motion_speed_rad_s: c.motion_speed_deg_s.to_radians(),
                displacement_mm: c.motion_displacement_mm,
                displacement_rad: c.motion_displacement_deg.to_radians(),
                still_speed_mm_s: c.still_speed_mm_s,
                still_speed_rad_s: c.still_speed_deg_s.to_radians(),
                debounce: c.motion_debounce_samples,
            },
            still_time_ns: ms_to_ns(c.still_time_ms),
            lin: AxisLimits {
                max_step: c.max_step_mm,
                max_speed: c.max_speed_mm_s,
                max_accel: c.max_accel_mm_s2,
            },
            rot: AxisLimits {
                max_step: c.max_step_deg.to_radians(),
                max_speed: c.max_speed_deg_s.to_radians(),
                max_accel: c.max_accel_deg_s2.to_radians(),
            },
            session_overlap_ns: ms_to_ns(c.session_overlap_ms),
            feedback: FeedbackLimits {
                tolerance_mm: c.feedback_tolerance_mm,
                tolerance_rad: c.feedback_tolerance_deg.to_radians(),
                timeout_ns: ms_to_ns(c.feedback_timeout_ms),
            },
        }
    }
}

/// The previous valid sample, for continuity checks within a session.
#[derive(Debug, Clone, Copy)]
struct PrevSample {
    session: u64,
    seq: u64,
    /// When it was read (t_sample_ns, or arrival when unstamped).
    t_ns: u64,
    q: [f64; MAX_JOINTS],
    flange: Pose,
}

/// The newest valid target.
#[derive(Debug, Clone, Copy)]
struct Latest {
    flange: Pose,
    implant: Pose,
    registration_id: u64,
    registered: bool,
    check: PoseCheck,
}

/// The last pose commanded with motion allowed.
#[derive(Debug, Clone, Copy)]
struct SafePose {
    pose: Pose,
    q: [f64; 6],
    fig: i32,
    registration_id: u64,
    t_ns: u64,
}

/// The safety gate. See the module documentation.
#[derive(Debug, Clone)]
pub struct Gate {
    p: Params,
    robot: Robot,
    home_q: [f64; 6],
    mode: GateMode,
    armed: bool,
    armed_registration: u64,
    fault: Reasons,
    latched: Reasons,
    output_fault: bool,
    step_since_ns: Option<u64>,
    new_session_samples: u32,
    sessions: Sessions,
    prev: Option<PrevSample>,
    last_sample_jumped: bool,
    last_fresh_ns: Option<u64>,
    latest: Option<Latest>,
    jaw: JawMonitor,
    limiter: Limiter,
    approaching: bool,
    /// The command stands (arming, holding): the next tracking step starts from rest and
    /// decides whether it is a bounded approach.
    from_rest: bool,
    /// Speed of the target itself between the last two samples (mm/s, rad/s).
    target_speed: (f64, f64),
    safe: Option<SafePose>,
    feedback: FeedbackMonitor,
    holds: HoldStats,
    state: GateState,
    reasons: Reasons,
    last_transient: Reasons,
    emitted_state: Option<GateState>,
    last_header: Header,
    last_decision_ns: Option<u64>,
    last_command_ns: Option<u64>,
    command_count: u64,
    last_invalid: Option<InvalidInput>,
    last_jump: Option<(usize, f64, f64)>,
    last_mismatch: Option<(f64, f64)>,
}

impl Gate {
    /// A disarmed gate with `config`'s thresholds, the robot's closed-form inverse and its
    /// home joints (the IK seed until feedback or a command says where the robot is).
    pub fn new(config: &GateConfig, robot: RobotIk, home_q: [f64; 6]) -> Result<Gate, GateError> {
        let mut check = Check::new(Path::new("[gate]"));
        config.validate(&mut check);
        check.finish()?;
        robot
            .chain()
            .check_limits(&home_q)
            .map_err(GateError::Home)?;
        let limits = RobotLimits {
            margin_rad: config.joint_limit_margin_deg.to_radians(),
            min_conditioning: config.min_conditioning,
            length_mm: config.conditioning_length_mm,
            workspace_min_mm: config.workspace_min_mm,
            workspace_max_mm: config.workspace_max_mm,
        };
        Ok(Gate {
            p: Params::from_config(config),
            robot: Robot::new(robot, limits),
            home_q,
            mode: config.mode.0,
            armed: false,
            armed_registration: 0,
            fault: Reasons::empty(),
            latched: Reasons::empty(),
            output_fault: false,
            step_since_ns: None,
            new_session_samples: 0,
            sessions: Sessions::new(),
            prev: None,
            last_sample_jumped: false,
            last_fresh_ns: None,
            latest: None,
            jaw: JawMonitor::new(),
            limiter: Limiter::default(),
            approaching: false,
            from_rest: true,
            target_speed: (0.0, 0.0),
            safe: None,
            feedback: FeedbackMonitor::new(),
            holds: HoldStats::default(),
            state: GateState::Disarmed,
            reasons: Reasons::NOT_ARMED,
            last_transient: Reasons::empty(),
            emitted_state: None,
            last_header: Header::default(),
            last_decision_ns: None,
            last_command_ns: None,
            command_count: 0,
            last_invalid: None,
            last_jump: None,
            last_mismatch: None,
        })
    }

    // ------------------------------------------------------------------ queries

    /// The state after the last decision or request.
    pub fn state(&self) -> GateState {
        self.state
    }

    /// The reasons after the last decision or request.
    pub fn reasons(&self) -> Reasons {
        self.reasons
    }

    /// The latched fault reasons (empty unless Faulted).
    pub fn fault_reasons(&self) -> Reasons {
        self.fault
    }

    /// The mode.
    pub fn mode(&self) -> GateMode {
        self.mode
    }

    /// Hold count and durations.
    pub fn holds(&self) -> HoldStats {
        self.holds
    }

    /// The registration the gate is armed with (0 when disarmed).
    pub fn registration_id(&self) -> u64 {
        if self.armed {
            self.armed_registration
        } else {
            0
        }
    }

    /// The last pose commanded with motion allowed (what Holding repeats), if any.
    pub fn last_safe_pose(&self) -> Option<PoseRows> {
        self.safe.map(|s| to_rows(&s.pose))
    }

    /// Age of the newest valid target at `now_ns`, ns (`u64::MAX` when none yet).
    pub fn input_age_ns(&self, now_ns: u64) -> u64 {
        self.last_fresh_ns
            .map_or(u64::MAX, |t| now_ns.saturating_sub(t))
    }

    /// When the input goes stale if no target arrives first (the stale-input hold falls due),
    /// while armed with fresh input; `None` otherwise. The process wakes by then, so the
    /// hold leaves `hold_after_ms` after the last target, not up to a tick later.
    pub fn stale_deadline_ns(&self) -> Option<u64> {
        let t = self.last_fresh_ns?;
        (self.armed && self.fault.is_empty()).then(|| t.saturating_add(self.p.hold_after_ns))
    }

    /// Why the last refused target was refused, if any was.
    pub fn last_invalid(&self) -> Option<InvalidInput> {
        self.last_invalid
    }

    /// The acquisition session of the newest target.
    pub fn session(&self) -> Option<u64> {
        self.sessions.current()
    }

    /// Decisions made (commands emitted) since start.
    pub fn command_count(&self) -> u64 {
        self.command_count
    }

    /// One line for a heartbeat or `dynreg status`: state, reasons, mode, registration,
    /// holds, and the detail of the latest fault or refusal.
    pub fn summary(&self, now_ns: u64) -> String {
        let mut s = format!(
            "{} ({}), mode {}, registration {}, holds {} ({:.1} s)",
            self.state,
            self.reasons,
            self.mode,
            self.registration_id(),
            self.holds.count,
            self.holds.total_ns_at(now_ns) as f64 * 1e-9
        );
        if !self.fault.is_empty() {
            let _ = write!(s, "; {}", self.fault_detail());
        } else if self.reasons.contains(Reasons::INVALID_VALUE)
            && let Some(e) = self.last_invalid
        {
            let _ = write!(s, "; {e}");
        }
        s
    }

    fn fault_detail(&self) -> String {
        let mut parts = Vec::new();
        if self.fault.contains(Reasons::STALE_FAULT) {
            parts.push("no target within the fault timeout".to_string());
        }
        if self.fault.contains(Reasons::ENCODER_JUMP) {
            parts.push(match self.last_jump {
                Some((joint, step, allowed)) => format!(
                    "digitizer joint {} jumped {:.2} deg (allowed {:.2})",
                    joint + 1,
                    step.to_degrees(),
                    allowed.to_degrees()
                ),
                None => "digitizer encoder jump".to_string(),
            });
        }
        if self.fault.contains(Reasons::TWO_SESSIONS) {
            parts.push("two acquisition sessions published at once".to_string());
        }
        if self.fault.contains(Reasons::FEEDBACK_MISMATCH) {
            parts.push(match self.last_mismatch {
                Some((mm, rad)) => format!(
                    "robot {:.1} mm / {:.1} deg away from every recent command",
                    mm,
                    rad.to_degrees()
                ),
                None => "robot feedback disagreed with the commands".to_string(),
            });
        }
        parts.join("; ")
    }

    // ------------------------------------------------------------------ inputs

    /// Decide for one received target (call once per target, in arrival order).
    pub fn on_target(&mut self, target: &Target, now_ns: u64) -> Decision {
        self.last_header = target.header;
        let mut transient = Reasons::empty();

        // A gap in the input: fault when long; otherwise this sample only re-establishes
        // continuity and tracking resumes with the next.
        if self.armed && self.fault.is_empty() {
            let age = self.input_age_ns(now_ns);
            if age >= self.p.fault_after_ns {
                self.latch_fault(Reasons::STALE_FAULT);
            } else if age >= self.p.hold_after_ns {
                transient.insert(Reasons::STALE_INPUT);
            }
        }

        let session = target.header.session;
        match self
            .sessions
            .observe(session, now_ns, self.p.session_overlap_ns)
        {
            SessionEvent::Interleave => self.latch_fault(Reasons::TWO_SESSIONS),
            SessionEvent::Swap => self.begin_session(),
            SessionEvent::First | SessionEvent::Same => {}
        }

        let parsed = match input::parse(target, self.p.max_abs_position_mm) {
            Ok(p) => p,
            Err(e) => {
                self.last_invalid = Some(e);
                transient.insert(Reasons::INVALID_VALUE);
                return self.decide(now_ns, transient, None, false);
            }
        };

        // Continuity within the session: seq order, encoder jumps, target jumps.
        let seq = target.header.seq;
        let t_sample = target.header.timeline.t_sample_ns;
        let t_read = if t_sample != 0 { t_sample } else { now_ns };
        self.last_sample_jumped = false;
        self.target_speed = (0.0, 0.0);
        if let Some(prev) = self.prev.filter(|p| p.session == session) {
            if seq <= prev.seq {
                self.last_invalid = Some(InvalidInput::SeqNotIncreasing {
                    previous: prev.seq,
                    seq,
                });
                transient.insert(Reasons::INVALID_VALUE);
                return self.decide(now_ns, transient, None, false);
            }
            let allowed = self.p.max_joint_step_rad * (seq - prev.seq) as f64;
            for joint in 0..MAX_JOINTS {
                let step = (target.q_digitizer_rad[joint] - prev.q[joint]).abs();
                if step > allowed {
                    self.last_jump = Some((joint, step, allowed));
                    self.last_sample_jumped = true;
                    self.latch_fault(Reasons::ENCODER_JUMP);
                    break;
                }
            }
            let (step_mm, step_rad) = (
                translation_distance_mm(&prev.flange, &parsed.flange),
                rotation_distance_rad(&prev.flange, &parsed.flange),
            );
            if t_read > prev.t_ns {
                let dt_s = (t_read - prev.t_ns) as f64 * 1e-9;
                self.target_speed = (step_mm / dt_s, step_rad / dt_s);
            }
            if step_mm > self.p.lin.max_step || step_rad > self.p.rot.max_step {
                transient.insert(Reasons::STEP_LIMIT);
                self.step_since_ns = Some(now_ns);
                if self.armed {
                    self.latched.insert(Reasons::STEP_LIMIT);
                }
            }
        }
        self.prev = Some(PrevSample {
            session,
            seq,
            t_ns: t_read,
            q: target.q_digitizer_rad,
            flange: parsed.flange,
        });

        // Freshness: a sample that took too long to get here is stale data.
        let late = self.p.max_sample_age_ns > 0
            && t_sample != 0
            && now_ns > t_sample
            && now_ns - t_sample > self.p.max_sample_age_ns;
        if late {
            transient.insert(Reasons::STALE_INPUT);
        } else {
            self.last_fresh_ns = Some(now_ns);
        }

        // Jaw motion.
        let holding_on_motion = self.latched.contains(Reasons::JAW_MOTION);
        let use_displacement = self.mode == GateMode::StopAndReplan && !holding_on_motion;
        let jaw = self
            .jaw
            .push(t_read, &parsed.implant, use_displacement, &self.p.jaw);
        if !jaw.known {
            transient.insert(Reasons::STALE_INPUT);
        }
        if jaw.moving {
            transient.insert(Reasons::JAW_MOTION);
        }
        if self.armed {
            if jaw.moving {
                self.latched.insert(Reasons::JAW_MOTION);
            } else if holding_on_motion {
                let settled = match self.mode {
                    GateMode::Track => jaw.followable_for_ns >= self.p.still_time_ns,
                    GateMode::StopAndReplan => jaw.still_for_ns >= self.p.still_time_ns,
                };
                if settled {
                    // The release: the plan is valid for the jaw where it is now.
                    self.latched.remove(Reasons::JAW_MOTION);
                    self.jaw.set_reference(&parsed.implant);
                }
            }
        }

        // Registration: the target must carry one, and the one the gate was armed with.
        let registered = TargetFlags(target.flags).contains(TargetFlags::REGISTERED)
            && target.registration_id != 0;
        if !registered {
            transient.insert(Reasons::NOT_REGISTERED);
        } else if self.armed {
            if target.registration_id == self.armed_registration {
                self.latched.remove(Reasons::NOT_REGISTERED);
            } else {
                self.latched.insert(Reasons::NOT_REGISTERED);
            }
        }

        // A target step settles once no further jump came for the still time.
        if self.latched.contains(Reasons::STEP_LIMIT)
            && self
                .step_since_ns
                .is_some_and(|t| now_ns.saturating_sub(t) >= self.p.still_time_ns)
        {
            self.latched.remove(Reasons::STEP_LIMIT);
        }

        // A new session resumes once it has delivered a few continuous samples and its
        // target is one step from the last safe pose, or the jaw has been still (then the
        // limiter carries the command there: a bounded approach).
        if self.latched.contains(Reasons::NEW_SESSION) {
            self.new_session_samples = self.new_session_samples.saturating_add(1);
            if self.new_session_samples > self.p.jaw.debounce && jaw.known {
                let near = self
                    .safe
                    .is_some_and(|s| self.within_step(&s.pose, &parsed.flange));
                if near || jaw.still_for_ns >= self.p.still_time_ns {
                    self.latched.remove(Reasons::NEW_SESSION);
                    self.jaw.set_reference(&parsed.implant);
                }
            }
        }

        // What the robot can do with the target.
        let (seed, fig) = self.ik_seed();
        let check = self.robot.check(&parsed.flange, &seed, fig);
        transient |= check.reasons;

        self.latest = Some(Latest {
            flange: parsed.flange,
            implant: parsed.implant,
            registration_id: target.registration_id,
            registered,
            check,
        });
        self.decide(now_ns, transient, Some((parsed.flange, check)), false)
    }

    /// Note the robot's feedback: output link status, and the actual pose against the
    /// commands (lag-aware).
    pub fn on_feedback(&mut self, fb: &Feedback, now_ns: u64) {
        let status = OutputStatus::from_code(fb.status);
        match status {
            Some(OutputStatus::Ok) => self.output_fault = false,
            Some(OutputStatus::LinkLost | OutputStatus::ControllerError) | None => {
                self.output_fault = true
            }
            Some(OutputStatus::Idle | OutputStatus::Connecting) => {}
        }
        if self.output_fault || fb.pose_valid == 0 {
            return;
        }
        let Ok(pose) = dynreg_kinematics::pose::from_rows(&fb.T_D0_D6_actual) else {
            return;
        };
        let q = fb
            .q_actual_rad
            .iter()
            .all(|v| v.is_finite())
            .then_some(fb.q_actual_rad);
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

    /// Call on every wake-up (at least once per period while no target arrives): detects
    /// stale input and returns a synthetic decision when one is due (see the module doc).
    pub fn on_tick(&mut self, now_ns: u64) -> Option<Decision> {
        let fault_before = self.fault;
        let age = self.input_age_ns(now_ns);
        let stale = self.armed && self.fault.is_empty() && age >= self.p.hold_after_ns;
        if self.armed && self.fault.is_empty() && age >= self.p.fault_after_ns {
            self.latch_fault(Reasons::STALE_FAULT);
        }
        let changed = self.fault != fault_before || self.emitted_state != Some(self.state);
        let due = self
            .last_decision_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.p.hold_repeat_ns);
        if !(changed || (stale && due)) {
            return None;
        }
        let mut transient = without(
            self.last_transient,
            Reasons::SPEED_LIMIT | Reasons::ACCEL_LIMIT | Reasons::APPROACHING,
        );
        if stale {
            transient.insert(Reasons::STALE_INPUT);
        }
        Some(self.decide(now_ns, transient, None, true))
    }

    /// Carry out an operator request (see [`ControlOp`]); Register and PlanStep belong to
    /// registration and are refused here.
    pub fn control(&mut self, op: ControlOp, arg: u32, now_ns: u64) -> ControlOutcome {
        let (accepted, message) = match op {
            ControlOp::Arm => self.arm(now_ns),
            ControlOp::Hold => self.hold(),
            ControlOp::Reset => self.reset(now_ns),
            ControlOp::Disarm => self.disarm(),
            ControlOp::SetMode => self.set_mode(arg),
            ControlOp::Query => (true, self.summary(now_ns)),
            ControlOp::Register | ControlOp::PlanStep => (
                false,
                format!("`{op}` is a registration request, not the gate's"),
            ),
        };
        self.refresh_state(now_ns);
        ControlOutcome {
            accepted,
            message,
            state: self.state,
            reasons: self.reasons,
            mode: self.mode,
            registration_id: self.registration_id(),
        }
    }

    /// [`Gate::control`] from a wire request (unknown op codes are refused), as a reply.
    pub fn control_request(&mut self, req: &ControlRequest, now_ns: u64) -> ControlReply {
        match ControlOp::from_code(req.op) {
            Some(op) => self.control(op, req.arg, now_ns).reply(req.token),
            None => ControlOutcome {
                accepted: false,
                message: format!("unknown request code {}", req.op),
                state: self.state,
                reasons: self.reasons,
                mode: self.mode,
                registration_id: self.registration_id(),
            }
            .reply(req.token),
        }
    }

    // ------------------------------------------------------------------ requests

    fn arm(&mut self, now_ns: u64) -> (bool, String) {
        if !self.fault.is_empty() {
            return (false, format!("faulted ({}): reset first", self.fault));
        }
        let age = self.input_age_ns(now_ns);
        let Some(latest) = self.latest.filter(|_| age < self.p.hold_after_ns) else {
            return (
                false,
                if age == u64::MAX {
                    "no target received yet: is registration running?".to_string()
                } else {
                    format!(
                        "no fresh target: the newest is {:.1} ms old",
                        age as f64 * 1e-6
                    )
                },
            );
        };
        if !latest.registered {
            return (false, "not registered: register first".to_string());
        }
        if self.armed {
            let released =
                Reasons(self.latched.0 & (Reasons::OPERATOR_HOLD | Reasons::NOT_REGISTERED).0);
            self.latched
                .remove(Reasons::OPERATOR_HOLD | Reasons::NOT_REGISTERED);
            let changed_id = self.armed_registration != latest.registration_id;
            self.armed_registration = latest.registration_id;
            let mut m = if released.is_empty() {
                "already armed".to_string()
            } else {
                format!("released {released}")
            };
            if changed_id {
                let _ = write!(m, "; now tracking registration {}", latest.registration_id);
            }
            return (true, m);
        }
        // Where the robot is: the newer of its last report and the last pose commanded.
        let reported = self
            .feedback
            .latest
            .filter(|r| self.safe.is_none_or(|s| r.t_ns >= s.t_ns));
        let (origin, seed) = match (reported, self.safe) {
            (Some(r), _) => (
                r.pose,
                r.q.unwrap_or_else(|| self.safe.map_or(self.home_q, |s| s.q)),
            ),
            (None, Some(s)) => (s.pose, s.q),
            (None, None) => {
                return (
                    false,
                    "robot pose unknown: no feedback from the output and nothing commanded yet"
                        .to_string(),
                );
            }
        };
        let check = self.robot.check(&origin, &seed, None);
        if check
            .reasons
            .intersects(Reasons::UNREACHABLE | Reasons::OUTSIDE_WORKSPACE)
        {
            return (
                false,
                format!("the robot's pose is not a safe start ({})", check.reasons),
            );
        }
        self.safe = Some(SafePose {
            pose: origin,
            q: check.q,
            fig: check.fig,
            registration_id: latest.registration_id,
            t_ns: now_ns,
        });
        self.armed = true;
        self.armed_registration = latest.registration_id;
        self.latched = Reasons::empty();
        self.rest();
        self.feedback.clear_commands();
        self.jaw.set_reference(&latest.implant);
        self.last_command_ns = Some(now_ns);
        // The target was checked with the seed of the moment; check it in the armed figure.
        let target_check = self.robot.check(&latest.flange, &check.q, Some(check.fig));
        self.last_transient = without(self.last_transient, ROBOT_REASONS) | target_check.reasons;
        if let Some(l) = self.latest.as_mut() {
            l.check = target_check;
        }
        let gap_mm = translation_distance_mm(&origin, &latest.flange);
        let mut m = format!("armed with registration {}", latest.registration_id);
        if !target_check.reasons.is_empty() {
            let _ = write!(m, "; holding: target {}", target_check.reasons);
        } else if !self.within_step(&origin, &latest.flange) {
            let _ = write!(m, "; approaching the target {gap_mm:.1} mm away");
        }
        (true, m)
    }

    fn hold(&mut self) -> (bool, String) {
        if !self.fault.is_empty() {
            return (
                false,
                format!("faulted ({}): nothing moves; reset first", self.fault),
            );
        }
        if !self.armed {
            return (false, "disarmed: nothing moves; arm first".to_string());
        }
        self.latched.insert(Reasons::OPERATOR_HOLD);
        (true, "holding at the last safe pose until arm".to_string())
    }

    fn disarm(&mut self) -> (bool, String) {
        if !self.fault.is_empty() {
            return (
                false,
                format!(
                    "faulted ({}): the fault stays latched; reset first",
                    self.fault
                ),
            );
        }
        let was = self.armed;
        self.drop_arming();
        (
            true,
            if was {
                "disarmed".to_string()
            } else {
                "already disarmed".to_string()
            },
        )
    }

    fn reset(&mut self, now_ns: u64) -> (bool, String) {
        if self.fault.is_empty() {
            return (
                true,
                format!("not faulted ({}): nothing to reset", self.state),
            );
        }
        let persisting = self.persisting_fault_causes(now_ns);
        if !persisting.is_empty() {
            let mut why = Vec::new();
            if persisting.contains(Reasons::STALE_FAULT) {
                why.push(format!(
                    "stale-fault: no fresh target ({})",
                    match self.input_age_ns(now_ns) {
                        u64::MAX => "none received".to_string(),
                        a => format!("newest {:.0} ms old", a as f64 * 1e-6),
                    }
                ));
            }
            if persisting.contains(Reasons::ENCODER_JUMP) {
                why.push(
                    "encoder-jump: the digitizer has not delivered a continuous sample since"
                        .to_string(),
                );
            }
            if persisting.contains(Reasons::TWO_SESSIONS) {
                why.push(format!(
                    "two-sessions: {} sessions still publishing",
                    self.sessions.live(now_ns, self.p.session_overlap_ns)
                ));
            }
            if persisting.contains(Reasons::FEEDBACK_MISMATCH) {
                why.push("feedback-mismatch: the robot is still moving on its own".to_string());
            }
            return (false, format!("reset refused: {}", why.join("; ")));
        }
        let cleared = self.fault;
        self.fault = Reasons::empty();
        self.last_mismatch = None;
        self.last_jump = None;
        self.drop_arming();
        (true, format!("reset ({cleared}): disarmed; arm to resume"))
    }

    fn set_mode(&mut self, arg: u32) -> (bool, String) {
        let Some(mode) = GateMode::from_code(arg) else {
            return (false, format!("unknown gate mode code {arg}"));
        };
        if mode != self.mode
            && mode == GateMode::StopAndReplan
            && let Some(pose) = self.jaw.latest().copied()
        {
            // Displacement counts from where the jaw is when the mode starts.
            self.jaw.set_reference(&pose);
        }
        self.mode = mode;
        (true, format!("mode {mode}"))
    }

    // ------------------------------------------------------------------ internals

    fn within_step(&self, a: &Pose, b: &Pose) -> bool {
        translation_distance_mm(a, b) <= self.p.lin.max_step
            && rotation_distance_rad(a, b) <= self.p.rot.max_step
    }

    /// IK seed and figure: the last safe solution while armed (continuity, same FIG);
    /// otherwise the robot's reported joints, the last safe ones or home, any figure.
    fn ik_seed(&self) -> ([f64; 6], Option<i32>) {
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

    fn begin_session(&mut self) {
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

    fn latch_fault(&mut self, reason: Reasons) {
        self.fault.insert(reason);
        self.drop_arming();
    }

    fn drop_arming(&mut self) {
        self.armed = false;
        self.armed_registration = 0;
        self.latched = Reasons::empty();
        self.rest();
        self.feedback.clear_commands();
    }

    /// The command stands still: forget speeds and any approach in progress.
    fn rest(&mut self) {
        self.limiter.stop();
        self.approaching = false;
        self.from_rest = true;
    }

    fn persisting_fault_causes(&self, now_ns: u64) -> Reasons {
        let fresh = self.input_age_ns(now_ns) < self.p.hold_after_ns;
        let mut p = Reasons::empty();
        if self.fault.contains(Reasons::STALE_FAULT) && !fresh {
            p.insert(Reasons::STALE_FAULT);
        }
        if self.fault.contains(Reasons::ENCODER_JUMP) && (self.last_sample_jumped || !fresh) {
            p.insert(Reasons::ENCODER_JUMP);
        }
        if self.fault.contains(Reasons::TWO_SESSIONS)
            && self.sessions.live(now_ns, self.p.session_overlap_ns) > 1
        {
            p.insert(Reasons::TWO_SESSIONS);
        }
        if self.fault.contains(Reasons::FEEDBACK_MISMATCH)
            && !self.feedback.robot_at_rest(now_ns, &self.p.feedback)
        {
            p.insert(Reasons::FEEDBACK_MISMATCH);
        }
        p
    }

    /// The state the flags and `transient` reasons imply.
    fn derive(&self, transient: Reasons) -> (GateState, Reasons) {
        let mut reasons = transient | self.latched | self.fault;
        if self.output_fault {
            reasons.insert(Reasons::OUTPUT_FAULT);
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

    fn set_state(&mut self, state: GateState, now_ns: u64) {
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

    fn refresh_state(&mut self, now_ns: u64) {
        let (state, reasons) = self.derive(self.last_transient);
        self.set_state(state, now_ns);
        self.reasons = reasons;
    }

    /// Make the decision: state, the pose to command, the full command.
    fn decide(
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
                            t_ns: now_ns,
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
