//! The agent process: one vehicle's (or the leader's) agent as a thin shell around its agent
//! phase ([`AgentPhase`]). Per tick k it waits for its deliveries and the plant's states of tick
//! k, steps the agent, and publishes τ_k to the plant and its sample message to the channel. The
//! process runs its agent's window of ticks, `start_tick..stop_tick` (the schedule's
//! [`alive_until`](shoal_engine::phases::alive_until)): a crash ends the process, a restart is a
//! new process with a fresh agent.

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::Node;
use shoal_agents::{AgentError, AgentOutput, AgentSpec};
use shoal_engine::phases::AgentPhase;
use shoal_protocol::{Command, Delivery, LeaderEstimate, StateSample, VehicleState};
use shoal_transport::lockstep::SampleMsg;
use shoal_transport::names;

use shoal_transport::ipc::{self, IpcError, Parker, PubSub, Svc, WaitError, Waker};
use shoal_transport::wait::WaitStrategy;

/// Everything the agent process is started with.
#[derive(Debug, Clone)]
pub(crate) struct AgentNodeArgs {
    /// The agent to build (the node id comes from it).
    pub(crate) spec: AgentSpec,
    /// The tick its scripted `agent_crash` stops it at, or K
    /// ([`alive_until`](shoal_engine::phases::alive_until) of the schedule).
    pub(crate) stop_tick: u64,
    /// This agent's vehicle's index in the plant's state list (None for the leader).
    pub(crate) vehicle_slot: Option<usize>,
    /// Whether it sends sample messages (a graph node: the leader or a closed-loop follower).
    pub(crate) sends_samples: bool,
    /// Whether it receives deliveries (a closed-loop follower).
    pub(crate) receives: bool,
    /// The tick it joins at: 0, or an `agent_restart` tick.
    pub(crate) start_tick: u64,
    /// K: ticks start_tick..K−1 are stepped.
    pub(crate) ticks: u64,
    /// Deadline of every wait once the run is going.
    pub(crate) deadline: Duration,
    /// Deadline of the first wait at tick 0, which covers the start-up of every other process
    /// (a restarted agent's first wait has none: its liveness is the control pipe).
    pub(crate) startup_deadline: Duration,
    /// How its waits spin, yield and park.
    pub(crate) wait: WaitStrategy,
    /// Test hook (`SHOAL_TEST_MUTE_AGENT`): at this tick the agent stops publishing and sleeps,
    /// alive but silent, so the supervisor's liveness judgement can be tested.
    pub(crate) mute_at: Option<u64>,
}

/// Why the agent process failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum AgentNodeError {
    #[error(transparent)]
    Agent(#[from] AgentError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// A step computed elsewhere (a remote agent over zenoh) did not come.
    #[cfg(feature = "zenoh")]
    #[error("{0}")]
    Remote(String),
}

/// One tick of the vehicle's controller: (k, its own state, the deliveries of tick k) → its
/// output. The built-in agent, or a proxy for one that runs on another host.
pub(crate) type Step<'a> =
    dyn FnMut(u64, Option<&VehicleState>, &[Delivery]) -> Result<AgentOutput, AgentNodeError> + 'a;

/// How the agent's run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AgentEnd {
    /// It ran to the last tick.
    Finished,
    /// Its scripted `agent_crash` tick came: it stops and waits to be killed.
    Crashed { tick: u64 },
    /// The mute test hook's tick came: it stops publishing and sleeps until it is killed.
    Muted,
}

/// Run the agent from its start tick until the last tick or its `agent_crash` tick.
/// `abandoned()` says the orchestrator is gone.
pub(crate) fn run(
    node: &Node<Svc>,
    args: AgentNodeArgs,
    abandoned: &dyn Fn() -> bool,
) -> Result<AgentEnd, AgentNodeError> {
    let mut agent = AgentPhase::new(args.spec.clone(), args.vehicle_slot);
    run_with(
        node,
        args,
        &mut |k, own, inbox| Ok(agent.step(k, own, inbox)?),
        abandoned,
    )
}

