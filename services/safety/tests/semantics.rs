//! The gate's semantics beyond single rules: stop-and-replan timing and its bounded approach,
//! stale → hold → fault timing, the fault latch and refused resets, arming, the command's
//! fields, operator requests.

mod common;

use common::*;
use dynreg_config::gate::GateModeName;
use dynreg_kinematics::denso::pose_to_denso_p;
use dynreg_messages::{
    ControlOp, ControlRequest, GateMode, GateState, HeaderFlags, OutputStatus, Reasons, ReplyCode,
    TargetFlags,
};
use dynreg_safety::gate::{Gate, GateConfig, GateError, GateReply, PersistingCause, PoseUnknown};

fn replan() -> GateConfig {
    GateConfig {
        mode: GateModeName(GateMode::StopAndReplan),
        ..config()
    }
}

#[test]
fn stop_and_replan_holds_within_one_sample_of_a_jerk_and_resumes_through_a_bounded_approach() {
    let cfg = replan();
    let mut rig = Rig::tracking(&cfg);
    let held_at = rig.commanded();

    // A jerk below the step limit: the jaw jumps 0.8 mm in one sample (its speed crosses the
    // threshold here), and the gate holds on the next sample (debounce 2).
    rig.stream.translate([0.0, 0.8, 0.0]);
    let crossing = rig.sample();
    assert_eq!(
        crossing.state(),
        GateState::Tracking,
        "{}",
        crossing.reasons()
    );
    let after = rig.sample();
    assert_eq!(after.state(), GateState::Holding);
    assert!(
        after.reasons().contains(Reasons::JAW_MOTION),
        "{}",
        after.reasons()
    );
    assert!(
        !after.reasons().contains(Reasons::STEP_LIMIT),
        "{}",
        after.reasons()
    );
    // Nothing beyond one limited step toward the jerked target was ever commanded.
    let (mm, _) = dist(&held_at, &rig.commanded());
    assert!(
        mm <= cfg.max_speed_mm_s * 2e-3 + 1e-9,
        "moved {mm} mm before holding"
    );
    let hold_pose = rig.commanded();
    assert_eq!(rig.gate.holds().count, 1);
    assert!(rig.gate.holds().current_since.is_some());
    // The jaw drifts on (10 mm/s, 2.2 mm more) while the gate holds.
    let d = rig.move_jaw([0.0, 10.0, 0.0], 110);
    assert_eq!(d.state(), GateState::Holding);

    // Still for less than still_time: holds, repeating the same pose.
    let still_samples = (cfg.still_time_ms * 1e6 / PERIOD as f64) as usize;
    for _ in 0..still_samples - 10 {
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Holding);
        assert_eq!(
            d.command.T_D0_D6,
            dynreg_kinematics::pose::to_rows(&hold_pose)
        );
    }
    // Released: a bounded approach (never a jump) to the new target, then tracking.
    let target = rig.stream.flange();
    let mut approached = false;
    let mut prev = hold_pose;
    let mut reached = None;
    for k in 0..2000 {
        let d = rig.sample();
        let now = rig.commanded();
        let (step_mm, step_rad) = dist(&prev, &now);
        assert!(
            step_mm <= cfg.max_step_mm + 1e-9 && step_rad <= cfg.max_step_deg.to_radians() + 1e-12
        );
        // Per-command speed stays within the limit.
        assert!(step_mm / (PERIOD as f64 * 1e-9) <= cfg.max_speed_mm_s + 1e-6);
        if d.state() == GateState::Tracking && d.reasons().contains(Reasons::APPROACHING) {
            approached = true;
        }
        prev = now;
        if dist(&now, &target).0 < 1e-9 {
            reached = Some(k);
            break;
        }
    }
    assert!(approached, "the release went through an approach");
    let k = reached.expect("the approach reaches the new target");
    // 3 mm at ≤ 50 mm/s takes at least 60 ms = 30 samples.
    assert!(dist(&hold_pose, &target).0 > 2.9);
    assert!(
        k >= 30,
        "reached after {k} samples: too fast for the limits"
    );
    let d = rig.sample();
    assert_eq!(d.state(), GateState::Tracking);
    assert!(!d.reasons().contains(Reasons::APPROACHING));
    let holds = rig.gate.holds();
    assert_eq!(holds.count, 1);
    assert!(holds.current_since.is_none());
    let expected = (still_samples as u64 - 10) * PERIOD;
    assert!(
        holds.total_ns >= expected,
        "hold lasted {} ns",
        holds.total_ns
    );
}

