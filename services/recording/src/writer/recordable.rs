//! What the recording needs to know about each payload type: its channel, schema name,
//! sequence, publish time and the stream its sequence numbers count in.

use dynreg_messages::service::Topic;
use dynreg_messages::{
    Command, DigitizerModel, Feedback, HeaderFlags, JointSample, RequestRecord, StageStatus,
    Target, Truth,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// A payload the recorder writes to its own channel.
///
/// Implemented for the pipeline payloads [`JointSample`], [`Target`], [`Command`],
/// [`Feedback`], the heartbeat [`StageStatus`] and the session's [`DigitizerModel`]. The same trait drives reading (see
/// [`crate::writer::json::decode`]), so writer and reader cannot disagree about a type.
pub trait Recordable: Serialize + DeserializeOwned + Default {
    /// The topic (and so the channel) this payload travels on.
    const TOPIC: Topic;
    /// The schema name, identical to the payload's iceoryx2 type name.
    const SCHEMA_NAME: &'static str;
    /// One sentence for the schema's description.
    const DESCRIPTION: &'static str;

    /// The sequence number counted for gaps: `header.seq` (for a heartbeat: `beat`).
    fn sequence(&self) -> u64;

    /// When the publishing stage sent the payload (monotonic ns, 0 = not stamped).
    fn publish_time_ns(&self) -> u64;

    /// The stream whose sequence numbers must be consecutive: the acquisition session for
    /// pipeline payloads, stage and pid for heartbeats. `None` for a payload that is not
    /// counted (a synthetic command repeated by the gate's timer).
    fn gap_stream(&self) -> Option<u64>;
}

impl Recordable for JointSample {
    const TOPIC: Topic = Topic::Joints;
    const SCHEMA_NAME: &'static str = "dynreg.JointSample";
    const DESCRIPTION: &'static str = "One reading of the digitizer's encoders (dynreg/joints).";

    fn sequence(&self) -> u64 {
        self.header.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.header.timeline.t_acq_send_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        Some(self.header.session)
    }
}

impl Recordable for Target {
    const TOPIC: Topic = Topic::Target;
    const SCHEMA_NAME: &'static str = "dynreg.Target";
    const DESCRIPTION: &'static str =
        "The flange target registration computed for one sample (dynreg/target).";

    fn sequence(&self) -> u64 {
        self.header.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.header.timeline.t_reg_send_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        Some(self.header.session)
    }
}

impl Recordable for Command {
    const TOPIC: Topic = Topic::Command;
    const SCHEMA_NAME: &'static str = "dynreg.Command";
    const DESCRIPTION: &'static str =
        "What the safety gate lets the robot do for one sample (dynreg/command).";

    fn sequence(&self) -> u64 {
        self.header.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.header.timeline.t_gate_send_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        // A synthetic command repeats the seq of the last sample: not part of the sequence.
        (!HeaderFlags(self.header.flags).contains(HeaderFlags::SYNTHETIC))
            .then_some(self.header.session)
    }
}

impl Recordable for Feedback {
    const TOPIC: Topic = Topic::Feedback;
    const SCHEMA_NAME: &'static str = "dynreg.Feedback";
    const DESCRIPTION: &'static str = "The robot's reply to a command (dynreg/feedback).";

    fn sequence(&self) -> u64 {
        self.header.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.header.timeline.t_out_sent_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        (!HeaderFlags(self.header.flags).contains(HeaderFlags::SYNTHETIC))
            .then_some(self.header.session)
    }
}

impl Recordable for StageStatus {
    const TOPIC: Topic = Topic::Status;
    const SCHEMA_NAME: &'static str = "dynreg.StageStatus";
    const DESCRIPTION: &'static str = "A stage's heartbeat (dynreg/status).";

    fn sequence(&self) -> u64 {
        self.beat
    }
    fn publish_time_ns(&self) -> u64 {
        self.t_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        // Beats count per process: stage code in the high half, pid in the low half.
        Some((u64::from(self.stage) << 32) | u64::from(self.pid))
    }
}

impl Recordable for DigitizerModel {
    const TOPIC: Topic = Topic::Digitizer;
    const SCHEMA_NAME: &'static str = "dynreg.DigitizerModel";
    const DESCRIPTION: &'static str =
        "The digitizer's kinematic model of one acquisition session (dynreg/digitizer).";

    fn sequence(&self) -> u64 {
        self.header.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.header.timeline.t_acq_send_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        // Republished with every heartbeat under the last sample's seq: not a sequence.
        None
    }
}

impl Recordable for Truth {
    const TOPIC: Topic = Topic::Truth;
    const SCHEMA_NAME: &'static str = "dynreg.Truth";
    const DESCRIPTION: &'static str =
        "What the simulation knows to be true: the jaw's or the arm's pose (dynreg/truth).";

    fn sequence(&self) -> u64 {
        self.header.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.header.timeline.t_acq_send_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        // The jaw's truth counts per acquisition session, the arm's per controller process.
        Some(self.header.session ^ u64::from(self.kind))
    }
}

impl Recordable for RequestRecord {
    const TOPIC: Topic = Topic::Requests;
    const SCHEMA_NAME: &'static str = "dynreg.RequestRecord";
    const DESCRIPTION: &'static str =
        "One control request as its server answered it, with the reply (dynreg/requests).";

    fn sequence(&self) -> u64 {
        self.seq
    }
    fn publish_time_ns(&self) -> u64 {
        self.t_ns
    }
    fn gap_stream(&self) -> Option<u64> {
        // Records count per server process: service code in the high half, pid in the low.
        Some((u64::from(self.service) << 32) | u64::from(self.server_pid))
    }
}

/// The position of a topic in [`Topic::ALL`], used to index per-channel tables.
pub fn topic_index(topic: Topic) -> usize {
    match topic {
        Topic::Joints => 0,
        Topic::Target => 1,
        Topic::Command => 2,
        Topic::Feedback => 3,
        Topic::Status => 4,
        Topic::Digitizer => 5,
        Topic::Truth => 6,
        Topic::Requests => 7,
    }
}

/// The topic whose schema (and iceoryx2 type) name is `name`, e.g. `dynreg.Target`.
pub fn topic_of_schema(name: &str) -> Option<Topic> {
    [
        (JointSample::SCHEMA_NAME, Topic::Joints),
        (Target::SCHEMA_NAME, Topic::Target),
        (Command::SCHEMA_NAME, Topic::Command),
        (Feedback::SCHEMA_NAME, Topic::Feedback),
        (StageStatus::SCHEMA_NAME, Topic::Status),
        (DigitizerModel::SCHEMA_NAME, Topic::Digitizer),
        (Truth::SCHEMA_NAME, Topic::Truth),
        (RequestRecord::SCHEMA_NAME, Topic::Requests),
    ]
    .into_iter()
    .find(|(n, _)| *n == name)
    .map(|(_, t)| t)
}

/// The topic whose [`Topic::suffix`] is `suffix`, e.g. `feedback`.
pub fn topic_of_suffix(suffix: &str) -> Option<Topic> {
    Topic::ALL.into_iter().find(|t| t.suffix() == suffix)
}
