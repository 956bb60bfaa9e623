//! Sample stamps and quality: a stamp that is zero, from the future or going backwards is an
//! invalid value, never fresh and never fed to the jaw-motion monitor; a repeated reading is
//! not fresh (the stale-input hold comes `hold_after_ms` after the last new one); a sample
//! flagged device-stale, resynced or out-of-range holds (`degraded-sample`) and is not fresh.

mod common;

use common::*;
use dynreg_messages::{GateState, Reasons, SampleQuality};
use dynreg_safety::gate::{InvalidInput, MAX_FUTURE_STAMP_NS};

#[test]
fn bad_stamps_are_invalid_values_naming_the_stamp() {
    let mut rig = Rig::tracking(&config());
    let prev_stamp = rig.now - rig.stream.age_ns;

    let mut t = rig.stream.next(rig.now + PERIOD);
    t.header.timeline.t_sample_ns = 0;
    let d = rig.send(&t);
    assert!(d.reasons().contains(Reasons::INVALID_VALUE));
    assert_eq!(rig.gate.last_invalid(), Some(InvalidInput::ZeroStamp));

    let mut t = rig.stream.next(rig.now + PERIOD);
    t.header.timeline.t_sample_ns = rig.now + PERIOD + MAX_FUTURE_STAMP_NS + 1;
    let d = rig.send(&t);
    assert!(d.reasons().contains(Reasons::INVALID_VALUE));
    assert_eq!(
        rig.gate.last_invalid(),
        Some(InvalidInput::FutureStamp {
            ahead_ns: MAX_FUTURE_STAMP_NS + 1
        })
    );

    let mut t = rig.stream.next(rig.now + PERIOD);
    t.header.timeline.t_sample_ns = prev_stamp - 1;
    let d = rig.send(&t);
    assert!(d.reasons().contains(Reasons::INVALID_VALUE));
    assert_eq!(
        rig.gate.last_invalid(),
        Some(InvalidInput::StampBackwards {
            previous: prev_stamp,
            stamp: prev_stamp - 1
        })
    );
    // Three periods without a fresh reading: the first good sample re-establishes freshness
    // (still stale-input), the next tracks.
    assert!(rig.sample().reasons().contains(Reasons::STALE_INPUT));
    assert_eq!(rig.sample().state(), GateState::Tracking);
}

#[test]
fn future_stamps_are_never_fresh_and_end_in_a_stale_fault() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    let last_fresh = rig.now;
    let mut first_stale = None;
    for _ in 0..60 {
        let mut t = rig.stream.next(rig.now + PERIOD);
        t.header.timeline.t_sample_ns = rig.now + PERIOD + 10 * MS;
        let d = rig.send(&t);
        assert_ne!(d.state(), GateState::Tracking);
        if d.reasons().contains(Reasons::STALE_INPUT) {
            first_stale.get_or_insert(rig.now - last_fresh);
        }
    }
    assert_eq!(first_stale, Some((cfg.hold_after_ms * 1e6) as u64));
    assert_eq!(rig.state(), GateState::Faulted);
    assert!(rig.gate.fault_reasons().contains(Reasons::STALE_FAULT));
}

#[test]
fn a_future_stamp_does_not_freeze_the_jaw_motion_monitor() {
    let mut rig = Rig::tracking(&config());
    // One sample claims to be read a second from now ...
    let mut t = rig.stream.next(rig.now + PERIOD);
    t.header.timeline.t_sample_ns = rig.now + PERIOD + 1_000 * MS;
    rig.send(&t);
    rig.samples(3);
    assert_eq!(rig.state(), GateState::Tracking);
    // ... and fast jaw motion right after is still seen (a frozen window would miss it).
    let held = (1..=20).find(|_| {
        rig.move_jaw([60.0, 0.0, 0.0], 1)
            .reasons()
            .contains(Reasons::JAW_MOTION)
    });
    assert!(
        held.is_some_and(|k| k <= 8),
        "jaw motion seen after {held:?}"
    );
}

#[test]
fn repeated_readings_hold_hold_after_ms_after_the_last_new_one() {
    let cfg = config();
    let mut rig = Rig::tracking(&cfg);
    rig.move_jaw([5.0, 0.0, 0.0], 10);
    let last = rig.last.expect("a decision").command.header;
    let last_new_at = rig.now;
    let stamp = last.timeline.t_sample_ns;
    // The source repeats the last reading (same stamp, new seq), unflagged.
    let mut first_hold = None;
    for _ in 0..10 {
        let mut t = rig.stream.next(rig.now + PERIOD);
        t.header.timeline.t_sample_ns = stamp;
        let d = rig.send(&t);
        if d.state() == GateState::Holding {
            assert!(
                d.reasons().contains(Reasons::STALE_INPUT),
                "{}",
                d.reasons()
            );
            first_hold.get_or_insert(rig.now - last_new_at);
        } else {
            // Until then it tracks toward the last new reading, never beyond it.
            assert_eq!(d.state(), GateState::Tracking);
        }
    }
    assert_eq!(first_hold, Some((cfg.hold_after_ms * 1e6) as u64));
    assert_eq!(rig.gate.input_age_ns(rig.now), rig.now - last_new_at);
    // New readings again: tracking resumes once the jaw speed is measurable.
    rig.samples(4);
    assert_eq!(rig.state(), GateState::Tracking, "{}", rig.reasons());
}

#[test]
fn every_degraded_quality_holds_and_is_not_fresh() {
    let cfg = config();
    for flag in [
        SampleQuality::DEVICE_STALE,
        SampleQuality::RESYNCED,
        SampleQuality::OUT_OF_RANGE,
    ] {
        let mut rig = Rig::tracking(&cfg);
        let last_fresh = rig.now;
        for k in 0..60 {
            let mut t = rig.stream.next(rig.now + PERIOD);
            t.quality = flag.bits();
            let d = rig.send(&t);
            if k == 0 {
                assert_eq!(d.state(), GateState::Holding, "{flag}");
                assert!(d.reasons().contains(Reasons::DEGRADED_SAMPLE), "{flag}");
            }
            assert!(d.state() != GateState::Tracking, "{flag}");
        }
        // Never fresh: a device that only sends degraded samples ends in a stale fault.
        assert_eq!(rig.gate.input_age_ns(rig.now), rig.now - last_fresh);
        assert_eq!(rig.state(), GateState::Faulted, "{flag}");
        assert!(rig.gate.fault_reasons().contains(Reasons::STALE_FAULT));
    }
}

#[test]
fn a_degraded_sample_never_reaches_the_continuity_checks_or_the_jaw_monitor() {
    let mut rig = Rig::tracking(&config());
    rig.samples(10);
    // An out-of-range packet: wild joints and a jaw 30 mm off.
    let mut wild = rig.stream.clone();
    wild.translate([30.0, 0.0, 0.0]);
    wild.q_offset[0] = 1.0;
    let mut t = wild.next(rig.now + PERIOD);
    t.quality = SampleQuality::OUT_OF_RANGE.bits();
    rig.stream.seq = wild.seq;
    let d = rig.send(&t);
    assert_eq!(d.state(), GateState::Holding);
    // The next good samples continue from the last good one: no encoder-jump, no
    // step-limit, no jaw motion.
    let d = rig.sample();
    assert_eq!(d.state(), GateState::Tracking, "{}", d.reasons());
    rig.samples(20);
    assert_eq!(rig.state(), GateState::Tracking, "{}", rig.reasons());
    assert!(!rig.log.iter().any(|d| {
        d.reasons()
            .intersects(Reasons::JAW_MOTION | Reasons::STEP_LIMIT)
    }));
}
