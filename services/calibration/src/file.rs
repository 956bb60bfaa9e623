//! The calibration file: one calibration's result with its provenance (when, from what, with
//! which digitizer model and tool, every point with its residual), TOML, written atomically
//! (a temporary file in the same folder, synced, renamed over the old one, the folder
//! synced: [`crate::durable`]) so a crash or a power loss mid-write never leaves half a
//! calibration for the configuration to read.
//!
//! The configuration references such files (`[calibration]` in config/dynreg.toml,
//! docs/calibration.md); the result is a transform written like every transform of the
//! configuration: `translation_mm` and X-Y-Z fixed angles `xyz_fixed_deg`.

use std::path::{Path, PathBuf};

use dynreg_kinematics::Pose;
use dynreg_kinematics::angles::xyz_fixed_from_rotation;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use serde::{Deserialize, Serialize};

/// The format version [`save`] writes and [`load`] reads.
pub const FORMAT: u32 = 1;

/// What was calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// `T_D0_M0`, the digitizer's base in the robot's base (`dynreg calibrate base`).
    Base,
    /// A tip offset from pivoting (`dynreg calibrate pivot`): the stylus tip in the last
    /// encoder's frame, or the drill tip in the robot's wrist frame.
    Pivot,
    /// `T_M6_implant`, the implant plan placed on the jaw from fiducials (`dynreg calibrate
    /// plan`).
    Plan,
}

impl Kind {
    /// The name in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Base => "base",
            Kind::Pivot => "pivot",
            Kind::Plan => "plan",
        }
    }
}

/// The calibrated transform, `T_<to>_<from>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transform {
    /// The frame the transform maps into (`D0`, `M6`, `M5`, `D6`).
    pub to_frame: String,
    /// The frame it maps from (`M0`, `implant`, `stylus-tip`, `tool`).
    pub from_frame: String,
    /// Translation, mm.
    pub translation_mm: [f64; 3],
    /// Rotation as X-Y-Z fixed angles, degrees (a pivot's is `[0, 0, 0]`: only its
    /// translation is measured).
    pub xyz_fixed_deg: [f64; 3],
}

impl Transform {
    /// The transform of `pose` between the named frames.
    pub fn of(pose: &Pose, to_frame: &str, from_frame: &str) -> Self {
        let t = pose.translation.vector;
        Self {
            to_frame: to_frame.into(),
            from_frame: from_frame.into(),
            translation_mm: [t.x, t.y, t.z],
            xyz_fixed_deg: xyz_fixed_from_rotation(&pose.rotation.to_rotation_matrix())
                .map(f64::to_degrees),
        }
    }

    /// As a pose.
    pub fn pose(&self) -> Pose {
        from_translation_xyz_fixed_deg(self.translation_mm, self.xyz_fixed_deg)
    }
}

/// The figures of merit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quality {
    /// RMS residual of the points (poses) kept: for a point fit the FRE, mm.
    pub rms_mm: f64,
    /// The largest residual of a kept point, mm.
    pub max_mm: f64,
    /// Points (poses) kept.
    pub kept: usize,
    /// Points (poses) rejected as outliers.
    pub rejected: usize,
    /// RMS spread of the points about their centroid along the principal axes, mm (point
    /// fits); for a pivot, `[rotation spread about the weakest axis (deg), 0, 0]`.
    pub spread: [f64; 3],
    /// Fitzpatrick's estimate of the TRE at `tre_target_mm`, mm (plan registration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tre_mm: Option<f64>,
    /// Where the TRE is estimated (the implant, in the fiducials' frame), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tre_target_mm: Option<[f64; 3]>,
    /// The fiducial localisation error the TRE estimate assumes (from the FRE), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fle_mm: Option<f64>,
}

/// One point pair as measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointRecord {
    /// A name (a fiducial's) or the index.
    pub name: String,
    /// The point in the `from` frame, mm.
    pub from_mm: [f64; 3],
    /// The point in the `to` frame, mm.
    pub to_mm: [f64; 3],
    /// Its residual against the fit, mm.
    pub residual_mm: f64,
    /// Rejected as an outlier.
    pub rejected: bool,
}

