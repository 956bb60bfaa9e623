//! The DENSO P-type position `(X, Y, Z, RX, RY, RZ, FIG)` and its conversion to and from a
//! flange pose.
//!
//! The angle convention lives in ONE place, [`DENSO_P_ANGLE_CONVENTION`] (docs/bcap.md,
//! "P, J and T values"): DENSO's manual says RX, RY, RZ are rotations about the base X, Y, Z
//! axes with "the rotation order RZ, RY, RX" always kept, read here as
//! `R = Rz(RZ)·Ry(RY)·Rx(RX)`, Craig's X-Y-Z fixed angles (the seed paper's equations 11-13).
//! That reading is **not yet checked on a controller**; if a controller disagrees, flip the
//! constant to [`AngleConvention::ZyxFixed`] (`R = Rx(RX)·Ry(RY)·Rz(RZ)`) and every user
//! follows.

use crate::Pose;
use crate::angles::{rotation_from_xyz_fixed, xyz_fixed_from_rotation};
use crate::error::KinematicsError;
use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector3};

/// How the P variable's (RX, RY, RZ) build a rotation matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AngleConvention {
    /// X-Y-Z fixed angles: `R = Rz(RZ)·Ry(RY)·Rx(RX)` (Craig; the seed paper's eq. 11-13).
    XyzFixed,
    /// Z-Y-X fixed angles (= X-Y-Z Euler): `R = Rx(RX)·Ry(RY)·Rz(RZ)`; the alternative if a
    /// controller turns out to read the angles the other way round.
    ZyxFixed,
}

/// The convention the whole system uses for DENSO P values (see the module doc's caveat).
pub const DENSO_P_ANGLE_CONVENTION: AngleConvention = AngleConvention::XyzFixed;

/// FIG value meaning "let the controller choose the figure".
pub const FIG_AUTO: i32 = -1;

/// A DENSO P-type position: flange (or tool, when a tool is set) in base coordinates, mm and
/// degrees, and the figure (arm configuration, see [`crate::ik`]; −1 = automatic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensoP {
    /// X, mm.
    pub x_mm: f64,
    /// Y, mm.
    pub y_mm: f64,
    /// Z, mm.
    pub z_mm: f64,
    /// RX, degrees.
    pub rx_deg: f64,
    /// RY, degrees.
    pub ry_deg: f64,
    /// RZ, degrees.
    pub rz_deg: f64,
    /// FIG (figure), −1 = automatic.
    pub fig: i32,
}

impl DensoP {
    /// The seven values in wire order `[X, Y, Z, RX, RY, RZ, FIG]` (slvMove / P variables).
    pub fn to_array(&self) -> [f64; 7] {
        [
            self.x_mm,
            self.y_mm,
            self.z_mm,
            self.rx_deg,
            self.ry_deg,
            self.rz_deg,
            self.fig as f64,
        ]
    }
}

/// Angles `[RX, RY, RZ]` (rad) of `r` under `convention`.
pub fn angles_from_rotation(r: &Rotation3<f64>, convention: AngleConvention) -> [f64; 3] {
    match convention {
        AngleConvention::XyzFixed => xyz_fixed_from_rotation(r),
        AngleConvention::ZyxFixed => {
            // R = Rx(a)·Ry(b)·Rz(c)  ⇔  Rᵀ = Rz(−c)·Ry(−b)·Rx(−a): X-Y-Z fixed angles of Rᵀ.
            let g = xyz_fixed_from_rotation(&r.transpose());
            [-g[0], -g[1], -g[2]]
        }
    }
}

/// Rotation of angles `[RX, RY, RZ]` (rad) under `convention`.
pub fn rotation_from_angles(rxyz: [f64; 3], convention: AngleConvention) -> Rotation3<f64> {
    match convention {
        AngleConvention::XyzFixed => rotation_from_xyz_fixed(rxyz),
        AngleConvention::ZyxFixed => {
            Rotation3::from_axis_angle(&Vector3::x_axis(), rxyz[0])
                * Rotation3::from_axis_angle(&Vector3::y_axis(), rxyz[1])
                * Rotation3::from_axis_angle(&Vector3::z_axis(), rxyz[2])
        }
    }
}

/// The P value of flange pose `p` (mm, [`DENSO_P_ANGLE_CONVENTION`]) with figure `fig`.
pub fn pose_to_denso_p(p: &Pose, fig: i32) -> DensoP {
    pose_to_denso_p_in(p, fig, DENSO_P_ANGLE_CONVENTION)
}

/// [`pose_to_denso_p`] in angle convention `convention`: for a controller that reads the
/// angles another way (the simulated one's commissioning mode, `dynreg commission robot`).
pub fn pose_to_denso_p_in(p: &Pose, fig: i32, convention: AngleConvention) -> DensoP {
    let a = angles_from_rotation(&p.rotation.to_rotation_matrix(), convention);
    let t = &p.translation.vector;
    DensoP {
        x_mm: t[0],
        y_mm: t[1],
        z_mm: t[2],
        rx_deg: a[0].to_degrees(),
        ry_deg: a[1].to_degrees(),
        rz_deg: a[2].to_degrees(),
        fig,
    }
}

/// The flange pose of a P value (its FIG is not part of the pose). Refuses non-finite fields.
pub fn denso_p_to_pose(p: &DensoP) -> Result<Pose, KinematicsError> {
    denso_p_to_pose_in(p, DENSO_P_ANGLE_CONVENTION)
}

/// [`denso_p_to_pose`] in angle convention `convention`.
pub fn denso_p_to_pose_in(
    p: &DensoP,
    convention: AngleConvention,
) -> Result<Pose, KinematicsError> {
    let fields = [
        ("x_mm", p.x_mm),
        ("y_mm", p.y_mm),
        ("z_mm", p.z_mm),
        ("rx_deg", p.rx_deg),
        ("ry_deg", p.ry_deg),
        ("rz_deg", p.rz_deg),
    ];
    for (field, value) in fields {
        if !value.is_finite() {
            return Err(KinematicsError::NonFiniteP { field, value });
        }
    }
    let r = rotation_from_angles(
        [
            p.rx_deg.to_radians(),
            p.ry_deg.to_radians(),
            p.rz_deg.to_radians(),
        ],
        convention,
    );
    Ok(Pose::from_parts(
        Translation3::new(p.x_mm, p.y_mm, p.z_mm),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}
