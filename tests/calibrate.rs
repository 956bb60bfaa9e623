//! `dynreg calibrate base` end to end: the real set against the simulated RC8 in variable
//! mode, the simulated digitizer in follow mode with a true `T_D0_M0` a few mm and a
//! fraction of a degree off the configured nominal one; the command moves the robot's tool
//! tip through the pattern by vetted `calibration-pose` moves, takes a pair per pose and
//! fits. The recovered transform must match the truth, and the gate must never have faulted
//! nor let the robot move outside its rules.

#![allow(non_snake_case)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{
    from_translation_xyz_fixed_deg, rotation_distance_rad, translation_distance_mm,
};
use dynreg_messages::{GateState, ProcessKind};
use dynreg_recording::read::Recording;
use dynreg_system_tests::{Set, bin};
use nalgebra::Point3;

/// Points of the pattern used (the default pattern's first eight: the box's corners).
const POINTS: usize = 8;

#[test]
fn calibrate_base_recovers_the_true_digitizer_base_through_the_gate() {
    // 20 mm/s (below the gate's 30 mm/s jaw-motion threshold, as the configuration demands)
    // keeps the run to a couple of minutes.
    let mut set = Set::new("calbase", |t| {
        t.replace(
            "[calibration]\n",
            "[calibration.base]\nspeed_mm_s = 20.0\n\n[calibration]\n",
        )
    });
    let config = dynreg_config::CellConfig::load(&set.config).expect("config");
    let nominal = config.T_D0_M0();
    let offset = from_translation_xyz_fixed_deg([3.0, -2.5, 1.5], [0.3, -0.2, 0.25]);
    let truth: Pose = nominal * offset;
    let t = truth.translation.vector;
    let r =
        dynreg_kinematics::angles::xyz_fixed_from_rotation(&truth.rotation.to_rotation_matrix());
    // The angles come in radians; the command line takes degrees.
    let true_arg = format!(
        "{},{},{},{},{},{}",
        t.x,
        t.y,
        t.z,
        r[0].to_degrees(),
        r[1].to_degrees(),
        r[2].to_degrees()
    );

    set.start_closed_loop(&["--source", "sim", "--true-T-D0-M0", &true_arg]);
    set.wait_until_up(
        &[
            ProcessKind::Acquisition,
            ProcessKind::Registration,
            ProcessKind::Safety,
            ProcessKind::Output,
        ],
        Duration::from_secs(20),
    );
    // The robot's pose is read back before the command asks for a move.
    set.wait_for_samples(ProcessKind::Output, 100, Duration::from_secs(20));

    let out = set.path("base.toml");
    let log = std::fs::File::create(set.log_path("calibrate")).unwrap();
    let mut child = Command::new(bin("dynreg"))
        .args(["calibrate", "base", "--config"])
        .arg(&set.config)
        .args([
            "--instance",
            &set.instance,
            "--points",
            &POINTS.to_string(),
            "--out",
        ])
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .expect("dynreg calibrate base");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(600) {
            let _ = child.kill();
            let _ = child.wait();
            set.stop_all();
            panic!(
                "calibrate base did not finish in 600 s:\n{}\nregistration:\n{}",
                set.log("calibrate"),
                set.log("registration")
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let took = start.elapsed();
    set.stop_all();
    let printed = set.log("calibrate");
    println!("{printed}");
    assert!(
        status.success(),
        "calibrate base failed ({status}):\n{printed}\nsafety:\n{}",
        set.log("safety")
    );

    // The recovered transform against the truth, at the pattern's centre and in angle.
    let file = dynreg_calibration::file::load(&out).expect("the calibration file");
    assert_eq!(file.kind, dynreg_calibration::file::Kind::Base);
    assert_eq!(file.points.len(), POINTS);
    let fitted = file.transform.pose();
    let pattern = &config.calibration.base.pattern_mm[..POINTS];
    let centre_D0 = Point3::from(
        pattern
            .iter()
            .map(|p| nalgebra::Vector3::new(p[0], p[1], p[2]))
            .sum::<nalgebra::Vector3<f64>>()
            / POINTS as f64,
    );
    let centre_M0 = truth.inverse() * centre_D0;
    let at_centre_mm = (fitted * centre_M0 - truth * centre_M0).norm();
    let angle_deg = rotation_distance_rad(&fitted, &truth).to_degrees();
    println!(
        "calibrate base, {POINTS} points, 0.05 mm noise, {:.0} s: error at the pattern centre {at_centre_mm:.4} mm, rotation {angle_deg:.4}°, RMS {:.4} mm; the truth is {:.3} mm, {:.3}° from the nominal",
        took.as_secs_f64(),
        file.quality.rms_mm,
        translation_distance_mm(&truth, &nominal),
        rotation_distance_rad(&truth, &nominal).to_degrees(),
    );
    assert!(
        at_centre_mm <= 0.1,
        "{at_centre_mm:.4} mm at the pattern centre"
    );
    assert!(angle_deg <= 0.05, "{angle_deg:.4}° from the true rotation");

    // The gate never faulted, and what it let through kept its rules: no step beyond
    // max_step_mm between commands the output may send, none outside the workspace box.
    let recording = Recording::read(&set.path("recording.mcap")).expect("recording");
    assert!(!recording.commands.is_empty(), "no commands recorded");
    let gate = &config.gate;
    let mut moving = 0usize;
    let mut last: Option<nalgebra::Vector3<f64>> = None;
    for c in &recording.commands {
        let c = &c.payload;
        assert_ne!(
            c.state,
            GateState::Faulted.code(),
            "the gate faulted (reasons {:#x})",
            c.reasons
        );
        if c.motion_allowed == 0 {
            last = None;
            continue;
        }
        let p = nalgebra::Vector3::new(c.T_D0_D6[3], c.T_D0_D6[7], c.T_D0_D6[11]);
        for i in 0..3 {
            assert!(
                p[i] >= gate.workspace_min_mm[i] - 1e-9 && p[i] <= gate.workspace_max_mm[i] + 1e-9,
                "a command outside the workspace box: {p:?}"
            );
        }
        if let Some(q) = last {
            let step = (p - q).norm();
            assert!(step <= gate.max_step_mm + 1e-9, "a step of {step:.3} mm");
        }
        last = Some(p);
        if c.state == GateState::Tracking.code() {
            moving += 1;
        }
    }
    assert!(
        moving > 1000,
        "only {moving} tracking commands: did the robot move?"
    );
}
