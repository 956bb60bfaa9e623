//! The acquisition's per-sample path allocates nothing in steady state: the simulated source
//! (the motion solve, the encoder counts, the truth), the MicroScribe driver reading its
//! stream over a real pty (the frame parser), and the source handing a streamed sample on.
//! The counting allocator counts the calling thread only (the emulator runs on its own).

use std::f64::consts::TAU;
use std::path::Path;
use std::time::Duration;

use dynreg_acquisition::SampleSource;
use dynreg_acquisition::microscribe::{MicroscribeOptions, MicroscribeSource};
use dynreg_acquisition::sim::SimSource;
use dynreg_config::CellConfig;
use dynreg_hci::protocol::STANDARD_BAUDS;
use dynreg_hci::{Microscribe, Timeouts};
use dynreg_messages::SampleQuality;
use dynreg_microscribe_emu::pty::{PtyOptions, RunningEmulator};
use dynreg_microscribe_emu::{ArmSpec, Emulator, Faults, N_ANGLES};
use dynreg_motion::{JointGenerator, Profile};
use dynreg_testkit::alloc::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn moving(t: f64) -> [f64; N_ANGLES] {
    [
        0.3 * (TAU * t).sin(),
        0.5,
        -0.7,
        0.2 * (TAU * 0.5 * t).cos(),
        0.1,
        0.0,
        0.0,
    ]
}

/// The simulated source's sample (the joint solve, `JointGenerator::joints_at`, in matrices
/// kept between samples) and its truth (made from the exact joints with every sample)
/// allocate nothing.
#[test]
fn the_simulated_source_allocates_nothing_per_sample() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let config = CellConfig::load(&dir.join("dynreg.toml")).unwrap();
    let profile = Profile::load(&dir.join("profiles/sinusoid.toml")).unwrap();
    let generator = JointGenerator::for_cell(&config, profile).unwrap();
    // 4 kHz: the fastest period the configuration allows, so the count covers many samples.
    let mut source = SimSource::new(generator, 250_000)
        .with_truth(config.cell.T_D0_M0.pose(), config.cell.T_M6_implant.pose());
    for _ in 0..200 {
        source.next_sample().unwrap().unwrap();
        source.truth().unwrap();
    }
    let (mut in_truth, mut in_sample) = (0, 0);
    let mut last = 0;
    for _ in 0..2000 {
        let before = allocations();
        let s = source.next_sample().unwrap().unwrap();
        let mid = allocations();
        let t = source.truth().unwrap();
        in_truth += allocations() - mid;
        in_sample += mid - before;
        let t_sample = s.header.timeline.t_sample_ns;
        assert!(t_sample > last && t.t_true_ns <= t_sample);
        last = t_sample;
    }
    assert_eq!(in_sample, 0, "2000 samples allocated {in_sample} times");
    assert_eq!(in_truth, 0, "2000 truths allocated {in_truth} times");
}

fn emulator() -> RunningEmulator {
    let emu = Emulator::new(
        ArmSpec::microscribe_3dx(),
        Box::new(moving),
        Faults::default(),
    );
    RunningEmulator::spawn(emu, PtyOptions::default()).expect("emulator")
}

#[test]
fn the_microscribe_driver_reads_its_stream_without_allocating() {
    let running = emulator();
    let device = running.device().expect("device");
    let mut arm = Microscribe::connect(
        device.to_str().unwrap(),
        &STANDARD_BAUDS,
        &Timeouts::default(),
    )
    .expect("connect");
    arm.start_streaming(Duration::from_millis(1))
        .expect("stream");
    let read = |arm: &mut Microscribe| {
        let s = arm.next_sample(Duration::from_millis(500)).expect("sample");
        assert!(!s.resynced && s.n_angles >= 5, "{s:?}");
        s.t_complete_ns
    };
    for _ in 0..100 {
        read(&mut arm);
    }
    let before = allocations();
    let mut last = 0;
    for _ in 0..500 {
        // Packets read in one burst share their completion time.
        let t = read(&mut arm);
        assert!(t >= last);
        last = t;
    }
    let allocated = allocations() - before;
    let _ = arm.end();
    running.stop().expect("stop");
    assert_eq!(
        allocated, 0,
        "500 streamed packets allocated {allocated} times"
    );
}

#[test]
fn the_microscribe_source_hands_samples_on_without_allocating() {
    let running = emulator();
    let device = running.device().expect("device");
    let mut options = MicroscribeOptions::new(device.to_str().unwrap());
    options.period = Duration::from_millis(1);
    let mut source = MicroscribeSource::open(options).expect("open");
    for _ in 0..100 {
        source.next_sample().unwrap().unwrap();
    }
    let before = allocations();
    let mut fresh = 0;
    for _ in 0..500 {
        let s = source.next_sample().unwrap().unwrap();
        fresh += usize::from(!SampleQuality(s.quality).contains(SampleQuality::DEVICE_STALE));
    }
    let allocated = allocations() - before;
    drop(source);
    running.stop().expect("stop");
    assert!(fresh > 450, "{fresh} fresh of 500");
    assert_eq!(
        allocated, 0,
        "500 samples allocated {allocated} times on the reading thread"
    );
}
