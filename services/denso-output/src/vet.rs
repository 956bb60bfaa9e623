//! The output's own check of a command before anything reaches the robot (defence in depth:
//! the gate may be wrong, restarted or impersonated). Pure: a command, the reference pose
//! and `now` in; the pose and joints to send, or the refusal, out. docs/output.md gives every
//! rule.
//!
//! In order, a command is refused when:
//! 1. a value is not finite, or its pose is not a pose ([`OutputRefusal::NotFinite`]): the
//!    rows `T_D0_D6`, the DENSO P `p_denso`, the joints `q_robot_rad`; a rotation part that
//!    is not a rotation counts as not finite;
//! 2. the gate's send stamp `t_gate_send_ns` is 0 or more than [`FUTURE_TOLERANCE_NS`] ahead
//!    of `now` ([`OutputRefusal::BadStamp`]);
//! 3. it is older than `max_command_age` ([`OutputRefusal::TooOld`]);
//! 4. there is no reference pose ([`OutputRefusal::NoActualPose`]);
//! 5. a form of its pose leaves the output's own workspace box, `output.envelope`
//!    ([`OutputRefusal::OutsideEnvelope`]);
//! 6. the arm's joints and figure at the reference are unknown
//!    ([`OutputRefusal::UnknownJoints`]);
//! 7. its figure is not the arm's: another branch (FIG bits 0..2: shoulder, elbow, wrist), or
//!    FIG −1 or unknown bits when the P value is sent ([`OutputRefusal::FigMismatch`]);
//! 8. it has no inverse solution in its FIG within the joint limits, or the joints sent leave
//!    them ([`OutputRefusal::JointLimit`]);
//! 9. its pose is farther from the reference than the allowed step
//!    ([`OutputRefusal::StepFromSent`], [`OutputRefusal::StepFromActual`]);
//! 10. the commands on the wire would exceed the speed limits over some window: the sliding
//!     bound below ([`OutputRefusal::SpeedBound`]);
//! 11. a joint (the inverse kinematics of the command in its FIG, nearest the last joints
//!     sent) would exceed `output.max_joint_speed_deg_s` over some window, the same sliding
//!     bound ([`OutputRefusal::JointStep`]).
//!
//! The pose measured is every form of it the command carries that the robot might get: the
//! rows, the P value and, when the link sends joints (slave mode with J values), the joints'
//! forward kinematics; the step is the largest of their distances to the reference, so a
//! command whose forms disagree cannot smuggle a jump in the form that is sent.
//!
//! # The allowed step (per command)
//! From the last pose sent (the reference after a send):
//! `min(max_step, max_speed · (dt + JITTER_ALLOWANCE)) + FLOAT_TOLERANCE`, for translation and
//! rotation alike, with the gate's `max_step_*` and `max_speed_*`, where `dt` is
//! `min(t_gate_send(command), now) − t_gate_send(reference)` (0 when negative): the gate's own
//! timeline, capped by the output's clock. It never exceeds `max_step`: after a stall the
//! accumulated motion is refused, not sent in one jump. From the robot's actual pose (after
//! a (re)connect, before the first send): one step, `max_step + FLOAT_TOLERANCE`.
//!
//! The per-command rule alone is not a speed bound: its allowance is added to every
//! command, so commands every 2 ms could go at twice the limit, every 0.5 ms at five times.
//!
//! # The sliding speed bound
//! Over ANY window of the output's clock, the path of the commands on the wire is at most
//! `max_speed × window + max_speed × speed_tolerance` (translation, rotation, and each joint
//! with `max_joint_speed`), whatever the send rate: a token bucket ([`Budget`]) per quantity,
//! holding at most `rate × speed_tolerance` after a send, refilled at `rate` by the output's
//! clock, emptied by the distance of every command sent from the previous one. A command
//! whose step is more than the bucket held after the last send plus the refill since is
//! refused. The distance between two commands is at most the path
//! between them, so the bound holds for distances too. The tolerance covers the spread of the
//! delay between the gate's decision and the send (its limiter keeps `max_speed` on its own
//! timeline; any command sent is at most `max_command_age` old), so the gate's regular
//! tracking is never refused by it; a burst is bounded by the tolerance, a sustained speed by
//! the limit.

use std::fmt;

use dynreg_config::gate::GateConfig;
use dynreg_config::output::OutputConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::{DensoP, FIG_AUTO, denso_p_to_pose};
use dynreg_kinematics::ik::{FIG_ALL_BITS, RobotIk};
use dynreg_kinematics::pose::{self, rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{Command, OutputRefusal};

use crate::link::{JOINTS, Skip};

/// How far ahead of the output's clock a gate stamp may be (the same monotonic clock; only a
/// lie or a bug is ahead at all), ns.
pub const FUTURE_TOLERANCE_NS: u64 = 1_000_000;

/// Time added to `dt` for the gate's decide-to-stamp latency and the output's wake-up
/// jitter, ns: one sample period (the per-command rule only).
pub const JITTER_ALLOWANCE_NS: u64 = 2_000_000;

/// Float tolerance on a translation step, mm (pose round trips through P values and rows
/// differ by ~1e-12 mm).
pub const FLOAT_TOLERANCE_MM: f64 = 1e-6;

/// Float tolerance on a rotation step, rad (Euler angles near gimbal lock lose ~1e-8 rad).
pub const FLOAT_TOLERANCE_RAD: f64 = 1e-6;

/// FIG bits that name the arm's branch: RIGHTY/LEFTY, ABOVE/BELOW, FLIP/NONFLIP. The other
/// bits (J1/J4/J6 "double") change when a joint turns through ±180°, which the joint bound
/// tells from a ±360° swing.
pub const BRANCH_BITS: i32 = 7;

/// Joints read back farther than this from the pose read back (their forward kinematics,
/// mm or degrees) are not believed: the arm's joints come from the pose and its FIG then.
pub const JOINTS_AGREE_MM: f64 = 5.0;

/// Quantities the sliding bound tracks: translation (mm), rotation (rad), the six joints
/// (rad).
pub const BOUNDED: usize = 2 + JOINTS;

/// The limits a command is vetted with, in internal units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VetLimits {
    /// `gate.max_step_mm`.
    pub max_step_mm: f64,
    /// `gate.max_step_deg`, in rad.
    pub max_step_rad: f64,
    /// `gate.max_speed_mm_s`.
    pub max_speed_mm_s: f64,
    /// `gate.max_speed_deg_s`, in rad/s.
    pub max_speed_rad_s: f64,
    /// `output.max_command_age_ms`, in ns.
    pub max_age_ns: u64,
    /// `output.max_joint_speed_deg_s`, in rad/s (every joint).
    pub max_joint_speed_rad_s: f64,
    /// `output.speed_tolerance_ms`, in ns: the sliding bound's fixed tolerance is the speed
    /// times this.
    pub speed_tolerance_ns: u64,
    /// `output.envelope.min_mm`: lower corner of the output's own workspace box.
    pub envelope_min_mm: [f64; 3],
    /// `output.envelope.max_mm`: upper corner.
    pub envelope_max_mm: [f64; 3],
}

