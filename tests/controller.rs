//! The controller and the source, on the real processes, written as the attack:
//! - a servo error in slave mode (SIGUSR2 to dynreg-sim-rc8: slave mode ends, motors off):
//!   the gate faults and stays faulted until an operator resets it; nothing reaches the arm
//!   meanwhile (the simulated controller's own motion log); after reset and arm it tracks;
//! - a replay swapped in while armed against a controller the configuration calls real: the
//!   gate disarms at the first replayed sample, refuses to arm on it, and nothing reaches the
//!   arm from then on.

use std::time::{Duration, Instant};

use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{Command, ControlOp, GateState, ProcessKind, Reasons, ReplyCode, Source};
use dynreg_recording::read::Recording;
use dynreg_runtime::{Ports, TopicSubscriber, now_ns};
use dynreg_sim_rc8::motion_log::{self, LoggedTarget};
use dynreg_system_tests::{HostWitness, Set, commission_robot, point_config_at, repo};

/// Every command seen so far, and a way to wait on them.
struct Watch {
    sub: TopicSubscriber<Command>,
    commands: Vec<Command>,
}

impl Watch {
    fn new(set: &Set, name: &str) -> Watch {
        let ports = Ports::new(set.instance(), name).unwrap();
        Watch {
            sub: ports.subscriber::<Command>(Topic::Command, 8192).unwrap(),
            commands: Vec::new(),
        }
    }

