//! One publish on a topic with a subscriber, over real iceoryx2 shared memory: a target
//! assembled on the stack and copied into the loan (`send`) against one written in the loan
//! (`send_with`). Issue 11 asked for samples to be written in place; this says what the copy
//! it removes costs next to the rest of a publish (loan, send, the futex notification).

use criterion::{Criterion, criterion_group, criterion_main};
use dynreg_messages::Target;
use dynreg_messages::service::{Instance, Topic};
use dynreg_runtime::Ports;
use std::hint::black_box;

fn fill(t: &mut Target, k: u64) {
    t.header.seq = k;
    t.header.timeline.t_sample_ns = k;
    t.T_D0_D6[3] = k as f64 * 1e-3;
    t.T_D0_implant[3] = k as f64 * 1e-3;
    t.registration_id = 7;
}

fn publish(c: &mut Criterion) {
    let instance = Instance::new(&format!("bench{}", std::process::id())).unwrap();
    let ports = Ports::new(instance, "bench").unwrap();
    let publisher = ports.publisher::<Target>(Topic::Target).unwrap();
    // A polled subscriber, drained every iteration: delivery is part of what is measured
    // and its buffer never fills.
    let subscriber = ports
        .polled_subscriber::<Target>(Topic::Target, 256)
        .unwrap();
    let mut k = 0u64;
    let mut group = c.benchmark_group("publish_target");
    group.bench_function("copy_finished_value", |b| {
        b.iter(|| {
            k += 1;
            let mut t = Target::default();
            fill(&mut t, k);
            black_box(publisher.send(black_box(t)).unwrap());
            subscriber.drain(|s| {
                black_box(s.header.seq);
            })
        })
    });
    group.bench_function("write_in_place", |b| {
        b.iter(|| {
            k += 1;
            black_box(publisher.send_with(|t| fill(t, k)).unwrap());
            subscriber.drain(|s| {
                black_box(s.header.seq);
            })
        })
    });
    group.finish();
}

criterion_group!(benches, publish);
criterion_main!(benches);
