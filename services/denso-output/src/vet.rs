//! The output's own check of a command before anything reaches the robot (defence in depth:
//! the gate may be wrong, restarted or impersonated). Pure: a command, the reference pose
//! and `now` in; the pose to send, or the refusal, out. docs/output.md gives every rule.
//!
//! In order, a command is refused when:
//! 1. a value is not finite, or its pose is not a pose ([`OutputRefusal::NotFinite`]): the
//!    rows `T_D0_D6`, the DENSO P `p_denso`, the joints `q_robot_rad`; a rotation part that
//!    is not a rotation counts as not finite;
//! 2. the gate's send stamp `t_gate_send_ns` is 0 or more than [`FUTURE_TOLERANCE_NS`] ahead
//!    of `now` ([`OutputRefusal::BadStamp`]);
//! 3. it is older than `max_command_age` ([`OutputRefusal::TooOld`]);
//! 4. there is no reference pose ([`OutputRefusal::NoActualPose`]);
//! 5. its pose is farther from the reference than the allowed step
//!    ([`OutputRefusal::StepFromSent`], [`OutputRefusal::StepFromActual`]).
//!
//! The pose measured is every form of it the command carries that the robot might get: the
//! rows, the P value and, when the link sends joints (slave mode with J values), the joints'
//! forward kinematics; the step is the largest of their distances to the reference, so a
//! command whose forms disagree cannot smuggle a jump in the form that is sent.
//!
//! # The allowed step
//! From the last pose sent (the reference after a send):
//! `min(max_step, max_speed · (dt + JITTER_ALLOWANCE)) + FLOAT_TOLERANCE`, for translation and
//! rotation alike, with the gate's `max_step_*` and `max_speed_*`, where `dt` is
//! `min(t_gate_send(command), now) − t_gate_send(reference)` (0 when negative):
//! - the gate stamps give the time over which the gate itself may have moved its commanded
//!   pose (each of its steps is at most `max_speed` times the time since its previous
//!   decision, so the commands between two sent ones add up to at most `max_speed` times the
//!   difference of their stamps; a stamp going backwards gives 0);
//! - capped by the output's clock: a stamp ahead of `now` (within the tolerance) buys no
//!   time. The wall time since the reference's own stamp is the cap, not the time since it
//!   went out: the output's delivery jitter (a reference sent late after a deschedule, the
//!   next one on time) must not refuse the gate's regular steps, and it is bounded anyway,
//!   since every command sent is at most `max_command_age` old. A backlog is never replayed:
//!   only the newest command of a batch is sent, one per wake-up, and stamps stay within
//!   [`now − max_command_age`, `now + 1 ms`], so a liar's stamps cannot run ahead of real
//!   time;
//! - [`JITTER_ALLOWANCE_NS`] covers the gate's own latency between deciding and stamping
//!   (it decides at the target's arrival and stamps after);
//! - the result never exceeds `max_step` (plus the float tolerance): after a stall the
//!   accumulated motion is refused, not sent in one jump.
//!
//! From the robot's actual pose (after a (re)connect, before the first send): one step,
//! `max_step + FLOAT_TOLERANCE`.

use std::fmt;

use dynreg_config::gate::GateConfig;
use dynreg_config::output::OutputConfig;
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose};
use dynreg_kinematics::pose::{self, rotation_distance_rad, translation_distance_mm};
use dynreg_kinematics::{Chain, Pose};
use dynreg_messages::{Command, OutputRefusal};

use crate::link::Skip;

/// How far ahead of the output's clock a gate stamp may be (the same monotonic clock; only a
/// lie or a bug is ahead at all), ns.
pub const FUTURE_TOLERANCE_NS: u64 = 1_000_000;

/// Time added to `dt` for the gate's decide-to-stamp latency and the output's wake-up
/// jitter, ns: one sample period.
pub const JITTER_ALLOWANCE_NS: u64 = 2_000_000;

/// Float tolerance on a translation step, mm (pose round trips through P values and rows
/// differ by ~1e-12 mm).
pub const FLOAT_TOLERANCE_MM: f64 = 1e-6;

/// Float tolerance on a rotation step, rad (Euler angles near gimbal lock lose ~1e-8 rad).
pub const FLOAT_TOLERANCE_RAD: f64 = 1e-6;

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
}

