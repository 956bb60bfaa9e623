//! Writes the fuzz seed corpora from the MicroScribe emulator: what a real session reads.
//!
//! `cargo run -p dynreg-hci --example fuzz_seeds` (from anywhere) rewrites
//! `services/hci/fuzz/corpus/decode/` (byte streams for `fuzz_decode`) and
//! `services/hci/fuzz/corpus/session/` (scripts for `fuzz_session`: a plan byte, then the
//! driver's reads as length-prefixed chunks). tests/fuzz_corpus.rs holds the expected outcome
//! of each seed; regenerate only with a reason, and update that table.

use std::path::{Path, PathBuf};
use std::time::Duration;

use dynreg_hci::protocol::{BEGIN, IMMC, RespondToMotion, cmd};
use dynreg_hci::{DataRequest, HciError, Microscribe, Timeouts, Transport};
use dynreg_microscribe_emu::{ArmSpec, Emulator, Faults, MemoryTransport, StillPose};

fn pose() -> [f64; 7] {
    [0.5, -1.0, 2.0, -0.25, 0.125, 0.0, 0.0]
}

fn emulator(spec: ArmSpec, faults: Faults) -> Emulator {
    Emulator::new(spec, Box::new(StillPose(pose())), faults)
}

/// A session on the emulator's virtual clock: opened, then the host's bytes at their times.
fn virtual_stream(faults: Faults, steps: &[(&[u8], Duration)]) -> Vec<u8> {
    let mut emu = emulator(ArmSpec::microscribe_3dx(), faults);
    let mut sink = Vec::new();
    emu.receive(IMMC, Duration::ZERO, &mut sink);
    emu.receive(BEGIN, Duration::ZERO, &mut sink);
    let mut out = Vec::new();
    for (bytes, at) in steps {
        emu.poll(*at, &mut out);
        emu.receive(bytes, *at, &mut out);
    }
    out
}

/// `packets` streamed packets of 0x23 (the echo of 0xCF first), one per 2-tick delay.
fn streaming(faults: Faults, packets: u32) -> Vec<u8> {
    let motion = RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, 2);
    let delay = Duration::from_nanos(2 * 1_111_111);
    let mut emu = emulator(ArmSpec::microscribe_3dx(), faults);
    let mut sink = Vec::new();
    emu.receive(IMMC, Duration::ZERO, &mut sink);
    emu.receive(BEGIN, Duration::ZERO, &mut sink);
    let mut out = Vec::new();
    emu.receive(&motion.to_command(), Duration::ZERO, &mut out);
    for k in 1..=packets {
        emu.poll(delay * k, &mut out);
    }
    out
}

/// Every data request layout, polled once (bit 4 has no meaning and stays clear).
fn every_layout() -> Vec<u8> {
    let requests: Vec<[u8; 1]> = (0u8..0x40).filter(|b| b & 0x10 == 0).map(|b| [b]).collect();
    let steps: Vec<(&[u8], Duration)> = requests
        .iter()
        .enumerate()
        .map(|(i, r)| (&r[..], Duration::from_millis(3 * i as u64)))
        .collect();
    virtual_stream(Faults::default(), &steps)
}

/// What the driver reads while connecting (the configuration replies, echoes included).
fn connect_replies() -> Vec<u8> {
    let mut steps: Vec<Vec<u8>> = cmd::STRINGS.iter().map(|&c| vec![c]).collect();
    steps.push(vec![cmd::GET_PHYSICAL_PARAMETERS]);
    steps.push(vec![cmd::GET_EXTENDED_PHYSICAL_PARAMETERS]);
    steps.push(vec![cmd::GET_MAX_FIELD_VALUES]);
    steps.push(vec![cmd::INSERT_MARKER, 0x5A]);
    let steps: Vec<(&[u8], Duration)> = steps.iter().map(|s| (&s[..], Duration::ZERO)).collect();
    virtual_stream(Faults::default(), &steps)
}

/// The emulator behind a link that keeps every read the driver made.
struct Capture {
    inner: MemoryTransport,
    reads: Vec<Vec<u8>>,
}

