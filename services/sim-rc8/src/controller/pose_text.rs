//! The pose texts Robot_Move takes: `"@P P1"`, `"P(300, 0, 400, 180, 0, 180, -1)"`, ...

use dynreg_bcap::{Hresult, Variant};

use super::Controller;
use super::args::p_from;
use super::moves::Target;
use super::variables::{VarRef, parse_var};
use crate::arm::JOINTS;

impl Controller {
    /// `"@P P1"`, `"P1"`, `"@E J2"`, `"P(300, 0, 400, 180, 0, 180, -1)"`, `"@0 J(0,0,90,0,90,0)"`.
    pub(super) fn parse_pose_text(&self, text: &str) -> Result<Target, Hresult> {
        let mut t = text.trim();
        if let Some(rest) = t.strip_prefix('@') {
            // The pass option (@P, @E, @0, @n): the sim moves to the end point either way.
            t = rest
                .trim_start_matches(|c: char| c.is_ascii_alphanumeric())
                .trim();
        }
        let upper = t.to_ascii_uppercase();
        if let Some(inner) = upper
            .strip_prefix("P(")
            .or_else(|| upper.strip_prefix("J("))
            .and_then(|r| r.strip_suffix(')'))
        {
            let vals =
                dynreg_bb::numbers::numbers("pose", inner).map_err(|_| Hresult::E_INVALIDARG)?;
            let kind = &upper[..1];
            return self.values_target(&Variant::R8Array(vals), kind);
        }
        let st = self.lock();
        match parse_var(t, false) {
            Some(VarRef::P(i)) => {
                let vals: Vec<f64> = st
                    .p_vars
                    .get(&i)
                    .copied()
                    .unwrap_or([0.0; 7])
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect();
                Ok(Target::P(p_from(&vals, 7)))
            }
            Some(VarRef::J(i)) => {
                let vals: Vec<f64> = st
                    .j_vars
                    .get(&i)
                    .copied()
                    .unwrap_or([0.0; 8])
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect();
                Ok(Target::J(vals[..JOINTS].to_vec()))
            }
            _ => Err(Hresult::E_INVALIDARG),
        }
    }
}
