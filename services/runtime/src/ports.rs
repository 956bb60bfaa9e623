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

use core::fmt::Debug;
use core::time::Duration;

use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{ControlReply, ControlRequest, RequestRecord, qos};
use iceoryx2::node::NodeView;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::server::ServerCreateError;

/// The iceoryx2 service flavour dynreg uses: inter-process, single-threaded ports, woken by
/// a futex ([`crate::service_type`]).
pub type Svc = crate::service_type::DynregIpc;

type DataFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;
type ControlFactory = iceoryx2::service::port_factory::request_response::PortFactory<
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

/// A process holding a port of a service, as iceoryx2 lists it (`dynreg status` shows who
/// writes each single-writer topic).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortHolder {
    /// The node's name (`dynreg.<instance>.<stage>` for dynreg processes), when readable.
    pub node: Option<String>,
    /// The node's process.
    pub pid: Option<u32>,
    /// False when the process died without releasing the port (iceoryx2 cleans it up when
    /// the next process opens the service).
    pub alive: bool,
}

impl core::fmt::Display for PortHolder {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.node.as_deref().unwrap_or("an unnamed node"))?;
        if let Some(pid) = self.pid {
            write!(f, " (pid {pid})")?;
        }
        if !self.alive {
            f.write_str(" (dead)")?;
        }
        Ok(())
    }
}

