//! Writes a synthetic recording to try `dynreg lag` and `dynreg plot` without a pipeline:
//! `cargo run -p dynreg-analysis --example synthetic_recording -- OUT.mcap [SECONDS]`.
//!
//! The jaw moves a few mm per axis, the robot follows 30 ms behind, lags wobble between
//! 190 and 450 µs with an occasional 2.5 ms outlier, and a few samples are lost at the gate.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use dynreg_analysis::synthetic::{Reach, TYPICAL_HOPS_NS, record_sample, uniform_run};
use dynreg_bb::clock::now_ns;
use dynreg_messages::Source;
use dynreg_recording::writer::{McapWriter, McapWriterOptions};

fn main() -> ExitCode {
    let mut args = std::env::args_os().skip(1);
    let Some(out) = args.next().map(PathBuf::from) else {
        eprintln!("usage: synthetic_recording OUT.mcap [SECONDS]");
        return ExitCode::FAILURE;
    };
    let seconds: u64 = match args.next().map(|s| s.to_string_lossy().parse()) {
        None => 6,
        Some(Ok(s)) if s > 0 => s,
        Some(_) => {
            eprintln!("SECONDS must be a positive integer");
            return ExitCode::FAILURE;
        }
    };
    let options = McapWriterOptions {
        arm: BTreeMap::from([(
            "T_D6_tool".to_string(),
            "[1,0,0,0, 0,1,0,0, 0,0,1,120]".to_string(),
        )]),
        ..McapWriterOptions::default()
    };
    let mut rec = match McapWriter::create(&out, options) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let t0 = now_ns();
    let mut x: u64 = 0x2545F4914F6CDD1D;
    let n = seconds * 500;
    for mut s in uniform_run(1, n, t0, 2_000_000, TYPICAL_HOPS_NS) {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        s.hops_ns[6] = 15_000 + (x % 260) * 1_000;
        if s.seq % 997 == 0 {
            s.hops_ns[6] = 2_500_000;
        }
        if s.seq % 1_201 == 0 {
            s.reach = Reach::Target;
        }
        s.t_sample_ns += x % 40_000; // up to 40 µs of read jitter
        if let Err(e) = record_sample(&mut rec, 0x5E55_1011, Source::Sim, &s) {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    }
    match rec.finish() {
        Ok(s) => {
            println!("{}: {} messages", s.path.display(), s.messages);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
