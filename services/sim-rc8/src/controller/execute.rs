//! Controller_Execute and Robot_Execute: the commands the controller and the robot take
//! (motors, TakeArm, slave-mode changes, the error log, ...).

use dynreg_bcap::{Hresult, Variant};

use super::{CallResult, Controller, SLV_ASYNC, SLV_WAIT, Session, State};

impl Controller {
    pub(super) fn controller_execute(&self, command: &str) -> CallResult {
        let mut st = self.lock();
        match command.to_ascii_lowercase().as_str() {
            "clearerror" => {
                st.errors.clear();
                Ok(None)
            }
            "getcurerrorcount" => Ok(Some(Variant::I4(st.errors.len() as i32))),
            "getcurerrorinfo" => match st.errors.last() {
                Some((h, text)) => Ok(Some(Variant::VariantArray(vec![
                    Variant::I4(h.0),
                    Variant::Bstr(text.clone()),
                ]))),
                None => Ok(Some(Variant::VariantArray(vec![
                    Variant::I4(0),
                    Variant::Bstr(String::new()),
                ]))),
            },
            _ => Err(Hresult::E_NOTIMPL),
        }
    }

    pub(super) fn set_motor(&self, st: &mut State, _s: &Session, on: bool) {
        st.motor_on = on;
        if !on {
            Self::leave_slave_mode(st);
            st.arm.halt();
        }
    }

    pub(super) fn holds_arm(st: &State, s: &Session) -> bool {
        st.arm_owner == Some(s.id)
    }

    pub(super) fn robot_execute(&self, s: &Session, command: &str, param: &Variant) -> CallResult {
        match command.to_ascii_lowercase().as_str() {
            "takearm" => {
                // [arm group, keep] as an I4 array, a single I4, or nothing.
                if !matches!(param, Variant::Empty) && param.as_i32_vec().is_none() {
                    return Err(Hresult::E_INVALIDARG);
                }
                let mut st = self.lock();
                match st.arm_owner {
                    Some(o) if o != s.id => Err(Hresult::E_ACCESSDENIED),
                    _ => {
                        st.arm_owner = Some(s.id);
                        // The PAC program no longer drives the arm: hold where it is.
                        st.arm.halt();
                        Ok(None)
                    }
                }
            }
            "givearm" => {
                let mut st = self.lock();
                match st.arm_owner {
                    Some(o) if o != s.id => Err(Hresult::E_ACCESSDENIED),
                    _ => {
                        st.arm_owner = None;
                        Self::leave_slave_mode(&mut st);
                        st.arm.halt();
                        self.program_follow(&mut st);
                        Ok(None)
                    }
                }
            }
            "motor" => {
                let on = param
                    .as_i32_vec()
                    .and_then(|v| v.first().copied())
                    .ok_or(Hresult::E_INVALIDARG)?;
                let mut st = self.lock();
                self.set_motor(&mut st, s, on != 0);
                Ok(None)
            }
            "slvchangemode" => {
                let mode = param.as_i32().ok_or(Hresult::E_INVALIDARG)?;
                let mut st = self.lock();
                if mode == 0 {
                    Self::leave_slave_mode(&mut st);
                    return Ok(None);
                }
                let kind = mode & 0xF;
                let flags = mode & !0xF;
                if !(1..=3).contains(&kind) || !matches!(flags, 0 | SLV_ASYNC | SLV_WAIT) {
                    return Err(Hresult::E_INVALIDARG);
                }
                if !Self::holds_arm(&st, s) || !st.motor_on {
                    return Err(Hresult::E_ACCESSDENIED);
                }
                st.arm.halt();
                st.slave_mode = mode;
                Ok(None)
            }
            "slvgetmode" => Ok(Some(Variant::I4(self.lock().slave_mode))),
            "slvsendformat" => {
                let fmt = param.as_i32().ok_or(Hresult::E_INVALIDARG)?;
                if fmt != 0 {
                    // I/O fields in slvMove are not simulated.
                    return Err(Hresult::E_NOTIMPL);
                }
                self.lock().send_format = fmt;
                Ok(None)
            }
            "slvrecvformat" => {
                let fmt = match param {
                    Variant::I4Array(_) | Variant::VariantArray(_) | Variant::I2Array(_) => param
                        .as_i32_vec()
                        .and_then(|v| v.first().copied())
                        .ok_or(Hresult::E_INVALIDARG)?,
                    other => other.as_i32().ok_or(Hresult::E_INVALIDARG)?,
                };
                if !(1..=5).contains(&(fmt & 0xF)) || fmt & !0x1F != 0 {
                    return Err(Hresult::E_NOTIMPL);
                }
                self.lock().recv_format = fmt;
                Ok(None)
            }
            "slvmove" => self.slv_move(s, param),
            "curpos" => {
                let q = self.lock().arm.q();
                Ok(Some(Variant::R8Array(
                    self.current_p_of(&q).to_array().to_vec(),
                )))
            }
            "curjnt" => {
                let q = self.lock().arm.q();
                let mut j = self.reported_deg(&q).to_vec();
                j.resize(8, 0.0);
                Ok(Some(Variant::R8Array(j)))
            }
            _ => Err(Hresult::E_NOTIMPL),
        }
    }
}
