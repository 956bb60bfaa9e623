//! The buttons' requests to the gate, on a thread of their own: a request waits up to
//! [`REQUEST_TIMEOUT`] for the gate's answer, which must never hold up the process's loop or
//! the page's other requests.
//!
//! The thread has its own iceoryx2 node (`<kind>-control`, in this process: the gate's
//! audit trail, `<instance>/requests`, records this process's pid) and sends only the ops
//! it is handed, which [`crate::guard`] limits to Hold and Disarm. Each request names the
//! browser's address and port as its `peer`, recorded with it.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Duration;

use dynreg_messages::service::{ControlService, Instance};
use dynreg_messages::{ControlOp, ControlReply, ControlRequest, Peer, ProcessKind};
use dynreg_runtime::{Ports, now_ns};

/// How long a request waits for the gate (as `dynreg hold` does).
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(3);

/// Requests waiting for the thread at most: a burst of clicks beyond it is refused (503)
/// rather than queued behind a gate that does not answer.
const QUEUE: usize = 4;

/// One button press.
#[derive(Debug)]
struct Job {
    op: ControlOp,
    peer: Option<SocketAddr>,
    answer: Sender<Result<ControlReply, String>>,
}

/// Why a press got no answer from the gate.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PressError {
    /// Too many presses wait already.
    #[error("busy: earlier requests still wait for the gate")]
    Busy,
    /// The control thread is gone (the process is stopping).
    #[error("the operator process is stopping")]
    Stopping,
    /// The gate did not answer, or the request could not be sent.
    #[error("{0}")]
    NoAnswer(String),
}

/// The handle the page's server presses buttons through.
#[derive(Debug, Clone)]
pub struct Buttons {
    jobs: SyncSender<Job>,
}

impl Buttons {
    /// Sends `op` (Hold or Disarm) on behalf of `peer` and waits for the gate's reply.
    pub fn press(
        &self,
        op: ControlOp,
        peer: Option<SocketAddr>,
    ) -> Result<ControlReply, PressError> {
        let (answer, reply) = mpsc::channel();
        self.jobs
            .try_send(Job { op, peer, answer })
            .map_err(|e| match e {
                TrySendError::Full(_) => PressError::Busy,
                TrySendError::Disconnected(_) => PressError::Stopping,
            })?;
        // The thread answers within its own timeout; a little more here for the queue.
        match reply.recv_timeout(REQUEST_TIMEOUT * (QUEUE as u32 + 1)) {
            Ok(Ok(r)) => Ok(r),
            Ok(Err(e)) => Err(PressError::NoAnswer(e)),
            Err(_) => Err(PressError::Stopping),
        }
    }
}

/// The control thread.
#[derive(Debug)]
pub struct ControlThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl ControlThread {
    /// Starts the thread with its own node in `instance`; the [`Buttons`] press through it.
    pub fn start(instance: Instance) -> std::io::Result<(Self, Buttons)> {
        let (jobs, queue) = mpsc::sync_channel(QUEUE);
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("operator-control".into())
            .spawn(move || serve(&instance, &queue, &stopping))?;
        Ok((
            Self {
                stop,
                handle: Some(handle),
            },
            Buttons { jobs },
        ))
    }

    /// Stops the thread once its current request is answered.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn serve(instance: &Instance, queue: &Receiver<Job>, stop: &AtomicBool) {
    let node = format!("{}-control", ProcessKind::Operator.name());
    // Opened when the first button is pressed, and again after a failure.
    let mut client = None;
    while !stop.load(Ordering::Relaxed) {
        let job = match queue.recv_timeout(Duration::from_millis(100)) {
            Ok(job) => job,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return,
        };
        if client.is_none() {
            client = Ports::new(instance.clone(), &node)
                .and_then(|p| Ok((p.control_client(ControlService::Gate)?, p)))
                .map_err(|e| tracing::error!("cannot open the gate's control service: {e}"))
                .ok();
        }
        let result = match &client {
            None => Err("cannot open the gate's control service (see the log)".to_owned()),
            Some((c, _)) => {
                let request = ControlRequest {
                    peer: job.peer.map(Peer::of).unwrap_or_default(),
                    ..ControlRequest::from_this_process(job.op, now_ns())
                };
                c.request(request, REQUEST_TIMEOUT)
                    .map_err(|e| e.to_string())
            }
        };
        match &result {
            Ok(r) => {
                tracing::info!(op = %job.op, peer = ?job.peer, accepted = r.accepted, message = %r.message, "operator page request")
            }
            Err(e) => {
                tracing::warn!(op = %job.op, peer = ?job.peer, "operator page request failed: {e}");
                client = None;
            }
        }
        let _ = job.answer.send(result);
    }
}
