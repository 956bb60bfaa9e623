//! `calibration-pose`: the robot's flange sent to a fixed pose for `dynreg calibrate base`
//! (docs/calibration.md), through the gate like any target.
//!
//! A request (`arg` 1, `ControlRequest.pose` the flange pose `T_D0_D6*`) is vetted here
//! first, each refusal a [`PoseRefusal`]: no pose or not rigid; the gate known to track
//! another registration; no robot pose to start from; outside the gate's workspace box; no
//! inverse within the joint limits; farther than `max_move_mm` from the robot's pose. An
//! accepted pose becomes a **slow trajectory**: from the robot's reported pose (or where the
//! previous move's trajectory is now) along a straight line and the shortest arc, with a
//! minimum-jerk profile whose peak speed is `speed_mm_s` / `speed_deg_s` — below the gate's
//! jaw-motion threshold, so a stylus that follows the robot's tip never trips the jaw-motion
//! rule, and never a jump, so no `step-limit`. Every target of the calibration carries its
//! own registration id: the gate follows none of it until an operator arms exactly that id,
//! and holds on `not-registered` when it was armed with a patient's registration. `arg` 0
//! ends the calibration: targets return to the registration in use (the gate holds until
//! armed again).

#![allow(non_snake_case)]

use std::fmt;

use dynreg_kinematics::{Pose, RobotIk, pose};
use dynreg_messages::ControlRequest;

use crate::gate_watch::GateView;

/// The limits of calibration moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveLimits {
    /// The gate's workspace box for the flange position, mm.
    pub workspace_min_mm: [f64; 3],
    /// Its upper corner, mm.
    pub workspace_max_mm: [f64; 3],
    /// Farthest a requested pose may be from the robot's reported pose, mm.
    pub max_move_mm: f64,
    /// Peak speed of the trajectory, mm/s.
    pub speed_mm_s: f64,
    /// Peak angular speed, deg/s.
    pub speed_deg_s: f64,
}

/// Why a calibration pose was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseRefusal {
    /// This registration process was started without calibration moves.
    Unavailable,
    /// The request carries no pose.
    NoPose,
    /// The pose is not a rigid transform.
    NotRigid(String),
    /// The gate tracks another registration: calibrating now would move the target under it.
    Tracking {
        /// The registration the gate tracks.
        armed_registration: u64,
    },
    /// No robot pose reported yet.
    NoRobotPose,
    /// The flange position lies outside the gate's workspace box.
    OutsideWorkspace {
        /// The position asked for, mm.
        position_mm: [f64; 3],
    },
    /// No inverse kinematics solution within the joint limits.
    Unreachable(String),
    /// Too far from where the robot is.
    TooFar {
        /// The distance, mm.
        distance_mm: f64,
        /// The limit, mm.
        max_mm: f64,
    },
}

impl fmt::Display for PoseRefusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseRefusal::Unavailable => f.write_str("calibration moves are not available here"),
            PoseRefusal::NoPose => f.write_str("the request carries no pose"),
            PoseRefusal::NotRigid(e) => write!(f, "not a rigid transform: {e}"),
            PoseRefusal::Tracking { armed_registration } => write!(
                f,
                "the gate is tracking registration {armed_registration:016x}: hold or disarm first"
            ),
            PoseRefusal::NoRobotPose => f.write_str("no robot pose reported yet"),
            PoseRefusal::OutsideWorkspace {
                position_mm: [x, y, z],
            } => write!(
                f,
                "flange ({x:.1}, {y:.1}, {z:.1}) mm outside the gate's workspace box"
            ),
            PoseRefusal::Unreachable(e) => write!(f, "unreachable: {e}"),
            PoseRefusal::TooFar {
                distance_mm,
                max_mm,
            } => write!(
                f,
                "{distance_mm:.1} mm from the robot's pose, at most {max_mm:.1} mm"
            ),
        }
    }
}

/// An accepted move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    /// The calibration's registration id (arm exactly this one).
    pub id: u64,
    /// The distance to go, mm.
    pub distance_mm: f64,
    /// How long the move takes, s.
    pub duration_s: f64,
}

