//! The MicroScribe source's bounded hand-over: a process that stops reading for longer than
//! the channel holds (about 2 s of the stream) fills it, and the source still stops at once
//! when dropped, and reads on where it was when it resumes.

use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use dynreg_acquisition::SampleSource;
use dynreg_acquisition::microscribe::{MicroscribeOptions, MicroscribeSource};
use dynreg_microscribe_emu::pty::{PtyOptions, RunningEmulator};
use dynreg_microscribe_emu::{ArmSpec, Emulator, Faults, N_ANGLES};

fn moving(t: f64) -> [f64; N_ANGLES] {
    [0.3 * (TAU * t).sin(), 0.5, -0.7, 0.2, 0.1, 0.0, 0.0]
}

#[test]
fn a_source_left_unread_past_its_buffer_resumes_and_stops_at_once() {
    let emu = Emulator::new(
        ArmSpec::microscribe_3dx(),
        Box::new(moving),
        Faults::default(),
    );
    let running = RunningEmulator::spawn(emu, PtyOptions::default()).expect("emulator");
    let device = running.device().expect("device");
    let mut options = MicroscribeOptions::new(device.to_str().unwrap());
    options.period = Duration::from_millis(1);
    let mut source = MicroscribeSource::open(options).expect("open");
    let first = source.next_sample().unwrap().unwrap();
    // Unread for longer than the channel holds: the reader waits on it, full.
    std::thread::sleep(Duration::from_millis(3000));
    let mut last = first.header.timeline.t_sample_ns;
    for _ in 0..100 {
        let s = source.next_sample().unwrap().unwrap();
        assert!(s.header.timeline.t_sample_ns >= last, "in order");
        last = s.header.timeline.t_sample_ns;
    }
    // Full again, then dropped: the reader is released and ends.
    std::thread::sleep(Duration::from_millis(3000));
    let t = Instant::now();
    drop(source);
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "the source took {:?} to stop",
        t.elapsed()
    );
    running.stop().expect("stop");
}
