//! A supervised stage exits when its supervisor is killed, with real processes.
//!
//! This test binary plays three roles (chosen by `ROLE_ENV`), so that the "supervisor"
//! forks from its main thread, as `dynreg up` does (Linux's parent-death signal follows the
//! thread that forked): the test, which becomes a child subreaper so that the orphaned
//! stage is re-parented to it and can be waited for; a supervisor, which starts the stage
//! with `DYNREG_SUPERVISOR_PID` set to its pid and then only waits to be killed; and the
//! stage, which runs `run_process` and stops on SIGTERM like every dynreg stage.
//! `harness = false`: a plain `main`, no test threads.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode};
use std::time::{Duration, Instant};

use dynreg_runtime::parent::SUPERVISOR_PID_ENV;
use dynreg_runtime::{ExitReason, Shutdown, run_process};

const ROLE_ENV: &str = "DYNREG_PARENT_TEST_ROLE";
const DIR_ENV: &str = "DYNREG_PARENT_TEST_DIR";

fn main() -> ExitCode {
    match std::env::var(ROLE_ENV).as_deref() {
        Ok("supervisor") => supervisor(),
        Ok("stage") => stage(),
        _ => {
            a_stage_stops_cleanly_when_its_supervisor_is_killed();
            println!("test a_stage_stops_cleanly_when_its_supervisor_is_killed ... ok");
            a_stage_whose_supervisor_is_already_gone_does_not_start();
            println!("test a_stage_whose_supervisor_is_already_gone_does_not_start ... ok");
            ExitCode::SUCCESS
        }
    }
}

fn dir_of_role() -> PathBuf {
    PathBuf::from(std::env::var_os(DIR_ENV).expect("the test's folder"))
}

/// The stage: ready marker, then wait for the stop like a stage's event loop, then the
/// marker of a clean stop.
fn stage() -> ExitCode {
    let dir = dir_of_role();
    run_process("test-stage", || {
        let shutdown = Shutdown::install()?;
        std::fs::write(dir.join("ready"), std::process::id().to_string()).unwrap();
        while !shutdown.requested() {
            std::thread::sleep(Duration::from_millis(5));
        }
        std::fs::write(dir.join("stopped"), format!("{}", shutdown.by_signal())).unwrap();
        Ok(ExitReason::Stopped)
    })
}

/// The supervisor: starts the stage from this (main) thread and waits to be killed.
// Never waits for the stage: it is killed first, and the test reaps the orphan.
#[allow(clippy::zombie_processes)]
fn supervisor() -> ! {
    let dir = dir_of_role();
    let child = Command::new(std::env::current_exe().unwrap())
        .env(ROLE_ENV, "stage")
        .env(SUPERVISOR_PID_ENV, std::process::id().to_string())
        .spawn()
        .expect("start the stage");
    std::fs::write(dir.join("stage.pid"), child.id().to_string()).unwrap();
    loop {
        std::thread::park();
    }
}

fn fresh_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("parent-death-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn wait_for_file(path: &Path, deadline: Instant) -> String {
    loop {
        if let Ok(text) = std::fs::read_to_string(path)
            && !text.is_empty()
        {
            return text;
        }
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits for `pid` (a child of this process) to end; its exit status, or `None` at the
/// deadline.
fn wait_pid(pid: i32, deadline: Instant) -> Option<i32> {
    loop {
        let mut status = 0;
        // SAFETY: waitpid(2) on a child of ours, WNOHANG.
        let rc = unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
        if rc == pid {
            return Some(status);
        }
        assert!(
            rc == 0,
            "waitpid({pid}): {}",
            std::io::Error::last_os_error()
        );
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Kills the stage if it is still there when a check fails.
struct KillOnDrop(i32);
impl Drop for KillOnDrop {
    fn drop(&mut self) {
        // SAFETY: kill(2) on the stage this test started.
        unsafe { libc::kill(self.0, libc::SIGKILL) };
    }
}

fn a_stage_stops_cleanly_when_its_supervisor_is_killed() {
    // Orphans of this process's descendants are re-parented here, not to init.
    // SAFETY: prctl(2) with an integer argument.
    assert_eq!(
        unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1 as libc::c_ulong, 0, 0, 0) },
        0
    );
    let dir = fresh_dir("killed");
    let mut supervisor: Child = Command::new(std::env::current_exe().unwrap())
        .env(ROLE_ENV, "supervisor")
        .env(DIR_ENV, &dir)
        .spawn()
        .expect("start the supervisor");
    let deadline = Instant::now() + Duration::from_secs(20);
    let stage_pid: i32 = wait_for_file(&dir.join("stage.pid"), deadline)
        .parse()
        .unwrap();
    let _guard = KillOnDrop(stage_pid);
    wait_for_file(&dir.join("ready"), deadline);

    supervisor.kill().unwrap();
    let killed_at = Instant::now();
    supervisor.wait().unwrap();
    let status = wait_pid(stage_pid, killed_at + Duration::from_secs(1))
        .expect("the stage still runs 1 s after its supervisor was killed");
    let took = killed_at.elapsed();
    assert!(
        libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        "the stage did not stop cleanly: wait status {status:#x}"
    );
    // It stopped through its SIGTERM handler (a clean stop), not by the default action.
    assert_eq!(
        std::fs::read_to_string(dir.join("stopped")).unwrap(),
        "true"
    );
    println!(
        "the stage stopped {} ms after its supervisor was killed",
        took.as_millis()
    );
}

fn a_stage_whose_supervisor_is_already_gone_does_not_start() {
    let dir = fresh_dir("gone");
    // This process is the parent, but the variable names another (a supervisor that died
    // between the fork and the stage's start would look the same to the stage).
    let mut stage = Command::new(std::env::current_exe().unwrap())
        .env(ROLE_ENV, "stage")
        .env(DIR_ENV, &dir)
        .env(SUPERVISOR_PID_ENV, (std::process::id() + 1).to_string())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start the stage");
    let _guard = KillOnDrop(stage.id() as i32);
    let deadline = Instant::now() + Duration::from_secs(10);
    while stage.try_wait().unwrap().is_none() {
        assert!(
            Instant::now() < deadline,
            "the stage ran without its supervisor"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let out = stage.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("is gone"), "{text}");
    assert!(!dir.join("ready").exists(), "the stage's body ran");
}
