//! What `dynreg plot` draws: the position the jaw demands versus where the robot is, per axis
//! over time (the seed paper's figures 10-12), and the end-to-end lag distribution.
//!
//! The tracked point is the drill tip when the recording carries the tool transform
//! (`dynreg.arm` metadata, key `T_D6_tool`: a JSON array of 12 numbers in `PoseRows` layout),
//! otherwise the robot flange. The series, all in the robot base frame, mm:
//! - `target`: from `dynreg/target` (registered targets only), at the sample's `t_sample_ns`:
//!   where the measured jaw asks the point to be (`T_D0_D6_measured` when the latency
//!   compensation is on, which is what `T_D0_D6` holds when it is off);
//! - `predicted`: the compensated target (`T_D0_D6` of targets flagged `predicted`), at the
//!   sample's time: what the gate was asked to follow;
//! - `commanded`: from `dynreg/command` (motion allowed), at `t_gate_send_ns`: what the gate
//!   let through (flat while holding);
//! - `actual`: from `dynreg/feedback` (pose read back), at `t_feedback_ns`: where the robot
//!   reported it was;
//! - `true_target` (simulation, `dynreg/truth` of kind jaw): where the *true* jaw asks the
//!   point to be, at `t_true_ns`: the true `T_D0_implant` composed with the registered
//!   relation of the target of the same sample (`T_D0_implant⁻¹ · T_D0_D6_measured`), so the
//!   figure is the tracking error, not the registration's own (a capture from a noisy
//!   reading is a constant offset, calibration's business);
//! - `true_actual` (simulation, `dynreg/truth` of kind robot): where the arm really was, at
//!   the arm model's time.
//!
//! [`Tracking::error_mm`] measures `actual` against `target`, [`Tracking::truth_error_mm`]
//! `true_actual` (or `actual` when the controller published no truth) against
//! `true_target`.
//!
//! Times are seconds since the first sample of the recording.
#![allow(non_snake_case)]

use std::collections::HashMap;

use dynreg_messages::{
    CompensationFlags, HeaderFlags, PoseRows, ProcessKind, TargetFlags, TruthKind,
};
use dynreg_recording::writer::ARM_METADATA;

use dynreg_recording::read::Recording;

/// Which point the series track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrackedPoint {
    /// The robot flange (no tool transform in the recording).
    Flange,
    /// The drill tip, through the recorded `T_D6_tool`.
    ToolTip {
        /// The tool tip in the flange frame, mm.
        t_D6_tool_mm: [f64; 3],
    },
}

impl TrackedPoint {
    /// A short name for titles.
    pub fn name(&self) -> &'static str {
        match self {
            TrackedPoint::Flange => "flange",
            TrackedPoint::ToolTip { .. } => "drill tip",
        }
    }
}

/// One point of a series: time (s) and position (mm, x y z in the robot base).
pub type TrackPoint = (f64, [f64; 3]);

/// The tracking series of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracking {
    /// Which point is tracked.
    pub point: TrackedPoint,
    /// Where the measured jaw demands the point.
    pub target: Vec<TrackPoint>,
    /// The compensated (filtered, predicted) target, when compensation was on.
    pub predicted: Vec<TrackPoint>,
    /// What the gate commanded.
    pub commanded: Vec<TrackPoint>,
    /// Where the robot reported it was.
    pub actual: Vec<TrackPoint>,
    /// Where the true jaw demands the point (simulation only).
    pub true_target: Vec<TrackPoint>,
    /// Where the arm really was (simulation only).
    pub true_actual: Vec<TrackPoint>,
}

/// `a · b` of two rigid poses in [`PoseRows`] layout.
fn compose(a: &PoseRows, b: &PoseRows) -> PoseRows {
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            let mut v = if c == 3 { a[r * 4 + 3] } else { 0.0 };
            for k in 0..3 {
                v += a[r * 4 + k] * b[k * 4 + c];
            }
            out[r * 4 + c] = v;
        }
    }
    out
}

/// The inverse of a rigid pose in [`PoseRows`] layout (transpose the rotation).
fn inverse(a: &PoseRows) -> PoseRows {
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..3 {
            out[r * 4 + c] = a[c * 4 + r];
        }
        out[r * 4 + 3] = -(0..3).map(|k| a[k * 4 + r] * a[k * 4 + 3]).sum::<f64>();
    }
    out
}

