//! Kinematics: modified-DH chains, the robot's closed-form inverse, Jacobians, angle conventions
//! and pose helpers.
//!
//! Units everywhere inside: millimetres and radians. `T_a_b` ([`Pose`]) is the pose of frame b
//! in frame a. Chains follow Craig's modified Denavit-Hartenberg convention (see [`chain`]);
//! joint values `q` are the device's own values (encoder angles for the MicroScribe, DENSO's J
//! values for the robot) and each row maps them to the DH angle with
//! `θ_i = sign_i · q_i + theta_offset_i`.
#![deny(missing_docs)]

pub mod angles;
pub mod chain;
pub mod denso;
pub mod error;
pub mod ik;
pub mod numeric;

pub mod pose;

pub use chain::{Chain, DhRow, JointLimits, conditioning};
pub use error::{ChainError, KinematicsError};
pub use ik::{IkError, IkSolution, RobotIk};
pub use numeric::{DlsOptions, DlsWork, solve_dls, solve_dls_in};

/// A rigid transform `T_a_b` (the pose of frame b in frame a), translation in mm.
pub type Pose = nalgebra::Isometry3<f64>;
