//! Latency compensation: the jaw pose filtered and predicted ahead by the loop's delay
//! (docs/tracking.md).
//!
//! **Method.** A constant-velocity Kalman filter on the jaw's position (x, y, z of
//! `T_D0_implant`, one shared covariance: the three axes have the same model and noise) and
//! one on its rotation's log map (the rotation vector of `R_ref⁻¹ · R`, `R_ref` the rotation
//! at the filter's start, re-anchored when it grows). Constant velocity because a jaw moves
//! smoothly at this time scale (its accelerations are tens of mm/s²) and the prediction is
//! short (about 10 ms): a second-order model tracks a ramp without lag, which an α-β filter
//! with fixed gains does too, but the Kalman filter also takes an irregular sample time (a
//! late or lost sample) in its stride. The process noise is set from a bandwidth
//! (`q = ω⁴·σ²·T`, which makes the steady-state filter a critically damped second-order loop
//! of about that bandwidth), so one number per degree of freedom tunes it.
//!
//! **Prediction.** The filtered jaw is moved ahead by its velocity for the horizon (the
//! loop's measured delay, [`crate::loop_delay`]), then composed with the sample's own
//! registered relation (`T_D0_implant⁻¹ · T_D0_D6`), so the predicted flange target is the
//! measured one with the jaw predicted.
//!
//! **Bounds, all on the flange target the gate sees** (what can move the robot):
//! - the horizon is cut to `max_horizon_ms` (flag `horizon-clamped`);
//! - the predicted target is never farther than `max_distance_mm` / `max_angle_deg` from the
//!   measured one: the offset is pulled back (flag `distance-clamped`). The configuration
//!   refuses bounds above the gate's step, so no prediction reaches beyond one gate step
//!   from the measurement, whatever the filter believes;
//! - a measured target that jumps by more than the gate's step (`max_step_mm`,
//!   `max_step_deg`) keeps the previous offset for that sample (flag `jump`): the predicted
//!   target then steps exactly as the measured one did, so the gate's step rule sees the
//!   jump as it is. The gate's jaw-motion rules read `T_D0_implant`, which stays measured.
//!
//! **Back-off** (flag `faded`, [`crate::fade`]): each prediction is judged once its horizon
//! has passed, against the measurement then, beside not predicting at all; while it does not
//! clearly beat that over the last window (a tremor above the filter's bandwidth), the
//! prediction's offset is published scaled toward none. The bounds above apply after it.
//!
//! **Resets** (flag `reset`): a new session, a gap longer than `reset_gap_ms`, a stamp of 0,
//! from the future or going backwards, a NaN, a degraded sample, a measured jump, or an
//! innovation beyond `reset_innovation_*` start the filter again at the measurement. Within
//! a session the offset in force is carried over and decays (20 ms), so a reset never makes
//! the target step by itself; after a start the horizon grows over `settle_samples`.

#![allow(non_snake_case)]

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use dynreg_messages::CompensationFlags;

use crate::fade::Fade;
use nalgebra::{Matrix2, Translation3, UnitQuaternion, Vector3};

/// A stamp more than this ahead of the predictor's clock is from the future.
pub const MAX_FUTURE_STAMP_NS: u64 = 1_000_000;
/// How fast the offset carried over a reset fades, ns (time constant).
pub const CARRY_DECAY_NS: f64 = 20e6;
/// Re-anchor the rotation filter when its rotation vector grows beyond this, rad.
const REANCHOR_RAD: f64 = 0.5;

/// The predictor's parameters (from `[registration.compensation]` and `[gate]`).
#[derive(Debug, Clone, PartialEq)]
pub struct PredictParams {
    /// Translation bandwidth, Hz.
    pub bandwidth_hz: f64,
    /// Rotation bandwidth, Hz.
    pub rotation_bandwidth_hz: f64,
    /// Position noise per sample, mm.
    pub noise_mm: f64,
    /// Rotation noise per sample, rad.
    pub noise_rad: f64,
    /// The nominal sample period, ns (scales the process noise).
    pub period_ns: u64,
    /// Longest horizon, ns.
    pub max_horizon_ns: u64,
    /// Largest predicted-minus-measured translation of the flange target, mm.
    pub max_distance_mm: f64,
    /// Largest predicted-minus-measured rotation, rad.
    pub max_angle_rad: f64,
    /// A gap longer than this resets, ns.
    pub reset_gap_ns: u64,
    /// An innovation beyond this resets, mm.
    pub reset_innovation_mm: f64,
    /// An innovation beyond this resets, rad.
    pub reset_innovation_rad: f64,
    /// The gate's step: a measured target step beyond it is a jump, mm.
    pub jump_mm: f64,
    /// The gate's step for rotation, rad.
    pub jump_rad: f64,
    /// Samples over which the horizon grows after a start.
    pub settle_samples: u32,
    /// Back off where the prediction does not beat none ([`crate::fade`]).
    pub back_off: bool,
    /// The window the back-off judges over, ns.
    pub back_off_window_ns: u64,
    /// The fastest the back-off fades from whole to none, ns.
    pub back_off_fade_ns: u64,
}

