//! Every service's settings, in one place, and the one way to open each.
//!
//! iceoryx2 fixes a service's limits when the first process creates it, and
//! a later opener that asks for more gets an error. Processes start in any
//! order, so all of them `open_or_create` every service through the
//! functions below, with settings computed from the same agent list: the
//! settings are identical whoever comes first.
//!
//! Limits, with n agents and [`SPARE`] = 2 extra slots for a restarted
//! process whose dead predecessor is not cleaned up yet, or a tool:
//!
//! | service            | publishers | subscribers | nodes | buffer |
//! |--------------------|-----------:|------------:|------:|-------:|
//! | sensors            | 1          | n + 2       | n + 4 | 2      |
//! | frame              | 1          | 1 + 2       | 4     | 1      |
//! | fix                | 1          | n + 1 + 2   | n + 4 | 4      |
//! | clock              | 1          | n + 1 + 2   | n + 4 | 2      |
//! | agent/{id}/inbox   | n + 2      | 1 + 2       | n + 4 | 4      |
//! | agent/{id}/command | **1**      | 1 + 2       | 4     | 4      |
//!
//! | event | notifiers | listeners | nodes | max event id |
//! |-------|----------:|----------:|------:|-------------:|
//! | tick  | 1         | n + 1 + 2 | n + 4 | 2            |
//! | frame-ready | 1   | 1 + 2     | 4     | 0            |
//! | done  | n + 1 + 2 | 1 + 2     | n + 4 | n            |
//!
//! - Single-writer services allow one publisher, so a second process that
//!   claims the same role fails at creation (`ExceedsMaxSupportedPublishers`)
//!   instead of mixing its samples in. For `command` that is the
//!   authenticity guarantee the world relies on.
//! - Buffers are per publisher→subscriber connection; with safe overflow
//!   (always on: with it off a publisher blocked 3.2 s after its subscriber
//!   was killed) the newest samples win. Receivers drain every tick, so
//!   small buffers suffice; history is 0 (nobody needs the past).
//! - Event ids: see [`crate::wire::WireClock`] for why the tick number is not
//!   the event id.

use std::collections::HashMap;
use std::fmt::Debug;
use std::sync::Mutex;

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::Builder as PubSubBuilder;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::sync::atomic::{AtomicU64, Ordering};
use swarm_common::scenario::MAX_AGENTS;
use swarm_common::{AgentId, Fix};

use crate::error::{CreateError, CreateErrorKind, ReceiveError, ReceiveErrorKind};
use crate::messages::HELLO_EVENT;
use crate::names;
use crate::run::{RunId, iceoryx_config};
use crate::wire::{
    CommandHeader, FrameWireHeader, InboxHeader, SensorsHeader, WIRE_VERSION, WireClock, WireFix,
    WirePeerRow, WireSensor,
};

/// The iceoryx2 service variant every port uses. Its ports are `Send`
/// (mutex-protected), so a process may build them on one thread and run its
/// loop on another; the files in shared memory are the same as `ipc`'s.
pub type Ipc = ipc_threadsafe::Service;

/// The process-local variant: the same ports over memory of this process
/// alone, so a world, its agents and the localizer can run as threads of one
/// test, and nothing is left in `/dev/shm`.
pub type Local = local_threadsafe::Service;

/// An iceoryx2 service variant the ports run over. Every port struct takes
/// one as a type parameter, [`Ipc`] by default.
pub trait PortService: iceoryx2::service::Service {
    /// Whether every port of the service lives in one process: then the
    /// tick's answer count is a word of this process (see `answers.rs`)
    /// rather than a POSIX shared memory object.
    const PROCESS_LOCAL: bool;
}

impl PortService for ipc::Service {
    const PROCESS_LOCAL: bool = false;
}

impl PortService for ipc_threadsafe::Service {
    const PROCESS_LOCAL: bool = false;
}

impl PortService for local::Service {
    const PROCESS_LOCAL: bool = true;
}

impl PortService for local_threadsafe::Service {
    const PROCESS_LOCAL: bool = true;
}

/// Extra slots on every limit: a restarted process whose dead predecessor
/// still holds a slot, or an inspecting tool.
pub const SPARE: usize = 2;

/// Cap on the samples the sensors publisher preallocates. iceoryx2 sizes
/// for the worst case, subscribers × (buffer + borrowed): with n subscribers
/// and an n-robot payload that grows as n² (48 MB at n = 500). Our receivers
/// never hold a sample beyond the call that reads it, so the samples alive at
/// once are the newest few; 32 leaves room for dead processes' buffers.
const SENSORS_PREALLOCATION: usize = 32;