impl VetLimits {
    /// The gate's step and speed limits and the output's own bounds.
    pub fn from_config(gate: &GateConfig, output: &OutputConfig) -> VetLimits {
        VetLimits {
            max_step_mm: gate.max_step_mm,
            max_step_rad: gate.max_step_deg.to_radians(),
            max_speed_mm_s: gate.max_speed_mm_s,
            max_speed_rad_s: gate.max_speed_deg_s.to_radians(),
            max_age_ns: u64::from(output.max_command_age_ms) * 1_000_000,
            max_joint_speed_rad_s: output.max_joint_speed_deg_s.to_radians(),
            speed_tolerance_ns: u64::from(output.speed_tolerance_ms) * 1_000_000,
            envelope_min_mm: output.envelope.min_mm,
            envelope_max_mm: output.envelope.max_mm,
        }
    }

    /// The allowed step `dt_ns` after the reference was sent: (mm, rad).
    pub fn allowed_from_sent(&self, dt_ns: u64) -> (f64, f64) {
        let t = dt_ns.saturating_add(JITTER_ALLOWANCE_NS) as f64 * 1e-9;
        (
            (self.max_speed_mm_s * t).min(self.max_step_mm) + FLOAT_TOLERANCE_MM,
            (self.max_speed_rad_s * t).min(self.max_step_rad) + FLOAT_TOLERANCE_RAD,
        )
    }

    /// The allowed step from the robot's actual pose: one step (mm, rad).
    pub fn allowed_from_actual(&self) -> (f64, f64) {
        (
            self.max_step_mm + FLOAT_TOLERANCE_MM,
            self.max_step_rad + FLOAT_TOLERANCE_RAD,
        )
    }

    /// The rate of each bounded quantity: mm/s, rad/s, rad/s per joint.
    pub fn rates(&self) -> [f64; BOUNDED] {
        let mut r = [self.max_joint_speed_rad_s; BOUNDED];
        r[0] = self.max_speed_mm_s;
        r[1] = self.max_speed_rad_s;
        r
    }

    /// What each bucket holds at most: the rate times `speed_tolerance`.
    pub fn capacities(&self) -> [f64; BOUNDED] {
        let t = self.speed_tolerance_ns as f64 * 1e-9;
        self.rates().map(|r| r * t)
    }

    /// True when `pose`'s flange position lies inside the envelope (NaN-proof).
    pub fn inside_envelope(&self, pose: &Pose) -> bool {
        let t = &pose.translation.vector;
        (0..3).all(|i| t[i] >= self.envelope_min_mm[i] && t[i] <= self.envelope_max_mm[i])
    }
}

/// The sliding speed bound's state: one token bucket per bounded quantity (translation mm,
/// rotation rad, joints rad), refilled at `rate` by the output's clock and holding at most
/// `rate × speed_tolerance` between sends. A command may spend what the bucket held after the
/// last send plus the refill since; what is left (capped) is carried to the next. So for any
/// two commands sent at `a` and `b`, the path between them is at most
/// `rate × (b − a) + rate × speed_tolerance`: the level after a send is the least, over
/// every earlier send `m`, of `capacity + rate × (now − t_m) − path since m` (and the
/// capacity). A debt within the float tolerance is carried, not forgiven, so no rate of
/// sends earns more than the tolerance once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// What each bucket held just after the last send (at most its capacity; may be a
    /// float tolerance below 0).
    pub level: [f64; BOUNDED],
    /// When that was (the output's clock, ns).
    pub t_ns: u64,
}

impl Budget {
    /// Full buckets at `t_ns` (after a (re)connect: nothing sent on this connection yet).
    pub fn full(limits: &VetLimits, t_ns: u64) -> Budget {
        Budget {
            level: limits.capacities(),
            t_ns,
        }
    }

    /// What a command sent at `t_ns` may spend: the level plus the refill since the last
    /// send (not capped: the window between the two sends counts).
    pub fn at(&self, limits: &VetLimits, t_ns: u64) -> [f64; BOUNDED] {
        let dt = t_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        let rates = limits.rates();
        let mut out = [0.0; BOUNDED];
        for i in 0..BOUNDED {
            out[i] = self.level[i] + rates[i] * dt;
        }
        out
    }

    /// The buckets after a command spending `spend` went out at `t_ns`.
    pub fn after(&self, limits: &VetLimits, t_ns: u64, spend: &[f64; BOUNDED]) -> Budget {
        let mut level = self.at(limits, t_ns);
        let caps = limits.capacities();
        for i in 0..BOUNDED {
            level[i] = (level[i] - spend[i]).min(caps[i]);
        }
        Budget {
            level,
            t_ns: t_ns.max(self.t_ns),
        }
    }
}

