//! Fixtures: the MicroScribe nominal chain, the VM-60B1 chain with DENSO's joint mapping, and
//! a cell in the spirit of the seed paper's section V.
#![allow(dead_code, non_snake_case)]

use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use dynreg_kinematics::{Chain, DhRow, JointLimits};
use dynreg_registration::registration::Cell;

/// MicroScribe-3DX nominal table (docs/microscribe-hci.md), BETA on joint index 2.
pub fn microscribe_chain() -> Chain {
    let table = [
        (0.0, 0.0, 210.82),
        (89.94, 24.38, -22.30),
        (-0.04, 260.50, -0.08),
        (89.85, 13.54, 234.80),
        (-89.99, -10.19, 8.13),
        (-89.93, 10.13, -133.96),
    ];
    Chain::new(
        table
            .iter()
            .enumerate()
            .map(|(i, &(a, l, d))| DhRow {
                beta_rad: (i == 2).then(|| 0.0165f64.to_radians()),
                ..DhRow::from_deg_mm(a, l, d)
            })
            .collect(),
    )
    .expect("valid table")
}

/// The seed paper's VM-60B1 table with DENSO's joint mapping and limits.
pub fn denso_chain() -> Chain {
    let table = [
        (0.0, 0.0, 475.0),
        (90.0, 180.0, 0.0),
        (0.0, 520.0, 0.0),
        (-90.0, -100.0, 590.0),
        (90.0, 0.0, 0.0),
        (-90.0, 0.0, 0.0),
    ];
    let offsets = [0.0, 90.0, -90.0, 0.0, 0.0, 0.0];
    let signs = [1.0, -1.0, -1.0, 1.0, -1.0, 1.0];
    let limits = [
        (-170.0, 170.0),
        (-90.0, 135.0),
        (-80.0, 168.0),
        (-185.0, 185.0),
        (-120.0, 120.0),
        (-360.0, 360.0),
    ];
    Chain::new(
        (0..6)
            .map(|i| DhRow {
                theta_offset_rad: f64::to_radians(offsets[i]),
                sign: signs[i],
                limits: Some(JointLimits::from_deg(limits[i].0, limits[i].1)),
                ..DhRow::from_deg_mm(table[i].0, table[i].1, table[i].2)
            })
            .collect(),
    )
    .expect("valid table")
}

/// A cell: digitizer base 600 mm in front of the robot, turned; implant 20 mm beyond the
/// stylus tip; drill 150 mm beyond the flange, tilted.
pub fn cell() -> Cell {
    Cell {
        digitizer: microscribe_chain(),
        T_D0_M0: from_translation_xyz_fixed_deg([650.0, -150.0, -200.0], [0.0, 0.0, 170.0]),
        T_M6_implant: from_translation_xyz_fixed_deg([0.0, 0.0, 20.0], [5.0, -3.0, 10.0]),
        T_D6_tool: from_translation_xyz_fixed_deg([0.0, 10.0, 150.0], [0.0, 15.0, 0.0]),
    }
}

/// A digitizer configuration with the jaw in a comfortable place.
pub const Q_JAW: [f64; 6] = [0.2, 0.9, -1.1, 0.4, 0.6, 0.1];
