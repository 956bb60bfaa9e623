//! What the robot can do with a pose: the closed-form inverse, joint-limit margin, distance
//! from singularity, the workspace box. Allocation-free: it runs once or twice per sample.

use dynreg_kinematics::Pose;
use dynreg_kinematics::ik::RobotIk;
use dynreg_messages::Reasons;
use nalgebra::{Matrix6, Vector3};

/// FIG bits that name the arm branch (RIGHTY/LEFTY, ABOVE/BELOW, FLIP/NONFLIP).
pub(crate) const BRANCH_BITS: i32 = 7;

/// Thresholds of the robot checks, in internal units.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RobotLimits {
    pub margin_rad: f64,
    pub min_conditioning: f64,
    pub length_mm: f64,
    pub workspace_min_mm: [f64; 3],
    pub workspace_max_mm: [f64; 3],
}

/// The outcome of checking one pose.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PoseCheck {
    /// Robot joints (controller convention) of the solution found; the seed when none.
    pub q: [f64; 6],
    /// Its FIG (−1 when unreachable).
    pub fig: i32,
    /// Smallest joint-limit margin at `q`, rad (−inf when unreachable).
    pub margin_rad: f64,
    /// UNREACHABLE, NEAR_JOINT_LIMIT, NEAR_SINGULARITY, OUTSIDE_WORKSPACE as found.
    pub reasons: Reasons,
}

impl PoseCheck {
    /// True when nothing stands in the way of commanding the pose.
    pub fn is_ok(&self) -> bool {
        self.reasons.is_empty()
    }
}

/// The robot model and its limits.
#[derive(Debug, Clone)]
pub(crate) struct Robot {
    ik: RobotIk,
    links: Option<Links>,
    limits: RobotLimits,
}

impl Robot {
    pub fn new(ik: RobotIk, limits: RobotLimits) -> Robot {
        let links = Links::new(ik.chain().rows());
        Robot { ik, links, limits }
    }

    /// True when the flange position lies inside the workspace box.
    pub fn inside_workspace(&self, pose: &Pose) -> bool {
        let t = &pose.translation.vector;
        (0..3).all(|i| {
            t[i] >= self.limits.workspace_min_mm[i] && t[i] <= self.limits.workspace_max_mm[i]
        })
    }

    /// The joints of `pose` in the full figure `fig` nearest `near` (within limits or not),
    /// `None` when it has none: the IK seed for an arm whose figure is known but not its
    /// joints.
    pub fn joints_in_fig(&self, pose: &Pose, fig: i32, near: &[f64; 6]) -> Option<[f64; 6]> {
        self.ik.solve_fig(pose, fig, near).ok().map(|s| s.q)
    }

    /// Every check of `pose`: inside the box, solvable within joint limits nearest `seed`
    /// in the arm branch `branch` (FIG bits 0..2: shoulder, elbow, wrist; `None`: any),
    /// clear of the limit margin and of singularities. Only the branch is held, not the
    /// J1/J4/J6 "double" bits, so a wrist turning through ±180° stays continuous.
    pub fn check(&self, pose: &Pose, seed: &[f64; 6], branch: Option<i32>) -> PoseCheck {
        let mut out = PoseCheck {
            q: *seed,
            fig: -1,
            margin_rad: f64::NEG_INFINITY,
            reasons: Reasons::empty(),
        };
        if !self.inside_workspace(pose) {
            out.reasons.insert(Reasons::OUTSIDE_WORKSPACE);
        }
        // The solution nearest the seed, and with a branch held, only if that nearest one
        // lies in it (`solve_nearest_in_branch` decides exactly that, without solving the
        // branches that cannot be nearest).
        let found = match branch {
            Some(b) => self.ik.solve_nearest_in_branch(pose, seed, b & BRANCH_BITS),
            None => self.ik.solve_nearest(pose, seed).ok(),
        };
        let Some(solution) = found.filter(|s| s.within_limits) else {
            out.reasons.insert(Reasons::UNREACHABLE);
            return out;
        };
        out.q = solution.q;
        out.fig = solution.fig;
        out.margin_rad = self.ik.chain().limit_margin_rad(&solution.q);
        // Written so that a NaN margin (never expected) also holds.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(out.margin_rad >= self.limits.margin_rad) {
            out.reasons.insert(Reasons::NEAR_JOINT_LIMIT);
        }
        let conditioned = match &self.links {
            Some(links) => conditioning_at_least(
                links,
                &solution.q,
                self.limits.length_mm,
                self.limits.min_conditioning,
            ),
            None => false,
        };
        if !conditioned {
            out.reasons.insert(Reasons::NEAR_SINGULARITY);
        }
        out
    }
}

