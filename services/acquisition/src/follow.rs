//! The simulated digitizer's follow mode, for base calibration (`dynreg calibrate base`): the
//! stylus tip follows the robot's actual tool tip, read from `<i>/feedback`
//! (`T_D0_D6_actual · T_D6_tool`), mapped into the digitizer's base by a **true**
//! `T_D0_M0` given to the simulation (the one the calibration must recover, not the
//! configured nominal one), solved to digitizer joints by the chain's numeric inverse
//! kinematics for the tip position only, with Gaussian point noise and quantised to encoder
//! counts like the `sim` source.
//!
//! When the robot's tip has been still for `still_ms` the simulated operator presses the
//! button (bit 0 of `JointSample.buttons`, as the MicroScribe reports its first button) and
//! holds it until the tip moves. Missing, invalid, non-finite, future or stale feedback gives
//! samples flagged `device-stale` that repeat the last good joints, never a made-up pose.
//!
//! The point noise is one offset per touch (a point's localisation error), not per sample:
//! a new offset is drawn when the robot starts to move and blended in at a bounded rate, so
//! the jaw the gate watches never jumps by the noise, and the button is pressed only once
//! the new offset is fully in.

use std::f64::consts::TAU;

use dynreg_kinematics::{Chain, Pose};
use dynreg_messages::{Feedback, JointSample, MAX_JOINTS, SampleQuality, Source};
use dynreg_runtime::{PeriodicClock, now_ns};
use nalgebra::{Matrix3, Point3, Vector3};

use crate::{SampleSource, SourceError};

/// The button bit pressed when the robot's tip is still.
pub const BUTTON: u32 = 0x1;

/// How the simulated stylus follows the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_snake_case)]
pub struct FollowOptions {
    /// The true digitizer base in the robot base (differs from the configured nominal one).
    pub T_D0_M0_true: Pose,
    /// The drill tip in the robot's wrist frame (the point the stylus touches).
    pub T_D6_tool: Pose,
    /// Standard deviation of the point noise per axis, mm.
    pub noise_mm: f64,
    /// Seed of the noise stream.
    pub seed: u64,
    /// Feedback older than this is stale, ms.
    pub stale_ms: u64,
    /// The tip is still while it stays within this distance, mm ...
    pub still_mm: f64,
    /// ... for this long before the button is pressed, ms.
    pub still_ms: u64,
    /// The largest rate the point noise offset changes at, mm/s (below the gate's
    /// jaw-motion threshold by far).
    pub noise_rate_mm_s: f64,
}

impl FollowOptions {
    /// The defaults (0.05 mm noise, 200 ms stale, still 0.02 mm for 300 ms) around a true
    /// `T_D0_M0` and the tool.
    #[allow(non_snake_case)]
    pub fn new(T_D0_M0_true: Pose, T_D6_tool: Pose) -> Self {
        Self {
            T_D0_M0_true,
            T_D6_tool,
            noise_mm: 0.05,
            seed: 0x5eed_f011_0e00_0001,
            stale_ms: 200,
            still_mm: 0.02,
            still_ms: 300,
            noise_rate_mm_s: 2.0,
        }
    }
}

/// The pure part: feedback and time in, one joint sample out.
#[derive(Debug, Clone)]
#[allow(non_snake_case)]
pub struct Follower {
    chain: Chain,
    counts_per_rev: Vec<u32>,
    home: Vec<f64>,
    opts: FollowOptions,
    /// The joints of the last good solve (the home pose before the first); `touch.rs` sets
    /// them as the start of its own solves.
    pub(crate) q: Vec<f64>,
    /// The newest valid feedback: its time and the tool tip in D0.
    tip_D0: Option<(u64, Point3<f64>)>,
    /// Where the tip came to rest and since when (feedback time).
    anchor: Option<(Point3<f64>, u64)>,
    /// Whether the last sample had the tip still (pressed).
    was_still: bool,
    noise_target: Vector3<f64>,
    noise: Vector3<f64>,
    last_ns: Option<u64>,
    rng: u64,
}

