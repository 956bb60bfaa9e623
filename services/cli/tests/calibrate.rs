//! `dynreg calibrate plan` and `dynreg calibrate pivot` on recordings made here with a known
//! truth, run as the built binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dynreg_calibration::file::{self, Kind};
use dynreg_config::CellConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{self, from_translation_xyz_fixed_deg};
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{Feedback, JointSample, ModelOrigin};
use dynreg_recording::writer::{McapWriter, McapWriterOptions};
use nalgebra::Point3;

const SESSION: u64 = 7;

fn config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml")
}

fn dynreg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(args)
        .output()
        .expect("run dynreg")
}

/// A recording of the digitizer's model and, per press, 5 samples released then 20 held at
/// each joint vector of `presses`.
fn touches_recording(path: &Path, config: &CellConfig, presses: &[Vec<f64>]) {
    let _ = std::fs::remove_file(path);
    let mut rec = McapWriter::create(path, McapWriterOptions::default()).unwrap();
    let mut model = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    model.header.session = SESSION;
    rec.record_digitizer(&model, 1).unwrap();
    let mut seq = 0u64;
    for q in presses {
        for held in [false; 5].into_iter().chain([true; 20]) {
            seq += 1;
            let mut s = JointSample::default();
            s.header.seq = seq;
            s.header.session = SESSION;
            s.n_joints = q.len() as u32;
            s.q_rad[..q.len()].copy_from_slice(q);
            s.buttons = u32::from(held);
            rec.record_joints(&s, 1 + seq * 2_000_000).unwrap();
        }
    }
    rec.finish().unwrap();
}

/// The digitizer's home pose with joint offsets in degrees.
fn near_home(config: &CellConfig, deg: [f64; 5]) -> Vec<f64> {
    let mut q = config.digitizer_home_rad();
    for (i, d) in deg.iter().enumerate() {
        q[i] += d.to_radians();
    }
    q
}

