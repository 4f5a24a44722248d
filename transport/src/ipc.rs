//! Everything the process engine's processes share over iceoryx2: the per-run configuration, the
//! services the orchestrator creates for a run (their names and payloads live in
//! `crate::names` and `crate::lockstep`), the ports every process opens on
//! them, the encoding of live faults, and the one way every process waits and wakes.
//!
//! How processes wait (docs/design.md §6.3; measured on these 2-vCPU machines, see
//! `BENCHMARKS.md`): a waiter checks its subscribers, then yields the CPU for at most
//! its yield budget (so a producer on the same core can run), then *parks*: it writes
//! "waiting for tick k" into its park word on a blackboard, issues a full fence, checks once
//! more, and blocks on its event listener. A sender publishes, fences, reads the receiver's park
//! word and notifies only a parked receiver. The fence pair is Dekker's: either the receiver's
//! re-check sees the data, or the sender sees the park word, so no wake-up is lost; a
//! `timed_wait` of 100 ms is a safety net that is never needed in practice (a block that runs
//! out, then finds the data and no late wake-up within one more net, counts as a lost one). No waiter spins:
//! with more processes than cores a spinning waiter holds the core its producer needs.

use std::cell::{Cell, RefCell};
use std::path::{Path, PathBuf};
use std::sync::atomic::{Ordering, fence};
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::join::{JoinReply, JoinRequest};
use crate::lockstep::{
    Grant, InjectReply, InjectRequest, LIVE_FAULT_BYTES, LiveFaultMsg, NOT_PARKED, PHASE_DONE,
    PHASE_READY, ParkWord, Ready, SampleMsg, TickHeader,
};
use crate::names;
use shoal_protocol::{Command, Delivery, Event, ScheduledFault, VehicleRecord, VehicleState};

use crate::wait::{GateTrial, WaitStrategy, Waiter};

/// The iceoryx2 service variant of every process (inter-process, single-threaded ports).
pub type Svc = iceoryx2::service::ipc::Service;

/// An iceoryx2 failure, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {what}: {detail}")]
pub struct IpcError {
    /// What was being done ("creating the node", a service name).
    what: String,
    /// iceoryx2's error, `Debug`-formatted.
    detail: String,
}

impl IpcError {
    /// An error while doing `what`.
    pub fn new(what: impl Into<String>, detail: impl std::fmt::Debug) -> Self {
        Self {
            what: what.into(),
            detail: format!("{detail:?}"),
        }
    }
}

fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> IpcError + '_ {
    move |e| IpcError::new(what, e)
}

/// CLOCK_MONOTONIC in ns: one clock for every process on the machine.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// An iceoryx2 service name, or the one-line error of a name it refuses.
pub fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(err("service name"))
}

/// The iceoryx2 file prefix of a run (every shm object and socket starts with it).
pub fn iox_prefix(run_id: &str) -> String {
    format!("shoal_{run_id}_")
}

/// The iceoryx2 root folder of a run (node and service folders, event sockets). On tmpfs:
/// many nodes starting at once are slow on disk (iceoryx2 FAQ).
pub fn iox_root(run_id: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/shoal_{run_id}_root"))
}

/// Remove every iceoryx2 file of a run: its shm objects and its root folder.
pub fn remove_iox_files(run_id: &str) -> usize {
    let prefix = iox_prefix(run_id);
    let mut removed = 0;
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.filter_map(|e| e.ok()) {
            let name = e.file_name();
            let Some(name) = name.to_str() else { continue };
            if name.starts_with(&prefix) {
                let p = e.path();
                let ok = if p.is_dir() {
                    std::fs::remove_dir_all(&p).is_ok()
                } else {
                    std::fs::remove_file(&p).is_ok()
                };
                removed += ok as usize;
            }
        }
    }
    let root = iox_root(run_id);
    if root.exists() && std::fs::remove_dir_all(&root).is_ok() {
        removed += 1;
    }
    removed
}

/// The per-run iceoryx2 configuration: every file starts with `prefix`, node and service
/// folders and event sockets live under `root`. Dead-node cleanup on node destruction is off:
/// the orchestrator removes a run's files itself, and children dying at shutdown would otherwise
/// race to clean up each other.
pub fn run_config(prefix: &str, root: &Path) -> Result<Config, IpcError> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes()).map_err(err("run prefix"))?;
    let mut root_s = root.to_string_lossy().to_string();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    cfg.global
        .set_root_path(&iceoryx2::prelude::Path::new(root_s.as_bytes()).map_err(err("root path"))?);
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    Ok(cfg)
}

/// A node of this run with signal handling left to us (iceoryx2 would otherwise take SIGINT and
/// SIGTERM over).
pub fn run_node(cfg: &Config, name: &str) -> Result<Node<Svc>, IpcError> {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(err("node name"))?)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(err("creating the node"))
}

// ---------------------------------------------------------------------------------------------
// The services of a run