pub(crate) type SensorsService<S = Ipc> = PubSubFactory<S, [WireSensor], SensorsHeader>;
pub(crate) type FrameService<S = Ipc> = PubSubFactory<S, [u8], FrameWireHeader>;
pub(crate) type FixService<S = Ipc> = PubSubFactory<S, WireFix, ()>;
pub(crate) type ClockService<S = Ipc> = PubSubFactory<S, WireClock, ()>;
pub(crate) type InboxService<S = Ipc> = PubSubFactory<S, [f64], InboxHeader>;
pub(crate) type CommandService<S = Ipc> = PubSubFactory<S, [WirePeerRow], CommandHeader>;

#[derive(Clone, Copy, Debug)]
struct PubSub {
    publishers: usize,
    subscribers: usize,
    nodes: usize,
    buffer: usize,
}

#[derive(Clone, Copy, Debug)]
struct Event {
    notifiers: usize,
    listeners: usize,
    nodes: usize,
    max_event_id: usize,
}

fn sensors_settings(n: usize) -> PubSub {
    PubSub {
        publishers: 1,
        subscribers: n + SPARE,
        nodes: n + 2 + SPARE,
        buffer: 2,
    }
}

fn frame_settings() -> PubSub {
    PubSub {
        publishers: 1,
        subscribers: 1 + SPARE,
        nodes: 2 + SPARE,
        buffer: 1,
    }
}

fn fix_settings(n: usize) -> PubSub {
    PubSub {
        publishers: 1,
        // The agents, and the world, which records what each was given.
        subscribers: n + 1 + SPARE,
        nodes: n + 2 + SPARE,
        buffer: 4,
    }
}

fn clock_settings(n: usize) -> PubSub {
    PubSub {
        publishers: 1,
        subscribers: n + 1 + SPARE,
        nodes: n + 2 + SPARE,
        buffer: 2,
    }
}

fn inbox_settings(n: usize) -> PubSub {
    PubSub {
        publishers: n + SPARE,
        subscribers: 1 + SPARE,
        nodes: n + 2 + SPARE,
        buffer: 4,
    }
}

fn command_settings() -> PubSub {
    PubSub {
        // One: the world must be able to trust who sent a command.
        publishers: 1,
        subscribers: 1 + SPARE,
        nodes: 2 + SPARE,
        buffer: 4,
    }
}

fn frame_ready_settings() -> Event {
    Event {
        notifiers: 1,
        listeners: 1 + SPARE,
        nodes: 2 + SPARE,
        max_event_id: 0,
    }
}

fn tick_settings(n: usize) -> Event {
    Event {
        notifiers: 1,
        listeners: n + 1 + SPARE,
        nodes: n + 2 + SPARE,
        max_event_id: HELLO_EVENT,
    }
}

fn done_settings(n: usize) -> Event {
    Event {
        notifiers: n + 1 + SPARE,
        listeners: 1 + SPARE,
        nodes: n + 2 + SPARE,
        // `Done::event_id`: agents index + 1 (1..=n), the localizer 0
        max_event_id: n,
    }
}

fn apply<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend, S: PortService>(
    b: PubSubBuilder<P, H, S>,
    s: PubSub,
) -> PubSubBuilder<P, H, S> {
    b.max_publishers(s.publishers)
        .max_subscribers(s.subscribers)
        .max_nodes(s.nodes)
        .subscriber_max_buffer_size(s.buffer)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
}

/// What every port struct holds: its node, the run, the agent list.
pub(crate) struct Ctx<S: PortService = Ipc> {
    pub run: RunId,
    pub node: Node<S>,
    pub node_name: String,
    pub ids: Vec<AgentId>,
}

/// Checks the agent list every port struct is built from.
fn check_ids(ids: &[AgentId]) -> Result<(), String> {
    if ids.is_empty() {
        return Err("the agent list is empty".into());
    }
    if ids.len() > MAX_AGENTS {
        return Err(format!(
            "{} agents, at most {MAX_AGENTS} are supported",
            ids.len()
        ));
    }
    let mut sorted = ids.to_vec();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!("agent id {} appears twice in the agent list", w[0]));
    }
    Ok(())
}

