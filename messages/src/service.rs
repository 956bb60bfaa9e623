//! Service names. Every name is `<instance>/<topic>`, so several independent sets (tests run
//! in parallel, two benches on one host) never see each other's samples.

use core::fmt;

/// The instance used when none is given.
pub const DEFAULT_INSTANCE: &str = "dynreg";

/// Environment variable every process reads for its instance when `--instance` is absent.
pub const INSTANCE_ENV: &str = "DYNREG_INSTANCE";

/// The publish-subscribe topics of the pipeline; each also has an event service of the same
/// name that publishers notify on every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Digitizer joint samples, written by acquisition.
    Joints,
    /// Flange targets, written by registration.
    Target,
    /// Gate decisions, written by safety.
    Command,
    /// Robot feedback, written by the output.
    Feedback,
    /// Heartbeats of every stage.
    Status,
    /// The digitizer model of each acquisition session, written by acquisition.
    Digitizer,
    /// What a simulation knows to be true (the jaw, the arm): recorded, read by no stage.
    Truth,
    /// Every control request served and its reply ([`crate::RequestRecord`]), written by the
    /// control servers (the gate, registration): the audit trail the recorder keeps.
    Requests,
}

impl Topic {
    /// Every topic: the pipeline in order, then heartbeats, the digitizer model, the truth,
    /// the control requests.
    pub const ALL: [Topic; 8] = [
        Topic::Joints,
        Topic::Target,
        Topic::Command,
        Topic::Feedback,
        Topic::Status,
        Topic::Digitizer,
        Topic::Truth,
        Topic::Requests,
    ];

    /// The last part of the service name, also the recording's channel name suffix.
    pub fn suffix(self) -> &'static str {
        match self {
            Topic::Joints => "joints",
            Topic::Target => "target",
            Topic::Command => "command",
            Topic::Feedback => "feedback",
            Topic::Status => "status",
            Topic::Digitizer => "digitizer",
            Topic::Truth => "truth",
            Topic::Requests => "requests",
        }
    }
}

/// The request-response services operators talk to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControlService {
    /// Served by the safety gate: arm, hold, reset, mode, disarm, query.
    Gate,
    /// Served by registration: register, plan step, query.
    Registration,
}

impl ControlService {
    /// The last part of the service name.
    pub fn suffix(self) -> &'static str {
        match self {
            ControlService::Gate => "control/gate",
            ControlService::Registration => "control/registration",
        }
    }

    /// The code a [`crate::RequestRecord`] names the service by: 1 gate, 2 registration.
    pub fn code(self) -> u32 {
        match self {
            ControlService::Gate => 1,
            ControlService::Registration => 2,
        }
    }
}

/// An instance name that was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidInstance(pub String);

impl fmt::Display for InvalidInstance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid instance name {:?}: expected 1 to 32 characters of A-Z, a-z, 0-9, '_' or '-'",
            self.0
        )
    }
}

impl std::error::Error for InvalidInstance {}

/// A validated instance name: the prefix of every service of one dynreg set.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Instance(String);

impl Instance {
    /// Validates `name`.
    pub fn new(name: &str) -> Result<Self, InvalidInstance> {
        let ok = !name.is_empty()
            && name.len() <= 32
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(Self(name.to_owned()))
        } else {
            Err(InvalidInstance(name.to_owned()))
        }
    }

    /// `--instance` if given, else `$DYNREG_INSTANCE`, else [`DEFAULT_INSTANCE`].
    pub fn resolve(explicit: Option<&str>) -> Result<Self, InvalidInstance> {
        match explicit {
            Some(name) => Self::new(name),
            None => match std::env::var(INSTANCE_ENV) {
                Ok(name) if !name.is_empty() => Self::new(&name),
                _ => Self::new(DEFAULT_INSTANCE),
            },
        }
    }

    /// The instance name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The service name of a topic, e.g. `dynreg/joints`.
    pub fn topic(&self, topic: Topic) -> String {
        format!("{}/{}", self.0, topic.suffix())
    }

    /// The service name of a control service, e.g. `dynreg/control/gate`.
    pub fn control(&self, service: ControlService) -> String {
        format!("{}/{}", self.0, service.suffix())
    }
}

impl Default for Instance {
    fn default() -> Self {
        Self(DEFAULT_INSTANCE.to_owned())
    }
}

impl fmt::Display for Instance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
