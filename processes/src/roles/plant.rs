//! The plant process: a thin shell that moves the plant phase's inputs and outputs over
//! iceoryx2 ([`PlantPhase`] codes the tick). Per tick k it waits for the orchestrator's grant,
//! publishes every vehicle's state at t_k, collects τ_k from every live agent, steps the phase
//! and publishes the tick's record.

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::Node;
use shoal_engine::phases::{Admission, Phase, PlantPhase, Probe};
use shoal_plant::{PlantConfig, PlantError};
use shoal_protocol::{Command, VehicleRecord, VehicleState};
use shoal_transport::lockstep::{Grant, TickHeader};
use shoal_transport::names;

use shoal_transport::ipc::{
    self, Announcement, IpcError, LiveFaultInbox, Parker, PubSub, RunLayout, Svc,
};
use shoal_transport::ipc::{WaitError, Waker};
use shoal_transport::wait::WaitStrategy;

/// Everything the plant process is started with.
#[derive(Debug, Clone)]
pub(crate) struct PlantNodeArgs {
    /// The plant core's configuration (vehicles, initial states, scripted faults).
    pub(crate) cfg: PlantConfig,
    /// Who is in the run: the agents it wakes and expects commands from.
    pub(crate) layout: RunLayout,
    /// K: ticks 0..K−1 are stepped; the state at t_K is published last.
    pub(crate) ticks: u64,
    /// Deadline of every wait once the run is going.
    pub(crate) deadline: Duration,
    /// Deadline of the first wait, which covers the start-up of every other process.
    pub(crate) startup_deadline: Duration,
    /// How its waits spin, yield and park.
    pub(crate) wait: WaitStrategy,
}

/// Why the plant process failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum PlantNodeError {
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("agent {0} sent a command for tick {1} while the plant is at tick {2}")]
    OutOfStep(u32, u64, u64),
}

/// The plant process's ports (the services are kept open beside them).
struct Ports {
    _clock: PubSub<Grant>,
    clock_sub: Subscriber<Svc, Grant, ()>,
    _states: PubSub<[VehicleState], TickHeader>,
    states_pub: Publisher<Svc, [VehicleState], TickHeader>,
    _commands: PubSub<Command>,
    commands_sub: Subscriber<Svc, Command, ()>,
    _records: PubSub<[VehicleRecord], TickHeader>,
    records_pub: Publisher<Svc, [VehicleRecord], TickHeader>,
    live: LiveFaultInbox,
    waiter: Parker,
    /// Every agent's waker, the leader first.
    agents: Vec<Waker>,
    hello: Announcement,
}

impl Ports {
    /// Open every port of a plant of `n` vehicles and announce it.
    fn open(
        node: &Node<Svc>,
        layout: &RunLayout,
        n: usize,
        wait: WaitStrategy,
    ) -> Result<Self, IpcError> {
        let clock = ipc::open_pubsub::<Grant>(node, names::CLOCK)?;
        let clock_sub = ipc::subscriber(&clock, "clock subscriber")?;
        let states = ipc::open_ticked::<VehicleState>(node, names::STATES)?;
        let states_pub = ipc::slice_publisher(&states, n, "states publisher")?;
        let commands = ipc::open_pubsub::<Command>(node, names::COMMANDS)?;
        let commands_sub = ipc::subscriber(&commands, "commands subscriber")?;
        let records = ipc::open_ticked::<VehicleRecord>(node, names::RECORDS)?;
        let records_pub = ipc::slice_publisher(&records, n, "records publisher")?;
        let live = LiveFaultInbox::open(node)?;
        let waiter = Parker::open(node, names::PLANT, wait)?;
        let agents = layout
            .agents
            .iter()
            .map(|&id| Waker::open(node, &names::agent(id)))
            .collect::<Result<_, _>>()?;
        let hello = ipc::announce(node, shoal_transport::lockstep::READY_PLANT, 0)?;
        Ok(Self {
            _clock: clock,
            clock_sub,
            _states: states,
            states_pub,
            _commands: commands,
            commands_sub,
            _records: records,
            records_pub,
            live,
            waiter,
            agents,
            hello,
        })
    }
}

/// Times the plant's integration ([`Phase::Plant`]) for the records' header.
#[derive(Default)]
struct StepClock {
    started: Option<Instant>,
    ns: u64,
}

impl Probe for StepClock {
    fn enter(&mut self, phase: Phase) {
        if phase == Phase::Plant {
            self.started = Some(Instant::now());
        }
    }

