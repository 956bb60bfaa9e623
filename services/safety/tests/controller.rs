//! A controller error latches (only an operator's `reset` clears it, and only once the output
//! is `ok` again); only live data is tracked: a synthetic source (`sim`, `replay`) moves only
//! the null output or a controller the configuration names as simulated, and a change of
//! acquisition session or source while armed disarms.

mod common;

use common::*;
use dynreg_kinematics::pose::to_rows;
use dynreg_messages::{
    ControlOp, Feedback, GateState, OutputMode, OutputStatus, Reasons, ReplyCode, Source,
};
use dynreg_safety::gate::{GateReply, PersistingCause};

/// A status-only feedback with the robot's pose, from an output in `mode`.
fn feedback(rig: &mut Rig, mode: OutputMode, status: OutputStatus, hresult: i32) {
    let robot = rig.robot;
    rig.publish(Feedback {
        output_mode: mode.code(),
        status: status.code(),
        hresult,
        pose_valid: 1,
        T_D0_D6_actual: to_rows(&robot),
        q_actual_rad: [f64::NAN; 6],
        t_feedback_ns: rig.now,
        reference_valid: 1,
        T_D0_D6_reference: to_rows(&robot),
        ..Feedback::default()
    });
}

/// The next target of the rig's stream, claiming `source`.
fn sample_from(rig: &mut Rig, source: Source) -> dynreg_safety::gate::Decision {
    let mut t = rig.stream.next(rig.now + PERIOD);
    t.header.source = source.code();
    rig.send(&t)
}

#[test]
fn a_controller_error_faults_in_every_state_and_only_reset_clears_it() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.move_jaw([5.0, 0.0, 0.0], 10);
    rig.mirror = false;
    feedback(
        &mut rig,
        OutputMode::Slave,
        OutputStatus::ControllerError,
        0x8007_0005u32 as i32,
    );
    let d = rig.sample();
    assert_eq!(d.state(), GateState::Faulted, "{}", d.reasons());
    assert!(d.reasons().contains(Reasons::CONTROLLER_ERROR));
    assert!(!d.motion_allowed(), "a controller error moves nothing");
    assert!(
        rig.gate.summary(rig.now).contains("0x80070005"),
        "{}",
        rig.gate.summary(rig.now)
    );

    // The output is still in error: reset is refused naming why; arm is refused.
    let out = rig.control(ControlOp::Reset, 0);
    match &out {
        GateReply::CausePersists { causes } => assert!(
            causes.contains(&PersistingCause::ControllerNotOk {
                status: Some(OutputStatus::ControllerError.code())
            }),
            "{out}"
        ),
        other => panic!("reset with the output in error: {other}"),
    }
    assert_eq!(rig.control(ControlOp::Arm, 0).code(), ReplyCode::Faulted);

    // The output reconnects and is ok: nothing resumes by itself, for a second of samples.
    feedback(&mut rig, OutputMode::Slave, OutputStatus::Ok, 0);
    rig.mirror = true;
    for _ in 0..500 {
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Faulted, "{}", d.reasons());
        assert!(!d.motion_allowed());
    }
    let out = rig.control(ControlOp::Reset, 0);
    assert!(
        matches!(out, GateReply::Reset { cleared } if cleared.contains(Reasons::CONTROLLER_ERROR)),
        "{out}"
    );
    assert_eq!(rig.sample().state(), GateState::Disarmed, "reset disarms");
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");
    let d = rig.samples(3);
    assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
}

#[test]
fn a_controller_error_while_disarmed_latches_too() {
    let cfg = config();
    let mut rig = Rig::new(&cfg);
    rig.samples(10);
    assert_eq!(rig.state(), GateState::Disarmed);
    feedback(
        &mut rig,
        OutputMode::Variable,
        OutputStatus::ControllerError,
        0,
    );
    assert_eq!(rig.sample().state(), GateState::Faulted);
    assert_eq!(rig.control(ControlOp::Arm, 0).code(), ReplyCode::Faulted);
}

