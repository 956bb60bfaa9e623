//! Calibration files from fits: the result with every point or pose, its residual and the
//! provenance the caller knows (time, source, tool, digitizer model).

use dynreg_kinematics::{Pose, pose};
use nalgebra::Point3;

use crate::file::{
    CalibrationFile, FORMAT, Kind, PointRecord, PoseRecord, Quality, Transform, utc_text,
};
use crate::pivot::PivotFit;
use crate::rigid::RigidFit;

/// What the caller knows about where the measurements came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    /// When, seconds since the Unix epoch.
    pub unix_s: u64,
    /// The digitizer model the points were read with, when a digitizer took part.
    pub digitizer_model_id: Option<u64>,
    /// The tool that touched or pivoted.
    pub tool: String,
    /// Where the measurements came from.
    pub source: String,
    /// Anything an auditor should know.
    pub note: String,
}

/// A point-fit calibration (`base`, `plan`): `transform` is the result (for a plan, the
/// placement, which differs from the fit itself), `names`/`from`/`to` the fitted pairs.
#[allow(clippy::too_many_arguments)]
pub fn point_fit(
    kind: Kind,
    transform: &Pose,
    frames: (&str, &str),
    fit: &RigidFit,
    names: &[String],
    from: &[Point3<f64>],
    to: &[Point3<f64>],
    provenance: &Provenance,
) -> CalibrationFile {
    let points = (0..from.len())
        .map(|i| PointRecord {
            name: names.get(i).cloned().unwrap_or_else(|| (i + 1).to_string()),
            from_mm: from[i].coords.into(),
            to_mm: to.get(i).map_or([f64::NAN; 3], |p| p.coords.into()),
            residual_mm: fit.residuals_mm.get(i).copied().unwrap_or(f64::NAN),
            rejected: !fit.inliers.get(i).copied().unwrap_or(false),
        })
        .collect();
    let max_mm = fit
        .residuals_mm
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, k)| **k)
        .map(|(r, _)| *r)
        .fold(0.0, f64::max);
    CalibrationFile {
        format: FORMAT,
        kind,
        created_unix_s: provenance.unix_s,
        created_utc: utc_text(provenance.unix_s),
        digitizer_model_id: provenance.digitizer_model_id.map(|m| format!("{m:016x}")),
        tool: provenance.tool.clone(),
        source: provenance.source.clone(),
        note: provenance.note.clone(),
        transform: Transform::of(transform, frames.0, frames.1),
        quality: Quality {
            rms_mm: fit.rms_mm,
            max_mm,
            kept: fit.kept(),
            rejected: fit.inliers.len() - fit.kept(),
            spread: fit.spread.rms_mm,
            tre_mm: None,
            tre_target_mm: None,
            fle_mm: None,
        },
        points,
        poses: vec![],
    }
}

/// A pivot calibration: the tip as a translation (`T_<to>_<from>`, no rotation measured).
pub fn pivot(
    fit: &PivotFit,
    frames: (&str, &str),
    poses: &[Pose],
    provenance: &Provenance,
) -> CalibrationFile {
    let tip = Pose::from_parts(fit.tip_mm.into(), nalgebra::UnitQuaternion::identity());
    let max_mm = fit
        .residuals_mm
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, k)| **k)
        .map(|(r, _)| *r)
        .fold(0.0, f64::max);
    CalibrationFile {
        format: FORMAT,
        kind: Kind::Pivot,
        created_unix_s: provenance.unix_s,
        created_utc: utc_text(provenance.unix_s),
        digitizer_model_id: provenance.digitizer_model_id.map(|m| format!("{m:016x}")),
        tool: provenance.tool.clone(),
        source: provenance.source.clone(),
        note: format!(
            "{}pivot point {:.3}, {:.3}, {:.3} mm in the base",
            if provenance.note.is_empty() {
                String::new()
            } else {
                format!("{}; ", provenance.note)
            },
            fit.pivot_mm.x,
            fit.pivot_mm.y,
            fit.pivot_mm.z
        ),
        transform: Transform::of(&tip, frames.0, frames.1),
        quality: Quality {
            rms_mm: fit.rms_mm,
            max_mm,
            kept: fit.kept(),
            rejected: fit.inliers.len() - fit.kept(),
            spread: [fit.rotation_spread_deg, 0.0, 0.0],
            tre_mm: None,
            tre_target_mm: None,
            fle_mm: None,
        },
        points: vec![],
        poses: poses
            .iter()
            .enumerate()
            .map(|(i, p)| PoseRecord {
                rows: pose::to_rows(p),
                residual_mm: fit.residuals_mm[i],
                rejected: !fit.inliers[i],
            })
            .collect(),
    }
}
