//! The recording is the audit trail: every control request a real set serves, accepted or
//! refused, is in the recording's `requests` channel with the requester's pid and uid, the
//! server that answered and the reply code it got.

use std::time::Duration;

use dynreg_messages::service::ControlService;
use dynreg_messages::{ControlOp, ProcessKind, ReplyCode, RequestRecord};
use dynreg_recording::read::Recording;
use dynreg_system_tests::Set;

#[test]
fn every_request_and_its_reply_is_in_the_recording_with_pid_and_uid() {
    let mut set = Set::new("audit", |t| t);
    let recording = set.start_closed_loop(&["--source", "sim", "--profile", "slow-drift"]);
    // The recorder's subscribers are open before the first request is served.
    set.wait_until_up(&[ProcessKind::Recorder], Duration::from_secs(15));
    let registered = set.register();
    assert_eq!(registered.code, ReplyCode::Registered.code());
    // A refused one: arming another registration than the one captured.
    let wrong = set.arm_naming(registered.registration_id ^ 1);
    assert_eq!(wrong.accepted, 0, "{}", wrong.message);
    assert_eq!(wrong.code, ReplyCode::RegistrationMismatch.code());
    // Another refused one: a gate op sent to registration.
    let misdirected = set.control(
        ControlService::Registration,
        ControlOp::Hold,
        0,
        Duration::ZERO,
    );
    assert_eq!(misdirected.accepted, 0);
    let armed = set.arm();
    assert_eq!(armed.code, ReplyCode::Armed.code());
    let held = set.require(
        ControlService::Gate,
        ControlOp::Hold,
        Duration::from_secs(10),
        &["safety"],
    );
    assert_eq!(held.code, ReplyCode::Held.code());
    let gate_pid = set.pid("safety").expect("the gate runs");
    let registration_pid = set.pid("registration").expect("registration runs");
    set.stop_all();

    let rec = Recording::read(&recording).expect("recording");
    let me = std::process::id();
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    let find = |op: ControlOp, code: u32| -> RequestRecord {
        rec.requests
            .iter()
            .map(|s| s.payload)
            .find(|r| r.request.op == op.code() && r.reply.code == code)
            .unwrap_or_else(|| {
                panic!(
                    "no {op} answered {code} in the recording's requests: {:#?}",
                    rec.requests
                )
            })
    };
    let expect = [
        (
            ControlOp::Register,
            registered.code,
            ControlService::Registration,
        ),
        (ControlOp::Arm, wrong.code, ControlService::Gate),
        (
            ControlOp::Hold,
            misdirected.code,
            ControlService::Registration,
        ),
        (ControlOp::Arm, armed.code, ControlService::Gate),
        (ControlOp::Hold, held.code, ControlService::Gate),
    ];
    println!("{} requests recorded", rec.requests.len());
    let mut last_t = 0;
    for (op, code, service) in expect {
        let r = find(op, code);
        assert_eq!(r.request.pid, me, "{op}: requester pid");
        assert_eq!(r.request.uid, uid, "{op}: requester uid");
        assert_eq!(r.service, service.code(), "{op}: service");
        let server = match service {
            ControlService::Gate => gate_pid,
            ControlService::Registration => registration_pid,
        };
        assert_eq!(r.server_pid, server, "{op}: server pid");
        assert_eq!(r.reply.accepted != 0, code < 100, "{op}: accepted");
        assert!(r.request.peer.socket_addr().is_none(), "{op}: no peer");
        // In the order they were sent.
        assert!(r.t_ns > last_t, "{op} recorded out of order");
        last_t = r.t_ns;
    }
    assert_eq!(
        rec.requests
            .iter()
            .filter(|s| s.payload.request.op == ControlOp::Arm.code())
            .find(|s| s.payload.reply.code == armed.code)
            .map(|s| s.payload.request.registration_id),
        Some(registered.registration_id),
        "the arm names the registration it armed"
    );
    // No record was lost: each server's records count 1, 2, 3, ...
    for (service, pid) in [
        (ControlService::Gate, gate_pid),
        (ControlService::Registration, registration_pid),
    ] {
        let seqs: Vec<u64> = rec
            .requests
            .iter()
            .map(|s| s.payload)
            .filter(|r| r.service == service.code() && r.server_pid == pid)
            .map(|r| r.seq)
            .collect();
        assert!(!seqs.is_empty(), "{service:?}: no record");
        assert_eq!(
            seqs,
            (1..=seqs.len() as u64).collect::<Vec<_>>(),
            "{service:?}: records lost or reordered"
        );
    }
}
