//! What the b-CAP links share: settings, opening a client, and the connection state machine
//! (attempts on a background thread, backoff between them).

use std::sync::Arc;
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::thread::JoinHandle;
use std::time::Duration;

use dynreg_bcap::{Client, ClientOptions, Handle, Transport};

use super::{LinkError, LinkState, PollEvent, Reconnect, resolve};

/// How to reach and address the controller.
#[derive(Debug, Clone)]
pub struct BcapSettings {
    /// `host:port` (resolved on the connection thread, so a slow DNS never blocks the loop).
    pub address: String,
    /// TCP or UDP.
    pub transport: Transport,
    /// Reply timeout per try (and the TCP connect timeout).
    pub timeout: Duration,
    /// UDP tries per call (1..=7).
    pub udp_tries: u8,
    /// Controller_Connect name: `dynreg:<instance>` for a simulated controller (which refuses
    /// another set's), empty for a real one.
    pub controller_name: String,
    /// Controller_Connect provider.
    pub provider: String,
    /// Controller_Connect machine.
    pub machine: String,
    /// Controller_Connect option.
    pub connect_option: String,
    /// Controller_GetRobot name.
    pub robot: String,
    /// First reconnect delay.
    pub reconnect_min: Duration,
    /// Largest reconnect delay.
    pub reconnect_max: Duration,
    /// The clock for `t_sent` / `t_ack` (monotonic ns).
    pub clock: fn() -> u64,
}

impl BcapSettings {
    /// Settings for a controller at `address` with the defaults of `[output]`.
    pub fn new(address: &str) -> Self {
        Self::from_config(&dynreg_config::output::OutputConfig {
            address: address.to_owned(),
            ..Default::default()
        })
    }

    /// Opens a client, starts the service and connects to the controller.
    pub(crate) fn open_controller(&self) -> Result<(Client, Handle), LinkError> {
        let addr = resolve(&self.address)?;
        let opts = ClientOptions {
            transport: self.transport,
            timeout: self.timeout,
            connect_timeout: self.timeout.max(Duration::from_millis(100)),
            udp_tries: self.udp_tries,
            clock: self.clock,
            ..ClientOptions::default()
        };
        let step = |step| move |source| LinkError::Connect { step, source };
        let mut c = Client::connect(addr, opts).map_err(step("connect"))?;
        c.service_start("").map_err(step("Service_Start"))?;
        let hc = c
            .controller_connect(
                &self.controller_name,
                &self.provider,
                &self.machine,
                &self.connect_option,
            )
            .map_err(step("Controller_Connect"))?;
        Ok((c, hc))
    }
}

/// A connected session that can leave cleanly.
pub(crate) trait Session: Send + 'static {
    /// Best-effort orderly goodbye (errors ignored: the connection may already be gone).
    fn close(self);
}

type Opener<S> = Arc<dyn Fn() -> Result<S, LinkError> + Send + Sync>;

enum Conn<S> {
    Idle,
    Backoff,
    Connecting {
        rx: Receiver<Result<S, LinkError>>,
        thread: JoinHandle<()>,
    },
    Up(S),
}

/// The connection state machine.
pub(crate) struct Core<S: Session> {
    opener: Opener<S>,
    conn: Conn<S>,
    reconnect: Reconnect,
    /// When the current connection was seen up (commands not newer are stale).
    up_since_ns: u64,
    last_now_ns: u64,
    /// No attempt starts while set (after a controller error, until the gate has seen it).
    held_off: bool,
}

impl<S: Session> Core<S> {
    pub(crate) fn new(settings: &BcapSettings, opener: Opener<S>) -> Self {
        Self {
            opener,
            conn: Conn::Idle,
            reconnect: Reconnect::new(settings.reconnect_min, settings.reconnect_max),
            up_since_ns: 0,
            last_now_ns: 0,
            held_off: false,
        }
    }

    pub(crate) fn state(&self) -> LinkState {
        match self.conn {
            Conn::Idle => LinkState::Idle,
            Conn::Backoff => LinkState::Backoff,
            Conn::Connecting { .. } => LinkState::Connecting,
            Conn::Up(_) => LinkState::Up,
        }
    }

