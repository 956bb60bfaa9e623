//! Input checks that need no robot: values (finite, proper rotations, sane positions),
//! sample stamps (never zero, never from the future, never backwards within a session) and
//! acquisition sessions (a clean swap versus two sessions at once).

use core::fmt;

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_rows;
use dynreg_messages::{MAX_JOINTS, Target, TargetFlags};

/// How far in the future (after the gate's clock) a `t_sample_ns` may lie, ns. Every stage
/// stamps from the same host's `CLOCK_MONOTONIC`, so a sample read after the gate received
/// it is a lie or a bug; 1 ms only absorbs the order of the clock reads around a hand-over.
pub const MAX_FUTURE_STAMP_NS: u64 = 1_000_000;

/// Which pose of a target a value problem is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WhichPose {
    /// `T_D0_D6` (the flange target).
    Flange,
    /// `T_D0_implant` (the jaw).
    Implant,
}

impl fmt::Display for WhichPose {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            WhichPose::Flange => "T_D0_D6",
            WhichPose::Implant => "T_D0_implant",
        })
    }
}

/// Why a target's values were refused (`invalid-value`). Copy, so keeping the last one costs
/// no allocation in the sample loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InvalidInput {
    /// Registration flagged the digitizer forward kinematics as non-finite.
    FlaggedInvalid,
    /// Registration had no digitizer model for the sample's session: nothing was computed.
    NoDigitizerModel,
    /// A pose element is NaN or infinite.
    NonFinitePose {
        /// The pose.
        pose: WhichPose,
        /// Row-major index 0..12.
        index: usize,
    },
    /// A pose's rotation part is not a proper rotation.
    NotARotation {
        /// The pose.
        pose: WhichPose,
        /// Largest element of |RᵀR − I|.
        error: f64,
    },
    /// A position is absurdly far from the robot base.
    AbsurdPosition {
        /// The pose.
        pose: WhichPose,
        /// Its distance from the base, mm.
        distance_mm: f64,
        /// The configured bound, mm.
        limit_mm: f64,
    },
    /// A digitizer joint is NaN or infinite.
    NonFiniteJoint {
        /// 0-based joint index.
        joint: usize,
    },
    /// The sample number did not increase within the session (a duplicate or reordering).
    SeqNotIncreasing {
        /// The previous seq.
        previous: u64,
        /// This seq.
        seq: u64,
    },
    /// `t_sample_ns` is 0: the sample says nothing about when it was read.
    ZeroStamp,
    /// `t_sample_ns` lies after the gate's clock by more than [`MAX_FUTURE_STAMP_NS`].
    FutureStamp {
        /// How far ahead, ns.
        ahead_ns: u64,
    },
    /// `t_sample_ns` is earlier than the previous sample's in the same session.
    StampBackwards {
        /// The previous sample's stamp, ns.
        previous: u64,
        /// This sample's stamp, ns.
        stamp: u64,
    },
}

impl fmt::Display for InvalidInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InvalidInput::FlaggedInvalid => {
                f.write_str("registration flagged the digitizer pose invalid")
            }
            InvalidInput::NoDigitizerModel => {
                f.write_str("registration has no digitizer model for this session")
            }
            InvalidInput::NonFinitePose { pose, index } => {
                write!(f, "{pose}[{index}] is not finite")
            }
            InvalidInput::NotARotation { pose, error } => {
                write!(f, "{pose} rotation is not orthonormal (error {error:.1e})")
            }
            InvalidInput::AbsurdPosition {
                pose,
                distance_mm,
                limit_mm,
            } => write!(
                f,
                "{pose} position {distance_mm:.0} mm from the base exceeds {limit_mm:.0} mm"
            ),
            InvalidInput::NonFiniteJoint { joint } => {
                write!(f, "digitizer joint {} is not finite", joint + 1)
            }
            InvalidInput::SeqNotIncreasing { previous, seq } => {
                write!(
                    f,
                    "seq {seq} does not follow {previous} in the same session"
                )
            }
            InvalidInput::ZeroStamp => f.write_str("t_sample_ns is 0 (unstamped sample)"),
            InvalidInput::FutureStamp { ahead_ns } => write!(
                f,
                "t_sample_ns is {:.3} ms in the future",
                *ahead_ns as f64 * 1e-6
            ),
            InvalidInput::StampBackwards { previous, stamp } => write!(
                f,
                "t_sample_ns went back {:.3} ms within the session",
                previous.saturating_sub(*stamp) as f64 * 1e-6
            ),
        }
    }
}

