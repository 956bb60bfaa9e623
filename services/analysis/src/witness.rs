//! A witness of the host's punctuality beside a measurement: a thread that sleeps to
//! absolute deadlines and records how late it woke, on the same `CLOCK_MONOTONIC` the
//! recordings use. Run at a `SCHED_FIFO` priority above every stage, a late wake-up means the
//! machine itself (the hypervisor, the kernel) ran nothing of ours for that long: a stage's
//! late sample in the same span is the host's, not dynreg's. [`crate::host::measure`] is the
//! same sleeper on its own, summarised; this one keeps every wake-up, to be matched against
//! recorded timestamps.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use serde::Serialize;

use dynreg_runtime::clock::{now_ns, sleep_until_ns};

use crate::dist::{Dist, LagStats};

/// How the witness runs.
#[derive(Debug, Clone, Copy)]
pub struct WitnessOptions {
    /// Between its deadlines, ns.
    pub period_ns: u64,
    /// `SCHED_FIFO` at this priority for the witness thread (`None`: normal scheduling).
    pub fifo_priority: Option<i32>,
    /// Pinned to this CPU (`None`: wherever the scheduler puts it).
    pub cpu: Option<usize>,
    /// How long it is expected to run, ns: its record is reserved for that up front, so that
    /// growing it does not make the witness itself late.
    pub expected_ns: u64,
}

impl WitnessOptions {
    /// A 1 ms witness under normal scheduling, reserved for a minute.
    pub const NORMAL: WitnessOptions = WitnessOptions {
        period_ns: 1_000_000,
        fifo_priority: None,
        cpu: None,
        expected_ns: 60_000_000_000,
    };
}

/// One wake-up: its deadline and how late it came, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// When it was due.
    pub deadline_ns: u64,
    /// How long after that it ran.
    pub late_ns: u64,
}

impl Wake {
    /// When it ran.
    pub fn woke_ns(&self) -> u64 {
        self.deadline_ns + self.late_ns
    }
}

/// The running witness.
pub struct Witness {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<WitnessRecord>>,
}

/// What the witness saw.
#[derive(Debug, Clone, Default)]
pub struct WitnessRecord {
    /// It ran at `SCHED_FIFO` as asked (false: normal scheduling, asked or refused).
    pub fifo: bool,
    /// The CPU it was pinned to, as asked (`None`: not pinned, or pinning refused).
    pub cpu: Option<usize>,
    /// Every wake-up, in order.
    pub wakes: Vec<Wake>,
}

impl Witness {
    /// Starts the witness thread.
    pub fn start(options: WitnessOptions) -> Witness {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("host-witness".into())
            .spawn(move || run(options, &flag))
            .ok();
        Witness { stop, thread }
    }

