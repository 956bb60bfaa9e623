//! Joint space and the speed bound at the last hop, on the real processes: the simulated RC8
//! over real b-CAP/TCP in `variable` mode, the real output, and this test as the gate (the
//! only command publisher: no `dynreg-safety` runs). What reached the arm is read from the
//! simulated controller's own motion log.
//!
//! - a command that flips the wrist for the same flange pose is refused (`fig-mismatch`) and
//!   nothing in another figure reaches the controller;
//! - a sender at 0.5 ms asking for five times the speed limit gets the limit (plus the fixed
//!   tolerance) on the wire.

use std::time::{Duration, Instant};

use dynreg_config::CellConfig;
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::{denso_p_to_pose, pose_to_denso_p};
use dynreg_kinematics::ik::{FIG_FLIP, RobotIk};
use dynreg_kinematics::pose::{self, translation_distance_mm};
use dynreg_messages::service::Topic;
use dynreg_messages::{Command, Feedback, OutputRefusal, ProcessKind};
use dynreg_runtime::{Ports, TopicPublisher, TopicSubscriber, now_ns};
use dynreg_sim_rc8::motion_log::{self, LoggedTarget};
use dynreg_system_tests::Set;

struct Fake {
    set: Set,
    ik: RobotIk,
    publisher: TopicPublisher<Command>,
    feedback: TopicSubscriber<Feedback>,
    seen: Vec<Feedback>,
    count: u64,
    _ports: Ports,
}

impl Fake {
    fn start(tag: &str) -> Fake {
        let mut set = Set::new(tag, |t| t);
        let log = set.path("motion.jsonl").display().to_string();
        let address = set.start_sim_rc8(&["--motion-log", &log]);
        set.start_kind(
            ProcessKind::Output,
            &["--mode", "variable", "--address", &address],
        );
        let cell = CellConfig::load(&set.config).unwrap();
        let ik = RobotIk::new(cell.robot_chain()).unwrap();
        let ports = Ports::new(set.instance(), "jointspacetest").unwrap();
        let publisher = ports.publisher::<Command>(Topic::Command).unwrap();
        let feedback = ports.subscriber::<Feedback>(Topic::Feedback, 8192).unwrap();
        Fake {
            set,
            ik,
            publisher,
            feedback,
            seen: Vec::new(),
            count: 0,
            _ports: ports,
        }
    }

    fn poll(&mut self) {
        let seen = &mut self.seen;
        self.feedback.drain(|f| seen.push(*f)).unwrap();
    }

