//! Fitzpatrick's estimate of the target registration error (J. M. Fitzpatrick, J. B. West,
//! C. R. Maurer, "Predicting error in rigid-body point-based registration", IEEE TMI 17(5),
//! 1998): for N fiducials with isotropic localisation error FLE,
//!
//! `TRE²(r) ≈ FLE²/N · (1 + 1/3 · Σ_k d_k²/f_k²)`,
//!
//! where `d_k` is the target's distance from principal axis k of the fiducial configuration
//! and `f_k` the fiducials' RMS distance from that axis. The FLE is estimated from the fit's
//! FRE: `⟨FRE²⟩ = (1 − 2/N) · FLE²`. Both are expected (RMS) values over many registrations,
//! not the error of one.

use nalgebra::{Point3, Vector3};

use crate::conditioning::Spread;

/// The FLE an RMS FRE of `fre_mm` over `n` fiducials implies (`None` for n ≤ 2: the fit is
/// exact there and says nothing about the error).
pub fn fle_from_fre(fre_mm: f64, n: usize) -> Option<f64> {
    if n <= 2 {
        return None;
    }
    Some(fre_mm / (1.0 - 2.0 / n as f64).sqrt())
}

/// The expected RMS FRE for `n` fiducials with localisation error `fle_mm`.
pub fn expected_fre(fle_mm: f64, n: usize) -> f64 {
    fle_mm * (1.0 - 2.0 / n.max(2) as f64).sqrt()
}

/// The expected RMS TRE at `target` (in the fiducials' frame) for a configuration of
/// `spread` with `n` fiducials and localisation error `fle_mm`.
pub fn tre(spread: &Spread, n: usize, fle_mm: f64, target: &Point3<f64>) -> f64 {
    let r: Vector3<f64> = target - spread.centroid;
    let r2 = r.norm_squared();
    // f_k² = RMS squared distance from axis k = the spread along the two other axes.
    let s2 = spread.rms_mm.map(|s| s * s);
    let total: f64 = s2.iter().sum();
    let mut sum = 0.0;
    for (axis, s2k) in spread.axes.iter().zip(s2) {
        let along = r.dot(axis);
        let d2 = r2 - along * along;
        let f2 = total - s2k;
        if f2 > 0.0 {
            sum += d2 / f2;
        }
    }
    (fle_mm * fle_mm / n.max(1) as f64 * (1.0 + sum / 3.0)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_the_centroid_the_tre_is_fle_over_root_n() {
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(40.0, 0.0, 0.0),
            Point3::new(0.0, 40.0, 0.0),
            Point3::new(0.0, 0.0, 40.0),
        ];
        let s = Spread::of(&pts);
        let t = tre(&s, 4, 0.2, &s.centroid);
        approx::assert_abs_diff_eq!(t, 0.1, epsilon = 1e-12);
        // Farther away it grows.
        assert!(tre(&s, 4, 0.2, &Point3::new(200.0, 0.0, 0.0)) > 0.3);
        approx::assert_abs_diff_eq!(
            fle_from_fre(expected_fre(0.3, 6), 6).unwrap(),
            0.3,
            epsilon = 1e-12
        );
        assert_eq!(fle_from_fre(0.1, 2), None);
    }
}
