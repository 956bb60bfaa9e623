//! `Gate::warm_up` keeps nothing: a gate warmed up before every target decides exactly as
//! one that is not, through tracking, the limiter, a jump, an unreachable target and NaN.

mod common;

use common::*;
use dynreg_messages::GateState;

#[test]
fn warming_up_changes_no_decision() {
    let mut plain = Rig::tracking(&config());
    let mut warmed = Rig::tracking(&config());
    assert_eq!(plain.last, warmed.last);
    let mut bad_targets = 0;
    for k in 0..400u64 {
        // Drift, then faster than the speed limit, then a jump, far out of reach, a NaN.
        match k {
            0..100 => plain.stream.translate([0.01, 0.0, 0.0]),
            100..200 => plain.stream.translate([0.2, 0.05, 0.0]),
            250 => plain.stream.translate([3.0, 0.0, 0.0]),
            300 => plain.stream.translate([5000.0, 0.0, 0.0]),
            301 => plain.stream.translate([-5000.0, 0.0, 0.0]),
            _ => {}
        }
        warmed.stream.implant = plain.stream.implant;
        let mut a = plain.stream.next(plain.now + PERIOD);
        let mut b = warmed.stream.next(warmed.now + PERIOD);
        if k == 350 {
            a.T_D0_D6[3] = f64::NAN;
            b.T_D0_D6[3] = f64::NAN;
            bad_targets += 1;
        }
        assert!(warmed.gate.warm_up());
        let (da, db) = (plain.send(&a), warmed.send(&b));
        assert_eq!(da, db, "sample {k}");
    }
    assert_eq!(bad_targets, 1);
    assert!(plain.log.iter().any(|d| d.state() == GateState::Tracking));
    assert!(plain.log.iter().any(|d| d.state() != GateState::Tracking));
}

#[test]
fn warming_up_before_any_target_does_nothing() {
    let g = gate(&config());
    assert!(!g.warm_up());
}