    /// Waits for a feedback matching `cond` (any since start), up to `limit`.
    fn until(&mut self, limit: Duration, what: &str, cond: impl Fn(&Feedback) -> bool) -> Feedback {
        let deadline = Instant::now() + limit;
        loop {
            self.poll();
            if let Some(f) = self.seen.iter().rev().find(|f| cond(f)) {
                return *f;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}:\n{}",
                self.set.log("denso-output")
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The arm as the output reads it: pose, joints and FIG (joints read back).
    fn arm(&mut self) -> (Pose, [f64; 6], i32) {
        let fb = self.until(Duration::from_secs(15), "the arm's joints read back", |f| {
            f.pose_valid != 0 && f.joints_valid != 0 && f.fig_actual >= 0 && f.status == 2
        });
        (
            pose::from_rows(&fb.T_D0_D6_actual).unwrap(),
            fb.q_actual_rad,
            fb.fig_actual,
        )
    }

    /// Sends a motion command to `pose` in figure `fig` with joints `q`, stamped now.
    fn send(&mut self, pose: &Pose, fig: i32, q: [f64; 6]) -> u64 {
        self.count += 1;
        let p = pose_to_denso_p(pose, fig);
        let mut c = Command {
            motion_allowed: 1,
            T_D0_D6: pose::to_rows(pose),
            p_denso: [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg],
            fig,
            q_robot_rad: q,
            command_count: self.count,
            ..Command::default()
        };
        c.header.seq = self.count;
        c.header.timeline.t_gate_send_ns = now_ns();
        self.publisher.send(c).unwrap();
        self.count
    }

    fn motion_log(&self) -> Vec<LoggedTarget> {
        motion_log::read(&self.set.path("motion.jsonl")).expect("the motion log")
    }
}

#[test]
fn a_wrist_flip_for_the_same_flange_pose_is_refused_and_never_reaches_the_arm() {
    let mut f = Fake::start("wristflip");
    let (pose, q, fig) = f.arm();
    // The same flange pose with the wrist flipped: J4 ± 180°, −J5, J6 ± 180°.
    let flipped =
        f.ik.solve_fig(&pose, fig ^ FIG_FLIP, &q)
            .expect("the flipped wrist reaches the pose");
    let fk = f.ik.chain().fk(&flipped.q).unwrap();
    assert!(translation_distance_mm(&fk, &pose) < 1e-6);
    let swing: f64 = (flipped.q[3] - q[3]).abs().to_degrees();
    assert!(swing > 90.0, "J4 swings {swing:.1}°");
    let count = f.send(&pose, flipped.fig, flipped.q);
    let fb = f.until(
        Duration::from_secs(5),
        "the flipped command's feedback",
        |fb| fb.command_count == count,
    );
    assert_eq!(
        OutputRefusal::from_code(fb.refusal),
        Some(OutputRefusal::FigMismatch),
        "{fb:?}"
    );
    assert_eq!(fb.header.timeline.t_out_sent_ns, 0);
    // The arm's own figure, at the same pose: sent.
    let count = f.send(&pose, fig, q);
    let fb = f.until(
        Duration::from_secs(5),
        "the arm-figure command's feedback",
        |fb| fb.command_count == count,
    );
    assert_eq!(fb.refusal, 0, "{fb:?}");
    assert_ne!(fb.header.timeline.t_out_sent_ns, 0);
    f.set.stop_all();
    // What the controller accepted: every target in the arm's own figure.
    let log = f.motion_log();
    assert!(!log.is_empty());
    for t in &log {
        assert_eq!(
            t.p.fig & 7,
            fig & 7,
            "a target in another figure reached the arm: {t:?}"
        );
    }
}

#[test]
fn a_feed_at_half_a_millisecond_moves_the_arm_at_the_limit_at_most() {
    let mut f = Fake::start("feed05");
    let cell = CellConfig::load(&f.set.config).unwrap();
    let (start, q0, fig) = f.arm();
    let (v, tolerance_mm) = (
        cell.gate.max_speed_mm_s,
        cell.gate.max_speed_mm_s * f64::from(cell.output.speed_tolerance_ms) * 1e-3,
    );
    // Ask for 5× the limit (the per-command rule's allowance at 0.5 ms: 0.125 mm) every
    // 0.5 ms for 1 s, along the base X axis, following what the output last sent.
    let t_start = now_ns();
    let mut x = 0.0;
    let mut q = q0;
    let mut next = Instant::now();
    while now_ns() - t_start < 1_000_000_000 {
        let mut target = start;
        target.translation.vector.x += x + 0.125;
        let s = f.ik.solve_fig(&target, fig, &q).expect("reachable");
        f.send(&target, s.fig, s.q);
        f.poll();
        // Follow the output's reference: step from what it sent.
        if let Some(fb) = f.seen.iter().rev().find(|fb| fb.reference_valid != 0) {
            let r = pose::from_rows(&fb.T_D0_D6_reference).unwrap();
            x = r.translation.vector.x - start.translation.vector.x;
            if let Ok(s) = f.ik.solve_fig(&r, fig, &q) {
                q = s.q;
            }
        }
        next += Duration::from_micros(500);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    std::thread::sleep(Duration::from_millis(100));
    f.poll();
    let refused_bound = f
        .seen
        .iter()
        .filter(|fb| fb.refusal == OutputRefusal::SpeedBound.code())
        .count();
    // The output's own account: each command sent, when it went out, and its pose (the
    // reference after it). Held to the bound exactly.
    let sent: Vec<(u64, Pose)> = f
        .seen
        .iter()
        .filter(|fb| {
            fb.command_count != 0
                && fb.refusal == 0
                && fb.header.timeline.t_out_sent_ns != 0
                && fb.reference_valid != 0
        })
        .map(|fb| {
            (
                fb.header.timeline.t_out_sent_ns,
                pose::from_rows(&fb.T_D0_D6_reference).unwrap(),
            )
        })
        .collect();
    assert!(sent.len() > 50, "{} sent", sent.len());
    let mut worst_sent = f64::NEG_INFINITY;
    for (i, a) in sent.iter().enumerate() {
        for b in &sent[i + 1..] {
            let window = b.0.saturating_sub(a.0) as f64 * 1e-9;
            worst_sent = worst_sent.max(translation_distance_mm(&a.1, &b.1) - v * window);
        }
    }
    assert!(
        worst_sent <= tolerance_mm + 1e-3,
        "{worst_sent:.3} mm beyond the limit over a window of the output's sends"
    );
    f.set.stop_all();
    let log: Vec<(u64, Pose)> = f
        .motion_log()
        .iter()
        .map(|t| (t.t_ns, denso_p_to_pose(&t.p).unwrap()))
        .filter(|(t, _)| *t >= t_start)
        .collect();
    assert!(log.len() > 50, "{} targets", log.len());
    // Over every window on the wire as the controller accepted them: the limit plus the
    // fixed tolerance, and 5 ms of the limit for the controller's own stamps (it stamps on
    // receipt: a window between two accepts is shorter than between the sends by at most one
    // round trip, which a busy host stretches).
    let mut worst = f64::NEG_INFINITY;
    for (i, a) in log.iter().enumerate() {
        for b in &log[i + 1..] {
            let window = (b.0 - a.0) as f64 * 1e-9;
            worst = worst.max(translation_distance_mm(&a.1, &b.1) - v * window);
        }
    }
    let (first, last) = (log[0], log[log.len() - 1]);
    let seconds = (last.0 - first.0) as f64 * 1e-9;
    let speed = translation_distance_mm(&first.1, &last.1) / seconds;
    eprintln!(
        "0.5 ms feed: {speed:.1} mm/s sustained over {seconds:.2} s (limit {v}), worst window \
         excess {worst:.3} mm (tolerance {tolerance_mm:.3}), {refused_bound} speed-bound refusals"
    );
    assert!(
        worst <= tolerance_mm + v * 0.005,
        "{worst:.3} mm beyond the limit over a window"
    );
    assert!(
        speed <= v * 1.05 + tolerance_mm / seconds,
        "{speed:.1} mm/s"
    );
    assert!(refused_bound > 0, "nothing was refused at 5× the limit");
}
