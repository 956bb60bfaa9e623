//! The TCP side: a non-blocking listener and its clients, each with a bounded queue of
//! whole frames. Nothing here ever blocks: a client that reads slowly loses its oldest
//! unsent frames (counted); one that makes no progress for `stall_timeout_ns` while frames
//! wait, that sends garbage, or that closes, is dropped (counted, with the reason). The
//! server's loop, and so the rest of the set, never waits on a client.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};

use crate::frame::Frame;
use crate::task::ClientId;
use crate::wire::{DecodeError, HEADER_SIZE, Message, decode, decode_header};

/// The bounds every client is held to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Clients at once; one more is accepted and closed at once.
    pub max_clients: usize,
    /// Bytes of frames queued per client.
    pub queue_bytes: usize,
    /// A client whose queue has not moved for this long is dropped.
    pub stall_timeout_ns: u64,
    /// The largest body accepted from a client.
    pub max_body: u64,
}

/// Why a client was let go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DropReason {
    /// It closed the connection.
    Closed,
    /// Its frames did not move for the stall timeout: it does not read.
    Stalled {
        /// Bytes waiting.
        queued: usize,
    },
    /// It sent bytes that are not OpenIGTLink (the stream cannot be resynchronised).
    Garbage(DecodeError),
    /// The socket failed.
    Io(String),
    /// More clients than `max_clients`.
    TooMany,
}

impl core::fmt::Display for DropReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DropReason::Closed => f.write_str("closed by the client"),
            DropReason::Stalled { queued } => {
                write!(
                    f,
                    "not reading ({queued} bytes waiting past the stall timeout)"
                )
            }
            DropReason::Garbage(e) => write!(f, "sent what is not OpenIGTLink: {e}"),
            DropReason::Io(e) => write!(f, "socket error: {e}"),
            DropReason::TooMany => f.write_str("too many clients"),
        }
    }
}

/// Counters since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Connections accepted (and kept).
    pub accepted: u64,
    /// Clients dropped, for any reason.
    pub dropped_clients: u64,
    /// Frames a client's full queue lost.
    pub dropped_frames: u64,
    /// Messages received from clients.
    pub received: u64,
}

/// What one [`Clients::poll`] found.
#[derive(Debug, Default)]
pub struct Polled {
    /// New clients, with their address.
    pub accepted: Vec<(ClientId, SocketAddr)>,
    /// Messages received.
    pub received: Vec<(ClientId, Message)>,
    /// Clients let go, and why.
    pub dropped: Vec<(ClientId, SocketAddr, DropReason)>,
    /// Whole messages with a valid CRC that could not be read (a device name that is not
    /// ASCII, a content of the wrong size): skipped, the client stays.
    pub skipped: Vec<(ClientId, DecodeError)>,
}

struct Client {
    id: ClientId,
    peer: SocketAddr,
    stream: TcpStream,
    queue: VecDeque<Vec<u8>>,
    queued: usize,
    /// Bytes of the front frame already written: a frame once started is finished, or the
    /// stream would be corrupt.
    front_sent: usize,
    last_progress_ns: u64,
    inbox: Vec<u8>,
    /// The header version it gets: 1 until it sends a message of version 2 ([`Frame`]).
    version: u16,
}

/// The listener and every connected client.
pub struct Clients {
    listener: TcpListener,
    clients: Vec<Client>,
    next_id: ClientId,
    limits: Limits,
    counters: Counters,
}

impl core::fmt::Debug for Clients {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Clients")
            .field("listening", &self.listener.local_addr().ok())
            .field("clients", &self.clients.len())
            .field("counters", &self.counters)
            .finish()
    }
}

impl Clients {
    /// The TCP peer of client `id`, while it is connected.
    pub fn peer(&self, id: ClientId) -> Option<SocketAddr> {
        self.clients.iter().find(|c| c.id == id).map(|c| c.peer)
    }

    /// Listens on `address` (non-blocking).
    pub fn bind(address: SocketAddr, limits: Limits) -> io::Result<Self> {
        let listener = TcpListener::bind(address)?;
        listener.set_nonblocking(true)?;
        Ok(Self {
            listener,
            clients: Vec::new(),
            next_id: 1,
            limits,
            counters: Counters::default(),
        })
    }

    /// The address listened on.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Clients connected now.
    pub fn len(&self) -> usize {
        self.clients.len()
    }

    /// True when no client is connected.
    pub fn is_empty(&self) -> bool {
        self.clients.is_empty()
    }