impl Follower {
    /// A follower for the digitizer `chain` with its encoders' counts per revolution (0 = no
    /// encoder: that joint holds its `home` value).
    pub fn new(
        chain: Chain,
        counts_per_rev: &[u32],
        home: &[f64],
        opts: FollowOptions,
    ) -> Result<Self, SourceError> {
        let n = chain.n_joints();
        if n > MAX_JOINTS || counts_per_rev.len() != n || home.len() != n {
            return Err(SourceError::Setup(format!(
                "follow: a chain of {n} joints with {} counts-per-rev and {} home entries (at most {MAX_JOINTS})",
                counts_per_rev.len(),
                home.len()
            )));
        }
        if !counts_per_rev.iter().any(|&c| c > 0) {
            return Err(SourceError::Setup(
                "follow: the digitizer has no joint with an encoder".into(),
            ));
        }
        if !(opts.noise_mm.is_finite() && opts.noise_mm >= 0.0) {
            return Err(SourceError::Setup(format!(
                "follow: point noise {} mm: expected a finite value ≥ 0",
                opts.noise_mm
            )));
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(opts.still_mm) || !positive(opts.noise_rate_mm_s) {
            return Err(SourceError::Setup(
                "follow: still_mm and noise_rate_mm_s must be positive".into(),
            ));
        }
        let mut follower = Self {
            chain,
            counts_per_rev: counts_per_rev.to_vec(),
            home: home.to_vec(),
            opts,
            q: home.to_vec(),
            tip_D0: None,
            anchor: None,
            was_still: false,
            noise_target: Vector3::zeros(),
            noise: Vector3::zeros(),
            last_ns: None,
            rng: opts.seed,
        };
        follower.noise_target = follower.draw_noise();
        follower.noise = follower.noise_target;
        Ok(follower)
    }

    /// Takes a feedback message; an invalid one (no pose, a non-rigid or non-finite pose, an
    /// older stamp) is ignored, so the samples go stale if nothing better comes.
    #[allow(non_snake_case)]
    pub fn feedback(&mut self, fb: &Feedback) {
        if fb.pose_valid == 0 {
            return;
        }
        if let Some((t, _)) = self.tip_D0
            && fb.t_feedback_ns <= t
        {
            return;
        }
        let Ok(T_D0_D6) = dynreg_kinematics::pose::from_rows(&fb.T_D0_D6_actual) else {
            return;
        };
        let tip = T_D0_D6 * self.opts.T_D6_tool * Point3::origin();
        if tip.coords.iter().all(|v| v.is_finite()) {
            self.tip_D0 = Some((fb.t_feedback_ns, tip));
        }
    }

    /// The sample at `now_ns`.
    #[allow(non_snake_case)]
    pub fn sample(&mut self, now_ns: u64) -> JointSample {
        let dt_s = self
            .last_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
        self.last_ns = Some(now_ns);
        let stale_ns = self.opts.stale_ms * 1_000_000;
        // A stamp from the future is as wrong as an old one.
        let fresh = self.tip_D0.filter(|&(t, _)| {
            t <= now_ns.saturating_add(1_000_000) && now_ns.saturating_sub(t) <= stale_ns
        });
        let Some((t_fb, tip_D0)) = fresh else {
            self.anchor = None;
            self.was_still = false;
            return self.reading(SampleQuality::DEVICE_STALE.0, 0);
        };
        // Still: the tip stayed within still_mm of where it came to rest, for still_ms.
        let moved = self
            .anchor
            .is_none_or(|(p, _)| (tip_D0 - p).norm() > self.opts.still_mm);
        if moved {
            if self.was_still || self.anchor.is_none() {
                // A new touch begins: its localisation error, blended in while moving.
                self.noise_target = self.draw_noise();
            }
            self.anchor = Some((tip_D0, t_fb));
        }
        let step = self.opts.noise_rate_mm_s * dt_s;
        let d = self.noise_target - self.noise;
        self.noise = if d.norm() <= step {
            self.noise_target
        } else {
            self.noise + d * (step / d.norm())
        };
        let still = self
            .anchor
            .is_some_and(|(_, t0)| t_fb.saturating_sub(t0) >= self.opts.still_ms * 1_000_000)
            && self.noise == self.noise_target;
        self.was_still = still;
        let tip_M0 = self.opts.T_D0_M0_true.inverse() * tip_D0 + self.noise;
        match self.solve(&tip_M0) {
            Some(q) => {
                self.q = q;
                self.reading(0, if still { BUTTON } else { 0 })
            }
            // Out of the arm's reach: the last good joints, flagged, no press.
            None => self.reading(SampleQuality::OUT_OF_RANGE.0, 0),
        }
    }

    /// The exact joints of the last good solve (before quantisation).
    pub fn exact_joints(&self) -> &[f64] {
        &self.q
    }

    /// The joints reaching `tip_M0` with the table's tip, from the last solve: damped least
    /// squares on the position rows of the Jacobian, encoded joints only, within the joint
    /// limits, to 1e-6 mm.
    #[allow(non_snake_case)]
    pub(crate) fn solve(&self, tip_M0: &Point3<f64>) -> Option<Vec<f64>> {
        let mut q = self.q.clone();
        let active: Vec<bool> = self.counts_per_rev.iter().map(|&c| c > 0).collect();
        let lambda2 = 1.0; // (1 mm)² against J's mm/rad rows: damped near singularities
        for _ in 0..100 {
            let p = self.chain.fk(&q).ok()?.translation.vector;
            let e = tip_M0.coords - p;
            if e.norm() < 1e-6 {
                return self.chain.check_limits(&q).is_ok().then_some(q);
            }
            let j = self.chain.jacobian(&q).ok()?;
            let mut jp = j.rows(0, 3).into_owned();
            for (i, &a) in active.iter().enumerate() {
                if !a {
                    jp.column_mut(i).fill(0.0);
                }
            }
            let a: Matrix3<f64> = &jp * jp.transpose() + Matrix3::identity() * lambda2;
            let y = a.cholesky()?.solve(&e);
            let dq = jp.transpose() * y;
            let biggest = dq.amax();
            let scale = if biggest > 0.2 { 0.2 / biggest } else { 1.0 };
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d * scale;
            }
        }
        None
    }