impl PredictParams {
    /// From the configuration's sections.
    pub fn from_config(
        c: &dynreg_config::compensation::CompensationConfig,
        gate: &dynreg_config::gate::GateConfig,
        period_us: u32,
    ) -> PredictParams {
        let ms = |v: f64| (v * 1e6).round().max(0.0) as u64;
        PredictParams {
            bandwidth_hz: c.bandwidth_hz,
            rotation_bandwidth_hz: c.rotation_bandwidth_hz,
            noise_mm: c.measurement_noise_mm,
            noise_rad: c.measurement_noise_deg.to_radians(),
            period_ns: u64::from(period_us) * 1000,
            max_horizon_ns: ms(c.max_horizon_ms),
            max_distance_mm: c.max_distance_mm,
            max_angle_rad: c.max_angle_deg.to_radians(),
            reset_gap_ns: ms(c.reset_gap_ms),
            reset_innovation_mm: c.reset_innovation_mm,
            reset_innovation_rad: c.reset_innovation_deg.to_radians(),
            jump_mm: gate.max_step_mm,
            jump_rad: gate.max_step_deg.to_radians(),
            settle_samples: c.settle_samples.max(1),
            back_off: c.back_off,
            back_off_window_ns: ms(c.back_off_window_ms),
            back_off_fade_ns: ms(c.back_off_fade_ms),
        }
    }
}

/// One sample as the predictor sees it.
#[derive(Debug, Clone, Copy)]
pub struct PredictInput {
    /// The acquisition session.
    pub session: u64,
    /// When the encoders were read (`t_sample_ns`).
    pub t_sample_ns: u64,
    /// The measured jaw, `T_D0_implant`.
    pub implant: Pose,
    /// The measured flange target, `T_D0_D6*`.
    pub flange: Pose,
    /// False for a sample the gate will not take as a good reading (degraded quality).
    pub good: bool,
    /// How far ahead to predict, ns (the loop's measured delay).
    pub horizon_ns: u64,
}

/// Why the filter started again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResetCause {
    /// The first sample, or the first of a new acquisition session.
    NewSession,
    /// No sample for this long, ns.
    Gap {
        /// The gap, ns.
        gap_ns: u64,
    },
    /// The measured target stepped more than the gate's step.
    Jump {
        /// The step, mm.
        step_mm: f64,
        /// The step, rad.
        step_rad: f64,
    },
    /// The measurement is farther from the filter's prediction than the reset bound.
    Innovation {
        /// Translation innovation, mm.
        mm: f64,
        /// Rotation innovation, rad.
        rad: f64,
    },
    /// A value is NaN or infinite.
    NotFinite,
    /// The stamp is 0 or ahead of the clock.
    FutureStamp {
        /// How far ahead, ns (0 for a stamp of 0).
        ahead_ns: u64,
    },
    /// The stamp is earlier than the previous sample's.
    StampBackwards,
    /// A degraded sample (the gate holds on it).
    Degraded,
}

impl std::fmt::Display for ResetCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ResetCause::NewSession => f.write_str("new session"),
            ResetCause::Gap { gap_ns } => write!(f, "gap of {:.1} ms", *gap_ns as f64 / 1e6),
            ResetCause::Jump { step_mm, step_rad } => write!(
                f,
                "measured target jumped {step_mm:.3} mm / {:.3}°",
                step_rad.to_degrees()
            ),
            ResetCause::Innovation { mm, rad } => write!(
                f,
                "measurement {mm:.3} mm / {:.3}° off the prediction",
                rad.to_degrees()
            ),
            ResetCause::NotFinite => f.write_str("non-finite pose"),
            ResetCause::FutureStamp { ahead_ns } => {
                write!(f, "stamp 0 or {:.3} ms ahead", *ahead_ns as f64 / 1e6)
            }
            ResetCause::StampBackwards => f.write_str("stamp went backwards"),
            ResetCause::Degraded => f.write_str("degraded sample"),
        }
    }
}

/// What the predictor made of one sample.
#[derive(Debug, Clone, Copy)]
pub struct Prediction {
    /// The flange target to publish as `T_D0_D6` (the measured one when not predicted).
    pub flange: Pose,
    /// What was done.
    pub flags: CompensationFlags,
    /// The horizon applied, ns: as far ahead as the published offset reaches (the back-off's
    /// gain times the horizon predicted for).
    pub horizon_ns: u64,
    /// The back-off's gain the prediction was published with (1: whole, 0: none).
    pub gain: f64,
    /// Why the filter started again at this sample, if it did.
    pub reset: Option<ResetCause>,
}

/// A constant-velocity filter of three axes sharing one covariance.
#[derive(Debug, Clone)]
struct Cv {
    x: Vector3<f64>,
    v: Vector3<f64>,
    p: Matrix2<f64>,
}

impl Cv {
    fn start(x: Vector3<f64>, noise: f64, speed: f64) -> Cv {
        Cv {
            x,
            v: Vector3::zeros(),
            p: Matrix2::new(noise * noise, 0.0, 0.0, speed * speed),
        }
    }

    /// The one-step prediction (time update) with white-acceleration density `q`.
    fn predict(&mut self, dt: f64, q: f64) {
        self.x += self.v * dt;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let qm = Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
        self.p = f * self.p * f.transpose() + qm;
    }

