//! Forward kinematics: hand-checked values (docs/frames.md, "The robot chain") and agreement
//! with an independent modified-DH implementation under proptest.

mod common;

use approx::assert_relative_eq;
use common::*;
use dynreg_kinematics::angles::xyz_fixed_from_rotation;
use proptest::prelude::*;

#[test]
fn paper_table_at_zero_is_600_0_1065_identity() {
    let p = paper_chain().fk(&[0.0; 6]).unwrap();
    let t = p.translation.vector;
    assert_relative_eq!(t[0], 600.0, epsilon = 1e-9);
    assert_relative_eq!(t[1], 0.0, epsilon = 1e-9);
    assert_relative_eq!(t[2], 1065.0, epsilon = 1e-9);
    assert!(
        p.rotation.angle() < 1e-12,
        "rotation should be identity, angle {}",
        p.rotation.angle()
    );
}

#[test]
fn paper_table_at_10_to_60_deg_matches_toolbox() {
    let theta: Vec<f64> = [10.0f64, 20.0, 30.0, 40.0, 50.0, 60.0]
        .iter()
        .map(|d| d.to_radians())
        .collect();
    let p = paper_chain().fk_theta(&theta).unwrap();
    let expected: M4 = [
        [-0.636562, 0.022716, -0.770891, 150.079955],
        [0.771180, 0.029596, -0.635929, 26.463145],
        [0.008369, -0.999304, -0.036357, 955.490720],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let (rot, tr) = max_diff(&p, &expected);
    assert!(rot < 1e-5, "rotation differs by {rot}");
    assert!(tr < 1e-5, "translation differs by {tr} mm");
    let a = xyz_fixed_from_rotation(&p.rotation.to_rotation_matrix());
    assert_relative_eq!(a[0].to_degrees(), -92.083659, epsilon = 1e-5);
    assert_relative_eq!(a[1].to_degrees(), -0.479531, epsilon = 1e-5);
    assert_relative_eq!(a[2].to_degrees(), 129.537598, epsilon = 1e-5);
}

#[test]
fn denso_mapping_reproduces_paper_theta() {
    // J = (J1, 90 - θ2, -90 - θ3, θ4, -θ5, θ6) must give the same pose as the raw θ.
    let th = [10.0f64, 20.0, 30.0, 40.0, 50.0, 60.0];
    let j = [th[0], 90.0 - th[1], -90.0 - th[2], th[3], -th[4], th[5]].map(f64::to_radians);
    let a = denso_chain().fk(&j).unwrap();
    let b = paper_chain().fk_theta(&th.map(f64::to_radians)).unwrap();
    assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
    assert!(dynreg_kinematics::pose::rotation_distance_rad(&a, &b) < 1e-12);
}

#[test]
fn fk_rows_and_frames_agree_with_fk() {
    let c = microscribe_chain();
    let q = [0.3, -0.2, 1.1, 0.4, -0.7, 0.0];
    let p = c.fk(&q).unwrap();
    let rows = c.fk_rows(&q).unwrap();
    assert_eq!(rows.len(), 12);
    let from = dynreg_kinematics::pose::from_rows(&rows).unwrap();
    assert!((from.translation.vector - p.translation.vector).norm() < 1e-12);
    let frames = c.fk_frames(&q).unwrap();
    assert_eq!(frames.len(), 6);
    assert!((frames[5].translation.vector - p.translation.vector).norm() < 1e-12);
}

fn joint_vec() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-7.0f64..7.0, 6)
}

proptest! {
    #[test]
    fn denso_chain_agrees_with_independent_reference(q in joint_vec()) {
        let c = denso_chain();
        let (rot, tr) = max_diff(&c.fk(&q).unwrap(), &reference_fk(&reference_rows(&c), &q));
        prop_assert!(tr < 1e-6, "translation differs by {} mm", tr);
        prop_assert!(rot < 1e-9, "rotation differs by {}", rot);
    }

    #[test]
    fn microscribe_chain_with_beta_agrees_with_independent_reference(q in joint_vec()) {
        let c = microscribe_chain();
        let (rot, tr) = max_diff(&c.fk(&q).unwrap(), &reference_fk(&reference_rows(&c), &q));
        prop_assert!(tr < 1e-6, "translation differs by {} mm", tr);
        prop_assert!(rot < 1e-9, "rotation differs by {}", rot);
    }

    #[test]
    fn every_frame_agrees_with_reference_prefix(q in joint_vec()) {
        let c = microscribe_chain();
        let rows = reference_rows(&c);
        let frames = c.fk_frames(&q).unwrap();
        for i in 0..6 {
            let (rot, tr) = max_diff(&frames[i], &reference_fk(&rows[..=i], &q[..=i]));
            prop_assert!(tr < 1e-6 && rot < 1e-9, "frame {} differs: {} mm, {}", i + 1, tr, rot);
        }
    }
}
