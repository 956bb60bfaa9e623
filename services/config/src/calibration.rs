//! The optional `[calibration]` section: which calibration files replace `[cell]`'s nominal
//! transforms, and the thresholds `dynreg calibrate` judges its measurements by
//! (docs/calibration.md, docs/config.md).
//!
//! A referenced file is read and checked when the configuration is loaded, and its transform
//! replaces the `[cell]` value it names, so every process computes with the calibrated cell
//! and none can forget to. [`CalibrationConfig::applied`] keeps where each came from, for the
//! processes to report.

use std::path::{Path, PathBuf};

use dynreg_calibration::PointSetLimits;
use dynreg_calibration::file::{self, CalibrationFile, FileError, Kind, QualityLimits};
use dynreg_calibration::pivot::PivotLimits;
use dynreg_calibration::rigid::RejectionLimits;
use serde::Deserialize;

use crate::Check;
use crate::cell::{CellTransforms, TransformConfig};

/// The `[calibration]` section as written.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct CalibrationConfig {
    /// A base calibration (`dynreg calibrate base`) that replaces `cell.T_D0_M0`.
    #[serde(default)]
    pub T_D0_M0: Option<PathBuf>,
    /// A plan registration (`dynreg calibrate plan`) that replaces `cell.T_M6_implant`.
    #[serde(default)]
    pub T_M6_implant: Option<PathBuf>,
    /// A drill pivot (`dynreg calibrate pivot --tool drill`) that replaces the translation
    /// of `cell.T_D6_tool` (a pivot measures no rotation: `[cell]`'s stays).
    #[serde(default)]
    pub T_D6_tool: Option<PathBuf>,
    /// A stylus pivot (`dynreg calibrate pivot --tool stylus`): the stylus tip in the last
    /// encoder's frame, used when the stylus is a pointer (`calibrate base`, `calibrate
    /// plan`). Tracking does not need it: the jaw's motion is the same for any point fixed
    /// to the stylus.
    #[serde(default)]
    pub stylus_tip: Option<PathBuf>,
    /// Base calibration: point set, rejection and robot pattern.
    #[serde(default)]
    pub base: BaseCalibrationConfig,
    /// Plan registration: fiducial set and rejection.
    #[serde(default)]
    pub plan: PlanCalibrationConfig,
    /// Pivot calibration: poses and rejection.
    #[serde(default)]
    pub pivot: PivotCalibrationConfig,
    /// The files read, filled by the loader (not a key).
    #[serde(skip)]
    pub applied: Vec<Applied>,
}

/// `[calibration.base]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseCalibrationConfig {
    /// Fewest point pairs (6..=1000).
    pub min_points: usize,
    /// Smallest RMS spread of the points about their centroid along the principal axis, mm.
    pub min_spread_mm: f64,
    /// Smallest ratio of the second to the first principal spread (collinearity).
    pub min_ratio: f64,
    /// Outlier rule: deleted residual above `sigma` × the others' RMS (0 = off).
    pub sigma: f64,
    /// A residual at or below this is never an outlier, mm.
    pub min_outlier_mm: f64,
    /// The fit's RMS residual must not exceed this, mm.
    pub max_rms_mm: f64,
    /// The robot's tool-tip positions for `dynreg calibrate base`, robot base frame, mm.
    pub pattern_mm: Vec<[f64; 3]>,
    /// Farthest a calibration pose may be from the robot's reported pose, mm.
    pub max_move_mm: f64,
    /// Peak speed of a calibration move, mm/s: below `gate.motion_speed_mm_s`, so a stylus
    /// that follows the robot's tip does not trip the jaw-motion rule.
    pub speed_mm_s: f64,
    /// Peak angular speed of a calibration move, deg/s (below `gate.motion_speed_deg_s`).
    pub speed_deg_s: f64,
}

