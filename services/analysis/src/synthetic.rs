//! Synthetic recordings with known timelines: for tests of the analysis, the CLI and the
//! replay source, and for trying `dynreg lag` / `dynreg plot` without a running pipeline.
//!
//! Each [`SyntheticSample`] says when the encoder was read, how long every hop took, how far
//! down the pipeline the sample got and on which channels the recorder missed it; the
//! payloads carry a smoothly moving jaw (a few mm of sinusoidal motion) and a robot that
//! follows it with a fixed lag, so plots look like a tracking run.

use dynreg_messages::service::Topic;
use dynreg_messages::{
    Command, Feedback, GateMode, GateState, Header, HeaderFlags, JointSample, OutputMode,
    OutputStatus, PoseRows, Source, Target, TargetFlags, Timeline,
};
use dynreg_recording::writer::{McapWriter, RecordError};

/// How far down the pipeline a sample got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reach {
    /// Acquisition published it; registration never did.
    Joints,
    /// Registration published a target; the gate never commanded.
    Target,
    /// The gate commanded; the output never answered.
    Command,
    /// All the way: feedback was published.
    Feedback,
}

/// One sample of a synthetic run.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSample {
    /// Sequence number.
    pub seq: u64,
    /// Encoder read time, CLOCK_MONOTONIC ns.
    pub t_sample_ns: u64,
    /// Hop durations, ns: acq, acq→reg, reg, reg→gate, gate, gate→out, out, ack (0 = no
    /// controller reply).
    pub hops_ns: [u64; 8],
    /// How far it got.
    pub reach: Reach,
    /// Channels (of those it reached) the recorder did not record it on.
    pub unrecorded: Vec<Topic>,
    /// Header flags of the command and feedback (e.g. [`HeaderFlags::SYNTHETIC`]).
    pub downstream_flags: u32,
    /// The output answered it without sending it to the controller (held or superseded):
    /// its feedback has no sent and no ack stamp.
    pub unsent: bool,
}

impl SyntheticSample {
    /// A sample that reaches feedback with the given hops.
    pub fn new(seq: u64, t_sample_ns: u64, hops_ns: [u64; 8]) -> Self {
        Self {
            seq,
            t_sample_ns,
            hops_ns,
            reach: Reach::Feedback,
            unrecorded: Vec::new(),
            downstream_flags: 0,
            unsent: false,
        }
    }

    /// The full timeline (every slot stamped, as if it had reached feedback).
    pub fn full_timeline(&self) -> Timeline {
        let mut t = [0u64; 9];
        t[0] = self.t_sample_ns;
        for i in 0..7 {
            t[i + 1] = t[i].saturating_add(self.hops_ns[i]);
        }
        t[8] = if self.hops_ns[7] == 0 {
            0
        } else {
            t[7].saturating_add(self.hops_ns[7])
        };
        Timeline {
            t_sample_ns: t[0],
            t_acq_send_ns: t[1],
            t_reg_recv_ns: t[2],
            t_reg_send_ns: t[3],
            t_gate_recv_ns: t[4],
            t_gate_send_ns: t[5],
            t_out_recv_ns: t[6],
            t_out_sent_ns: t[7],
            t_out_ack_ns: t[8],
        }
    }

    /// End-to-end lag of this sample, ns.
    pub fn e2e_ns(&self) -> u64 {
        self.hops_ns[..7]
            .iter()
            .fold(0u64, |a, h| a.saturating_add(*h))
    }
}

/// The jaw's demanded flange position at `t_s` seconds: a few mm of slow motion per axis.
pub fn jaw_position_mm(t_s: f64) -> [f64; 3] {
    use std::f64::consts::TAU;
    [
        400.0 + 4.0 * (TAU * 0.5 * t_s).sin(),
        -50.0 + 3.0 * (TAU * 0.3 * t_s).cos(),
        250.0 + 2.0 * (TAU * 0.7 * t_s).sin(),
    ]
}

/// A flange pose (tool pointing down) at `p`.
pub fn pose_at(p: [f64; 3]) -> PoseRows {
    [
        1.0, 0.0, 0.0, p[0], 0.0, -1.0, 0.0, p[1], 0.0, 0.0, -1.0, p[2],
    ]
}

/// How the robot lags the jaw in synthetic feedback, seconds.
pub const ROBOT_LAG_S: f64 = 0.03;

