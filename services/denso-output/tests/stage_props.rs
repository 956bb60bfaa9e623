//! Property test of the output stage: for random command streams with gaps, stalls
//! (batches), link drops and reconnects, NaN, bad stamps and jumps, nothing that reaches the
//! wire differs from the last pose sent (or, after a reconnect, from the robot's actual pose)
//! by more than the bound, and every command is answered, every refusal in its feedback with
//! the reference pose.

mod common;

use std::collections::HashMap;

use common::*;
use dynreg_denso_output::stage::{OutputStage, StageOutput};
use dynreg_denso_output::vet::{FLOAT_TOLERANCE_MM, FLOAT_TOLERANCE_RAD, JITTER_ALLOWANCE_NS};
use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{Command, Feedback, HeaderFlags, OutputRefusal};
use proptest::prelude::*;

/// What the gate (or a liar) does to one command.
#[derive(Debug, Clone, Copy)]
enum Lie {
    None,
    NanRows,
    NanJoints,
    ZeroStamp,
    FutureStamp,
    OldStamp,
    Jump(f64),
    NoMotion,
}

#[derive(Debug, Clone)]
enum Op {
    /// A batch of commands 2 ms apart (more than one: the output was late), each moving the
    /// gate's pose, handled this many ms after the newest was stamped.
    Batch(Vec<(f64, f64, Lie)>, u64),
    /// No command for this long (ms), the output waking every 5 ms.
    Gap(u64),
    /// The link drops.
    Drop,
    /// The link comes back, the robot found this far (mm) from the gate's pose.
    Reconnect(f64),
}

fn lie() -> impl Strategy<Value = Lie> {
    prop_oneof![
        12 => Just(Lie::None),
        1 => Just(Lie::NanRows),
        1 => Just(Lie::NanJoints),
        1 => Just(Lie::ZeroStamp),
        1 => Just(Lie::FutureStamp),
        1 => Just(Lie::OldStamp),
        2 => (-6.0f64..6.0).prop_map(Lie::Jump),
        1 => Just(Lie::NoMotion),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        10 => (
            prop::collection::vec((-0.15f64..0.15, -0.1f64..0.1, lie()), 1..5),
            prop_oneof![4 => Just(0u64), 1 => 0u64..25],
        )
            .prop_map(|(steps, late)| Op::Batch(steps, late)),
        2 => (1u64..400).prop_map(Op::Gap),
        1 => Just(Op::Drop),
        1 => (-3.0f64..3.0).prop_map(Op::Reconnect),
    ]
}

/// What the output measures from, as the test knows it from the wire.
#[derive(Debug, Clone, Copy)]
enum ModelRef {
    None,
    Actual(Pose),
    /// The pose, its gate stamp, when it went out.
    Sent(Pose, u64, u64),
}

struct Run {
    stage: OutputStage,
    link: FakeLink,
    clock: MockClock,
    out: StageOutput,
    model: ModelRef,
    seen_wire: usize,
    feedback: Vec<Feedback>,
    /// Count → (lie, newest of its batch with motion).
    commands: HashMap<u64, (Lie, bool)>,
}

impl Run {
    /// Checks what reached the wire since the last look and the refusals just made.
    fn check(&mut self) -> Result<(), TestCaseError> {
        let l = settings().limits;
        let j = JITTER_ALLOWANCE_NS as f64 * 1e-9;
        for w in &self.link.wire[self.seen_wire..] {
            let Wire::Sent { cmd, t_ns } = *w else {
                continue;
            };
            let pose = pose_of(&cmd.p);
            prop_assert!(cmd.q_rad.iter().all(|q| q.is_finite()));
            prop_assert!(cmd.t_cmd_ns != 0 && t_ns.saturating_sub(cmd.t_cmd_ns) <= l.max_age_ns);
            let (mm_bound, rad_bound, from) = match self.model {
                ModelRef::None => return Err(TestCaseError::fail("sent without a reference")),
                ModelRef::Actual(a) => (l.max_step_mm, l.max_step_rad, a),
                ModelRef::Sent(s, stamp_prev, t_prev) => {
                    // The gate's timeline (capped by the clock)...
                    let dt = cmd.t_cmd_ns.min(t_ns).saturating_sub(stamp_prev) as f64 * 1e-9 + j;
                    // ...and, independently, the wall time between the sends: delivery jitter
                    // is bounded by the age limit, so the wire never runs faster than that.
                    let wall = (t_ns - t_prev + l.max_age_ns) as f64 * 1e-9 + j;
                    (
                        l.max_step_mm.min(l.max_speed_mm_s * dt.min(wall)),
                        l.max_step_rad.min(l.max_speed_rad_s * dt.min(wall)),
                        s,
                    )
                }
            };
            let mm = translation_distance_mm(&from, &pose);
            let rad = rotation_distance_rad(&from, &pose);
            prop_assert!(
                mm <= mm_bound + FLOAT_TOLERANCE_MM && rad <= rad_bound + FLOAT_TOLERANCE_RAD,
                "a step of {mm} mm / {rad} rad reached the wire (bound {mm_bound} / {rad_bound}) from {:?}",
                self.model
            );
            self.model = ModelRef::Sent(pose, cmd.t_cmd_ns, t_ns);
        }
        self.seen_wire = self.link.wire.len();
        for fb in self.out.feedback.drain(..) {
            if fb.refusal != 0 {
                match self.model {
                    ModelRef::None => prop_assert_eq!(fb.reference_valid, 0),
                    ModelRef::Actual(p) | ModelRef::Sent(p, ..) => {
                        let r = reference_of(&fb);
                        prop_assert!(r.is_some(), "a refusal without the known reference");
                        prop_assert!(translation_distance_mm(&r.unwrap(), &p) < 1e-9);
                    }
                }
            }
            self.feedback.push(fb);
        }
        Ok(())
    }

