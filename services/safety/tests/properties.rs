//! Property: whatever arrives (random targets with NaN, jumps, plan steps, other sessions,
//! random timing, random operator requests, random feedback, an output that falls silent or
//! refuses commands), every command that lets the robot move is within the joint limits and
//! the workspace, within one step (and the speed limit) of the last safe pose (or of the
//! output's reference pose the gate re-seated at, which must be one the output reported),
//! and is either that pose (a hold) or a limited step on the straight way toward the target;
//! Faulted stays Faulted until a reset is accepted.

mod common;

use common::*;
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{from_rows, rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{ControlOp, GateState, OutputStatus};
use dynreg_safety::gate::{Decision, GateConfig};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

#[derive(Debug, Clone)]
enum Glitch {
    None,
    Nan,
    NotOrthonormal,
    Absurd,
    EncoderJump,
    /// A one-sample jump of the flange target (a registration glitch).
    Spike([f64; 3]),
    /// A plan step: the target moves for good.
    PlanStep([f64; 3]),
    Unregistered,
    OtherRegistration,
    Duplicate,
    Late,
}

#[derive(Debug, Clone)]
enum Event {
    /// A sample `dt_us` after the last event, the jaw moved by `v` (mm/s) and `w` (rad/s).
    Sample {
        dt_us: u64,
        v: [f64; 3],
        w: [f64; 3],
        glitch: Glitch,
    },
    /// A wake-up without a target.
    Tick { dt_us: u64 },
    /// Feedback: mirror the last command, report a pose offset from it, or a status.
    Feedback {
        offset_mm: [f64; 3],
        status: u32,
        mirror: bool,
    },
    /// An operator request (any code, any argument).
    Control { op: u32, arg: u32 },
    /// The output stops answering (SIGSTOP) or resumes.
    Mute(bool),
    /// The output refuses the next `n` motion commands.
    Refuse(usize),
    /// The acquisition restarts (new session).
    Swap,
    /// One target from another, concurrent session.
    Intruder,
}

fn glitch() -> impl Strategy<Value = Glitch> {
    prop_oneof![
        150 => Just(Glitch::None),
        1 => Just(Glitch::Nan),
        1 => Just(Glitch::NotOrthonormal),
        1 => Just(Glitch::Absurd),
        1 => Just(Glitch::EncoderJump),
        1 => prop::array::uniform3(-400.0..400.0f64).prop_map(Glitch::Spike),
        4 => prop::array::uniform3(-15.0..15.0f64).prop_map(Glitch::PlanStep),
        1 => Just(Glitch::Unregistered),
        1 => Just(Glitch::OtherRegistration),
        1 => Just(Glitch::Duplicate),
        1 => Just(Glitch::Late),
    ]
}

fn dt_us() -> impl Strategy<Value = u64> {
    prop_oneof![
        60 => Just(2000u64),
        5 => 0..20_000u64,
        1 => 0..300_000u64,
    ]
}

/// Mostly followable jaw speeds (mm/s), sometimes fast ones.
fn jaw_speed() -> impl Strategy<Value = [f64; 3]> {
    prop_oneof![
        30 => prop::array::uniform3(-8.0..8.0f64),
        1 => prop::array::uniform3(-80.0..80.0f64),
    ]
}

/// Mostly slow jaw turns (rad/s), sometimes fast ones.
fn jaw_turn() -> impl Strategy<Value = [f64; 3]> {
    prop_oneof![
        30 => prop::array::uniform3(-0.05..0.05f64),
        1 => prop::array::uniform3(-0.8..0.8f64),
    ]
}

fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        150 => (dt_us(), jaw_speed(), jaw_turn(), glitch())
            .prop_map(|(dt_us, v, w, glitch)| Event::Sample { dt_us, v, w, glitch }),
        8 => dt_us().prop_map(|dt_us| Event::Tick { dt_us }),
        12 => (prop::array::uniform3(-20.0..20.0f64), prop_oneof![8 => Just(2u32), 1 => 0..7u32], prop::bool::weighted(0.7))
            .prop_map(|(offset_mm, status, mirror)| Event::Feedback { offset_mm, status, mirror }),
        25 => (prop_oneof![6 => Just(1u32), 3 => Just(3u32), 2 => 0..10u32], 0..4u32).prop_map(|(op, arg)| Event::Control { op, arg }),
        2 => prop::bool::weighted(0.4).prop_map(Event::Mute),
        2 => (1..4usize).prop_map(Event::Refuse),
        1 => Just(Event::Swap),
        1 => Just(Event::Intruder),
    ]
}

