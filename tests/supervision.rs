//! Nothing runs unsupervised: `dynreg up` killed with SIGKILL takes its whole set with it,
//! the gate and the output leaving a hold on the wire, and `dynreg down` afterwards tells
//! the truth. It dies beside two CPU-bound processes, as on a busy cell PC: the recorder
//! (normally scheduled, like the loops) must still finish after the stages it records, so
//! their final holds are the recording's last messages (issue 18).

use std::process::Command;
use std::time::Duration;

use dynreg_messages::{HeaderFlags, OutputMode};
use dynreg_recording::read::Recording;
use dynreg_sim_rc8::motion_log::{self, MotionKind};
use dynreg_system_tests::{CpuLoad, Set, bin, free_port, run_processes, wait_until_exited};

#[test]
fn killing_the_supervisor_stops_every_stage_within_a_second_with_a_hold_last_on_the_wire() {
    let port = free_port();
    let set = Set::new("supkill", |t| {
        t.replace("127.0.0.1:5007", &format!("127.0.0.1:{port}"))
    });
    let run = set.path("run");
    let mut up = set.spawn_up(
        &run,
        &[
            "--output",
            "variable",
            "--",
            "--source",
            "sim",
            "--profile",
            "sinusoid",
        ],
    );
    set.register();
    set.arm();
    // Tracking for a moment, so the arm is moving when the supervisor dies.
    let ports = dynreg_runtime::Ports::new(set.instance(), "supkilltest").unwrap();
    let commands = ports
        .subscriber::<dynreg_messages::Command>(dynreg_messages::service::Topic::Command, 8192)
        .unwrap();
    let mut tracked = 0;
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while tracked < 200 {
        commands
            .drain(|c| {
                if c.state == dynreg_messages::GateState::Tracking.code() {
                    tracked += 1;
                }
            })
            .unwrap();
        assert!(
            std::time::Instant::now() < deadline,
            "the set never tracked:\n{}",
            std::fs::read_to_string(set.path("up.log")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(commands);
    drop(ports);

    let processes = run_processes(&run);
    assert!(
        processes.len() >= 7,
        "expected the supervisor and six stages, found {processes:?}"
    );
    let load = CpuLoad::start(2);
    up.kill().unwrap();
    up.wait().unwrap();
    match wait_until_exited(&processes, Duration::from_secs(1)) {
        Ok(took) => println!(
            "every stage exited {:.0} ms after the supervisor died",
            took.as_secs_f64() * 1e3
        ),
        Err(running) => panic!("still running 1 s after the supervisor died: {running:?}"),
    }

    drop(load);

    // `dynreg down` now: nothing of the run is alive, and it says the supervisor died.
    let down = Command::new(bin("dynreg"))
        .arg("down")
        .arg("--run")
        .arg(&run)
        .output()
        .unwrap();
    let said =
        String::from_utf8_lossy(&down.stdout).into_owned() + &String::from_utf8_lossy(&down.stderr);
    assert!(down.status.success(), "dynreg down failed: {said}");
    assert!(
        said.contains("not running") && said.contains("no process of the run is alive"),
        "dynreg down did not tell the truth: {said}"
    );

    // The robot's side: the last target it accepted is the output's final hold, and the
    // recording ends with both the gate's and the output's final hold.
    let recording = Recording::read(&run.join("recording.mcap")).expect("recording");
    let logs = || {
        ["safety", "denso-output", "recorder"]
            .map(|s| {
                format!(
                    "--- {s} log:\n{}",
                    std::fs::read_to_string(run.join(format!("logs/{s}.log"))).unwrap_or_default()
                )
            })
            .join("\n")
    };
    let final_hold = |flags: u32| HeaderFlags(flags).contains(HeaderFlags::FINAL_HOLD);
    let last_command = recording.commands.last().expect("commands recorded");
    assert!(
        final_hold(last_command.payload.header.flags) && last_command.payload.motion_allowed == 0,
        "the gate's last command is not a final hold: {:?}\n{}",
        last_command.payload,
        logs()
    );
    let last_fb = recording.feedback.last().expect("feedback recorded");
    assert!(
        final_hold(last_fb.payload.header.flags),
        "the output's last feedback is not its final hold: {:?}\n{}",
        last_fb.payload,
        logs()
    );
    assert_eq!(last_fb.payload.output_mode, OutputMode::Variable.code());
    let wire = motion_log::read(&run.join("sim-rc8-motion.jsonl")).expect("motion log");
    let last = wire.last().expect("targets reached the arm");
    let sent = last_fb.payload.T_D0_D6_reference;
    let d = ((last.p.x_mm - sent[3]).powi(2)
        + (last.p.y_mm - sent[7]).powi(2)
        + (last.p.z_mm - sent[11]).powi(2))
    .sqrt();
    // Variable mode holds by writing P0 = the pose last sent (stored as f32 by the controller).
    assert_eq!(last.kind, MotionKind::ProgramVariable);
    assert!(
        d < 0.01,
        "the arm's last target is {d:.3} mm from the output's final hold pose"
    );
}