/// Who is in a run, as the services need it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunLayout {
    /// Vehicle ids in plant order.
    pub vehicles: Vec<u32>,
    /// Ids of every agent process (the leader 0 first, then every vehicle).
    pub agents: Vec<u32>,
    /// Graph nodes (the leader and closed-loop followers): they send samples.
    pub graph: Vec<u32>,
    /// Agents that receive deliveries (closed-loop followers).
    pub receivers: Vec<u32>,
    /// Ticks granted at once at full pace; buffers of the recorder streams are sized from it.
    pub grant_window: u64,
}

impl RunLayout {
    fn nodes(&self, taps: usize) -> usize {
        self.agents.len() + 4 + taps
    }

    /// Buffer of the recorder streams: two grant windows and some slack.
    fn stream_buffer(&self) -> usize {
        2 * self.grant_window as usize + 16
    }
}

/// A publish-subscribe service of payload `T` with user header `H`.
pub type PubSub<T, H = ()> = PubSubFactory<Svc, T, H>;
/// A blackboard holding one process's park word (key 0).
pub type Blackboard = BlackboardFactory<Svc, u64>;
/// An event service: one process's `wake/<who>`.
pub type EventService = EventFactory<Svc>;

/// Live faults a run accepts.
pub const MAX_LIVE_FAULTS: usize = 64;

/// The `inject` request-response service.
pub type InjectService = iceoryx2::service::port_factory::request_response::PortFactory<
    Svc,
    InjectRequest,
    (),
    InjectReply,
    (),
>;

/// The `join` request-response service.
pub type JoinService = iceoryx2::service::port_factory::request_response::PortFactory<
    Svc,
    JoinRequest,
    (),
    JoinReply,
    (),
>;

/// Every service of a run, created by the orchestrator before it starts the children (the
/// creator fixes the limits). Dropping it releases them. The orchestrator opens ports on the
/// public fields; the `_` fields only keep the children's services alive for the run.
pub struct RunServices {
    /// `clock`: grants to the plant and the channel.
    pub clock: PubSub<Grant>,
    _states: PubSub<[VehicleState], TickHeader>,
    _commands: PubSub<Command>,
    _samples: PubSub<SampleMsg>,
    _deliveries: Vec<PubSub<[Delivery], TickHeader>>,
    /// `records`: the plant's per-tick records, to the recorder.
    pub records: PubSub<[VehicleRecord], TickHeader>,
    /// `channel-events`: the channel's per-tick events, to the recorder.
    pub channel_events: PubSub<[Event], TickHeader>,
    /// `ready`: every child announces itself once its ports are open.
    pub ready: PubSub<Ready>,
    /// `live-faults`: injected faults, to the plant and the channel.
    pub live_faults: PubSub<LiveFaultMsg>,
    /// `inject`: `shoal inject`'s requests and the orchestrator's replies.
    pub inject: InjectService,
    /// `join`: every vehicle agent's join request and the orchestrator's reply.
    pub join: JoinService,
    /// `wake/<who>` of the plant, the channel and every agent.
    _events: Vec<EventService>,
    /// `park/<who>`, in the order of `_events`.
    _blackboards: Vec<Blackboard>,
}

fn create_event(
    node: &Node<Svc>,
    name: &str,
    notifiers: usize,
    max_nodes: usize,
) -> Result<EventService, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_listeners(1)
        .max_notifiers(notifiers.max(1))
        .max_nodes(max_nodes)
        // Every drain swaps event_id_max_value + 1 counters: 0.34 µs at 7, 1.5 µs at 255.
        .event_id_max_value(7)
        .create()
        .map_err(err(name))
}

fn create_blackboard(
    node: &Node<Svc>,
    name: &str,
    readers: usize,
    max_nodes: usize,
) -> Result<Blackboard, IpcError> {
    node.service_builder(&service_name(name)?)
        .blackboard_creator::<u64>()
        .max_readers(readers.max(1))
        .max_nodes(max_nodes)
        .add::<ParkWord>(0, ParkWord { tick: NOT_PARKED })
        .create()
        .map_err(err(name))
}

impl RunServices {
    /// Create every service of `layout`'s run on the orchestrator's `node`, with room for `taps`
    /// outside readers.
    pub fn create(node: &Node<Svc>, layout: &RunLayout, taps: usize) -> Result<Self, IpcError> {
        let (clock, states, commands, samples) = Self::lockstep_streams(node, layout, taps)?;
        let deliveries = Self::delivery_streams(node, layout, taps)?;
        let (records, channel_events, ready) = Self::recorder_streams(node, layout, taps)?;
        let (live_faults, inject, join) = Self::control_services(node, layout, taps)?;
        let (events, blackboards) = Self::wake_services(node, layout, taps)?;
        Ok(Self {
            clock,
            _states: states,
            _commands: commands,
            _samples: samples,
            _deliveries: deliveries,
            records,
            channel_events,
            ready,
            live_faults,
            inject,
            join,
            _events: events,
            _blackboards: blackboards,
        })
    }

