//! Ports over real iceoryx2 shared memory, inside one process (two nodes).

use std::time::Duration;

use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{ControlOp, ControlReply, ControlRequest, JointSample, Text};
use dynreg_runtime::signals::Shutdown;
use dynreg_runtime::wake::{Flow, event_loop};
use dynreg_runtime::{Ports, now_ns};

fn instance(tag: &str) -> Instance {
    Instance::new(&format!("t{}{}", std::process::id(), tag)).unwrap()
}

#[test]
fn a_published_sample_wakes_the_subscriber_and_arrives_intact() {
    let inst = instance("ps");
    let consumer = Ports::new(inst.clone(), "consumer").unwrap();
    let subscriber = consumer
        .subscriber::<JointSample>(Topic::Joints, 16)
        .unwrap();

    // The consumer says when it has read everything: the publisher stays alive until then.
    let (read_all, publisher_may_go) = std::sync::mpsc::channel::<()>();
    // iceoryx2 ipc ports are not Send: the producer lives entirely in its thread.
    let sender = std::thread::spawn(move || {
        let producer = Ports::new(inst, "producer").unwrap();
        let publisher = producer.publisher::<JointSample>(Topic::Joints).unwrap();
        let sample = |seq: u64| {
            let mut s = JointSample::default();
            s.header.seq = seq;
            s.q_rad[2] = seq as f64 * 0.5;
            s.header.timeline.t_sample_ns = now_ns();
            s
        };
        // The subscriber existed before the publisher: the first send reaches it. Should
        // iceoryx2 connect later, a send that reached nobody is simply sent again (nobody
        // received it, so nothing is doubled).
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while publisher.send(sample(1)).unwrap() == 0 {
            assert!(
                std::time::Instant::now() < deadline,
                "the publisher never saw the subscriber"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        for seq in 2..=5u64 {
            assert_eq!(publisher.send(sample(seq)).unwrap(), 1, "sample {seq}");
        }
        // Err: the consumer gave up (its assertions say why).
        let _ = publisher_may_go.recv_timeout(Duration::from_secs(10));
    });

    let shutdown = Shutdown::manual();
    let mut got = Vec::new();
    let mut wakes_with_event = 0;
    let deadline = now_ns() + 5_000_000_000;
    event_loop(
        subscriber.listener(),
        Duration::from_millis(10),
        &shutdown,
        |wake| {
            if wake.fired(0) {
                wakes_with_event += 1;
            }
            subscriber.drain(|s| got.push(*s))?;
            if got.len() >= 5 || wake.now_ns > deadline {
                return Ok::<_, dynreg_runtime::PortsError>(Flow::Stop);
            }
            Ok(Flow::Continue)
        },
    )
    .unwrap();
    let _ = read_all.send(());
    sender.join().unwrap();
    let seqs: Vec<u64> = got.iter().map(|s| s.header.seq).collect();
    assert_eq!(seqs, vec![1, 2, 3, 4, 5]);
    assert_eq!(got[3].q_rad[2], 2.0);
    assert!(wakes_with_event >= 1, "the listener never fired");
}

#[test]
fn a_stopped_subscriber_never_blocks_the_publisher() {
    let inst = instance("ov");
    let producer = Ports::new(inst.clone(), "producer").unwrap();
    let consumer = Ports::new(inst, "consumer").unwrap();
    let publisher = producer.publisher::<JointSample>(Topic::Joints).unwrap();
    let subscriber = consumer
        .subscriber::<JointSample>(Topic::Joints, 4)
        .unwrap();
    // Far more samples than the subscriber's buffer: every send must return.
    for seq in 1..=100u64 {
        let mut s = JointSample::default();
        s.header.seq = seq;
        publisher.send(s).unwrap();
    }
    let mut seqs = Vec::new();
    subscriber.drain(|s| seqs.push(s.header.seq)).unwrap();
    // Safe overflow keeps the newest samples.
    assert_eq!(seqs, vec![97, 98, 99, 100]);
}

/// Sends `request` from a client of instance `inst` to a gate control server that answers
/// it with `handle` on another thread; the reply.
fn request_served_by(
    inst: Instance,
    request: ControlRequest,
    handle: fn(&ControlRequest) -> ControlReply,
) -> ControlReply {
    let client_ports = Ports::new(inst.clone(), "client").unwrap();
    let client = client_ports.control_client(ControlService::Gate).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let server = std::thread::spawn(move || {
        let server_ports = Ports::new(inst, "server").unwrap();
        let server = server_ports.control_server(ControlService::Gate).unwrap();
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            server.serve(handle).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let reply = client.request(request, Duration::from_secs(3)).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    server.join().unwrap();
    reply
}

#[test]
fn control_request_is_answered_by_the_server() {
    let reply = request_served_by(
        instance("rr"),
        ControlRequest {
            op: ControlOp::Arm.code(),
            arg: 0,
            token: 77,
            ..Default::default()
        },
        |req| ControlReply {
            accepted: (req.op == ControlOp::Arm.code()) as u32,
            message: Text::new("armed"),
            ..ControlReply::default()
        },
    );
    assert_eq!(reply.accepted, 1);
    assert_eq!(reply.token, 77);
    assert_eq!(reply.message.as_str(), "armed");
}

#[test]
fn the_server_sees_the_pid_iceoryx2_records_not_the_one_the_client_claims() {
    // The reply carries the pid the handler was given, in `registration_id`.
    let reply = request_served_by(
        instance("pid"),
        ControlRequest {
            op: ControlOp::Query.code(),
            token: 5,
            pid: 1,
            ..Default::default()
        },
        |req| ControlReply {
            accepted: 1,
            registration_id: u64::from(req.pid),
            ..ControlReply::default()
        },
    );
    assert_eq!(reply.registration_id, u64::from(std::process::id()));
}

#[test]
fn a_request_without_a_server_fails_with_a_clear_error() {
    let inst = instance("ns");
    let client_ports = Ports::new(inst, "client").unwrap();
    let client = client_ports
        .control_client(ControlService::Registration)
        .unwrap();
    let err = client
        .request(
            ControlRequest {
                op: ControlOp::Query.code(),
                arg: 0,
                token: 1,
                ..Default::default()
            },
            Duration::from_millis(200),
        )
        .unwrap_err()
        .to_string();
    assert!(err.contains("no server is connected"), "{err}");
}

#[test]
fn continue_until_wakes_by_the_deadline_not_the_timeout() {
    let inst = instance("cu");
    let ports = Ports::new(inst, "sleeper").unwrap();
    let subscriber = ports.subscriber::<JointSample>(Topic::Joints, 4).unwrap();
    let shutdown = Shutdown::manual();
    let start = now_ns();
    let due = start + 20_000_000;
    let mut wakes = Vec::new();
    event_loop(
        subscriber.listener(),
        Duration::from_secs(30),
        &shutdown,
        |wake| {
            wakes.push(wake);
            // Nothing is published: only the deadline can wake the loop before 30 s.
            Ok::<_, dynreg_runtime::PortsError>(if wake.now_ns >= due {
                Flow::Stop
            } else {
                Flow::ContinueUntil(due)
            })
        },
    )
    .unwrap();
    let last = wakes.last().expect("woke");
    assert!(last.timed_out(), "no event was published");
    assert!(last.now_ns >= due, "woke before the deadline");
    assert!(
        last.now_ns - start < 20_000_000_000,
        "slept to the 30 s timeout instead of the 20 ms deadline"
    );
}

#[test]
fn a_second_publisher_on_a_single_writer_topic_cannot_open_and_names_the_holder() {
    use dynreg_messages::{Command, Target};
    let inst = instance("sw");
    let gate = Ports::new(inst.clone(), "safety").unwrap();
    let rogue = Ports::new(inst.clone(), "rogue").unwrap();
    let first = gate.publisher::<Command>(Topic::Command).unwrap();
    let err = rogue.publisher::<Command>(Topic::Command).unwrap_err();
    let holder = format!(
        "dynreg.{}.safety (pid {})",
        inst.as_str(),
        std::process::id()
    );
    match &err {
        dynreg_runtime::PortsError::Taken {
            port, max, holders, ..
        } => {
            assert_eq!((*port, *max), ("publisher", 1));
            assert_eq!(holders, &holder);
        }
        other => panic!("expected Taken, got {other}"),
    }
    assert!(err.to_string().contains("it admits 1"), "{err}");
    // The Ipc exit code for whoever tried.
    let failure = dynreg_runtime::Failure::from(err);
    assert_eq!(failure.reason, dynreg_runtime::ExitReason::Ipc);
    // Listed for `dynreg status`.
    let listed = rogue.publishers::<Command>(Topic::Command).unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].to_string(), holder);
    assert!(listed[0].alive);
    // The other single-writer topics too; once released, the next one may open.
    let target = gate.publisher::<Target>(Topic::Target).unwrap();
    assert!(rogue.publisher::<Target>(Topic::Target).is_err());
    drop(target);
    rogue.publisher::<Target>(Topic::Target).unwrap();
    // Multi-writer topics are not affected.
    let _j1 = gate.publisher::<JointSample>(Topic::Joints).unwrap();
    let _j2 = rogue.publisher::<JointSample>(Topic::Joints).unwrap();
    drop(first);
}

#[test]
fn a_second_control_server_cannot_open_and_names_the_holder() {
    let inst = instance("s2");
    let gate = Ports::new(inst.clone(), "safety").unwrap();
    let second = Ports::new(inst.clone(), "safety-2").unwrap();
    let _server = gate.control_server(ControlService::Gate).unwrap();
    let err = second
        .control_server(ControlService::Gate)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!("it admits 1 and dynreg.{}.safety", inst.as_str())),
        "{err}"
    );
    let servers = second.servers(ControlService::Gate).unwrap();
    assert_eq!(servers.len(), 1);
    assert_eq!(servers[0].pid, Some(std::process::id()));
    // The registration service is another service: its server opens.
    let _reg = second.control_server(ControlService::Registration).unwrap();
}