/// The arm the output vets joint space with: its closed-form inverse (the configured table
/// and joint limits), and whether the link sends joints (slave mode with J values) or a P
/// value with its FIG (the controller solves it).
#[derive(Debug, Clone)]
pub struct ArmModel {
    /// The robot's inverse kinematics.
    pub ik: RobotIk,
    /// The link sends `q_robot_rad` (slave mode, J values): their forward kinematics is the
    /// pose sent.
    pub sends_joints: bool,
    /// The joints the arm is assumed in when a figure is known but no joints: the seed of the
    /// inverse (the robot's home).
    pub home_q: [f64; JOINTS],
}

/// The arm at the reference: its joints and figure, when known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmJoints {
    /// Joints, rad (controller convention).
    pub q: [f64; JOINTS],
    /// FIG.
    pub fig: i32,
}

impl ArmModel {
    /// The arm's joints and figure from a pose read back: the joints read when they agree
    /// with the pose (within [`JOINTS_AGREE_MM`] / degrees), else the inverse of the pose in
    /// the FIG read with it; the figure read, else the joints' own. `None` when neither is
    /// known: joint space cannot be vetted.
    pub fn joints_of_actual(
        &self,
        pose: &Pose,
        fig_read: i32,
        q_read: Option<[f64; JOINTS]>,
    ) -> Option<ArmJoints> {
        let q_read = q_read.filter(|q| {
            q.iter().all(|v| v.is_finite())
                && self.ik.chain().fk(q).is_ok_and(|fk| {
                    translation_distance_mm(&fk, pose) <= JOINTS_AGREE_MM
                        && rotation_distance_rad(&fk, pose) <= JOINTS_AGREE_MM.to_radians()
                })
        });
        let fig_known = (0..=FIG_ALL_BITS).contains(&fig_read);
        match (q_read, fig_known) {
            (Some(q), true) => Some(ArmJoints { q, fig: fig_read }),
            (Some(q), false) => {
                let fig = self.ik.fig_of(&q);
                (fig != FIG_AUTO).then_some(ArmJoints { q, fig })
            }
            (None, true) => self
                .ik
                .solve_fig(pose, fig_read, &self.home_q)
                .ok()
                .filter(|s| s.within_limits)
                .map(|s| ArmJoints {
                    q: s.q,
                    fig: fig_read,
                }),
            (None, false) => None,
        }
    }
}

/// The pose the output measures the next command's step from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// None: the link is not up, or no actual pose was read back since it came up.
    Unknown,
    /// After a (re)connect (and at start), before anything was sent on this connection: the
    /// robot's actual pose, the newest one read back.
    Actual {
        /// The pose.
        pose: Pose,
        /// As the P value read back.
        p: DensoP,
        /// The arm's joints and figure there, when known ([`ArmModel::joints_of_actual`]).
        joints: Option<ArmJoints>,
        /// When it was read (monotonic ns).
        t_read_ns: u64,
    },
    /// The last pose sent on this connection.
    Sent {
        /// The pose the robot was told (from the P value, or the joints when those are sent).
        pose: Pose,
        /// As a P value (what a final hold writes).
        p: DensoP,
        /// The joints and FIG the robot was told (or that the controller solves the P to).
        joints: ArmJoints,
        /// The gate's stamp of the command sent.
        t_gate_send_ns: u64,
        /// When it went out (the link's `t_sent_ns`, monotonic).
        t_sent_ns: u64,
        /// The sliding bound's buckets just after it went out.
        budget: Budget,
    },
}

impl Reference {
    /// The pose, when known.
    pub fn pose(&self) -> Option<&Pose> {
        match self {
            Reference::Unknown => None,
            Reference::Actual { pose, .. } | Reference::Sent { pose, .. } => Some(pose),
        }
    }

    /// The pose as a P value, when known.
    pub fn p(&self) -> Option<&DensoP> {
        match self {
            Reference::Unknown => None,
            Reference::Actual { p, .. } | Reference::Sent { p, .. } => Some(p),
        }
    }

    /// The arm's joints and figure, when known.
    pub fn joints(&self) -> Option<ArmJoints> {
        match self {
            Reference::Unknown => None,
            Reference::Actual { joints, .. } => *joints,
            Reference::Sent { joints, .. } => Some(*joints),
        }
    }

    /// The sliding bound's buckets for a command vetted at `now_ns`' predecessor: full after
    /// a (re)connect, else as the last send left them.
    pub fn budget(&self, limits: &VetLimits, now_ns: u64) -> Budget {
        match self {
            Reference::Sent { budget, .. } => *budget,
            _ => Budget::full(limits, now_ns),
        }
    }
}

/// What the link is to be told for a vetted command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vetted {
    /// The pose the robot gets (the reference once sent).
    pub pose: Pose,
    /// The P value to send (the command's).
    pub p: DensoP,
    /// The joints and FIG the robot gets (the joints sent, or the inverse of the P in its
    /// FIG nearest the last joints sent).
    pub joints: ArmJoints,
    /// What the command spends of the sliding bound (translation, rotation, joints).
    pub spend: [f64; BOUNDED],
    /// The buckets it was vetted against (committed when it goes out).
    pub budget: Budget,
}

/// Why a command was refused, with the figures (for the log).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refused {
    /// The wire code.
    pub code: OutputRefusal,
    /// The figures behind it.
    pub detail: Detail,
}

