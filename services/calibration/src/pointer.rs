//! The digitizer as a pointer: the stylus tip in the digitizer's base from the joints, with
//! the forward kinematics up to the last encoder (frame M5 on the MicroScribe) and the tip
//! either calibrated by a pivot (`[calibration] stylus_tip`) or the table's own last row.
//!
//! Tracking never needs the tip: the jaw's motion is the same for any point rigidly fixed to
//! the stylus (`FK(q)·X · (FK(q₀)·X)⁻¹` does not depend on X). Touching points does.

use dynreg_kinematics::{Chain, KinematicsError, Pose};
use nalgebra::{Point3, Vector3};

/// The stylus as a pointer.
#[derive(Debug, Clone)]
pub struct Pointer {
    /// The whole table (M0 → M6).
    full: Chain,
    /// The rows up to the last joint with an encoder (M0 → M5).
    to_last_encoder: Chain,
    /// The tip in the last encoder's frame, when calibrated.
    tip: Option<Vector3<f64>>,
}

/// The pointer could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PointerError {
    /// No joint has an encoder.
    #[error("the digitizer model has no joint with an encoder")]
    NoEncoder,
    /// The encoder list does not match the table.
    #[error("{encoders} encoder entries for a table of {rows} rows")]
    Mismatch {
        /// Encoder entries.
        encoders: usize,
        /// Rows.
        rows: usize,
    },
    /// The partial chain was refused.
    #[error("the chain up to the last encoder: {0}")]
    Chain(String),
}

impl Pointer {
    /// A pointer from the digitizer's table, which joints have an encoder, and the stylus
    /// tip calibration (in the last encoder's frame), if any.
    pub fn new(
        full: &Chain,
        encoded: &[bool],
        tip: Option<Vector3<f64>>,
    ) -> Result<Self, PointerError> {
        let rows = full.rows();
        if encoded.len() < rows.len() {
            return Err(PointerError::Mismatch {
                encoders: encoded.len(),
                rows: rows.len(),
            });
        }
        let last = (0..rows.len())
            .rev()
            .find(|&i| encoded[i])
            .ok_or(PointerError::NoEncoder)?;
        let to_last_encoder =
            Chain::new(rows[..=last].to_vec()).map_err(|e| PointerError::Chain(e.to_string()))?;
        Ok(Self {
            full: full.clone(),
            to_last_encoder,
            tip,
        })
    }

    /// Joints of the partial chain.
    pub fn encoded_joints(&self) -> usize {
        self.to_last_encoder.n_joints()
    }

    /// `T_M0_M5`: the last encoder's frame, from the joints (at least the encoded ones).
    pub fn last_encoder_pose(&self, q: &[f64]) -> Result<Pose, KinematicsError> {
        let n = self.to_last_encoder.n_joints();
        self.to_last_encoder.fk(q.get(..n).unwrap_or(q))
    }

    /// `T_M0_M6`: the whole table's tip frame (what registration computes with).
    pub fn tip_frame(&self, q: &[f64]) -> Result<Pose, KinematicsError> {
        let n = self.full.n_joints();
        self.full.fk(q.get(..n).unwrap_or(q))
    }

    /// The stylus tip in M0: the calibrated tip on the last encoder's frame, else the
    /// table's tip.
    pub fn tip(&self, q: &[f64]) -> Result<Point3<f64>, KinematicsError> {
        match self.tip {
            Some(t) => Ok(self.last_encoder_pose(q)? * Point3::from(t)),
            None => Ok(Point3::from(self.tip_frame(q)?.translation.vector)),
        }
    }

    /// Whether the tip comes from a pivot calibration.
    pub fn calibrated(&self) -> bool {
        self.tip.is_some()
    }
}
