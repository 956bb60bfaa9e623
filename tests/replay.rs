//! A recording replayed as a new session reproduces the original run's registration targets.

use std::time::Duration;

use dynreg_messages::{ProcessKind, TargetFlags};
use dynreg_recording::read::Recording;
use dynreg_system_tests::Set;

/// Registered targets keyed by the exact digitizer joints they were computed from.
fn registered_targets(path: &std::path::Path) -> Vec<([u64; 8], [f64; 12])> {
    let recording = Recording::read(path).expect("recording");
    recording
        .targets
        .iter()
        .map(|s| &s.payload)
        .filter(|t| TargetFlags(t.flags).contains(TargetFlags::REGISTERED))
        // The measured target: a pure function of the joints and the registration. The
        // compensated one (`T_D0_D6`) depends on the run's timing and feedback as well.
        .map(|t| (t.q_digitizer_rad.map(f64::to_bits), t.T_D0_D6_measured))
        .collect()
}

#[test]
fn a_replayed_recording_reproduces_the_registration_targets() {
    // Both runs share the saved registration and the first recording, kept here (a set's
    // own folder goes with it, and only one set runs at a time).
    let keep = tempfile::tempdir().unwrap();
    let store_arg = keep.path().join("registration.json").display().to_string();
    let first_path = keep.path().join("first.mcap");
    let first = first_path.display().to_string();

    // The original run: simulated motion, registered, recorded.
    let mut original = Set::new("recorig", |t| t);
    original.start_kind(ProcessKind::Recorder, &["--out", &first]);
    // Registration captures against the robot's reported pose: the output reports it on
    // every gate command.
    original.start_kind(ProcessKind::Output, &["--mode", "null"]);
    original.start_kind(ProcessKind::Safety, &[]);
    original.start_kind(ProcessKind::Registration, &["--store", &store_arg]);
    original.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "sinusoid"],
    );
    original.register();
    // Two seconds of registered targets: 1000 samples handled after the capture.
    original.wait_for_samples(ProcessKind::Registration, 1000, Duration::from_secs(20));
    original.stop_all();
    drop(original);
    let before = registered_targets(&first_path);
    assert!(
        before.len() > 500,
        "only {} registered targets",
        before.len()
    );

    // The replay: same registration (the saved one), the recorded joints re-emitted.
    let mut replay = Set::new("recplay", |t| t);
    let second = replay.path("second.mcap").display().to_string();
    replay.start_kind(ProcessKind::Recorder, &["--out", &second]);
    replay.start_kind(ProcessKind::Registration, &["--store", &store_arg]);
    // Their subscribers are open before the first replayed sample is published.
    replay.wait_until_up(
        &[ProcessKind::Recorder, ProcessKind::Registration],
        Duration::from_secs(10),
    );
    replay.start_kind(
        ProcessKind::Acquisition,
        &["--source", "replay", &first, "--speed", "4"],
    );
    // A replay ends by itself (exit code 6, end of input).
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while replay.running("acquisition") && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!replay.running("acquisition"), "the replay did not end");
    // Registration has handled every replayed sample (the recorder drains what it was sent
    // when it stops, last).
    let original_joints = Recording::read(&first_path).unwrap().joints.len();
    replay.wait_for_heartbeat(ProcessKind::Registration, Duration::from_secs(10), |s| {
        s.samples >= original_joints as u64
    });
    replay.stop_all();
    let after = registered_targets(&replay.path("second.mcap"));

    // Every recorded joint sample was replayed, so the registered targets of the original
    // appear again, in order, identical.
    let replay_joints = Recording::read(&replay.path("second.mcap"))
        .unwrap()
        .joints
        .len();
    assert_eq!(
        replay_joints, original_joints,
        "not every sample was replayed"
    );
    // The replayed joints are bit-identical to the recorded ones, so each original target is
    // found by its joints; the saved registration went through JSON, so the targets agree to
    // well below a nanometre rather than to the last bit.
    let replayed: std::collections::HashMap<[u64; 8], [f64; 12]> = after.into_iter().collect();
    let mut matched = 0;
    for (q, wanted) in &before {
        if let Some(got) = replayed.get(q) {
            matched += 1;
            for k in 0..12 {
                assert!(
                    (got[k] - wanted[k]).abs() < 1e-9,
                    "element {k}: {} vs {}",
                    got[k],
                    wanted[k]
                );
            }
        }
    }
    assert!(
        matched + 5 >= before.len(),
        "only {matched} of {} original targets were reproduced",
        before.len()
    );
}
