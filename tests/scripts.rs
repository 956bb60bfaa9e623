//! The scripts as a user runs them: `scripts/start.sh` starts the supervised set,
//! `scripts/swap-acquisition.sh` swaps sim → microscribe (the emulator on a pty) → replay →
//! sim while everything else keeps running, `scripts/stop.sh` stops it.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use dynreg_messages::{ModelOrigin, ProcessKind, Source};
use dynreg_recording::read::Recording;
use dynreg_system_tests::{Set, bin_dir, repo};

/// Runs a script of the repository with the test build's binaries; panics with its output
/// when it fails.
fn script(name: &str, args: &[&str]) -> String {
    let profile = bin_dir()
        .file_name()
        .expect("target/<profile>")
        .to_string_lossy()
        .into_owned();
    let out = Command::new(repo().join("scripts").join(name))
        .args(args)
        .env("DYNREG_NO_BUILD", "1")
        .env("DYNREG_PROFILE", profile)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {name}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{name} {args:?} failed:\n{text}");
    text
}

/// Stops the supervised set if the test ends early (a failed assertion must not leave the
/// set running).
struct Supervised(std::path::PathBuf);

impl Drop for Supervised {
    fn drop(&mut self) {
        let _ = Command::new(bin_dir().join("dynreg"))
            .arg("down")
            .arg("--run")
            .arg(&self.0)
            .output();
    }
}

/// Waits until acquisition runs `source` and registration has handled 200 of its samples
/// (the recording must hold more than 100 targets of each session).
fn wait_for_session(set: &Set, source: Source) {
    let limit = Duration::from_secs(20);
    let acquisition = set.wait_for_heartbeat(ProcessKind::Acquisition, limit, |s| {
        s.mode == source.code() && s.samples > 0
    });
    let session = acquisition.session;
    let seen = set.wait_for_heartbeat(ProcessKind::Registration, limit, |s| s.session == session);
    set.wait_for_heartbeat(ProcessKind::Registration, limit, |s| {
        s.session == session && s.samples >= seen.samples + 200
    });
}

