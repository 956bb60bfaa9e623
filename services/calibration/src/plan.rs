//! Plan registration: the implant plan is given in the plan's own (CT) frame, with the
//! positions of ≥ 3 fiducials on the splint in that frame. Touching the fiducials with the
//! stylus gives them in the digitizer's base (M0); the rigid fit gives `T_M0_CT`. The stylus
//! is then clamped to the splint's mount without the splint moving, and the clamped pose
//! `T_M0_M6` turns the fit into the jaw-relative placement registration uses:
//!
//! `T_M6_implant = T_M0_M6(clamped)⁻¹ · T_M0_CT · T_CT_implant`
//!
//! (docs/calibration.md has the clinical workflow). The FRE is the fit's RMS; the TRE at the
//! implant is Fitzpatrick's estimate from it.

use std::path::Path;

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use nalgebra::Point3;
use serde::Deserialize;

use crate::rigid::{self, RejectionLimits, RigidFit};
use crate::{CalibrationError, PointSetLimits, tre};

/// The plan file: the implant and the fiducials in the CT frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanFile {
    /// The implant's pose in the CT frame.
    pub implant: PlanPose,
    /// The fiducials, in the order they are touched.
    pub fiducials: Vec<Fiducial>,
}

/// A pose in the plan file.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanPose {
    /// mm.
    pub translation_mm: [f64; 3],
    /// X-Y-Z fixed angles, degrees.
    #[serde(default)]
    pub xyz_fixed_deg: [f64; 3],
}

/// One fiducial.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fiducial {
    /// Its name (printed when it is to be touched).
    pub name: String,
    /// Its position in the CT frame, mm.
    pub position_mm: [f64; 3],
}

/// The plan file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileError {
    /// Unreadable.
    #[error("{path}: cannot read the plan: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not a plan file.
    #[error("{path}: not a plan file: {detail}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        detail: String,
    },
}

impl PlanFile {
    /// Reads `path` (strict TOML); names must be unique and values finite.
    pub fn load(path: &Path) -> Result<Self, PlanFileError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| PlanFileError::Read {
            path: name.clone(),
            source,
        })?;
        let format = |detail: String| PlanFileError::Format {
            path: name.clone(),
            detail,
        };
        let plan: PlanFile =
            toml::from_str(&text).map_err(|e| format(e.message().trim().into()))?;
        let mut seen = std::collections::HashSet::new();
        for (i, f) in plan.fiducials.iter().enumerate() {
            if !seen.insert(f.name.as_str()) {
                return Err(format(format!(
                    "fiducials[{i}]: duplicate name `{}`",
                    f.name
                )));
            }
            if !f.position_mm.iter().all(|v| v.is_finite()) {
                return Err(format(format!("fiducials[{i}].position_mm: not finite")));
            }
        }
        let i = &plan.implant;
        if !i
            .translation_mm
            .iter()
            .chain(&i.xyz_fixed_deg)
            .all(|v| v.is_finite())
        {
            return Err(format("implant: not finite".into()));
        }
        Ok(plan)
    }

    /// `T_CT_implant`.
    #[allow(non_snake_case)]
    pub fn T_CT_implant(&self) -> Pose {
        from_translation_xyz_fixed_deg(self.implant.translation_mm, self.implant.xyz_fixed_deg)
    }

    /// The fiducials' positions in the CT frame.
    pub fn points(&self) -> Vec<Point3<f64>> {
        self.fiducials
            .iter()
            .map(|f| Point3::from(f.position_mm))
            .collect()
    }
}

/// A plan registration.
#[derive(Debug, Clone)]
#[allow(non_snake_case)]
pub struct PlanRegistration {
    /// The fit CT → M0 (`T_M0_CT`), with residuals; its RMS is the FRE.
    pub fit: RigidFit,
    /// The placement registration uses.
    pub T_M6_implant: Pose,
    /// The FLE the FRE implies (`⟨FRE²⟩ = (1 − 2/N)·FLE²`), mm.
    pub fle_mm: Option<f64>,
    /// Fitzpatrick's TRE estimate at the implant, mm.
    pub tre_mm: Option<f64>,
}

/// Registers the plan: `touched` are the fiducials as touched in M0 (in the plan file's
/// order), `T_M0_M6_clamped` the stylus tip frame once clamped to the splint.
#[allow(non_snake_case)]
pub fn register(
    plan: &PlanFile,
    touched: &[Point3<f64>],
    T_M0_M6_clamped: &Pose,
    limits: &PointSetLimits,
    rejection: &RejectionLimits,
) -> Result<PlanRegistration, CalibrationError> {
    let ct = plan.points();
    let fit = rigid::fit(&ct, touched, limits, rejection)?;
    let T_CT_implant = plan.T_CT_implant();
    let T_M6_implant = T_M0_M6_clamped.inverse() * fit.transform * T_CT_implant;
    let n = fit.kept();
    let fle_mm = tre::fle_from_fre(fit.rms_mm, n);
    let implant = Point3::from(T_CT_implant.translation.vector);
    let tre_mm = fle_mm.map(|fle| tre::tre(&fit.spread, n, fle, &implant));
    Ok(PlanRegistration {
        fit,
        T_M6_implant,
        fle_mm,
        tre_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(non_snake_case)]
    fn the_placement_is_recovered_through_the_clamp() {
        let plan = PlanFile {
            implant: PlanPose {
                translation_mm: [5.0, 12.0, -8.0],
                xyz_fixed_deg: [170.0, 5.0, 0.0],
            },
            fiducials: vec![
                Fiducial {
                    name: "F1".into(),
                    position_mm: [-25.0, 0.0, 0.0],
                },
                Fiducial {
                    name: "F2".into(),
                    position_mm: [25.0, 0.0, 0.0],
                },
                Fiducial {
                    name: "F3".into(),
                    position_mm: [0.0, 30.0, 5.0],
                },
                Fiducial {
                    name: "F4".into(),
                    position_mm: [0.0, -10.0, 15.0],
                },
            ],
        };
        // Truth: the splint's CT frame in M0, and the clamp.
        let T_M0_CT = from_translation_xyz_fixed_deg([250.0, 10.0, 140.0], [3.0, -2.0, 95.0]);
        let T_M0_M6 = from_translation_xyz_fixed_deg([255.0, 40.0, 150.0], [180.0, 0.0, 10.0]);
        let truth = T_M0_M6.inverse() * T_M0_CT * plan.T_CT_implant();
        let touched: Vec<_> = plan.points().iter().map(|p| T_M0_CT * p).collect();
        let limits = PointSetLimits {
            min_points: 3,
            min_spread_mm: 5.0,
            min_ratio: 0.1,
        };
        let r = register(
            &plan,
            &touched,
            &T_M0_M6,
            &limits,
            &RejectionLimits::default(),
        )
        .unwrap();
        assert!((r.T_M6_implant.translation.vector - truth.translation.vector).norm() < 1e-9);
        assert!(r.T_M6_implant.rotation.angle_to(&truth.rotation) < 1e-9);
        assert!(r.fit.rms_mm < 1e-9 && r.tre_mm.unwrap() < 1e-9);
    }
}
