//! What `register` captures from, and when it refuses: a robot pose read no longer ago than
//! `[registration.capture] robot_max_age_ms` by an output whose status is `ok` (connected),
//! a digitizer sample read no longer ago than `sample_max_age_ms` with no quality flag and a
//! computable pose, and a jaw that stayed within `still_mm` / `still_deg` of one pose for
//! `still_ms`. Otherwise a typed refusal ([`CaptureRefusal`], its own [`ReplyCode`]) names
//! what was missing.
//!
//! Without this a capture used the last robot pose ever received: after the link was down
//! and the arm jogged, every target would be offset by the jog under a valid new id.

use core::fmt;

use dynreg_config::capture::CaptureConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{from_rows, rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{Feedback, OutputStatus, ReplyCode, SampleQuality};

/// A stamp this far after the clock is a lie (every stage stamps from the same host's
/// monotonic clock), ns.
const MAX_FUTURE_NS: u64 = 1_000_000;

/// The bounds in ns, mm and rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureLimits {
    /// Robot pose age bound, ns.
    pub robot_max_age_ns: u64,
    /// Digitizer sample age bound, ns.
    pub sample_max_age_ns: u64,
    /// Stillness needed, ns (0: none).
    pub still_ns: u64,
    /// Stillness tolerance, mm.
    pub still_mm: f64,
    /// Stillness tolerance, rad.
    pub still_rad: f64,
}

impl CaptureLimits {
    /// From `[registration.capture]`.
    pub fn from_config(c: &CaptureConfig) -> CaptureLimits {
        let ns = |ms: f64| (ms * 1e6).round() as u64;
        CaptureLimits {
            robot_max_age_ns: ns(c.robot_max_age_ms),
            sample_max_age_ns: ns(c.sample_max_age_ms),
            still_ns: ns(c.still_ms),
            still_mm: c.still_mm,
            still_rad: c.still_deg.to_radians(),
        }
    }
}

impl Default for CaptureLimits {
    fn default() -> Self {
        CaptureLimits::from_config(&CaptureConfig::default())
    }
}

/// Why `register` refused to capture (each names what was missing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CaptureRefusal {
    /// No feedback with a pose has come from the output since registration started.
    NoRobotPose,
    /// The newest feedback's pose may not be the arm's pose now: its output status is not
    /// `ok` (the link is down or reconnecting, or the controller reported an error), or it
    /// carries no pose, or its read time is missing (0), in the future, or older than
    /// `robot_max_age_ms`.
    RobotPoseStale {
        /// The pose's age, ns (`None`: no pose in the newest feedback, no read time, or
        /// one in the future).
        age_ns: Option<u64>,
        /// The bound, ns.
        limit_ns: u64,
        /// The newest feedback's [`OutputStatus`] code.
        status: u32,
    },
    /// The newest digitizer sample was read longer ago than `sample_max_age_ms`, or carries
    /// no read time (0) or one in the future (`age_ns` `None`).
    SampleOld {
        /// Its age, ns.
        age_ns: Option<u64>,
        /// The bound, ns.
        limit_ns: u64,
    },
    /// The newest digitizer sample carries quality flags ([`SampleQuality`] bits).
    SampleFlagged {
        /// The bits.
        quality: u32,
    },
    /// The newest digitizer sample gave no jaw pose (its session's model is not known, or
    /// its joints or pose are not finite).
    SampleInvalid,
    /// The jaw has not stayed within the tolerances for `still_ms`.
    JawMoving {
        /// How long it has been still, ns.
        still_ns: u64,
        /// How long it must be, ns.
        needed_ns: u64,
        /// The tolerances, mm and degrees.
        still_mm: f64,
        /// Degrees.
        still_deg: f64,
    },
}

impl CaptureRefusal {
    /// The wire code.
    pub fn code(&self) -> ReplyCode {
        match self {
            CaptureRefusal::NoRobotPose | CaptureRefusal::RobotPoseStale { .. } => {
                ReplyCode::RobotPoseStale
            }
            CaptureRefusal::SampleOld { .. } => ReplyCode::DigitizerStale,
            CaptureRefusal::SampleFlagged { .. } | CaptureRefusal::SampleInvalid => {
                ReplyCode::DigitizerDegraded
            }
            CaptureRefusal::JawMoving { .. } => ReplyCode::JawMoving,
        }
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

impl fmt::Display for CaptureRefusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CaptureRefusal::NoRobotPose => {
                f.write_str("no robot pose reported yet (is dynreg-denso-output running?)")
            }
            CaptureRefusal::RobotPoseStale {
                age_ns,
                limit_ns,
                status,
            } => {
                match age_ns {
                    Some(a) => write!(
                        f,
                        "robot pose {:.0} ms old (bound {:.0} ms)",
                        ms(*a),
                        ms(*limit_ns)
                    )?,
                    None => f.write_str("robot pose without a valid read time")?,
                }
                match OutputStatus::from_code(*status) {
                    Some(s) => write!(f, "; output status {s}"),
                    None => write!(f, "; output status {status} (unknown)"),
                }
            }
            CaptureRefusal::SampleOld { age_ns, limit_ns } => match age_ns {
                Some(a) => write!(
                    f,
                    "digitizer sample {:.0} ms old (bound {:.0} ms)",
                    ms(*a),
                    ms(*limit_ns)
                ),
                None => f.write_str("digitizer sample without a valid read time"),
            },
            CaptureRefusal::SampleFlagged { quality } => {
                write!(f, "digitizer sample flagged {}", SampleQuality(*quality))
            }
            CaptureRefusal::SampleInvalid => f.write_str(
                "digitizer sample gave no jaw pose (no model for its session, or not finite)",
            ),
            CaptureRefusal::JawMoving {
                still_ns,
                needed_ns,
                still_mm,
                still_deg,
            } => write!(
                f,
                "jaw moving: still (within {still_mm} mm, {still_deg} deg) for {:.0} ms of {:.0} ms needed",
                ms(*still_ns),
                ms(*needed_ns)
            ),
        }
    }
}

