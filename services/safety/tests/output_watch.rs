//! The gate watches the output: a silent output or one that is not `ok` holds the gate
//! (`output-lost`) within `output_timeout_ms`; when it is back, tracking resumes only through
//! a bounded approach from the output's reference pose; a refused command re-seats the gate
//! there too (`output-refused`) until a later command reaches the wire. Arming needs a fresh
//! robot pose; a silent output is not a robot at rest for `reset`.

mod common;

use common::*;
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::to_rows;
use dynreg_messages::{
    ControlOp, Feedback, GateState, OutputRefusal, OutputStatus, Reasons, ReplyCode,
};
use dynreg_safety::gate::{GateReply, PersistingCause, PoseUnknown};

/// Every consecutive pair of `poses` within one step.
fn assert_bounded(poses: &[Pose], what: &str) {
    let cfg = config();
    for (k, w) in poses.windows(2).enumerate() {
        let (mm, rad) = dist(&w[0], &w[1]);
        assert!(
            mm <= cfg.max_step_mm + 1e-9 && rad <= cfg.max_step_deg.to_radians() + 1e-12,
            "{what}: step {k} is {mm:.3} mm / {:.3} deg",
            rad.to_degrees()
        );
    }
}

fn motion_poses(log: &[dynreg_safety::gate::Decision]) -> Vec<Pose> {
    log.iter()
        .filter(|d| d.motion_allowed())
        .map(|d| pose_of(&d.command.T_D0_D6))
        .collect()
}

#[test]
fn a_silent_output_holds_within_the_timeout_and_tracking_resumes_from_where_it_measures() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.move_jaw([10.0, 0.0, 0.0], 20);
    assert_eq!(rig.state(), GateState::Tracking);

    // The output stops (SIGSTOP): the last feedback answered the last command.
    rig.mute = true;
    let lost_at = rig.now;
    let before = rig.log.len();
    let held_at = (1..200)
        .find_map(|_| {
            let d = rig.move_jaw([10.0, 0.0, 0.0], 1);
            (d.state() != GateState::Tracking).then_some((rig.now, d))
        })
        .expect("the gate leaves tracking");
    let (t, d) = held_at;
    assert_eq!(d.state(), GateState::Holding);
    assert!(
        d.reasons().contains(Reasons::OUTPUT_LOST),
        "{}",
        d.reasons()
    );
    let timeout = (cfg.output_timeout_ms * 1e6) as u64;
    assert!(
        t - lost_at >= timeout && t - lost_at <= timeout + PERIOD,
        "left tracking {} ms after the output's last feedback",
        (t - lost_at) as f64 * 1e-6
    );
    // While it is away the gate holds one pose, whatever the jaw does (3 mm more).
    rig.move_jaw([10.0, 0.0, 0.0], 150);
    let held: Vec<_> = rig.log[before..]
        .iter()
        .filter(|d| d.state() == GateState::Holding)
        .map(|d| d.command.T_D0_D6)
        .collect();
    assert!(held.len() > 100 && held.windows(2).all(|w| w[0] == w[1]));
    assert_eq!(rig.state(), GateState::Holding);

    // It comes back (SIGCONT): the gate re-seats where the output measures from, then
    // approaches the target (3 mm away) in bounded steps.
    let sent_before = rig.sent.len();
    rig.mute = false;
    let back = rig.log.len();
    let n = rig
        .until(2000, |d| {
            d.state() == GateState::Tracking && !d.reasons().contains(Reasons::APPROACHING)
        })
        .expect("tracking resumes");
    assert!(n > 10, "resumed after {n} samples: no approach");
    let (reseats, at) = rig.gate.reseats();
    assert_eq!(reseats, 1);
    let at = pose_of(&at.expect("re-seated"));
    assert!(
        rig.log[back..]
            .iter()
            .any(|d| d.reasons().contains(Reasons::APPROACHING))
    );
    // The output's first word after the stall is its idle feedback: it measures from the
    // last pose it sent before it stopped.
    assert!(
        dist(&at, &rig.sent[sent_before - 1]).0 < 1e-9,
        "re-seated at the output's reference"
    );
    let mut after = vec![at];
    after.extend(motion_poses(&rig.log[back..]));
    assert_bounded(&after, "after the return");
    let mut wire = vec![rig.sent[sent_before - 1]];
    wire.extend_from_slice(&rig.sent[sent_before..]);
    assert_bounded(&wire, "on the wire");
}

