//! The joint generator: still gives constant counts, translations are followed exactly,
//! quantisation is within half a count, noise is seeded, errors are named.

use std::f64::consts::TAU;
use std::path::Path;

use dynreg_config::CellConfig;
use dynreg_kinematics::Pose;
use dynreg_motion::{FollowTask, JointGenerator, MotionError, Profile, apply_offset};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

fn config() -> CellConfig {
    CellConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml"))
        .expect("config/dynreg.toml")
}

fn profile(name: &str) -> Profile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/profiles")
        .join(name);
    Profile::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn parse(text: &str) -> Profile {
    Profile::parse(text, Path::new("p.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn generator_with(profile: Profile, counts_per_rev: &[u32]) -> JointGenerator {
    let c = config();
    JointGenerator::new(
        c.digitizer_chain(),
        counts_per_rev,
        c.T_M6_implant(),
        &c.digitizer_home_rad(),
        profile,
    )
    .expect("generator")
}

fn generator(mut profile: Profile) -> JointGenerator {
    profile.noise_counts = 0.0;
    generator_with(profile, config().counts_per_rev())
}

/// The implant site and stylus axis that the generated (unquantised) joints put the jaw at.
#[allow(non_snake_case)]
fn implant_of(g: &JointGenerator, q: &[f64]) -> (Pose, Vector3<f64>) {
    let T_M0_M6 = g.chain().fk(q).expect("fk");
    let implant = T_M0_M6 * config().T_M6_implant();
    (implant, T_M0_M6.rotation * Vector3::z())
}

#[test]
fn still_profile_gives_constant_counts() {
    let mut g = generator(profile("still.toml"));
    assert_eq!(g.task(), FollowTask::PositionAndStylusAxis);
    let first = g.joints_at(0.0).expect("sample");
    assert_eq!(first.n, 6);
    assert_eq!(first.counts[5], 0, "no encoder on the stylus tip row");
    assert!(first.counts[..5].iter().any(|&c| c != 0));
    for i in 1..500 {
        let r = g.joints_at(i as f64 * 0.002).expect("sample");
        assert_eq!(r.counts, first.counts, "sample {i}");
    }
    // The home joints are what the encoders read, to within half a count.
    let home = config().digitizer_home_rad();
    for (j, &cpr) in config().counts_per_rev().iter().enumerate() {
        if cpr > 0 {
            let exact = home[j] * f64::from(cpr) / TAU;
            assert!((exact - first.counts[j] as f64).abs() <= 0.5);
        }
    }
}

/// Follows `p` for `seconds` at 50 Hz (the warm start then bridges 20 ms steps; the
/// acquisition's 2 ms steps are easier) and returns the worst implant-site position error (mm)
/// and the worst stylus-axis error (rad) of the unquantised joints.
fn follow_errors(p: Profile, seconds: f64) -> (f64, f64) {
    let mut g = generator(p);
    let home_axis = implant_of(&g, &config().digitizer_home_rad()).1;
    let (mut worst_mm, mut worst_rad) = (0.0f64, 0.0f64);
    let steps = (seconds * 50.0) as usize;
    for i in 0..=steps {
        let t = i as f64 * 0.02;
        let r = g.joints_at(t).unwrap_or_else(|e| panic!("{e}"));
        let (implant, axis) = implant_of(&g, &r.q_rad[..r.n]);
        let target = g.T_M0_implant_at(t);
        worst_mm = worst_mm.max((implant.translation.vector - target.translation.vector).norm());
        // Translations keep the stylus direction; rotations turn it with the jaw.
        let target_axis = g.profile().jaw_offset(t).rotation * home_axis;
        worst_rad = worst_rad.max((axis - target_axis).norm());
    }
    (worst_mm, worst_rad)
}

#[test]
fn translations_are_followed_exactly() {
    for name in ["slow-drift.toml", "jerk.toml"] {
        let (mm, rad) = follow_errors(profile(name), 12.0);
        assert!(mm < 1e-6, "{name}: implant site off by {mm:e} mm");
        assert!(rad < 1e-9, "{name}: stylus axis off by {rad:e} rad");
    }
    let xyz = parse(
        "[[motion.sinusoid.axes]]\naxis = \"x\"\namplitude = 15.0\nfrequency_hz = 0.5\n\
         [[motion.sinusoid.axes]]\naxis = \"y\"\namplitude = 15.0\nfrequency_hz = 0.3\n\
         [[motion.sinusoid.axes]]\naxis = \"z\"\namplitude = 10.0\nfrequency_hz = 0.7\n",
    );
    let (mm, rad) = follow_errors(xyz, 4.0);
    assert!(
        mm < 1e-6 && rad < 1e-9,
        "sinusoid xyz: {mm:e} mm, {rad:e} rad"
    );
}

#[test]
fn tilts_are_followed_in_position_and_stylus_direction() {
    // Rotations about horizontal axes through the implant site tilt the (vertical) stylus:
    // five encoders follow the site and the stylus direction.
    for name in ["sinusoid.toml", "keyframes.toml", "tremor.toml"] {
        let (mm, rad) = follow_errors(profile(name), 6.0);
        assert!(mm < 1e-6, "{name}: implant site off by {mm:e} mm");
        assert!(rad < 1e-9, "{name}: stylus axis off by {rad:e} rad");
    }
}

#[test]
fn rotation_about_the_stylus_axis_is_not_seen_with_five_encoders() {
    // At home the stylus is vertical; a turn about the vertical through the implant site
    // keeps the site and the stylus direction, so the encoders read nothing.
    let mut g = generator(parse(
        "[[motion.sinusoid.axes]]\naxis = \"rz\"\namplitude = 10.0\nfrequency_hz = 1.0\n",
    ));
    // (The nominal table's stylus is 0.14 degrees off vertical, so a turn about the vertical
    // tilts it a little: the joints move by that, not by the 10 degree turn.)
    let first = g.joints_at(0.0).expect("sample");
    let turned = g.joints_at(0.25).expect("sample"); // 10 degrees
    for j in 0..5 {
        let moved = (turned.q_rad[j] - first.q_rad[j]).abs();
        assert!(
            moved < 2e-3,
            "joint {} moved {moved} rad for a turn about the stylus",
            j + 1
        );
        assert!((turned.counts[j] - first.counts[j]).abs() <= 2);
    }
    // With a sixth encoder the full pose is followed, twist included.
    let mut cpr = config().counts_per_rev().to_vec();
    cpr[5] = 4096;
    let mut g6 = generator_with(
        parse("[[motion.sinusoid.axes]]\naxis = \"rz\"\namplitude = 10.0\nfrequency_hz = 1.0\n"),
        &cpr,
    );
    assert_eq!(g6.task(), FollowTask::FullPose);
    let r = g6.joints_at(0.25).expect("sample");
    let (implant, _) = implant_of(&g6, &r.q_rad[..r.n]);
    let target = g6.T_M0_implant_at(0.25);
    assert!((implant.translation.vector - target.translation.vector).norm() < 1e-6);
    assert!(implant.rotation.angle_to(&target.rotation) < 1e-9);
    assert_ne!(r.counts[5], 0);
}

#[test]
fn six_encoders_follow_every_motion_in_full() {
    let mut cpr = config().counts_per_rev().to_vec();
    cpr[5] = 4096;
    for name in ["sinusoid.toml", "keyframes.toml", "slow-drift.toml"] {
        let mut p = profile(name);
        p.noise_counts = 0.0;
        let mut g = generator_with(p, &cpr);
        for i in 0..=300 {
            let t = i as f64 * 0.02;
            let r = g.joints_at(t).unwrap_or_else(|e| panic!("{name}: {e}"));
            let (implant, _) = implant_of(&g, &r.q_rad[..r.n]);
            let target = g.T_M0_implant_at(t);
            let mm = (implant.translation.vector - target.translation.vector).norm();
            let rad = implant.rotation.angle_to(&target.rotation);
            assert!(
                mm < 1e-6 && rad < 1e-9,
                "{name} t = {t}: {mm:e} mm, {rad:e} rad"
            );
        }
    }
}

#[test]
fn quantisation_is_within_half_a_count() {
    let mut g = generator(profile("sinusoid.toml"));
    let cpr = config().counts_per_rev().to_vec();
    for i in 0..400 {
        let r = g.joints_at(i as f64 * 0.01).expect("sample");
        for (j, &cpr_j) in cpr.iter().enumerate().take(r.n) {
            if cpr_j == 0 {
                assert_eq!(r.counts[j], 0);
                continue;
            }
            let exact = r.q_rad[j] * f64::from(cpr_j) / TAU;
            assert!(
                (exact - r.counts[j] as f64).abs() <= 0.5,
                "joint {j}: {exact} vs {}",
                r.counts[j]
            );
            let read = g.angles_from_counts(&r.counts)[j];
            assert!((read - r.q_rad[j]).abs() <= 0.5 * TAU / f64::from(cpr_j) + 1e-15);
        }
    }
}

#[test]
fn noise_is_seeded_and_of_the_configured_size() {
    let mut p = profile("still.toml");
    p.noise_counts = 2.0;
    p.seed = 11;
    let cpr = config().counts_per_rev().to_vec();
    let mut a = generator_with(p.clone(), &cpr);
    let mut b = generator_with(p.clone(), &cpr);
    let mut quiet = generator(p.clone());
    let exact = quiet.joints_at(0.0).expect("sample");
    let n = 4000;
    let mut sum_sq = 0.0;
    for i in 0..n {
        let t = i as f64 * 0.002;
        let ra = a.joints_at(t).expect("sample");
        assert_eq!(
            ra.counts,
            b.joints_at(t).expect("sample").counts,
            "same seed, same noise"
        );
        let d = (ra.counts[0] - exact.counts[0]) as f64;
        sum_sq += d * d;
        assert_eq!(ra.q_rad, exact.q_rad, "noise is on the counts only");
    }
    let rms = (sum_sq / n as f64).sqrt();
    // Rounding adds 1/12 count² of variance to the 4 count² of noise.
    assert!(
        (rms - (4.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.15,
        "rms {rms}"
    );
    p.seed = 12;
    let mut c = generator_with(p, &cpr);
    let differs = (0..50).any(|i| {
        let t = i as f64 * 0.002;
        c.joints_at(t).expect("c").counts
            != generator_with(profile_with_noise(11), &cpr)
                .joints_at(t)
                .expect("d")
                .counts
    });
    assert!(differs);
}

fn profile_with_noise(seed: u64) -> Profile {
    let mut p = profile("still.toml");
    p.noise_counts = 2.0;
    p.seed = seed;
    p
}

#[test]
fn an_unreachable_jaw_is_an_error_and_the_generator_recovers() {
    // The jaw leaps 2 m away at t = 1 s, for 1 s.
    let p = parse(
        "[motion.keyframes]\ninterpolation = \"linear\"\n\
         [[motion.keyframes.frames]]\nt_s = 0.0\ntranslation_mm = [0, 0, 0]\n\
         [[motion.keyframes.frames]]\nt_s = 0.999\ntranslation_mm = [0, 0, 0]\n\
         [[motion.keyframes.frames]]\nt_s = 1.0\ntranslation_mm = [0, 0, 450]\n\
         [[motion.keyframes.frames]]\nt_s = 2.0\ntranslation_mm = [0, 0, 450]\n\
         [[motion.keyframes.frames]]\nt_s = 2.001\ntranslation_mm = [0, 0, 0]\n",
    );
    let mut g = generator(p);
    let home = g.joints_at(0.0).expect("home");
    // 450 mm straight up with the stylus vertical is beyond this arm's reach.
    match g.joints_at(1.5) {
        Err(MotionError::NotFollowed {
            t_s, residual_mm, ..
        }) => {
            assert_eq!(t_s, 1.5);
            assert!(residual_mm > 1.0);
        }
        other => panic!("expected NotFollowed, got {other:?}"),
    }
    let back = g.joints_at(3.0).expect("back home");
    assert_eq!(back.counts, home.counts);
}

#[test]
fn bad_inputs_are_named() {
    let c = config();
    let chain = c.digitizer_chain();
    let home = c.digitizer_home_rad();
    let implant = c.T_M6_implant();
    let e = JointGenerator::new(chain.clone(), &[16384; 5], implant, &home, Profile::still())
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "counts_per_rev: expected 6 values (one per joint), got 5"
    );
    let e = JointGenerator::new(
        chain.clone(),
        c.counts_per_rev(),
        implant,
        &home[..4],
        Profile::still(),
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "home: expected 6 values (one per joint), got 4"
    );
    let e = JointGenerator::new(
        chain.clone(),
        &[16384, 16384, 0, 0, 0, 0],
        implant,
        &home,
        Profile::still(),
    )
    .unwrap_err();
    assert_eq!(e, MotionError::TooFewEncoders { encoded: 2 });
    let mut nan_home = home.clone();
    nan_home[3] = f64::NAN;
    let e = JointGenerator::new(
        chain.clone(),
        c.counts_per_rev(),
        implant,
        &nan_home,
        Profile::still(),
    )
    .unwrap_err();
    assert!(
        e.to_string().starts_with("home joint 4 is not finite"),
        "{e}"
    );
    let mut noisy = Profile::still();
    noisy.noise_counts = -1.0;
    let e =
        JointGenerator::new(chain.clone(), c.counts_per_rev(), implant, &home, noisy).unwrap_err();
    assert_eq!(e, MotionError::BadNoise { value: -1.0 });
    let mut g = JointGenerator::new(chain, c.counts_per_rev(), implant, &home, Profile::still())
        .expect("ok");
    assert_eq!(
        g.joints_at(f64::NAN).unwrap_err().to_string(),
        "sample time is not finite (NaN)"
    );
}

#[test]
fn position_only_with_four_encoders() {
    let mut g = generator_with(
        parse("[motion.drift]\nvelocity_mm_s = [3, -2, 1]"),
        &[16384, 16384, 8192, 4096, 0, 0],
    );
    assert_eq!(g.task(), FollowTask::Position);
    for i in 0..200 {
        let t = i as f64 * 0.01;
        let r = g.joints_at(t).expect("sample");
        let (implant, _) = implant_of(&g, &r.q_rad[..r.n]);
        let target = g.T_M0_implant_at(t);
        assert!((implant.translation.vector - target.translation.vector).norm() < 1e-6);
    }
}

#[test]
fn apply_offset_rotates_about_the_frame_origin() {
    let home = Pose::translation(100.0, 0.0, 0.0);
    let quarter = Pose::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, 5.0),
        nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    let moved = apply_offset(&quarter, &home);
    // The origin (implant site) only translates; a point 10 mm along x turns about it.
    assert!((moved.translation.vector - Vector3::new(100.0, 0.0, 5.0)).norm() < 1e-12);
    let p = moved * Point3::new(10.0, 0.0, 0.0);
    assert!((p.coords - Vector3::new(100.0, 10.0, 5.0)).norm() < 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Any jaw translation within ±30 mm (reached by a 1 s drift) is followed exactly.
    #[test]
    fn random_translations_are_followed(x in -30.0..30.0f64, y in -30.0..30.0f64, z in -30.0..30.0f64) {
        let p = parse(&format!("[motion.drift]\nvelocity_mm_s = [{x}, {y}, {z}]\nstop_after_s = 1.0"));
        let mut g = generator(p);
        for t in [0.25, 0.5, 1.0] {
            let r = g.joints_at(t).expect("followed");
            let (implant, _) = implant_of(&g, &r.q_rad[..r.n]);
            let target = g.T_M0_implant_at(t);
            prop_assert!((implant.translation.vector - target.translation.vector).norm() < 1e-6);
        }
    }
}
