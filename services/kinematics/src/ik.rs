//! Closed-form inverse kinematics of a six-joint arm with a spherical wrist (the DENSO
//! VM-60B1 of the seed paper, and arms of the same structure).
//!
//! # Supported geometry (checked by [`RobotIk::new`])
//! Modified-DH rows (α_{i-1}, a_{i-1}, d_i), no BETA on any row:
//! 1. α0 = 0, a0 = 0, any d1 (shoulder height);
//! 2. α1 = ±90°, any a1 (shoulder offset), any d2;
//! 3. α2 = 0, a2 ≠ 0 (upper arm), any d3;
//! 4. α3 = ±90°, any a3 (elbow offset, −100 mm on the VM-60B1), any d4 (forearm, 590 mm);
//! 5. α4 = ±90°, a4 = 0, d5 = 0;
//! 6. α5 = ±90°, a5 = 0, any d6 (flange distance beyond the wrist centre).
//!
//! d2 + d3 is a lateral shoulder offset (zero on the VM-60B1). The wrist centre (origin of
//! frames 4, 5 and 6) lies `d6` behind the flange along its z axis.
//!
//! Everything is solved in DH angles θ and mapped back to the device's joint values with
//! `q = (θ − offset) / sign`, choosing among `q + 2πk` the value within the joint's limits
//! nearest to the reference (so J4 ±185° and J6 ±360° get their ±2π alternatives).
//!
//! # Branches and DENSO's FIG
//! Up to eight solutions: shoulder × elbow × wrist. The FIG value implemented here (our
//! decision, following the bit layout DENSO documents for vertical six-axis arms; **not yet
//! checked on a controller**):
//!
//! | bit | value | meaning |
//! |---|---|---|
//! | 0 | 1 = RIGHTY, 0 = LEFTY | RIGHTY: the wrist centre lies in front of the J1 axis, on the side the shoulder offset points to (positive along frame 1's x axis); LEFTY: behind it (the arm leans back over itself) |
//! | 1 | 0 = ABOVE, 2 = BELOW | ABOVE: for a forward reach, the elbow lies above the line from the J2 axis to the wrist centre. Judged in the arm's own plane with frame 1's x axis as "forward", so on a LEFTY figure the same bit means the same elbow bend (the mirror image) |
//! | 2 | 0 = NONFLIP, 4 = FLIP | FLIP: `sign5 · sin θ5 > 0`, i.e. J5 > 0 for DENSO's mapping (θ5 = −J5, offset 0); NONFLIP: J5 ≤ 0 |
//! | 3 | 8 | J4 DOUBLE: J4 outside (−180°, 180°] |
//! | 4 | 16 | J6 DOUBLE: J6 outside (−180°, 180°] |
//! | 5 | 32 | J1 DOUBLE: J1 outside (−180°, 180°] |
//!
//! FIG −1 ([`crate::denso::FIG_AUTO`]) means automatic: the solution nearest `q_near`.
//! At an exact singularity (wrist centre on the J1 axis, stretched or folded elbow, θ5 = 0)
//! two branches coincide and the bit is ambiguous; [`RobotIk::fig_of`] then reports
//! RIGHTY / ABOVE / NONFLIP.
//!
//! # Singularities
//! No NaN on any input: acos arguments are clamped (poses beyond reach by more than
//! [`REACH_TOLERANCE`] are refused as [`IkError::Unreachable`]); with the wrist centre on the
//! J1 axis θ1 keeps `q_near`'s value; with |sin θ5| < [`WRIST_SINGULAR_SIN`] θ4 keeps
//! `q_near`'s value and θ6 takes up the rest of the rotation.

use crate::Pose;
use crate::chain::{Chain, Frame};
use crate::denso::FIG_AUTO;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use thiserror::Error;

/// FIG bit: RIGHTY (set) / LEFTY (clear).
pub const FIG_RIGHTY: i32 = 1;
/// FIG bit: BELOW (set) / ABOVE (clear).
pub const FIG_BELOW: i32 = 2;
/// FIG bit: FLIP (set) / NONFLIP (clear).
pub const FIG_FLIP: i32 = 4;
/// FIG bit: J4 DOUBLE (outside (−180°, 180°]).
pub const FIG_J4_DOUBLE: i32 = 8;
/// FIG bit: J6 DOUBLE (outside (−180°, 180°]).
pub const FIG_J6_DOUBLE: i32 = 16;
/// FIG bit: J1 DOUBLE (outside (−180°, 180°]).
pub const FIG_J1_DOUBLE: i32 = 32;
/// Every FIG bit this module knows.
pub const FIG_ALL_BITS: i32 = 63;

/// |sin θ5| below which the wrist is treated as singular (θ4 then keeps the reference value).
/// The orientation error this introduces is at most about this angle (rad).
pub const WRIST_SINGULAR_SIN: f64 = 1e-10;
/// |sin θ5| above which θ4 and θ6 come straight from the closed form (their rounding error
/// is about 1e-16 / |sin θ5| rad); below it θ6 is recomputed from the remaining rotation.
pub const WRIST_CLOSED_FORM_SIN: f64 = 1e-4;
/// Wrist centre on the J1 axis: below this distance (mm) θ1 keeps the reference value.
pub const SHOULDER_SINGULAR_MM: f64 = 1e-9;
/// How far (as |cos| − 1 of the elbow angle) beyond full stretch or fold a pose may be and
/// still be solved as exactly stretched; about 3e-8 mm on the VM-60B1.
pub const REACH_TOLERANCE: f64 = 1e-10;

