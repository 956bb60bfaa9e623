//! Writes the reader's fuzz seed corpus with the recorder's own writer: small segments,
//! complete, left by a killed recorder, and cut off at several points.
//!
//! `cargo run -p dynreg-recording --example recording_fuzz_seeds` rewrites
//! `services/recording/fuzz/corpus/decode/`. tests/fuzz_corpus.rs holds the expected outcome
//! of each seed; regenerate only with a reason, and update that table.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dynreg_messages::{
    Command, DigitizerModel, Feedback, GateState, Header, JointSample, Source, StageStatus, Target,
    Text, Timeline,
};
use dynreg_recording::writer::{ClockAnchor, McapWriter, McapWriterOptions, RecordCompression};

fn options(compression: RecordCompression) -> McapWriterOptions {
    McapWriterOptions {
        compression,
        flush_interval_ns: 1_000_000_000,
        clock: Some(ClockAnchor {
            monotonic_ns: 1_000,
            realtime_unix_ns: 1_709_210_096_789_000_000,
        }),
        config: Some((
            "config/dynreg.toml".into(),
            "[recorder]\nflush_interval_ms = 500\n".into(),
        )),
        arm: BTreeMap::from([("T_D6_tool".into(), "[1,0,0,0,0,1,0,0,0,0,1,120.5]".into())]),
        ..McapWriterOptions::default()
    }
}

fn header(seq: u64, base: u64) -> Header {
    Header {
        seq,
        session: 0xDEAD_BEEF_0000_0001,
        source: Source::Sim.code(),
        flags: 0,
        timeline: Timeline {
            t_sample_ns: base,
            t_acq_send_ns: base + 10,
            t_reg_recv_ns: base + 20,
            t_reg_send_ns: base + 30,
            t_gate_recv_ns: base + 40,
            t_gate_send_ns: base + 50,
            t_out_recv_ns: base + 60,
            t_out_sent_ns: base + 70,
            t_out_ack_ns: base + 80,
        },
    }
}

/// One sample through the whole chain (joints, target, command, feedback), at 2 ms steps;
/// `nan` puts a NaN in the joint angles (written as JSON null).
fn chain(rec: &mut McapWriter, seq: u64, nan: bool) {
    let base = 5_000_000_000 + 2_000_000 * seq;
    let mut j = JointSample {
        header: header(seq, base),
        n_joints: 6,
        ..JointSample::default()
    };
    for i in 0..6 {
        j.q_rad[i] = 0.125 * i as f64 - 0.3 + 0.001 * seq as f64;
        j.counts[i] = 1000 * i as i64 + seq as i64;
    }
    if nan {
        j.q_rad[2] = f64::NAN;
    }
    let mut t = Target {
        header: header(seq, base),
        registration_id: 9,
        ..Target::default()
    };
    t.T_D0_D6[3] = 401.25;
    let c = Command {
        header: header(seq, base),
        state: GateState::Tracking.code(),
        motion_allowed: 1,
        p_denso: [400.0, 2.0, 300.0, 180.0, 0.0, 90.0],
        command_count: 1000 + seq,
        registration_id: 9,
        ..Command::default()
    };
    let f = Feedback {
        header: header(seq, base),
        pose_valid: 1,
        p_actual: [400.0, 2.0, 300.0, 180.0, 0.0, 90.0],
        t_feedback_ns: base + 75,
        command_count: 1000 + seq,
        ..Feedback::default()
    };
    rec.record_joints(&j, base + 15).expect("joints");
    rec.record_target(&t, base + 35).expect("target");
    rec.record_command(&c, base + 55).expect("command");
    rec.record_feedback(&f, base + 78).expect("feedback");
}

fn status(rec: &mut McapWriter, beat: u64) {
    let s = StageStatus {
        stage: 3,
        pid: 4242,
        t_ns: 5_000_000_000 + beat * 100_000_000,
        beat,
        session: 0xDEAD_BEEF_0000_0001,
        rate_hz: 499.75,
        detail: Text::new("tracking"),
        ..StageStatus::default()
    };
    rec.record_status(&s, s.t_ns + 5).expect("status");
}

