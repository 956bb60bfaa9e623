//! Modified-DH chains (Craig): forward kinematics, frames, Jacobian, limits.
//!
//! Link transform of row i (Craig, *Introduction to Robotics*, 3rd ed., eq. 3.6), with the
//! MicroScribe's optional BETA tilt about the intermediate y axis:
//!
//! `T_{i-1,i} = RotX(α_{i-1}) · TransX(a_{i-1}) · [RotY(β_i)] · RotZ(θ_i) · TransZ(d_i)`,
//! `θ_i = sign_i · q_i + theta_offset_i`.
//!
//! The forward kinematics runs on fixed-size 3x4 arrays without allocation; only
//! [`Chain::fk_frames`] and [`Chain::jacobian`] return heap values.
#![allow(clippy::needless_range_loop)] // 3x3 index loops read as the maths

use crate::Pose;
use crate::error::{ChainError, KinematicsError};
use nalgebra::{Matrix3, Matrix6xX, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Joint limits of one joint, in the device's own joint convention (radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lowest allowed joint value.
    pub min_rad: f64,
    /// Highest allowed joint value.
    pub max_rad: f64,
}

impl JointLimits {
    /// Limits given in degrees (config files and data sheets speak degrees).
    pub fn from_deg(min_deg: f64, max_deg: f64) -> JointLimits {
        JointLimits {
            min_rad: min_deg.to_radians(),
            max_rad: max_deg.to_radians(),
        }
    }

    /// Whether `q` lies within `[min_rad, max_rad]` (inclusive).
    pub fn contains(&self, q: f64) -> bool {
        q >= self.min_rad && q <= self.max_rad
    }

    /// Distance from `q` to the nearer limit (negative when outside).
    pub fn margin(&self, q: f64) -> f64 {
        (q - self.min_rad).min(self.max_rad - q)
    }
}

/// One modified-DH row: the link from frame i−1 to frame i and the joint that turns it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    /// α_{i-1}: twist about x_{i-1}, rad.
    pub alpha_rad: f64,
    /// a_{i-1}: length along x_{i-1}, mm.
    pub a_mm: f64,
    /// d_i: offset along z_i, mm.
    pub d_mm: f64,
    /// Added to `sign · q` to give the DH angle θ_i, rad.
    pub theta_offset_rad: f64,
    /// +1 when the device's joint value turns with the DH z axis, −1 when against it.
    pub sign: f64,
    /// Optional extra rotation about the intermediate y axis (the MicroScribe's BETA), rad.
    pub beta_rad: Option<f64>,
    /// Optional joint limits (device convention); `None` = unlimited.
    pub limits: Option<JointLimits>,
}

impl DhRow {
    /// A row from the table's (α_{i-1}, a_{i-1}, d_i) in degrees and mm, sign +1, no offset,
    /// no BETA, no limits.
    pub fn from_deg_mm(alpha_deg: f64, a_mm: f64, d_mm: f64) -> DhRow {
        DhRow {
            alpha_rad: alpha_deg.to_radians(),
            a_mm,
            d_mm,
            theta_offset_rad: 0.0,
            sign: 1.0,
            beta_rad: None,
            limits: None,
        }
    }

    /// The DH angle θ for the joint value `q`: `sign · q + theta_offset_rad`.
    #[inline]
    pub fn theta_of(&self, q: f64) -> f64 {
        self.sign * q + self.theta_offset_rad
    }

    /// The joint value `q` for the DH angle θ: `(θ − theta_offset_rad) / sign`.
    #[inline]
    pub fn q_of(&self, theta: f64) -> f64 {
        (theta - self.theta_offset_rad) * self.sign
    }
}

/// A 3x4 rigid transform on plain arrays, for the allocation-free hot path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Frame {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation, mm.
    pub p: [f64; 3],
}

impl Frame {
    pub(crate) const IDENTITY: Frame = Frame {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        p: [0.0; 3],
    };

