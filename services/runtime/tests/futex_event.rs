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

#[test]
fn low_latency_pacing_delivers_every_sample_and_still_sleeps_to_its_deadline() {
    use dynreg_runtime::now_ns;
    use dynreg_runtime::signals::Shutdown;
    use dynreg_runtime::wake::{Flow, Pacing, STEP_BOUND, paced_loop};

    let inst = instance("ll");
    let consumer = Ports::new(inst.clone(), "consumer").unwrap();
    let subscriber = consumer
        .subscriber::<JointSample>(Topic::Joints, 64)
        .unwrap();
    const N: u64 = 20;
    let producer = std::thread::spawn(move || {
        let ports = Ports::new(inst, "producer").unwrap();
        let publisher = ports.publisher::<JointSample>(Topic::Joints).unwrap();
        // The subscriber exists: every send reaches it. 2 ms apart, as acquisition paces.
        let mut due = now_ns();
        for seq in 1..=N {
            let mut s = JointSample::default();
            s.header.seq = seq;
            assert_eq!(publisher.send(s).unwrap(), 1);
            due += 2_000_000;
            dynreg_runtime::clock::sleep_until_ns(due);
        }
    });
    let pacing = Pacing::new(true, 2000, 300, 600);
    let shutdown = Shutdown::manual();
    let mut seqs = Vec::new();
    let mut quiet_until: Option<u64> = None;
    let mut after_quiet = None;
    let give_up = now_ns() + 30_000_000_000;
    paced_loop(
        subscriber.listener(),
        Duration::from_secs(30),
        STEP_BOUND,
        pacing,
        &shutdown,
        |wake| {
            subscriber.drain(|s| seqs.push(s.header.seq))?;
            if let Some(until) = quiet_until {
                after_quiet = Some((wake.now_ns, until, wake.fired));
                return Ok::<_, dynreg_runtime::PortsError>(Flow::Stop);
            }
            if seqs.len() as u64 == N {
                // The input has stopped: the poll window must not end this wait early.
                let until = wake.now_ns + 20_000_000;
                quiet_until = Some(until);
                return Ok(Flow::ContinueUntil(until));
            }
            if wake.now_ns > give_up {
                return Ok(Flow::Stop);
            }
            Ok(Flow::Continue)
        },
    )
    .unwrap();
    producer.join().unwrap();
    assert_eq!(seqs, (1..=N).collect::<Vec<_>>(), "every sample, in order");
    let (woke, until, fired) = after_quiet.expect("woke after the input stopped");
    assert!(
        woke >= until,
        "woke {} µs before its deadline",
        (until - woke) / 1000
    );
    assert_eq!(fired, 0, "nothing rang after the last sample");
}
