//! `plan-update` (the plan from 3D Slicer through dynreg-igtl) is a proposal: refused with
//! `[igtl] accept_plans` off (the sender named), beyond the bound, or for a matrix that is
//! not rigid; otherwise kept and unused until `plan-accept` (refused while the gate tracks),
//! which moves the target under a new registration id a restart keeps.
#![allow(non_snake_case)]

use std::path::Path;

use dynreg_config::CellConfig;
use dynreg_kinematics::pose;
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{
    Command, ControlOp, ControlRequest, Feedback, GateState, JointSample, ModelOrigin,
    OutputStatus, Peer, PoseRows, ReplyCode,
};
use dynreg_registration::capture::CaptureLimits;
use dynreg_registration::proposal::Policy;
use dynreg_registration::registration::Cell;
use dynreg_registration::reply::Reply;
use dynreg_registration::stage::RegistrationStage;

const MS: u64 = 1_000_000;
const NOW: u64 = 10_000 * MS;

fn config() -> CellConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    CellConfig::load(&path).expect("shipped config")
}

fn stage(config: &CellConfig, store: Option<std::path::PathBuf>) -> RegistrationStage {
    let cell = Cell {
        digitizer: config.digitizer_chain(),
        T_D0_M0: config.cell.T_D0_M0.pose(),
        T_M6_implant: config.cell.T_M6_implant.pose(),
        T_D6_tool: config.cell.T_D6_tool.pose(),
    };
    let mut stage = RegistrationStage::new(cell, Vec::new(), store).unwrap();
    // One sample: stillness is tested in registration's stage tests.
    stage.set_capture_limits(CaptureLimits {
        still_ns: 0,
        ..CaptureLimits::default()
    });
    let model = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    stage.on_model(&model).unwrap();
    stage.set_plan_policy(Policy {
        accept: true,
        max_mm: 5.0,
        max_deg: 5.0,
    });
    let q = config.digitizer_home_rad();
    let mut s = JointSample::default();
    s.header.seq = 1;
    s.header.timeline.t_sample_ns = NOW;
    s.n_joints = q.len() as u32;
    s.q_rad[..q.len()].copy_from_slice(&q);
    stage.on_joints(&s, 1);
    let flange = config.robot_chain().fk(&config.robot_home_rad()).unwrap();
    stage.on_feedback(&Feedback {
        pose_valid: 1,
        T_D0_D6_actual: pose::to_rows(&flange),
        status: OutputStatus::Ok.code(),
        t_feedback_ns: NOW,
        ..Feedback::default()
    });
    stage
}

fn sample(config: &CellConfig) -> JointSample {
    let q = config.digitizer_home_rad();
    let mut s = JointSample::default();
    s.header.seq = 2;
    s.header.timeline.t_sample_ns = NOW;
    s.n_joints = q.len() as u32;
    s.q_rad[..q.len()].copy_from_slice(&q);
    s
}

/// The OpenIGTLink client dynreg-igtl names.
fn peer() -> Peer {
    Peer::of("127.0.0.1:54321".parse().unwrap())
}

fn request(op: ControlOp, pose: Option<PoseRows>) -> ControlRequest {
    ControlRequest {
        op: op.code(),
        token: 1,
        pose: pose.unwrap_or_default(),
        has_pose: u32::from(pose.is_some()),
        peer: peer(),
        ..ControlRequest::default()
    }
}

fn with_arg(op: ControlOp, arg: u32) -> ControlRequest {
    ControlRequest {
        op: op.code(),
        arg,
        ..ControlRequest::default()
    }
}

/// Proposes `pose` and accepts it at once (as an operator would after `plan show`).
fn propose_and_accept(s: &mut RegistrationStage, pose: PoseRows, unix_s: u64) -> Reply {
    let proposed = s.control(&request(ControlOp::PlanUpdate, Some(pose)), NOW, unix_s);
    let Reply::PlanProposed { id, .. } = proposed else {
        return proposed;
    };
    s.control(&with_arg(ControlOp::PlanAccept, id), NOW, unix_s)
}

/// The configured placement moved 2 mm along x.
fn moved(config: &CellConfig) -> PoseRows {
    let mut rows = pose::to_rows(&config.cell.T_M6_implant.pose());
    rows[3] += 2.0;
    rows
}

fn tracking(stage: &mut RegistrationStage, registration_id: u64) {
    stage.on_command(
        &Command {
            state: GateState::Tracking.code(),
            registration_id,
            ..Command::default()
        },
        NOW - MS,
    );
}

