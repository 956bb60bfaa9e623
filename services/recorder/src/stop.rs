//! How the recorder finishes after a stop request.
//!
//! In an ordered stop (`dynreg down`, the supervisor leaving) the recorder is stopped last:
//! every stage it records has already exited and left its last messages in the recorder's
//! buffers, so one final drain takes them. When the whole set stops at once — the
//! supervisor died and every stage got SIGTERM together (`PR_SET_PDEATHSIG`,
//! `dynreg_runtime::parent`) — the gate and the output send their last messages, the final
//! holds they command on the way out, *after* the recorder was told to stop; on a busy host
//! that can be hundreds of milliseconds later. So after any stop request the recorder keeps
//! draining until every stage it heard a heartbeat from recently has exited (its process is
//! gone: nothing more can come from it), at most [`STOP_WAIT_NS`]; the final drain follows.
//! In an ordered stop that wait ends at once. It does not ask whether the supervisor died:
//! at the moment the signal comes a killed supervisor can still look alive (see
//! `dynreg_runtime::parent::supervisor_gone`). Stopped alone while the stages run, the
//! recorder records on for the bound, then finishes.

use std::collections::BTreeMap;

use dynreg_messages::StageStatus;

/// Longest the recorder waits for the stages after a stop request.
pub const STOP_WAIT_NS: u64 = 2_000_000_000;

/// A stage counts as running when its last heartbeat came at most this long ago (ten
/// heartbeat periods; the supervisor's default heartbeat timeout).
pub const RECENT_NS: u64 = 1_000_000_000;

/// The stage processes the recorder has heard heartbeats from.
#[derive(Debug, Clone, Default)]
pub struct StageWatch {
    own_pid: u32,
    /// pid → (stage code, when its last heartbeat was received, recorder's monotonic ns).
    seen: BTreeMap<u32, (u32, u64)>,
}

/// A stage process the recorder waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Awaited {
    /// Its pid.
    pub pid: u32,
    /// Its [`dynreg_messages::ProcessKind`] code.
    pub stage: u32,
}

impl StageWatch {
    /// A watch for a recorder whose own pid is `own_pid` (its own heartbeats are ignored).
    pub fn new(own_pid: u32) -> Self {
        Self {
            own_pid,
            seen: BTreeMap::new(),
        }
    }

    /// Takes in a heartbeat received at `now_ns`.
    pub fn observe(&mut self, status: &StageStatus, now_ns: u64) {
        if status.pid == 0 || status.pid == self.own_pid {
            return;
        }
        self.seen.insert(status.pid, (status.stage, now_ns));
    }

    /// The processes that were running at `now_ns` (a heartbeat within [`RECENT_NS`]).
    pub fn running(&self, now_ns: u64) -> Vec<Awaited> {
        self.seen
            .iter()
            .filter(|(_, (_, t))| now_ns.saturating_sub(*t) <= RECENT_NS)
            .map(|(&pid, &(stage, _))| Awaited { pid, stage })
            .collect()
    }
}

/// How a wait for the stages ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WaitEnd {
    /// Every awaited process exited.
    AllExited,
    /// The bound passed with these still running.
    TimedOut(Vec<Awaited>),
}

/// A bounded wait for the stage processes running at a stop request to exit.
#[derive(Debug, Clone)]
pub struct FinalWait {
    pending: Vec<Awaited>,
    deadline_ns: u64,
}

impl FinalWait {
    /// Waits for the stages `watch` saw running at `now_ns`, until `now_ns + bound_ns`.
    pub fn new(watch: &StageWatch, now_ns: u64, bound_ns: u64) -> Self {
        Self {
            pending: watch.running(now_ns),
            deadline_ns: now_ns.saturating_add(bound_ns),
        }
    }

    /// The processes still awaited.
    pub fn pending(&self) -> &[Awaited] {
        &self.pending
    }

    /// Forgets the processes `alive` says are gone; `Some` once the wait is over (all gone,
    /// or `now_ns` past the bound), `None` while it goes on.
    pub fn poll(&mut self, now_ns: u64, alive: impl Fn(u32) -> bool) -> Option<WaitEnd> {
        self.pending.retain(|a| alive(a.pid));
        if self.pending.is_empty() {
            Some(WaitEnd::AllExited)
        } else if now_ns >= self.deadline_ns {
            Some(WaitEnd::TimedOut(self.pending.clone()))
        } else {
            None
        }
    }
}

/// Drains until `wait` is over, pausing between drains, then once more: everything the
/// exited stages sent is buffered by then. `drain` is [`crate::inputs::Inputs::drain_all`]
/// in the process; its first error is kept (later drains still run, so one bad write loses
/// as little as possible) and returned beside how the wait ended.
pub fn drain_until_stages_exit<E>(
    wait: &mut FinalWait,
    mut now_ns: impl FnMut() -> u64,
    alive: impl Fn(u32) -> bool,
    mut pause: impl FnMut(),
    mut drain: impl FnMut() -> Result<u64, E>,
) -> (WaitEnd, Result<u64, E>) {
    let mut tail = Ok(0);
    let end = loop {
        if let Some(end) = wait.poll(now_ns(), &alive) {
            break end;
        }
        pause();
        tail = tail.and(drain());
    };
    tail = tail.and(drain());
    (end, tail)
}

/// True while process `pid` runs (a zombie has exited): `dynreg_runtime`'s check.
pub use dynreg_runtime::parent::process_running as process_alive;