/// Angle tolerance for the structural checks of [`RobotIk::new`] (rad).
const GEOMETRY_TOLERANCE_RAD: f64 = 1e-9;

/// Why a closed-form inverse could not be built or found.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum IkError {
    /// The chain does not have six joints.
    #[error("the closed-form inverse needs a 6-joint chain, this one has {n_joints}")]
    NotSixJoints {
        /// The chain's joint count.
        n_joints: usize,
    },
    /// The chain's structure is not one this solver handles (see the module doc).
    #[error("DH row {row}: {why}")]
    UnsupportedGeometry {
        /// 1-based row number.
        row: usize,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The flange pose holds a NaN or infinite value.
    #[error("flange pose is not finite")]
    NonFinitePose,
    /// A reference joint value is NaN or infinite.
    #[error("reference joint {joint} is not finite ({value})")]
    NonFiniteReference {
        /// 1-based joint number.
        joint: usize,
        /// The offending value.
        value: f64,
    },
    /// No branch reaches the pose.
    #[error(
        "pose unreachable: {why} (wrist centre {distance_mm:.3} mm from the shoulder axis J2, reach {reach_min_mm:.3}..{reach_max_mm:.3} mm)"
    )]
    Unreachable {
        /// Why: beyond the arm's reach, closer than the folded arm, or inside the
        /// lateral-offset cylinder around J1.
        why: &'static str,
        /// Distance from the J2 axis point to the wrist centre in the arm plane (mm) for the
        /// nearest branch (or the wrist centre's distance from the J1 axis when inside the
        /// lateral-offset cylinder).
        distance_mm: f64,
        /// Smallest reachable distance (mm).
        reach_min_mm: f64,
        /// Largest reachable distance (mm).
        reach_max_mm: f64,
    },
    /// Branches reach the pose but none lies within the joint limits (or matches the FIG).
    #[error(
        "no solution within joint limits: {branches} branch(es) reach the pose; the nearest has joint {joint} at {:.3} deg outside [{:.3}, {:.3}] deg",
        value_rad.to_degrees(), min_rad.to_degrees(), max_rad.to_degrees()
    )]
    NoSolutionWithinLimits {
        /// How many branches reach the pose (ignoring limits).
        branches: usize,
        /// 1-based joint number of the nearest branch's first offending joint.
        joint: usize,
        /// Its value (rad, device convention, nearest 2π alternative to the limits).
        value_rad: f64,
        /// Its lower limit (rad).
        min_rad: f64,
        /// Its upper limit (rad).
        max_rad: f64,
    },
    /// The FIG value has bits this solver does not know, or is negative other than −1.
    #[error("FIG {fig} is not a figure this solver knows (−1, or bits within 0..=63)")]
    BadFig {
        /// The offending value.
        fig: i32,
    },
}

/// One inverse solution: joint values (device convention), its FIG, whether it respects the
/// joint limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint values, rad (DENSO's J values for the robot).
    pub q: [f64; 6],
    /// The solution's FIG (see the module doc).
    pub fig: i32,
    /// Whether every joint is within its limits.
    pub within_limits: bool,
}

/// The closed-form inverse of a supported six-joint chain.
#[derive(Debug, Clone)]
pub struct RobotIk {
    chain: Chain,
    d1: f64,
    a1: f64,
    /// σ1 = sign(sin α1).
    s_alpha1: f64,
    a2: f64,
    /// Lateral offset of the wrist centre from the J1 axis in frame 1's y (mm).
    lateral: f64,
    /// Elbow: X = a2 + m cos(θ3 − φ), Y = m sin(θ3 − φ) (see solve_position).
    elbow_m: f64,
    elbow_phi: f64,
    d6: f64,
    /// Elbow branch sign (of sin(θ3 − φ)) that is ABOVE.
    above_sign: f64,
    /// σ4 = sign(sin α4), σ5 = sign(sin α5).
    s_alpha4: f64,
    s_alpha5: f64,
    /// Link transforms of rows 4 and 6 at θ = 0 (constant parts of the wrist).
    link4_at_zero: Frame,
    link6_at_zero: Frame,
}

/// Candidates of one branch in DH angles, before mapping to joint values.
#[derive(Debug, Clone, Copy)]
struct Branch {
    theta: [f64; 6],
    /// FIG bits 0..2 of the branch (by construction).
    fig: i32,
}

/// One shoulder's solution of the wrist centre's position: θ1, the wrist centre in the arm
/// plane relative to the J2 axis, and the elbow's half-angle (θ3 = φ ± ψ).
#[derive(Debug, Clone, Copy)]
struct Shoulder {
    th1: f64,
    x2: f64,
    y2: f64,
    psi: f64,
    /// FIG bit 0 of the shoulder.
    fig: i32,
}

/// Joints 1..3 of one shoulder and elbow, in DH angles.
#[derive(Debug, Clone, Copy)]
struct Arm {
    theta: [f64; 3],
    /// FIG bits 0..1 (shoulder, elbow).
    fig: i32,
}

/// The elbow signs (and the wrist signs) in solve order.
const ELBOWS: [f64; 2] = [1.0, -1.0];

/// Sum of squared joint differences, accumulated joint by joint from joint 1: the same sum
/// over some of the joints, in the same order, is a lower bound of it (see
/// [`RobotIk::solve_nearest_in_branch`]).
fn distance_sq(q: &[f64], near: &[f64]) -> f64 {
    q.iter()
        .zip(near)
        .fold(0.0, |sum, (a, b)| sum + (a - b) * (a - b))
}