/// One pivoting pose as read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseRecord {
    /// The pose `T_base_tool`, the top three rows of its matrix, row-major (mm).
    pub rows: [f64; 12],
    /// Its residual against the fit, mm.
    pub residual_mm: f64,
    /// Rejected as an outlier.
    pub rejected: bool,
}

/// A calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// Format version ([`FORMAT`]).
    pub format: u32,
    /// What was calibrated.
    pub kind: Kind,
    /// When, seconds since the Unix epoch.
    pub created_unix_s: u64,
    /// When, UTC, `YYYY-MM-DDTHH:MM:SSZ` (for people).
    pub created_utc: String,
    /// The digitizer model (`DigitizerModel::model_id`, 16 hex digits) the points were read
    /// with, when a digitizer took part.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub digitizer_model_id: Option<String>,
    /// The tool that touched or pivoted (`stylus`, `drill`, `stylus on the robot's tool tip`).
    pub tool: String,
    /// Where the measurements came from (`live, instance dynreg`, a recording's path, a
    /// points file).
    pub source: String,
    /// Free text: the method and anything an auditor should know.
    #[serde(default)]
    pub note: String,
    /// The result.
    pub transform: Transform,
    /// Its figures of merit.
    pub quality: Quality,
    /// The point pairs (point fits).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<PointRecord>,
    /// The poses (pivots).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub poses: Vec<PoseRecord>,
}

impl CalibrationFile {
    /// A short id of the result (FNV-1a over the bits of its transform), for logs and the
    /// registration's provenance: the same result gives the same id.
    pub fn id(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for v in self
            .transform
            .translation_mm
            .iter()
            .chain(&self.transform.xyz_fixed_deg)
        {
            for b in v.to_bits().to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        }
        h
    }

    /// One line for logs and replies: kind, id, time, RMS.
    pub fn summary(&self) -> String {
        format!(
            "{} {:016x} of {}, rms {:.3} mm from {} points",
            self.kind.name(),
            self.id(),
            self.created_utc,
            self.quality.rms_mm,
            self.quality.kept
        )
    }
}

/// A calibration file that could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// Reading failed.
    #[error("{path}: cannot read the calibration: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not a calibration file (TOML or a field is wrong).
    #[error("{path}: not a calibration file: {detail}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// Writing failed; the old file, if any, is untouched.
    #[error("{path}: cannot write the calibration: {detail}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        detail: String,
    },
    /// The file's recorded quality is worse than the limits its kind is fitted with now:
    /// `dynreg calibrate` would refuse that fit, so the configuration refuses the file.
    #[error("{path}: a {} calibration worse than its limits: {source}", .kind.name())]
    Quality {
        /// The file.
        path: PathBuf,
        /// Its kind.
        kind: Kind,
        /// Which limit it fails, with the figures.
        source: crate::CalibrationError,
    },
}

/// The limits a calibration of one kind is fitted with (the configuration's
/// `[calibration.base]`, `[calibration.plan]` or `[calibration.pivot]`), as a file's
/// recorded quality must meet them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualityLimits {
    /// Fewest points (poses) kept.
    pub min_kept: usize,
    /// Largest RMS residual, mm.
    pub max_rms_mm: f64,
    /// Smallest spread: mm along the principal axis (point fits), or degrees of rotation
    /// about the weakest axis (pivots).
    pub min_spread: f64,
    /// Smallest ratio of the second to the first principal spread (point fits only).
    pub min_ratio: Option<f64>,
}

