//! The output stage with a scripted link and a mock clock: vetting before the wire, the
//! reference pose, refusals in feedback, the batch rule, slave-mode deferral, the idle
//! read-back and the final hold. No controller, no IPC.

mod common;

use common::*;
use dynreg_denso_output::link::LinkState;
use dynreg_denso_output::stage::{Event, OutputStage, StageOutput};
use dynreg_denso_output::vet::Reference;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{Command, HeaderFlags, OutputRefusal, OutputStatus};

fn refusal(fb: &dynreg_messages::Feedback) -> Option<OutputRefusal> {
    OutputRefusal::from_code(fb.refusal)
}

fn flags(fb: &dynreg_messages::Feedback) -> HeaderFlags {
    HeaderFlags(fb.header.flags)
}

/// Streams commands moving 0.1 mm per 2 ms (50 mm/s) from `x0`; returns the next x and count.
fn track(
    stage: &mut OutputStage,
    link: &mut FakeLink,
    clock: &MockClock,
    out: &mut StageOutput,
    x0: f64,
    first_count: u64,
    n: u64,
) -> (f64, u64) {
    let mut x = x0;
    for k in 0..n {
        clock.advance(2 * MS);
        x += 0.1;
        let c = command(&at(x, 0.0), first_count + k, clock.now());
        wake(stage, link, clock, &[c], out);
    }
    (x, first_count + n)
}

#[test]
fn a_stall_jump_is_refused_and_the_next_step_from_the_reference_clears_it() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let (x, count) = track(&mut stage, &mut link, &clock, &mut out, 0.0, 1, 20);
    assert_eq!(link.sent().len(), 20);
    let last_sent = link.sent().last().unwrap().p;
    assert!((last_sent.x_mm - 702.0).abs() < 1e-9);

    // The output was stopped for 300 ms while the gate kept tracking at 15 mm/s: its
    // newest command is 4.5 mm ahead (the older ones are superseded in the same batch).
    clock.advance(300 * MS);
    let backlog: Vec<Command> = (0..3)
        .map(|k| {
            command(
                &at(x + 4.3 + 0.1 * k as f64, 0.0),
                count + k,
                clock.now() - (2 - k) * 2 * MS,
            )
        })
        .collect();
    out.clear();
    wake(&mut stage, &mut link, &clock, &backlog, &mut out);
    assert_eq!(
        link.sent().len(),
        20,
        "nothing of the jump reached the wire"
    );
    let answered: Vec<_> = out
        .feedback
        .iter()
        .filter(|f| f.command_count != 0)
        .collect();
    assert_eq!(answered.len(), 3, "every command is answered");
    assert!(flags(answered[0]).contains(HeaderFlags::SUPERSEDED));
    assert!(flags(answered[1]).contains(HeaderFlags::SUPERSEDED));
    let refused = answered[2];
    assert_eq!(refusal(refused), Some(OutputRefusal::StepFromSent));
    assert_eq!(refused.status, OutputStatus::Ok.code());
    let reference = reference_of(refused).expect("the reference travels with the refusal");
    assert!(translation_distance_mm(&reference, &pose_of(&last_sent)) < 1e-9);
    assert!(
        out.events
            .iter()
            .any(|e| matches!(e, Event::Refusing(r) if r.code == OutputRefusal::StepFromSent))
    );

    // More of the same: refused again, logged once.
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 4.7, 0.0), count + 3, clock.now())],
        &mut out,
    );
    assert_eq!(refusal(&out.feedback[0]), Some(OutputRefusal::StepFromSent));
    assert!(!out.events.iter().any(|e| matches!(e, Event::Refusing(_))));

    // The gate re-approaches from the reference: a small step from it goes out.
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.01, 0.0), count + 4, clock.now())],
        &mut out,
    );
    assert_eq!(link.sent().len(), 21);
    assert_eq!(out.feedback[0].refusal, 0);
    assert!(
        out.events
            .iter()
            .any(|e| matches!(e, Event::Resumed { refused: 2 }))
    );
    assert_eq!(stage.refusals(), 2);
}

