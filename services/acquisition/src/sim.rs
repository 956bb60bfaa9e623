//! The simulated digitizer: a motion profile turned into joint angles and encoder counts by
//! the digitizer's own kinematics (`dynreg-motion`), one sample per period on an
//! absolute-deadline clock.

use dynreg_messages::{JointSample, Source};
use dynreg_motion::JointGenerator;
use dynreg_runtime::{PeriodicClock, now_ns};

use crate::{SampleSource, SourceError};

/// A simulated MicroScribe moved by a motion profile.
pub struct SimSource {
    generator: JointGenerator,
    clock: PeriodicClock,
    start_ns: u64,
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
        }
    }
}

impl SampleSource for SimSource {
    fn kind(&self) -> Source {
        Source::Sim
    }

    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError> {
        let tick = self.clock.wait_next();
        // Profile time is the deadline, not the wake-up time: the motion stays exact even
        // when the process is woken late.
        let t_s = (tick.deadline_ns - self.start_ns) as f64 * 1e-9;
        let reading = self.generator.joints_at(t_s).map_err(|e| {
            SourceError::Failed(format!("simulated digitizer at t = {t_s:.3} s: {e}"))
        })?;
        // What an encoder reports is its count: the angle is the quantised one.
        let mut sample = JointSample {
            n_joints: reading.n as u32,
            q_rad: self.generator.angles_from_counts(&reading.counts),
            counts: reading.counts,
            ..JointSample::default()
        };
        // The simulated encoder read completes now, after the joint solve.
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
mod tests {
    use super::*;

    #[test]
    fn the_source_says_the_period_it_samples_at() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let config = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        let profile = dynreg_motion::Profile::load(&dir.join("profiles/still.toml")).unwrap();
        let generator = JointGenerator::new(
            config.digitizer_chain(),
            config.counts_per_rev(),
            config.cell.T_M6_implant.pose(),
            &config.digitizer_home_rad(),
            profile,
        )
        .unwrap();
        // 1 kHz: what acquisition's heartbeats then carry as `period_ns`.
        let mut source = SimSource::new(generator, 1_000_000);
        assert_eq!(source.period_ns(), Some(1_000_000));
        let a = source.next_sample().unwrap().unwrap();
        let b = source.next_sample().unwrap().unwrap();
        assert!(b.header.timeline.t_sample_ns > a.header.timeline.t_sample_ns);
    }
}