    /// A sample of the current joints, quantised to counts.
    fn reading(&self, quality: u32, buttons: u32) -> JointSample {
        let mut sample = JointSample {
            n_joints: self.q.len() as u32,
            buttons,
            quality,
            ..JointSample::default()
        };
        for (i, (&qi, &cpr)) in self.q.iter().zip(&self.counts_per_rev).enumerate() {
            if cpr > 0 {
                let counts = (qi * f64::from(cpr) / TAU).round() as i64;
                sample.counts[i] = counts;
                sample.q_rad[i] = counts as f64 * TAU / f64::from(cpr);
            } else {
                sample.q_rad[i] = self.home[i];
            }
        }
        sample
    }

    fn draw_noise(&mut self) -> Vector3<f64> {
        Vector3::new(self.gaussian(), self.gaussian(), self.gaussian()) * self.opts.noise_mm
    }

    /// Box-Muller on SplitMix64.
    fn gaussian(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }

    fn next_u64(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

/// The newest feedback since the last call (the shell drains `<i>/feedback`), or an error
/// naming what failed.
pub type FeedbackPoll = Box<dyn FnMut() -> Result<Option<Feedback>, String>>;

/// The follow source: a [`Follower`] sampled on an absolute-deadline clock.
pub struct FollowSource {
    follower: Follower,
    clock: PeriodicClock,
    poll: FeedbackPoll,
}

impl std::fmt::Debug for FollowSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FollowSource")
            .field("period_ns", &self.clock.period_ns())
            .finish()
    }
}

impl FollowSource {
    /// A source sampling every `period_ns`, reading feedback through `poll`.
    pub fn new(follower: Follower, period_ns: u64, poll: FeedbackPoll) -> Self {
        Self {
            follower,
            clock: PeriodicClock::new(period_ns, now_ns()),
            poll,
        }
    }
}