    fn leave(&mut self, phase: Phase) {
        if phase == Phase::Plant
            && let Some(t0) = self.started.take()
        {
            self.ns = t0.elapsed().as_nanos() as u64;
        }
    }
}

/// Run the plant until the state at t_K is published.
pub(crate) fn run(
    node: &Node<Svc>,
    args: PlantNodeArgs,
    abandoned: &dyn Fn() -> bool,
) -> Result<(), PlantNodeError> {
    let PlantNodeArgs {
        cfg,
        layout,
        ticks,
        deadline,
        startup_deadline,
        wait,
    } = args;
    let mut phase = PlantPhase::new(cfg)?;
    let mut ports = Ports::open(node, &layout, phase.states().len(), wait)?;
    let mut granted = 0u64;
    let mut announced = 0u64;
    let mut early: Vec<Command> = Vec::new();
    let mut clock = StepClock::default();

    for k in 0..ticks {
        if k >= granted {
            let limit = if k == 0 { startup_deadline } else { deadline };
            let Ports {
                waiter, clock_sub, ..
            } = &mut ports;
            waiter.wait(k, "grant from the orchestrator", limit, abandoned, || {
                while let Some(g) = clock_sub.receive().map_err(|e| IpcError::new("clock", e))? {
                    granted = granted.max(g.through);
                    announced = announced.max(g.live_faults);
                }
                Ok(k < granted)
            })?;
        }
        // A fault injected into the running simulation starts at a tick nobody has run yet; it
        // is announced with the grant that lets us run it.
        if ports.live.received() < announced {
            for f in ports.live.catch_up(announced, deadline)? {
                phase.add_fault(f)?;
            }
        }
        ipc::send_slice(&ports.states_pub, k, phase.states(), "states")?;
        for w in ports.agents.iter_mut() {
            w.wake(k)?;
        }
        phase.begin(k);
        let agents_ns = collect(&mut ports, &mut phase, &mut early, k, deadline, abandoned)?;
        let records = phase.step(&mut clock)?;
        let ns = clock.ns + agents_ns;
        ipc::send_slice_timed(&ports.records_pub, k, ns, records, "records")?;
    }
    // The final state at t_K closes the recording.
    ipc::send_slice(&ports.records_pub, ticks, phase.final_records(), "records")?;
    ports.hello.done(ports.waiter.rescued(), [0; 32])?;
    ports.waiter.linger(ticks, abandoned);
    Ok(())
}

/// τ_k from every live agent into the phase (begun at k): the commands that came early first,
/// then the wait for the rest; a crashed agent's vehicle holds τ = 0. Returns the agents'
/// compute time.
fn collect(
    ports: &mut Ports,
    phase: &mut PlantPhase,
    early: &mut Vec<Command>,
    k: u64,
    deadline: Duration,
    abandoned: &dyn Fn() -> bool,
) -> Result<u64, PlantNodeError> {
    let mut agents_ns = 0u64;
    for c in early.drain(..) {
        // Kept for tick k only; a repeat is ignored here.
        if c.tick == k && phase.admit(c.id, c.tick, &c.tau, &c.telemetry) == Admission::Admitted {
            agents_ns += c.compute_ns as u64;
        }
    }
    if phase.missing() == 0 {
        return Ok(agents_ns);
    }
    let mut out_of_step = None;
    let Ports {
        waiter,
        commands_sub,
        ..
    } = ports;
    let result = waiter.wait(k, "commands", deadline, abandoned, || {
        while let Some(c) = commands_sub
            .receive()
            .map_err(|e| IpcError::new("commands", e))?
        {
            match phase.admit(c.id, c.tick, &c.tau, &c.telemetry) {
                Admission::Admitted => agents_ns += c.compute_ns as u64,
                Admission::Early => early.push(*c),
                Admission::Repeated => out_of_step = Some((c.id, c.tick)),
                // A stale command of a crashed or restarted agent: ignore it.
                Admission::Stale => {}
            }
        }
        Ok(phase.missing() == 0)
    });
    match result {
        Err(WaitError::Deadline { tick, secs, .. }) => {
            let lacking: Vec<String> = phase.lacking().map(|id| id.to_string()).collect();
            let what = format!("command from agent {}", lacking.join(", agent "));
            return Err(WaitError::Deadline { what, tick, secs }.into());
        }
        other => other?,
    }
    match out_of_step {
        Some((id, t)) => Err(PlantNodeError::OutOfStep(id, t, k)),
        None => Ok(agents_ns),
    }
}