/// What the checker remembers between events.
struct Checker {
    config: GateConfig,
    /// Time of the last motion command or accepted arming (the limiter's clock).
    t_last_motion: Option<u64>,
    faulted: bool,
    /// Tracking commands that moved (the strongest checks ran on these).
    moves: usize,
    /// Re-seats seen (the gate's count).
    reseats: u64,
    /// Feedback given to the gate before the current decision was made.
    fed: usize,
}

impl Checker {
    /// Check decision `d` of `rig`'s gate. `before` is the last safe pose before it; when the
    /// gate re-seated it at the output's reference pose meanwhile, that pose takes its place,
    /// and it must be a pose the output reported to measure from.
    fn check_decision(
        &mut self,
        rig: &Rig,
        d: &Decision,
        before: Option<[f64; 12]>,
        target: Option<Pose>,
    ) {
        let (reseats, pose) = rig.gate.reseats();
        let mut before = before;
        if reseats != self.reseats {
            let pose = pose.expect("a re-seat has a pose");
            let at = from_rows(&pose).expect("a re-seat pose is a proper pose");
            assert!(
                rig.feedbacks[..self.fed].iter().any(|f| from_rows(&f.2)
                    .is_ok_and(|p| translation_distance_mm(&p, &at) < 1e-9
                        && rotation_distance_rad(&p, &at) < 1e-9)),
                "re-seated at a pose the output never reported"
            );
            self.reseats = reseats;
            before = Some(pose);
        }
        self.fed = rig.feedbacks.len();
        self.check(d, before, target, rig.now);
    }

    fn check(&mut self, d: &Decision, before: Option<[f64; 12]>, target: Option<Pose>, now: u64) {
        let c = &d.command;
        let state = d.state();
        if self.faulted {
            assert_eq!(
                state,
                GateState::Faulted,
                "Faulted is latched until an accepted reset"
            );
        }
        if state == GateState::Faulted {
            self.faulted = true;
        }
        if !d.motion_allowed() {
            return;
        }
        assert!(
            matches!(state, GateState::Tracking | GateState::Holding),
            "{state} moves"
        );
        let pose = from_rows(&c.T_D0_D6).expect("a motion command is a proper pose");
        // Within the joint limits, and the joints are the pose's.
        chain()
            .check_limits(&c.q_robot_rad)
            .expect("commanded joints within limits");
        let fk = chain().fk(&c.q_robot_rad).expect("finite joints");
        assert!(
            translation_distance_mm(&fk, &pose) < 1e-6,
            "joints and pose disagree"
        );
        // Within the workspace.
        let t = pose.translation.vector;
        for i in 0..3 {
            assert!(
                t[i] >= self.config.workspace_min_mm[i] - 1e-9
                    && t[i] <= self.config.workspace_max_mm[i] + 1e-9,
                "outside the workspace: {t:?}"
            );
        }
        // Within one step (and the speed limit) of the last safe pose.
        let before = before.expect("a motion command has a last safe pose");
        let safe = from_rows(&before).expect("safe pose");
        let (step_mm, step_rad) = (
            translation_distance_mm(&safe, &pose),
            rotation_distance_rad(&safe, &pose),
        );
        assert!(
            step_mm <= self.config.max_step_mm + 1e-9,
            "step {step_mm} mm"
        );
        assert!(
            step_rad <= self.config.max_step_deg.to_radians() + 1e-9,
            "step {step_rad} rad"
        );
        let hold_after = (self.config.hold_after_ms * 1e6) as u64;
        let dt_s = self
            .t_last_motion
            .map_or(0, |t| now.saturating_sub(t).min(hold_after)) as f64
            * 1e-9;
        assert!(
            step_mm <= self.config.max_speed_mm_s * dt_s + 1e-9,
            "{step_mm} mm in {dt_s} s"
        );
        self.t_last_motion = Some(now);
        if state == GateState::Holding {
            assert_eq!(
                c.T_D0_D6, before,
                "a hold repeats the last safe pose exactly"
            );
        }
        if c.T_D0_D6 == before {
            return;
        }
        self.moves += 1;
        // Tracking: on the straight way from the safe pose toward the target, not past it,
        // the same fraction of the way in translation and rotation.
        let target = target.expect("tracking needs a valid target");
        let (all_mm, all_rad) = (
            translation_distance_mm(&safe, &target),
            rotation_distance_rad(&safe, &target),
        );
        let (rest_mm, rest_rad) = (
            translation_distance_mm(&pose, &target),
            rotation_distance_rad(&pose, &target),
        );
        assert!(
            (step_mm + rest_mm - all_mm).abs() < 1e-6,
            "off the line: {step_mm}+{rest_mm} vs {all_mm}"
        );
        assert!(
            (step_rad + rest_rad - all_rad).abs() < 1e-6,
            "off the arc: {step_rad}+{rest_rad} vs {all_rad}"
        );
        if all_mm > 1e-3 && all_rad > 1e-4 {
            let (s_t, s_r) = (step_mm / all_mm, step_rad / all_rad);
            assert!((s_t - s_r).abs() < 1e-3, "fractions differ: {s_t} vs {s_r}");
        }
    }
}

