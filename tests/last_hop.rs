//! The last hop on the real processes: the output stalled, killed and restarted, the gate
//! killed and restarted, a second command publisher, all against the simulated RC8 over real
//! b-CAP/TCP in `variable` mode on the sinusoid profile. What reached the arm is read from the
//! simulated controller's own motion log, not from what dynreg says it sent.

use std::time::{Duration, Instant};

use dynreg_config::CellConfig;
use dynreg_kinematics::denso::denso_p_to_pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use dynreg_messages::service::Topic;
use dynreg_messages::{Command, GateState, OutputRefusal, ProcessKind, Reasons};
use dynreg_recording::read::Recording;
use dynreg_runtime::{Ports, PortsError, TopicSubscriber, now_ns};
use dynreg_sim_rc8::motion_log::{self, LoggedTarget};
use dynreg_system_tests::{HostWitness, Set};

/// What the simulated controller accepted, from its own motion log.
fn motion_log(set: &Set) -> Vec<LoggedTarget> {
    motion_log::read(&set.path("motion.jsonl")).expect("the motion log")
}

/// The simulated controller (variable mode: the P0 program), logging what it accepts, and
/// the recorder; returns the controller's address.
fn start_robot(set: &mut Set) -> String {
    let log = set.path("motion.jsonl").display().to_string();
    let address = set.start_sim_rc8(&["--motion-log", &log]);
    let recording = set.path("recording.mcap").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    address
}

fn start_output(set: &mut Set, address: &str) {
    set.start_kind(
        ProcessKind::Output,
        &["--mode", "variable", "--address", address],
    );
}

fn start_safety(set: &mut Set) {
    set.start_kind(ProcessKind::Safety, &[]);
}

fn signal(set: &Set, name: &str, sig: i32) {
    let pid = set.pid(name).expect("a running stage") as i32;
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill {name}");
}

/// Every command seen so far, in arrival order, and a way to wait on them.
struct Watch {
    sub: TopicSubscriber<Command>,
    commands: Vec<Command>,
}

impl Watch {
    fn poll(&mut self) {
        self.sub.drain(|c| self.commands.push(*c)).unwrap();
    }