fn holders_text(holders: &[PortHolder]) -> String {
    if holders.is_empty() {
        return "another process".into();
    }
    holders
        .iter()
        .map(|h| h.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The processes behind `node_ids` among a service's nodes.
fn holders_of<F: PortFactory<Service = Svc>>(
    factory: &F,
    node_ids: &[iceoryx2::identifiers::UniqueNodeId],
) -> Vec<PortHolder> {
    let mut holders = Vec::new();
    // A failed listing leaves the holders unnamed; the caller still reports the port taken.
    let _ = factory.nodes(|state| {
        let (id, details, alive) = match &state {
            NodeState::Alive(v) => (*v.id(), v.details().clone(), true),
            NodeState::Dead(v) => (*v.id(), v.details().clone(), false),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => (*id, None, false),
        };
        if node_ids.contains(&id) {
            holders.push(PortHolder {
                node: details.as_ref().map(|d| d.name().to_string()),
                pid: details.as_ref().map(|d| d.process_id().value() as u32),
                alive,
            });
        }
        CallbackProgression::Continue
    });
    holders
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

/// Refuses a folder of iceoryx2's files that another user could write in (and so replace a
/// set's files, which iceoryx2 itself creates owner-only: 0600 or 0400, folders 0750): it
/// must belong to this user (or root) and not be group- or world-writable, unless sticky
/// (like `/dev/shm`, where nobody can replace another's file). A missing folder is fine
/// (iceoryx2 creates it owner-only).
pub fn check_shared_folder(path: &std::path::Path) -> Result<(), PortsError> {
    use std::os::unix::fs::MetadataExt;
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => {
            return Err(PortsError::SharedFolder {
                path: path.display().to_string(),
                detail: format!("cannot inspect it ({e})"),
            });
        }
    };
    let mode = meta.mode();
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let bad = if meta.uid() != me && meta.uid() != 0 {
        Some(format!(
            "owned by uid {}, this process runs as uid {me}",
            meta.uid()
        ))
    } else if mode & 0o022 != 0 && mode & 0o1000 == 0 {
        Some(format!(
            "writable by group or others (mode {:04o})",
            mode & 0o7777
        ))
    } else {
        None
    };
    match bad {
        Some(detail) => Err(PortsError::SharedFolder {
            path: path.display().to_string(),
            detail,
        }),
        None => Ok(()),
    }
}

fn check_shared_folders(config: &Config) -> Result<(), PortsError> {
    let g = &config.global;
    for folder in [*g.root_path(), g.node_dir(), g.service_dir()] {
        let text = String::from_utf8_lossy(folder.as_bytes()).into_owned();
        check_shared_folder(std::path::Path::new(&text))?;
    }
    Ok(())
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

/// Where every dynreg process keeps iceoryx2's node and service files: on tmpfs. iceoryx2
/// `fsync`s each file it creates (a node's details, and a tag per service and port it
/// opens: about twenty for a stage), which on a disk-backed `/tmp` (its default root,
/// `/tmp/iceoryx2/`) cost 2-6 ms each on the development VM: most of a restarted stage's
/// start-up. The shared memory itself is in `/dev/shm` either way. Another program that
/// wants to open dynreg's services must use this root too (docs/payloads.md).
pub const IPC_ROOT: &str = "/dev/shm/iceoryx2/";

/// iceoryx2's default configuration with dynreg's [`IPC_ROOT`]; the same for every process.
pub fn ipc_config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        // iceoryx2's defaults, not a config file looked up per user: every dynreg process
        // (and the Python example, `iox2.config.default()`) must agree on every setting.
        let mut config = Config::default();
        if let Ok(root) = iceoryx2_bb_system_types::path::Path::new(IPC_ROOT.as_bytes()) {
            config.global.set_root_path(&root);
        }
        config
    })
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

    fn data_service<T: Payload>(
        &self,
        topic: Topic,
    ) -> Result<(String, DataFactory<T>), PortsError> {
        let name = self.instance.topic(topic);
        let sname = service_name(&name)?;
        let data = with_retry(|| {
            self.node
                .service_builder(&sname)
                .publish_subscribe::<T>()
                .max_publishers(qos::max_publishers(topic))
                .max_subscribers(qos::MAX_SUBSCRIBERS)
                .max_nodes(qos::MAX_NODES)
                .subscriber_max_buffer_size(qos::MAX_SUBSCRIBER_BUFFER)
                .history_size(qos::history_size(topic))
                .enable_safe_overflow(qos::SAFE_OVERFLOW)
                .open_or_create()
        })
        .map_err(|e| PortsError::Open {
            service: name.clone(),
            pattern: "publish-subscribe",
            detail: format!("{e:?}"),
        })?;
        Ok((name, data))
    }

    fn pubsub<T: Payload>(
        &self,
        topic: Topic,
    ) -> Result<(String, DataFactory<T>, EventFactory), PortsError> {
        let (name, data) = self.data_service::<T>(topic)?;
        let sname = service_name(&name)?;
        let event = with_retry(|| {
            self.node
                .service_builder(&sname)
                .event()
                .max_notifiers(qos::MAX_NOTIFIERS)
                .max_listeners(qos::MAX_LISTENERS)
                .max_nodes(qos::MAX_NODES)
                .event_id_max_value(qos::EVENT_SAMPLE)
                .open_or_create()
        })
        .map_err(|e| PortsError::Open {
            service: name.clone(),
            pattern: "event",
            detail: format!("{e:?}"),
        })?;
        Ok((name, data, event))
    }

    /// The processes holding a publisher on `topic` (`T` is the topic's payload type).
    pub fn publishers<T: Payload>(&self, topic: Topic) -> Result<Vec<PortHolder>, PortsError> {
        let (_, data) = self.data_service::<T>(topic)?;
        Ok(publisher_holders(&data))
    }

    /// The processes holding the server of a control service.
    pub fn servers(&self, which: ControlService) -> Result<Vec<PortHolder>, PortsError> {
        let (_, factory) = self.control_service(which)?;
        Ok(server_holders(&factory))
    }

    /// A publisher on `topic` that notifies the topic's event after each sample.
    pub fn publisher<T: Payload>(&self, topic: Topic) -> Result<TopicPublisher<T>, PortsError> {
        let (name, data, event) = self.pubsub::<T>(topic)?;
        let publisher = data
            .publisher_builder()
            .max_loaned_samples(qos::MAX_LOANED_SAMPLES)
            // Never block: a slow or dead subscriber loses its oldest samples instead.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => PortsError::Taken {
                    service: name.clone(),
                    port: "publisher",
                    max: qos::max_publishers(topic),
                    holders: holders_text(&publisher_holders(&data)),
                },
                e => PortsError::Port {
                    service: name.clone(),
                    port: "publisher",
                    detail: format!("{e:?}"),
                },
            })?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "notifier",
                detail: format!("{e:?}"),
            })?;
        Ok(TopicPublisher {
            name,
            publisher,
            notifier,
        })
    }

    /// A subscriber on `topic` with a buffer of `buffer` samples (at most
    /// [`qos::MAX_SUBSCRIBER_BUFFER`]) and a listener on the topic's event.
    pub fn subscriber<T: Payload>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<TopicSubscriber<T>, PortsError> {
        let (name, data, event) = self.pubsub::<T>(topic)?;
        let subscriber = data
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, qos::MAX_SUBSCRIBER_BUFFER))
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "subscriber",
                detail: format!("{e:?}"),
            })?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "listener",
                detail: format!("{e:?}"),
            })?;
        Ok(TopicSubscriber {
            name,
            subscriber,
            listener,
        })
    }

    /// A subscriber on `topic` without a listener: for an input a stage only reads when it
    /// wakes for another (registration reads the gate's commands so), so the topic's
    /// publisher does not notify one more listener per sample and the stage gets no extra
    /// wake-ups.
    pub fn polled_subscriber<T: Payload>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<PolledSubscriber<T>, PortsError> {
        let (name, data) = self.data_service::<T>(topic)?;
        let subscriber = data
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, qos::MAX_SUBSCRIBER_BUFFER))
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "subscriber",
                detail: format!("{e:?}"),
            })?;
        Ok(PolledSubscriber { name, subscriber })
    }

    fn control_service(
        &self,
        which: ControlService,
    ) -> Result<(String, ControlFactory), PortsError> {
        let name = self.instance.control(which);
        let sname = service_name(&name)?;
        let factory = with_retry(|| {
            self.node
                .service_builder(&sname)
                .request_response::<ControlRequest, ControlReply>()
                .max_clients(qos::MAX_CLIENTS)
                .max_servers(qos::MAX_SERVERS)
                .max_nodes(qos::MAX_NODES)
                .max_active_requests_per_client(qos::MAX_ACTIVE_REQUESTS)
                .enable_safe_overflow_for_requests(true)
                .enable_safe_overflow_for_responses(true)
                .open_or_create()
        })
        .map_err(|e| PortsError::Open {
            service: name.clone(),
            pattern: "request-response",
            detail: format!("{e:?}"),
        })?;
        Ok((name, factory))
    }

    /// The server side of a control service (the gate, registration).
    pub fn control_server(&self, which: ControlService) -> Result<ControlServer, PortsError> {
        let (name, factory) = self.control_service(which)?;
        let server = factory.server_builder().create().map_err(|e| match e {
            ServerCreateError::ExceedsMaxSupportedServers => PortsError::Taken {
                service: name.clone(),
                port: "server",
                max: qos::MAX_SERVERS,
                holders: holders_text(&server_holders(&factory)),
            },
            e => PortsError::Port {
                service: name.clone(),
                port: "server",
                detail: format!("{e:?}"),
            },
        })?;
        // The audit trail: every request this server answers is published on `requests`
        // (one publisher per control server; a server that cannot record does not start).
        let records = self.publisher::<RequestRecord>(Topic::Requests)?;
        Ok(ControlServer {
            name,
            server,
            factory,
            which,
            records,
            served: core::cell::Cell::new(0),
        })
    }

    /// The client side of a control service (the `dynreg` CLI).
    pub fn control_client(&self, which: ControlService) -> Result<ControlClient, PortsError> {
        let (name, factory) = self.control_service(which)?;
        let client = factory
            .client_builder()
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "client",
                detail: format!("{e:?}"),
            })?;
        Ok(ControlClient { name, client })
    }
}

