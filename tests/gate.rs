//! The gate on the real processes: stop-and-replan on a sudden jaw jerk.

use std::time::{Duration, Instant};

use dynreg_kinematics::pose;
use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{
    Command, ControlOp, GateMode, GateState, HeaderFlags, ProcessKind, Reasons, Target,
};
use dynreg_runtime::Ports;
use dynreg_system_tests::Set;

#[test]
fn a_jerk_holds_within_one_period_and_stop_and_replan_resumes_after_stillness() {
    let mut set = Set::new("jerk", |t| t);
    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    // The jerk comes 3 s after the acquisition starts: register, switch mode and arm before.
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "jerk"],
    );
    let ports = Ports::new(set.instance(), "jerktest").unwrap();
    let targets = ports.subscriber::<Target>(Topic::Target, 8192).unwrap();
    let commands = ports.subscriber::<Command>(Topic::Command, 8192).unwrap();
    let started = Instant::now();
    set.register();
    let reply = set.control(
        ControlService::Gate,
        ControlOp::SetMode,
        GateMode::StopAndReplan.code(),
        Duration::from_secs(5),
    );
    assert_eq!(reply.accepted, 1, "mode: {}", reply.message);
    set.arm();
    assert!(
        started.elapsed() < Duration::from_millis(2800),
        "setting up took too long for the jerk at 3 s"
    );

    // Collected until the story is told: a hold on the jaw's motion, tracking again, and the
    // last 20 commands tracking within 0.5 mm of their targets.
    let mut all_targets: Vec<Target> = Vec::new();
    let mut all_commands: Vec<Command> = Vec::new();
    let told = |commands: &[Command], targets: &[Target]| {
        let Some(hold) = commands.iter().position(|c| {
            c.state == GateState::Holding.code() && Reasons(c.reasons).contains(Reasons::JAW_MOTION)
        }) else {
            return false;
        };
        let tail = &commands[hold..];
        tail.len() > 20
            && tail.iter().rev().take(20).all(|c| {
                c.state == GateState::Tracking.code()
                    && targets
                        .iter()
                        .rev()
                        .find(|t| t.header.seq == c.header.seq)
                        .is_some_and(|t| {
                            let commanded = pose::from_rows(&c.T_D0_D6).unwrap();
                            let wanted = pose::from_rows(&t.T_D0_D6).unwrap();
                            pose::translation_distance_mm(&commanded, &wanted) < 0.5
                        })
            })
    };
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        targets.drain(|t| all_targets.push(*t)).unwrap();
        commands.drain(|c| all_commands.push(*c)).unwrap();
        if told(&all_commands, &all_targets) {
            break;
        }
        assert!(
            Instant::now() < until,
            "no hold on the jerk and recovery within 20 s ({} commands)",
            all_commands.len()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    set.stop_all();

    let tracking = |c: &Command| c.state == GateState::Tracking.code();
    let hold = all_commands
        .iter()
        .find(|c| {
            c.state == GateState::Holding.code() && Reasons(c.reasons).contains(Reasons::JAW_MOTION)
        })
        .expect("the gate never held on the jerk");
    // The reference: the jaw where it was when the gate last tracked before that hold (a
    // host stall may have held it for other reasons before, so not simply the first).
    let last_tracked = all_commands
        .iter()
        .rfind(|c| {
            tracking(c) && HeaderFlags(c.header.flags).is_empty() && c.header.seq < hold.header.seq
        })
        .expect("the gate never tracked before the jerk");
    let reference = all_targets
        .iter()
        .find(|t| t.header.seq == last_tracked.header.seq)
        .expect("the tracked target");
    let reference = pose::from_rows(&reference.T_D0_implant).unwrap();
    // The motion crosses the 1 mm displacement threshold at this sample.
    let crossing = all_targets
        .iter()
        .filter(|t| t.header.seq > last_tracked.header.seq)
        .find(|t| {
            let p = pose::from_rows(&t.T_D0_implant).unwrap();
            pose::translation_distance_mm(&p, &reference) > 1.0
        })
        .expect("the jaw never moved");
    assert!(
        hold.header.seq <= crossing.header.seq + 1,
        "held at sample {} for a crossing at sample {} (more than one period later)",
        hold.header.seq,
        crossing.header.seq
    );
    // While holding (this hold, up to the release), the robot is told to stay where it was.
    let held_at = hold.T_D0_D6;
    let hold_index = all_commands
        .iter()
        .position(|c| std::ptr::eq(c, hold))
        .unwrap();
    let holding_moved = all_commands[hold_index..]
        .iter()
        .take_while(|c| c.state == GateState::Holding.code())
        .any(|c| c.motion_allowed != 0 && c.T_D0_D6 != held_at);
    assert!(!holding_moved, "a hold command moved the robot");

    // After the jaw has been still, tracking resumes through a bounded approach.
    let resumed = all_commands
        .iter()
        .position(|c| tracking(c) && c.header.seq > hold.header.seq)
        .expect("tracking never resumed after the jerk");
    let after: Vec<&Command> = all_commands[resumed..]
        .iter()
        .filter(|c| c.motion_allowed != 0)
        .collect();
    for pair in after.windows(2) {
        let a = pose::from_rows(&pair[0].T_D0_D6).unwrap();
        let b = pose::from_rows(&pair[1].T_D0_D6).unwrap();
        let step = pose::translation_distance_mm(&a, &b);
        assert!(
            step <= 1.0 + 1e-6,
            "a {step:.3} mm step after resuming (limit 1 mm)"
        );
    }
    let last = after.last().expect("commands after resuming");
    let last_target = all_targets
        .iter()
        .rev()
        .find(|t| t.header.seq == last.header.seq)
        .expect("the last command's target");
    let commanded = pose::from_rows(&last.T_D0_D6).unwrap();
    let wanted = pose::from_rows(&last_target.T_D0_D6).unwrap();
    assert!(
        pose::translation_distance_mm(&commanded, &wanted) < 0.5,
        "the robot did not reach the new target: {:.2} mm off",
        pose::translation_distance_mm(&commanded, &wanted)
    );
}
