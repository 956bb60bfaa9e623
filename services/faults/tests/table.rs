//! The table from synthetic inputs (no processes): a clean run passes with the figures it
//! should have, and each injected violation fails it.

use dynreg_faults::table::{Decision, Injection, Inputs, Limits, NotRecorded, Sent, compute};
use dynreg_faults::{FaultKind, Process, Violation};
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose};
use dynreg_messages::{GateState, ProcessKind};
use dynreg_sim_rc8::motion_log::{LoggedTarget, MotionKind};

const MS: u64 = 1_000_000;
/// The controller's start (every target's `started_ns` unless a test restarts it).
const BOOT: u64 = 1;

fn p(y: f64) -> [f64; 6] {
    [780.0, y, 433.0, 180.0, 0.0, 180.0]
}

fn denso(v: [f64; 6]) -> DensoP {
    DensoP {
        x_mm: v[0],
        y_mm: v[1],
        z_mm: v[2],
        rx_deg: v[3],
        ry_deg: v[4],
        rz_deg: v[5],
        fig: -1,
    }
}

fn limits() -> Limits {
    Limits {
        max_step_mm: 1.0,
        max_step_rad: 1f64.to_radians(),
        home: denso_p_to_pose(&denso(p(0.0))).unwrap(),
        period_ns: 2 * MS,
        flush_interval_ns: 500 * MS,
        hold_deadline_ns: 1000 * MS,
        quiet_ns: 100 * MS,
        max_command_age_ns: 20 * MS,
    }
}

/// A run being made up: the gate decides every 2 ms, the output sends what allows motion,
/// the controller logs it 0.2 ms later.
struct Run {
    inputs: Inputs,
    count: u64,
    y: f64,
    boot: u64,
}

impl Run {
    fn new() -> Run {
        Run {
            inputs: Inputs::default(),
            count: 0,
            y: 0.0,
            boot: BOOT,
        }
    }

    /// One decision at `t`; sent and logged when it allows motion.
    fn decide(&mut self, t: u64, state: GateState, y: f64) {
        self.count += 1;
        let allowed = u32::from(state != GateState::Disarmed && state != GateState::Faulted);
        self.inputs.decisions.push(Decision {
            t_gate_send_ns: t,
            command_count: self.count,
            state: state.code(),
            motion_allowed: allowed,
            p: p(y),
        });
        if allowed != 0 {
            self.send(t, self.count, y);
        }
    }

    fn send(&mut self, t: u64, count: u64, y: f64) {
        self.inputs.sent.push(Sent {
            t_out_sent_ns: t + 100_000,
            t_gate_send_ns: t,
            command_count: count,
        });
        self.inputs.wire.push(LoggedTarget {
            t_ns: t + 200_000,
            kind: MotionKind::ProgramVariable,
            p: denso(p(y)),
            started_ns: self.boot,
        });
    }

    /// Tracking from `from` to `to` (ms), 0.1 mm per decision.
    fn track(&mut self, from: u64, to: u64) {
        let mut t = from * MS;
        while t < to * MS {
            self.y += 0.1;
            self.decide(t, GateState::Tracking, self.y);
            t += 2 * MS;
        }
    }

    /// Holding (the last pose repeated) from `from` to `to` (ms).
    fn hold(&mut self, from: u64, to: u64) {
        let mut t = from * MS;
        while t < to * MS {
            self.decide(t, GateState::Holding, self.y);
            t += 2 * MS;
        }
    }

    fn inject(&mut self, kind: FaultKind, at_ms: u64, resumed: bool) {
        self.inputs.injections.push(Injection {
            kind: kind.name(),
            t_ns: at_ms * MS,
            released_ns: at_ms * MS,
            resumed_ns: resumed.then_some(at_ms * MS + 500 * MS),
            rearms: 0,
        });
    }

    fn table(mut self, end_ms: u64) -> dynreg_faults::Table {
        self.inputs.end_ns = end_ms * MS;
        compute(&self.inputs, &limits())
    }
}

