//! The `[gate]` thresholds in internal units (ns, mm, rad), converted once at start.

use super::GateConfig;
use super::feedback::FeedbackLimits;
use super::jaw::JawLimits;
use super::limiter::AxisLimits;

/// The thresholds in internal units (ns, mm, rad).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Params {
    pub hold_after_ns: u64,
    pub fault_after_ns: u64,
    pub hold_repeat_ns: u64,
    pub max_sample_age_ns: u64,
    pub max_joint_step_rad: f64,
    pub sample_period_ns: u64,
    pub max_abs_position_mm: f64,
    pub jaw: JawLimits,
    pub still_time_ns: u64,
    pub lin: AxisLimits,
    pub rot: AxisLimits,
    pub session_overlap_ns: u64,
    pub feedback: FeedbackLimits,
    pub output_timeout_ns: u64,
    pub arm_pose_max_age_ns: u64,
    /// `[plan] feed_mm_s`: the fastest the tool-in-implant relation may change, mm/s.
    pub plan_feed_mm_s: f64,
    /// `[plan] feed_deg_s`, rad/s.
    pub plan_feed_rad_s: f64,
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms * 1e6).round() as u64
}

impl Params {
    pub fn from_config(c: &GateConfig) -> Params {
        Params {
            hold_after_ns: ms_to_ns(c.hold_after_ms),
            fault_after_ns: ms_to_ns(c.fault_after_ms),
            hold_repeat_ns: ms_to_ns(c.hold_repeat_ms),
            max_sample_age_ns: ms_to_ns(c.max_sample_age_ms),
            max_joint_step_rad: c.max_joint_step_deg.to_radians(),
            sample_period_ns: u64::from(c.sample_period_us.max(1)) * 1000,
            max_abs_position_mm: c.max_abs_position_mm,
            jaw: JawLimits::from_config(c),
            still_time_ns: ms_to_ns(c.still_time_ms),
            lin: AxisLimits {
                max_step: c.max_step_mm,
                max_speed: c.max_speed_mm_s,
                max_accel: c.max_accel_mm_s2,
            },
            rot: AxisLimits {
                max_step: c.max_step_deg.to_radians(),
                max_speed: c.max_speed_deg_s.to_radians(),
                max_accel: c.max_accel_deg_s2.to_radians(),
            },
            session_overlap_ns: ms_to_ns(c.session_overlap_ms),
            feedback: FeedbackLimits {
                tolerance_mm: c.feedback_tolerance_mm,
                tolerance_rad: c.feedback_tolerance_deg.to_radians(),
                timeout_ns: ms_to_ns(c.feedback_timeout_ms),
            },
            output_timeout_ns: ms_to_ns(c.output_timeout_ms),
            arm_pose_max_age_ns: ms_to_ns(c.arm_pose_max_age_ms),
            plan_feed_mm_s: dynreg_config::plan::DEFAULT_FEED_MM_S,
            plan_feed_rad_s: dynreg_config::plan::DEFAULT_FEED_DEG_S.to_radians(),
        }
    }
}