fn publisher_holders<T: Payload>(data: &DataFactory<T>) -> Vec<PortHolder> {
    let mut ids = Vec::new();
    data.dynamic_config().list_publishers(|d| {
        ids.push(d.node_id);
        CallbackProgression::Continue
    });
    holders_of(data, &ids)
}

fn server_holders(factory: &ControlFactory) -> Vec<PortHolder> {
    let mut ids = Vec::new();
    factory.dynamic_config().list_servers(|d| {
        ids.push(d.node_id);
        CallbackProgression::Continue
    });
    holders_of(factory, &ids)
}

/// A publisher that notifies its topic's event after each sample.
pub struct TopicPublisher<T: Payload> {
    name: String,
    publisher: Publisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
}

impl<T: Payload> Debug for TopicPublisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TopicPublisher")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Payload> TopicPublisher<T> {
    /// The service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Writes `value` into a loaned shared-memory sample, sends it and wakes the listeners.
    /// Returns how many subscribers received it.
    pub fn send(&self, value: T) -> Result<usize, PortsError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        let delivered = sample
            .write_payload(value)
            .send()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        self.notify()?;
        Ok(delivered)
    }

    fn send_error(&self, detail: String) -> PortsError {
        PortsError::Send {
            service: self.name.clone(),
            detail,
        }
    }

    /// Wakes the topic's listeners (the futex: no system call when nobody sleeps).
    fn notify(&self) -> Result<(), PortsError> {
        self.notifier
            .notify_with_custom_event_id(EventId::new(qos::EVENT_SAMPLE))
            .map(|_| ())
            .map_err(|e| self.send_error(format!("notify: {e:?}")))
    }

    /// Connects subscribers that joined since the last send and hands them the topic's
    /// history (see `qos::history_size`) now rather than with the next send. Without a new
    /// subscriber it reads one counter in shared memory: no system call.
    pub fn update_connections(&self) -> Result<(), PortsError> {
        self.publisher
            .update_connections()
            .map_err(|e| self.send_error(format!("connecting new subscribers: {e:?}")))
    }

    /// Builds the sample in the loaned shared memory: `fill` writes it there, starting from
    /// `T::default()` constructed in place, so nothing is assembled elsewhere and copied in.
    /// Sends it and wakes the listeners like [`TopicPublisher::send`].
    pub fn send_with(&self, fill: impl FnOnce(&mut T)) -> Result<usize, PortsError>
    where
        T: Default,
    {
        let mut sample = self
            .publisher
            .loan()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        fill(sample.payload_mut());
        let delivered = sample
            .send()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        self.notify()?;
        Ok(delivered)
    }
}

