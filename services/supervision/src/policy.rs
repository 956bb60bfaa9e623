//! The restart policy: what the supervisor does when a stage exits or hangs. Pure: every
//! call takes `now` (monotonic ns), so it is tested with a mock clock.
//!
//! - A stage that exits is restarted after a backoff: `backoff_min_ms`, doubling per
//!   restart up to `backoff_max_ms`; a run of [`HEALTHY_AFTER`] or more resets it.
//! - Exit 2 (configuration or command line refused), 6 (end of input, a finished
//!   replay) and 7 (the recording's storage failed: disk full, folder unwritable) are not
//!   restarted: a restart cannot cure them. The stage is parked until its
//!   arguments change (the acquisition's `acquisition.args`).
//! - Exit 3 (shared memory refused) is restarted, but `ipc_failures_to_stop` of them in a row
//!   (each run shorter than [`HEALTHY_AFTER`]) stop the whole set: the usual cause is
//!   another process holding the one publisher slot of a trusted topic (`command`,
//!   `target`, `feedback`), and a set whose gate or output cannot open its ports must not
//!   keep running around an impostor. Stopping makes the output hold and exit.
//! - A running stage whose heartbeat has not been heard for `heartbeat_timeout_ms` (or,
//!   before its first heartbeat, for `start_timeout_ms`) is hung: the supervisor kills it
//!   (SIGKILL) and it is restarted like a crashed one. The time the supervisor itself was
//!   not running (a host stall) is excused: a stall that froze every process proves
//!   nothing about one of them.

use core::time::Duration;

use dynreg_bb::Backoff;

use dynreg_config::supervisor::SupervisorConfig;
use dynreg_runtime::ExitReason;

/// A run at least this long counts as healthy: the backoff and the count of shared-memory
/// failures in a row start over.
pub const HEALTHY_AFTER: Duration = Duration::from_secs(10);

/// The supervisor's rules, from `[supervisor]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// The first restart's delay.
    pub backoff_min: Duration,
    /// The longest restart delay.
    pub backoff_max: Duration,
    /// A running stage silent this long is hung.
    pub heartbeat_timeout: Duration,
    /// A started stage must send its first heartbeat within this.
    pub start_timeout: Duration,
    /// Exits with code 3 in a row that stop the set.
    pub ipc_failures_to_stop: u32,
}

impl RestartPolicy {
    /// The policy `[supervisor]` describes.
    pub fn from_config(c: &SupervisorConfig) -> Self {
        let ms = |v: u32| Duration::from_millis(u64::from(v));
        Self {
            backoff_min: ms(c.backoff_min_ms),
            backoff_max: ms(c.backoff_max_ms),
            heartbeat_timeout: ms(c.heartbeat_timeout_ms),
            start_timeout: ms(c.start_timeout_ms),
            ipc_failures_to_stop: c.ipc_failures_to_stop,
        }
    }
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self::from_config(&SupervisorConfig::default())
    }
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// It exited with this code.
    Code(i32),
    /// A signal ended it.
    Signal(i32),
}

impl Exit {
    /// From a child's wait status.
    pub fn from_status(status: std::process::ExitStatus) -> Exit {
        use std::os::unix::process::ExitStatusExt;
        match (status.code(), status.signal()) {
            (Some(code), _) => Exit::Code(code),
            (None, Some(signal)) => Exit::Signal(signal),
            (None, None) => Exit::Signal(0),
        }
    }

    /// dynreg's reason for the code, if it is one of dynreg's.
    pub fn reason(self) -> Option<ExitReason> {
        match self {
            Exit::Code(code) => ExitReason::from_code(code),
            Exit::Signal(_) => None,
        }
    }
}

impl core::fmt::Display for Exit {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Exit::Code(code) => write!(
                f,
                "exited with code {code} ({})",
                dynreg_runtime::exit_meaning(*code)
            ),
            Exit::Signal(libc::SIGKILL) => write!(f, "killed (SIGKILL)"),
            Exit::Signal(signal) => write!(f, "ended by signal {signal}"),
        }
    }
}

/// What to do after a stage exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterExit {
    /// Start it again after this long.
    Restart {
        /// The delay.
        after: Duration,
    },
    /// Leave it down until its arguments change: a restart cannot cure `reason`.
    Park {
        /// Why.
        reason: ExitReason,
    },
    /// Stop the whole set: the stage failed to open its shared memory this many times in
    /// a row.
    StopTheSet {
        /// Exits with code 3 in a row.
        ipc_failures: u32,
    },
}

