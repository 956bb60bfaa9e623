//! Property tests: the fits recover known random transforms from noisy points within bounds,
//! and poorly conditioned sets are refused for the right reason.

use dynreg_calibration::pivot::{self, PivotLimits};
use dynreg_calibration::rigid::{self, RejectionLimits};
use dynreg_calibration::{CalibrationError, PointSetLimits, tre};
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

/// A small deterministic Gaussian source (Box-Muller over SplitMix64): the noise is part of
/// the generated case, so a failure shrinks and replays.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    fn vec(&mut self, sd: f64) -> Vector3<f64> {
        Vector3::new(self.gauss(), self.gauss(), self.gauss()) * sd
    }
}

fn transform() -> impl Strategy<Value = Pose> {
    (
        prop::array::uniform3(-1500.0..1500.0f64),
        prop::array::uniform3(-179.0..179.0f64),
    )
        .prop_map(|(t, r)| from_translation_xyz_fixed_deg(t, r))
}

/// N points spread over a box the size of the robot's calibration pattern (±150 mm).
fn cloud(n: usize, noise: &mut Noise) -> Vec<Point3<f64>> {
    (0..n)
        .map(|_| {
            Point3::new(
                700.0 + 300.0 * (noise.uniform() - 0.5),
                300.0 * (noise.uniform() - 0.5),
                500.0 + 300.0 * (noise.uniform() - 0.5),
            )
        })
        .collect()
}

