//! Registration: invariance of the tool-in-implant relation under jaw motion, capture then
//! target, ids, bad inputs.
#![allow(non_snake_case)]

mod common;

use common::*;
use dynreg_kinematics::pose::{
    from_rows, from_translation_xyz_fixed_deg, rotation_distance_rad, to_rows,
    translation_distance_mm,
};
use dynreg_kinematics::{Pose, RobotIk};
use dynreg_registration::registration::{PlanStep, Registration, RegistrationError};
use proptest::prelude::*;

/// A robot flange pose near the jaw for the capture (from a robot configuration).
fn robot_pose() -> Pose {
    denso_chain().fk(&[0.1, 0.3, 1.4, 0.2, 0.9, -0.3]).unwrap()
}

fn jaw_q() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-3.0f64..3.0, 6)
}

proptest! {
    #[test]
    fn tool_in_implant_relation_survives_any_jaw_motion(q in jaw_q()) {
        let cell = cell();
        let reg = cell.capture(&Q_JAW, &robot_pose()).unwrap();
        let T_D0_D6_star = cell.flange_target(&reg.T_implant_tool, &q).unwrap();
        let relation = cell.T_D0_implant(&q).unwrap().inverse() * T_D0_D6_star * cell.T_D6_tool;
        prop_assert!(translation_distance_mm(&relation, &reg.T_implant_tool) < 1e-9);
        prop_assert!(rotation_distance_rad(&relation, &reg.T_implant_tool) < 1e-12);
        let again = cell.relation_of(&q, &T_D0_D6_star).unwrap();
        prop_assert!(translation_distance_mm(&again, &reg.T_implant_tool) < 1e-9);
    }

    #[test]
    fn the_target_moves_rigidly_with_the_jaw(q in jaw_q()) {
        // The drill tip target T_D0_D6*·T_D6_tool moves exactly as the implant site does.
        let cell = cell();
        let reg = cell.capture(&Q_JAW, &robot_pose()).unwrap();
        let tool = cell.flange_target(&reg.T_implant_tool, &q).unwrap() * cell.T_D6_tool;
        let motion = cell.T_D0_implant(&q).unwrap() * cell.T_D0_implant(&Q_JAW).unwrap().inverse();
        let expected = motion * robot_pose() * cell.T_D6_tool;
        prop_assert!(translation_distance_mm(&tool, &expected) < 1e-9);
        prop_assert!(rotation_distance_rad(&tool, &expected) < 1e-12);
    }

    #[test]
    fn plan_steps_are_held_in_the_implant_frame(q in jaw_q(), dz in -20.0f64..0.0) {
        // A plan step 'dz along the implant axis' keeps the tool dz from the implant origin.
        let cell = cell();
        let step = PlanStep { T_implant_tool: from_translation_xyz_fixed_deg([0.0, 0.0, dz], [180.0, 0.0, 0.0]) };
        let tool = cell.flange_target(&step.T_implant_tool, &q).unwrap() * cell.T_D6_tool;
        let implant = cell.T_D0_implant(&q).unwrap();
        let tip_in_implant = implant.inverse() * tool;
        prop_assert!((tip_in_implant.translation.vector - nalgebra::Vector3::new(0.0, 0.0, dz)).norm() < 1e-9);
    }
}

#[test]
fn capture_then_target_at_the_capture_pose_returns_the_robot_pose() {
    let cell = cell();
    let actual = robot_pose();
    let reg = cell.capture(&Q_JAW, &actual).unwrap();
    let target = cell.flange_target(&reg.T_implant_tool, &Q_JAW).unwrap();
    assert!(
        translation_distance_mm(&target, &actual) < 1e-9,
        "{}",
        translation_distance_mm(&target, &actual)
    );
    assert!(rotation_distance_rad(&target, &actual) < 1e-12);
}