/// A six-row modified-DH chain prepared for the Jacobian: each link is the constant
/// `RotX(α)·TransX(a)·RotY(β)` followed by `RotZ(θ)·TransZ(d)`, so a Jacobian costs one
/// sin/cos pair per joint.
#[derive(Debug, Clone)]
pub(crate) struct Links {
    fixed: [Pose; 6],
    d_mm: [f64; 6],
    sign: [f64; 6],
    offset_rad: [f64; 6],
}

impl Links {
    /// `None` unless the chain has six rows.
    pub fn new(rows: &[dynreg_kinematics::DhRow]) -> Option<Links> {
        if rows.len() != 6 {
            return None;
        }
        let mut l = Links {
            fixed: [Pose::identity(); 6],
            d_mm: [0.0; 6],
            sign: [1.0; 6],
            offset_rad: [0.0; 6],
        };
        for (i, row) in rows.iter().enumerate() {
            let mut f = Pose::rotation(Vector3::x() * row.alpha_rad)
                * Pose::translation(row.a_mm, 0.0, 0.0);
            if let Some(beta) = row.beta_rad {
                f *= Pose::rotation(Vector3::y() * beta);
            }
            l.fixed[i] = f;
            l.d_mm[i] = row.d_mm;
            l.sign[i] = row.sign;
            l.offset_rad[i] = row.theta_offset_rad;
        }
        Some(l)
    }

    /// The geometric Jacobian at `q`, base frame, rows 0..3 linear (mm/rad) and 3..6 angular:
    /// the same matrix as `Chain::jacobian` (a test holds them equal), on the stack.
    pub fn jacobian(&self, q: &[f64; 6]) -> Matrix6<f64> {
        let mut frames = [Pose::identity(); 6];
        let mut t = Pose::identity();
        for i in 0..6 {
            let theta = self.sign[i] * q[i] + self.offset_rad[i];
            let (s, c) = (0.5 * theta).sin_cos();
            let turn =
                nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c, 0.0, 0.0, s));
            t = t
                * self.fixed[i]
                * Pose::from_parts(nalgebra::Translation3::new(0.0, 0.0, self.d_mm[i]), turn);
            frames[i] = t;
        }
        let tip = t.translation.vector;
        let mut j = Matrix6::zeros();
        for (i, f) in frames.iter().enumerate() {
            let z = f.rotation * Vector3::z() * self.sign[i];
            let v = z.cross(&(tip - f.translation.vector));
            for k in 0..3 {
                j[(k, i)] = v[k];
                j[(k + 3, i)] = z[k];
            }
        }
        j
    }
}

/// The geometric Jacobian of a six-row chain at `q` (zeros for another row count).
#[cfg(test)]
pub(crate) fn jacobian6(rows: &[dynreg_kinematics::DhRow], q: &[f64; 6]) -> Matrix6<f64> {
    Links::new(rows).map_or_else(Matrix6::zeros, |l| l.jacobian(q))
}

/// JᵀJ of the Jacobian with its linear rows divided by `length_mm` (its eigenvalues are the
/// squared singular values); `None` for anything non-finite.
fn scaled_jtj(links: &Links, q: &[f64; 6], length_mm: f64) -> Option<Matrix6<f64>> {
    let mut j = links.jacobian(q);
    for r in 0..3 {
        for c in 0..6 {
            j[(r, c)] /= length_mm;
        }
    }
    if j.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(gram(&j))
}

/// JᵀJ from its upper triangle (21 of 36 dot products), mirrored: each entry summed over
/// k = 0..6 in order from 0.0, as `j.transpose() * j` sums it, so the matrix is the same bit
/// for bit (a test holds them equal).
fn gram(j: &Matrix6<f64>) -> Matrix6<f64> {
    let mut g = Matrix6::zeros();
    for c in 0..6 {
        for r in 0..=c {
            let mut s = 0.0;
            for k in 0..6 {
                s += j[(k, r)] * j[(k, c)];
            }
            g[(r, c)] = s;
            g[(c, r)] = s;
        }
    }
    g
}