/// The agent shell around any `step`: the same waits, ports and end of run whoever computes
/// the tick.
pub(crate) fn run_with(
    node: &Node<Svc>,
    args: AgentNodeArgs,
    step: &mut Step<'_>,
    abandoned: &dyn Fn() -> bool,
) -> Result<AgentEnd, AgentNodeError> {
    let id = args.spec.id();
    let who = names::agent(id);

    let states = ipc::open_ticked::<VehicleState>(node, names::STATES)?;
    let states_sub = ipc::subscriber(&states, "states subscriber")?;
    let deliveries_svc = if args.receives {
        Some(ipc::open_ticked::<Delivery>(node, &names::deliveries(id))?)
    } else {
        None
    };
    let deliveries_sub = match &deliveries_svc {
        Some(s) => Some(ipc::subscriber(s, "deliveries subscriber")?),
        None => None,
    };
    let mut waiter = Parker::open(node, &who, args.wait)?;
    let mut outbox = Outbox::open(node, &args)?;
    let hello = ipc::announce(node, shoal_transport::lockstep::READY_AGENT, id)?;

    let mut inbox: Vec<Delivery> = Vec::with_capacity(64);
    let mut own: Option<VehicleState> = None;
    // The newest tick of the plant's states seen so far (the leader's clock).
    let mut clock_through: Option<u64> = None;
    for k in args.start_tick..args.ticks {
        if k >= args.stop_tick {
            // Release the park word before saying done: the orchestrator SIGKILLs us once we
            // have, and a writer killed holding it would lock out the restarted agent.
            let rescued = waiter.rescued();
            drop(waiter);
            hello.done(rescued, [0; 32])?;
            return Ok(AgentEnd::Crashed { tick: k });
        }
        if args.mute_at == Some(k) {
            return Ok(AgentEnd::Muted);
        }
        // A restarted agent may wait long for its first tick; its liveness is the control pipe.
        let deadline = match (k == args.start_tick, k > 0) {
            (true, true) => Duration::MAX,
            (true, false) => args.startup_deadline,
            (false, _) => args.deadline,
        };
        if let Some(sub) = &deliveries_sub {
            inbox.clear();
            waiter.wait(
                k,
                "deliveries from the channel",
                deadline,
                abandoned,
                || {
                    while let Some(msg) =
                        sub.receive().map_err(|e| IpcError::new("deliveries", e))?
                    {
                        if msg.user_header().tick == k {
                            inbox.extend_from_slice(msg.payload());
                            return Ok(true);
                        }
                    }
                    Ok(false)
                },
            )?;
        }
        // The plant waits for every vehicle's command, so a vehicle's agent is never more than a
        // tick behind it and finds the states of tick k. The leader has no vehicle: in a run
        // where nobody waits for its samples (open loop) the plant may run ahead of it by more
        // than the states buffer holds, so for the leader the states are only a clock, and any
        // tick at or past k says that tick k has come.
        waiter.wait(k, "states from the plant", deadline, abandoned, || {
            while let Some(msg) = states_sub
                .receive()
                .map_err(|e| IpcError::new("states", e))?
            {
                let tick = msg.user_header().tick;
                clock_through = clock_through.max(Some(tick));
                if tick == k {
                    if let Some(slot) = args.vehicle_slot
                        && let Some(s) = msg.payload().get(slot)
                    {
                        own = Some(*s);
                    }
                    return Ok(true);
                }
            }
            Ok(args.vehicle_slot.is_none() && clock_through.is_some_and(|t| t >= k))
        })?;

        let t0 = Instant::now();
        let out = step(k, own.as_ref(), &inbox)?;
        let compute_ns = t0.elapsed().as_nanos().min(u32::MAX as u128) as u32;
        outbox.publish(k, id, compute_ns, &out)?;
    }
    hello.done(waiter.rescued(), [0; 32])?;
    waiter.linger(args.ticks, abandoned);
    Ok(AgentEnd::Finished)
}

/// Where the agent's outputs go, each with its receiver's waker: τ_k to the plant (a vehicle's
/// agent), its sample message to the channel (a graph node).
struct Outbox {
    _commands: PubSub<Command>,
    plant: Option<(Publisher<Svc, Command, ()>, Waker)>,
    _samples: PubSub<SampleMsg>,
    channel: Option<(Publisher<Svc, SampleMsg, ()>, Waker)>,
}

impl Outbox {
    fn open(node: &Node<Svc>, args: &AgentNodeArgs) -> Result<Self, IpcError> {
        let commands = ipc::open_pubsub::<Command>(node, names::COMMANDS)?;
        let plant = match args.vehicle_slot {
            Some(_) => Some((
                ipc::publisher(&commands, "commands publisher")?,
                Waker::open(node, names::PLANT)?,
            )),
            None => None,
        };
        let samples = ipc::open_pubsub::<SampleMsg>(node, names::SAMPLES)?;
        let channel = match args.sends_samples {
            true => Some((
                ipc::publisher(&samples, "samples publisher")?,
                Waker::open(node, names::CHANNEL)?,
            )),
            false => None,
        };
        Ok(Self {
            _commands: commands,
            plant,
            _samples: samples,
            channel,
        })
    }

    /// Publish agent `id`'s output of tick k and wake its receivers.
    fn publish(
        &mut self,
        k: u64,
        id: u32,
        compute_ns: u32,
        out: &AgentOutput,
    ) -> Result<(), IpcError> {
        if let Some((p, w)) = self.plant.as_mut() {
            p.send_copy(Command {
                tick: k,
                id,
                compute_ns,
                tau: out.tau,
                telemetry: out.telemetry,
            })
            .map_err(|e| IpcError::new("command", e))?;
            w.wake(k)?;
        }
        if let Some((p, w)) = self.channel.as_mut() {
            let msg = SampleMsg {
                tick: k,
                sender: id,
                triggered: out.sample.is_some() as u32,
                sample: out.sample.unwrap_or(EMPTY_SAMPLE),
            };
            p.send_copy(msg).map_err(|e| IpcError::new("sample", e))?;
            w.wake(k)?;
        }
        Ok(())
    }
}

/// The sample slot of a sample message whose `triggered` is 0 (the channel ignores it).
pub(crate) const EMPTY_SAMPLE: StateSample = StateSample {
    sender: 0,
    hold: 0,
    seq: 0,
    t_sent: 0.0,
    eta: [0.0; 6],
    eta_dot: [0.0; 6],
    leader: LeaderEstimate::NONE,
};
