//! One sample's mathematics on the registration → gate → output path: digitizer forward
//! kinematics, the registration's flange target, the robot's closed-form inverse (nearest to
//! the previous solution, within limits) and the DENSO P conversion. Target: under 2 µs.
//!
//! Each benchmark runs twice: `wall/…` with criterion's wall clock, and `cpu/…` with this
//! thread's CPU time (CLOCK_THREAD_CPUTIME_ID), which leaves out the time the thread waits
//! for a core, so a figure taken on a loaded machine still says what one sample costs.
#![allow(non_snake_case)]

use criterion::measurement::Measurement;
use criterion::{Criterion, criterion_group, criterion_main};
use dynreg_kinematics::RobotIk;
use dynreg_kinematics::denso::pose_to_denso_p;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use dynreg_registration::predict::{PredictInput, PredictParams, Predictor};
use dynreg_registration::registration::Cell;
use dynreg_testkit::chains::{denso_chain, microscribe_chain};
use dynreg_testkit::cpu::ThreadCpuTime;
use std::hint::black_box;

fn wall(c: &mut Criterion) {
    sample_math(c, "wall");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    sample_math(c, "cpu");
}

fn sample_math<M: Measurement + 'static>(c: &mut Criterion<M>, clock: &str) {
    let cell = Cell {
        digitizer: microscribe_chain(),
        T_D0_M0: from_translation_xyz_fixed_deg([650.0, -150.0, -200.0], [0.0, 0.0, 170.0]),
        T_M6_implant: from_translation_xyz_fixed_deg([0.0, 0.0, 20.0], [5.0, -3.0, 10.0]),
        T_D6_tool: from_translation_xyz_fixed_deg([0.0, 10.0, 150.0], [0.0, 15.0, 0.0]),
    };
    let ik = RobotIk::new(denso_chain()).expect("supported");
    let q_robot = [0.1, 0.3, 1.4, 0.2, 0.9, -0.3];
    let q_jaw = [0.2, 0.9, -1.1, 0.4, 0.6, 0.1];
    let reg = cell
        .capture(&q_jaw, &ik.chain().fk(&q_robot).expect("fk"))
        .expect("capture");
    // The jaw moves a little from sample to sample, as it does in use.
    let jaw: Vec<[f64; 6]> = (0..64)
        .map(|k| {
            let s = (k as f64 * 0.1).sin() * 0.01;
            [
                q_jaw[0] + s,
                q_jaw[1] - s,
                q_jaw[2] + s,
                q_jaw[3],
                q_jaw[4] + s,
                q_jaw[5],
            ]
        })
        .collect();
    let mut k = 0usize;
    let mut q_prev = q_robot;
    c.bench_function(&format!("{clock}/sample_math"), |b| {
        b.iter(|| {
            let q = black_box(&jaw[k & 63]);
            k += 1;
            let target = cell.flange_target(&reg.T_implant_tool, q).expect("target");
            let s = ik.solve_nearest(&target, &q_prev).expect("reachable");
            q_prev = s.q;
            black_box(pose_to_denso_p(&target, s.fig))
        })
    });
    // The parts, to see where the time goes.
    let target = cell
        .flange_target(&reg.T_implant_tool, &q_jaw)
        .expect("target");
    c.bench_function(&format!("{clock}/part/digitizer_fk"), |b| {
        b.iter(|| black_box(cell.digitizer.fk(black_box(&q_jaw))))
    });
    c.bench_function(&format!("{clock}/part/flange_target"), |b| {
        b.iter(|| black_box(cell.flange_target(&reg.T_implant_tool, black_box(&q_jaw))))
    });
    c.bench_function(&format!("{clock}/part/ik_nearest"), |b| {
        b.iter(|| black_box(ik.solve_nearest(black_box(&target), &q_robot)))
    });
    c.bench_function(&format!("{clock}/part/denso_p"), |b| {
        b.iter(|| black_box(pose_to_denso_p(black_box(&target), 5)))
    });
    // The latency compensation's step (docs/tracking.md): filter, predict, bound.
    let params = PredictParams {
        bandwidth_hz: 4.0,
        rotation_bandwidth_hz: 4.0,
        noise_mm: 0.1,
        noise_rad: 0.05f64.to_radians(),
        period_ns: 2_000_000,
        max_horizon_ns: 30_000_000,
        max_distance_mm: 0.5,
        max_angle_rad: 0.5f64.to_radians(),
        reset_gap_ns: 20_000_000,
        reset_innovation_mm: 1.5,
        reset_innovation_rad: 1.5f64.to_radians(),
        jump_mm: 1.0,
        jump_rad: 1f64.to_radians(),
        settle_samples: 50,
        // The back-off judges and fades in every step: its cost is in the figure.
        back_off: true,
        back_off_window_ns: 1_000_000_000,
        back_off_fade_ns: 250_000_000,
    };
    let mut predictor = Predictor::new(params);
    let implants: Vec<_> = jaw
        .iter()
        .map(|q| cell.T_D0_implant(q).expect("implant"))
        .collect();
    let mut t = 1_000_000_000u64;
    c.bench_function(&format!("{clock}/part/predict_step"), |b| {
        b.iter(|| {
            t += 2_000_000;
            let implant = implants[k & 63];
            k += 1;
            let input = PredictInput {
                session: 1,
                t_sample_ns: t,
                implant,
                flange: implant * reg.T_implant_tool,
                good: true,
                horizon_ns: 10_000_000,
            };
            black_box(predictor.step(black_box(&input), t))
        })
    });
}

criterion_group!(wall_clock, wall);
criterion_group! {
    name = cpu_clock;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_clock, cpu_clock);
