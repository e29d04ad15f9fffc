//! One error type per kind of operation: setting up ([`CreateError`]),
//! sending ([`SendError`]), receiving or waiting ([`ReceiveError`]) and
//! inspecting or cleaning a run's nodes ([`HealthError`]).
//!
//! Each is a struct naming the node that failed (`agent-3`, `world`,
//! `camera-localizer`, which carries the agent id) and the service, plus a
//! kind enum that wraps iceoryx2's own error. A message therefore reads
//! `agent-3: cannot send on service "swarm/r1/agent/5/inbox": ...`, which is
//! enough to find the culprit in a log of 500 processes.

use std::fmt;

use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError as IoxReceiveError, SendError as IoxSendError};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

/// Setting up a node, a service or a port failed.
#[derive(Debug, thiserror::Error)]
pub struct CreateError {
    /// The node that was being set up (`agent-3`, `world`, ...).
    pub node: String,
    /// The service, or `None` when the node itself could not be created.
    pub service: Option<String>,
    pub kind: CreateErrorKind,
}

impl fmt::Display for CreateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.service {
            Some(s) => write!(
                f,
                "{}: cannot set up service \"{s}\": {}",
                self.node, self.kind
            ),
            None => write!(f, "{}: cannot set up the node: {}", self.node, self.kind),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CreateErrorKind {
    /// The name is not a valid iceoryx2 node or service name (length,
    /// characters); the message says which check failed.
    #[error("invalid iceoryx2 name: {0}")]
    Name(String),
    #[error("node creation failed: {0}")]
    Node(NodeCreationFailure),
    /// Most often: another process created the service with other limits or
    /// types (a different number of agents, another build).
    #[error("open or create failed (do all processes use the same agent list and build?): {0}")]
    PubSub(PublishSubscribeOpenOrCreateError),
    #[error("open or create failed (do all processes use the same agent list and build?): {0}")]
    Event(EventOpenOrCreateError),
    #[error("cannot create publisher: {0}{hint}", hint = publisher_hint(*.0))]
    Publisher(PublisherCreateError),
    #[error("cannot create subscriber: {0}")]
    Subscriber(SubscriberCreateError),
    #[error("cannot create notifier: {0}")]
    Notifier(NotifierCreateError),
    #[error("cannot create listener: {0}")]
    Listener(ListenerCreateError),
    /// The world could not send its start-up hello.
    #[error("cannot send the start-up hello: {0}")]
    Hello(NotifierNotifyError),
    /// The shared word that counts a tick's answers (see `answers.rs`).
    #[error("cannot create the answer count: {0}")]
    AnswerCount(String),
    /// The arguments make no sense (empty or duplicate agent ids, an agent
    /// that is not in the list, a zero-sized frame, ...).
    #[error("{0}")]
    Invalid(String),
}

impl CreateError {
    /// Another publisher holds a single-writer role (an agent's command
    /// service): a live process claiming the same id, or a dead predecessor
    /// whose node is not cleaned up yet.
    pub fn is_role_taken(&self) -> bool {
        matches!(
            self.kind,
            CreateErrorKind::Publisher(PublisherCreateError::ExceedsMaxSupportedPublishers)
        )
    }
}

/// Loaning, sending or notifying failed.
#[derive(Debug, thiserror::Error)]
#[error("{node}: cannot send on service \"{service}\": {kind}")]
pub struct SendError {
    pub node: String,
    pub service: String,
    pub kind: SendErrorKind,
}

#[derive(Debug, thiserror::Error)]
pub enum SendErrorKind {
    #[error("loan failed: {0}")]
    Loan(LoanError),
    #[error("send failed: {0}")]
    Send(IoxSendError),
    #[error("cannot update connections: {0}")]
    Connection(ConnectionFailure),
    #[error("notify failed: {0}")]
    Notify(NotifierNotifyError),
    /// The publisher for this peer could not be set up (created lazily on
    /// the first send).
    #[error("{0}")]
    Setup(Box<CreateError>),
    /// Setting up the publisher for this peer failed recently; it is tried
    /// again after this long.
    #[error("the peer's inbox was unreachable; trying again in {0:.1?}")]
    Backoff(std::time::Duration),
    /// The localizer answered a tick but cannot open the world's answer
    /// count: the world, which reads the localizer's answers there only,
    /// would wait for it until it takes it for hung.
    #[error("cannot open the world's answer count")]
    NoAnswerCount,
    /// The message does not fit the swarm (unknown recipient, trust row of
    /// the wrong length, a sender id that is not this agent's, ...).
    #[error("{0}")]
    Invalid(String),
}

/// Receiving or waiting failed.
#[derive(Debug, thiserror::Error)]
#[error("{node}: cannot receive on service \"{service}\": {kind}")]
pub struct ReceiveError {
    pub node: String,
    pub service: String,
    pub kind: ReceiveErrorKind,
}

#[derive(Debug, thiserror::Error)]
pub enum ReceiveErrorKind {
    #[error("receive failed: {0}")]
    Receive(IoxReceiveError),
    #[error("wait failed: {0}")]
    Wait(ListenerWaitError),
    #[error("{0}")]
    Health(HealthError),
}

/// Listing or cleaning a run's nodes failed.
#[derive(Debug, thiserror::Error)]
#[error("run {run}: cannot list the nodes: {kind}")]
pub struct HealthError {
    pub run: String,
    pub kind: NodeListFailure,
}

fn publisher_hint(e: PublisherCreateError) -> &'static str {
    match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => {
            " (every publisher slot is taken: is another process already running in this \
             role, or did one die without its node being cleaned up?)"
        }
        _ => "",
    }
}
