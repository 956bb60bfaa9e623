//! The cost of one flush (chunk close + write + `fdatasync`) with a flush interval's worth
//! of samples: `cargo run --release -p dynreg-recording --example flush_cost -- [DIR]`.
//! Prints the median and the largest of 40 flushes (the number in docs/recording.md).

use std::time::Instant;

use dynreg_messages::{Feedback, JointSample};
use dynreg_recording::writer::{McapWriter, McapWriterOptions};

fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "/tmp".into());
    let path = std::path::Path::new(&dir).join(format!("flush-cost-{}.mcap", std::process::id()));
    let mut r = match McapWriter::create(&path, McapWriterOptions::default()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("flush_cost: {e}");
            std::process::exit(1);
        }
    };
    let mut times = Vec::new();
    let mut seq = 0u64;
    for _ in 0..40 {
        // 500 ms at 500 Hz: 250 samples on joints and on feedback.
        for _ in 0..250 {
            seq += 1;
            let mut j = JointSample::default();
            j.header.seq = seq;
            j.q_rad[0] = seq as f64 * 1e-3;
            let mut f = Feedback::default();
            f.header.seq = seq;
            r.record_joints(&j, seq).expect("record");
            r.record_feedback(&f, seq).expect("record");
        }
        let t = Instant::now();
        r.flush().expect("flush");
        times.push(t.elapsed());
    }
    let _ = r.finish();
    let _ = std::fs::remove_file(&path);
    times.sort();
    println!(
        "{}: flush of 500 messages incl. fdatasync: median {:?}, max {:?}",
        dir,
        times[times.len() / 2],
        times[times.len() - 1]
    );
}
