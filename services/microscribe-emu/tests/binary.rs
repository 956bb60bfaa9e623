//! The built `dynreg-microscribe-emu` binary: the config's digitizer table and a motion
//! profile, served on a pty whose path is the first line of stdout; unplug behind --link.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use dynreg_acquisition::SampleSource;
use dynreg_acquisition::microscribe::{MicroscribeOptions, MicroscribeSource};
use dynreg_config::CellConfig;
use dynreg_hci::protocol::{ANGLE_UNIT_RAD, LENGTH_UNIT_MM};
use dynreg_messages::ModelOrigin;
use dynreg_messages::SampleQuality;
use dynreg_messages::model::chain_from_model;
use dynreg_motion::{JointGenerator, Profile};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The child and a channel of its stdout lines.
fn start(extra: &[&str]) -> (Child, mpsc::Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dynreg-microscribe-emu"))
        .arg("--config")
        .arg(repo().join("config/dynreg.toml"))
        .arg("--profile")
        .arg(repo().join("config/profiles/sinusoid.toml"))
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the emulator");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, rx)
}

fn device_line(rx: &mpsc::Receiver<String>) -> String {
    let line = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("a first line");
    line.strip_prefix("device ")
        .expect("`device PATH`")
        .to_owned()
}

#[test]
fn serves_the_configured_arm_moved_by_a_profile() {
    let (mut child, rx) = start(&[]);
    let device = device_line(&rx);
    assert!(device.starts_with("/dev/pts/"), "{device}");
    let cell = CellConfig::load(&repo().join("config/dynreg.toml")).expect("config");
    let mut options = MicroscribeOptions::from_config(&cell);
    options.port = device;
    let mut source = MicroscribeSource::open(options).expect("open");
    // the table read back equals the configured one within the wire's resolution
    // (the shipped configuration reads the arm's own table: use_arm_parameters = true)
    let model = *source.digitizer_model().expect("the arm's model");
    assert_eq!(model.origin, ModelOrigin::Arm.code());
    assert!(
        model.device.as_str().contains("EMU-0001"),
        "{}",
        model.device
    );
    let arm = chain_from_model(&model).expect("chain");
    for (got, want) in arm.rows().iter().zip(cell.digitizer_chain().rows()) {
        assert!((got.alpha_rad - want.alpha_rad).abs() <= ANGLE_UNIT_RAD / 2.0 + 1e-12);
        assert!((got.a_mm - want.a_mm).abs() <= LENGTH_UNIT_MM / 2.0 + 1e-9);
        assert!((got.d_mm - want.d_mm).abs() <= LENGTH_UNIT_MM / 2.0 + 1e-9);
        assert_eq!(got.beta_rad.is_some(), want.beta_rad.is_some());
        assert_eq!(
            (got.sign, got.theta_offset_rad),
            (want.sign, want.theta_offset_rad)
        );
    }
    let cpr = cell.counts_per_rev();
    assert_eq!(&source.arm_info().counts_per_rev()[..], cpr);
    // the joints follow the profile (noise 0.3 counts: within 3 counts), modulo the winding
    let profile = Profile::load(&repo().join("config/profiles/sinusoid.toml")).expect("profile");
    let mut generator = JointGenerator::new(
        cell.digitizer_chain(),
        cpr,
        cell.T_M6_implant(),
        &cell.digitizer_home_rad(),
        profile,
    )
    .expect("generator");
    let end = Instant::now() + Duration::from_millis(400);
    let mut checked = 0;
    while Instant::now() < end {
        let s = source.next_sample().expect("source").expect("sample");
        if s.quality != 0 {
            continue;
        }
        let truth = generator
            .joints_at(s.device_time_ns as f64 * 1e-9)
            .expect("truth");
        for (i, &cpr_i) in cpr.iter().enumerate().take(6) {
            if cpr_i == 0 {
                assert_eq!(s.q_rad[i], cell.digitizer_home_rad()[i], "fixed joint {i}");
                continue;
            }
            let count = std::f64::consts::TAU / f64::from(cpr_i);
            let turn = 16384.0 * count;
            let d = (s.q_rad[i] - truth.q_rad[i]).rem_euclid(turn);
            assert!(
                d.min(turn - d) <= 3.0 * count,
                "joint {i}: {} counts",
                d.min(turn - d) / count
            );
        }
        checked += 1;
    }
    assert!(checked > 100, "{checked} samples checked");
    drop(source);
    child.kill().expect("kill");
    let _ = child.wait();
}

#[test]
fn unplugging_reopens_behind_the_link() {
    let dir = tempfile::tempdir().expect("tempdir");
    let link = dir.path().join("arm");
    let link_s = link.to_str().expect("utf-8").to_owned();
    let (mut child, rx) = start(&[
        "--link",
        &link_s,
        "--unplug-after-ms",
        "300",
        "--unplug-ms",
        "300",
    ]);
    let _first = device_line(&rx);
    assert!(link.exists(), "the link points at the pty");
    let cell = CellConfig::load(&repo().join("config/dynreg.toml")).expect("config");
    let mut options = MicroscribeOptions::from_config(&cell);
    options.port = link_s.clone();
    options.reconnect_after = Duration::from_millis(100);
    options.backoff_initial = Duration::from_millis(30);
    options.backoff_max = Duration::from_millis(100);
    let mut source = MicroscribeSource::open(options).expect("open");
    let end = Instant::now() + Duration::from_millis(1500);
    let (mut stale, mut reconnected, mut fresh_after) = (0, false, 0);
    while Instant::now() < end {
        let s = source.next_sample().expect("source").expect("sample");
        let q = SampleQuality(s.quality);
        stale += usize::from(q.contains(SampleQuality::DEVICE_STALE));
        if q.contains(SampleQuality::RECONNECTED) {
            reconnected = true;
        } else if reconnected && q.is_empty() {
            fresh_after += 1;
        }
    }
    let second = device_line(&rx);
    assert!(
        second.starts_with("/dev/pts/"),
        "a second `device` line after the replug"
    );
    assert!(
        stale > 0 && reconnected && fresh_after > 100,
        "stale {stale}, fresh after {fresh_after}"
    );
    drop(source);
    child.kill().expect("kill");
    let _ = child.wait();
    assert!(dir.path().read_dir().is_ok());
}