    /// The measurement update with variance `r`.
    fn update(&mut self, z: Vector3<f64>, r: f64) {
        let s = self.p[(0, 0)] + r;
        let (k0, k1) = (self.p[(0, 0)] / s, self.p[(1, 0)] / s);
        let innovation = z - self.x;
        self.x += innovation * k0;
        self.v += innovation * k1;
        let p = self.p;
        self.p = Matrix2::new(
            (1.0 - k0) * p[(0, 0)],
            (1.0 - k0) * p[(0, 1)],
            p[(1, 0)] - k1 * p[(0, 0)],
            p[(1, 1)] - k1 * p[(0, 1)],
        );
    }
}

/// The filter's state since its last start.
#[derive(Debug, Clone)]
struct Filter {
    pos: Cv,
    rot: Cv,
    /// The rotation the rotation vector is measured from.
    r_ref: UnitQuaternion<f64>,
    samples: u32,
}

/// The previous good sample of the session.
#[derive(Debug, Clone, Copy)]
struct Last {
    session: u64,
    t_ns: u64,
    flange: Pose,
    /// The offset published with it: translation (world, mm) and rotation (body).
    offset_t: Vector3<f64>,
    offset_r: UnitQuaternion<f64>,
}

/// The jaw filter and predictor (one per registration stage).
#[derive(Debug, Clone)]
pub struct Predictor {
    p: PredictParams,
    filter: Option<Filter>,
    last: Option<Last>,
    /// The offset carried over the last start, fading (translation mm, rotation vector).
    carry_t: Vector3<f64>,
    carry_r: Vector3<f64>,
    /// A bad sample came since the last good one: the next good one starts the filter.
    pending: Option<ResetCause>,
    /// The back-off: the prediction's record against none, and its gain.
    fade: Fade,
}

fn finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

