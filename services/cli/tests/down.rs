//! `dynreg down` tells the truth about a run folder: a dead supervisor, stages left behind,
//! pids that now belong to other programs, a supervisor that does not stop. The stand-in
//! supervisor is the `dynreg` binary itself (`dynreg host-jitter`, which runs a while and has
//! no SIGTERM handler, so SIGTERM ends it at once).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn run_dir(tag: &str) -> PathBuf {
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("down-{}-{tag}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(dir.join("pids")).unwrap();
    dir
}

fn down(dir: &Path, timeout_s: u64) -> (Output, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .arg("down")
        .arg("--run")
        .arg(dir)
        .arg("--timeout-s")
        .arg(timeout_s.to_string())
        .output()
        .expect("dynreg down runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out, text)
}

/// A `dynreg` process that runs for a minute unless stopped; returned once it runs the
/// `dynreg` binary (a child stopped or checked before its exec would still be this test).
fn stand_in_supervisor() -> Child {
    let child = Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(["host-jitter", "--seconds", "60"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("dynreg runs");
    let exe = fs::canonicalize(env!("CARGO_BIN_EXE_dynreg")).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while fs::read_link(format!("/proc/{}/exe", child.id()))
        .ok()
        .as_ref()
        != Some(&exe)
    {
        assert!(Instant::now() < deadline, "the stand-in never ran dynreg");
        std::thread::sleep(Duration::from_millis(1));
    }
    child
}

/// A pid that no process has: a child that has exited and been reaped.
fn gone_pid() -> u32 {
    let mut child = Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    pid
}

#[test]
fn a_supervisor_that_is_gone_is_reported_and_nothing_alive_exits_zero() {
    let dir = run_dir("gone");
    let pid = gone_pid();
    fs::write(dir.join("supervisor.pid"), format!("{pid}\n")).unwrap();
    fs::write(dir.join("pids/safety.pid"), format!("{}\n", gone_pid())).unwrap();
    let (out, text) = down(&dir, 5);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains(&format!("supervisor {pid} is not running")),
        "{text}"
    );
    assert!(text.contains("no process of the run is alive"), "{text}");
    assert!(!dir.join("supervisor.pid").exists(), "stale pid file kept");
    assert!(!dir.join("pids/safety.pid").exists(), "stale pid file kept");
}

#[test]
fn a_pid_that_now_runs_another_program_is_neither_alive_nor_signalled() {
    let dir = run_dir("reused");
    // This test process is not `dynreg-safety`: down must not SIGTERM it.
    fs::write(
        dir.join("pids/safety.pid"),
        format!("{}\n", std::process::id()),
    )
    .unwrap();
    let (out, text) = down(&dir, 5);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("no supervisor"), "{text}");
    assert!(text.contains("no process of the run is alive"), "{text}");
}

#[test]
fn a_live_supervisor_is_stopped_and_down_waits_for_it() {
    let dir = run_dir("live");
    let mut sup = stand_in_supervisor();
    fs::write(dir.join("supervisor.pid"), format!("{}\n", sup.id())).unwrap();
    let (out, text) = down(&dir, 10);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("stopped the set"), "{text}");
    // Down returned only once it was gone: it has exited (SIGTERM) by now.
    let deadline = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some(status) = sup.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "the supervisor still runs");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(!status.success());
}

#[test]
fn a_supervisor_that_does_not_stop_makes_down_fail_and_name_it() {
    let dir = run_dir("stuck");
    let mut sup = stand_in_supervisor();
    let pid = sup.id();
    fs::write(dir.join("supervisor.pid"), format!("{pid}\n")).unwrap();
    // Stopped: SIGTERM stays pending.
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    // Wait until it has stopped: a SIGTERM that finds SIGSTOP still pending is taken first
    // (the lower signal number) and ends the process.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let stat = fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let state = stat[stat.rfind(')').unwrap() + 1..]
            .trim_start()
            .chars()
            .next();
        if state == Some('T') {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the stand-in never stopped: {stat}"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let (out, text) = down(&dir, 1);
    let _ = sup.kill();
    let _ = sup.wait();
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        text.contains(&format!("still alive: supervisor (pid {pid})")),
        "{text}"
    );
}