/// The figures behind a refusal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Detail {
    /// Which field was not finite (or not a pose).
    Field(&'static str),
    /// The gate's stamp and the output's clock, ns.
    Stamp {
        /// `t_gate_send_ns`.
        t_gate_send_ns: u64,
        /// The output's `now`.
        now_ns: u64,
    },
    /// No reference pose.
    NoReference,
    /// The link itself did not send it (not connected, or older than the connection).
    Skipped(Skip),
    /// The step from the reference and what was allowed.
    Step {
        /// Translation, mm.
        mm: f64,
        /// Rotation, rad.
        rad: f64,
        /// Allowed translation, mm.
        allowed_mm: f64,
        /// Allowed rotation, rad.
        allowed_rad: f64,
        /// The `dt` the allowance was computed for (0 from the actual pose), ns.
        dt_ns: u64,
    },
    /// The flange position outside the envelope, mm.
    Outside([f64; 3]),
    /// The arm's joints are unknown.
    NoJoints,
    /// The command's FIG and the arm's.
    Fig {
        /// The command's (of the joints sent, or the P value's).
        command: i32,
        /// The arm's.
        arm: i32,
    },
    /// No inverse within the joint limits in this FIG (or the joints sent leave them).
    Limits {
        /// The FIG asked for.
        fig: i32,
    },
    /// A bounded quantity would spend more than its bucket holds.
    Bound {
        /// Which (0 translation, 1 rotation, 2.. joint J1..).
        which: usize,
        /// The step, mm or rad.
        step: f64,
        /// What the bucket held, mm or rad.
        held: f64,
    },
}

impl fmt::Display for Refused {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.code)?;
        match self.detail {
            Detail::Field(field) => write!(f, ": {field} is not finite (or not a pose)"),
            Detail::Stamp {
                t_gate_send_ns,
                now_ns,
            } => {
                if t_gate_send_ns == 0 {
                    write!(f, ": the gate's send stamp is 0")
                } else if t_gate_send_ns > now_ns {
                    write!(
                        f,
                        ": stamped {:.3} ms in the future",
                        (t_gate_send_ns - now_ns) as f64 * 1e-6
                    )
                } else {
                    write!(
                        f,
                        ": stamped {:.3} ms ago",
                        (now_ns - t_gate_send_ns) as f64 * 1e-6
                    )
                }
            }
            Detail::NoReference => write!(f, ": no actual robot pose read back yet"),
            Detail::Skipped(Skip::NotConnected) => write!(f, ": the link is not connected"),
            Detail::Skipped(Skip::Stale) => {
                write!(
                    f,
                    ": older than the link's connection (never sent after a reconnect)"
                )
            }
            Detail::Step {
                mm,
                rad,
                allowed_mm,
                allowed_rad,
                dt_ns,
            } => write!(
                f,
                ": {mm:.3} mm / {:.3}° from the reference, allowed {allowed_mm:.3} mm / {:.3}° \
                 (dt {:.1} ms)",
                rad.to_degrees(),
                allowed_rad.to_degrees(),
                dt_ns as f64 * 1e-6
            ),
            Detail::Outside(t) => write!(
                f,
                ": flange at [{:.1}, {:.1}, {:.1}] mm, outside output.envelope",
                t[0], t[1], t[2]
            ),
            Detail::NoJoints => write!(f, ": the arm's joints and figure were not read back"),
            Detail::Fig { command, arm } => {
                write!(f, ": the command's FIG {command}, the arm's {arm}")
            }
            Detail::Limits { fig } => {
                write!(
                    f,
                    ": no inverse solution in FIG {fig} within the joint limits"
                )
            }
            Detail::Bound { which, step, held } => match which {
                0 => write!(
                    f,
                    ": {step:.3} mm, the sliding speed bound holds {held:.3} mm"
                ),
                1 => write!(
                    f,
                    ": {:.3}°, the sliding speed bound holds {:.3}°",
                    step.to_degrees(),
                    held.to_degrees()
                ),
                j => write!(
                    f,
                    ": J{} steps {:.3}°, the joint speed bound holds {:.3}°",
                    j - 1,
                    step.to_degrees(),
                    held.to_degrees()
                ),
            },
        }
    }
}

/// The command's P value.
pub fn command_p(cmd: &Command) -> DensoP {
    DensoP {
        x_mm: cmd.p_denso[0],
        y_mm: cmd.p_denso[1],
        z_mm: cmd.p_denso[2],
        rx_deg: cmd.p_denso[3],
        ry_deg: cmd.p_denso[4],
        rz_deg: cmd.p_denso[5],
        fig: cmd.fig,
    }
}

fn not_finite(field: &'static str) -> Refused {
    Refused {
        code: OutputRefusal::NotFinite,
        detail: Detail::Field(field),
    }
}

fn refused(code: OutputRefusal, detail: Detail) -> Refused {
    Refused { code, detail }
}

