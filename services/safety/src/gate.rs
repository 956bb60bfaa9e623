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
//!     wait for target / feedback / control, or until gate.next_deadline_ns() (≤ one tick)
//!     for each feedback: gate.on_feedback(&fb, now)
//!     for each target:   publish gate.on_target(&target, now).command   (stamp t_gate_*)
//!     for each request:  let r = gate.request(&req, now); reply with gate.reply(&r, req.token)
//!     then, every wake-up: if let Some(d) = gate.on_tick(now) { publish d.command }
//! }
//! before exiting: publish gate.final_hold(now).command (nothing may move)
//! ```
//! [`Gate::on_tick`] returns a synthetic decision ([`HeaderFlags::SYNTHETIC`], the last
//! header's seq) when the state changed without a target (an operator request, a stale
//! fault, the output lost) and, while armed with stale input, every `hold_repeat_ms` so the
//! output keeps being told to hold. The gate fills every field of the [`Command`] except the
//! timeline stamps, which are the process's (`t_gate_recv_ns`, `t_gate_send_ns`).
//!
//! # The jobs, one file each
//! - `target`: the per-target checks (values, stamps, sample quality, sessions, continuity,
//!   freshness, jaw motion, registration, what the robot can do with the target);
//! - `output`: watching the output (fresh feedback, its status, its refusals, where it
//!   measures the next step from) and the robot's reported pose against the commands;
//! - `decide`: the state, the pose to command and the command itself, from a target or
//!   from the timer;
//! - `requests` and `reply`: operator requests and their typed replies ([`GateReply`]);
//! - helpers: `input` (value and stamp checks, sessions), `jaw` (motion), `limiter` (rate
//!   limits), `robot` (IK, margins, conditioning, workspace), `feedback` (commands versus
//!   the robot's reported pose), `params` (the thresholds in internal units).
//!
//! # States and reasons
//! - `Disarmed`: nothing moves (`motion_allowed = 0`, reason `not-armed`) until
//!   [`ControlOp::Arm`]; arming is refused without a fresh registered target, with a fault
//!   latched, for another registration than the one the operator named, or without a fresh
//!   robot pose from a connected output.
//! - `Tracking`: the command moves from the last safe pose toward the target through the
//!   rate limiter (`speed-limit`, `accel-limit` while it limits; `approaching` on a bounded
//!   approach after arming or a hold when the target is more than one step away).
//! - `Holding`: any hold reason is active; the command repeats the last safe pose
//!   (`motion_allowed = 1`), never anything new. After the output was lost or refused a
//!   command, the last safe pose is first re-seated at the output's reference pose.
//! - `Faulted`: latched, `motion_allowed = 0`: `stale-fault`, `encoder-jump`,
//!   `two-sessions`, `feedback-mismatch`, `controller-error`. Only [`ControlOp::Reset`] leaves it (to
//!   `Disarmed`), and only once the cause is gone; otherwise the reset is refused naming it.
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
//! [`Gate::on_target`], [`Gate::on_feedback`] and [`Gate::on_tick`] allocate nothing: the
//! inverse kinematics, the Jacobian and its conditioning, the limiter and the histories all
//! live on the stack or in buffers sized at [`Gate::new`].

mod decide;
mod feedback;
mod input;
pub mod jaw;
mod limiter;
mod live;
mod output;
mod params;
mod reply;
mod requests;
mod robot;
mod target;

use std::fmt::Write as _;
use std::path::Path;

use dynreg_config::Check;
use dynreg_config::commissioning::ArmPermit;
pub use dynreg_config::gate::GateConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::ik::RobotIk;
use dynreg_kinematics::pose::to_rows;
#[allow(unused_imports)] // named by the module documentation
use dynreg_messages::{
    Command, ControlOp, GateMode, GateState, Header, HeaderFlags, MAX_JOINTS, OutputRefusal,
    OutputStatus, PoseRows, Reasons, SampleQuality,
};

use feedback::FeedbackMonitor;
use input::Sessions;
pub use input::{InvalidInput, MAX_FUTURE_STAMP_NS, WhichPose};
use jaw::JawMonitor;
use limiter::Limiter;
use output::{Lost, OutputWatch};
use params::Params;
pub use reply::{GateReply, PersistingCause, PoseUnknown};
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
        | Reasons::NEW_SESSION.0
        | Reasons::OUTPUT_LOST.0
        | Reasons::OUTPUT_REFUSED.0
        | Reasons::DEGRADED_SAMPLE.0
        | Reasons::NOT_LIVE_SOURCE.0
        | Reasons::PLAN_JUMP.0,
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
        | Reasons::FEEDBACK_MISMATCH.0
        | Reasons::CONTROLLER_ERROR.0,
);