/// All branches found for one pose; `n` valid in `b[..n]`.
struct Branches {
    b: [Branch; 8],
    n: usize,
}

/// What made the position unreachable, kept to report the nearest branch's reason.
#[derive(Clone, Copy)]
struct Miss {
    why: &'static str,
    distance_mm: f64,
    excess: f64,
}

/// Wrap to (−π, π]. Branch angles are sums of a few atan2 values and offsets, so a couple
/// of steps suffice; no `fmod` (a library call) on the hot path.
fn wrap_pi(mut a: f64) -> f64 {
    if a.is_nan() || a.abs() >= 1e6 {
        // Not reached for finite branch angles; keeps the loops below bounded.
        let w = a.rem_euclid(TAU);
        return if w > PI { w - TAU } else { w };
    }
    while a > PI {
        a -= TAU;
    }
    while a <= -PI {
        a += TAU;
    }
    a
}

// Rounding without libm calls (baseline x86-64 has no SSE4.1 `roundsd`): valid for
// |x| < 2^52, which `nearest_in`'s callers guarantee (finite angles and limits); beyond it
// the cast saturates and the result is merely far off, never a panic.
#[inline]
fn floor_fast(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x { t - 1.0 } else { t }
}
#[inline]
fn ceil_fast(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t < x { t + 1.0 } else { t }
}
#[inline]
fn round_fast(x: f64) -> f64 {
    floor_fast(x + 0.5)
}

const INV_TAU: f64 = 1.0 / TAU;

/// `l.atan2(r)` without the library call where `l` is ±0 (an arm without lateral shoulder
/// offset, the VM-60B1: twice per solve). IEEE 754 fixes atan2(±0, x) exactly: ±0 for
/// x > 0 and x = +0, ±π for x < 0 and x = −0, the values the library returns; anything
/// else (and a NaN `r`) goes to the library.
#[inline]
fn atan2_lateral(l: f64, r: f64) -> f64 {
    if l != 0.0 || r.is_nan() {
        return l.atan2(r);
    }
    if r > 0.0 || (r == 0.0 && r.is_sign_positive()) {
        l
    } else {
        PI.copysign(l)
    }
}

fn is_quarter_turn(a: f64) -> Option<f64> {
    if (a - FRAC_PI_2).abs() < GEOMETRY_TOLERANCE_RAD {
        Some(1.0)
    } else if (a + FRAC_PI_2).abs() < GEOMETRY_TOLERANCE_RAD {
        Some(-1.0)
    } else {
        None
    }
}

/// Nearest representative `q0 + 2πk` to `target` within `[lo, hi]`, if any.
fn nearest_in(q0: f64, target: f64, lo: f64, hi: f64) -> Option<f64> {
    if lo > hi {
        return None;
    }
    let k_lo = ceil_fast((lo - q0) * INV_TAU);
    let k_hi = floor_fast((hi - q0) * INV_TAU);
    if k_lo > k_hi {
        return None;
    }
    // |q0 + 2πk − target| is convex in k: the clamped rounding is the best k.
    let k = round_fast((target - q0) * INV_TAU).clamp(k_lo, k_hi);
    let q = q0 + TAU * k;
    // Guard rounding at the interval ends.
    (q >= lo - 1e-12 && q <= hi + 1e-12).then(|| q.clamp(lo, hi))
}

/// Range constraint of a FIG "DOUBLE" bit on one joint.
#[derive(Clone, Copy, PartialEq)]
enum Range {
    Any,
    Single,
    Double,
}

