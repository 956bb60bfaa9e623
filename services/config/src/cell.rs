//! The `[cell]` section: the constant transforms of the cell (seed paper, section V).

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use serde::Deserialize;

use crate::Check;

/// Largest translation component accepted, mm (a sanity bound for one operating table).
pub const MAX_TRANSLATION_MM: f64 = 10_000.0;

/// A rigid transform as written in the config: translation in mm, then rotation as X-Y-Z
/// fixed angles `[rx, ry, rz]` in degrees (Craig: `R = Rz(rz)·Ry(ry)·Rx(rx)`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformConfig {
    /// `[x, y, z]`, mm, each within ±10000.
    pub translation_mm: [f64; 3],
    /// `[rx, ry, rz]` X-Y-Z fixed angles, degrees, each in −180..=180; default `[0, 0, 0]`.
    #[serde(default)]
    pub xyz_fixed_deg: [f64; 3],
}

impl TransformConfig {
    pub(crate) fn validate(&self, key: &str, check: &mut Check) {
        for (i, &v) in self.translation_mm.iter().enumerate() {
            check.range(
                &format!("{key}.translation_mm[{i}]"),
                v,
                -MAX_TRANSLATION_MM,
                MAX_TRANSLATION_MM,
            );
        }
        for (i, &v) in self.xyz_fixed_deg.iter().enumerate() {
            check.range(&format!("{key}.xyz_fixed_deg[{i}]"), v, -180.0, 180.0);
        }
    }

    /// The transform as a pose (mm, radians inside).
    pub fn pose(&self) -> Pose {
        from_translation_xyz_fixed_deg(self.translation_mm, self.xyz_fixed_deg)
    }
}

/// The `[cell]` section. `T_a_b` is the pose of frame b in frame a.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellTransforms {
    /// The digitizer's base M0 in the robot's base D0 (the paper: a pure translation, both
    /// bases on one table with parallel axes).
    pub T_D0_M0: TransformConfig,
    /// The implant site in the digitizer's tip frame M6 (the paper: translation only).
    pub T_M6_implant: TransformConfig,
    /// The drill tip in the robot's wrist frame D6 (the end of the DH table): the flange
    /// offset beyond the wrist plus the drill.
    pub T_D6_tool: TransformConfig,
    /// Where the commissioning record is written and read (docs/commissioning.md), relative
    /// to the config file's folder; default `<config stem>.commissioning.toml` beside it.
    #[serde(default)]
    pub commissioning: Option<std::path::PathBuf>,
}

impl CellTransforms {
    pub(crate) fn validate(&self, check: &mut Check) {
        self.T_D0_M0.validate("cell.T_D0_M0", check);
        self.T_M6_implant.validate("cell.T_M6_implant", check);
        self.T_D6_tool.validate("cell.T_D6_tool", check);
        if let Some(path) = &self.commissioning {
            check.require(
                "cell.commissioning",
                !path.as_os_str().is_empty() && path.file_name().is_some(),
                "expected a file path (e.g. \"dynreg.commissioning.toml\")",
            );
        }
    }
}
