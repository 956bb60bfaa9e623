//! `RobotIk::solve_nearest_in_branch` (the gate's held-branch check, solved without the
//! branches that cannot be nearest) against the rule it stands for: the nearest solution
//! overall, and only if it lies in the held branch. Random poses and seeds, near the wrist,
//! elbow and shoulder singularities, at and beyond the joint limits, not finite.

mod common;

use common::*;
use dynreg_kinematics::{IkSolution, Pose, RobotIk};
use proptest::prelude::*;

fn ik() -> RobotIk {
    RobotIk::new(denso_chain()).expect("supported geometry")
}

/// The rule, by the full solve: the nearest solution within limits, if in `branch`.
fn rule(ik: &RobotIk, p: &Pose, seed: &[f64; 6], branch: i32) -> Option<IkSolution> {
    ik.solve_nearest(p, seed)
        .ok()
        .filter(|s| s.fig & 7 == branch & 7)
}

fn assert_same(ik: &RobotIk, p: &Pose, seed: &[f64; 6], branch: i32) -> Option<IkSolution> {
    let fast = ik.solve_nearest_in_branch(p, seed, branch);
    let full = rule(ik, p, seed, branch);
    assert_eq!(fast, full, "pose {p:?} seed {seed:?} branch {branch}");
    fast
}

/// J3 with the elbow stretched (θ3 − φ = 0 on the VM-60B1).
fn stretched_j3() -> f64 {
    -std::f64::consts::FRAC_PI_2 - (-590.0f64).atan2(-100.0)
}

/// Joints anywhere, limits or not (the VM-60B1's are about ±170, −90..135, −80..168, ±185,
/// ±120, ±360 degrees).
fn joints_wide() -> impl Strategy<Value = [f64; 6]> {
    [
        -200.0f64..200.0,
        -120.0f64..160.0,
        -100.0f64..190.0,
        -220.0f64..220.0,
        -150.0f64..150.0,
        -400.0f64..400.0,
    ]
    .prop_map(|q| q.map(f64::to_radians))
}

/// How the pose's joints are bent toward a singularity.
#[derive(Debug, Clone, Copy)]
enum Bend {
    None,
    /// J5 set to this value (rad): 0 is the wrist singularity.
    Wrist(f64),
    /// The elbow stretched, plus this (rad).
    Elbow(f64),
}

fn bend() -> impl Strategy<Value = Bend> {
    prop_oneof![
        2 => Just(Bend::None),
        1 => prop_oneof![Just(0.0), Just(1e-12), Just(-1e-10), Just(1e-7), -1e-3f64..1e-3]
            .prop_map(Bend::Wrist),
        1 => prop_oneof![Just(0.0), Just(1e-9), -1e-3f64..1e-3].prop_map(Bend::Elbow),
    ]
}

/// How the seed relates to the pose's joints.
#[derive(Debug, Clone, Copy)]
enum SeedFrom {
    /// The pose's joints moved a little (the gate's case: the last safe joints).
    Near([f64; 6]),
    /// Unrelated joints.
    Far([f64; 6]),
    /// The pose's joints with J5 mirrored (the wrist seen from the other side).
    MirroredWrist,
    /// The pose's joints with one joint on a limit (±170° J1, ±185° J4, ±360° J6).
    OnLimit(usize, bool),
}

fn seed_from() -> impl Strategy<Value = SeedFrom> {
    prop_oneof![
        4 => prop::array::uniform6(-0.05f64..0.05).prop_map(SeedFrom::Near),
        2 => joints_wide().prop_map(SeedFrom::Far),
        1 => Just(SeedFrom::MirroredWrist),
        1 => (prop_oneof![Just(0usize), Just(3), Just(5)], any::<bool>())
            .prop_map(|(j, up)| SeedFrom::OnLimit(j, up)),
    ]
}

fn build(q: [f64; 6], bend: Bend, from: SeedFrom) -> (Pose, [f64; 6]) {
    let mut q = q;
    match bend {
        Bend::None => {}
        Bend::Wrist(j5) => q[4] = j5,
        Bend::Elbow(d) => q[2] = stretched_j3() + d,
    }
    let p = denso_chain().fk(&q).expect("finite joints");
    let seed = match from {
        SeedFrom::Near(d) => std::array::from_fn(|i| q[i] + d[i]),
        SeedFrom::Far(s) => s,
        SeedFrom::MirroredWrist => {
            let mut s = q;
            s[4] = -s[4];
            s
        }
        SeedFrom::OnLimit(j, up) => {
            let limit = [170.0f64, 0.0, 0.0, 185.0, 0.0, 360.0][j].to_radians();
            let mut s = q;
            s[j] = if up { limit } else { -limit };
            s
        }
    };
    (p, seed)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn equals_the_nearest_overall_in_the_held_branch(
        q in joints_wide(),
        bend in bend(),
        from in seed_from(),
        branch in 0i32..8,
        held_is_nearest in any::<bool>(),
    ) {
        let ik = ik();
        let (p, seed) = build(q, bend, from);
        // Half the cases hold the nearest solution's own branch (the gate's usual case).
        let branch = match ik.solve_nearest(&p, &seed) {
            Ok(s) if held_is_nearest => s.fig & 7,
            _ => branch,
        };
        assert_same(&ik, &p, &seed, branch);
    }

    #[test]
    fn equals_the_rule_for_poses_off_the_arm(
        q in joints_wide(),
        from in seed_from(),
        shift in prop::array::uniform3(-400.0f64..400.0),
        branch in 0i32..64,
    ) {
        // Poses moved off the solved ones: beyond reach, inside the folded arm, anywhere.
        let ik = ik();
        let (p, seed) = build(q, Bend::None, from);
        let p = Pose::translation(shift[0], shift[1], shift[2]) * p;
        assert_same(&ik, &p, &seed, branch);
    }
}

