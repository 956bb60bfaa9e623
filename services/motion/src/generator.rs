//! Turning the jaw's motion into digitizer joint angles and encoder counts.

use std::f64::consts::TAU;

use dynreg_kinematics::{Chain, DlsOptions, DlsWork, KinematicsError, Pose, solve_dls_in};
use nalgebra::{Cholesky, DMatrix, DVector, Matrix6xX, Vector3};

use crate::offset::apply_offset;
use crate::profile::Profile;
use crate::rng::Stream;

/// Most joints a reading carries (the wire's `MAX_JOINTS`).
pub const MAX_JOINTS: usize = 8;

/// Position tolerance of the joint solve, mm.
pub const TOLERANCE_MM: f64 = 1e-9;
/// Direction / orientation tolerance of the joint solve, rad.
pub const TOLERANCE_RAD: f64 = 1e-10;
/// Iterations per sample before a pose counts as not followed.
const MAX_ITERATIONS: usize = 60;
/// Position errors are divided by this before mixing them with angles, mm (the arm's size).
const LENGTH_SCALE_MM: f64 = 100.0;
/// Largest joint step per iteration, rad (keeps a far target from jumping branches).
const MAX_STEP_RAD: f64 = 0.2;

/// One generated sample of the digitizer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointReading {
    /// The solved joint angles (device convention, rad), unquantised, `n` used; joints
    /// without an encoder hold their home value.
    pub q_rad: [f64; MAX_JOINTS],
    /// The encoder counts `round(q·counts_per_rev/2π + noise)`, unwrapped (a full turn adds
    /// `counts_per_rev`); 0 for joints without an encoder.
    pub counts: [i64; MAX_JOINTS],
    /// Number of joints used.
    pub n: usize,
}

/// Why a generator could not be built or a sample not generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A per-joint list has the wrong length.
    #[error("{what}: expected {expected} values (one per joint), got {got}")]
    JointCount {
        /// Which list (`counts_per_rev`, `home`).
        what: &'static str,
        /// The chain's joint count.
        expected: usize,
        /// The given length.
        got: usize,
    },
    /// The chain has more joints than a reading carries.
    #[error("the chain has {n} joints, a reading carries at most {MAX_JOINTS}")]
    TooManyJoints {
        /// The chain's joint count.
        n: usize,
    },
    /// Fewer than three joints have an encoder: not even the jaw's position can be followed.
    #[error("only {encoded} joint(s) have an encoder; at least 3 are needed")]
    TooFewEncoders {
        /// Joints with `counts_per_rev > 0`.
        encoded: usize,
    },
    /// A home joint value is NaN or infinite.
    #[error("home joint {joint} is not finite ({value})")]
    NonFiniteHome {
        /// 1-based joint number.
        joint: usize,
        /// The value.
        value: f64,
    },
    /// The implant transform is not finite.
    #[error("T_M6_implant is not finite")]
    NonFiniteImplant,
    /// The noise level is negative, NaN or infinite.
    #[error("noise_counts must be a finite number >= 0, got {value}")]
    BadNoise {
        /// The value.
        value: f64,
    },
    /// The requested time is NaN or infinite.
    #[error("sample time is not finite ({t_s})")]
    NonFiniteTime {
        /// The value.
        t_s: f64,
    },
    /// The digitizer cannot reach the moved jaw (beyond its reach or through a singularity):
    /// the residual of the best joint values found. The generator keeps its previous
    /// solution as the next seed.
    #[error(
        "at t = {t_s} s the digitizer cannot follow the jaw: residual {residual_mm:.3e} mm, {residual_rad:.3e} rad"
    )]
    NotFollowed {
        /// The sample time, s.
        t_s: f64,
        /// Remaining position error of the followed point, mm.
        residual_mm: f64,
        /// Remaining direction / orientation error, rad.
        residual_rad: f64,
    },
    /// A kinematics call failed.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// What the encoded joints can follow (see the crate doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FollowTask {
    /// Six or more encoders: the full implant pose.
    FullPose,
    /// Five encoders: the implant site's position and the direction of the last frame's z
    /// axis (the stylus); the twist about the stylus axis is not followed.
    PositionAndStylusAxis,
    /// Three or four encoders: the implant site's position only.
    Position,
}

