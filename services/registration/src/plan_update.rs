//! `plan-update`: a new plan placement `T_M6_implant` (the implant site in the digitizer's
//! stylus-tip frame), sent by dynreg-igtl when 3D Slicer pushes the plan transform.
//!
//! A plan from the network is a proposal ([`crate::proposal`]): refused unless `[igtl]
//! accept_plans` is on, bounded, kept pending until an operator accepts it. Here:
//! - [`vet`]: refused (`not-rigid`) without a pose, or for a pose with a non-finite value or
//!   a rotation that is not orthonormal within 1e-6 (`pose::from_rows`);
//! - once accepted (refused while the gate tracks), the placement replaces the one targets
//!   are computed with, and the registration in use gets a new id (the captured relation's
//!   id mixed with the placement's, [`registration_id`]), saved with it. A gate that tracks
//!   unheard (registration's view of it is older than 100 ms) therefore holds on
//!   `not-registered` rather than follow the moved plan, and nothing moves until an
//!   operator arms the new id. Accepting the configured placement back restores the
//!   original id.

#![allow(non_snake_case)]

use dynreg_kinematics::{Pose, pose};
use dynreg_messages::ControlRequest;

use crate::registration::relation_id;
#[allow(unused_imports)] // named by the documentation
use crate::reply::Reply;

/// The placement a `plan-update` request asks for, or why it is not one (for
/// [`Reply::NotRigid`]).
pub fn vet(request: &ControlRequest) -> Result<Pose, String> {
    if request.has_pose == 0 {
        return Err("the request carries no pose".into());
    }
    pose::from_rows(&request.pose).map_err(|e| e.to_string())
}

/// The id of a registration whose relation has id `relation` under `placement` (`None`:
/// the configured one, whose ids are the relation's own, as before plan updates existed).
pub fn registration_id(relation: u64, placement: Option<&Pose>) -> u64 {
    let Some(p) = placement else {
        return relation;
    };
    // FNV-1a over both ids.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in relation
        .to_le_bytes()
        .into_iter()
        .chain(relation_id(p).to_le_bytes())
    {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h.max(1)
}

/// `placement` as an override of `configured`: `None` when they are the same at the ids'
/// resolution (1e-9, 1e-6 mm).
pub fn as_override(placement: Pose, configured: &Pose) -> Option<Pose> {
    (relation_id(&placement) != relation_id(configured)).then_some(placement)
}
