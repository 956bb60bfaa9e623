//! Profile files (`config/profiles/*.toml`): what the simulated jaw does, strictly parsed.
//!
//! ```toml
//! description = "slow drift along x"   # optional
//! noise_counts = 0.5                   # optional encoder noise, counts (standard deviation)
//! seed = 7                             # optional seed of the noise (default 0)
//! [motion.drift]                       # exactly one of still, drift, sinusoid, tremor,
//! velocity_mm_s = [2.0, 0.0, 0.0]      #   jerk, keyframes
//! ```
//! Every motion is relative to the jaw's registered (home) pose: translations in mm and
//! rotations in degrees, in the digitizer's base frame M0, rotations about the implant site.

use std::path::Path;

use dynreg_config::{Check, ConfigError, parse_strict};
use serde::Deserialize;

/// Largest translation a profile may ask for, mm (the jaw moves within a hand's breadth).
pub const MAX_OFFSET_MM: f64 = 500.0;
/// Largest rotation component a profile may ask for, degrees.
pub const MAX_OFFSET_DEG: f64 = 180.0;
/// Largest time a profile may name, s (a day).
pub const MAX_TIME_S: f64 = 86_400.0;

/// A profile file that could not be used: one line `file: key.path: message`.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// Unreadable, not TOML, an unknown, missing or mistyped key, or an out-of-range value
    /// (the same one-line form as the cell configuration's errors).
    #[error(transparent)]
    Config(#[from] ConfigError),
}

impl ProfileError {
    /// The dotted key path of the error (`None` when the file could not be read).
    pub fn key(&self) -> Option<&str> {
        match self {
            ProfileError::Config(e) => e.key(),
        }
    }
}

/// A jaw motion profile.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Free text for logs.
    #[serde(default)]
    pub description: Option<String>,
    /// Gaussian encoder noise added before quantisation, counts (standard deviation), 0..=100;
    /// default 0.
    #[serde(default)]
    pub noise_counts: f64,
    /// Seed of the noise (encoder noise and tremor); default 0. Same seed, same samples.
    #[serde(default)]
    pub seed: u64,
    /// What the jaw does.
    pub motion: Motion,
}

/// The jaw's motion: one table `[motion.<kind>]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// The jaw stays at its registered pose.
    Still(Still),
    /// Constant linear (and optionally angular) velocity, optionally stopping.
    Drift(Drift),
    /// A sum of sinusoids, one per listed axis.
    Sinusoid(Sinusoid),
    /// A small physiological tremor: 8-12 Hz oscillation with smooth noise.
    Tremor(Tremor),
    /// Still, then a fast step, then still.
    Jerk(Jerk),
    /// Poses at given times, interpolated.
    Keyframes(Keyframes),
}

/// `[motion.still]` (an empty table).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Still {}

/// `[motion.drift]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drift {
    /// Linear velocity in M0, mm/s, each |v| ≤ 1000.
    pub velocity_mm_s: [f64; 3],
    /// Angular velocity in M0 about the implant site (a rotation vector rate), deg/s, each
    /// |ω| ≤ 360; default 0.
    #[serde(default)]
    pub angular_velocity_deg_s: [f64; 3],
    /// When the drift starts, s; default 0.
    #[serde(default)]
    pub start_s: f64,
    /// How long it drifts before stopping (then holds), s, > 0; default: never stops.
    #[serde(default)]
    pub stop_after_s: Option<f64>,
}

/// One of the six motion axes of a sinusoid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Translation along M0's x, mm.
    X,
    /// Translation along M0's y, mm.
    Y,
    /// Translation along M0's z, mm.
    Z,
    /// Rotation about M0's x through the implant site (X-Y-Z fixed angle), degrees.
    Rx,
    /// Rotation about M0's y through the implant site, degrees.
    Ry,
    /// Rotation about M0's z through the implant site, degrees.
    Rz,
}

impl Axis {
    /// Index 0..6: x, y, z, rx, ry, rz.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
            Axis::Rx => 3,
            Axis::Ry => 4,
            Axis::Rz => 5,
        }
    }

    /// Whether the axis is a rotation (amplitude in degrees).
    pub fn is_rotation(self) -> bool {
        self.index() >= 3
    }
}

/// `[motion.sinusoid]`: `offset_axis(t) = Σ amplitude·sin(2π·frequency·t + phase)` over the
/// listed components.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sinusoid {
    /// `[[motion.sinusoid.axes]]`, 1..=12 components.
    pub axes: Vec<SineComponent>,
}

/// One `[[motion.sinusoid.axes]]` component.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineComponent {
    /// `x`, `y`, `z` (mm) or `rx`, `ry`, `rz` (degrees).
    pub axis: Axis,
    /// Peak amplitude: mm (|a| ≤ 500) or degrees (|a| ≤ 180).
    pub amplitude: f64,
    /// Frequency, Hz, in (0, 100].
    pub frequency_hz: f64,
    /// Phase, degrees, −360..=360; default 0.
    #[serde(default)]
    pub phase_deg: f64,
}

