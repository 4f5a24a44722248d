//! `shoal bridge --run RUN_ID --listen ENDPOINT`: the process `shoal run --listen` starts beside
//! a run. It is a tap of the run (its states, records and channel events go out on zenoh as the
//! bytes of their iceoryx2 messages: `TickHeader`, then the slice) and a join desk for remote
//! agents: it answers a join query by joining the run for that vehicle over iceoryx2, exactly as
//! `shoal agent --join` does, and then runs the agent shell with every tick's step computed on
//! the far end. The run watches it as that vehicle's external agent; when a remote agent's
//! session goes, the bridge names it and exits 3, and the run fails naming the vehicle.

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;
use shoal_protocol::{Event, VehicleRecord, VehicleState};
use shoal_transport::join::{JoinReply, JoinRequest};
use shoal_transport::lockstep::TickHeader;
use shoal_transport::names;
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::{
    BRIDGE_ALIVE, JOIN_KEY, POLL, Side, ZenohError, access_control, agent_alive_key, command_key,
    key, open_session, tick_key, wire, zerr,
};
use crate::registry;
use crate::roles::agent::{self, AgentNodeError};
use shoal_transport::ipc::{self, IpcError, Svc};
use shoal_transport::wait::WaitStrategy;

/// How long a run that was just started has to register.
const REGISTER_PATIENCE: Duration = Duration::from_secs(10);
/// How long a seated remote agent has to declare its liveliness after its join reply.
const REMOTE_PATIENCE: Duration = Duration::from_secs(10);

/// Run the bridge of `run_id` on `listen`, admitting the users of the zenoh dictionary file
/// `users`, until its stdin closes (the run is over). Returns the exit code: 0 done, 3 failed
/// (one `error:` line on stderr).
pub fn main(run_id: &str, listen: &str, users: &std::path::Path) -> u8 {
    match serve(run_id, listen, users) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: zenoh bridge of run {run_id}: {e}");
            3
        }
    }
}

#[derive(Debug, thiserror::Error)]
enum BridgeError {
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{0}")]
    Other(String),
}

fn serve(run_id: &str, listen: &str, users: &std::path::Path) -> Result<(), BridgeError> {
    let until = Instant::now() + REGISTER_PATIENCE;
    let entry = loop {
        match registry::find_live(run_id) {
            Some(e) => break e,
            None if Instant::now() < until => std::thread::sleep(Duration::from_millis(20)),
            None => {
                return Err(BridgeError::Other(format!(
                    "no running simulation has the id {run_id:?}"
                )));
            }
        }
    };
    let admitted: Vec<String> = std::fs::read_to_string(users)
        .map_err(|e| BridgeError::Other(format!("{}: {e}", users.display())))?
        .lines()
        .filter_map(|l| Some(l.split_once(':')?.0.trim().to_string()))
        .collect();
    log_refusals();
    let gone = Arc::new(AtomicBool::new(false));
    watch_stdin(gone.clone());
    let session = open_session(&Side::Listen {
        endpoint: listen,
        users,
        acl: access_control(run_id, &admitted),
    })?;
    let _alive = session
        .liveliness()
        .declare_token(key(run_id, BRIDGE_ALIVE))
        .wait()
        .map_err(zerr("declaring the bridge's liveliness"))?;
    let joins = session
        .declare_queryable(key(run_id, &format!("{JOIN_KEY}/*")))
        .wait()
        .map_err(zerr("declaring the join queryable"))?;

    let cfg = ipc::run_config(&registry::iox_prefix(run_id), &registry::iox_root(run_id))?;
    let node = ipc::run_node(&cfg, &format!("bridge-{}", std::process::id()))?;
    let states = Forward::<VehicleState>::open(&node, &session, run_id, names::STATES)?;
    let records = Forward::<VehicleRecord>::open(&node, &session, run_id, names::RECORDS)?;
    let events = Forward::<Event>::open(&node, &session, run_id, names::CHANNEL_EVENTS)?;
    println!("{} on {listen}", crate::children::BRIDGE_LISTENING);
    let _ = std::io::stdout().flush();

    let mut seated = 0u32;
    while !gone.load(Ordering::Relaxed) {
        while let Ok(Some(query)) = joins.try_recv() {
            seated += 1;
            let (session, run_id, entry) = (session.clone(), run_id.to_string(), entry.clone());
            std::thread::spawn(move || seat(&session, &run_id, &entry, query, seated));
        }
        let (a, b, c) = (states.drain()?, records.drain()?, events.drain()?);
        if a.sent + b.sent + c.sent == 0 {
            // With nobody outside subscribed there is nothing to be quick for.
            let wanted = a.wanted || b.wanted || c.wanted;
            std::thread::sleep(Duration::from_millis(if wanted { 1 } else { 10 }));
        }
    }
    Ok(())
}

