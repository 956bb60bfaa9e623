//! The `[gate]` section: every threshold of the safety gate, each in the unit its name says.
//!
//! Every key has a default (the values below), so a file may set only what it changes; an
//! unknown key is still an error. docs/gate.md explains each rule the keys belong to.

use dynreg_messages::GateMode;
use serde::Deserialize;

use crate::Check;

/// A gate mode named in the config (`track`, `stop-and-replan`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub struct GateModeName(pub GateMode);

impl TryFrom<String> for GateModeName {
    type Error = String;
    fn try_from(name: String) -> Result<Self, String> {
        GateMode::from_name(&name).map(GateModeName).ok_or_else(|| {
            let names: Vec<&str> = GateMode::ALL.iter().map(|m| m.name()).collect();
            format!(
                "unknown gate mode `{name}`, expected one of {}",
                names.join(", ")
            )
        })
    }
}

impl Default for GateModeName {
    fn default() -> Self {
        GateModeName(GateMode::Track)
    }
}

/// The `[gate]` section. Times in ms, lengths in mm, angles in degrees (the file's units;
/// the gate converts once, at start).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    /// Mode at start: `track` (follow the jaw) or `stop-and-replan` (hold on motion, resume
    /// from the new pose once still). Default `track`.
    pub mode: GateModeName,
    /// The acquisition period the per-sample rules are judged at, µs: not a `[gate]` key,
    /// it is `acquisition.period_us` (set when the cell is parsed). Default 2000.
    #[serde(skip)]
    pub sample_period_us: u32,

    // --- stale input ---
    /// No valid target for this long → Holding (`stale-input`), ms. Default 6 (3 periods).
    pub hold_after_ms: f64,
    /// No valid target for this long → Faulted (`stale-fault`), ms. Default 100.
    pub fault_after_ms: f64,
    /// While input is stale the gate repeats its hold command this often, ms. Default 2.
    pub hold_repeat_ms: f64,
    /// A target whose encoder read (`t_sample_ns`) is older than this when it reaches the
    /// gate counts as stale, ms. Always on: 0 is refused (it used to switch the check off).
    /// Default 20.
    pub max_sample_age_ms: f64,

    // --- invalid input ---
    /// Largest digitizer joint change between consecutive samples of one session, degrees per
    /// sample (scaled by the seq gap when samples were lost); more → Faulted
    /// (`encoder-jump`). Default 2.
    pub max_joint_step_deg: f64,
    /// Any target position (flange or implant) farther than this from the robot base is
    /// absurd → `invalid-value`, mm. Default 5000.
    pub max_abs_position_mm: f64,

    // --- jaw motion ---
    /// stop-and-replan: jaw displacement from the pose at arming / release that counts as
    /// motion, mm. Default 1.
    pub motion_displacement_mm: f64,
    /// stop-and-replan: jaw rotation from the pose at arming / release that counts as
    /// motion, degrees. Default 1.
    pub motion_displacement_deg: f64,
    /// Jaw speed that counts as motion in both modes (track follows slower motion), mm/s.
    /// Default 30 (above a 0.2 mm, 10 Hz tremor's ≈ 19 mm/s peaks).
    pub motion_speed_mm_s: f64,
    /// Jaw angular speed that counts as motion in both modes, degrees/s. Default 20.
    pub motion_speed_deg_s: f64,
    /// Consecutive samples a motion criterion must hold before the gate holds (debounce),
    /// 1..=50. Default 2 (the hold comes one sample after the crossing).
    pub motion_debounce_samples: u32,
    /// Window over which jaw speed is measured (the least-squares slope of the jaw pose over
    /// its samples; measured once half a window is there), ms, up to 100. Longer is quieter
    /// but slower to react. Default 10.
    pub speed_window_ms: f64,
    /// Below this jaw speed the jaw counts as still (stop-and-replan release), mm/s.
    /// Default 2.
    pub still_speed_mm_s: f64,
    /// Below this jaw angular speed the jaw counts as still, degrees/s. Default 2.
    pub still_speed_deg_s: f64,
    /// How long the jaw must stay still (stop-and-replan) or followable (track) before a
    /// motion hold is released; also the settle time after a target step, ms. Default 300.
    pub still_time_ms: f64,

    // --- commanded motion ---
    /// Largest step of the commanded flange position per command, and largest target jump
    /// between consecutive samples before the gate holds (`step-limit`), mm. Default 1.
    pub max_step_mm: f64,
    /// The same for orientation, degrees. Default 1.
    pub max_step_deg: f64,
    /// Cartesian speed limit of the commanded flange position, mm/s (`speed-limit` while
    /// limiting). Default 50.
    pub max_speed_mm_s: f64,
    /// Angular speed limit of the commanded flange orientation, degrees/s. Default 30.
    pub max_speed_deg_s: f64,
    /// Cartesian acceleration limit (speeding up, and braking toward a target), mm/s²
    /// (`accel-limit` while limiting). Default 1000.
    pub max_accel_mm_s2: f64,
    /// Angular acceleration limit, degrees/s². Default 500.
    pub max_accel_deg_s2: f64,

    // --- the robot ---
    /// A joint closer than this to its limit → Holding (`near-joint-limit`), degrees.
    /// Default 5.
    pub joint_limit_margin_deg: f64,
    /// Inverse condition number σmin/σmax of the robot Jacobian below which a pose counts as
    /// near a singularity (`near-singularity`), 0..1. Default 0.02.
    pub min_conditioning: f64,
    /// Length that makes the Jacobian's mm/rad rows comparable to its rad/rad rows for the
    /// conditioning, mm. Default 500.
    pub conditioning_length_mm: f64,
    /// Lower corner of the allowed flange-position box in the robot base frame, mm
    /// (`outside-workspace`). Default [150, -600, 100].
    pub workspace_min_mm: [f64; 3],
    /// Upper corner of the allowed flange-position box, mm. Default [1000, 600, 1300].
    pub workspace_max_mm: [f64; 3],

    // --- sessions ---
    /// Targets of two acquisition sessions interleaving within this window → Faulted
    /// (`two-sessions`); a clean change is a swap (`new-session` hold), ms. Default 50.
    pub session_overlap_ms: f64,

    // --- robot feedback ---
    /// The robot's actual flange position may differ from what the gate commanded by this
    /// much (after the lag allowance below), mm. Default 5.
    pub feedback_tolerance_mm: f64,
    /// The same for orientation, degrees. Default 3.
    pub feedback_tolerance_deg: f64,
    /// The robot's lag allowance and the time a disagreement must last before
    /// `feedback-mismatch` faults: feedback is compared with commands at least this old, ms.
    /// Default 200.
    pub feedback_timeout_ms: f64,

    // --- the output ---
    /// While armed, no feedback from the output for this long (by arrival), or an output
    /// status other than `ok`, holds (`output-lost`); tracking resumes through a bounded
    /// approach from the output's reference pose, ms. Default 20: a few 2 ms periods plus
    /// the slave mode's 8 ms controller cycle.
    pub output_timeout_ms: f64,
    /// `arm` needs a robot pose the output read (`t_feedback_ns`) no older than this, with
    /// the output's status `ok`, ms. Default 200.
    pub arm_pose_max_age_ms: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            mode: GateModeName::default(),
            sample_period_us: 2000,
            hold_after_ms: 6.0,
            fault_after_ms: 100.0,
            hold_repeat_ms: 2.0,
            max_sample_age_ms: 20.0,
            max_joint_step_deg: 2.0,
            max_abs_position_mm: 5000.0,
            motion_displacement_mm: 1.0,
            motion_displacement_deg: 1.0,
            motion_speed_mm_s: 30.0,
            motion_speed_deg_s: 20.0,
            motion_debounce_samples: 2,
            speed_window_ms: 10.0,
            still_speed_mm_s: 2.0,
            still_speed_deg_s: 2.0,
            still_time_ms: 300.0,
            max_step_mm: 1.0,
            max_step_deg: 1.0,
            max_speed_mm_s: 50.0,
            max_speed_deg_s: 30.0,
            max_accel_mm_s2: 1000.0,
            max_accel_deg_s2: 500.0,
            joint_limit_margin_deg: 5.0,
            min_conditioning: 0.02,
            conditioning_length_mm: 500.0,
            workspace_min_mm: [150.0, -600.0, 100.0],
            workspace_max_mm: [1000.0, 600.0, 1300.0],
            session_overlap_ms: 50.0,
            feedback_tolerance_mm: 5.0,
            feedback_tolerance_deg: 3.0,
            feedback_timeout_ms: 200.0,
            output_timeout_ms: 20.0,
            arm_pose_max_age_ms: 200.0,
        }
    }
}