    /// The tick's own streams: grants, states, commands and samples.
    #[allow(clippy::type_complexity)]
    fn lockstep_streams(
        node: &Node<Svc>,
        layout: &RunLayout,
        taps: usize,
    ) -> Result<
        (
            PubSub<Grant>,
            PubSub<[VehicleState], TickHeader>,
            PubSub<Command>,
            PubSub<SampleMsg>,
        ),
        IpcError,
    > {
        let nodes = layout.nodes(taps);
        let n_agents = layout.agents.len();
        let stream = layout.stream_buffer();
        let ps = |name: &str| service_name(name).map(|n| node.service_builder(&n));
        let clock = ps(names::CLOCK)?
            .publish_subscribe::<Grant>()
            .max_publishers(1)
            .max_subscribers(4)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(2)
            // Grants are cumulative: the latest one is all that matters.
            .enable_safe_overflow(true)
            .create()
            .map_err(err(names::CLOCK))?;
        // States and deliveries overwrite rather than drop: in lockstep at most one is
        // outstanding, and an agent that joins late (agent_restart) must always get the newest.
        // For the same reason a tap on `states` (docs/protocol.md) never holds the plant back:
        // a reader that stops only misses states.
        let states = ps(names::STATES)?
            .publish_subscribe::<[VehicleState]>()
            .user_header::<TickHeader>()
            .max_publishers(1)
            .max_subscribers(n_agents.max(1) + taps)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(2)
            .enable_safe_overflow(true)
            .create()
            .map_err(err(names::STATES))?;
        let commands = ps(names::COMMANDS)?
            .publish_subscribe::<Command>()
            .max_publishers(n_agents.max(1))
            .max_subscribers(1)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(4)
            .enable_safe_overflow(false)
            .create()
            .map_err(err(names::COMMANDS))?;
        // A sender of samples that receives nothing (the leader; every agent of an open-loop
        // run) is held back by the plant, not by the channel: the plant runs up to a grant
        // window ahead of the recorder, which waits for the channel. So up to a window of
        // samples per sender may wait for the channel, and a full buffer would drop one for
        // ever (the channel then waits for it: a deadlock seen on a busy machine). The
        // stream buffer, two windows, holds them all.
        let samples = ps(names::SAMPLES)?
            .publish_subscribe::<SampleMsg>()
            .max_publishers(n_agents.max(1))
            .max_subscribers(1)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(stream)
            .enable_safe_overflow(false)
            .create()
            .map_err(err(names::SAMPLES))?;
        Ok((clock, states, commands, samples))
    }

    /// One `deliveries/<id>` stream per receiver.
    fn delivery_streams(
        node: &Node<Svc>,
        layout: &RunLayout,
        taps: usize,
    ) -> Result<Vec<PubSub<[Delivery], TickHeader>>, IpcError> {
        let nodes = layout.nodes(taps);
        let ps = |name: &str| service_name(name).map(|n| node.service_builder(&n));
        let mut deliveries = Vec::with_capacity(layout.receivers.len());
        for &id in &layout.receivers {
            let name = names::deliveries(id);
            deliveries.push(
                ps(&name)?
                    .publish_subscribe::<[Delivery]>()
                    .user_header::<TickHeader>()
                    .max_publishers(1)
                    .max_subscribers(1 + taps)
                    .max_nodes(nodes)
                    .subscriber_max_buffer_size(2)
                    .enable_safe_overflow(true)
                    .create()
                    .map_err(err(&name))?,
            );
        }
        Ok(deliveries)
    }

    /// The streams the recorder reads (and taps may too), and the children's announcements.
    #[allow(clippy::type_complexity)]
    fn recorder_streams(
        node: &Node<Svc>,
        layout: &RunLayout,
        taps: usize,
    ) -> Result<
        (
            PubSub<[VehicleRecord], TickHeader>,
            PubSub<[Event], TickHeader>,
            PubSub<Ready>,
        ),
        IpcError,
    > {
        let nodes = layout.nodes(taps);
        let n_agents = layout.agents.len();
        let stream = layout.stream_buffer();
        let ps = |name: &str| service_name(name).map(|n| node.service_builder(&n));
        // A tap on the recorder streams (a full buffer drops the new sample, for that reader
        // only: the publishers' backpressure is DiscardData) never holds the plant or the channel
        // back either; it sees from the ticks in the headers which ones it missed.
        let records = ps(names::RECORDS)?
            .publish_subscribe::<[VehicleRecord]>()
            .user_header::<TickHeader>()
            .max_publishers(1)
            .max_subscribers(1 + taps)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(stream)
            .enable_safe_overflow(false)
            .create()
            .map_err(err(names::RECORDS))?;
        let channel_events = ps(names::CHANNEL_EVENTS)?
            .publish_subscribe::<[Event]>()
            .user_header::<TickHeader>()
            .max_publishers(1)
            .max_subscribers(1 + taps)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(stream)
            .enable_safe_overflow(false)
            .create()
            .map_err(err(names::CHANNEL_EVENTS))?;
        let ready = ps(names::READY)?
            .publish_subscribe::<Ready>()
            .max_publishers(n_agents + 2)
            .max_subscribers(1)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(n_agents + 2)
            .history_size(0)
            .create()
            .map_err(err(names::READY))?;

        Ok((records, channel_events, ready))
    }