impl RobotIk {
    /// Check that `chain` has the supported structure (module doc) and precompute the
    /// solver's constants.
    pub fn new(chain: Chain) -> Result<RobotIk, IkError> {
        let rows = chain.rows();
        if rows.len() != 6 {
            return Err(IkError::NotSixJoints {
                n_joints: rows.len(),
            });
        }
        let tol = GEOMETRY_TOLERANCE_RAD;
        for (i, r) in rows.iter().enumerate() {
            if r.beta_rad.is_some_and(|b| b.abs() > tol) {
                return Err(IkError::UnsupportedGeometry {
                    row: i + 1,
                    why: "BETA tilt is not supported by the closed form",
                });
            }
        }
        let bad = |row, why| Err(IkError::UnsupportedGeometry { row, why });
        if rows[0].alpha_rad.abs() > tol || rows[0].a_mm != 0.0 {
            return bad(
                1,
                "needs α0 = 0 and a0 = 0 (J1 vertical through the base origin)",
            );
        }
        let Some(s_alpha1) = is_quarter_turn(rows[1].alpha_rad) else {
            return bad(2, "needs α1 = ±90° (J2 perpendicular to J1)");
        };
        if rows[2].alpha_rad.abs() > tol {
            return bad(3, "needs α2 = 0 (J3 parallel to J2)");
        }
        if rows[2].a_mm.abs() < 1e-9 {
            return bad(3, "needs a2 ≠ 0 (upper arm length)");
        }
        let Some(s_alpha3) = is_quarter_turn(rows[3].alpha_rad) else {
            return bad(4, "needs α3 = ±90° (J4 along the forearm)");
        };
        if is_quarter_turn(rows[4].alpha_rad).is_none()
            || rows[4].a_mm != 0.0
            || rows[4].d_mm != 0.0
        {
            return bad(5, "needs α4 = ±90°, a4 = 0, d5 = 0 (spherical wrist)");
        }
        if is_quarter_turn(rows[5].alpha_rad).is_none() || rows[5].a_mm != 0.0 {
            return bad(6, "needs α5 = ±90°, a5 = 0 (spherical wrist)");
        }
        let a3 = rows[3].a_mm;
        let k = s_alpha3 * rows[3].d_mm;
        let elbow_m = (a3 * a3 + k * k).sqrt();
        if elbow_m < 1e-9 {
            return bad(4, "needs a3 or d4 ≠ 0 (forearm length)");
        }
        let mut ik = RobotIk {
            d1: rows[0].d_mm,
            a1: rows[1].a_mm,
            s_alpha1,
            a2: rows[2].a_mm,
            lateral: -s_alpha1 * (rows[1].d_mm + rows[2].d_mm),
            elbow_m,
            elbow_phi: k.atan2(a3),
            d6: rows[5].d_mm,
            above_sign: 1.0,
            s_alpha4: rows[4].alpha_rad.sin().signum(),
            s_alpha5: rows[5].alpha_rad.sin().signum(),
            link4_at_zero: chain.link(3, 0.0),
            link6_at_zero: chain.link(5, 0.0),
            chain,
        };
        // Which elbow sign is ABOVE: bend the elbow by +90° from straight and look at the
        // triangle J2 axis → elbow → wrist centre in the arm plane (x1 forward, z1 up).
        let th3 = ik.elbow_phi + FRAC_PI_2;
        let l2 = ik.chain.link(1, 0.0);
        let l3 = l2.mul(&ik.chain.link(2, th3));
        let l4 = l3.mul(&ik.chain.link(3, 0.0));
        let (s, e, w) = (l2.p, l3.p, l4.p);
        let (ur, uh) = (w[0] - s[0], w[2] - s[2]);
        let (er, eh) = (e[0] - s[0], e[2] - s[2]);
        ik.above_sign = if ur * eh - uh * er > 0.0 { 1.0 } else { -1.0 };
        Ok(ik)
    }

    /// The chain this inverse belongs to.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Reachable range of the J2-to-wrist-centre distance, mm.
    fn reach(&self) -> (f64, f64) {
        let a2 = self.a2.abs();
        ((a2 - self.elbow_m).abs(), a2 + self.elbow_m)
    }

    fn check_reference(q_near: &[f64; 6]) -> Result<(), IkError> {
        for (i, &v) in q_near.iter().enumerate() {
            if !v.is_finite() {
                return Err(IkError::NonFiniteReference {
                    joint: i + 1,
                    value: v,
                });
            }
        }
        Ok(())
    }

    /// The wrist centre's shoulder solutions in solve order (RIGHTY first), `None` where the
    /// arm cannot reach it from that shoulder; `Err` when neither can (or it is not finite).
    /// `theta_near` supplies θ1 with the wrist centre on the J1 axis.
    fn shoulders(
        &self,
        f: &Frame,
        theta_near: &[f64; 6],
    ) -> Result<[Option<Shoulder>; 2], IkError> {
        let z6 = [f.r[0][2], f.r[1][2], f.r[2][2]];
        let w = [
            f.p[0] - self.d6 * z6[0],
            f.p[1] - self.d6 * z6[1],
            f.p[2] - self.d6 * z6[2],
        ];
        let rho2 = w[0] * w[0] + w[1] * w[1];
        let l = self.lateral;
        let (reach_min, reach_max) = self.reach();
        let r_sq = rho2 - l * l;
        if r_sq < -1e-9 * (1.0 + l * l) {
            return Err(IkError::Unreachable {
                why: "wrist centre lies inside the lateral shoulder-offset cylinder around J1",
                distance_mm: rho2.sqrt(),
                reach_min_mm: l.abs(),
                reach_max_mm: f64::INFINITY,
            });
        }
        let r_abs = r_sq.max(0.0).sqrt();
        let mut best_miss: Option<Miss> = None;
        let mut out = [None; 2];
        // Wrist centre on the J1 axis (only possible without lateral offset): θ1 is free.
        let shoulder_singular =
            rho2.sqrt() < SHOULDER_SINGULAR_MM && l.abs() < SHOULDER_SINGULAR_MM;
        // The wrist centre's azimuth, shared by both shoulders.
        let azimuth = w[1].atan2(w[0]);
        for (slot, shoulder) in [1.0f64, -1.0].into_iter().enumerate() {
            let (r, th1) = if shoulder_singular {
                // Keep the reference θ1 (and its half-turn for the second branch).
                (
                    0.0,
                    if shoulder > 0.0 {
                        theta_near[0]
                    } else {
                        theta_near[0] + PI
                    },
                )
            } else {
                let r = shoulder * r_abs;
                (r, azimuth - atan2_lateral(l, r))
            };
            let x2 = r - self.a1;
            let y2 = self.s_alpha1 * (w[2] - self.d1);
            let big_r2 = x2 * x2 + y2 * y2;
            let m = self.elbow_m;
            let a2 = self.a2;
            let c = (big_r2 - a2 * a2 - m * m) / (2.0 * a2 * m);
            if !c.is_finite() {
                return Err(IkError::NonFinitePose);
            }
            if c.abs() > 1.0 + REACH_TOLERANCE {
                let dist = big_r2.sqrt();
                let (why, excess) = if dist > reach_max {
                    ("wrist centre beyond the arm's reach", dist - reach_max)
                } else {
                    (
                        "wrist centre closer to the shoulder than the folded arm allows",
                        reach_min - dist,
                    )
                };
                let miss = Miss {
                    why,
                    distance_mm: dist,
                    excess,
                };
                if best_miss.is_none_or(|b| miss.excess < b.excess) {
                    best_miss = Some(miss);
                }
                continue;
            }
            out[slot] = Some(Shoulder {
                th1,
                x2,
                y2,
                psi: c.clamp(-1.0, 1.0).acos(),
                fig: if shoulder > 0.0 { FIG_RIGHTY } else { 0 },
            });
        }
        if out.iter().all(Option::is_none) {
            let miss = best_miss.unwrap_or(Miss {
                why: "no branch",
                distance_mm: f64::NAN,
                excess: 0.0,
            });
            return Err(IkError::Unreachable {
                why: miss.why,
                distance_mm: miss.distance_mm,
                reach_min_mm: reach_min,
                reach_max_mm: reach_max,
            });
        }
        Ok(out)
    }