#[test]
#[allow(non_snake_case)]
fn calibrate_plan_recovers_the_placement_and_refuses_collinear_fiducials() {
    let dir = tempfile::tempdir().unwrap();
    let config = CellConfig::load(&config_path()).unwrap();
    let chain = config.digitizer_chain();
    // Four fiducials touched at joint vectors about the home pose; the splint's CT frame in
    // M0 is the truth the plan file's coordinates are made from.
    let qs: Vec<Vec<f64>> = [
        [-5.0, 0.0, 0.0, 0.0, 0.0],
        [5.0, 2.0, 0.0, 0.0, 0.0],
        [0.0, -4.0, 5.0, 0.0, 0.0],
        [2.0, 4.0, -3.0, 5.0, 5.0],
    ]
    .iter()
    .map(|d| near_home(&config, *d))
    .collect();
    let T_M0_CT = from_translation_xyz_fixed_deg([-250.0, 30.0, 120.0], [5.0, -3.0, 40.0]);
    let T_CT_implant = from_translation_xyz_fixed_deg([4.0, 8.0, -12.0], [175.0, 2.0, 0.0]);
    let ct: Vec<Point3<f64>> = qs
        .iter()
        .map(|q| T_M0_CT.inverse() * Point3::from(chain.fk(q).unwrap().translation.vector))
        .collect();
    let clamp = config.digitizer_home_rad();
    let truth = chain.fk(&clamp).unwrap().inverse() * T_M0_CT * T_CT_implant;
    let mut plan = String::from(
        "[implant]\ntranslation_mm = [4.0, 8.0, -12.0]\nxyz_fixed_deg = [175.0, 2.0, 0.0]\n",
    );
    for (i, p) in ct.iter().enumerate() {
        plan += &format!(
            "\n[[fiducials]]\nname = \"F{}\"\nposition_mm = [{}, {}, {}]\n",
            i + 1,
            p.x,
            p.y,
            p.z
        );
    }
    let plan_path = dir.path().join("plan.toml");
    std::fs::write(&plan_path, &plan).unwrap();
    let mut presses = qs.clone();
    presses.push(clamp.clone());
    let recording = dir.path().join("touches.mcap");
    touches_recording(&recording, &config, &presses);
    let out = dir.path().join("calibration/plan.toml");
    let config_file = config_path();
    let args = [
        "calibrate",
        "plan",
        "--config",
        config_file.to_str().unwrap(),
        "--plan",
        plan_path.to_str().unwrap(),
        "--recording",
        recording.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = dynreg(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("FRE 0.000 mm over 4 fiducials"), "{stdout}");
    assert!(
        stdout.contains("use it: [calibration] T_M6_implant = "),
        "{stdout}"
    );
    let f = file::load(&out).unwrap();
    assert_eq!(f.kind, Kind::Plan);
    assert_eq!(f.points.len(), 4);
    assert!(f.quality.tre_mm.is_some());
    let got = f.transform.pose();
    let dt = (got.translation.vector - truth.translation.vector).norm();
    assert!(dt < 1e-6, "placement off by {dt} mm");
    assert!(got.rotation.angle_to(&truth.rotation) < 1e-8);

    // Three fiducials on a line (joint 1 only: an arc of 6°, 0.3 mm from its chord).
    let line: Vec<Vec<f64>> = [0.0, 3.0, 6.0]
        .iter()
        .map(|d| near_home(&config, [*d, 0.0, 0.0, 0.0, 0.0]))
        .collect();
    let mut plan = String::from("[implant]\ntranslation_mm = [0.0, 0.0, 0.0]\n");
    for (i, q) in line.iter().enumerate() {
        let p = Point3::from(chain.fk(q).unwrap().translation.vector);
        plan += &format!(
            "\n[[fiducials]]\nname = \"L{i}\"\nposition_mm = [{}, {}, {}]\n",
            p.x, p.y, p.z
        );
    }
    std::fs::write(&plan_path, &plan).unwrap();
    let mut presses = line.clone();
    presses.push(clamp.clone());
    touches_recording(&recording, &config, &presses);
    let o = dynreg(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("points collinear"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");

    // A press too few: named.
    touches_recording(&recording, &config, &line);
    let o = dynreg(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("3 button presses, 4 needed: one per fiducial (L0, L1, L2), then one with the stylus clamped"),
        "{stderr}"
    );
}

#[test]
fn calibrate_pivot_drill_recovers_the_tip_from_the_robots_poses() {
    let dir = tempfile::tempdir().unwrap();
    let tip = nalgebra::Vector3::new(0.4, -0.3, 209.5);
    let pivot = Point3::new(780.0, 10.0, 250.0);
    let recording = dir.path().join("pivot.mcap");
    let mut rec = McapWriter::create(&recording, McapWriterOptions::default()).unwrap();
    for i in 0..60 {
        let a = i as f64 * 0.7;
        // Tilted 15-25° about varying axes, the tool pointing down.
        let r = [
            180.0 + 20.0 * a.sin(),
            20.0 * (1.3 * a).cos(),
            40.0 * a.sin(),
        ];
        let rot = from_translation_xyz_fixed_deg([0.0; 3], r).rotation;
        let flange = Pose::from_parts((pivot.coords - rot * tip).into(), rot);
        let fb = Feedback {
            pose_valid: 1,
            T_D0_D6_actual: pose::to_rows(&flange),
            ..Feedback::default()
        };
        rec.record_feedback(&fb, 1 + i * 10_000_000).unwrap();
    }
    rec.finish().unwrap();
    let out = dir.path().join("drill.toml");
    let o = dynreg(&[
        "calibrate",
        "pivot",
        "--tool",
        "drill",
        "--config",
        config_path().to_str().unwrap(),
        "--recording",
        recording.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("pivot (drill): tip (0.400, -0.300, 209.500) mm in D6"),
        "{stdout}"
    );
    let f = file::load(&out).unwrap();
    assert_eq!((f.kind, f.transform.to_frame.as_str()), (Kind::Pivot, "D6"));
    assert_eq!(f.poses.len(), 60);
    let t = f.transform.translation_mm;
    assert!((nalgebra::Vector3::from(t) - tip).norm() < 1e-6, "{t:?}");
}

/// `dynreg config check` refuses a configuration whose calibration file is worse than the
/// limits its kind is fitted with, naming the key, the file and the limit.
#[test]
fn config_check_refuses_a_calibration_file_worse_than_its_limits() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(config_path()).unwrap();
    let profiles = config_path().parent().unwrap().join("profiles/still.toml");
    let head = shipped
        .split("\n[calibration]\n")
        .next()
        .unwrap_or(&shipped)
        .replace(
            "profile = \"profiles/still.toml\"",
            &format!("profile = {:?}", profiles.display().to_string()),
        );
    let base = file::CalibrationFile {
        format: file::FORMAT,
        kind: Kind::Base,
        created_unix_s: 0,
        created_utc: file::utc_text(0),
        digitizer_model_id: Some("0011223344556677".into()),
        tool: "stylus on the robot's tool tip".into(),
        source: "test".into(),
        note: String::new(),
        transform: file::Transform::of(
            &from_translation_xyz_fixed_deg([1035.0, 45.0, 50.0], [0.0; 3]),
            "D0",
            "M0",
        ),
        quality: file::Quality {
            rms_mm: 1.2,
            max_mm: 2.0,
            kept: 10,
            rejected: 0,
            spread: [60.0, 50.0, 30.0],
            tre_mm: None,
            tre_target_mm: None,
            fle_mm: None,
        },
        points: vec![],
        poses: vec![],
    };
    file::save(&dir.path().join("base.toml"), &base).unwrap();
    let config = dir.path().join("dynreg.toml");
    std::fs::write(&config, head + "\n[calibration]\nT_D0_M0 = \"base.toml\"\n").unwrap();
    let out = dynreg(&["config", "check", config.to_str().unwrap()]);
    let said =
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "accepted: {said}");
    assert!(
        said.contains("calibration.T_D0_M0")
            && said.contains("base.toml: a base calibration worse than its limits")
            && said.contains("RMS residual 1.200 mm above the maximum 0.500 mm"),
        "{said}"
    );
}
