//! Registration reports the calibration its cell computes with: the files in its log lines,
//! the id in its replies; none with the nominal `[cell]`.

use std::path::{Path, PathBuf};

use dynreg_calibration::file::{self, CalibrationFile, FORMAT, Kind, Quality, Transform};
use dynreg_config::CellConfig;
use dynreg_kinematics::pose;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{
    ControlOp, ControlRequest, Feedback, JointSample, ModelOrigin, OutputStatus, TargetFlags,
};
use dynreg_registration::calibration::CalibrationInUse;
use dynreg_registration::capture::CaptureLimits;
use dynreg_registration::registration::Cell;
use dynreg_registration::reply::Reply;
use dynreg_registration::stage::{Refusal, RegistrationStage};

/// The tests' monotonic "now" for requests.
const NOW: u64 = 10_000_000_000;

fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// The shipped configuration with `[calibration] T_D0_M0` pointing at a base calibration
/// 0.5 mm and 0.2° from the nominal value, both written into `dir`.
fn calibrated(dir: &Path) -> CellConfig {
    let base = CalibrationFile {
        format: FORMAT,
        kind: Kind::Base,
        created_unix_s: 1_797_350_400,
        created_utc: file::utc_text(1_797_350_400),
        digitizer_model_id: Some("0011223344556677".into()),
        tool: "stylus on the robot's tool tip".into(),
        source: "test".into(),
        note: String::new(),
        transform: Transform::of(
            &from_translation_xyz_fixed_deg([1035.5, 45.0, 50.0], [0.0, 0.0, 0.2]),
            "D0",
            "M0",
        ),
        quality: Quality {
            rms_mm: 0.042,
            max_mm: 0.08,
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
    file::save(&dir.join("calibration/base.toml"), &base).unwrap();
    let text = std::fs::read_to_string(shipped_dir().join("dynreg.toml")).unwrap();
    let head = text.split("\n[calibration]\n").next().unwrap().to_owned();
    let profile = shipped_dir().join("profiles/still.toml");
    let text = head.replace(
        "profile = \"profiles/still.toml\"",
        &format!("profile = {:?}", profile.display().to_string()),
    ) + "\n[calibration]\nT_D0_M0 = \"calibration/base.toml\"\n";
    let path = dir.join("dynreg.toml");
    std::fs::write(&path, text).unwrap();
    CellConfig::load(&path).unwrap()
}

fn stage(config: &CellConfig) -> RegistrationStage {
    stage_with_store(config, None)
}

fn home_sample(config: &CellConfig, seq: u64) -> JointSample {
    let q = config.digitizer_home_rad();
    let mut sample = JointSample::default();
    sample.header.seq = seq;
    sample.header.timeline.t_sample_ns = NOW;
    sample.n_joints = q.len() as u32;
    sample.q_rad[..q.len()].copy_from_slice(&q);
    sample
}

fn stage_with_store(config: &CellConfig, store: Option<PathBuf>) -> RegistrationStage {
    let cell = Cell {
        digitizer: config.digitizer_chain(),
        T_D0_M0: config.T_D0_M0(),
        T_M6_implant: config.T_M6_implant(),
        T_D6_tool: config.T_D6_tool(),
    };
    let mut s = RegistrationStage::new(cell, vec![], store).unwrap();
    // One sample: stillness is tested in registration's stage tests.
    s.set_capture_limits(CaptureLimits {
        still_ns: 0,
        ..CaptureLimits::default()
    });
    let mut m = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    m.header.session = 0;
    s.on_model(&m).unwrap();
    s.on_joints(&home_sample(config, 1), 1);
    let flange = config.robot_chain().fk(&config.robot_home_rad()).unwrap();
    s.on_feedback(&Feedback {
        pose_valid: 1,
        T_D0_D6_actual: pose::to_rows(&flange),
        status: OutputStatus::Ok.code(),
        t_feedback_ns: NOW,
        ..Feedback::default()
    });
    s
}

fn register(s: &mut RegistrationStage) -> Reply {
    let request = ControlRequest {
        op: ControlOp::Register.code(),
        token: 1,
        ..Default::default()
    };
    s.control(&request, NOW, 0)
}

#[test]
fn the_calibration_in_use_is_logged_and_named_in_every_reply() {
    let dir = tempfile::tempdir().unwrap();
    let config = calibrated(dir.path());
    let cal = CalibrationInUse::of(&config).expect("a calibration file is referenced");
    assert_eq!(cal.lines.len(), 1);
    let line = &cal.lines[0];
    assert!(
        line.starts_with("cell.T_D0_M0 from ")
            && line.contains("base.toml: base ")
            && line.contains("2026-12-15T16:00:00Z, rms 0.042 mm from 10 points")
            && line.contains("0.500 mm, 0.200° from the nominal [cell] value"),
        "{line}"
    );
    let mut s = stage(&config);
    s.set_calibration(Some(cal.id));
    let reply = register(&mut s);
    let Reply::Registered(summary) = &reply else {
        panic!("register refused: {reply}");
    };
    assert_eq!(summary.calibration, Some(cal.id));
    let text = reply.to_string();
    assert!(
        text.starts_with(&format!(
            "captured registration {:016x}, {}, T_implant_tool",
            summary.id,
            cal.short()
        )),
        "{text}"
    );
    // The wire message keeps it (120 bytes).
    let wire = reply.to_wire(s.registration_id());
    assert!(
        wire.message.as_str().contains(&cal.short()),
        "{}",
        wire.message.as_str()
    );
}

#[test]
fn the_nominal_cell_reports_no_calibration() {
    let config = CellConfig::load(&shipped_dir().join("dynreg.toml")).unwrap();
    assert_eq!(CalibrationInUse::of(&config), None);
    let mut s = stage(&config);
    let reply = register(&mut s);
    let Reply::Registered(summary) = &reply else {
        panic!("register refused: {reply}");
    };
    assert_eq!(summary.calibration, None);
    assert!(!reply.to_string().contains("cal "), "{reply}");
}

/// A registration captured under one calibration is not applied under another: a restarted
/// registration reloads it, but computes no registered target (`CellMismatch`) until the
/// operator registers again; under the same calibration it is applied as before.
#[test]
fn a_registration_captured_under_another_calibration_is_not_applied() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("registration.json");
    let nominal = CellConfig::load(&shipped_dir().join("dynreg.toml")).unwrap();
    let mut s = stage_with_store(&nominal, Some(store.clone()));
    let Reply::Registered(summary) = register(&mut s) else {
        panic!("register refused");
    };
    // Restarted with the same cell: applied.
    let mut same = stage_with_store(&nominal, Some(store.clone()));
    let t = same.on_joints(&home_sample(&nominal, 2), 2);
    assert_eq!(t.registration_id, summary.id);
    assert_eq!(same.last_refusal(), None);
    // Restarted after a base calibration: reloaded, not applied.
    let calibrated = calibrated(dir.path());
    let mut other = stage_with_store(&calibrated, Some(store.clone()));
    assert_eq!(other.registration_id(), summary.id);
    let t = other.on_joints(&home_sample(&calibrated, 2), 2);
    assert_eq!(
        t.registration_id, 0,
        "a stale relation must not give a target"
    );
    assert_eq!(t.flags & TargetFlags::REGISTERED.bits(), 0);
    let why = other.last_refusal().expect("a refusal");
    assert!(matches!(why, Refusal::CellMismatch { .. }), "{why}");
    assert!(
        why.to_string()
            .ends_with("calibration changed, register again"),
        "{why}"
    );
    assert!(
        why.to_string().len() <= 64,
        "the heartbeat's detail holds 64 bytes"
    );
    // Registering again clears it.
    assert!(matches!(register(&mut other), Reply::Registered(_)));
    let t = other.on_joints(&home_sample(&calibrated, 3), 3);
    assert_ne!(t.registration_id, 0);
    assert_eq!(other.last_refusal(), None);
}