#[test]
fn a_restarted_output_reads_the_robot_elsewhere_the_gate_approaches_from_there() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.samples(10);
    let safe = rig.commanded();
    // kill -9: silence; the restarted output connects, then reads the robot 3 mm off.
    rig.mute = true;
    rig.samples(100);
    assert!(rig.reasons().contains(Reasons::OUTPUT_LOST));
    rig.mute = false;
    rig.mirror = false;
    rig.feedback_status(OutputStatus::Connecting);
    let d = rig.sample();
    assert_eq!(d.state(), GateState::Holding);
    assert!(d.reasons().contains(Reasons::OUTPUT_LOST));
    assert_eq!(d.command.T_D0_D6, to_rows(&safe), "holds where it was");
    let mut actual = safe;
    actual.translation.vector.z += 3.0;
    rig.feedback_pose(&actual, OutputStatus::Ok);
    rig.mirror = true;
    let back = rig.log.len();
    rig.until(2000, |d| {
        d.state() == GateState::Tracking && !d.reasons().contains(Reasons::APPROACHING)
    })
    .expect("tracking resumes");
    let first = &rig.log[back];
    assert!(
        first.reasons().contains(Reasons::APPROACHING),
        "{}",
        first.reasons()
    );
    let mut after = vec![actual];
    after.extend(motion_poses(&rig.log[back..]));
    assert_bounded(&after, "from the actual pose");
    assert!(dist(&rig.commanded(), &rig.stream.flange()).0 < 1e-6);
}

#[test]
fn every_status_but_ok_holds_with_output_lost() {
    // (controller-error faults instead: tests/controller.rs.)
    for status in [
        OutputStatus::Idle,
        OutputStatus::Connecting,
        OutputStatus::LinkLost,
    ] {
        let mut rig = Rig::tracking(&config());
        rig.mirror = false;
        let robot = rig.robot;
        rig.feedback_pose(&robot, status);
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Holding, "{status}");
        assert!(d.reasons().contains(Reasons::OUTPUT_LOST), "{status}");
        // link-lost and controller-error are also failures (output-fault).
        let fault = matches!(
            status,
            OutputStatus::LinkLost | OutputStatus::ControllerError
        );
        assert_eq!(
            d.reasons().contains(Reasons::OUTPUT_FAULT),
            fault,
            "{status}"
        );
        // More not-ok feedback keeps it lost; ok with a pose brings it back.
        rig.feedback_pose(&robot, status);
        assert_eq!(rig.sample().state(), GateState::Holding);
        rig.feedback_pose(&robot, OutputStatus::Ok);
        rig.mirror = true;
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Tracking, "{status}: {}", d.reasons());
    }
}

#[test]
fn a_refusal_reseats_at_the_reference_and_every_command_after_is_a_step_from_it() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.move_jaw([10.0, 0.0, 0.0], 20);
    // The output refuses: after a reconnect it measures from the robot's actual pose, 2 mm
    // from what the gate commanded.
    let mut reference = rig.commanded();
    reference.translation.vector.y += 2.0;
    rig.robot = reference;
    let last = rig.last.expect("a command").command;
    rig.publish(Feedback {
        header: last.header,
        status: OutputStatus::Ok.code(),
        pose_valid: 1,
        T_D0_D6_actual: to_rows(&reference),
        q_actual_rad: [f64::NAN; 6],
        t_feedback_ns: rig.now,
        command_count: last.command_count,
        refusal: OutputRefusal::StepFromActual.code(),
        reference_valid: 1,
        T_D0_D6_reference: to_rows(&reference),
        ..Feedback::default()
    });
    let back = rig.log.len();
    // The first decision holds at the reference; its command reaches the wire; the gate
    // approaches the target from there.
    let d = rig.move_jaw([10.0, 0.0, 0.0], 1);
    assert_eq!(d.state(), GateState::Holding);
    assert!(
        d.reasons().contains(Reasons::OUTPUT_REFUSED),
        "{}",
        d.reasons()
    );
    assert!(dist(&pose_of(&d.command.T_D0_D6), &reference).0 < 1e-9);
    let d = rig.move_jaw([10.0, 0.0, 0.0], 1);
    assert!(
        !d.reasons().contains(Reasons::OUTPUT_REFUSED),
        "{}",
        d.reasons()
    );
    assert_eq!(d.state(), GateState::Tracking);
    assert!(
        d.reasons().contains(Reasons::APPROACHING),
        "{}",
        d.reasons()
    );
    rig.until(2000, |d| !d.reasons().contains(Reasons::APPROACHING))
        .expect("the approach ends");
    let mut after = vec![reference];
    after.extend(motion_poses(&rig.log[back..]));
    assert_bounded(&after, "after the refusal");
    assert_eq!(rig.gate.reseats().0, 1);
}