/// The newest digitizer sample.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t_ns: u64,
    quality: u32,
    valid: bool,
}

/// Since when the jaw has stayed near one pose.
#[derive(Debug, Clone, Copy)]
struct Anchor {
    session: u64,
    t_ns: u64,
    pose: Pose,
}

/// What a capture would use, and whether it may (see the module doc).
#[derive(Debug, Clone)]
pub struct CaptureWatch {
    limits: CaptureLimits,
    /// The newest feedback: status, and its pose with the read time.
    status: u32,
    robot: Option<(Pose, u64)>,
    /// Whether any feedback carried a pose.
    seen_pose: bool,
    sample: Option<Sample>,
    anchor: Option<Anchor>,
    /// The newest valid sample's session and read time (for gaps).
    last_valid: Option<(u64, u64)>,
}

impl CaptureWatch {
    /// A watch with `limits`, nothing seen.
    pub fn new(limits: CaptureLimits) -> CaptureWatch {
        CaptureWatch {
            limits,
            status: 0,
            robot: None,
            seen_pose: false,
            sample: None,
            anchor: None,
            last_valid: None,
        }
    }

    /// The bounds.
    pub fn limits(&self) -> &CaptureLimits {
        &self.limits
    }

    /// The newest feedback.
    pub fn on_feedback(&mut self, fb: &Feedback) {
        self.status = fb.status;
        self.seen_pose |= fb.pose_valid != 0;
        self.robot = (fb.pose_valid != 0)
            .then(|| from_rows(&fb.T_D0_D6_actual).ok())
            .flatten()
            .map(|p| (p, fb.t_feedback_ns));
    }

    /// A new digitizer sample read at `t_ns` with `quality`; `implant` its jaw pose when one
    /// could be computed.
    pub fn on_sample(&mut self, session: u64, t_ns: u64, quality: u32, implant: Option<&Pose>) {
        let valid = implant.is_some();
        self.sample = Some(Sample {
            t_ns,
            quality,
            valid,
        });
        let Some(pose) = implant.filter(|_| quality == 0) else {
            // A flagged or unusable sample says nothing about stillness: start again.
            self.anchor = None;
            self.last_valid = None;
            return;
        };
        let gap = self.last_valid.is_none_or(|(s, t)| {
            s != session || t_ns < t || t_ns - t > self.limits.sample_max_age_ns
        });
        self.last_valid = Some((session, t_ns));
        let near = self.anchor.is_some_and(|a| {
            translation_distance_mm(&a.pose, pose) <= self.limits.still_mm
                && rotation_distance_rad(&a.pose, pose) <= self.limits.still_rad
        });
        if gap || !near {
            self.anchor = Some(Anchor {
                session,
                t_ns,
                pose: *pose,
            });
        }
    }

    /// How long the jaw has been still as of the newest sample, ns.
    pub fn still_for_ns(&self) -> u64 {
        match (self.anchor, self.last_valid) {
            (Some(a), Some((s, t))) if s == a.session => t.saturating_sub(a.t_ns),
            _ => 0,
        }
    }