/// The distance at each point of `points` to `reference` linearly interpolated at the same
/// time; points outside its span or next to a gap longer than `max_gap_s` are left out.
pub fn distance_to(
    points: &[TrackPoint],
    reference: &[TrackPoint],
    max_gap_s: f64,
) -> Vec<(f64, f64)> {
    let mut reference = reference.to_vec();
    reference.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::with_capacity(points.len());
    for &(t, p) in points {
        let i = reference.partition_point(|(tt, _)| *tt <= t);
        if i == 0 || i >= reference.len() {
            continue;
        }
        let ((t0, a), (t1, b)) = (reference[i - 1], reference[i]);
        if t1 - t0 > max_gap_s {
            continue;
        }
        let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        let d: f64 = (0..3)
            .map(|k| {
                let q = a[k] + f * (b[k] - a[k]);
                (p[k] - q).powi(2)
            })
            .sum();
        out.push((t, d.sqrt()));
    }
    out
}

/// Root mean square and maximum of a series of errors (`None` when empty).
pub fn rms_max(errors: &[(f64, f64)]) -> Option<(f64, f64)> {
    if errors.is_empty() {
        return None;
    }
    let rms = (errors.iter().map(|(_, e)| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().map(|(_, e)| *e).fold(0.0, f64::max);
    Some((rms, max))
}

/// The point at `tool` (in the flange frame) of a flange pose, or `None` if not finite.
fn point_of(T_D0_D6: &PoseRows, tool: [f64; 3]) -> Option<[f64; 3]> {
    let r = T_D0_D6;
    let p = [
        r[0] * tool[0] + r[1] * tool[1] + r[2] * tool[2] + r[3],
        r[4] * tool[0] + r[5] * tool[1] + r[6] * tool[2] + r[7],
        r[8] * tool[0] + r[9] * tool[1] + r[10] * tool[2] + r[11],
    ];
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// The tool transform from `dynreg.arm`, if present and well-formed (an error says why not).
pub fn tool_point(recording: &Recording) -> Result<TrackedPoint, String> {
    let Some(text) = recording
        .metadata(ARM_METADATA)
        .and_then(|m| m.get("T_D6_tool"))
    else {
        return Ok(TrackedPoint::Flange);
    };
    let rows: Vec<f64> = serde_json::from_str(text).map_err(|e| {
        format!("{ARM_METADATA}: T_D6_tool: expected a JSON array of 12 numbers: {e}")
    })?;
    if rows.len() != 12 || rows.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "{ARM_METADATA}: T_D6_tool: expected 12 finite numbers, found {}",
            rows.len()
        ));
    }
    Ok(TrackedPoint::ToolTip {
        t_D6_tool_mm: [rows[3], rows[7], rows[11]],
    })
}

impl Tracking {
    /// Where the series' time 0 is (CLOCK_MONOTONIC ns): the recording's first sample stamp
    /// (the first feedback's log time when it has none).
    pub fn origin_ns(recording: &Recording) -> u64 {
        recording
            .joints
            .iter()
            .map(|s| s.payload.header.timeline.t_sample_ns)
            .chain(
                recording
                    .targets
                    .iter()
                    .map(|s| s.payload.header.timeline.t_sample_ns),
            )
            .filter(|&t| t != 0)
            .min()
            .or_else(|| recording.feedback.iter().map(|s| s.log_time_ns).min())
            .unwrap_or(0)
    }

