//! The latency compensation as the stage applies it: the [`Predictor`] fed with each
//! registered target and the [`LoopDelay`] measured from the feedback, writing the
//! predicted flange target into `Target.T_D0_D6` beside the measured one
//! (`T_D0_D6_measured`), with what was done (`compensation`, `horizon_us`).
//! `T_D0_implant` stays the measured jaw: the gate's jaw-motion rules read it. The published
//! target goes to the [`LoopDelay`] too: the gate's limiter lag is measured against it.

#![allow(non_snake_case)]

use dynreg_kinematics::{Pose, pose};
use dynreg_messages::{Feedback, SampleQuality, Target};

use crate::loop_delay::LoopDelay;
use crate::predict::{PredictInput, PredictParams, Predictor, ResetCause};

/// Samples the gate does not take as a good reading (its `DEGRADED_QUALITY`).
const DEGRADED: u32 =
    SampleQuality::DEVICE_STALE.0 | SampleQuality::RESYNCED.0 | SampleQuality::OUT_OF_RANGE.0;

/// The compensation of one registration stage.
#[derive(Debug, Clone)]
pub struct Compensation {
    predictor: Predictor,
    delay: LoopDelay,
}

impl Compensation {
    /// From the configuration; `None` when `[registration.compensation] enabled` is false.
    pub fn from_config(config: &dynreg_config::CellConfig) -> Option<Compensation> {
        let c = &config.registration.compensation;
        c.enabled.then(|| {
            Compensation::new(
                PredictParams::from_config(c, &config.gate, config.acquisition.period_us),
                LoopDelay::new(
                    (c.robot_delay_ms * 1e6).round() as u64,
                    c.estimate_robot_delay,
                ),
            )
        })
    }

    /// A compensation with these parts.
    pub fn new(params: PredictParams, delay: LoopDelay) -> Compensation {
        Compensation {
            predictor: Predictor::new(params),
            delay,
        }
    }

    /// The loop's delay as measured so far.
    pub fn delay(&self) -> &LoopDelay {
        &self.delay
    }

    /// Takes in the output's feedback (the loop's delay).
    pub fn on_feedback(&mut self, feedback: &Feedback) {
        self.delay.on_feedback(feedback);
    }

    /// Compensates a registered `target` whose measured jaw and flange target are
    /// `T_D0_implant` and `T_D0_D6` (already in the target), at `now_ns`. Returns why the
    /// filter started again, if it did.
    pub fn apply(
        &mut self,
        target: &mut Target,
        T_D0_implant: &Pose,
        T_D0_D6: &Pose,
        now_ns: u64,
    ) -> Option<ResetCause> {
        let input = PredictInput {
            session: target.header.session,
            t_sample_ns: target.header.timeline.t_sample_ns,
            implant: *T_D0_implant,
            flange: *T_D0_D6,
            good: target.quality & DEGRADED == 0,
            horizon_ns: self.delay.horizon_ns(),
        };
        let out = self.predictor.step(&input, now_ns);
        target.T_D0_D6_measured = pose::to_rows(T_D0_D6);
        target.T_D0_D6 = pose::to_rows(&out.flange);
        target.compensation = out.flags.bits();
        target.horizon_us = u32::try_from(out.horizon_ns / 1000).unwrap_or(u32::MAX);
        // The gate's commands for this sample are measured against what it was sent.
        self.delay
            .on_target(target.header.timeline.t_sample_ns, &target.T_D0_D6);
        out.reset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_messages::CompensationFlags;
    use nalgebra::{Translation3, UnitQuaternion};

    fn compensation() -> Compensation {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let mut config = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        config.registration.compensation.enabled = true;
        Compensation::from_config(&config).expect("enabled")
    }

    /// The target keeps the measured jaw and flange, and carries the prediction beside them.
    #[test]
    fn the_target_carries_the_measured_and_the_predicted_pose() {
        let mut c = compensation();
        let relation = Pose::from_parts(
            Translation3::new(0.0, 0.0, 240.0),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
        let mut target = Target::default();
        for i in 0..300u64 {
            let t = 1_000_000_000 + i * 2_000_000;
            let implant = Pose::translation(780.0, 10.0 * i as f64 * 0.002, 200.0);
            let flange = implant * relation;
            target = Target {
                T_D0_implant: pose::to_rows(&implant),
                T_D0_D6: pose::to_rows(&flange),
                ..Target::default()
            };
            target.header.session = 1;
            target.header.timeline.t_sample_ns = t;
            c.apply(&mut target, &implant, &flange, t);
        }
        let flags = CompensationFlags(target.compensation);
        assert!(
            flags.contains(CompensationFlags::ON) && flags.contains(CompensationFlags::PREDICTED)
        );
        // The prior robot delay (9 ms) and no pipeline measured yet: 9 ms ahead.
        assert_eq!(target.horizon_us, 9_000);
        let measured = pose::from_rows(&target.T_D0_D6_measured).unwrap();
        let predicted = pose::from_rows(&target.T_D0_D6).unwrap();
        let lead = predicted.translation.vector - measured.translation.vector;
        assert!((lead.y - 0.09).abs() < 0.005, "lead {lead:?}");
        // The jaw is the measured one: the gate's motion rules read it.
        assert_eq!(target.T_D0_implant[7], 10.0 * 299.0 * 0.002);
    }

    #[test]
    fn off_in_the_configuration_means_none() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let mut config = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        config.registration.compensation.enabled = false;
        assert!(Compensation::from_config(&config).is_none());
    }
}
