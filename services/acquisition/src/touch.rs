//! The simulated digitizer's touch modes, for `dynreg calibrate pivot --tool stylus` and
//! `dynreg calibrate plan` end to end: an operator's hand on the stylus, scripted.
//!
//! - **Pivot** ([`Pivoter`]): the stylus tip stays in a divot (a fixed point in M0) while
//!   the wrist's last two encoded joints follow slow sinusoids; the first joints are solved
//!   (position-only damped least squares, follow.rs's solver) so that the **true** tip,
//!   which differs from the configured table's tip by a given offset in the last encoder's
//!   frame, stays on the divot. Gaussian point noise is drawn per sample (the tip rattling
//!   in its divot).
//! - **Plan** ([`Toucher`]): the tip visits each fiducial (given in M0) at a bounded speed,
//!   dwells, presses the button (bit 0) while still, releases, moves on; after the last one
//!   the joints move to the clamp pose, dwell, press once more, release and stay (the jaw
//!   still). One noise offset per touch (a point's localisation error), as in follow mode.
//!
//! Both quantise the joints to encoder counts like the `sim` source; a target out of reach
//! repeats the last good joints flagged `out-of-range`, never a made-up pose.

use std::f64::consts::TAU;

use dynreg_kinematics::{Chain, DhRow, Pose};
use dynreg_messages::{JointSample, MAX_JOINTS, SampleQuality, Source};
use dynreg_runtime::{PeriodicClock, now_ns};
use nalgebra::{Point3, Vector3};

use crate::follow::{BUTTON, FollowOptions, Follower};
use crate::{SampleSource, SourceError};

/// The digitizer as the simulation knows it is: the configured table with the stylus tip
/// (the last, unencoded row) moved to the true tip.
#[derive(Debug, Clone)]
pub struct Arm {
    /// The configured table (what the samples are read with).
    pub chain: Chain,
    /// Counts per revolution (0 = no encoder: the joint holds its home value).
    pub counts_per_rev: Vec<u32>,
    /// The home joints (the start, and the unencoded joints' values).
    pub home: Vec<f64>,
}

impl Arm {
    /// The table's own stylus tip in the last encoder's frame (at the home value of the
    /// unencoded joints after it).
    pub fn table_tip(&self) -> Result<Vector3<f64>, SourceError> {
        let last = self.last_encoder()?;
        let to_last = Chain::new(self.chain.rows()[..=last].to_vec()).map_err(setup)?;
        let m5 = to_last.fk(&self.home[..=last]).map_err(setup)?;
        let m6 = self.chain.fk(&self.home).map_err(setup)?;
        Ok((m5.inverse() * m6).translation.vector)
    }

    fn last_encoder(&self) -> Result<usize, SourceError> {
        let n = self.chain.n_joints();
        if n > MAX_JOINTS || self.counts_per_rev.len() != n || self.home.len() != n {
            return Err(SourceError::Setup(format!(
                "touch: a chain of {n} joints with {} counts-per-rev and {} home entries (at most {MAX_JOINTS})",
                self.counts_per_rev.len(),
                self.home.len()
            )));
        }
        match self.counts_per_rev.iter().rposition(|&c| c > 0) {
            Some(i) if i + 2 == n => Ok(i),
            _ => Err(SourceError::Setup(
                "touch: expected one unencoded stylus row after the last encoder (the MicroScribe's table)".into(),
            )),
        }
    }

    /// The chain whose last frame's origin is `tip` (in the last encoder's frame): the
    /// stylus row rebuilt as a modified-DH row, whose origin in the frame before is
    /// `(a, −d·sin α, d·cos α)`.
    fn chain_with_tip(&self, tip: &Vector3<f64>) -> Result<Chain, SourceError> {
        self.last_encoder()?;
        let mut rows = self.chain.rows().to_vec();
        let old = *rows.last().expect("checked: at least one row");
        *rows.last_mut().expect("checked") = DhRow {
            alpha_rad: (-tip.y).atan2(tip.z),
            a_mm: tip.x,
            d_mm: tip.y.hypot(tip.z),
            beta_rad: None,
            ..old
        };
        Chain::new(rows).map_err(setup)
    }

    /// A solver for the true tip moving only the `solved` joints.
    fn solver(&self, tip: &Vector3<f64>, solved: &[bool]) -> Result<Follower, SourceError> {
        let mask: Vec<u32> = self
            .counts_per_rev
            .iter()
            .zip(solved)
            .map(|(&c, &s)| if s { c } else { 0 })
            .collect();
        let mut opts = FollowOptions::new(Pose::identity(), Pose::identity());
        opts.noise_mm = 0.0;
        Follower::new(self.chain_with_tip(tip)?, &mask, &self.home, opts)
    }