    /// Extracts the series (the tool transform, when unusable, falls back to the flange and
    /// the error is returned beside the series).
    pub fn from_recording(recording: &Recording) -> (Tracking, Option<String>) {
        let (point, warning) = match tool_point(recording) {
            Ok(p) => (p, None),
            Err(e) => (TrackedPoint::Flange, Some(e)),
        };
        let tool = match point {
            TrackedPoint::Flange => [0.0; 3],
            TrackedPoint::ToolTip { t_D6_tool_mm } => t_D6_tool_mm,
        };
        let t0 = Self::origin_ns(recording);
        let secs = |t: u64| (t as f64 - t0 as f64) / 1e9;
        let or_log = |t: u64, log: u64| if t != 0 { t } else { log };

        let registered = || {
            recording
                .targets
                .iter()
                .filter(|s| TargetFlags(s.payload.flags).contains(TargetFlags::REGISTERED))
        };
        // The measured target: with compensation on, T_D0_D6 is the predicted one.
        let measured = |t: &dynreg_messages::Target| {
            if CompensationFlags(t.compensation).contains(CompensationFlags::ON) {
                t.T_D0_D6_measured
            } else {
                t.T_D0_D6
            }
        };
        let target = registered()
            .filter_map(|s| {
                let t = or_log(s.payload.header.timeline.t_sample_ns, s.log_time_ns);
                point_of(&measured(&s.payload), tool).map(|p| (secs(t), p))
            })
            .collect();
        let predicted = registered()
            .filter(|s| {
                CompensationFlags(s.payload.compensation).contains(CompensationFlags::PREDICTED)
            })
            .filter_map(|s| {
                let t = or_log(s.payload.header.timeline.t_sample_ns, s.log_time_ns);
                point_of(&s.payload.T_D0_D6, tool).map(|p| (secs(t), p))
            })
            .collect();
        // The registered relation of each sample, T_D0_implant⁻¹ · T_D0_D6 (measured): the
        // true jaw composed with it is the target a perfect digitizer would have given.
        let relation: HashMap<(u64, u64), PoseRows> = registered()
            .map(|s| {
                let h = &s.payload.header;
                let x = compose(&inverse(&s.payload.T_D0_implant), &measured(&s.payload));
                ((h.session, h.seq), x)
            })
            .collect();
        let truths = |kind: TruthKind| {
            recording
                .truth
                .iter()
                .filter(move |s| s.payload.kind == kind.code() && s.payload.t_true_ns != 0)
        };
        let true_target = truths(TruthKind::Jaw)
            .filter_map(|s| {
                let h = &s.payload.header;
                let x = relation.get(&(h.session, h.seq))?;
                point_of(&compose(&s.payload.pose, x), tool).map(|p| (secs(s.payload.t_true_ns), p))
            })
            .collect();
        let true_actual = truths(TruthKind::Robot)
            .filter_map(|s| point_of(&s.payload.pose, tool).map(|p| (secs(s.payload.t_true_ns), p)))
            .collect();
        let commanded = recording
            .commands
            .iter()
            .filter(|s| s.payload.motion_allowed != 0)
            .filter_map(|s| {
                let t = or_log(s.payload.header.timeline.t_gate_send_ns, s.log_time_ns);
                point_of(&s.payload.T_D0_D6, tool).map(|p| (secs(t), p))
            })
            .collect();
        let actual = recording
            .feedback
            .iter()
            .filter(|s| s.payload.pose_valid != 0)
            .filter_map(|s| {
                let t = or_log(s.payload.t_feedback_ns, s.log_time_ns);
                point_of(&s.payload.T_D0_D6_actual, tool).map(|p| (secs(t), p))
            })
            .collect();
        (
            Tracking {
                point,
                target,
                predicted,
                commanded,
                actual,
                true_target,
                true_actual,
            },
            warning,
        )
    }

    /// The tracking error over time: at each `actual` point, its distance (mm) to the
    /// `target` series linearly interpolated at the same time. Points outside the target's
    /// time span, or next to a gap in it longer than `max_gap_s`, are left out.
    pub fn error_mm(&self, max_gap_s: f64) -> Vec<(f64, f64)> {
        distance_to(&self.actual, &self.target, max_gap_s)
    }

    /// The tracking error against the truth (simulation): at each point where the arm
    /// really was (`true_actual`; the reported `actual` when the controller published no
    /// truth), its distance to `true_target` at the same time. Empty without a jaw truth.
    pub fn truth_error_mm(&self, max_gap_s: f64) -> Vec<(f64, f64)> {
        let robot = if self.true_actual.is_empty() {
            &self.actual
        } else {
            &self.true_actual
        };
        distance_to(robot, &self.true_target, max_gap_s)
    }

    /// The measured target's own error against the truth (the digitizer's quantisation and
    /// noise as the robot would see it): each target point against `true_target`.
    pub fn target_noise_mm(&self, max_gap_s: f64) -> Vec<(f64, f64)> {
        distance_to(&self.target, &self.true_target, max_gap_s)
    }