    pub(crate) fn up_since_ns(&self) -> u64 {
        self.up_since_ns
    }

    pub(crate) fn reconnect(&self) -> &Reconnect {
        &self.reconnect
    }

    /// Wants a connection: starts an attempt now if the backoff allows.
    pub(crate) fn connect(&mut self, now_ns: u64) {
        self.last_now_ns = now_ns;
        if matches!(self.conn, Conn::Idle) {
            self.conn = Conn::Backoff;
        }
        self.start_if_due(now_ns);
    }

    /// Holds every connection attempt off (`true`) or lets them start again (`false`).
    pub(crate) fn hold_off(&mut self, on: bool) {
        self.held_off = on;
    }

    pub(crate) fn held_off(&self) -> bool {
        self.held_off
    }

    fn start_if_due(&mut self, now_ns: u64) {
        if self.held_off || !matches!(self.conn, Conn::Backoff) || !self.reconnect.due(now_ns) {
            return;
        }
        let (tx, rx) = mpsc::channel();
        let opener = self.opener.clone();
        let spawned = std::thread::Builder::new()
            .name("bcap-connect".into())
            .spawn(move || {
                let _ = tx.send(opener());
            });
        match spawned {
            Ok(thread) => self.conn = Conn::Connecting { rx, thread },
            // No thread (resource exhaustion): count it as a failed attempt.
            Err(_) => self.reconnect.failed(now_ns),
        }
    }

    /// Finishes or starts an attempt.
    pub(crate) fn poll(&mut self, now_ns: u64) -> Result<PollEvent, LinkError> {
        self.last_now_ns = now_ns;
        match &mut self.conn {
            Conn::Idle | Conn::Up(_) => Ok(PollEvent::Idle),
            Conn::Backoff => {
                self.start_if_due(now_ns);
                Ok(PollEvent::Idle)
            }
            Conn::Connecting { rx, .. } => {
                let outcome = match rx.try_recv() {
                    Err(TryRecvError::Empty) => return Ok(PollEvent::Idle),
                    Ok(r) => r,
                    Err(TryRecvError::Disconnected) => Err(LinkError::ConnectorGone),
                };
                if let Conn::Connecting { thread, .. } =
                    std::mem::replace(&mut self.conn, Conn::Backoff)
                {
                    let _ = thread.join();
                }
                match outcome {
                    Ok(session) => {
                        self.conn = Conn::Up(session);
                        self.up_since_ns = now_ns;
                        self.reconnect.succeeded();
                        Ok(PollEvent::Connected)
                    }
                    Err(e) => {
                        self.reconnect.failed(now_ns);
                        Err(e)
                    }
                }
            }
        }
    }

    pub(crate) fn session(&mut self) -> Option<&mut S> {
        match &mut self.conn {
            Conn::Up(s) => Some(s),
            _ => None,
        }
    }

    /// The connection failed at `now_ns`: drop it (no goodbye: it may be gone) and back off.
    pub(crate) fn fail(&mut self, now_ns: u64) {
        if matches!(self.conn, Conn::Up(_)) {
            self.conn = Conn::Backoff; // drops the session, closing its socket
            self.reconnect.failed(now_ns);
        }
    }

    pub(crate) fn next_wake_ns(&self) -> Option<u64> {
        match self.conn {
            Conn::Idle | Conn::Up(_) => None,
            Conn::Backoff if self.held_off => None,
            Conn::Backoff => Some(self.reconnect.next_attempt_ns()),
            Conn::Connecting { .. } => Some(self.last_now_ns.saturating_add(1_000_000)),
        }
    }

    /// Leaves: waits for a running attempt, says goodbye to whatever session exists.
    pub(crate) fn shutdown(&mut self) {
        match std::mem::replace(&mut self.conn, Conn::Idle) {
            Conn::Up(s) => s.close(),
            Conn::Connecting { rx, thread } => {
                let _ = thread.join();
                if let Ok(Ok(s)) = rx.try_recv() {
                    s.close();
                }
            }
            Conn::Idle | Conn::Backoff => {}
        }
    }
}

impl<S: Session> Drop for Core<S> {
    fn drop(&mut self) {
        self.shutdown();
    }
}
