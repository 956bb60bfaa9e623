//! Every iceoryx2 service of dynreg, opened through one place with one QoS.
//!
//! iceoryx2 refuses to open a service whose settings differ from its creator's, and the
//! default backpressure (retry until delivered) would let a stopped subscriber block its
//! publisher forever. So every process opens every service here, with the constants of
//! [`dynreg_messages::qos`]: safe overflow on, publishers discarding instead of blocking.
//!
//! Each topic is a publish-subscribe service plus an event service of the same name; a
//! [`TopicPublisher`] notifies the event after every sample, so a [`TopicSubscriber`]'s
//! listener can wake its process (see [`crate::wake`]) instead of polling.

mod control;
mod holders;
mod ipc;
mod pubsub;

pub use control::{ControlClient, ControlServer};
pub use holders::PortHolder;
use ipc::check_shared_folders;
pub use ipc::{IPC_ROOT, check_shared_folder, ipc_config};
pub use pubsub::{PolledSubscriber, TopicPublisher, TopicSubscriber};

use core::fmt::Debug;
use core::time::Duration;

use dynreg_messages::service::Instance;
use dynreg_messages::{ControlReply, ControlRequest};
use iceoryx2::prelude::*;

/// The iceoryx2 service flavour dynreg uses: inter-process, single-threaded ports, woken by
/// a futex ([`crate::service_type`]).
pub type Svc = crate::service_type::DynregIpc;

pub(super) type DataFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>;
pub(super) type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;
pub(super) type ControlFactory = iceoryx2::service::port_factory::request_response::PortFactory<
    Svc,
    ControlRequest,
    (),
    ControlReply,
    (),
>;

/// What a payload must be to travel on a topic.
pub trait Payload: Debug + ZeroCopySend + Copy + Send + 'static {}
impl<T: Debug + ZeroCopySend + Copy + Send + 'static> Payload for T {}

/// Setting up or using a port failed.
#[derive(Debug, thiserror::Error)]
pub enum PortsError {
    /// The node (this process's iceoryx2 identity) could not be created.
    #[error("cannot create the iceoryx2 node {name:?}: {detail}")]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A folder iceoryx2 keeps a set's files in can be written by someone else, who could
    /// replace those files.
    #[error("{path}: {detail}: dynreg's shared-memory files must be owner-only")]
    SharedFolder {
        /// The folder.
        path: String,
        /// What is wrong with it.
        detail: String,
    },
    /// A service could not be opened or created (for example: settings differ from the
    /// running set's, or shared memory is exhausted).
    #[error("cannot open service {service:?} ({pattern}): {detail}")]
    Open {
        /// The service name.
        service: String,
        /// `publish-subscribe`, `event` or `request-response`.
        pattern: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// A port could not be created on an open service (too many ports of that kind).
    #[error("cannot create a {port} on {service:?}: {detail}")]
    Port {
        /// The service name.
        service: String,
        /// `publisher`, `subscriber`, `listener`, `notifier`, `server` or `client`.
        port: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// A port that admits one holder (a single-writer topic's publisher, a control service's
    /// server) is held by another process: this one must not also write or answer.
    #[error("cannot create a {port} on {service:?}: it admits {max} and {holders} holds it")]
    Taken {
        /// The service name.
        service: String,
        /// `publisher` or `server`.
        port: &'static str,
        /// How many the service admits.
        max: usize,
        /// Who holds it now (node names and pids, as iceoryx2 lists them).
        holders: String,
    },
    /// Sending a sample, request or reply failed.
    #[error("cannot send on {service:?}: {detail}")]
    Send {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Receiving failed.
    #[error("cannot receive on {service:?}: {detail}")]
    Receive {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// No server answered a control request in time.
    #[error("no answer on {service:?} within {timeout_ms} ms: {detail}")]
    NoAnswer {
        /// The service name.
        service: String,
        /// The timeout.
        timeout_ms: u64,
        /// What is known (no server connected, or no reply).
        detail: String,
    },
}

/// The prefix of every dynreg node name: `dynreg.<instance>.<stage>`, so `dynreg status`
/// can find the stages of one instance in iceoryx2's node list.
pub fn node_name(instance: &Instance, stage: &str) -> String {
    format!("dynreg.{}.{}", instance.as_str(), stage)
}

/// One process's iceoryx2 node and the instance whose services it opens.
pub struct Ports {
    node: Node<Svc>,
    instance: Instance,
}

impl Debug for Ports {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ports")
            .field("instance", &self.instance)
            .field("node", &self.node.name())
            .finish()
    }
}

fn service_name(name: &str) -> Result<ServiceName, PortsError> {
    ServiceName::new(name).map_err(|e| PortsError::Open {
        service: name.to_owned(),
        pattern: "any",
        detail: format!("invalid service name: {e:?}"),
    })
}

/// iceoryx2 can report a service as "being created" while another process is creating it at
/// the same moment (the whole set starts at once): retry briefly before giving up.
fn with_retry<T, E: Debug>(mut f: impl FnMut() -> Result<T, E>) -> Result<T, E> {
    let mut last = None;
    for attempt in 0..20 {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => {
                last = Some(e);
                std::thread::sleep(Duration::from_millis(5 * (attempt + 1)));
            }
        }
    }
    Err(last.expect("at least one attempt"))
}

impl Ports {
    /// Creates this process's node, named after `stage`, for `instance`'s services.
    ///
    /// iceoryx2's own signal handling is disabled: [`crate::signals`] owns SIGINT/SIGTERM.
    pub fn new(instance: Instance, stage: &str) -> Result<Self, PortsError> {
        let name = node_name(&instance, stage);
        let node_name = NodeName::new(&name).map_err(|e| PortsError::Node {
            name: name.clone(),
            detail: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .config(ipc_config())
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| PortsError::Node {
                name: name.clone(),
                detail: format!("{e:?}"),
            })?;
        // After the node: creating it made the folders if they were missing.
        check_shared_folders(node.config())?;
        Ok(Self { node, instance })
    }

    /// The instance.
    pub fn instance(&self) -> &Instance {
        &self.instance
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }
}