impl<S: PortService> Ctx<S> {
    /// Creates the process's node (`SignalHandlingMode::Disabled`: the
    /// processes handle SIGTERM/SIGINT themselves, and iceoryx2's default
    /// would replace their handlers on the first wait).
    pub fn new(run: &RunId, node_name: String, ids: &[AgentId]) -> Result<Self, CreateError> {
        let fail = |kind| CreateError {
            node: node_name.clone(),
            service: None,
            kind,
        };
        check_ids(ids).map_err(|m| fail(CreateErrorKind::Invalid(m)))?;
        let name =
            NodeName::new(&node_name).map_err(|e| fail(CreateErrorKind::Name(format!("{e:?}"))))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&iceoryx_config(run))
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| fail(CreateErrorKind::Node(e)))?;
        Ok(Self {
            run: run.clone(),
            node,
            node_name,
            ids: ids.to_vec(),
        })
    }

    pub fn n(&self) -> usize {
        self.ids.len()
    }

    pub fn index_of(&self, id: AgentId) -> Option<usize> {
        self.ids.iter().position(|&a| a == id)
    }

    pub fn err(&self, service: &str, kind: CreateErrorKind) -> CreateError {
        CreateError {
            node: self.node_name.clone(),
            service: Some(service.to_string()),
            kind,
        }
    }

    pub fn invalid(&self, msg: String) -> CreateError {
        CreateError {
            node: self.node_name.clone(),
            service: None,
            kind: CreateErrorKind::Invalid(msg),
        }
    }

    fn service_name(&self, name: &str) -> Result<ServiceName, CreateError> {
        ServiceName::new(name).map_err(|e| self.err(name, CreateErrorKind::Name(format!("{e:?}"))))
    }

    fn open_slice<T, H>(
        &self,
        name: &str,
        s: PubSub,
    ) -> Result<PubSubFactory<S, [T], H>, CreateError>
    where
        T: Debug + ZeroCopySend,
        H: Debug + ZeroCopySend,
    {
        let b = self
            .node
            .service_builder(&self.service_name(name)?)
            .publish_subscribe::<[T]>()
            .user_header::<H>();
        apply(b, s)
            .open_or_create()
            .map_err(|e| self.err(name, CreateErrorKind::PubSub(e)))
    }

    fn open_plain<T: Debug + ZeroCopySend>(
        &self,
        name: &str,
        s: PubSub,
    ) -> Result<PubSubFactory<S, T, ()>, CreateError> {
        let b = self
            .node
            .service_builder(&self.service_name(name)?)
            .publish_subscribe::<T>();
        apply(b, s)
            .open_or_create()
            .map_err(|e| self.err(name, CreateErrorKind::PubSub(e)))
    }

    fn open_event(&self, name: &str, s: Event) -> Result<EventFactory<S>, CreateError> {
        self.node
            .service_builder(&self.service_name(name)?)
            .event()
            .max_notifiers(s.notifiers)
            .max_listeners(s.listeners)
            .max_nodes(s.nodes)
            .event_id_max_value(s.max_event_id)
            .open_or_create()
            .map_err(|e| self.err(name, CreateErrorKind::Event(e)))
    }

    pub fn sensors(&self) -> Result<SensorsService<S>, CreateError> {
        self.open_slice(&names::sensors(&self.run), sensors_settings(self.n()))
    }

    pub fn frame(&self) -> Result<FrameService<S>, CreateError> {
        self.open_slice(&names::frame(&self.run), frame_settings())
    }

    pub fn frame_ready(&self) -> Result<EventFactory<S>, CreateError> {
        self.open_event(&names::frame_ready(&self.run), frame_ready_settings())
    }

    pub fn fix(&self) -> Result<FixService<S>, CreateError> {
        self.open_plain(&names::fix(&self.run), fix_settings(self.n()))
    }

    /// Drains a subscriber of the fix service: the valid fixes of the
    /// robots `wanted` says yes to, oldest first (`tick` is the frame's);
    /// "no fix" answers are skipped, samples of another wire version
    /// counted in `dropped`.
    pub fn drain_fixes(
        &self,
        subscriber: &Subscriber<S, WireFix, ()>,
        dropped: &AtomicU64,
        wanted: impl Fn(AgentId) -> bool,
    ) -> Result<Vec<Fix>, ReceiveError> {
        let mut out = Vec::new();
        loop {
            let sample = match subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    return Err(ReceiveError {
                        node: self.node_name.clone(),
                        service: names::fix(&self.run),
                        kind: ReceiveErrorKind::Receive(e),
                    });
                }
            };
            let w = sample.payload();
            if w.version != WIRE_VERSION {
                dropped.fetch_add(1, Ordering::Relaxed);
            } else if wanted(w.robot)
                && let Some(f) = w.to_fix()
            {
                out.push(f);
            }
        }
        Ok(out)
    }

    pub fn clock(&self) -> Result<ClockService<S>, CreateError> {
        self.open_plain(&names::clock(&self.run), clock_settings(self.n()))
    }

    pub fn inbox(&self, agent: AgentId) -> Result<InboxService<S>, CreateError> {
        self.open_slice(&names::inbox(&self.run, agent), inbox_settings(self.n()))
    }

    pub fn command(&self, agent: AgentId) -> Result<CommandService<S>, CreateError> {
        self.open_slice(&names::command(&self.run, agent), command_settings())
    }

    pub fn tick(&self) -> Result<EventFactory<S>, CreateError> {
        self.open_event(&names::tick(&self.run), tick_settings(self.n()))
    }

    pub fn done(&self) -> Result<EventFactory<S>, CreateError> {
        self.open_event(&names::done(&self.run), done_settings(self.n()))
    }

    /// A publisher on a slice service, sized for `max_len` elements.
    pub fn slice_publisher<T, H>(
        &self,
        service: &PubSubFactory<S, [T], H>,
        name: &str,
        max_len: usize,
        preallocation_cap: Option<usize>,
    ) -> Result<iceoryx2::port::publisher::Publisher<S, [T], H>, CreateError>
    where
        T: Debug + ZeroCopySend,
        H: Debug + ZeroCopySend,
    {
        let mut b = service
            .publisher_builder()
            .name(&self.port_name())
            .initial_max_slice_len(max_len.max(1));
        if let Some(cap) = preallocation_cap {
            b = b.override_sample_preallocation(move |worst_case| worst_case.min(cap));
        }
        b.create()
            .map_err(|e| self.err(name, CreateErrorKind::Publisher(e)))
    }

    /// Every publisher is named after its node (`agent-3`, `world`): the
    /// name receivers check in [`Provenance`].
    pub fn port_name(&self) -> PortName {
        // Node names are at most 16 + 6 ASCII characters; a port name may
        // have 64.
        PortName::new(&self.node_name).expect("node names are valid port names")
    }

    /// A publisher on a fixed-size service.
    pub fn plain_publisher<T: Debug + ZeroCopySend>(
        &self,
        service: &PubSubFactory<S, T, ()>,
        name: &str,
    ) -> Result<iceoryx2::port::publisher::Publisher<S, T, ()>, CreateError> {
        service
            .publisher_builder()
            .name(&self.port_name())
            .create()
            .map_err(|e| self.err(name, CreateErrorKind::Publisher(e)))
    }

    pub fn notifier(
        &self,
        service: &EventFactory<S>,
        name: &str,
    ) -> Result<Notifier<S>, CreateError> {
        service
            .notifier_builder()
            .create()
            .map_err(|e| self.err(name, CreateErrorKind::Notifier(e)))
    }

    pub fn listener(
        &self,
        service: &EventFactory<S>,
        name: &str,
    ) -> Result<Listener<S>, CreateError> {
        service
            .listener_builder()
            .create()
            .map_err(|e| self.err(name, CreateErrorKind::Listener(e)))
    }
}

