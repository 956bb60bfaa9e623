//! Arming a real controller needs a passing commissioning record for the configured cell
//! (docs/commissioning.md): the gate refuses `arm` with `not-commissioned` otherwise, and
//! nothing moves.

mod common;

use common::*;
use dynreg_config::commissioning::{
    ArmPermit, FORMAT, Item, NotCommissioned, Record, Section, Verdict, hash_text, save,
};
use dynreg_messages::{ControlOp, ControlRequest, GateState, ReplyCode};
use dynreg_safety::gate::GateReply;

fn permit(dir: &tempfile::TempDir, simulated: bool) -> ArmPermit {
    ArmPermit {
        path: dir.path().join("cell.commissioning.toml"),
        robot_hash: 0x1234_5678_9abc_def0,
        digitizer_hash: None,
        simulated,
    }
}

fn record(hash: u64, verdict: Verdict) -> Record {
    Record {
        format: FORMAT,
        robot: Some(Section {
            verdict,
            cell_hash: hash_text(hash),
            checked_unix_s: 1_797_350_400,
            checked_utc: "2026-12-14T00:00:00Z".into(),
            device: "rc8:5007 tcp".into(),
            config: "cell.toml".into(),
            by: "test".into(),
            readings: vec![],
            items: vec![Item {
                name: "orientation".into(),
                verdict,
                detail: "test".into(),
            }],
        }),
        digitizer: None,
    }
}

fn refused(out: &GateReply) -> bool {
    matches!(out, GateReply::NotCommissioned(_)) && out.code() == ReplyCode::NotCommissioned
}

#[test]
fn a_real_controller_without_a_passing_record_is_not_armed() {
    let dir = tempfile::tempdir().unwrap();
    let permit = permit(&dir, false);
    let mut rig = Rig::new(&config());
    rig.gate.set_commissioning(permit.clone());
    rig.samples(3);

    // No record.
    let out = rig.control(ControlOp::Arm, 0);
    assert!(
        matches!(
            out,
            GateReply::NotCommissioned(NotCommissioned::NoRecord { .. })
        ),
        "{out}"
    );
    assert!(refused(&out));
    assert_eq!(rig.state(), GateState::Disarmed);
    // Nothing moves after the refusal.
    let d = rig.samples(5);
    assert!(!d.motion_allowed());
    assert_eq!(d.state(), GateState::Disarmed);

    // A failed check, and a pass for another cell: refused too (also over the wire).
    save(&permit.path, &record(permit.robot_hash, Verdict::Fail)).unwrap();
    let out = rig.control(ControlOp::Arm, 0);
    assert!(
        matches!(
            out,
            GateReply::NotCommissioned(NotCommissioned::Failed { .. })
        ),
        "{out}"
    );
    save(&permit.path, &record(permit.robot_hash ^ 1, Verdict::Pass)).unwrap();
    let req = ControlRequest {
        op: ControlOp::Arm.code(),
        token: 9,
        ..ControlRequest::default()
    };
    let now = rig.now;
    let reply = rig.gate.control_request(&req, now);
    assert_eq!(reply.code, ReplyCode::NotCommissioned.code());
    assert_eq!(reply.accepted, 0);
    assert!(
        reply.message.as_str().contains("another configuration"),
        "{}",
        reply.message.as_str()
    );
    assert!(!rig.samples(3).motion_allowed());

    // A pass for this cell arms.
    save(&permit.path, &record(permit.robot_hash, Verdict::Pass)).unwrap();
    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");
    assert_eq!(rig.samples(3).state(), GateState::Tracking);

    // While armed the record is not read again (a hold and its release go on) ...
    save(&permit.path, &record(permit.robot_hash, Verdict::Fail)).unwrap();
    rig.control(ControlOp::Hold, 0);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Released { .. }), "{out}");
    // ... but arming again after a disarm is refused.
    rig.control(ControlOp::Disarm, 0);
    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(refused(&out), "{out}");
    assert!(!rig.samples(3).motion_allowed());
}

#[test]
fn the_simulated_controller_needs_no_record() {
    let dir = tempfile::tempdir().unwrap();
    let mut rig = Rig::new(&config());
    rig.gate.set_commissioning(permit(&dir, true));
    rig.samples(3);
    let out = rig.control(ControlOp::Arm, 0);
    assert!(matches!(out, GateReply::Armed { .. }), "{out}");
}
