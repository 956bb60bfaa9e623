//! Slave mode: slvMove's pose stream, the reply it returns, and leaving the mode (a
//! servo error, a forced exit).

use std::time::Duration;

use dynreg_bcap::{Hresult, Variant};

use super::args::{numbers, p_from, pose_from_t, t_values};
use super::{CallResult, Controller, SLV_ASYNC, SLV_WAIT, Session, State};
use crate::arm::JOINTS;
use crate::motion_log::MotionKind;

impl Controller {
    pub(super) fn leave_slave_mode(st: &mut State) {
        st.slave_mode = 0;
        st.arm.clear_slot();
    }

    pub(super) fn slv_move(&self, s: &Session, param: &Variant) -> CallResult {
        let mut st = self.lock();
        let mode = st.slave_mode;
        if mode == 0 || !Self::holds_arm(&st, s) {
            return Err(Hresult::E_ACCESSDENIED);
        }
        let near = st.arm.last_commanded();
        let target = match mode & 0xF {
            1 => {
                let given = param.as_f64_vec().map(|v| v.len()).unwrap_or(0);
                numbers(param, 7).and_then(|v| self.solve_p(&p_from(&v, given), &near))
            }
            2 => numbers(param, 8).and_then(|v| self.solve_j(&v[..JOINTS])),
            _ => numbers(param, 10)
                .and_then(|v| pose_from_t(&v))
                .and_then(|(pose, fig)| self.solve_pose(&pose, fig, &near)),
        };
        let q = match target {
            Ok(q) => q,
            Err(h) => {
                // Like a controller error: slave mode ends; the client must re-enter.
                Self::leave_slave_mode(&mut st);
                st.arm.halt();
                Self::record_error(&mut st, h, "slvMove target refused".into());
                return Err(h);
            }
        };
        if st.arm.slot_full() {
            if mode & SLV_WAIT != 0 {
                // Synchronous with waiting: wait for the cycle to consume the slot.
                let boundary = st
                    .arm
                    .next_cycle_ns()
                    .saturating_add(st.arm.params().tick_ns);
                drop(st);
                let now = self.now_ns();
                if boundary > now {
                    std::thread::sleep(Duration::from_nanos(boundary - now));
                }
                st = self.lock();
                if st.slave_mode == 0 {
                    return Err(Hresult::E_ACCESSDENIED);
                }
            } else if mode & SLV_ASYNC == 0 {
                return Err(Hresult::E_BUF_FULL);
            }
        }
        st.arm.put_slot(q);
        self.log_motion(MotionKind::SlaveMove, &self.current_p_of(&q));
        Ok(Some(self.slave_reply(&st)))
    }

    /// The current pose per slvRecvFormat: a bare R8 array for a single pose, else a VARIANT
    /// array (poses, then the I4 timestamp in ms with flag 0x10).
    pub(super) fn slave_reply(&self, st: &State) -> Variant {
        let q = st.arm.q();
        let p = self.current_p_of(&q);
        let mut j = self.reported_deg(&q).to_vec();
        j.resize(8, 0.0);
        let t = || -> Vec<f64> {
            match self.ik.chain().fk(&q) {
                Ok(pose) => t_values(&pose, p.fig),
                Err(_) => vec![f64::NAN; 10],
            }
        };
        let fmt = st.recv_format;
        let mut parts = match fmt & 0xF {
            1 => vec![Variant::R8Array(p.to_array().to_vec())],
            2 => vec![Variant::R8Array(j)],
            3 => vec![Variant::R8Array(t())],
            4 => vec![Variant::R8Array(p.to_array().to_vec()), Variant::R8Array(j)],
            _ => vec![Variant::R8Array(t()), Variant::R8Array(j)],
        };
        if fmt & 0x10 != 0 {
            let ms = (st.arm.time_ns() / 1_000_000) as u32 as i32;
            parts.push(Variant::I4(ms));
        }
        if parts.len() == 1 {
            parts.pop().unwrap_or(Variant::Empty)
        } else {
            Variant::VariantArray(parts)
        }
    }

    /// Fault drill: a servo error. The controller leaves slave mode, turns the motors off,
    /// halts the arm and records an error (whoever holds the arm keeps it; the next slvMove
    /// is E_ACCESSDENIED). Returns whether the controller was in slave mode.
    pub(crate) fn servo_error(&self) -> bool {
        let mut st = self.lock();
        let was = st.slave_mode != 0;
        Self::leave_slave_mode(&mut st);
        st.motor_on = false;
        st.arm.halt();
        Self::record_error(&mut st, Hresult::E_FAIL, "servo error (injected)".into());
        was
    }

    /// Test hook: the controller drops out of slave mode (as after a servo error).
    pub(crate) fn force_leave_slave_mode(&self) {
        let mut st = self.lock();
        if st.slave_mode != 0 {
            Self::leave_slave_mode(&mut st);
            st.arm.halt();
            Self::record_error(&mut st, Hresult::E_FAIL, "slave mode ended (forced)".into());
        }
    }
}