impl CalibrationFile {
    /// Refuses the file when its recorded quality is worse than `limits`: too few points
    /// kept, RMS residual too large (or not finite), points too close together or
    /// collinear, or (a pivot) too little rotation.
    pub fn check_quality(&self, limits: &QualityLimits) -> Result<(), crate::CalibrationError> {
        use crate::CalibrationError as E;
        let q = &self.quality;
        if q.kept < limits.min_kept {
            return Err(E::TooFewPoints {
                found: q.kept,
                min: limits.min_kept,
            });
        }
        if !(q.rms_mm.is_finite() && q.rms_mm <= limits.max_rms_mm) {
            return Err(E::ResidualTooLarge {
                rms_mm: q.rms_mm,
                max_mm: limits.max_rms_mm,
            });
        }
        let spread = q.spread[0];
        match limits.min_ratio {
            None => {
                if !(spread.is_finite() && spread >= limits.min_spread) {
                    return Err(E::TooLittleRotation {
                        spread_deg: spread,
                        min_deg: limits.min_spread,
                    });
                }
            }
            Some(min_ratio) => {
                if !(spread.is_finite() && spread >= limits.min_spread) {
                    return Err(E::TooClose {
                        spread_mm: spread,
                        min_mm: limits.min_spread,
                    });
                }
                let ratio = q.spread[1] / spread;
                if !(ratio.is_finite() && ratio >= min_ratio) {
                    return Err(E::Collinear {
                        across_mm: q.spread[1],
                        ratio,
                        min_ratio,
                    });
                }
            }
        }
        Ok(())
    }

    /// The digitizer model the points were read with (`digitizer_model_id` as a number),
    /// `None` when none took part or the text is not 16 hex digits.
    pub fn model_id(&self) -> Option<u64> {
        self.digitizer_model_id
            .as_deref()
            .and_then(|t| u64::from_str_radix(t.trim(), 16).ok())
    }
}

/// Reads and checks `path` (format version, finite result).
pub fn load(path: &Path) -> Result<CalibrationFile, FileError> {
    let text = std::fs::read_to_string(path).map_err(|source| FileError::Read {
        path: path.to_owned(),
        source,
    })?;
    let format = |detail: String| FileError::Format {
        path: path.to_owned(),
        detail,
    };
    let file: CalibrationFile =
        toml::from_str(&text).map_err(|e| format(e.message().trim().to_owned()))?;
    if file.format != FORMAT {
        return Err(format(format!(
            "format {} (this dynreg reads {FORMAT})",
            file.format
        )));
    }
    let t = &file.transform;
    if !t
        .translation_mm
        .iter()
        .chain(&t.xyz_fixed_deg)
        .all(|v| v.is_finite())
    {
        return Err(format("transform: not finite".into()));
    }
    if let Some(text) = &file.digitizer_model_id
        && (text.len() != 16 || file.model_id().is_none())
    {
        return Err(format(format!(
            "digitizer_model_id: expected 16 hex digits, found {text:?}"
        )));
    }
    Ok(file)
}