#[test]
fn a_sample_written_in_the_loan_arrives_as_written() {
    let inst = instance("inplace");
    let ports = Ports::new(inst, "both").unwrap();
    let subscriber = ports
        .polled_subscriber::<JointSample>(Topic::Joints, 16)
        .unwrap();
    let publisher = ports.publisher::<JointSample>(Topic::Joints).unwrap();
    let delivered = publisher
        .send_with(|s| {
            // Starts from the default, whatever the loaned memory held before.
            assert_eq!(*s, JointSample::default());
            s.header.seq = 9;
            s.n_joints = 6;
            s.q_rad[4] = -1.25;
        })
        .unwrap();
    assert_eq!(delivered, 1);
    let mut got = Vec::new();
    subscriber.drain(|s| got.push(*s)).unwrap();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].header.seq, 9);
    assert_eq!(got[0].n_joints, 6);
    assert_eq!(got[0].q_rad[4], -1.25);
    assert_eq!(got[0].q_rad[3], 0.0);
}

#[test]
fn nodes_and_services_live_under_the_tmpfs_root() {
    let root = dynreg_runtime::ports::ipc_config().global.root_path();
    assert_eq!(root.to_string(), dynreg_runtime::ports::IPC_ROOT);
    let inst = instance("root");
    let ports = Ports::new(inst, "rooted").unwrap();
    let _p = ports.publisher::<JointSample>(Topic::Joints).unwrap();
    let nodes = std::path::Path::new(dynreg_runtime::ports::IPC_ROOT).join("nodes");
    assert!(nodes.is_dir(), "{} was not created", nodes.display());
}

#[test]
fn the_python_example_opens_the_same_root() {
    let example =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/python/follow.py");
    let text = std::fs::read_to_string(&example).unwrap();
    let line = format!("IPC_ROOT = \"{}\"", dynreg_runtime::ports::IPC_ROOT);
    assert!(
        text.lines().any(|l| l.trim() == line),
        "{} does not say {line}",
        example.display()
    );
}