#[test]
fn track_mode_follows_slow_jaw_motion_that_replan_would_hold_on() {
    for (mode, should_hold) in [(GateMode::Track, false), (GateMode::StopAndReplan, true)] {
        let cfg = GateConfig {
            mode: GateModeName(mode),
            ..config()
        };
        let mut rig = Rig::tracking(&cfg);
        rig.move_jaw([8.0, 0.0, 0.0], 250); // 4 mm at 8 mm/s
        let held = rig.log.iter().any(|d| d.state() == GateState::Holding);
        assert_eq!(held, should_hold, "{mode}");
        if !should_hold {
            let (mm, _) = dist(&rig.commanded(), &rig.stream.flange());
            assert!(mm < 0.05, "track lags {mm} mm");
        }
    }
}

#[test]
fn stale_input_holds_at_hold_after_and_faults_at_fault_after() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    let last_sample = rig.now;
    let safe = rig.commanded();
    let mut first_hold = None;
    let mut first_fault = None;
    for k in 1..=60 {
        let now = last_sample + k * MS;
        rig.now = now;
        if let Some(d) = rig.gate.on_tick(now) {
            rig.record(d);
            assert!(d.is_synthetic());
            match d.state() {
                GateState::Holding => {
                    first_hold.get_or_insert(now - last_sample);
                    assert!(d.reasons().contains(Reasons::STALE_INPUT));
                    assert_eq!(d.command.T_D0_D6, dynreg_kinematics::pose::to_rows(&safe));
                }
                GateState::Faulted => {
                    first_fault.get_or_insert(now - last_sample);
                }
                s => panic!("{s} at {k} ms"),
            }
        }
    }
    assert_eq!(first_hold, Some(cfg.hold_after_ms as u64 * MS));
    assert_eq!(first_fault, None, "no fault before fault_after_ms");
    // Holds repeat every hold_repeat_ms while stale.
    let repeats = rig.log.iter().filter(|d| d.is_synthetic()).count();
    assert_eq!(repeats as u64, (60 - 6) / 2 + 1);
    for k in 61..=120 {
        let now = last_sample + k * MS;
        if let Some(d) = rig.gate.on_tick(now)
            && d.state() == GateState::Faulted
        {
            first_fault.get_or_insert(now - last_sample);
            assert!(!d.motion_allowed());
            assert!(d.reasons().contains(Reasons::STALE_FAULT));
        }
    }
    assert_eq!(first_fault, Some(cfg.fault_after_ms as u64 * MS));
}

#[test]
fn the_stale_deadline_is_when_the_hold_falls_due() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    let last_sample = rig.now;
    let due = last_sample + (cfg.hold_after_ms * 1e6) as u64;
    assert_eq!(rig.gate.stale_deadline_ns(), Some(due));
    // A wake-up just before the deadline changes nothing; one at it holds.
    assert!(rig.gate.on_tick(due - 1).is_none());
    let d = rig
        .gate
        .on_tick(due)
        .expect("the hold falls due at the deadline");
    assert_eq!(d.state(), GateState::Holding);
    assert!(d.reasons().contains(Reasons::STALE_INPUT));
    // Disarmed, nothing falls due.
    rig.gate.control(ControlOp::Disarm, 0, due + 1);
    assert_eq!(rig.gate.stale_deadline_ns(), None);
}

