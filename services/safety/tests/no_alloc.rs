//! `on_target`, `on_tick` and `on_feedback` allocate nothing: a counting global allocator
//! watches a steady tracking run answered by the output (with limiting, holds and a stale
//! tick mixed in).

mod common;

use dynreg_testkit::alloc::{Counting, allocations};

use common::*;
use dynreg_messages::GateState;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_sample_path_does_not_allocate() {
    let mut rig = Rig::tracking(&config());
    rig.log.reserve(10_000);
    rig.move_jaw([5.0, 0.0, 0.0], 50);
    // Prepare every input beforehand; count only the gate's calls.
    let mut targets = Vec::with_capacity(600);
    let mut now = rig.now;
    for k in 0..600u64 {
        now += PERIOD;
        let v = if k < 300 { 8.0 } else { 40.0 }; // followed, then a jaw-motion hold
        rig.stream.translate([v * 2e-3, 0.0, 0.0]);
        targets.push((now, rig.stream.next(now)));
    }
    let before = allocations();
    let mut states = [0usize; 5];
    let mut last = None;
    for (now, t) in &targets {
        let d = rig.gate.on_target(t, *now);
        states[d.command.state as usize] += 1;
        last = Some(d.command);
        // The output answers every command (feedback is on the per-sample path too).
        let fb = dynreg_messages::Feedback {
            header: d.command.header,
            status: dynreg_messages::OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: d.command.T_D0_D6,
            reference_valid: 1,
            T_D0_D6_reference: d.command.T_D0_D6,
            t_feedback_ns: *now,
            command_count: d.command.command_count,
            ..Default::default()
        };
        rig.gate.on_feedback(&fb, *now);
    }
    assert!(last.is_some(), "decisions");
    let tick = rig.gate.on_tick(now + 10 * MS);
    let allocated = allocations() - before;
    assert!(tick.is_some(), "the stale tick produced a hold");
    assert!(
        states[GateState::Tracking as usize] > 100 && states[GateState::Holding as usize] > 10,
        "{states:?}"
    );
    assert_eq!(
        allocated, 0,
        "the per-sample path allocated {allocated} times"
    );
}