#[derive(Debug, Clone, Copy)]
struct Move {
    from: Pose,
    to: Pose,
    t_start_ns: u64,
    duration_ns: u64,
}

/// The calibration's motion.
#[derive(Debug)]
pub struct CalibrationMotion {
    limits: MoveLimits,
    ik: RobotIk,
    q_home: [f64; 6],
    active: Option<Move>,
    id: u64,
}

/// Minimum-jerk progress: 0 → 1 with zero velocity and acceleration at both ends; its peak
/// rate is 1.875 / duration.
fn smooth(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

impl CalibrationMotion {
    /// Motion within `limits`, checked with the robot's inverse kinematics (`q_home` seeds it).
    pub fn new(limits: MoveLimits, ik: RobotIk, q_home: [f64; 6]) -> Self {
        Self {
            limits,
            ik,
            q_home,
            active: None,
            id: 0,
        }
    }

    /// The calibration's registration id while one runs.
    pub fn id(&self) -> Option<u64> {
        self.active.map(|_| self.id)
    }

    /// The target at `t_ns` (monotonic), while a calibration runs.
    pub fn target(&self, t_ns: u64) -> Option<Pose> {
        let m = self.active?;
        let s = if m.duration_ns == 0 {
            1.0
        } else {
            smooth(t_ns.saturating_sub(m.t_start_ns) as f64 / m.duration_ns as f64)
        };
        Some(m.from.lerp_slerp(&m.to, s))
    }

    /// Ends the calibration; true when one was running.
    pub fn end(&mut self) -> bool {
        self.active.take().is_some()
    }

    /// Vets a move request at `now_ns` from the robot's reported pose `actual`.
    pub fn request(
        &mut self,
        request: &ControlRequest,
        actual: Option<&Pose>,
        gate: GateView,
        now_ns: u64,
    ) -> Result<Accepted, PoseRefusal> {
        if request.has_pose == 0 {
            return Err(PoseRefusal::NoPose);
        }
        let to =
            pose::from_rows(&request.pose).map_err(|e| PoseRefusal::NotRigid(e.to_string()))?;
        if let GateView::Known {
            registration_id, ..
        } = gate
            && gate.is_tracking()
            && self.id().is_none_or(|id| id != registration_id)
        {
            return Err(PoseRefusal::Tracking {
                armed_registration: registration_id,
            });
        }
        let Some(actual) = actual else {
            return Err(PoseRefusal::NoRobotPose);
        };
        let p = to.translation.vector;
        let inside = (0..3).all(|i| {
            p[i] >= self.limits.workspace_min_mm[i] && p[i] <= self.limits.workspace_max_mm[i]
        });
        if !inside {
            return Err(PoseRefusal::OutsideWorkspace {
                position_mm: [p.x, p.y, p.z],
            });
        }
        let near = self
            .ik
            .solve_nearest(actual, &self.q_home)
            .map(|s| s.q)
            .unwrap_or(self.q_home);
        self.ik
            .solve_nearest(&to, &near)
            .map_err(|e| PoseRefusal::Unreachable(e.to_string()))?;
        // From where the target is now: the running trajectory, else the robot.
        let from = self.target(now_ns).unwrap_or(*actual);
        let distance_mm = pose::translation_distance_mm(actual, &to);
        if distance_mm > self.limits.max_move_mm {
            return Err(PoseRefusal::TooFar {
                distance_mm,
                max_mm: self.limits.max_move_mm,
            });
        }
        let along = pose::translation_distance_mm(&from, &to);
        let angle = pose::rotation_distance_rad(&from, &to).to_degrees();
        let duration_s =
            1.875 * (along / self.limits.speed_mm_s).max(angle / self.limits.speed_deg_s);
        if self.active.is_none() {
            // A new calibration: its own registration id, never a patient's.
            self.id = (now_ns ^ 0xca1b_0000_0000_0000).max(1);
        }
        self.active = Some(Move {
            from,
            to,
            t_start_ns: now_ns,
            duration_ns: (duration_s * 1e9) as u64,
        });
        Ok(Accepted {
            id: self.id,
            distance_mm: along,
            duration_s,
        })
    }
}