#[test]
fn woken_only_at_next_wake_the_gate_holds_repeats_and_faults_on_time() {
    // The process sleeps until `next_wake_ns` (its tick is only a fallback): driven by
    // nothing else after the last target, every timed rule must still fire at its time.
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    let last_sample = rig.now;
    let safe = dynreg_kinematics::pose::to_rows(&rig.commanded());
    let mut now = last_sample;
    let mut holds = Vec::new();
    let mut fault_at = None;
    let mut wakes = 0;
    while let Some(due) = rig.gate.next_wake_ns(now) {
        assert!(due > now, "a deadline in the past would spin the loop");
        wakes += 1;
        assert!(wakes < 10_000, "the deadlines never end");
        now = due;
        if let Some(d) = rig.gate.on_tick(now) {
            assert!(d.is_synthetic());
            match d.state() {
                GateState::Holding => {
                    assert!(d.reasons().contains(Reasons::STALE_INPUT));
                    assert_eq!(d.command.T_D0_D6, safe, "a hold commands the last pose");
                    holds.push(now - last_sample);
                }
                GateState::Faulted => fault_at = Some(now - last_sample),
                s => panic!("{s} at {} ns", now - last_sample),
            }
        }
    }
    let hold_after = (cfg.hold_after_ms * 1e6) as u64;
    let repeat = (cfg.hold_repeat_ms * 1e6) as u64;
    let fault_after = (cfg.fault_after_ms * 1e6) as u64;
    assert_eq!(
        holds.first(),
        Some(&hold_after),
        "the first hold at hold_after_ms"
    );
    for pair in holds.windows(2) {
        assert_eq!(
            pair[1] - pair[0],
            repeat,
            "holds repeat every hold_repeat_ms"
        );
    }
    assert_eq!(
        fault_at,
        Some(fault_after),
        "the stale fault at fault_after_ms"
    );
    // Faulted: nothing more falls due until a reset.
    assert_eq!(rig.gate.next_wake_ns(now), None);
}

#[test]
fn faulted_is_latched_until_a_reset_with_the_cause_gone() {
    let mut rig = Rig::tracking(&config());
    rig.silence(110);
    assert_eq!(rig.state(), GateState::Faulted);
    // Clean input again: still faulted, nothing moves.
    for _ in 0..50 {
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Faulted);
        assert!(!d.motion_allowed());
    }
    for op in [ControlOp::Arm, ControlOp::Disarm, ControlOp::Hold] {
        let out = rig.control(op, 0);
        assert!(
            matches!(out, GateReply::Faulted { fault } if fault.contains(Reasons::STALE_FAULT)),
            "{op} must be refused while faulted: {out}"
        );
        assert!(!out.is_accepted());
        assert_eq!(rig.state(), GateState::Faulted);
    }
    let out = rig.control(ControlOp::Reset, 0);
    assert!(matches!(out, GateReply::Reset { .. }), "{out}");
    assert_eq!(rig.state(), GateState::Disarmed);
    assert!(
        rig.sample().state() == GateState::Disarmed,
        "reset does not arm"
    );
    assert!(matches!(
        rig.control(ControlOp::Arm, 0),
        GateReply::Armed { .. }
    ));
    rig.samples(3);
    assert_eq!(rig.state(), GateState::Tracking);
}