#[test]
fn decides_as_the_rule_over_a_sweep_and_finds_both_answers() {
    let ik = ik();
    let (mut some, mut none) = (0, 0);
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = |lo: f64, hi: f64| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        lo + (hi - lo) * (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..3000 {
        let q: [f64; 6] = [
            uniform(-170.0, 170.0),
            uniform(-90.0, 135.0),
            uniform(-80.0, 168.0),
            uniform(-185.0, 185.0),
            uniform(-120.0, 120.0),
            uniform(-360.0, 360.0),
        ]
        .map(f64::to_radians);
        let p = denso_chain().fk(&q).expect("finite joints");
        let seed: [f64; 6] = std::array::from_fn(|i| q[i] + uniform(-0.3, 0.3));
        for branch in 0..8 {
            match assert_same(&ik, &p, &seed, branch) {
                Some(_) => some += 1,
                None => none += 1,
            }
        }
    }
    // Each pose has one nearest branch: about one answer in eight is a solution.
    assert!(some > 2000 && none > 15000, "{some} solutions, {none} none");
}

#[test]
fn a_reachable_held_branch_is_refused_when_another_is_nearer() {
    // The wrist just through its singularity: the seed has J5 = +0.5° (FLIP), the pose
    // J5 = −0.5°. Its nearest solution is the NONFLIP one a degree away; the FLIP branch
    // also reaches the pose within limits, with J4 and J6 half a turn away. Solving only
    // the held branch would accept that half turn; the rule refuses it.
    let ik = ik();
    let seed = [20.0, 30.0, 60.0, 40.0, 0.5, -30.0].map(f64::to_radians);
    let mut q = seed;
    q[4] = -q[4];
    let p = denso_chain().fk(&q).expect("finite joints");
    let held = ik.fig_of(&seed) & 7;
    let in_held = ik
        .solve_fig(&p, held, &seed)
        .expect("the held branch reaches it");
    assert!(in_held.within_limits);
    assert!((in_held.q[3] - seed[3]).abs() > 3.0, "J4 turns half a turn");
    assert_eq!(ik.solve_nearest_in_branch(&p, &seed, held), None);
    let nearest = ik.solve_nearest(&p, &seed).expect("reachable");
    assert_ne!(nearest.fig & 7, held);
    assert_eq!(
        ik.solve_nearest_in_branch(&p, &seed, nearest.fig & 7),
        Some(nearest)
    );
}

#[test]
fn refused_inputs_give_none_as_the_rule_does() {
    let ik = ik();
    let q = [0.3, 0.2, 1.0, -0.4, 0.6, 0.7];
    let p = denso_chain().fk(&q).expect("finite joints");
    let fig = ik.fig_of(&q) & 7;
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for j in 0..6 {
            let mut seed = q;
            seed[j] = bad;
            assert_eq!(assert_same(&ik, &p, &seed, fig), None);
        }
        let mut broken = p;
        broken.translation.vector[1] = bad;
        assert_eq!(assert_same(&ik, &broken, &q, fig), None);
        let mut broken = p;
        broken.rotation =
            nalgebra::Unit::new_unchecked(nalgebra::Quaternion::new(bad, 0.0, 0.0, 0.0));
        assert_eq!(assert_same(&ik, &broken, &q, fig), None);
    }
    // Seeds that are finite but absurd: every distance overflows to infinity.
    for huge in [1e6, 1e150, 1e300, -1e308] {
        for b in 0..8 {
            assert_same(&ik, &p, &[huge; 6], b);
        }
    }
    // Unreachable: beyond reach, inside the folded arm.
    for far in [
        Pose::translation(3000.0, 0.0, 500.0),
        Pose::translation(0.0, 0.0, 475.0),
    ] {
        for b in 0..8 {
            assert_eq!(assert_same(&ik, &far, &q, b), None);
        }
    }
}
