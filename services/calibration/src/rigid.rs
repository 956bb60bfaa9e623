//! The least-squares rigid fit of paired points: Umeyama's method (S. Umeyama, "Least-squares
//! estimation of transformation parameters between two point patterns", IEEE PAMI 13(4),
//! 1991), without scale.
//!
//! Why Umeyama rather than Horn's quaternion method: both give the same least-squares optimum;
//! Umeyama's SVD of the 3×3 cross-covariance states the reflection case explicitly (the sign
//! correction `S = diag(1, 1, det U · det V)`), which matters for the planar and nearly planar
//! sets a splint's fiducials make, where an unguarded SVD (Arun et al.) can return a
//! reflection. nalgebra's SVD is well kept; Horn would need a 4×4 eigen-decomposition of its
//! own N matrix for nothing gained.
//!
//! Outliers are rejected at 3σ, as PLUS's calibrations do, judged on deleted residuals (see
//! [`fit`]): bounded in rounds, never below the minimum count, and never a point closer than
//! `min_outlier_mm`, so plain noise is not peeled away.

use dynreg_kinematics::Pose;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::CalibrationError;
use crate::conditioning::{self, PointSetLimits, Spread};

/// How outliers are rejected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RejectionLimits {
    /// A point (pose) whose residual exceeds `sigma` standard deviations is dropped (PLUS
    /// uses 3; for point fits against the others' RMS, for pivots above the mean); 0 turns
    /// rejection off.
    pub sigma: f64,
    /// A residual at or below this is never an outlier, mm: with 6-12 points a 3σ test alone
    /// drops a good point in a few sets out of a hundred, and a point this close moves the
    /// fit by at most about this over N.
    pub min_outlier_mm: f64,
    /// Most rounds of fit-and-drop.
    pub max_rounds: usize,
    /// The RMS residual of the points kept must not exceed this, mm.
    pub max_rms_mm: f64,
}

impl Default for RejectionLimits {
    fn default() -> Self {
        Self {
            sigma: 3.0,
            min_outlier_mm: 0.5,
            max_rounds: 5,
            max_rms_mm: 1.0,
        }
    }
}

/// A rigid fit `T_to_from` with its residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidFit {
    /// The transform mapping `from` coordinates to `to` coordinates (`T_to_from`).
    pub transform: Pose,
    /// Per point: `|T · from_i − to_i|`, mm, against the final fit (rejected points too).
    pub residuals_mm: Vec<f64>,
    /// Per point: kept (true) or rejected as an outlier.
    pub inliers: Vec<bool>,
    /// RMS of the kept points' residuals: the fiducial registration error (FRE), mm.
    pub rms_mm: f64,
    /// The spread of the kept `from` points (conditioning, TRE estimates).
    pub spread: Spread,
    /// Rounds of fit-and-drop that were run.
    pub rounds: usize,
}

impl RigidFit {
    /// How many points were kept.
    pub fn kept(&self) -> usize {
        self.inliers.iter().filter(|&&k| k).count()
    }
}

/// The least-squares rigid transform taking `from` onto `to` (Umeyama, no scale, no checks
/// beyond pairing: see [`fit`] for the checked version). At least one pair.
pub fn umeyama(from: &[Point3<f64>], to: &[Point3<f64>]) -> Result<Pose, CalibrationError> {
    if from.len() != to.len() {
        return Err(CalibrationError::Unpaired {
            left: from.len(),
            right: to.len(),
        });
    }
    if from.is_empty() {
        return Err(CalibrationError::TooFewPoints { found: 0, min: 3 });
    }
    let n = from.len() as f64;
    let mu_x = from.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let mu_y = to.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let mut sigma = Matrix3::zeros();
    for (x, y) in from.iter().zip(to) {
        sigma += (y.coords - mu_y) * (x.coords - mu_x).transpose();
    }
    sigma /= n;
    let svd = sigma.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(CalibrationError::Numerical("SVD without singular vectors"));
    };
    // Umeyama's S: flip the weakest axis when U·Vᵀ would be a reflection. nalgebra sorts
    // the singular values in decreasing order, so the weakest is the last.
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let rotation = Rotation3::from_matrix_unchecked(r);
    let t = mu_y - r * mu_x;
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// Residual of each pair against `transform`, mm.
pub fn residuals(transform: &Pose, from: &[Point3<f64>], to: &[Point3<f64>]) -> Vec<f64> {
    from.iter()
        .zip(to)
        .map(|(x, y)| (transform * x - y).norm())
        .collect()
}