    /// Waits until `cond` holds for the commands seen, up to `limit`; fails with `what`.
    fn until(&mut self, limit: Duration, what: &str, mut cond: impl FnMut(&[Command]) -> bool) {
        let deadline = Instant::now() + limit;
        loop {
            self.poll();
            if cond(&self.commands) {
                return;
            }
            assert!(Instant::now() < deadline, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits until the gate has tracked for `n` consecutive fresh commands sent after `t_ns`.
    fn tracking_after(&mut self, t_ns: u64, n: usize, limit: Duration, what: &str) {
        self.until(limit, what, |all| {
            let recent: Vec<&Command> = all
                .iter()
                .filter(|c| c.header.timeline.t_gate_send_ns > t_ns)
                .collect();
            recent.len() >= n && recent[recent.len() - n..].iter().all(|c| is_tracking(c))
        });
    }
}

fn is_tracking(c: &Command) -> bool {
    c.state == GateState::Tracking.code()
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

#[test]
fn a_stalled_or_killed_output_or_gate_never_steps_the_robot_and_tracking_resumes() {
    let mut set = Set::new("lasthop", |t| t);
    let cell = CellConfig::load(&set.config).unwrap();
    let max_step_mm = cell.gate.max_step_mm;
    let max_step_rad = cell.gate.max_step_deg.to_radians();
    let output_timeout_ns = (cell.gate.output_timeout_ms * 1e6) as u64;
    let store = set.path("registration.json").display().to_string();
    let address = start_robot(&mut set);
    start_output(&mut set, &address);
    start_safety(&mut set);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "sinusoid"],
    );
    let ports = Ports::new(set.instance(), "lasthoptest").unwrap();
    let mut watch = Watch {
        sub: ports.subscriber::<Command>(Topic::Command, 8192).unwrap(),
        commands: Vec::new(),
    };
    set.register();
    set.arm();
    // Each phase tracks for a second (500 fresh commands) before the next fault.
    const TRACKED: usize = 500;
    watch.tracking_after(
        now_ns(),
        TRACKED,
        Duration::from_secs(15),
        "tracking after arming",
    );

    // 1. The output stalls for 300 ms (the sleep is the fault, not a wait).
    let witness = HostWitness::start();
    let t_stop = now_ns();
    signal(&set, "denso-output", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    signal(&set, "denso-output", libc::SIGCONT);
    let t_cont = now_ns();
    watch.tracking_after(
        t_cont,
        TRACKED,
        Duration::from_secs(15),
        "tracking after the stall",
    );
    let late_stall = witness.max_late_ns_within(t_stop, t_stop + output_timeout_ns + 10_000_000);

    // 2. The output is killed; restarted as the supervisor would.
    let witness = HostWitness::start();
    let t_kill = now_ns();
    set.kill("denso-output");
    watch.until(
        Duration::from_secs(5),
        "a hold after the output died",
        |all| {
            all.iter()
                .any(|c| c.header.timeline.t_gate_send_ns > t_kill && !is_tracking(c))
        },
    );
    let late_kill = witness.max_late_ns_within(t_kill, t_kill + output_timeout_ns + 10_000_000);
    start_output(&mut set, &address);
    let t_restart = now_ns();
    watch.tracking_after(
        t_restart,
        TRACKED,
        Duration::from_secs(15),
        "tracking after the output restarted",
    );

    // 3. The gate is killed; restarted, it is disarmed until the operator arms again.
    let t_gate_dead = now_ns();
    set.kill("safety");
    start_safety(&mut set);
    set.arm();
    watch.tracking_after(
        t_gate_dead,
        TRACKED,
        Duration::from_secs(15),
        "tracking after the gate restarted and was armed",
    );
    set.stop_all();

    // The figures, from the recording: when the gate left Tracking after each loss of the
    // output, and when it tracked again.
    let recording = Recording::read(&set.path("recording.mcap")).expect("recording");
    let commands: Vec<Command> = recording.commands.iter().map(|c| c.payload).collect();
    let sent = |c: &Command| c.header.timeline.t_gate_send_ns;
    let left_tracking = |after: u64| {
        commands
            .iter()
            .find(|c| sent(c) > after && !is_tracking(c))
            .map(|c| (sent(c), Reasons(c.reasons)))
    };
    let tracking_again = |after: u64| {
        commands
            .iter()
            .find(|c| sent(c) > after && is_tracking(c))
            .map(sent)
    };
    for (what, t_loss, late, t_back) in [
        ("stalled 300 ms", t_stop, late_stall, t_cont),
        ("killed", t_kill, late_kill, t_restart),
    ] {
        let (t_hold, why) = left_tracking(t_loss)
            .unwrap_or_else(|| panic!("the gate never left Tracking when the output was {what}"));
        assert!(
            why.contains(Reasons::OUTPUT_LOST),
            "the output {what}: the hold named {why}, not output-lost"
        );
        let to_hold = t_hold - t_loss;
        assert!(
            to_hold <= output_timeout_ns + 2_000_000 + late,
            "the output {what}: the gate held {:.1} ms after the loss (output_timeout_ms {:.0} \
             + a period; the host woke a witness up to {:.1} ms late)",
            ms(to_hold),
            ms(output_timeout_ns),
            ms(late)
        );
        let t_track = tracking_again(t_back).expect("tracking resumed");
        println!(
            "output {what}: hold {:.1} ms after the loss (host lateness {:.1} ms), tracking \
             again {:.1} ms after it was back",
            ms(to_hold),
            ms(late),
            ms(t_track - t_back)
        );
    }
    let t_track = tracking_again(t_gate_dead).expect("tracking after the gate restarted");
    println!(
        "gate killed: tracking again {:.1} ms after the kill (restart and arm included)",
        ms(t_track - t_gate_dead)
    );

    // What the robot received: no step between consecutive targets beyond the gate's.
    let wire = motion_log(&set);
    assert!(
        wire.len() > 500,
        "only {} targets reached the arm",
        wire.len()
    );
    let mut largest = (0.0f64, 0.0f64, 0u64);
    for pair in wire.windows(2) {
        let a = denso_p_to_pose(&pair[0].p).unwrap();
        let b = denso_p_to_pose(&pair[1].p).unwrap();
        let (mm, rad) = (
            translation_distance_mm(&a, &b),
            rotation_distance_rad(&a, &b),
        );
        if mm > largest.0 {
            largest = (mm, rad, pair[1].t_ns);
        }
        // P values are stored as f32 (about 0.1 µm at these distances).
        assert!(
            mm <= max_step_mm + 1e-3 && rad <= max_step_rad + 1e-5,
            "a {mm:.3} mm / {:.3} deg step reached the arm at t = {} ns (limit {max_step_mm} mm)",
            rad.to_degrees(),
            pair[1].t_ns
        );
    }
    println!(
        "largest step on the wire: {:.3} mm ({:.3} deg) over {} targets",
        largest.0,
        largest.1.to_degrees(),
        wire.len()
    );

    // Every refusal moved nothing.
    let refused = recording
        .feedback
        .iter()
        .filter(|f| f.payload.refusal != 0)
        .inspect(|f| {
            assert!(
                OutputRefusal::from_code(f.payload.refusal).is_some(),
                "unknown refusal code {}",
                f.payload.refusal
            );
            assert_eq!(
                f.payload.header.timeline.t_out_sent_ns, 0,
                "a refused command was stamped sent"
            );
        })
        .count();
    println!("refusals by the output: {refused}");
}

#[test]
fn a_second_command_publisher_cannot_open_and_a_second_gate_exits() {
    let mut set = Set::new("onepub", |t| t);
    let address = start_robot(&mut set);
    start_output(&mut set, &address);
    start_safety(&mut set);
    // The gate opens its publisher before its heartbeat: wait for the heartbeat.
    set.wait_until_up(
        &[dynreg_messages::ProcessKind::Safety],
        Duration::from_secs(10),
    );
    let ports = Ports::new(set.instance(), "onepubtest").unwrap();
    match ports.publisher::<Command>(Topic::Command) {
        Err(PortsError::Taken { port, holders, .. }) => {
            assert_eq!(port, "publisher");
            assert!(
                holders.contains("safety"),
                "the holder named is not the gate: {holders}"
            );
        }
        Err(other) => panic!("the second publisher failed for another reason: {other}"),
        Ok(_) => panic!("a second publisher opened on the command topic"),
    }
    // A second gate process fails to start, says why, and exits with the IPC code.
    set.start_kind_as(ProcessKind::Safety, "safety2", &[]);
    let deadline = Instant::now() + Duration::from_secs(10);
    while set.running("safety2") {
        assert!(Instant::now() < deadline, "the second gate kept running");
        std::thread::sleep(Duration::from_millis(10));
    }
    let log = set.log("safety2");
    assert!(
        log.contains("publisher") && log.contains("command"),
        "the second gate's log does not say why:\n{log}"
    );
    assert_eq!(set.stop("safety2"), Some(3), "the second gate's exit code");
    assert!(set.running("safety"), "the first gate stopped");
    set.stop_all();
    // Nothing was ever armed: whatever the controller accepted (the output's final hold
    // writes P0 where the arm stands) is the arm's home pose: it never moved.
    let cell = CellConfig::load(&set.config).unwrap();
    let home = cell.robot_chain().fk(&cell.robot_home_rad()).unwrap();
    for target in motion_log(&set) {
        let at = denso_p_to_pose(&target.p).unwrap();
        let off = translation_distance_mm(&at, &home);
        assert!(
            off < 0.05,
            "a target {off:.3} mm from home reached the arm with nothing armed"
        );
    }
}
