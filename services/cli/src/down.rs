//! `dynreg down`: stop a run's set and say what is left.

use std::fs;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use dynreg_messages::ProcessKind;
use dynreg_supervision::{RunDir, RunProcess};

/// Sends `signal` to `pid`.
fn signal(pid: u32, signal: libc::c_int) {
    // SAFETY: kill(2) on a pid read from the run folder and checked to run the expected
    // dynreg binary (`dynreg_supervision::process`).
    unsafe { libc::kill(pid as libc::pid_t, signal) };
}

/// Waits until `p` no longer runs or `deadline` passes; true when it is gone.
fn wait_gone(p: &RunProcess, binary: &str, deadline: Instant) -> bool {
    loop {
        if !dynreg_supervision::process::state(p.pid, binary).alive() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn alive_stages(run: &RunDir) -> anyhow::Result<Vec<RunProcess>> {
    Ok(run
        .stages()
        .map_err(anyhow::Error::msg)?
        .into_iter()
        .filter(|p| p.state.alive())
        .collect())
}

fn list(processes: &[RunProcess]) -> String {
    processes
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// `dynreg down`: stop the run's set and say what is left. SIGTERM to the supervisor, which
/// stops its stages in order; a supervisor that is gone (killed) is reported, and stages it
/// left behind are stopped here, upstream first. Exit 0 only when no process of the run
/// (the supervisor, any stage its `pids/` files name) is alive when it returns.
pub fn down(run: Option<PathBuf>, timeout: Duration) -> anyhow::Result<ExitCode> {
    let dir =
        run.unwrap_or_else(|| PathBuf::from("runs").join(dynreg_supervision::run_dir::CURRENT));
    let run = RunDir::new(&dir);
    let deadline = Instant::now() + timeout;
    let binary = dynreg_supervision::process::SUPERVISOR_BINARY;
    match run.supervisor().map_err(anyhow::Error::msg)? {
        Some(sup) if sup.state.alive() => {
            signal(sup.pid, libc::SIGTERM);
            if !wait_gone(&sup, binary, deadline) {
                let mut alive = vec![sup.clone()];
                alive.extend(alive_stages(&run)?);
                println!(
                    "the supervisor {} did not stop within {} s; still alive: {}",
                    sup.pid,
                    timeout.as_secs(),
                    list(&alive)
                );
                return Ok(ExitCode::FAILURE);
            }
            println!(
                "stopped the set of {} (supervisor {})",
                dir.display(),
                sup.pid
            );
        }
        Some(sup) => {
            println!(
                "supervisor {} is not running ({}): it did not stop the set itself",
                sup.pid,
                match &sup.state {
                    dynreg_supervision::ProcessState::Zombie => "exited, not reaped".to_owned(),
                    dynreg_supervision::ProcessState::Other { exe } =>
                        format!("its pid now runs {exe}"),
                    _ => "gone".to_owned(),
                }
            );
            let _ = fs::remove_file(&sup.file);
        }
        None => println!("no supervisor in {}", dir.display()),
    }
    let orphans = alive_stages(&run)?;
    if !orphans.is_empty() {
        println!(
            "stages still alive: {}; stopping them (SIGTERM, upstream first)",
            list(&orphans)
        );
        for p in &orphans {
            signal(p.pid, libc::SIGTERM);
            let binary = ProcessKind::from_name(&p.name).map_or("", ProcessKind::binary);
            wait_gone(p, binary, deadline);
        }
    }
    // Pid files of processes that are gone say nothing any more.
    for p in run.stages().map_err(anyhow::Error::msg)? {
        if !p.state.alive() {
            let _ = fs::remove_file(&p.file);
        }
    }
    let left = alive_stages(&run)?;
    if left.is_empty() {
        println!("no process of the run is alive");
        Ok(ExitCode::SUCCESS)
    } else {
        println!("still alive: {}", list(&left));
        Ok(ExitCode::FAILURE)
    }
}
