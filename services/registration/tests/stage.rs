//! The registration stage without ports, on the shipped cell configuration.

use std::path::Path;

use dynreg_config::CellConfig;
use dynreg_kinematics::pose;
use dynreg_kinematics::{Chain, DhRow};
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{
    Command, ControlOp, ControlRequest, DigitizerModel, Feedback, GateState, JointSample,
    ModelOrigin, OutputStatus, ReplyCode, TargetFlags,
};
use dynreg_registration::capture::{CaptureLimits, CaptureRefusal};
use dynreg_registration::gate_watch::{GATE_STATE_FRESH_NS, GateView};
use dynreg_registration::registration::Cell;
use dynreg_registration::reply::{MoveSummary, Reply, Summary};
use dynreg_registration::stage::{ModelUpdate, Refusal, RegistrationStage};

const MS: u64 = 1_000_000;

/// The tests' monotonic "now" for requests: far from 0, so ages are meaningful.
const NOW: u64 = 10_000 * MS;

fn config() -> CellConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    CellConfig::load(&path).expect("shipped config")
}

fn cell(config: &CellConfig) -> Cell {
    Cell {
        digitizer: config.digitizer_chain(),
        T_D0_M0: config.cell.T_D0_M0.pose(),
        T_M6_implant: config.cell.T_M6_implant.pose(),
        T_D6_tool: config.cell.T_D6_tool.pose(),
    }
}

/// The configured table as acquisition publishes it for `session`.
fn configured_model(config: &CellConfig, session: u64) -> DigitizerModel {
    let mut m = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    m.header.session = session;
    m
}

/// A stage that has received the configured model for session 0 (the tests' samples).
fn stage_with(
    config: &CellConfig,
    plan: Vec<(String, dynreg_kinematics::Pose)>,
    store: Option<std::path::PathBuf>,
) -> RegistrationStage {
    let mut stage = RegistrationStage::new(cell(config), plan, store).unwrap();
    // These tests capture from one sample: stillness (several samples over `still_ms`) is
    // tested on its own (`register_is_refused_while_the_jaw_moves`, capture.rs).
    stage.set_capture_limits(CaptureLimits {
        still_ns: 0,
        ..CaptureLimits::default()
    });
    stage.on_model(&configured_model(config, 0)).unwrap();
    stage
}

fn sample(q: &[f64], seq: u64) -> JointSample {
    let mut s = JointSample::default();
    s.header.seq = seq;
    // Read just now (the capture bounds its age).
    s.header.timeline.t_sample_ns = NOW;
    s.n_joints = q.len() as u32;
    s.q_rad[..q.len()].copy_from_slice(q);
    s
}

fn robot_feedback(config: &CellConfig) -> Feedback {
    let flange = config.robot_chain().fk(&config.robot_home_rad()).unwrap();
    Feedback {
        pose_valid: 1,
        T_D0_D6_actual: pose::to_rows(&flange),
        // A connected output that read the pose just now (the capture bounds both).
        status: OutputStatus::Ok.code(),
        t_feedback_ns: NOW,
        ..Feedback::default()
    }
}

fn register_at(stage: &mut RegistrationStage, now_ns: u64) -> Reply {
    stage.control(
        &ControlRequest {
            op: ControlOp::Register.code(),
            arg: 0,
            token: 1,
            ..Default::default()
        },
        now_ns,
        0,
    )
}

fn register(stage: &mut RegistrationStage) -> Reply {
    register_at(stage, NOW)
}

/// The id of an accepted capture; fails the test on any other reply.
fn registered_id(reply: Reply) -> u64 {
    match reply {
        Reply::Registered(Summary { id, .. }) => id,
        other => panic!("register refused: {other}"),
    }
}

/// A gate command in `state` under `registration_id`.
fn gate_command(state: GateState, registration_id: u64) -> Command {
    Command {
        state: state.code(),
        registration_id,
        ..Command::default()
    }
}

/// A gate command that moves the drill under `registration_id` for the sample read at `t`.
fn moving(registration_id: u64, t: u64) -> Command {
    let mut c = Command {
        motion_allowed: 1,
        ..gate_command(GateState::Tracking, registration_id)
    };
    c.header.timeline.t_sample_ns = t;
    c
}

/// A gate command held by the operator under `registration_id`.
fn operator_held(registration_id: u64) -> Command {
    Command {
        reasons: dynreg_messages::Reasons::OPERATOR_HOLD.bits(),
        ..gate_command(GateState::Holding, registration_id)
    }
}

/// A stage ready to register: a sample and a robot pose received.
fn ready_stage(config: &CellConfig) -> RegistrationStage {
    let mut stage = stage_with(config, Vec::new(), None);
    stage.on_joints(&sample(&config.digitizer_home_rad(), 1), 1);
    stage.on_feedback(&robot_feedback(config));
    stage
}

