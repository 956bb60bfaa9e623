//! `[registration.capture]`: what `register` requires of the data it captures from: a fresh
//! robot pose from a connected output, a fresh unflagged digitizer sample and a still jaw.
//! Every key has a default, so the section may be absent.

use serde::Deserialize;

use crate::Check;

/// `[registration.capture]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// The robot's pose (the newest feedback's `t_feedback_ns`) must have been read no
    /// longer ago than this, by an output whose status is `ok`, ms (1..=10000). Default 200
    /// (the output reads it back every `actual_refresh_ms`, 50, while nothing moves).
    pub robot_max_age_ms: f64,
    /// The newest digitizer sample must have been read (`t_sample_ns`) no longer ago than
    /// this, ms (1..=10000). Default 50.
    pub sample_max_age_ms: f64,
    /// The jaw must have stayed within `still_mm` / `still_deg` of one pose for this long,
    /// ms (0..=10000; 0 = no stillness check). Default 200.
    pub still_ms: f64,
    /// Translation tolerance of the stillness, mm (0.01..=100). Default 1.
    pub still_mm: f64,
    /// Rotation tolerance of the stillness, degrees (0.01..=90). Default 1.
    pub still_deg: f64,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            robot_max_age_ms: 200.0,
            sample_max_age_ms: 50.0,
            still_ms: 200.0,
            still_mm: 1.0,
            still_deg: 1.0,
        }
    }
}

impl CaptureConfig {
    pub(crate) fn validate(&self, check: &mut Check) {
        let k = |name: &str| format!("registration.capture.{name}");
        check.range(&k("robot_max_age_ms"), self.robot_max_age_ms, 1.0, 10_000.0);
        check.range(
            &k("sample_max_age_ms"),
            self.sample_max_age_ms,
            1.0,
            10_000.0,
        );
        check.range(&k("still_ms"), self.still_ms, 0.0, 10_000.0);
        check.range(&k("still_mm"), self.still_mm, 0.01, 100.0);
        check.range(&k("still_deg"), self.still_deg, 0.01, 90.0);
    }
}
