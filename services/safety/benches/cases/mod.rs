//! The target streams the gate's benches drive it with (`gate.rs`: criterion, warm;
//! `gate_cold.rs`: one step per period, as the process runs it).
#![allow(dead_code)]

use crate::common::*;
use dynreg_messages::{Feedback, OutputStatus, Target};
use dynreg_safety::gate::{Decision, GateConfig};
use std::hint::black_box;

/// A target stream that moves without allocating: a triangle wave of `amplitude_mm` at
/// `speed_mm_s` along x, applied to the flange target only (`jaw_too = false`: the jaw stays
/// put, so the gate limits instead of holding) or to both.
pub struct Wave {
    base: Target,
    pub k: u64,
    now: u64,
    speed_mm_s: f64,
    amplitude_mm: f64,
    jaw_too: bool,
}

impl Wave {
    pub fn next(&mut self) -> (Target, u64) {
        self.k += 1;
        self.now += PERIOD;
        let period_mm = 4.0 * self.amplitude_mm;
        // Starts at 0 (s = A), so the first target continues the registered one.
        let s = (self.k as f64 * self.speed_mm_s * 2e-3 + self.amplitude_mm) % period_mm;
        let x = if s < 2.0 * self.amplitude_mm {
            s - self.amplitude_mm
        } else {
            3.0 * self.amplitude_mm - s
        };
        let mut t = self.base;
        t.header.seq = self.base.header.seq + self.k;
        t.header.timeline.t_sample_ns = self.now - 100_000;
        t.T_D0_D6[3] += x;
        if self.jaw_too {
            t.T_D0_implant[3] += x;
            t.q_digitizer_rad[0] += x / 200.0;
        }
        (t, self.now)
    }
}

pub fn setup(speed_mm_s: f64, jaw_too: bool) -> (Rig, Wave) {
    setup_with(&config(), speed_mm_s, jaw_too)
}

pub fn setup_with(config: &GateConfig, speed_mm_s: f64, jaw_too: bool) -> (Rig, Wave) {
    let mut rig = Rig::tracking(config);
    if !jaw_too {
        // The flange alone moving against a still jaw changes the tool-in-implant relation:
        // a move along the plan, fed here well above the wave's speed (else `plan-jump`
        // would hold before the limiter is reached).
        rig.gate.set_plan_feed(1000.0, 360.0);
    }
    rig.samples(60);
    rig.mirror = false;
    // The output's feedback, repeated unchanged: it keeps the output present (not
    // `output-lost`) without costing a feedback judgement inside the measured call.
    rig.gate.on_feedback(&present(rig.now), rig.now);
    let base = rig.stream.next(rig.now);
    let wave = Wave {
        base,
        k: 0,
        now: rig.now,
        speed_mm_s,
        amplitude_mm: 2.0,
        jaw_too,
    };
    (rig, wave)
}

/// Feedback that says only "the output is there" (no pose to judge).
pub fn present(now: u64) -> Feedback {
    Feedback {
        status: OutputStatus::Ok.code(),
        t_feedback_ns: now,
        ..Feedback::default()
    }
}

/// The output's presence noted (every fifth sample, 10 ms: the output answers every
/// command), as the process does before the targets.
pub fn note_output(rig: &mut Rig, wave: &Wave, now: u64) {
    if wave.k.is_multiple_of(5) {
        rig.gate.on_feedback(&present(now), now);
    }
}

/// The gate's call per sample: the target, and the output's presence noted first.
pub fn step(rig: &mut Rig, wave: &mut Wave) -> Decision {
    let (t, now) = wave.next();
    note_output(rig, wave, now);
    rig.gate.on_target(black_box(&t), now)
}