impl Predictor {
    /// A predictor with `params`, waiting for its first sample.
    pub fn new(params: PredictParams) -> Predictor {
        let fade = Fade::new(
            params.back_off,
            params.back_off_window_ns,
            params.back_off_fade_ns,
        );
        Predictor {
            p: params,
            filter: None,
            last: None,
            carry_t: Vector3::zeros(),
            carry_r: Vector3::zeros(),
            pending: None,
            fade,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &PredictParams {
        &self.p
    }

    /// The back-off's gain now (1: the prediction is published whole).
    pub fn gain(&self) -> f64 {
        self.fade.gain()
    }

    /// Forgets everything (a new registration, compensation switched off meanwhile).
    pub fn reset(&mut self) {
        *self = Predictor::new(self.p.clone());
    }

    fn q(&self, bandwidth_hz: f64, noise: f64) -> f64 {
        let w = std::f64::consts::TAU * bandwidth_hz;
        w.powi(4) * noise * noise * (self.p.period_ns.max(1) as f64 * 1e-9)
    }

    /// The measured target unchanged, and a start at the next good sample.
    fn pass(&mut self, input: &PredictInput, cause: ResetCause) -> Prediction {
        self.filter = None;
        self.pending.get_or_insert(cause);
        self.fade.restart();
        Prediction {
            flange: input.flange,
            flags: CompensationFlags(CompensationFlags::ON.0 | CompensationFlags::RESET.0),
            horizon_ns: 0,
            gain: self.fade.gain(),
            reset: Some(cause),
        }
    }

    /// One sample at `now_ns` (the predictor's clock, `CLOCK_MONOTONIC`): the flange target
    /// to publish. Never farther from `input.flange` than the configured bound.
    pub fn step(&mut self, input: &PredictInput, now_ns: u64) -> Prediction {
        if !finite(&input.implant) || !finite(&input.flange) {
            return self.pass(input, ResetCause::NotFinite);
        }
        let t = input.t_sample_ns;
        if t == 0 || t > now_ns.saturating_add(MAX_FUTURE_STAMP_NS) {
            let ahead_ns = t.saturating_sub(now_ns);
            return self.pass(input, ResetCause::FutureStamp { ahead_ns });
        }
        if !input.good {
            return self.pass(input, ResetCause::Degraded);
        }
        let mut flags = CompensationFlags::ON;
        let last = self.last.filter(|l| l.session == input.session);
        if last.is_none() {
            // A new session owes nothing to the last one: no carry.
            self.carry_t = Vector3::zeros();
            self.carry_r = Vector3::zeros();
            self.filter = None;
            self.pending = Some(ResetCause::NewSession);
            self.fade.reset();
        }
        let mut cause = self.pending.take();
        let mut jump = false;
        let mut dt = 0.0;
        if let Some(l) = last {
            if t < l.t_ns {
                return self.pass(input, ResetCause::StampBackwards);
            }
            if t == l.t_ns {
                // A repeated reading: nothing new to learn, the same offset.
                return self.publish(input, l.offset_t, l.offset_r, flags, 0, None);
            }
            let gap = t - l.t_ns;
            dt = gap as f64 * 1e-9;
            let step_mm = translation_distance_mm(&l.flange, &input.flange);
            let step_rad = rotation_distance_rad(&l.flange, &input.flange);
            if step_mm > self.p.jump_mm || step_rad > self.p.jump_rad {
                jump = true;
                cause = Some(ResetCause::Jump { step_mm, step_rad });
            } else if gap > self.p.reset_gap_ns {
                cause.get_or_insert(ResetCause::Gap { gap_ns: gap });
            }
            if cause.is_some() {
                // Continue from the offset in force: a start never steps the target.
                self.carry_t = l.offset_t;
                self.carry_r = l.offset_r.scaled_axis();
                self.filter = None;
            } else {
                let decay = (-(gap as f64) / CARRY_DECAY_NS).exp();
                self.carry_t *= decay;
                self.carry_r *= decay;
            }
        }
        let z_pos = input.implant.translation.vector;
        // The filter: start, or predict, check the innovation and update.
        let q_pos = self.q(self.p.bandwidth_hz, self.p.noise_mm);
        let q_rot = self.q(self.p.rotation_bandwidth_hz, self.p.noise_rad);
        let (r_pos, r_rot) = (self.p.noise_mm.powi(2), self.p.noise_rad.powi(2));
        let mut restart = self.filter.is_none();
        if let Some(f) = &mut self.filter {
            f.pos.predict(dt, q_pos);
            f.rot.predict(dt, q_rot);
            let z_rot = (f.r_ref.inverse() * input.implant.rotation).scaled_axis();
            let (mm, rad) = ((z_pos - f.pos.x).norm(), (z_rot - f.rot.x).norm());
            if mm > self.p.reset_innovation_mm || rad > self.p.reset_innovation_rad {
                cause = Some(ResetCause::Innovation { mm, rad });
                if let Some(l) = last {
                    self.carry_t = l.offset_t;
                    self.carry_r = l.offset_r.scaled_axis();
                }
                restart = true;
            } else {
                f.pos.update(z_pos, r_pos);
                f.rot.update(z_rot, r_rot);
                f.samples = f.samples.saturating_add(1);
                if f.rot.x.norm() > REANCHOR_RAD {
                    f.r_ref *= UnitQuaternion::from_scaled_axis(f.rot.x);
                    f.rot.x = Vector3::zeros();
                }
            }
        }
        if restart {
            self.filter = Some(Filter {
                pos: Cv::start(z_pos, self.p.noise_mm, 50.0),
                rot: Cv::start(Vector3::zeros(), self.p.noise_rad, 30f64.to_radians()),
                r_ref: input.implant.rotation,
                samples: 0,
            });
        }
        if cause.is_some() {
            flags.insert(CompensationFlags::RESET);
            self.fade.restart();
        }
        if jump {
            // Exactly the measured step, so the gate's step rule sees the jump as it is.
            flags.insert(CompensationFlags::JUMP);
            let (ot, or) = last.map_or((Vector3::zeros(), UnitQuaternion::identity()), |l| {
                (l.offset_t, l.offset_r)
            });
            return self.publish(input, ot, or, flags, 0, cause);
        }
        let Some(f) = &self.filter else {
            return self.pass(input, ResetCause::NotFinite);
        };
        // The horizon: cut to the bound, grown in while the velocity settles.
        let mut horizon_ns = input.horizon_ns;
        if horizon_ns > self.p.max_horizon_ns {
            horizon_ns = self.p.max_horizon_ns;
            flags.insert(CompensationFlags::HORIZON_CLAMPED);
        }
        let ramp = (f64::from(f.samples) / f64::from(self.p.settle_samples)).min(1.0);
        let h = horizon_ns as f64 * 1e-9 * ramp;
        let measured = input.flange.translation.vector;
        // The back-off judges the predictions whose horizon has passed, then gives the gain.
        let gain = self.fade.observe(input.t_sample_ns, measured);
        // Only ever a share of the prediction, whatever the judge computed.
        let gain = if gain.is_finite() {
            gain.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let implant_pred = Pose::from_parts(
            Translation3::from(f.pos.x + f.pos.v * h),
            f.r_ref * UnitQuaternion::from_scaled_axis(f.rot.x + f.rot.v * h),
        );
        // The sample's own relation carries the predicted jaw to the flange.
        let relation = input.implant.inverse() * input.flange;
        let flange_pred = implant_pred * relation;
        let predicted_t = flange_pred.translation.vector - measured;
        let predicted_r = (input.flange.rotation.inverse() * flange_pred.rotation).scaled_axis();
        let applied = (h * 1e9).round() as u64;
        // Judged later on the prediction before the fade, so the fade never judges itself.
        self.fade
            .remember(input.t_sample_ns, measured, predicted_t, applied);
        if gain < 1.0 {
            flags.insert(CompensationFlags::FADED);
        }
        let offset_t = predicted_t * gain + self.carry_t;
        let offset_r = UnitQuaternion::from_scaled_axis(predicted_r * gain)
            * UnitQuaternion::from_scaled_axis(self.carry_r);
        // `predicted` is set by `publish` when the target differs from its measurement.
        let applied = (h * gain * 1e9).round() as u64;
        self.publish(input, offset_t, offset_r, flags, applied, cause)
    }

    /// Publishes `input.flange` moved by the offset, bounded; remembers it as the last.
    fn publish(
        &mut self,
        input: &PredictInput,
        mut offset_t: Vector3<f64>,
        mut offset_r: UnitQuaternion<f64>,
        mut flags: CompensationFlags,
        horizon_ns: u64,
        reset: Option<ResetCause>,
    ) -> Prediction {
        // The bound, last, whatever came before: nothing strays farther than this.
        let d = offset_t.norm();
        // NaN fails the comparison and is pulled back as well.
        if d.is_nan() || d > self.p.max_distance_mm {
            offset_t = if d.is_finite() && d > 0.0 {
                offset_t * (self.p.max_distance_mm / d)
            } else {
                Vector3::zeros()
            };
            flags.insert(CompensationFlags::DISTANCE_CLAMPED);
        }
        let a = offset_r.angle();
        if a.is_nan() || a > self.p.max_angle_rad {
            offset_r = if a.is_finite() && a > 0.0 {
                UnitQuaternion::from_scaled_axis(
                    offset_r.scaled_axis() * (self.p.max_angle_rad / a),
                )
            } else {
                UnitQuaternion::identity()
            };
            flags.insert(CompensationFlags::DISTANCE_CLAMPED);
        }
        // Whatever path led here: a target that differs from its measurement says so.
        if offset_t != Vector3::zeros() || offset_r.angle() != 0.0 {
            flags.insert(CompensationFlags::PREDICTED);
        }
        let flange = Pose::from_parts(
            Translation3::from(input.flange.translation.vector + offset_t),
            input.flange.rotation * offset_r,
        );
        self.last = Some(Last {
            session: input.session,
            t_ns: input.t_sample_ns,
            flange: input.flange,
            offset_t,
            offset_r,
        });
        Prediction {
            flange,
            flags,
            horizon_ns,
            gain: self.fade.gain(),
            reset,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn params() -> PredictParams {
        PredictParams {
            bandwidth_hz: 4.0,
            rotation_bandwidth_hz: 4.0,
            noise_mm: 0.1,
            noise_rad: 0.05f64.to_radians(),
            period_ns: 2 * MS,
            max_horizon_ns: 30 * MS,
            max_distance_mm: 0.5,
            max_angle_rad: 0.5f64.to_radians(),
            reset_gap_ns: 20 * MS,
            reset_innovation_mm: 1.5,
            reset_innovation_rad: 1.5f64.to_radians(),
            jump_mm: 1.0,
            jump_rad: 1f64.to_radians(),
            settle_samples: 50,
            back_off: true,
            back_off_window_ns: 1000 * MS,
            back_off_fade_ns: 250 * MS,
        }
    }

    /// The flange 240 mm above the jaw, pointing down (the cell's shape).
    fn relation() -> Pose {
        Pose::from_parts(
            Translation3::new(0.0, 0.0, 240.0),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        )
    }

    fn jaw(p: Vector3<f64>, angle: f64) -> Pose {
        Pose::from_parts(
            Translation3::from(Vector3::new(780.0, 0.0, 200.0) + p),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, angle, 0.0)),
        )
    }

    fn input(t_ns: u64, implant: Pose, horizon_ns: u64) -> PredictInput {
        PredictInput {
            session: 1,
            t_sample_ns: t_ns,
            implant,
            flange: implant * relation(),
            good: true,
            horizon_ns,
        }
    }

    /// A deterministic ±`q` mm quantisation-like noise.
    fn noise(i: u64, q: f64) -> Vector3<f64> {
        let h = |k: u64| {
            ((i.wrapping_mul(2654435761).wrapping_add(k * 40503) % 1000) as f64 / 1000.0 - 0.5) * q
        };
        Vector3::new(h(1), h(2), h(3))
    }

    fn offset(pred: &Prediction, input: &PredictInput) -> (f64, f64) {
        (
            translation_distance_mm(&pred.flange, &input.flange),
            rotation_distance_rad(&pred.flange, &input.flange),
        )
    }

    /// The jaw moves along y at 15 mm/s; predicted 10 ms ahead, the target leads the
    /// measurement by the 0.15 mm the jaw moves in that time, and its noise is smaller.
    #[test]
    fn a_steady_motion_is_predicted_ahead_by_the_horizon_and_smoothed() {
        let mut pr = Predictor::new(params());
        let speed = 15.0;
        let (mut sq_meas, mut sq_pred, mut n) = (0.0, 0.0, 0.0);
        for i in 0..1500u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let truth = Vector3::new(0.0, speed * i as f64 * 0.002, 0.0);
            let inp = input(t, jaw(truth + noise(i, 0.3), 0.0), 10 * MS);
            let out = pr.step(&inp, t + 50_000);
            if i > 500 {
                let ahead = jaw(truth + Vector3::new(0.0, speed * 0.010, 0.0), 0.0) * relation();
                sq_pred += translation_distance_mm(&out.flange, &ahead).powi(2);
                sq_meas += translation_distance_mm(&inp.flange, &ahead).powi(2);
                n += 1.0;
                assert!(out.flags.contains(CompensationFlags::PREDICTED));
                assert_eq!(out.horizon_ns, 10 * MS);
            }
        }
        let (rms_pred, rms_meas) = ((sq_pred / n).sqrt(), (sq_meas / n).sqrt());
        assert!(rms_pred < 0.06, "predicted rms {rms_pred:.3} mm");
        assert!(
            rms_pred < rms_meas / 2.5,
            "{rms_pred:.3} vs measured {rms_meas:.3}"
        );
    }

    #[test]
    fn rotation_is_predicted_on_its_log_map() {
        let mut pr = Predictor::new(params());
        let w = 3f64.to_radians(); // rad/s about y
        let mut last = None;
        for i in 0..600u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let inp = input(t, jaw(Vector3::zeros(), w * i as f64 * 0.002), 10 * MS);
            last = Some((pr.step(&inp, t), inp, i));
        }
        let (out, _, i) = last.unwrap();
        let ahead = jaw(Vector3::zeros(), w * (i as f64 * 0.002 + 0.010)) * relation();
        assert!(rotation_distance_rad(&out.flange, &ahead) < 1e-5);
        // The flange is 240 mm from the jaw: the rotation moves it, and that is predicted too.
        assert!(translation_distance_mm(&out.flange, &ahead) < 1e-3);
    }

    #[test]
    fn the_horizon_is_clamped_and_flagged() {
        let mut pr = Predictor::new(params());
        let mut out = None;
        for i in 0..200u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let p = Vector3::new(5.0 * i as f64 * 0.002, 0.0, 0.0);
            out = Some(pr.step(&input(t, jaw(p, 0.0), 80 * MS), t));
        }
        let out = out.unwrap();
        assert!(out.flags.contains(CompensationFlags::HORIZON_CLAMPED));
        assert_eq!(out.horizon_ns, 30 * MS);
    }