#[test]
fn refused_while_the_gate_tracks_and_nothing_changes() {
    let config = config();
    let mut s = stage(&config, None);
    let Reply::Registered(summary) = s.control(&request(ControlOp::Register, None), NOW, 0) else {
        panic!("register refused")
    };
    let before = s.on_joints(&sample(&config), 2);
    tracking(&mut s, summary.id);
    // Proposed while tracking: kept, unused.
    let proposed = s.control(
        &request(ControlOp::PlanUpdate, Some(moved(&config))),
        NOW,
        0,
    );
    let Reply::PlanProposed { id, change, sender } = proposed else {
        panic!("{proposed}")
    };
    assert!((change.moved_mm - 2.0).abs() < 1e-9);
    assert_eq!(sender.peer, peer());
    assert!(
        proposed.to_string().contains("127.0.0.1:54321"),
        "{proposed}"
    );
    assert_eq!(s.on_joints(&sample(&config), 3).T_D0_D6, before.T_D0_D6);
    // Accepting it while the gate tracks is refused.
    let reply = s.control(&with_arg(ControlOp::PlanAccept, id), NOW, 0);
    assert_eq!(
        reply,
        Reply::AcceptWhileTracking {
            armed_registration: summary.id
        }
    );
    assert_eq!(reply.code(), ReplyCode::AcceptWhileTracking);
    assert!(!reply.is_accepted());
    assert!(s.proposal().is_some(), "still pending");
    // The target and the registration are as they were.
    assert_eq!(s.registration_id(), summary.id);
    assert_eq!(s.on_joints(&sample(&config), 4).T_D0_D6, before.T_D0_D6);
}

#[test]
fn off_by_default_a_plan_from_the_network_is_refused_naming_its_sender() {
    let config = config();
    let mut s = stage(&config, None);
    s.set_plan_policy(Policy::default());
    let placement = s.plan_placement();
    let reply = s.control(
        &request(ControlOp::PlanUpdate, Some(moved(&config))),
        NOW,
        0,
    );
    assert_eq!(reply.code(), ReplyCode::PlansNotAccepted, "{reply}");
    assert!(reply.to_string().contains("127.0.0.1:54321"), "{reply}");
    assert_eq!(s.plan_placement(), placement);
    assert!(s.proposal().is_none());
}

#[test]
fn a_change_beyond_the_bound_is_refused_and_a_proposal_is_unused_until_accepted() {
    let config = config();
    let mut s = stage(&config, None);
    let Reply::Registered(summary) = s.control(&request(ControlOp::Register, None), NOW, 0) else {
        panic!("register refused")
    };
    let before = s.on_joints(&sample(&config), 2);
    // 31 mm: the move tests/igtl.rs used to see accepted.
    let mut far = pose::to_rows(&config.cell.T_M6_implant.pose());
    far[7] += 31.0;
    let reply = s.control(&request(ControlOp::PlanUpdate, Some(far)), NOW, 0);
    assert!(
        matches!(reply, Reply::PlanChangeTooLarge { change, .. } if (change.moved_mm - 31.0).abs() < 1e-9),
        "{reply}"
    );
    assert_eq!(reply.code(), ReplyCode::PlanChangeTooLarge);
    // A turn beyond the bound too.
    let turned = pose::to_rows(
        &(config.cell.T_M6_implant.pose()
            * pose::from_translation_xyz_fixed_deg([0.0; 3], [6.0, 0.0, 0.0])),
    );
    let reply = s.control(&request(ControlOp::PlanUpdate, Some(turned)), NOW, 0);
    assert_eq!(reply.code(), ReplyCode::PlanChangeTooLarge, "{reply}");
    assert!(s.proposal().is_none());
    // Within: kept, shown, not used.
    let Reply::PlanProposed { id, .. } = s.control(
        &request(ControlOp::PlanUpdate, Some(moved(&config))),
        NOW,
        0,
    ) else {
        panic!("not proposed")
    };
    for k in 0..50 {
        let t = s.on_joints(&sample(&config), 3 + k);
        assert_eq!(t.T_D0_D6, before.T_D0_D6, "a proposal moved the target");
        assert_eq!(t.registration_id, summary.id);
    }
    let show = |s: &mut RegistrationStage, line| {
        s.control(&with_arg(ControlOp::PlanShow, line), NOW, 0)
            .to_string()
    };
    let head = show(&mut s, 0);
    assert!(
        head.contains(&format!("proposal {id} from 127.0.0.1:54321"))
            && head.contains("moves 2.00 mm"),
        "{head}"
    );
    assert!(
        show(&mut s, 1)
            .contains("before: implant (0.00, 30.00, -10.00) mm, axis (0.0000, 0.0000, 1.0000)"),
        "{}",
        show(&mut s, 1)
    );
    assert!(
        show(&mut s, 2).contains("after:  implant (2.00, 30.00, -10.00) mm"),
        "{}",
        show(&mut s, 2)
    );
    // Another id is no proposal; refusing drops it.
    let wrong = s.control(&with_arg(ControlOp::PlanAccept, id + 1), NOW, 0);
    assert_eq!(wrong.code(), ReplyCode::NoSuchProposal);
    let refused = s.control(&with_arg(ControlOp::PlanRefuse, id), NOW, 0);
    assert_eq!(refused.code(), ReplyCode::ProposalRefused);
    assert!(s.proposal().is_none());
    assert_eq!(show(&mut s, 0), "no plan proposal pending");
    assert_eq!(
        s.control(&with_arg(ControlOp::PlanAccept, id), NOW, 0)
            .code(),
        ReplyCode::NoSuchProposal
    );
    assert_eq!(s.registration_id(), summary.id);
}