/// A target's poses, checked.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Parsed {
    pub flange: Pose,
    pub implant: Pose,
}

fn pose_of(rows: &[f64; 12], which: WhichPose, max_abs_mm: f64) -> Result<Pose, InvalidInput> {
    let pose = from_rows(rows).map_err(|e| match e {
        dynreg_kinematics::KinematicsError::NonFinitePose { index, .. } => {
            InvalidInput::NonFinitePose { pose: which, index }
        }
        dynreg_kinematics::KinematicsError::NonOrthonormal {
            orthonormality_error,
            ..
        } => InvalidInput::NotARotation {
            pose: which,
            error: orthonormality_error,
        },
        // from_rows has no other failure; name it as a rotation problem if one appears.
        _ => InvalidInput::NotARotation {
            pose: which,
            error: f64::NAN,
        },
    })?;
    let distance_mm = pose.translation.vector.norm();
    if distance_mm > max_abs_mm {
        return Err(InvalidInput::AbsurdPosition {
            pose: which,
            distance_mm,
            limit_mm: max_abs_mm,
        });
    }
    Ok(pose)
}

/// Check a target's values.
pub(crate) fn parse(t: &Target, max_abs_mm: f64) -> Result<Parsed, InvalidInput> {
    if TargetFlags(t.flags).contains(TargetFlags::INVALID_INPUT) {
        return Err(InvalidInput::FlaggedInvalid);
    }
    if TargetFlags(t.flags).contains(TargetFlags::NO_MODEL) {
        return Err(InvalidInput::NoDigitizerModel);
    }
    for joint in 0..MAX_JOINTS {
        if !t.q_digitizer_rad[joint].is_finite() {
            return Err(InvalidInput::NonFiniteJoint { joint });
        }
    }
    let implant = pose_of(&t.T_D0_implant, WhichPose::Implant, max_abs_mm)?;
    let flange = pose_of(&t.T_D0_D6, WhichPose::Flange, max_abs_mm)?;
    Ok(Parsed { flange, implant })
}

/// Check a sample's read time `t_sample_ns` against the gate's clock and the previous
/// sample of the same session (`previous`): zero, from the future or going backwards is an
/// invalid value. An equal stamp is a repeated reading, not an invalid one (the caller
/// treats it as not fresh).
pub(crate) fn check_stamp(
    t_sample_ns: u64,
    previous: Option<u64>,
    now_ns: u64,
) -> Result<(), InvalidInput> {
    if t_sample_ns == 0 {
        return Err(InvalidInput::ZeroStamp);
    }
    if t_sample_ns > now_ns.saturating_add(MAX_FUTURE_STAMP_NS) {
        return Err(InvalidInput::FutureStamp {
            ahead_ns: t_sample_ns - now_ns,
        });
    }
    if let Some(previous) = previous
        && t_sample_ns < previous
    {
        return Err(InvalidInput::StampBackwards {
            previous,
            stamp: t_sample_ns,
        });
    }
    Ok(())
}

/// What a target's session means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SessionEvent {
    /// The first session the gate sees.
    First,
    /// The same session as the previous target.
    Same,
    /// Another session than the previous target's, and no sign of the previous one still
    /// running: a swap (or restart).
    Swap,
    /// A session seen before came back while another was live within the overlap window:
    /// two acquisitions publish at once.
    Interleave,
}

/// Recently seen sessions, newest first.
#[derive(Debug, Clone)]
pub(crate) struct Sessions {
    /// (session, last seen ns); `seen` entries valid.
    recent: [(u64, u64); 4],
    seen: usize,
}