impl SampleSource for FollowSource {
    fn kind(&self) -> Source {
        Source::Sim
    }

    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError> {
        self.clock.wait_next();
        if let Some(fb) = (self.poll)().map_err(SourceError::Failed)? {
            self.follower.feedback(&fb);
        }
        let mut sample = self.follower.sample(now_ns());
        sample.header.timeline.t_sample_ns = now_ns();
        Ok(Some(sample))
    }

    fn late_periods(&self) -> u64 {
        self.clock.late_periods()
    }

    fn period_ns(&self) -> Option<u64> {
        Some(self.clock.period_ns())
    }
}

#[cfg(test)]
#[allow(non_snake_case)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, to_rows};

    const MS: u64 = 1_000_000;

    fn config() -> dynreg_config::CellConfig {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap()
    }

    fn true_T_D0_M0(config: &dynreg_config::CellConfig) -> Pose {
        config.T_D0_M0() * from_translation_xyz_fixed_deg([3.0, -2.0, 1.5], [0.3, -0.2, 0.4])
    }

    /// A flange pose putting the tool tip at the digitizer's home tip plus `offset` (D0).
    fn flange_at(config: &dynreg_config::CellConfig, truth: &Pose, offset: [f64; 3]) -> Pose {
        let chain = config.digitizer_chain();
        let tip_M0 = chain
            .fk(&config.digitizer_home_rad())
            .unwrap()
            .translation
            .vector;
        let tip_D0 = truth * Point3::from(tip_M0) + Vector3::from(offset);
        let tool = config.T_D6_tool();
        let mut flange = Pose::identity();
        flange.translation.vector = tip_D0.coords - tool.translation.vector;
        flange // rotation identity: the tool tip lands at tip_D0
    }

    fn feedback(pose: &Pose, t_ns: u64) -> Feedback {
        Feedback {
            pose_valid: 1,
            T_D0_D6_actual: to_rows(pose),
            t_feedback_ns: t_ns,
            ..Feedback::default()
        }
    }

    fn follower(config: &dynreg_config::CellConfig, noise_mm: f64) -> Follower {
        let mut opts = FollowOptions::new(true_T_D0_M0(config), config.T_D6_tool());
        opts.noise_mm = noise_mm;
        Follower::new(
            config.digitizer_chain(),
            config.counts_per_rev(),
            &config.digitizer_home_rad(),
            opts,
        )
        .unwrap()
    }

    fn tip_of(config: &dynreg_config::CellConfig, s: &JointSample) -> Point3<f64> {
        let n = s.n_joints as usize;
        Point3::from(
            config
                .digitizer_chain()
                .fk(&s.q_rad[..n])
                .unwrap()
                .translation
                .vector,
        )
    }

    #[test]
    fn without_feedback_the_samples_are_stale_and_unpressed() {
        let config = config();
        let mut f = follower(&config, 0.05);
        let s = f.sample(10 * MS);
        assert_eq!(s.quality, SampleQuality::DEVICE_STALE.0);
        assert_eq!(s.buttons, 0);
        // Invalid feedback changes nothing.
        let mut fb = feedback(&Pose::identity(), 5 * MS);
        fb.pose_valid = 0;
        f.feedback(&fb);
        assert_eq!(f.sample(11 * MS).quality, SampleQuality::DEVICE_STALE.0);
        let mut fb = feedback(&Pose::identity(), 5 * MS);
        fb.T_D0_D6_actual[3] = f64::NAN;
        f.feedback(&fb);
        assert_eq!(f.sample(12 * MS).quality, SampleQuality::DEVICE_STALE.0);
    }

    #[test]
    fn the_stylus_tip_is_the_robot_tip_in_the_true_base_and_pressed_when_still() {
        let config = config();
        let truth = true_T_D0_M0(&config);
        let mut f = follower(&config, 0.0);
        let flange = flange_at(&config, &truth, [20.0, -10.0, 15.0]);
        let want_M0 = truth.inverse() * (flange * config.T_D6_tool() * Point3::origin());
        let mut pressed_at = None;
        for k in 0..500u64 {
            let t = 1000 * MS + k * MS;
            f.feedback(&feedback(&flange, t));
            let s = f.sample(t);
            assert_eq!(s.quality, 0);
            let d = (tip_of(&config, &s) - want_M0).norm();
            // Encoder quantisation only (no noise).
            assert!(d < 0.5, "tip {d} mm from the robot's tip at sample {k}");
            if s.buttons == BUTTON && pressed_at.is_none() {
                pressed_at = Some(k);
            }
        }
        // Pressed after still_ms of stillness, not before.
        let k = pressed_at.expect("the button was pressed");
        assert!((300..=301).contains(&k), "pressed at {k} ms");
        // The exact joints hit the point.
        let exact = config.digitizer_chain().fk(f.exact_joints()).unwrap();
        assert!((exact.translation.vector - want_M0.coords).norm() < 1e-5);
    }

    #[test]
    fn a_moving_tip_releases_the_button_and_stale_feedback_stops_following() {
        let config = config();
        let truth = true_T_D0_M0(&config);
        let mut f = follower(&config, 0.05);
        let a = flange_at(&config, &truth, [0.0, 0.0, 0.0]);
        let mut t = 1000 * MS;
        for _ in 0..400 {
            t += MS;
            f.feedback(&feedback(&a, t));
            f.sample(t);
        }
        assert_eq!(f.sample(t).buttons, BUTTON);
        // The robot moves at 10 mm/s: released once it leaves still_mm (0.02 mm, 2 ms).
        let mut last_tip = tip_of(&config, &f.sample(t));
        for k in 1..=100u64 {
            t += MS;
            let b = flange_at(&config, &truth, [0.01 * k as f64, 0.0, 0.0]);
            f.feedback(&feedback(&b, t));
            let s = f.sample(t);
            if k > 2 {
                assert_eq!(s.buttons, 0, "pressed while moving, {k} ms in");
            }
            let tip = tip_of(&config, &s);
            // The new touch's noise blends in: no jump beyond motion, noise rate and counts.
            assert!((tip - last_tip).norm() < 0.5);
            last_tip = tip;
        }
        // Feedback stops: stale after stale_ms, repeating the last joints, never pressed.
        let held = f.sample(t + 10 * MS);
        let s = f.sample(t + 250 * MS);
        assert_eq!(s.quality, SampleQuality::DEVICE_STALE.0);
        assert_eq!(s.buttons, 0);
        assert_eq!(s.counts, held.counts);
        // A stamp from the future is not believed.
        f.feedback(&feedback(&a, t + 10_000 * MS));
        assert_eq!(
            f.sample(t + 260 * MS).quality,
            SampleQuality::DEVICE_STALE.0
        );
    }

    #[test]
    fn the_noise_is_one_offset_per_touch_with_the_configured_spread() {
        let config = config();
        let truth = true_T_D0_M0(&config);
        let mut f = follower(&config, 0.05);
        let mut t = 1000 * MS;
        let mut errors = Vec::new();
        for touch in 0..60 {
            let off = [(touch % 5) as f64 * 4.0, (touch % 3) as f64 * 4.0, 0.0];
            let flange = flange_at(&config, &truth, off);
            let want = truth.inverse() * (flange * config.T_D6_tool() * Point3::origin());
            for _ in 0..400 {
                t += MS;
                f.feedback(&feedback(&flange, t));
                f.sample(t);
            }
            let exact = config.digitizer_chain().fk(f.exact_joints()).unwrap();
            errors.push(exact.translation.vector - want.coords);
        }
        let n = errors.len() as f64;
        let var = errors.iter().map(|e| e.norm_squared()).sum::<f64>() / (3.0 * n);
        let sd = var.sqrt();
        assert!((0.035..0.065).contains(&sd), "noise sd {sd} mm");
    }
}
