//! Plans from the network are proposals (`[igtl] accept_plans`, docs/slicer.md).
//!
//! OpenIGTLink has no authentication: any local process of any user can send dynreg-igtl an
//! `ImplantPlan`. So a `plan-update` never becomes a target by itself:
//! - with `accept_plans` off (the default) it is refused (`plans-not-accepted`), the sender
//!   (its TCP peer, which dynreg-igtl puts in the request) named in the reply and the log;
//! - with it on, a plan that moves the implant farther than `max_plan_change_mm` or turns it
//!   more than `max_plan_change_deg` from the plan in use is refused
//!   (`plan-change-too-big`); any other is kept as the one pending **proposal**
//!   (`plan-proposed`, a newer one replaces it), and nothing uses it;
//! - `dynreg plan show` prints the change (the implant's position and axis before and after,
//!   mm and degrees) and the sender; `dynreg plan accept ID` makes it the plan in use under a
//!   new registration id that must be armed (refused while the gate tracks, and checked
//!   against the bound again); `dynreg plan refuse ID` drops it.

#![allow(non_snake_case)]

use std::fmt;

use dynreg_kinematics::{Pose, pose};
use dynreg_messages::Peer;
use nalgebra::Vector3;

/// The `[igtl]` keys registration applies to plans from the network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    /// `accept_plans`: plans may become proposals.
    pub accept: bool,
    /// `max_plan_change_mm`.
    pub max_mm: f64,
    /// `max_plan_change_deg`.
    pub max_deg: f64,
}

impl Default for Policy {
    fn default() -> Self {
        Self {
            accept: false,
            max_mm: 5.0,
            max_deg: 5.0,
        }
    }
}

/// What a plan changes: the implant site's position and axis (its frame's z, pointing out
/// of the jaw) in the digitizer's stylus-tip frame, before and after.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// Position before, mm.
    pub before_mm: [f64; 3],
    /// Position after, mm.
    pub after_mm: [f64; 3],
    /// Axis before (unit).
    pub before_axis: [f64; 3],
    /// Axis after (unit).
    pub after_axis: [f64; 3],
    /// How far the implant moves, mm.
    pub moved_mm: f64,
    /// How far its frame turns (the whole rotation), degrees.
    pub turned_deg: f64,
    /// The angle between the axes, degrees.
    pub axis_deg: f64,
}

fn xyz(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The change from placement `before` to `after` (`T_M6_implant`).
pub fn change(before: &Pose, after: &Pose) -> Change {
    let axis = |p: &Pose| p.rotation * Vector3::z();
    let (a, b) = (axis(before), axis(after));
    Change {
        before_mm: xyz(&before.translation.vector),
        after_mm: xyz(&after.translation.vector),
        before_axis: xyz(&a),
        after_axis: xyz(&b),
        moved_mm: pose::translation_distance_mm(before, after),
        turned_deg: pose::rotation_distance_rad(before, after).to_degrees(),
        axis_deg: a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees(),
    }
}

impl Change {
    /// True when it stays within `policy`'s bound.
    pub fn within(&self, policy: &Policy) -> bool {
        self.moved_mm <= policy.max_mm && self.turned_deg <= policy.max_deg
    }
}

/// Who sent a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sender {
    /// The TCP peer the forwarding process named (none: a local request).
    pub peer: Peer,
    /// The forwarding process's pid.
    pub pid: u32,
    /// Its uid.
    pub uid: u32,
}

impl fmt::Display for Sender {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.peer.socket_addr() {
            Some(a) => write!(f, "{a}"),
            None => write!(f, "local pid {} uid {}", self.pid, self.uid),
        }
    }
}

/// The pending proposal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    /// Its id (`dynreg plan accept ID`), from 1.
    pub id: u32,
    /// The placement `T_M6_implant` it asks for.
    pub placement: Pose,
    /// What it changes from the plan in use when it arrived.
    pub change: Change,
    /// Who sent it.
    pub sender: Sender,
}

/// The proposals registration keeps: at most one pending.
#[derive(Debug, Clone, Default)]
pub struct Proposals {
    /// The policy.
    pub policy: Policy,
    pending: Option<Proposal>,
    last_id: u32,
}

impl Proposals {
    /// The pending proposal, if any.
    pub fn pending(&self) -> Option<&Proposal> {
        self.pending.as_ref()
    }

    /// Keeps `placement` from `sender` as the pending proposal (replacing any) and returns
    /// it; `change` is what it changes from the plan in use.
    pub fn propose(&mut self, placement: Pose, change: Change, sender: Sender) -> Proposal {
        self.last_id = self.last_id.wrapping_add(1).max(1);
        let p = Proposal {
            id: self.last_id,
            placement,
            change,
            sender,
        };
        self.pending = Some(p);
        p
    }

    /// The pending proposal if its id is `id`.
    pub fn get(&self, id: u32) -> Option<Proposal> {
        self.pending.filter(|p| p.id == id)
    }

    /// Drops the pending proposal if its id is `id`; true when it did.
    pub fn drop_id(&mut self, id: u32) -> bool {
        let hit = self.get(id).is_some();
        if hit {
            self.pending = None;
        }
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

    #[test]
    fn the_change_names_the_move_and_the_turn_of_the_axis() {
        let a = from_translation_xyz_fixed_deg([0.0, 30.0, -10.0], [0.0, 0.0, 0.0]);
        let b = from_translation_xyz_fixed_deg([3.0, 34.0, -10.0], [10.0, 0.0, 0.0]);
        let c = change(&a, &b);
        assert!((c.moved_mm - 5.0).abs() < 1e-9);
        assert!((c.turned_deg - 10.0).abs() < 1e-9);
        assert!((c.axis_deg - 10.0).abs() < 1e-9);
        assert_eq!(c.before_axis, [0.0, 0.0, 1.0]);
        let policy = Policy {
            accept: true,
            max_mm: 5.0,
            max_deg: 5.0,
        };
        assert!(!c.within(&policy), "10° is beyond 5°");
        let small = change(
            &a,
            &from_translation_xyz_fixed_deg([1.0, 30.0, -10.0], [2.0, 0.0, 0.0]),
        );
        assert!(small.within(&policy));
        // A turn about the axis itself changes no axis but is a turn.
        let spun = change(
            &a,
            &from_translation_xyz_fixed_deg([0.0, 30.0, -10.0], [0.0, 0.0, 30.0]),
        );
        assert!(spun.axis_deg < 1e-6 && (spun.turned_deg - 30.0).abs() < 1e-9);
        assert!(!spun.within(&policy));
    }

    #[test]
    fn one_proposal_is_pending_and_ids_are_new() {
        let mut p = Proposals::default();
        let a = from_translation_xyz_fixed_deg([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]);
        let c = change(&a, &a);
        let s = Sender {
            peer: Peer::of("127.0.0.1:5000".parse().unwrap()),
            pid: 1,
            uid: 2,
        };
        assert_eq!(s.to_string(), "127.0.0.1:5000");
        let first = p.propose(a, c, s);
        let second = p.propose(a, c, s);
        assert_ne!(first.id, second.id);
        assert!(p.get(first.id).is_none(), "replaced");
        assert!(!p.drop_id(first.id));
        assert!(p.drop_id(second.id));
        assert!(p.pending().is_none());
    }
}
