//! A recording outlives its recorder: under `dynreg up`, a recorder killed with SIGKILL is
//! restarted by the supervisor and continues in `recording-001.mcap`; `dynreg lag RUN_FOLDER`
//! reads both segments as one recording and reports the gap between them, which is no larger
//! than the restart time plus one flush interval, and no other loss.

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use dynreg_messages::ProcessKind;
use dynreg_system_tests::{Set, bin, run_processes};

/// `[recorder] flush_interval_ms` of the repository's configuration (its default).
const FLUSH_INTERVAL_NS: u64 = 500_000_000;
/// The acquisition period of the run (`dynreg lag`'s default `--period-us`).
const PERIOD_NS: u64 = 2_000_000;

/// `dynreg up` of the test, stopped with SIGTERM (a clean stop) however the test ends.
struct Up(Child);

impl Up {
    fn stop(&mut self) -> std::process::ExitStatus {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Ok(Some(status)) = self.0.try_wait() {
                return status;
            }
            assert!(Instant::now() < deadline, "dynreg up did not stop in 20 s");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            self.stop();
        }
    }
}

fn recorder_pid(run: &Path) -> Option<u32> {
    run_processes(run)
        .into_iter()
        .find(|(kind, _)| *kind == Some(ProcessKind::Recorder))
        .map(|(_, pid)| pid)
}

