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

/// The window the drill's target is judged over: 100 ms of the time the gate moved it.
const WINDOW_NS: u64 = 100_000_000;

/// The window the gate's tracking alone is measured over (printed): 1 s of tracking.
const DRILL_WINDOW_NS: u64 = 1_000_000_000;

/// How far the drill's target may lead the feed's worth in a window, mm. Registration hears
/// the gate's commands a sample or a few late; the move advances by the time they show the
/// drill moving, so when the gate holds, the last targets before the hold lead the held
/// drill by the feed over those few samples, covered when it moves again. Five 2 ms periods
/// at the feed (0.04 mm, a tenth of the window's feed) bound it. Measured at c8a16b6 + this
/// change: at most -0.003 to -0.009 mm (never beyond the feed's worth), quiet and beside two
/// CPU loops.
const LEAD_MM: f64 = FEED_MM_S * 0.010;

/// The flange's relation to the jaw in the command for a sample: `T_D0_implant⁻¹ · T_D0_D6`.
fn relation(implant: &[f64; 12], flange: &[f64; 12]) -> Pose {
    pose::from_rows(implant).unwrap().inverse() * pose::from_rows(flange).unwrap()
}

/// One command that moved the drill under the registration watched: on the clock of the
/// time the gate moved it (see [`moving_path`]), its relation to the jaw and its target's.
struct Point {
    tracked_ns: u64,
    commanded: Pose,
    target: Pose,
}

/// The commands `moves` (in order, one registration) as points on the clock of the time the
/// gate moved the drill: a command moving the drill (tracking, motion allowed, not
/// approaching) right after another adds the time between their samples; a hold (stale
/// input on a busy machine, say) or an approach (the drill retaking its place on the jaw
/// after a hold) adds nothing and is no point. Returns the points and the holds counted.
fn moving_path(
    moves: &[Command],
    target_of: &std::collections::HashMap<u64, ([f64; 12], [f64; 12])>,
) -> (Vec<Point>, usize) {
    let mut path = Vec::new();
    let (mut tracked_ns, mut last_moving, mut holds) = (0u64, None::<u64>, 0usize);
    for c in moves {
        let t = c.header.timeline.t_sample_ns;
        let moving = c.state == GateState::Tracking.code()
            && c.motion_allowed != 0
            && !Reasons(c.reasons).contains(Reasons::APPROACHING);
        if !moving {
            holds += usize::from(last_moving.is_some());
            last_moving = None;
            continue;
        }
        if let Some(last) = last_moving {
            tracked_ns += t.saturating_sub(last);
        }
        last_moving = Some(t);
        if let Some((implant, goal)) = target_of.get(&c.header.seq) {
            path.push(Point {
                tracked_ns,
                commanded: relation(implant, &c.T_D0_D6),
                target: relation(implant, goal),
            });
        }
    }
    (path, holds)
}

