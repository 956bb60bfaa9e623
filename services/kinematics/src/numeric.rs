//! Numeric inverse kinematics: damped least squares (Levenberg-Marquardt) with a joint mask,
//! for chains without a closed form (the digitizer, whose sixth encoder may be missing).

use crate::Pose;
use crate::chain::Chain;
use crate::error::KinematicsError;
use nalgebra::{DVector, Matrix6, Matrix6xX, MatrixXx6, Vector3, Vector6};

/// Options of [`solve_dls`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DlsOptions {
    /// Converged when the position error is below this, mm.
    pub tolerance_mm: f64,
    /// ... and the orientation error below this, rad.
    pub tolerance_rad: f64,
    /// Give up after this many iterations.
    pub max_iterations: usize,
    /// Initial damping λ (in the scaled units below); adapted each step.
    pub damping: f64,
    /// Position errors are divided by this before mixing them with angles, mm (about the
    /// chain's size, so 1 rad and `length_scale_mm` mm weigh alike).
    pub length_scale_mm: f64,
    /// Largest joint step per iteration, rad (keeps a far seed from jumping branches).
    pub max_step_rad: f64,
}

impl Default for DlsOptions {
    fn default() -> DlsOptions {
        DlsOptions {
            tolerance_mm: 1e-9,
            tolerance_rad: 1e-9,
            max_iterations: 100,
            damping: 1e-3,
            length_scale_mm: 100.0,
            max_step_rad: 0.2,
        }
    }
}

/// Pose error `target ⊖ current` in the base frame: (position mm, rotation vector rad).
fn pose_error(chain: &Chain, q: &[f64], target: &Pose) -> (Vector3<f64>, Vector3<f64>) {
    let f = chain.frame_q_unchecked(q).to_pose();
    let dp = target.translation.vector - f.translation.vector;
    let dr = (target.rotation * f.rotation.inverse()).scaled_axis();
    (dp, dr)
}

/// Joint values moving the chain's last frame onto `target`, changing only joints with
/// `active[i]` (the others keep their `seed` value). Joint limits are not enforced.
///
/// Levenberg-Marquardt on the geometric Jacobian: each step solves
/// `(JᵀJ + λ²I)·δq = Jᵀe` over the active columns, with position rows scaled by
/// `1/length_scale_mm`; λ shrinks after a step that lowers the error and grows (the step is
/// retried) after one that does not. Converges quadratically on reachable poses; when the
/// tolerance is not met within `max_iterations` the error carries the residual and the best
/// joint vector found.
pub fn solve_dls(
    chain: &Chain,
    target: &Pose,
    seed: &[f64],
    active: &[bool],
    opts: &DlsOptions,
) -> Result<Vec<f64>, KinematicsError> {
    let mut work = DlsWork::default();
    solve_dls_in(chain, target, seed, active, opts, &mut work)?;
    Ok(work.q)
}

/// The matrices and vectors [`solve_dls_in`] works in, kept between calls so that a
/// per-sample solve allocates nothing (sized on first use and when the joint count changes).
#[derive(Debug, Clone, Default)]
pub struct DlsWork {
    q: Vec<f64>,
    trial: Vec<f64>,
    j: Matrix6xX<f64>,
    js_t: MatrixXx6<f64>,
    dq: DVector<f64>,
}

impl DlsWork {
    /// The last solution (the joints of a successful [`solve_dls_in`]).
    pub fn q(&self) -> &[f64] {
        &self.q
    }
}