/// zenoh turns away a peer with no or a wrong password while it establishes the link, below the
/// session API, and says why only in its own log: that part of its log goes to our stderr
/// (`logs/bridge.log`), one line a refusal.
fn log_refusals() {
    let filter = tracing_subscriber::EnvFilter::new(
        "off,zenoh_transport::unicast::establishment::accept=debug",
    );
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .with_target(false)
        .try_init();
}

/// The orchestrator holds our stdin open for the run; EOF means the run is over (or the
/// orchestrator died).
fn watch_stdin(gone: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let mut stdin = std::io::stdin();
        while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
        gone.store(true, Ordering::Relaxed);
    });
}

/// One tapped service and its zenoh publisher. The publisher drops what the network cannot
/// take: a slow remote reader loses messages, the run never waits for it.
struct Forward<T: std::fmt::Debug + ZeroCopySend + 'static> {
    _service: ipc::PubSub<[T], TickHeader>,
    sub: iceoryx2::port::subscriber::Subscriber<Svc, [T], TickHeader>,
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl<T: std::fmt::Debug + ZeroCopySend + IntoBytes + Immutable + 'static> Forward<T> {
    fn open(
        node: &iceoryx2::prelude::Node<Svc>,
        session: &zenoh::Session,
        run_id: &str,
        service: &str,
    ) -> Result<Self, BridgeError> {
        let svc = ipc::open_ticked::<T>(node, service)?;
        let sub = ipc::subscriber(&svc, "bridge tap")?;
        let publisher = session
            .declare_publisher(key(run_id, service))
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(zerr(format!("declaring the publisher of {service}")))?;
        Ok(Self {
            _service: svc,
            sub,
            publisher,
        })
    }

    /// Forward everything waiting, or drop it while no subscriber outside matches (a put that
    /// nobody receives still costs its copy and its send).
    fn drain(&self) -> Result<Drained, BridgeError> {
        let wanted = self
            .publisher
            .matching_status()
            .wait()
            .map_or(true, |m| m.matching());
        let mut sent = 0;
        while let Some(msg) = self
            .sub
            .receive()
            .map_err(|e| IpcError::new("bridge tap", e))?
        {
            if !wanted {
                continue;
            }
            let mut bytes =
                Vec::with_capacity(size_of::<TickHeader>() + size_of_val(msg.payload()));
            bytes.extend_from_slice(msg.user_header().as_bytes());
            bytes.extend_from_slice(msg.payload().as_bytes());
            self.publisher
                .put(bytes)
                .wait()
                .map_err(zerr("publishing a tapped message"))?;
            sent += 1;
        }
        Ok(Drained { sent, wanted })
    }
}

/// What one [`Forward::drain`] did.
struct Drained {
    /// Messages put on the network.
    sent: usize,
    /// Whether a subscriber outside matched.
    wanted: bool,
}