    /// Stops it and returns its record (empty if its thread could not start).
    pub fn stop(mut self) -> WitnessRecord {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Witness {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(options: WitnessOptions, stop: &AtomicBool) -> WitnessRecord {
    let fifo = options.fifo_priority.is_some_and(|p| {
        let param = libc::sched_param {
            sched_priority: p.clamp(1, 99),
        };
        // SAFETY: plain syscall on the calling thread (0) with a valid sched_param.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
    });
    let cpu = options.cpu.filter(|&cpu| {
        // SAFETY: cpu_set_t is plain data written by CPU_ZERO/CPU_SET only within it, and
        // sched_setaffinity reads it for the calling thread (0).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        }
    });
    let period = options.period_ns.max(1);
    let mut wakes = Vec::with_capacity((options.expected_ns / period).min(1 << 24) as usize + 16);
    let mut deadline = now_ns() + period;
    while !stop.load(Ordering::Relaxed) {
        sleep_until_ns(deadline);
        let now = now_ns();
        wakes.push(Wake {
            deadline_ns: deadline,
            late_ns: now.saturating_sub(deadline),
        });
        deadline += period;
        if deadline <= now {
            // Keep the phase: the deadlines that passed while it did not run are in the
            // lateness of this one already.
            deadline += ((now - deadline) / period + 1) * period;
        }
    }
    WitnessRecord { fifo, cpu, wakes }
}

/// The witness over a window, for a report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HostStalls {
    /// The witness ran at `SCHED_FIFO` (its lateness is the host's alone).
    pub fifo: bool,
    /// Wake-ups in the window.
    pub wakeups: u64,
    /// How late they came, µs.
    pub late_us: LagStats,
    /// Wake-ups at least [`HOST_STALL_NS`] late: the host stalled.
    pub stalls: u64,
}

/// A wake-up this late (1 ms, half the pipeline's period) is a stall of the host: no quiet
/// run here has the witness that late (its p99.9 is tens of µs).
pub const HOST_STALL_NS: u64 = 1_000_000;

impl WitnessRecord {
    /// The wake-ups whose sleep overlapped `[from_ns, to_ns]`.
    fn overlapping(&self, from_ns: u64, to_ns: u64) -> impl Iterator<Item = &Wake> {
        self.wakes
            .iter()
            .filter(move |w| w.woke_ns() >= from_ns && w.deadline_ns <= to_ns)
    }

    /// The largest lateness of a wake-up due within `[from_ns, to_ns]`, or of the sleep that
    /// spanned into it (0: none).
    pub fn max_late_ns_within(&self, from_ns: u64, to_ns: u64) -> u64 {
        self.overlapping(from_ns, to_ns)
            .map(|w| w.late_ns)
            .max()
            .unwrap_or(0)
    }

    /// The host stalled (a wake-up at least `min_late_ns` late) during `[from_ns, to_ns]`.
    pub fn stalled_within(&self, from_ns: u64, to_ns: u64, min_late_ns: u64) -> bool {
        self.overlapping(from_ns, to_ns)
            .any(|w| w.late_ns >= min_late_ns)
    }

    /// The wake-ups due in `[from_ns, to_ns)`, summarised.
    pub fn stalls(&self, from_ns: u64, to_ns: u64) -> HostStalls {
        let mut late = Dist::new();
        let mut stalls = 0;
        for w in self
            .wakes
            .iter()
            .filter(|w| w.deadline_ns >= from_ns && w.deadline_ns < to_ns)
        {
            late.add(w.late_ns);
            stalls += u64::from(w.late_ns >= HOST_STALL_NS);
        }
        HostStalls {
            fifo: self.fifo,
            wakeups: late.count(),
            late_us: late.stats(),
            stalls,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(wakes: &[(u64, u64)]) -> WitnessRecord {
        WitnessRecord {
            fifo: true,
            cpu: None,
            wakes: wakes
                .iter()
                .map(|&(deadline_ns, late_ns)| Wake {
                    deadline_ns,
                    late_ns,
                })
                .collect(),
        }
    }

    #[test]
    fn a_stall_counts_for_every_span_its_sleep_overlaps() {
        // Due at 10 ms, woke at 14.5 ms: the host ran nothing of it in between.
        let r = record(&[
            (9_000_000, 20_000),
            (10_000_000, 4_500_000),
            (15_000_000, 30_000),
        ]);
        assert!(r.stalled_within(12_000_000, 13_000_000, HOST_STALL_NS));
        assert!(r.stalled_within(14_000_000, 16_000_000, HOST_STALL_NS));
        assert!(!r.stalled_within(14_600_000, 16_000_000, HOST_STALL_NS));
        assert!(!r.stalled_within(0, 9_500_000, HOST_STALL_NS));
        assert_eq!(r.max_late_ns_within(12_000_000, 12_000_001), 4_500_000);
        assert_eq!(r.max_late_ns_within(15_000_000, 16_000_000), 30_000);
    }

    #[test]
    fn the_summary_counts_the_wake_ups_due_in_the_window() {
        let r = record(&[
            (1_000_000, 10_000),
            (2_000_000, 1_200_000),
            (4_000_000, 5_000),
        ]);
        let s = r.stalls(1_000_000, 4_000_000);
        assert_eq!(s.wakeups, 2);
        assert_eq!(s.stalls, 1);
        assert!(s.fifo);
    }

    #[test]
    fn a_running_witness_wakes_once_per_period_in_order() {
        let w = Witness::start(WitnessOptions {
            period_ns: 1_000_000,
            fifo_priority: None,
            cpu: Some(0),
            expected_ns: 100_000_000,
        });
        let start = now_ns();
        while now_ns() < start + 30_000_000 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let r = w.stop();
        assert!(!r.fifo);
        assert_eq!(r.cpu, Some(0), "CPU 0 is always there to pin to");
        assert!(r.wakes.len() >= 5, "{} wake-ups in 30 ms", r.wakes.len());
        // Deadlines strictly increase by whole periods: a late one never repeats.
        for pair in r.wakes.windows(2) {
            let d = pair[1].deadline_ns - pair[0].deadline_ns;
            assert!(d >= 1_000_000 && d % 1_000_000 == 0, "step {d}");
            // And the next is not due before the last woke (no catch-up burst).
            assert!(pair[1].deadline_ns > pair[0].woke_ns());
        }
    }
}