/// [`solve_dls`] in `work`, the same arithmetic in the same order (the same result to the
/// bit): on `Ok` the joints are `work.q()`. Allocates only when the joint count changes and
/// when it fails (the error carries the best joints).
pub fn solve_dls_in(
    chain: &Chain,
    target: &Pose,
    seed: &[f64],
    active: &[bool],
    opts: &DlsOptions,
    work: &mut DlsWork,
) -> Result<(), KinematicsError> {
    chain.check_input(seed)?;
    let n = chain.n_joints();
    if active.len() != n {
        return Err(KinematicsError::WrongMaskLength {
            expected: n,
            got: active.len(),
        });
    }
    if !active.iter().any(|&a| a) {
        return Err(KinematicsError::NoActiveJoints);
    }
    for (option, value) in [
        ("tolerance_mm", opts.tolerance_mm),
        ("tolerance_rad", opts.tolerance_rad),
        ("damping", opts.damping),
        ("length_scale_mm", opts.length_scale_mm),
        ("max_step_rad", opts.max_step_rad),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(KinematicsError::BadOption { option, value });
        }
    }
    let rows = crate::pose::to_rows(target);
    for (index, &value) in rows.iter().enumerate() {
        if !value.is_finite() {
            return Err(KinematicsError::NonFinitePose { index, value });
        }
    }
    let scale = 1.0 / opts.length_scale_mm;
    let cost =
        |dp: &Vector3<f64>, dr: &Vector3<f64>| (dp * scale).norm_squared() + dr.norm_squared();
    let DlsWork {
        q,
        trial,
        j,
        js_t,
        dq,
    } = work;
    q.clear();
    q.extend_from_slice(seed);
    trial.clear();
    trial.extend_from_slice(seed);
    if js_t.nrows() != n {
        *js_t = MatrixXx6::zeros(n);
        *dq = DVector::zeros(n);
    }
    let (mut dp, mut dr) = pose_error(chain, q, target);
    let mut c = cost(&dp, &dr);
    let mut lambda = opts.damping;
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        if dp.norm() < opts.tolerance_mm && dr.norm() < opts.tolerance_rad {
            return Ok(());
        }
        iterations += 1;
        chain.jacobian_into(q, j)?;
        // Scaled 6 x n Jacobian and error; only active columns.
        let e = Vector6::new(
            dp[0] * scale,
            dp[1] * scale,
            dp[2] * scale,
            dr[0],
            dr[1],
            dr[2],
        );
        let js = &mut *j;
        for mut row in js.rows_mut(0, 3).row_iter_mut() {
            row *= scale;
        }
        for (i, &a) in active.iter().enumerate() {
            if !a {
                js.column_mut(i).fill(0.0);
            }
        }
        // Normal equations in the 6-dimensional task space keep everything fixed-size:
        // δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, identical to (JᵀJ + λ²I)⁻¹ Jᵀ e.
        js.transpose_to(js_t);
        let mut jjt = Matrix6::<f64>::zeros();
        js.mul_to(js_t, &mut jjt);
        let mut accepted = false;
        // A rejected step raises λ from at least 1e-8 by ×4 up to 40 times (to ~1e16): far
        // enough to reach a plain, tiny gradient step, which always lowers the error unless
        // at a minimum.
        lambda = lambda.max(1e-8);
        for _ in 0..40 {
            let a = jjt + Matrix6::identity() * (lambda * lambda);
            let Some(chol) = a.cholesky() else {
                lambda *= 4.0;
                continue;
            };
            let y = chol.solve(&e);
            js_t.mul_to(&y, dq);
            let big = dq.amax();
            if big > opts.max_step_rad {
                *dq *= opts.max_step_rad / big;
            }
            for i in 0..n {
                trial[i] = q[i] + dq[i];
            }
            let (tp, tr) = pose_error(chain, trial, target);
            let tc = cost(&tp, &tr);
            // Gain ratio: actual decrease over the linear model's predicted decrease. Only a
            // step the model describes well is taken, so a large step through a strongly
            // curved region (which may lower the error a little but leave for another
            // basin) is refused in favour of a more damped one.
            let mut jdq = Vector6::<f64>::zeros();
            js.mul_to(dq, &mut jdq);
            let predicted = c - (e - jdq).norm_squared();
            let gain = if predicted > 0.0 {
                (c - tc) / predicted
            } else {
                -1.0
            };
            if tc < c && gain > 0.25 {
                q.copy_from_slice(trial);
                dp = tp;
                dr = tr;
                c = tc;
                if gain > 0.75 {
                    lambda = (lambda / 3.0).max(1e-12);
                }
                accepted = true;
                break;
            }
            lambda *= 4.0;
        }
        if !accepted {
            break; // no step lowers the error: a local minimum (or the pose is unreachable)
        }
    }
    if dp.norm() < opts.tolerance_mm && dr.norm() < opts.tolerance_rad {
        return Ok(());
    }
    Err(KinematicsError::NotConverged {
        iterations,
        residual_mm: dp.norm(),
        residual_rad: dr.norm(),
        best_q: q.clone(),
    })
}