#[test]
fn refusals_hold_until_a_command_after_the_reseat_reaches_the_wire() {
    let mut rig = Rig::tracking(&config());
    rig.move_jaw([10.0, 0.0, 0.0], 10);
    // Three commands in a row refused: each refusal re-seats; nothing moves meanwhile.
    rig.refuse_next = 3;
    let sent = rig.sent.len();
    let robot = rig.robot;
    let mut refused_states = Vec::new();
    for _ in 0..4 {
        let d = rig.move_jaw([10.0, 0.0, 0.0], 1);
        refused_states.push((d.state(), d.reasons().contains(Reasons::OUTPUT_REFUSED)));
    }
    // Tracking (refused), then holding at the reference while the refusals come in, then
    // the hold at the reference is sent and confirmed.
    assert_eq!(refused_states[0], (GateState::Tracking, false));
    assert!(
        refused_states[1..3]
            .iter()
            .all(|s| *s == (GateState::Holding, true))
    );
    assert_eq!(
        rig.sent.len(),
        sent + 1,
        "only the hold at the reference was sent"
    );
    assert!(dist(&rig.sent[sent], &robot).0 < 1e-9);
    let d = rig.move_jaw([10.0, 0.0, 0.0], 1);
    assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
}

#[test]
fn arming_needs_a_fresh_robot_pose_from_a_connected_output() {
    let cfg = config();
    let mut rig = Rig::new(&cfg);
    rig.mirror = false;
    rig.feedback_pose(&home_pose(), OutputStatus::Ok);
    // Targets flow, the output says nothing for 250 ms.
    rig.samples(125);
    match rig.control(ControlOp::Arm, 0) {
        GateReply::RobotPoseUnknown(PoseUnknown::TooOld { age_ns, limit_ns }) => {
            assert_eq!(limit_ns, (cfg.arm_pose_max_age_ms * 1e6) as u64);
            assert!(age_ns >= 250 * MS, "{age_ns}");
        }
        other => panic!("{other}"),
    }
    // A fresh report from an output that is not connected: still refused.
    rig.feedback_pose(&home_pose(), OutputStatus::Connecting);
    assert_eq!(
        rig.control(ControlOp::Arm, 0),
        GateReply::RobotPoseUnknown(PoseUnknown::OutputNotOk {
            status: OutputStatus::Connecting.code()
        })
    );
    // A report without a read time.
    rig.gate.on_feedback(
        &Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: to_rows(&home_pose()),
            ..Feedback::default()
        },
        rig.now,
    );
    assert_eq!(
        rig.control(ControlOp::Arm, 0),
        GateReply::RobotPoseUnknown(PoseUnknown::Unstamped)
    );
    // Without any pose.
    rig.feedback_status(OutputStatus::Ok);
    assert_eq!(
        rig.control(ControlOp::Arm, 0),
        GateReply::RobotPoseUnknown(PoseUnknown::NoPose)
    );
    rig.feedback_pose(&home_pose(), OutputStatus::Ok);
    assert!(matches!(
        rig.control(ControlOp::Arm, 0),
        GateReply::Armed {
            registration_id: 7,
            ..
        }
    ));
}

#[test]
fn a_silent_output_is_not_a_robot_at_rest_for_reset() {
    let mut rig = Rig::tracking(&config());
    rig.mirror = false;
    let mut x = 0.0;
    for _ in 0..1000 {
        x += 0.1;
        let mut p = home_pose();
        p.translation.vector.x += x;
        rig.feedback_pose(&p, OutputStatus::Ok);
        rig.sample();
        if rig.state() == GateState::Faulted {
            break;
        }
    }
    assert!(
        rig.gate
            .fault_reasons()
            .contains(Reasons::FEEDBACK_MISMATCH)
    );
    // The output falls silent: nothing says the robot stopped.
    rig.samples(150);
    let out = rig.control(ControlOp::Reset, 0);
    assert!(
        matches!(&out, GateReply::CausePersists { causes }
            if matches!(causes[..], [PersistingCause::OutputSilent { age_ns: Some(a) }] if a >= 300 * MS)),
        "{out}"
    );
    // It reports again, the robot at rest for the lag allowance: the reset goes through.
    let mut p = home_pose();
    p.translation.vector.x += x;
    for _ in 0..110 {
        rig.feedback_pose(&p, OutputStatus::Ok);
        rig.sample();
    }
    assert!(matches!(
        rig.control(ControlOp::Reset, 0),
        GateReply::Reset { .. }
    ));
}