    /// Joints 1..3 of `shoulder` with the elbow `elbow` (±1).
    fn arm(&self, s: &Shoulder, elbow: f64) -> Arm {
        let m = self.elbow_m;
        let a2 = self.a2;
        let th3 = self.elbow_theta(s, elbow);
        let (s3p, c3p) = (th3 - self.elbow_phi).sin_cos();
        let big_x = a2 + m * c3p;
        let big_y = m * s3p;
        let th2 = s.y2.atan2(s.x2) - big_y.atan2(big_x);
        Arm {
            theta: [s.th1, th2, th3],
            fig: s.fig | self.fig_elbow(elbow),
        }
    }

    /// θ3 of `shoulder` with the elbow `elbow` (±1): no transcendental of its own.
    fn elbow_theta(&self, s: &Shoulder, elbow: f64) -> f64 {
        self.elbow_phi + elbow * s.psi
    }

    /// The FIG bit of the elbow `elbow` (±1).
    fn fig_elbow(&self, elbow: f64) -> i32 {
        if elbow * self.above_sign > 0.0 {
            0
        } else {
            FIG_BELOW
        }
    }

    /// The non-flipped wrist (θ4, θ5, θ6; sin θ5 ≥ 0) of `arm` for the flange `f`.
    /// `theta_near` supplies θ4 at the wrist singularity.
    fn wrist(&self, arm: &Arm, f: &Frame, theta_near: &[f64; 6]) -> [f64; 3] {
        let [th1, th2, th3] = arm.theta;
        // Wrist: M = RotX(α3)ᵀ·R03ᵀ·R06 = Rz(θ4)·RotX(α4)·Rz(θ5)·RotX(α5)·Rz(θ6).
        let t04_0 = self
            .chain
            .link(0, th1)
            .mul(&self.chain.link(1, th2))
            .mul(&self.chain.link(2, th3))
            .mul(&self.link4_at_zero); // = T_0_3·RotX(α3)·TransX(a3)·TransZ(d4), θ4 = 0
        let mm = transpose_mul(&t04_0.r, &f.r);
        let (s4a, s5a) = (self.s_alpha4, self.s_alpha5);
        let c5 = -s4a * s5a * mm[2][2];
        let s5_abs = (mm[0][2] * mm[0][2] + mm[1][2] * mm[1][2]).sqrt();
        if s5_abs >= WRIST_CLOSED_FORM_SIN {
            // M13 = σ5 s5 c4, M23 = σ5 s5 s4, M31 = σ4 s5 c6, M32 = −σ4 s5 s6.
            return [
                (s5a * mm[1][2]).atan2(s5a * mm[0][2]),
                s5_abs.atan2(c5),
                (-s4a * mm[2][1]).atan2(s4a * mm[2][0]),
            ];
        }
        let (th4, th5) = if s5_abs < WRIST_SINGULAR_SIN {
            (theta_near[3], if c5 >= 0.0 { 0.0 } else { PI })
        } else {
            ((s5a * mm[1][2]).atan2(s5a * mm[0][2]), s5_abs.atan2(c5))
        };
        // Close to the singularity θ4 is poorly conditioned; θ6 is taken from what is left
        // of the rotation, so the pair is exact to rounding.
        let t06_0 = t04_0
            .mul(&rot_z(th4))
            .mul(&self.chain.link(4, th5))
            .mul(&self.link6_at_zero);
        let n = transpose_mul(&t06_0.r, &f.r);
        [th4, th5, n[1][0].atan2(n[0][0])]
    }

    /// The FIG bit of the wrist branch `wrist` (+1: the non-flipped solution, −1: its flip).
    fn fig_wrist(&self, wrist: f64) -> i32 {
        // sin θ5 has the sign of `wrist` (zero at the singularity).
        if self.chain.rows()[4].sign * wrist > 0.0 {
            FIG_FLIP
        } else {
            0
        }
    }

    /// The two wrist branches of `arm` from its non-flipped wrist `w`, in solve order: `w`
    /// and its flip (θ4 + π, −θ5, θ6 + π), which gives the same rotation.
    fn wrist_branches(&self, arm: &Arm, w: [f64; 3]) -> [Branch; 2] {
        let [th1, th2, th3] = arm.theta;
        [(1.0, w), (-1.0, [w[0] + PI, -w[1], w[2] + PI])].map(|(wrist, th)| Branch {
            theta: [th1, th2, th3, th[0], th[1], th[2]],
            fig: arm.fig | self.fig_wrist(wrist),
        })
    }