impl Default for BaseCalibrationConfig {
    fn default() -> Self {
        Self {
            min_points: 6,
            min_spread_mm: 40.0,
            min_ratio: 0.2,
            sigma: 3.0,
            min_outlier_mm: 0.5,
            max_rms_mm: 0.5,
            // A 120 × 120 × 80 mm box of eight corners and two inner points around the jaw
            // (about 780 mm in front of the robot at the shipped cell).
            pattern_mm: vec![
                [720.0, -60.0, 180.0],
                [840.0, -60.0, 180.0],
                [840.0, 60.0, 180.0],
                [720.0, 60.0, 180.0],
                [720.0, -60.0, 260.0],
                [840.0, -60.0, 260.0],
                [840.0, 60.0, 260.0],
                [720.0, 60.0, 260.0],
                [780.0, 0.0, 200.0],
                [780.0, 30.0, 240.0],
            ],
            max_move_mm: 400.0,
            speed_mm_s: 10.0,
            speed_deg_s: 5.0,
        }
    }
}

/// `[calibration.plan]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanCalibrationConfig {
    /// Fewest fiducials (3..=100).
    pub min_points: usize,
    /// Smallest RMS spread of the fiducials about their centroid along the principal axis, mm.
    pub min_spread_mm: f64,
    /// Smallest ratio of the second to the first principal spread (collinearity).
    pub min_ratio: f64,
    /// Outlier rule, as for the base (0 = off; with 3-4 fiducials rejection has nothing left).
    pub sigma: f64,
    /// A residual at or below this is never an outlier, mm.
    pub min_outlier_mm: f64,
    /// The FRE must not exceed this, mm.
    pub max_rms_mm: f64,
}

impl Default for PlanCalibrationConfig {
    fn default() -> Self {
        Self {
            min_points: 3,
            min_spread_mm: 8.0,
            min_ratio: 0.15,
            sigma: 3.0,
            min_outlier_mm: 0.5,
            max_rms_mm: 0.5,
        }
    }
}

/// `[calibration.pivot]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PivotCalibrationConfig {
    /// Fewest poses (10..=100000).
    pub min_poses: usize,
    /// Smallest RMS rotation about the weakest axis, degrees.
    pub min_rotation_deg: f64,
    /// Outlier rule: residual above mean + `sigma` standard deviations (PLUS; 0 = off).
    pub sigma: f64,
    /// A residual at or below this is never an outlier, mm.
    pub min_outlier_mm: f64,
    /// The RMS residual must not exceed this, mm.
    pub max_rms_mm: f64,
}

impl Default for PivotCalibrationConfig {
    fn default() -> Self {
        Self {
            min_poses: 20,
            min_rotation_deg: 10.0,
            sigma: 3.0,
            min_outlier_mm: 0.5,
            max_rms_mm: 0.5,
        }
    }
}

/// One calibration file in use.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The key it replaced (`cell.T_D0_M0`, ..., or `calibration.stylus_tip`).
    pub key: &'static str,
    /// The file, resolved.
    pub path: PathBuf,
    /// Its contents.
    pub file: CalibrationFile,
}

impl Applied {
    /// One line: key, file, kind, id, time, RMS.
    pub fn summary(&self) -> String {
        format!(
            "{} from {}: {}",
            self.key,
            self.path.display(),
            self.file.summary()
        )
    }
}

impl BaseCalibrationConfig {
    /// The point-set limits.
    pub fn limits(&self) -> PointSetLimits {
        PointSetLimits {
            min_points: self.min_points,
            min_spread_mm: self.min_spread_mm,
            min_ratio: self.min_ratio,
        }
    }
    /// The rejection rule.
    pub fn rejection(&self) -> RejectionLimits {
        RejectionLimits {
            sigma: self.sigma,
            min_outlier_mm: self.min_outlier_mm,
            max_rounds: 5,
            max_rms_mm: self.max_rms_mm,
        }
    }
}

impl PlanCalibrationConfig {
    /// The point-set limits.
    pub fn limits(&self) -> PointSetLimits {
        PointSetLimits {
            min_points: self.min_points,
            min_spread_mm: self.min_spread_mm,
            min_ratio: self.min_ratio,
        }
    }
    /// The rejection rule.
    pub fn rejection(&self) -> RejectionLimits {
        RejectionLimits {
            sigma: self.sigma,
            min_outlier_mm: self.min_outlier_mm,
            max_rounds: 2,
            max_rms_mm: self.max_rms_mm,
        }
    }
}