    fn wake(&mut self, batch: &[Command]) -> Result<(), TestCaseError> {
        wake(
            &mut self.stage,
            &mut self.link,
            &self.clock,
            batch,
            &mut self.out,
        );
        self.check()
    }
}

fn run(ops: &[Op], deferring: bool) -> Result<(), TestCaseError> {
    let start = p_at(0.0, 0.0);
    let (stage, mut link, clock, out) = started(&start);
    link.deferring = deferring;
    let mut r = Run {
        stage,
        link,
        clock,
        out,
        model: ModelRef::Actual(pose_of(&start)),
        seen_wire: 0,
        feedback: Vec::new(),
        commands: HashMap::new(),
    };
    r.check()?;
    let (mut x, mut rz) = (0.0f64, 0.0f64);
    let mut count = 0u64;
    for op in ops {
        match op {
            Op::Batch(steps, late) => {
                let mut batch = Vec::new();
                for (i, &(dx, drz, lie)) in steps.iter().enumerate() {
                    r.clock.advance(2 * MS);
                    x += dx;
                    rz += drz;
                    if let Lie::Jump(d) = lie {
                        x += d;
                    }
                    count += 1;
                    let mut c = command(&at(x, rz), count, r.clock.now());
                    match lie {
                        Lie::NanRows => c.T_D0_D6[3] = f64::NAN,
                        Lie::NanJoints => c.q_robot_rad[4] = f64::NAN,
                        Lie::ZeroStamp => c.header.timeline.t_gate_send_ns = 0,
                        Lie::FutureStamp => c.header.timeline.t_gate_send_ns += 50 * MS,
                        Lie::OldStamp => c.header.timeline.t_gate_send_ns -= 30 * MS,
                        Lie::NoMotion => c.motion_allowed = 0,
                        Lie::None | Lie::Jump(_) => {}
                    }
                    let newest = i + 1 == steps.len() && c.motion_allowed != 0;
                    r.commands.insert(count, (lie, newest));
                    batch.push(c);
                }
                r.clock.advance(late * MS);
                r.wake(&batch)?;
            }
            Op::Gap(ms) => {
                let mut left = *ms;
                while left > 0 {
                    let d = left.min(5);
                    r.clock.advance(d * MS);
                    left -= d;
                    r.wake(&[])?;
                }
            }
            Op::Drop => {
                r.link.drop_link();
                r.model = ModelRef::None;
                r.wake(&[])?;
            }
            Op::Reconnect(off) => {
                if r.link.state != dynreg_denso_output::link::LinkState::Up {
                    let actual = p_at(x + off, rz);
                    r.link.reconnect_at(Some(actual));
                    r.model = ModelRef::Actual(pose_of(&actual));
                    r.wake(&[])?;
                }
            }
        }
    }
    r.stage
        .final_hold(&mut r.link, &r.clock.reader(), &mut r.out);
    r.check()?;

    // Every command answered exactly once; every unsent newest command says why.
    let sent: std::collections::HashSet<u64> = r.link.sent().iter().map(|c| c.count).collect();
    let mut answered: HashMap<u64, &Feedback> = HashMap::new();
    for fb in r.feedback.iter().filter(|f| f.command_count != 0) {
        prop_assert!(
            answered.insert(fb.command_count, fb).is_none(),
            "command {} answered twice",
            fb.command_count
        );
    }
    for (count, (lie, newest)) in &r.commands {
        let fb = answered.get(count);
        prop_assert!(fb.is_some(), "command {count} not answered");
        let fb = fb.unwrap();
        let refusal = OutputRefusal::from_code(fb.refusal);
        if refusal.is_some() {
            prop_assert!(!sent.contains(count), "refused and sent: {count}");
        }
        if !newest {
            prop_assert!(!sent.contains(count));
            continue;
        }
        let superseded = HeaderFlags(fb.header.flags).contains(HeaderFlags::SUPERSEDED);
        // A deferred command that died with the connection: unsent, the status says why.
        let link_lost = fb.status != dynreg_messages::OutputStatus::Ok.code()
            && fb.header.timeline.t_out_sent_ns == 0;
        prop_assert!(
            sent.contains(count) || superseded || refusal.is_some() || link_lost,
            "command {count} neither sent, superseded, refused nor lost with the link: {fb:?}"
        );
        let expected = match lie {
            Lie::NanRows | Lie::NanJoints => Some(OutputRefusal::NotFinite),
            Lie::ZeroStamp | Lie::FutureStamp => Some(OutputRefusal::BadStamp),
            Lie::OldStamp => Some(OutputRefusal::TooOld),
            _ => None,
        };
        if expected.is_some() {
            prop_assert_eq!(refusal, expected, "command {}", count);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn nothing_beyond_the_bound_reaches_the_wire_and_every_refusal_is_reported(
        ops in prop::collection::vec(op(), 1..120),
        deferring in any::<bool>(),
    ) {
        run(&ops, deferring)?;
    }
}