    /// Live faults, `shoal inject`'s requests and the join.
    #[allow(clippy::type_complexity)]
    fn control_services(
        node: &Node<Svc>,
        layout: &RunLayout,
        taps: usize,
    ) -> Result<(PubSub<LiveFaultMsg>, InjectService, JoinService), IpcError> {
        let nodes = layout.nodes(taps);
        let n_agents = layout.agents.len();
        let ps = |name: &str| service_name(name).map(|n| node.service_builder(&n));
        // Live faults are few: every one stays in the history so a process can read them all.
        let live_faults = ps(names::LIVE_FAULTS)?
            .publish_subscribe::<LiveFaultMsg>()
            .max_publishers(1)
            .max_subscribers(4)
            .max_nodes(nodes)
            .history_size(MAX_LIVE_FAULTS)
            .subscriber_max_buffer_size(MAX_LIVE_FAULTS)
            .enable_safe_overflow(false)
            .create()
            .map_err(err(names::LIVE_FAULTS))?;
        let inject = ps(names::INJECT)?
            .request_response::<InjectRequest, InjectReply>()
            .max_servers(1)
            .max_clients(8)
            .max_nodes(nodes + 8)
            .create()
            .map_err(err(names::INJECT))?;
        // Every vehicle's agent joins once (again after a restart), and a refused joiner leaves;
        // a join stays active for the run, so each client needs one active request and each
        // reply one slot.
        let join = ps(names::JOIN)?
            .request_response::<JoinRequest, JoinReply>()
            .max_servers(1)
            .max_clients(n_agents + 8)
            .max_active_requests_per_client(1)
            .max_response_buffer_size(1)
            .max_borrowed_responses_per_pending_response(1)
            .max_loaned_requests(1)
            .max_nodes(nodes + 8)
            .create()
            .map_err(err(names::JOIN))?;

        Ok((live_faults, inject, join))
    }

    /// Every process's wake-up event and park word.
    fn wake_services(
        node: &Node<Svc>,
        layout: &RunLayout,
        taps: usize,
    ) -> Result<(Vec<EventService>, Vec<Blackboard>), IpcError> {
        let nodes = layout.nodes(taps);
        let n_agents = layout.agents.len();
        let mut events = Vec::new();
        let mut blackboards = Vec::new();
        let graph = layout.graph.len();
        // The plant is woken by agents (commands) and the orchestrator (grants); the channel by
        // graph agents (samples) and the orchestrator (its first grant); each agent by the plant
        // (states) and the channel (deliveries).
        // Every park word has one more reader: the supervisor's watch.
        events.push(create_event(
            node,
            &names::wake(names::PLANT),
            n_agents + 1,
            nodes,
        )?);
        blackboards.push(create_blackboard(
            node,
            &names::park(names::PLANT),
            n_agents + 2,
            nodes,
        )?);
        events.push(create_event(
            node,
            &names::wake(names::CHANNEL),
            graph + 1,
            nodes,
        )?);
        blackboards.push(create_blackboard(
            node,
            &names::park(names::CHANNEL),
            graph + 2,
            nodes,
        )?);
        for &id in &layout.agents {
            let who = names::agent(id);
            events.push(create_event(node, &names::wake(&who), 2, nodes)?);
            blackboards.push(create_blackboard(node, &names::park(&who), 3, nodes)?);
        }
        Ok((events, blackboards))
    }
}

/// Open a publish-subscribe service a run created.
pub fn open_pubsub<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSub<T>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .open()
        .map_err(err(name))
}

/// Open a publish-subscribe service with a tick header.
pub fn open_ticked<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSub<[T], TickHeader>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[T]>()
        .user_header::<TickHeader>()
        .open()
        .map_err(err(name))
}

/// A subscriber with the largest buffer the service allows.
pub fn subscriber<
    T: std::fmt::Debug + IceoryxSend + ?Sized + 'static,
    H: std::fmt::Debug + ZeroCopySend + 'static,
>(
    f: &PubSub<T, H>,
    what: &str,
) -> Result<iceoryx2::port::subscriber::Subscriber<Svc, T, H>, IpcError> {
    let b = f.static_config().subscriber_max_buffer_size();
    f.subscriber_builder()
        .buffer_size(b)
        .create()
        .map_err(err(what))
}

