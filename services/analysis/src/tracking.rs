//! What `dynreg plot` draws: the position the jaw demands versus where the robot is, per axis
//! over time (the seed paper's figures 10-12), and the end-to-end lag distribution.
//!
//! The tracked point is the drill tip when the recording carries the tool transform
//! (`dynreg.arm` metadata, key `T_D6_tool`: a JSON array of 12 numbers in `PoseRows` layout),
//! otherwise the robot flange. Three series, all in the robot base frame, mm:
//! - `target`: from `dynreg/target` (registered targets only), at the sample's `t_sample_ns`:
//!   where the jaw asks the point to be;
//! - `commanded`: from `dynreg/command` (motion allowed), at `t_gate_send_ns`: what the gate
//!   let through (flat while holding);
//! - `actual`: from `dynreg/feedback` (pose read back), at `t_feedback_ns`: where the robot
//!   reported it was.
//!
//! Times are seconds since the first sample of the recording.
#![allow(non_snake_case)]

use dynreg_messages::{HeaderFlags, PoseRows, Stage, TargetFlags};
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
    /// Where the jaw demands the point.
    pub target: Vec<TrackPoint>,
    /// What the gate commanded.
    pub commanded: Vec<TrackPoint>,
    /// Where the robot reported it was.
    pub actual: Vec<TrackPoint>,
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
        let t0 = recording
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
            .unwrap_or(0);
        let secs = |t: u64| (t as f64 - t0 as f64) / 1e9;
        let or_log = |t: u64, log: u64| if t != 0 { t } else { log };

        let target = recording
            .targets
            .iter()
            .filter(|s| TargetFlags(s.payload.flags).contains(TargetFlags::REGISTERED))
            .filter_map(|s| {
                let t = or_log(s.payload.header.timeline.t_sample_ns, s.log_time_ns);
                point_of(&s.payload.T_D0_D6, tool).map(|p| (secs(t), p))
            })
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
                commanded,
                actual,
            },
            warning,
        )
    }

    /// The tracking error over time: at each `actual` point, its distance (mm) to the
    /// `target` series linearly interpolated at the same time. Points outside the target's
    /// time span, or next to a gap in it longer than `max_gap_s`, are left out.
    pub fn error_mm(&self, max_gap_s: f64) -> Vec<(f64, f64)> {
        let mut target = self.target.clone();
        target.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out = Vec::with_capacity(self.actual.len());
        for &(t, p) in &self.actual {
            let i = target.partition_point(|(tt, _)| *tt <= t);
            if i == 0 || i >= target.len() {
                continue;
            }
            let ((t0, a), (t1, b)) = (target[i - 1], target[i]);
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

    /// True when there is nothing to draw.
    pub fn is_empty(&self) -> bool {
        self.target.is_empty() && self.commanded.is_empty() && self.actual.is_empty()
    }
}

/// The acquisition's nominal period as the recording says it, ns: the first acquisition
/// heartbeat that carries one (`None` for a recording made before heartbeats did).
pub fn recorded_period_ns(recording: &Recording) -> Option<u64> {
    recording
        .status
        .iter()
        .map(|s| &s.payload)
        .find(|s| s.stage == Stage::Acquisition.code() && s.period_ns != 0)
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
