//! The loop's delay, measured from the output's feedback: how long after the encoders were
//! read the arm is where that sample asked it to be. It is the prediction horizon of
//! [`crate::predict`] (docs/tracking.md).
//!
//! - **Pipeline**: `t_out_sent_ns − t_sample_ns` of every feedback for a command that went
//!   out (not synthetic, not superseded), smoothed (exponential, 1/20 per feedback).
//! - **Robot** (the controller's servo delay, its cycle, the arm's tick): the feedback
//!   carries each pose sent with its send time (`T_D0_D6_reference`, `t_out_sent_ns`) and,
//!   every few commands, the arm's pose read back at `t_feedback_ns`. While the sent poses
//!   move (≥ 5 mm/s), the arm's pose lies behind the sent one along the motion: the delay is
//!   `(p_sent(t_fb) − p_actual) · v / |v|²`, `v` the sent poses' velocity over the last
//!   20 ms. Estimates within 0..100 ms are smoothed (1/30 each); until 10 have come, the
//!   configured `robot_delay_ms` stands.

use std::collections::VecDeque;

use dynreg_messages::{Feedback, HeaderFlags, OutputStatus};
use nalgebra::Vector3;

/// Sent poses kept, about 0.5 s at 500 Hz.
const SENT_KEPT: usize = 256;
/// The velocity of the sent poses is measured over this, ns.
const VELOCITY_WINDOW_NS: u64 = 20_000_000;
/// Below this speed of the sent poses the delay is not measurable, mm/s.
const MIN_SPEED_MM_S: f64 = 5.0;
/// A measured robot delay outside 0..this is not believed, ns.
const MAX_ROBOT_DELAY_NS: f64 = 100e6;
/// Robot delay estimates needed before the measurement replaces the prior.
const MIN_ESTIMATES: u32 = 10;

/// The loop's delay estimate.
#[derive(Debug, Clone)]
pub struct LoopDelay {
    prior_robot_ns: f64,
    estimate_robot: bool,
    pipeline_ns: Option<f64>,
    robot_ns: Option<f64>,
    robot_estimates: u32,
    /// (t_out_sent_ns, flange position sent), oldest first.
    sent: VecDeque<(u64, Vector3<f64>)>,
    last_feedback_ns: u64,
}

impl LoopDelay {
    /// An estimator assuming `prior_robot_ns` for the robot until it has measured it (or
    /// always, when `estimate_robot` is false).
    pub fn new(prior_robot_ns: u64, estimate_robot: bool) -> LoopDelay {
        LoopDelay {
            prior_robot_ns: prior_robot_ns as f64,
            estimate_robot,
            pipeline_ns: None,
            robot_ns: None,
            robot_estimates: 0,
            sent: VecDeque::with_capacity(SENT_KEPT),
            last_feedback_ns: 0,
        }
    }

    /// The pipeline's delay, ns (0 until a feedback said it).
    pub fn pipeline_ns(&self) -> u64 {
        self.pipeline_ns.unwrap_or(0.0).max(0.0) as u64
    }

    /// The robot's delay, ns: measured, or the prior.
    pub fn robot_ns(&self) -> u64 {
        match self.robot_ns {
            Some(r) if self.estimate_robot && self.robot_estimates >= MIN_ESTIMATES => {
                r.max(0.0) as u64
            }
            _ => self.prior_robot_ns as u64,
        }
    }

    /// True once the robot's delay is measured rather than assumed.
    pub fn robot_measured(&self) -> bool {
        self.estimate_robot && self.robot_estimates >= MIN_ESTIMATES
    }

    /// The horizon: pipeline plus robot, ns.
    pub fn horizon_ns(&self) -> u64 {
        self.pipeline_ns() + self.robot_ns()
    }