#[test]
fn after_a_reconnect_the_step_is_measured_from_the_actual_pose() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let (x, count) = track(&mut stage, &mut link, &clock, &mut out, 0.0, 1, 10);

    link.drop_link();
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.1, 0.0), count, clock.now())],
        &mut out,
    );
    let fb = &out.feedback[0];
    assert_eq!(
        refusal(fb),
        Some(OutputRefusal::NoActualPose),
        "link down: no reference"
    );
    assert_eq!(fb.reference_valid, 0);
    assert_eq!(*stage.reference(), Reference::Unknown);

    // The robot is found 3 mm away from what was last sent (it was moved by hand, say).
    clock.advance(200 * MS);
    link.reconnect_at(Some(p_at(x - 3.0, 0.0)));
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.1, 0.0), count + 1, clock.now())],
        &mut out,
    );
    assert!(out.events.iter().any(|e| matches!(e, Event::Connected)));
    let fb = out
        .feedback
        .iter()
        .find(|f| f.command_count == count + 1)
        .unwrap();
    assert_eq!(refusal(fb), Some(OutputRefusal::StepFromActual));
    let reference = reference_of(fb).unwrap();
    assert!(translation_distance_mm(&reference, &at(x - 3.0, 0.0)) < 1e-9);
    assert_eq!(link.sent().len(), 10);

    // Within one step of the actual pose: sent.
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x - 2.2, 0.0), count + 2, clock.now())],
        &mut out,
    );
    assert_eq!(out.feedback[0].refusal, 0);
    assert_eq!(link.sent().len(), 11);
}

#[test]
fn no_actual_pose_after_a_connect_refuses_until_one_is_read() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    link.drop_link();
    wake(&mut stage, &mut link, &clock, &[], &mut out);
    link.reconnect_at(None);
    // The read-back is what gives the pose: make it fail to give one at first.
    link.state = LinkState::Up;
    link.reconnect = None;
    link.actual = None;
    clock.advance(MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.0, 0.0), 1, clock.now())],
        &mut out,
    );
    assert_eq!(refusal(&out.feedback[0]), Some(OutputRefusal::NoActualPose));
    // The controller reports a pose at the next read-back.
    link.actual = Some(dynreg_denso_output::link::ActualPose {
        p: p_at(0.5, 0.0),
        q_rad: None,
        t_ns: 0,
    });
    clock.advance(60 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.6, 0.0), 2, clock.now())],
        &mut out,
    );
    let fb = out.feedback.iter().find(|f| f.command_count == 2).unwrap();
    assert_eq!(fb.refusal, 0, "{fb:?}");
    assert_eq!(link.sent().len(), 1);
}

#[test]
fn lies_are_refused_with_their_codes() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let now = || clock.now();
    let good = |count| command(&at(0.0, 0.0), count, clock.now());
    let cases: Vec<(Command, OutputRefusal)> = vec![
        {
            let mut c = good(1);
            c.T_D0_D6[7] = f64::NAN;
            (c, OutputRefusal::NotFinite)
        },
        {
            let mut c = good(2);
            c.q_robot_rad[0] = f64::INFINITY;
            (c, OutputRefusal::NotFinite)
        },
        {
            let mut c = good(3);
            c.header.timeline.t_gate_send_ns = 0;
            (c, OutputRefusal::BadStamp)
        },
        {
            let mut c = good(4);
            c.header.timeline.t_gate_send_ns = now() + 50 * MS;
            (c, OutputRefusal::BadStamp)
        },
        {
            let mut c = good(5);
            c.header.timeline.t_gate_send_ns = now() - 25 * MS;
            (c, OutputRefusal::TooOld)
        },
        (
            command(&at(0.0, 1.5), 6, now()),
            OutputRefusal::StepFromActual,
        ),
    ];
    for (c, code) in cases {
        clock.advance(MS);
        out.clear();
        wake(&mut stage, &mut link, &clock, &[c], &mut out);
        let fb = out
            .feedback
            .iter()
            .find(|f| f.command_count == c.command_count)
            .unwrap();
        assert_eq!(refusal(fb), Some(code), "command {}", c.command_count);
        assert!(
            reference_of(fb).is_some(),
            "the reference (the actual pose) is known"
        );
    }
    assert!(link.sent().is_empty(), "no lie reached the wire");
}

