//! The futex event trigger (`dynreg_runtime::futex_event`) through the ports every stage
//! uses: a ring is never slept through, never lost before the wait, and a wait without one
//! lasts its timeout.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use dynreg_messages::JointSample;
use dynreg_messages::service::{Instance, Topic};
use dynreg_runtime::Ports;

fn instance(tag: &str) -> Instance {
    Instance::new(&format!("f{}{}", std::process::id(), tag)).unwrap()
}

/// Waits on `ports`' joints listener for up to `timeout`: whether it fired, how long it took.
fn wait(
    subscriber: &dynreg_runtime::TopicSubscriber<JointSample>,
    timeout: Duration,
) -> (bool, Duration) {
    let start = Instant::now();
    let mut fired = false;
    subscriber
        .listener()
        .timed_wait(|_| fired = true, timeout)
        .expect("the wait itself does not fail");
    (fired, start.elapsed())
}

#[test]
fn a_sample_published_during_a_long_wait_wakes_it() {
    let inst = instance("wake");
    let consumer = Ports::new(inst.clone(), "consumer").unwrap();
    let subscriber = consumer
        .subscriber::<JointSample>(Topic::Joints, 16)
        .unwrap();
    let (woken, stop) = mpsc::channel::<()>();
    // The producer rings every millisecond until the consumer says it woke: whenever the
    // consumer falls asleep, a ring follows.
    let producer = std::thread::spawn(move || {
        let ports = Ports::new(inst, "producer").unwrap();
        let publisher = ports.publisher::<JointSample>(Topic::Joints).unwrap();
        let give_up = Instant::now() + Duration::from_secs(60);
        while stop.try_recv().is_err() && Instant::now() < give_up {
            publisher.send(JointSample::default()).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    // Consume whatever rang before, then sleep for (at most) half a minute.
    subscriber.clear_events();
    let (fired, took) = wait(&subscriber, Duration::from_secs(30));
    let _ = woken.send(());
    producer.join().unwrap();
    assert!(
        fired,
        "woken by the ring, not by the timeout (after {took:?})"
    );
    assert!(took < Duration::from_secs(30), "{took:?}");
}

#[test]
fn a_ring_before_the_wait_is_not_lost() {
    let inst = instance("early");
    let consumer = Ports::new(inst.clone(), "consumer").unwrap();
    let subscriber = consumer
        .subscriber::<JointSample>(Topic::Joints, 16)
        .unwrap();
    std::thread::spawn(move || {
        let ports = Ports::new(inst, "producer").unwrap();
        let publisher = ports.publisher::<JointSample>(Topic::Joints).unwrap();
        publisher.send(JointSample::default()).unwrap();
    })
    .join()
    .unwrap();
    let (fired, took) = wait(&subscriber, Duration::from_secs(30));
    assert!(fired, "the earlier ring is delivered (after {took:?})");
    assert!(took < Duration::from_secs(30), "{took:?}");
    // Consumed: the next wait has nothing to report.
    let (again, _) = wait(&subscriber, Duration::from_millis(1));
    assert!(!again, "a ring is delivered once");
}

#[test]
fn a_wait_without_a_ring_lasts_its_timeout() {
    let consumer = Ports::new(instance("quiet"), "consumer").unwrap();
    let subscriber = consumer
        .subscriber::<JointSample>(Topic::Joints, 16)
        .unwrap();
    let timeout = Duration::from_millis(20);
    let (fired, took) = wait(&subscriber, timeout);
    assert!(!fired);
    assert!(took >= timeout, "returned early: {took:?}");
}