    /// The sent pose's position at `t` (the newest sent at or before it) and the velocity of
    /// the sent poses over the window before `t`.
    fn sent_at(&self, t: u64) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let i = self.sent.partition_point(|(ts, _)| *ts <= t);
        let &(t1, p1) = self.sent.get(i.checked_sub(1)?)?;
        let from = t1.saturating_sub(VELOCITY_WINDOW_NS);
        let j = self.sent.partition_point(|(ts, _)| *ts < from);
        let &(t0, p0) = self.sent.get(j)?;
        if t1 <= t0 || t1 - t0 < VELOCITY_WINDOW_NS / 2 {
            return None;
        }
        let v = (p1 - p0) / ((t1 - t0) as f64 * 1e-9);
        // Where the sent poses were at `t`, carried on from the newest by its velocity.
        let p = p1 + v * ((t - t1) as f64 * 1e-9);
        Some((p, v))
    }

    /// Takes in one feedback.
    pub fn on_feedback(&mut self, fb: &Feedback) {
        let flags = HeaderFlags(fb.header.flags);
        let went_out = fb.header.timeline.t_out_sent_ns != 0
            && !flags.intersects(HeaderFlags::SYNTHETIC | HeaderFlags::SUPERSEDED)
            && fb.refusal == 0
            && fb.status == OutputStatus::Ok as u32;
        if went_out {
            let tl = &fb.header.timeline;
            if tl.t_sample_ns != 0 && tl.t_out_sent_ns >= tl.t_sample_ns {
                let lag = (tl.t_out_sent_ns - tl.t_sample_ns) as f64;
                // A stalled sample (the gate holds it anyway) says nothing about the loop.
                if lag < 50e6 {
                    self.pipeline_ns = Some(match self.pipeline_ns {
                        Some(p) => p + (lag - p) / 20.0,
                        None => lag,
                    });
                }
            }
            if fb.reference_valid != 0 {
                let r = &fb.T_D0_D6_reference;
                let p = Vector3::new(r[3], r[7], r[11]);
                let t = tl.t_out_sent_ns;
                if p.iter().all(|v| v.is_finite()) && self.sent.back().is_none_or(|b| b.0 < t) {
                    if self.sent.len() == SENT_KEPT {
                        self.sent.pop_front();
                    }
                    self.sent.push_back((t, p));
                }
            }
        }
        let t_fb = fb.t_feedback_ns;
        if fb.pose_valid == 0 || t_fb <= self.last_feedback_ns {
            return;
        }
        self.last_feedback_ns = t_fb;
        let a = &fb.T_D0_D6_actual;
        let actual = Vector3::new(a[3], a[7], a[11]);
        let Some((p, v)) = self.sent_at(t_fb) else {
            return;
        };
        let speed = v.norm();
        if speed.is_nan() || speed < MIN_SPEED_MM_S || !actual.iter().all(|x| x.is_finite()) {
            return;
        }
        let tau = (p - actual).dot(&v) / (speed * speed) * 1e9;
        if !(0.0..=MAX_ROBOT_DELAY_NS).contains(&tau) {
            return;
        }
        self.robot_estimates = self.robot_estimates.saturating_add(1);
        self.robot_ns = Some(match self.robot_ns {
            Some(r) => r + (tau - r) / 30.0,
            None => tau,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_messages::POSE_IDENTITY;

    const MS: u64 = 1_000_000;

    fn at(x: f64) -> [f64; 12] {
        let mut p = POSE_IDENTITY;
        p[3] = x;
        p
    }

    /// A robot 9 ms behind what it was sent, the pipeline 0.3 ms: measured from the
    /// feedback alone.
    #[test]
    fn the_robot_delay_is_measured_from_the_poses_sent_and_read_back() {
        let mut d = LoopDelay::new(20 * MS, true);
        assert_eq!(d.horizon_ns(), 20 * MS, "the prior until measured");
        let speed = 15.0; // mm/s
        for i in 0..2000u64 {
            let t_sample = 1_000 * MS + i * 2 * MS;
            let t_sent = t_sample + 300_000;
            let mut fb = Feedback {
                status: OutputStatus::Ok as u32,
                reference_valid: 1,
                T_D0_D6_reference: at(speed * (t_sent as f64 * 1e-9)),
                ..Feedback::default()
            };
            fb.header.timeline.t_sample_ns = t_sample;
            fb.header.timeline.t_out_sent_ns = t_sent;
            if i % 4 == 0 {
                let t_fb = t_sent + 100_000;
                fb.pose_valid = 1;
                fb.t_feedback_ns = t_fb;
                fb.T_D0_D6_actual = at(speed * ((t_fb - 9 * MS) as f64 * 1e-9));
            }
            d.on_feedback(&fb);
        }
        assert!(d.robot_measured());
        let robot = d.robot_ns() as f64 / 1e6;
        // Measured from t_out_sent: the 0.1 ms to the read-back is the arm's too.
        assert!((robot - 9.0).abs() < 0.2, "robot {robot} ms");
        let pipeline = d.pipeline_ns() as f64 / 1e6;
        assert!((pipeline - 0.3).abs() < 0.01, "pipeline {pipeline} ms");
    }

    #[test]
    fn a_still_robot_or_synthetic_feedback_teaches_nothing() {
        let mut d = LoopDelay::new(9 * MS, true);
        for i in 0..500u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let mut fb = Feedback {
                status: OutputStatus::Ok as u32,
                reference_valid: 1,
                pose_valid: 1,
                t_feedback_ns: t + 100_000,
                T_D0_D6_reference: at(100.0),
                T_D0_D6_actual: at(99.0),
                ..Feedback::default()
            };
            fb.header.timeline.t_sample_ns = t;
            fb.header.timeline.t_out_sent_ns = t + 200_000;
            if i % 2 == 0 {
                fb.header.flags = HeaderFlags::SYNTHETIC.bits();
            }
            d.on_feedback(&fb);
        }
        assert!(!d.robot_measured());
        assert_eq!(d.robot_ns(), 9 * MS);
    }
}