#[test]
fn before_registration_targets_carry_the_jaw_but_no_flange_target() {
    let config = config();
    let mut stage = stage_with(&config, Vec::new(), None);
    let home = config.digitizer_home_rad();
    let t = stage.on_joints(&sample(&home, 1), 123);
    assert_eq!(t.header.timeline.t_reg_recv_ns, 123);
    assert_eq!(t.registration_id, 0);
    assert!(!TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    let expected = cell(&config).T_D0_implant(&home).unwrap();
    assert_eq!(t.T_D0_implant, pose::to_rows(&expected));
}

#[test]
fn register_is_refused_without_a_sample_or_a_robot_pose() {
    let config = config();
    let mut stage = stage_with(&config, Vec::new(), None);
    let reply = register(&mut stage);
    assert_eq!(reply, Reply::NoDigitizerSample);
    assert_eq!(reply.code(), ReplyCode::CannotRegister);
    let wire = reply.to_wire(stage.registration_id());
    assert_eq!(wire.accepted, 0);
    assert_eq!(
        ReplyCode::from_code(wire.code),
        Some(ReplyCode::CannotRegister)
    );
    stage.on_joints(&sample(&config.digitizer_home_rad(), 1), 1);
    let reply = register(&mut stage);
    assert_eq!(reply, Reply::CaptureRefused(CaptureRefusal::NoRobotPose));
    assert_eq!(reply.code(), ReplyCode::RobotPoseStale);
}

#[test]
fn after_registration_the_target_at_the_capture_pose_is_the_robot_pose() {
    let config = config();
    let mut stage = stage_with(&config, Vec::new(), None);
    let home = config.digitizer_home_rad();
    stage.on_joints(&sample(&home, 1), 1);
    let fb = robot_feedback(&config);
    stage.on_feedback(&fb);
    let reply = register(&mut stage);
    assert_eq!(reply.code(), ReplyCode::Registered);
    let wire = reply.to_wire(stage.registration_id());
    assert_eq!(wire.accepted, 1);
    let id = registered_id(reply);
    assert_ne!(id, 0);
    assert_eq!(wire.registration_id, id);
    // The id survives the wire message's 120 bytes, in the form `dynreg arm` takes back.
    assert!(
        wire.message.as_str().contains(&format!("{id:016x}")),
        "{}",
        wire.message
    );
    let t = stage.on_joints(&sample(&home, 2), 2);
    assert!(TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    assert_eq!(t.registration_id, id);
    let target = pose::from_rows(&t.T_D0_D6).unwrap();
    let actual = pose::from_rows(&fb.T_D0_D6_actual).unwrap();
    assert!(pose::translation_distance_mm(&target, &actual) < 1e-9);
    assert!(pose::rotation_distance_rad(&target, &actual) < 1e-9);
}

#[test]
fn a_restarted_stage_resumes_the_saved_registration() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("registration.json");
    let home = config.digitizer_home_rad();
    let mut moved = home.clone();
    moved[0] += 0.01;
    let (id, before) = {
        let mut stage = stage_with(&config, Vec::new(), Some(store.clone()));
        stage.on_joints(&sample(&home, 1), 1);
        stage.on_feedback(&robot_feedback(&config));
        let id = registered_id(register(&mut stage));
        (id, stage.on_joints(&sample(&moved, 2), 2))
    };
    let mut restarted = stage_with(&config, Vec::new(), Some(store));
    assert_eq!(restarted.registration_id(), id);
    let after = restarted.on_joints(&sample(&moved, 3), 3);
    assert!(TargetFlags(after.flags).contains(TargetFlags::RELOADED));
    assert_eq!(after.registration_id, id);
    for i in 0..12 {
        assert!(
            (after.T_D0_D6[i] - before.T_D0_D6[i]).abs() < 1e-9,
            "element {i}"
        );
    }
}

#[test]
fn non_finite_joints_are_flagged_not_propagated() {
    let config = config();
    let mut stage = stage_with(&config, Vec::new(), None);
    let mut q = config.digitizer_home_rad();
    q[1] = f64::NAN;
    let t = stage.on_joints(&sample(&q, 1), 1);
    assert!(TargetFlags(t.flags).contains(TargetFlags::INVALID_INPUT));
    assert!(!TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    assert!(t.T_D0_implant.iter().all(|v| v.is_finite()));
}

/// The shipped plan's steps, as the registration process builds them.
fn shipped_plan(config: &CellConfig) -> Vec<(String, dynreg_kinematics::Pose)> {
    config
        .plan
        .steps
        .iter()
        .map(|s| (s.name.clone(), s.T_implant_tool()))
        .collect()
}

fn pick_at(stage: &mut RegistrationStage, step: u32, now_ns: u64) -> Reply {
    stage.control(
        &ControlRequest {
            op: ControlOp::PlanStep.code(),
            arg: step,
            token: 1,
            ..Default::default()
        },
        now_ns,
        0,
    )
}

/// A sample read at `t_ns`.
fn sample_at(q: &[f64], seq: u64, t_ns: u64) -> JointSample {
    let mut s = sample(q, seq);
    s.header.timeline.t_sample_ns = t_ns;
    s
}

/// The tool-in-implant relation of a target (the gate's plan-feed rule reads the same).
fn relation(t: &dynreg_messages::Target) -> dynreg_kinematics::Pose {
    let implant = pose::from_rows(&t.T_D0_implant).unwrap();
    let flange = pose::from_rows(&t.T_D0_D6).unwrap();
    implant.inverse() * flange
}

#[test]
fn plan_steps_are_moves_armed_by_id_and_fed_while_the_gate_tracks_them() {
    let config = config();
    let mut stage = stage_with(&config, shipped_plan(&config), None);
    let q = config.digitizer_home_rad();
    stage.on_joints(&sample_at(&q, 1, NOW - 10 * MS), NOW - 10 * MS);
    stage.on_feedback(&robot_feedback(&config));
    let captured = registered_id(register(&mut stage));
    // While the gate tracks, a plan step is refused with its own code, nothing changes.
    stage.on_command(&gate_command(GateState::Tracking, captured), NOW);
    let refused = pick_at(&mut stage, 3, NOW);
    assert_eq!(
        refused,
        Reply::StepWhileTracking {
            armed_registration: captured,
            step: 3
        }
    );
    assert_eq!(refused.code(), ReplyCode::StepWhileTracking);
    assert_eq!(stage.registration_id(), captured);
    assert!(stage.plan_move().is_none());
    // Holding on a reason that clears by itself (stale input, say): still refused.
    stage.on_command(&gate_command(GateState::Holding, captured), NOW);
    assert_eq!(
        pick_at(&mut stage, 3, NOW).code(),
        ReplyCode::StepWhileTracking
    );
    // Held by the operator: the step is a move under a new id, with its depth and distance.
    stage.on_command(&operator_held(captured), NOW);
    let m = match pick_at(&mut stage, 3, NOW) {
        Reply::StepSelected(m) => m,
        other => panic!("{other}"),
    };
    assert_eq!(
        (m.step, m.name.as_str(), m.captured),
        (3, "osteotomy-10mm", false)
    );
    assert!((m.depth_mm - 10.0).abs() < 1e-9, "{}", m.depth_mm);
    assert_ne!(m.id, captured);
    assert_eq!(stage.registration_id(), m.id);
    let text = Reply::StepSelected(m.clone()).to_string();
    assert!(
        text.starts_with(&format!("registration {:016x}", m.id)),
        "{text}"
    );
    assert!(text.contains("depth 10.0 mm"), "{text}");
    // Pending: the relation stays where it was (the captured one) however long the gate
    // holds, and the targets say a planned move waits.
    let mut t = NOW;
    let mut seq = 2;
    let next = |stage: &mut RegistrationStage, t: &mut u64, seq: &mut u64| {
        *t += 2 * MS;
        *seq += 1;
        stage.on_joints(&sample_at(&q, *seq, *t), *t)
    };
    let first = next(&mut stage, &mut t, &mut seq);
    assert!(TargetFlags(first.flags).contains(TargetFlags::PLANNED_MOVE));
    assert_eq!(first.registration_id, m.id);
    assert_eq!(
        first.plan_remaining_um,
        (m.distance_mm * 1000.0).round() as u32
    );
    for _ in 0..100 {
        stage.on_command(&operator_held(captured), t);
        let target = next(&mut stage, &mut t, &mut seq);
        assert_eq!(target.T_D0_D6, first.T_D0_D6, "moved while pending");
    }
    // Even a gate tracking the old id does not start it.
    for _ in 0..10 {
        stage.on_command(&gate_command(GateState::Tracking, captured), t);
        assert_eq!(next(&mut stage, &mut t, &mut seq).T_D0_D6, first.T_D0_D6);
    }
    // Tracking the move's id: the relation advances at the feed, no faster, to the step.
    let mut prev = relation(&first);
    let mut moved = 0.0;
    let mut samples = 0;
    loop {
        stage.on_command(&moving(m.id, t), t);
        let target = next(&mut stage, &mut t, &mut seq);
        let r = relation(&target);
        let step_mm = pose::translation_distance_mm(&prev, &r);
        assert!(step_mm <= 1.0 * 0.002 + 1e-6, "{step_mm} mm in 2 ms");
        moved += step_mm;
        prev = r;
        samples += 1;
        if !TargetFlags(target.flags).contains(TargetFlags::PLANNED_MOVE) {
            assert_eq!(target.plan_step, 3);
            assert_eq!(target.registration_id, m.id);
            break;
        }
        // A hold pauses it.
        if samples == 1000 {
            stage.on_command(&gate_command(GateState::Holding, m.id), t);
            let held = next(&mut stage, &mut t, &mut seq);
            assert_eq!(relation(&held), r);
        }
        assert!(samples < 100_000, "the move never ended");
    }
    assert_eq!(stage.plan_step(), 3);
    assert!(stage.plan_move().is_none());
    // About the flange's path length at the feed (the drill turns nothing here).
    assert!(moved > 0.9 * m.distance_mm, "{moved} of {}", m.distance_mm);
    let end = config.plan.steps[2].T_implant_tool() * config.cell.T_D6_tool.pose().inverse();
    assert!(pose::translation_distance_mm(&prev, &end) < 1e-6);
    // next / prev are relative to the step reached; beyond the plan is refused.
    stage.on_command(&operator_held(m.id), t);
    assert!(matches!(
        pick_at(&mut stage, dynreg_messages::PLAN_STEP_PREV, t),
        Reply::StepSelected(MoveSummary { step: 2, .. })
    ));
    assert_eq!(
        pick_at(&mut stage, 9, t),
        Reply::UnknownPlanStep {
            step: 9,
            configured: 3
        }
    );
    assert!(matches!(
        pick_at(&mut stage, dynreg_messages::PLAN_STEP_NEXT, t),
        Reply::StepSelected(MoveSummary { step: 3, .. })
    ));
}

/// The configured table with the elbow link 0.5 mm longer: another arm of the same model.
fn other_arm(config: &CellConfig, session: u64) -> DigitizerModel {
    let mut rows: Vec<DhRow> = config.digitizer_chain().rows().to_vec();
    rows[2].a_mm += 0.5;
    let mut m = model_from_chain(
        &Chain::new(rows).unwrap(),
        config.counts_per_rev(),
        ModelOrigin::Arm,
        "MSCR G2X 0002",
    );
    m.header.session = session;
    m
}

#[test]
fn a_restart_in_the_middle_of_a_plan_move_applies_nothing_until_registered_again() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("registration.json");
    let q = config.digitizer_home_rad();
    let mut stage = stage_with(&config, shipped_plan(&config), Some(path.clone()));
    stage.on_joints(&sample_at(&q, 1, NOW - 10 * MS), NOW - 10 * MS);
    stage.on_feedback(&robot_feedback(&config));
    registered_id(register(&mut stage));
    let m = match pick_at(&mut stage, 2, NOW) {
        Reply::StepSelected(m) => m,
        other => panic!("{other}"),
    };
    drop(stage);
    let mut again = stage_with(&config, shipped_plan(&config), Some(path.clone()));
    let t = again.on_joints(&sample_at(&q, 2, NOW), NOW);
    assert!(!TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    assert_eq!(again.last_refusal(), Some(Refusal::MoveInterrupted));
    assert_eq!(pick_at(&mut again, 1, NOW), Reply::MoveInterrupted);
    assert_eq!(again.registration_id(), m.id);
    // Registering again captures where the drill is; targets flow.
    again.on_feedback(&robot_feedback(&config));
    registered_id(register(&mut again));
    let t = again.on_joints(&sample_at(&q, 3, NOW + 2 * MS), NOW + 2 * MS);
    assert!(TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
}

#[test]
fn register_with_a_plan_step_captures_where_the_drill_is_and_moves_at_the_feed() {
    let config = config();
    let mut stage = stage_with(&config, shipped_plan(&config), None);
    let q = config.digitizer_home_rad();
    let before = stage.on_joints(&sample_at(&q, 1, NOW - 10 * MS), NOW - 10 * MS);
    assert!(!TargetFlags(before.flags).contains(TargetFlags::REGISTERED));
    stage.on_feedback(&robot_feedback(&config));
    let reply = stage.control(
        &ControlRequest {
            op: ControlOp::Register.code(),
            arg: 3,
            token: 1,
            ..Default::default()
        },
        NOW,
        0,
    );
    let m = match reply {
        Reply::StepSelected(m) => m,
        other => panic!("{other}"),
    };
    assert!(m.captured);
    // The first target is where the robot is (the capture), not the step.
    let t = stage.on_joints(&sample_at(&q, 2, NOW + 2 * MS), NOW + 2 * MS);
    let flange = config.robot_chain().fk(&config.robot_home_rad()).unwrap();
    let target = pose::from_rows(&t.T_D0_D6).unwrap();
    assert!(pose::translation_distance_mm(&flange, &target) < 1e-6);
    assert_eq!(t.registration_id, m.id);
    assert!(TargetFlags(t.flags).contains(TargetFlags::PLANNED_MOVE));
}

#[test]
fn no_target_is_computed_without_the_sessions_model() {
    let config = config();
    let mut stage = RegistrationStage::new(cell(&config), Vec::new(), None).unwrap();
    let mut s = sample(&config.digitizer_home_rad(), 1);
    s.header.session = 7;
    let t = stage.on_joints(&s, 1);
    assert!(TargetFlags(t.flags).contains(TargetFlags::NO_MODEL));
    assert!(!TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    assert_eq!(stage.last_refusal(), Some(Refusal::NoModel { session: 7 }));
    // Another session's model does not apply.
    stage.on_model(&configured_model(&config, 8)).unwrap();
    let t = stage.on_joints(&s, 2);
    assert!(TargetFlags(t.flags).contains(TargetFlags::NO_MODEL));
    // Its own does, and the republished one changes nothing.
    let m = configured_model(&config, 7);
    assert_eq!(
        stage.on_model(&m),
        Ok(ModelUpdate::New {
            session: 7,
            model_id: m.model_id
        })
    );
    assert_eq!(stage.on_model(&m), Ok(ModelUpdate::Unchanged));
    let t = stage.on_joints(&s, 3);
    assert!(!TargetFlags(t.flags).contains(TargetFlags::NO_MODEL));
    assert_eq!(stage.last_refusal(), None);
}

#[test]
fn targets_are_computed_with_the_arms_own_table() {
    let config = config();
    let home = config.digitizer_home_rad();
    let mut stage = RegistrationStage::new(cell(&config), Vec::new(), None).unwrap();
    let arm = other_arm(&config, 0);
    stage.on_model(&arm).unwrap();
    let t = stage.on_joints(&sample(&home, 1), 1);
    let with_arm = Cell {
        digitizer: dynreg_messages::model::chain_from_model(&arm).unwrap(),
        ..cell(&config)
    };
    let expected = with_arm.T_D0_implant(&home).unwrap();
    let nominal = cell(&config).T_D0_implant(&home).unwrap();
    let got = pose::from_rows(&t.T_D0_implant).unwrap();
    assert!(pose::translation_distance_mm(&got, &expected) < 1e-9);
    // The 0.5 mm of the arm's own calibration shows at the jaw.
    assert!(pose::translation_distance_mm(&got, &nominal) > 0.1);
}

#[test]
fn a_registration_is_applied_only_with_the_model_it_was_captured_with() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("registration.json");
    let home = config.digitizer_home_rad();
    let id = {
        let mut stage = stage_with(&config, Vec::new(), Some(store.clone()));
        stage.on_joints(&sample(&home, 1), 1);
        stage.on_feedback(&robot_feedback(&config));
        registered_id(register(&mut stage))
    };
    // Restarted with another arm on the cable: the saved relation is not applied.
    let mut restarted = RegistrationStage::new(cell(&config), Vec::new(), Some(store)).unwrap();
    restarted.set_capture_limits(CaptureLimits {
        still_ns: 0,
        ..CaptureLimits::default()
    });
    assert_eq!(restarted.registration_id(), id);
    let arm = other_arm(&config, 5);
    restarted.on_model(&arm).unwrap();
    let mut s = sample(&home, 1);
    s.header.session = 5;
    let t = restarted.on_joints(&s, 1);
    assert!(!TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    let configured_id = configured_model(&config, 0).model_id;
    assert_eq!(
        restarted.last_refusal(),
        Some(Refusal::ModelMismatch {
            registered: Some(configured_id),
            current: arm.model_id
        })
    );
    assert!(
        restarted
            .last_refusal()
            .unwrap()
            .to_string()
            .contains("register again")
    );
    // Registering again with this arm applies.
    restarted.on_feedback(&robot_feedback(&config));
    registered_id(register(&mut restarted));
    let t = restarted.on_joints(&s, 2);
    assert!(TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
}

#[test]
fn register_is_refused_while_the_gate_tracks_and_nothing_changes() {
    let config = config();
    let mut stage = ready_stage(&config);
    let first = registered_id(register(&mut stage));
    stage.on_command(&gate_command(GateState::Tracking, first), NOW - MS);
    assert!(stage.gate_view(NOW).is_tracking());
    // The jaw moved: a capture now would give another relation, under a following robot.
    let mut moved = config.digitizer_home_rad();
    moved[0] += 0.02;
    stage.on_joints(&sample(&moved, 2), 2);
    let reply = register(&mut stage);
    assert_eq!(
        reply,
        Reply::Tracking {
            armed_registration: first
        }
    );
    let wire = reply.to_wire(stage.registration_id());
    assert_eq!(
        (wire.accepted, ReplyCode::from_code(wire.code)),
        (0, Some(ReplyCode::Tracking))
    );
    assert_eq!(stage.registration_id(), first, "the registration changed");
    let t = stage.on_joints(&sample(&moved, 3), 3);
    assert_eq!(t.registration_id, first);
}

#[test]
fn register_is_accepted_while_the_gate_is_disarmed_or_holding() {
    let config = config();
    for state in [GateState::Disarmed, GateState::Holding, GateState::Faulted] {
        let mut stage = ready_stage(&config);
        stage.on_command(&gate_command(state, 0), NOW - MS);
        assert!(!stage.gate_view(NOW).is_tracking(), "{state}");
        let reply = register(&mut stage);
        assert_eq!(reply.code(), ReplyCode::Registered, "{state}: {reply}");
    }
}

#[test]
fn an_unknown_or_stale_gate_state_is_not_tracking() {
    let config = config();
    // Nothing heard from the gate (not running, or registration just restarted).
    let mut stage = ready_stage(&config);
    assert_eq!(stage.gate_view(NOW), GateView::Unknown);
    assert_eq!(register(&mut stage).code(), ReplyCode::Registered);

    // The gate's last word was "tracking", but it has been silent for the fresh bound: the
    // gate re-arms only the registration an operator names, so a capture is safe.
    let mut stage = ready_stage(&config);
    let heard = NOW - GATE_STATE_FRESH_NS;
    stage.on_command(&gate_command(GateState::Tracking, 7), heard);
    assert_eq!(stage.gate_view(NOW), GateView::Unknown);
    assert!(stage.gate_view(NOW - 1).is_tracking());
    assert_eq!(register_at(&mut stage, NOW - 1).code(), ReplyCode::Tracking);
    assert_eq!(register_at(&mut stage, NOW).code(), ReplyCode::Registered);
}

#[test]
fn the_newest_command_decides() {
    let config = config();
    let mut stage = ready_stage(&config);
    stage.on_command(&gate_command(GateState::Tracking, 7), NOW - 3 * MS);
    stage.on_command(&gate_command(GateState::Holding, 7), NOW - 2 * MS);
    assert_eq!(register(&mut stage).code(), ReplyCode::Registered);
    stage.on_command(&gate_command(GateState::Tracking, 7), NOW - MS);
    assert_eq!(register(&mut stage).code(), ReplyCode::Tracking);
    // A state code this build does not know is not "tracking" (and not a panic).
    let mut odd = gate_command(GateState::Tracking, 7);
    odd.state = 99;
    stage.on_command(&odd, NOW);
    assert_eq!(
        stage.gate_view(NOW),
        GateView::Known {
            state: None,
            registration_id: 7,
            age_ns: 0
        }
    );
    assert_eq!(register(&mut stage).code(), ReplyCode::Registered);
}

#[test]
fn requests_of_the_gate_and_unknown_codes_are_refused_by_type() {
    let config = config();
    let mut stage = ready_stage(&config);
    let ask = |stage: &mut RegistrationStage, op: u32| {
        stage.control(
            &ControlRequest {
                op,
                ..Default::default()
            },
            NOW,
            0,
        )
    };
    assert_eq!(
        ask(&mut stage, ControlOp::Arm.code()),
        Reply::WrongService(ControlOp::Arm)
    );
    assert_eq!(ask(&mut stage, 999), Reply::UnknownRequest(999));
    assert_eq!(
        ask(&mut stage, ControlOp::Query.code()),
        Reply::Report(None)
    );
    assert_eq!(
        ask(&mut stage, ControlOp::PlanStep.code()),
        Reply::NotRegistered
    );
    let id = registered_id(register(&mut stage));
    match ask(&mut stage, ControlOp::Query.code()) {
        Reply::Report(Some(s)) => {
            assert_eq!((s.id, s.plan_step, s.reloaded), (id, 0, false));
        }
        other => panic!("{other}"),
    }
    for refusal in [
        Reply::WrongService(ControlOp::Arm),
        Reply::UnknownRequest(999),
        Reply::Tracking {
            armed_registration: 1,
        },
        Reply::CaptureRefused(CaptureRefusal::NoRobotPose),
        Reply::CaptureRefused(CaptureRefusal::JawMoving {
            still_ns: 0,
            needed_ns: 200 * MS,
            still_mm: 1.0,
            still_deg: 1.0,
        }),
        Reply::StoreFailed("x".into()),
    ] {
        let wire = refusal.to_wire(id);
        assert_eq!(wire.accepted, 0, "{refusal}");
        assert!(!ReplyCode::from_code(wire.code).unwrap().is_accepted());
        assert_eq!(wire.message.as_str(), refusal.to_string());
    }
}

#[test]
fn a_capture_that_cannot_be_saved_is_refused_and_not_used() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    // The store's folder does not exist: nothing to reload, and the save fails.
    let store = dir.path().join("missing").join("registration.json");
    let mut stage = stage_with(&config, Vec::new(), Some(store));
    stage.on_joints(&sample(&config.digitizer_home_rad(), 1), 1);
    stage.on_feedback(&robot_feedback(&config));
    let reply = register(&mut stage);
    assert!(matches!(reply, Reply::StoreFailed(_)), "{reply}");
    assert_eq!(stage.registration_id(), 0);
}

#[test]
fn no_registered_target_while_a_calibration_was_measured_with_another_arm() {
    let config = config();
    let home = config.digitizer_home_rad();
    let configured_id = configured_model(&config, 0).model_id;
    let mut stage = ready_stage(&config);
    registered_id(register(&mut stage));
    // A base calibration measured with this arm's model: applied.
    stage.set_calibration_models(vec![("cell.T_D0_M0", configured_id)]);
    let t = stage.on_joints(&sample(&home, 2), 2);
    assert!(TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    // Another arm on the cable (its own table): the base calibration is not this arm's.
    let arm = other_arm(&config, 5);
    stage.on_model(&arm).unwrap();
    let mut s = sample(&home, 3);
    s.header.session = 5;
    let t = stage.on_joints(&s, 3);
    assert!(!TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    assert_eq!(t.registration_id, 0);
    assert_eq!(
        stage.last_refusal(),
        Some(Refusal::CalibrationModel {
            key: "cell.T_D0_M0",
            calibrated: configured_id,
            current: arm.model_id,
        })
    );
    let said = stage.last_refusal().unwrap().to_string();
    assert!(said.contains("T_D0_M0 model") && said.len() <= 64, "{said}");
}

/// A feedback read at `t_ns` by an output in `status`.
fn feedback_at(config: &CellConfig, status: OutputStatus, t_ns: u64) -> Feedback {
    Feedback {
        status: status.code(),
        t_feedback_ns: t_ns,
        ..robot_feedback(config)
    }
}

fn refusal(reply: Reply) -> CaptureRefusal {
    match reply {
        Reply::CaptureRefused(why) => why,
        other => panic!("not a capture refusal: {other}"),
    }
}

#[test]
fn register_refuses_a_robot_pose_from_a_lost_link_or_too_old() {
    let config = config();
    // The link was lost 850 ms ago: the output still reports the last pose it read.
    let mut stage = ready_stage(&config);
    stage.on_feedback(&feedback_at(
        &config,
        OutputStatus::LinkLost,
        NOW - 850 * MS,
    ));
    let reply = register(&mut stage);
    assert_eq!(reply.code(), ReplyCode::RobotPoseStale);
    assert_eq!(reply.to_wire(0).accepted, 0);
    assert_eq!(
        reply.to_string(),
        "not captured: robot pose 850 ms old (bound 200 ms); output status link-lost"
    );
    assert_eq!(stage.registration_id(), 0);
    // A fresh read, but the output is reconnecting or the controller reported an error.
    for status in [
        OutputStatus::Connecting,
        OutputStatus::ControllerError,
        OutputStatus::LinkLost,
        OutputStatus::Idle,
    ] {
        stage.on_feedback(&feedback_at(&config, status, NOW - MS));
        let why = refusal(register(&mut stage));
        assert_eq!(
            why,
            CaptureRefusal::RobotPoseStale {
                age_ns: Some(MS),
                limit_ns: 200 * MS,
                status: status.code()
            },
            "{status}"
        );
    }
    // Connected, but the pose was read longer ago than the bound.
    stage.on_feedback(&feedback_at(&config, OutputStatus::Ok, NOW - 201 * MS));
    assert_eq!(register(&mut stage).code(), ReplyCode::RobotPoseStale);
    // Unstamped, or stamped in the future (a lie): no age.
    for t in [0, NOW + 50 * MS] {
        stage.on_feedback(&feedback_at(&config, OutputStatus::Ok, t));
        let why = refusal(register(&mut stage));
        assert!(
            matches!(why, CaptureRefusal::RobotPoseStale { age_ns: None, .. }),
            "{why:?}"
        );
    }
    // The newest feedback carries no pose (the one before did).
    stage.on_feedback(&Feedback {
        pose_valid: 0,
        ..feedback_at(&config, OutputStatus::Ok, NOW)
    });
    assert_eq!(register(&mut stage).code(), ReplyCode::RobotPoseStale);
    // Connected and fresh: accepted.
    stage.on_feedback(&feedback_at(&config, OutputStatus::Ok, NOW - 200 * MS));
    registered_id(register(&mut stage));
}

#[test]
fn register_refuses_a_stale_flagged_or_unmodelled_digitizer_sample() {
    let config = config();
    let home = config.digitizer_home_rad();
    let mut stage = ready_stage(&config);
    // The newest sample was read 60 ms ago (the digitizer stopped).
    let mut s = sample(&home, 2);
    s.header.timeline.t_sample_ns = NOW - 60 * MS;
    stage.on_joints(&s, 1);
    let reply = register(&mut stage);
    assert_eq!(reply.code(), ReplyCode::DigitizerStale);
    assert_eq!(
        reply.to_string(),
        "not captured: digitizer sample 60 ms old (bound 50 ms)"
    );
    // Unstamped, or in the future.
    for t in [0, NOW + 10 * MS] {
        s.header.timeline.t_sample_ns = t;
        stage.on_joints(&s, 1);
        assert_eq!(
            refusal(register(&mut stage)),
            CaptureRefusal::SampleOld {
                age_ns: None,
                limit_ns: 50 * MS
            }
        );
    }
    // Fresh but flagged (the gate would hold on it too).
    let mut s = sample(&home, 3);
    s.quality = dynreg_messages::SampleQuality::DEVICE_STALE.bits();
    stage.on_joints(&s, 1);
    let reply = register(&mut stage);
    assert_eq!(reply.code(), ReplyCode::DigitizerDegraded);
    assert_eq!(
        reply.to_string(),
        "not captured: digitizer sample flagged device-stale"
    );
    // Fresh, unflagged, but from a session whose model is not known: no jaw pose.
    let mut s = sample(&home, 4);
    s.header.session = 9;
    stage.on_joints(&s, 1);
    assert_eq!(refusal(register(&mut stage)), CaptureRefusal::SampleInvalid);
    // Not finite.
    let mut s = sample(&home, 5);
    s.q_rad[1] = f64::NAN;
    stage.on_joints(&s, 1);
    assert_eq!(register(&mut stage).code(), ReplyCode::DigitizerDegraded);
    assert_eq!(stage.registration_id(), 0);
    // A good sample again: accepted.
    stage.on_joints(&sample(&home, 6), 1);
    registered_id(register(&mut stage));
}

#[test]
fn register_is_refused_while_the_jaw_moves() {
    let config = config();
    let home = config.digitizer_home_rad();
    // The shipped bounds: still within 1 mm and 1 degree for 200 ms.
    let mut stage = RegistrationStage::new(cell(&config), Vec::new(), None).unwrap();
    stage.on_model(&configured_model(&config, 0)).unwrap();
    stage.on_feedback(&robot_feedback(&config));
    let at = |q: &[f64], k: u64, t_ns: u64| {
        let mut s = sample(q, k);
        s.header.timeline.t_sample_ns = t_ns;
        s
    };
    // One sample: still for 0 ms.
    stage.on_joints(&at(&home, 0, NOW), 1);
    assert_eq!(
        refusal(register(&mut stage)),
        CaptureRefusal::JawMoving {
            still_ns: 0,
            needed_ns: 200 * MS,
            still_mm: 1.0,
            still_deg: 1.0
        }
    );
    // The jaw moves for 400 ms (its first joint turns 0.5 degrees every 5 ms: more than
    // 1 mm at the jaw each time).
    let t0 = NOW + 5 * MS;
    let mut q = home.clone();
    for k in 0..80 {
        q[0] = home[0] + (0.5 * k as f64).to_radians();
        stage.on_joints(&at(&q, k, t0 + k * 5 * MS), 1);
    }
    let t_moved = t0 + 79 * 5 * MS;
    stage.on_feedback(&feedback_at(&config, OutputStatus::Ok, t_moved));
    let first = cell(&config).T_D0_implant(&home).unwrap();
    let last = cell(&config).T_D0_implant(&q).unwrap();
    let mut before = q.clone();
    before[0] -= 0.5f64.to_radians();
    let before = cell(&config).T_D0_implant(&before).unwrap();
    assert!(pose::translation_distance_mm(&before, &last) > 1.0);
    assert!(pose::translation_distance_mm(&first, &last) > 5.0);
    let why = refusal(register_at(&mut stage, t_moved));
    assert!(matches!(why, CaptureRefusal::JawMoving { still_ns, .. } if still_ns < 200 * MS));
    assert_eq!(
        register_at(&mut stage, t_moved).code(),
        ReplyCode::JawMoving
    );
    assert!(
        register_at(&mut stage, t_moved)
            .to_string()
            .starts_with("not captured: jaw moving: still (within 1 mm, 1 deg) for "),
    );
    // Then it stays (noise of 0.001 degrees) for 195 ms: still not enough.
    let mut t = t_moved;
    for k in 0..39 {
        t += 5 * MS;
        let mut n = q.clone();
        n[1] += (0.001 * (k % 2) as f64).to_radians();
        stage.on_joints(&at(&n, 100 + k, t), 1);
    }
    assert_eq!(register_at(&mut stage, t).code(), ReplyCode::JawMoving);
    stage.on_feedback(&feedback_at(&config, OutputStatus::Ok, t + 5 * MS));
    // 5 ms more and it has been still for 200 ms: accepted, with a fresh robot pose.
    t += 5 * MS;
    stage.on_joints(&at(&q, 200, t), 1);
    registered_id(register_at(&mut stage, t));
    // A gap in the samples longer than the sample bound starts the stillness again.
    let mut stage2 = RegistrationStage::new(cell(&config), Vec::new(), None).unwrap();
    stage2.on_model(&configured_model(&config, 0)).unwrap();
    stage2.on_joints(&at(&home, 0, NOW - 300 * MS), 1);
    stage2.on_joints(&at(&home, 1, NOW), 1);
    stage2.on_feedback(&robot_feedback(&config));
    assert_eq!(register(&mut stage2).code(), ReplyCode::JawMoving);
}