/// A subscriber with the listener of its topic's event.
pub struct TopicSubscriber<T: Payload> {
    name: String,
    subscriber: Subscriber<Svc, T, ()>,
    listener: Listener<Svc>,
}

impl<T: Payload> Debug for TopicSubscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TopicSubscriber")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Payload> TopicSubscriber<T> {
    /// The service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// The listener to attach to a WaitSet (see [`crate::wake::Waker`]).
    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }

    /// Consumes pending event notifications, so the listener stops signalling readiness.
    pub fn clear_events(&self) {
        // A failed try_wait only means nothing was pending or the event is gone; the
        // samples themselves are read from the subscriber, so nothing is lost.
        let _ = self.listener.try_wait(|_| {});
    }

    /// The next buffered sample, copied out of shared memory.
    pub fn receive(&self) -> Result<Option<T>, PortsError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(PortsError::Receive {
                service: self.name.clone(),
                detail: format!("{e:?}"),
            }),
        }
    }

    /// Hands every buffered sample to `f`, in order, without copying it out of shared memory.
    /// Returns how many there were.
    pub fn drain(&self, f: impl FnMut(&T)) -> Result<usize, PortsError> {
        self.clear_events();
        drain_subscriber(&self.name, &self.subscriber, f)
    }
}

/// A subscriber read on the stage's own schedule (see [`Ports::polled_subscriber`]).
pub struct PolledSubscriber<T: Payload> {
    name: String,
    subscriber: Subscriber<Svc, T, ()>,
}

impl<T: Payload> Debug for PolledSubscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PolledSubscriber")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Payload> PolledSubscriber<T> {
    /// The service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Hands every buffered sample to `f`, in order. Returns how many there were.
    pub fn drain(&self, f: impl FnMut(&T)) -> Result<usize, PortsError> {
        drain_subscriber(&self.name, &self.subscriber, f)
    }
}

/// Hands every sample buffered in `subscriber` (of service `name`) to `f`, in place in shared
/// memory, in order; how many there were.
fn drain_subscriber<T: Payload>(
    name: &str,
    subscriber: &Subscriber<Svc, T, ()>,
    mut f: impl FnMut(&T),
) -> Result<usize, PortsError> {
    let mut n = 0;
    loop {
        match subscriber.receive() {
            Ok(Some(sample)) => {
                f(sample.payload());
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) => {
                return Err(PortsError::Receive {
                    service: name.to_owned(),
                    detail: format!("{e:?}"),
                });
            }
        }
    }
}

/// The server side of an operator control service.
pub struct ControlServer {
    name: String,
    server: Server<Svc, ControlRequest, (), ControlReply, ()>,
    factory: ControlFactory,
    which: ControlService,
    /// Where each request and its reply are published ([`RequestRecord`]).
    records: TopicPublisher<RequestRecord>,
    /// Requests answered so far (the records' `seq`).
    served: core::cell::Cell<u64>,
}

impl Debug for ControlServer {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ControlServer")
            .field("service", &self.name)
            .finish()
    }
}

