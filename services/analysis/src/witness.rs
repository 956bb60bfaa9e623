//! A witness of the host's punctuality beside a measurement: a thread on each CPU this
//! process may use, pinned there, that sleeps to absolute deadlines and records how late it
//! woke, on the same `CLOCK_MONOTONIC` the recordings use. Run at a `SCHED_FIFO` priority
//! above every stage, a late wake-up means the machine itself (the hypervisor, the kernel)
//! ran nothing of ours on that CPU for that long: a stage's late sample in the same span is
//! the host's, not dynreg's.
//!
//! One witness per CPU, because a hypervisor stalls its virtual CPUs one at a time: on this
//! development VM the host throttles one virtual CPU, or both, for about 4.5 ms at 100 ms
//! boundaries when the guest keeps both busy (docs/realtime.md, "whose miss"). A stage woken
//! onto the stalled CPU waits, at any priority, while a single witness on the other CPU
//! wakes on time. [`crate::host::measure`] is the same sleeper on its own, summarised; this
//! one keeps every wake-up, to be matched against recorded timestamps.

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
    /// Pinned to this CPU (`None`: wherever the scheduler puts it). [`HostWitness`] pins
    /// one to each CPU, whatever this says.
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
            .name(match options.cpu {
                Some(cpu) => format!("host-witness-{cpu}"),
                None => "host-witness".into(),
            })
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
    let cpu = options
        .cpu
        .filter(|&cpu| dynreg_bb::cpus::pin(&[cpu]).is_ok());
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

/// The witnesses over a window, for a report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HostStalls {
    /// Every witness ran at `SCHED_FIFO` (its lateness is the host's alone).
    pub fifo: bool,
    /// The CPUs watched, one witness each (pinned; a witness whose pinning was refused
    /// watches wherever it ran).
    pub cpus: Vec<Option<usize>>,
    /// Wake-ups in the window, all witnesses.
    pub wakeups: u64,
    /// How late they came, µs.
    pub late_us: LagStats,
    /// Wake-ups at least [`HOST_STALL_NS`] late, all witnesses: a CPU stalled.
    pub stalls: u64,
    /// The share of the window (0..=1) in which at least one CPU was stalled: how likely a
    /// miss of dynreg's own would be counted as the host's by chance.
    pub stalled_share: f64,
}

/// A wake-up this late (0.5 ms) is a stall of the host: no quiet run here has the witness
/// that late (its p99.9 is tens of µs). Why not more: a witness sleeping 1 ms at a time sees
/// a stall of length D as a wake-up only D − 1 ms late when the stall begins just after it
/// woke, and the shortest stall that pushes a sample past the 2 ms period is about 1.8 ms
/// (its lag is 0.1-0.25 ms otherwise). At 1 ms, traced stalls of 1.87 ms that made lags
/// above the period went unseen.
pub const HOST_STALL_NS: u64 = 500_000;

impl WitnessRecord {
    /// The wake-ups whose sleep overlapped `[from_ns, to_ns]`.
    fn overlapping(&self, from_ns: u64, to_ns: u64) -> impl Iterator<Item = &Wake> {
        self.wakes
            .iter()
            .filter(move |w| w.woke_ns() >= from_ns && w.deadline_ns <= to_ns)
    }

    /// The wake-ups due in `[from_ns, to_ns)`.
    fn due_within(&self, from_ns: u64, to_ns: u64) -> impl Iterator<Item = &Wake> {
        self.wakes
            .iter()
            .filter(move |w| w.deadline_ns >= from_ns && w.deadline_ns < to_ns)
    }
}

/// One witness per CPU this process may run on, each pinned to its CPU.
pub struct HostWitness {
    witnesses: Vec<Witness>,
}

impl HostWitness {
    /// Starts a witness on every CPU the calling thread may run on (`options.cpu` is
    /// ignored); on one unpinned witness when the CPUs cannot be read.
    pub fn start(options: WitnessOptions) -> HostWitness {
        let cpus = dynreg_bb::cpus::allowed().unwrap_or_default();
        let witnesses = if cpus.is_empty() {
            vec![Witness::start(WitnessOptions {
                cpu: None,
                ..options
            })]
        } else {
            cpus.into_iter()
                .map(|cpu| {
                    Witness::start(WitnessOptions {
                        cpu: Some(cpu),
                        ..options
                    })
                })
                .collect()
        };
        HostWitness { witnesses }
    }

    /// Stops every witness and returns what they saw.
    pub fn stop(self) -> HostRecord {
        HostRecord {
            cpus: self.witnesses.into_iter().map(Witness::stop).collect(),
        }
    }
}

/// What the witnesses of every CPU saw.
#[derive(Debug, Clone, Default)]
pub struct HostRecord {
    /// One record per witness (per CPU).
    pub cpus: Vec<WitnessRecord>,
}

impl HostRecord {
    /// The largest lateness of a wake-up due within `[from_ns, to_ns]`, or of a sleep that
    /// spanned into it, on any CPU (0: none).
    pub fn max_late_ns_within(&self, from_ns: u64, to_ns: u64) -> u64 {
        self.cpus
            .iter()
            .flat_map(|r| r.overlapping(from_ns, to_ns))
            .map(|w| w.late_ns)
            .max()
            .unwrap_or(0)
    }

    /// Some CPU stalled (a wake-up at least `min_late_ns` late) during `[from_ns, to_ns]`.
    pub fn stalled_within(&self, from_ns: u64, to_ns: u64, min_late_ns: u64) -> bool {
        self.cpus
            .iter()
            .flat_map(|r| r.overlapping(from_ns, to_ns))
            .any(|w| w.late_ns >= min_late_ns)
    }

