//! What the live view publishes for each payload: a pure function of the payloads (and the
//! clock offset it is given), tested without a server.

#![allow(non_snake_case)]

use dynreg_messages::{Command, Feedback, Target};
use dynreg_recording::frames::{CellFrames, FRAME_PERIOD_NS, FrameTransform, Time};

/// One of the view's channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewChannel {
    /// `<instance>/tf`: the cell's frames, `foxglove.FrameTransform` (as in a recording).
    Frames,
    /// `<instance>/feedback`: the output's feedback, `dynreg.Feedback` (as in a recording),
    /// at most once per [`FRAME_PERIOD_NS`]: the layout's lag and tracking plots.
    Feedback,
}

/// A message for the server: its channel, its log time (Unix ns, what the Foxglove app
/// shows for a live connection) and its JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct Publication {
    /// The channel.
    pub channel: ViewChannel,
    /// Log time, ns since the Unix epoch.
    pub log_time_unix_ns: u64,
    /// The message, JSON.
    pub json: Vec<u8>,
}

/// One input.
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// A target.
    Target(&'a Target),
    /// A command.
    Command(&'a Command),
    /// Feedback.
    Feedback(&'a Feedback),
}

/// The live view's state: the cell's frames and the feedback's rate limit.
#[derive(Debug, Clone)]
pub struct LiveView {
    frames: CellFrames,
    /// `CLOCK_REALTIME − CLOCK_MONOTONIC`, ns: a live Foxglove connection places messages by
    /// wall time, so the frames' monotonic stamps are moved onto it.
    realtime_offset_ns: i128,
    last_feedback_ns: Option<u64>,
    scratch: Vec<FrameTransform>,
}

impl LiveView {
    /// A view of the cell `frames`, with `realtime_offset_ns` = realtime − monotonic.
    pub fn new(frames: CellFrames, realtime_offset_ns: i128) -> Self {
        Self {
            frames,
            realtime_offset_ns,
            last_feedback_ns: None,
            scratch: Vec::with_capacity(8),
        }
    }

    fn unix_ns(&self, monotonic_ns: u64) -> u64 {
        (i128::from(monotonic_ns) + self.realtime_offset_ns).clamp(0, i128::from(u64::MAX)) as u64
    }

    /// Appends what `input` gives to `out`.
    pub fn process(&mut self, input: Input<'_>, out: &mut Vec<Publication>) {
        self.scratch.clear();
        match input {
            Input::Target(t) => self.frames.target(t, &mut self.scratch),
            Input::Command(c) => self.frames.command(c, &mut self.scratch),
            Input::Feedback(f) => {
                self.frames.feedback(f, &mut self.scratch);
                let t = f.header.timeline.t_out_sent_ns.max(f.t_feedback_ns);
                let due = match self.last_feedback_ns {
                    None => true,
                    Some(last) => t < last || t - last >= FRAME_PERIOD_NS,
                };
                if due && t != 0 {
                    self.last_feedback_ns = Some(t);
                    let mut json = Vec::new();
                    // The wire types always encode (non-finite floats become null).
                    if dynreg_recording::writer::json::encode_into(f, &mut json).is_ok() {
                        out.push(Publication {
                            channel: ViewChannel::Feedback,
                            log_time_unix_ns: self.unix_ns(t),
                            json,
                        });
                    }
                }
            }
        }
        for i in 0..self.scratch.len() {
            let mut frame = self.scratch[i].clone();
            let unix = self.unix_ns(frame.timestamp.to_ns());
            frame.timestamp = Time::from_ns(unix);
            if let Ok(json) = serde_json::to_vec(&frame) {
                out.push(Publication {
                    channel: ViewChannel::Frames,
                    log_time_unix_ns: unix,
                    json,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use dynreg_kinematics::Pose;
    use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, to_rows};
    use dynreg_messages::TargetFlags;

    use super::*;

    fn view() -> LiveView {
        LiveView::new(
            CellFrames::new(Pose::identity(), Pose::identity()),
            1_700_000_000_000_000_000,
        )
    }

    #[test]
    fn frames_are_moved_onto_wall_time() {
        let mut v = view();
        let mut t = Target::default();
        t.header.timeline.t_sample_ns = 5_000_000_000;
        t.flags = TargetFlags::REGISTERED.bits();
        t.T_D0_implant = to_rows(&from_translation_xyz_fixed_deg([1.0, 2.0, 3.0], [0.0; 3]));
        let mut out = Vec::new();
        v.process(Input::Target(&t), &mut out);
        assert_eq!(out.len(), 3, "{out:?}");
        let implant: FrameTransform = serde_json::from_slice(&out[1].json).unwrap();
        assert_eq!(implant.child_frame_id, "implant");
        assert_eq!(out[1].log_time_unix_ns, 1_700_000_005_000_000_000);
        assert_eq!(implant.timestamp.to_ns(), 1_700_000_005_000_000_000);
        assert_eq!(implant.translation.x, 0.001);
    }

    #[test]
    fn feedback_is_forwarded_at_most_every_20_ms() {
        let mut v = view();
        let mut out = Vec::new();
        for i in 0..50u64 {
            let mut f = Feedback::default();
            f.header.seq = i + 1;
            f.header.timeline.t_out_sent_ns = 1_000_000_000 + i * 2_000_000;
            v.process(Input::Feedback(&f), &mut out);
        }
        let fed: Vec<&Publication> = out
            .iter()
            .filter(|p| p.channel == ViewChannel::Feedback)
            .collect();
        assert_eq!(fed.len(), 5);
        let first: serde_json::Value = serde_json::from_slice(&fed[1].json).unwrap();
        assert_eq!(first["header"]["seq"], 11);
        // No pose read back: no actual tool frame.
        assert!(out.iter().all(|p| p.channel == ViewChannel::Feedback));
    }
}
