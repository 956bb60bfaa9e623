//! `Gate::on_target` run as the process runs it: one step per 2 ms period, the thread asleep
//! in between, so every step starts with whatever the sleep left of the caches, TLB and
//! branch predictors (the criterion bench `gate.rs` runs the step back to back: warm).
//!
//! `cargo bench -p dynreg-safety --bench gate_cold [-- --steps N] [--only WHAT]` prints, per case and
//! mode, the step's wall time (CLOCK_MONOTONIC around the call, as the process stamps
//! `t_gate_recv_ns` / `t_gate_send_ns`) and its thread CPU time (CLOCK_THREAD_CPUTIME_ID
//! around the call, less the median of an empty pair of reads), p50 / p90 / p99:
//! - `warm`: back to back (what criterion measures);
//! - `evict`: back to back, but 8 MiB (4 × this machine's L2) written between steps, so
//!   the step's data come from L3 or memory; the code stays cached (in L3 at worst);
//! - `lines` / `pages`: 8192 cache lines written between steps, contiguous (128 pages) or
//!   one per 4 KiB page (8192 pages: the TLB is flushed of the step's pages too); both
//!   evict L1 and fit L2, so their difference is the cost of the step's TLB misses;
//! - `spin`: the 2 ms period spent polling the clock (the core never idles, the step's
//!   code and data are left alone but for whatever preempts the thread);
//! - `sleep`: a 2 ms sleep between steps (the process's period): on an idle core the
//!   thread wakes much as the process does (futex versus timer wake-up, the same
//!   scheduler path); with other processes running meanwhile it also loses caches to them;
//! - `sleep+evict`: both, the worst a busy machine does between two samples short of
//!   evicting the code.
//!
//! What it does not mimic: the process's own work around the step (the port's receive and
//! send, the heartbeat), which the demo's lag report counts in other hops.

mod cases;
#[path = "../tests/common/mod.rs"]
mod common;

use cases::{Wave, note_output, setup};
use common::Rig;
use dynreg_messages::{GateState, Reasons};
use dynreg_testkit::cpu::thread_cpu_ns;
use std::hint::black_box;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Warm,
    Evict,
    Lines,
    Pages,
    Spin,
    Sleep,
    SleepEvict,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Warm => "warm",
            Mode::Evict => "evict",
            Mode::Lines => "lines",
            Mode::Pages => "pages",
            Mode::Spin => "spin",
            Mode::Sleep => "sleep",
            Mode::SleepEvict => "sleep+evict",
        }
    }
    fn sleeps(self) -> bool {
        matches!(self, Mode::Sleep | Mode::SleepEvict)
    }
}

const PERIOD: Duration = Duration::from_millis(2);
const EVICT_BYTES: usize = 32 << 20;
/// Every cache line of this much of the buffer: `evict`.
const EVICT_CACHE_BYTES: usize = 8 << 20;
/// `pages` writes one line in each 4 KiB page of the whole buffer (8192 pages: more than
/// the L2 TLB holds, 512 KiB of lines, which L2 holds); `lines` writes as many lines
/// contiguously (128 pages). Their difference is what the TLB misses cost the step.
const PAGE: usize = 4096;

fn percentile(sorted: &[u64], p: f64) -> u64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// Median cost of an empty pair of thread-CPU reads (subtracted from each step's reading).
fn cpu_read_overhead() -> u64 {
    let mut v: Vec<u64> = (0..2000)
        .map(|_| {
            let a = thread_cpu_ns();
            let b = thread_cpu_ns();
            b - a
        })
        .collect();
    v.sort_unstable();
    v[v.len() / 2]
}