#[test]
fn reset_is_refused_while_the_cause_persists() {
    // Stale: nothing arrives.
    let mut rig = Rig::tracking(&config());
    rig.silence(120);
    let out = rig.control(ControlOp::Reset, 0);
    assert!(
        matches!(&out, GateReply::CausePersists { causes }
            if matches!(causes[..], [PersistingCause::NoFreshTarget { age_ns: Some(_) }])),
        "{out}"
    );
    rig.samples(2);
    assert!(matches!(
        rig.control(ControlOp::Reset, 0),
        GateReply::Reset { .. }
    ));

    // Encoder jump: the digitizer keeps jumping.
    let mut rig = Rig::tracking(&config());
    for k in 0..5 {
        rig.stream.q_offset[1] = f64::from(k + 1) * 0.5;
        rig.sample();
    }
    let out = rig.control(ControlOp::Reset, 0);
    assert!(
        matches!(&out, GateReply::CausePersists { causes }
            if causes == &[PersistingCause::EncoderJump]),
        "{out}"
    );
    rig.sample();
    assert!(matches!(
        rig.control(ControlOp::Reset, 0),
        GateReply::Reset { .. }
    ));

    // Two sessions: both keep publishing.
    let mut rig = Rig::tracking(&config());
    let mut other = Stream::at_home(0xB0B);
    for _ in 0..5 {
        rig.sample();
        let t = other.next(rig.now + MS);
        rig.gate.on_target(&t, rig.now + MS);
    }
    assert_eq!(rig.state(), GateState::Faulted);
    let out = rig.control(ControlOp::Reset, 0);
    assert!(
        matches!(&out, GateReply::CausePersists { causes }
            if causes == &[PersistingCause::TwoSessions { live: 2 }]),
        "{out}"
    );
    rig.samples(30);
    assert!(matches!(
        rig.control(ControlOp::Reset, 0),
        GateReply::Reset { .. }
    ));

    // Feedback mismatch: the robot keeps moving on its own.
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
    let out = rig.control(ControlOp::Reset, 0);
    assert!(
        matches!(&out, GateReply::CausePersists { causes }
            if causes == &[PersistingCause::RobotMoving]),
        "{out}"
    );
    // It comes to rest (for the lag allowance): the reset goes through, and arming starts
    // from where the robot actually is.
    let mut p = home_pose();
    p.translation.vector.x += x;
    for _ in 0..110 {
        rig.feedback_pose(&p, OutputStatus::Ok);
        rig.sample();
    }
    let out = rig.control(ControlOp::Reset, 0);
    assert!(matches!(out, GateReply::Reset { .. }), "{out}");
}

#[test]
fn arming_needs_a_fresh_registered_target_and_a_known_robot_pose() {
    let cfg = config();
    let mut rig = Rig::new(&cfg);
    // No output yet.
    rig.mirror = false;
    let out = rig.control(ControlOp::Arm, 0);
    assert_eq!(out, GateReply::NoTarget);

    rig.stream.flags = 0;
    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert_eq!(out, GateReply::NotRegistered);
    assert_eq!(rig.state(), GateState::Disarmed);
    assert!(
        rig.reasons()
            .contains(Reasons::NOT_ARMED | Reasons::NOT_REGISTERED)
    );

    rig.stream.flags = TargetFlags::REGISTERED.bits();
    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert_eq!(out, GateReply::RobotPoseUnknown(PoseUnknown::NoFeedback));

    rig.feedback_pose(&home_pose(), OutputStatus::Ok);
    rig.mirror = true;
    rig.now += 20 * MS;
    let out = rig.control(ControlOp::Arm, 0);
    assert!(
        matches!(out, GateReply::NoFreshTarget { age_ns } if age_ns >= 20 * MS),
        "{out}"
    );

    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert_eq!(
        out,
        GateReply::Armed {
            registration_id: 7,
            approach_mm: None,
            holding: Reasons::empty()
        }
    );
    assert_eq!(rig.gate.registration_id(), 7);
    // The first command starts at the robot's reported pose.
    let d = rig.sample();
    assert_eq!(d.state(), GateState::Tracking);
    assert!(dist(&rig.commanded(), &home_pose()).0 < 1e-6);
}

#[test]
fn arming_far_from_the_target_approaches_it() {
    let mut rig = Rig::new(&config());
    let mut robot_at = home_pose();
    robot_at.translation.vector.z += 8.0;
    rig.feedback_pose(&robot_at, OutputStatus::Ok);
    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(
        matches!(out, GateReply::Armed { approach_mm: Some(mm), .. } if (mm - 8.0).abs() < 1e-6),
        "{out}"
    );
    let first = rig.sample();
    assert!(
        first.reasons().contains(Reasons::APPROACHING),
        "{}",
        first.reasons()
    );
    assert!(dist(&rig.commanded(), &robot_at).0 <= config().max_step_mm);
    let n = rig
        .until(1000, |d| !d.reasons().contains(Reasons::APPROACHING))
        .expect("arrives");
    assert!(n > 50, "8 mm in {n} samples");
    assert!(dist(&rig.commanded(), &home_pose()).0 < 1e-9);
}

