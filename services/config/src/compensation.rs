//! The `[registration]` section and its `[registration.compensation]`: the latency
//! compensation registration applies to the jaw pose before it computes the flange target
//! (docs/tracking.md). Every key has a default, so both may be absent; absent means off.

use serde::Deserialize;

use crate::Check;

/// The `[registration]` section.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegistrationConfig {
    /// `[registration.compensation]`.
    pub compensation: CompensationConfig,
    /// `[registration.capture]`: what `register` requires of its data.
    pub capture: crate::capture::CaptureConfig,
}

/// `[registration.compensation]`: a constant-velocity Kalman filter on the jaw's position
/// and on its rotation's log map, predicting the jaw ahead by the loop's measured delay,
/// bounded.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompensationConfig {
    /// On: the target carries the filtered, predicted pose (`T_D0_D6`) beside the measured
    /// one (`T_D0_D6_measured`). Off: both are the measured one.
    pub enabled: bool,
    /// The translation filter's bandwidth, Hz (0.5..=50): higher follows faster motion with
    /// less lag and passes more of the encoder quantisation.
    pub bandwidth_hz: f64,
    /// The rotation filter's bandwidth, Hz (0.5..=50).
    pub rotation_bandwidth_hz: f64,
    /// The jaw position's noise per sample (one standard deviation), mm (0.001..=10): the
    /// filter's starting uncertainty and the scale of its innovation check.
    pub measurement_noise_mm: f64,
    /// The jaw rotation's noise per sample, degrees (0.001..=10).
    pub measurement_noise_deg: f64,
    /// The controller's own delay (servo delay plus its cycle) assumed until feedback has
    /// measured it, ms (0..=200).
    pub robot_delay_ms: f64,
    /// Measure the robot's delay from the feedback (the pose read back against the poses
    /// sent); false: always `robot_delay_ms`.
    pub estimate_robot_delay: bool,
    /// The longest prediction: a longer measured delay is cut to this and flagged, ms
    /// (0..=100).
    pub max_horizon_ms: f64,
    /// The farthest the predicted flange target may be from the measured one, mm
    /// (0..=gate.max_step_mm): beyond, it is pulled back and flagged.
    pub max_distance_mm: f64,
    /// The largest rotation between the predicted and the measured flange target, degrees
    /// (0..=gate.max_step_deg).
    pub max_angle_deg: f64,
    /// An input gap longer than this starts the filter again, ms (1..=1000).
    pub reset_gap_ms: f64,
    /// A measurement farther than this from the filter's one-step prediction (a jump the
    /// filter cannot explain) starts it again, mm (0.01..=100).
    pub reset_innovation_mm: f64,
    /// The same for rotation, degrees (0.01..=100).
    pub reset_innovation_deg: f64,
    /// After a start the prediction grows from 0 to the full horizon over this many samples,
    /// while the velocity settles (1..=10000).
    pub settle_samples: u32,
    /// Back off by itself where the prediction cannot help: each prediction is judged once
    /// its horizon has passed against the jaw then measured, beside not predicting at all,
    /// and the offset fades toward none while it does not clearly beat that (flag `faded`).
    /// False: the prediction is always published whole.
    pub back_off: bool,
    /// The window the back-off judges over (exponential), ms (50..=60000).
    pub back_off_window_ms: f64,
    /// The fastest the back-off fades the prediction from whole to none (or back), ms
    /// (1..=60000).
    pub back_off_fade_ms: f64,
}

impl Default for CompensationConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            bandwidth_hz: 4.0,
            rotation_bandwidth_hz: 4.0,
            measurement_noise_mm: 0.1,
            measurement_noise_deg: 0.05,
            robot_delay_ms: 9.0,
            estimate_robot_delay: true,
            max_horizon_ms: 30.0,
            max_distance_mm: 0.5,
            max_angle_deg: 0.5,
            reset_gap_ms: 20.0,
            reset_innovation_mm: 1.5,
            reset_innovation_deg: 1.5,
            settle_samples: 50,
            back_off: true,
            back_off_window_ms: 1000.0,
            back_off_fade_ms: 250.0,
        }
    }
}

impl RegistrationConfig {
    /// `max_step_mm` / `max_step_deg` are the gate's: a prediction may never stray from the
    /// measured target by more than the gate lets one command step.
    pub(crate) fn validate(&self, max_step_mm: f64, max_step_deg: f64, check: &mut Check) {
        self.capture.validate(check);
        let c = &self.compensation;
        let k = |name: &str| format!("registration.compensation.{name}");
        check.range(&k("bandwidth_hz"), c.bandwidth_hz, 0.5, 50.0);
        check.range(
            &k("rotation_bandwidth_hz"),
            c.rotation_bandwidth_hz,
            0.5,
            50.0,
        );
        check.range(
            &k("measurement_noise_mm"),
            c.measurement_noise_mm,
            0.001,
            10.0,
        );
        check.range(
            &k("measurement_noise_deg"),
            c.measurement_noise_deg,
            0.001,
            10.0,
        );
        check.range(&k("robot_delay_ms"), c.robot_delay_ms, 0.0, 200.0);
        check.range(&k("max_horizon_ms"), c.max_horizon_ms, 0.0, 100.0);
        check.range(&k("max_distance_mm"), c.max_distance_mm, 0.0, max_step_mm);
        check.range(&k("max_angle_deg"), c.max_angle_deg, 0.0, max_step_deg);
        check.range(&k("reset_gap_ms"), c.reset_gap_ms, 1.0, 1000.0);
        check.range(
            &k("reset_innovation_mm"),
            c.reset_innovation_mm,
            0.01,
            100.0,
        );
        check.range(
            &k("reset_innovation_deg"),
            c.reset_innovation_deg,
            0.01,
            100.0,
        );
        check.int_range(&k("settle_samples"), i64::from(c.settle_samples), 1, 10_000);
        check.range(
            &k("back_off_window_ms"),
            c.back_off_window_ms,
            50.0,
            60_000.0,
        );
        check.range(&k("back_off_fade_ms"), c.back_off_fade_ms, 1.0, 60_000.0);
    }
}