impl ControlServer {
    /// Answers every pending request with `handle`. Non-blocking; returns how many requests
    /// were answered.
    ///
    /// Every request answered, whatever its op, and the reply sent are published as one
    /// [`RequestRecord`] on `<instance>/requests` (the recording's audit trail): a server
    /// cannot answer without recording. A record that cannot be published is logged with its
    /// op and code, and the reply still goes out.
    pub fn serve(
        &self,
        mut handle: impl FnMut(&ControlRequest) -> ControlReply,
    ) -> Result<usize, PortsError> {
        let mut n = 0;
        loop {
            let request = self.server.receive().map_err(|e| PortsError::Receive {
                service: self.name.clone(),
                detail: format!("{e:?}"),
            })?;
            let Some(request) = request else {
                return Ok(n);
            };
            let mut payload = *request.payload();
            // The pid comes from iceoryx2's record of the client's node, not from what the
            // client wrote; a disagreement is logged (the uid stays as reported: only the
            // owner can open a set's shared memory).
            if let Some(pid) = self.client_pid(request.origin()) {
                if payload.pid != 0 && payload.pid != pid {
                    tracing::warn!(
                        service = %self.name,
                        reported = payload.pid,
                        pid,
                        "a control request reported another pid than its node's"
                    );
                }
                payload.pid = pid;
            }
            let mut reply = handle(&payload);
            reply.token = request.payload().token;
            let sent = request.send_copy(reply).map_err(|e| PortsError::Send {
                service: self.name.clone(),
                detail: format!("{e:?}"),
            });
            self.record(&payload, &reply);
            sent?;
            n += 1;
        }
    }
}

impl ControlServer {
    /// Publishes `request` and its `reply` as the next [`RequestRecord`].
    fn record(&self, request: &ControlRequest, reply: &ControlReply) {
        let seq = self.served.get() + 1;
        self.served.set(seq);
        let record = RequestRecord {
            t_ns: crate::clock::now_ns(),
            seq,
            service: self.which.code(),
            server_pid: std::process::id(),
            request: *request,
            reply: *reply,
        };
        if let Err(e) = self.records.send(record) {
            tracing::error!(
                service = %self.name,
                op = request.op,
                code = reply.code,
                pid = request.pid,
                uid = request.uid,
                "a control request could not be recorded: {e}"
            );
        }
    }

    /// The pid of the process whose client sent a request, as iceoryx2 records the client's
    /// node; `None` when the client or its node is gone.
    fn client_pid(&self, origin: iceoryx2::identifiers::UniqueClientId) -> Option<u32> {
        let mut node = None;
        self.factory.dynamic_config().list_clients(|d| {
            if d.client_id == origin {
                node = Some(d.node_id);
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        holders_of(&self.factory, &[node?]).first()?.pid
    }
}

/// The client side of an operator control service.
pub struct ControlClient {
    name: String,
    client: Client<Svc, ControlRequest, (), ControlReply, ()>,
}

impl Debug for ControlClient {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ControlClient")
            .field("service", &self.name)
            .finish()
    }
}

impl ControlClient {
    /// Sends `request` and waits up to `timeout` for the first reply.
    ///
    /// Servers connect to new clients on their next poll, so the request is re-sent (same
    /// token) while no server is connected yet.
    pub fn request(
        &self,
        request: ControlRequest,
        timeout: Duration,
    ) -> Result<ControlReply, PortsError> {
        let start = std::time::Instant::now();
        let mut pending = self.send(request)?;
        let mut resent_at = start;
        loop {
            match pending.receive() {
                Ok(Some(reply)) => return Ok(*reply.payload()),
                Ok(None) => {}
                Err(e) => {
                    return Err(PortsError::Receive {
                        service: self.name.clone(),
                        detail: format!("{e:?}"),
                    });
                }
            }
            if start.elapsed() >= timeout {
                let detail = if pending.number_of_server_connections() == 0 {
                    "no server is connected (is the stage running in this instance?)"
                } else {
                    "the server did not reply"
                };
                return Err(PortsError::NoAnswer {
                    service: self.name.clone(),
                    timeout_ms: timeout.as_millis() as u64,
                    detail: detail.into(),
                });
            }
            if pending.number_of_server_connections() == 0
                && resent_at.elapsed() > Duration::from_millis(50)
            {
                drop(pending);
                pending = self.send(request)?;
                resent_at = std::time::Instant::now();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn send(
        &self,
        request: ControlRequest,
    ) -> Result<
        iceoryx2::pending_response::PendingResponse<Svc, ControlRequest, (), ControlReply, ()>,
        PortsError,
    > {
        self.client
            .send_copy(request)
            .map_err(|e| PortsError::Send {
                service: self.name.clone(),
                detail: format!("{e:?}"),
            })
    }
}
