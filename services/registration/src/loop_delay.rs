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
//! - **Gate** (its rate limiter's lag): registration keeps the flange targets it published
//!   (`T_D0_D6`, by `t_sample_ns`); each feedback names the sample its command was made for
//!   (the header's `t_sample_ns`) and carries the pose that went out for it
//!   (`T_D0_D6_reference`). While the targets move (≥ 5 mm/s), the pose sent lies behind its
//!   target along the motion by the limiter's lag: `(p_target − p_sent) · v`, `v` the
//!   targets' velocity over 20 ms, over `|v|²`, summed in a sliding window (1/100 per
//!   feedback) and divided there (a least-squares fit, so the fast samples weigh most and a
//!   slow one's noise little). A sample whose poses sent do not move as the targets do
//!   (their velocities differ by more than a quarter of the targets' speed: a hold, an approach,
//!   a tremor the limiter does not pass) or whose own lag is outside ±30 ms is left out. Until 10 have come it counts 0. It is measured against the target
//!   as published, not the jaw measured: a longer horizon leads the target further but does
//!   not change how far the limiter trails it, so the measurement does not feed on itself.
//!
//! The horizon is pipeline + gate + robot: from the sample's stamp to the arm's actual pose.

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
/// A sample whose limiter lag is outside ±this is not the limiter trailing (a hold, an
/// approach), ns; the fitted lag is bounded to 0..this too.
const MAX_GATE_LAG_NS: f64 = 30e6;
/// The poses sent follow the targets when their velocities differ by at most this fraction
/// of the targets' speed.
const SAME_VELOCITY: f64 = 0.25;
/// The gate lag's window: each feedback's share.
const GATE_SHARE: f64 = 1.0 / 100.0;

/// The velocity over the window before the newest entry at or before `t`, and that entry's
/// position carried to `t` by it.
fn carried_at(
    track: &VecDeque<(u64, Vector3<f64>)>,
    t: u64,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let i = track.partition_point(|(ts, _)| *ts <= t);
    let &(t1, p1) = track.get(i.checked_sub(1)?)?;
    let from = t1.saturating_sub(VELOCITY_WINDOW_NS);
    let j = track.partition_point(|(ts, _)| *ts < from);
    let &(t0, p0) = track.get(j)?;
    if t1 <= t0 || t1 - t0 < VELOCITY_WINDOW_NS / 2 {
        return None;
    }
    let v = (p1 - p0) / ((t1 - t0) as f64 * 1e-9);
    Some((p1 + v * ((t - t1) as f64 * 1e-9), v))
}