/// Writes one sample's messages (joints, target, command, feedback as far as it reached and
/// was recorded), each logged 1 µs after its stage sent it.
pub fn record_sample(
    recorder: &mut McapWriter,
    session: u64,
    source: Source,
    s: &SyntheticSample,
) -> Result<(), RecordError> {
    let full = s.full_timeline();
    let t_s = s.t_sample_ns as f64 / 1e9;
    let header = |tl: Timeline, flags: u32| Header {
        seq: s.seq,
        session,
        source: source.code(),
        flags,
        timeline: tl,
    };
    let recorded = |t: Topic| !s.unrecorded.contains(&t);

    let mut tl = Timeline {
        t_sample_ns: full.t_sample_ns,
        t_acq_send_ns: full.t_acq_send_ns,
        ..Timeline::default()
    };
    if recorded(Topic::Joints) {
        let mut j = JointSample {
            header: header(tl, 0),
            n_joints: 6,
            ..JointSample::default()
        };
        for i in 0..6 {
            j.q_rad[i] = 0.1 * i as f64 + 0.05 * (t_s + i as f64).sin();
            j.counts[i] = (j.q_rad[i] * 10_000.0) as i64;
        }
        recorder.record(&j, tl.t_acq_send_ns.saturating_add(1_000))?;
    }
    if s.reach < Reach::Target {
        return Ok(());
    }
    tl.t_reg_recv_ns = full.t_reg_recv_ns;
    tl.t_reg_send_ns = full.t_reg_send_ns;
    let demanded = pose_at(jaw_position_mm(t_s));
    if recorded(Topic::Target) {
        let t = Target {
            header: header(tl, 0),
            T_D0_D6: demanded,
            T_D0_implant: pose_at([420.0, -40.0, 150.0]),
            registration_id: 7,
            flags: TargetFlags::REGISTERED.bits(),
            ..Target::default()
        };
        recorder.record(&t, tl.t_reg_send_ns.saturating_add(1_000))?;
    }
    if s.reach < Reach::Command {
        return Ok(());
    }
    tl.t_gate_recv_ns = full.t_gate_recv_ns;
    tl.t_gate_send_ns = full.t_gate_send_ns;
    if recorded(Topic::Command) {
        let c = Command {
            header: header(tl, s.downstream_flags),
            state: GateState::Tracking.code(),
            mode: GateMode::Track.code(),
            motion_allowed: 1,
            T_D0_D6: demanded,
            command_count: s.seq,
            registration_id: 7,
            ..Command::default()
        };
        recorder.record(&c, tl.t_gate_send_ns.saturating_add(1_000))?;
    }
    if s.reach < Reach::Feedback {
        return Ok(());
    }
    if recorded(Topic::Feedback) {
        let actual = pose_at(jaw_position_mm(t_s - ROBOT_LAG_S));
        let mut answered = full;
        if s.unsent {
            answered.t_out_sent_ns = 0;
            answered.t_out_ack_ns = 0;
        }
        let f = Feedback {
            header: header(answered, s.downstream_flags),
            output_mode: OutputMode::Null.code(),
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: actual,
            t_feedback_ns: full.t_out_sent_ns,
            command_count: s.seq,
            ..Feedback::default()
        };
        recorder.record(&f, full.t_out_sent_ns.saturating_add(1_000))?;
    }
    Ok(())
}

/// `n` samples from `first_seq`, one per `period_ns` from `t0_ns`, all with `hops_ns`.
pub fn uniform_run(
    first_seq: u64,
    n: u64,
    t0_ns: u64,
    period_ns: u64,
    hops_ns: [u64; 8],
) -> Vec<SyntheticSample> {
    (0..n)
        .map(|i| {
            SyntheticSample::new(
                first_seq.saturating_add(i),
                t0_ns.saturating_add(i.saturating_mul(period_ns)),
                hops_ns,
            )
        })
        .collect()
}

/// Typical hops of a healthy pipeline with the null output: 20, 30, 40, 30, 25, 30, 15 µs, no
/// controller reply (190 µs end to end).
pub const TYPICAL_HOPS_NS: [u64; 8] = [20_000, 30_000, 40_000, 30_000, 25_000, 30_000, 15_000, 0];

/// Marks a sample as flagged (e.g. synthetic) downstream.
pub fn with_flags(mut s: SyntheticSample, flags: HeaderFlags) -> SyntheticSample {
    s.downstream_flags = flags.bits();
    s
}