#[test]
fn disarmed_and_faulted_send_nothing_holding_repeats_tracking_moves() {
    let mut rig = Rig::new(&config());
    rig.feedback_pose(&home_pose(), OutputStatus::Ok);
    for _ in 0..3 {
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Disarmed);
        assert!(!d.motion_allowed());
    }
    assert!(rig.control(ControlOp::Arm, 0).is_accepted());
    rig.samples(2);
    assert_eq!(
        rig.control(ControlOp::Hold, 0),
        GateReply::Held { registration_id: 7 }
    );
    let a = rig.move_jaw([5.0, 0.0, 0.0], 20);
    assert_eq!(a.state(), GateState::Holding);
    assert!(a.reasons().contains(Reasons::OPERATOR_HOLD));
    assert!(a.motion_allowed());
    let held: Vec<_> = rig
        .log
        .iter()
        .rev()
        .take(20)
        .map(|d| d.command.T_D0_D6)
        .collect();
    assert!(
        held.windows(2).all(|w| w[0] == w[1]),
        "holding repeats one pose"
    );
    let out = rig.control(ControlOp::Disarm, 0);
    assert_eq!(out, GateReply::Disarmed { registration_id: 7 });
    assert_eq!(rig.state(), GateState::Disarmed);
    assert_eq!(
        rig.control(ControlOp::Disarm, 0),
        GateReply::AlreadyDisarmed
    );
    assert!(!rig.sample().motion_allowed());
}

#[test]
fn the_command_is_fully_filled() {
    let mut rig = Rig::tracking(&config());
    rig.move_jaw([5.0, 0.0, 0.0], 10);
    let d = rig.last.expect("decision");
    let c = d.command;
    let pose = pose_of(&c.T_D0_D6);
    // Joints and pose agree; the P value is the pose's.
    let fk = chain().fk(&c.q_robot_rad).expect("finite");
    assert!(dist(&fk, &pose).0 < 1e-6 && dist(&fk, &pose).1 < 1e-9);
    let p = pose_to_denso_p(&pose, c.fig);
    assert_eq!(
        c.p_denso,
        [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg]
    );
    assert_eq!(c.fig, robot().fig_of(&c.q_robot_rad));
    assert_eq!(c.registration_id, 7);
    assert_eq!(c.mode, GateMode::Track.code());
    assert_eq!(c.header.seq, rig.stream.seq);
    assert_eq!(c.header.session, rig.stream.session);
    assert_eq!(c.command_count, rig.gate.command_count());
    assert_eq!(
        c.header.timeline.t_gate_recv_ns, 0,
        "the process stamps the timeline"
    );
    // Synthetic decisions repeat the header's seq and say so.
    rig.silence(8);
    let s = rig.last.expect("a synthetic hold");
    assert!(s.is_synthetic());
    assert!(HeaderFlags(s.command.header.flags).contains(HeaderFlags::SYNTHETIC));
    assert_eq!(s.command.header.seq, c.header.seq);
    assert!(s.command.command_count > c.command_count);
}

#[test]
fn requests_mode_query_and_foreign_ops() {
    let mut rig = Rig::tracking(&config());
    let out = rig.control(ControlOp::SetMode, GateMode::StopAndReplan.code());
    assert_eq!(
        out,
        GateReply::ModeSet {
            mode: GateMode::StopAndReplan
        }
    );
    assert_eq!(rig.gate.mode(), GateMode::StopAndReplan);
    // Switching does not hold by itself: displacement counts from the switch.
    assert_eq!(rig.samples(5).state(), GateState::Tracking);
    assert_eq!(
        rig.control(ControlOp::SetMode, 99),
        GateReply::UnknownMode { code: 99 }
    );
    assert_eq!(
        rig.control(ControlOp::Register, 0),
        GateReply::WrongService {
            op: ControlOp::Register
        }
    );
    assert_eq!(
        rig.control(ControlOp::PlanStep, 1),
        GateReply::WrongService {
            op: ControlOp::PlanStep
        }
    );
    let q = rig.control(ControlOp::Query, 0);
    assert!(
        matches!(&q, GateReply::Report { summary } if summary.starts_with("tracking")),
        "{q}"
    );
    let reply = rig.gate.control_request(
        &ControlRequest {
            op: 77,
            arg: 0,
            token: 42,
            ..Default::default()
        },
        rig.now,
    );
    assert_eq!((reply.accepted, reply.token), (0, 42));
    assert_eq!(reply.code, ReplyCode::UnknownRequest.code());
    let reply = rig.gate.control_request(
        &ControlRequest {
            op: ControlOp::Hold.code(),
            arg: 0,
            token: 43,
            ..Default::default()
        },
        rig.now,
    );
    assert_eq!(
        (reply.accepted, reply.token, reply.state, reply.code),
        (1, 43, GateState::Holding.code(), ReplyCode::Held.code())
    );
    assert_eq!(reply.registration_id, 7);
}