    /// Solve every branch in DH angles, in solve order (shoulder, then elbow, then wrist;
    /// each the + sign first). `theta_near` supplies θ1 and θ4 at singularities.
    fn branches(&self, flange: &Frame, theta_near: &[f64; 6]) -> Result<Branches, IkError> {
        let shoulders = self.shoulders(flange, theta_near)?;
        let empty = Branch {
            theta: [0.0; 6],
            fig: 0,
        };
        let mut out = Branches {
            b: [empty; 8],
            n: 0,
        };
        for s in shoulders.iter().flatten() {
            for elbow in ELBOWS {
                let arm = self.arm(s, elbow);
                let w = self.wrist(&arm, flange, theta_near);
                for b in self.wrist_branches(&arm, w) {
                    out.b[out.n] = b;
                    out.n += 1;
                }
            }
        }
        Ok(out)
    }

    /// Joint `i`'s value for the DH angle `theta`: the `q + 2πk` within its limits and
    /// `range` nearest to `q_ref`, `None` when there is none.
    fn joint_value(&self, i: usize, theta: f64, q_ref: f64, range: Range) -> Option<f64> {
        let row = &self.chain.rows()[i];
        let q0 = row.q_of(wrap_pi(theta));
        let (lo, hi) = match row.limits {
            Some(l) => (l.min_rad, l.max_rad),
            None => (f64::NEG_INFINITY, f64::INFINITY),
        };
        let pick = |lo: f64, hi: f64| -> Option<f64> {
            if lo.is_infinite() && hi.is_infinite() {
                Some(q0 + TAU * round_fast((q_ref - q0) * INV_TAU))
            } else {
                nearest_in(q0, q_ref, lo, hi)
            }
        };
        match range {
            Range::Any => pick(lo, hi),
            // Single: (−π, π]; nudging −π out keeps the DENSO boundary convention.
            Range::Single => pick(lo.max(-PI + 1e-12), hi.min(PI)),
            Range::Double => {
                let a = pick(lo, -PI);
                let c = pick(PI + 1e-12, hi);
                match (a, c) {
                    (Some(a), Some(c)) => Some(if (a - q_ref).abs() <= (c - q_ref).abs() {
                        a
                    } else {
                        c
                    }),
                    (a, c) => a.or(c),
                }
            }
        }
    }

    /// Map a branch to joint values: per joint, the `q + 2πk` within limits (and the FIG's
    /// range bit, when given) nearest to `q_ref`. `Err` names the first joint with none.
    fn map_branch(
        &self,
        b: &Branch,
        q_ref: &[f64; 6],
        ranges: &[Range; 6],
    ) -> Result<[f64; 6], (usize, f64)> {
        let mut q = [0.0; 6];
        for i in 0..6 {
            match self.joint_value(i, b.theta[i], q_ref[i], ranges[i]) {
                Some(v) => q[i] = v,
                None => {
                    // Report the alternative nearest to the limits.
                    let row = &self.chain.rows()[i];
                    let q0 = row.q_of(wrap_pi(b.theta[i]));
                    let mid = match row.limits {
                        Some(l) if l.min_rad.is_finite() && l.max_rad.is_finite() => {
                            0.5 * (l.min_rad + l.max_rad)
                        }
                        _ => 0.0,
                    };
                    let near = q0 + TAU * ((mid - q0) / TAU).round();
                    return Err((i, near));
                }
            }
        }
        Ok(q)
    }

    fn range_bits(fig: i32) -> [Range; 6] {
        let r = |bit: i32| {
            if fig & bit != 0 {
                Range::Double
            } else {
                Range::Single
            }
        };
        [
            r(FIG_J1_DOUBLE),
            Range::Any,
            Range::Any,
            r(FIG_J4_DOUBLE),
            Range::Any,
            r(FIG_J6_DOUBLE),
        ]
    }

    fn theta_of_q(&self, q: &[f64; 6]) -> [f64; 6] {
        let rows = self.chain.rows();
        std::array::from_fn(|i| rows[i].theta_of(q[i]))
    }

    fn check_pose(flange: &Pose) -> Result<Frame, IkError> {
        let f = Frame::from_pose(flange);
        if f.p
            .iter()
            .chain(f.r.iter().flatten())
            .any(|v| !v.is_finite())
        {
            return Err(IkError::NonFinitePose);
        }
        Ok(f)
    }

    fn full_fig(&self, branch_fig: i32, q: &[f64; 6]) -> i32 {
        branch_fig | Self::double_bits(q)
    }

    fn double_bits(q: &[f64; 6]) -> i32 {
        let single = |v: f64| v > -PI && v <= PI;
        let mut f = 0;
        if !single(q[0]) {
            f |= FIG_J1_DOUBLE;
        }
        if !single(q[3]) {
            f |= FIG_J4_DOUBLE;
        }
        if !single(q[5]) {
            f |= FIG_J6_DOUBLE;
        }
        f
    }