/// Run `events`; returns (tracking commands that moved, re-seats at the output's reference).
fn run(events: &[Event]) -> (usize, u64) {
    let config = config();
    let mut rig = Rig::new(&config);
    rig.feedback_pose(&home_pose(), OutputStatus::Ok);
    let mut checker = Checker {
        config: config.clone(),
        t_last_motion: None,
        faulted: false,
        moves: 0,
        reseats: 0,
        fed: 0,
    };
    let mut intruder = Stream::at_home(0xBAD);
    let home_implant = rig.stream.implant;
    let mut last_target: Option<dynreg_messages::Target> = None;

    for e in events {
        match e {
            Event::Sample {
                dt_us,
                v,
                w,
                glitch,
            } => {
                rig.now += dt_us * 1000;
                let dt = *dt_us as f64 * 1e-6;
                // The acquisition keeps counting while samples are lost on the way.
                rig.stream.seq += (dt_us * 1000 / PERIOD).saturating_sub(1);
                // The jaw wanders but is pulled back toward where it was registered.
                let off = rig.stream.implant.translation.vector - home_implant.translation.vector;
                let pull = [v[0] - 2.0 * off.x, v[1] - 2.0 * off.y, v[2] - 2.0 * off.z];
                rig.stream.translate(pull.map(|x| x * dt));
                let turned =
                    (rig.stream.implant.rotation * home_implant.rotation.inverse()).scaled_axis();
                let w = Vector3::from(*w) - turned * 2.0;
                if w.norm() > 1e-12 {
                    rig.stream.rotate([w.x, w.y, w.z], w.norm() * dt);
                }
                let mut s = rig.stream.clone();
                match glitch {
                    Glitch::EncoderJump => s.q_offset[3] = 0.5,
                    Glitch::Spike(d) => shift_flange(&mut s, *d),
                    Glitch::PlanStep(d) => {
                        shift_flange(&mut rig.stream, *d);
                        s = rig.stream.clone();
                    }
                    Glitch::Unregistered => s.flags = 0,
                    Glitch::OtherRegistration => s.registration_id = 9,
                    Glitch::Late => s.age_ns = 80 * MS,
                    _ => {}
                }
                let mut t = match (glitch, last_target) {
                    (Glitch::Duplicate, Some(t)) => t,
                    _ => s.next(rig.now),
                };
                rig.stream.seq = rig.stream.seq.max(s.seq);
                match glitch {
                    Glitch::Nan => t.T_D0_D6[7] = f64::NAN,
                    Glitch::NotOrthonormal => t.T_D0_implant[5] = 0.7,
                    Glitch::Absurd => t.T_D0_implant[11] = 1.0e7,
                    _ => {}
                }
                last_target = Some(t);
                let valid = from_rows(&t.T_D0_D6).ok();
                let before = rig.gate.last_safe_pose();
                checker.fed = rig.feedbacks.len();
                let d = rig.gate.on_target(&t, rig.now);
                checker.check_decision(&rig, &d, before, valid);
                rig.record(d);
            }
            Event::Tick { dt_us } => {
                rig.now += dt_us * 1000;
                let before = rig.gate.last_safe_pose();
                checker.fed = rig.feedbacks.len();
                if let Some(d) = rig.gate.on_tick(rig.now) {
                    checker.check_decision(&rig, &d, before, None);
                    rig.record(d);
                }
            }
            Event::Feedback {
                offset_mm,
                status,
                mirror,
            } => {
                let mut pose = match rig.last.filter(|_| *mirror) {
                    Some(d) => pose_of_or_home(&d.command.T_D0_D6),
                    None => home_pose(),
                };
                pose.translation.vector +=
                    Vector3::from(*offset_mm) * if *mirror { 0.0 } else { 1.0 };
                let fb = dynreg_messages::Feedback {
                    status: *status,
                    pose_valid: 1,
                    T_D0_D6_actual: dynreg_kinematics::pose::to_rows(&pose),
                    t_feedback_ns: rig.now,
                    ..Default::default()
                };
                rig.publish(fb);
            }
            Event::Control { op, arg } => {
                let was = rig.gate.state();
                let reply = rig.gate.control_request(
                    &dynreg_messages::ControlRequest {
                        op: *op,
                        arg: *arg,
                        token: 1,
                        ..Default::default()
                    },
                    rig.now,
                );
                if reply.accepted != 0 && *op == ControlOp::Reset.code() {
                    checker.faulted = false;
                }
                if checker.faulted {
                    assert_eq!(
                        rig.gate.state(),
                        GateState::Faulted,
                        "request {op} left Faulted"
                    );
                }
                if reply.accepted != 0 && *op == ControlOp::Arm.code() && was == GateState::Disarmed
                {
                    checker.t_last_motion = Some(rig.now);
                }
            }
            Event::Mute(mute) => rig.mute = *mute,
            Event::Refuse(n) => rig.refuse_next = *n,
            Event::Swap => {
                rig.stream.session = rig.stream.session.wrapping_add(0x1000);
                rig.stream.seq = 0;
            }
            Event::Intruder => {
                rig.now += 500_000;
                let t = intruder.next(rig.now);
                let before = rig.gate.last_safe_pose();
                checker.fed = rig.feedbacks.len();
                let d = rig.gate.on_target(&t, rig.now);
                checker.check_decision(&rig, &d, before, from_rows(&t.T_D0_D6).ok());
                rig.record(d);
            }
        }
    }
    (checker.moves, checker.reseats)
}