impl PivotCalibrationConfig {
    /// The pose-set limits.
    pub fn limits(&self) -> PivotLimits {
        PivotLimits {
            min_poses: self.min_poses,
            min_rotation_deg: self.min_rotation_deg,
        }
    }
    /// The rejection rule.
    pub fn rejection(&self) -> RejectionLimits {
        RejectionLimits {
            sigma: self.sigma,
            min_outlier_mm: self.min_outlier_mm,
            max_rounds: 10,
            max_rms_mm: self.max_rms_mm,
        }
    }
}

/// What a reference must hold: the kind, the frames, the key it replaces.
struct Expect {
    key: &'static str,
    field: &'static str,
    kind: Kind,
    to_frame: &'static str,
    from_frame: &'static str,
}

const EXPECT: [Expect; 4] = [
    Expect {
        key: "cell.T_D0_M0",
        field: "calibration.T_D0_M0",
        kind: Kind::Base,
        to_frame: "D0",
        from_frame: "M0",
    },
    Expect {
        key: "cell.T_M6_implant",
        field: "calibration.T_M6_implant",
        kind: Kind::Plan,
        to_frame: "M6",
        from_frame: "implant",
    },
    Expect {
        key: "cell.T_D6_tool",
        field: "calibration.T_D6_tool",
        kind: Kind::Pivot,
        to_frame: "D6",
        from_frame: "tool",
    },
    Expect {
        key: "calibration.stylus_tip",
        field: "calibration.stylus_tip",
        kind: Kind::Pivot,
        to_frame: "M5",
        from_frame: "stylus-tip",
    },
];

impl CalibrationConfig {
    pub(crate) fn validate(&self, check: &mut Check) {
        let b = &self.base;
        check.int_range("calibration.base.min_points", b.min_points as i64, 6, 1000);
        check.range(
            "calibration.base.min_spread_mm",
            b.min_spread_mm,
            1.0,
            2000.0,
        );
        check.range("calibration.base.min_ratio", b.min_ratio, 0.01, 1.0);
        check.range("calibration.base.sigma", b.sigma, 0.0, 10.0);
        check.range(
            "calibration.base.min_outlier_mm",
            b.min_outlier_mm,
            0.0,
            100.0,
        );
        check.range("calibration.base.max_rms_mm", b.max_rms_mm, 0.001, 100.0);
        check.require(
            "calibration.base.pattern_mm",
            b.pattern_mm.len() >= b.min_points,
            format!(
                "expected at least calibration.base.min_points = {} positions, found {}",
                b.min_points,
                b.pattern_mm.len()
            ),
        );
        for (i, p) in b.pattern_mm.iter().enumerate() {
            for (j, &v) in p.iter().enumerate() {
                check.range(
                    &format!("calibration.base.pattern_mm[{i}][{j}]"),
                    v,
                    -5000.0,
                    5000.0,
                );
            }
        }
        check.range("calibration.base.max_move_mm", b.max_move_mm, 1.0, 2000.0);
        check.range("calibration.base.speed_mm_s", b.speed_mm_s, 0.1, 100.0);
        check.range("calibration.base.speed_deg_s", b.speed_deg_s, 0.1, 100.0);
        let p = &self.plan;
        check.int_range("calibration.plan.min_points", p.min_points as i64, 3, 100);
        check.range(
            "calibration.plan.min_spread_mm",
            p.min_spread_mm,
            0.5,
            1000.0,
        );
        check.range("calibration.plan.min_ratio", p.min_ratio, 0.01, 1.0);
        check.range("calibration.plan.sigma", p.sigma, 0.0, 10.0);
        check.range(
            "calibration.plan.min_outlier_mm",
            p.min_outlier_mm,
            0.0,
            100.0,
        );
        check.range("calibration.plan.max_rms_mm", p.max_rms_mm, 0.001, 100.0);
        let v = &self.pivot;
        check.int_range(
            "calibration.pivot.min_poses",
            v.min_poses as i64,
            10,
            100_000,
        );
        check.range(
            "calibration.pivot.min_rotation_deg",
            v.min_rotation_deg,
            1.0,
            90.0,
        );
        check.range("calibration.pivot.sigma", v.sigma, 0.0, 10.0);
        check.range(
            "calibration.pivot.min_outlier_mm",
            v.min_outlier_mm,
            0.0,
            100.0,
        );
        check.range("calibration.pivot.max_rms_mm", v.max_rms_mm, 0.001, 100.0);
    }

