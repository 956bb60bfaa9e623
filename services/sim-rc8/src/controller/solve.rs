//! Poses to joints and back, in the controller's convention: the IK of a P or T target,
//! J values checked, the P and joints the controller reports.

use dynreg_bcap::Hresult;
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose_in, pose_to_denso_p_in};

use super::Controller;
use super::args::to_deg;
use crate::arm::JOINTS;

impl Controller {
    /// Joints for a P target (IK with its FIG, nearest to `near`), or E_INVALIDARG.
    pub(super) fn solve_p(
        &self,
        p: &DensoP,
        near: &[f64; JOINTS],
    ) -> Result<[f64; JOINTS], Hresult> {
        let pose = self.pose_of_p(p)?;
        self.solve_pose(&pose, p.fig, near)
    }

    pub(super) fn solve_pose(
        &self,
        pose: &Pose,
        fig: i32,
        near: &[f64; JOINTS],
    ) -> Result<[f64; JOINTS], Hresult> {
        match self.ik.solve_fig(pose, fig, near) {
            Ok(sol) if sol.within_limits => Ok(sol.q),
            _ => Err(Hresult::E_INVALIDARG),
        }
    }

    /// The P value of flange pose `pose` with `fig`, in the controller's angle convention.
    pub(super) fn p_of_pose(&self, pose: &Pose, fig: i32) -> DensoP {
        pose_to_denso_p_in(pose, fig, self.convention.p_angles)
    }

    /// The flange pose of a P value in the controller's angle convention, or E_INVALIDARG.
    pub(super) fn pose_of_p(&self, p: &DensoP) -> Result<Pose, Hresult> {
        denso_p_to_pose_in(p, self.convention.p_angles).map_err(|_| Hresult::E_INVALIDARG)
    }

    /// The joints `q` (the arm's, in the configured chain's convention) as this controller
    /// reports them, degrees: one joint's sign flipped in the `flip_joint` mode.
    pub(super) fn reported_deg(&self, q: &[f64; JOINTS]) -> [f64; JOINTS] {
        let mut d = to_deg(q);
        if let Some(i) = self.convention.flip_joint
            && let Some(v) = d.get_mut(i)
        {
            *v = -*v;
        }
        d
    }

    /// Joints from J values (degrees, the controller's convention), checked against the
    /// limits.
    pub(super) fn solve_j(&self, vals: &[f64]) -> Result<[f64; JOINTS], Hresult> {
        let mut q = [0.0; JOINTS];
        for (out, v) in q.iter_mut().zip(vals) {
            *out = v.to_radians();
        }
        if let Some(i) = self.convention.flip_joint
            && let Some(v) = q.get_mut(i)
        {
            *v = -*v;
        }
        self.ik
            .chain()
            .check_limits(&q)
            .map_err(|_| Hresult::E_INVALIDARG)?;
        Ok(q)
    }
}
