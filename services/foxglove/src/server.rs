//! The Foxglove SDK's WebSocket server with the view's two channels. The SDK runs the
//! server on its own threads (a tokio runtime) and keeps a bounded backlog per client: a
//! slow or dead client loses its oldest messages, and publishing never waits for one.

use std::net::IpAddr;
use std::sync::Arc;

use dynreg_messages::Feedback;
use dynreg_messages::service::Instance;
use dynreg_recording::frames::{
    FRAME_TRANSFORM_SCHEMA, FRAMES_SUFFIX, StampClock, frame_transform_schema_on,
};
use dynreg_recording::writer::Recordable;
use dynreg_recording::writer::schema::{MESSAGE_ENCODING, SCHEMA_ENCODING, schema_bytes};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

use crate::view::{Publication, ViewChannel};

/// The server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A channel could not be made (a duplicate topic: cannot happen with a fresh context).
    #[error("cannot create the Foxglove channel {topic:?}: {detail}")]
    Channel {
        /// The topic.
        topic: String,
        /// The SDK's error.
        detail: String,
    },
    /// The address could not be bound (in use, not this host's).
    #[error("cannot listen on {bind}:{port}: {detail}")]
    Bind {
        /// The address.
        bind: IpAddr,
        /// The port.
        port: u16,
        /// The SDK's error.
        detail: String,
    },
}

/// A running WebSocket server.
pub struct LiveServer {
    handle: Option<foxglove::WebSocketServerHandle>,
    frames: Arc<RawChannel>,
    feedback: Arc<RawChannel>,
    /// The channels' context: the channels hold it weakly, so it lives as long as they.
    _context: Arc<Context>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("port", &self.port())
            .finish_non_exhaustive()
    }
}

fn channel(
    ctx: &Arc<Context>,
    topic: String,
    schema: Schema,
) -> Result<Arc<RawChannel>, ServeError> {
    ChannelBuilder::new(topic.clone())
        .context(ctx)
        .message_encoding(MESSAGE_ENCODING)
        .schema(schema)
        .build_raw()
        .map_err(|e| ServeError::Channel {
            topic,
            detail: e.to_string(),
        })
}

impl LiveServer {
    /// Starts the server on `bind:port` (port 0: any free one) with `instance`'s channels:
    /// `<instance>/tf` and `<instance>/feedback`, the recording's names and schemas, so one
    /// layout serves both.
    pub fn start(instance: &Instance, bind: IpAddr, port: u16) -> Result<Self, ServeError> {
        // A context of its own: the SDK's global one would also feed any other sink.
        let ctx = Context::new();
        let frames = channel(
            &ctx,
            format!("{}/{FRAMES_SUFFIX}", instance.as_str()),
            Schema::new(
                FRAME_TRANSFORM_SCHEMA,
                SCHEMA_ENCODING,
                // The live view stamps its frames in wall-clock time (`view.rs`).
                frame_transform_schema_on(StampClock::Realtime).into_bytes(),
            ),
        )?;
        let feedback = channel(
            &ctx,
            format!("{}/feedback", instance.as_str()),
            Schema::new(
                <Feedback as Recordable>::SCHEMA_NAME,
                SCHEMA_ENCODING,
                schema_bytes::<Feedback>(),
            ),
        )?;
        let handle = WebSocketServer::new()
            .name(format!("dynreg-foxglove {}", instance.as_str()))
            .bind(bind.to_string(), port)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| ServeError::Bind {
                bind,
                port,
                detail: e.to_string(),
            })?;
        Ok(Self {
            handle: Some(handle),
            frames,
            feedback,
            _context: ctx,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.handle.as_ref().map_or(0, |h| h.port())
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Hands one message to the server (to the clients subscribed to its channel).
    pub fn publish(&self, p: &Publication) {
        let channel = match p.channel {
            ViewChannel::Frames => &self.frames,
            ViewChannel::Feedback => &self.feedback,
        };
        channel.log_with_meta(
            &p.json,
            PartialMetadata {
                log_time: Some(p.log_time_unix_ns),
            },
        );
    }

    /// Closes every connection and stops the server.
    pub fn stop(mut self) {
        if let Some(handle) = self.handle.take() {
            handle.stop().wait_blocking();
        }
    }
}
