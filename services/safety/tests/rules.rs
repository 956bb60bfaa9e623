//! One table row per gate rule: the input sequence that triggers it, the state and reason it
//! must produce, the sequence that clears it and the state after.

mod common;

use common::*;
use dynreg_kinematics::Pose;
use dynreg_messages::{
    ControlOp, GateMode, GateState, OutputStatus, Reasons, SampleQuality, TargetFlags,
};
use dynreg_safety::gate::{GateConfig, GateReply};
use nalgebra::{Translation3, UnitQuaternion};

struct Rule {
    name: &'static str,
    config: fn() -> GateConfig,
    /// Robot joints (degrees) at registration and arming.
    start_deg: [f64; 6],
    /// Starting from tracking at home, drive the gate into the rule.
    trigger: fn(&mut Rig),
    state: GateState,
    reason: Reasons,
    /// Drive it out again.
    clear: fn(&mut Rig),
    cleared: GateState,
}

fn replan() -> GateConfig {
    GateConfig {
        mode: dynreg_config::gate::GateModeName(GateMode::StopAndReplan),
        ..config()
    }
}

fn tight_box() -> GateConfig {
    let home = home_pose().translation.vector;
    GateConfig {
        workspace_max_mm: [home.x + 3.0, 600.0, 1300.0],
        ..config()
    }
}

fn big_box() -> GateConfig {
    GateConfig {
        workspace_min_mm: [-3000.0; 3],
        workspace_max_mm: [3000.0; 3],
        ..config()
    }
}

/// Shift the flange target by `d_mm` in the base frame (a plan step / new registration).
fn shift_flange(s: &mut Stream, d_mm: [f64; 3]) {
    let shift = Pose::from_parts(
        Translation3::new(d_mm[0], d_mm[1], d_mm[2]),
        UnitQuaternion::identity(),
    );
    s.implant_d6 = s.implant.inverse() * shift * s.implant * s.implant_d6;
}

/// The sign of a turn about base y that increases J5 (toward its +120° limit).
fn j5_up() -> f64 {
    let ik = robot();
    let mut s = Stream::at_home(1);
    s.rotate([0.0, 1.0, 0.0], 2f64.to_radians());
    let q = ik
        .solve_nearest(&s.flange(), &home_q())
        .expect("reachable")
        .q;
    assert!(
        (q[4] - home_q()[4]).abs() > 1f64.to_radians(),
        "a pitch turn moves J5"
    );
    if q[4] > home_q()[4] { 1.0 } else { -1.0 }
}

/// Turn the jaw about base y at `w` until the gate holds; the hold must come from the
/// margin (`expected`), never from the pose having become unreachable, and the held joints
/// keep the margin.
fn turn_until_margin_hold(r: &mut Rig, w: f64, expected: Reasons) {
    run_until_state(r, GateState::Holding, 4000, |r| {
        r.turn_jaw([0.0, 1.0, 0.0], w, 1);
    });
    let d = r.last.expect("decisions");
    assert!(d.reasons().contains(expected), "{}", d.reasons());
    assert!(
        !d.reasons().contains(Reasons::UNREACHABLE),
        "{}",
        d.reasons()
    );
    let margin = chain()
        .limit_margin_rad(&d.command.q_robot_rad)
        .to_degrees();
    assert!(
        margin >= config().joint_limit_margin_deg - 1e-9,
        "held at margin {margin} deg"
    );
}

fn run_until_state(rig: &mut Rig, state: GateState, limit: usize, mut each: impl FnMut(&mut Rig)) {
    for _ in 0..limit {
        each(rig);
        if rig.state() == state {
            return;
        }
    }
}

const W_RULE: f64 = 0.174_532_925; // 10 deg/s