    fn reference(&self, field: &str) -> Option<&PathBuf> {
        match field {
            "calibration.T_D0_M0" => self.T_D0_M0.as_ref(),
            "calibration.T_M6_implant" => self.T_M6_implant.as_ref(),
            "calibration.T_D6_tool" => self.T_D6_tool.as_ref(),
            _ => self.stylus_tip.as_ref(),
        }
    }

    /// Reads every referenced file (relative to `dir`), checks its kind and frames, and puts
    /// its transform into `cell`; records each in `applied`. The first failure is one line
    /// at the reference's key.
    pub(crate) fn apply(&mut self, dir: &Path, cell: &mut CellTransforms, check: &mut Check) {
        for e in &EXPECT {
            let Some(rel) = self.reference(e.field).cloned() else {
                continue;
            };
            let path = if rel.is_absolute() {
                rel
            } else {
                dir.join(rel)
            };
            let file = match file::load(&path) {
                Ok(f) => f,
                Err(err) => {
                    check.fail(e.field, err.to_string());
                    continue;
                }
            };
            let t = &file.transform;
            // The stylus tip is in the last encoder's frame: M5 on a five-encoder MicroScribe.
            let to_frame_ok = if e.field == "calibration.stylus_tip" {
                t.to_frame.starts_with('M')
            } else {
                t.to_frame == e.to_frame
            };
            if file.kind != e.kind || !to_frame_ok || t.from_frame != e.from_frame {
                check.fail(
                    e.field,
                    format!(
                        "{}: a {} calibration of T_{}_{}, expected a {} calibration of T_{}_{}",
                        path.display(),
                        file.kind.name(),
                        t.to_frame,
                        t.from_frame,
                        e.kind.name(),
                        e.to_frame,
                        e.from_frame
                    ),
                );
                continue;
            }
            // Its recorded quality must meet the limits its kind is fitted with now: a fit
            // `dynreg calibrate` would refuse is refused here too.
            if let Err(source) = file.check_quality(&self.quality_limits(file.kind)) {
                let err = FileError::Quality {
                    path: path.clone(),
                    kind: file.kind,
                    source,
                };
                check.fail(e.field, err.to_string());
                continue;
            }
            let value = TransformConfig {
                translation_mm: t.translation_mm,
                xyz_fixed_deg: t.xyz_fixed_deg,
            };
            value.validate(e.field, check);
            match e.key {
                "cell.T_D0_M0" => cell.T_D0_M0 = value,
                "cell.T_M6_implant" => cell.T_M6_implant = value,
                // A pivot measures the tip's position only.
                "cell.T_D6_tool" => cell.T_D6_tool.translation_mm = value.translation_mm,
                _ => {}
            }
            self.applied.push(Applied {
                key: e.key,
                path,
                file,
            });
        }
    }

    /// The limits a calibration of `kind` is fitted with, as a file's recorded quality must
    /// meet them at load.
    pub fn quality_limits(&self, kind: Kind) -> QualityLimits {
        match kind {
            Kind::Base => QualityLimits {
                min_kept: self.base.min_points,
                max_rms_mm: self.base.max_rms_mm,
                min_spread: self.base.min_spread_mm,
                min_ratio: Some(self.base.min_ratio),
            },
            Kind::Plan => QualityLimits {
                min_kept: self.plan.min_points,
                max_rms_mm: self.plan.max_rms_mm,
                min_spread: self.plan.min_spread_mm,
                min_ratio: Some(self.plan.min_ratio),
            },
            Kind::Pivot => QualityLimits {
                min_kept: self.pivot.min_poses,
                max_rms_mm: self.pivot.max_rms_mm,
                min_spread: self.pivot.min_rotation_deg,
                min_ratio: None,
            },
        }
    }

    /// The stylus-tip calibration, if one is referenced.
    pub fn stylus_tip(&self) -> Option<&Applied> {
        self.applied
            .iter()
            .find(|a| a.key == "calibration.stylus_tip")
    }
}