    /// `self · other`.
    #[inline]
    pub(crate) fn mul(&self, o: &Frame) -> Frame {
        let a = &self.r;
        let mut r = [[0.0; 3]; 3];
        let mut p = [0.0; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = a[i][0] * o.r[0][j] + a[i][1] * o.r[1][j] + a[i][2] * o.r[2][j];
            }
            p[i] = a[i][0] * o.p[0] + a[i][1] * o.p[1] + a[i][2] * o.p[2] + self.p[i];
        }
        Frame { r, p }
    }

    /// Convert to an isometry (quaternion rotation).
    pub(crate) fn to_pose(self) -> Pose {
        let m = Matrix3::new(
            self.r[0][0],
            self.r[0][1],
            self.r[0][2],
            self.r[1][0],
            self.r[1][1],
            self.r[1][2],
            self.r[2][0],
            self.r[2][1],
            self.r[2][2],
        );
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Pose::from_parts(Translation3::new(self.p[0], self.p[1], self.p[2]), q)
    }

    /// Convert from an isometry.
    pub(crate) fn from_pose(p: &Pose) -> Frame {
        let m = p.rotation.to_rotation_matrix();
        let m = m.matrix();
        let t = &p.translation.vector;
        Frame {
            r: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            p: [t[0], t[1], t[2]],
        }
    }
}

/// Per-row constants precomputed at construction so a link transform costs one sin/cos pair.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LinkConst {
    /// M = RotX(α)·RotY(β), row-major.
    m: [[f64; 3]; 3],
}

/// A serial chain of revolute joints described by modified-DH rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    rows: Vec<DhRow>,
    consts: Vec<LinkConst>,
}

impl Chain {
    /// Build a chain, checking every row: finite parameters, sign ±1, sane limits.
    pub fn new(rows: Vec<DhRow>) -> Result<Chain, ChainError> {
        if rows.is_empty() {
            return Err(ChainError::Empty);
        }
        let mut consts = Vec::with_capacity(rows.len());
        for (i, row) in rows.iter().enumerate() {
            let n = i + 1;
            let fields = [
                ("alpha_rad", row.alpha_rad),
                ("a_mm", row.a_mm),
                ("d_mm", row.d_mm),
                ("theta_offset_rad", row.theta_offset_rad),
                ("sign", row.sign),
                ("beta_rad", row.beta_rad.unwrap_or(0.0)),
            ];
            for (field, value) in fields {
                if !value.is_finite() {
                    return Err(ChainError::NonFinite {
                        row: n,
                        field,
                        value,
                    });
                }
            }
            if row.sign != 1.0 && row.sign != -1.0 {
                return Err(ChainError::BadSign {
                    row: n,
                    sign: row.sign,
                });
            }
            if let Some(l) = row.limits
                && !(l.min_rad.is_finite() && l.max_rad.is_finite() && l.min_rad < l.max_rad)
            {
                return Err(ChainError::BadLimits {
                    row: n,
                    min_rad: l.min_rad,
                    max_rad: l.max_rad,
                });
            }
            let (sa, ca) = row.alpha_rad.sin_cos();
            let (sb, cb) = row.beta_rad.unwrap_or(0.0).sin_cos();
            // RotX(α)·RotY(β)
            let m = [
                [cb, 0.0, sb],
                [sa * sb, ca, -sa * cb],
                [-ca * sb, sa, ca * cb],
            ];
            consts.push(LinkConst { m });
        }
        Ok(Chain { rows, consts })
    }

    /// The DH rows as given.
    pub fn rows(&self) -> &[DhRow] {
        &self.rows
    }

    /// Number of joints (= rows).
    pub fn n_joints(&self) -> usize {
        self.rows.len()
    }