/// RMS of the selected residuals (0 when none is selected).
pub fn rms(residuals: &[f64], keep: &[bool]) -> f64 {
    let (sum, n) = residuals
        .iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .fold((0.0, 0usize), |(s, n), (r, _)| (s + r * r, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// One round of PLUS-style rejection: the kept points whose residual exceeds
/// `max(mean + sigma·sd, min_outlier_mm)` of the kept residuals are dropped. Returns the new
/// mask, or `None` when nothing would be dropped or fewer than `min_points` would remain.
pub fn reject_round(
    residuals: &[f64],
    keep: &[bool],
    limits: &RejectionLimits,
    min_points: usize,
) -> Option<Vec<bool>> {
    if limits.sigma <= 0.0 {
        return None;
    }
    let kept: Vec<f64> = residuals
        .iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(r, _)| *r)
        .collect();
    let n = kept.len() as f64;
    if kept.is_empty() {
        return None;
    }
    let mean = kept.iter().sum::<f64>() / n;
    let sd = (kept.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    // A hair above, so equal residuals (a symmetric set) are not split by rounding.
    let threshold = (mean + limits.sigma * sd).max(limits.min_outlier_mm) * (1.0 + 1e-9);
    let next: Vec<bool> = residuals
        .iter()
        .zip(keep)
        .map(|(r, k)| *k && *r <= threshold)
        .collect();
    let remaining = next.iter().filter(|&&k| k).count();
    if remaining == kept.len() || remaining < min_points {
        None
    } else {
        Some(next)
    }
}

/// The checked fit `T_to_from`: the point sets are judged by `limits` (before and after
/// rejection), outliers are rejected by `rejection`, and a fit whose RMS exceeds
/// `rejection.max_rms_mm` is refused.
///
/// Rejection, 3σ as PLUS does it but on deleted residuals: with 6-12 points a single
/// misplaced one can never lie 3 standard deviations above the mean of all residuals (the
/// largest z-score among N values is (N−1)/√N, 2.85 for N = 10), so each round takes the
/// point with the largest residual, fits the others without it and drops it when its residual
/// against that fit exceeds `sigma` times their RMS (and `min_outlier_mm`).
pub fn fit(
    from: &[Point3<f64>],
    to: &[Point3<f64>],
    limits: &PointSetLimits,
    rejection: &RejectionLimits,
) -> Result<RigidFit, CalibrationError> {
    if from.len() != to.len() {
        return Err(CalibrationError::Unpaired {
            left: from.len(),
            right: to.len(),
        });
    }
    conditioning::check(to, limits)?;
    conditioning::check(from, limits)?;
    let min_points = limits.min_points.max(3);
    let mut keep = vec![true; from.len()];
    let mut rounds = 0;
    let fit_kept = |keep: &[bool]| {
        let (f, t): (Vec<_>, Vec<_>) = from
            .iter()
            .zip(to)
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|((f, t), _)| (*f, *t))
            .unzip();
        umeyama(&f, &t)
    };
    let mut transform = fit_kept(&keep)?;
    let mut res = residuals(&transform, from, to);
    while rejection.sigma > 0.0 && rounds < rejection.max_rounds {
        let kept = keep.iter().filter(|&&k| k).count();
        if kept <= min_points {
            break;
        }
        let Some(worst) = (0..from.len())
            .filter(|&i| keep[i])
            .max_by(|&a, &b| res[a].total_cmp(&res[b]))
        else {
            break;
        };
        let mut without = keep.clone();
        without[worst] = false;
        let others = fit_kept(&without)?;
        let others_res = residuals(&others, from, to);
        let others_rms = rms(&others_res, &without);
        let deleted = others_res[worst];
        rounds += 1;
        if deleted > rejection.min_outlier_mm && deleted > rejection.sigma * others_rms {
            keep = without;
            transform = others;
            res = others_res;
        } else {
            break;
        }
    }
    let kept_from: Vec<_> = from
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| *p)
        .collect();
    let spread = conditioning::check(&kept_from, limits)?;
    let rms_mm = rms(&res, &keep);
    if rms_mm > rejection.max_rms_mm {
        return Err(CalibrationError::ResidualTooLarge {
            rms_mm,
            max_mm: rejection.max_rms_mm,
        });
    }
    Ok(RigidFit {
        transform,
        residuals_mm: res,
        inliers: keep,
        rms_mm,
        spread,
        rounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

    fn cube() -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for i in 0..8 {
            v.push(Point3::new(
                100.0 * (i & 1) as f64,
                100.0 * ((i >> 1) & 1) as f64,
                100.0 * ((i >> 2) & 1) as f64,
            ));
        }
        v
    }

    #[test]
    fn an_exact_transform_comes_back_exactly() {
        let t = from_translation_xyz_fixed_deg([1035.0, 45.0, 50.0], [3.0, -2.0, 178.0]);
        let from = cube();
        let to: Vec<_> = from.iter().map(|p| t * p).collect();
        let f = fit(
            &from,
            &to,
            &PointSetLimits::default(),
            &RejectionLimits::default(),
        )
        .unwrap();
        assert!((f.transform.translation.vector - t.translation.vector).norm() < 1e-9);
        assert!(f.transform.rotation.angle_to(&t.rotation) < 1e-12);
        assert!(f.rms_mm < 1e-9 && f.kept() == 8);
    }

    #[test]
    fn a_planar_set_gives_a_rotation_not_a_reflection() {
        let t = from_translation_xyz_fixed_deg([5.0, 6.0, 7.0], [10.0, 20.0, 30.0]);
        let from = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(30.0, 0.0, 0.0),
            Point3::new(0.0, 25.0, 0.0),
            Point3::new(30.0, 25.0, 0.0),
        ];
        let to: Vec<_> = from.iter().map(|p| t * p).collect();
        let r = umeyama(&from, &to).unwrap();
        assert!(r.rotation.to_rotation_matrix().matrix().determinant() > 0.0);
        assert!(r.rotation.angle_to(&t.rotation) < 1e-12);
    }

    #[test]
    fn a_gross_outlier_is_rejected_and_the_fit_is_kept_clean() {
        let t = from_translation_xyz_fixed_deg([100.0, -20.0, 300.0], [0.0, 0.0, 90.0]);
        let mut from = cube();
        from.extend([
            Point3::new(50.0, 50.0, 0.0),
            Point3::new(50.0, 0.0, 50.0),
            Point3::new(0.0, 50.0, 50.0),
            Point3::new(50.0, 50.0, 100.0),
        ]);
        let mut to: Vec<_> = from.iter().map(|p| t * p).collect();
        to[3].x += 5.0;
        let f = fit(
            &from,
            &to,
            &PointSetLimits::default(),
            &RejectionLimits::default(),
        )
        .unwrap();
        assert_eq!(f.inliers.iter().filter(|k| !**k).count(), 1);
        assert!(!f.inliers[3]);
        assert!(f.residuals_mm[3] > 4.9);
        assert!(f.rms_mm < 1e-9);
    }

    #[test]
    fn a_set_that_fits_no_rigid_transform_is_refused() {
        let from = cube();
        // Scaled by 1.1: no rigid transform fits, and no single point is the culprit.
        let to: Vec<_> = from.iter().map(|p| Point3::from(p.coords * 1.1)).collect();
        let e = fit(
            &from,
            &to,
            &PointSetLimits::default(),
            &RejectionLimits::default(),
        )
        .unwrap_err();
        assert!(
            matches!(e, CalibrationError::ResidualTooLarge { .. }),
            "{e}"
        );
    }
}
