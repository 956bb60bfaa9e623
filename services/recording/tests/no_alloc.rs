//! The recorder's per-message path allocates nothing per message: encoding a payload,
//! deriving the cell's frames from it and writing both into the open chunk. What is left is
//! per chunk, inside the mcap crate (its zstd stream's buffer, the chunk's message index,
//! whose vectors double as the chunk grows): the count grows with the log of a chunk's
//! size, not with its messages. A counting global allocator watches the test's thread.

use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, to_rows};
use dynreg_messages::{
    Command, Feedback, Header, JointSample, StageStatus, Target, TargetFlags, Timeline, Truth,
};
use dynreg_recording::frames::{CellFrames, FrameTransform};
use dynreg_recording::writer::{McapWriter, McapWriterOptions};
use dynreg_testkit::alloc::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

const PERIOD_NS: u64 = 2_000_000;

/// One period of the pipeline at 500 Hz as the recorder receives it: a joint sample, its
/// target, command and feedback, the jaw's and the arm's truth, and now and then a
/// heartbeat; the poses move, so every moving frame is due at its 50 Hz.
struct Period {
    frames: CellFrames,
    scratch: Vec<FrameTransform>,
}

impl Period {
    fn write(&mut self, w: &mut McapWriter, k: u64) {
        let t = 10_000_000_000 + k * PERIOD_NS;
        let a = k as f64 * 1e-3;
        let header = Header {
            seq: k + 1,
            session: 0xDEAD_BEEF_0000_0001,
            timeline: Timeline {
                t_sample_ns: t,
                t_acq_send_ns: t + 11_000,
                t_reg_send_ns: t + 40_000,
                t_gate_send_ns: t + 70_000,
                t_out_sent_ns: t + 95_000,
                ..Timeline::default()
            },
            ..Header::default()
        };
        let pose = to_rows(&from_translation_xyz_fixed_deg(
            [400.0 + a.sin(), 20.0 * a.cos(), 300.0 + 0.1 * a],
            [180.0, a, -a],
        ));
        let mut j = JointSample {
            header,
            n_joints: 6,
            ..JointSample::default()
        };
        for (i, q) in j.q_rad.iter_mut().take(6).enumerate() {
            *q = (a + i as f64).sin();
        }
        let target = Target {
            header,
            flags: TargetFlags::REGISTERED.bits(),
            T_D0_D6: pose,
            T_D0_implant: pose,
            ..Target::default()
        };
        let command = Command {
            header,
            motion_allowed: 1,
            T_D0_D6: pose,
            ..Command::default()
        };
        let feedback = Feedback {
            header,
            pose_valid: 1,
            T_D0_D6_actual: pose,
            t_feedback_ns: t + 90_000,
            ..Feedback::default()
        };
        let truth = Truth {
            header,
            t_true_ns: t,
            pose,
            ..Truth::default()
        };
        let now = t + 100_000;
        w.record_joints(&j, now).unwrap();
        w.record_target(&target, now).unwrap();
        self.frames_of(w, now, |c, out| c.target(&target, out));
        w.record_command(&command, now).unwrap();
        self.frames_of(w, now, |c, out| c.command(&command, out));
        w.record_feedback(&feedback, now).unwrap();
        self.frames_of(w, now, |c, out| c.feedback(&feedback, out));
        w.record_truth(&truth, now).unwrap();
        w.record_truth(&truth, now).unwrap();
        if k.is_multiple_of(50) {
            let status = StageStatus {
                stage: 3,
                pid: 4242,
                t_ns: now,
                beat: k / 50 + 1,
                ..StageStatus::default()
            };
            w.record_status(&status, now).unwrap();
        }
    }

    /// What the recorder does with each target, command and feedback (its FrameRecorder).
    fn frames_of(
        &mut self,
        w: &mut McapWriter,
        now: u64,
        make: impl FnOnce(&mut CellFrames, &mut Vec<FrameTransform>),
    ) {
        self.scratch.clear();
        make(&mut self.frames, &mut self.scratch);
        for f in &self.scratch {
            w.record_frame(f, now).unwrap();
        }
    }
}

#[test]
fn recording_a_message_allocates_only_per_chunk() {
    let d = tempfile::tempdir().unwrap();
    let mut w = McapWriter::create(
        &d.path().join("no-alloc.mcap"),
        McapWriterOptions {
            // One chunk for the whole test: what is counted is the message path.
            chunk_max_bytes: 64 * 1024 * 1024,
            flush_interval_ns: u64::MAX / 2,
            ..McapWriterOptions::default()
        },
    )
    .unwrap();
    let mut p = Period {
        frames: CellFrames::new(
            from_translation_xyz_fixed_deg([-200.0, 0.0, 0.0], [0.0, 0.0, 90.0]),
            from_translation_xyz_fixed_deg([0.0, 0.0, 150.0], [0.0; 3]),
        ),
        scratch: Vec::with_capacity(8),
    };
    // Warm-up: the first chunk opens, the encoder's buffer and the gap streams exist.
    for k in 0..500 {
        p.write(&mut w, k);
    }
    let before = allocations();
    let messages_before = w.messages();
    for k in 500..5500 {
        p.write(&mut w, k);
    }
    let allocated = allocations() - before;
    let messages = w.messages() - messages_before;
    // 5000 periods: over 30000 messages and 1000 frames into one chunk. Per message would
    // be tens of thousands; the chunk's index vectors (one per channel) and its buffer of
    // compressed bytes double a few times each as the chunk grows.
    assert!(messages > 30_000, "{messages}");
    assert!(
        allocated <= 64,
        "{allocated} allocations for {messages} messages"
    );
    println!("{allocated} allocations for {messages} messages in one chunk");
    w.finish().unwrap();
}