fn base_limits() -> PointSetLimits {
    PointSetLimits {
        min_points: 6,
        min_spread_mm: 30.0,
        min_ratio: 0.2,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// The base-to-base target: 8-12 points, 0.05 mm noise (per axis) on the digitizer's
    /// side, the robot's tip exact → within 0.1 mm and 0.05°. The translation error is
    /// measured where it matters, at the centre of the pattern (where the jaw is; `T_D0_M0`'s
    /// own origin is a metre away, where 0.05° alone is 0.9 mm), and at its points within
    /// 0.15 mm.
    #[test]
    fn a_rigid_fit_recovers_the_transform_within_bounds(
        truth in transform(), n in 8usize..=12, seed in any::<u64>()
    ) {
        let mut noise = Noise(seed);
        let from = cloud(n, &mut noise);
        let to: Vec<_> = from.iter().map(|p| truth * p).collect();
        let from: Vec<_> = from.iter().map(|p| p + noise.vec(0.05)).collect();
        let f = rigid::fit(&from, &to, &base_limits(), &RejectionLimits::default()).unwrap();
        let angle = f.transform.rotation.angle_to(&truth.rotation).to_degrees();
        let worst = from
            .iter()
            .map(|p| (f.transform * p - truth * p).norm())
            .fold(0.0, f64::max);
        let c = f.spread.centroid;
        let at_centre = (f.transform * c - truth * c).norm();
        prop_assert!(angle < 0.05, "rotation off by {angle}°");
        prop_assert!(at_centre < 0.1, "off by {at_centre} mm at the pattern's centre");
        prop_assert!(worst < 0.15, "a point of the pattern off by {worst} mm");
        prop_assert!(f.rms_mm < 0.2, "rms {}", f.rms_mm);
    }

    /// One point taken at the wrong place (2-20 mm off) among 10-12 is rejected and the fit
    /// stays close to the truth (0.075°: one point fewer; the 0.05° target is for clean sets).
    #[test]
    fn a_misplaced_point_is_rejected(
        truth in transform(), n in 10usize..=12, seed in any::<u64>(),
        bad in 0usize..10, off in 2.0..20.0f64
    ) {
        let mut noise = Noise(seed);
        let from = cloud(n, &mut noise);
        let mut to: Vec<_> = from.iter().map(|p| truth * p + noise.vec(0.05)).collect();
        let dir = noise.vec(1.0).normalize();
        to[bad] += dir * off;
        let f = rigid::fit(&from, &to, &base_limits(), &RejectionLimits::default()).unwrap();
        prop_assert!(!f.inliers[bad], "the misplaced point was kept: {:?}", f.residuals_mm);
        prop_assert_eq!(f.kept(), n - 1, "a good point was dropped too");
        let angle = f.transform.rotation.angle_to(&truth.rotation).to_degrees();
        prop_assert!(angle < 0.075, "rotation off by {angle}°");
    }

    /// Collinear and clustered sets are refused whatever their place and noise.
    #[test]
    fn poorly_conditioned_sets_are_refused(
        truth in transform(), n in 6usize..=12, seed in any::<u64>()
    ) {
        let mut noise = Noise(seed);
        let dir = noise.vec(1.0).normalize();
        let line: Vec<_> = (0..n)
            .map(|i| Point3::new(600.0, 0.0, 400.0) + dir * (30.0 * i as f64) + noise.vec(0.5))
            .collect();
        let to: Vec<_> = line.iter().map(|p| truth * p).collect();
        let e = rigid::fit(&line, &to, &base_limits(), &RejectionLimits::default()).unwrap_err();
        prop_assert!(matches!(e, CalibrationError::Collinear { .. }), "{e}");
        let cluster: Vec<_> = (0..n).map(|_| Point3::new(600.0, 0.0, 400.0) + noise.vec(5.0)).collect();
        let to: Vec<_> = cluster.iter().map(|p| truth * p).collect();
        let e = rigid::fit(&cluster, &to, &base_limits(), &RejectionLimits::default()).unwrap_err();
        prop_assert!(matches!(e, CalibrationError::TooClose { .. }), "{e}");
        let e = rigid::fit(&line[..5], &to[..5], &base_limits(), &RejectionLimits::default())
            .unwrap_err();
        prop_assert_eq!(e, CalibrationError::TooFewPoints { found: 5, min: 6 });
    }

    /// Pivoting ±20-40° about two axes with 0.05 mm noise on the positions: the tip within
    /// 0.1 mm.
    #[test]
    fn a_pivot_recovers_the_tip(
        tip in prop::array::uniform3(-150.0..150.0f64),
        pivot in prop::array::uniform3(-500.0..500.0f64),
        tilt in 20.0..40.0f64, seed in any::<u64>()
    ) {
        let mut noise = Noise(seed);
        let tip = Vector3::from(tip);
        let pivot = Point3::from(pivot);
        let poses: Vec<Pose> = (0..60)
            .map(|_| {
                let r = [
                    tilt * (2.0 * noise.uniform() - 1.0),
                    tilt * (2.0 * noise.uniform() - 1.0),
                    180.0 * (2.0 * noise.uniform() - 1.0),
                ];
                let rot = from_translation_xyz_fixed_deg([0.0; 3], r).rotation;
                // R·tip + t = pivot.
                let t = pivot.coords - rot * tip + noise.vec(0.05);
                Pose::from_parts(t.into(), rot)
            })
            .collect();
        let f = pivot::fit(&poses, &PivotLimits::default(), &RejectionLimits::default()).unwrap();
        prop_assert!((f.tip_mm - tip).norm() < 0.1, "tip off by {}", (f.tip_mm - tip).norm());
        prop_assert!((f.pivot_mm - pivot).norm() < 0.1);
    }

    /// Turning about one axis only leaves the tip free along it: refused.
    #[test]
    fn a_pivot_about_one_axis_is_refused(
        tip in prop::array::uniform3(-150.0..150.0f64), seed in any::<u64>()
    ) {
        let mut noise = Noise(seed);
        let tip = Vector3::from(tip);
        let poses: Vec<Pose> = (0..40)
            .map(|_| {
                let rot = from_translation_xyz_fixed_deg([0.0; 3], [60.0 * (noise.uniform() - 0.5), 0.0, 0.0]).rotation;
                Pose::from_parts((-(rot * tip)).into(), rot)
            })
            .collect();
        let e = pivot::fit(&poses, &PivotLimits::default(), &RejectionLimits::default()).unwrap_err();
        prop_assert!(matches!(e, CalibrationError::TooLittleRotation { .. }), "{e}");
    }
}

/// Fitzpatrick's estimate against the truth: the RMS TRE over many registrations of a splint's
/// four fiducials with 0.25 mm FLE, at an implant 25 mm from their centroid, and the RMS FRE,
/// within 20 % of what the formulas predict.
#[test]
fn fitzpatricks_tre_matches_monte_carlo_within_20_percent() {
    let fiducials = [
        Point3::new(-25.0, 0.0, 0.0),
        Point3::new(25.0, 0.0, 0.0),
        Point3::new(0.0, 30.0, 5.0),
        Point3::new(0.0, -10.0, 15.0),
    ];
    let implant = Point3::new(10.0, 20.0, -15.0);
    let truth = from_translation_xyz_fixed_deg([100.0, 50.0, -20.0], [10.0, -5.0, 60.0]);
    let fle = 0.25;
    let limits = PointSetLimits {
        min_points: 3,
        min_spread_mm: 5.0,
        min_ratio: 0.1,
    };
    let no_rejection = RejectionLimits {
        sigma: 0.0,
        ..RejectionLimits::default()
    };
    let mut noise = Noise(7);
    let (mut tre2, mut fre2, trials) = (0.0, 0.0, 4000);
    for _ in 0..trials {
        // Isotropic FLE of `fle` RMS per point: each axis fle/√3.
        let to: Vec<_> = fiducials
            .iter()
            .map(|p| truth * p + noise.vec(fle / 3f64.sqrt()))
            .collect();
        let f = rigid::fit(&fiducials, &to, &limits, &no_rejection).unwrap();
        tre2 += (f.transform * implant - truth * implant).norm_squared();
        fre2 += f.rms_mm.powi(2);
    }
    let tre_mc = (tre2 / trials as f64).sqrt();
    let fre_mc = (fre2 / trials as f64).sqrt();
    let spread = dynreg_calibration::Spread::of(&fiducials);
    let tre_predicted = tre::tre(&spread, 4, fle, &implant);
    let fre_predicted = tre::expected_fre(fle, 4);
    assert!(
        (tre_mc / tre_predicted - 1.0).abs() < 0.2,
        "TRE: Monte Carlo {tre_mc:.4} mm, Fitzpatrick {tre_predicted:.4} mm"
    );
    assert!(
        (fre_mc / fre_predicted - 1.0).abs() < 0.2,
        "FRE: Monte Carlo {fre_mc:.4} mm, predicted {fre_predicted:.4} mm"
    );
    // And the FLE read back from the FRE gives the same TRE.
    let fle_est = tre::fle_from_fre(fre_mc, 4).unwrap();
    let tre_from_fre = tre::tre(&spread, 4, fle_est, &implant);
    assert!((tre_mc / tre_from_fre - 1.0).abs() < 0.2);
}

/// Two poses read while the tip slipped out of the divot (5 mm) among 60 are rejected
/// (PLUS's mean + 3σ rule: with many poses it sees them) and the tip stays within 0.1 mm.
#[test]
fn a_pivot_rejects_poses_where_the_tip_slipped() {
    let mut noise = Noise(11);
    let tip = Vector3::new(10.1, -0.2, -133.9);
    let pivot = Point3::new(250.0, 0.0, 100.0);
    let mut poses: Vec<Pose> = (0..60)
        .map(|_| {
            let r = [
                30.0 * (2.0 * noise.uniform() - 1.0),
                30.0 * (2.0 * noise.uniform() - 1.0),
                90.0 * (2.0 * noise.uniform() - 1.0),
            ];
            let rot = from_translation_xyz_fixed_deg([0.0; 3], r).rotation;
            Pose::from_parts((pivot.coords - rot * tip + noise.vec(0.05)).into(), rot)
        })
        .collect();
    poses[7].translation.vector.x += 5.0;
    poses[31].translation.vector.z -= 5.0;
    let f = pivot::fit(&poses, &PivotLimits::default(), &RejectionLimits::default()).unwrap();
    assert!(!f.inliers[7] && !f.inliers[31], "{:?}", f.residuals_mm);
    assert!(f.kept() >= 56, "kept {}", f.kept());
    assert!((f.tip_mm - tip).norm() < 0.1, "{}", (f.tip_mm - tip).norm());
    assert!(f.rms_mm < 0.15);
    // Too few poses, and a pose with NaN, are refused by name.
    let e = pivot::fit(
        &poses[..10],
        &PivotLimits::default(),
        &RejectionLimits::default(),
    );
    assert_eq!(
        e.unwrap_err(),
        CalibrationError::TooFewPoints { found: 10, min: 20 }
    );
    poses[3].translation.vector.y = f64::NAN;
    let e = pivot::fit(&poses, &PivotLimits::default(), &RejectionLimits::default());
    assert_eq!(e.unwrap_err(), CalibrationError::NotFinite { index: 3 });
}
