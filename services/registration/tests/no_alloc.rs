//! `on_joints`, `on_feedback` and `on_command` allocate nothing once registered: a counting
//! global allocator watches a tracking stream (the jaw moving, compensation on as shipped).

use dynreg_testkit::alloc::{Counting, allocations};
use std::path::Path;

use dynreg_config::CellConfig;
use dynreg_kinematics::pose;
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{
    Command, ControlOp, ControlRequest, Feedback, GateState, JointSample, ModelOrigin,
    OutputStatus, TargetFlags,
};
use dynreg_registration::capture::CaptureLimits;
use dynreg_registration::registration::Cell;
use dynreg_registration::reply::Reply;
use dynreg_registration::stage::RegistrationStage;

#[global_allocator]
static GLOBAL: Counting = Counting;

const MS: u64 = 1_000_000;
const PERIOD: u64 = 2 * MS;

#[test]
fn the_sample_path_does_not_allocate() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    let config = CellConfig::load(&path).expect("shipped config");
    let cell = Cell {
        digitizer: config.digitizer_chain(),
        T_D0_M0: config.cell.T_D0_M0.pose(),
        T_M6_implant: config.cell.T_M6_implant.pose(),
        T_D6_tool: config.cell.T_D6_tool.pose(),
    };
    let plan = config
        .plan
        .steps
        .iter()
        .map(|s| (s.name.clone(), s.T_implant_tool()))
        .collect();
    let mut stage = RegistrationStage::new(cell, plan, None).unwrap();
    stage.set_capture_limits(CaptureLimits {
        still_ns: 0,
        ..CaptureLimits::default()
    });
    stage.set_compensation(dynreg_registration::compensation::Compensation::from_config(&config));
    let mut model = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    model.header.session = 7;
    stage.on_model(&model).unwrap();

    let mut now = 10_000 * MS;
    let q0 = [0.2, 0.9, -1.1, 0.4, 0.6, 0.1];
    let sample = |k: u64, now: u64| {
        let mut s = JointSample::default();
        s.header.seq = k + 1;
        s.header.session = 7;
        s.header.timeline.t_sample_ns = now;
        s.n_joints = 6;
        s.q_rad[..6].copy_from_slice(&q0);
        // The jaw moves: a slow wobble of the first two joints.
        s.q_rad[0] += 0.02 * (k as f64 * 0.01).sin();
        s.q_rad[1] += 0.01 * (k as f64 * 0.013).cos();
        s
    };
    let flange = config.robot_chain().fk(&config.robot_home_rad()).unwrap();
    let feedback = |now: u64| Feedback {
        pose_valid: 1,
        T_D0_D6_actual: pose::to_rows(&flange),
        status: OutputStatus::Ok.code(),
        t_feedback_ns: now,
        ..Feedback::default()
    };
    // Registered from the first sample, then warmed up.
    stage.on_joints(&sample(0, now), now);
    stage.on_feedback(&feedback(now));
    let reply = stage.control(
        &ControlRequest {
            op: ControlOp::Register.code(),
            token: 1,
            ..Default::default()
        },
        now,
        0,
    );
    assert!(matches!(reply, Reply::Registered(_)), "{reply}");
    let id = stage.registration_id();
    let command = Command {
        state: GateState::Tracking.code(),
        registration_id: id,
        ..Command::default()
    };
    let mut k = 1;
    let step = |stage: &mut RegistrationStage, now: &mut u64, k: &mut u64| {
        *now += PERIOD;
        stage.on_feedback(&feedback(*now));
        stage.on_command(&command, *now);
        let t = stage.on_joints(&sample(*k, *now), *now);
        *k += 1;
        t
    };
    for _ in 0..500 {
        step(&mut stage, &mut now, &mut k);
    }
    let before = allocations();
    let mut registered = 0;
    for _ in 0..2000 {
        let t = step(&mut stage, &mut now, &mut k);
        registered += usize::from(TargetFlags(t.flags).contains(TargetFlags::REGISTERED));
    }
    let allocated = allocations() - before;
    assert_eq!(registered, 2000, "every target registered");
    assert_eq!(
        allocated, 0,
        "the per-sample path allocated {allocated} times"
    );
}