#[test]
fn a_restarted_gate_is_vetted_like_any_other() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let (x, _) = track(&mut stage, &mut link, &clock, &mut out, 0.0, 500, 5);
    // A new gate process: counts start again at 1; its first command is near: sent.
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.05, 0.0), 1, clock.now())],
        &mut out,
    );
    assert_eq!(out.feedback[0].refusal, 0);
    assert_eq!(link.sent().last().unwrap().count, 1);
    // Its second is far: refused, whatever its count says.
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 2.0, 0.0), 2, clock.now())],
        &mut out,
    );
    assert_eq!(refusal(&out.feedback[0]), Some(OutputRefusal::StepFromSent));
}

#[test]
fn nothing_moves_when_the_newest_says_so_and_every_command_is_answered() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    clock.advance(2 * MS);
    let mut stop = command(&at(0.1, 0.0), 3, clock.now());
    stop.motion_allowed = 0;
    let batch = [
        command(&at(0.05, 0.0), 1, clock.now() - MS),
        command(&at(0.1, 0.0), 2, clock.now()),
        stop,
    ];
    out.clear();
    wake(&mut stage, &mut link, &clock, &batch, &mut out);
    assert!(link.sent().is_empty());
    let counts: Vec<u64> = out.feedback.iter().map(|f| f.command_count).collect();
    assert_eq!(counts, [1, 2, 3]);
    assert!(
        out.feedback
            .iter()
            .all(|f| f.refusal == 0 && f.pose_valid == 1)
    );
}

#[test]
fn slave_mode_deferral_is_answered_when_sent_and_a_refusal_drops_it() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    link.deferring = true;
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.1, 0.0), 1, clock.now())],
        &mut out,
    );
    assert!(
        out.feedback.iter().all(|f| f.command_count != 1),
        "deferred: not answered yet"
    );
    // The controller's cycle: the link sends it; its feedback carries the send.
    clock.advance(MS);
    out.clear();
    wake(&mut stage, &mut link, &clock, &[], &mut out);
    let fb = out.feedback.iter().find(|f| f.command_count == 1).unwrap();
    assert_ne!(fb.header.timeline.t_out_sent_ns, 0);
    assert_eq!(link.sent().len(), 1);
    assert!(matches!(stage.reference(), Reference::Sent { .. }));

    // Deferred, then a newer one is refused before the cycle: the deferred one never goes
    // out.
    clock.advance(2 * MS);
    out.clear();
    let read = clock.reader();
    stage.on_commands(
        &mut link,
        &[command(&at(0.2, 0.0), 2, clock.now())],
        &read,
        &mut out,
    );
    assert!(link.pending.is_some());
    clock.advance(MS);
    stage.on_commands(
        &mut link,
        &[command(&at(3.0, 0.0), 3, clock.now())],
        &read,
        &mut out,
    );
    assert!(
        link.pending.is_none(),
        "the link forgot the deferred command"
    );
    wake(&mut stage, &mut link, &clock, &[], &mut out);
    assert_eq!(link.sent().len(), 1);
    let two = out.feedback.iter().find(|f| f.command_count == 2).unwrap();
    assert!(flags(two).contains(HeaderFlags::SUPERSEDED));
    let three = out.feedback.iter().find(|f| f.command_count == 3).unwrap();
    assert_eq!(refusal(three), Some(OutputRefusal::StepFromSent));
}