    /// Fast motion and a long horizon would lead by 40 mm/s · 30 ms = 1.2 mm: pulled back to
    /// the bound, flagged.
    #[test]
    fn the_distance_is_bounded_whatever_the_filter_believes() {
        let mut pr = Predictor::new(params());
        for i in 0..300u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let p = Vector3::new(40.0 * i as f64 * 0.002, 0.0, 0.0);
            let inp = input(t, jaw(p, 0.0), 30 * MS);
            let out = pr.step(&inp, t);
            let (d, a) = offset(&out, &inp);
            assert!(
                d <= 0.5 + 1e-9 && a <= 0.5f64.to_radians() + 1e-12,
                "{d} mm {a} rad"
            );
            if i > 100 {
                assert!(out.flags.contains(CompensationFlags::DISTANCE_CLAMPED));
            }
        }
    }

    /// Runs the jaw at 20 mm/s for 200 samples, then calls `inject` for sample 200; returns
    /// the predictor, the last good input and what sample 200 gave.
    fn moving_then(
        inject: impl Fn(u64, PredictInput) -> (PredictInput, u64),
    ) -> (Predictor, PredictInput, Prediction, PredictInput) {
        let mut pr = Predictor::new(params());
        let mut prev = None;
        for i in 0..200u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let p = Vector3::new(20.0 * i as f64 * 0.002, 0.0, 0.0);
            let inp = input(t, jaw(p, 0.0), 10 * MS);
            pr.step(&inp, t);
            prev = Some(inp);
        }
        let t = 1_000 * MS + 200 * 2 * MS;
        let p = Vector3::new(20.0 * 200.0 * 0.002, 0.0, 0.0);
        let (inp, now) = inject(t, input(t, jaw(p, 0.0), 10 * MS));
        let out = pr.step(&inp, now);
        (pr, prev.unwrap(), out, inp)
    }

    #[test]
    fn a_nan_passes_the_measurement_and_restarts() {
        let (mut pr, prev, out, inp) = moving_then(|t, mut i| {
            i.implant.translation.vector.x = f64::NAN;
            i.flange.translation.vector.x = f64::NAN;
            (i, t)
        });
        assert_eq!(out.reset, Some(ResetCause::NotFinite));
        assert!(!out.flags.contains(CompensationFlags::PREDICTED));
        assert!(
            out.flange.translation.vector.x.is_nan(),
            "the gate refuses it as it is"
        );
        let _ = inp;
        // The next good sample starts again, within the bound of its measurement.
        let t = prev.t_sample_ns + 4 * MS;
        let next = input(t, jaw(Vector3::new(8.08, 0.0, 0.0), 0.0), 10 * MS);
        let out = pr.step(&next, t);
        assert!(out.flags.contains(CompensationFlags::RESET));
        let (d, _) = offset(&out, &next);
        assert!(d <= 0.5 + 1e-9);
    }

    #[test]
    fn a_stamp_from_the_future_is_not_predicted() {
        let (_, _, out, inp) = moving_then(|t, i| (i, t - 5 * MS));
        assert_eq!(
            out.reset,
            Some(ResetCause::FutureStamp { ahead_ns: 5 * MS })
        );
        assert_eq!(offset(&out, &inp), (0.0, 0.0));
        let (_, _, out, _) = moving_then(|t, mut i| {
            i.t_sample_ns = 0;
            (i, t)
        });
        assert!(matches!(out.reset, Some(ResetCause::FutureStamp { .. })));
    }

    #[test]
    fn a_stamp_going_backwards_is_not_predicted() {
        let (_, _, out, inp) = moving_then(|t, mut i| {
            i.t_sample_ns = t - 10 * MS;
            (i, t)
        });
        assert_eq!(out.reset, Some(ResetCause::StampBackwards));
        assert_eq!(offset(&out, &inp), (0.0, 0.0));
    }

    /// A 3 mm jump: the predicted target steps exactly as the measured one (the gate's step
    /// rule holds on it), and stays within the bound.
    #[test]
    fn a_jump_reaches_the_gate_as_it_was_measured() {
        let (mut pr, prev, out, inp) = moving_then(|t, mut i| {
            i.implant.translation.vector.y += 3.0;
            i.flange = i.implant * relation();
            (i, t)
        });
        assert!(
            matches!(out.reset, Some(ResetCause::Jump { .. })),
            "{:?}",
            out.reset
        );
        assert!(out.flags.contains(CompensationFlags::JUMP));
        // The offset kept is the moving jaw's lead: the target differs from its measurement.
        assert!(out.flags.contains(CompensationFlags::PREDICTED));
        // The previous published target: replay it.
        let mut replay = Predictor::new(params());
        let mut last_out = None;
        for i in 0..200u64 {
            let t = 1_000 * MS + i * 2 * MS;
            let p = Vector3::new(20.0 * i as f64 * 0.002, 0.0, 0.0);
            last_out = Some(replay.step(&input(t, jaw(p, 0.0), 10 * MS), t));
        }
        let before = last_out.unwrap().flange;
        let measured_step = translation_distance_mm(&prev.flange, &inp.flange);
        let predicted_step = translation_distance_mm(&before, &out.flange);
        assert!(
            (measured_step - predicted_step).abs() < 1e-9,
            "{measured_step} vs {predicted_step}"
        );
        assert!(offset(&out, &inp).0 <= 0.5 + 1e-9);
        // Afterwards: within the bound, and no second jump made by the predictor itself.
        let mut previous = out.flange;
        for k in 1..100u64 {
            let t = inp.t_sample_ns + k * 2 * MS;
            let p = Vector3::new(20.0 * (200 + k) as f64 * 0.002, 3.0, 0.0);
            let next = input(t, jaw(p, 0.0), 10 * MS);
            let o = pr.step(&next, t);
            assert!(offset(&o, &next).0 <= 0.5 + 1e-9);
            assert!(translation_distance_mm(&previous, &o.flange) < 0.2);
            previous = o.flange;
        }
    }

    /// The predictor stalls (no sample for 100 ms): the next one restarts it, carrying the
    /// offset in force rather than stepping, within the bound.
    #[test]
    fn a_stall_restarts_within_the_bound() {
        let (_, _, out, inp) = moving_then(|t, mut i| {
            i.t_sample_ns = t + 100 * MS;
            // The jaw moved 0.5 mm meanwhile (more than a gate step would be a jump).
            i.implant.translation.vector.x += 0.5;
            i.flange = i.implant * relation();
            (i, t + 100 * MS)
        });
        assert!(
            matches!(out.reset, Some(ResetCause::Gap { .. })),
            "{:?}",
            out.reset
        );
        assert!(offset(&out, &inp).0 <= 0.5 + 1e-9);
    }

    proptest::proptest! {
        /// Whatever comes (jumps, gaps, stamps from the future or the past, NaN, degraded
        /// samples, sessions, horizons), every published target lies within the bound of
        /// its measurement.
        #[test]
        fn no_input_moves_the_target_beyond_the_bound(
            events in proptest::collection::vec((0u8..10, -3.0f64..3.0, 0u64..200), 50..400)
        ) {
            let mut pr = Predictor::new(params());
            let mut t = 1_000 * MS;
            let mut x = Vector3::zeros();
            let mut session = 1;
            for (kind, v, h) in events {
                t += 2 * MS;
                x.y += 0.03;
                let mut now = t;
                let mut inp = input(t, jaw(x, 0.0), h * MS / 4);
                match kind {
                    0 => { x.x += v; inp = input(t, jaw(x, 0.0), h * MS); }
                    1 => { t += (v.abs() * 50.0) as u64 * MS; inp.t_sample_ns = t; now = t; }
                    2 => now = t.saturating_sub((v.abs() * 10.0) as u64 * MS),
                    3 => inp.t_sample_ns = t.saturating_sub((v.abs() * 10.0) as u64 * MS),
                    4 => { inp.implant.translation.vector.z = f64::NAN; inp.flange.translation.vector.z = f64::NAN; }
                    5 => inp.good = false,
                    6 if v > 2.5 => { session += 1; }
                    7 => { inp.implant.rotation = UnitQuaternion::from_scaled_axis(Vector3::new(v * 0.01, 0.0, 0.0)); inp.flange = inp.implant * relation(); }
                    _ => {}
                }
                inp.session = session;
                let out = pr.step(&inp, now);
                if inp.flange.translation.vector.iter().all(|c| c.is_finite()) {
                    let (d, a) = offset(&out, &inp);
                    proptest::prop_assert!(d <= 0.5 + 1e-9, "{} mm", d);
                    proptest::prop_assert!(a <= 0.5f64.to_radians() + 1e-9, "{} rad", a);
                    proptest::prop_assert!(out.horizon_ns <= 30 * MS);
                }
            }
        }
    }

    /// Runs `seconds` of the jaw at `truth(t_s)` (mm) with the quantisation-like noise, every
    /// 2 ms with the mock clock, predicted `horizon` ahead; from `judge_from_s` on, the rms of
    /// the published and of the measured flange target against where the true jaw's target
    /// is a horizon later (where the arm, that far behind, should be); and every prediction.
    fn against_the_truth(
        params: PredictParams,
        seconds: f64,
        judge_from_s: f64,
        horizon: u64,
        truth: impl Fn(f64) -> Vector3<f64>,
    ) -> (f64, f64, Vec<Prediction>) {
        let mut pr = Predictor::new(params);
        let (mut sq_pub, mut sq_meas, mut n) = (0.0, 0.0, 0.0);
        let mut out = Vec::new();
        let samples = (seconds / 0.002) as u64;
        for i in 0..samples {
            let t = 1_000 * MS + i * 2 * MS;
            let ts = i as f64 * 0.002;
            let inp = input(t, jaw(truth(ts) + noise(i, 0.3), 0.0), horizon);
            let o = pr.step(&inp, t + 50_000);
            if ts >= judge_from_s {
                let later = jaw(truth(ts + horizon as f64 * 1e-9), 0.0) * relation();
                sq_pub += translation_distance_mm(&o.flange, &later).powi(2);
                sq_meas += translation_distance_mm(&inp.flange, &later).powi(2);
                n += 1.0;
            }
            out.push(o);
        }
        ((sq_pub / n).sqrt(), (sq_meas / n).sqrt(), out)
    }

    /// The tremor profile's shape: 0.2 mm at 9.5-10.5 Hz on each axis, above the filter's
    /// bandwidth.
    fn tremor(t: f64) -> Vector3<f64> {
        let w = std::f64::consts::TAU;
        Vector3::new(
            0.2 * (w * 9.5 * t + 0.3).sin(),
            0.2 * (w * 10.5 * t + 1.9).sin(),
            0.1 * (w * 10.0 * t + 4.0).sin(),
        )
    }

    /// A tremor above the bandwidth: the whole prediction is worse than none (so the back-off
    /// has something to do); with the back-off it fades to none, flagged, within a second,
    /// and the published target is then no worse than the measured one.
    #[test]
    fn a_tremor_fades_the_prediction_to_none() {
        let whole = PredictParams {
            back_off: false,
            ..params()
        };
        let (rms_whole, rms_meas, _) = against_the_truth(whole, 4.0, 1.0, 12 * MS, tremor);
        assert!(
            rms_whole > rms_meas * 1.05,
            "whole {rms_whole:.3} vs measured {rms_meas:.3} mm: the case is not made"
        );
        let (rms_pub, rms_meas, out) = against_the_truth(params(), 4.0, 1.5, 12 * MS, tremor);
        assert!(
            rms_pub <= rms_meas * 1.01,
            "faded {rms_pub:.4} vs measured {rms_meas:.4} mm"
        );
        let faded_at = out
            .iter()
            .position(|o| o.gain == 0.0)
            .expect("the prediction never faded to none");
        assert!(faded_at < 750, "faded only at sample {faded_at}");
        for o in &out[faded_at..] {
            assert_eq!(o.gain, 0.0);
            assert!(o.flags.contains(CompensationFlags::FADED));
            assert!(o.flags.contains(CompensationFlags::ON));
            assert_eq!(o.horizon_ns, 0, "nothing predicted ahead");
        }
        // The gain moved smoothly: never more than 2 ms per 250 ms of it a sample.
        for w in out.windows(2) {
            assert!((w[1].gain - w[0].gain).abs() <= 0.008 + 1e-12);
        }
    }

    /// A slow sinusoid (the sinusoid profile's 10 mm at 0.25 Hz): the prediction beats none
    /// throughout, stays whole and halves the error against the truth.
    #[test]
    fn a_slow_sinusoid_keeps_the_prediction_whole() {
        let w = std::f64::consts::TAU;
        let motion = |t: f64| {
            Vector3::new(
                0.0,
                10.0 * (w * 0.25 * t).sin(),
                4.0 * (w * 0.4 * t + 1.57).sin(),
            )
        };
        let (rms_pub, rms_meas, out) = against_the_truth(params(), 8.0, 1.0, 12 * MS, motion);
        for o in &out[100..] {
            assert_eq!(o.gain, 1.0);
            assert!(!o.flags.contains(CompensationFlags::FADED));
        }
        assert!(
            rms_pub < rms_meas / 2.0,
            "predicted {rms_pub:.3} vs measured {rms_meas:.3} mm"
        );
    }

    #[test]
    fn a_new_session_and_a_degraded_sample_start_again() {
        let (mut pr, _, out, inp) = moving_then(|t, mut i| {
            i.session = 2;
            (i, t)
        });
        assert_eq!(out.reset, Some(ResetCause::NewSession));
        assert_eq!(
            offset(&out, &inp),
            (0.0, 0.0),
            "no carry from another session"
        );
        let mut bad = inp;
        bad.t_sample_ns += 2 * MS;
        bad.good = false;
        let out = pr.step(&bad, bad.t_sample_ns);
        assert_eq!(out.reset, Some(ResetCause::Degraded));
        assert_eq!(offset(&out, &bad), (0.0, 0.0));
    }
}