impl Sessions {
    pub fn new() -> Sessions {
        Sessions {
            recent: [(0, 0); 4],
            seen: 0,
        }
    }

    /// The current session (of the newest target).
    pub fn current(&self) -> Option<u64> {
        (self.seen > 0).then_some(self.recent[0].0)
    }

    /// Note a target of `session` at `now`.
    pub fn observe(&mut self, session: u64, now: u64, overlap_ns: u64) -> SessionEvent {
        if self.seen == 0 {
            self.recent[0] = (session, now);
            self.seen = 1;
            return SessionEvent::First;
        }
        let (current, current_seen) = self.recent[0];
        if current == session {
            self.recent[0].1 = now;
            return SessionEvent::Same;
        }
        let known = self.recent[1..self.seen]
            .iter()
            .position(|&(s, _)| s == session);
        let current_live = now.saturating_sub(current_seen) <= overlap_ns;
        // Move `session` to the front (dropping the oldest when it is new).
        let from = known.map_or(self.seen.min(self.recent.len() - 1), |k| k + 1);
        for i in (1..=from).rev() {
            self.recent[i] = self.recent[i - 1];
        }
        self.recent[0] = (session, now);
        self.seen = (self.seen + usize::from(known.is_none())).min(self.recent.len());
        if known.is_some() && current_live {
            SessionEvent::Interleave
        } else {
            SessionEvent::Swap
        }
    }

    /// How many distinct sessions delivered within `overlap_ns` before `now`.
    pub fn live(&self, now: u64, overlap_ns: u64) -> usize {
        self.recent[..self.seen]
            .iter()
            .filter(|&&(_, t)| now.saturating_sub(t) <= overlap_ns)
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn swap_versus_interleave() {
        let mut s = Sessions::new();
        assert_eq!(s.observe(1, 0, 50 * MS), SessionEvent::First);
        assert_eq!(s.observe(1, 2 * MS, 50 * MS), SessionEvent::Same);
        // A new session right after: a swap (for now).
        assert_eq!(s.observe(2, 3 * MS, 50 * MS), SessionEvent::Swap);
        assert_eq!(s.live(3 * MS, 50 * MS), 2);
        // The old one comes back while the new one is live: two at once.
        assert_eq!(s.observe(1, 4 * MS, 50 * MS), SessionEvent::Interleave);
        // Much later, session 2 returns after 1 went quiet: a clean swap back.
        assert_eq!(s.observe(1, 100 * MS, 50 * MS), SessionEvent::Same);
        assert_eq!(s.observe(2, 200 * MS, 50 * MS), SessionEvent::Swap);
        assert_eq!(s.live(200 * MS, 50 * MS), 1);
        assert_eq!(s.current(), Some(2));
    }

    #[test]
    fn stamps_zero_future_and_backwards_are_invalid() {
        let now = 1_000 * MS;
        assert_eq!(check_stamp(0, None, now), Err(InvalidInput::ZeroStamp));
        assert_eq!(
            check_stamp(now + 2 * MS, None, now),
            Err(InvalidInput::FutureStamp { ahead_ns: 2 * MS })
        );
        assert_eq!(check_stamp(now + MAX_FUTURE_STAMP_NS, None, now), Ok(()));
        assert_eq!(
            check_stamp(now - 5 * MS, Some(now - 4 * MS), now),
            Err(InvalidInput::StampBackwards {
                previous: now - 4 * MS,
                stamp: now - 5 * MS
            })
        );
        // A repeated stamp is not invalid (it is not fresh either: the caller decides).
        assert_eq!(check_stamp(now - 4 * MS, Some(now - 4 * MS), now), Ok(()));
    }

    #[test]
    fn many_sessions_keep_the_newest() {
        let mut s = Sessions::new();
        for k in 0..10u64 {
            s.observe(k + 1, k * 100 * MS, 50 * MS);
        }
        assert_eq!(s.current(), Some(10));
        assert_eq!(s.seen, 4);
        assert_eq!(s.recent.map(|r| r.0), [10, 9, 8, 7]);
    }
}