/// Generates digitizer joint readings for a jaw moved by a [`Profile`].
#[allow(non_snake_case)]
#[derive(Debug, Clone)]
pub struct JointGenerator {
    chain: Chain,
    counts_per_rev: Vec<u32>,
    active: Vec<bool>,
    task: FollowTask,
    T_M6_implant: Pose,
    T_M0_implant_home: Pose,
    home: Vec<f64>,
    profile: Profile,
    /// The previous solution (warm start).
    q: Vec<f64>,
    noise: Stream,
    /// The solvers' matrices, kept so that a sample allocates nothing.
    work: Work,
}

/// What the per-sample solves work in, sized once for the chain.
#[derive(Debug, Clone)]
struct Work {
    dls: DlsWork,
    /// The encoded joints' indices.
    cols: Vec<usize>,
    trial: Vec<f64>,
    j: Matrix6xX<f64>,
    jm: DMatrix<f64>,
    jm_t: DMatrix<f64>,
    e: DVector<f64>,
    jtj: DMatrix<f64>,
    jte: DVector<f64>,
    dq: DVector<f64>,
    /// The warm start, put back when the solve fails (the next sample starts from it).
    start: Vec<f64>,
    /// The damped normal matrix; `None` only after a Cholesky refused it (it took the
    /// storage), until the next iteration makes it anew.
    a: Option<DMatrix<f64>>,
}

impl Work {
    fn new(active: &[bool], with_axis: bool) -> Work {
        let cols: Vec<usize> = (0..active.len()).filter(|&i| active[i]).collect();
        let (rows, k) = (if with_axis { 6 } else { 3 }, cols.len());
        Work {
            dls: DlsWork::default(),
            trial: vec![0.0; active.len()],
            j: Matrix6xX::zeros(active.len()),
            jm: DMatrix::zeros(rows, k),
            jm_t: DMatrix::zeros(k, rows),
            e: DVector::zeros(rows),
            jtj: DMatrix::zeros(k, k),
            jte: DVector::zeros(k),
            dq: DVector::zeros(k),
            start: vec![0.0; active.len()],
            a: Some(DMatrix::zeros(k, k)),
            cols,
        }
    }
}

impl JointGenerator {
    /// The generator of `cell`'s digitizer: its chain, encoders, implant site and home, moved
    /// as `profile` (what the simulated acquisition and its tests run).
    pub fn for_cell(
        cell: &dynreg_config::CellConfig,
        profile: Profile,
    ) -> Result<JointGenerator, MotionError> {
        JointGenerator::new(
            cell.digitizer_chain(),
            cell.counts_per_rev(),
            cell.cell.T_M6_implant.pose(),
            &cell.digitizer_home_rad(),
            profile,
        )
    }