    /// The link transform T_{i-1,i} of row `i` (0-based) at DH angle θ.
    #[inline]
    pub(crate) fn link(&self, i: usize, theta: f64) -> Frame {
        let m = &self.consts[i].m;
        let row = &self.rows[i];
        let (s, c) = theta.sin_cos();
        let mut r = [[0.0; 3]; 3];
        let mut p = [0.0; 3];
        for k in 0..3 {
            // R = M·RotZ(θ): columns c·M0 + s·M1, −s·M0 + c·M1, M2.
            r[k][0] = c * m[k][0] + s * m[k][1];
            r[k][1] = -s * m[k][0] + c * m[k][1];
            r[k][2] = m[k][2];
            // p = (a, 0, 0) + d·M2 (RotZ leaves z alone).
            p[k] = row.d_mm * m[k][2];
        }
        p[0] += row.a_mm;
        Frame { r, p }
    }

    /// Check length and finiteness of a joint (or θ) vector.
    pub(crate) fn check_input(&self, q: &[f64]) -> Result<(), KinematicsError> {
        if q.len() != self.rows.len() {
            return Err(KinematicsError::WrongJointCount {
                expected: self.rows.len(),
                got: q.len(),
            });
        }
        for (i, &v) in q.iter().enumerate() {
            if !v.is_finite() {
                return Err(KinematicsError::NonFiniteJoint {
                    joint: i + 1,
                    value: v,
                });
            }
        }
        Ok(())
    }

    /// T_0_n from raw DH angles, no checks.
    #[inline]
    pub(crate) fn frame_theta_unchecked(&self, theta: &[f64]) -> Frame {
        let mut t = self.link(0, theta[0]);
        for (i, &th) in theta.iter().enumerate().skip(1) {
            t = t.mul(&self.link(i, th));
        }
        t
    }

    /// T_0_n from joint values, no checks.
    #[inline]
    pub(crate) fn frame_q_unchecked(&self, q: &[f64]) -> Frame {
        let mut t = self.link(0, self.rows[0].theta_of(q[0]));
        for i in 1..q.len() {
            t = t.mul(&self.link(i, self.rows[i].theta_of(q[i])));
        }
        t
    }

    /// Forward kinematics: the last frame (robot flange, digitizer tip) in the base, from the
    /// device's joint values (sign and offset applied).
    pub fn fk(&self, q: &[f64]) -> Result<Pose, KinematicsError> {
        self.check_input(q)?;
        Ok(self.frame_q_unchecked(q).to_pose())
    }

    /// Forward kinematics as a row-major 3x4 array (the wire's `PoseRows`), without the
    /// quaternion conversion of [`Chain::fk`]: the cheapest form for a per-sample hot path.
    pub fn fk_rows(&self, q: &[f64]) -> Result<[f64; 12], KinematicsError> {
        self.check_input(q)?;
        let f = self.frame_q_unchecked(q);
        Ok([
            f.r[0][0], f.r[0][1], f.r[0][2], f.p[0], f.r[1][0], f.r[1][1], f.r[1][2], f.p[1],
            f.r[2][0], f.r[2][1], f.r[2][2], f.p[2],
        ])
    }

    /// Forward kinematics from raw DH angles θ (no sign, no offset).
    pub fn fk_theta(&self, theta: &[f64]) -> Result<Pose, KinematicsError> {
        self.check_input(theta)?;
        Ok(self.frame_theta_unchecked(theta).to_pose())
    }

    /// Every frame T_0_i, i = 1..=n, from joint values.
    pub fn fk_frames(&self, q: &[f64]) -> Result<Vec<Pose>, KinematicsError> {
        self.check_input(q)?;
        Ok(self
            .frames_unchecked(q)
            .into_iter()
            .map(Frame::to_pose)
            .collect())
    }

    fn frames_unchecked(&self, q: &[f64]) -> Vec<Frame> {
        let mut out = Vec::with_capacity(q.len());
        let mut t = Frame::IDENTITY;
        for (i, &qi) in q.iter().enumerate() {
            t = t.mul(&self.link(i, self.rows[i].theta_of(qi)));
            out.push(t);
        }
        out
    }

