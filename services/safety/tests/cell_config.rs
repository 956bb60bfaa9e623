//! The shipped `config/dynreg.toml`: its `[gate]` section parses, builds a gate with the
//! configured robot, and the robot's start pose is a safe place to arm from and track at.

use std::path::Path;

use dynreg_config::CellConfig;
use dynreg_kinematics::ik::RobotIk;
use dynreg_kinematics::pose::to_rows;
use dynreg_messages::{
    ControlOp, Feedback, GateState, Header, OutputStatus, Target, TargetFlags, Timeline,
};
use dynreg_safety::gate::{Gate, GateReply};

#[test]
fn the_cell_config_builds_a_gate_that_arms_and_tracks_at_the_start_pose() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    let cell = CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let chain = cell.robot_chain();
    let home = cell.robot_home_rad();
    let start = chain.fk(&home).expect("finite home");
    // The output reports the arm's FIG with its pose (its joints unknown here).
    let fig = RobotIk::new(chain.clone())
        .expect("closed form")
        .fig_of(&home);
    let mut gate = Gate::new(&cell.gate, RobotIk::new(chain).expect("closed form"), home)
        .unwrap_or_else(|e| panic!("{e}"));
    let ms = 1_000_000u64;
    let mut now = 1_000 * ms;
    gate.on_feedback(
        &Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: to_rows(&start),
            t_feedback_ns: now,
            fig_actual: fig,
            ..Feedback::default()
        },
        now,
    );
    let target = |seq: u64, now: u64| Target {
        header: Header {
            seq,
            session: 1,
            source: dynreg_messages::Source::Microscribe.code(),
            flags: 0,
            timeline: Timeline {
                t_sample_ns: now - 100_000,
                ..Timeline::default()
            },
        },
        T_D0_D6: to_rows(&start),
        registration_id: 1,
        flags: TargetFlags::REGISTERED.bits(),
        ..Target::default()
    };
    // Enough samples for the jaw speed to be measurable (half a speed window).
    // The output answers every command with the robot's pose (it stays at the start).
    let answer = |gate: &mut Gate, now: u64| {
        gate.on_feedback(
            &Feedback {
                status: OutputStatus::Ok.code(),
                pose_valid: 1,
                T_D0_D6_actual: to_rows(&start),
                reference_valid: 1,
                T_D0_D6_reference: to_rows(&start),
                t_feedback_ns: now,
                fig_actual: fig,
                ..Feedback::default()
            },
            now,
        )
    };
    let warm_up = (cell.gate.speed_window_ms / 2.0 / 2.0).ceil() as u64 + 3;
    for seq in 1..=warm_up {
        now += 2 * ms;
        gate.on_target(&target(seq, now), now);
        answer(&mut gate, now);
    }
    let out = gate.control(ControlOp::Arm, 0, now);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");
    for seq in warm_up + 1..=warm_up + 5 {
        now += 2 * ms;
        let d = gate.on_target(&target(seq, now), now);
        answer(&mut gate, now);
        assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
    }
}

/// With the cell's thresholds (a long, quiet speed window), a jerk like the `jerk` profile's
/// (8 mm in 50 ms) still stops the robot before it has followed far.
#[test]
fn the_cell_config_holds_on_a_jerk_before_the_robot_follows_far() {
    #[path = "common/mod.rs"]
    mod common;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    let cell = CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut rig = common::Rig::new(&cell.gate);
    rig.feedback_pose(&common::home_pose(), OutputStatus::Ok);
    rig.samples(60);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");
    rig.samples(60);
    assert_eq!(rig.state(), GateState::Tracking, "{}", rig.reasons());
    let before = rig.commanded();
    let mut held_after = None;
    for k in 1..=100 {
        if k <= 25 {
            rig.stream.translate([0.12, 0.28, -0.1]); // 8 mm over 25 samples (50 ms)
        }
        let d = rig.sample();
        if d.state() == GateState::Holding {
            held_after = Some(k);
            break;
        }
    }
    let k = held_after.expect("the jerk holds");
    let followed = common::dist(&before, &rig.commanded()).0;
    eprintln!("cell config: hold after {k} samples, robot followed {followed:.2} mm");
    assert!(k <= 20, "held only after {k} samples");
    assert!(
        followed <= 1.5,
        "the robot followed {followed:.2} mm of the 8 mm jerk"
    );
}