/// Runs `steps` steps of `case` in `mode`; returns (wall ns, cpu ns) per step.
fn run(
    rig: &mut Rig,
    wave: &mut Wave,
    mode: Mode,
    steps: usize,
    evict: &mut [u8],
) -> (Vec<u64>, Vec<u64>, Reasons) {
    let mut wall = Vec::with_capacity(steps);
    let mut cpu = Vec::with_capacity(steps);
    let mut seen = Reasons::empty();
    let mut next = Instant::now() + PERIOD;
    for _ in 0..steps {
        let (len, stride) = match mode {
            Mode::Evict | Mode::SleepEvict => (EVICT_CACHE_BYTES, 64),
            Mode::Pages => (EVICT_BYTES, PAGE),
            Mode::Lines => (EVICT_BYTES / PAGE * 64, 64),
            Mode::Warm | Mode::Spin | Mode::Sleep => (0, 64),
        };
        for i in (0..len).step_by(stride) {
            evict[i] = evict[i].wrapping_add(1);
        }
        black_box(&mut *evict);
        if mode.sleeps() {
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
            next += PERIOD;
        } else if mode == Mode::Spin {
            while Instant::now() < next {
                std::hint::spin_loop();
            }
            next += PERIOD;
        }
        let (t, now) = wave.next();
        note_output(rig, wave, now);
        let c0 = thread_cpu_ns();
        let t0 = Instant::now();
        let d = rig.gate.on_target(black_box(&t), now);
        let t1 = Instant::now();
        let c1 = thread_cpu_ns();
        black_box(&d);
        assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
        seen |= d.reasons();
        wall.push((t1 - t0).as_nanos() as u64);
        cpu.push(c1 - c0);
    }
    (wall, cpu, seen)
}

fn main() {
    // `--steps N`; `--only WHAT` runs only the lines of one case, one mode or one "case mode"
    // (e.g. for a profile of one line); cargo's own `--bench` is ignored.
    let mut steps = 1500;
    let mut only = String::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--steps" => steps = args.next().and_then(|n| n.parse().ok()).unwrap_or(steps),
            "--only" => only = args.next().unwrap_or_default(),
            _ => {}
        }
    }
    let overhead = cpu_read_overhead();
    let mut evict = vec![0u8; EVICT_BYTES];
    println!(
        "gate_cold: {steps} steps per line; ns p50 / p90 / p99; cpu less {overhead} ns per read pair"
    );
    // (name, jaw speed, jaw moving too): as the criterion bench's `tracking` and
    // `tracking_speed_limited`.
    let cases = [
        ("tracking", 5.0, true),
        ("tracking_speed_limited", 120.0, false),
    ];
    for (name, speed, jaw_too) in cases {
        for mode in [
            Mode::Warm,
            Mode::Evict,
            Mode::Lines,
            Mode::Pages,
            Mode::Spin,
            Mode::Sleep,
            Mode::SleepEvict,
        ] {
            let line = format!("{name} {}", mode.name());
            if !(only.is_empty() || only == name || only == mode.name() || only == line) {
                continue;
            }
            let (mut rig, mut wave) = setup(speed, jaw_too);
            // Settle (the limiter reaches its regime, every buffer is touched once).
            run(&mut rig, &mut wave, Mode::Warm, 200, &mut evict);
            let (mut wall, mut cpu, seen) = run(&mut rig, &mut wave, mode, steps, &mut evict);
            wall.sort_unstable();
            let mut cpu: Vec<u64> = cpu.drain(..).map(|c| c.saturating_sub(overhead)).collect();
            cpu.sort_unstable();
            let limited = seen.intersects(Reasons::SPEED_LIMIT | Reasons::ACCEL_LIMIT);
            println!(
                "{name:<24} {:<12} wall {:>6} / {:>6} / {:>6}   cpu {:>6} / {:>6} / {:>6}{}",
                mode.name(),
                percentile(&wall, 0.5),
                percentile(&wall, 0.9),
                percentile(&wall, 0.99),
                percentile(&cpu, 0.5),
                percentile(&cpu, 0.9),
                percentile(&cpu, 0.99),
                if limited { "   (limited)" } else { "" }
            );
        }
    }
}