#[test]
fn a_plain_link_loss_holds_and_resumes_without_reset() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.mirror = false;
    feedback(&mut rig, OutputMode::Slave, OutputStatus::LinkLost, 0);
    let d = rig.sample();
    assert_eq!(d.state(), GateState::Holding, "{}", d.reasons());
    assert!(!d.reasons().contains(Reasons::CONTROLLER_ERROR));
    feedback(&mut rig, OutputMode::Slave, OutputStatus::Ok, 0);
    rig.mirror = true;
    let d = rig.samples(3);
    assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
}

#[test]
fn synthetic_samples_never_arm_or_move_a_real_controller() {
    for source in [Source::Sim, Source::Replay] {
        let cfg = config();
        let mut rig = Rig::new(&cfg);
        rig.mirror = false;
        feedback(&mut rig, OutputMode::Variable, OutputStatus::Ok, 0);
        for _ in 0..10 {
            let d = sample_from(&mut rig, source);
            assert!(d.reasons().contains(Reasons::NOT_LIVE_SOURCE), "{source}");
        }
        feedback(&mut rig, OutputMode::Variable, OutputStatus::Ok, 0);
        let out = rig.control(ControlOp::Arm, 0);
        assert_eq!(out.code(), ReplyCode::NotLiveSource, "{source}: {out}");
        assert!(out.to_string().contains(source.name()), "{out}");
        // An unknown source code is not live either.
        let mut t = rig.stream.next(rig.now + PERIOD);
        t.header.source = 77;
        assert!(rig.send(&t).reasons().contains(Reasons::NOT_LIVE_SOURCE));
    }
}

#[test]
fn synthetic_samples_are_tracked_by_the_null_output_or_a_simulated_controller() {
    // The null output (as the feedback says): nothing reaches a robot.
    let cfg = config();
    let mut rig = Rig::new(&cfg);
    rig.mirror = false;
    feedback(&mut rig, OutputMode::Null, OutputStatus::Ok, 0);
    for _ in 0..10 {
        let d = sample_from(&mut rig, Source::Sim);
        assert!(!d.reasons().contains(Reasons::NOT_LIVE_SOURCE));
    }
    feedback(&mut rig, OutputMode::Null, OutputStatus::Ok, 0);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");

    // A controller the configuration names as simulated.
    let mut rig = Rig::new(&cfg);
    rig.gate.allow_synthetic(true);
    rig.mirror = false;
    feedback(&mut rig, OutputMode::Slave, OutputStatus::Ok, 0);
    for _ in 0..10 {
        sample_from(&mut rig, Source::Replay);
    }
    feedback(&mut rig, OutputMode::Slave, OutputStatus::Ok, 0);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");
}

#[test]
fn a_replay_swapped_in_while_armed_disarms_and_is_never_tracked_by_a_real_controller() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.move_jaw([5.0, 0.0, 0.0], 10);
    // The output is a real controller from here on.
    rig.mirror = false;
    feedback(&mut rig, OutputMode::Variable, OutputStatus::Ok, 0);
    rig.stream.session = 0x2E9A1;
    rig.stream.seq = 0;
    let d = sample_from(&mut rig, Source::Replay);
    assert_eq!(d.state(), GateState::Disarmed, "{}", d.reasons());
    assert!(
        d.reasons()
            .contains(Reasons::NEW_SESSION | Reasons::NOT_LIVE_SOURCE)
    );
    assert!(!d.motion_allowed());
    assert!(
        rig.gate.summary(rig.now).contains("replay"),
        "{}",
        rig.gate.summary(rig.now)
    );
    // However still the replayed jaw looks, nothing moves; arming is refused.
    for _ in 0..500 {
        let d = sample_from(&mut rig, Source::Replay);
        assert!(!d.motion_allowed(), "{}", d.reasons());
        if rig.now.is_multiple_of(10 * MS) {
            feedback(&mut rig, OutputMode::Variable, OutputStatus::Ok, 0);
        }
    }
    feedback(&mut rig, OutputMode::Variable, OutputStatus::Ok, 0);
    assert_eq!(
        rig.control(ControlOp::Arm, 0).code(),
        ReplyCode::NotLiveSource
    );
}

#[test]
fn a_new_source_within_one_session_disarms_as_a_swap() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    let d = sample_from(&mut rig, Source::Sim);
    assert_eq!(d.state(), GateState::Disarmed, "{}", d.reasons());
    assert!(d.reasons().contains(Reasons::NEW_SESSION));
}