/// Vets `cmd` against `reference` at `now_ns` with the robot `arm`. See the module
/// documentation for the rules.
pub fn vet(
    cmd: &Command,
    reference: &Reference,
    limits: &VetLimits,
    arm: &ArmModel,
    now_ns: u64,
) -> Result<Vetted, Refused> {
    // 1. Finite, and poses.
    if !cmd.T_D0_D6.iter().all(|v| v.is_finite()) {
        return Err(not_finite("T_D0_D6"));
    }
    if !cmd.p_denso.iter().all(|v| v.is_finite()) {
        return Err(not_finite("p_denso"));
    }
    if !cmd.q_robot_rad.iter().all(|v| v.is_finite()) {
        return Err(not_finite("q_robot_rad"));
    }
    let rows = pose::from_rows(&cmd.T_D0_D6).map_err(|_| not_finite("T_D0_D6"))?;
    let p = command_p(cmd);
    let p_pose = denso_p_to_pose(&p).map_err(|_| not_finite("p_denso"))?;
    let q_pose = if arm.sends_joints {
        Some(
            arm.ik
                .chain()
                .fk(&cmd.q_robot_rad)
                .map_err(|_| not_finite("q_robot_rad"))?,
        )
    } else {
        None
    };
    let sent_pose = q_pose.unwrap_or(p_pose);

    // 2., 3. The gate's stamp.
    let t = cmd.header.timeline.t_gate_send_ns;
    let stamp = Detail::Stamp {
        t_gate_send_ns: t,
        now_ns,
    };
    if t == 0 || t > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
        return Err(refused(OutputRefusal::BadStamp, stamp));
    }
    if now_ns.saturating_sub(t) > limits.max_age_ns {
        return Err(refused(OutputRefusal::TooOld, stamp));
    }

    // 4. A reference.
    let Some(from) = reference.pose() else {
        return Err(refused(OutputRefusal::NoActualPose, Detail::NoReference));
    };
    let forms = [Some(rows), Some(p_pose), q_pose];

    // 5. The output's own workspace box.
    for form in forms.iter().flatten() {
        if !limits.inside_envelope(form) {
            let v = form.translation.vector;
            return Err(refused(
                OutputRefusal::OutsideEnvelope,
                Detail::Outside([v.x, v.y, v.z]),
            ));
        }
    }

    // 6.-8. Joint space: the arm's figure, the command's, its joints within the limits.
    let Some(arm_now) = reference.joints() else {
        return Err(refused(OutputRefusal::UnknownJoints, Detail::NoJoints));
    };
    let joints = if arm.sends_joints {
        let q = cmd.q_robot_rad;
        let fig = arm.ik.fig_of(&q);
        if fig == FIG_AUTO || (fig & BRANCH_BITS) != (arm_now.fig & BRANCH_BITS) {
            return Err(refused(
                OutputRefusal::FigMismatch,
                Detail::Fig {
                    command: fig,
                    arm: arm_now.fig,
                },
            ));
        }
        if arm.ik.chain().check_limits(&q).is_err() {
            return Err(refused(OutputRefusal::JointLimit, Detail::Limits { fig }));
        }
        ArmJoints { q, fig }
    } else {
        let fig = cmd.fig;
        if !(0..=FIG_ALL_BITS).contains(&fig) || (fig & BRANCH_BITS) != (arm_now.fig & BRANCH_BITS)
        {
            return Err(refused(
                OutputRefusal::FigMismatch,
                Detail::Fig {
                    command: fig,
                    arm: arm_now.fig,
                },
            ));
        }
        match arm.ik.solve_fig(&p_pose, fig, &arm_now.q) {
            Ok(s) if s.within_limits => ArmJoints { q: s.q, fig },
            _ => return Err(refused(OutputRefusal::JointLimit, Detail::Limits { fig })),
        }
    };

    // 9. The step from the reference.
    let ((allowed_mm, allowed_rad), dt_ns, code) = match reference {
        Reference::Unknown => unreachable!("a reference with a pose"),
        Reference::Actual { .. } => (
            limits.allowed_from_actual(),
            0,
            OutputRefusal::StepFromActual,
        ),
        Reference::Sent { t_gate_send_ns, .. } => {
            let dt = t.min(now_ns).saturating_sub(*t_gate_send_ns);
            (
                limits.allowed_from_sent(dt),
                dt,
                OutputRefusal::StepFromSent,
            )
        }
    };
    let (mut mm, mut rad) = (0.0f64, 0.0f64);
    for form in forms.iter().flatten() {
        mm = mm.max(translation_distance_mm(from, form));
        rad = rad.max(rotation_distance_rad(from, form));
    }
    // NaN-proof: a distance that is not a number is not within the bound.
    if !(mm <= allowed_mm && rad <= allowed_rad) {
        return Err(refused(
            code,
            Detail::Step {
                mm,
                rad,
                allowed_mm,
                allowed_rad,
                dt_ns,
            },
        ));
    }

    // 10., 11. The sliding bound: what the buckets hold now.
    let budget = reference.budget(limits, now_ns);
    let held = budget.at(limits, now_ns);
    let mut spend = [0.0; BOUNDED];
    spend[0] = mm;
    spend[1] = rad;
    for i in 0..JOINTS {
        spend[2 + i] = (joints.q[i] - arm_now.q[i]).abs();
    }
    for i in 0..BOUNDED {
        let tolerance = if i == 0 {
            FLOAT_TOLERANCE_MM
        } else {
            FLOAT_TOLERANCE_RAD
        };
        // Written so that a NaN spend (never expected) is refused too.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(spend[i] <= held[i] + tolerance) {
            let code = if i < 2 {
                OutputRefusal::SpeedBound
            } else {
                OutputRefusal::JointStep
            };
            return Err(refused(
                code,
                Detail::Bound {
                    which: i,
                    step: spend[i],
                    held: held[i],
                },
            ));
        }
    }
    Ok(Vetted {
        pose: sent_pose,
        p,
        joints,
        spend,
        budget,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::denso::pose_to_denso_p;
    use dynreg_kinematics::ik::{FIG_FLIP, FIG_J6_DOUBLE};
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
    use dynreg_messages::POSE_IDENTITY;
    use std::sync::LazyLock;

    const MS: u64 = 1_000_000;

    static CELL: LazyLock<dynreg_config::CellConfig> = LazyLock::new(|| {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
        dynreg_config::CellConfig::load(&path).unwrap()
    });

    fn arm() -> ArmModel {
        ArmModel {
            ik: RobotIk::new(CELL.robot_chain()).unwrap(),
            sends_joints: false,
            home_q: CELL.robot_home_rad(),
        }
    }

    fn limits() -> VetLimits {
        VetLimits {
            max_step_mm: 1.0,
            max_step_rad: 1f64.to_radians(),
            max_speed_mm_s: 50.0,
            max_speed_rad_s: 30f64.to_radians(),
            max_age_ns: 20 * MS,
            max_joint_speed_rad_s: 90f64.to_radians(),
            speed_tolerance_ns: 25 * MS,
            envelope_min_mm: [400.0, -400.0, 200.0],
            envelope_max_mm: [1100.0, 400.0, 950.0],
        }
    }

    fn at(x: f64, rz_deg: f64) -> Pose {
        from_translation_xyz_fixed_deg([700.0 + x, 0.0, 500.0], [180.0, 0.0, rz_deg])
    }

    /// The arm's joints at `pose`, nearest home (its figure included).
    fn joints_at(pose: &Pose) -> ArmJoints {
        let s = arm()
            .ik
            .solve_nearest(pose, &CELL.robot_home_rad())
            .unwrap();
        assert!(s.within_limits);
        ArmJoints { q: s.q, fig: s.fig }
    }

    fn cmd(pose: &Pose, t_gate_send_ns: u64) -> Command {
        let j = joints_at(pose);
        let p = pose_to_denso_p(pose, j.fig);
        let mut c = Command {
            motion_allowed: 1,
            T_D0_D6: pose::to_rows(pose),
            p_denso: [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg],
            fig: j.fig,
            q_robot_rad: j.q,
            ..Command::default()
        };
        c.header.timeline.t_gate_send_ns = t_gate_send_ns;
        c
    }

    fn sent(pose: &Pose, t_gate_send_ns: u64, t_sent_ns: u64) -> Reference {
        let j = joints_at(pose);
        Reference::Sent {
            pose: *pose,
            p: pose_to_denso_p(pose, j.fig),
            joints: j,
            t_gate_send_ns,
            t_sent_ns,
            budget: Budget::full(&limits(), t_sent_ns),
        }
    }

    fn actual(pose: &Pose) -> Reference {
        let j = joints_at(pose);
        Reference::Actual {
            pose: *pose,
            p: pose_to_denso_p(pose, j.fig),
            joints: Some(j),
            t_read_ns: 0,
        }
    }

    fn vet(
        c: &Command,
        r: &Reference,
        l: &VetLimits,
        joints: Option<()>,
        now: u64,
    ) -> Result<Vetted, Refused> {
        let mut a = arm();
        a.sends_joints = joints.is_some();
        super::vet(c, r, l, &a, now)
    }

    fn code(r: Result<Vetted, Refused>) -> Option<OutputRefusal> {
        r.err().map(|e| e.code)
    }

    #[test]
    fn a_command_within_the_speed_bound_passes_and_names_the_pose_to_send() {
        let now = 1000 * MS;
        let reference = sent(&at(0.0, 0.0), now - 2 * MS, now - 2 * MS);
        // 2 ms at 50 mm/s = 0.1 mm; one step of up to 0.2 mm passes (the per-command rule's
        // jitter allowance; the sliding bound's tolerance holds 1.25 mm).
        let c = cmd(&at(0.19, 0.0), now);
        let v = vet(&c, &reference, &limits(), None, now).unwrap();
        assert!((v.pose.translation.vector.x - 700.19).abs() < 1e-9);
        assert_eq!(v.p.fig, joints_at(&at(0.0, 0.0)).fig);
        let c = cmd(&at(0.21, 0.0), now);
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::StepFromSent)
        );
    }

    /// Sends `step_mm` every `period_ns` from a fresh start, committing each as the stage
    /// does; returns how many went out before the first refusal (and its code), at most `n`.
    fn run_at(step_mm: f64, period_ns: u64, n: usize) -> (usize, Option<OutputRefusal>) {
        let l = limits();
        let mut now = 1000 * MS;
        let mut reference = sent(&at(0.0, 0.0), now, now);
        for k in 0..n {
            now += period_ns;
            let c = cmd(&at(step_mm * (k + 1) as f64, 0.0), now);
            match vet(&c, &reference, &l, None, now) {
                Ok(v) => {
                    reference = Reference::Sent {
                        pose: v.pose,
                        p: v.p,
                        joints: v.joints,
                        t_gate_send_ns: now,
                        t_sent_ns: now,
                        budget: v.budget.after(&l, now, &v.spend),
                    };
                }
                Err(e) => return (k, Some(e.code)),
            }
        }
        (n, None)
    }

    #[test]
    fn a_sustained_step_faster_than_the_limit_is_refused_within_the_tolerance() {
        // 0.19 mm every 2 ms is 95 mm/s: each step passes the per-command rule, but the
        // sliding bound (50 mm/s plus 1.25 mm) refuses it once the tolerance is spent:
        // the k-th step may spend 1.35 − (k − 1) · 0.09 mm: 13 go out.
        let (passed, code) = run_at(0.19, 2 * MS, 100);
        assert_eq!(code, Some(OutputRefusal::SpeedBound));
        assert_eq!(passed, 13);
        let travelled = 0.19 * passed as f64;
        assert!(travelled <= 50.0 * (passed as f64 * 0.002) + 1.25 + 1e-6);
        // 5× the limit at 0.5 ms (the old allowance): refused as soon as 1.25 mm are spent.
        let (passed, code) = run_at(0.125, MS / 2, 100);
        assert_eq!(code, Some(OutputRefusal::SpeedBound));
        assert!(passed <= 13, "{passed}");
        // At the limit, whatever the rate: never refused.
        for period in [MS / 4, MS / 2, 2 * MS, 8 * MS] {
            let step = 50.0 * period as f64 * 1e-9;
            assert_eq!(run_at(step, period, 400), (400, None), "period {period}");
        }
    }

    #[test]
    fn a_flipped_wrist_for_the_same_flange_pose_is_refused() {
        let now = 1000 * MS;
        let pose = at(0.0, 0.0);
        let reference = sent(&pose, now - 2 * MS, now - 2 * MS);
        let arm_fig = joints_at(&pose).fig;
        // The same P value in the other wrist figure: the controller would swing J4/J6.
        let mut c = cmd(&pose, now);
        c.fig = arm_fig ^ FIG_FLIP;
        let e = vet(&c, &reference, &limits(), None, now).unwrap_err();
        assert_eq!(e.code, OutputRefusal::FigMismatch);
        assert!(e.to_string().contains("FIG"), "{e}");
        // FIG −1: the controller would choose.
        c.fig = -1;
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::FigMismatch)
        );
        // Sending joints: the flipped solution's joints (same flange pose, FK agrees).
        let a = arm();
        let flipped =
            a.ik.solve_fig(&pose, arm_fig ^ FIG_FLIP, &joints_at(&pose).q)
                .unwrap();
        let fk = a.ik.chain().fk(&flipped.q).unwrap();
        assert!(translation_distance_mm(&fk, &pose) < 1e-6);
        let mut c = cmd(&pose, now);
        c.q_robot_rad = flipped.q;
        assert_eq!(
            code(vet(&c, &reference, &limits(), Some(()), now)),
            Some(OutputRefusal::FigMismatch)
        );
        // The unflipped command passes both ways.
        assert!(vet(&cmd(&pose, now), &reference, &limits(), None, now).is_ok());
        assert!(vet(&cmd(&pose, now), &reference, &limits(), Some(()), now).is_ok());
    }

    #[test]
    fn a_joint_swing_the_figure_hides_is_refused_by_the_joint_bound() {
        let now = 1000 * MS;
        let pose = at(0.0, 0.0);
        let reference = sent(&pose, now - 2 * MS, now - 2 * MS);
        let j = joints_at(&pose);
        // J6 by 360° (the J6 DOUBLE bit): the same flange pose, the same branch.
        let mut c = cmd(&pose, now);
        c.fig = j.fig ^ FIG_J6_DOUBLE;
        let e = vet(&c, &reference, &limits(), None, now).unwrap_err();
        assert!(
            matches!(e.code, OutputRefusal::JointStep | OutputRefusal::JointLimit),
            "{e}"
        );
        // Joints sent 3° from the last ones on J1 in 2 ms (90°/s allows 2.25° at most).
        let mut c = cmd(&pose, now);
        c.q_robot_rad[0] += 3f64.to_radians();
        c.T_D0_D6 = pose::to_rows(&arm().ik.chain().fk(&c.q_robot_rad).unwrap());
        let p = pose_to_denso_p(&arm().ik.chain().fk(&c.q_robot_rad).unwrap(), j.fig);
        c.p_denso = [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg];
        let mut l = limits();
        l.max_step_mm = 100.0;
        l.max_speed_mm_s = 1e6;
        l.max_step_rad = 1.0;
        l.max_speed_rad_s = 1e6;
        let e = vet(&c, &reference, &l, Some(()), now).unwrap_err();
        assert_eq!(e.code, OutputRefusal::JointStep, "{e}");
        assert!(e.to_string().contains("J1"), "{e}");
    }

    #[test]
    fn the_envelope_and_unknown_joints_are_refused() {
        let now = 1000 * MS;
        let mut l = limits();
        l.envelope_max_mm[0] = 700.5;
        let reference = sent(&at(0.0, 0.0), now - 2 * MS, now - 2 * MS);
        assert!(vet(&cmd(&at(0.09, 0.0), now), &reference, &l, None, now).is_ok());
        l.envelope_max_mm[0] = 700.05;
        let e = vet(&cmd(&at(0.09, 0.0), now), &reference, &l, None, now).unwrap_err();
        assert_eq!(e.code, OutputRefusal::OutsideEnvelope);
        // The arm's pose known, its joints and figure not: nothing is sent.
        let pose = at(0.0, 0.0);
        let unknown = Reference::Actual {
            pose,
            p: pose_to_denso_p(&pose, -1),
            joints: None,
            t_read_ns: 0,
        };
        assert_eq!(
            code(vet(&cmd(&pose, now), &unknown, &limits(), None, now)),
            Some(OutputRefusal::UnknownJoints)
        );
        // A pose read back with its FIG gives the joints; with neither, none.
        let a = arm();
        let j = joints_at(&pose);
        let from_fig = a.joints_of_actual(&pose, j.fig, None).unwrap();
        assert!(
            from_fig
                .q
                .iter()
                .zip(&j.q)
                .all(|(x, y)| (x - y).abs() < 1e-6)
        );
        assert_eq!(a.joints_of_actual(&pose, -1, None), None);
        // Joints read back that disagree with the pose are not believed.
        let mut wrong = j.q;
        wrong[0] += 0.2;
        let believed = a.joints_of_actual(&pose, j.fig, Some(wrong)).unwrap();
        assert!((believed.q[0] - j.q[0]).abs() < 1e-6);
        assert_eq!(a.joints_of_actual(&pose, -1, Some([0.0; 6])), None);
    }

    #[test]
    fn the_step_never_exceeds_max_step_however_long_since_the_last_send() {
        let now = 1000 * MS;
        let reference = sent(&at(0.0, 0.0), now - 300 * MS, now - 300 * MS);
        let ok = cmd(&at(0.999, 0.0), now - MS);
        assert!(vet(&ok, &reference, &limits(), None, now).is_ok());
        // A 300 ms stall (docs/output.md): 4 mm accumulated. Refused, not sent in one jump.
        let jump = cmd(&at(4.1, 0.0), now - MS);
        let e = vet(&jump, &reference, &limits(), None, now).unwrap_err();
        assert_eq!(e.code, OutputRefusal::StepFromSent);
        assert!(e.to_string().contains("4.100 mm"), "{e}");
        // Rotation alike.
        let turn = cmd(&at(0.0, 1.01), now - MS);
        assert_eq!(
            code(vet(&turn, &reference, &limits(), None, now)),
            Some(OutputRefusal::StepFromSent)
        );
    }

    #[test]
    fn dt_is_the_gate_timeline_capped_by_the_output_clock() {
        // The reference went out late (1 ms ago, stamped 8 ms ago: the output was descheduled
        // between draining and sending it); the next command is on time, 6 ms of the gate's
        // steps (0.3 mm) later. The gate's timeline counts, not the output's delivery jitter.
        let now = 1000 * MS;
        let reference = sent(&at(0.0, 0.0), now - 8 * MS, now - MS);
        let c = cmd(&at(0.3, 0.0), now - 2 * MS);
        assert!(vet(&c, &reference, &limits(), None, now).is_ok());
        let c = cmd(&at(0.41, 0.0), now - 2 * MS);
        let e = vet(&c, &reference, &limits(), None, now).unwrap_err();
        assert!(matches!(e.detail, Detail::Step { dt_ns, .. } if dt_ns == 6 * MS));
        // A stamp ahead of the output's clock (within the tolerance) buys no time.
        let reference = sent(&at(0.0, 0.0), now - 2 * MS, now - 2 * MS);
        let c = cmd(&at(0.22, 0.0), now + MS);
        let e = vet(&c, &reference, &limits(), None, now).unwrap_err();
        assert_eq!(e.code, OutputRefusal::StepFromSent);
        assert!(matches!(e.detail, Detail::Step { dt_ns, .. } if dt_ns == 2 * MS));
        // And a stamp going backwards gives dt 0: only the jitter allowance (0.1 mm).
        let reference = sent(&at(0.0, 0.0), now, now - 10 * MS);
        assert!(
            vet(
                &cmd(&at(0.09, 0.0), now - MS),
                &reference,
                &limits(),
                None,
                now
            )
            .is_ok()
        );
        assert!(
            vet(
                &cmd(&at(0.11, 0.0), now - MS),
                &reference,
                &limits(),
                None,
                now
            )
            .is_err()
        );
    }

    #[test]
    fn from_the_actual_pose_one_step_is_allowed() {
        let now = 1000 * MS;
        let reference = actual(&at(0.0, 0.0));
        assert!(vet(&cmd(&at(0.99, 0.0), now), &reference, &limits(), None, now).is_ok());
        assert_eq!(
            code(vet(
                &cmd(&at(1.01, 0.0), now),
                &reference,
                &limits(),
                None,
                now
            )),
            Some(OutputRefusal::StepFromActual)
        );
        assert_eq!(
            code(vet(
                &cmd(&at(0.0, 0.0), now),
                &Reference::Unknown,
                &limits(),
                None,
                now
            )),
            Some(OutputRefusal::NoActualPose)
        );
    }

    #[test]
    fn non_finite_values_anywhere_are_refused_first() {
        let now = 1000 * MS;
        let reference = actual(&at(0.0, 0.0));
        let good = cmd(&at(0.0, 0.0), now);
        let mut c = good;
        c.T_D0_D6[3] = f64::NAN;
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::NotFinite)
        );
        let mut c = good;
        c.p_denso[5] = f64::INFINITY;
        c.header.timeline.t_gate_send_ns = 0; // NotFinite wins over BadStamp
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::NotFinite)
        );
        let mut c = good;
        c.q_robot_rad[2] = f64::NAN;
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::NotFinite)
        );
        // A matrix that is not a rotation is not a pose.
        let mut c = good;
        c.T_D0_D6 = POSE_IDENTITY;
        c.T_D0_D6[0] = 2.0;
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::NotFinite)
        );
    }

    #[test]
    fn stamps_zero_future_or_old_are_refused() {
        let now = 1000 * MS;
        let reference = actual(&at(0.0, 0.0));
        let with = |t| cmd(&at(0.0, 0.0), t);
        assert_eq!(
            code(vet(&with(0), &reference, &limits(), None, now)),
            Some(OutputRefusal::BadStamp)
        );
        assert!(vet(&with(now + MS), &reference, &limits(), None, now).is_ok());
        assert_eq!(
            code(vet(&with(now + MS + 1), &reference, &limits(), None, now)),
            Some(OutputRefusal::BadStamp)
        );
        assert!(vet(&with(now - 20 * MS), &reference, &limits(), None, now).is_ok());
        assert_eq!(
            code(vet(
                &with(now - 20 * MS - 1),
                &reference,
                &limits(),
                None,
                now
            )),
            Some(OutputRefusal::TooOld)
        );
    }

    #[test]
    fn forms_that_disagree_are_measured_by_the_farthest() {
        let now = 1000 * MS;
        let reference = actual(&at(0.0, 0.0));
        // Rows at the reference, P value 5 mm away: the P value is what variable mode sends.
        let mut c = cmd(&at(0.0, 0.0), now);
        c.p_denso[0] += 5.0;
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::StepFromActual)
        );
        // And the other way round.
        let mut c = cmd(&at(0.0, 0.0), now);
        c.T_D0_D6[3] += 5.0;
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::StepFromActual)
        );
    }

    #[test]
    fn sent_joints_are_vetted_by_their_forward_kinematics() {
        let chain = CELL.robot_chain();
        let q = CELL.robot_home_rad();
        let home = chain.fk(&q).unwrap();
        let now = 1000 * MS;
        let reference = actual(&home);
        let mut c = cmd(&home, now);
        c.q_robot_rad = q;
        let v = vet(&c, &reference, &limits(), Some(()), now).unwrap();
        assert!(translation_distance_mm(&v.pose, &home) < 1e-9);
        // Joints that disagree with the pose: refused although rows and P are fine.
        c.q_robot_rad[0] += 0.01;
        assert_eq!(
            code(vet(&c, &reference, &limits(), Some(()), now)),
            Some(OutputRefusal::StepFromActual)
        );
        // Without joints sent, the joints only have to be finite.
        assert!(vet(&c, &reference, &limits(), None, now).is_ok());
    }
}