fn default_tremor_hz() -> f64 {
    10.0
}
fn default_tremor_spread_hz() -> f64 {
    1.0
}
fn default_noise_bandwidth_hz() -> f64 {
    20.0
}

/// `[motion.tremor]`: per axis a sinusoid at a frequency drawn (from the seed) within
/// `frequency_hz ± spread_hz`, with a random phase, plus smooth band-limited noise.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tremor {
    /// Peak oscillation per translation axis, mm, each 0..=5.
    pub amplitude_mm: [f64; 3],
    /// Peak oscillation per rotation axis, degrees, each 0..=5; default 0.
    #[serde(default)]
    pub amplitude_deg: [f64; 3],
    /// Centre frequency, Hz, 1..=50; default 10.
    #[serde(default = "default_tremor_hz")]
    pub frequency_hz: f64,
    /// Each axis's frequency lies within ± this of the centre, Hz, 0..=10; default 1 (so
    /// 9-11 Hz by default).
    #[serde(default = "default_tremor_spread_hz")]
    pub spread_hz: f64,
    /// Standard deviation of the smooth noise per translation axis, mm, 0..=5; default 0.
    #[serde(default)]
    pub noise_mm: f64,
    /// The noise's knot rate (it is smooth between knots), Hz, 1..=500; default 20.
    #[serde(default = "default_noise_bandwidth_hz")]
    pub noise_bandwidth_hz: f64,
}

fn default_jerk_duration_s() -> f64 {
    0.05
}

/// `[motion.jerk]`: still until `at_s`, then a minimum-jerk step over `duration_s`, then
/// still at the stepped pose.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Jerk {
    /// When the step starts, s, ≥ 0.
    pub at_s: f64,
    /// How long the step takes, s, in (0, 10]; default 0.05.
    #[serde(default = "default_jerk_duration_s")]
    pub duration_s: f64,
    /// The translation step in M0, mm, each |s| ≤ 500.
    pub step_mm: [f64; 3],
    /// The rotation step about the implant site (X-Y-Z fixed angles), degrees; default 0.
    #[serde(default)]
    pub step_deg: [f64; 3],
}

/// How keyframe translations are interpolated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Interpolation {
    /// Straight segments (velocity jumps at each keyframe).
    Linear,
    /// A C¹ cubic Hermite curve through the keyframes (tangents from the neighbours, zero at
    /// the first and last keyframe).
    #[default]
    Cubic,
}

/// `[motion.keyframes]`: before the first keyframe the jaw holds the first pose, after the
/// last it holds the last; rotations are slerped.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframes {
    /// `linear` or `cubic` (default) for translations.
    #[serde(default)]
    pub interpolation: Interpolation,
    /// `[[motion.keyframes.frames]]`, 1..=10000, times strictly increasing.
    pub frames: Vec<Keyframe>,
}

/// One `[[motion.keyframes.frames]]` entry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    /// Time, s, ≥ 0.
    pub t_s: f64,
    /// Translation from the home pose in M0, mm.
    pub translation_mm: [f64; 3],
    /// Rotation about the implant site, X-Y-Z fixed angles in M0, degrees; default 0.
    #[serde(default)]
    pub xyz_fixed_deg: [f64; 3],
}

