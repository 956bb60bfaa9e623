//! Moves along the treatment plan on the real processes, written as the attack: a plan step
//! asked for while the gate tracks (it moved the drill 40 mm into bone at the limiter's
//! 50 mm/s, unarmed), then the procedure done right (hold, step, arm the new id) with the
//! drill's travel relative to the jaw measured from the gate's commands: never faster than
//! `[plan] feed_mm_s`, and it gets there.

use std::time::{Duration, Instant};

use dynreg_kinematics::{Pose, pose};
use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{
    Command, ControlOp, GateState, ProcessKind, Reasons, ReplyCode, Target, TargetFlags,
};
use dynreg_runtime::Ports;
use dynreg_system_tests::Set;

/// The feed the test configures, mm/s (a short move; the shipped default is 1 mm/s).
const FEED_MM_S: f64 = 4.0;

/// The flange's relation to the jaw in the command for a sample: `T_D0_implant⁻¹ · T_D0_D6`.
fn relation(implant: &[f64; 12], flange: &[f64; 12]) -> Pose {
    pose::from_rows(implant).unwrap().inverse() * pose::from_rows(flange).unwrap()
}

#[test]
fn a_plan_step_is_refused_while_tracking_and_fed_at_the_feed_once_armed() {
    // Latency compensation off: its prediction puts the commanded drill up to
    // `max_distance_mm` ahead of the *measured* jaw, which is tracking, not the plan; the
    // gate's plan-jump rule reads the measured target either way.
    let mut set = Set::new("planstep", |t| {
        t.replace(
            "[[plan.steps]]\nname = \"approach\"",
            &format!("[plan]\nfeed_mm_s = {FEED_MM_S}\n\n[[plan.steps]]\nname = \"approach\""),
        )
        .replace(
            "[registration.compensation]\nenabled = true",
            "[registration.compensation]\nenabled = false",
        )
    });
    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "slow-drift"],
    );
    let ports = Ports::new(set.instance(), "plansteptest").unwrap();
    let targets = ports.subscriber::<Target>(Topic::Target, 8192).unwrap();
    let commands = ports.subscriber::<Command>(Topic::Command, 8192).unwrap();
    set.register();
    let captured = set.arm().registration_id;
    set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        s.state == GateState::Tracking.code() && s.registration_id == captured
    });
    // Registration hears the gate track from its commands within a few ms.
    std::thread::sleep(Duration::from_millis(100));

    // The attack: osteotomy (step 3) while tracking. Refused, typed; nothing changes.
    let refused = set.control(
        ControlService::Registration,
        ControlOp::PlanStep,
        3,
        Duration::ZERO,
    );
    assert_eq!(
        refused.code,
        ReplyCode::StepWhileTracking.code(),
        "{}",
        refused.message
    );
    assert_eq!(refused.accepted, 0);
    assert_eq!(set.registration_in_use(), captured);

    // The procedure: hold, select the entry (step 2), read the reply, arm the new id.
    set.require(
        ControlService::Gate,
        ControlOp::Hold,
        Duration::from_secs(5),
        &["safety"],
    );
    set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        s.state == GateState::Holding.code()
    });
    std::thread::sleep(Duration::from_millis(100));
    let selected = set.control(
        ControlService::Registration,
        ControlOp::PlanStep,
        2,
        Duration::from_secs(5),
    );
    assert_eq!(
        selected.code,
        ReplyCode::PlanStepSet.code(),
        "{}",
        selected.message
    );
    let moving = selected.registration_id;
    assert!(moving != 0 && moving != captured);
    let text = selected.message.as_str().to_owned();
    assert!(
        text.contains(&format!("{moving:016x}")) && text.contains("step 2 entry depth 0.0 mm"),
        "{text}"
    );
    // The registration's heartbeat (dynreg status) names the step and the distance.
    let beat = set.wait_for_heartbeat(ProcessKind::Registration, Duration::from_secs(5), |s| {
        s.detail.as_str().contains("step 2 entry")
    });
    assert!(beat.detail.as_str().contains("arm it"), "{}", beat.detail);
    // Unarmed, nothing moves: the gate holds on the new id.
    let held = set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        Reasons(s.reasons).contains(Reasons::NOT_REGISTERED)
    });
    assert_eq!(held.state, GateState::Holding.code());

    // Arm it and watch the commands until the move is over.
    targets.drain(|_| {}).unwrap();
    commands.drain(|_| {}).unwrap();
    let armed = set.arm_naming(moving);
    assert_eq!(armed.accepted, 1, "{}", armed.message);
    let mut implant_of = std::collections::HashMap::new();
    let mut remaining = f64::INFINITY;
    // (t_sample_ns, relation) of every motion command under the move's id.
    // A hold (stale input on a busy machine, say) breaks the path into runs: the drill
    // stands while the jaw drifts on, then catches up with the jaw, which is tracking, not
    // the plan.
    let mut path: Vec<(u64, Pose, u32)> = Vec::new();
    let mut run = 0u32;
    let mut done_at = None;
    let mut approach = 0usize;
    let mut tpath: Vec<(u64, Pose)> = Vec::new();
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        targets
            .drain(|t| {
                if t.registration_id == moving {
                    implant_of.insert(t.header.seq, t.T_D0_implant);
                    tpath.push((
                        t.header.timeline.t_sample_ns,
                        relation(&t.T_D0_implant, &t.T_D0_D6_measured),
                    ));
                    if TargetFlags(t.flags).contains(TargetFlags::PLANNED_MOVE) {
                        remaining = f64::from(t.plan_remaining_um) / 1000.0;
                    } else if done_at.is_none() {
                        done_at = Some(t.header.timeline.t_sample_ns);
                        remaining = 0.0;
                    }
                }
            })
            .unwrap();
        commands
            .drain(|c| {
                let tracking = c.state == GateState::Tracking.code()
                    && !Reasons(c.reasons).contains(Reasons::APPROACHING);
                if c.registration_id == moving && !tracking {
                    run += 1;
                }
                if c.registration_id == moving
                    && c.motion_allowed != 0
                    && c.state == GateState::Tracking.code()
                    && let Some(implant) = implant_of.get(&c.header.seq)
                {
                    // After the hold the gate first catches up with the jaw's drift
                    // meanwhile (a bounded approach, not the plan): counted apart.
                    if Reasons(c.reasons).contains(Reasons::APPROACHING) {
                        approach += 1;
                        return;
                    }
                    path.push((
                        c.header.timeline.t_sample_ns,
                        relation(implant, &c.T_D0_D6),
                        run,
                    ));
                }
            })
            .unwrap();
        // Done, and the command had half a second to settle at the step.
        if let (Some(end), Some(&(t, _, _))) = (done_at, path.last())
            && t > end + 500_000_000
        {
            break;
        }
        assert!(
            Instant::now() < until,
            "the move did not end within 60 s ({remaining:.1} mm to go, {} commands)",
            path.len()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(path.len() > 500, "{} commands", path.len());
    // What registration fed: the targets' measured relation, at the feed.
    let mut target_fastest = 0.0f64;
    for w in tpath.windows(50) {
        let dt = (w[49].0 - w[0].0) as f64 * 1e-9;
        target_fastest = target_fastest.max(pose::translation_distance_mm(&w[0].1, &w[49].1) / dt);
    }
    assert!(
        target_fastest <= FEED_MM_S * 1.05,
        "registration fed {target_fastest:.2} mm/s, the feed is {FEED_MM_S}"
    );

    assert!(
        approach < 100,
        "{approach} approaching commands: more than the jaw's drift"
    );
    eprintln!(
        "{} commands in {} runs, {approach} approaching",
        path.len(),
        run + 1
    );
    // No travel faster than the feed: over every second of sample time, the commanded
    // flange moved relative to the jaw at most the feed's worth, plus 0.2 mm: after each
    // short hold (stale input on a busy machine: hundreds here) the drill stood while the
    // target went on, and the limiter closes that sub-step gap a little faster than the
    // feed (measured at 100 ms windows: up to ~7 mm/s at a 4 mm/s feed, on a loaded host).
    let window = 1_000_000_000u64;
    let mut fastest = 0.0f64;
    let mut j = 0;
    for i in 0..path.len() {
        while j < path.len() && path[j].0 < path[i].0 + window {
            j += 1;
        }
        if j == path.len() {
            break;
        }
        let dt = (path[j].0 - path[i].0) as f64 * 1e-9;
        let d = pose::translation_distance_mm(&path[i].1, &path[j].1);
        fastest = fastest.max(d / dt);
    }
    assert!(
        fastest <= FEED_MM_S * 1.05 + 0.2,
        "the drill moved relative to the jaw at {fastest:.2} mm/s, the feed is {FEED_MM_S}"
    );
    eprintln!("fastest over 1 s: {fastest:.2} mm/s relative to the jaw (feed {FEED_MM_S})");
    assert!(fastest > FEED_MM_S * 0.5, "it moved: {fastest:.2} mm/s");
    // It got there: the last command's relation is the entry's.
    let config = dynreg_config::CellConfig::load(&set.config).unwrap();
    let entry = config.plan.step("entry").unwrap().T_implant_tool() * config.T_D6_tool().inverse();
    let last = path.last().unwrap().1;
    let off = pose::translation_distance_mm(&last, &entry);
    assert!(off < 0.2, "{off:.3} mm from the entry");
    // And the first commands were where the drill was (no jump at arming).
    let first = path[0].1;
    let start_off = pose::translation_distance_mm(&first, &path[10.min(path.len() - 1)].1);
    assert!(
        start_off < 0.5,
        "{start_off:.3} mm in the first 10 commands"
    );
    set.stop_all();
}
