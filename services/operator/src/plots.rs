//! The live plots, computed from the pipeline's own payloads and stamps (docs/operator.md):
//!
//! - tracking error: the robot's actual flange (`Feedback::T_D0_D6_actual`, pose read back)
//!   against the flange target the measured jaw asks for (`Target::T_D0_D6_measured`, the
//!   registered targets only) at the same time, mm: the target at the feedback's
//!   `t_feedback_ns`, interpolated between the two targets around it by their
//!   `t_sample_ns` (or the newest one when the feedback is newer, within
//!   [`TARGET_GAP_NS`]). The same figure as `dynreg plot`'s tracking error, at the flange;
//! - e2e lag: `Timeline::end_to_end_ns` of each feedback (encoder read to command on the
//!   wire, `t_out_sent_ns − t_sample_ns`), synthetic ones (a hold repeated by the gate's
//!   timer) left out, as `dynreg lag` counts it, ms;
//! - jaw speed: the implant site's speed (`Target::T_D0_implant`), measured by the gate's
//!   own jaw monitor (`dynreg_safety::gate::jaw`: the least-squares slope over `[gate]
//!   speed_window_ms`) with the gate's limits, so the page shows the speed the gate judges
//!   (`motion_speed_mm_s` holds), mm/s.
//!
//! Each series keeps the largest value of every 20 ms ([`crate::series`]).

#![allow(non_snake_case)]

use dynreg_kinematics::pose::from_rows;
use dynreg_messages::{Feedback, HeaderFlags, PoseRows, Target, TargetFlags};
use dynreg_safety::gate::jaw::{JawLimits, JawMonitor};

use crate::series::Series;

/// Targets kept for the tracking error: 128 ms at 500 Hz, more than the pipeline's lag.
const TARGETS: usize = 64;

/// The longest gap between two targets (or from the newest to a feedback) the tracking
/// error bridges: 50 ms.
pub const TARGET_GAP_NS: u64 = 50_000_000;