#[cfg(test)]
mod tests {
    use super::*;

    fn beat(stage: u32, pid: u32) -> StageStatus {
        StageStatus {
            stage,
            pid,
            ..StageStatus::default()
        }
    }

    #[test]
    fn only_recent_other_processes_are_awaited() {
        let mut w = StageWatch::new(100);
        w.observe(&beat(5, 100), 1_000); // the recorder itself
        w.observe(&beat(3, 200), 1_000);
        w.observe(&beat(4, 300), 1_500_000_000);
        w.observe(&beat(1, 400), 100); // stopped beating long ago
        let now = 1_600_000_000;
        assert_eq!(
            w.running(now),
            vec![Awaited { pid: 300, stage: 4 }],
            "a stage silent for more than {RECENT_NS} ns is not awaited"
        );
        assert_eq!(w.running(1_000).len(), 3);
    }

    #[test]
    fn the_wait_ends_when_every_stage_exited_and_not_before() {
        let mut w = StageWatch::new(1);
        w.observe(&beat(3, 200), 10);
        w.observe(&beat(4, 300), 10);
        let mut wait = FinalWait::new(&w, 20, STOP_WAIT_NS);
        // Both alive: go on.
        assert_eq!(wait.poll(30, |_| true), None);
        // The gate exited, the output not yet: go on, the output still awaited.
        assert_eq!(wait.poll(40, |pid| pid == 300), None);
        assert_eq!(wait.pending(), &[Awaited { pid: 300, stage: 4 }]);
        // The output exited: over.
        assert_eq!(wait.poll(50, |_| false), Some(WaitEnd::AllExited));
    }

    #[test]
    fn the_wait_is_bounded() {
        let mut w = StageWatch::new(1);
        w.observe(&beat(4, 300), 0);
        let mut wait = FinalWait::new(&w, 0, 2_000);
        assert_eq!(wait.poll(1_999, |_| true), None);
        assert_eq!(
            wait.poll(2_000, |_| true),
            Some(WaitEnd::TimedOut(vec![Awaited { pid: 300, stage: 4 }]))
        );
        // Nothing seen: nothing to wait for.
        let mut none = FinalWait::new(&StageWatch::new(1), 0, 2_000);
        assert_eq!(none.poll(0, |_| true), Some(WaitEnd::AllExited));
    }

    #[test]
    fn a_stage_process_counts_until_it_has_exited() {
        let mut w = StageWatch::new(1);
        let mut child = std::process::Command::new("sleep")
            .arg("0.2")
            .spawn()
            .unwrap();
        w.observe(&beat(3, child.id()), 0);
        let mut wait = FinalWait::new(&w, 0, u64::MAX);
        assert_eq!(wait.poll(0, process_alive), None, "sleep is running");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let end = loop {
            if let Some(end) = wait.poll(0, process_alive) {
                break end;
            }
            assert!(std::time::Instant::now() < deadline, "sleep never exited");
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        // Exited, not yet reaped (a zombie): over.
        assert_eq!(end, WaitEnd::AllExited);
        child.wait().unwrap();
    }

    #[test]
    fn the_grace_drains_until_the_awaited_stages_exit_then_once_more() {
        let mut watch = StageWatch::new(1);
        watch.observe(&beat(3, 40), 1_000);
        let mut wait = FinalWait::new(&watch, 1_000, STOP_WAIT_NS);
        // The gate exits during the third drain: its last words are in that one, and the
        // final drain follows.
        let drains = std::cell::Cell::new(0u32);
        let mut t = 1_000u64;
        let (end, tail) = drain_until_stages_exit(
            &mut wait,
            || {
                t += 5_000_000;
                t
            },
            |_| drains.get() < 3,
            || {},
            || -> Result<u64, &str> {
                drains.set(drains.get() + 1);
                Ok(1)
            },
        );
        assert_eq!(end, WaitEnd::AllExited);
        assert_eq!(drains.get(), 4, "three while waiting, one after");
        assert_eq!(tail, Ok(1));
    }

    #[test]
    fn the_grace_is_bounded_and_keeps_the_first_drain_error() {
        let mut watch = StageWatch::new(1);
        watch.observe(&beat(3, 40), 0);
        let mut wait = FinalWait::new(&watch, 0, 20);
        let mut t = 0u64;
        let mut calls = 0u32;
        let (end, tail) = drain_until_stages_exit(
            &mut wait,
            || {
                t += 10;
                t
            },
            |_| true,
            || {},
            || {
                calls += 1;
                if calls == 1 {
                    Err("first")
                } else {
                    Err("later")
                }
            },
        );
        assert!(matches!(end, WaitEnd::TimedOut(ref still) if still.len() == 1));
        // Polled at 10 (drain), 20 (over), then the final drain.
        assert_eq!(calls, 2);
        assert_eq!(tail, Err("first"));
    }

    #[test]
    fn with_nothing_awaited_the_grace_is_one_drain() {
        let mut wait = FinalWait::new(&StageWatch::new(1), 0, STOP_WAIT_NS);
        let mut calls = 0;
        let (end, tail) = drain_until_stages_exit(
            &mut wait,
            || 0,
            |_| true,
            || panic!("no pause when nothing is awaited"),
            || -> Result<u64, ()> {
                calls += 1;
                Ok(7)
            },
        );
        assert_eq!(end, WaitEnd::AllExited);
        assert_eq!(calls, 1);
        assert_eq!(tail, Ok(7));
    }
}