    /// The wake-ups due in `[from_ns, to_ns)`, summarised over every CPU.
    pub fn stalls(&self, from_ns: u64, to_ns: u64) -> HostStalls {
        let mut late = Dist::new();
        let mut stalls = 0;
        let mut spans = Vec::new();
        for w in self.cpus.iter().flat_map(|r| r.due_within(from_ns, to_ns)) {
            late.add(w.late_ns);
            if w.late_ns >= HOST_STALL_NS {
                stalls += 1;
                spans.push((w.deadline_ns, w.woke_ns().min(to_ns)));
            }
        }
        HostStalls {
            fifo: !self.cpus.is_empty() && self.cpus.iter().all(|r| r.fifo),
            cpus: self.cpus.iter().map(|r| r.cpu).collect(),
            wakeups: late.count(),
            late_us: late.stats(),
            stalls,
            stalled_share: covered_ns(spans) as f64 / to_ns.saturating_sub(from_ns).max(1) as f64,
        }
    }
}

/// The length of the union of `[start, end)` spans.
fn covered_ns(mut spans: Vec<(u64, u64)>) -> u64 {
    spans.sort_unstable();
    let mut total = 0;
    let mut reach = 0;
    for (start, end) in spans {
        let start = start.max(reach);
        if end > start {
            total += end - start;
            reach = end;
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cpu(cpu: usize, wakes: &[(u64, u64)]) -> WitnessRecord {
        WitnessRecord {
            fifo: true,
            cpu: Some(cpu),
            wakes: wakes
                .iter()
                .map(|&(deadline_ns, late_ns)| Wake {
                    deadline_ns,
                    late_ns,
                })
                .collect(),
        }
    }

    fn record(wakes: &[(u64, u64)]) -> HostRecord {
        HostRecord {
            cpus: vec![cpu(0, wakes)],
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
    fn a_stall_just_long_enough_to_make_a_sample_late_is_seen() {
        // Woke at 9.0 ms, then CPU 0 ran nothing from 9.0 to 10.87 ms (traced 2026-12-24):
        // the wake-up due at 10 ms came 0.87 ms late, a sample in that span 2.1 ms.
        let r = record(&[(9_000_000, 0), (10_000_000, 870_000), (11_000_000, 20_000)]);
        assert!(r.stalled_within(9_100_000, 11_200_000, HOST_STALL_NS));
        // Ordinary jitter is not a stall.
        let r = record(&[(9_000_000, 0), (10_000_000, 60_000), (11_000_000, 20_000)]);
        assert!(!r.stalled_within(9_100_000, 11_200_000, HOST_STALL_NS));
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
    fn a_stall_of_one_cpu_is_the_hosts_though_the_other_woke_on_time() {
        // CPU 1 was stalled from 100 ms to 104.5 ms (a hypervisor throttling one virtual
        // CPU); CPU 0 woke on time throughout.
        let on_time: Vec<(u64, u64)> = (1..200).map(|k| (k * 1_000_000, 20_000)).collect();
        let stalled: Vec<(u64, u64)> = (1..200)
            .filter(|k| !(101..=104).contains(k))
            .map(|k| (k * 1_000_000, if k == 100 { 4_500_000 } else { 20_000 }))
            .collect();
        let r = HostRecord {
            cpus: vec![cpu(0, &on_time), cpu(1, &stalled)],
        };
        assert!(r.stalled_within(102_000_000, 103_000_000, HOST_STALL_NS));
        assert!(!r.stalled_within(106_000_000, 107_000_000, HOST_STALL_NS));
        assert_eq!(r.max_late_ns_within(102_000_000, 102_000_001), 4_500_000);
        let s = r.stalls(0, 200_000_000);
        assert_eq!(s.stalls, 1);
        assert_eq!(s.cpus, vec![Some(0), Some(1)]);
        assert!(
            (s.stalled_share - 4.5 / 200.0).abs() < 1e-9,
            "{}",
            s.stalled_share
        );
    }

    #[test]
    fn stalls_of_both_cpus_at_once_are_covered_once() {
        let r = HostRecord {
            cpus: vec![
                cpu(0, &[(10_000_000, 4_000_000)]),
                cpu(1, &[(11_000_000, 4_000_000), (30_000_000, 2_000_000)]),
            ],
        };
        // 10..15 ms and 30..32 ms: 7 ms of 100.
        let s = r.stalls(0, 100_000_000);
        assert_eq!(s.stalls, 3);
        assert!((s.stalled_share - 0.07).abs() < 1e-9, "{}", s.stalled_share);
        // A stall running past the window counts only inside it.
        assert!((r.stalls(0, 12_000_000).stalled_share - 2.0 / 12.0).abs() < 1e-9);
    }

    #[test]
    fn the_host_witness_watches_every_cpu_pinned_to_each() {
        let allowed = dynreg_bb::cpus::allowed().unwrap();
        let w = HostWitness::start(WitnessOptions {
            expected_ns: 100_000_000,
            ..WitnessOptions::NORMAL
        });
        let start = now_ns();
        while now_ns() < start + 20_000_000 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let r = w.stop();
        let watched: Vec<Option<usize>> = r.cpus.iter().map(|c| c.cpu).collect();
        assert_eq!(
            watched,
            allowed.iter().map(|&c| Some(c)).collect::<Vec<_>>()
        );
        assert!(r.cpus.iter().all(|c| !c.wakes.is_empty()));
        // The test thread's own affinity is untouched.
        assert_eq!(dynreg_bb::cpus::allowed().unwrap(), allowed);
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
