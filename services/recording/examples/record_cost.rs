//! The CPU the recorder's writing costs, measured on a real recording's messages:
//! `cargo run --release -p dynreg-recording --example record_cost -- RECORDING.mcap [DIR]`.
//!
//! Reads every payload of RECORDING (e.g. one `scripts/demo.sh` wrote), then writes them again
//! as the recorder does (the cell's frames beside target, command and feedback; a flush check
//! every 10 ms of log time), timing the writing with the thread's CPU clock. Prints the CPU
//! per message, the share of one core at the recording's own rate and the allocations per
//! message (the steady-state path allocates only per chunk: the zstd stream and mcap's chunk
//! index).

use std::path::Path;

use dynreg_kinematics::Pose;
use dynreg_recording::frames::{CellFrames, FrameTransform};
use dynreg_recording::read::{Entry, RecordingReader};
use dynreg_recording::writer::{McapWriter, McapWriterOptions};
use dynreg_testkit::alloc::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

/// How often the recorder's loop checks whether a flush is due.
const CHECK_NS: u64 = 10_000_000;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec to write into; the clock id is a constant the kernel knows.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn main() {
    let mut args = std::env::args().skip(1);
    let Some(input) = args.next() else {
        eprintln!("usage: record_cost RECORDING.mcap [DIR]");
        std::process::exit(2);
    };
    let dir = args.next().unwrap_or_else(|| "/tmp".into());
    let mut reader = match RecordingReader::open(Path::new(&input)) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("record_cost: {e}");
            std::process::exit(1);
        }
    };
    let mut entries = Vec::new();
    loop {
        match reader.next_entry() {
            Ok(Some(Entry::Metadata { .. })) => {}
            Ok(Some(e)) => entries.push(e),
            Ok(None) => break,
            Err(e) => {
                eprintln!("record_cost: {input}: {e}");
                std::process::exit(1);
            }
        }
    }
    let log_ns = |e: &Entry| match e {
        Entry::Joints(s) => s.log_time_ns,
        Entry::Target(s) => s.log_time_ns,
        Entry::Command(s) => s.log_time_ns,
        Entry::Feedback(s) => s.log_time_ns,
        Entry::Status(s) => s.log_time_ns,
        Entry::Digitizer(s) => s.log_time_ns,
        Entry::Truth(s) => s.log_time_ns,
        Entry::Request(s) => s.log_time_ns,
        Entry::Metadata { .. } => 0,
    };
    let (Some(first), Some(last)) = (entries.first(), entries.last()) else {
        eprintln!("record_cost: {input}: no messages");
        std::process::exit(1);
    };
    let (t0, t1) = (log_ns(first), log_ns(last));

    let path = Path::new(&dir).join(format!("record-cost-{}.mcap", std::process::id()));
    let mut w = McapWriter::create(&path, McapWriterOptions::default()).expect("create");
    let mut cell = CellFrames::new(Pose::identity(), Pose::identity());
    let mut scratch: Vec<FrameTransform> = Vec::with_capacity(8);
    let mut next_check = t0;
    let cpu0 = thread_cpu_ns();
    let alloc0 = allocations();
    for e in &entries {
        let now = log_ns(e);
        scratch.clear();
        match e {
            Entry::Joints(s) => w.record_joints(&s.payload, now),
            Entry::Target(s) => {
                cell.target(&s.payload, &mut scratch);
                w.record_target(&s.payload, now)
            }
            Entry::Command(s) => {
                cell.command(&s.payload, &mut scratch);
                w.record_command(&s.payload, now)
            }
            Entry::Feedback(s) => {
                cell.feedback(&s.payload, &mut scratch);
                w.record_feedback(&s.payload, now)
            }
            Entry::Status(s) => w.record_status(&s.payload, now),
            Entry::Digitizer(s) => w.record_digitizer(&s.payload, now),
            Entry::Truth(s) => w.record_truth(&s.payload, now),
            Entry::Request(s) => w.record_request(&s.payload, now),
            Entry::Metadata { .. } => Ok(()),
        }
        .expect("record");
        for f in &scratch {
            w.record_frame(f, now).expect("frame");
        }
        if now >= next_check {
            w.maybe_flush(now).expect("flush");
            next_check = now + CHECK_NS;
        }
    }
    let cpu = thread_cpu_ns() - cpu0;
    let allocs = allocations() - alloc0;
    let messages = w.messages();
    let _ = w.finish();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let _ = std::fs::remove_file(&path);
    let span_s = (t1 - t0) as f64 / 1e9;
    println!(
        "{input}: {messages} messages over {span_s:.1} s: {:.2} µs CPU each, {:.2} % of a core \
         at the recording's rate, {:.3} allocations each, {} KiB written",
        cpu as f64 / 1e3 / messages as f64,
        cpu as f64 / 1e9 / span_s * 100.0,
        allocs as f64 / messages as f64,
        bytes / 1024
    );
}
