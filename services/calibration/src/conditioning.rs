//! Whether a point set can determine a rigid transform, from the singular values of its
//! centred cloud: `σ1 ≥ σ2 ≥ σ3` of the N×3 matrix of points minus their centroid.
//! `σk/√N` is the RMS distance of the points from the centroid along principal axis k, so
//! `σ1/√N` small means the points are too close together (a millimetre of point error becomes
//! a large angle), `σ2/σ1` small means they lie on a line (the rotation about it is free).
//! A planar set (σ3 = 0) is fine: three non-collinear points fix a rigid transform.

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::CalibrationError;

/// The thresholds a point set must meet (the configuration's `[calibration.base]`,
/// `[calibration.plan]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSetLimits {
    /// Fewest point pairs.
    pub min_points: usize,
    /// Smallest RMS spread about the centroid along the principal axis (`σ1/√N`), mm.
    pub min_spread_mm: f64,
    /// Smallest `σ2/σ1`: below it the set counts as collinear.
    pub min_ratio: f64,
}

impl Default for PointSetLimits {
    fn default() -> Self {
        Self {
            min_points: 3,
            min_spread_mm: 10.0,
            min_ratio: 0.1,
        }
    }
}

/// The spread of a point cloud about its centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// The centroid.
    pub centroid: Point3<f64>,
    /// RMS distance from the centroid along each principal axis, largest first, mm
    /// (`σk/√N`).
    pub rms_mm: [f64; 3],
    /// The principal axes (unit vectors), in the order of `rms_mm`.
    pub axes: [Vector3<f64>; 3],
}

impl Spread {
    /// The spread of `points` (at least one, all finite).
    pub fn of(points: &[Point3<f64>]) -> Spread {
        let n = points.len().max(1) as f64;
        let centroid = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
        // The scatter matrix Σ (p−c)(p−c)ᵀ is symmetric: its eigenvalues are σk².
        let mut scatter = Matrix3::zeros();
        for p in points {
            let d = p - centroid;
            scatter += d * d.transpose();
        }
        let eig = scatter.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let rms_mm = order.map(|k| (eig.eigenvalues[k].max(0.0) / n).sqrt());
        let axes = order.map(|k| eig.eigenvectors.column(k).into_owned());
        Spread {
            centroid,
            rms_mm,
            axes,
        }
    }

    /// `σ2/σ1` (0 for a single point).
    pub fn ratio(&self) -> f64 {
        if self.rms_mm[0] > 0.0 {
            self.rms_mm[1] / self.rms_mm[0]
        } else {
            0.0
        }
    }
}

/// Refuses `points` unless they meet `limits`: enough, finite, spread, not collinear.
pub fn check(points: &[Point3<f64>], limits: &PointSetLimits) -> Result<Spread, CalibrationError> {
    if let Some(index) = points
        .iter()
        .position(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        return Err(CalibrationError::NotFinite { index });
    }
    let min = limits.min_points.max(3);
    if points.len() < min {
        return Err(CalibrationError::TooFewPoints {
            found: points.len(),
            min,
        });
    }
    let spread = Spread::of(points);
    if spread.rms_mm[0] < limits.min_spread_mm {
        return Err(CalibrationError::TooClose {
            spread_mm: spread.rms_mm[0],
            min_mm: limits.min_spread_mm,
        });
    }
    let ratio = spread.ratio();
    if ratio < limits.min_ratio {
        return Err(CalibrationError::Collinear {
            across_mm: spread.rms_mm[1],
            ratio,
            min_ratio: limits.min_ratio,
        });
    }
    Ok(spread)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    #[test]
    fn a_square_has_equal_spread_in_its_plane_and_none_across() {
        let s = Spread::of(&[
            p(0., 0., 0.),
            p(20., 0., 0.),
            p(20., 20., 0.),
            p(0., 20., 0.),
        ]);
        approx::assert_abs_diff_eq!(s.rms_mm[0], 10.0, epsilon = 1e-9);
        approx::assert_abs_diff_eq!(s.rms_mm[1], 10.0, epsilon = 1e-9);
        approx::assert_abs_diff_eq!(s.rms_mm[2], 0.0, epsilon = 1e-9);
        approx::assert_abs_diff_eq!(s.axes[2].z.abs(), 1.0, epsilon = 1e-9);
    }

    #[test]
    fn each_poor_set_is_refused_for_its_own_reason() {
        let limits = PointSetLimits::default();
        let line: Vec<_> = (0..6).map(|i| p(10.0 * i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            check(&line, &limits),
            Err(CalibrationError::Collinear { .. })
        ));
        let tight = [p(0., 0., 0.), p(1., 0., 0.), p(0., 1., 0.), p(1., 1., 1.)];
        assert!(matches!(
            check(&tight, &limits),
            Err(CalibrationError::TooClose { .. })
        ));
        assert_eq!(
            check(&tight[..2], &limits),
            Err(CalibrationError::TooFewPoints { found: 2, min: 3 })
        );
        let nan = [p(0., 0., 0.), p(f64::NAN, 0., 0.), p(0., 1., 0.)];
        assert_eq!(
            check(&nan, &limits),
            Err(CalibrationError::NotFinite { index: 1 })
        );
    }
}