impl Profile {
    /// Reads, parses and validates a profile file.
    pub fn load(path: &Path) -> Result<Profile, ProfileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_owned(),
            source,
        })?;
        Profile::parse(&text, path)
    }

    /// Parses and validates profile text, naming `file` in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Profile, ProfileError> {
        let profile: Profile = parse_strict(text, file)?;
        let mut check = Check::new(file);
        profile.validate(&mut check);
        check.finish()?;
        Ok(profile)
    }

    /// A still profile without noise (the jaw never moves).
    pub fn still() -> Profile {
        Profile {
            description: None,
            noise_counts: 0.0,
            seed: 0,
            motion: Motion::Still(Still {}),
        }
    }

    /// The motion's kind as written in the file (`still`, `drift`, ...).
    pub fn kind(&self) -> &'static str {
        match self.motion {
            Motion::Still(_) => "still",
            Motion::Drift(_) => "drift",
            Motion::Sinusoid(_) => "sinusoid",
            Motion::Tremor(_) => "tremor",
            Motion::Jerk(_) => "jerk",
            Motion::Keyframes(_) => "keyframes",
        }
    }

    fn validate(&self, check: &mut Check) {
        check.range("noise_counts", self.noise_counts, 0.0, 100.0);
        match &self.motion {
            Motion::Still(_) => {}
            Motion::Drift(d) => {
                let k = "motion.drift";
                vec3(
                    check,
                    &format!("{k}.velocity_mm_s"),
                    &d.velocity_mm_s,
                    1000.0,
                );
                vec3(
                    check,
                    &format!("{k}.angular_velocity_deg_s"),
                    &d.angular_velocity_deg_s,
                    360.0,
                );
                check.range(&format!("{k}.start_s"), d.start_s, 0.0, MAX_TIME_S);
                if let Some(stop) = d.stop_after_s {
                    let key = format!("{k}.stop_after_s");
                    check.positive(&key, stop);
                    check.range(&key, stop, 0.0, MAX_TIME_S);
                }
            }
            Motion::Sinusoid(s) => {
                check.require(
                    "motion.sinusoid.axes",
                    (1..=12).contains(&s.axes.len()),
                    format!("expected 1 to 12 components, found {}", s.axes.len()),
                );
                for (i, c) in s.axes.iter().enumerate() {
                    let k = format!("motion.sinusoid.axes[{i}]");
                    let max = if c.axis.is_rotation() {
                        MAX_OFFSET_DEG
                    } else {
                        MAX_OFFSET_MM
                    };
                    check.range(&format!("{k}.amplitude"), c.amplitude, -max, max);
                    let fk = format!("{k}.frequency_hz");
                    check.positive(&fk, c.frequency_hz);
                    check.range(&fk, c.frequency_hz, 0.0, 100.0);
                    check.range(&format!("{k}.phase_deg"), c.phase_deg, -360.0, 360.0);
                }
            }
            Motion::Tremor(t) => {
                let k = "motion.tremor";
                for (i, &a) in t.amplitude_mm.iter().enumerate() {
                    check.range(&format!("{k}.amplitude_mm[{i}]"), a, 0.0, 5.0);
                }
                for (i, &a) in t.amplitude_deg.iter().enumerate() {
                    check.range(&format!("{k}.amplitude_deg[{i}]"), a, 0.0, 5.0);
                }
                check.range(&format!("{k}.frequency_hz"), t.frequency_hz, 1.0, 50.0);
                check.range(&format!("{k}.spread_hz"), t.spread_hz, 0.0, 10.0);
                check.require(
                    &format!("{k}.spread_hz"),
                    // A NaN is refused once, by the range checks above.
                    t.spread_hz < t.frequency_hz || t.spread_hz.is_nan() || t.frequency_hz.is_nan(),
                    format!(
                        "expected less than frequency_hz ({}), found {}",
                        t.frequency_hz, t.spread_hz
                    ),
                );
                check.range(&format!("{k}.noise_mm"), t.noise_mm, 0.0, 5.0);
                check.range(
                    &format!("{k}.noise_bandwidth_hz"),
                    t.noise_bandwidth_hz,
                    1.0,
                    500.0,
                );
            }
            Motion::Jerk(j) => {
                let k = "motion.jerk";
                check.range(&format!("{k}.at_s"), j.at_s, 0.0, MAX_TIME_S);
                let dk = format!("{k}.duration_s");
                check.positive(&dk, j.duration_s);
                check.range(&dk, j.duration_s, 0.0, 10.0);
                vec3(check, &format!("{k}.step_mm"), &j.step_mm, MAX_OFFSET_MM);
                vec3(check, &format!("{k}.step_deg"), &j.step_deg, MAX_OFFSET_DEG);
            }
            Motion::Keyframes(kf) => {
                let k = "motion.keyframes.frames";
                check.require(
                    k,
                    (1..=10_000).contains(&kf.frames.len()),
                    format!("expected 1 to 10000 keyframes, found {}", kf.frames.len()),
                );
                let mut previous: Option<f64> = None;
                for (i, f) in kf.frames.iter().enumerate() {
                    let fk = format!("{k}[{i}]");
                    check.range(&format!("{fk}.t_s"), f.t_s, 0.0, MAX_TIME_S);
                    if let Some(p) = previous {
                        check.require(
                            &format!("{fk}.t_s"),
                            f.t_s > p,
                            format!(
                                "expected a time after the previous keyframe's ({p}), found {}",
                                f.t_s
                            ),
                        );
                    }
                    previous = Some(f.t_s);
                    vec3(
                        check,
                        &format!("{fk}.translation_mm"),
                        &f.translation_mm,
                        MAX_OFFSET_MM,
                    );
                    vec3(
                        check,
                        &format!("{fk}.xyz_fixed_deg"),
                        &f.xyz_fixed_deg,
                        MAX_OFFSET_DEG,
                    );
                }
            }
        }
    }
}

/// Each component of `v` finite and within ±`max`, named `key[i]`.
fn vec3(check: &mut Check, key: &str, v: &[f64; 3], max: f64) {
    for (i, &x) in v.iter().enumerate() {
        check.range(&format!("{key}[{i}]"), x, -max, max);
    }
}