/// A publisher of fixed-size messages that never blocks.
pub fn publisher<T: std::fmt::Debug + ZeroCopySend + 'static>(
    f: &PubSub<T>,
    what: &str,
) -> Result<iceoryx2::port::publisher::Publisher<Svc, T, ()>, IpcError> {
    f.publisher_builder()
        .max_loaned_samples(1)
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(err(what))
}

/// A publisher of per-tick slices of at most `max_len` elements (grows if ever exceeded).
pub fn slice_publisher<T: std::fmt::Debug + ZeroCopySend + 'static>(
    f: &PubSub<[T], TickHeader>,
    max_len: usize,
    what: &str,
) -> Result<iceoryx2::port::publisher::Publisher<Svc, [T], TickHeader>, IpcError> {
    f.publisher_builder()
        .initial_max_slice_len(max_len.max(1))
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .max_loaned_samples(1)
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(err(what))
}

/// Publish `items` as the message of tick `tick`.
pub fn send_slice<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    p: &iceoryx2::port::publisher::Publisher<Svc, [T], TickHeader>,
    tick: u64,
    items: &[T],
    what: &str,
) -> Result<usize, IpcError> {
    send_slice_timed(p, tick, 0, items, what)
}

/// [`send_slice`] with the tick's compute time in the header.
pub fn send_slice_timed<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    p: &iceoryx2::port::publisher::Publisher<Svc, [T], TickHeader>,
    tick: u64,
    compute_ns: u64,
    items: &[T],
    what: &str,
) -> Result<usize, IpcError> {
    let mut sample = p.loan_slice_uninit(items.len()).map_err(err(what))?;
    *sample.user_header_mut() = TickHeader {
        tick,
        t_ns: monotonic_ns(),
        compute_ns,
    };
    let sample = sample.write_from_slice(items);
    sample.send().map_err(err(what))
}

/// What a child keeps alive after announcing itself (dropping it may lose the `ready` message).
pub struct Announcement {
    _service: PubSub<Ready>,
    publisher: iceoryx2::port::publisher::Publisher<Svc, Ready, ()>,
    ready: Ready,
}

impl Announcement {
    /// Tell the orchestrator this process ran its last tick, with its count of lost wake-ups
    /// (and, from the channel, its digest).
    pub fn done(&self, rescued: u64, channel_digest: [u8; 32]) -> Result<(), IpcError> {
        self.publisher
            .send_copy(Ready {
                phase: PHASE_DONE,
                rescued,
                channel_digest,
                ..self.ready
            })
            .map(|_| ())
            .map_err(err("done"))
    }
}

/// Tell the orchestrator this process has opened all its ports (keep the result alive: a
/// publisher that sends and drops at once can lose its sample).
pub fn announce(node: &Node<Svc>, role: u32, id: u32) -> Result<Announcement, IpcError> {
    let service = open_pubsub::<Ready>(node, names::READY)?;
    let publisher = service
        .publisher_builder()
        .create()
        .map_err(err("ready publisher"))?;
    let ready = Ready {
        role,
        id,
        pid: std::process::id(),
        phase: PHASE_READY,
        rescued: 0,
        channel_digest: [0; 32],
    };
    publisher.send_copy(ready).map_err(err("ready"))?;
    Ok(Announcement {
        _service: service,
        publisher,
        ready,
    })
}

// ---------------------------------------------------------------------------------------------
// Waiting and waking

/// Why a wait ended without its data.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// The data of `tick` did not come within `secs`; `what` names what was awaited.
    #[error("no {what} for tick {tick} within {secs:.1} s")]
    Deadline {
        /// What was awaited, e.g. "commands" or "command from agent 3".
        what: String,
        /// The tick it was awaited for.
        tick: u64,
        /// How long it was awaited, s.
        secs: f64,
    },
    /// The orchestrator's end of the control pipe closed.
    #[error("the orchestrator is gone")]
    Abandoned,
    /// An iceoryx2 call failed while waiting.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// One process's parking place: its event listener and its park word. It waits through the one
/// [`Waiter`] of [`crate::wait`], whose `block` is the park protocol of the module doc.
pub struct Parker {
    listener: Listener<Svc>,
    _writer: Writer<Svc, u64>,
    /// "Waiting for tick k", or `NOT_PARKED`; read by every waker before it notifies.
    park: EntryHandleMut<Svc, u64, ParkWord>,
    waiter: Waiter,
    /// Whether the waiter obeys its yield gate.
    trial: GateTrial,
    /// Blocks that timed out without a wake-up and then found the data: lost wake-ups that the
    /// safety net rescued (0 when the fence pairing works).
    rescued: u64,
}

/// Subscribers from outside the run that `states`, `records`, `channel-events` and each
/// `deliveries/<id>` admit unless `shoal run --taps` says otherwise (docs/protocol.md, "Taps");
/// each also takes a node slot of every service it opens.
pub const DEFAULT_TAPS: usize = 4;
/// The most `--taps` may ask for.
pub const MAX_TAPS: usize = 64;