/// The sensors publisher's preallocation cap (see [`SENSORS_PREALLOCATION`]).
pub(crate) fn sensors_preallocation() -> Option<usize> {
    Some(SENSORS_PREALLOCATION)
}

/// Which agent sent a sample, as iceoryx2 knows it: the sample names its
/// publisher port, and the service's dynamic config (in shared memory,
/// maintained by iceoryx2 as ports come and go) has that port's name, which
/// this crate sets to the owner's node name, `agent-{id}`. A port that is not
/// registered on the service (gone, or never there) is nobody's.
///
/// This catches a misconfigured, duplicated or foreign process, not a
/// malicious one that forges names: iceoryx2 has no authentication beyond
/// file permissions. The node name would be no stronger (it is self-declared
/// too) and costs a file read per node of the service to look up: 0.4 ms per
/// new sender at N = 100, seconds per agent at N = 500 full mesh.
///
/// The answer for a publisher never changes (ids are unique), so it is
/// looked up once and cached.
#[derive(Default)]
pub(crate) struct Provenance {
    cache: Mutex<HashMap<UniquePublisherId, Option<AgentId>>>,
}

impl Provenance {
    pub fn agent_of<S: PortService, P, H>(
        &self,
        service: &PubSubFactory<S, P, H>,
        publisher: UniquePublisherId,
    ) -> Option<AgentId>
    where
        P: Debug + IceoryxSend + ?Sized,
        H: Debug + ZeroCopySend,
    {
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(&known) = cache.get(&publisher) {
            return known;
        }
        let mut found = None;
        service.dynamic_config().list_publishers(|d| {
            if d.publisher_id == publisher {
                found = names::agent_of_node(d.publisher_name.as_str());
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        // Bound the cache so publisher churn cannot grow it without limit.
        if cache.len() > 4 * MAX_AGENTS {
            cache.clear();
        }
        cache.insert(publisher, found);
        found
    }
}
