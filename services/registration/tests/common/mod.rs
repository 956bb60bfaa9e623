//! Fixtures: the MicroScribe nominal chain, the VM-60B1 chain with DENSO's joint mapping, and
//! a cell in the spirit of the seed paper's section V.
#![allow(dead_code, non_snake_case)]

use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use dynreg_registration::registration::Cell;

pub use dynreg_testkit::chains::{denso_chain, microscribe_chain};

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
