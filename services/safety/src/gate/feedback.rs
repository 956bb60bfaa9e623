//! Robot feedback against the commands: the history of commanded poses, the lag-aware
//! mismatch test and the "robot at rest" test that decides whether a mismatch fault's cause
//! is gone.

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};

/// Commanded poses remembered: two lag allowances at up to ~5 kHz for the longest allowed
/// allowance (1 s) would need more, so the window is also bounded by this count; at the 2 ms
/// period it spans 2 s.
pub(crate) const HISTORY: usize = 1024;

/// Thresholds in internal units.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FeedbackLimits {
    pub tolerance_mm: f64,
    pub tolerance_rad: f64,
    pub timeout_ns: u64,
}

/// A robot pose the output reported.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RobotReport {
    pub pose: Pose,
    /// Joints, when the output knew them and they were finite.
    pub q: Option<[f64; 6]>,
    /// When the pose was read (monotonic ns).
    pub t_ns: u64,
}

/// The feedback monitor.
#[derive(Debug, Clone)]
pub(crate) struct FeedbackMonitor {
    /// (when, pose) of each command, together: remembering one touches one slot.
    commands: Vec<(u64, Pose)>,
    head: usize,
    len: usize,
    mismatch_since: Option<u64>,
    /// The latest valid report.
    pub latest: Option<RobotReport>,
    /// Where the robot came to rest (the report it has stayed within tolerance of since).
    rest_anchor: Option<(u64, Pose)>,
}

/// The verdict on one feedback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Verdict {
    /// No command old enough to judge against, or no pose.
    Unjudged,
    /// The robot is where the commands could have taken it.
    Agrees,
    /// It is not, for this long so far (ns), and by this much (mm, rad: to the nearest
    /// command in the window).
    Disagrees {
        for_ns: u64,
        off_mm: f64,
        off_rad: f64,
    },
}

impl FeedbackMonitor {
    pub fn new() -> FeedbackMonitor {
        FeedbackMonitor {
            commands: vec![(0, Pose::identity()); HISTORY],
            head: 0,
            len: 0,
            mismatch_since: None,
            latest: None,
            rest_anchor: None,
        }
    }

    /// Forget the command history (disarmed: nothing commanded is to be compared).
    pub fn clear_commands(&mut self) {
        self.head = 0;
        self.len = 0;
        self.mismatch_since = None;
    }

