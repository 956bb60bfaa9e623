//! What the calibrations recover in simulation, measured over many noisy trials with fixed
//! seeds at the shipped cell's geometry (the README's table): the library's fits fed with
//! points and poses made from a known truth plus 0.05 mm (per axis) point noise. Not the end
//! to end run with the robot: `dynreg calibrate base` against the processes is not built yet
//! (docs/calibration.md). Run with `--nocapture` to see the figures.

use std::path::Path;

use dynreg_calibration::pivot;
use dynreg_calibration::plan::{self, Fiducial, PlanFile, PlanPose};
use dynreg_calibration::rigid;
use dynreg_config::CellConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use nalgebra::{Point3, Vector3};

/// SplitMix64 + Box-Muller: reproducible Gaussian noise.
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
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * self.uniform()).cos()
    }
    fn vec(&mut self, sd: f64) -> Vector3<f64> {
        Vector3::new(self.gauss(), self.gauss(), self.gauss()) * sd
    }
}

const NOISE_MM: f64 = 0.05;
const TRIALS: usize = 2000;

fn config() -> CellConfig {
    CellConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml"))
        .unwrap()
}

fn stats(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    (rms, v[v.len() * 95 / 100], v[v.len() - 1])
}

#[test]
#[allow(non_snake_case)]
fn base_calibration_at_the_shipped_pattern() {
    let c = config();
    let pattern: Vec<Point3<f64>> = c
        .calibration
        .base
        .pattern_mm
        .iter()
        .map(|p| Point3::from(*p))
        .collect();
    // The truth differs from the nominal [cell] value by 0.8 mm and 0.3°.
    let nominal = c.T_D0_M0();
    let truth = nominal * from_translation_xyz_fixed_deg([0.5, -0.4, 0.5], [0.1, -0.2, 0.2]);
    let mut noise = Noise(2026);
    let (mut dt, mut dr) = (Vec::new(), Vec::new());
    let centre = Point3::from(pattern.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 10.0);
    for _ in 0..TRIALS {
        // The robot's tool tip at each position (D0); the stylus reads it in M0 with noise.
        let m0: Vec<_> = pattern
            .iter()
            .map(|p| truth.inverse() * p + noise.vec(NOISE_MM))
            .collect();
        let f = rigid::fit(
            &m0,
            &pattern,
            &c.calibration.base.limits(),
            &c.calibration.base.rejection(),
        )
        .unwrap();
        // The error where the jaw is (the pattern's centre), and of the rotation.
        let m = truth.inverse() * centre;
        dt.push((f.transform * m - truth * m).norm());
        dr.push(f.transform.rotation.angle_to(&truth.rotation).to_degrees());
    }
    let (t_rms, t95, tmax) = stats(&mut dt);
    let (r_rms, r95, rmax) = stats(&mut dr);
    println!(
        "base, {} points, {NOISE_MM} mm noise, {TRIALS} trials: translation at the pattern's centre rms {t_rms:.4} / p95 {t95:.4} / max {tmax:.4} mm; rotation rms {r_rms:.4} / p95 {r95:.4} / max {rmax:.4}°",
        pattern.len()
    );
    assert!(t95 < 0.1 && r95 < 0.05, "the target: ≤ 0.1 mm and ≤ 0.05°");
}

#[test]
fn stylus_pivot_at_the_microscribes_tip() {
    let c = config();
    let mut noise = Noise(7);
    // The nominal stylus tip in the last encoder's frame (the table's row 6).
    let chain = c.digitizer_chain();
    let row = &chain.rows()[5];
    let (a, alpha, d) = (row.a_mm, row.alpha_rad, row.d_mm);
    let tip = Vector3::new(a, -alpha.sin() * d, alpha.cos() * d);
    let mut err = Vec::new();
    for _ in 0..TRIALS / 10 {
        // 200 poses pivoting ±25° about the divot, turning freely about the stylus.
        let poses: Vec<Pose> = (0..200)
            .map(|_| {
                let r = [
                    180.0 + 25.0 * (2.0 * noise.uniform() - 1.0),
                    25.0 * (2.0 * noise.uniform() - 1.0),
                    180.0 * (2.0 * noise.uniform() - 1.0),
                ];
                let rot = from_translation_xyz_fixed_deg([0.0; 3], r).rotation;
                let t = Vector3::new(250.0, 0.0, 100.0) - rot * tip + noise.vec(NOISE_MM);
                Pose::from_parts(t.into(), rot)
            })
            .collect();
        let f = pivot::fit(
            &poses,
            &c.calibration.pivot.limits(),
            &c.calibration.pivot.rejection(),
        )
        .unwrap();
        err.push((f.tip_mm - tip).norm());
    }
    let (rms, p95, max) = stats(&mut err);
    println!(
        "pivot, 200 poses ±25°, {NOISE_MM} mm noise, {} trials: tip rms {rms:.4} / p95 {p95:.4} / max {max:.4} mm",
        TRIALS / 10
    );
    assert!(p95 < 0.1);
}

#[test]
#[allow(non_snake_case)]
fn plan_registration_fre_and_tre_against_the_truth() {
    let c = config();
    let plan = PlanFile {
        implant: PlanPose {
            translation_mm: [6.0, 18.0, -14.0],
            xyz_fixed_deg: [180.0, 0.0, 0.0],
        },
        fiducials: [
            [-22.0, 0.0, 0.0],
            [22.0, 0.0, 0.0],
            [0.0, 28.0, 4.0],
            [0.0, -8.0, 12.0],
        ]
        .iter()
        .enumerate()
        .map(|(i, p)| Fiducial {
            name: format!("F{}", i + 1),
            position_mm: *p,
        })
        .collect(),
    };
    let T_M0_CT = from_translation_xyz_fixed_deg([-250.0, 30.0, 120.0], [5.0, -3.0, 40.0]);
    let T_M0_M6 = c.digitizer_chain().fk(&c.digitizer_home_rad()).unwrap();
    let truth = T_M0_M6.inverse() * T_M0_CT * plan.T_CT_implant();
    let mut noise = Noise(99);
    let (mut tre2, mut est2, mut fre2) = (0.0, 0.0, 0.0);
    for _ in 0..TRIALS {
        let touched: Vec<_> = plan
            .points()
            .iter()
            .map(|p| T_M0_CT * p + noise.vec(NOISE_MM))
            .collect();
        let r = plan::register(
            &plan,
            &touched,
            &T_M0_M6,
            &c.calibration.plan.limits(),
            &c.calibration.plan.rejection(),
        )
        .unwrap();
        let t = r.T_M6_implant.translation.vector - truth.translation.vector;
        tre2 += t.norm_squared();
        est2 += r.tre_mm.unwrap().powi(2);
        fre2 += r.fit.rms_mm.powi(2);
    }
    let n = TRIALS as f64;
    let (tre, est, fre) = ((tre2 / n).sqrt(), (est2 / n).sqrt(), (fre2 / n).sqrt());
    let fle = NOISE_MM * 3f64.sqrt();
    let fre_expected = fle * (1.0 - 2.0 / 4.0f64).sqrt();
    println!(
        "plan, 4 fiducials, {NOISE_MM} mm noise per axis (FLE {fle:.4} mm), {TRIALS} trials: FRE rms {fre:.4} mm (expected {fre_expected:.4}); TRE at the implant: true rms {tre:.4} mm, Fitzpatrick's estimate rms {est:.4} mm (ratio {:.3})",
        est / tre
    );
    assert!((fre / fre_expected - 1.0).abs() < 0.2);
    assert!((est / tre - 1.0).abs() < 0.2, "the target: within 20 %");
}
