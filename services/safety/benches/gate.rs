//! `Gate::on_target`: it runs once per sample in the 2 ms loop (target: well under 5 µs).
//!
//! Every case is measured twice: `on_target/…` by wall clock (criterion's default) and
//! `on_target_cpu/…` by this thread's CPU time, which does not count the time the thread
//! waits for a core: on a shared, loaded machine that is the figure that says what one
//! decision costs.

mod cases;
#[path = "../tests/common/mod.rs"]
mod common;

use cases::{setup, setup_with, step};
use criterion::measurement::Measurement;
use criterion::{BenchmarkGroup, Criterion, criterion_group, criterion_main};
use dynreg_messages::{ControlOp, GateState, Reasons};
use dynreg_testkit::cpu::ThreadCpuTime;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    measure(&mut c.benchmark_group("on_target"));
}

fn bench_cpu(c: &mut Criterion<ThreadCpuTime>) {
    measure(&mut c.benchmark_group("on_target_cpu"));
}

fn measure<M: Measurement>(group: &mut BenchmarkGroup<'_, M>) {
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
