//! Shared test fixtures: the reference chains of `dynreg-testkit` (the seed paper's DENSO
//! VM-60B1 table, DENSO's joint mapping, the MicroScribe nominal table), and an independent
//! plain-f64 modified-DH reference.
#![allow(dead_code)]

use dynreg_kinematics::Chain;

// The tables and chains every crate's tests share.
pub use dynreg_testkit::chains::*;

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