impl Transport for Capture {
    fn set_baud(&mut self, baud: u32) -> Result<(), HciError> {
        self.inner.set_baud(baud)
    }
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), HciError> {
        self.inner.write_all(bytes)
    }
    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, HciError> {
        let n = self.inner.read_some(buf, timeout)?;
        self.reads.push(buf[..n].to_vec());
        Ok(n)
    }
    fn clear_input(&mut self) -> Result<(), HciError> {
        self.inner.clear_input()
    }
}

/// Runs `plan` (see `dynreg_hci::fuzz_session`) against the emulator and returns the script.
fn session(spec: ArmSpec, faults: Faults, plan: u8) -> Result<Vec<u8>, HciError> {
    let link = Capture {
        inner: MemoryTransport::new(emulator(spec, faults)),
        reads: Vec::new(),
    };
    let timeouts = Timeouts {
        echo: Duration::from_millis(50),
        tries_per_baud: 1,
        reply: Duration::from_millis(200),
        settle: Duration::ZERO,
    };
    let mut arm = Microscribe::connect_with(link, &[115_200], &timeouts)?;
    let wait = Duration::from_millis(200);
    if plan & 0x40 != 0 {
        arm.request_sample(DataRequest::TIMESTAMPED_SIX, wait)?;
    }
    arm.start_streaming(Duration::from_millis(2))?;
    for _ in 0..(plan & 0x3F) {
        arm.next_sample(wait)?;
    }
    if plan & 0x80 != 0 {
        arm.stop_streaming()?;
        arm.request_sample(DataRequest::TIMESTAMPED_SIX, wait)?;
    }
    let reads = arm.into_transport().reads;
    let mut script = vec![plan];
    for read in reads {
        // a timed-out read is an empty chunk; a read over 255 bytes takes several chunks
        if read.is_empty() {
            script.push(0);
        }
        for chunk in read.chunks(255) {
            script.push(chunk.len() as u8);
            script.extend_from_slice(chunk);
        }
    }
    Ok(script)
}

fn standard_arm() -> ArmSpec {
    ArmSpec::from_table(
        &[
            (0.0, 0.0, 200.0),
            (1.5, 25.0, -20.0),
            (0.0, 260.0, 0.0),
            (1.5, 13.0, 230.0),
            (-1.5, -10.0, 8.0),
            (-1.5, 10.0, -130.0),
        ],
        None,
        [16384, 16384, 8192, 4096, 4096, 4096],
    )
    .expect("the standard arm's table fits the wire")
}

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    println!("{:>6} bytes  {}", bytes.len(), path.display());
}

fn main() -> Result<(), HciError> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let decode = root.join("decode");
    let session_dir = root.join("session");
    for d in [&decode, &session_dir] {
        std::fs::create_dir_all(d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
    }

    write(&decode, "stream_3dx_20", &streaming(Faults::default(), 20));
    let garbage = Faults {
        garbage_every: Some(3),
        ..Faults::default()
    };
    write(&decode, "stream_garbage_every_3", &streaming(garbage, 20));
    let drops = Faults {
        drop_every: Some(37),
        ..Faults::default()
    };
    write(&decode, "stream_drop_every_37", &streaming(drops, 20));
    write(&decode, "every_layout_polled", &every_layout());
    write(&decode, "connect_replies", &connect_replies());

    write(
        &session_dir,
        "3dx_stream_20",
        &session(ArmSpec::microscribe_3dx(), Faults::default(), 20)?,
    );
    write(
        &session_dir,
        "3dx_poll_stream_stop_poll",
        &session(ArmSpec::microscribe_3dx(), Faults::default(), 0xC0 | 5)?,
    );
    write(
        &session_dir,
        "standard_arm_stream_8",
        &session(standard_arm(), Faults::default(), 8)?,
    );
    write(
        &session_dir,
        "3dx_garbage_stream_12",
        &session(ArmSpec::microscribe_3dx(), garbage, 12)?,
    );
    Ok(())
}
