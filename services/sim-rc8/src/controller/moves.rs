//! Robot_Move: the targets a blocking move takes (a P, a J, a variable, a pose text) and
//! the interpolated move itself.

use std::time::{Duration, Instant};

use dynreg_bcap::{Hresult, Variant};
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::DensoP;
use nalgebra::Translation3;

use super::args::{numbers, p_from};
use super::{CallResult, Controller, MOVE_WAIT_LIMIT, Session};
use crate::arm::JOINTS;
use crate::motion_log::MotionKind;

pub(super) enum Target {
    P(DensoP),
    J(Vec<f64>),
}

impl Controller {
    pub(super) fn robot_move(
        &self,
        s: &Session,
        comp: i32,
        pose: &Variant,
        option: &str,
    ) -> CallResult {
        if !(comp == 1 || comp == 2) {
            return Err(Hresult::E_NOTIMPL); // C and S interpolation are not simulated
        }
        let target = self.move_target(pose)?;
        let mut st = self.lock();
        if !Self::holds_arm(&st, s) || !st.motor_on || st.slave_mode != 0 {
            return Err(Hresult::E_ACCESSDENIED);
        }
        let near = st.arm.last_commanded();
        let now = st.arm.time_ns();
        match (comp, target) {
            (_, Target::J(vals)) => {
                let q = self.solve_j(&vals)?;
                st.arm.command(q, now);
            }
            (1, Target::P(p)) => {
                let q = self.solve_p(&p, &near)?;
                st.arm.command(q, now);
            }
            (_, Target::P(p)) => {
                let goal = self.pose_of_p(&p)?;
                let path = self.line(&near, &goal, p.fig)?;
                st.arm.command_path(path, now);
            }
        }
        let target_q = st.arm.last_commanded();
        drop(st);
        self.log_motion(MotionKind::RobotMove, &self.current_p_of(&target_q));
        if option.to_ascii_uppercase().contains("NEXT") {
            return Ok(None);
        }
        // Synchronous (DENSO's default): return once the arm has arrived.
        let start = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(2));
            let st = self.lock();
            if st.arm.is_settled() || st.arm_owner != Some(s.id) {
                return Ok(None);
            }
            if start.elapsed() > MOVE_WAIT_LIMIT {
                return Err(Hresult::E_TIMEOUT);
            }
        }
    }

    /// Waypoints of a straight line from the pose at `q0` to `goal` (about every 1 mm / 1°),
    /// each solved nearest to the previous; any unreachable waypoint refuses the whole move.
    pub(super) fn line(
        &self,
        q0: &[f64; JOINTS],
        goal: &Pose,
        fig: i32,
    ) -> Result<Vec<[f64; JOINTS]>, Hresult> {
        let start = self.ik.chain().fk(q0).map_err(|_| Hresult::E_INVALIDARG)?;
        let dist = (goal.translation.vector - start.translation.vector).norm();
        let angle = start.rotation.angle_to(&goal.rotation).to_degrees();
        let n = (dist.max(angle).ceil() as usize).clamp(1, 5000);
        let mut out = Vec::with_capacity(n);
        let mut near = *q0;
        for k in 1..=n {
            let s = k as f64 / n as f64;
            let t = start.translation.vector.lerp(&goal.translation.vector, s);
            let r = start.rotation.slerp(&goal.rotation, s);
            let pose = Pose::from_parts(Translation3::from(t), r);
            // Intermediate points keep the branch of the previous one; the end honours FIG.
            let q = self.solve_pose(&pose, if k == n { fig } else { -1 }, &near)?;
            out.push(q);
            near = q;
        }
        Ok(out)
    }

    pub(super) fn move_target(&self, pose: &Variant) -> Result<Target, Hresult> {
        match pose {
            Variant::Bstr(text) => self.parse_pose_text(text),
            Variant::VariantArray(items)
                if items
                    .first()
                    .is_some_and(|v| v.as_f64_vec().is_some() && !matches!(v, Variant::R8(_)))
                    && items.len() >= 2 =>
            {
                // [values, "P" | "J", optional pass option]
                let kind = items[1].as_str().ok_or(Hresult::E_INVALIDARG)?;
                self.values_target(&items[0], kind)
            }
            other => self.values_target(other, "P"),
        }
    }

    pub(super) fn values_target(&self, v: &Variant, kind: &str) -> Result<Target, Hresult> {
        let given = v.as_f64_vec().map(|x| x.len()).unwrap_or(0);
        match kind.trim().to_ascii_uppercase().as_str() {
            "P" => {
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                Ok(Target::P(p_from(&numbers(v, 7)?, given)))
            }
            "J" => {
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                Ok(Target::J(numbers(v, 8)?[..JOINTS].to_vec()))
            }
            _ => Err(Hresult::E_INVALIDARG),
        }
    }
}
