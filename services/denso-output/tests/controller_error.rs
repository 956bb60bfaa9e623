//! A controller error latches in the output: the link is held off (no reconnect, so no
//! motors on and no slave mode), nothing reaches the wire and the status stays
//! `controller-error` until a gate command that lets nothing move (faulted or disarmed),
//! issued after the error, acknowledges it. A plain link loss reconnects by itself.

mod common;

use common::*;
use dynreg_denso_output::stage::Event;
use dynreg_messages::{GateState, OutputStatus};

#[test]
fn a_controller_error_holds_the_link_off_until_the_gate_has_seen_it() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let mut x = 0.0;
    let mut count = 1;
    for _ in 0..5 {
        clock.advance(2 * MS);
        x += 0.05;
        wake(
            &mut stage,
            &mut link,
            &clock,
            &[command(&at(x, 0.0), count, clock.now())],
            &mut out,
        );
        count += 1;
    }
    assert_eq!(link.sent().len(), 5);

    // The controller leaves slave mode under the next command.
    link.controller_error_next_send = true;
    clock.advance(2 * MS);
    let t_error = clock.now();
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.05, 0.0), count, clock.now())],
        &mut out,
    );
    count += 1;
    assert!(stage.controller_error_latched());
    assert!(link.held_off, "the link is held off");
    assert!(
        out.events
            .iter()
            .any(|e| matches!(e, Event::ControllerErrorLatched))
    );
    assert_eq!(
        out.feedback.last().map(|f| f.status),
        Some(OutputStatus::ControllerError.code())
    );

    // The link could come back, but it is held off; motion commands (a gate that did not
    // latch) reach nothing, and the status stays controller-error.
    link.reconnect_at(Some(p_at(x, 0.0)));
    let sent_before = link.sent().len();
    for _ in 0..50 {
        clock.advance(2 * MS);
        out.clear();
        let mut c = command(&at(x, 0.0), count, clock.now());
        c.state = GateState::Holding.code();
        wake(&mut stage, &mut link, &clock, &[c], &mut out);
        count += 1;
        assert!(
            out.feedback
                .iter()
                .all(|f| f.status == OutputStatus::ControllerError.code()
                    && f.header.timeline.t_out_sent_ns == 0)
        );
    }
    assert_eq!(link.sent().len(), sent_before, "nothing reached the wire");
    assert!(link.held_off);

    // A faulted command stamped before the error is no acknowledgement.
    let mut stale = command(&at(x, 0.0), count, t_error - MS);
    stale.motion_allowed = 0;
    stale.state = GateState::Faulted.code();
    clock.advance(2 * MS);
    wake(&mut stage, &mut link, &clock, &[stale], &mut out);
    count += 1;
    assert!(stage.controller_error_latched());

    // The gate latched the fault: its command lets nothing move. The link may reconnect.
    let mut faulted = command(&at(x, 0.0), count, clock.now() + MS);
    faulted.motion_allowed = 0;
    faulted.state = GateState::Faulted.code();
    clock.advance(2 * MS);
    out.clear();
    wake(&mut stage, &mut link, &clock, &[faulted], &mut out);
    count += 1;
    assert!(!stage.controller_error_latched());
    assert!(!link.held_off);
    assert!(
        out.events
            .iter()
            .any(|e| matches!(e, Event::ControllerErrorAcknowledged))
    );
    clock.advance(2 * MS);
    out.clear();
    let mut disarmed = command(&at(x, 0.0), count, clock.now());
    disarmed.motion_allowed = 0;
    disarmed.state = GateState::Disarmed.code();
    wake(&mut stage, &mut link, &clock, &[disarmed], &mut out);
    count += 1;
    assert_eq!(stage.status(), OutputStatus::Ok, "reconnected");
    assert_eq!(
        link.sent().len(),
        sent_before,
        "still nothing sent while disarmed"
    );

    // Armed again: a step from the actual pose goes out.
    clock.advance(2 * MS);
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(x + 0.05, 0.0), count, clock.now())],
        &mut out,
    );
    assert_eq!(link.sent().len(), sent_before + 1);
}

#[test]
fn a_plain_link_loss_is_not_latched() {
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    clock.advance(2 * MS);
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.05, 0.0), 1, clock.now())],
        &mut out,
    );
    link.fail_next_send = true;
    clock.advance(2 * MS);
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.1, 0.0), 2, clock.now())],
        &mut out,
    );
    assert!(!stage.controller_error_latched());
    assert!(!link.held_off);
    assert_eq!(stage.status(), OutputStatus::LinkLost);
    link.reconnect_at(Some(p_at(0.05, 0.0)));
    clock.advance(2 * MS);
    wake(&mut stage, &mut link, &clock, &[], &mut out);
    clock.advance(2 * MS);
    wake(
        &mut stage,
        &mut link,
        &clock,
        &[command(&at(0.1, 0.0), 3, clock.now())],
        &mut out,
    );
    assert_eq!(stage.status(), OutputStatus::Ok);
    assert_eq!(link.sent().len(), 2);
}
