//! The reference chains, in modified DH (Craig): rows of (α_{i-1} deg, a_{i-1} mm, d_i mm);
//! see docs/frames.md ("The robot chain") for the notation and where the tables come from.

use dynreg_kinematics::{Chain, DhRow, JointLimits};

/// The seed paper's Table I, the DENSO VM-60B1, as (α_{i-1} deg, a_{i-1} mm, d_i mm).
pub const PAPER_TABLE: [(f64, f64, f64); 6] = [
    (0.0, 0.0, 475.0),
    (90.0, 180.0, 0.0),
    (0.0, 520.0, 0.0),
    (-90.0, -100.0, 590.0),
    (90.0, 0.0, 0.0),
    (-90.0, 0.0, 0.0),
];

/// DENSO's joint mapping θ1=J1, θ2=90°−J2, θ3=−90°−J3, θ4=J4, θ5=−J5, θ6=J6: the offsets...
pub const DENSO_OFFSETS_DEG: [f64; 6] = [0.0, 90.0, -90.0, 0.0, 0.0, 0.0];
/// ... and the signs of DENSO's joints against the paper's DH axes.
pub const DENSO_SIGNS: [f64; 6] = [1.0, -1.0, -1.0, 1.0, -1.0, 1.0];
/// VM-60B1 joint limits, degrees.
pub const DENSO_LIMITS_DEG: [(f64, f64); 6] = [
    (-170.0, 170.0),
    (-90.0, 135.0),
    (-80.0, 168.0),
    (-185.0, 185.0),
    (-120.0, 120.0),
    (-360.0, 360.0),
];

/// The paper's chain in raw DH angles (θ = q, no limits).
pub fn paper_chain() -> Chain {
    Chain::new(
        PAPER_TABLE
            .iter()
            .map(|&(a, l, d)| DhRow::from_deg_mm(a, l, d))
            .collect(),
    )
    .expect("valid table")
}

/// The VM-60B1: the paper's table with DENSO's joint mapping and limits (q = DENSO J
/// values, radians).
pub fn denso_chain() -> Chain {
    Chain::new(
        (0..6)
            .map(|i| {
                let (a, l, d) = PAPER_TABLE[i];
                DhRow {
                    theta_offset_rad: DENSO_OFFSETS_DEG[i].to_radians(),
                    sign: DENSO_SIGNS[i],
                    limits: Some(JointLimits::from_deg(
                        DENSO_LIMITS_DEG[i].0,
                        DENSO_LIMITS_DEG[i].1,
                    )),
                    ..DhRow::from_deg_mm(a, l, d)
                }
            })
            .collect(),
    )
    .expect("valid table")
}

/// MicroScribe-3DX nominal table (docs/microscribe-hci.md), BETA on joint index 2.
pub const MICROSCRIBE_TABLE: [(f64, f64, f64); 6] = [
    (0.0, 0.0, 210.82),
    (89.94, 24.38, -22.30),
    (-0.04, 260.50, -0.08),
    (89.85, 13.54, 234.80),
    (-89.99, -10.19, 8.13),
    (-89.93, 10.13, -133.96),
];

/// MicroScribe BETA (the parallel-axis correction on joint index 2), degrees.
pub const MICROSCRIBE_BETA_DEG: f64 = 0.0165;

/// The MicroScribe nominal chain (θ = encoder angle).
pub fn microscribe_chain() -> Chain {
    Chain::new(
        MICROSCRIBE_TABLE
            .iter()
            .enumerate()
            .map(|(i, &(a, l, d))| DhRow {
                beta_rad: (i == 2).then(|| MICROSCRIBE_BETA_DEG.to_radians()),
                ..DhRow::from_deg_mm(a, l, d)
            })
            .collect(),
    )
    .expect("valid table")
}