    /// Geometric Jacobian in the base frame, columns ∂/∂q_i (sign applied): rows 0..3 the
    /// linear velocity of the last frame's origin (mm/rad), rows 3..6 the angular velocity.
    pub fn jacobian(&self, q: &[f64]) -> Result<Matrix6xX<f64>, KinematicsError> {
        let mut j = Matrix6xX::zeros(q.len());
        self.jacobian_into(q, &mut j)?;
        Ok(j)
    }

    /// [`Chain::jacobian`] written into `j` (resized only when its column count is not the
    /// joint count): no allocation on a per-sample path. The frames are multiplied out twice,
    /// in the same order as before, so the columns are the same to the bit.
    pub fn jacobian_into(&self, q: &[f64], j: &mut Matrix6xX<f64>) -> Result<(), KinematicsError> {
        self.check_input(q)?;
        if j.ncols() != q.len() {
            *j = Matrix6xX::zeros(q.len());
        }
        let tip = self.frame_q_unchecked(q).p;
        let tip = Vector3::new(tip[0], tip[1], tip[2]);
        let mut f = Frame::IDENTITY;
        for (i, &qi) in q.iter().enumerate() {
            f = f.mul(&self.link(i, self.rows[i].theta_of(qi)));
            // Joint i turns about z_i of frame i; the axis passes through frame i's origin.
            let z = Vector3::new(f.r[0][2], f.r[1][2], f.r[2][2]) * self.rows[i].sign;
            let o = Vector3::new(f.p[0], f.p[1], f.p[2]);
            let v = z.cross(&(tip - o));
            for k in 0..3 {
                j[(k, i)] = v[k];
                j[(k + 3, i)] = z[k];
            }
        }
        Ok(())
    }

    /// `Ok` when every joint with limits is within them; else the first offender, named.
    pub fn check_limits(&self, q: &[f64]) -> Result<(), KinematicsError> {
        self.check_input(q)?;
        for (i, (row, &v)) in self.rows.iter().zip(q).enumerate() {
            if let Some(l) = row.limits
                && !l.contains(v)
            {
                return Err(KinematicsError::LimitViolation {
                    joint: i + 1,
                    value_rad: v,
                    min_rad: l.min_rad,
                    max_rad: l.max_rad,
                });
            }
        }
        Ok(())
    }

    /// Smallest distance of any joint to one of its limits, rad: negative when a joint is
    /// outside, `f64::INFINITY` when no joint has limits, NaN-free (a non-finite or
    /// wrongly sized `q` gives `f64::NEG_INFINITY`).
    pub fn limit_margin_rad(&self, q: &[f64]) -> f64 {
        if self.check_input(q).is_err() {
            return f64::NEG_INFINITY;
        }
        self.rows
            .iter()
            .zip(q)
            .filter_map(|(row, &v)| row.limits.map(|l| l.margin(v)))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Inverse condition number σmin/σmax ∈ [0, 1] of a Jacobian after dividing its linear rows
/// by `length_scale_mm` (so mm/rad and rad/rad are comparable). 1 = isotropic, 0 = singular.
/// With fewer than six columns the ratio is over the column count's singular values. Returns
/// 0 for a non-finite matrix or a non-positive / non-finite length scale.
pub fn conditioning(j: &Matrix6xX<f64>, length_scale_mm: f64) -> f64 {
    if !(length_scale_mm.is_finite() && length_scale_mm > 0.0) || j.ncols() == 0 {
        return 0.0;
    }
    if j.iter().any(|v| !v.is_finite()) {
        return 0.0;
    }
    let mut s = j.clone();
    for mut row in s.rows_mut(0, 3).row_iter_mut() {
        row /= length_scale_mm;
    }
    let sv = s.singular_values();
    let max = sv.iter().cloned().fold(0.0, f64::max);
    let min = sv.iter().cloned().fold(f64::INFINITY, f64::min);
    if max <= 0.0 || !max.is_finite() {
        0.0
    } else {
        (min / max).clamp(0.0, 1.0)
    }
}
