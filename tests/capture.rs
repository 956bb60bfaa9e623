//! `register` captures from fresh, valid data only, on the real processes, written as the
//! attack:
//! - the controller link goes down (dynreg-sim-rc8 stopped with SIGSTOP: the output's link
//!   times out and it keeps reporting the last pose it read): `register` is refused, naming
//!   the robot pose's age and the output's status, by the control port and by `dynreg
//!   register`; nothing is registered; once the link is back a capture from the pose read
//!   after the reconnect is accepted;
//! - the jaw moves and never stands still (a circle at constant speed): every `register` is
//!   refused, naming the stillness;
//! - a still jaw, a connected output: accepted (the first phase of the first test).

use std::process::Command;
use std::time::{Duration, Instant};

use dynreg_messages::service::ControlService;
use dynreg_messages::{ControlOp, ControlReply, ReplyCode};
use dynreg_system_tests::{Set, bin};

fn signal(set: &Set, name: &str, sig: i32) {
    let pid = set.pid(name).expect("a running stage") as i32;
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill {name}");
}

/// One `register` request (the control port answers within 2 s).
fn register_once(set: &Set) -> ControlReply {
    set.control(
        ControlService::Registration,
        ControlOp::Register,
        0,
        Duration::ZERO,
    )
}

/// Sends `register` until a reply satisfies `cond` or `limit` passes; returns it.
fn register_until(
    set: &Set,
    limit: Duration,
    what: &str,
    cond: impl Fn(&ControlReply) -> bool,
) -> ControlReply {
    let deadline = Instant::now() + limit;
    loop {
        let reply = register_once(set);
        if cond(&reply) {
            return reply;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}; last reply {:?}: {}\n--- registration log:\n{}",
            ReplyCode::from_code(reply.code),
            reply.message,
            set.log("registration")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn register_after_the_controller_link_was_lost_is_refused_naming_the_robot_pose() {
    let mut set = Set::new("capture-link", |t| t);
    set.start_closed_loop(&["--source", "sim", "--profile", "still"]);
    // A still jaw and a connected output: accepted.
    let good = set.register();
    assert_eq!(ReplyCode::from_code(good.code), Some(ReplyCode::Registered));
    let id = good.registration_id;
    assert_ne!(id, 0);

    // The controller stops answering: the link times out, the output keeps reporting the
    // last pose it read, and the arm could be jogged meanwhile.
    signal(&set, "sim-rc8", libc::SIGSTOP);
    let refused = register_until(
        &set,
        Duration::from_secs(15),
        "a refusal naming the lost link",
        |r| {
            r.accepted == 0
                && r.code == ReplyCode::RobotPoseStale.code()
                && r.message.as_str().contains("output status link-lost")
        },
    );
    let message = refused.message.as_str().to_owned();
    assert!(
        message.starts_with("not captured: robot pose ")
            && message.contains(" ms old (bound 200 ms)"),
        "{message}"
    );
    // Nothing new is in use.
    assert_eq!(set.registration_in_use(), id);

    // The operator's console says the same, with the code, and exits 1.
    let out = Command::new(bin("dynreg"))
        .args(["register", "--instance", set.instance().as_str()])
        .output()
        .expect("dynreg register");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.starts_with("register: refused (robot-pose-stale)")
            && stdout.contains("not captured: robot pose ")
            && stdout.contains("; output status "),
        "{stdout}"
    );

    // The link comes back: the output reconnects and reads the pose again; a capture from
    // that pose is accepted (the same pose here: the simulated arm did not move).
    signal(&set, "sim-rc8", libc::SIGCONT);
    let again = register_until(
        &set,
        Duration::from_secs(20),
        "a capture after the reconnect",
        |r| r.accepted != 0,
    );
    assert_eq!(
        ReplyCode::from_code(again.code),
        Some(ReplyCode::Registered)
    );
    set.stop_all();
}

/// A jaw circling at 15.7 mm/s (5 mm radius, 0.5 Hz, in y and z): 3 mm in any 200 ms, never
/// still.
const CIRCLE: &str = r#"
description = "circle: 5 mm radius at 0.5 Hz in y and z, never still"
noise_counts = 0.3
seed = 7

[[motion.sinusoid.axes]]
axis = "y"
amplitude = 5.0
frequency_hz = 0.5

[[motion.sinusoid.axes]]
axis = "z"
amplitude = 5.0
frequency_hz = 0.5
phase_deg = 90.0
"#;

#[test]
fn register_while_the_jaw_moves_is_refused_naming_the_stillness() {
    let mut set = Set::new("capture-moving", |t| t);
    let profile = set.path("circle.toml");
    std::fs::write(&profile, CIRCLE).unwrap();
    let profile = profile.display().to_string();
    set.start_closed_loop(&["--source", "sim", "--profile", &profile]);
    // The first refusal for the jaw's motion (before it: the stages starting).
    let first = register_until(&set, Duration::from_secs(20), "a jaw-moving refusal", |r| {
        r.code == ReplyCode::JawMoving.code()
    });
    assert_eq!(first.accepted, 0);
    assert!(
        first
            .message
            .as_str()
            .starts_with("not captured: jaw moving: still (within 1 mm, 1 deg) for "),
        "{}",
        first.message
    );
    // For 3 s (one and a half turns), every request is refused for the motion.
    let until = Instant::now() + Duration::from_secs(3);
    let mut n = 0;
    while Instant::now() < until {
        let r = register_once(&set);
        assert_eq!(
            ReplyCode::from_code(r.code),
            Some(ReplyCode::JawMoving),
            "{}",
            r.message
        );
        n += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(n >= 10, "only {n} requests answered");
    assert_eq!(set.registration_in_use(), 0);
    set.stop_all();
}
