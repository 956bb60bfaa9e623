//! `Gate::on_target`: it runs once per sample in the 2 ms loop (target: well under 5 µs).
//!
//! Every case is measured twice: `on_target/…` by wall clock (criterion's default) and
//! `on_target_cpu/…` by this thread's CPU time, which does not count the time the thread
//! waits for a core: on a shared, loaded machine that is the figure that says what one
//! decision costs.

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use criterion::measurement::Measurement;
use criterion::{BenchmarkGroup, Criterion, criterion_group, criterion_main};
use dynreg_messages::{ControlOp, Feedback, GateState, OutputStatus, Reasons, Target};
use dynreg_safety::gate::{Decision, GateConfig};
use dynreg_testkit::cpu::ThreadCpuTime;
use std::hint::black_box;

/// A target stream that moves without allocating: a triangle wave of `amplitude_mm` at
/// `speed_mm_s` along x, applied to the flange target only (`jaw_too = false`: the jaw stays
/// put, so the gate limits instead of holding) or to both.
struct Wave {
    base: Target,
    k: u64,
    now: u64,
    speed_mm_s: f64,
    amplitude_mm: f64,
    jaw_too: bool,
}

impl Wave {
    fn next(&mut self) -> (Target, u64) {
        self.k += 1;
        self.now += PERIOD;
        let period_mm = 4.0 * self.amplitude_mm;
        // Starts at 0 (s = A), so the first target continues the registered one.
        let s = (self.k as f64 * self.speed_mm_s * 2e-3 + self.amplitude_mm) % period_mm;
        let x = if s < 2.0 * self.amplitude_mm {
            s - self.amplitude_mm
        } else {
            3.0 * self.amplitude_mm - s
        };
        let mut t = self.base;
        t.header.seq = self.base.header.seq + self.k;
        t.header.timeline.t_sample_ns = self.now - 100_000;
        t.T_D0_D6[3] += x;
        if self.jaw_too {
            t.T_D0_implant[3] += x;
            t.q_digitizer_rad[0] += x / 200.0;
        }
        (t, self.now)
    }
}

fn setup(speed_mm_s: f64, jaw_too: bool) -> (Rig, Wave) {
    setup_with(&config(), speed_mm_s, jaw_too)
}

fn setup_with(config: &GateConfig, speed_mm_s: f64, jaw_too: bool) -> (Rig, Wave) {
    let mut rig = Rig::tracking(config);
    if !jaw_too {
        // The flange alone moving against a still jaw changes the tool-in-implant relation:
        // a move along the plan, fed here well above the wave's speed (else `plan-jump`
        // would hold before the limiter is reached).
        rig.gate.set_plan_feed(1000.0, 360.0);
    }
    rig.samples(60);
    rig.mirror = false;
    // The output's feedback, repeated unchanged: it keeps the output present (not
    // `output-lost`) without costing a feedback judgement inside the measured call.
    rig.gate.on_feedback(&present(rig.now), rig.now);
    let base = rig.stream.next(rig.now);
    let wave = Wave {
        base,
        k: 0,
        now: rig.now,
        speed_mm_s,
        amplitude_mm: 2.0,
        jaw_too,
    };
    (rig, wave)
}

/// Feedback that says only "the output is there" (no pose to judge).
fn present(now: u64) -> Feedback {
    Feedback {
        status: OutputStatus::Ok.code(),
        t_feedback_ns: now,
        ..Feedback::default()
    }
}

/// The gate's call per sample: the target, and the output's presence noted first (every
/// fifth sample, 10 ms: the output answers every command).
fn step(rig: &mut Rig, wave: &mut Wave) -> Decision {
    let (t, now) = wave.next();
    if wave.k.is_multiple_of(5) {
        rig.gate.on_feedback(&present(now), now);
    }
    rig.gate.on_target(black_box(&t), now)
}

fn bench(c: &mut Criterion) {
    cases(&mut c.benchmark_group("on_target"));
}

fn bench_cpu(c: &mut Criterion<ThreadCpuTime>) {
    cases(&mut c.benchmark_group("on_target_cpu"));
}

fn cases<M: Measurement>(group: &mut BenchmarkGroup<'_, M>) {
    // Following the jaw at 5 mm/s: one IK + conditioning per sample.
    let (mut rig, mut wave) = setup(5.0, true);
    for _ in 0..100 {
        let d = step(&mut rig, &mut wave);
        assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
    }
    group.bench_function("tracking", |b| {
        b.iter(|| black_box(step(&mut rig, &mut wave)))
    });

    // The same with the shipped cell's thresholds (config/dynreg.toml: a longer, quieter jaw
    // speed window).
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    let cell = dynreg_config::CellConfig::load(&path).expect("the shipped config loads");
    let (mut rig, mut wave) = setup_with(&cell.gate, 5.0, true);
    for _ in 0..100 {
        let d = step(&mut rig, &mut wave);
        assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
    }
    group.bench_function("tracking_cell_config", |b| {
        b.iter(|| black_box(step(&mut rig, &mut wave)))
    });

    // A target faster than the speed limit (the jaw still): the limiter cuts every step and
    // the limited pose is checked too (two IK + conditioning per sample).
    let (mut rig, mut wave) = setup(120.0, false);
    let mut limited = 0;
    for _ in 0..200 {
        let d = step(&mut rig, &mut wave);
        assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
        limited += usize::from(
            d.reasons()
                .intersects(Reasons::SPEED_LIMIT | Reasons::ACCEL_LIMIT),
        );
    }
    assert!(limited > 120, "the limiter must be acting ({limited}/200)");
    group.bench_function("tracking_speed_limited", |b| {
        b.iter(|| black_box(step(&mut rig, &mut wave)))
    });

    // Holding (operator hold): the target is still checked, the held pose repeated.
    let (mut rig, mut wave) = setup(5.0, true);
    assert!(rig.control(ControlOp::Hold, 0).is_accepted());
    group.bench_function("holding", |b| {
        b.iter(|| black_box(step(&mut rig, &mut wave)))
    });
}

criterion_group!(wall, bench);
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = bench_cpu
}
criterion_main!(wall, cpu);