fn wait_for(path: &Path, what: &str) {
    let until = Instant::now() + Duration::from_secs(10);
    while !path.exists() {
        assert!(Instant::now() < until, "{what} never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn any_source_swaps_for_any_other_while_the_rest_keeps_running() {
    // The Set gives an instance, a folder and the emulator's lifetime; the supervisor started
    // by start.sh owns the stages.
    let mut set = Set::new("scripts", |t| t);
    let run = set.path("run");
    let (run_s, config_s, instance) = (
        run.display().to_string(),
        set.config.display().to_string(),
        set.instance.clone(),
    );
    script(
        "start.sh",
        &[
            "--config",
            &config_s,
            "--instance",
            &instance,
            "--run",
            &run_s,
            "--output",
            "null",
            "--",
            "--source",
            "sim",
            "--profile",
            "still",
        ],
    );
    let supervised = Supervised(run.clone());
    set.register();
    wait_for_session(&set, Source::Sim);

    // sim → microscribe
    let link = set.path("arm");
    let link_s = link.display().to_string();
    set.start_with(
        "microscribe-emu",
        "dynreg-microscribe-emu",
        &[
            "--config",
            &config_s,
            "--profile",
            "still",
            "--link",
            &link_s,
        ],
        false,
    );
    wait_for(&link, "the emulator's pty link");
    let said = script(
        "swap-acquisition.sh",
        &["--run", &run_s, "microscribe", "--port", &link_s],
    );
    assert!(said.contains("acquisition swapped"), "{said}");
    wait_for_session(&set, Source::Microscribe);

    // microscribe → replay of what was recorded so far (cut off mid-file: readable up to the
    // last flush), once a flush holds samples of both sessions.
    let copy = set.path("so-far.mcap");
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        std::fs::copy(run.join("recording.mcap"), &copy).unwrap();
        let sources: Vec<u32> = Recording::read(&copy)
            .map(|r| r.joints.iter().map(|j| j.payload.header.source).collect())
            .unwrap_or_default();
        let of = |s: Source| sources.iter().filter(|&&c| c == s.code()).count();
        if of(Source::Sim) > 200 && of(Source::Microscribe) > 200 {
            break;
        }
        assert!(Instant::now() < until, "the recording was never flushed");
        std::thread::sleep(Duration::from_millis(100));
    }
    let copy_s = copy.display().to_string();
    script("swap-acquisition.sh", &["--run", &run_s, "replay", &copy_s]);
    wait_for_session(&set, Source::Replay);

    // replay → sim
    script(
        "swap-acquisition.sh",
        &["--run", &run_s, "sim", "--profile", "still"],
    );
    wait_for_session(&set, Source::Sim);
    script("stop.sh", &["--run", &run_s]);
    std::mem::forget(supervised);

    let recording = Recording::read(&run.join("recording.mcap")).expect("recording");
    // Four sessions, in order, each read with its own model.
    let mut sessions: Vec<(u64, u32)> = Vec::new();
    for j in &recording.joints {
        let h = j.payload.header;
        if sessions.last().map(|s| s.0) != Some(h.session) {
            sessions.push((h.session, h.source));
        }
    }
    let sources: Vec<u32> = sessions.iter().map(|s| s.1).collect();
    assert_eq!(
        sources,
        [
            Source::Sim,
            Source::Microscribe,
            Source::Replay,
            Source::Sim
        ]
        .map(|s| s.code()),
        "sessions in the recording"
    );
    let origin_of = |session: u64| {
        recording
            .digitizer
            .iter()
            .rev()
            .find(|m| m.payload.header.session == session)
            .map(|m| ModelOrigin::from_code(m.payload.origin))
            .unwrap_or_else(|| panic!("no model recorded for session {session:016x}"))
    };
    let origins: Vec<_> = sessions.iter().map(|s| origin_of(s.0)).collect();
    assert_eq!(
        origins,
        [
            ModelOrigin::Configured,
            ModelOrigin::Arm,
            ModelOrigin::Recording,
            ModelOrigin::Configured
        ]
        .map(Some)
    );
    for (session, _) in &sessions {
        let n = recording
            .targets
            .iter()
            .filter(|t| t.payload.header.session == *session)
            .count();
        assert!(n > 100, "session {session:016x}: {n} targets");
    }
    // The rest kept running: one registration, one gate, one output process throughout.
    for stage in [
        ProcessKind::Registration,
        ProcessKind::Safety,
        ProcessKind::Output,
    ] {
        let mut pids: Vec<u32> = recording
            .status
            .iter()
            .filter(|s| s.payload.stage == stage.code())
            .map(|s| s.payload.pid)
            .collect();
        pids.dedup();
        assert_eq!(pids.len(), 1, "{stage} restarted: pids {pids:?}");
    }
}

#[test]
fn the_demo_runs_the_set_armed_and_reports_from_its_recording() {
    // The README's main job, as a user runs it (short, against the simulated controller on
    // a free port rather than the configured 5007).
    let port = dynreg_system_tests::free_port();
    let set = Set::new("demo", |t| {
        t.replace("127.0.0.1:5007", &format!("127.0.0.1:{port}"))
    });
    let out = set.path("demo");
    let out_s = out.display().to_string();
    let config_s = set.config.display().to_string();
    let said = script(
        "demo.sh",
        &["--seconds", "2", "--out", &out_s, "--config", &config_s],
    );
    assert!(
        said.contains("arm: ok (armed)"),
        "the demo did not arm:\n{said}"
    );
    assert!(
        said.contains("no process of the run is alive"),
        "the demo did not stop its set:\n{said}"
    );
    let lag: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("lag.json")).unwrap()).unwrap();
    assert!(
        lag["e2e_us"]["count"].as_u64().unwrap_or(0) > 500,
        "the demo's lag report measured too few samples end to end: {lag}"
    );
    let recording = Recording::read(&out.join("recording.mcap")).unwrap();
    assert!(
        recording
            .commands
            .iter()
            .any(|c| c.payload.state == dynreg_messages::GateState::Tracking.code()),
        "the gate never tracked in the demo"
    );

    // A second demo into the same folder is refused before it starts anything: its report
    // would otherwise read both runs as one recording. The first run's files stay as they are.
    let files = |dir: &Path| {
        let mut names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (e.file_name(), e.metadata().unwrap().len())
            })
            .collect();
        names.sort();
        names
    };
    let before = files(&out);
    let again = Command::new(repo().join("scripts/demo.sh"))
        .args(["--seconds", "2", "--out", &out_s, "--config", &config_s])
        .env("DYNREG_NO_BUILD", "1")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&again.stderr);
    assert_eq!(again.status.code(), Some(2), "{said}");
    assert!(
        said.contains("already holds a run (recording.mcap)"),
        "{said}"
    );
    assert_eq!(files(&out), before, "the first run's folder changed");
}
