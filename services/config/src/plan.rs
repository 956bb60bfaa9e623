//! The optional `[plan]` section: treatment-plan steps, each a drill-tip pose relative to the
//! implant site (`T_implant_tool`).

use std::collections::HashSet;

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use serde::Deserialize;

use crate::Check;
use crate::cell::MAX_TRANSLATION_MM;

/// The `[plan]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanConfig {
    /// `[[plan.steps]]`, in treatment order; may be empty.
    #[serde(default)]
    pub steps: Vec<PlanStep>,
    /// The feed of a move along the plan (`dynreg step`): the fastest the drill tip, and the
    /// flange, move relative to the jaw between two plan steps, mm/s (0.01..=10). The jaw's
    /// own motion is still followed at the gate's tracking speed.
    #[serde(default = "default_feed_mm_s")]
    pub feed_mm_s: f64,
    /// The angular feed of such a move, deg/s (0.01..=30).
    #[serde(default = "default_feed_deg_s")]
    pub feed_deg_s: f64,
}

/// `[plan] feed_mm_s` by default: a drilling feed.
pub const DEFAULT_FEED_MM_S: f64 = 1.0;
/// `[plan] feed_deg_s` by default.
pub const DEFAULT_FEED_DEG_S: f64 = 1.0;

fn default_feed_mm_s() -> f64 {
    DEFAULT_FEED_MM_S
}

fn default_feed_deg_s() -> f64 {
    DEFAULT_FEED_DEG_S
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            steps: Vec::new(),
            feed_mm_s: DEFAULT_FEED_MM_S,
            feed_deg_s: DEFAULT_FEED_DEG_S,
        }
    }
}

/// One `[[plan.steps]]` entry: the tool (drill tip) pose in the implant frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanStep {
    /// Unique, non-empty name (`approach`, `entry`, ...).
    pub name: String,
    /// Drill tip position in the implant frame, mm.
    pub translation_mm: [f64; 3],
    /// Drill orientation in the implant frame, X-Y-Z fixed angles, degrees; default 0.
    #[serde(default)]
    pub xyz_fixed_deg: [f64; 3],
}

impl PlanStep {
    /// `T_implant_tool` of this step.
    #[allow(non_snake_case)]
    pub fn T_implant_tool(&self) -> Pose {
        from_translation_xyz_fixed_deg(self.translation_mm, self.xyz_fixed_deg)
    }
}

impl PlanConfig {
    pub(crate) fn validate(&self, check: &mut Check) {
        check.range("plan.feed_mm_s", self.feed_mm_s, 0.01, 10.0);
        check.range("plan.feed_deg_s", self.feed_deg_s, 0.01, 30.0);
        let mut seen = HashSet::new();
        for (i, step) in self.steps.iter().enumerate() {
            let key = format!("plan.steps[{i}]");
            check.require(
                &format!("{key}.name"),
                !step.name.trim().is_empty(),
                "expected a non-empty name",
            );
            check.require(
                &format!("{key}.name"),
                seen.insert(step.name.as_str()),
                format!("duplicate step name `{}`", step.name),
            );
            for (j, &v) in step.translation_mm.iter().enumerate() {
                check.range(
                    &format!("{key}.translation_mm[{j}]"),
                    v,
                    -MAX_TRANSLATION_MM,
                    MAX_TRANSLATION_MM,
                );
            }
            for (j, &v) in step.xyz_fixed_deg.iter().enumerate() {
                check.range(&format!("{key}.xyz_fixed_deg[{j}]"), v, -180.0, 180.0);
            }
        }
    }

    /// The step called `name`.
    pub fn step(&self, name: &str) -> Option<&PlanStep> {
        self.steps.iter().find(|s| s.name == name)
    }
}
