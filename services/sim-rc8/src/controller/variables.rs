//! The controller's variables: P0..P99, J0..J99, @CURRENT_POSITION, @CURRENT_ANGLE,
//! @SERVO_ON: their names, and getting and putting their values.

use dynreg_bcap::{Hresult, Variant};

use super::args::{numbers, p_from};
use super::{Controller, MAX_VARIABLE_INDEX, Obj, Session};
use crate::motion_log::MotionKind;

/// A variable the controller knows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum VarRef {
    P(u32),
    J(u32),
    CurrentPosition,
    CurrentAngle,
    ServoOn,
}

pub(super) fn parse_var(name: &str, robot_scope: bool) -> Option<VarRef> {
    let upper = name.trim().to_ascii_uppercase();
    match upper.as_str() {
        "@CURRENT_POSITION" => return Some(VarRef::CurrentPosition),
        "@CURRENT_ANGLE" => return Some(VarRef::CurrentAngle),
        "@SERVO_ON" => return Some(VarRef::ServoOn),
        _ => {}
    }
    if robot_scope {
        return None;
    }
    let (kind, digits) = upper.split_at_checked(1)?;
    let index: u32 = digits.parse().ok()?;
    if index > MAX_VARIABLE_INDEX || digits.is_empty() {
        return None;
    }
    match kind {
        "P" => Some(VarRef::P(index)),
        "J" => Some(VarRef::J(index)),
        _ => None,
    }
}

impl Controller {
    pub(super) fn variable(&self, s: &Session, args: &[Variant]) -> Result<VarRef, Hresult> {
        let h = self.expect(s, args, 0, |o| matches!(o, Obj::Variable(_)))?;
        match s.handles.get(&h) {
            Some(Obj::Variable(v)) => Ok(*v),
            _ => Err(Hresult::E_HANDLE),
        }
    }

    pub(super) fn get_value(&self, v: VarRef) -> Result<Variant, Hresult> {
        let st = self.lock();
        let q = st.arm.q();
        Ok(match v {
            VarRef::CurrentPosition => Variant::R8Array(self.current_p_of(&q).to_array().to_vec()),
            VarRef::CurrentAngle => {
                let mut j = self.reported_deg(&q).to_vec();
                j.resize(8, 0.0);
                Variant::R8Array(j)
            }
            VarRef::ServoOn => Variant::Bool(st.motor_on),
            VarRef::P(i) => {
                Variant::R4Array(st.p_vars.get(&i).copied().unwrap_or([0.0; 7]).to_vec())
            }
            VarRef::J(i) => {
                Variant::R4Array(st.j_vars.get(&i).copied().unwrap_or([0.0; 8]).to_vec())
            }
        })
    }

    pub(super) fn put_value(&self, s: &Session, v: VarRef, value: &Variant) -> Result<(), Hresult> {
        match v {
            VarRef::CurrentPosition | VarRef::CurrentAngle => Err(Hresult::E_ACCESSDENIED),
            VarRef::ServoOn => {
                let on = value.as_bool().ok_or(Hresult::E_INVALIDARG)?;
                let mut st = self.lock();
                self.set_motor(&mut st, s, on);
                Ok(())
            }
            VarRef::P(index) => {
                let given = value.as_f64_vec().map(|v| v.len()).unwrap_or(0);
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                let vals = numbers(value, 7)?;
                let p = p_from(&vals, given);
                let stored = p.to_array().map(|x| x as f32);
                let mut st = self.lock();
                if Some(index) == self.program_variable {
                    // The program moves there: refuse a target the arm cannot reach (checked
                    // on the value as stored, f32 like DENSO's P variables).
                    let as_stored: Vec<f64> = stored.iter().map(|&x| f64::from(x)).collect();
                    let near = st.arm.last_commanded();
                    let accepted = p_from(&as_stored, 7);
                    self.solve_p(&accepted, &near)?;
                    self.log_motion(MotionKind::ProgramVariable, &accepted);
                    st.p_vars.insert(index, stored);
                    self.program_follow(&mut st);
                } else {
                    st.p_vars.insert(index, stored);
                }
                Ok(())
            }
            VarRef::J(index) => {
                let given = value.as_f64_vec().map(|v| v.len()).unwrap_or(0);
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                let vals = numbers(value, 8)?;
                let mut j = [0f32; 8];
                for (o, v) in j.iter_mut().zip(&vals) {
                    *o = *v as f32;
                }
                self.lock().j_vars.insert(index, j);
                Ok(())
            }
        }
    }
}