/// A running stage's liveness, from its heartbeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watch {
    /// Alive as far as can be told.
    Fine,
    /// Silent for longer than allowed: kill it.
    Hung {
        /// How long it has been silent (the supervisor's own stalls excused).
        silent: Duration,
        /// Whether any heartbeat was heard since it started.
        heard: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Not started yet, or re-armed: start now.
    Down,
    /// Running as `pid` since `since_ns`; silence counts from `quiet_from_ns`.
    Running {
        pid: u32,
        since_ns: u64,
        quiet_from_ns: u64,
        heard: bool,
    },
    /// Waiting to be restarted at `at_ns`.
    Waiting { at_ns: u64 },
    /// Down until re-armed.
    Parked,
}

/// One stage's life under the policy.
#[derive(Debug, Clone)]
pub struct StageLife {
    policy: RestartPolicy,
    heartbeats: bool,
    backoff: Backoff,
    ipc_failures: u32,
    state: State,
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl StageLife {
    /// A stage not started yet; `heartbeats` = false for a process without a heartbeat
    /// (the simulated controller: never hung, only dead or alive).
    pub fn new(policy: RestartPolicy, heartbeats: bool) -> Self {
        Self {
            policy,
            heartbeats,
            backoff: Backoff::new(policy.backoff_min, policy.backoff_max),
            ipc_failures: 0,
            state: State::Down,
        }
    }

    /// The stage was started as `pid`.
    pub fn started(&mut self, pid: u32, now_ns: u64) {
        self.state = State::Running {
            pid,
            since_ns: now_ns,
            quiet_from_ns: now_ns,
            heard: false,
        };
    }

    /// The stage could not be started (the executable failed to spawn): try again after
    /// the backoff, which is returned.
    pub fn spawn_failed(&mut self, now_ns: u64) -> Duration {
        self.wait_backoff(now_ns)
    }

    /// A heartbeat of `pid` was heard (at `now_ns`, the supervisor's clock: a stage's own
    /// stamp is not trusted). Another pid's (a previous process of the stage) is ignored.
    pub fn heartbeat(&mut self, pid: u32, now_ns: u64) {
        if let State::Running {
            pid: running,
            quiet_from_ns,
            heard,
            ..
        } = &mut self.state
            && *running == pid
        {
            *quiet_from_ns = (*quiet_from_ns).max(now_ns);
            *heard = true;
        }
    }

    /// The supervisor was not running for `gap` (it woke that much later than it meant
    /// to): that time does not count as the stage's silence.
    pub fn excuse(&mut self, gap: Duration) {
        if let State::Running { quiet_from_ns, .. } = &mut self.state {
            *quiet_from_ns = quiet_from_ns.saturating_add(ns(gap));
        }
    }

    /// Whether the running stage is hung at `now_ns`.
    pub fn watch(&self, now_ns: u64) -> Watch {
        let State::Running {
            quiet_from_ns,
            heard,
            ..
        } = self.state
        else {
            return Watch::Fine;
        };
        if !self.heartbeats {
            return Watch::Fine;
        }
        let limit = if heard {
            self.policy.heartbeat_timeout
        } else {
            self.policy.start_timeout
        };
        let silent = Duration::from_nanos(now_ns.saturating_sub(quiet_from_ns));
        if silent > limit {
            Watch::Hung { silent, heard }
        } else {
            Watch::Fine
        }
    }

    /// The stage's process ended at `now_ns` as `exit`: what to do.
    pub fn exited(&mut self, exit: Exit, now_ns: u64) -> AfterExit {
        if let State::Running { since_ns, .. } = self.state
            && now_ns.saturating_sub(since_ns) >= ns(HEALTHY_AFTER)
        {
            self.backoff.reset();
            self.ipc_failures = 0;
        }
        match exit.reason() {
            Some(reason @ (ExitReason::Config | ExitReason::EndOfInput | ExitReason::Storage)) => {
                self.state = State::Parked;
                AfterExit::Park { reason }
            }
            Some(ExitReason::Ipc) => {
                self.ipc_failures += 1;
                if self.ipc_failures >= self.policy.ipc_failures_to_stop {
                    self.state = State::Parked;
                    AfterExit::StopTheSet {
                        ipc_failures: self.ipc_failures,
                    }
                } else {
                    AfterExit::Restart {
                        after: self.wait_backoff(now_ns),
                    }
                }
            }
            _ => {
                self.ipc_failures = 0;
                AfterExit::Restart {
                    after: self.wait_backoff(now_ns),
                }
            }
        }
    }

    fn wait_backoff(&mut self, now_ns: u64) -> Duration {
        let after = self.backoff.next_delay();
        self.state = State::Waiting {
            at_ns: now_ns.saturating_add(ns(after)),
        };
        after
    }

    /// True when the stage should be started now: never started, re-armed, or its
    /// restart is due.
    pub fn start_due(&self, now_ns: u64) -> bool {
        match self.state {
            State::Down => true,
            State::Waiting { at_ns } => now_ns >= at_ns,
            State::Running { .. } | State::Parked => false,
        }
    }

    /// When the stage is next due to start (`Some(0)`: now), or `None` while it runs or is
    /// parked: the supervisor sleeps no longer than that.
    pub fn next_start_ns(&self) -> Option<u64> {
        match self.state {
            State::Down => Some(0),
            State::Waiting { at_ns } => Some(at_ns),
            State::Running { .. } | State::Parked => None,
        }
    }

    /// The stage's arguments changed (a swapped acquisition): it starts at once, with the
    /// backoff and the failure count started over, whether it was parked, waiting or
    /// running (the caller has stopped the running process).
    pub fn rearm(&mut self) {
        self.backoff.reset();
        self.ipc_failures = 0;
        self.state = State::Down;
    }

    /// The pid of the running process.
    pub fn pid(&self) -> Option<u32> {
        match self.state {
            State::Running { pid, .. } => Some(pid),
            _ => None,
        }
    }

    /// True while parked.
    pub fn is_parked(&self) -> bool {
        self.state == State::Parked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn life() -> StageLife {
        StageLife::new(RestartPolicy::default(), true)
    }

    #[test]
    fn crashes_are_restarted_after_a_backoff_doubling_to_five_seconds() {
        let mut s = life();
        let mut now = 1_000 * MS;
        assert!(s.start_due(now));
        let mut delays = Vec::new();
        for _ in 0..8 {
            s.started(42, now);
            assert!(!s.start_due(now));
            now += 100 * MS;
            let AfterExit::Restart { after } = s.exited(Exit::Signal(libc::SIGSEGV), now) else {
                panic!("not restarted");
            };
            delays.push(after.as_millis());
            assert!(!s.start_due(now + ns(after) - 1));
            now += ns(after);
            assert!(s.start_due(now));
        }
        assert_eq!(delays, [200, 400, 800, 1600, 3200, 5000, 5000, 5000]);
    }

    #[test]
    fn the_next_start_is_the_backoffs_end_and_none_while_running_or_parked() {
        let mut s = life();
        assert_eq!(s.next_start_ns(), Some(0));
        s.started(7, 50 * MS);
        assert_eq!(s.next_start_ns(), None);
        let AfterExit::Restart { after } = s.exited(Exit::Signal(libc::SIGKILL), 60 * MS) else {
            panic!("not restarted");
        };
        assert_eq!(s.next_start_ns(), Some(60 * MS + ns(after)));
        s.started(8, 60 * MS + ns(after));
        s.exited(Exit::Code(2), 70 * MS + ns(after));
        assert!(s.is_parked());
        assert_eq!(s.next_start_ns(), None);
    }

    #[test]
    fn a_long_healthy_run_starts_the_backoff_over() {
        let mut s = life();
        s.started(1, 0);
        assert_eq!(
            s.exited(Exit::Code(10), MS),
            AfterExit::Restart { after: ms(200) }
        );
        s.started(2, 300 * MS);
        assert_eq!(
            s.exited(Exit::Code(10), 400 * MS),
            AfterExit::Restart { after: ms(400) }
        );
        s.started(3, 1_000 * MS);
        let after_ten_seconds = 1_000 * MS + ns(HEALTHY_AFTER);
        assert_eq!(
            s.exited(Exit::Code(0), after_ten_seconds),
            AfterExit::Restart { after: ms(200) }
        );
    }

    #[test]
    fn refused_config_end_of_input_and_failed_storage_park_the_stage() {
        for (code, reason) in [
            (2, ExitReason::Config),
            (6, ExitReason::EndOfInput),
            (7, ExitReason::Storage),
        ] {
            let mut s = life();
            s.started(7, 0);
            assert_eq!(s.exited(Exit::Code(code), MS), AfterExit::Park { reason });
            assert!(s.is_parked());
            assert!(!s.start_due(u64::MAX));
            s.rearm();
            assert!(s.start_due(MS));
        }
        // A running stage whose arguments change is stopped by the caller and started anew.
        let mut s = life();
        s.started(7, 0);
        s.exited(Exit::Code(10), MS);
        s.started(8, 300 * MS);
        s.rearm();
        assert!(s.start_due(300 * MS));
        assert_eq!(s.pid(), None);
        s.started(9, 301 * MS);
        assert_eq!(
            s.exited(Exit::Code(10), 302 * MS),
            AfterExit::Restart { after: ms(200) },
            "the backoff starts over"
        );
    }

    #[test]
    fn shared_memory_refused_three_times_in_a_row_stops_the_set() {
        let mut s = life();
        let mut now = 0;
        for expected in [200, 400] {
            s.started(9, now);
            now += 50 * MS;
            assert_eq!(
                s.exited(Exit::Code(3), now),
                AfterExit::Restart {
                    after: ms(expected)
                }
            );
            now += expected * MS;
        }
        s.started(9, now);
        assert_eq!(
            s.exited(Exit::Code(3), now + MS),
            AfterExit::StopTheSet { ipc_failures: 3 }
        );
        assert!(!s.start_due(u64::MAX));
    }

    #[test]
    fn another_exit_or_a_healthy_run_between_shared_memory_failures_starts_the_count_over() {
        let mut s = life();
        s.started(1, 0);
        s.exited(Exit::Code(3), MS);
        s.started(2, 300 * MS);
        s.exited(Exit::Code(3), 301 * MS);
        s.started(3, 800 * MS);
        s.exited(Exit::Code(10), 801 * MS);
        s.started(4, 2_000 * MS);
        assert!(matches!(
            s.exited(Exit::Code(3), 2_001 * MS),
            AfterExit::Restart { .. }
        ));
        s.started(5, 4_000 * MS);
        // The second in a row, but after a healthy run: the count starts at one.
        assert!(matches!(
            s.exited(Exit::Code(3), 4_000 * MS + ns(HEALTHY_AFTER)),
            AfterExit::Restart { .. }
        ));
        s.started(6, 20_000 * MS);
        assert!(matches!(
            s.exited(Exit::Code(3), 20_001 * MS),
            AfterExit::Restart { .. }
        ));
        s.started(7, 30_000 * MS);
        assert_eq!(
            s.exited(Exit::Code(3), 30_001 * MS),
            AfterExit::StopTheSet { ipc_failures: 3 }
        );
    }

    #[test]
    fn a_stage_silent_past_the_heartbeat_timeout_is_hung_and_a_300_ms_stop_is_not() {
        let mut s = life();
        s.started(5, 0);
        // Heartbeats every 100 ms, then a 300 ms SIGSTOP: 400 ms between two heartbeats.
        for t in (100..=1_000).step_by(100) {
            s.heartbeat(5, t * MS);
            assert_eq!(s.watch(t * MS + 50 * MS), Watch::Fine);
        }
        assert_eq!(s.watch(1_400 * MS), Watch::Fine);
        s.heartbeat(5, 1_400 * MS);
        // Then nothing: hung once more than 1000 ms passed.
        assert_eq!(s.watch(2_400 * MS), Watch::Fine);
        assert_eq!(
            s.watch(2_401 * MS),
            Watch::Hung {
                silent: ms(1_001),
                heard: true
            }
        );
    }

    #[test]
    fn heartbeats_of_another_process_of_the_stage_do_not_count() {
        let mut s = life();
        s.started(5, 0);
        s.heartbeat(5, 100 * MS);
        // The process that was killed before this one still had heartbeats in flight.
        s.heartbeat(4, 1_000 * MS);
        assert!(matches!(s.watch(1_101 * MS + 1), Watch::Hung { .. }));
    }

    #[test]
    fn before_its_first_heartbeat_a_stage_has_the_start_timeout() {
        let mut s = life();
        s.started(5, 0);
        assert_eq!(s.watch(5_000 * MS), Watch::Fine);
        assert_eq!(
            s.watch(10_001 * MS),
            Watch::Hung {
                silent: ms(10_001),
                heard: false
            }
        );
    }

    #[test]
    fn the_supervisors_own_stall_is_not_the_stages_silence() {
        let mut s = life();
        s.started(5, 0);
        s.heartbeat(5, 100 * MS);
        // The supervisor was not run for 1.5 s (the host froze every process).
        s.excuse(ms(1_500));
        assert_eq!(s.watch(1_700 * MS), Watch::Fine);
        assert!(matches!(s.watch(2_601 * MS + 1), Watch::Hung { .. }));
    }

    #[test]
    fn a_process_without_heartbeat_is_never_hung_and_a_hung_kill_restarts() {
        let mut sim = StageLife::new(RestartPolicy::default(), false);
        sim.started(3, 0);
        assert_eq!(sim.watch(u64::MAX), Watch::Fine);
        let mut s = life();
        s.started(8, 0);
        assert!(matches!(s.watch(20_000 * MS), Watch::Hung { .. }));
        assert_eq!(
            s.exited(Exit::Signal(libc::SIGKILL), 20_000 * MS),
            AfterExit::Restart { after: ms(200) }
        );
        assert_eq!(s.pid(), None);
    }

    #[test]
    fn exits_say_what_they_mean() {
        assert_eq!(
            Exit::Code(3).to_string(),
            "exited with code 3 (shared memory (iceoryx2) failure)"
        );
        assert_eq!(Exit::Code(1).to_string(), "exited with code 1 (crashed)");
        assert_eq!(Exit::Signal(libc::SIGKILL).to_string(), "killed (SIGKILL)");
        assert_eq!(Exit::Code(6).reason(), Some(ExitReason::EndOfInput));
        assert_eq!(Exit::Signal(15).reason(), None);
    }
}
