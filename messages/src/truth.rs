//! What a simulation knows to be true, and what the latency compensation did to a target.
//!
//! [`Truth`] travels on `<instance>/truth`: the simulated digitizer publishes the jaw pose
//! its encoder counts were made from (unquantised, noise-free) after each sample, and the
//! simulated controller the arm's own pose every 2 ms. Nothing in the pipeline reads it; the
//! recorder records it so that `dynreg plot` and the tracking report can measure the drill
//! tip against the truth, not only against the noisy target. It is a topic of its own, off
//! the hot path, so the payloads the robot depends on stay as lean as they were.
//!
//! [`CompensationFlags`] are the bits of `Target.compensation` (docs/tracking.md).

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::{Header, MAX_JOINTS, POSE_IDENTITY, PoseRows};

/// Whose truth a [`Truth`] message holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TruthKind {
    /// The jaw, from the simulated digitizer: `pose` is `T_D0_implant` as registration would
    /// compute it from exact (unquantised, noise-free) encoder angles, `q_rad` those angles.
    Jaw = 1,
    /// The robot, from the simulated controller: `pose` is `T_D0_D6` of the arm model's
    /// joints (`q_rad`, controller convention) at `t_true_ns`.
    Robot = 2,
}

impl TruthKind {
    /// The wire code.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The kind of a wire code.
    pub const fn from_code(code: u32) -> Option<TruthKind> {
        match code {
            1 => Some(TruthKind::Jaw),
            2 => Some(TruthKind::Robot),
            _ => None,
        }
    }

    /// The name used in reports.
    pub const fn name(self) -> &'static str {
        match self {
            TruthKind::Jaw => "jaw",
            TruthKind::Robot => "robot",
        }
    }
}

/// A true pose of the simulation (`dynreg/truth`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("dynreg.Truth")]
pub struct Truth {
    /// The jaw: the header of the joint sample it belongs to (seq, session, `t_sample_ns`,
    /// `t_acq_send_ns` = when the truth was sent). The robot: `seq` counts from 1 per
    /// controller process, `session` identifies that process, `t_acq_send_ns` when sent.
    pub header: Header,
    /// [`TruthKind`] code.
    pub kind: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// When `pose` is true (`CLOCK_MONOTONIC` ns): the jaw's profile time of the sample (its
    /// period's deadline), the arm model's time.
    pub t_true_ns: u64,
    /// The pose (see [`TruthKind`]), robot base frame, mm.
    pub pose: PoseRows,
    /// The joints the pose was computed from, rad (`n` as the arm has; the rest 0).
    pub q_rad: [f64; MAX_JOINTS],
}

impl Default for Truth {
    fn default() -> Self {
        Self {
            header: Header::default(),
            kind: 0,
            reserved: 0,
            t_true_ns: 0,
            pose: POSE_IDENTITY,
            q_rad: [0.0; MAX_JOINTS],
        }
    }
}

/// What the latency compensation did to one target (`Target.compensation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CompensationFlags(pub u32);

impl CompensationFlags {
    /// Compensation is switched on (`[registration.compensation] enabled`).
    pub const ON: CompensationFlags = CompensationFlags(0x1);
    /// `T_D0_D6` is the filtered, predicted target (else it equals `T_D0_D6_measured`).
    pub const PREDICTED: CompensationFlags = CompensationFlags(0x2);
    /// The horizon was cut to `max_horizon_ms`.
    pub const HORIZON_CLAMPED: CompensationFlags = CompensationFlags(0x4);
    /// The predicted pose was pulled back to `max_distance_mm` / `max_angle_deg` from the
    /// measured one.
    pub const DISTANCE_CLAMPED: CompensationFlags = CompensationFlags(0x8);
    /// The filter started again at this sample (new session, gap, jump, bad value or stamp).
    pub const RESET: CompensationFlags = CompensationFlags(0x10);
    /// The measured target jumped by more than the gate's step: the prediction offset was
    /// kept unchanged for this sample, so the gate sees exactly the measured jump.
    pub const JUMP: CompensationFlags = CompensationFlags(0x20);
    /// The prediction was published faded (scaled toward none): over the last window it did
    /// not beat not predicting by enough (docs/tracking.md, the back-off).
    pub const FADED: CompensationFlags = CompensationFlags(0x40);

    /// Every named bit with its name.
    pub const NAMED: &'static [(CompensationFlags, &'static str)] = &[
        (CompensationFlags::ON, "on"),
        (CompensationFlags::PREDICTED, "predicted"),
        (CompensationFlags::HORIZON_CLAMPED, "horizon-clamped"),
        (CompensationFlags::DISTANCE_CLAMPED, "distance-clamped"),
        (CompensationFlags::RESET, "reset"),
        (CompensationFlags::JUMP, "jump"),
        (CompensationFlags::FADED, "faded"),
    ];

    /// No bit set.
    pub const fn empty() -> Self {
        CompensationFlags(0)
    }

    /// The raw bits.
    pub const fn bits(self) -> u32 {
        self.0
    }

    /// True when every bit of `other` is set.
    pub const fn contains(self, other: CompensationFlags) -> bool {
        self.0 & other.0 == other.0
    }

    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: CompensationFlags) {
        self.0 |= other.0;
    }

    /// The names of the set bits, in bit order.
    pub fn names(self) -> Vec<&'static str> {
        Self::NAMED
            .iter()
            .filter(|(b, _)| self.contains(*b))
            .map(|(_, n)| *n)
            .collect()
    }
}

impl fmt::Display for CompensationFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            return f.write_str("none");
        }
        f.write_str(&self.names().join(","))
    }
}