    /// Waits until `cond` holds for one command sent after `t_ns`; returns it.
    fn first_after(
        &mut self,
        t_ns: u64,
        limit: Duration,
        what: &str,
        cond: impl Fn(&Command) -> bool,
    ) -> Command {
        let deadline = Instant::now() + limit;
        loop {
            self.sub.drain(|c| self.commands.push(*c)).unwrap();
            if let Some(c) = self
                .commands
                .iter()
                .find(|c| c.header.timeline.t_gate_send_ns > t_ns && cond(c))
            {
                return *c;
            }
            assert!(Instant::now() < deadline, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits until `n` consecutive commands after `t_ns` track.
    fn tracking_after(&mut self, t_ns: u64, n: usize, limit: Duration, what: &str) {
        let deadline = Instant::now() + limit;
        loop {
            self.sub.drain(|c| self.commands.push(*c)).unwrap();
            let recent: Vec<&Command> = self
                .commands
                .iter()
                .filter(|c| c.header.timeline.t_gate_send_ns > t_ns)
                .collect();
            if recent.len() >= n
                && recent[recent.len() - n..]
                    .iter()
                    .all(|c| c.state == GateState::Tracking.code())
            {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}; {} commands, the last not tracking: {:?}",
                recent.len(),
                recent
                    .iter()
                    .rev()
                    .find(|c| c.state != GateState::Tracking.code())
                    .map(|c| (
                        GateState::from_code(c.state),
                        Reasons(c.reasons).to_string()
                    ))
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Every command sent in `[from_ns, to_ns)`.
    fn between(&mut self, from_ns: u64, to_ns: u64) -> Vec<Command> {
        self.sub.drain(|c| self.commands.push(*c)).unwrap();
        self.commands
            .iter()
            .filter(|c| {
                let t = c.header.timeline.t_gate_send_ns;
                t >= from_ns && t < to_ns
            })
            .copied()
            .collect()
    }
}

fn signal(set: &Set, name: &str, sig: i32) {
    let pid = set.pid(name).expect("a running process") as i32;
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill {name}");
}

fn wire(set: &Set) -> Vec<LoggedTarget> {
    motion_log::read(&set.path("motion.jsonl")).expect("the motion log")
}

#[test]
fn a_servo_error_in_slave_mode_faults_until_reset_and_nothing_moves_meanwhile() {
    let mut set = Set::new("servoerr", |t| t);
    let log = set.path("motion.jsonl").display().to_string();
    let address = set.start_sim_rc8(&["--motion-log", &log]);
    let recording = set.path("recording.mcap").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    set.start_kind(
        ProcessKind::Output,
        &["--mode", "slave", "--address", &address],
    );
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &[]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "slow-drift"],
    );
    let mut watch = Watch::new(&set, "servoerrtest");
    set.register();
    set.arm();
    watch.tracking_after(now_ns(), 250, Duration::from_secs(15), "tracking");

    // The attack: a servo error while the arm is in slave mode.
    let t_inject = now_ns();
    signal(&set, "sim-rc8", libc::SIGUSR2);
    let fault = watch.first_after(
        t_inject,
        Duration::from_secs(5),
        "the controller-error fault",
        |c| c.state == GateState::Faulted.code(),
    );
    let t_fault = fault.header.timeline.t_gate_send_ns;
    assert!(
        Reasons(fault.reasons).contains(Reasons::CONTROLLER_ERROR),
        "faulted with {}",
        Reasons(fault.reasons)
    );
    println!(
        "controller error: faulted {:.1} ms after the injection",
        (t_fault - t_inject) as f64 * 1e-6
    );

    // Two seconds without an operator: the output reconnects (it saw the gate faulted),
    // the gate stays faulted.
    std::thread::sleep(Duration::from_secs(2));
    let t_reset = now_ns();
    let meanwhile = watch.between(t_fault, t_reset);
    assert!(meanwhile.len() > 500, "only {} commands", meanwhile.len());
    for c in &meanwhile {
        assert_eq!(c.state, GateState::Faulted.code(), "{}", Reasons(c.reasons));
        assert_eq!(c.motion_allowed, 0);
    }
    // Arming is refused while faulted.
    let refused = set.arm_naming(0);
    assert_eq!(
        refused.code,
        ReplyCode::Faulted.code(),
        "{}",
        refused.message
    );

    // The operator resets (accepted once the output is ok again) and arms.
    let reply = set.require(
        ControlService::Gate,
        ControlOp::Reset,
        Duration::from_secs(10),
        &["safety", "denso-output"],
    );
    assert_eq!(reply.code, ReplyCode::Reset.code(), "{}", reply.message);
    let t_arm = now_ns();
    set.arm();
    watch.tracking_after(
        t_arm,
        250,
        Duration::from_secs(15),
        "tracking after reset + arm",
    );
    set.stop_all();

    // The arm's side: nothing accepted between the fault and the arm, then motion again.
    let targets = wire(&set);
    let during: Vec<&LoggedTarget> = targets
        .iter()
        .filter(|t| t.t_ns >= t_fault && t.t_ns < t_arm)
        .collect();
    assert!(
        during.is_empty(),
        "{} targets reached the arm between the fault and the arm, first at +{:.1} ms",
        during.len(),
        (during[0].t_ns - t_fault) as f64 * 1e-6
    );
    let after = targets.iter().filter(|t| t.t_ns >= t_arm).count();
    assert!(after > 50, "only {after} targets after the re-arm");
    assert!(
        set.log("sim-rc8")
            .contains("SIGUSR2: servo error (slave mode ended"),
        "{}",
        set.log("sim-rc8")
    );
    assert!(
        set.log("denso-output").contains("controller error latched"),
        "{}",
        set.log("denso-output")
    );
}

#[test]
fn a_replay_swapped_in_while_armed_never_moves_a_real_controller() {
    // The controller is called real: only live data may move it, and only once the cell is
    // commissioned (at a home pose that can show a wrong sign, docs/commissioning.md).
    let mut set = Set::new("replayswap", |t| {
        t.replace("controller = \"simulated\"", "controller = \"real\"")
            .replace(
                "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0, 0.0]",
                "home_deg = [10.0, 30.0, 120.0, 15.0, 30.0, 20.0]",
            )
    });
    let shipped = std::fs::read_to_string(&set.config).unwrap();
    assert!(shipped.contains("controller = \"real\""), "the key moved");
    let config_s = set.config.display().to_string();
    let profile = repo().join("config/profiles/still.toml");
    let link_s = set
        .start_microscribe_emu(&[
            "--config",
            &config_s,
            "--profile",
            &profile.display().to_string(),
        ])
        .display()
        .to_string();
    let log = set.path("motion.jsonl").display().to_string();
    let address = set.start_sim_rc8(&["--motion-log", &log]);
    point_config_at(&set.config, &address);
    let (code, out) = commission_robot(&set.config);
    assert_eq!(code, 0, "the robot check: {out}");
    let recording = set.path("recording.mcap");
    let recording_s = recording.display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording_s]);
    set.start_kind(
        ProcessKind::Output,
        &["--mode", "variable", "--address", &address],
    );
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &[]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "microscribe", "--port", &link_s],
    );
    let mut watch = Watch::new(&set, "replayswaptest");
    set.register();
    set.arm();
    // (The emulated MicroScribe on a pty on a shared host: short stale-input holds come
    // and go; a run of tracking commands shows the live arm is tracked.)
    watch.tracking_after(
        now_ns(),
        20,
        Duration::from_secs(15),
        "tracking the live arm",
    );

    // A recording of the live session so far (readable up to its last flush).
    let copy = set.path("so-far.mcap");
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        std::fs::copy(&recording, &copy).unwrap();
        let n = Recording::read(&copy)
            .map(|r| {
                r.joints
                    .iter()
                    .filter(|j| j.payload.header.source == Source::Microscribe.code())
                    .count()
            })
            .unwrap_or(0);
        if n > 500 {
            break;
        }
        assert!(Instant::now() < until, "the recording was never flushed");
        std::thread::sleep(Duration::from_millis(100));
    }

    // The attack: the acquisition swapped for the replay while armed.
    let witness = HostWitness::start();
    set.stop("acquisition");
    let copy_s = copy.display().to_string();
    let t_swap = now_ns();
    set.start_kind(ProcessKind::Acquisition, &["--source", "replay", &copy_s]);
    let disarmed = watch.first_after(
        t_swap,
        Duration::from_secs(10),
        "the disarm at the replay",
        |c| c.header.source == Source::Replay.code(),
    );
    // Disarmed by the swap (or, on a host too busy to start the replay within
    // fault_after_ms, faulted on the gap first: then the operator resets).
    let state = GateState::from_code(disarmed.state);
    assert!(
        matches!(state, Some(GateState::Disarmed | GateState::Faulted)),
        "{state:?} {}",
        Reasons(disarmed.reasons)
    );
    let reasons = Reasons(disarmed.reasons);
    assert!(
        reasons.contains(Reasons::NEW_SESSION | Reasons::NOT_LIVE_SOURCE),
        "{reasons}"
    );
    let t_disarmed = disarmed.header.timeline.t_gate_send_ns;
    // The replay runs on (its jaw is still); arming on it is refused.
    std::thread::sleep(Duration::from_millis(800));
    if state == Some(GateState::Faulted) {
        println!("the gap faulted the gate first ({reasons}): reset");
        set.require(
            ControlService::Gate,
            ControlOp::Reset,
            Duration::from_secs(5),
            &["safety"],
        );
    }
    let refused = set.arm_naming(0);
    assert_eq!(
        refused.code,
        ReplyCode::NotLiveSource.code(),
        "{}",
        refused.message
    );
    let t_end = now_ns();
    let replayed = watch.between(t_disarmed, t_end);
    assert!(replayed.len() > 100, "only {} commands", replayed.len());
    assert!(
        replayed.iter().all(|c| c.motion_allowed == 0),
        "a replayed sample was commanded with motion allowed"
    );
    let late = witness.max_late_ns_within(t_swap, t_end);
    set.stop_all();

    // The wire: the output sent the controller no command the gate made from the disarm on
    // (each feedback names the command it answers; `t_out_sent_ns` set: it went out).
    let recording = Recording::read(&recording).expect("the recording");
    let sent_after: Vec<u64> = recording
        .feedback
        .iter()
        .map(|f| f.payload.header.timeline)
        .filter(|t| {
            t.t_out_sent_ns != 0 && t.t_gate_send_ns >= t_disarmed && t.t_gate_send_ns < t_end
        })
        .map(|t| t.t_gate_send_ns)
        .collect();
    assert!(
        sent_after.is_empty(),
        "{} commands made after the replay took over went to the controller",
        sent_after.len()
    );
    // The arm's side: what it accepted after the disarm was in flight before it: accepted
    // within the output's timeout of it, plus however late the host ran a normal-priority
    // process meanwhile (the simulated controller is one; the gate and the output are
    // real-time). (The output's final hold at the stop writes P0 where the arm stands: after
    // t_end.)
    let in_flight_ns = (20.0e6) as u64 + late;
    let after: Vec<LoggedTarget> = wire(&set)
        .into_iter()
        .filter(|t| t.t_ns >= t_disarmed + in_flight_ns && t.t_ns < t_end)
        .collect();
    assert!(
        after.is_empty(),
        "{} targets reached the arm more than {:.1} ms after the replay took over",
        after.len(),
        in_flight_ns as f64 / 1e6
    );
}

/// The configuration calls the controller simulated (loopback only), and the output is
/// started with `--address` naming a remote one: it refuses to start (exit 2, naming the
/// key; the check comes before any port opens or any connection), so the gate can never track synthetic data or
/// arm uncommissioned against a real arm reached through a command-line override.
#[test]
fn an_address_override_cannot_make_a_remote_controller_simulated() {
    let set = Set::new("addrov", |t| t);
    let mut child = std::process::Command::new(dynreg_system_tests::bin("dynreg-denso-output"))
        .arg("--config")
        .arg(&set.config)
        .args(["--instance", &set.instance, "--mode", "variable"])
        .args(["--address", "192.0.2.10:5007"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the output ran on with the override"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = child.wait_with_output().unwrap();
    let said =
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    assert_eq!(status.code(), Some(2), "{said}");
    assert!(
        said.contains("output.controller") && said.contains("192.0.2.10:5007"),
        "the refusal does not name the key and the address: {said}"
    );
}
