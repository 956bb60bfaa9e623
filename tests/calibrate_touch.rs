//! `dynreg calibrate pivot --tool stylus` and `dynreg calibrate plan` end to end: the real
//! acquisition process in its simulated touch modes (`--pivot-about`, `--touch-plan`) and
//! the real commands reading it live. The pivot must recover the TRUE stylus tip (a few
//! tenths of a mm off the table's), the plan registration the TRUE placement of the implant
//! on the stylus, and report an FRE that matches the one its true localisation errors imply.

#![allow(non_snake_case)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use dynreg_calibration::pointer::Pointer;
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, rotation_distance_rad};
use dynreg_messages::ProcessKind;
use dynreg_system_tests::{Set, bin};
use nalgebra::{Point3, Vector3};

/// The configured table as a pointer without a calibrated tip (the repository's config).
fn pointer(config: &dynreg_config::CellConfig) -> Pointer {
    let encoded: Vec<bool> = config.counts_per_rev().iter().map(|&c| c > 0).collect();
    Pointer::new(&config.digitizer_chain(), &encoded, None).expect("pointer")
}

/// `dynreg calibrate ARGS` against the set, its output in `<dir>/calibrate.log`.
fn calibrate(set: &Set, args: &[&str]) -> Child {
    let log = std::fs::File::create(set.log_path("calibrate")).unwrap();
    Command::new(bin("dynreg"))
        .arg("calibrate")
        .args(args)
        .arg("--config")
        .arg(&set.config)
        .args(["--instance", &set.instance])
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .expect("dynreg calibrate")
}