#[test]
fn arm_arms_exactly_the_registration_named() {
    let mut rig = Rig::new(&config());
    rig.samples(8);
    assert_eq!(
        rig.request(ControlOp::Arm, 9),
        GateReply::RegistrationMismatch {
            requested: 9,
            newest: 7
        }
    );
    assert_eq!(rig.state(), GateState::Disarmed);
    assert!(matches!(
        rig.request(ControlOp::Arm, 7),
        GateReply::Armed {
            registration_id: 7,
            ..
        }
    ));
    rig.samples(3);
    assert_eq!(rig.state(), GateState::Tracking);
    // A new registration arrives: re-arming adopts it only when it is the one named.
    rig.stream.registration_id = 8;
    rig.sample();
    assert_eq!(
        rig.request(ControlOp::Arm, 7),
        GateReply::RegistrationMismatch {
            requested: 7,
            newest: 8
        }
    );
    assert_eq!(rig.gate.registration_id(), 7);
    assert!(matches!(
        rig.request(ControlOp::Arm, 8),
        GateReply::Released {
            registration_id: 8,
            previous_registration: 7,
            ..
        }
    ));
    // Every wire reply says which registration is armed.
    let reply = rig.gate.reply(
        &rig.gate.clone().control(ControlOp::SetMode, 99, rig.now),
        5,
    );
    assert_eq!(reply.code, ReplyCode::UnknownMode.code());
    assert_eq!(reply.registration_id, 8);
    assert!(
        reply
            .message
            .as_str()
            .contains("registration 0000000000000008"),
        "{}",
        reply.message
    );
}

#[test]
fn the_timer_announces_the_lost_output_between_targets() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.mute = true;
    // The output's last word comes 1 ms after a target: its deadline falls between two.
    let t_last = rig.now + MS;
    let robot = rig.robot;
    rig.gate.on_feedback(
        &Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: to_rows(&robot),
            t_feedback_ns: t_last,
            ..Feedback::default()
        },
        t_last,
    );
    let due = t_last + (cfg.output_timeout_ms * 1e6) as u64;
    assert_eq!(rig.gate.output_deadline_ns(), Some(due));
    while rig.now + PERIOD < due {
        assert_eq!(rig.sample().state(), GateState::Tracking);
    }
    assert!(rig.gate.on_tick(due - 1).is_none());
    let d = rig.gate.on_tick(due).expect("the hold is due");
    assert!(d.is_synthetic());
    assert_eq!(d.state(), GateState::Holding);
    assert!(d.reasons().contains(Reasons::OUTPUT_LOST));
    assert_eq!(rig.gate.output_deadline_ns(), None, "lost: no deadline");
    // Announced once; the next target holds too.
    assert!(rig.gate.on_tick(due + 1).is_none());
    assert_eq!(rig.sample().state(), GateState::Holding);
}

#[test]
fn a_silence_no_decision_saw_still_reseats_when_the_output_is_back() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.samples(5);
    // Nothing runs the gate for 30 ms (the host stalled it); then the output's feedback and
    // a target arrive together.
    rig.now += 30 * MS;
    let mut reference = rig.robot;
    reference.translation.vector.x += 0.5;
    rig.feedback_pose(&reference, OutputStatus::Ok);
    let d = rig.sample();
    assert_eq!(rig.gate.reseats().0, 1, "{}", d.reasons());
    let (mm, _) = dist(&pose_of(&d.command.T_D0_D6), &reference);
    assert!(mm <= cfg.max_step_mm, "{mm} mm from the reference");
}

#[test]
fn the_outputs_silence_is_timed_from_when_it_published_not_from_when_the_gate_read() {
    let cfg = config();
    let timeout = (cfg.output_timeout_ms * 1e6) as u64;
    let robot_report = |rig: &Rig, t_published_ns: u64| Feedback {
        status: OutputStatus::Ok.code(),
        pose_valid: 1,
        T_D0_D6_actual: to_rows(&rig.robot),
        t_feedback_ns: t_published_ns,
        t_published_ns,
        ..Feedback::default()
    };

    // Published 1.8 ms before the gate read it (it reads feedback when a target wakes it).
    let mut rig = Rig::tracking(&cfg);
    rig.mute = true;
    let published = rig.now + 200_000;
    let fb = robot_report(&rig, published);
    rig.gate.on_feedback(&fb, published + 1_800_000);
    assert_eq!(rig.gate.output_deadline_ns(), Some(published + timeout));

    // A stamp from the future counts as the moment it was read, never later.
    let mut rig = Rig::tracking(&cfg);
    rig.mute = true;
    let fb = robot_report(&rig, rig.now + 50 * MS);
    rig.gate.on_feedback(&fb, rig.now);
    assert_eq!(rig.gate.output_deadline_ns(), Some(rig.now + timeout));

    // A stamp older than the one before it does not move the deadline back.
    let newer = rig.now;
    let fb = robot_report(&rig, newer - 5 * MS);
    rig.gate.on_feedback(&fb, newer + MS);
    assert_eq!(rig.gate.output_deadline_ns(), Some(newer + timeout));

    // A recording's feedback without the stamp (0) is timed from its arrival.
    let mut rig = Rig::tracking(&cfg);
    rig.mute = true;
    let fb = robot_report(&rig, 0);
    rig.gate.on_feedback(&fb, rig.now);
    assert_eq!(rig.gate.output_deadline_ns(), Some(rig.now + timeout));
}