/// σmin/σmax from JᵀJ's eigenvalues, in [0, 1].
fn ratio_of(jtj: &Matrix6<f64>) -> f64 {
    let eig = jtj.symmetric_eigenvalues();
    let max = eig.max();
    let min = eig.min().max(0.0);
    if !(max > 0.0 && max.is_finite()) {
        return 0.0;
    }
    (min / max).sqrt().clamp(0.0, 1.0)
}

/// σmin/σmax of the Jacobian with its linear rows divided by `length_mm`, in [0, 1]; 0 for
/// anything non-finite. The exact value (a symmetric eigen-decomposition).
#[cfg(test)]
pub(crate) fn conditioning6(
    rows: &[dynreg_kinematics::DhRow],
    q: &[f64; 6],
    length_mm: f64,
) -> f64 {
    Links::new(rows)
        .and_then(|l| scaled_jtj(&l, q, length_mm))
        .map_or(0.0, |m| ratio_of(&m))
}

/// Whether σmin/σmax ≥ `min`, decided exactly as the eigenvalues would but usually much
/// faster: with U ≥ λmax(JᵀJ) (the smaller of its trace and its largest absolute row sum),
/// a successful Cholesky factorisation of JᵀJ − min²·U·I proves λmin > min²·λmax. Only
/// when that is inconclusive (within a factor ≤ √6 of the threshold, or beyond it) are the
/// eigenvalues computed.
pub(crate) fn conditioning_at_least(links: &Links, q: &[f64; 6], length_mm: f64, min: f64) -> bool {
    let Some(jtj) = scaled_jtj(links, q, length_mm) else {
        return false;
    };
    let trace = jtj.trace();
    let row_sum = (0..6)
        .map(|r| (0..6).map(|c| jtj[(r, c)].abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let upper = trace.min(row_sum);
    if !(upper > 0.0 && upper.is_finite()) {
        return false;
    }
    let shifted = jtj - Matrix6::identity() * (min * min * upper);
    if nalgebra::Cholesky::new(shifted).is_some() {
        return true;
    }
    ratio_of(&jtj) >= min
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::{Chain, DhRow, JointLimits, conditioning};

    fn denso_chain() -> Chain {
        let table = [
            (0.0, 0.0, 475.0),
            (90.0, 180.0, 0.0),
            (0.0, 520.0, 0.0),
            (-90.0, -100.0, 590.0),
            (90.0, 0.0, 0.0),
            (-90.0, 0.0, 90.0),
        ];
        let offsets = [0.0, 90.0, -90.0, 0.0, 0.0, 0.0];
        let signs = [1.0, -1.0, -1.0, 1.0, -1.0, 1.0];
        let rows = (0..6)
            .map(|i| DhRow {
                theta_offset_rad: f64::to_radians(offsets[i]),
                sign: signs[i],
                limits: Some(JointLimits::from_deg(-170.0, 170.0)),
                ..DhRow::from_deg_mm(table[i].0, table[i].1, table[i].2)
            })
            .collect();
        Chain::new(rows).expect("valid table")
    }

    #[test]
    fn a_held_branch_reaching_the_pose_is_refused_when_another_is_nearer() {
        // The wrist just through its singularity: the last safe joints have J5 = +0.5°
        // (FLIP), the target J5 = −0.5°. The held branch reaches the target within limits
        // with J4 and J6 half a turn away; the nearest solution is the NONFLIP one.
        let chain = denso_chain();
        let robot = Robot::new(
            RobotIk::new(chain.clone()).expect("supported"),
            RobotLimits {
                margin_rad: 0.0,
                min_conditioning: 0.0,
                length_mm: 500.0,
                workspace_min_mm: [-2000.0; 3],
                workspace_max_mm: [2000.0; 3],
            },
        );
        let seed = [20.0, 30.0, 60.0, 40.0, 0.5, -30.0].map(f64::to_radians);
        let held = robot.ik.fig_of(&seed);
        let mut q = seed;
        q[4] = -q[4];
        let pose = chain.fk(&q).expect("finite");
        assert!(robot.ik.solve_fig(&pose, held & BRANCH_BITS, &seed).is_ok());
        let check = robot.check(&pose, &seed, Some(held));
        assert!(check.reasons.contains(Reasons::UNREACHABLE), "{check:?}");
        // Unheld, the nearest solution is taken; held in its own branch, too.
        let free = robot.check(&pose, &seed, None);
        assert!(!free.reasons.contains(Reasons::UNREACHABLE), "{free:?}");
        let own = robot.check(&pose, &seed, Some(free.fig));
        assert_eq!(own.q, free.q);
        // Near the seed's own pose, the held branch is the nearest.
        let near = chain.fk(&seed).expect("finite");
        let same = robot.check(&near, &seed, Some(held));
        assert!(!same.reasons.contains(Reasons::UNREACHABLE), "{same:?}");
    }

    #[test]
    fn stack_jacobian_and_conditioning_match_the_kinematics_crate() {
        let chain = denso_chain();
        let qs = [
            [0.0, 10.0, 100.0, 0.0, 60.0, 0.0],
            [30.0, -20.0, 45.0, 90.0, -30.0, 120.0],
            [-100.0, 60.0, 10.0, -150.0, 5.0, -300.0],
            [0.0, 0.0, 90.0, 0.0, 0.0, 0.0],
        ];
        for qd in qs {
            let q = qd.map(f64::to_radians);
            let reference = chain.jacobian(&q).expect("finite q");
            let ours = jacobian6(chain.rows(), &q);
            for r in 0..6 {
                for c in 0..6 {
                    assert!(
                        (reference[(r, c)] - ours[(r, c)]).abs() < 1e-9,
                        "q {qd:?} J[{r},{c}]: {} vs {}",
                        reference[(r, c)],
                        ours[(r, c)]
                    );
                }
            }
            let a = conditioning(&reference, 500.0);
            let b = conditioning6(chain.rows(), &q, 500.0);
            assert!((a - b).abs() < 1e-6, "q {qd:?}: conditioning {a} vs {b}");
        }
    }

    #[test]
    fn the_mirrored_gram_matrix_is_the_product_bit_for_bit() {
        let chain = denso_chain();
        let links = Links::new(chain.rows()).expect("six rows");
        // A deterministic spread of joints (a multiplicative hash), singular ones included.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (x >> 11) as f64 / (1u64 << 53) as f64 * 6.0 - 3.0
        };
        for n in 0..20_000 {
            let mut q: [f64; 6] = std::array::from_fn(|_| next());
            if n % 7 == 0 {
                q[4] = 0.0; // the wrist singularity
            }
            let mut j = links.jacobian(&q);
            for r in 0..3 {
                for c in 0..6 {
                    j[(r, c)] /= 500.0;
                }
            }
            let product = j.transpose() * j;
            let mirrored = gram(&j);
            for (a, b) in product.iter().zip(mirrored.iter()) {
                assert_eq!(a.to_bits(), b.to_bits(), "q {q:?}: {a:e} vs {b:e}");
            }
        }
    }

    #[test]
    fn the_fast_conditioning_test_decides_as_the_exact_value_does() {
        let chain = denso_chain();
        let mut checked = (0, 0, 0);
        // A grid through the joint space, dense near the wrist (J5 = 0) and elbow
        // singularities, against thresholds around the values found.
        for j2 in (-60..=120).step_by(30) {
            for j3 in (-80..=160).step_by(20) {
                for j5 in [
                    -90.0, -20.0, -5.0, -1.0, 0.0, 0.5, 2.0, 4.5, 10.0, 45.0, 100.0,
                ] {
                    let q =
                        [0.3, f64::from(j2), f64::from(j3), 40.0, j5, -70.0].map(f64::to_radians);
                    let exact = conditioning6(chain.rows(), &q, 500.0);
                    for min in [
                        0.0,
                        0.001,
                        0.02,
                        0.05,
                        exact * 0.999,
                        exact * 1.001,
                        0.2,
                        0.5,
                    ] {
                        // Below 1e-6 both are rounding noise (at an exact singularity).
                        if min > 0.0 && min < 1e-6 {
                            continue;
                        }
                        let links = Links::new(chain.rows()).expect("six rows");
                        let fast = conditioning_at_least(&links, &q, 500.0, min);
                        assert_eq!(fast, exact >= min, "q {q:?}: exact {exact}, min {min}");
                        checked.0 += 1;
                        checked.1 += usize::from(fast);
                        checked.2 += usize::from(!fast);
                    }
                }
            }
        }
        assert!(checked.1 > 100 && checked.2 > 100, "{checked:?}");
    }
}
