//! The simulated digitizer: a motion profile turned into joint angles and encoder counts by
//! the digitizer's own kinematics (`dynreg-motion`), one sample per period on an
//! absolute-deadline clock. It also knows the truth: the exact joint angles each sample's
//! counts were made from, at the period's deadline ([`SampleSource::truth`]).

use dynreg_kinematics::Pose;
use dynreg_messages::{JointSample, Source, Truth, TruthKind};
use dynreg_motion::JointGenerator;
use dynreg_runtime::{PeriodicClock, now_ns};

use crate::{SampleSource, SourceError};

/// A simulated MicroScribe moved by a motion profile.
#[allow(non_snake_case)]
pub struct SimSource {
    generator: JointGenerator,
    clock: PeriodicClock,
    start_ns: u64,
    /// The last sample's exact joints and the deadline they are true at.
    last_truth: Option<(u64, [f64; dynreg_motion::MAX_JOINTS], usize)>,
    /// The digitizer base in the robot base and the implant site on the tip, as registration
    /// composes them (`T_D0_M0`, `T_M6_implant`): the truth is the target's jaw pose made
    /// from exact joints.
    frames: Option<(Pose, Pose)>,
}

impl std::fmt::Debug for SimSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimSource")
            .field("period_ns", &self.clock.period_ns())
            .finish()
    }
}

impl SimSource {
    /// A source sampling `generator` every `period_ns`, profile time 0 being now.
    pub fn new(generator: JointGenerator, period_ns: u64) -> Self {
        let start_ns = now_ns();
        Self {
            generator,
            clock: PeriodicClock::new(period_ns, start_ns),
            start_ns,
            last_truth: None,
            frames: None,
        }
    }

    /// Makes [`SampleSource::truth`] answer, with the jaw in the robot base through
    /// `T_D0_M0` and `T_M6_implant` (the configuration's, the ones registration uses).
    #[allow(non_snake_case)]
    pub fn with_truth(mut self, T_D0_M0: Pose, T_M6_implant: Pose) -> Self {
        self.frames = Some((T_D0_M0, T_M6_implant));
        self
    }
}

impl SampleSource for SimSource {
    fn kind(&self) -> Source {
        Source::Sim
    }

    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError> {
        let tick = self.clock.wait_next();
        // Profile time is the deadline, not the wake-up time: the motion stays exact when the
        // process is woken a little late. But the pose must be true at its stamp: woken more
        // than half a period late, or stopped during the solve (a host stall), the deadline's
        // pose would carry a much later stamp and the next sample would show the stall's
        // motion within one period. Then the joints are solved again at the read time.
        let mut t_pose = tick.deadline_ns;
        let mut solves = 0;
        let (reading, t_read) = loop {
            let t_s = t_pose.saturating_sub(self.start_ns) as f64 * 1e-9;
            let reading = self.generator.joints_at(t_s).map_err(|e| {
                SourceError::Failed(format!("simulated digitizer at t = {t_s:.3} s: {e}"))
            })?;
            let t_read = now_ns();
            solves += 1;
            if t_read.saturating_sub(t_pose) <= self.clock.period_ns() / 2 || solves == 3 {
                break (reading, t_read);
            }
            t_pose = t_read;
        };
        self.last_truth = Some((t_pose, reading.q_rad, reading.n));
        // What an encoder reports is its count: the angle is the quantised one.
        let mut sample = JointSample {
            n_joints: reading.n as u32,
            q_rad: self.generator.angles_from_counts(&reading.counts),
            counts: reading.counts,
            ..JointSample::default()
        };
        // The simulated encoder read completes now, after the joint solve.
        sample.header.timeline.t_sample_ns = t_read;
        Ok(Some(sample))
    }

    fn late_periods(&self) -> u64 {
        self.clock.late_periods()
    }

    fn period_ns(&self) -> Option<u64> {
        Some(self.clock.period_ns())
    }

    #[allow(non_snake_case)]
    fn truth(&self) -> Option<Truth> {
        let (T_D0_M0, T_M6_implant) = self.frames?;
        let (t_true_ns, q_rad, n) = self.last_truth?;
        // Joints without an encoder hold their home value in both the reading and the
        // counts' angles, so the exact chain is the one registration reads the counts with.
        let T_M0_M6 = self.generator.chain().fk(&q_rad[..n]).ok()?;
        let T_D0_implant = T_D0_M0 * T_M0_M6 * T_M6_implant;
        let mut q = [0.0; dynreg_messages::MAX_JOINTS];
        let k = n.min(q.len());
        q[..k].copy_from_slice(&q_rad[..k]);
        Some(Truth {
            kind: TruthKind::Jaw.code(),
            t_true_ns,
            pose: dynreg_kinematics::pose::to_rows(&T_D0_implant),
            q_rad: q,
            ..Truth::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_source_says_the_period_it_samples_at() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let config = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        let profile = dynreg_motion::Profile::load(&dir.join("profiles/still.toml")).unwrap();
        let generator = JointGenerator::for_cell(&config, profile).unwrap();
        // 1 kHz: what acquisition's heartbeats then carry as `period_ns`.
        let mut source = SimSource::new(generator, 1_000_000);
        assert_eq!(source.period_ns(), Some(1_000_000));
        let a = source.next_sample().unwrap().unwrap();
        let b = source.next_sample().unwrap().unwrap();
        assert!(b.header.timeline.t_sample_ns > a.header.timeline.t_sample_ns);
    }

    #[test]
    #[allow(non_snake_case)]
    fn the_truth_is_the_exact_jaw_the_quantised_counts_approximate() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let config = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        let profile = dynreg_motion::Profile::load(&dir.join("profiles/sinusoid.toml")).unwrap();
        let chain = config.digitizer_chain();
        let T_M6_implant = config.cell.T_M6_implant.pose();
        let T_D0_M0 = config.cell.T_D0_M0.pose();
        let generator = JointGenerator::for_cell(&config, profile).unwrap();
        let plain = SimSource::new(generator.clone(), 1_000_000);
        assert!(plain.truth().is_none(), "no truth unless asked for");
        let mut source = SimSource::new(generator, 1_000_000).with_truth(T_D0_M0, T_M6_implant);
        assert!(source.truth().is_none(), "no truth before the first sample");
        let mut worst = 0.0f64;
        for _ in 0..20 {
            let sample = source.next_sample().unwrap().unwrap();
            let truth = source.truth().unwrap();
            assert_eq!(truth.kind, TruthKind::Jaw.code());
            assert!(truth.t_true_ns <= sample.header.timeline.t_sample_ns);
            let exact = dynreg_kinematics::pose::from_rows(&truth.pose).unwrap();
            let measured = T_D0_M0 * chain.fk(&sample.q_rad[..6]).unwrap() * T_M6_implant;
            let d = (exact.translation.vector - measured.translation.vector).norm();
            worst = worst.max(d);
        }
        // The counts differ from the truth by the quantisation and noise, no more.
        assert!(worst > 0.0 && worst < 2.0, "worst {worst} mm");
    }
}
