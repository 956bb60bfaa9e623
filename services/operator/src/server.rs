//! The page's HTTP server: tiny_http on threads of its own, reading only the published
//! state document and pressing only the [`Buttons`]. Nothing here touches the process's
//! loop: a slow, stalled or vanished browser costs at most its own connection.
//!
//! Every accepted connection has a send timeout ([`SEND_TIMEOUT`], set on the listening
//! socket, which Linux hands on to each accepted one): a client that never reads its
//! responses frees the worker thread that writes to it after that long, and its
//! connection is then marked stalled ([`Stalled`]): the requests it has queued (a client
//! may send many without reading one answer) are dropped unanswered, without a write that
//! could wait again. The other workers ([`WORKERS`]) serve the other clients meanwhile.

use std::io::Read;
use std::net::{SocketAddr, TcpListener};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use dynreg_messages::{ControlOp, GateMode, GateState, Reasons, ReplyCode};
use tiny_http::{Header, Response, Server};

use crate::control::{Buttons, PressError};
use crate::guard::{ACTION_HEADER, Guard, Refusal, Request, Route};
use crate::snapshot::registration_text;

/// The page and its parts, built in.
const PAGE: &str = include_str!("page/index.html");
const CSS: &str = include_str!("page/operator.css");
const JS: &str = include_str!("page/operator.js");

/// Threads answering requests.
pub const WORKERS: usize = 4;

/// How long a response may wait for a client to read it.
pub const SEND_TIMEOUT: Duration = Duration::from_millis(500);

/// Connections (peer address and port) whose client stopped reading, most recent last.
#[derive(Debug, Default)]
pub struct Stalled {
    peers: Mutex<Vec<SocketAddr>>,
}

/// Stalled connections remembered (a port is reused only long after).
const STALLED_KEPT: usize = 64;

impl Stalled {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<SocketAddr>> {
        self.peers.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Marks `peer`'s connection stalled.
    pub fn mark(&self, peer: SocketAddr) {
        let mut peers = self.lock();
        if !peers.contains(&peer) {
            if peers.len() == STALLED_KEPT {
                peers.remove(0);
            }
            peers.push(peer);
        }
    }

    /// True when `peer`'s connection stalled before.
    pub fn contains(&self, peer: SocketAddr) -> bool {
        self.lock().contains(&peer)
    }
}

/// The largest request body read (the buttons send `{}`).
const MAX_BODY: u64 = 1024;

/// The state document the loop publishes and the server hands out.
#[derive(Debug, Default)]
pub struct Published {
    json: Mutex<Arc<String>>,
}

impl Published {
    /// Replaces the document (the loop, a few times a second).
    pub fn set(&self, json: String) {
        let json = Arc::new(json);
        match self.json.lock() {
            Ok(mut g) => *g = json,
            Err(poisoned) => *poisoned.into_inner() = json,
        }
    }

    /// The newest document.
    pub fn get(&self) -> Arc<String> {
        match self.json.lock() {
            Ok(g) => Arc::clone(&g),
            Err(poisoned) => Arc::clone(&poisoned.into_inner()),
        }
    }
}

/// The server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The address could not be bound (in use, not this host's).
    #[error("cannot listen on {bind}: {source}")]
    Bind {
        /// The address.
        bind: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The socket could not be set up, or tiny_http refused it.
    #[error("cannot serve on {bind}: {detail}")]
    Serve {
        /// The address.
        bind: SocketAddr,
        /// Why.
        detail: String,
    },
}

/// A running page server.
pub struct PageServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    server: Arc<Server>,
    workers: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for PageServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PageServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

/// Sets `SO_SNDTIMEO` on `listener`, inherited by the sockets it accepts.
fn set_send_timeout(listener: &TcpListener, timeout: Duration) -> std::io::Result<()> {
    let tv = libc::timeval {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_usec: timeout.subsec_micros() as libc::suseconds_t,
    };
    // SAFETY: a valid socket fd owned by `listener`, a timeval of the size given.
    let rc = unsafe {
        libc::setsockopt(
            listener.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDTIMEO,
            (&tv as *const libc::timeval).cast(),
            std::mem::size_of::<libc::timeval>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

impl PageServer {
    /// Serves on `bind` (port 0: any free one) with [`WORKERS`] threads.
    pub fn start(
        bind: SocketAddr,
        published: Arc<Published>,
        buttons: Buttons,
    ) -> Result<Self, ServeError> {
        let listener =
            TcpListener::bind(bind).map_err(|source| ServeError::Bind { bind, source })?;
        let serve_err = |detail: String| ServeError::Serve { bind, detail };
        set_send_timeout(&listener, SEND_TIMEOUT).map_err(|e| serve_err(e.to_string()))?;
        let addr = listener
            .local_addr()
            .map_err(|e| serve_err(e.to_string()))?;
        let server =
            Arc::new(Server::from_listener(listener, None).map_err(|e| serve_err(e.to_string()))?);
        let stop = Arc::new(AtomicBool::new(false));
        let guard = Guard::new(addr);
        let stalled = Arc::new(Stalled::default());
        let mut workers = Vec::with_capacity(WORKERS);
        for i in 0..WORKERS {
            let (server, stop, published, buttons, guard, stalled) = (
                Arc::clone(&server),
                Arc::clone(&stop),
                Arc::clone(&published),
                buttons.clone(),
                guard.clone(),
                Arc::clone(&stalled),
            );
            let handle = std::thread::Builder::new()
                .name(format!("operator-http-{i}"))
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        match server.recv_timeout(Duration::from_millis(200)) {
                            Ok(Some(rq)) => answer(rq, &guard, &published, &buttons, &stalled),
                            Ok(None) => {}
                            Err(e) => {
                                tracing::error!("the page's server stopped accepting: {e}");
                                return;
                            }
                        }
                    }
                })
                .map_err(|e| serve_err(e.to_string()))?;
            workers.push(handle);
        }
        Ok(Self {
            addr,
            stop,
            server,
            workers,
        })
    }

    /// The address served.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops the workers (each after its current request).
    pub fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        self.server.unblock();
        for w in self.workers {
            let _ = w.join();
        }
    }
}