    /// A generator for the digitizer `chain` whose jaw (implant site at `T_M6_implant` from the
    /// tip) is registered at the joint values `home` (rad) and moves as `profile`. Joints with
    /// `counts_per_rev[i] == 0` have no encoder: they stay at their home value.
    #[allow(non_snake_case)]
    pub fn new(
        chain: Chain,
        counts_per_rev: &[u32],
        T_M6_implant: Pose,
        home: &[f64],
        profile: Profile,
    ) -> Result<JointGenerator, MotionError> {
        let n = chain.n_joints();
        if n > MAX_JOINTS {
            return Err(MotionError::TooManyJoints { n });
        }
        if counts_per_rev.len() != n {
            return Err(MotionError::JointCount {
                what: "counts_per_rev",
                expected: n,
                got: counts_per_rev.len(),
            });
        }
        if home.len() != n {
            return Err(MotionError::JointCount {
                what: "home",
                expected: n,
                got: home.len(),
            });
        }
        if let Some((i, &value)) = home.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(MotionError::NonFiniteHome {
                joint: i + 1,
                value,
            });
        }
        let rows = dynreg_kinematics::pose::to_rows(&T_M6_implant);
        if rows.iter().any(|v| !v.is_finite()) {
            return Err(MotionError::NonFiniteImplant);
        }
        if !(profile.noise_counts.is_finite() && profile.noise_counts >= 0.0) {
            return Err(MotionError::BadNoise {
                value: profile.noise_counts,
            });
        }
        let active: Vec<bool> = counts_per_rev.iter().map(|&c| c > 0).collect();
        let encoded = active.iter().filter(|&&a| a).count();
        let task = match encoded {
            0..=2 => return Err(MotionError::TooFewEncoders { encoded }),
            3 | 4 => FollowTask::Position,
            5 => FollowTask::PositionAndStylusAxis,
            _ => FollowTask::FullPose,
        };
        let T_M0_implant_home = chain.fk(home)? * T_M6_implant;
        let work = Work::new(&active, task == FollowTask::PositionAndStylusAxis);
        Ok(JointGenerator {
            noise: Stream::new(profile.seed),
            chain,
            counts_per_rev: counts_per_rev.to_vec(),
            active,
            task,
            T_M6_implant,
            T_M0_implant_home,
            home: home.to_vec(),
            profile,
            q: home.to_vec(),
            work,
        })
    }

    /// What the encoded joints follow.
    pub fn task(&self) -> FollowTask {
        self.task
    }

    /// The profile driving the jaw.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The jaw's registered implant pose in M0 (at the home joints).
    #[allow(non_snake_case)]
    pub fn T_M0_implant_home(&self) -> Pose {
        self.T_M0_implant_home
    }

    /// The implant pose in M0 the profile asks for at `t_s`.
    #[allow(non_snake_case)]
    pub fn T_M0_implant_at(&self, t_s: f64) -> Pose {
        apply_offset(&self.profile.jaw_offset(t_s), &self.T_M0_implant_home)
    }

    /// Forgets the warm start: the next solve starts from the home joints again.
    pub fn reset(&mut self) {
        self.q.clone_from(&self.home);
    }

    /// Joint angles (rad) as a reader of the counts sees them: `counts·2π/counts_per_rev` for
    /// encoded joints, the home value for the others.
    pub fn angles_from_counts(&self, counts: &[i64; MAX_JOINTS]) -> [f64; MAX_JOINTS] {
        let mut q = [0.0; MAX_JOINTS];
        for i in 0..self.home.len() {
            let cpr = self.counts_per_rev[i];
            q[i] = if cpr > 0 {
                counts[i] as f64 * TAU / f64::from(cpr)
            } else {
                self.home[i]
            };
        }
        q
    }

    /// The digitizer's joints at `t_s`: the moved implant pose is solved for (warm-started from
    /// the previous sample), then each encoded angle is quantised to its count, with Gaussian
    /// noise of `profile.noise_counts` counts when set.
    pub fn joints_at(&mut self, t_s: f64) -> Result<JointReading, MotionError> {
        if !t_s.is_finite() {
            return Err(MotionError::NonFiniteTime { t_s });
        }
        let target_implant = self.T_M0_implant_at(t_s);
        match self.task {
            FollowTask::FullPose => {
                let target = target_implant * self.T_M6_implant.inverse();
                let opts = DlsOptions {
                    tolerance_mm: TOLERANCE_MM,
                    tolerance_rad: TOLERANCE_RAD,
                    max_iterations: MAX_ITERATIONS,
                    damping: 1e-3,
                    length_scale_mm: LENGTH_SCALE_MM,
                    max_step_rad: MAX_STEP_RAD,
                };
                let dls = &mut self.work.dls;
                match solve_dls_in(&self.chain, &target, &self.q, &self.active, &opts, dls) {
                    Ok(()) => self.q.copy_from_slice(dls.q()),
                    Err(KinematicsError::NotConverged {
                        residual_mm,
                        residual_rad,
                        ..
                    }) => {
                        return Err(MotionError::NotFollowed {
                            t_s,
                            residual_mm,
                            residual_rad,
                        });
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            FollowTask::PositionAndStylusAxis | FollowTask::Position => {
                self.solve_reduced(&target_implant, t_s)?
            }
        }
        let mut reading = JointReading {
            q_rad: [0.0; MAX_JOINTS],
            counts: [0; MAX_JOINTS],
            n: self.q.len(),
        };
        for (i, &qi) in self.q.iter().enumerate() {
            reading.q_rad[i] = qi;
            let cpr = self.counts_per_rev[i];
            if cpr > 0 {
                let noise = if self.profile.noise_counts > 0.0 {
                    self.profile.noise_counts * self.noise.gaussian()
                } else {
                    0.0
                };
                reading.counts[i] = (qi * f64::from(cpr) / TAU + noise).round() as i64;
            }
        }
        Ok(reading)
    }

    /// Levenberg-Marquardt on what fewer than six encoders can follow: the implant site's
    /// position (3 rows) and, with five, the direction of the last z axis (3 rows of rank 2).
    /// Warm-started from, and on success written into, `self.q`; works in `self.work`, so
    /// it allocates nothing but on failure.
    fn solve_reduced(&mut self, target: &Pose, t_s: f64) -> Result<(), MotionError> {
        let with_axis = self.task == FollowTask::PositionAndStylusAxis;
        let p_target = target.translation.vector;
        // The stylus axis at the target: the last frame's z carried by the jaw.
        let a_target = (target * self.T_M6_implant.inverse()).rotation * Vector3::z();
        let c = self.T_M6_implant.translation.vector;
        let scale = 1.0 / LENGTH_SCALE_MM;
        let chain = &self.chain;
        let residual = |q: &[f64]| -> Result<(Vector3<f64>, Vector3<f64>), KinematicsError> {
            let m6 = chain.fk(q)?;
            let p = m6 * nalgebra::Point3::from(c);
            let a = m6.rotation * Vector3::z();
            Ok((p_target - p.coords, a_target - a))
        };
        let cost = |ep: &Vector3<f64>, ea: &Vector3<f64>| {
            (ep * scale).norm_squared() + if with_axis { ea.norm_squared() } else { 0.0 }
        };
        let q = &mut self.q;
        let Work {
            cols,
            trial,
            j,
            jm,
            jm_t,
            e,
            jtj,
            jte,
            dq,
            start,
            a,
            ..
        } = &mut self.work;
        start.copy_from_slice(q);
        let k_cols = cols.len();
        let (mut ep, mut ea) = residual(q)?;
        let mut current = cost(&ep, &ea);
        let mut lambda = 1e-6;
        let converged = |ep: &Vector3<f64>, ea: &Vector3<f64>| {
            ep.norm() < TOLERANCE_MM && (!with_axis || ea.norm() < TOLERANCE_RAD)
        };
        for _ in 0..MAX_ITERATIONS {
            if converged(&ep, &ea) {
                return Ok(());
            }
            chain.jacobian_into(q, j)?;
            let m6 = chain.fk(q)?;
            let r = m6.rotation * c; // tip → implant site, in M0
            let axis = m6.rotation * Vector3::z();
            for (k, &i) in cols.iter().enumerate() {
                let v = Vector3::new(j[(0, i)], j[(1, i)], j[(2, i)]);
                let w = Vector3::new(j[(3, i)], j[(4, i)], j[(5, i)]);
                let vp = (v + w.cross(&r)) * scale;
                for row in 0..3 {
                    jm[(row, k)] = vp[row];
                }
                if with_axis {
                    let da = w.cross(&axis);
                    for row in 0..3 {
                        jm[(3 + row, k)] = da[row];
                    }
                }
            }
            for row in 0..3 {
                e[row] = ep[row] * scale;
                if with_axis {
                    e[3 + row] = ea[row];
                }
            }
            jm.transpose_to(jm_t);
            jm_t.mul_to(jm, jtj);
            jm_t.mul_to(e, jte);
            let mut accepted = false;
            for _ in 0..30 {
                let mut a_mat = a.take().unwrap_or_else(|| DMatrix::zeros(k_cols, k_cols));
                a_mat.copy_from(jtj);
                for d in 0..k_cols {
                    a_mat[(d, d)] += lambda * lambda;
                }
                let Some(chol) = Cholesky::new(a_mat) else {
                    lambda *= 10.0;
                    continue;
                };
                dq.copy_from(jte);
                chol.solve_mut(dq);
                *a = Some(chol.unpack());
                let big = dq.amax();
                if big > MAX_STEP_RAD {
                    *dq *= MAX_STEP_RAD / big;
                }
                trial.copy_from_slice(q);
                for (k, &i) in cols.iter().enumerate() {
                    trial[i] += dq[k];
                }
                let (tp, ta) = residual(trial)?;
                let tc = cost(&tp, &ta);
                if tc < current {
                    q.copy_from_slice(trial);
                    ep = tp;
                    ea = ta;
                    current = tc;
                    lambda = (lambda / 10.0).max(1e-12);
                    accepted = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                break;
            }
        }
        if converged(&ep, &ea) {
            return Ok(());
        }
        q.copy_from_slice(start);
        Err(MotionError::NotFollowed {
            t_s,
            residual_mm: ep.norm(),
            residual_rad: if with_axis { ea.norm() } else { 0.0 },
        })
    }
}
