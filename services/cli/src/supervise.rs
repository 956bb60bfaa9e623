//! `dynreg up`'s loop: heartbeats, hung stages, exits and restarts under the policy, and a
//! rewritten `acquisition.args`, until a shutdown or a failure that stops the set.

use std::fs;
use std::path::Path;
use std::time::{Duration, SystemTime};

use anyhow::Context;
use dynreg_messages::{ProcessKind, StageStatus};
use dynreg_runtime::signals::Shutdown;
use dynreg_runtime::{PolledSubscriber, now_ns};
use dynreg_supervision::exits::wait_any_exit;
use dynreg_supervision::{Exit, Watch, wait_listening};

use crate::supervised::{Set, reap, start, stop_stage};

/// How late the loop may wake (beyond the sleep it asked for) before the time counts as the
/// supervisor's own stall, excused from every stage's silence.
const OWN_STALL: Duration = Duration::from_millis(100);
/// The longest the loop sleeps: heartbeats, hung stages, the acquisition's arguments and a
/// shutdown are checked at least this often. A child's exit and a restart's due time wake it
/// at once.
const TICK: Duration = Duration::from_millis(20);

pub fn supervise(
    set: &mut Set,
    shutdown: &Shutdown,
    status: &PolledSubscriber<StageStatus>,
) -> anyhow::Result<()> {
    let args_file = set.run.dir.acquisition_args();
    let mut args_mtime = mtime(&args_file);
    let mut last_tick = now_ns();
    let mut asked = TICK;
    loop {
        if shutdown.requested() {
            return Ok(());
        }
        let now = now_ns();
        let gap = Duration::from_nanos(now.saturating_sub(last_tick));
        last_tick = now;
        if gap > asked + OWN_STALL {
            for s in set.stages.iter_mut() {
                s.life.excuse(gap - asked);
            }
        }
        status.drain(|beat| {
            let Some(stage) = ProcessKind::from_code(beat.stage) else {
                return;
            };
            if let Some(s) = set.stages.iter_mut().find(|s| s.planned.kind == stage) {
                s.life.heartbeat(beat.pid, now);
            }
        })?;

        // A rewritten acquisition.args swaps the acquisition source.
        let m = mtime(&args_file);
        if m != args_mtime {
            args_mtime = m;
            if let Some(acq) = set
                .stages
                .iter_mut()
                .find(|s| s.planned.kind.takes_source_args())
            {
                let extra = set
                    .run
                    .dir
                    .read_acquisition_args()
                    .map_err(anyhow::Error::msg)?;
                set.run
                    .event(&format!("acquisition: swapping to {}", extra.join(" ")));
                stop_stage(&mut set.run, acq, Duration::from_secs(3));
                acq.life.rearm();
            }
        }

        for i in 0..set.stages.len() {
            let stage = &mut set.stages[i];
            let name = stage.planned.kind.name();
            if let Some(process) = stage.process.as_mut() {
                if let Watch::Hung { silent, heard } = stage.life.watch(now_ns()) {
                    let what = if heard {
                        "no heartbeat"
                    } else {
                        "no first heartbeat"
                    };
                    set.run.event(&format!(
                        "{name}: hung ({what} for {} ms); killing pid {} (SIGKILL)",
                        silent.as_millis(),
                        process.pid()
                    ));
                    let process = stage.process.take().expect("a running stage");
                    let ran = process.ran();
                    let status = process.kill().context("waiting for a killed stage")?;
                    reap(&mut set.run, stage, Exit::from_status(status), ran)?;
                } else if let Some(status) = process.try_wait()? {
                    let ran = process.ran();
                    reap(&mut set.run, stage, Exit::from_status(status), ran)?;
                }
            } else if stage.life.start_due(now_ns()) {
                let extra = if stage.planned.kind.takes_source_args() {
                    set.run
                        .dir
                        .read_acquisition_args()
                        .map_err(anyhow::Error::msg)?
                } else {
                    Vec::new()
                };
                start(&mut set.run, &set.launcher, stage, &extra)?;
                if !stage.ever_started
                    && stage.process.is_some()
                    && let Some(address) = &stage.planned.listens_on
                {
                    wait_listening(address, Duration::from_secs(5));
                }
                stage.ever_started = true;
            }
        }
        asked = sleep_until_due(set);
    }
}

/// Sleeps until a child exits, the next restart falls due, or one `TICK`; returns the
/// sleep it asked for (a stall is judged against it).
fn sleep_until_due(set: &Set) -> Duration {
    let now = now_ns();
    let due = set
        .stages
        .iter()
        .filter(|s| s.process.is_none())
        .filter_map(|s| s.life.next_start_ns())
        .min()
        .map(|at| Duration::from_nanos(at.saturating_sub(now)));
    let timeout = due.map_or(TICK, |d| d.min(TICK));
    let fds = set.stages.iter().filter_map(|s| s.exit_fd.as_ref());
    if wait_any_exit(fds, timeout).is_err() {
        // A failed ppoll (it cannot on valid descriptors) degrades to the plain tick.
        std::thread::sleep(timeout);
    }
    timeout
}

fn mtime(path: &Path) -> Option<SystemTime> {
    fs::metadata(path).and_then(|m| m.modified()).ok()
}