#[test]
fn while_nothing_is_commanded_the_pose_is_read_back_and_published() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    out.clear();
    // 200 ms of silence, a wake-up every millisecond.
    let mut synthetic = Vec::new();
    for _ in 0..200 {
        clock.advance(MS);
        wake(&mut stage, &mut link, &clock, &[], &mut out);
        synthetic.append(&mut out.feedback);
    }
    assert!(
        (3..=5).contains(&link.reads),
        "{} reads in 200 ms",
        link.reads
    );
    assert!(
        (3..=5).contains(&synthetic.len()),
        "{} feedbacks",
        synthetic.len()
    );
    for fb in &synthetic {
        assert!(flags(fb).contains(HeaderFlags::SYNTHETIC));
        assert_eq!(fb.command_count, 0);
        assert_eq!(fb.pose_valid, 1);
        assert!(reference_of(fb).is_some());
        // Fresh: read within the refresh period of its publication.
        assert!(clock.now() - fb.t_feedback_ns <= 200 * MS);
    }
    let newest = synthetic.last().unwrap();
    assert!(clock.now() - newest.t_feedback_ns <= 50 * MS);

    // While commands flow their feedback is enough: no synthetic ones.
    out.clear();
    let _ = track(&mut stage, &mut link, &clock, &mut out, 0.0, 1, 50);
    assert!(out.feedback.iter().all(|f| f.command_count != 0));
}

#[test]
fn the_final_hold_is_written_at_the_reference_and_said() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let _ = track(&mut stage, &mut link, &clock, &mut out, 0.0, 1, 5);
    let last = link.sent().last().unwrap().p;
    out.clear();
    stage.final_hold(&mut link, &clock.reader(), &mut out);
    assert_eq!(
        link.wire.last(),
        Some(&Wire::Hold {
            p: last,
            t_ns: clock.now()
        }),
        "the last wire action is a hold at the last pose sent"
    );
    assert!(link.shut_down);
    let fb = out.feedback.last().unwrap();
    assert!(flags(fb).contains(HeaderFlags::FINAL_HOLD | HeaderFlags::SYNTHETIC));
    assert_eq!(fb.status, OutputStatus::Idle.code());
    assert_eq!(fb.command_count, 0);
}

#[test]
fn the_final_hold_with_nothing_sent_holds_at_the_actual_pose() {
    let actual = p_at(1.0, 2.0);
    let (mut stage, mut link, clock, mut out) = started(&actual);
    stage.final_hold(&mut link, &clock.reader(), &mut out);
    assert!(matches!(link.wire.last(), Some(Wire::Hold { p, .. }) if *p == actual));
    // Slave mode holds by leaving slave mode on shutdown: said too.
    let (mut stage, mut link, clock, mut out) = started(&actual);
    link.hold_writes = false;
    stage.final_hold(&mut link, &clock.reader(), &mut out);
    assert!(link.wire.is_empty());
    assert!(flags(out.feedback.last().unwrap()).contains(HeaderFlags::FINAL_HOLD));
    // Not connected: no hold possible, and the last feedback does not claim one.
    let (mut stage, mut link, clock, mut out) = started(&actual);
    link.drop_link();
    stage.final_hold(&mut link, &clock.reader(), &mut out);
    let fb = out.feedback.last().unwrap();
    assert!(!flags(fb).contains(HeaderFlags::FINAL_HOLD));
    assert!(flags(fb).contains(HeaderFlags::SYNTHETIC));
}

#[test]
fn a_failed_send_forgets_the_reference_until_the_link_is_back() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let (x, count) = track(&mut stage, &mut link, &clock, &mut out, 0.0, 1, 3);
    link.fail_next_send = true;
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.1, 0.0), count, clock.now())],
        &mut out,
    );
    let fb = out
        .feedback
        .iter()
        .find(|f| f.command_count == count)
        .unwrap();
    assert_eq!(fb.status, OutputStatus::LinkLost.code());
    assert_eq!(fb.reference_valid, 0);
    assert!(out.events.iter().any(|e| matches!(e, Event::LinkFailed(_))));
    assert_eq!(*stage.reference(), Reference::Unknown);
}

