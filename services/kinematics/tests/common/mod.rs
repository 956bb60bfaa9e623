//! Shared test fixtures: the seed paper's DENSO VM-60B1 table, DENSO's joint mapping, the
//! MicroScribe nominal table, and an independent plain-f64 modified-DH reference.
#![allow(dead_code)]

use dynreg_kinematics::{Chain, DhRow, JointLimits};

/// The paper's Table I as (α_{i-1} deg, a_{i-1} mm, d_i mm).
pub const PAPER_TABLE: [(f64, f64, f64); 6] = [
    (0.0, 0.0, 475.0),
    (90.0, 180.0, 0.0),
    (0.0, 520.0, 0.0),
    (-90.0, -100.0, 590.0),
    (90.0, 0.0, 0.0),
    (-90.0, 0.0, 0.0),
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

/// DENSO's joint mapping θ1=J1, θ2=90°−J2, θ3=−90°−J3, θ4=J4, θ5=−J5, θ6=J6.
pub const DENSO_OFFSETS_DEG: [f64; 6] = [0.0, 90.0, -90.0, 0.0, 0.0, 0.0];
/// Signs of DENSO's joints against the paper's DH axes.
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

/// The paper's table with DENSO's joint mapping and limits (q = DENSO J values).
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

/// MicroScribe BETA, degrees.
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

/// 4x4 row-major matrix, plain f64.
pub type M4 = [[f64; 4]; 4];

fn mat_mul(a: &M4, b: &M4) -> M4 {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                c[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    c
}

fn rot_x(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, c, -s, 0.0],
        [0.0, s, c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}
fn rot_y(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [
        [c, 0.0, s, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [-s, 0.0, c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}
fn rot_z(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [
        [c, -s, 0.0, 0.0],
        [s, c, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}
fn trans(x: f64, y: f64, z: f64) -> M4 {
    [
        [1.0, 0.0, 0.0, x],
        [0.0, 1.0, 0.0, y],
        [0.0, 0.0, 1.0, z],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Independent reference: the product of the four (five) elementary 4x4 matrices per row,
/// straight from Craig's definition; rows are (α rad, a, d, offset rad, sign, β rad).
pub fn reference_fk(rows: &[(f64, f64, f64, f64, f64, f64)], q: &[f64]) -> M4 {
    let mut t = trans(0.0, 0.0, 0.0);
    for (row, &qi) in rows.iter().zip(q) {
        let &(alpha, a, d, off, sign, beta) = row;
        let theta = sign * qi + off;
        for m in [
            rot_x(alpha),
            trans(a, 0.0, 0.0),
            rot_y(beta),
            rot_z(theta),
            trans(0.0, 0.0, d),
        ] {
            t = mat_mul(&t, &m);
        }
    }
    t
}

/// The rows of `chain` in the reference's tuple form.
pub fn reference_rows(chain: &Chain) -> Vec<(f64, f64, f64, f64, f64, f64)> {
    chain
        .rows()
        .iter()
        .map(|r| {
            (
                r.alpha_rad,
                r.a_mm,
                r.d_mm,
                r.theta_offset_rad,
                r.sign,
                r.beta_rad.unwrap_or(0.0),
            )
        })
        .collect()
}

/// Largest element difference between a pose and a reference 4x4 (rotation and translation
/// elements together; translation in mm).
pub fn max_diff(p: &dynreg_kinematics::Pose, m: &M4) -> (f64, f64) {
    let h = p.to_homogeneous();
    let mut rot: f64 = 0.0;
    let mut tr: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            rot = rot.max((h[(i, j)] - m[i][j]).abs());
        }
        tr = tr.max((h[(i, 3)] - m[i][3]).abs());
    }
    (rot, tr)
}