fn header(name: &str, value: &str) -> Header {
    // Only the constant ASCII names and values below are given.
    Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("an ASCII header")
}

/// The headers every response carries: no caching, no framing by another page, nothing
/// loaded from elsewhere.
fn common_headers<R: Read>(r: Response<R>, content_type: &str) -> Response<R> {
    r.with_header(header("Content-Type", content_type))
        .with_header(header("Cache-Control", "no-store"))
        .with_header(header("X-Content-Type-Options", "nosniff"))
        .with_header(header("X-Frame-Options", "DENY"))
        .with_header(header(
            "Content-Security-Policy",
            "default-src 'self'; frame-ancestors 'none'; form-action 'none'",
        ))
}

fn json_response(status: u16, body: String) -> Response<std::io::Cursor<Vec<u8>>> {
    common_headers(
        Response::from_string(body).with_status_code(status),
        "application/json",
    )
}

fn answer(
    mut rq: tiny_http::Request,
    guard: &Guard,
    published: &Published,
    buttons: &Buttons,
    stalled: &Stalled,
) {
    let peer = rq.remote_addr().copied();
    if peer.is_some_and(|p| stalled.contains(p)) {
        // Taking the writer answers nothing (dropping the request would write a 500).
        drop(rq.into_writer());
        return;
    }
    let find = |name: &'static str| {
        rq.headers()
            .iter()
            .find(|h| h.field.equiv(name))
            .map(|h| h.value.as_str().to_owned())
    };
    let (host, origin, content_type, action) = (
        find("Host"),
        find("Origin"),
        find("Content-Type"),
        find(ACTION_HEADER),
    );
    let method = rq.method().as_str().to_owned();
    let url = rq.url().to_owned();
    let judged = guard.judge(&Request {
        method: &method,
        url: &url,
        host: host.as_deref(),
        origin: origin.as_deref(),
        content_type: content_type.as_deref(),
        action_header: action.as_deref(),
    });
    let response = match judged {
        Err(refusal) => {
            if refusal.status() == 403 {
                tracing::warn!(?peer, %method, %url, "refused: {}", refusal.message());
            }
            let mut r = json_response(
                refusal.status(),
                serde_json::json!({ "error": refusal.message() }).to_string(),
            );
            if let Refusal::MethodNotAllowed { allow } = refusal {
                r = r.with_header(header("Allow", allow));
            }
            r
        }
        Ok(Route::Page) => common_headers(Response::from_string(PAGE), "text/html; charset=utf-8"),
        Ok(Route::Css) => common_headers(Response::from_string(CSS), "text/css; charset=utf-8"),
        Ok(Route::Js) => {
            common_headers(Response::from_string(JS), "text/javascript; charset=utf-8")
        }
        Ok(Route::State) => json_response(200, published.get().as_str().to_owned()),
        Ok(Route::Action(op)) => {
            // The body says nothing the path does not; read (a little of) it all the same,
            // so the connection stays in step.
            let mut sink = Vec::new();
            let _ = rq.as_reader().take(MAX_BODY).read_to_end(&mut sink);
            press(op, peer, buttons)
        }
    };
    if let Err(e) = rq.respond(response) {
        if matches!(
            e.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ) && let Some(p) = peer
        {
            tracing::warn!(peer = %p, "a client stopped reading: its connection is dropped");
            stalled.mark(p);
        } else {
            tracing::debug!(?peer, "a response was not delivered: {e}");
        }
    }
}

fn press(
    op: ControlOp,
    peer: Option<SocketAddr>,
    buttons: &Buttons,
) -> Response<std::io::Cursor<Vec<u8>>> {
    match buttons.press(op, peer) {
        Ok(reply) => {
            let accepted = reply.accepted != 0
                && ReplyCode::from_code(reply.code).is_none_or(|c| c.is_accepted());
            let body = serde_json::json!({
                "op": op.name(),
                "accepted": accepted,
                "code": ReplyCode::from_code(reply.code).map(|c| c.name()),
                "state": GateState::from_code(reply.state).map(|s| s.name()),
                "mode": GateMode::from_code(reply.mode).map(|m| m.name()),
                "reasons": Reasons(reply.reasons).names(),
                "registration": (reply.registration_id != 0).then(|| registration_text(reply.registration_id)),
                "message": reply.message.as_str(),
            });
            json_response(if accepted { 200 } else { 409 }, body.to_string())
        }
        Err(e) => {
            let status = match e {
                PressError::Busy => 429,
                PressError::Stopping | PressError::NoAnswer(_) => 503,
            };
            json_response(
                status,
                serde_json::json!({ "op": op.name(), "accepted": false, "error": e.to_string() })
                    .to_string(),
            )
        }
    }
}