    /// Every branch that reaches the pose (up to 8), each once: per joint the 2π alternative
    /// within limits nearest to zero (if none, the one nearest the limits' middle, and
    /// `within_limits` false). Empty when the pose is unreachable or not finite.
    pub fn solve_all(&self, flange: &Pose) -> Vec<IkSolution> {
        let Ok(f) = Self::check_pose(flange) else {
            return Vec::new();
        };
        let zero = [0.0; 6];
        let Ok(br) = self.branches(&f, &self.theta_of_q(&zero)) else {
            return Vec::new();
        };
        let mut out = Vec::with_capacity(br.n);
        for b in &br.b[..br.n] {
            let (q, within) = match self.map_branch(b, &zero, &[Range::Any; 6]) {
                Ok(q) => (q, true),
                Err(_) => {
                    let rows = self.chain.rows();
                    let q = std::array::from_fn(|i| {
                        let q0 = rows[i].q_of(wrap_pi(b.theta[i]));
                        let mid = rows[i]
                            .limits
                            .map_or(0.0, |l| 0.5 * (l.min_rad + l.max_rad));
                        q0 + TAU * ((mid - q0) / TAU).round()
                    });
                    (q, false)
                }
            };
            out.push(IkSolution {
                q,
                fig: self.full_fig(b.fig, &q),
                within_limits: within,
            });
        }
        out
    }

    /// The solution within joint limits nearest to `q_near` (sum of squared joint
    /// differences, each joint free to take its 2π alternatives). `q_near` also supplies θ1
    /// and θ4 at the shoulder and wrist singularities.
    pub fn solve_nearest(&self, flange: &Pose, q_near: &[f64; 6]) -> Result<IkSolution, IkError> {
        self.solve_filtered(flange, None, q_near)
    }

    /// The solution with figure `fig` (bits as in the module doc) nearest to `q_near`;
    /// `fig` −1 = automatic = [`RobotIk::solve_nearest`].
    pub fn solve_fig(
        &self,
        flange: &Pose,
        fig: i32,
        q_near: &[f64; 6],
    ) -> Result<IkSolution, IkError> {
        if fig == FIG_AUTO {
            return self.solve_nearest(flange, q_near);
        }
        if !(0..=FIG_ALL_BITS).contains(&fig) {
            return Err(IkError::BadFig { fig });
        }
        self.solve_filtered(flange, Some(fig), q_near)
    }

    /// [`RobotIk::solve_nearest`]'s solution when its arm branch (FIG bits 0..2) is
    /// `branch`'s (bits 0..2), `None` otherwise: another branch is nearer (or as near and
    /// solved first), or there is no solution within limits, or an input is refused.
    ///
    /// The same answer as `solve_nearest(..).ok().filter(|s| s.fig & 7 == branch & 7)`,
    /// without solving the arms that cannot be nearest. A candidate's distance to `q_near`
    /// is a sum of per-joint squares accumulated from joint 1, each joint's value chosen on
    /// its own; the sum of joints 1 and 3 alone (θ1 and θ3 come from the shoulder without a
    /// further transcendental) bounds the total from below, because a rounded sum of
    /// non-negative terms never decreases with a term added or grown. The arms with a
    /// branch in `branch` are solved first; any other arm whose bound exceeds the nearest of
    /// them can be neither nearest nor tied, and neither its θ2 nor its wrist is solved. The
    /// first nearest in solve order is picked, as `solve_nearest` does. Where anything is
    /// not a number the full solve decides.
    pub fn solve_nearest_in_branch(
        &self,
        flange: &Pose,
        q_near: &[f64; 6],
        branch: i32,
    ) -> Option<IkSolution> {
        let want = branch & 7;
        Self::check_reference(q_near).ok()?;
        let f = Self::check_pose(flange).ok()?;
        let theta_near = self.theta_of_q(q_near);
        let shoulders = self.shoulders(&f, &theta_near).ok()?;
        // The four arms in solve order (shoulder, elbow), each with its bound; `None`:
        // absent, or joint 1 or 3 has no value within limits (its branches fail the mapping).
        let mut arms: [Option<(Shoulder, f64, f64)>; 4] = [None; 4];
        for (i, s) in shoulders.iter().enumerate() {
            let Some(s) = s else { continue };
            for (k, elbow) in ELBOWS.into_iter().enumerate() {
                let th3 = self.elbow_theta(s, elbow);
                let (Some(v1), Some(v3)) = (
                    self.joint_value(0, s.th1, q_near[0], Range::Any),
                    self.joint_value(2, th3, q_near[2], Range::Any),
                ) else {
                    continue;
                };
                let bound = distance_sq(&[v1, v3], &[q_near[0], q_near[2]]);
                arms[2 * i + k] = Some((*s, elbow, bound));
            }
        }
        // (distance, joints, branch FIG) of each solved candidate within limits, in solve
        // order (arm `a`'s branches at 2a and 2a + 1, as `branches` lists them).
        let mut solved: [Option<(f64, [f64; 6], i32)>; 8] = [None; 8];
        let solve = |solved: &mut [Option<(f64, [f64; 6], i32)>; 8], a: usize, s, elbow| {
            let arm = self.arm(s, elbow);
            let w = self.wrist(&arm, &f, &theta_near);
            for (j, b) in self.wrist_branches(&arm, w).iter().enumerate() {
                if let Ok(q) = self.map_branch(b, q_near, &[Range::Any; 6]) {
                    solved[2 * a + j] = Some((distance_sq(&q, q_near), q, b.fig));
                }
            }
        };
        let in_branch = |s: &Shoulder, elbow: f64| {
            ELBOWS
                .iter()
                .any(|&w| s.fig | self.fig_elbow(elbow) | self.fig_wrist(w) == want)
        };
        let mut done = [false; 4];
        for (a, arm) in arms.iter().enumerate() {
            if let Some((s, elbow, _)) = arm
                && in_branch(s, *elbow)
            {
                solve(&mut solved, a, s, *elbow);
                done[a] = true;
            }
        }
        let nearest_wanted = solved
            .iter()
            .flatten()
            .filter(|c| c.2 == want)
            .map(|c| c.0)
            .reduce(f64::min)?;
        let full = || {
            self.solve_nearest(flange, q_near)
                .ok()
                .filter(|s| s.fig & 7 == want)
        };
        if nearest_wanted.is_nan()
            || arms.iter().flatten().any(|(_, _, bound)| bound.is_nan())
            || solved.iter().flatten().any(|c| c.0.is_nan())
        {
            return full();
        }
        for (a, arm) in arms.iter().enumerate() {
            if let Some((s, elbow, bound)) = arm
                && !done[a]
                && *bound <= nearest_wanted
            {
                solve(&mut solved, a, s, *elbow);
            }
        }
        if solved.iter().flatten().any(|c| c.0.is_nan()) {
            return full();
        }
        // The first nearest in solve order, as `solve_filtered` picks it.
        let mut best: Option<(f64, [f64; 6], i32)> = None;
        for c in solved.iter().flatten() {
            if best.is_none_or(|(bd, _, _)| c.0 < bd) {
                best = Some(*c);
            }
        }
        let (_, q, fig) = best?;
        (fig == want).then(|| IkSolution {
            q,
            fig: self.full_fig(fig, &q),
            within_limits: true,
        })
    }

