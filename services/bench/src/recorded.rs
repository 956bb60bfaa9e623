//! The pipeline's trace, from its recording (the way `dynreg lag` reads it): every joint
//! sample the acquisition stamped, and every feedback the output published for a fresh
//! sample, with `t_out_sent_ns` as the sink's stamp.

use std::path::{Path, PathBuf};

use dynreg_messages::{Command, Feedback, HeaderFlags, JointSample, Reasons};
use dynreg_recording::read::{ReadError, Recording, Stamped};
use dynreg_recording::segments::recording_files;

use crate::trace::{Arrived, Sent, Trace};

/// A run's recording as the benchmark needs it.
#[derive(Debug, Clone, Default)]
pub struct RecordedRun {
    /// Samples in, samples out.
    pub trace: Trace,
    /// Per segment (`recording.mcap`, `recording-001.mcap`, ...): when its recorder logged
    /// its first joint sample (`None`: it logged none). A restarted recorder's first sample
    /// is the first of the next segment.
    pub segment_first_joint_log_ns: Vec<Option<u64>>,
    /// When the gate published each command that held for stale input (`stale-input` among
    /// its reasons, its own timer's repeats included), sorted: the target "no stale-input
    /// hold" is about these.
    pub stale_hold_ns: Vec<u64>,
}

impl RecordedRun {
    /// How many commands held for stale input were published within `w`.
    pub fn stale_holds_in(&self, w: crate::trace::Window) -> u64 {
        self.stale_hold_ns
            .iter()
            .filter(|t| w.contains(**t))
            .count() as u64
    }
}

/// When the gate published `c`, if it holds for stale input.
pub fn stale_hold_of(c: &Stamped<Command>) -> Option<u64> {
    Reasons(c.payload.reasons)
        .contains(Reasons::STALE_INPUT)
        .then_some(c.publish_time_ns)
}

/// The sent side of one joint sample.
pub fn sent_of(j: &JointSample) -> Sent {
    Sent {
        key: (j.header.session, j.header.seq),
        t_sample_ns: j.header.timeline.t_sample_ns,
    }
}

/// The arrived side of one feedback, `None` for one that answers no fresh sample
/// (SYNTHETIC: a repeated hold, a pose read-back) or no sample at all.
pub fn arrived_of(f: &Feedback) -> Option<Arrived> {
    let h = &f.header;
    let tl = &h.timeline;
    if HeaderFlags(h.flags).contains(HeaderFlags::SYNTHETIC) || tl.t_sample_ns == 0 {
        return None;
    }
    // SUPERSEDED (a newer command replaced it before it was sent) and refused or held
    // commands reached the output but were not sent: their arrival is `t_out_recv_ns`.
    let sent_on = tl.t_out_sent_ns != 0 && tl.end_to_end_ns().is_some();
    let t_end_ns = if sent_on {
        tl.t_out_sent_ns
    } else {
        tl.t_out_recv_ns
    };
    (t_end_ns != 0).then_some(Arrived {
        key: (h.session, h.seq),
        t_sample_ns: tl.t_sample_ns,
        t_end_ns,
        sent_on,
        superseded: !sent_on && HeaderFlags(h.flags).contains(HeaderFlags::SUPERSEDED),
    })
}

/// Reads a run folder's segments.
pub fn read_run(run_dir: &Path) -> Result<RecordedRun, ReadError> {
    let files = recording_files(&[PathBuf::from(run_dir)])?;
    let mut run = RecordedRun::default();
    for file in &files {
        let r = Recording::read(file)?;
        run.segment_first_joint_log_ns
            .push(r.joints.iter().map(|j| j.log_time_ns).min());
        run.trace
            .sent
            .extend(r.joints.iter().map(|j| sent_of(&j.payload)));
        run.trace
            .arrived
            .extend(r.feedback.iter().filter_map(|f| arrived_of(&f.payload)));
        run.stale_hold_ns
            .extend(r.commands.iter().filter_map(stale_hold_of));
    }
    run.stale_hold_ns.sort_unstable();
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feedback(flags: HeaderFlags, sample: u64, recv: u64, sent: u64) -> Feedback {
        let mut f = Feedback::default();
        f.header.session = 7;
        f.header.seq = 3;
        f.header.flags = flags.bits();
        f.header.timeline.t_sample_ns = sample;
        f.header.timeline.t_out_recv_ns = recv;
        f.header.timeline.t_out_sent_ns = sent;
        f
    }

    #[test]
    fn a_sent_command_is_measured_from_t_sample_to_t_out_sent() {
        let a = arrived_of(&feedback(HeaderFlags::empty(), 1000, 1500, 1600)).unwrap();
        assert_eq!(a.key, (7, 3));
        assert!(a.sent_on);
        assert_eq!(a.t_end_ns - a.t_sample_ns, 600);
    }

    #[test]
    fn a_held_or_superseded_sample_reached_the_output_without_a_lag() {
        let held = arrived_of(&feedback(HeaderFlags::empty(), 1000, 1500, 0)).unwrap();
        assert!(!held.sent_on && !held.superseded);
        assert_eq!(held.t_end_ns, 1500);
        let sup = arrived_of(&feedback(HeaderFlags::SUPERSEDED, 1000, 1500, 0)).unwrap();
        assert!(!sup.sent_on && sup.superseded);
    }

    #[test]
    fn a_command_holding_for_stale_input_is_counted_in_its_window() {
        let stamped = |reasons: Reasons, t: u64| Stamped {
            log_time_ns: t + 5,
            publish_time_ns: t,
            payload: Command {
                reasons: reasons.bits(),
                ..Command::default()
            },
        };
        assert_eq!(
            stale_hold_of(&stamped(Reasons::STALE_INPUT, 100)),
            Some(100)
        );
        assert_eq!(stale_hold_of(&stamped(Reasons::ACCEL_LIMIT, 100)), None);
        let run = RecordedRun {
            stale_hold_ns: vec![100, 200, 300],
            ..RecordedRun::default()
        };
        let w = crate::trace::Window {
            start_ns: 150,
            end_ns: 300,
        };
        assert_eq!(run.stale_holds_in(w), 1);
    }

    #[test]
    fn synthetic_feedback_answers_no_sample() {
        assert!(arrived_of(&feedback(HeaderFlags::SYNTHETIC, 1000, 1500, 1600)).is_none());
        assert!(arrived_of(&feedback(HeaderFlags::empty(), 0, 1500, 1600)).is_none());
    }
}
