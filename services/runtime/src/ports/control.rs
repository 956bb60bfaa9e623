//! The operator control services (request-response): the server that answers and records
//! every request, and the client that asks.

use core::fmt::Debug;
use core::time::Duration;

use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{ControlReply, ControlRequest, RequestRecord, qos};
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::server::ServerCreateError;

use super::holders::{holders_of, holders_text, server_holders};
use super::pubsub::TopicPublisher;
use super::{ControlFactory, Ports, PortsError, Svc, service_name, with_retry};

impl Ports {
    pub(super) fn control_service(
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
    pub(super) fn record(&self, request: &ControlRequest, reply: &ControlReply) {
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
    pub(super) fn client_pid(&self, origin: iceoryx2::identifiers::UniqueClientId) -> Option<u32> {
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

    pub(super) fn send(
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