#[test]
fn a_bad_config_or_home_is_refused_with_its_key() {
    let bad = GateConfig {
        hold_after_ms: 200.0,
        ..config()
    };
    match Gate::new(&bad, robot(), home_q()) {
        Err(GateError::Config(e)) => assert!(e.to_string().contains("gate.fault_after_ms"), "{e}"),
        other => panic!("{other:?}"),
    }
    let mut q = home_q();
    q[4] = 2.5; // beyond J5's 120°
    match Gate::new(&config(), robot(), q) {
        Err(GateError::Home(e)) => assert!(e.to_string().contains("joint 5"), "{e}"),
        other => panic!("{other:?}"),
    }
}

/// A host stall of the acquisition (SIGSTOP, a descheduled VM) delays samples without a seq
/// gap while the jaw keeps moving. Shorter than `fault_after_ms`, it is a stale-input hold and
/// then a bounded re-approach without an operator: never an encoder jump for motion the jaw
/// could make meanwhile. A glitch within one period still faults.
#[test]
fn a_host_stall_shorter_than_the_fault_bound_holds_then_resumes_without_an_encoder_jump() {
    let cfg = GateConfig {
        fault_after_ms: 1000.0,
        ..config()
    };
    let mut rig = Rig::tracking(&cfg);
    // 20 mm/s: followable, and 600 ms of it moves the digitizer's joints 3.4°, more than
    // max_joint_step_deg (2) in one sample.
    let v = [20.0, 0.0, 0.0];
    rig.move_jaw(v, 50);
    assert_eq!(
        rig.state(),
        GateState::Tracking,
        "reasons {}",
        rig.reasons()
    );
    rig.stream.translate([12.0, 0.0, 0.0]);
    let during = rig.silence(600);
    assert!(
        during
            .iter()
            .all(|d| d.state() == GateState::Holding && d.reasons().contains(Reasons::STALE_INPUT)),
        "a stall holds on stale input"
    );
    let mut resumed = None;
    let mut previous = rig.commanded();
    for k in 0..1500 {
        let d = rig.move_jaw(v, 1);
        assert!(
            !d.reasons()
                .intersects(Reasons::ENCODER_JUMP | Reasons::STALE_FAULT),
            "sample {k} after the stall: {}",
            d.reasons()
        );
        assert_ne!(d.state(), GateState::Faulted);
        let now = rig.commanded();
        let (mm, rad) = dist(&previous, &now);
        assert!(mm <= cfg.max_step_mm + 1e-9 && rad <= cfg.max_step_deg.to_radians() + 1e-9);
        previous = now;
        if d.state() == GateState::Tracking && !d.reasons().contains(Reasons::APPROACHING) {
            resumed = Some(k);
            break;
        }
    }
    assert!(
        resumed.is_some(),
        "tracking resumes after the stall without an operator"
    );

    // The same 12 mm jump of the joints within one period is an encoder jump.
    rig.move_jaw(v, 50);
    rig.stream.translate([12.0, 0.0, 0.0]);
    let d = rig.sample();
    assert!(
        d.reasons().contains(Reasons::ENCODER_JUMP),
        "{}",
        d.reasons()
    );
    assert_eq!(d.state(), GateState::Faulted);
}
