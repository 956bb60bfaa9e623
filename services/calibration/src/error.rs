//! Why a calibration was refused: one variant per cause, with the figures that decided it.

/// A calibration that could not be computed, or was refused as untrustworthy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// The two point lists of a pairing differ in length.
    #[error("{left} points paired with {right}: the lists must pair one to one")]
    Unpaired {
        /// Points in the first list.
        left: usize,
        /// Points in the second.
        right: usize,
    },
    /// Fewer points (or poses) than the configuration asks for.
    #[error("{found} points, at least {min} needed")]
    TooFewPoints {
        /// How many were given (or left after outlier rejection).
        found: usize,
        /// The configured minimum.
        min: usize,
    },
    /// A coordinate or rotation entry is NaN or infinite.
    #[error("point {index} is not finite")]
    NotFinite {
        /// The 0-based index of the point or pose.
        index: usize,
    },
    /// The points lie too close together: the largest RMS spread about their centroid is
    /// below the minimum, so a small error in a point turns into a large error in the rotation.
    #[error("points too close together: spread {spread_mm:.2} mm, at least {min_mm:.2} mm needed")]
    TooClose {
        /// RMS distance from the centroid along the principal axis, mm.
        spread_mm: f64,
        /// The configured minimum, mm.
        min_mm: f64,
    },
    /// The points lie (nearly) on one line: the rotation about that line is undetermined.
    #[error(
        "points collinear: spread across their line {across_mm:.2} mm is {ratio:.3} of the spread along it, at least {min_ratio:.3} needed"
    )]
    Collinear {
        /// RMS distance from the centroid along the second principal axis, mm.
        across_mm: f64,
        /// Second over first singular value of the centred cloud.
        ratio: f64,
        /// The configured minimum ratio.
        min_ratio: f64,
    },
    /// The pivoting poses turned too little about some axis: the tip is undetermined along it.
    #[error(
        "too little rotation: {spread_deg:.1}° RMS about the weakest axis, at least {min_deg:.1}° needed"
    )]
    TooLittleRotation {
        /// RMS rotation from the mean about the weakest direction, degrees.
        spread_deg: f64,
        /// The configured minimum, degrees.
        min_deg: f64,
    },
    /// A pose's rotation part is not a rotation (not orthonormal, or a reflection).
    #[error("pose {index} has no proper rotation")]
    NotARotation {
        /// The 0-based index of the pose.
        index: usize,
    },
    /// The fit's RMS residual exceeds the acceptable maximum: the points do not fit one rigid
    /// transform (a point taken at the wrong place, a loose stylus, wrong pairing).
    #[error("RMS residual {rms_mm:.3} mm above the maximum {max_mm:.3} mm")]
    ResidualTooLarge {
        /// The RMS residual of the points kept, mm.
        rms_mm: f64,
        /// The configured maximum, mm.
        max_mm: f64,
    },
    /// The numerical decomposition failed (should not happen with finite input).
    #[error("the decomposition failed: {0}")]
    Numerical(&'static str),
}