/// Answer one join query on `join/<node id>`: join the run for that vehicle (the only one the
/// querier's credential reaches that key for), reply with what the run replied, and carry the
/// agent's ticks until the run ends. A failure once seated ends the bridge (exit 3), so that
/// the run sees its external agent go and names the vehicle.
fn seat(
    session: &zenoh::Session,
    run_id: &str,
    entry: &registry::RunEntry,
    query: zenoh::query::Query,
    n: u32,
) {
    let bytes = query
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    let refuse = |message: &str| {
        eprintln!("zenoh bridge: refused a remote join: {message}");
        reply(&query, &JoinReply::refused(0, message));
    };
    let Ok(request) = JoinRequest::read_from_bytes(&bytes) else {
        refuse(&format!(
            "a join request of {} bytes, not {}",
            bytes.len(),
            size_of::<JoinRequest>()
        ));
        return;
    };
    let admitted = query
        .key_expr()
        .as_str()
        .rsplit('/')
        .next()
        .and_then(|id| id.parse::<u32>().ok())
        .and_then(|id| entry.vehicles.iter().find(|v| v.id == id));
    let Some(admitted) = admitted else {
        refuse(&format!("{} is no vehicle's join", query.key_expr()));
        return;
    };
    let asked = request.name();
    if (request.vehicle_id != 0 && request.vehicle_id != admitted.id)
        || (!asked.is_empty() && asked != admitted.name)
    {
        refuse(&format!(
            "this secret admits {}, not {}",
            admitted.name,
            if asked.is_empty() {
                format!("node {}", request.vehicle_id)
            } else {
                asked
            }
        ));
        return;
    }
    let vehicle = admitted.name.clone();
    let node = ipc::run_config(&registry::iox_prefix(run_id), &registry::iox_root(run_id))
        .and_then(|cfg| ipc::run_node(&cfg, &format!("bridge-{}-{n}", std::process::id())));
    let node = match node {
        Ok(node) => node,
        Err(e) => return refuse(&e.to_string()),
    };
    let joined = match crate::join::join(
        &node,
        request.protocol_version,
        admitted.id,
        "",
        crate::roles::JOIN_PATIENCE,
    ) {
        Ok(j) => j,
        Err(crate::join::JoinError::Refused(why)) => return refuse(&why),
        Err(e) => return refuse(&e.to_string()),
    };
    reply(&query, &joined.reply);
    // Dropping the query finalises it: the joiner's get ends.
    drop(query);
    match carry(session, run_id, &node, &joined) {
        Ok(()) => {}
        Err(_) if joined.ended() => {}
        Err(e) => {
            eprintln!("error: {vehicle}: {e}");
            std::process::exit(3);
        }
    }
}

fn reply(query: &zenoh::query::Query, reply: &JoinReply) {
    // A joiner that gave up before the answer is nobody's loss.
    let _ = query
        .reply(query.key_expr().clone(), reply.as_bytes().to_vec())
        .wait();
}

/// The agent shell of a seated remote agent: every step goes out as its tick inputs and comes
/// back as its command and sample message.
fn carry(
    session: &zenoh::Session,
    run_id: &str,
    node: &iceoryx2::prelude::Node<Svc>,
    joined: &crate::join::Joined,
) -> Result<(), AgentNodeError> {
    let id = joined.spec.id();
    let remote = |e: ZenohError| AgentNodeError::Remote(e.to_string());
    let ticks = session
        .declare_publisher(tick_key(run_id, id))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| remote(zerr("declaring the tick publisher")(e)))?;
    let commands = session
        .declare_subscriber(command_key(run_id, id))
        .wait()
        .map_err(|e| remote(zerr("declaring the command subscriber")(e)))?;
    let alive = session
        .liveliness()
        .declare_subscriber(agent_alive_key(run_id, id))
        .history(true)
        .wait()
        .map_err(|e| remote(zerr("watching the remote agent's liveliness")(e)))?;
    // The remote declares its liveliness after its subscriber: once it shows, ticks reach it.
    let until = Instant::now() + REMOTE_PATIENCE;
    loop {
        match alive.recv_timeout(POLL) {
            Ok(Some(s)) if s.kind() == SampleKind::Put => break,
            Ok(_) if Instant::now() < until && !joined.ended() => {}
            _ => {
                return Err(AgentNodeError::Remote(format!(
                    "it did not come up within {:.0} s of its join",
                    REMOTE_PATIENCE.as_secs_f64()
                )));
            }
        }
    }
    let args = crate::roles::agent_args(joined, WaitStrategy::LOCKSTEP, None);
    let mut step = |k: u64, own: Option<&VehicleState>, inbox: &[shoal_protocol::Delivery]| {
        ticks
            .put(wire::encode_in(k, own, inbox))
            .wait()
            .map_err(|e| remote(zerr("sending a tick")(e)))?;
        loop {
            match commands.recv_timeout(POLL) {
                Ok(Some(sample)) => {
                    let (tick, out) = wire::decode_out(&sample.payload().to_bytes())
                        .map_err(AgentNodeError::Remote)?;
                    if tick == k {
                        return Ok(out);
                    }
                }
                Ok(None) => {}
                Err(e) => return Err(remote(zerr("receiving a command")(e))),
            }
            while let Ok(Some(s)) = alive.try_recv() {
                if s.kind() == SampleKind::Delete {
                    return Err(AgentNodeError::Remote(format!(
                        "its zenoh session closed at tick {k}"
                    )));
                }
            }
            if joined.ended() {
                return Err(AgentNodeError::Remote("the run ended".into()));
            }
        }
    };
    agent::run_with(node, args, &mut step, &|| joined.ended())?;
    Ok(())
}