fn wait(set: &mut Set, child: &mut Child, limit: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            set.stop_all();
            panic!(
                "calibrate did not finish in {limit:?}:\n{}\nacquisition:\n{}",
                set.log("calibrate"),
                set.log("acquisition")
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn csv(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(",")
}

#[test]
fn calibrate_pivot_stylus_recovers_the_true_tip_live() {
    let mut set = Set::new("calpivot", |t| t);
    let config = dynreg_config::CellConfig::load(&set.config).expect("config");
    let p = pointer(&config);
    let home = config.digitizer_home_rad();
    let m5 = p.last_encoder_pose(&home).unwrap();
    let table_tip = (m5.inverse() * p.tip_frame(&home).unwrap())
        .translation
        .vector;
    // The true stylus is a few tenths of a mm off the table's tip.
    let true_tip = table_tip + Vector3::new(0.3, -0.2, 0.25);
    let divot = m5 * Point3::from(true_tip);
    set.start_kind(
        ProcessKind::Acquisition,
        &[
            "--source",
            "sim",
            "--pivot-about",
            &csv(&[divot.x, divot.y, divot.z]),
            "--true-stylus-tip",
            &csv(&[true_tip.x, true_tip.y, true_tip.z]),
        ],
    );
    set.wait_until_up(&[ProcessKind::Acquisition], Duration::from_secs(20));
    set.wait_for_samples(ProcessKind::Acquisition, 100, Duration::from_secs(20));

    let out = set.path("stylus.toml");
    let out_s = out.display().to_string();
    // 12 s: both wrist sinusoids (6 s, 8.5 s) cover their range.
    let mut child = calibrate(
        &set,
        &[
            "pivot",
            "--tool",
            "stylus",
            "--seconds",
            "12",
            "--out",
            &out_s,
        ],
    );
    let status = wait(&mut set, &mut child, Duration::from_secs(60));
    set.stop_all();
    let printed = set.log("calibrate");
    println!("{printed}");
    assert!(status.success(), "calibrate pivot failed ({status})");

    let file = dynreg_calibration::file::load(&out).expect("the calibration file");
    assert_eq!(file.kind, dynreg_calibration::file::Kind::Pivot);
    let fitted = Vector3::from(file.transform.translation_mm);
    let error_mm = (fitted - true_tip).norm();
    let table_error_mm = (table_tip - true_tip).norm();
    println!(
        "calibrate pivot (stylus), 0.05 mm noise per sample, {} poses: tip {error_mm:.4} mm from the truth (the table's is {table_error_mm:.3} mm off), RMS {:.4} mm",
        file.poses.len(),
        file.quality.rms_mm
    );
    assert!(
        error_mm <= 0.1,
        "the fitted tip is {error_mm:.4} mm from the true one"
    );
    // The fit found the truth, not the table it started from.
    assert!(error_mm < table_error_mm / 2.0);
}

/// The splint's fiducials in its CT frame, mm (spread over ±15 mm, not coplanar).
const FIDUCIALS_CT: [[f64; 3]; 8] = [
    [15.0, 0.0, 0.0],
    [-15.0, 1.0, 0.0],
    [0.0, 15.0, -3.0],
    [10.0, -10.0, 4.0],
    [-10.0, -10.0, -4.0],
    [0.0, 5.0, 8.0],
    [8.0, 9.0, 2.0],
    [-7.0, 8.0, -6.0],
];

#[test]
fn calibrate_plan_recovers_the_true_placement_live() {
    let mut set = Set::new("calplan", |t| t);
    let config = dynreg_config::CellConfig::load(&set.config).expect("config");
    let p = pointer(&config);
    let home = config.digitizer_home_rad();
    let clamp = p.tip_frame(&home).unwrap(); // touch mode clamps the stylus at home
    // The CT frame near the home tip, turned, as the truth the simulation touches by.
    let c = clamp.translation.vector + Vector3::new(-5.0, 8.0, 3.0);
    let ct_rot = [5.0, -3.0, 40.0];
    let T_M0_CT = from_translation_xyz_fixed_deg([c.x, c.y, c.z], ct_rot);
    let implant_t = [4.0, 8.0, -12.0];
    let implant_r = [175.0, 2.0, 0.0];
    let T_CT_implant = from_translation_xyz_fixed_deg(implant_t, implant_r);
    let truth: Pose = clamp.inverse() * T_M0_CT * T_CT_implant;
    let mut plan = format!(
        "[implant]\ntranslation_mm = [{}]\nxyz_fixed_deg = [{}]\n",
        csv(&implant_t),
        csv(&implant_r)
    );
    for (i, f) in FIDUCIALS_CT.iter().enumerate() {
        plan += &format!(
            "\n[[fiducials]]\nname = \"F{}\"\nposition_mm = [{}]\n",
            i + 1,
            csv(f)
        );
    }
    let plan_path = set.path("plan.toml");
    std::fs::write(&plan_path, plan).unwrap();
    let plan_s = plan_path.display().to_string();
    let out = set.path("plan-placement.toml");
    let out_s = out.display().to_string();

    // The command listens first (it creates the topics if need be); the simulated operator
    // starts touching 2 s after acquisition starts, so no press is missed.
    let mut child = calibrate(
        &set,
        &[
            "plan",
            "--plan",
            &plan_s,
            "--timeout-s",
            "50",
            "--out",
            &out_s,
        ],
    );
    let listening = Instant::now();
    loop {
        let log = set.log("calibrate");
        if log.contains("touch F1") {
            break;
        }
        if let Some(s) = child.try_wait().unwrap() {
            panic!("calibrate plan ended before listening ({s}):\n{log}");
        }
        assert!(
            listening.elapsed() < Duration::from_secs(10),
            "calibrate plan never asked for F1:\n{log}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let origin = T_M0_CT.translation.vector;
    let r = T_M0_CT.rotation.to_rotation_matrix();
    let angles = dynreg_kinematics::angles::xyz_fixed_from_rotation(&r);
    let true_arg = csv(&[
        origin.x,
        origin.y,
        origin.z,
        angles[0].to_degrees(),
        angles[1].to_degrees(),
        angles[2].to_degrees(),
    ]);
    set.start_kind(
        ProcessKind::Acquisition,
        &[
            "--source",
            "sim",
            "--touch-plan",
            &plan_s,
            "--true-T-M0-CT",
            &true_arg,
        ],
    );
    let status = wait(&mut set, &mut child, Duration::from_secs(60));
    set.stop_all();
    let printed = set.log("calibrate");
    println!("{printed}");
    assert!(status.success(), "calibrate plan failed ({status})");
    // Every fiducial was asked for and touched in order.
    let mut prompts = BufReader::new(printed.as_bytes())
        .lines()
        .map_while(Result::ok);
    assert!(prompts.any(|l| l.contains("touched F8; now clamp")));

    let file = dynreg_calibration::file::load(&out).expect("the calibration file");
    assert_eq!(file.kind, dynreg_calibration::file::Kind::Plan);
    assert_eq!(file.points.len(), FIDUCIALS_CT.len());
    let fitted = file.transform.pose();
    let at_implant_mm = (fitted.translation.vector - truth.translation.vector).norm();
    let angle_deg = rotation_distance_rad(&fitted, &truth).to_degrees();
    // Registration places the implant with the clamped stylus's reading (home quantised to
    // counts), which cancels in T_M0_implant at that pose: what is left is the fit's TRE.
    let read: Vec<f64> = home
        .iter()
        .zip(config.counts_per_rev())
        .map(|(&q, &cpr)| {
            if cpr == 0 {
                q
            } else {
                let per = std::f64::consts::TAU / f64::from(cpr);
                (q / per).round() * per
            }
        })
        .collect();
    let clamp_read = p.tip_frame(&read).unwrap();
    let implant_M0 = (T_M0_CT * T_CT_implant).translation.vector;
    let placed_mm = ((clamp_read * fitted).translation.vector - implant_M0).norm();
    // The clamp reading's own quantisation at the implant (in T_M6_implant, not in use).
    let clamp_q_mm = ((clamp_read * truth).translation.vector - implant_M0).norm();
    // The true localisation errors: the touched points against the fiducials' true M0.
    let n = file.points.len();
    let fle_true = (file
        .points
        .iter()
        .zip(&FIDUCIALS_CT)
        .map(|(pt, f)| (Point3::from(pt.to_mm) - T_M0_CT * Point3::from(*f)).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let worst_mm = file
        .points
        .iter()
        .zip(&FIDUCIALS_CT)
        .map(|(pt, f)| (Point3::from(pt.to_mm) - T_M0_CT * Point3::from(*f)).norm())
        .fold(0.0, f64::max);
    // A touch is off by its noise and the counts only (a late period that skipped the
    // move's end once left one 2 mm short).
    assert!(worst_mm < 0.5, "a touch {worst_mm:.3} mm from its fiducial");
    let fre = file.quality.rms_mm;
    let fre_expected = dynreg_calibration::tre::expected_fre(fle_true, n);
    let tre = file.quality.tre_mm.expect("a TRE estimate");
    let fle = file.quality.fle_mm.expect("an FLE estimate");
    // Fitzpatrick's TRE is proportional to FLE for one geometry: with the true FLE ...
    let tre_truth = tre * fle_true / fle;
    println!(
        "calibrate plan, {n} fiducials, 0.05 mm noise: the implant placed {placed_mm:.4} mm from the truth at the clamp reading; T_M6_implant {at_implant_mm:.4} mm and {angle_deg:.4}° from the true one (the clamp reading's quantisation {clamp_q_mm:.4} mm); FRE {fre:.4} mm (expected {fre_expected:.4} from the true FLE {fle_true:.4} mm), TRE {tre:.4} mm (with the true FLE {tre_truth:.4} mm)"
    );
    assert!(
        (fre / fre_expected - 1.0).abs() <= 0.2,
        "FRE {fre:.4} mm, the true errors give {fre_expected:.4}"
    );
    assert!(
        (tre / tre_truth - 1.0).abs() <= 0.2,
        "TRE {tre:.4} mm, the true FLE gives {tre_truth:.4}"
    );
    // About twice the TRE the true FLE gives (a 3-D error's RMS): 0.2 mm.
    assert!(
        placed_mm <= 0.2,
        "the implant is placed {placed_mm:.4} mm off"
    );
    // T_M6_implant itself differs from the truth by no more than that and the clamp
    // reading's quantisation.
    assert!(
        at_implant_mm <= placed_mm + clamp_q_mm + 1e-3,
        "T_M6_implant {at_implant_mm:.4} mm off"
    );
}