fn wait_for(what: &str, timeout: Duration, log: &Path, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !done() {
        assert!(
            Instant::now() < deadline,
            "{what}: not within {timeout:?}:\n{}",
            std::fs::read_to_string(log).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_killed_recorder_continues_in_the_next_segment_and_lag_reports_exactly_the_gap() {
    let set = Set::new("recrestart", |t| t);
    let run = set.path("run");
    let up_log = set.path("up.log");
    let mut up = Up(set.spawn_up(
        &run,
        &[
            "--output",
            "null",
            "--",
            "--source",
            "sim",
            "--profile",
            "sinusoid",
        ],
    ));
    set.register();
    set.arm();

    // The first recorder has recorded for a while (more than a flush interval's worth).
    let first = set.wait_for_heartbeat(ProcessKind::Recorder, Duration::from_secs(20), |s| {
        s.samples > 2_000
    });
    let old_pid = recorder_pid(&run).expect("the recorder's pid file");
    assert_eq!(first.pid, old_pid);
    let t_kill_ns = dynreg_runtime::now_ns();
    // SAFETY: kill(2) of the run's recorder, a process this test's supervisor started.
    assert_eq!(unsafe { libc::kill(old_pid as i32, libc::SIGKILL) }, 0);

    // The supervisor restarts it; the new one writes the next segment and records.
    let segment = run.join("recording-001.mcap");
    wait_for(
        "recording-001.mcap",
        Duration::from_secs(20),
        &up_log,
        || segment.exists(),
    );
    let second = set.wait_for_heartbeat(ProcessKind::Recorder, Duration::from_secs(20), |s| {
        s.pid != old_pid && s.samples > 1_000
    });
    assert_ne!(second.pid, old_pid);
    assert!(
        !run.join("recording-002.mcap").exists(),
        "one restart, one new segment"
    );
    let status = up.stop();
    assert!(status.success(), "dynreg up: {status}");

    let lag = Command::new(bin("dynreg"))
        .arg("lag")
        .arg(&run)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        lag.status.success(),
        "dynreg lag: {}",
        String::from_utf8_lossy(&lag.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&lag.stdout).unwrap();
    let segments = r["segments"].as_array().expect("segments[]");
    assert_eq!(segments.len(), 2, "{r:#}");
    assert!(
        segments[0]["file"]
            .as_str()
            .unwrap()
            .ends_with("recording.mcap")
    );
    assert!(
        segments[1]["file"]
            .as_str()
            .unwrap()
            .ends_with("recording-001.mcap")
    );
    assert_eq!(
        segments[0]["truncated"], true,
        "the killed recorder's segment"
    );
    assert_eq!(
        segments[1]["truncated"], false,
        "a clean stop finishes the file"
    );

    let between = r["between_segments"]
        .as_array()
        .expect("between_segments[]");
    assert_eq!(between.len(), 1, "{r:#}");
    let not_recorded = &between[0]["not_recorded"];
    let missing = not_recorded["joints"].as_u64().unwrap();
    // What a kill may take: the chunk not flushed yet (at most one flush interval) and
    // everything until the new recorder recorded its first sample.
    let first_log_ns = segments[1]["first_log_ns"].as_u64().unwrap();
    let restart_ns = first_log_ns.saturating_sub(t_kill_ns);
    let bound = (restart_ns + FLUSH_INTERVAL_NS) / PERIOD_NS + 2;
    println!(
        "restart {:.0} ms, down {:.0} ms by the recording, {missing} joint samples not \
         recorded (bound {bound})",
        restart_ns as f64 / 1e6,
        between[0]["down_us"].as_f64().unwrap() / 1e3
    );
    assert!(missing > 0, "a kill -9 loses something: {r:#}");
    assert!(missing <= bound, "{missing} > {bound}: {r:#}");
    assert_eq!(r["lost"]["between_segments"]["joints"], missing);

    // And nothing else is lost.
    let lost = &r["lost"];
    for key in ["acquisition", "registration", "gate", "output"] {
        assert_eq!(lost[key], 0, "lost.{key}: {r:#}");
    }
    for ch in ["joints", "target", "command", "feedback"] {
        assert_eq!(lost["not_recorded"][ch], 0, "lost.not_recorded.{ch}: {r:#}");
    }
    assert_eq!(lost["recorder_seq_gaps"], 0, "{r:#}");
}

#[test]
fn an_unwritable_recording_folder_is_a_fault_the_operator_sees_not_a_restart_loop() {
    let set = Set::new("recfault", |t| t);
    let run = set.path("run");
    // A folder that cannot be made, for whoever runs the test (root too): its parent is a
    // file.
    let blocker = set.path("not-a-folder");
    std::fs::write(&blocker, b"x").unwrap();
    let up_log = set.path("up.log");
    let record = blocker.join("recording.mcap").display().to_string();
    let mut up = Up(set.spawn_up(
        &run,
        &[
            "--record", &record, "--output", "null", "--", "--source", "sim",
        ],
    ));

    // The supervisor logs exit 7 and leaves it down.
    let events = run.join("events.log");
    let parked = |text: &str| {
        text.lines()
            .any(|l| l.contains("recorder: exited with code 7") && l.contains("not restarted"))
    };
    wait_for(
        "the recorder parked",
        Duration::from_secs(20),
        &up_log,
        || parked(&std::fs::read_to_string(&events).unwrap_or_default()),
    );
    // Other stages keep running; the recorder is not started again: 500 more samples of
    // the acquisition (1 s) span several restart back-offs (200 ms, 400 ms).
    set.wait_for_samples(ProcessKind::Acquisition, 500, Duration::from_secs(20));
    let text = std::fs::read_to_string(&events).unwrap();
    let recorder_starts = text
        .lines()
        .filter(|l| l.contains(" recorder: started pid"))
        .count();
    assert_eq!(recorder_starts, 1, "started once, never restarted:\n{text}");
    assert!(recorder_pid(&run).is_none(), "a recorder runs:\n{text}");
    let log = std::fs::read_to_string(run.join("logs/recorder.log")).unwrap_or_default();
    assert!(log.contains("not-a-folder: cannot create"), "{log}");
    // `dynreg status` shows it: the recorder not running, why, and that it stays down.
    let st = Command::new(bin("dynreg"))
        .arg("status")
        .arg("--instance")
        .arg(&set.instance)
        .arg("--run")
        .arg(&run)
        .output()
        .unwrap();
    let said =
        String::from_utf8_lossy(&st.stdout).into_owned() + &String::from_utf8_lossy(&st.stderr);
    let recorder_row = said
        .lines()
        .find(|l| l.starts_with("recorder "))
        .unwrap_or_else(|| panic!("no recorder row: {said}"));
    assert!(recorder_row.contains("not running"), "{said}");
    assert!(
        said.contains("exited with code 7 (recording storage failure")
            && said.contains("not restarted")
            && said.contains("not-a-folder: cannot create"),
        "{said}"
    );
    up.stop();
}