fn digitizer(rec: &mut McapWriter) {
    let mut m = DigitizerModel {
        header: header(0, 5_000_000_000),
        n_joints: 6,
        counts_per_rev: [16384, 16384, 8192, 4096, 4096, 4096, 0, 0],
        device: Text::new("MicroScribe3D DX 40937"),
        ..DigitizerModel::default()
    };
    m.model_id = DigitizerModel::compute_id(&m.rows[..6]);
    rec.record_digitizer(&m, 5_000_000_020).expect("digitizer");
}

/// A recorder at `path` after two flushed chunks of `per_chunk` chain samples each (a
/// status and the digitizer model in the first), and the file's length after the first.
fn two_chunks(path: &Path, compression: RecordCompression, per_chunk: u64) -> (McapWriter, usize) {
    let mut rec = McapWriter::create(path, options(compression)).expect("create");
    digitizer(&mut rec);
    status(&mut rec, 1);
    for seq in 1..=per_chunk {
        chain(&mut rec, seq, seq == 2);
    }
    rec.flush().expect("flush 1");
    let after_first = std::fs::metadata(path).expect("stat").len() as usize;
    // Two samples missed: the gap snapshot goes out with the next flush.
    for seq in per_chunk + 3..=2 * per_chunk + 2 {
        chain(&mut rec, seq, false);
    }
    status(&mut rec, 2);
    rec.flush().expect("flush 2");
    (rec, after_first)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    println!("{:>6} bytes  {}", bytes.len(), path.display());
}

fn main() {
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    std::fs::create_dir_all(&out).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
    let tmp = tempfile::tempdir().expect("a scratch folder");

    // Just created: header, schemas, channels and the start metadata, nothing recorded.
    let p = tmp.path().join("created.mcap");
    let rec = McapWriter::create(&p, options(RecordCompression::Zstd)).expect("create");
    let created = std::fs::read(&p).expect("read");
    write(&out, "created_empty", &created);
    // (dropping a recorder finishes its file)
    drop(rec);

    // Killed after two flushes: what a kill -9 leaves (no data end, summary or footer).
    let p = tmp.path().join("killed.mcap");
    let (rec, after_first) = two_chunks(&p, RecordCompression::Zstd, 3);
    let killed = std::fs::read(&p).expect("read");
    write(&out, "killed_after_two_flushes", &killed);
    // Cut 40 bytes into the second chunk: the first reads, the cut chunk yields nothing.
    write(&out, "cut_inside_second_chunk", &killed[..after_first + 40]);
    // Cut halfway through the rest: inside the gap snapshot that follows the second chunk.
    write(
        &out,
        "cut_inside_gap_snapshot",
        &killed[..after_first + (killed.len() - after_first) / 2],
    );
    // Cut inside the first chunk: only the start metadata reads.
    let created_len = created.len();
    write(
        &out,
        "cut_inside_first_chunk",
        &killed[..created_len + (after_first - created_len) / 2],
    );
    // Cut inside the header record, right after the magic.
    write(&out, "cut_inside_header", &killed[..20]);
    drop(rec);

    // Finished: data end, summary, footer, end magic.
    for (name, compression) in [
        ("complete_zstd", RecordCompression::Zstd),
        ("complete_uncompressed", RecordCompression::None),
    ] {
        let p = tmp.path().join(format!("{name}.mcap"));
        let (rec, _) = two_chunks(&p, compression, 3);
        rec.finish().expect("finish");
        let bytes = std::fs::read(&p).expect("read");
        write(&out, name, &bytes);
        if compression == RecordCompression::None {
            // Cut in the summary section (after the data end), and one byte short of the end.
            write(&out, "cut_after_data_end", &bytes[..bytes.len() - 100]);
            write(&out, "cut_before_end_magic", &bytes[..bytes.len() - 1]);
        }
    }

    write(&out, "not_mcap", b"{\"header\":{\"seq\":1}}\n");
}
