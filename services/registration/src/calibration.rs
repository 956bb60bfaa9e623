//! Which calibration the cell registration computes with: the files `[calibration]` put in
//! place of `[cell]`'s nominal transforms (docs/calibration.md), as registration reports
//! them in its log, its heartbeat and its replies.

use dynreg_config::CellConfig;
use dynreg_kinematics::pose;

use crate::registration::Cell;

/// The id of the cell's configured (calibrated) `T_D0_M0`, `T_M6_implant` and `T_D6_tool`
/// (FNV-1a over their rows read at 1e-9 / 1e-6 mm, as a relation's id): a captured relation
/// is applied only under the transforms it was captured with. Call it with the configured
/// cell, before a saved `plan-update` placement replaces `T_M6_implant`.
pub fn cell_id(cell: &Cell) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in [&cell.T_D0_M0, &cell.T_M6_implant, &cell.T_D6_tool] {
        for (i, v) in pose::to_rows(p).iter().enumerate() {
            let quantum = if i % 4 == 3 { 1e-6 } else { 1e-9 };
            for b in ((v / quantum).round() as i64).to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    if h == 0 { 1 } else { h }
}

/// The calibration files in use that were measured with the digitizer: (the key each
/// replaced, the digitizer model it was read with). A file naming no model (a drill pivot,
/// measured by the robot alone) is not listed.
pub fn digitizer_models(config: &CellConfig) -> Vec<(&'static str, u64)> {
    config
        .calibration
        .applied
        .iter()
        .filter_map(|a| Some((a.key, a.file.model_id()?)))
        .collect()
}

/// The calibration in use.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationInUse {
    /// A short id of the calibrated transforms (FNV-1a over the ids of the files in use):
    /// replies and the heartbeat carry it, the log says what it stands for.
    pub id: u64,
    /// One line per file: the key it replaced, the file, its kind, id, time, RMS, and how far
    /// it is from `[cell]`'s nominal value.
    pub lines: Vec<String>,
}

impl CalibrationInUse {
    /// The calibration files of `config`, or `None` when `[cell]`'s nominal values are used.
    pub fn of(config: &CellConfig) -> Option<Self> {
        let applied = &config.calibration.applied;
        if applied.is_empty() {
            return None;
        }
        let mut id: u64 = 0xcbf2_9ce4_8422_2325;
        let mut lines = Vec::new();
        for a in applied {
            for b in a.file.id().to_le_bytes() {
                id ^= u64::from(b);
                id = id.wrapping_mul(0x0100_0000_01b3);
            }
            let nominal = match a.key {
                "cell.T_D0_M0" => Some((config.nominal_cell.T_D0_M0.pose(), config.T_D0_M0())),
                "cell.T_M6_implant" => Some((
                    config.nominal_cell.T_M6_implant.pose(),
                    config.T_M6_implant(),
                )),
                "cell.T_D6_tool" => {
                    Some((config.nominal_cell.T_D6_tool.pose(), config.T_D6_tool()))
                }
                _ => None,
            };
            let line = match nominal {
                Some((n, c)) => format!(
                    "{}; {:.3} mm, {:.3}° from the nominal [cell] value",
                    a.summary(),
                    pose::translation_distance_mm(&n, &c),
                    pose::rotation_distance_rad(&n, &c).to_degrees()
                ),
                None => a.summary(),
            };
            lines.push(line);
        }
        Some(Self {
            id: if id == 0 { 1 } else { id },
            lines,
        })
    }

    /// The short form replies and the heartbeat carry: `cal 1a2b3c4d`.
    pub fn short(&self) -> String {
        format!("cal {:08x}", self.id >> 32)
    }
}