#[test]
fn refused_without_a_pose_or_for_one_that_is_not_rigid() {
    let config = config();
    let mut s = stage(&config, None);
    let placement = s.plan_placement();
    let no_pose = s.control(&request(ControlOp::PlanUpdate, None), NOW, 0);
    assert_eq!(no_pose.code(), ReplyCode::NotRigid);
    let mut nan = moved(&config);
    nan[7] = f64::NAN;
    let r = s.control(&request(ControlOp::PlanUpdate, Some(nan)), NOW, 0);
    assert!(
        matches!(&r, Reply::NotRigid(e) if e.contains("not finite") || e.contains("NaN")),
        "{r}"
    );
    let mut scaled = moved(&config);
    for i in [0, 5, 10] {
        scaled[i] *= 1.01;
    }
    let r = s.control(&request(ControlOp::PlanUpdate, Some(scaled)), NOW, 0);
    assert_eq!(r.code(), ReplyCode::NotRigid, "{r}");
    assert_eq!(s.plan_placement(), placement);
}

#[test]
fn accepted_when_not_tracking_it_moves_the_target_and_renames_the_registration() {
    let config = config();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("registration.json");
    let mut s = stage(&config, Some(store.clone()));
    let Reply::Registered(summary) = s.control(&request(ControlOp::Register, None), NOW, 1234)
    else {
        panic!("register refused")
    };
    let before = s.on_joints(&sample(&config), 2);
    // The gate holds (not tracking): accepted.
    s.on_command(
        &Command {
            state: GateState::Holding.code(),
            registration_id: summary.id,
            ..Command::default()
        },
        NOW - MS,
    );
    let reply = propose_and_accept(&mut s, moved(&config), 9999);
    let Reply::PlanUpdated { previous, now, .. } = reply.clone() else {
        panic!("refused: {reply}")
    };
    assert_eq!(reply.code(), ReplyCode::PlanUpdated);
    assert_eq!(previous, summary.id);
    assert!(
        now != 0 && now != summary.id,
        "a moved plan is another registration"
    );
    assert!(
        reply
            .to_string()
            .starts_with(&format!("registration {now:016x}")),
        "{reply}"
    );
    let after = s.on_joints(&sample(&config), 3);
    assert_eq!(after.registration_id, now);
    // The implant site moved with the placement; so did the flange target.
    let d = |a: &PoseRows, b: &PoseRows| {
        pose::translation_distance_mm(&pose::from_rows(a).unwrap(), &pose::from_rows(b).unwrap())
    };
    assert!((d(&after.T_D0_implant, &before.T_D0_implant) - 2.0).abs() < 1e-6);
    assert!((d(&after.T_D0_D6, &before.T_D0_D6) - 2.0).abs() < 1e-6);
    // Saved with the new id and placement; the capture's time is the capture's.
    let saved = dynreg_registration::store::load(&store).unwrap().unwrap();
    assert_eq!((saved.id, saved.captured_unix_s), (now, 1234));
    assert!(saved.T_M6_implant.is_some());
    // A restarted registration resumes the placement and the id.
    let mut restarted = stage(&config, Some(store.clone()));
    assert_eq!(restarted.registration_id(), now);
    let resumed = restarted.on_joints(&sample(&config), 4);
    assert_eq!(resumed.T_D0_D6, after.T_D0_D6);
    // The configured placement back: the original id again.
    let configured = pose::to_rows(&config.cell.T_M6_implant.pose());
    let back = propose_and_accept(&mut s, configured, 0);
    assert!(
        matches!(back, Reply::PlanUpdated { now, .. } if now == summary.id),
        "{back}"
    );
}

#[test]
fn a_plan_before_any_registration_is_taken_and_the_capture_uses_it() {
    let config = config();
    let mut s = stage(&config, None);
    let reply = propose_and_accept(&mut s, moved(&config), 0);
    assert!(
        matches!(
            reply,
            Reply::PlanUpdated {
                previous: 0,
                now: 0,
                ..
            }
        ),
        "{reply}"
    );
    let Reply::Registered(summary) = s.control(&request(ControlOp::Register, None), NOW, 0) else {
        panic!("register refused")
    };
    // Captured relative to the moved implant: the tool stays where it is.
    let t = s.on_joints(&sample(&config), 2);
    assert_eq!(t.registration_id, summary.id);
    let flange = config.robot_chain().fk(&config.robot_home_rad()).unwrap();
    let target = pose::from_rows(&t.T_D0_D6).unwrap();
    assert!(pose::translation_distance_mm(&target, &flange) < 1e-6);
}