    /// Counters since start.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Accepts new clients and reads what the clients sent, without waiting.
    pub fn poll(&mut self, now_ns: u64, polled: &mut Polled) {
        loop {
            match self.listener.accept() {
                Ok((stream, peer)) => {
                    let id = self.next_id;
                    self.next_id += 1;
                    if self.clients.len() >= self.limits.max_clients {
                        polled.dropped.push((id, peer, DropReason::TooMany));
                        self.counters.dropped_clients += 1;
                        continue;
                    }
                    if let Err(e) = stream.set_nonblocking(true) {
                        polled
                            .dropped
                            .push((id, peer, DropReason::Io(e.to_string())));
                        self.counters.dropped_clients += 1;
                        continue;
                    }
                    // Small frames at 60 Hz: no Nagle delay.
                    let _ = stream.set_nodelay(true);
                    self.clients.push(Client {
                        id,
                        peer,
                        stream,
                        queue: VecDeque::new(),
                        queued: 0,
                        front_sent: 0,
                        last_progress_ns: now_ns,
                        inbox: Vec::new(),
                        version: 1,
                    });
                    self.counters.accepted += 1;
                    polled.accepted.push((id, peer));
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                // A connection that failed before it was accepted (reset): try the next.
                Err(e) if e.kind() == io::ErrorKind::ConnectionAborted => continue,
                Err(_) => break,
            }
        }
        let max_body = self.limits.max_body;
        let mut i = 0;
        while i < self.clients.len() {
            let client = &mut self.clients[i];
            match read_client(client, max_body, &mut polled.received, &mut polled.skipped) {
                Ok(n) => {
                    self.counters.received += n;
                    i += 1;
                }
                Err(why) => {
                    let c = self.clients.swap_remove(i);
                    self.counters.dropped_clients += 1;
                    polled.dropped.push((c.id, c.peer, why));
                }
            }
        }
    }

    /// Queues `frame` for every client, in the header version each speaks.
    pub fn broadcast(&mut self, frame: &Frame) {
        let limit = self.limits.queue_bytes;
        for c in &mut self.clients {
            self.counters.dropped_frames += enqueue(c, frame.for_version(c.version), limit);
        }
    }

    /// The header version client `id` is sent (`None` when it is gone).
    pub fn version_of(&self, id: ClientId) -> Option<u16> {
        self.clients.iter().find(|c| c.id == id).map(|c| c.version)
    }

    /// Queues `frame` for client `id` (nothing when it is gone).
    pub fn send_to(&mut self, id: ClientId, frame: &Frame) {
        let limit = self.limits.queue_bytes;
        if let Some(c) = self.clients.iter_mut().find(|c| c.id == id) {
            self.counters.dropped_frames += enqueue(c, frame.for_version(c.version), limit);
        }
    }

    /// Writes what each client's socket takes now; drops the clients that stalled or failed.
    pub fn flush(&mut self, now_ns: u64, dropped: &mut Vec<(ClientId, SocketAddr, DropReason)>) {
        let stall = self.limits.stall_timeout_ns;
        let mut i = 0;
        while i < self.clients.len() {
            let outcome = write_client(&mut self.clients[i], now_ns, stall);
            match outcome {
                Ok(()) => i += 1,
                Err(why) => {
                    let c = self.clients.swap_remove(i);
                    self.counters.dropped_clients += 1;
                    dropped.push((c.id, c.peer, why));
                }
            }
        }
    }
}

/// Queues a frame, dropping the oldest unstarted ones to make room; how many were dropped
/// (the new one included when it alone is larger than the queue).
fn enqueue(c: &mut Client, frame: &[u8], limit: usize) -> u64 {
    // An empty frame is no message (and its write would read as a closed socket).
    if frame.is_empty() {
        return 0;
    }
    let mut dropped = 0;
    // Never the front frame once started.
    let keep = usize::from(c.front_sent > 0);
    while c.queued + frame.len() > limit && c.queue.len() > keep {
        let old = c.queue.remove(keep).map_or(0, |f| f.len());
        c.queued -= old;
        dropped += 1;
    }
    if c.queued + frame.len() > limit {
        return dropped + 1;
    }
    if c.queue.is_empty() {
        c.front_sent = 0;
    }
    c.queued += frame.len();
    c.queue.push_back(frame.to_vec());
    dropped
}

fn write_client(c: &mut Client, now_ns: u64, stall_ns: u64) -> Result<(), DropReason> {
    while let Some(front) = c.queue.front() {
        match c.stream.write(&front[c.front_sent..]) {
            Ok(0) => return Err(DropReason::Closed),
            Ok(n) => {
                c.last_progress_ns = now_ns;
                c.front_sent += n;
                if c.front_sent == front.len() {
                    c.queued -= front.len();
                    c.queue.pop_front();
                    c.front_sent = 0;
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(DropReason::Io(e.to_string())),
        }
    }
    if c.queue.is_empty() {
        c.last_progress_ns = now_ns;
    } else if now_ns.saturating_sub(c.last_progress_ns) > stall_ns {
        return Err(DropReason::Stalled { queued: c.queued });
    }
    Ok(())
}

/// Reads what is there, decodes every whole message; how many.
fn read_client(
    c: &mut Client,
    max_body: u64,
    out: &mut Vec<(ClientId, Message)>,
    skipped: &mut Vec<(ClientId, DecodeError)>,
) -> Result<u64, DropReason> {
    let mut buf = [0u8; 16 * 1024];
    // Bounded per poll: one client cannot keep the loop reading forever.
    for _ in 0..16 {
        match c.stream.read(&mut buf) {
            Ok(0) => return Err(DropReason::Closed),
            Ok(n) => c.inbox.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(DropReason::Io(e.to_string())),
        }
    }
    let mut n = 0;
    let mut at = 0;
    loop {
        match decode(&c.inbox[at..], max_body) {
            Ok((message, used)) => {
                at += used;
                n += 1;
                // The client speaks version 2: from now on it is sent version 2.
                c.version = c.version.max(message.version.min(2));
                out.push((c.id, message));
            }
            Err(DecodeError::Incomplete { .. }) => break,
            Err(e) if e.is_framing() => return Err(DropReason::Garbage(e)),
            Err(e) => {
                // Whole and CRC-checked: its size is known, skip it.
                let header =
                    decode_header(&c.inbox[at..], max_body).map_err(DropReason::Garbage)?;
                c.version = c.version.max(header.version.min(2));
                let size = HEADER_SIZE + header.body_size as usize;
                at += size;
                skipped.push((c.id, e));
            }
        }
    }
    c.inbox.drain(..at);
    Ok(n)
}
