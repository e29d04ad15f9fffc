//! The live output of a [`Recorder`](crate::Recorder): a Foxglove WebSocket
//! server (the `foxglove` crate's) that serves the recording's channels as
//! the run produces them.
//!
//! A client that falls behind never slows the caller: logging a message
//! only offers it to each subscribed client's bounded queue (1024
//! messages), dropping that client's oldest queued message when it is full;
//! a client whose control queue (advertisements, time) fills up is
//! disconnected. The sockets are served by the crate's own tokio runtime.
//!
//! Without the `foxglove` feature (which pulls in tokio and a WebSocket
//! stack) there is no server and asking for one is an error.

use crate::encode::{ChannelSpec, Messages};
use crate::error::RecordingError;
use std::net::SocketAddr;

#[cfg(feature = "foxglove")]
use foxglove::websocket::Capability;
#[cfg(feature = "foxglove")]
use foxglove::{Context, PartialMetadata, RawChannel, WebSocketServer, WebSocketServerHandle};
#[cfg(feature = "foxglove")]
use std::sync::Arc;

#[cfg(feature = "foxglove")]
pub(crate) struct LiveServer {
    /// Taken by `stop` (or the drop); the server's tasks run until then.
    handle: Option<WebSocketServerHandle>,
    /// Kept alive here: the server and the channels only hold it weakly.
    _context: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    addr: SocketAddr,
}

#[cfg(feature = "foxglove")]
impl LiveServer {
    pub fn start(
        addr: SocketAddr,
        name: &str,
        specs: &[ChannelSpec],
    ) -> Result<Self, RecordingError> {
        let serve_err = |source| RecordingError::Serve { addr, source };
        // A context of its own, not the process-wide default: nothing else
        // in the process logs to this server.
        let context = Context::new();
        let channels = specs
            .iter()
            .map(|spec| {
                context
                    .channel_builder(spec.topic.as_str())
                    .message_encoding(spec.message_encoding)
                    .schema(spec.schema.clone())
                    .metadata(spec.metadata.clone())
                    .build_raw()
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(serve_err)?;
        let handle = WebSocketServer::new()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .context(&context)
            // The run's simulated clock: viewers follow it as they would a
            // ROS /clock, and message log times are on it.
            .capabilities([Capability::Time])
            .start_blocking()
            .map_err(serve_err)?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        Ok(Self {
            handle: Some(handle),
            _context: context,
            channels,
            addr,
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Offers every message to the clients subscribed to its channel, then
    /// moves their clock to the messages' time.
    pub fn publish(&self, messages: &Messages) {
        let meta = PartialMetadata {
            log_time: Some(messages.time),
        };
        for (channel, payload) in messages.iter() {
            self.channels[channel].log_with_meta(payload, meta);
        }
        if let Some(handle) = &self.handle {
            handle.broadcast_time(messages.time);
        }
    }

    /// Closes the clients' connections and waits for the server's tasks.
    pub fn stop(mut self) {
        if let Some(handle) = self.handle.take() {
            handle.stop().wait_blocking();
        }
    }
}

#[cfg(feature = "foxglove")]
impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take() {
            // Not waited for: a drop may run while unwinding.
            handle.stop().detach_all();
        }
    }
}

/// Built without the server: it cannot be started, so it never exists.
#[cfg(not(feature = "foxglove"))]
pub(crate) enum LiveServer {}

#[cfg(not(feature = "foxglove"))]
impl LiveServer {
    pub fn start(
        addr: SocketAddr,
        _name: &str,
        _specs: &[ChannelSpec],
    ) -> Result<Self, RecordingError> {
        Err(RecordingError::LiveNotBuilt { addr })
    }

    pub fn addr(&self) -> SocketAddr {
        match *self {}
    }

    pub fn publish(&self, _messages: &Messages) {
        match *self {}
    }

    pub fn stop(self) {
        match self {}
    }
}