    /// Remember a motion-allowed command.
    pub fn commanded(&mut self, t_ns: u64, pose: &Pose) {
        self.commands[self.head] = (t_ns, *pose);
        self.head = (self.head + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
    }

    /// The newest command at index k back (0 = newest).
    fn back(&self, k: usize) -> (u64, &Pose) {
        let i = (self.head + HISTORY - 1 - k) % HISTORY;
        let (t, pose) = &self.commands[i];
        (*t, pose)
    }

    /// Judge a report read at `report.t_ns`: it must be within tolerance of one of the
    /// commands from the newest that is at least `timeout` old up to the newest overall
    /// (the robot may lag by up to `timeout`, and may be anywhere on the way since).
    pub fn judge(&mut self, report: &RobotReport, l: &FeedbackLimits) -> Verdict {
        self.note_rest(report, l);
        self.latest = Some(*report);
        let now = report.t_ns;
        let Some(cutoff) = now.checked_sub(l.timeout_ns) else {
            self.mismatch_since = None;
            return Verdict::Unjudged;
        };
        // Judge only once a command is old enough (the history is in time order).
        if self.len == 0 || self.back(self.len - 1).0 > cutoff {
            self.mismatch_since = None;
            return Verdict::Unjudged;
        }
        // Commands newer than the cutoff, plus the newest at or before it: the robot must be
        // near one of them. Newest first, so a robot that keeps up agrees at the first look.
        let (mut best_mm, mut best_rad) = (f64::INFINITY, f64::INFINITY);
        let mut best_score = f64::INFINITY;
        for k in 0..self.len {
            let (t, pose) = self.back(k);
            let mm = translation_distance_mm(pose, &report.pose);
            if mm / l.tolerance_mm < best_score {
                let rad = rotation_distance_rad(pose, &report.pose);
                let score = (mm / l.tolerance_mm).max(rad / l.tolerance_rad);
                if score < best_score {
                    (best_score, best_mm, best_rad) = (score, mm, rad);
                }
                if best_score <= 1.0 {
                    self.mismatch_since = None;
                    return Verdict::Agrees;
                }
            }
            if t <= cutoff {
                break;
            }
        }
        let since = *self.mismatch_since.get_or_insert(now);
        Verdict::Disagrees {
            for_ns: now - since,
            off_mm: best_mm,
            off_rad: best_rad,
        }
    }

    fn note_rest(&mut self, report: &RobotReport, l: &FeedbackLimits) {
        let moved = match &self.rest_anchor {
            None => true,
            Some((_, anchor)) => {
                translation_distance_mm(anchor, &report.pose) > l.tolerance_mm
                    || rotation_distance_rad(anchor, &report.pose) > l.tolerance_rad
            }
        };
        if moved {
            self.rest_anchor = Some((report.t_ns, report.pose));
        }
    }

    /// True unless fresh feedback shows the robot still moving on its own: no report within
    /// `timeout` of `now` (nothing reports motion), or the reports have stayed within
    /// tolerance of one pose for at least `timeout`.
    pub fn robot_at_rest(&self, now: u64, l: &FeedbackLimits) -> bool {
        let Some(latest) = &self.latest else {
            return true;
        };
        if now.saturating_sub(latest.t_ns) > l.timeout_ns {
            return true;
        }
        match &self.rest_anchor {
            Some((since, _)) => latest.t_ns.saturating_sub(*since) >= l.timeout_ns,
            None => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

    const L: FeedbackLimits = FeedbackLimits {
        tolerance_mm: 1.0,
        tolerance_rad: 0.05,
        timeout_ns: 100_000_000,
    };

    fn at(x: f64) -> Pose {
        from_translation_xyz_fixed_deg([x, 0.0, 0.0], [0.0, 0.0, 0.0])
    }

    fn report(t: u64, x: f64) -> RobotReport {
        RobotReport {
            pose: at(x),
            q: None,
            t_ns: t,
        }
    }

    #[test]
    fn a_lagging_robot_agrees_a_stuck_one_does_not() {
        let mut f = FeedbackMonitor::new();
        let ms = 1_000_000;
        // Commands move 0.1 mm per 2 ms (50 mm/s) for 400 ms.
        for k in 0..200u64 {
            f.commanded(k * 2 * ms, &at(k as f64 * 0.1));
        }
        let t = 398 * ms;
        // Lagging 80 ms behind (robot at the command of t − 80 ms): agrees.
        assert_eq!(f.judge(&report(t, 15.9), &L), Verdict::Agrees);
        // Not judged before any command is `timeout` old.
        let mut young = FeedbackMonitor::new();
        young.commanded(0, &at(0.0));
        assert_eq!(young.judge(&report(50 * ms, 30.0), &L), Verdict::Unjudged);
        // Stuck at the start: disagrees, and the time counts up.
        match f.judge(&report(t, 0.0), &L) {
            Verdict::Disagrees {
                for_ns: 0, off_mm, ..
            } => assert!(off_mm > 14.0),
            v => panic!("{v:?}"),
        }
        match f.judge(&report(t + 10 * ms, 0.0), &L) {
            Verdict::Disagrees { for_ns, .. } => assert_eq!(for_ns, 10 * ms),
            v => panic!("{v:?}"),
        }
    }

    #[test]
    fn rest_needs_a_steady_pose_for_the_timeout() {
        let mut f = FeedbackMonitor::new();
        let ms = 1_000_000;
        assert!(f.robot_at_rest(0, &L));
        for k in 0..20u64 {
            f.judge(&report(k * 10 * ms, k as f64 * 2.0), &L); // moving 2 mm per 10 ms
        }
        assert!(!f.robot_at_rest(190 * ms, &L));
        for k in 20..40u64 {
            f.judge(&report(k * 10 * ms, 38.0), &L);
        }
        assert!(f.robot_at_rest(390 * ms, &L));
        // Silence counts as rest too: nothing says it moves.
        let mut g = FeedbackMonitor::new();
        g.judge(&report(0, 0.0), &L);
        g.judge(&report(10 * ms, 5.0), &L);
        assert!(!g.robot_at_rest(20 * ms, &L));
        assert!(g.robot_at_rest(200 * ms, &L));
    }
}