/// Block at most this long per wait before re-checking (never needed when no wake-up is lost).
const SAFETY_NET: Duration = Duration::from_millis(100);

/// The two services a parker and its wakers share: `wake/<who>` and `park/<who>`.
fn open_wake_and_park(node: &Node<Svc>, who: &str) -> Result<(EventService, Blackboard), IpcError> {
    let ev = node
        .service_builder(&service_name(&names::wake(who))?)
        .event()
        .open()
        .map_err(err("wake service"))?;
    let bb: Blackboard = node
        .service_builder(&service_name(&names::park(who))?)
        .blackboard_opener::<u64>()
        .open()
        .map_err(err("park blackboard"))?;
    Ok((ev, bb))
}

impl Parker {
    /// The parker of process `who` (its `wake/<who>` listener and `park/<who>` word).
    pub fn open(node: &Node<Svc>, who: &str, strategy: WaitStrategy) -> Result<Self, IpcError> {
        let (ev, bb) = open_wake_and_park(node, who)?;
        let listener = ev.listener_builder().create().map_err(err("listener"))?;
        // One writer per park word: a restarted agent gets it only because its predecessor
        // released it before it was killed (roles/agent.rs).
        let writer = bb.writer_builder().create().map_err(err("park writer"))?;
        let park = writer.entry::<ParkWord>(&0).map_err(err("park entry"))?;
        Ok(Self {
            listener,
            _writer: writer,
            park,
            waiter: Waiter::new(strategy).with_max_block(SAFETY_NET),
            trial: GateTrial::default(),
            rescued: 0,
        })
    }

    /// After its last tick: say "waiting for tick `end`", a tick that never comes (so the
    /// supervisor sees a parked process, not a hung one), and stay until the orchestrator ends
    /// the run. A process that exited at once would take its publishers' unread samples with
    /// it: iceoryx2 drops them when the publisher goes (the channel of a 150-follower swarm
    /// lost the last tick's samples of the agents that had already exited).
    pub fn linger(&mut self, end: u64, abandoned: &dyn Fn() -> bool) {
        self.park.update_with_copy(ParkWord { tick: end });
        while !abandoned() {
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// After a block that timed out and then found the data: was the wake-up lost, or only late?
    /// A sender that published just as the block ended (or was preempted between its publish
    /// and its notify) still notifies, because the park word stays set until this look is
    /// over; its event arrives within one more net. Counting those as lost made a loaded CI machine
    /// report a lost wake-up where the protocol had none.
    fn wake_up_was_lost(&self) -> Result<bool, WaitError> {
        match self.listener.timed_wait(|_| {}, SAFETY_NET) {
            Ok(events) => Ok(events == 0),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(err("waiting on the listener")(e).into()),
        }
    }

    /// Lost wake-ups the safety net rescued so far.
    pub fn rescued(&self) -> u64 {
        self.rescued
    }

    /// Wait until `ready()` says the data of `tick` is complete. `ready` drains the subscribers
    /// without blocking. Fails after `deadline` without the data, or at once when `abandoned()`.
    pub fn wait(
        &mut self,
        tick: u64,
        what: &str,
        deadline: Duration,
        abandoned: &dyn Fn() -> bool,
        ready: impl FnMut() -> Result<bool, IpcError>,
    ) -> Result<(), WaitError> {
        let ready = RefCell::new(ready);
        let check =
            || -> Result<Option<()>, WaitError> { Ok((ready.borrow_mut())()?.then_some(())) };
        let timed_out = Cell::new(false);
        let (park, listener) = (&self.park, &self.listener);
        let now = Instant::now();
        self.waiter.set_gated(self.trial.obey(tick, now));
        // Duration::MAX (a restarted agent waiting for its first tick) is "no deadline".
        let until = now
            .checked_add(deadline)
            .unwrap_or_else(|| now + Duration::from_secs(u64::from(u32::MAX)));
        let result = self.waiter.wait(until, check, |slice| {
            park.update_with_copy(ParkWord { tick });
            // StoreLoad: our park word must be visible before we look at the data once more;
            // the sender fences between its publish and its read of this word.
            fence(Ordering::SeqCst);
            if (ready.borrow_mut())()? {
                return Ok(Some(()));
            }
            if abandoned() {
                return Err(WaitError::Abandoned);
            }
            let slept = Instant::now();
            match listener.timed_wait(|_| {}, slice) {
                Ok(woken) => timed_out.set(woken == 0 && slept.elapsed() >= SAFETY_NET),
                // A signal ended the block (SIGCONT after a SIGSTOP, Ctrl-Z then fg): neither a
                // wake-up nor a lost one; the loop looks at the data again.
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
                    timed_out.set(false);
                }
                Err(e) => return Err(err("waiting on the listener")(e).into()),
            }
            Ok(None)
        });
        // Still parked: a sender that published as the block ended sees that, and notifies.
        let lost = match result {
            Ok(()) if timed_out.get() => self.wake_up_was_lost(),
            _ => Ok(false),
        };
        self.park.update_with_copy(ParkWord { tick: NOT_PARKED });
        match result {
            Ok(()) => {
                if lost? {
                    self.rescued += 1;
                }
                Ok(())
            }
            Err(crate::wait::WaiterError::Timeout(_)) => Err(WaitError::Deadline {
                what: what.into(),
                tick,
                secs: deadline.as_secs_f64(),
            }),
            Err(crate::wait::WaiterError::Source(e)) => Err(e),
        }
    }
}

/// The supervisor's view of one process's park word: what it waits for, if it is parked.
pub struct ParkWatch {
    _reader: Reader<Svc, u64>,
    park: EntryHandle<Svc, u64, ParkWord>,
}

impl ParkWatch {
    /// Watch the park word of process `who`.
    pub fn open(node: &Node<Svc>, who: &str) -> Result<Self, IpcError> {
        let (_, bb) = open_wake_and_park(node, who)?;
        Self::on(&bb)
    }