fn translation(p: &PoseRows) -> [f64; 3] {
    [p[3], p[7], p[11]]
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn finite(p: [f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The three plots and what they are computed from.
#[derive(Debug, Clone)]
pub struct Plots {
    /// Tracking error, mm.
    pub tracking_error_mm: Series,
    /// End-to-end lag, ms.
    pub e2e_lag_ms: Series,
    /// Jaw speed, mm/s.
    pub jaw_speed_mm_s: Series,
    /// The newest registered targets: (t_sample_ns, flange target translation).
    targets: [(u64, [f64; 3]); TARGETS],
    /// Where the next target goes in `targets`; `n` of them are valid.
    next: usize,
    n: usize,
    /// The gate's jaw monitor, its limits and the session it measures.
    jaw: JawMonitor,
    jaw_limits: JawLimits,
    jaw_session: u64,
}

impl Plots {
    /// Empty plots, every buffer allocated once; the jaw measured with the gate's `limits`.
    pub fn new(jaw_limits: JawLimits) -> Self {
        Self {
            tracking_error_mm: Series::new(),
            e2e_lag_ms: Series::new(),
            jaw_speed_mm_s: Series::new(),
            targets: [(0, [0.0; 3]); TARGETS],
            next: 0,
            n: 0,
            jaw: JawMonitor::new(),
            jaw_limits,
            jaw_session: 0,
        }
    }

    /// A target: the jaw's speed, and the flange target for the tracking error.
    pub fn target(&mut self, t: &Target) {
        let at = t.header.timeline.t_sample_ns;
        if at == 0 {
            return;
        }
        if t.header.session != self.jaw_session {
            self.jaw.reset(); // as the gate does for a new session
            self.jaw_session = t.header.session;
        }
        if let Ok(implant) = from_rows(&t.T_D0_implant) {
            let r = self.jaw.push(at, &implant, false, &self.jaw_limits);
            if r.known {
                self.jaw_speed_mm_s.push(at, r.speed_mm_s);
            }
        }
        let flange = translation(&t.T_D0_D6_measured);
        if TargetFlags(t.flags).contains(TargetFlags::REGISTERED) && finite(flange) {
            if self.n > 0 && at < self.newest().0 {
                self.n = 0; // a new session: the old targets are not this one's
            }
            self.targets[self.next] = (at, flange);
            self.next = (self.next + 1) % TARGETS;
            self.n = (self.n + 1).min(TARGETS);
        }
    }

    fn newest(&self) -> (u64, [f64; 3]) {
        self.targets[(self.next + TARGETS - 1) % TARGETS]
    }

    /// The flange target at `t_ns`: interpolated between the two targets around it, or the
    /// newest when `t_ns` is after it by at most [`TARGET_GAP_NS`].
    fn target_at(&self, t_ns: u64) -> Option<[f64; 3]> {
        if self.n == 0 {
            return None;
        }
        let (newest_t, newest) = self.newest();
        if t_ns >= newest_t {
            return (t_ns - newest_t <= TARGET_GAP_NS).then_some(newest);
        }
        // Walk back from the newest to the first target not after t_ns.
        let mut later = (newest_t, newest);
        for k in 2..=self.n {
            let (ta, a) = self.targets[(self.next + TARGETS - k) % TARGETS];
            if ta <= t_ns {
                let (tb, b) = later;
                if tb - ta > TARGET_GAP_NS {
                    return None;
                }
                let f = (t_ns - ta) as f64 / (tb - ta) as f64;
                return Some([
                    a[0] + f * (b[0] - a[0]),
                    a[1] + f * (b[1] - a[1]),
                    a[2] + f * (b[2] - a[2]),
                ]);
            }
            later = (ta, a);
        }
        None
    }

    /// Feedback: the e2e lag and, with a pose read back, the tracking error.
    pub fn feedback(&mut self, f: &Feedback) {
        let line = &f.header.timeline;
        if !HeaderFlags(f.header.flags).contains(HeaderFlags::SYNTHETIC)
            && let Some(lag) = line.end_to_end_ns()
        {
            self.e2e_lag_ms.push(line.t_out_sent_ns, lag as f64 / 1e6);
        }
        let actual = translation(&f.T_D0_D6_actual);
        if f.pose_valid != 0
            && f.t_feedback_ns != 0
            && finite(actual)
            && let Some(target) = self.target_at(f.t_feedback_ns)
        {
            self.tracking_error_mm
                .push(f.t_feedback_ns, distance(actual, target));
        }
    }
}

#[cfg(test)]
mod tests {
    use dynreg_messages::POSE_IDENTITY;

    use super::*;

    const MS: u64 = 1_000_000;

    fn plots() -> Plots {
        Plots::new(JawLimits::from_config(
            &dynreg_config::gate::GateConfig::default(),
        ))
    }

    fn pose(x: f64) -> PoseRows {
        let mut p = POSE_IDENTITY;
        p[3] = x;
        p
    }

    fn target(t_ns: u64, jaw_x: f64, flange_x: f64) -> Target {
        let mut t = Target::default();
        t.header.timeline.t_sample_ns = t_ns;
        t.flags = TargetFlags::REGISTERED.bits();
        t.T_D0_implant = pose(jaw_x);
        t.T_D0_D6_measured = pose(flange_x);
        t
    }

    #[test]
    fn jaw_speed_is_the_gates_measure_over_its_window() {
        let mut p = plots();
        // 10 mm/s: 0.02 mm per 2 ms sample.
        for i in 0..100u64 {
            p.target(&target(1000 * MS + i * 2 * MS, i as f64 * 0.02, 0.0));
        }
        let v = p.jaw_speed_mm_s.last().unwrap();
        assert!((v - 10.0).abs() < 1e-6, "{v}");
    }

    #[test]
    fn tracking_error_is_against_the_target_at_the_feedbacks_time() {
        let mut p = plots();
        p.target(&target(1000 * MS, 0.0, 10.0));
        p.target(&target(1002 * MS, 0.0, 12.0));
        let mut f = Feedback {
            pose_valid: 1,
            T_D0_D6_actual: pose(10.0),
            t_feedback_ns: 1001 * MS, // the target there: 11.0
            ..Feedback::default()
        };
        p.feedback(&f);
        assert!((p.tracking_error_mm.last().unwrap() - 1.0).abs() < 1e-9);
        // After the newest target, within 50 ms: the newest.
        f.t_feedback_ns = 1040 * MS;
        p.feedback(&f);
        assert!((p.tracking_error_mm.last().unwrap() - 2.0).abs() < 1e-9);
        // Too long after: no point.
        f.t_feedback_ns = 1100 * MS;
        f.T_D0_D6_actual = pose(100.0);
        p.feedback(&f);
        assert!(p.tracking_error_mm.last().unwrap() < 3.0);
        // No pose read back: no point either.
        f.pose_valid = 0;
        f.t_feedback_ns = 1041 * MS;
        p.feedback(&f);
        assert!(p.tracking_error_mm.last().unwrap() < 3.0);
    }

    #[test]
    fn an_unregistered_target_gives_no_tracking_error() {
        let mut p = plots();
        let mut t = target(1000 * MS, 0.0, 10.0);
        t.flags = 0;
        p.target(&t);
        let f = Feedback {
            pose_valid: 1,
            t_feedback_ns: 1000 * MS,
            ..Feedback::default()
        };
        p.feedback(&f);
        assert!(p.tracking_error_mm.last().is_none());
    }

    #[test]
    fn e2e_lag_is_sample_to_wire_and_skips_synthetic_feedback() {
        let mut p = plots();
        let mut f = Feedback::default();
        f.header.timeline.t_sample_ns = 1000 * MS;
        f.header.timeline.t_out_sent_ns = 1003 * MS;
        p.feedback(&f);
        assert_eq!(p.e2e_lag_ms.last(), Some(3.0));
        f.header.flags = HeaderFlags::SYNTHETIC.bits();
        f.header.timeline.t_out_sent_ns = 1100 * MS;
        p.feedback(&f);
        assert_eq!(p.e2e_lag_ms.last(), Some(3.0), "a repeated hold is no lag");
    }
}
