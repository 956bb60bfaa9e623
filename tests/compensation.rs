//! The latency compensation on the real set (docs/tracking.md): against the simulated RC8 in
//! variable mode, with the jaw's sudden jerk (8 mm in 50 ms at 3 s), the recording shows
//! every predicted target within the configured bound of the measured one, the bound
//! reached (and flagged) during the jerk, and the gate holding on the jaw's motion as it
//! does without compensation.

use std::time::Duration;

use dynreg_kinematics::pose::{self, rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{CompensationFlags, GateState, ProcessKind, Reasons, TargetFlags};
use dynreg_recording::read::Recording;
use dynreg_system_tests::Set;

/// The bound the test configures: tighter than shipped, so the jerk reaches it.
const MAX_DISTANCE_MM: f64 = 0.2;
const MAX_ANGLE_DEG: f64 = 0.2;
const MAX_HORIZON_MS: f64 = 20.0;

/// The configuration with compensation on and the test's bounds.
fn with_compensation(text: String) -> String {
    let section = format!(
        "[registration.compensation]\nenabled = true\nmax_distance_mm = {MAX_DISTANCE_MM}\n\
         max_angle_deg = {MAX_ANGLE_DEG}\nmax_horizon_ms = {MAX_HORIZON_MS}\n"
    );
    // Whatever the shipped file says in its own section is replaced by the test's.
    let text = match text.find("[registration.compensation]") {
        Some(start) => {
            let rest = &text[start + 1..];
            let end = rest.find("\n[").map_or(text.len(), |i| start + 1 + i + 1);
            format!("{}{}", &text[..start], &text[end..])
        }
        None => text,
    };
    format!("{text}\n{section}")
}

#[test]
fn predicted_targets_stay_bounded_and_a_jerk_still_holds_the_gate() {
    let mut set = Set::new("comp", with_compensation);
    set.start_closed_loop(&["--source", "sim", "--profile", "jerk"]);
    set.register();
    set.arm();
    // Past the jerk at 3 s and the hold's 300 ms settling: 5 s of commands after arming.
    set.wait_for_samples(ProcessKind::Output, 2500, Duration::from_secs(60));
    set.stop_all();

    let rec = Recording::read(&set.path("recording.mcap")).expect("recording");
    let registered: Vec<_> = rec
        .targets
        .iter()
        .map(|s| &s.payload)
        .filter(|t| TargetFlags(t.flags).contains(TargetFlags::REGISTERED))
        .collect();
    let predicted: Vec<_> = registered
        .iter()
        .filter(|t| CompensationFlags(t.compensation).contains(CompensationFlags::PREDICTED))
        .collect();
    assert!(
        predicted.len() > 1000,
        "only {} of {} registered targets were predicted",
        predicted.len(),
        registered.len()
    );
    let mut clamped = 0;
    let mut worst = (0.0f64, 0.0f64);
    for t in &registered {
        let flags = CompensationFlags(t.compensation);
        assert!(
            flags.contains(CompensationFlags::ON),
            "seq {}",
            t.header.seq
        );
        let p = pose::from_rows(&t.T_D0_D6).expect("a predicted pose");
        let m = pose::from_rows(&t.T_D0_D6_measured).expect("a measured pose");
        let (d, a) = (
            translation_distance_mm(&p, &m),
            rotation_distance_rad(&p, &m),
        );
        worst = (worst.0.max(d), worst.1.max(a));
        assert!(
            d <= MAX_DISTANCE_MM + 1e-6 && a <= MAX_ANGLE_DEG.to_radians() + 1e-9,
            "seq {}: {d:.4} mm / {:.4}° from the measured target",
            t.header.seq,
            a.to_degrees()
        );
        assert!(
            f64::from(t.horizon_us) <= MAX_HORIZON_MS * 1000.0,
            "seq {}: horizon {} µs",
            t.header.seq,
            t.horizon_us
        );
        if flags.contains(CompensationFlags::DISTANCE_CLAMPED) {
            clamped += 1;
        }
    }
    println!(
        "{} predicted targets, worst offset {:.3} mm / {:.3}°, {clamped} clamped",
        predicted.len(),
        worst.0,
        worst.1.to_degrees()
    );
    // The horizon the whole predictions reached (pipeline, gate limiter and robot), for the
    // record.
    let mut whole: Vec<u32> = predicted
        .iter()
        .filter(|t| !CompensationFlags(t.compensation).contains(CompensationFlags::FADED))
        .map(|t| t.horizon_us)
        .collect();
    whole.sort_unstable();
    if let Some(median) = whole.get(whole.len() / 2) {
        println!(
            "horizon of {} whole predictions: median {median} µs, last {} µs",
            whole.len(),
            predicted.last().map_or(0, |t| t.horizon_us)
        );
    }
    // The jerk (160 mm/s, predicted 9 ms ahead) would lead by more than the bound.
    assert!(clamped > 0, "the jerk never reached the bound");

    // The gate saw the jaw's measured motion and held on it, as it does uncompensated.
    let commands: Vec<_> = rec.commands.iter().map(|s| &s.payload).collect();
    let tracked = commands
        .iter()
        .position(|c| c.state == GateState::Tracking.code())
        .expect("the gate never tracked");
    let hold = commands[tracked..]
        .iter()
        .find(|c| {
            c.state == GateState::Holding.code() && Reasons(c.reasons).contains(Reasons::JAW_MOTION)
        })
        .expect("the jerk did not hold the gate");
    // The jaw's own measured motion started it: the targets' T_D0_implant moved then.
    let at = registered
        .iter()
        .position(|t| t.header.seq == hold.header.seq)
        .expect("the hold's target");
    let jaw = |i: usize| pose::from_rows(&registered[i].T_D0_implant).unwrap();
    let moved = translation_distance_mm(&jaw(at.saturating_sub(50)), &jaw(at));
    assert!(
        moved > 1.0,
        "the jaw moved only {moved:.3} mm before the hold"
    );
}

/// The tremor profile (0.2 mm at about 10 Hz, above the filter's bandwidth): the whole
/// prediction would make the drill tip worse (docs/tracking.md), so the compensation backs
/// off by itself. Judged on the samples' own stamps, not the host's timing: two seconds of
/// samples after the registration, the targets are flagged `faded` and published as measured.
#[test]
fn a_tremor_fades_the_prediction_by_itself() {
    let mut set = Set::new("comp-tremor", with_compensation);
    set.start_closed_loop(&["--source", "sim", "--profile", "tremor"]);
    set.register();
    set.arm();
    // 5 s of commands after arming.
    set.wait_for_samples(ProcessKind::Output, 2500, Duration::from_secs(60));
    set.stop_all();

    let rec = Recording::read(&set.path("recording.mcap")).expect("recording");
    let registered: Vec<_> = rec
        .targets
        .iter()
        .map(|s| &s.payload)
        .filter(|t| TargetFlags(t.flags).contains(TargetFlags::REGISTERED))
        .collect();
    let first = registered.first().expect("no registered target");
    let from = first.header.timeline.t_sample_ns + 2_000_000_000;
    let late: Vec<_> = registered
        .iter()
        .filter(|t| {
            t.header.timeline.t_sample_ns >= from && t.header.session == first.header.session
        })
        .collect();
    assert!(late.len() > 1000, "only {} targets after 2 s", late.len());
    let faded = late
        .iter()
        .filter(|t| CompensationFlags(t.compensation).contains(CompensationFlags::FADED))
        .count();
    let as_measured = late
        .iter()
        .filter(|t| {
            let p = pose::from_rows(&t.T_D0_D6).expect("a pose");
            let m = pose::from_rows(&t.T_D0_D6_measured).expect("a pose");
            translation_distance_mm(&p, &m) < 1e-3
        })
        .count();
    println!(
        "{} targets after 2 s: {faded} faded, {as_measured} published as measured",
        late.len()
    );
    assert!(
        faded * 100 >= late.len() * 95,
        "{faded} of {} targets faded",
        late.len()
    );
    assert!(
        as_measured * 100 >= late.len() * 90,
        "{as_measured} of {} targets published as measured",
        late.len()
    );
}
