//! Quality of service. Every process opens every service with exactly these values (through
//! `dynreg_runtime::ports`): iceoryx2 refuses to open a service whose settings differ from
//! the creator's, so they live here, once.

/// Publishers per topic. The status topic has one per stage (six with the simulated
/// controller); joints allows several so that two acquisition sessions at once are
/// representable (and detected by the gate) instead of failing to start.
pub const MAX_PUBLISHERS: usize = 12;

/// Publishers a topic admits: exactly one for the topics whose writer the next stage must
/// be able to trust (target, command, feedback: a second process cannot impersonate the
/// registration, the gate or the output; a second one fails to open its publisher), and
/// [`MAX_PUBLISHERS`] for the others.
pub const fn max_publishers(topic: crate::service::Topic) -> usize {
    use crate::service::Topic;
    match topic {
        Topic::Target | Topic::Command | Topic::Feedback => 1,
        Topic::Joints | Topic::Status | Topic::Digitizer | Topic::Truth => MAX_PUBLISHERS,
        Topic::Requests => MAX_REQUEST_PUBLISHERS,
    }
}

/// Publishers of `requests`: one per control server (the gate's and registration's; each
/// control service admits [`MAX_SERVERS`] server), so no third process can write records.
pub const MAX_REQUEST_PUBLISHERS: usize = 2;

/// Subscribers per topic: the next stage, the gate (feedback), the recorder, `dynreg status`,
/// tests.
pub const MAX_SUBSCRIBERS: usize = 8;

/// Nodes per service.
pub const MAX_NODES: usize = 32;

/// The deepest subscriber buffer any subscriber may ask for: the recorder's, about 16 s of
/// samples at 500 Hz, so a recorder that is briefly descheduled loses nothing.
pub const MAX_SUBSCRIBER_BUFFER: usize = 8192;

/// The buffer of a pipeline stage's subscriber: 512 ms of samples (this host has been seen to stall a process for 235 ms). A stage that was not
/// scheduled for a while catches up on its backlog instead of losing samples (the gate marks
/// samples older than `max_sample_age_ms` stale, so a backlog never moves the robot); the
/// stall then shows as lag in the recording, not as a loss.
pub const STAGE_SUBSCRIBER_BUFFER: usize = 256;

/// The buffer of the recorder's subscribers.
pub const RECORDER_SUBSCRIBER_BUFFER: usize = MAX_SUBSCRIBER_BUFFER;

/// Samples a late-joining subscriber receives on connect. For the data topics none: a
/// restarted stage gets the next fresh sample within a period, and a replayed old sample
/// would look fresh to the gate. For `digitizer` the last model of each acquisition: a
/// model is a session's state, not a sample (registration applies it only to samples of
/// its session), and a restarted registration or recorder needs it before its first
/// target, not at the next heartbeat up to 100 ms later.
pub const fn history_size(topic: crate::service::Topic) -> usize {
    use crate::service::Topic;
    match topic {
        Topic::Digitizer => 1,
        Topic::Joints
        | Topic::Target
        | Topic::Command
        | Topic::Feedback
        | Topic::Status
        | Topic::Truth
        | Topic::Requests => 0,
    }
}

/// Samples a publisher may hold loaned at once.
pub const MAX_LOANED_SAMPLES: usize = 2;

/// Safe overflow: a full subscriber buffer drops its oldest sample instead of blocking the
/// publisher. A stopped subscriber must never stall the pipeline.
pub const SAFE_OVERFLOW: bool = true;

/// Listeners per event service.
pub const MAX_LISTENERS: usize = 8;

/// Notifiers per event service.
pub const MAX_NOTIFIERS: usize = 8;

/// The event id a publisher notifies after each sample.
pub const EVENT_SAMPLE: usize = 1;

/// Clients per control service (each `dynreg` command is one).
pub const MAX_CLIENTS: usize = 8;

/// Servers per control service: one, the stage that owns the state (a second gate or
/// registration fails to open its server instead of answering the same requests).
pub const MAX_SERVERS: usize = 1;

/// Requests one client may have in flight.
pub const MAX_ACTIVE_REQUESTS: usize = 2;

/// The nominal acquisition period: 2 ms.
pub const SAMPLE_PERIOD_NS: u64 = 2_000_000;

/// How often every stage publishes a heartbeat at least.
pub const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;
