//! Calibration of the cell: the transforms nothing on a bench can measure directly
//! (docs/calibration.md).
//!
//! - [`rigid`]: the least-squares rigid fit of paired point sets (Umeyama's SVD method), its
//!   residuals, RMS and iterative 3σ outlier rejection; `T_D0_M0` (base to base) and the
//!   plan's placement on the jaw are fitted with it;
//! - [`conditioning`]: refusal of point sets that cannot determine a rigid transform (too few,
//!   too close together, collinear), judged by the singular values of the centred cloud;
//! - [`pivot`]: a tip offset from poses pivoting about a fixed point (algebraic least squares);
//! - [`pointer`]: the stylus tip in the digitizer's base, from the joints;
//! - [`touch`]: points taken by pressing the digitizer's button;
//! - [`plan`]: plan registration from fiducials, through the stylus clamped to the splint;
//! - [`tre`]: Fitzpatrick's estimate of the target registration error from the FRE;
//! - [`record`]: calibration files from fits, with provenance;
//! - [`file`]: the calibration file (TOML) with its provenance, written atomically;
//! - [`durable`]: atomic, durable writes (temporary file, sync, rename, folder sync);
//! - [`error`]: why a calibration was refused, one typed variant each.
//!
//! Everything here is pure: points and poses in, a result or a typed refusal out.
#![deny(missing_docs)]

pub mod conditioning;
pub mod durable;
pub mod error;
pub mod file;
pub mod pivot;
pub mod plan;
pub mod pointer;
pub mod record;
pub mod rigid;
pub mod touch;
pub mod tre;

pub use conditioning::{PointSetLimits, Spread};
pub use error::CalibrationError;
pub use pivot::{PivotFit, PivotLimits};
pub use rigid::{RejectionLimits, RigidFit};
