//! `calibration-pose`: every refusal is typed; an accepted pose becomes a slow, smooth target
//! under the calibration's own registration id, never a jump, never faster than configured.

use std::path::Path;

use dynreg_config::CellConfig;
use dynreg_kinematics::pose::{self, from_translation_xyz_fixed_deg};
use dynreg_kinematics::{Pose, RobotIk};
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{
    Command, ControlOp, ControlRequest, Feedback, GateState, JointSample, ModelOrigin, ReplyCode,
    TargetFlags,
};
use dynreg_registration::calibration_pose::{CalibrationMotion, MoveLimits, PoseRefusal};
use dynreg_registration::registration::Cell;
use dynreg_registration::reply::Reply;
use dynreg_registration::stage::RegistrationStage;

const MS: u64 = 1_000_000;
const T0: u64 = 10_000 * MS;

fn config() -> CellConfig {
    CellConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml"))
        .unwrap()
}

fn home_flange(c: &CellConfig) -> Pose {
    c.robot_chain().fk(&c.robot_home_rad()).unwrap()
}

/// A stage offering calibration moves, with a joint sample and, unless `no_robot`, the
/// robot's pose at home.
fn stage(c: &CellConfig, no_robot: bool) -> RegistrationStage {
    let cell = Cell {
        digitizer: c.digitizer_chain(),
        T_D0_M0: c.T_D0_M0(),
        T_M6_implant: c.T_M6_implant(),
        T_D6_tool: c.T_D6_tool(),
    };
    let mut s = RegistrationStage::new(cell, vec![], None).unwrap();
    let limits = MoveLimits {
        workspace_min_mm: c.gate.workspace_min_mm,
        workspace_max_mm: c.gate.workspace_max_mm,
        max_move_mm: c.calibration.base.max_move_mm,
        speed_mm_s: c.calibration.base.speed_mm_s,
        speed_deg_s: c.calibration.base.speed_deg_s,
    };
    let ik = RobotIk::new(c.robot_chain()).unwrap();
    s.set_calibration_motion(CalibrationMotion::new(limits, ik, c.robot_home_rad()));
    let mut m = model_from_chain(
        &c.digitizer_chain(),
        c.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    m.header.session = 0;
    s.on_model(&m).unwrap();
    if !no_robot {
        s.on_feedback(&Feedback {
            pose_valid: 1,
            T_D0_D6_actual: pose::to_rows(&home_flange(c)),
            ..Feedback::default()
        });
    }
    s
}

fn sample(c: &CellConfig, seq: u64, t_ns: u64) -> JointSample {
    let q = c.digitizer_home_rad();
    let mut s = JointSample::default();
    s.header.seq = seq;
    s.header.timeline.t_sample_ns = t_ns;
    s.n_joints = q.len() as u32;
    s.q_rad[..q.len()].copy_from_slice(&q);
    s
}

fn pose_request(p: Option<&Pose>) -> ControlRequest {
    let mut r = ControlRequest {
        op: ControlOp::CalibrationPose.code(),
        arg: 1,
        token: 1,
        ..ControlRequest::default()
    };
    if let Some(p) = p {
        r.pose = pose::to_rows(p);
        r.has_pose = 1;
    }
    r
}

fn refusal(reply: Reply) -> PoseRefusal {
    assert_eq!(reply.code(), ReplyCode::PoseRefused, "{reply}");
    match reply {
        Reply::PoseRefused(r) => r,
        other => panic!("not refused: {other}"),
    }
}

#[test]
fn every_unsafe_calibration_pose_is_refused_by_name() {
    let c = config();
    let home = home_flange(&c);
    let shifted = |d: [f64; 3]| from_translation_xyz_fixed_deg(d, [0.0; 3]) * home;
    let mut s = stage(&c, false);
    assert_eq!(
        refusal(s.control(&pose_request(None), T0, 0)),
        PoseRefusal::NoPose
    );
    let mut bad = pose_request(Some(&home));
    bad.pose[0] = 2.0;
    assert!(matches!(
        refusal(s.control(&bad, T0, 0)),
        PoseRefusal::NotRigid(_)
    ));
    // Below the workspace box (the shipped box starts at z = 250 mm).
    let low = shifted([0.0, 0.0, -home.translation.vector.z + 100.0]);
    assert!(matches!(
        refusal(s.control(&pose_request(Some(&low)), T0, 0)),
        PoseRefusal::OutsideWorkspace { .. }
    ));
    // Inside the box but farther than max_move_mm (400 mm).
    let far = from_translation_xyz_fixed_deg([1040.0, 340.0, 890.0], [180.0, 0.0, 0.0]);
    let r = refusal(s.control(&pose_request(Some(&far)), T0, 0));
    assert!(
        matches!(r, PoseRefusal::TooFar { max_mm, .. } if max_mm == 400.0),
        "{r}"
    );
    // No robot pose yet.
    let mut blind = stage(&c, true);
    let near = shifted([20.0, 0.0, 0.0]);
    assert_eq!(
        refusal(blind.control(&pose_request(Some(&near)), T0, 0)),
        PoseRefusal::NoRobotPose
    );
    // The gate tracks a patient's registration: refused, nothing changes.
    s.on_command(
        &Command {
            state: GateState::Tracking.code(),
            registration_id: 0x1234,
            ..Command::default()
        },
        T0,
    );
    let r = refusal(s.control(&pose_request(Some(&near)), T0, 0));
    assert_eq!(
        r,
        PoseRefusal::Tracking {
            armed_registration: 0x1234
        }
    );
    assert_eq!(s.calibration_id(), None);
    // Every refusal's message names it.
    assert!(r.to_string().contains("hold or disarm first"));
}

#[test]
fn an_accepted_pose_is_a_slow_smooth_target_under_its_own_id() {
    let c = config();
    let home = home_flange(&c);
    let goal = from_translation_xyz_fixed_deg([40.0, -30.0, 20.0], [0.0; 3]) * home;
    let mut s = stage(&c, false);
    let reply = s.control(&pose_request(Some(&goal)), T0, 0);
    let Reply::CalibrationMoving(a) = reply else {
        panic!("refused: {reply}");
    };
    assert_eq!(Some(a.id), s.calibration_id());
    assert!((a.distance_mm - 53.85).abs() < 0.01, "{}", a.distance_mm);
    // 2 ms samples over the whole move and a second after.
    let steps = (a.duration_s * 500.0) as u64 + 500;
    let mut last = home;
    let mut peak_mm_s: f64 = 0.0;
    for k in 0..=steps {
        let t = s.on_joints(&sample(&c, k + 1, T0 + k * 2 * MS), T0 + k * 2 * MS);
        assert_eq!(t.registration_id, a.id, "never the patient's registration");
        assert_ne!(t.flags & TargetFlags::REGISTERED.bits(), 0);
        let p = pose::from_rows(&t.T_D0_D6).unwrap();
        let step = pose::translation_distance_mm(&last, &p);
        peak_mm_s = peak_mm_s.max(step / 0.002);
        last = p;
    }
    assert!(
        pose::translation_distance_mm(&last, &goal) < 1e-9,
        "it arrives"
    );
    // Never faster than configured (10 mm/s), so a stylus on the tip is no jaw motion.
    assert!(
        peak_mm_s <= c.calibration.base.speed_mm_s * 1.001,
        "{peak_mm_s} mm/s"
    );
    assert!(
        peak_mm_s > c.calibration.base.speed_mm_s * 0.95,
        "{peak_mm_s} mm/s"
    );
    // Ending returns the targets to the registration in use (none here).
    assert_eq!(
        s.control(
            &ControlRequest {
                arg: 0,
                ..pose_request(None)
            },
            T0,
            0
        ),
        Reply::CalibrationEnded(true)
    );
    let t = s.on_joints(&sample(&c, steps + 2, T0 + (steps + 1) * 2 * MS), 0);
    assert_eq!(t.registration_id, 0);
    assert_eq!(s.calibration_id(), None);
}