    fn solve_filtered(
        &self,
        flange: &Pose,
        fig: Option<i32>,
        q_near: &[f64; 6],
    ) -> Result<IkSolution, IkError> {
        Self::check_reference(q_near)?;
        let f = Self::check_pose(flange)?;
        let br = self.branches(&f, &self.theta_of_q(q_near))?;
        let ranges = fig.map_or([Range::Any; 6], Self::range_bits);
        let mut best: Option<(f64, [f64; 6], i32)> = None;
        let mut nearest_fail: Option<(f64, usize, f64)> = None;
        let mut matching = 0;
        for b in &br.b[..br.n] {
            if let Some(fig) = fig
                && (fig & 7) != b.fig
            {
                continue;
            }
            matching += 1;
            match self.map_branch(b, q_near, &ranges) {
                Ok(q) => {
                    let d = distance_sq(&q, q_near);
                    if best.is_none_or(|(bd, _, _)| d < bd) {
                        best = Some((d, q, b.fig));
                    }
                }
                Err((joint, value)) => {
                    let d: f64 = (0..6)
                        .map(|i| {
                            let q0 = self.chain.rows()[i].q_of(wrap_pi(b.theta[i]));
                            let v = q0 + TAU * ((q_near[i] - q0) / TAU).round();
                            (v - q_near[i]).powi(2)
                        })
                        .sum();
                    if nearest_fail.is_none_or(|(bd, _, _)| d < bd) {
                        nearest_fail = Some((d, joint, value));
                    }
                }
            }
        }
        if let Some((_, q, bf)) = best {
            return Ok(IkSolution {
                q,
                fig: self.full_fig(bf, &q),
                within_limits: true,
            });
        }
        let (joint, value) = nearest_fail.map_or((0, f64::NAN), |(_, j, v)| (j, v));
        let lim = self.chain.rows().get(joint).and_then(|r| r.limits);
        Err(IkError::NoSolutionWithinLimits {
            branches: matching,
            joint: joint + 1,
            value_rad: value,
            min_rad: lim.map_or(f64::NEG_INFINITY, |l| l.min_rad),
            max_rad: lim.map_or(f64::INFINITY, |l| l.max_rad),
        })
    }

    /// The FIG of joint values `q` (device convention), computed from the geometry as in the
    /// module doc. −1 when `q` is not finite.
    pub fn fig_of(&self, q: &[f64; 6]) -> i32 {
        if q.iter().any(|v| !v.is_finite()) {
            return FIG_AUTO;
        }
        let th = self.theta_of_q(q);
        // Wrist centre in frame 1: its x is the forward reach from the J1 axis.
        let w1 = self
            .chain
            .link(1, th[1])
            .mul(&self.chain.link(2, th[2]))
            .mul(&self.chain.link(3, th[3]))
            .p;
        let mut fig = if w1[0] >= 0.0 { FIG_RIGHTY } else { 0 };
        let e = (th[2] - self.elbow_phi).sin();
        if e * self.above_sign < 0.0 {
            fig |= FIG_BELOW;
        }
        let s5 = th[4].sin();
        if self.chain.rows()[4].sign * s5 > 0.0 && s5.abs() >= WRIST_SINGULAR_SIN {
            fig |= FIG_FLIP;
        }
        fig | Self::double_bits(q)
    }
}

fn rot_z(t: f64) -> Frame {
    let (s, c) = t.sin_cos();
    Frame {
        r: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
        p: [0.0; 3],
    }
}

/// `aᵀ·b` for 3x3 row-major arrays.
fn transpose_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[0][i] * b[0][j] + a[1][i] * b[1][j] + a[2][i] * b[2][j];
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atan2_lateral_is_the_library_atan2_bit_for_bit() {
        let xs = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e-300,
            f64::MIN_POSITIVE / 4.0,
            -f64::MIN_POSITIVE / 4.0,
            123.456,
            -987.6,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for l in xs {
            for r in xs {
                let (a, b) = (atan2_lateral(l, r), l.atan2(r));
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "atan2({l:?}, {r:?}): {a:?} vs {b:?}"
                );
            }
        }
    }
}