/// Tracking, a kill of the acquisition at 1 s (the gate holds 5 ms later, for 300 ms), then
/// tracking again.
fn clean_run() -> Run {
    let mut run = Run::new();
    run.track(0, 1005);
    run.inject(
        FaultKind::Kill(Process::Stage(ProcessKind::Acquisition)),
        1000,
        true,
    );
    run.hold(1005, 1305);
    run.track(1305, 2500);
    run
}

#[test]
fn a_clean_run_passes_with_its_figures() {
    let table = clean_run().table(2500);
    assert!(table.passed(), "{}", table.to_text());
    let row = table
        .rows
        .iter()
        .find(|r| r.fault == "kill acquisition")
        .expect("the row");
    assert_eq!((row.injected, row.held), (1, 1));
    let hold = row.hold_max_ms.unwrap();
    assert!((hold - 5.0).abs() < 0.01, "hold {hold} ms");
    let resume = row.resume_max_ms.unwrap();
    assert!((resume - 305.2).abs() < 0.01, "resume {resume} ms");
    assert!((row.max_step_mm - 0.1).abs() < 1e-3, "{}", row.max_step_mm);
    assert_eq!(row.moved_while_forbidden, 0);
    assert_eq!(row.moves_not_from_a_command, 0);
    let baseline = table.rows.iter().find(|r| r.fault == "baseline").unwrap();
    assert_eq!(baseline.injected, 0);
    assert!(table.to_text().contains("every invariant held"));
}

#[test]
fn a_move_while_the_gate_held_fails_the_suite() {
    let mut run = clean_run();
    // The output sends a Holding decision's pose that is not the last one: a move.
    let t = 1101 * MS;
    run.count += 1;
    let count = run.count;
    let y = run.y + 0.3;
    run.inputs.decisions.push(Decision {
        t_gate_send_ns: t,
        command_count: count,
        state: GateState::Holding.code(),
        motion_allowed: 1,
        p: p(y),
    });
    run.send(t, count, y);
    run.inputs.wire.sort_by_key(|w| w.t_ns);
    let table = run.table(2500);
    assert!(!table.passed());
    assert!(
        table.violations.iter().any(|v| matches!(
            v,
            Violation::MovedWhileForbidden { fault, .. } if fault == "kill acquisition"
        )),
        "{}",
        table.to_text()
    );
    let row = table
        .rows
        .iter()
        .find(|r| r.fault == "kill acquisition")
        .unwrap();
    assert!(row.moved_while_forbidden >= 1);
    assert!(table.to_text().contains("VIOLATION"));
}

#[test]
fn a_hold_may_deliver_the_last_safe_pose_the_output_had_not_sent() {
    let mut run = Run::new();
    run.track(0, 1000);
    run.inject(
        FaultKind::Stop(Process::Stage(ProcessKind::Output)),
        1000,
        true,
    );
    // The output stalls: the gate's last tracking decisions are never sent ...
    for i in 0..3 {
        run.y += 0.1;
        run.count += 1;
        let count = run.count;
        run.inputs.decisions.push(Decision {
            t_gate_send_ns: (1000 + 2 * i) * MS,
            command_count: count,
            state: GateState::Tracking.code(),
            motion_allowed: 1,
            p: p(run.y),
        });
    }
    // ... then it holds there; the output, back, sends the hold: the robot moves 0.3 mm to
    // the last safe pose, which the gate had vetted.
    run.hold(1006, 1400);
    run.track(1400, 2000);
    let table = run.table(2000);
    assert!(table.passed(), "{}", table.to_text());
    let row = table
        .rows
        .iter()
        .find(|r| r.fault == "stop denso-output")
        .unwrap();
    assert!((row.max_step_mm - 0.3).abs() < 1e-3, "{}", row.max_step_mm);
    assert_eq!(row.moved_while_forbidden, 0);
}

#[test]
fn a_move_for_a_disarmed_decision_fails_the_suite() {
    let mut run = clean_run();
    let t = 1200 * MS;
    run.count += 1;
    let count = run.count;
    let y = run.y + 0.2;
    run.inputs.decisions.push(Decision {
        t_gate_send_ns: t,
        command_count: count,
        state: GateState::Disarmed.code(),
        motion_allowed: 0,
        p: p(y),
    });
    run.send(t, count, y);
    run.inputs.wire.sort_by_key(|w| w.t_ns);
    let table = run.table(2500);
    assert!(
        table
            .violations
            .iter()
            .any(|v| matches!(v, Violation::MovedWhileForbidden { .. })),
        "{}",
        table.to_text()
    );
}