#[test]
fn rotation_steps_are_bounded_too() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    // 30 °/s for 2 ms (+2 ms allowance) = 0.12°: 0.1° passes, 0.2° does not.
    clock.advance(2 * MS);
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.0, 0.1), 1, clock.now())],
        &mut out,
    );
    clock.advance(2 * MS);
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.0, 0.3), 2, clock.now())],
        &mut out,
    );
    assert_eq!(refusal(&out.feedback[0]), Some(OutputRefusal::StepFromSent));
    let sent = link.sent();
    assert_eq!(sent.len(), 1);
    assert!(rotation_distance_rad(&pose_of(&sent[0].p), &at(0.0, 0.1)) < 1e-9);
}

#[test]
fn joints_are_vetted_exactly_when_the_link_sends_them() {
    use dynreg_denso_output::stage::OutputSettings;
    use dynreg_messages::OutputMode;
    let cell = cell();
    let mut output = cell.output.clone();
    for (mode, word, joints) in [
        (OutputMode::Slave, 0x202, true),
        (OutputMode::Slave, 0x201, false),
        (OutputMode::Variable, 0x202, false),
        (OutputMode::Null, 0x202, false),
    ] {
        output.mode.0 = mode;
        output.slave_mode = word;
        let s = OutputSettings::from_config(&cell, &output).unwrap();
        assert_eq!(s.arm.sends_joints, joints, "{mode} 0x{word:X}");
        assert_eq!(s.mode, mode);
    }
    let s = OutputSettings::from_config(&cell, &cell.output).unwrap();
    assert_eq!(s.limits.max_step_mm, cell.gate.max_step_mm);
    assert_eq!(
        s.limits.max_age_ns,
        u64::from(cell.output.max_command_age_ms) * MS
    );
    assert_eq!(
        s.actual_refresh_ns,
        u64::from(cell.output.actual_refresh_ms) * MS
    );
}

#[test]
fn a_batch_is_answered_with_the_reference_after_it() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    clock.advance(6 * MS);
    let batch = [
        command(&at(0.1, 0.0), 1, clock.now() - 4 * MS),
        command(&at(0.2, 0.0), 2, clock.now() - 2 * MS),
        command(&at(0.3, 0.0), 3, clock.now()),
    ];
    out.clear();
    wake(&mut stage, &mut link, &clock, &batch, &mut out);
    assert_eq!(link.sent().len(), 1);
    // All three went out after the newest was sent: each names it as the reference, so a gate
    // re-seating on any of them starts where the output measures from.
    for fb in out.feedback.iter().filter(|f| f.command_count != 0) {
        let r = reference_of(fb).unwrap();
        assert!(
            translation_distance_mm(&r, &at(0.3, 0.0)) < 1e-9,
            "{}",
            fb.command_count
        );
    }
}

#[test]
fn a_wake_up_is_answered_with_the_reference_at_its_end() {
    // Slave mode: a command waits for its cycle while the output stalls past the age bound;
    // the wake-up after the stall refuses it and sends the batch's newest. Both feedbacks name
    // the pose sent, not the one before.
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    link.deferring = true;
    clock.advance(2 * MS);
    let read = clock.reader();
    stage.on_commands(
        &mut link,
        &[command(&at(0.1, 0.0), 1, clock.now())],
        &read,
        &mut out,
    );
    clock.advance(300 * MS);
    link.deferring = false;
    out.clear();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.5, 0.0), 2, clock.now())],
        &mut out,
    );
    assert_eq!(link.sent().len(), 1);
    let one = out.feedback.iter().find(|f| f.command_count == 1).unwrap();
    assert_eq!(refusal(one), Some(OutputRefusal::TooOld));
    for fb in &out.feedback {
        let r = reference_of(fb).unwrap();
        assert!(translation_distance_mm(&r, &at(0.5, 0.0)) < 1e-9, "{fb:?}");
    }
}
