//! Registration mathematics, pure functions (docs/frames.md).
//!
//! Frames: `D0` robot base, `D6` robot flange, `tool` drill tip, `M0` digitizer base, `M6`
//! digitizer tip, `implant` implant site on the jaw. `T_a_b` is the pose of frame b in frame
//! a, mm and radians.
//!
//! - the implant site in the robot base, from the digitizer's joints:
//!   `T_D0_implant(q) = T_D0_M0 · FK_M(q) · T_M6_implant`;
//! - capture (on `register`): `T_implant_tool = T_D0_implant(q)⁻¹ · T_D0_D6_actual · T_D6_tool`;
//! - every sample: `T_D0_D6* = T_D0_implant(q) · T_implant_tool · T_D6_tool⁻¹`, where
//!   `T_implant_tool` is the captured relation or a treatment-plan step.
//!
//! Because the target is built from the jaw's current pose, any rigid motion of the jaw
//! (seen as changed digitizer joints) moves the target with it and leaves the tool-in-implant
//! relation unchanged.
#![allow(non_snake_case)]

use dynreg_kinematics::{Chain, KinematicsError, Pose, pose};
use thiserror::Error;

/// Why a registration computation failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RegistrationError {
    /// The digitizer's forward kinematics refused the joints (count or non-finite value).
    #[error("digitizer forward kinematics: {0}")]
    Digitizer(#[from] KinematicsError),
    /// A pose given to or held by the cell is not finite.
    #[error("{which} is not finite")]
    NonFinitePose {
        /// Which pose (`T_D0_D6_actual`, `T_implant_tool`, `T_D0_M0`, ...).
        which: &'static str,
    },
}

/// The cell's fixed geometry: the digitizer chain and the three constant transforms.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The digitizer's kinematic chain (M0 → M6), joint values = encoder angles.
    pub digitizer: Chain,
    /// The digitizer base in the robot base (calibrated; a pure translation in the paper).
    pub T_D0_M0: Pose,
    /// The implant site in the digitizer tip frame (the jaw attachment's geometry).
    pub T_M6_implant: Pose,
    /// The drill tip in the robot flange frame (the robot's tool calibration).
    pub T_D6_tool: Pose,
}

/// A captured registration: the tool's pose relative to the implant site at capture time,
/// which the system keeps constant while the jaw moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// `T_implant_tool`: the drill tip in the implant-site frame.
    pub T_implant_tool: Pose,
}

/// One treatment-plan step: a planned tool pose relative to the implant site (for example
/// the entry point, then points along the drilling axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanStep {
    /// `T_implant_tool` of the step: the planned drill tip in the implant-site frame.
    pub T_implant_tool: Pose,
}

/// Resolution at which [`Registration::id`] reads the relation: rotation elements to 1e-9,
/// translation to 1e-6 mm. Far coarser than the rounding a save/reload round trip adds
/// (about 1e-16), far finer than any real change of registration.
const ID_ROTATION_QUANTUM: f64 = 1e-9;
const ID_TRANSLATION_QUANTUM_MM: f64 = 1e-6;

impl Registration {
    /// A stable, non-zero 64-bit id of the relation's values (FNV-1a over the row-major
    /// 3x4 matrix read at 1e-9 / 1e-6 mm resolution), so a registration saved and reloaded
    /// through its rows keeps its id, and a different capture gets a different one. A
    /// round trip changes a value by ~1e-16; the id changes only if that crosses a quantum
    /// boundary, which has a probability of order 1e-7 per capture.
    pub fn id(&self) -> u64 {
        relation_id(&self.T_implant_tool)
    }
}

impl PlanStep {
    /// The step's id, computed as for [`Registration::id`].
    pub fn id(&self) -> u64 {
        relation_id(&self.T_implant_tool)
    }
}

/// The id of a pose as [`Registration::id`] reads a relation (also a plan placement's).
pub fn relation_id(p: &Pose) -> u64 {
    const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;
    let rows = pose::to_rows(p);
    let mut h = FNV_OFFSET;
    for (i, v) in rows.iter().enumerate() {
        let quantum = if i % 4 == 3 {
            ID_TRANSLATION_QUANTUM_MM
        } else {
            ID_ROTATION_QUANTUM
        };
        // Saturating float→int cast; NaN maps to 0 (a non-finite relation never gets here
        // through `capture`, which refuses it).
        let k = (v / quantum).round() as i64;
        for b in k.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(FNV_PRIME);
        }
    }
    if h == 0 { 1 } else { h }
}

fn finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

impl Cell {
    /// The implant site in the robot base for digitizer joints `q_digitizer`:
    /// `T_D0_M0 · FK_M(q) · T_M6_implant`.
    pub fn T_D0_implant(&self, q_digitizer: &[f64]) -> Result<Pose, RegistrationError> {
        let T_M0_M6 = self.digitizer.fk(q_digitizer)?;
        Ok(self.T_D0_M0 * T_M0_M6 * self.T_M6_implant)
    }

    /// Capture the tool-in-implant relation from the jaw's joints and the robot's reported
    /// flange pose: `T_implant_tool = T_D0_implant(q)⁻¹ · T_D0_D6_actual · T_D6_tool`.
    pub fn capture(
        &self,
        q_digitizer: &[f64],
        T_D0_D6_actual: &Pose,
    ) -> Result<Registration, RegistrationError> {
        if !finite(T_D0_D6_actual) {
            return Err(RegistrationError::NonFinitePose {
                which: "T_D0_D6_actual",
            });
        }
        self.check_cell()?;
        let T_D0_implant = self.T_D0_implant(q_digitizer)?;
        Ok(Registration {
            T_implant_tool: T_D0_implant.inverse() * T_D0_D6_actual * self.T_D6_tool,
        })
    }

    /// The flange target keeping `relation` (a captured `T_implant_tool` or a plan step's)
    /// for digitizer joints `q_digitizer`:
    /// `T_D0_D6* = T_D0_M0 · FK_M(q) · T_M6_implant · T_implant_tool · T_D6_tool⁻¹`.
    pub fn flange_target(
        &self,
        relation: &Pose,
        q_digitizer: &[f64],
    ) -> Result<Pose, RegistrationError> {
        if !finite(relation) {
            return Err(RegistrationError::NonFinitePose {
                which: "T_implant_tool",
            });
        }
        let T_D0_implant = self.T_D0_implant(q_digitizer)?;
        let target = T_D0_implant * relation * self.T_D6_tool.inverse();
        if !finite(&target) {
            // Only a non-finite cell transform can get here.
            self.check_cell()?;
        }
        Ok(target)
    }

    /// The tool-in-implant relation a flange pose realises for digitizer joints `q`:
    /// `T_D0_implant(q)⁻¹ · T_D0_D6 · T_D6_tool` (the inverse of [`Cell::flange_target`];
    /// what a check of the robot's actual pose against the plan compares).
    pub fn relation_of(
        &self,
        q_digitizer: &[f64],
        T_D0_D6: &Pose,
    ) -> Result<Pose, RegistrationError> {
        Ok(self.capture(q_digitizer, T_D0_D6)?.T_implant_tool)
    }

    fn check_cell(&self) -> Result<(), RegistrationError> {
        for (which, p) in [
            ("T_D0_M0", &self.T_D0_M0),
            ("T_M6_implant", &self.T_M6_implant),
            ("T_D6_tool", &self.T_D6_tool),
        ] {
            if !finite(p) {
                return Err(RegistrationError::NonFinitePose { which });
            }
        }
        Ok(())
    }
}