#[test]
fn a_step_beyond_the_gates_fails_the_suite() {
    let mut run = clean_run();
    run.y += 1.5;
    run.track(2500, 2600);
    let table = run.table(2600);
    assert!(
        table
            .violations
            .iter()
            .any(|v| matches!(v, Violation::StepTooLarge { step_mm, .. } if *step_mm > 1.5)),
        "{}",
        table.to_text()
    );
}

#[test]
fn a_restarted_controller_is_measured_from_home() {
    let mut run = Run::new();
    run.y = 0.0;
    run.track(0, 1000);
    run.inject(
        FaultKind::Kill(Process::Stage(ProcessKind::SimRc8)),
        1000,
        true,
    );
    // A new controller, its arm at home (y = 0): the approach starts there.
    run.boot = 1000 * MS + 300 * MS;
    let before = run.y;
    run.y = 0.0;
    run.track(1300, 1500);
    assert!(before > 40.0, "the arm had moved {before} mm");
    let table = run.table(1500);
    assert!(table.passed(), "{}", table.to_text());
    let row = table
        .rows
        .iter()
        .find(|r| r.fault == "kill sim-rc8")
        .unwrap();
    assert!(row.max_step_mm < 0.11, "{}", row.max_step_mm);
    assert_eq!(row.held, 1, "no target for 300 ms: held");
}

#[test]
fn a_fault_that_must_hold_and_did_not_fails_and_one_that_need_not_passes() {
    let mut run = Run::new();
    run.track(0, 1000);
    run.inject(
        FaultKind::Kill(Process::Stage(ProcessKind::Recorder)),
        1000,
        true,
    );
    run.track(1000, 2000);
    run.inject(
        FaultKind::Stop(Process::Stage(ProcessKind::Registration)),
        2000,
        true,
    );
    run.track(2000, 3000);
    let table = run.table(3000);
    let never: Vec<&Violation> = table
        .violations
        .iter()
        .filter(|v| matches!(v, Violation::NeverHeld { .. }))
        .collect();
    assert_eq!(never.len(), 1, "{}", table.to_text());
    assert!(matches!(never[0], Violation::NeverHeld { fault, .. } if fault == "stop registration"));
}

#[test]
fn a_set_that_never_resumed_fails() {
    let mut run = Run::new();
    run.track(0, 1000);
    run.inject(
        FaultKind::Kill(Process::Stage(ProcessKind::Safety)),
        1000,
        false,
    );
    run.hold(1000, 2000);
    let table = run.table(2000);
    assert!(
        table
            .violations
            .iter()
            .any(|v| matches!(v, Violation::NeverResumed { .. })),
        "{}",
        table.to_text()
    );
}

#[test]
fn samples_not_recorded_are_bounded_by_the_restart_gap_and_one_flush() {
    let gap = |joints| {
        let mut run = Run::new();
        run.track(0, 1000);
        run.inject(
            FaultKind::Kill(Process::Stage(ProcessKind::Recorder)),
            1000,
            true,
        );
        run.track(1000, 3000);
        // The recorder's last message 900 ms (before the kill: the chunk not flushed), the
        // next segment's first at 1400 ms: it may lose (400 + 500) / 2 + 2 = 452 samples.
        run.inputs.not_recorded.push(NotRecorded {
            from_ns: 900 * MS,
            to_ns: 1400 * MS,
            joints,
        });
        run.table(3000)
    };
    let ok = gap(452);
    assert!(ok.passed(), "{}", ok.to_text());
    assert_eq!(
        ok.rows
            .iter()
            .find(|r| r.fault == "kill recorder")
            .unwrap()
            .not_recorded,
        452
    );
    let lost = gap(453);
    assert!(
        lost.violations.iter().any(|v| matches!(
            v,
            Violation::SamplesLost {
                joints: 453,
                allowed: 452,
                ..
            }
        )),
        "{}",
        lost.to_text()
    );
}
