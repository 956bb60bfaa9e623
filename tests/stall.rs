//! A host stall on the real processes: the acquisition is stopped (SIGSTOP) for 0.6 s while
//! the gate tracks the sinusoid, shorter than the shipped `fault_after_ms` (1 s). The jaw
//! moves plausibly meanwhile, so the gate must hold on stale input and then track again by
//! itself: never an `encoder-jump` fault that needs an operator.

use std::time::{Duration, Instant};

use dynreg_config::CellConfig;
use dynreg_messages::service::Topic;
use dynreg_messages::{Command, GateState, ProcessKind, Reasons};
use dynreg_runtime::{Ports, now_ns};
use dynreg_system_tests::Set;

/// How long the acquisition is stopped: the fault injected, not a wait for a condition.
const STALL: Duration = Duration::from_millis(600);

fn signal(set: &Set, name: &str, sig: i32) {
    let pid = set.pid(name).expect("a running stage") as i32;
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill {name}");
}

fn tracking(c: &Command) -> bool {
    c.state == GateState::Tracking.code()
}

#[test]
fn a_0_6_s_stall_of_the_acquisition_holds_then_tracks_again_without_an_operator() {
    let mut set = Set::new("stall", |t| t);
    let cell = CellConfig::load(&set.config).unwrap();
    assert!(
        cell.gate.fault_after_ms > STALL.as_secs_f64() * 1000.0,
        "the shipped fault bound must exceed the stall"
    );
    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "sinusoid"],
    );
    let safety_log = set.log_path("safety");
    let log = move || std::fs::read_to_string(&safety_log).unwrap_or_default();
    let ports = Ports::new(set.instance(), "stalltest").unwrap();
    let sub = ports.subscriber::<Command>(Topic::Command, 8192).unwrap();
    let mut commands: Vec<Command> = Vec::new();
    let wait = |commands: &mut Vec<Command>,
                limit: Duration,
                what: &str,
                cond: &dyn Fn(&[Command]) -> bool| {
        let deadline = Instant::now() + limit;
        loop {
            sub.drain(|c| commands.push(*c)).unwrap();
            if cond(commands) {
                return;
            }
            if Instant::now() >= deadline {
                let last = commands.last().map(|c| {
                    format!(
                        "{:?} ({})",
                        GateState::from_code(c.state),
                        Reasons(c.reasons)
                    )
                });
                panic!(
                    "timed out waiting for {what}; the last command: {last:?}\n{}",
                    log()
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    set.register();
    set.arm();
    // 250 tracking commands in a row: the set tracks the moving jaw.
    let run = |all: &[Command], from_ns: u64, n: usize| {
        let recent: Vec<&Command> = all
            .iter()
            .filter(|c| c.header.timeline.t_gate_send_ns > from_ns)
            .collect();
        recent.len() >= n && recent[recent.len() - n..].iter().all(|c| tracking(c))
    };
    wait(
        &mut commands,
        Duration::from_secs(30),
        "tracking before the stall",
        &|all| run(all, 0, 250),
    );

    let stopped_ns = now_ns();
    signal(&set, "acquisition", libc::SIGSTOP);
    std::thread::sleep(STALL);
    signal(&set, "acquisition", libc::SIGCONT);
    let resumed_ns = now_ns();

    wait(
        &mut commands,
        Duration::from_secs(30),
        "tracking again after the stall",
        &|all| run(all, resumed_ns, 250),
    );
    let after: Vec<&Command> = commands
        .iter()
        .filter(|c| c.header.timeline.t_gate_send_ns > stopped_ns)
        .collect();
    assert!(
        after.iter().any(|c| c.state == GateState::Holding.code()
            && Reasons(c.reasons).contains(Reasons::STALE_INPUT)),
        "the stall holds on stale input"
    );
    for c in &after {
        let reasons = Reasons(c.reasons);
        assert!(
            c.state != GateState::Faulted.code() && c.state != GateState::Disarmed.code(),
            "the stall ended in {:?} ({reasons}): it needs no operator",
            GateState::from_code(c.state)
        );
        assert!(
            !reasons.contains(Reasons::ENCODER_JUMP),
            "an encoder jump: {reasons}"
        );
    }
    set.stop_all();
}