    /// A sample of `q`, quantised to counts.
    fn reading(&self, q: &[f64], quality: u32, buttons: u32) -> JointSample {
        let mut sample = JointSample {
            n_joints: q.len() as u32,
            buttons,
            quality,
            ..JointSample::default()
        };
        for (i, (&qi, &cpr)) in q.iter().zip(&self.counts_per_rev).enumerate() {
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
}

fn setup(e: impl std::fmt::Display) -> SourceError {
    SourceError::Setup(format!("touch: {e}"))
}

/// Gaussian noise: Box-Muller on SplitMix64 (as follow.rs).
#[derive(Debug, Clone)]
struct Noise {
    sd_mm: f64,
    state: u64,
}

impl Noise {
    fn new(sd_mm: f64, seed: u64) -> Result<Self, SourceError> {
        if !(sd_mm.is_finite() && sd_mm >= 0.0) {
            return Err(SourceError::Setup(format!(
                "touch: point noise {sd_mm} mm: expected a finite value ≥ 0"
            )));
        }
        Ok(Self { sd_mm, state: seed })
    }

    fn offset(&mut self) -> Vector3<f64> {
        Vector3::new(self.gaussian(), self.gaussian(), self.gaussian()) * self.sd_mm
    }

    fn gaussian(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

/// How the stylus pivots.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_snake_case)]
pub struct PivotOptions {
    /// The divot, M0, mm.
    pub divot_M0: Point3<f64>,
    /// The TRUE stylus tip in the last encoder's frame, mm (the pivot must recover it).
    pub true_tip: Vector3<f64>,
    /// Amplitudes of the last two encoded joints' sinusoids about home, degrees.
    pub amplitude_deg: [f64; 2],
    /// Their periods, s (incommensurate, so the wrist covers its square).
    pub period_s: [f64; 2],
    /// Point noise per axis, per sample, mm.
    pub noise_mm: f64,
    /// Seed of the noise stream.
    pub seed: u64,
}

impl PivotOptions {
    /// ±25° over 6 s and 8.5 s, 0.05 mm noise.
    #[allow(non_snake_case)]
    pub fn new(divot_M0: Point3<f64>, true_tip: Vector3<f64>) -> Self {
        Self {
            divot_M0,
            true_tip,
            amplitude_deg: [25.0, 25.0],
            period_s: [6.0, 8.5],
            noise_mm: 0.05,
            seed: 0x5eed_0000_d100_0001,
        }
    }
}

/// The pivot script: time in, one joint sample out.
#[derive(Debug, Clone)]
pub struct Pivoter {
    arm: Arm,
    solver: Follower,
    wrist: [usize; 2],
    opts: PivotOptions,
    q: Vec<f64>,
    t0: Option<u64>,
    noise: Noise,
}

impl Pivoter {
    /// A pivot script for `arm`. The wrist's sweep starts at home; the divot must be
    /// within reach with the wrist anywhere on it (else the samples are `out-of-range`).
    pub fn new(arm: Arm, opts: PivotOptions) -> Result<Self, SourceError> {
        let last = arm.last_encoder()?;
        let encoded: Vec<usize> = (0..=last).filter(|&i| arm.counts_per_rev[i] > 0).collect();
        if encoded.len() < 5 {
            return Err(SourceError::Setup(format!(
                "touch: pivoting needs five encoded joints (three to hold the tip, two to sweep), the table has {}",
                encoded.len()
            )));
        }
        let wrist = [encoded[encoded.len() - 2], encoded[encoded.len() - 1]];
        let solved: Vec<bool> = (0..arm.home.len())
            .map(|i| arm.counts_per_rev[i] > 0 && !wrist.contains(&i))
            .collect();
        let ok = |v: f64| v.is_finite();
        if !(opts.divot_M0.coords.iter().all(|&v| ok(v))
            && opts.true_tip.iter().all(|&v| ok(v))
            && opts.amplitude_deg.iter().all(|&a| ok(a) && a.abs() <= 60.0)
            && opts.period_s.iter().all(|&p| ok(p) && p > 0.0))
        {
            return Err(SourceError::Setup(
                "touch: the divot and tip must be finite, amplitudes within ±60°, periods positive"
                    .into(),
            ));
        }
        let solver = arm.solver(&opts.true_tip, &solved)?;
        Ok(Self {
            q: arm.home.clone(),
            noise: Noise::new(opts.noise_mm, opts.seed)?,
            arm,
            solver,
            wrist,
            opts,
            t0: None,
        })
    }

    /// The sample at `now_ns`.
    pub fn sample(&mut self, now_ns: u64) -> JointSample {
        let t0 = *self.t0.get_or_insert(now_ns);
        let t = now_ns.saturating_sub(t0) as f64 * 1e-9;
        let mut q = self.q.clone();
        for (k, &j) in self.wrist.iter().enumerate() {
            let phase = TAU * t / self.opts.period_s[k];
            q[j] = self.arm.home[j] + self.opts.amplitude_deg[k].to_radians() * phase.sin();
        }
        self.solver.q = q;
        let target = self.opts.divot_M0 + self.noise.offset();
        match self.solver.solve(&target) {
            Some(q) => {
                self.q = q;
                self.arm.reading(&self.q, 0, 0)
            }
            None => self.arm.reading(&self.q, SampleQuality::OUT_OF_RANGE.0, 0),
        }
    }

    /// The exact joints of the last good solve.
    pub fn exact_joints(&self) -> &[f64] {
        &self.q
    }
}

/// How the operator touches the fiducials.
#[derive(Debug, Clone, PartialEq)]
#[allow(non_snake_case)]
pub struct TouchOptions {
    /// The fiducials in M0 (the plan's positions placed by the true `T_M0_CT`), in order.
    pub fiducials_M0: Vec<Point3<f64>>,
    /// The joints of the clamped stylus (the splint's mount).
    pub clamp: Vec<f64>,
    /// Tip speed between fiducials, mm/s.
    pub speed_mm_s: f64,
    /// Still at home before the first move, ms (the command is listening by then).
    pub start_ms: u64,
    /// Still before each press, ms.
    pub dwell_ms: u64,
    /// Each press, ms.
    pub press_ms: u64,
    /// Still after each release, ms.
    pub release_ms: u64,
    /// The move to the clamp, ms.
    pub clamp_move_ms: u64,
    /// Point noise per axis, one offset per touch, mm.
    pub noise_mm: f64,
    /// Seed of the noise stream.
    pub seed: u64,
}

impl TouchOptions {
    /// 30 mm/s, 2 s start, 400 ms dwell, 300 ms press, 200 ms after, 2 s to the clamp,
    /// 0.05 mm noise.
    #[allow(non_snake_case)]
    pub fn new(fiducials_M0: Vec<Point3<f64>>, clamp: Vec<f64>) -> Self {
        Self {
            fiducials_M0,
            clamp,
            speed_mm_s: 30.0,
            start_ms: 2000,
            dwell_ms: 400,
            press_ms: 300,
            release_ms: 200,
            clamp_move_ms: 2000,
            noise_mm: 0.05,
            seed: 0x5eed_0000_f1d0_0001,
        }
    }
}

/// One step of the touch script.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    /// The tip moves in a straight line, mm in M0.
    Move(Point3<f64>, Point3<f64>),
    /// Still, the button held or not: at the home pose, at a point (the end of the move
    /// before, solved again, so a late period that skipped the move's end is caught up
    /// before any press) or at the clamp's joints.
    Still { pressed: bool, at: Hold },
    /// The joints move linearly to the clamp pose (from where they are when it begins).
    ToClamp,
}

/// Where a still step holds the stylus.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Hold {
    Home,
    Point(Point3<f64>),
    Clamp,
}

/// The plan script: time in, one joint sample out.
#[derive(Debug, Clone)]
pub struct Toucher {
    arm: Arm,
    solver: Follower,
    clamp: Vec<f64>,
    /// The steps and their durations, ns; after the last the stylus stays, released.
    steps: Vec<(Step, u64)>,
    q: Vec<f64>,
    t0: Option<u64>,
    /// The joints when the move to the clamp began.
    clamp_from: Option<Vec<f64>>,
}

impl Toucher {
    /// A touch script for `arm` with the table's own tip (the configured stylus).
    pub fn new(arm: Arm, opts: TouchOptions) -> Result<Self, SourceError> {
        let n = arm.home.len();
        if opts.fiducials_M0.is_empty()
            || opts
                .fiducials_M0
                .iter()
                .any(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(SourceError::Setup(
                "touch: expected at least one fiducial, all finite".into(),
            ));
        }
        if opts.clamp.len() != n || !opts.clamp.iter().all(|v| v.is_finite()) {
            return Err(SourceError::Setup(format!(
                "touch: the clamp pose needs {n} finite joints"
            )));
        }
        if !(opts.speed_mm_s.is_finite() && opts.speed_mm_s > 0.0) {
            return Err(SourceError::Setup(
                "touch: the tip speed must be positive".into(),
            ));
        }
        let tip = arm.table_tip()?;
        let solved: Vec<bool> = arm.counts_per_rev.iter().map(|&c| c > 0).collect();
        let solver = arm.solver(&tip, &solved)?;
        let mut noise = Noise::new(opts.noise_mm, opts.seed)?;
        let ms = 1_000_000u64;
        let mut at = Point3::from(arm.chain.fk(&arm.home).map_err(setup)?.translation.vector);
        let still = |pressed, at| Step::Still { pressed, at };
        let mut steps = vec![(still(false, Hold::Home), opts.start_ms * ms)];
        for f in &opts.fiducials_M0 {
            let to = f + noise.offset();
            let move_ns = ((to - at).norm() / opts.speed_mm_s * 1e9).ceil() as u64;
            steps.push((Step::Move(at, to), move_ns.max(1)));
            steps.push((still(false, Hold::Point(to)), opts.dwell_ms * ms));
            steps.push((still(true, Hold::Point(to)), opts.press_ms * ms));
            steps.push((still(false, Hold::Point(to)), opts.release_ms * ms));
            at = to;
        }
        steps.push((Step::ToClamp, opts.clamp_move_ms.max(1) * ms));
        steps.push((still(false, Hold::Clamp), opts.dwell_ms * ms));
        steps.push((still(true, Hold::Clamp), opts.press_ms * ms));
        Ok(Self {
            q: arm.home.clone(),
            clamp: opts.clamp,
            arm,
            solver,
            steps,
            t0: None,
            clamp_from: None,
        })
    }

    /// The sample at `now_ns`.
    pub fn sample(&mut self, now_ns: u64) -> JointSample {
        let t0 = *self.t0.get_or_insert(now_ns);
        let mut t = now_ns.saturating_sub(t0);
        let mut current = None;
        for &(step, d) in &self.steps {
            if t < d {
                current = Some((step, t as f64 / d as f64));
                break;
            }
            t -= d;
        }
        // After the last step: clamped, released, still.
        let (step, s) = current.unwrap_or((
            Step::Still {
                pressed: false,
                at: Hold::Clamp,
            },
            1.0,
        ));
        match step {
            Step::Move(a, b) => self.reach(&(a + (b - a) * s), 0),
            Step::ToClamp => {
                let from = self.clamp_from.get_or_insert_with(|| self.q.clone());
                self.q = from
                    .iter()
                    .zip(&self.clamp)
                    .map(|(a, b)| a + (b - a) * s)
                    .collect();
                self.arm.reading(&self.q, 0, 0)
            }
            Step::Still { pressed, at } => {
                let buttons = if pressed { BUTTON } else { 0 };
                match at {
                    Hold::Home => self.arm.reading(&self.q, 0, buttons),
                    Hold::Point(p) => self.reach(&p, buttons),
                    Hold::Clamp => {
                        self.q = self.clamp.clone();
                        self.arm.reading(&self.q, 0, buttons)
                    }
                }
            }
        }
    }

    /// Solves for the tip at `target` from the last joints (no iteration once there); out
    /// of reach: the last joints, flagged, the button up.
    fn reach(&mut self, target: &Point3<f64>, buttons: u32) -> JointSample {
        self.solver.q = self.q.clone();
        match self.solver.solve(target) {
            Some(q) => {
                self.q = q;
                self.arm.reading(&self.q, 0, buttons)
            }
            None => self.arm.reading(&self.q, SampleQuality::OUT_OF_RANGE.0, 0),
        }
    }

    /// The exact joints of the last sample.
    pub fn exact_joints(&self) -> &[f64] {
        &self.q
    }
}

/// Either script sampled on an absolute-deadline clock.
#[derive(Debug)]
pub struct TouchSource {
    script: Script,
    clock: PeriodicClock,
}

/// Which script a [`TouchSource`] runs.
#[derive(Debug)]
pub enum Script {
    /// The stylus pivots in a divot.
    Pivot(Box<Pivoter>),
    /// The stylus touches the fiducials, then is clamped.
    Plan(Box<Toucher>),
}

impl TouchSource {
    /// A source sampling `script` every `period_ns`.
    pub fn new(script: Script, period_ns: u64) -> Self {
        Self {
            script,
            clock: PeriodicClock::new(period_ns, now_ns()),
        }
    }
}

impl SampleSource for TouchSource {
    fn kind(&self) -> Source {
        Source::Sim
    }

    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError> {
        self.clock.wait_next();
        let now = now_ns();
        let mut sample = match &mut self.script {
            Script::Pivot(p) => p.sample(now),
            Script::Plan(t) => t.sample(now),
        };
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

    const MS: u64 = 1_000_000;

    fn arm() -> Arm {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let config = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        Arm {
            chain: config.digitizer_chain(),
            counts_per_rev: config.counts_per_rev().to_vec(),
            home: config.digitizer_home_rad(),
        }
    }

    /// The last encoder's frame from a sample, with the configured table.
    fn m5(arm: &Arm, q: &[f64]) -> dynreg_kinematics::Pose {
        let rows = arm.chain.rows();
        Chain::new(rows[..rows.len() - 1].to_vec())
            .unwrap()
            .fk(&q[..rows.len() - 1])
            .unwrap()
    }

    #[test]
    fn the_rebuilt_stylus_row_puts_the_tip_where_asked() {
        let arm = arm();
        let tip = arm.table_tip().unwrap();
        // The rebuilt row reproduces the table's own tip ...
        let same = arm.chain_with_tip(&tip).unwrap();
        let a = same.fk(&arm.home).unwrap().translation.vector;
        let b = arm.chain.fk(&arm.home).unwrap().translation.vector;
        assert!((a - b).norm() < 1e-9, "{a} vs {b}");
        // ... and a moved one lands on the moved tip.
        let moved = tip + Vector3::new(0.3, -0.2, 0.25);
        let c = arm.chain_with_tip(&moved).unwrap().fk(&arm.home).unwrap();
        let want = m5(&arm, &arm.home) * Point3::from(moved);
        assert!((c.translation.vector - want.coords).norm() < 1e-9);
    }

    #[test]
    fn the_true_tip_stays_on_the_divot_while_the_wrist_sweeps() {
        let arm = arm();
        let true_tip = arm.table_tip().unwrap() + Vector3::new(0.3, -0.2, 0.25);
        let divot = m5(&arm, &arm.home) * Point3::from(true_tip);
        let mut opts = PivotOptions::new(divot, true_tip);
        opts.noise_mm = 0.0;
        let mut p = Pivoter::new(arm.clone(), opts).unwrap();
        let home = arm.home.clone();
        let (mut lo, mut hi) = ([0.0f64; 2], [0.0f64; 2]);
        for k in 0..9000u64 {
            let s = p.sample(k * 2 * MS);
            assert_eq!(s.quality, 0, "out of reach at {k}");
            let q = p.exact_joints();
            let tip = m5(&arm, q) * Point3::from(true_tip);
            assert!((tip - divot).norm() < 1e-5, "the tip left the divot at {k}");
            for (w, j) in [3usize, 4].iter().enumerate() {
                lo[w] = lo[w].min((q[*j] - home[*j]).to_degrees());
                hi[w] = hi[w].max((q[*j] - home[*j]).to_degrees());
            }
            // Quantised to counts: the reading is within half a count of the truth.
            for ((&read, &exact), &cpr) in s.q_rad.iter().zip(q).zip(&arm.counts_per_rev).take(5) {
                let half = TAU / f64::from(cpr) / 2.0;
                assert!((read - exact).abs() <= half + 1e-12);
            }
        }
        assert!(
            lo.iter().chain(&hi).all(|d| d.abs() > 24.0),
            "{lo:?} {hi:?}"
        );
    }

    #[test]
    fn the_fiducials_are_pressed_in_order_while_still_then_the_clamp() {
        let arm = arm();
        let home_tip = Point3::from(arm.chain.fk(&arm.home).unwrap().translation.vector);
        let fids: Vec<Point3<f64>> = [[10.0, 0.0, 0.0], [0.0, 12.0, -3.0], [-8.0, -6.0, 4.0]]
            .iter()
            .map(|d| home_tip + Vector3::from(*d))
            .collect();
        let mut clamp = arm.home.clone();
        clamp[0] += 0.05;
        let mut opts = TouchOptions::new(fids.clone(), clamp.clone());
        opts.noise_mm = 0.0;
        let mut t = Toucher::new(arm.clone(), opts).unwrap();
        let mut presses: Vec<Vec<[f64; MAX_JOINTS]>> = Vec::new();
        let mut was = false;
        let mut last_tip = home_tip;
        for k in 0..10_000u64 {
            let s = t.sample(k * 2 * MS);
            assert_eq!(s.quality, 0);
            let tip = Point3::from(arm.chain.fk(t.exact_joints()).unwrap().translation.vector);
            // 30 mm/s: no jumps (the clamp move's joint interpolation included).
            assert!((tip - last_tip).norm() < 0.5, "a jump at {k}");
            last_tip = tip;
            let down = s.buttons == BUTTON;
            if down && !was {
                presses.push(Vec::new());
            }
            if down {
                presses.last_mut().unwrap().push(s.q_rad);
            }
            was = down;
        }
        assert!(!was, "released at the end");
        assert_eq!(presses.len(), fids.len() + 1);
        for (i, press) in presses.iter().enumerate() {
            // Still while pressed: every sample of a press reads the same.
            assert!(press.len() > 100 && press.iter().all(|q| q == &press[0]));
            let tip = Point3::from(arm.chain.fk(&press[0][..6]).unwrap().translation.vector);
            let want = match fids.get(i) {
                Some(f) => *f,
                None => Point3::from(arm.chain.fk(&clamp).unwrap().translation.vector),
            };
            // Encoder quantisation only.
            assert!(
                (tip - want).norm() < 0.5,
                "press {i} {:.3} mm off",
                (tip - want).norm()
            );
        }
        assert_eq!(t.exact_joints(), clamp.as_slice());
    }

    #[test]
    fn a_late_period_that_skips_a_moves_end_still_presses_at_the_fiducial() {
        let arm = arm();
        let home_tip = Point3::from(arm.chain.fk(&arm.home).unwrap().translation.vector);
        let fid = home_tip + Vector3::new(10.0, 0.0, 0.0);
        let mut opts = TouchOptions::new(vec![fid], arm.home.clone());
        opts.noise_mm = 0.0;
        let mut t = Toucher::new(arm.clone(), opts).unwrap();
        t.sample(0);
        // Halfway through the 333 ms move, then the process comes back inside the press.
        let mid = t.sample(2166 * MS);
        assert_eq!(mid.buttons, 0);
        let s = t.sample((2000 + 334 + 400 + 10) * MS);
        assert_eq!((s.buttons, s.quality), (BUTTON, 0));
        let tip = arm.chain.fk(t.exact_joints()).unwrap().translation.vector;
        assert!((tip - fid.coords).norm() < 1e-5);
    }

    #[test]
    fn the_touch_noise_is_one_offset_per_fiducial() {
        let arm = arm();
        let home_tip = Point3::from(arm.chain.fk(&arm.home).unwrap().translation.vector);
        let fids: Vec<Point3<f64>> = (0..40)
            .map(|i| home_tip + Vector3::new((i % 5) as f64 * 3.0, (i % 4) as f64 * 3.0, 0.0))
            .collect();
        let opts = TouchOptions::new(fids.clone(), arm.home.clone());
        let mut t = Toucher::new(arm.clone(), opts).unwrap();
        let mut errors = Vec::new();
        let mut was = false;
        let mut k = 0u64;
        while errors.len() < fids.len() {
            let s = t.sample(k * 2 * MS);
            k += 1;
            let down = s.buttons == BUTTON;
            if down && !was {
                let tip = arm.chain.fk(t.exact_joints()).unwrap().translation.vector;
                errors.push(tip - fids[errors.len()].coords);
            }
            was = down;
        }
        let sd = (errors.iter().map(|e| e.norm_squared()).sum::<f64>()
            / (3.0 * errors.len() as f64))
            .sqrt();
        assert!((0.035..0.065).contains(&sd), "noise sd {sd} mm");
    }

    #[test]
    fn bad_scripts_are_refused() {
        let arm = arm();
        let tip = arm.table_tip().unwrap();
        let mut opts = PivotOptions::new(Point3::new(f64::NAN, 0.0, 0.0), tip);
        assert!(Pivoter::new(arm.clone(), opts).is_err());
        opts.divot_M0 = Point3::origin();
        opts.noise_mm = -1.0;
        assert!(Pivoter::new(arm.clone(), opts).is_err());
        assert!(Toucher::new(arm.clone(), TouchOptions::new(vec![], arm.home.clone())).is_err());
        let opts = TouchOptions::new(vec![Point3::origin()], vec![0.0; 2]);
        assert!(Toucher::new(arm, opts).is_err());
    }
}