/// Writes `file` to `path` atomically, creating the folder when needed.
pub fn save(path: &Path, file: &CalibrationFile) -> Result<(), FileError> {
    let err = |detail: String| FileError::Write {
        path: path.to_owned(),
        detail,
    };
    let dir = crate::durable::folder_of(path);
    std::fs::create_dir_all(&dir).map_err(|e| err(e.to_string()))?;
    let text = toml::to_string(file).map_err(|e| err(e.to_string()))?;
    // Renamed over the old file, then the folder synced: the rename survives a power loss.
    crate::durable::write_atomic(path, text.as_bytes()).map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// `unix_s` as `YYYY-MM-DDTHH:MM:SSZ`: the `created_utc` form of a calibration file.
pub fn utc_text(unix_s: u64) -> String {
    dynreg_bb::Utc::from_unix_s(unix_s).rfc3339()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> CalibrationFile {
        let pose = from_translation_xyz_fixed_deg([1035.1, 44.9, 50.2], [0.3, -0.2, 179.5]);
        CalibrationFile {
            format: FORMAT,
            kind: Kind::Base,
            created_unix_s: 1_797_350_400,
            created_utc: utc_text(1_797_350_400),
            digitizer_model_id: Some("00112233aabbccdd".into()),
            tool: "stylus on the robot's tool tip".into(),
            source: "live, instance dynreg".into(),
            note: String::new(),
            transform: Transform::of(&pose, "D0", "M0"),
            quality: Quality {
                rms_mm: 0.05,
                max_mm: 0.09,
                kept: 1,
                rejected: 0,
                spread: [100.0, 80.0, 50.0],
                tre_mm: None,
                tre_target_mm: None,
                fle_mm: None,
            },
            points: vec![PointRecord {
                name: "1".into(),
                from_mm: [1.0, 2.0, 3.0],
                to_mm: [4.0, 5.0, 6.0],
                residual_mm: 0.05,
                rejected: false,
            }],
            poses: vec![],
        }
    }

    #[test]
    fn the_utc_text_is_right() {
        assert_eq!(utc_text(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_text(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_text(1_797_359_405), "2026-12-15T18:30:05Z");
    }

    #[test]
    fn a_saved_file_loads_back_bit_exact_and_keeps_its_id() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/base.toml");
        save(&path, &sample()).unwrap();
        let back = load(&path).unwrap();
        assert_eq!(back, sample());
        assert_eq!(back.id(), sample().id());
        let p = back.transform.pose();
        let q = sample().transform.pose();
        assert!((p.translation.vector - q.translation.vector).norm() < 1e-12);
        // Only the file itself is left in the folder.
        assert_eq!(
            std::fs::read_dir(path.parent().unwrap()).unwrap().count(),
            1
        );
    }

    fn limits() -> QualityLimits {
        QualityLimits {
            min_kept: 1,
            max_rms_mm: 0.5,
            min_spread: 40.0,
            min_ratio: Some(0.2),
        }
    }

    #[test]
    fn a_file_worse_than_its_limits_is_refused_for_its_own_reason() {
        use crate::CalibrationError as E;
        assert_eq!(sample().check_quality(&limits()), Ok(()));
        let mut bad = sample();
        bad.quality.rms_mm = 0.6;
        assert!(matches!(
            bad.check_quality(&limits()),
            Err(E::ResidualTooLarge { .. })
        ));
        bad.quality.rms_mm = f64::NAN;
        assert!(matches!(
            bad.check_quality(&limits()),
            Err(E::ResidualTooLarge { .. })
        ));
        let mut few = sample();
        few.quality.kept = 0;
        assert_eq!(
            few.check_quality(&limits()),
            Err(E::TooFewPoints { found: 0, min: 1 })
        );
        let mut close = sample();
        close.quality.spread = [30.0, 20.0, 10.0];
        assert!(matches!(
            close.check_quality(&limits()),
            Err(E::TooClose { .. })
        ));
        let mut line = sample();
        line.quality.spread = [100.0, 5.0, 1.0];
        assert!(matches!(
            line.check_quality(&limits()),
            Err(E::Collinear { .. })
        ));
        // A pivot's spread is its rotation, degrees.
        let pivot = QualityLimits {
            min_spread: 10.0,
            min_ratio: None,
            ..limits()
        };
        let mut turned = sample();
        turned.quality.spread = [8.0, 0.0, 0.0];
        assert!(matches!(
            turned.check_quality(&pivot),
            Err(E::TooLittleRotation { .. })
        ));
        assert_eq!(sample().model_id(), Some(0x0011_2233_aabb_ccdd));
    }

    #[test]
    fn a_broken_or_future_file_is_refused_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("base.toml");
        std::fs::write(&path, "format = 1\nkind = \"base\"\n").unwrap();
        let e = load(&path).unwrap_err().to_string();
        assert!(e.contains("base.toml: not a calibration file"), "{e}");
        let text = toml::to_string(&sample())
            .unwrap()
            .replace("format = 1", "format = 2");
        std::fs::write(&path, text).unwrap();
        let e = load(&path).unwrap_err().to_string();
        assert!(e.contains("format 2"), "{e}");
    }
}
