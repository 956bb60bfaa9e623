//! The whole set against the simulated RC8 over real b-CAP/TCP: the robot follows the jaw in
//! `variable` mode (the paper's P0 loop) and in `slave` mode (slvMove every 8 ms).

use std::time::Duration;

use dynreg_analysis::tracking::Tracking;
use dynreg_messages::ProcessKind;
use dynreg_recording::read::Recording;
use dynreg_system_tests::Set;

/// Runs slow-drift for `seconds` with the output in `mode`; returns (rms, max) tracking error
/// of the robot's reported pose against the target, mm, after the first second.
fn run(mode: &str, seconds: u64) -> (f64, f64) {
    let mut set = Set::new(&format!("cl{mode}"), |t| t);
    // A slave-mode cell runs no `MOVE P, P0` program (as `dynreg up` starts it).
    let address = set.start_sim_rc8(if mode == "slave" {
        &["--no-program"]
    } else {
        &[]
    });
    let recording = set.path("recording.mcap").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    set.start_kind(
        ProcessKind::Output,
        &["--mode", mode, "--address", &address],
    );
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &[]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "slow-drift"],
    );
    set.register();
    set.arm();
    // `seconds` of 500 Hz commands reached the output after arming.
    set.wait_for_samples(
        ProcessKind::Output,
        seconds * 500,
        Duration::from_secs(10 + 5 * seconds),
    );
    set.stop_all();

    let recording = Recording::read(&set.path("recording.mcap")).expect("recording");
    let (tracking, warning) = Tracking::from_recording(&recording);
    assert!(warning.is_none(), "{warning:?}");
    assert!(
        !tracking.actual.is_empty(),
        "no robot pose was read back in {mode} mode"
    );
    // The simulation's truth reached the recording: the true jaw after every sample, the
    // arm's own pose every 2 ms; the error against it is the tracking's own.
    assert!(
        tracking.true_target.len() > 1000 && tracking.true_actual.len() > 1000,
        "truth: {} jaw, {} arm points",
        tracking.true_target.len(),
        tracking.true_actual.len()
    );
    let truth = dynreg_analysis::tracking::rms_max(&tracking.truth_error_mm(0.1))
        .expect("an error against the truth");
    println!(
        "{mode}: against the truth rms {:.3} mm, max {:.3} mm",
        truth.0, truth.1
    );
    assert!(truth.0 < 2.0, "against the truth: rms {:.3} mm", truth.0);
    let errors: Vec<f64> = tracking
        .error_mm(0.1)
        .into_iter()
        .filter(|(t, _)| *t > 1.0)
        .map(|(_, e)| e)
        .collect();
    assert!(errors.len() > 100, "only {} tracking points", errors.len());
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().cloned().fold(0.0, f64::max);
    println!(
        "{mode}: tracking error rms {rms:.3} mm, max {max:.3} mm over {} points",
        errors.len()
    );
    (rms, max)
}

#[test]
fn variable_mode_follows_the_jaw_through_the_simulated_controller() {
    let (rms, max) = run("variable", 4);
    // The arm runs at 50 % speed with a servo delay: it trails the 2 mm/s drift a little.
    assert!(rms < 2.0 && max < 5.0, "rms {rms:.3} mm, max {max:.3} mm");
}

#[test]
fn slave_mode_follows_the_jaw_through_the_simulated_controller() {
    let (rms, max) = run("slave", 4);
    // Slave mode sends the newest command every 8 ms: the arm trails by up to a cycle more.
    assert!(rms < 2.0 && max < 10.0, "rms {rms:.3} mm, max {max:.3} mm");
}