/// Over every window of `window_ns` of the time the gate moved the drill: the most a
/// relation (`which`) changed beyond `feed_mm_s` × the window, mm, and the fastest, mm/s.
fn beyond_feed(
    path: &[Point],
    which: fn(&Point) -> &Pose,
    window_ns: u64,
    feed_mm_s: f64,
) -> (f64, f64) {
    let (mut excess, mut fastest) = (f64::NEG_INFINITY, 0.0f64);
    let mut j = 0;
    for i in 0..path.len() {
        while j < path.len() && path[j].tracked_ns < path[i].tracked_ns + window_ns {
            j += 1;
        }
        if j == path.len() {
            break;
        }
        let dt = (path[j].tracked_ns - path[i].tracked_ns) as f64 * 1e-9;
        let d = pose::translation_distance_mm(which(&path[i]), which(&path[j]));
        excess = excess.max(d - feed_mm_s * dt);
        fastest = fastest.max(d / dt);
    }
    (excess, fastest)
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
    // The gate's own tracking moves the drill relative to the jaw (its limiter lags the
    // target by a varying amount: up to ~0.4 mm here, on a 2.2 mm/s drift): measured on the
    // relation the plan does not move yet, over the windows the drill is judged by.
    // Registration hears the gate track from its commands meanwhile.
    let mut target_of = std::collections::HashMap::new();
    let mut tracking: Vec<Command> = Vec::new();
    let until = Instant::now() + Duration::from_secs(20);
    let jitter = loop {
        targets
            .drain(|t| {
                target_of.insert(t.header.seq, (t.T_D0_implant, t.T_D0_D6));
            })
            .unwrap();
        commands
            .drain(|c| {
                if c.registration_id == captured {
                    tracking.push(*c);
                }
            })
            .unwrap();
        let (path, _) = moving_path(&tracking, &target_of);
        if path.last().is_some_and(|p| p.tracked_ns > 2_000_000_000) {
            break beyond_feed(&path, |p| &p.commanded, DRILL_WINDOW_NS, 0.0).0;
        }
        assert!(
            Instant::now() < until,
            "2 s of tracking took more than 20 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    eprintln!("tracking alone moved the drill up to {jitter:.4} mm relative to the jaw in 1 s");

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
    // Every target and command under the move's id, judged once the move is over (a
    // command may be read before the target it answered).
    let mut target_of = std::collections::HashMap::new();
    let mut moves: Vec<Command> = Vec::new();
    let mut remaining = f64::INFINITY;
    let mut done_at = None;
    let mut tpath: Vec<(u64, Pose)> = Vec::new();
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        targets
            .drain(|t| {
                if t.registration_id == moving {
                    target_of.insert(t.header.seq, (t.T_D0_implant, t.T_D0_D6));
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
                if c.registration_id == moving {
                    moves.push(*c);
                }
            })
            .unwrap();
        // Done, and the command had half a second to settle at the step.
        if let (Some(end), Some(c)) = (done_at, moves.last())
            && c.header.timeline.t_sample_ns > end + 500_000_000
        {
            break;
        }
        assert!(
            Instant::now() < until,
            "the move did not end within 60 s ({remaining:.1} mm to go, {} commands)",
            moves.len()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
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

    // On the clock of the time the gate moved the drill: what it was told (the target's
    // relation: registration's feed, which must not go on while the drill stands), over
    // every 100 ms. What the commands did adds the gate's own tracking error (its limiter
    // lags the target by a varying amount, up to ~1 mm at these speeds: measured and
    // printed, not judged against the feed, since it is there without any plan move; see
    // the report of issue 18's follow-up and docs/gate.md).
    let (path, holds) = moving_path(&moves, &target_of);
    let approach = moves
        .iter()
        .filter(|c| Reasons(c.reasons).contains(Reasons::APPROACHING))
        .count();
    eprintln!(
        "{} moving commands, {holds} holds, {approach} approaching",
        path.len()
    );
    assert!(path.len() > 500, "{} commands", path.len());
    // An approach (the drill retaking its place on the jaw, which moved on while it stood)
    // only ever follows a hold or the arming, never interrupts the feed; it consents to no
    // feed (the target check below spans it on a clock that stands still meanwhile).
    let mut after_motion = false;
    for c in &moves {
        let approaching = Reasons(c.reasons).contains(Reasons::APPROACHING);
        assert!(
            !(approaching && after_motion),
            "an approach in the middle of the feed"
        );
        after_motion =
            !approaching && c.state == GateState::Tracking.code() && c.motion_allowed != 0;
    }
    let (target_excess, target_fastest) = beyond_feed(&path, |p| &p.target, WINDOW_NS, FEED_MM_S);
    let (excess, fastest) = beyond_feed(&path, |p| &p.commanded, WINDOW_NS, FEED_MM_S);
    let lag = path
        .iter()
        .map(|p| pose::translation_distance_mm(&p.commanded, &p.target))
        .fold(0.0, f64::max);
    eprintln!(
        "over 100 ms of motion: the target relation at most {target_excess:.4} mm beyond the \
         feed's worth ({target_fastest:.2} mm/s); the command's {excess:.4} mm \
         ({fastest:.2} mm/s; feed {FEED_MM_S} mm/s; the gate's tracking lag up to {lag:.3} \
         mm, {jitter:.4} mm per second of tracking alone)"
    );
    assert!(
        target_excess <= LEAD_MM,
        "the drill was told to move relative to the jaw {target_excess:.4} mm beyond the \
         feed's worth in 100 ms of motion ({target_fastest:.2} mm/s, feed {FEED_MM_S})"
    );
    assert!(
        target_fastest > FEED_MM_S * 0.5,
        "it moved: {target_fastest:.2} mm/s"
    );
    // It got there: registration's last relation is the entry's, and the last command is
    // at it within the gate's own tracking error as this run measured it before the move
    // (tracking alone, `jitter`: the limiter trails a moving jaw by a varying amount, with
    // no plan move at all).
    let config = dynreg_config::CellConfig::load(&set.config).unwrap();
    let entry = config.plan.step("entry").unwrap().T_implant_tool() * config.T_D6_tool().inverse();
    let fed = tpath.last().unwrap().1;
    let fed_off = pose::translation_distance_mm(&fed, &entry);
    assert!(
        fed_off < 0.05,
        "registration fed {fed_off:.3} mm from the entry"
    );
    let last = path.last().unwrap().commanded;
    let off = pose::translation_distance_mm(&last, &entry);
    assert!(
        off < 0.2 + jitter,
        "the last command is {off:.3} mm from the entry (the gate's tracking error alone: \
         {jitter:.3} mm)"
    );
    // And the first commands were where the drill was (no jump at arming).
    let first = path[0].commanded;
    let start_off = pose::translation_distance_mm(&first, &path[10.min(path.len() - 1)].commanded);
    assert!(
        start_off < 0.5,
        "{start_off:.3} mm in the first 10 commands"
    );
    set.stop_all();
}
