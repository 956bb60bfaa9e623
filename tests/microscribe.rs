//! The set with a MicroScribe: the emulator on a real pseudo-terminal, acquisition reading it
//! over HCI, registration computing every target with the arm's own DH table (read at
//! connect), unless the configuration pins the nominal one.

use std::time::Duration;

use dynreg_config::CellConfig;
use dynreg_messages::model::{chain_from_model, model_from_chain};
use dynreg_messages::{GateState, ModelOrigin, ProcessKind, Source, TargetFlags};
use dynreg_recording::read::Recording;
use dynreg_registration::registration::Cell;
use dynreg_system_tests::{Set, repo};

/// The shipped elbow link, and the emulated arm's: 0.5 mm longer, as a real arm's own
/// calibration differs from the nominal table.
const NOMINAL_ELBOW: &str = "a_mm = 260.50";
const ARM_ELBOW: &str = "a_mm = 261.00";

fn cell(config: &CellConfig, digitizer: dynreg_kinematics::Chain) -> Cell {
    Cell {
        digitizer,
        T_D0_M0: config.cell.T_D0_M0.pose(),
        T_M6_implant: config.cell.T_M6_implant.pose(),
        T_D6_tool: config.cell.T_D6_tool.pose(),
    }
}

/// Runs the set against an emulated arm for about 2 s and returns its recording.
fn run_with_emulator(tag: &str, pin_table: bool) -> (Recording, CellConfig) {
    let mut set = Set::new(tag, |t| {
        if pin_table {
            t.replace("use_arm_parameters = true", "use_arm_parameters = false")
        } else {
            t
        }
    });
    // The emulator answers from its own configuration: the arm's table.
    let shipped = std::fs::read_to_string(repo().join("config/dynreg.toml")).unwrap();
    assert!(
        shipped.contains(NOMINAL_ELBOW),
        "the shipped elbow row moved"
    );
    let arm_config = set.path("arm.toml");
    std::fs::write(&arm_config, shipped.replace(NOMINAL_ELBOW, ARM_ELBOW)).unwrap();
    let arm_config_s = arm_config.display().to_string();
    let profile = repo().join("config/profiles/slow-drift.toml");
    let link_s = set
        .start_microscribe_emu(&[
            "--config",
            &arm_config_s,
            "--profile",
            &profile.display().to_string(),
        ])
        .display()
        .to_string();
    let recording = set.path("recording.mcap").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &[]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "microscribe", "--port", &link_s],
    );
    set.register();
    set.arm();
    // Two seconds' worth of commands reached the output after arming.
    set.wait_for_samples(ProcessKind::Output, 1000, Duration::from_secs(20));
    set.stop_all();
    let config = CellConfig::load(&set.config).unwrap();
    let recording = Recording::read(&set.path("recording.mcap")).expect("recording");
    (recording, config)
}

#[test]
fn registration_uses_the_arms_own_table_read_at_connect() {
    let (recording, config) = run_with_emulator("msarm", false);
    let model = recording
        .digitizer
        .last()
        .expect("the session's digitizer model was recorded")
        .payload;
    assert_eq!(model.origin, ModelOrigin::Arm.code());
    assert!(
        model.device.as_str().contains("EMU-0001"),
        "{}",
        model.device
    );
    // The table read back is the emulated arm's (within half the wire's unit, a thousandth
    // of an inch), not the nominal one.
    let elbow = model.rows()[2].a_mm;
    assert!(
        (elbow - 261.0).abs() <= 0.0127 + 1e-9,
        "elbow a = {elbow} mm"
    );
    let arm = chain_from_model(&model).expect("a usable chain");
    let with_arm = cell(&config, arm);
    let nominal = cell(&config, config.digitizer_chain());

    let joints = &recording.joints;
    assert!(joints.len() > 300, "{} joint samples", joints.len());
    assert!(
        joints
            .iter()
            .all(|s| s.payload.header.source == Source::Microscribe.code())
    );
    let n = model.n_joints as usize;
    let mut checked = 0;
    let mut nominal_off_mm: f64 = 0.0;
    for t in recording.targets.iter().map(|s| &s.payload) {
        assert!(
            !TargetFlags(t.flags).contains(TargetFlags::NO_MODEL),
            "a target without the model: the model must precede the first sample"
        );
        let q = &t.q_digitizer_rad[..n];
        let got = dynreg_kinematics::pose::from_rows(&t.T_D0_implant).unwrap();
        let expected = with_arm.T_D0_implant(q).unwrap();
        assert!(
            dynreg_kinematics::pose::translation_distance_mm(&got, &expected) < 1e-6,
            "seq {}: the target was not computed with the arm's table",
            t.header.seq
        );
        nominal_off_mm = nominal_off_mm.max(dynreg_kinematics::pose::translation_distance_mm(
            &got,
            &nominal.T_D0_implant(q).unwrap(),
        ));
        checked += 1;
    }
    assert!(checked > 300, "{checked} targets");
    assert!(
        nominal_off_mm > 0.2,
        "the nominal table would give the same targets ({nominal_off_mm} mm): the test proves nothing"
    );
    // The gate tracked the emulated arm.
    let tracking = recording
        .commands
        .iter()
        .filter(|c| GateState::from_code(c.payload.state) == Some(GateState::Tracking))
        .count();
    assert!(tracking > 100, "{tracking} tracking commands");
}

#[test]
fn a_pinned_configuration_keeps_the_nominal_table() {
    let (recording, config) = run_with_emulator("mspin", true);
    let model = recording
        .digitizer
        .last()
        .expect("the session's digitizer model was recorded")
        .payload;
    assert_eq!(model.origin, ModelOrigin::Configured.code());
    let configured = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    assert_eq!(model.model_id, configured.model_id);
    assert!(
        recording
            .targets
            .iter()
            .any(|t| TargetFlags(t.payload.flags).contains(TargetFlags::REGISTERED))
    );
}