/// Shift the stream's flange target by `d_mm` in the base frame.
fn shift_flange(s: &mut Stream, d: [f64; 3]) {
    let shift = Pose::from_parts(
        Translation3::new(d[0], d[1], d[2]),
        UnitQuaternion::identity(),
    );
    s.implant_d6 = s.implant.inverse() * shift * s.implant * s.implant_d6;
}

fn pose_of_or_home(rows: &[f64; 12]) -> Pose {
    from_rows(rows).unwrap_or_else(|_| home_pose())
}

proptest! {
    // 64 cases by default; PROPTEST_CASES=5000 for a long hunt.
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64),
        ..ProptestConfig::default()
    })]

    #[test]
    fn nothing_unsafe_reaches_the_robot(events in prop::collection::vec(event(), 100..400)) {
        run(&events);
    }
}

/// The generator makes the robot track (move toward targets) in most runs: a property over
/// commands that never happen would prove nothing.
#[test]
fn random_runs_do_command_motion() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let strategy = prop::collection::vec(event(), 400..401);
    let runs: Vec<(usize, u64)> = (0..8)
        .map(|_| run(&strategy.new_tree(&mut runner).expect("tree").current()))
        .collect();
    let moving_runs = runs.iter().filter(|r| r.0 > 30).count();
    assert!(
        moving_runs >= 5,
        "only {moving_runs} of 8 runs tracked: {runs:?}"
    );
    // ... and the output's silences and refusals make the gate re-seat and move on from
    // there: the re-seat checks ran too.
    let reseating_runs = runs.iter().filter(|r| r.0 > 30 && r.1 > 0).count();
    assert!(
        reseating_runs >= 3,
        "only {reseating_runs} of 8 runs re-seated: {runs:?}"
    );
}