    /// True when there is nothing to draw.
    pub fn is_empty(&self) -> bool {
        self.target.is_empty()
            && self.commanded.is_empty()
            && self.actual.is_empty()
            && self.true_target.is_empty()
    }
}

/// The acquisition's nominal period as the recording says it, ns: the first acquisition
/// heartbeat that carries one (`None` for a recording made before heartbeats did).
pub fn recorded_period_ns(recording: &Recording) -> Option<u64> {
    recording
        .status
        .iter()
        .map(|s| &s.payload)
        .find(|s| s.stage == ProcessKind::Acquisition.code() && s.period_ns != 0)
        .map(|s| s.period_ns)
}

/// End-to-end lags (µs) of the non-synthetic feedback, in recorded order.
pub fn e2e_lags_us(recording: &Recording) -> Vec<f64> {
    recording
        .feedback
        .iter()
        .filter(|s| !HeaderFlags(s.payload.header.flags).contains(HeaderFlags::SYNTHETIC))
        .filter_map(|s| s.payload.header.timeline.end_to_end_ns())
        .map(|ns| ns as f64 / 1000.0)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_messages::{POSE_IDENTITY, Target, Truth};
    use dynreg_recording::read::Stamped;

    fn at(x: f64, y: f64, z: f64) -> PoseRows {
        let mut p = POSE_IDENTITY;
        (p[3], p[7], p[11]) = (x, y, z);
        p
    }

    fn stamped<T>(payload: T) -> Stamped<T> {
        Stamped {
            log_time_ns: 0,
            publish_time_ns: 0,
            payload,
        }
    }

    /// The jaw moves along x at 10 mm/s; the digitizer reads it 0.3 mm off; the robot
    /// (flange 50 mm above the jaw) is exactly where the true jaw asks it to be.
    #[test]
    fn the_truth_error_uses_the_registered_relation_and_the_true_poses() {
        let mut rec = Recording::default();
        for i in 0..50u64 {
            let t = 1_000_000_000 + i * 2_000_000;
            let x = 100.0 + 10.0 * (i as f64 * 0.002);
            let mut target = Target {
                registration_id: 1,
                flags: TargetFlags::REGISTERED.bits(),
                T_D0_implant: at(x + 0.3, 0.0, 0.0),
                T_D0_D6: at(x + 0.3, 0.0, 50.0),
                ..Target::default()
            };
            target.header.session = 9;
            target.header.seq = i + 1;
            target.header.timeline.t_sample_ns = t;
            rec.targets.push(stamped(target));
            let mut jaw = Truth {
                kind: TruthKind::Jaw.code(),
                t_true_ns: t,
                pose: at(x, 0.0, 0.0),
                ..Truth::default()
            };
            jaw.header = target.header;
            rec.truth.push(stamped(jaw));
            rec.truth.push(stamped(Truth {
                kind: TruthKind::Robot.code(),
                t_true_ns: t + 1_000_000,
                pose: at(x + 0.01, 0.0, 50.0),
                ..Truth::default()
            }));
        }
        let (tr, _) = Tracking::from_recording(&rec);
        assert_eq!(tr.true_target.len(), 50);
        assert_eq!(tr.true_actual.len(), 50);
        let (rms, max) = rms_max(&tr.truth_error_mm(0.05)).unwrap();
        assert!(rms < 1e-9 && max < 1e-9, "rms {rms} max {max}");
        // The measured target carries the digitizer's 0.3 mm.
        let (rms, _) = rms_max(&tr.target_noise_mm(0.05)).unwrap();
        assert!((rms - 0.3).abs() < 1e-9, "{rms}");
        // Without the arm's truth, the reported poses stand in (none here: nothing to say).
        rec.truth
            .retain(|s| s.payload.kind == TruthKind::Jaw.code());
        let (tr, _) = Tracking::from_recording(&rec);
        assert!(tr.truth_error_mm(0.05).is_empty());
    }

    #[test]
    fn compose_and_inverse_are_rigid() {
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let a: PoseRows = [c, -c, 0.0, 1.0, c, c, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0];
        let i = compose(&inverse(&a), &a);
        for (v, w) in i.iter().zip(POSE_IDENTITY) {
            assert!((v - w).abs() < 1e-12);
        }
    }
}