impl GateConfig {
    /// Range and consistency checks; the first failure is recorded in `check` with its key
    /// (`gate.<key>`). Public so the gate can refuse a config built in code, too.
    pub fn validate(&self, check: &mut Check) {
        let c = check;
        c.range("gate.hold_after_ms", self.hold_after_ms, 0.1, 10_000.0);
        c.range("gate.fault_after_ms", self.fault_after_ms, 0.1, 60_000.0);
        c.require(
            "gate.fault_after_ms",
            self.fault_after_ms > self.hold_after_ms,
            format!(
                "must be longer than gate.hold_after_ms ({} ms), found {} ms",
                self.hold_after_ms, self.fault_after_ms
            ),
        );
        c.range("gate.hold_repeat_ms", self.hold_repeat_ms, 0.1, 1000.0);
        // The age check cannot be switched off: a backlog of old samples must never move
        // the robot.
        c.require(
            "gate.max_sample_age_ms",
            self.max_sample_age_ms > 0.0 || self.max_sample_age_ms.is_nan(),
            format!(
                "must be above 0 (the sample age check cannot be turned off), found {}",
                self.max_sample_age_ms
            ),
        );
        c.range(
            "gate.max_sample_age_ms",
            self.max_sample_age_ms,
            0.1,
            10_000.0,
        );
        c.range(
            "gate.max_joint_step_deg",
            self.max_joint_step_deg,
            0.001,
            180.0,
        );
        c.range(
            "gate.max_abs_position_mm",
            self.max_abs_position_mm,
            1.0,
            1.0e6,
        );
        c.range(
            "gate.motion_displacement_mm",
            self.motion_displacement_mm,
            0.001,
            1000.0,
        );
        c.range(
            "gate.motion_displacement_deg",
            self.motion_displacement_deg,
            0.001,
            180.0,
        );
        c.range(
            "gate.motion_speed_mm_s",
            self.motion_speed_mm_s,
            0.001,
            10_000.0,
        );
        c.range(
            "gate.motion_speed_deg_s",
            self.motion_speed_deg_s,
            0.001,
            10_000.0,
        );
        c.int_range(
            "gate.motion_debounce_samples",
            i64::from(self.motion_debounce_samples),
            1,
            50,
        );
        c.range("gate.speed_window_ms", self.speed_window_ms, 0.1, 100.0);
        c.range(
            "gate.still_speed_mm_s",
            self.still_speed_mm_s,
            0.0001,
            10_000.0,
        );
        c.range(
            "gate.still_speed_deg_s",
            self.still_speed_deg_s,
            0.0001,
            10_000.0,
        );
        c.require(
            "gate.still_speed_mm_s",
            self.still_speed_mm_s < self.motion_speed_mm_s,
            format!(
                "must be below gate.motion_speed_mm_s ({} mm/s), found {} mm/s",
                self.motion_speed_mm_s, self.still_speed_mm_s
            ),
        );
        c.require(
            "gate.still_speed_deg_s",
            self.still_speed_deg_s < self.motion_speed_deg_s,
            format!(
                "must be below gate.motion_speed_deg_s ({} deg/s), found {} deg/s",
                self.motion_speed_deg_s, self.still_speed_deg_s
            ),
        );
        c.range("gate.still_time_ms", self.still_time_ms, 0.0, 60_000.0);
        c.range("gate.max_step_mm", self.max_step_mm, 0.001, 100.0);
        c.range("gate.max_step_deg", self.max_step_deg, 0.001, 90.0);
        c.range("gate.max_speed_mm_s", self.max_speed_mm_s, 0.001, 10_000.0);
        c.range(
            "gate.max_speed_deg_s",
            self.max_speed_deg_s,
            0.001,
            10_000.0,
        );
        // Jaw motion the gate calls followable must be motion the robot may follow, or the
        // command would trail further and further behind.
        c.require(
            "gate.motion_speed_mm_s",
            self.motion_speed_mm_s <= self.max_speed_mm_s,
            format!(
                "must not exceed gate.max_speed_mm_s ({} mm/s), found {} mm/s",
                self.max_speed_mm_s, self.motion_speed_mm_s
            ),
        );
        c.require(
            "gate.motion_speed_deg_s",
            self.motion_speed_deg_s <= self.max_speed_deg_s,
            format!(
                "must not exceed gate.max_speed_deg_s ({} deg/s), found {} deg/s",
                self.max_speed_deg_s, self.motion_speed_deg_s
            ),
        );
        c.range("gate.max_accel_mm_s2", self.max_accel_mm_s2, 0.001, 1.0e6);
        c.range("gate.max_accel_deg_s2", self.max_accel_deg_s2, 0.001, 1.0e6);
        c.range(
            "gate.joint_limit_margin_deg",
            self.joint_limit_margin_deg,
            0.0,
            90.0,
        );
        c.range("gate.min_conditioning", self.min_conditioning, 0.0, 0.99);
        c.range(
            "gate.conditioning_length_mm",
            self.conditioning_length_mm,
            1.0,
            10_000.0,
        );
        for axis in 0..3 {
            let name = ["x", "y", "z"][axis];
            let (lo, hi) = (self.workspace_min_mm[axis], self.workspace_max_mm[axis]);
            c.range(&format!("gate.workspace_min_mm[{axis}]"), lo, -1.0e5, 1.0e5);
            c.range(&format!("gate.workspace_max_mm[{axis}]"), hi, -1.0e5, 1.0e5);
            c.require(
                &format!("gate.workspace_max_mm[{axis}]"),
                hi > lo,
                format!(
                    "{name}: must be above gate.workspace_min_mm[{axis}] ({lo} mm), found {hi} mm"
                ),
            );
        }
        c.range(
            "gate.session_overlap_ms",
            self.session_overlap_ms,
            0.1,
            60_000.0,
        );
        c.range(
            "gate.feedback_tolerance_mm",
            self.feedback_tolerance_mm,
            0.001,
            1000.0,
        );
        c.range(
            "gate.feedback_tolerance_deg",
            self.feedback_tolerance_deg,
            0.001,
            180.0,
        );
        c.range(
            "gate.feedback_timeout_ms",
            self.feedback_timeout_ms,
            1.0,
            1000.0,
        );
        c.range(
            "gate.output_timeout_ms",
            self.output_timeout_ms,
            1.0,
            1000.0,
        );
        c.range(
            "gate.arm_pose_max_age_ms",
            self.arm_pose_max_age_ms,
            1.0,
            10_000.0,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn check(config: &GateConfig) -> Result<(), crate::ConfigError> {
        let mut c = Check::new(Path::new("test.toml"));
        config.validate(&mut c);
        c.finish()
    }

    fn parse(text: &str) -> Result<GateConfig, String> {
        let de = toml::Deserializer::parse(text).map_err(|e| e.to_string())?;
        serde_path_to_error::deserialize(de).map_err(|e| format!("{}: {}", e.path(), e.inner()))
    }

    #[test]
    fn defaults_are_valid() {
        check(&GateConfig::default()).expect("defaults must validate");
    }

    #[test]
    fn partial_section_keeps_the_other_defaults() {
        let g = parse("hold_after_ms = 8.0\nmode = \"stop-and-replan\"\n").expect("parses");
        assert_eq!(g.hold_after_ms, 8.0);
        assert_eq!(g.mode.0, GateMode::StopAndReplan);
        assert_eq!(g.fault_after_ms, GateConfig::default().fault_after_ms);
    }

    #[test]
    fn unknown_key_and_mode_are_refused() {
        let e = parse("hold_after_periods = 3\n").unwrap_err();
        assert!(e.contains("hold_after_periods"), "{e}");
        let e = parse("mode = \"follow\"\n").unwrap_err();
        assert!(e.contains("unknown gate mode `follow`"), "{e}");
    }

    #[test]
    fn inconsistent_values_name_their_key() {
        let cases: Vec<(GateConfig, &str)> = vec![
            (
                GateConfig {
                    fault_after_ms: 5.0,
                    ..Default::default()
                },
                "gate.fault_after_ms",
            ),
            (
                GateConfig {
                    hold_after_ms: f64::NAN,
                    ..Default::default()
                },
                "gate.hold_after_ms",
            ),
            (
                GateConfig {
                    still_speed_mm_s: 30.0,
                    ..Default::default()
                },
                "gate.still_speed_mm_s",
            ),
            (
                GateConfig {
                    motion_speed_mm_s: 60.0,
                    ..Default::default()
                },
                "gate.motion_speed_mm_s",
            ),
            (
                GateConfig {
                    motion_debounce_samples: 0,
                    ..Default::default()
                },
                "gate.motion_debounce_samples",
            ),
            (
                GateConfig {
                    workspace_max_mm: [1000.0, -700.0, 1300.0],
                    ..Default::default()
                },
                "gate.workspace_max_mm[1]",
            ),
            (
                GateConfig {
                    min_conditioning: 1.5,
                    ..Default::default()
                },
                "gate.min_conditioning",
            ),
            (
                GateConfig {
                    output_timeout_ms: 0.0,
                    ..Default::default()
                },
                "gate.output_timeout_ms",
            ),
            (
                GateConfig {
                    arm_pose_max_age_ms: f64::INFINITY,
                    ..Default::default()
                },
                "gate.arm_pose_max_age_ms",
            ),
        ];
        for (config, key) in cases {
            match check(&config) {
                Err(crate::ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: expected Invalid, got {other:?}"),
            }
        }
    }

    #[test]
    fn the_sample_age_check_cannot_be_turned_off() {
        for age in [0.0, -1.0, f64::NAN] {
            let config = GateConfig {
                max_sample_age_ms: age,
                ..Default::default()
            };
            match check(&config) {
                Err(crate::ConfigError::Invalid { key, message, .. }) => {
                    assert_eq!(key, "gate.max_sample_age_ms");
                    if age == 0.0 {
                        assert!(message.contains("cannot be turned off"), "{message}");
                    }
                }
                other => panic!("{age}: expected Invalid, got {other:?}"),
            }
        }
    }
}
