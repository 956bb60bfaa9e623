//! dynreg's poses as OpenIGTLink matrices and back.
//!
//! dynreg's `PoseRows` are the top three rows of the homogeneous matrix, row-major, in mm
//! (docs/frames.md); a TRANSFORM carries the same 3×4 column by column as float32, in the
//! sender's units (3D Slicer reads mm). So `[r11 r12 r13 x, r21 r22 r23 y, r31 r32 r33 z]`
//! becomes `R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ`.

use dynreg_messages::PoseRows;

/// Where each wire float comes from in [`PoseRows`].
const ROWS_INDEX: [usize; 12] = [0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11];

/// The TRANSFORM content of a pose (rounded to float32).
pub fn matrix_from_rows(rows: &PoseRows) -> [f32; 12] {
    let mut m = [0f32; 12];
    for (wire, &i) in m.iter_mut().zip(ROWS_INDEX.iter()) {
        *wire = rows[i] as f32;
    }
    m
}

/// The pose a TRANSFORM content describes (not checked: registration refuses a matrix that
/// is not rigid or not finite).
pub fn rows_from_matrix(m: &[f32; 12]) -> PoseRows {
    let mut rows = [0f64; 12];
    for (&wire, &i) in m.iter().zip(ROWS_INDEX.iter()) {
        rows[i] = f64::from(wire);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_translation_is_last_and_the_rotation_goes_column_by_column() {
        let rows: PoseRows = [
            11.0, 12.0, 13.0, 100.0, 21.0, 22.0, 23.0, 200.0, 31.0, 32.0, 33.0, 300.0,
        ];
        let m = matrix_from_rows(&rows);
        assert_eq!(
            m,
            [
                11.0, 21.0, 31.0, 12.0, 22.0, 32.0, 13.0, 23.0, 33.0, 100.0, 200.0, 300.0
            ]
        );
        assert_eq!(rows_from_matrix(&m), rows);
    }
}
