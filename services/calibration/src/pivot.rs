//! Pivot calibration: a tool pivots about a fixed point (the stylus tip in a divot, the drill
//! tip in a cone) while its poses `T_base_tool_i = (R_i, t_i)` are read. The tip offset
//! `p_tip` (in the tool's frame) and the pivot point `p_pivot` (in the base) satisfy
//! `R_i · p_tip + t_i = p_pivot` for every pose: a linear system `[R_i  −I] · [p_tip; p_pivot]
//! = −t_i`, solved by least squares (SVD), with the same iterative 3σ rejection as PLUS
//! (fCal's pivot calibration).
//!
//! The tip is determined only as far as the tool turned: eliminating `p_pivot` leaves
//! `(R_i − R̄) · p_tip = −(t_i − t̄)`, whose smallest singular value over √N is the RMS
//! rotation (radians) about the weakest axis. Below `min_rotation_deg` the set is refused:
//! turning only about one axis leaves the tip free along that axis.

use dynreg_kinematics::Pose;
use nalgebra::{DMatrix, DVector, Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::CalibrationError;
use crate::rigid::{RejectionLimits, reject_round, rms};

/// What a pivoting set must meet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PivotLimits {
    /// Fewest poses.
    pub min_poses: usize,
    /// Smallest RMS rotation about the weakest axis, degrees.
    pub min_rotation_deg: f64,
}

impl Default for PivotLimits {
    fn default() -> Self {
        Self {
            min_poses: 20,
            min_rotation_deg: 10.0,
        }
    }
}

/// A pivot calibration's result.
#[derive(Debug, Clone, PartialEq)]
pub struct PivotFit {
    /// The tip in the tool's frame, mm.
    pub tip_mm: Vector3<f64>,
    /// The pivot point in the base frame, mm.
    pub pivot_mm: Point3<f64>,
    /// Per pose: `|R_i p_tip + t_i − p_pivot|`, mm (rejected poses too).
    pub residuals_mm: Vec<f64>,
    /// Per pose: kept or rejected.
    pub inliers: Vec<bool>,
    /// RMS of the kept residuals, mm.
    pub rms_mm: f64,
    /// RMS rotation about the weakest axis of the kept poses, degrees.
    pub rotation_spread_deg: f64,
    /// Rounds of fit-and-drop.
    pub rounds: usize,
}

impl PivotFit {
    /// How many poses were kept.
    pub fn kept(&self) -> usize {
        self.inliers.iter().filter(|&&k| k).count()
    }
}

/// RMS rotation about the weakest axis of `poses`, radians.
pub fn rotation_spread_rad(poses: &[&Pose]) -> f64 {
    if poses.is_empty() {
        return 0.0;
    }
    let n = poses.len();
    let mean: Matrix3<f64> = poses
        .iter()
        .map(|p| *p.rotation.to_rotation_matrix().matrix())
        .sum::<Matrix3<f64>>()
        / n as f64;
    let mut a = DMatrix::zeros(3 * n, 3);
    for (i, p) in poses.iter().enumerate() {
        let d = p.rotation.to_rotation_matrix().matrix() - mean;
        a.view_mut((3 * i, 0), (3, 3)).copy_from(&d);
    }
    let sv = a.singular_values();
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    min / (n as f64).sqrt()
}

fn solve(poses: &[&Pose]) -> Result<(Vector3<f64>, Point3<f64>), CalibrationError> {
    let n = poses.len();
    let mut a = DMatrix::zeros(3 * n, 6);
    let mut b = DVector::zeros(3 * n);
    for (i, p) in poses.iter().enumerate() {
        let r = p.rotation.to_rotation_matrix();
        a.view_mut((3 * i, 0), (3, 3)).copy_from(r.matrix());
        a.view_mut((3 * i, 3), (3, 3))
            .copy_from(&(-Matrix3::<f64>::identity()));
        b.rows_mut(3 * i, 3).copy_from(&(-p.translation.vector));
    }
    let x = a
        .svd(true, true)
        .solve(&b, 1e-12)
        .map_err(CalibrationError::Numerical)?;
    Ok((
        Vector3::new(x[0], x[1], x[2]),
        Point3::new(x[3], x[4], x[5]),
    ))
}

fn pivot_residuals(poses: &[Pose], tip: &Vector3<f64>, pivot: &Point3<f64>) -> Vec<f64> {
    poses
        .iter()
        .map(|p| (p * Point3::from(*tip) - pivot).norm())
        .collect()
}

/// Calibrates a tip from pivoting poses `T_base_tool_i`.
pub fn fit(
    poses: &[Pose],
    limits: &PivotLimits,
    rejection: &RejectionLimits,
) -> Result<PivotFit, CalibrationError> {
    for (index, p) in poses.iter().enumerate() {
        let finite = p.translation.vector.iter().all(|v| v.is_finite())
            && p.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(CalibrationError::NotFinite { index });
        }
    }
    let min = limits.min_poses.max(3);
    if poses.len() < min {
        return Err(CalibrationError::TooFewPoints {
            found: poses.len(),
            min,
        });
    }
    let check_rotation = |kept: &[&Pose]| {
        let spread_deg = rotation_spread_rad(kept).to_degrees();
        if spread_deg < limits.min_rotation_deg {
            Err(CalibrationError::TooLittleRotation {
                spread_deg,
                min_deg: limits.min_rotation_deg,
            })
        } else {
            Ok(spread_deg)
        }
    };
    let all: Vec<&Pose> = poses.iter().collect();
    check_rotation(&all)?;
    let mut keep = vec![true; poses.len()];
    let mut rounds = 0;
    let (tip, pivot, res) = loop {
        let kept: Vec<&Pose> = poses
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(p, _)| p)
            .collect();
        let (tip, pivot) = solve(&kept)?;
        let res = pivot_residuals(poses, &tip, &pivot);
        rounds += 1;
        if rounds > rejection.max_rounds.max(1) {
            break (tip, pivot, res);
        }
        match reject_round(&res, &keep, rejection, min) {
            Some(next) => keep = next,
            None => break (tip, pivot, res),
        }
    };
    let kept: Vec<&Pose> = poses
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| p)
        .collect();
    let rotation_spread_deg = check_rotation(&kept)?;
    let rms_mm = rms(&res, &keep);
    if rms_mm > rejection.max_rms_mm {
        return Err(CalibrationError::ResidualTooLarge {
            rms_mm,
            max_mm: rejection.max_rms_mm,
        });
    }
    Ok(PivotFit {
        tip_mm: tip,
        pivot_mm: pivot,
        residuals_mm: res,
        inliers: keep,
        rms_mm,
        rotation_spread_deg,
        rounds,
    })
}