impl VetLimits {
    /// The gate's step and speed limits and the output's age bound.
    pub fn from_config(gate: &GateConfig, output: &OutputConfig) -> VetLimits {
        VetLimits {
            max_step_mm: gate.max_step_mm,
            max_step_rad: gate.max_step_deg.to_radians(),
            max_speed_mm_s: gate.max_speed_mm_s,
            max_speed_rad_s: gate.max_speed_deg_s.to_radians(),
            max_age_ns: u64::from(output.max_command_age_ms) * 1_000_000,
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
        /// When it was read (monotonic ns).
        t_read_ns: u64,
    },
    /// The last pose sent on this connection.
    Sent {
        /// The pose the robot was told (from the P value, or the joints when those are sent).
        pose: Pose,
        /// As a P value (what a final hold writes).
        p: DensoP,
        /// The gate's stamp of the command sent.
        t_gate_send_ns: u64,
        /// When it went out (the link's `t_sent_ns`, monotonic; for the record: the step
        /// rule measures on the gate's stamps, see the module documentation).
        t_sent_ns: u64,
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
}

/// What the link is to be told for a vetted command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vetted {
    /// The pose the robot gets (the reference once sent).
    pub pose: Pose,
    /// The P value to send (the command's).
    pub p: DensoP,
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

/// Vets `cmd` against `reference` at `now_ns`. `joints` is the robot's chain when the link
/// sends the joints (slave mode with J values): their forward kinematics is then the pose
/// sent. See the module documentation for the rules.
pub fn vet(
    cmd: &Command,
    reference: &Reference,
    limits: &VetLimits,
    joints: Option<&Chain>,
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
    let q_pose = match joints {
        Some(chain) => Some(
            chain
                .fk(&cmd.q_robot_rad)
                .map_err(|_| not_finite("q_robot_rad"))?,
        ),
        None => None,
    };
    let sent_pose = q_pose.unwrap_or(p_pose);

    // 2., 3. The gate's stamp.
    let t = cmd.header.timeline.t_gate_send_ns;
    let stamp = Detail::Stamp {
        t_gate_send_ns: t,
        now_ns,
    };
    if t == 0 || t > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
        return Err(Refused {
            code: OutputRefusal::BadStamp,
            detail: stamp,
        });
    }
    if now_ns.saturating_sub(t) > limits.max_age_ns {
        return Err(Refused {
            code: OutputRefusal::TooOld,
            detail: stamp,
        });
    }

    // 4., 5. The step from the reference.
    let (from, (allowed_mm, allowed_rad), dt_ns, code) = match reference {
        Reference::Unknown => {
            return Err(Refused {
                code: OutputRefusal::NoActualPose,
                detail: Detail::NoReference,
            });
        }
        Reference::Actual { pose, .. } => (
            pose,
            limits.allowed_from_actual(),
            0,
            OutputRefusal::StepFromActual,
        ),
        Reference::Sent {
            pose,
            t_gate_send_ns,
            ..
        } => {
            let dt = t.min(now_ns).saturating_sub(*t_gate_send_ns);
            (
                pose,
                limits.allowed_from_sent(dt),
                dt,
                OutputRefusal::StepFromSent,
            )
        }
    };
    let (mut mm, mut rad) = (0.0f64, 0.0f64);
    for form in [Some(rows), Some(p_pose), q_pose].into_iter().flatten() {
        mm = mm.max(translation_distance_mm(from, &form));
        rad = rad.max(rotation_distance_rad(from, &form));
    }
    // NaN-proof: a distance that is not a number is not within the bound.
    if !(mm <= allowed_mm && rad <= allowed_rad) {
        return Err(Refused {
            code,
            detail: Detail::Step {
                mm,
                rad,
                allowed_mm,
                allowed_rad,
                dt_ns,
            },
        });
    }
    Ok(Vetted { pose: sent_pose, p })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::denso::pose_to_denso_p;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
    use dynreg_messages::POSE_IDENTITY;

    const MS: u64 = 1_000_000;

    fn limits() -> VetLimits {
        VetLimits {
            max_step_mm: 1.0,
            max_step_rad: 1f64.to_radians(),
            max_speed_mm_s: 50.0,
            max_speed_rad_s: 30f64.to_radians(),
            max_age_ns: 20 * MS,
        }
    }

    fn at(x: f64, rz_deg: f64) -> Pose {
        from_translation_xyz_fixed_deg([500.0 + x, 0.0, 800.0], [180.0, 0.0, rz_deg])
    }

    fn cmd(pose: &Pose, t_gate_send_ns: u64) -> Command {
        let p = pose_to_denso_p(pose, 5);
        let mut c = Command {
            motion_allowed: 1,
            T_D0_D6: pose::to_rows(pose),
            p_denso: [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg],
            fig: 5,
            ..Command::default()
        };
        c.header.timeline.t_gate_send_ns = t_gate_send_ns;
        c
    }

    fn sent(pose: &Pose, t_gate_send_ns: u64, t_sent_ns: u64) -> Reference {
        Reference::Sent {
            pose: *pose,
            p: pose_to_denso_p(pose, 5),
            t_gate_send_ns,
            t_sent_ns,
        }
    }

    fn actual(pose: &Pose) -> Reference {
        Reference::Actual {
            pose: *pose,
            p: pose_to_denso_p(pose, 5),
            t_read_ns: 0,
        }
    }

    fn code(r: Result<Vetted, Refused>) -> Option<OutputRefusal> {
        r.err().map(|e| e.code)
    }

    #[test]
    fn a_command_within_the_speed_bound_passes_and_names_the_pose_to_send() {
        let now = 1000 * MS;
        let reference = sent(&at(0.0, 0.0), now - 2 * MS, now - 2 * MS);
        // 2 ms at 50 mm/s = 0.1 mm; with the jitter allowance (4 ms) up to 0.2 mm.
        let c = cmd(&at(0.19, 0.0), now);
        let v = vet(&c, &reference, &limits(), None, now).unwrap();
        assert!((v.pose.translation.vector.x - 500.19).abs() < 1e-9);
        assert_eq!(v.p.fig, 5);
        let c = cmd(&at(0.21, 0.0), now);
        assert_eq!(
            code(vet(&c, &reference, &limits(), None, now)),
            Some(OutputRefusal::StepFromSent)
        );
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
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
        let cell = dynreg_config::CellConfig::load(&path).unwrap();
        let chain = cell.robot_chain();
        let q = cell.robot_home_rad();
        let home = chain.fk(&q).unwrap();
        let now = 1000 * MS;
        let reference = actual(&home);
        let mut c = cmd(&home, now);
        c.q_robot_rad = q;
        let v = vet(&c, &reference, &limits(), Some(&chain), now).unwrap();
        assert!(translation_distance_mm(&v.pose, &home) < 1e-9);
        // Joints that disagree with the pose: refused although rows and P are fine.
        c.q_robot_rad[0] += 0.05;
        assert_eq!(
            code(vet(&c, &reference, &limits(), Some(&chain), now)),
            Some(OutputRefusal::StepFromActual)
        );
        // Without joints sent, the joints only have to be finite.
        assert!(vet(&c, &reference, &limits(), None, now).is_ok());
    }
}
