//! Decoding a b-CAP call's arguments, and P / T values to and from numbers.

use dynreg_bcap::{Hresult, Variant};
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::DensoP;
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::arm::JOINTS;

pub(super) fn arg(args: &[Variant], i: usize) -> Result<&Variant, Hresult> {
    args.get(i).ok_or(Hresult::E_INVALIDARG)
}

pub(super) fn arg_str(args: &[Variant], i: usize) -> Result<&str, Hresult> {
    arg(args, i)?.as_str().ok_or(Hresult::E_INVALIDARG)
}

pub(super) fn arg_handle(args: &[Variant], i: usize) -> Result<u32, Hresult> {
    arg(args, i)?.as_handle().ok_or(Hresult::E_INVALIDARG)
}

pub(super) fn want_args(args: &[Variant], min: usize, max: usize) -> Result<(), Hresult> {
    if args.len() < min || args.len() > max {
        Err(Hresult::E_INVALIDARG)
    } else {
        Ok(())
    }
}

/// `n` finite numbers from an R4 / R8 / I4 / VARIANT array, zero-padded when shorter; more
/// than `n` is refused.
pub(super) fn numbers(v: &Variant, n: usize) -> Result<Vec<f64>, Hresult> {
    let mut vals = v.as_f64_vec().ok_or(Hresult::E_INVALIDARG)?;
    if vals.len() > n || vals.is_empty() || vals.iter().any(|x| !x.is_finite()) {
        return Err(Hresult::E_INVALIDARG);
    }
    vals.resize(n, 0.0);
    Ok(vals)
}

pub(super) fn to_deg(q: &[f64; JOINTS]) -> [f64; JOINTS] {
    q.map(f64::to_degrees)
}

/// A P value (7 numbers) as a DensoP. A missing FIG (6 numbers given) means automatic (−1).
pub(super) fn p_from(vals: &[f64], given: usize) -> DensoP {
    DensoP {
        x_mm: vals[0],
        y_mm: vals[1],
        z_mm: vals[2],
        rx_deg: vals[3],
        ry_deg: vals[4],
        rz_deg: vals[5],
        fig: if given >= 7 {
            vals[6].round() as i32
        } else {
            -1
        },
    }
}

/// A T value (X, Y, Z, Ox, Oy, Oz, Ax, Ay, Az, FIG): position, orientation (y) and approach (z)
/// vectors.
pub(super) fn pose_from_t(vals: &[f64]) -> Result<(Pose, i32), Hresult> {
    let o = Vector3::new(vals[3], vals[4], vals[5]);
    let a = Vector3::new(vals[6], vals[7], vals[8]);
    let (Some(a), Some(o)) = (a.try_normalize(1e-9), o.try_normalize(1e-9)) else {
        return Err(Hresult::E_INVALIDARG);
    };
    let n = o
        .cross(&a)
        .try_normalize(1e-9)
        .ok_or(Hresult::E_INVALIDARG)?;
    let o = a.cross(&n);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[n, o, a]));
    let pose = Pose::from_parts(
        Translation3::new(vals[0], vals[1], vals[2]),
        UnitQuaternion::from_rotation_matrix(&r),
    );
    Ok((pose, vals[9].round() as i32))
}

pub(super) fn t_values(pose: &Pose, fig: i32) -> Vec<f64> {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = pose.translation.vector;
    vec![
        t[0],
        t[1],
        t[2],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
        m[(0, 2)],
        m[(1, 2)],
        m[(2, 2)],
        f64::from(fig),
    ]
}