/// Sample quality bits that mean "not a fresh good reading": the sample holds
/// (`degraded-sample`), is not fresh and does not feed the jaw-motion monitor.
pub const DEGRADED_QUALITY: SampleQuality = SampleQuality(
    SampleQuality::DEVICE_STALE.0 | SampleQuality::RESYNCED.0 | SampleQuality::OUT_OF_RANGE.0,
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

/// The previous valid sample, for continuity checks within a session.
#[derive(Debug, Clone, Copy)]
struct PrevSample {
    session: u64,
    seq: u64,
    /// When it was read (`t_sample_ns`).
    t_ns: u64,
    q: [f64; MAX_JOINTS],
    flange: Pose,
    /// The registration the target carried, and its tool-in-implant relation
    /// (`T_D0_implant⁻¹ · T_D0_D6_measured`; `None`: unregistered or a calibration move).
    registration_id: u64,
    relation: Option<Pose>,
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

/// The last pose commanded with motion allowed (or re-seated at the output's reference).
#[derive(Debug, Clone, Copy)]
struct SafePose {
    pose: Pose,
    q: [f64; 6],
    fig: i32,
    registration_id: u64,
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
    /// The command stands (arming, holding, a re-seat): the next tracking step starts from
    /// rest and decides whether it is a bounded approach.
    from_rest: bool,
    /// Speed of the target itself between the last two samples (mm/s, rad/s).
    target_speed: (f64, f64),
    safe: Option<SafePose>,
    feedback: FeedbackMonitor,
    output: OutputWatch,
    holds: HoldStats,
    state: GateState,
    reasons: Reasons,
    last_transient: Reasons,
    emitted_state: Option<GateState>,
    /// The output-watch reasons the last command carried.
    emitted_output: Reasons,
    last_header: Header,
    last_decision_ns: Option<u64>,
    last_command_ns: Option<u64>,
    command_count: u64,
    last_invalid: Option<InvalidInput>,
    last_degraded: SampleQuality,
    last_jump: Option<(usize, f64, f64)>,
    last_mismatch: Option<(f64, f64)>,
    /// The HRESULT the output reported with the latest controller error.
    last_controller_error: Option<i32>,
    /// Synthetic sources (`sim`, `replay`) may be tracked: the configuration names the
    /// controller as simulated (`[output] controller = "simulated"`). The null output is
    /// recognised from the feedback's `output_mode` whatever this says.
    synthetic_allowed: bool,
    /// The newest feedback's `output_mode` (0 = none yet).
    output_mode: u32,
    /// Why the gate disarmed itself (not an operator), until the next arm.
    disarmed_by: Option<live::DisarmCause>,
    /// The source code of the newest target (0 = none yet).
    last_source: u32,
    /// What arming needs besides the gate's own rules: a passing commissioning record for
    /// the configured cell ([`Gate::set_commissioning`]); `None` = not checked.
    commissioning: Option<ArmPermit>,
    /// The last relation jump: (mm, deg, allowed mm) for the summary.
    last_plan_jump: Option<(f64, f64, f64)>,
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
            output: OutputWatch::default(),
            holds: HoldStats::default(),
            state: GateState::Disarmed,
            reasons: Reasons::NOT_ARMED,
            last_transient: Reasons::empty(),
            emitted_state: None,
            emitted_output: Reasons::empty(),
            last_header: Header::default(),
            last_decision_ns: None,
            last_command_ns: None,
            command_count: 0,
            last_invalid: None,
            last_degraded: SampleQuality::empty(),
            last_jump: None,
            last_mismatch: None,
            last_controller_error: None,
            synthetic_allowed: false,
            output_mode: 0,
            disarmed_by: None,
            last_source: 0,
            commissioning: None,
            last_plan_jump: None,
        })
    }

    /// Arming from `Disarmed` also needs `permit` (a passing commissioning record for the
    /// configured cell, or a configuration that names the simulated controller): the gate
    /// reads the record at each such arm request, never while armed. `dynreg-safety` sets
    /// it from the configuration at start; a gate without one (library tests) does not check.
    pub fn set_commissioning(&mut self, permit: ArmPermit) {
        self.commissioning = Some(permit);
    }

    /// Sets the feed of moves along the plan (`[plan] feed_mm_s`, `feed_deg_s`): the tool-in-
    /// implant relation of the targets may change no faster (the `plan-jump` rule). Both must
    /// be positive and finite; others are ignored (the defaults stay).
    pub fn set_plan_feed(&mut self, feed_mm_s: f64, feed_deg_s: f64) {
        if feed_mm_s.is_finite() && feed_mm_s > 0.0 && feed_deg_s.is_finite() && feed_deg_s > 0.0 {
            self.p.plan_feed_mm_s = feed_mm_s;
            self.p.plan_feed_rad_s = feed_deg_s.to_radians();
        }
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

    /// How often the last safe pose was re-seated at the output's reference pose (after the
    /// output was lost or refused a command), and the pose of the latest re-seat.
    pub fn reseats(&self) -> (u64, Option<PoseRows>) {
        (
            self.output.reseats,
            self.output.last_reseat.map(|p| to_rows(&p)),
        )
    }

    /// Age of the newest fresh target at `now_ns`, ns (`u64::MAX` when none yet).
    pub fn input_age_ns(&self, now_ns: u64) -> u64 {
        self.last_fresh_ns
            .map_or(u64::MAX, |t| now_ns.saturating_sub(t))
    }

    /// Age of the newest feedback from the output (by arrival) at `now_ns`, ns (`u64::MAX`
    /// when none yet).
    pub fn output_age_ns(&self, now_ns: u64) -> u64 {
        self.output
            .arrival_ns
            .map_or(u64::MAX, |t| now_ns.saturating_sub(t))
    }

    /// When the input goes stale if no target arrives first (the stale-input hold falls due),
    /// while armed with fresh input; `None` otherwise. The process wakes by then, so the
    /// hold leaves `hold_after_ms` after the last target, not up to a tick later.
    pub fn stale_deadline_ns(&self) -> Option<u64> {
        let t = self.last_fresh_ns?;
        (self.armed && self.fault.is_empty()).then(|| t.saturating_add(self.p.hold_after_ns))
    }

    /// When the output counts as lost if no feedback arrives first, while armed and not
    /// already lost; `None` otherwise.
    pub fn output_deadline_ns(&self) -> Option<u64> {
        let t = self.output.arrival_ns?;
        (self.armed && self.fault.is_empty() && self.output.lost.is_none())
            .then(|| t.saturating_add(self.p.output_timeout_ns))
    }

    /// The earlier of [`Gate::stale_deadline_ns`] and [`Gate::output_deadline_ns`]: when the
    /// process must call [`Gate::on_tick`] at the latest.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        match (self.stale_deadline_ns(), self.output_deadline_ns()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The earliest time after `now_ns` at which [`Gate::on_tick`] has something to do: the
    /// stale-input hold, the lost-output hold, the next repeat of the stale-input hold
    /// (`hold_repeat_ms`) and the stale-input fault (`fault_after_ms`). The process sleeps
    /// until then at most, so every timed rule fires on time, not on a polling tick.
    pub fn next_wake_ns(&self, now_ns: u64) -> Option<u64> {
        let watching = self.armed && self.fault.is_empty();
        let repeat = self.stale_deadline_ns().map(|stale| {
            let next = self
                .last_decision_ns
                .map_or(stale, |t| t.saturating_add(self.p.hold_repeat_ns));
            next.max(stale)
        });
        let fault = self
            .last_fresh_ns
            .filter(|_| watching)
            .map(|t| t.saturating_add(self.p.fault_after_ns));
        [
            self.stale_deadline_ns(),
            self.output_deadline_ns(),
            repeat,
            fault,
        ]
        .into_iter()
        .flatten()
        .filter(|&due| due > now_ns)
        .min()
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
            "{} ({}), mode {}, registration {:016x}, holds {} ({:.1} s)",
            self.state,
            self.reasons,
            self.mode,
            self.registration_id(),
            self.holds.count,
            self.holds.total_ns_at(now_ns) as f64 * 1e-9
        );
        if !self.fault.is_empty() {
            let _ = write!(s, "; {}", self.fault_detail());
        } else {
            if self.reasons.contains(Reasons::INVALID_VALUE)
                && let Some(e) = self.last_invalid
            {
                let _ = write!(s, "; {e}");
            }
            if self.reasons.contains(Reasons::DEGRADED_SAMPLE) {
                let _ = write!(s, "; sample {}", self.last_degraded);
            }
            if self.reasons.contains(Reasons::PLAN_JUMP)
                && let Some((mm, deg, allowed)) = self.last_plan_jump
            {
                let _ = write!(
                    s,
                    "; plan jump {mm:.3} mm {deg:.3} deg (feed allows {allowed:.3} mm): arm again"
                );
            }
            match self.output.lost {
                Some(Lost::Silent) => {
                    let _ = write!(
                        s,
                        "; output silent {:.0} ms",
                        self.output_age_ns(now_ns) as f64 * 1e-6
                    );
                }
                Some(Lost::Status(code)) => {
                    let _ = write!(s, "; output {}", output::status_name(code));
                }
                None => {}
            }
            if let Some(r) = self.output.refused {
                let _ = write!(s, "; output refused: {}", output::refusal_name(r.code));
            }
            if let Some(why) = self.output.reseat_blocked {
                let _ = write!(s, "; the output's reference pose is no safe start ({why})");
            }
            if self.reasons.contains(Reasons::NOT_LIVE_SOURCE) {
                let _ = write!(s, "; {}", self.not_live_detail());
            }
            if let Some(cause) = self.disarmed_by {
                let _ = write!(s, "; {cause}");
            }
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
        if self.fault.contains(Reasons::CONTROLLER_ERROR) {
            parts.push(match self.last_controller_error {
                Some(h) if h != 0 => format!(
                    "the controller reported an error (HRESULT 0x{:08X}: slave mode dropped, \
                     an error code or motors off); reset once the output is ok",
                    h as u32
                ),
                _ => "the controller reported an error (slave mode dropped, an error code or \
                      motors off); reset once the output is ok"
                    .to_string(),
            });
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
}