    /// A reader of the park word held by `bb`.
    fn on(bb: &Blackboard) -> Result<Self, IpcError> {
        let reader = bb.reader_builder().create().map_err(err("park reader"))?;
        let park = reader.entry::<ParkWord>(&0).map_err(err("park entry"))?;
        Ok(Self {
            _reader: reader,
            park,
        })
    }

    /// The tick it is parked waiting for, or None when it is not parked.
    pub fn parked(&self) -> Option<u64> {
        let word = *self.park.get();
        (word.tick != NOT_PARKED).then_some(word.tick)
    }
}

/// A sender's handle on one receiver: its notifier and its park word.
pub struct Waker {
    notifier: Notifier<Svc>,
    park: ParkWatch,
}

impl Waker {
    /// The waker of process `who` (its `wake/<who>` notifier and `park/<who>` word).
    pub fn open(node: &Node<Svc>, who: &str) -> Result<Self, IpcError> {
        let (ev, bb) = open_wake_and_park(node, who)?;
        let notifier = ev.notifier_builder().create().map_err(err("notifier"))?;
        Ok(Self {
            notifier,
            park: ParkWatch::on(&bb)?,
        })
    }

    /// After publishing data of `tick`: wake the receiver if it is parked waiting for a tick at
    /// or before it.
    pub fn wake(&mut self, tick: u64) -> Result<(), IpcError> {
        fence(Ordering::SeqCst);
        if self.park.parked().is_some_and(|t| t <= tick) {
            self.notifier.notify().map_err(err("notify"))?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Live faults

fn bincode_config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Encode a live fault for the `live-faults` service.
pub fn encode_live_fault(seq: u64, fault: &ScheduledFault) -> Result<LiveFaultMsg, IpcError> {
    let body = bincode::serde::encode_to_vec(fault, bincode_config())
        .map_err(err("encoding a live fault"))?;
    if body.len() > LIVE_FAULT_BYTES {
        return Err(IpcError::new(
            "encoding a live fault",
            format!("{} bytes", body.len()),
        ));
    }
    let mut msg = LiveFaultMsg {
        seq,
        len: body.len() as u32,
        _pad: 0,
        bytes: [0; LIVE_FAULT_BYTES],
    };
    msg.bytes[..body.len()].copy_from_slice(&body);
    Ok(msg)
}

/// The faults injected into this run, as the plant and the channel receive them. Every grant
/// says how many have been published; a process reads them all before running a tick.
pub struct LiveFaultInbox {
    _service: PubSub<LiveFaultMsg>,
    subscriber: iceoryx2::port::subscriber::Subscriber<Svc, LiveFaultMsg, ()>,
    received: u64,
}

impl LiveFaultInbox {
    /// Subscribe to the run's `live-faults` (its history holds every fault published so far).
    pub fn open(node: &Node<Svc>) -> Result<Self, IpcError> {
        let service = open_pubsub::<LiveFaultMsg>(node, names::LIVE_FAULTS)?;
        let subscriber = subscriber(&service, "live-fault subscriber")?;
        Ok(Self {
            _service: service,
            subscriber,
            received: 0,
        })
    }

    /// Faults received so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Every live fault that arrived since the last call, in order.
    pub fn drain(&mut self) -> Result<Vec<ScheduledFault>, IpcError> {
        let mut out = Vec::new();
        while let Some(msg) = self.subscriber.receive().map_err(err("live faults"))? {
            if msg.seq <= self.received {
                continue;
            }
            let body = &msg.bytes[..(msg.len as usize).min(LIVE_FAULT_BYTES)];
            let (fault, _) = bincode::serde::decode_from_slice(body, bincode_config())
                .map_err(err("decoding a live fault"))?;
            self.received = msg.seq;
            out.push(fault);
        }
        Ok(out)
    }

    /// Drain until `announced` faults have arrived (they were published before the grant that
    /// announced them, so this is immediate unless the scheduler is very late).
    pub fn catch_up(
        &mut self,
        announced: u64,
        deadline: Duration,
    ) -> Result<Vec<ScheduledFault>, WaitError> {
        let t0 = Instant::now();
        let mut out = self.drain()?;
        while self.received < announced {
            if t0.elapsed() > deadline {
                return Err(WaitError::Deadline {
                    what: format!("live fault {}", self.received + 1),
                    tick: 0,
                    secs: deadline.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_micros(200));
            out.extend(self.drain()?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One parker ("p") and its waker on a run of their own; its files go when it drops.
    struct Pair {
        run_id: String,
        parker: Parker,
        waker: Waker,
        _services: (EventService, Blackboard),
        _node: Node<Svc>,
    }

    impl Pair {
        fn new(tag: &str) -> Self {
            let run_id = format!("ut{tag}{}", std::process::id());
            let cfg = run_config(&iox_prefix(&run_id), &iox_root(&run_id)).expect("config");
            let node = run_node(&cfg, "unit").expect("node");
            let services = (
                create_event(&node, &names::wake("p"), 1, 1).expect("event"),
                create_blackboard(&node, &names::park("p"), 2, 1).expect("blackboard"),
            );
            let parker = Parker::open(&node, "p", WaitStrategy::LOCKSTEP).expect("parker");
            let waker = Waker::open(&node, "p").expect("waker");
            Self {
                run_id,
                parker,
                waker,
                _services: services,
                _node: node,
            }
        }

        /// Wait for tick 3, whose data turns up 250 ms in (after two blocks ran out); the
        /// sender notifies then when `notify`, and never when not.
        fn wait_for_data_after_two_nets(&mut self, notify: bool) -> Duration {
            let start = Instant::now();
            let waker = &mut self.waker;
            self.parker
                .wait(3, "data", Duration::from_secs(5), &|| false, || {
                    let here = start.elapsed() >= Duration::from_millis(250);
                    if here && notify {
                        waker.wake(3)?;
                    }
                    Ok(here)
                })
                .expect("the data comes");
            start.elapsed()
        }
    }

    impl Drop for Pair {
        fn drop(&mut self) {
            remove_iox_files(&self.run_id);
        }
    }

    #[test]
    fn a_wake_up_that_never_comes_is_counted_as_lost() {
        let mut pair = Pair::new("lost");
        let took = pair.wait_for_data_after_two_nets(false);
        assert_eq!(pair.parker.rescued(), 1);
        // The look for a late wake-up waited one whole net for it.
        assert!(took >= Duration::from_millis(250) + SAFETY_NET, "{took:?}");
    }

    #[test]
    fn a_wake_up_that_comes_after_a_block_ran_out_is_late_not_lost() {
        let mut pair = Pair::new("late");
        pair.wait_for_data_after_two_nets(true);
        assert_eq!(pair.parker.rescued(), 0);
        // Its event was consumed: the next wait is not ended by it, and is no lost one either.
        pair.wait_for_data_after_two_nets(true);
        assert_eq!(pair.parker.rescued(), 0);
    }

    #[test]
    fn every_payload_has_its_stable_cross_language_type_name() {
        use iceoryx2::prelude::ZeroCopySend;
        use shoal_protocol::{AgentTelemetry, LeaderEstimate, StateSample, VehicleState};
        // SAFETY: type_name only returns the name the derive was given.
        let names = unsafe {
            [
                Grant::type_name(),
                TickHeader::type_name(),
                SampleMsg::type_name(),
                Ready::type_name(),
                LiveFaultMsg::type_name(),
                InjectRequest::type_name(),
                InjectReply::type_name(),
                ParkWord::type_name(),
                VehicleState::type_name(),
                Command::type_name(),
                Delivery::type_name(),
                VehicleRecord::type_name(),
                StateSample::type_name(),
                LeaderEstimate::type_name(),
                AgentTelemetry::type_name(),
                Event::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "shoal::Grant",
                "shoal::TickHeader",
                "shoal::SampleMsg",
                "shoal::Ready",
                "shoal::LiveFaultMsg",
                "shoal::InjectRequest",
                "shoal::InjectReply",
                "shoal::ParkWord",
                "shoal::VehicleState",
                "shoal::Command",
                "shoal::Delivery",
                "shoal::VehicleRecord",
                "shoal::StateSample",
                "shoal::LeaderEstimate",
                "shoal::AgentTelemetry",
                "shoal::Event",
            ]
        );
    }

    #[test]
    fn a_receiver_that_is_not_parked_gets_no_event() {
        let mut pair = Pair::new("park");
        assert_eq!(pair.waker.park.parked(), None);
        // Not parked: no event is written, so the listener has nothing pending.
        pair.waker.wake(3).expect("wake");
        assert_eq!(pair.parker.listener.try_wait(|_| {}).expect("try_wait"), 0);
    }
}