const RULES: &[Rule] = &[
    Rule {
        name: "stale input holds",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.silence(8);
        },
        state: GateState::Holding,
        reason: Reasons::STALE_INPUT,
        clear: |r| {
            // Tracking resumes once the jaw speed is measurable again: half a speed window
            // (5 ms) of fresh samples.
            let d = r.samples(3);
            assert_eq!(d.state(), GateState::Holding, "{}", d.reasons());
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "long stale input faults",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.silence(102);
        },
        state: GateState::Faulted,
        reason: Reasons::STALE_FAULT,
        clear: |r| {
            r.samples(3);
            assert!(matches!(
                r.control(ControlOp::Reset, 0),
                GateReply::Reset { .. }
            ));
        },
        cleared: GateState::Disarmed,
    },
    Rule {
        name: "encoder jump faults",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.stream.q_offset[2] = 5f64.to_radians();
            r.sample();
        },
        state: GateState::Faulted,
        reason: Reasons::ENCODER_JUMP,
        clear: |r| {
            r.samples(2);
            assert!(matches!(
                r.control(ControlOp::Reset, 0),
                GateReply::Reset { .. }
            ));
        },
        cleared: GateState::Disarmed,
    },
    Rule {
        name: "NaN in the target",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.T_D0_D6[3] = f64::NAN;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "non-orthonormal jaw pose",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.T_D0_implant[0] *= 1.1;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "absurd position",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.T_D0_D6[3] = 1.0e6;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "registration flags the input invalid",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.flags |= TargetFlags::INVALID_INPUT.bits();
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "registration has no digitizer model for the session",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.flags = TargetFlags::NO_MODEL.bits();
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a repeated seq",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let t = r.stream.next(r.now + PERIOD);
            r.send(&t);
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        // Within a session a late sample would go backwards (an invalid value); its age
        // shows on the first sample after a gap: here, a new session's.
        name: "a sample that arrives too old",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            // The samples age by 1.5 ms each (stamps still move forward, in one session)
            // until the first arrives older than max_sample_age_ms (20 ms).
            let d = loop {
                r.stream.age_ns += 1_500_000;
                let d = r.sample();
                if r.stream.age_ns > 20 * MS {
                    break d;
                }
            };
            assert!(
                d.reasons().contains(Reasons::STALE_INPUT),
                "{}",
                d.reasons()
            );
        },
        state: GateState::Holding,
        reason: Reasons::STALE_INPUT,
        clear: |r| {
            r.stream.age_ns = 100_000;
            r.samples(6);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a zero stamp",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.header.timeline.t_sample_ns = 0;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a stamp from the future",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.header.timeline.t_sample_ns = r.now + PERIOD + 5 * MS;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a stamp going backwards",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.header.timeline.t_sample_ns = r.now - 10 * MS;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::INVALID_VALUE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "the device went silent (device-stale repeats)",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.quality = SampleQuality::DEVICE_STALE.bits();
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::DEGRADED_SAMPLE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a resynchronised sample",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.quality = SampleQuality::RESYNCED.bits();
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::DEGRADED_SAMPLE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "an out-of-range sample",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut t = r.stream.next(r.now + PERIOD);
            t.quality = SampleQuality::OUT_OF_RANGE.bits();
            // Its joints are garbage: never an encoder-jump fault, never continuity.
            t.q_digitizer_rad[1] += 1.5;
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::DEGRADED_SAMPLE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "the device reconnected (a new continuity chain)",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            // The arm moved while disconnected: no encoder-jump fault.
            r.stream.q_offset[2] = 0.5;
            let mut t = r.stream.next(r.now + PERIOD);
            t.quality = SampleQuality::RECONNECTED.bits();
            r.send(&t);
        },
        state: GateState::Holding,
        reason: Reasons::NEW_SESSION,
        clear: |r| {
            r.samples(3);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "jaw speed above the motion threshold (track)",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.move_jaw([40.0, 0.0, 0.0], 10);
        },
        state: GateState::Holding,
        reason: Reasons::JAW_MOTION,
        clear: |r| {
            r.samples(160);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "jaw displacement (stop-and-replan)",
        config: replan,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.move_jaw([5.0, 0.0, 0.0], 150);
        },
        state: GateState::Holding,
        reason: Reasons::JAW_MOTION,
        clear: |r| {
            r.samples(160);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "the tool-in-implant relation jumped under one registration (a plan step)",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            shift_flange(&mut r.stream, [5.0, 0.0, 0.0]);
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::PLAN_JUMP,
        clear: |r| {
            // Not by waiting: an operator must arm again (having seen the new target).
            let d = r.samples(400);
            assert_eq!(d.state(), GateState::Holding);
            assert!(d.reasons().contains(Reasons::PLAN_JUMP), "{}", d.reasons());
            let out = r.control(ControlOp::Arm, 0);
            assert!(matches!(out, GateReply::Released { .. }), "{out}");
            let d = r.sample();
            assert!(
                d.reasons().contains(Reasons::APPROACHING),
                "{}",
                d.reasons()
            );
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a relation fed slower than the plan feed is followed",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            // 0.9 mm/s along the plan (the feed is 1 mm/s): followed, no hold.
            for _ in 0..200 {
                shift_flange(&mut r.stream, [0.0018, 0.0, 0.0]);
                let mut t = r.stream.next(r.now + PERIOD);
                t.flags |= TargetFlags::PLANNED_MOVE.bits();
                let d = r.send(&t);
                assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
            }
        },
        state: GateState::Tracking,
        reason: Reasons::PLANNED_MOVE,
        clear: |r| {
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "target step beyond the per-cycle limit",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            // The jaw jumps (the relation stays): the target follows it in one sample.
            r.stream.translate([3.0, 0.0, 0.0]);
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::STEP_LIMIT,
        clear: |r| {
            // A jump is also jaw motion: released once the jaw was followable for the still
            // time, then a bounded approach.
            r.until(400, |d| d.state() == GateState::Tracking)
                .expect("tracking again");
            let d = r.last.expect("a decision");
            assert!(
                d.reasons().contains(Reasons::APPROACHING),
                "{}",
                d.reasons()
            );
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "cartesian speed limit while following",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            // 15 deg/s about the implant swings the flange at 65 mm/s (> 50).
            r.turn_jaw([1.0, 0.0, 0.0], 15f64.to_radians(), 40);
        },
        state: GateState::Tracking,
        reason: Reasons::SPEED_LIMIT,
        clear: |r| {
            r.samples(100);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "cartesian acceleration limit from rest",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.move_jaw([15.0, 0.0, 0.0], 3);
        },
        state: GateState::Tracking,
        reason: Reasons::ACCEL_LIMIT,
        clear: |r| {
            r.move_jaw([15.0, 0.0, 0.0], 100);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "unreachable target (a plan step out of reach)",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            shift_flange(&mut r.stream, [400.0, 0.0, 0.0]);
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::UNREACHABLE,
        clear: |r| {
            shift_flange(&mut r.stream, [-400.0, 0.0, 0.0]);
            r.samples(160);
            // The jump back is a plan jump too: an operator arms again.
            let out = r.control(ControlOp::Arm, 0);
            assert!(matches!(out, GateReply::Released { .. }), "{out}");
            r.samples(5);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "near a joint limit (J5 toward +120)",
        config: big_box,
        start_deg: [0.0, 10.0, 100.0, 0.0, 105.0, 0.0],
        trigger: |r| turn_until_margin_hold(r, j5_up() * W_RULE, Reasons::NEAR_JOINT_LIMIT),
        state: GateState::Holding,
        reason: Reasons::NEAR_JOINT_LIMIT,
        clear: |r| {
            r.turn_jaw([0.0, 1.0, 0.0], -j5_up() * W_RULE, 100);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "near a singularity (J5 toward 0)",
        config: big_box,
        start_deg: [0.0, 10.0, 100.0, 0.0, 15.0, 0.0],
        trigger: |r| turn_until_margin_hold(r, -j5_up() * W_RULE, Reasons::NEAR_SINGULARITY),
        state: GateState::Holding,
        reason: Reasons::NEAR_SINGULARITY,
        clear: |r| {
            r.turn_jaw([0.0, 1.0, 0.0], j5_up() * W_RULE, 100);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "outside the workspace box",
        config: tight_box,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.move_jaw([10.0, 0.0, 0.0], 200);
        },
        state: GateState::Holding,
        reason: Reasons::OUTSIDE_WORKSPACE,
        clear: |r| {
            r.move_jaw([-10.0, 0.0, 0.0], 200);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "two acquisition sessions at once",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            let mut other = Stream::at_home(0xB0B);
            let t = other.next(r.now + PERIOD);
            r.send(&t);
            r.sample();
        },
        state: GateState::Faulted,
        reason: Reasons::TWO_SESSIONS,
        clear: |r| {
            r.samples(30);
            let out = r.control(ControlOp::Reset, 0);
            assert!(matches!(out, GateReply::Reset { .. }), "{out}");
        },
        cleared: GateState::Disarmed,
    },
    Rule {
        name: "a swap to a new session disarms (an operator arms the new source)",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.silence(20);
            r.stream.session = 0x5EC0;
            r.stream.seq = 0;
            r.sample();
        },
        state: GateState::Disarmed,
        reason: Reasons::NEW_SESSION,
        clear: |r| {
            let d = r.samples(30);
            assert_eq!(d.state(), GateState::Disarmed, "no tracking without arm");
            let out = r.control(ControlOp::Arm, 0);
            assert!(matches!(out, GateReply::Armed { .. }), "{out}");
            r.samples(3);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a swap to a new session whose target is far disarms",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.silence(20);
            r.stream.session = 0x5EC0;
            r.stream.seq = 0;
            shift_flange(&mut r.stream, [0.0, 10.0, 0.0]);
            r.sample();
        },
        state: GateState::Disarmed,
        reason: Reasons::NEW_SESSION,
        clear: |r| {
            let d = r.samples(160);
            assert_eq!(
                d.state(),
                GateState::Disarmed,
                "a still jaw does not re-arm"
            );
            let out = r.control(ControlOp::Arm, 0);
            assert!(matches!(out, GateReply::Armed { .. }), "{out}");
            let d = r.samples(3);
            assert!(
                d.reasons().contains(Reasons::APPROACHING),
                "{}",
                d.reasons()
            );
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a controller error (slave mode dropped, motors off) latches until reset",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.mirror = false;
            let robot = r.robot;
            r.feedback_pose(&robot, OutputStatus::ControllerError);
            r.sample();
        },
        state: GateState::Faulted,
        reason: Reasons::CONTROLLER_ERROR,
        clear: |r| {
            // Back and ok: still faulted until an operator resets.
            let robot = r.robot;
            r.feedback_pose(&robot, OutputStatus::Ok);
            r.mirror = true;
            let d = r.samples(50);
            assert_eq!(d.state(), GateState::Faulted, "{}", d.reasons());
            let out = r.control(ControlOp::Reset, 0);
            assert!(matches!(out, GateReply::Reset { .. }), "{out}");
        },
        cleared: GateState::Disarmed,
    },
    Rule {
        name: "robot feedback disagrees with the commands",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.mirror = false;
            run_until_state(r, GateState::Faulted, 1000, |r| {
                r.feedback_pose(&home_pose(), OutputStatus::Ok);
                r.move_jaw([15.0, 0.0, 0.0], 1);
            });
        },
        state: GateState::Faulted,
        reason: Reasons::FEEDBACK_MISMATCH,
        clear: |r| {
            for _ in 0..120 {
                r.feedback_pose(&home_pose(), OutputStatus::Ok);
                r.sample();
            }
            let out = r.control(ControlOp::Reset, 0);
            assert!(matches!(out, GateReply::Reset { .. }), "{out}");
        },
        cleared: GateState::Disarmed,
    },
    Rule {
        name: "the output reports a lost link",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.mirror = false;
            r.feedback_status(OutputStatus::LinkLost);
            let d = r.sample();
            assert!(
                d.reasons().contains(Reasons::OUTPUT_LOST),
                "{}",
                d.reasons()
            );
        },
        state: GateState::Holding,
        reason: Reasons::OUTPUT_FAULT,
        clear: |r| {
            // `ok` without a pose clears output-fault, not output-lost: the gate needs a
            // pose to re-seat at; the next feedback (answering the hold) brings it.
            r.feedback_status(OutputStatus::Ok);
            r.mirror = true;
            let d = r.sample();
            assert!(
                d.reasons().contains(Reasons::OUTPUT_LOST),
                "{}",
                d.reasons()
            );
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "the output falls silent",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.mute = true;
            r.samples(11);
        },
        state: GateState::Holding,
        reason: Reasons::OUTPUT_LOST,
        clear: |r| {
            r.mute = false;
            r.samples(2);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "the output connects again",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.mirror = false;
            r.feedback_status(OutputStatus::Connecting);
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::OUTPUT_LOST,
        clear: |r| {
            let robot = r.robot;
            r.feedback_pose(&robot, OutputStatus::Ok);
            r.mirror = true;
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "the output refuses a command",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            // The command is refused (nothing moves); the next decision holds at the
            // output's reference.
            r.refuse_next = 1;
            r.samples(2);
        },
        state: GateState::Holding,
        reason: Reasons::OUTPUT_REFUSED,
        clear: |r| {
            // The hold at the reference reaches the wire: tracking resumes.
            r.samples(2);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "a target without registration",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.stream.flags = 0;
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::NOT_REGISTERED,
        clear: |r| {
            r.stream.flags = TargetFlags::REGISTERED.bits();
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "registration id changes, then the same id comes back",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.stream.registration_id = 8;
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::NOT_REGISTERED,
        clear: |r| {
            r.samples(20);
            assert_eq!(
                r.state(),
                GateState::Holding,
                "a new id holds until re-armed"
            );
            r.stream.registration_id = 7;
            r.sample();
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "registration id changes, the operator re-arms",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            r.stream.registration_id = 8;
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::NOT_REGISTERED,
        clear: |r| {
            let out = r.control(ControlOp::Arm, 0);
            assert!(
                matches!(
                    out,
                    GateReply::Released {
                        registration_id: 8,
                        previous_registration: 7,
                        ..
                    }
                ),
                "{out}"
            );
            r.sample();
            assert_eq!(r.gate.registration_id(), 8);
        },
        cleared: GateState::Tracking,
    },
    Rule {
        name: "operator hold",
        config,
        start_deg: HOME_Q_DEG,
        trigger: |r| {
            assert!(matches!(
                r.control(ControlOp::Hold, 0),
                GateReply::Held { .. }
            ));
            r.sample();
        },
        state: GateState::Holding,
        reason: Reasons::OPERATOR_HOLD,
        clear: |r| {
            assert!(matches!(
                r.control(ControlOp::Arm, 0),
                GateReply::Released { released, .. } if released == Reasons::OPERATOR_HOLD
            ));
            r.sample();
        },
        cleared: GateState::Tracking,
    },
];

#[test]
fn every_rule_triggers_and_clears() {
    let mut failures = Vec::new();
    for rule in RULES {
        let mut rig = Rig::tracking_from(&(rule.config)(), rule.start_deg);
        let before = rig.log.len();
        (rule.trigger)(&mut rig);
        let (state, reasons) = (rig.state(), rig.reasons());
        if state != rule.state || !reasons.contains(rule.reason) {
            failures.push(format!(
                "{}: expected {} with {}, got {} ({})",
                rule.name, rule.state, rule.reason, state, reasons
            ));
            continue;
        }
        // What the gate sent while the rule was acting: a hold repeats the last safe pose
        // exactly; a fault sends nothing.
        let triggered = &rig.log[before..];
        let mut safe = rig.log[..before]
            .iter()
            .rev()
            .find(|d| d.motion_allowed())
            .map(|d| d.command.T_D0_D6);
        // A re-seat (after the output was lost or refused) moves the held pose to the
        // output's reference pose, and only there.
        let references: Vec<[f64; 12]> = rig.feedbacks.iter().map(|f| f.2).collect();
        for d in triggered {
            match d.state() {
                GateState::Holding => {
                    assert!(
                        d.motion_allowed(),
                        "{}: holding with a safe pose sends it",
                        rule.name
                    );
                    if Some(d.command.T_D0_D6) != safe {
                        let held = pose_of(&d.command.T_D0_D6);
                        assert!(
                            references.iter().any(|r| {
                                let (mm, rad) = dist(&pose_of(r), &held);
                                mm < 1e-9 && rad < 1e-9
                            }),
                            "{}: a hold repeats the last safe pose or the output's reference",
                            rule.name
                        );
                        safe = Some(d.command.T_D0_D6);
                    }
                }
                GateState::Faulted | GateState::Disarmed => {
                    assert!(
                        !d.motion_allowed(),
                        "{}: {} sends nothing",
                        rule.name,
                        d.state()
                    );
                }
                GateState::Tracking => safe = Some(d.command.T_D0_D6),
            }
        }
        (rule.clear)(&mut rig);
        let (state, reasons) = (rig.state(), rig.reasons());
        let reason_gone = !reasons.contains(rule.reason);
        if state != rule.cleared || !reason_gone {
            failures.push(format!(
                "{}: after clearing expected {} without {}, got {} ({})",
                rule.name, rule.cleared, rule.reason, state, reasons
            ));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn holding_and_faulted_reasons_ride_on_every_command() {
    let mut rig = Rig::tracking(&config());
    rig.stream.flags = 0;
    for _ in 0..5 {
        let d = rig.sample();
        assert!(d.reasons().contains(Reasons::NOT_REGISTERED));
    }
    rig.stream.flags = TargetFlags::REGISTERED.bits();
    rig.stream.q_offset[0] = 1.0;
    for _ in 0..5 {
        let d = rig.sample();
        assert_eq!(d.state(), GateState::Faulted);
        assert!(d.reasons().contains(Reasons::ENCODER_JUMP));
    }
}

#[test]
fn the_workspace_box_bounds_the_command_not_just_the_target() {
    let cfg = tight_box();
    let mut rig = Rig::tracking(&cfg);
    rig.move_jaw([10.0, 0.0, 0.0], 400);
    for d in &rig.log {
        if d.motion_allowed() {
            assert!(
                d.command.T_D0_D6[3] <= cfg.workspace_max_mm[0] + 1e-9,
                "x {}",
                d.command.T_D0_D6[3]
            );
        }
    }
}