/// Appends `(t, p)` to a track kept at `SENT_KEPT`, if it is finite and newer than the last.
fn keep(track: &mut VecDeque<(u64, Vector3<f64>)>, t: u64, p: Vector3<f64>) {
    if p.iter().all(|v| v.is_finite()) && track.back().is_none_or(|b| b.0 < t) {
        if track.len() == SENT_KEPT {
            track.pop_front();
        }
        track.push_back((t, p));
    }
}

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
    /// (t_sample_ns, flange target published), oldest first.
    targets: VecDeque<(u64, Vector3<f64>)>,
    /// The gate lag's windowed sums: `Σ (p_target − p_sent) · v` and `Σ |v|²`.
    gate_lead: f64,
    gate_speed2: f64,
    gate_estimates: u32,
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
            targets: VecDeque::with_capacity(SENT_KEPT),
            gate_lead: 0.0,
            gate_speed2: 0.0,
            gate_estimates: 0,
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

    /// The gate's limiter lag, ns: measured, or 0 until it is.
    pub fn gate_ns(&self) -> u64 {
        if !self.gate_measured() || self.gate_speed2 <= 0.0 {
            return 0;
        }
        let lag = self.gate_lead / self.gate_speed2 * 1e9;
        if lag.is_finite() {
            lag.clamp(0.0, MAX_GATE_LAG_NS) as u64
        } else {
            0
        }
    }

    /// True once the gate's lag is measured.
    pub fn gate_measured(&self) -> bool {
        self.gate_estimates >= MIN_ESTIMATES
    }

    /// The horizon: pipeline, gate and robot, ns.
    pub fn horizon_ns(&self) -> u64 {
        self.pipeline_ns() + self.gate_ns() + self.robot_ns()
    }

    /// Takes in the flange target registration published for the sample stamped
    /// `t_sample_ns` (`Target.T_D0_D6`, predicted or not): what the gate's commands for it
    /// are measured against.
    pub fn on_target(&mut self, t_sample_ns: u64, flange: &[f64; 12]) {
        keep(
            &mut self.targets,
            t_sample_ns,
            Vector3::new(flange[3], flange[7], flange[11]),
        );
    }

    /// The limiter's lag from one command that went out at `t_sent_ns`: its target against
    /// the pose sent.
    fn on_sent_for(&mut self, t_sample_ns: u64, t_sent_ns: u64, sent: Vector3<f64>) {
        let i = self.targets.partition_point(|(ts, _)| *ts < t_sample_ns);
        if self.targets.get(i).is_none_or(|(ts, _)| *ts != t_sample_ns) {
            return;
        }
        let Some((target, v)) = carried_at(&self.targets, t_sample_ns) else {
            return;
        };
        let speed2 = v.norm_squared();
        if speed2.is_nan()
            || speed2 < MIN_SPEED_MM_S * MIN_SPEED_MM_S
            || !sent.iter().all(|x| x.is_finite())
        {
            return;
        }
        // Trailing means following: the poses sent move as the targets do. A hold (the
        // poses sent stand still) or an approach (they move elsewhere) is not the lag.
        let Some((_, v_sent)) = carried_at(&self.sent, t_sent_ns) else {
            return;
        };
        let apart = (v_sent - v).norm_squared();
        if apart.is_nan() || apart > SAME_VELOCITY * SAME_VELOCITY * speed2 {
            return;
        }
        let lead = (target - sent).dot(&v);
        if !lead.is_finite() || (lead / speed2 * 1e9).abs() > MAX_GATE_LAG_NS {
            return;
        }
        self.gate_lead += (lead - self.gate_lead) * GATE_SHARE;
        self.gate_speed2 += (speed2 - self.gate_speed2) * GATE_SHARE;
        self.gate_estimates = self.gate_estimates.saturating_add(1);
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
                keep(&mut self.sent, tl.t_out_sent_ns, p);
                self.on_sent_for(tl.t_sample_ns, tl.t_out_sent_ns, p);
            }
        }
        let t_fb = fb.t_feedback_ns;
        if fb.pose_valid == 0 || t_fb <= self.last_feedback_ns {
            return;
        }
        self.last_feedback_ns = t_fb;
        let a = &fb.T_D0_D6_actual;
        let actual = Vector3::new(a[3], a[7], a[11]);
        // Where the sent poses were at `t_fb`, carried on from the newest by their velocity.
        let Some((p, v)) = carried_at(&self.sent, t_fb) else {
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

    /// Feeds the loop: targets moving at `speed` along x every 2 ms; the gate sends for each
    /// the pose `sent(t_sample, target)` 0.3 ms after the sample, and the arm is 9 ms behind
    /// what was sent, read back every fourth command.
    fn run_loop(d: &mut LoopDelay, samples: u64, speed: f64, sent: impl Fn(u64, f64) -> f64) {
        for i in 0..samples {
            let t_sample = 1_000 * MS + i * 2 * MS;
            let target = speed * (t_sample as f64 * 1e-9);
            d.on_target(t_sample, &at(target));
            let t_sent = t_sample + 300_000;
            let mut fb = Feedback {
                status: OutputStatus::Ok as u32,
                reference_valid: 1,
                T_D0_D6_reference: at(sent(t_sample, target)),
                ..Feedback::default()
            };
            fb.header.timeline.t_sample_ns = t_sample;
            fb.header.timeline.t_out_sent_ns = t_sent;
            if i % 4 == 0 && i > 0 {
                // The arm is where the pose sent 9 ms earlier put it.
                let t_fb = t_sent + 100_000;
                let then = t_fb - 9 * MS - 300_000;
                fb.pose_valid = 1;
                fb.t_feedback_ns = t_fb;
                fb.T_D0_D6_actual = at(sent(then, speed * (then as f64 * 1e-9)));
            }
            d.on_feedback(&fb);
        }
    }

    /// The gate's limiter trails its targets by 2.5 ms: measured from the targets published
    /// and the poses sent for them, and in the horizon beside the pipeline and the robot.
    #[test]
    fn the_horizon_includes_the_gates_limiter_lag() {
        let mut d = LoopDelay::new(9 * MS, true);
        let speed = 15.0;
        run_loop(&mut d, 2000, speed, |_, target| target - speed * 0.0025);
        assert!(d.gate_measured());
        let gate = d.gate_ns() as f64 / 1e6;
        assert!((gate - 2.5).abs() < 0.05, "gate {gate} ms");
        let robot = d.robot_ns() as f64 / 1e6;
        assert!((robot - 9.0).abs() < 0.3, "robot {robot} ms");
        let horizon = d.horizon_ns() as f64 / 1e6;
        assert!(
            (horizon - (0.3 + 2.5 + robot)).abs() < 0.01,
            "horizon {horizon} ms: pipeline + gate + robot"
        );
        // A limiter that keeps up adds nothing.
        let mut d = LoopDelay::new(9 * MS, true);
        run_loop(&mut d, 2000, speed, |_, target| target);
        assert!(d.gate_measured());
        assert!(d.gate_ns() < 50_000, "gate {} ns", d.gate_ns());
    }

    /// A gate holding (the poses sent stand still while the targets move) is not its lag,
    /// nor a target the feedback never names.
    #[test]
    fn a_hold_is_not_taken_for_the_limiters_lag() {
        let mut d = LoopDelay::new(9 * MS, true);
        let speed = 15.0;
        let hold_from = 1_000 * MS + 1000 * 2 * MS;
        run_loop(&mut d, 2000, speed, |t, target| {
            if t < hold_from {
                target - speed * 0.0025
            } else {
                speed * (hold_from as f64 * 1e-9)
            }
        });
        // Only the hold's first few milliseconds, while the poses sent still move, count.
        let gate = d.gate_ns() as f64 / 1e6;
        assert!((gate - 2.5).abs() < 0.1, "gate {gate} ms");
        let mut d = LoopDelay::new(9 * MS, true);
        for i in 0..500u64 {
            let t = 1_000 * MS + i * 2 * MS;
            d.on_target(t, &at(15.0 * (t as f64 * 1e-9)));
            let mut fb = Feedback {
                status: OutputStatus::Ok as u32,
                reference_valid: 1,
                T_D0_D6_reference: at(0.0),
                ..Feedback::default()
            };
            // Stamped between the targets: no target of its own.
            fb.header.timeline.t_sample_ns = t + MS;
            fb.header.timeline.t_out_sent_ns = t + MS + 300_000;
            d.on_feedback(&fb);
        }
        assert!(!d.gate_measured());
        assert_eq!(d.gate_ns(), 0);
    }

    /// Feedback that lies about the pose sent (far behind, ahead, NaN, moving with the targets
    /// but 29 ms behind them) never makes the gate's part larger than its bound.
    #[test]
    fn a_lying_feedback_never_stretches_the_gate_lag_past_its_bound() {
        for lie in 0..4u8 {
            let mut d = LoopDelay::new(9 * MS, true);
            let speed = 15.0;
            run_loop(&mut d, 1500, speed, |t, target| match lie {
                0 => target - 100.0,
                1 => target + 5.0 * ((t / MS) % 7) as f64,
                2 => f64::NAN,
                _ => target - speed * 0.029,
            });
            assert!(
                d.gate_ns() as f64 <= MAX_GATE_LAG_NS,
                "lie {lie}: gate {} ns",
                d.gate_ns()
            );
        }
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
