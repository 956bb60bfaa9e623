//! The pipeline on real processes over real iceoryx2 shared memory: no loss at 500 Hz,
//! monotonic timelines, a swapped acquisition, a killed stage.

use std::time::{Duration, Instant};

use dynreg_messages::qos::SAMPLE_PERIOD_NS;
use dynreg_messages::service::Topic;
use dynreg_messages::{Command, GateState, HeaderFlags, ProcessKind, Reasons, Target};
use dynreg_runtime::{Ports, TopicSubscriber};
use dynreg_system_tests::{HostWitness, Set, bin};

/// Starts output (null sink), safety, registration (with a store) and the recorder; then a
/// simulated acquisition with `profile`; registers and arms.
fn start_tracking(tag: &str, profile: &str) -> Set {
    start_tracking_with(tag, profile, |t| t)
}

/// [`start_tracking`] with the configuration edited by `edit`.
fn start_tracking_with(tag: &str, profile: &str, edit: impl FnOnce(String) -> String) -> Set {
    let mut set = Set::new(tag, edit);
    let recording = set.path("recording.mcap").display().to_string();
    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", profile],
    );
    set.register();
    set.arm();
    set
}

fn lag_json(set: &Set) -> serde_json::Value {
    let out = std::process::Command::new(bin("dynreg"))
        .args(["lag", "--json"])
        .arg(set.path("recording.mcap"))
        .output()
        .expect("dynreg lag");
    assert!(
        out.status.success(),
        "dynreg lag failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("lag JSON")
}

/// Collects commands for `duration`, with the subscriber's own node.
fn collect_commands(sub: &TopicSubscriber<Command>, duration: Duration) -> Vec<Command> {
    let mut all = Vec::new();
    let until = Instant::now() + duration;
    while Instant::now() < until {
        sub.drain(|c| all.push(*c)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    all
}

/// Collects commands until `done` holds for the ones collected, or `limit` passes (the
/// assertions on what was collected then say what is missing).
fn collect_until(
    sub: &TopicSubscriber<Command>,
    limit: Duration,
    done: impl Fn(&[Command]) -> bool,
) -> Vec<Command> {
    let mut all = Vec::new();
    let until = Instant::now() + limit;
    while Instant::now() < until {
        sub.drain(|c| all.push(*c)).unwrap();
        if done(&all) {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    all
}

/// Collects commands until the last 20 are Tracking (the gate tracks once it has half a
/// jaw-speed window of samples after arming) or 3 s pass.
fn settle_tracking(sub: &TopicSubscriber<Command>) -> Vec<Command> {
    let mut all = Vec::new();
    let settle = Instant::now() + Duration::from_secs(3);
    loop {
        all.extend(collect_commands(sub, Duration::from_millis(100)));
        let settled = all.len() >= 20
            && all
                .iter()
                .rev()
                .take(20)
                .all(|c| state(c) == GateState::Tracking);
        if settled || Instant::now() > settle {
            return all;
        }
    }
}

fn state(c: &Command) -> GateState {
    GateState::from_code(c.state).expect("valid state code")
}

#[test]
fn the_chain_delivers_every_sample_at_500_hz_without_loss() {
    let mut set = start_tracking("chain", "slow-drift");
    // Four seconds' worth: 2000 commands reached the output after arming.
    set.wait_for_samples(ProcessKind::Output, 2000, Duration::from_secs(30));
    set.stop_all();

    let report = lag_json(&set);
    let joints = report["samples"]["joints"].as_u64().unwrap();
    let feedback = report["samples"]["feedback"].as_u64().unwrap();
    // Roughly 4 s at 500 Hz, plus the time to register and arm: every period was sampled,
    // or skipped by acquisition's clock because the host woke it too late (counted).
    let skipped = report["jitter_us"]["skipped_periods"].as_u64().unwrap();
    assert!(
        joints >= 1000 && joints + skipped >= 1800,
        "only {joints} joint samples recorded and {skipped} periods skipped:\n{report:#}"
    );
    // Every sample reached the output (the edges of the run excepted: samples in flight
    // when the stages stopped).
    let lost = &report["lost"];
    for stage in ["acquisition", "registration", "gate", "output"] {
        assert_eq!(
            lost[stage].as_u64(),
            Some(0),
            "samples lost at {stage}:\n{report:#}"
        );
    }
    assert!(
        feedback + 10 >= joints,
        "{feedback} feedback for {joints} joints:\n{report:#}"
    );
    assert_eq!(report["non_monotonic"].as_u64(), Some(0), "{report:#}");
    let e2e = &report["e2e_us"];
    for key in ["p50", "p90", "p99", "p999", "max"] {
        let v = e2e[key]
            .as_f64()
            .unwrap_or_else(|| panic!("e2e_us.{key} missing: {report:#}"));
        assert!(v > 0.0, "e2e_us.{key} = {v}");
    }
    assert_eq!(report["sessions"].as_array().map(|s| s.len()), Some(1));
    // Every process's CPU share, from its heartbeats' CPU clock: each stage used some CPU
    // and (single-threaded work, event-driven) less than a whole core.
    let cpu = report["cpu"].as_array().expect("cpu shares");
    for stage in [
        "acquisition",
        "registration",
        "safety",
        "denso-output",
        "recorder",
    ] {
        let p = cpu
            .iter()
            .find(|p| p["stage"] == stage)
            .unwrap_or_else(|| panic!("no cpu share for {stage}:\n{report:#}"));
        let share = p["share_pct"].as_f64().expect("a share");
        assert!(
            share > 0.0 && share < 100.0,
            "{stage} used {share} % of a core:\n{report:#}"
        );
    }
}

#[test]
fn a_swapped_acquisition_is_a_new_session_that_disarms_and_tracks_once_re_armed() {
    let mut set = start_tracking("swap", "still");
    let ports = Ports::new(set.instance(), "swaptest").unwrap();
    let commands = ports.subscriber::<Command>(Topic::Command, 4096).unwrap();
    let before = settle_tracking(&commands);
    let first_session = before.last().expect("commands flow").header.session;
    assert!(
        before
            .iter()
            .rev()
            .take(20)
            .all(|c| state(c) == GateState::Tracking),
        "not tracking before the swap: {:?}",
        before
            .iter()
            .rev()
            .take(5)
            .map(|c| (state(c), Reasons(c.reasons).to_string()))
            .collect::<Vec<_>>()
    );

    set.stop("acquisition");
    // The gap: 100 ms without samples.
    std::thread::sleep(Duration::from_millis(100));
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "still"],
    );
    let new_session = |c: &Command| c.header.session != first_session && c.header.session != 0;
    // Until the new session has delivered for half a second: the gate stays disarmed.
    let after = collect_until(&commands, Duration::from_secs(10), |all| {
        all.iter().filter(|c| new_session(c)).count() > 250
    });
    let gap_holds: Vec<&Command> = after
        .iter()
        .filter(|c| state(c) == GateState::Holding)
        .collect();
    assert!(
        gap_holds
            .iter()
            .all(|c| c.motion_allowed == 0 || c.T_D0_D6 == before.last().unwrap().T_D0_D6),
        "a hold moved the robot somewhere new"
    );
    let second: Vec<&Command> = after.iter().filter(|c| new_session(c)).collect();
    assert!(
        second
            .iter()
            .all(|c| state(c) == GateState::Disarmed && c.motion_allowed == 0),
        "the new session moved the robot without an arm: {:?}",
        second
            .iter()
            .map(|c| (state(c), Reasons(c.reasons).to_string()))
            .find(|(s, _)| *s != GateState::Disarmed)
    );
    assert!(
        Reasons(second[0].reasons).contains(Reasons::NEW_SESSION),
        "{}",
        Reasons(second[0].reasons)
    );
    // The operator arms the new session: it tracks.
    set.arm();
    let resumed = collect_until(&commands, Duration::from_secs(10), |all| {
        all.iter().any(|c| {
            new_session(c)
                && state(c) == GateState::Tracking
                && HeaderFlags(c.header.flags).is_empty()
        })
    });
    assert!(!resumed.is_empty());
    set.stop_all();
    let report = lag_json(&set);
    assert_eq!(
        report["sessions"].as_array().map(|s| s.len()),
        Some(2),
        "{report:#}"
    );
}

#[test]
fn killing_registration_holds_within_three_periods_and_a_restart_resumes_the_saved_registration() {
    let mut set = start_tracking("kill", "slow-drift");
    let ports = Ports::new(set.instance(), "killtest").unwrap();
    let commands = ports.subscriber::<Command>(Topic::Command, 4096).unwrap();
    let targets = ports.subscriber::<Target>(Topic::Target, 4096).unwrap();
    let before = settle_tracking(&commands);
    let registration_id = before.last().expect("commands flow").registration_id;
    assert_ne!(registration_id, 0);

    let witness = HostWitness::start();
    set.kill("registration");
    // Until the gate holds on the stale input (how soon is checked below) and has sent 50
    // commands since (none of which may track).
    let during = collect_until(&commands, Duration::from_secs(5), |all| {
        all.iter()
            .position(|c| {
                state(c) == GateState::Holding && Reasons(c.reasons).contains(Reasons::STALE_INPUT)
            })
            .is_some_and(|hold| all.len() >= hold + 50)
    });
    // The last target registration published before it died, and the gate's answer to it.
    let mut last_target: Option<Target> = None;
    targets.drain(|t| last_target = Some(*t)).unwrap();
    let last_target = last_target.expect("targets flowed before the kill");
    let all: Vec<&Command> = before.iter().chain(during.iter()).collect();
    let answer = all
        .iter()
        .rev()
        .find(|c| {
            c.header.seq == last_target.header.seq
                && c.header.session == last_target.header.session
                && !HeaderFlags(c.header.flags).contains(HeaderFlags::SYNTHETIC)
        })
        .expect("the gate answered the last target");
    let t_last = answer.header.timeline.t_gate_recv_ns;
    // After the last target, nothing may track: every later command holds.
    let later: Vec<&&Command> = all
        .iter()
        .filter(|c| c.header.timeline.t_gate_send_ns > answer.header.timeline.t_gate_send_ns)
        .collect();
    assert!(
        later.iter().all(|c| state(c) != GateState::Tracking),
        "the gate tracked after the last target: {:?}",
        later
            .iter()
            .map(|c| (state(c), Reasons(c.reasons).to_string()))
            .collect::<Vec<_>>()
    );
    let hold = later
        .iter()
        .find(|c| {
            state(c) == GateState::Holding && Reasons(c.reasons).contains(Reasons::STALE_INPUT)
        })
        .expect("the gate never held after registration was killed");
    let gap_ns = hold.header.timeline.t_gate_send_ns - t_last;
    // 3 periods: hold_after_ms (5) plus the gate's 1 ms tick, if the host ran the gate on
    // time. How late the host woke a bare sleeper meanwhile is added, and printed: the
    // bound is about dynreg, not about the hypervisor (docs/ARCHITECTURE.md, "Timing on a
    // shared host").
    let host_late_ns = witness.max_late_ns_within(t_last, hold.header.timeline.t_gate_send_ns);
    let limit_ns = 3 * SAMPLE_PERIOD_NS + host_late_ns;
    println!(
        "hold {:.2} ms after the last target (host woke a bare sleeper up to {:.2} ms late meanwhile)",
        gap_ns as f64 / 1e6,
        host_late_ns as f64 / 1e6
    );
    assert!(
        gap_ns <= limit_ns,
        "the gate held {:.2} ms after the last target: more than 3 periods plus the host's {:.2} ms lateness\nstalls the stages logged:\n{}",
        gap_ns as f64 / 1e6,
        host_late_ns as f64 / 1e6,
        set.stalls()
    );

    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    let after = collect_until(&commands, Duration::from_secs(15), |all| {
        all.iter()
            .any(|c| state(c) == GateState::Tracking && HeaderFlags(c.header.flags).is_empty())
    });
    let resumed = after
        .iter()
        .find(|c| state(c) == GateState::Tracking && HeaderFlags(c.header.flags).is_empty())
        .unwrap_or_else(|| {
            panic!(
                "tracking did not resume after registration restarted; last commands: {:?}\nsafety log:\n{}",
                after
                    .iter()
                    .rev()
                    .take(3)
                    .map(|c| (state(c), Reasons(c.reasons).to_string(), c.registration_id))
                    .collect::<Vec<_>>(),
                set.log("safety")
            )
        });
    assert_eq!(
        resumed.registration_id, registration_id,
        "a different registration resumed"
    );
    set.stop_all();
}

/// `[acquisition] period_us = 250` and nothing else: the set starts (no default of another
/// key refuses the new period), arms, and samples at 4 kHz end to end.
#[test]
fn a_set_at_250_us_with_only_the_period_changed_starts_and_tracks() {
    let mut set = start_tracking_with("p250", "slow-drift", |t| {
        let changed = t.replacen("period_us = 2000", "period_us = 250", 1);
        assert_ne!(
            changed, t,
            "the configuration sets [acquisition] period_us = 2000"
        );
        changed
    });
    set.wait_for_samples(ProcessKind::Output, 4000, Duration::from_secs(30));
    set.stop_all();
    let report = lag_json(&set);
    let sessions = report["sessions"].as_array().expect("sessions");
    assert_eq!(sessions.len(), 1, "{report:#}");
    let period = sessions[0]["period_us"]
        .as_f64()
        .expect("the session's period");
    assert!(
        (period - 250.0).abs() < 1.0,
        "sampled every {period} µs:\n{report:#}"
    );
    let feedback = report["samples"]["feedback"].as_u64().unwrap_or(0);
    assert!(
        feedback >= 4000,
        "{feedback} feedback recorded:\n{report:#}"
    );
}