    /// The robot pose to capture with at `now_ns`, or why not. Checked in order: the robot
    /// pose, the digitizer sample, the jaw's stillness. `Ok(None)`: no sample at all yet.
    pub fn check(&self, now_ns: u64) -> Result<Option<Pose>, CaptureRefusal> {
        let age = |t: u64| {
            (t != 0 && t <= now_ns.saturating_add(MAX_FUTURE_NS)).then(|| now_ns.saturating_sub(t))
        };
        if !self.seen_pose {
            return Err(CaptureRefusal::NoRobotPose);
        }
        let robot_age = self.robot.and_then(|(_, t)| age(t));
        let limit_ns = self.limits.robot_max_age_ns;
        let pose = match (self.robot, robot_age) {
            (Some((pose, _)), Some(a))
                if a <= limit_ns && self.status == OutputStatus::Ok.code() =>
            {
                pose
            }
            _ => {
                return Err(CaptureRefusal::RobotPoseStale {
                    age_ns: robot_age,
                    limit_ns,
                    status: self.status,
                });
            }
        };
        let Some(sample) = self.sample else {
            return Ok(None);
        };
        let limit_ns = self.limits.sample_max_age_ns;
        match age(sample.t_ns) {
            Some(a) if a <= limit_ns => {}
            age_ns => return Err(CaptureRefusal::SampleOld { age_ns, limit_ns }),
        }
        if sample.quality != 0 {
            return Err(CaptureRefusal::SampleFlagged {
                quality: sample.quality,
            });
        }
        if !sample.valid {
            return Err(CaptureRefusal::SampleInvalid);
        }
        let still_ns = self.still_for_ns();
        if still_ns < self.limits.still_ns {
            return Err(CaptureRefusal::JawMoving {
                still_ns,
                needed_ns: self.limits.still_ns,
                still_mm: self.limits.still_mm,
                still_deg: self.limits.still_rad.to_degrees(),
            });
        }
        Ok(Some(pose))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

    const MS: u64 = 1_000_000;

    fn watch() -> CaptureWatch {
        let mut w = CaptureWatch::new(CaptureLimits::default());
        w.on_feedback(&Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: dynreg_messages::POSE_IDENTITY,
            t_feedback_ns: 10_000 * MS,
            ..Feedback::default()
        });
        w
    }

    fn at(x_mm: f64, rz_deg: f64) -> Pose {
        from_translation_xyz_fixed_deg([x_mm, 0.0, 0.0], [0.0, 0.0, rz_deg])
    }

    /// Feeds 1 kHz samples from `t0` for `n` ms at `pose`.
    fn feed(w: &mut CaptureWatch, session: u64, t0: u64, n: u64, pose: &Pose) -> u64 {
        for k in 0..n {
            w.on_sample(session, t0 + k * MS, 0, Some(pose));
        }
        t0 + (n - 1) * MS
    }

    #[test]
    fn stillness_needs_still_ms_of_one_session_unflagged_within_the_tolerances() {
        let mut w = watch();
        let t0 = 10_000 * MS;
        let t = feed(&mut w, 1, t0, 201, &at(0.0, 0.0));
        assert_eq!(w.still_for_ns(), 200 * MS);
        assert!(w.check(t).is_ok());
        // Within 1 mm and 1 degree: still.
        w.on_sample(1, t + MS, 0, Some(&at(0.9, 0.9)));
        assert_eq!(w.still_for_ns(), 201 * MS);
        // 1.1 mm from the first of the stretch: starts again.
        w.on_sample(1, t + 2 * MS, 0, Some(&at(1.1, 0.0)));
        assert_eq!(w.still_for_ns(), 0);
        // A rotation beyond 1 degree too.
        let t = feed(&mut w, 1, t + 3 * MS, 250, &at(1.1, 0.0));
        assert_eq!(w.still_for_ns(), 250 * MS);
        w.on_sample(1, t + MS, 0, Some(&at(1.1, 1.1)));
        assert_eq!(w.still_for_ns(), 0);
        // A flagged sample ends the stretch (and is itself refused).
        let t = feed(&mut w, 1, t + 2 * MS, 250, &at(0.0, 0.0));
        w.on_sample(
            1,
            t + MS,
            SampleQuality::RESYNCED.bits(),
            Some(&at(0.0, 0.0)),
        );
        assert_eq!(w.still_for_ns(), 0);
        w.on_feedback(&Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: dynreg_messages::POSE_IDENTITY,
            t_feedback_ns: t + MS,
            ..Feedback::default()
        });
        assert!(matches!(
            w.check(t + MS),
            Err(CaptureRefusal::SampleFlagged { quality: 1 })
        ));
        // A new session (another arm, a swapped source) starts again, same pose or not.
        let t = feed(&mut w, 1, t + 2 * MS, 250, &at(0.0, 0.0));
        w.on_sample(2, t + MS, 0, Some(&at(0.0, 0.0)));
        assert_eq!(w.still_for_ns(), 0);
        // No stillness needed when still_ms is 0.
        let mut w0 = CaptureWatch::new(CaptureLimits {
            still_ns: 0,
            ..CaptureLimits::default()
        });
        w0.on_feedback(&Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            t_feedback_ns: 10_000 * MS,
            T_D0_D6_actual: dynreg_messages::POSE_IDENTITY,
            ..Feedback::default()
        });
        w0.on_sample(1, 10_000 * MS, 0, Some(&at(0.0, 0.0)));
        assert!(w0.check(10_000 * MS).unwrap().is_some());
    }

    #[test]
    fn the_robot_pose_is_checked_first_and_a_non_finite_one_is_none() {
        let mut w = watch();
        w.on_sample(1, 10_000 * MS, 0, Some(&at(0.0, 0.0)));
        let mut rows = dynreg_messages::POSE_IDENTITY;
        rows[3] = f64::NAN;
        w.on_feedback(&Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: rows,
            t_feedback_ns: 10_000 * MS,
            ..Feedback::default()
        });
        assert!(matches!(
            w.check(10_000 * MS),
            Err(CaptureRefusal::RobotPoseStale { age_ns: None, .. })
        ));
    }
}