#[test]
fn target_at_capture_pose_is_reachable_and_solves_to_the_robot_joints() {
    let cell = cell();
    let q_robot = [0.1, 0.3, 1.4, 0.2, 0.9, -0.3];
    let ik = RobotIk::new(denso_chain()).unwrap();
    let reg = cell
        .capture(&Q_JAW, &denso_chain().fk(&q_robot).unwrap())
        .unwrap();
    let target = cell.flange_target(&reg.T_implant_tool, &Q_JAW).unwrap();
    let s = ik.solve_nearest(&target, &q_robot).unwrap();
    for (i, (got, want)) in s.q.iter().zip(q_robot.iter()).enumerate() {
        assert!((got - want).abs() < 1e-9, "joint {}", i + 1);
    }
}

#[test]
fn implant_pose_follows_the_paper_chain() {
    // T_D0_implant = T_D0_M0 · FK_M(q) · T_M6_implant, checked against a hand-built product.
    let cell = cell();
    let fk = microscribe_chain().fk(&Q_JAW).unwrap();
    let expected = cell.T_D0_M0 * fk * cell.T_M6_implant;
    let got = cell.T_D0_implant(&Q_JAW).unwrap();
    assert!(translation_distance_mm(&got, &expected) < 1e-12);
    // And it is not the identity chain by accident: the implant is far from the robot base.
    assert!(got.translation.vector.norm() > 100.0);
}

#[test]
fn id_is_stable_non_zero_and_survives_a_row_round_trip() {
    let cell = cell();
    let reg = cell.capture(&Q_JAW, &robot_pose()).unwrap();
    let id = reg.id();
    assert_ne!(id, 0);
    assert_eq!(id, reg.id());
    let reloaded = Registration {
        T_implant_tool: from_rows(&to_rows(&reg.T_implant_tool)).unwrap(),
    };
    assert_eq!(reloaded.id(), id);
    let other = cell
        .capture(&[0.3, 0.9, -1.1, 0.4, 0.6, 0.1], &robot_pose())
        .unwrap();
    assert_ne!(other.id(), id);
    // A 0.01 mm different relation is a different registration.
    let mut nudged = reg;
    nudged.T_implant_tool.translation.vector[0] += 0.01;
    assert_ne!(nudged.id(), id);
}

#[test]
fn ids_survive_round_trips_for_many_relations() {
    let cell = cell();
    let mut ids = std::collections::HashSet::new();
    for k in 0..200 {
        let q = [0.01 * k as f64, 0.9, -1.1, 0.4, 0.6, 0.1];
        let reg = cell.capture(&q, &robot_pose()).unwrap();
        let reloaded = Registration {
            T_implant_tool: from_rows(&to_rows(&reg.T_implant_tool)).unwrap(),
        };
        assert_eq!(reloaded.id(), reg.id(), "capture {k}");
        ids.insert(reg.id());
    }
    assert_eq!(ids.len(), 200);
}

#[test]
fn bad_inputs_are_named() {
    let cell = cell();
    let mut bad = robot_pose();
    bad.translation.vector[2] = f64::NAN;
    assert_eq!(
        cell.capture(&Q_JAW, &bad).unwrap_err(),
        RegistrationError::NonFinitePose {
            which: "T_D0_D6_actual"
        }
    );
    assert!(matches!(
        cell.capture(&Q_JAW[..5], &robot_pose()),
        Err(RegistrationError::Digitizer(_))
    ));
    let err = cell
        .T_D0_implant(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0])
        .unwrap_err();
    assert!(err.to_string().contains("joint 2"), "{err}");
    assert_eq!(
        cell.flange_target(&bad, &Q_JAW).unwrap_err(),
        RegistrationError::NonFinitePose {
            which: "T_implant_tool"
        }
    );
    let mut broken = cell.clone();
    broken.T_D6_tool.translation.vector[0] = f64::INFINITY;
    assert_eq!(
        broken.capture(&Q_JAW, &robot_pose()).unwrap_err(),
        RegistrationError::NonFinitePose { which: "T_D6_tool" }
    );
    let reg = cell.capture(&Q_JAW, &robot_pose()).unwrap();
    assert_eq!(
        broken
            .flange_target(&reg.T_implant_tool, &Q_JAW)
            .unwrap_err(),
        RegistrationError::NonFinitePose { which: "T_D6_tool" }
    );
}
