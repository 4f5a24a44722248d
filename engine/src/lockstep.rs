//! The one tick loop: every core of a run stepped in lockstep with the tick semantics of
//! docs/design.md §3. The inline engine is this loop and a sink; the lockstep bench is the same
//! loop with a timing [`Probe`]; nothing else steps the cores.
//!
//! Tick k covers [t_k, t_k+1): the channel delivers every copy with arrival ≤ t_k, each agent
//! reads its own state at t_k and its deliveries and emits τ_k and maybe a sample stamped t_k,
//! the channel enqueues the new samples, and the plant integrates to t_k+1 under τ_k held.

use shoal_agents::{Agent, AgentError};
use shoal_channel::{ChannelCore, ChannelError, addressed_to};
use shoal_plant::{PlantCore, PlantError};
use shoal_protocol::{
    AgentTelemetry, Delivery, Dof6, Event, StateSample, VehicleRecord, VehicleState,
};

use crate::plan::RunPlan;

/// Why a tick could not be stepped.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The plant failed (a pitch singularity, a non-finite state).
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// An agent failed (a singular controller, a non-finite command).
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// The plan's channel configuration is inconsistent.
    #[error("invalid run plan: {0}")]
    Channel(#[from] ChannelError),
}

/// The parts of a tick a [`Probe`] can time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The channel's topology switch and deliveries at the start of the tick, and its enqueueing
    /// of the tick's samples at the end.
    Channel,
    /// One agent's step.
    Agent,
    /// The plant's RK4 step.
    Plant,
}

/// Hooks around the phases of a tick (rapier's counters in spirit): the inline engine passes
/// `()`, whose empty hooks compile away; the lockstep bench passes a timer.
pub trait Probe {
    /// `phase` starts.
    fn enter(&mut self, _phase: Phase) {}
    /// `phase` ended.
    fn leave(&mut self, _phase: Phase) {}
}

impl Probe for () {}

/// What a tick produced, borrowed from the loop until the next step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TickOutput<'a> {
    /// Every vehicle's record (plant order): state at t_k, τ_k, τ_act,k, telemetry.
    pub(crate) records: &'a [VehicleRecord],
    /// The channel's events of the tick.
    pub(crate) events: &'a [Event],
}

/// Every core of a run and the buffers one tick needs (none allocates after warm-up).
pub(crate) struct Lockstep<'p> {
    plan: &'p RunPlan,
    plant: PlantCore,
    channel: ChannelCore,
    /// Agents in id order, the leader first; `None` while crashed.
    agents: Vec<Option<Agent>>,
    /// Each agent's vehicle slot in the plant (None for the leader).
    vehicle_slot: Vec<Option<usize>>,
    events: Vec<Event>,
    deliveries: Vec<Delivery>,
    samples: Vec<StateSample>,
    commands: Vec<Dof6>,
    tau_act: Vec<Dof6>,
    telemetry: Vec<AgentTelemetry>,
    records: Vec<VehicleRecord>,
}

impl<'p> Lockstep<'p> {
    /// Build every core of `plan` at t = 0.
    pub(crate) fn new(plan: &'p RunPlan) -> Result<Self, StepError> {
        let plant = PlantCore::new(plan.plant.clone())?;
        let channel = ChannelCore::new(plan.channel.clone())?;
        let agents = plan.agents.iter().map(|a| Some(a.build())).collect();
        let vehicle_slot = plan
            .agents
            .iter()
            .map(|a| plan.vehicle_slot(a.id()))
            .collect();
        let n = plant.states().len();
        Ok(Self {
            plan,
            plant,
            channel,
            agents,
            vehicle_slot,
            events: Vec::with_capacity(1024),
            deliveries: Vec::with_capacity(1024),
            samples: Vec::with_capacity(plan.agents.len()),
            commands: vec![[0.0; 6]; n],
            tau_act: vec![[0.0; 6]; n],
            telemetry: vec![AgentTelemetry::NONE; n],
            records: Vec::with_capacity(n),
        })
    }

    /// The plant's states at the current tick (t_K once the last tick was stepped).
    pub(crate) fn states(&self) -> &[VehicleState] {
        self.plant.states()
    }

    /// The channel digest of every delivery and loss so far.
    pub(crate) fn channel_digest(&self) -> [u8; 32] {
        self.channel.digest()
    }

    /// Step tick k (k = 0, 1, … in order).
    pub(crate) fn step(
        &mut self,
        k: u64,
        probe: &mut impl Probe,
    ) -> Result<TickOutput<'_>, StepError> {
        let schedule = &self.plan.schedule;
        probe.enter(Phase::Channel);
        self.events.clear();
        self.channel.begin_tick(k, &mut self.events);
        self.deliveries.clear();
        self.channel
            .deliver(k, &mut self.deliveries, &mut self.events);
        probe.leave(Phase::Channel);

        self.samples.clear();
        for (idx, slot) in self.agents.iter_mut().enumerate() {
            let spec = &self.plan.agents[idx];
            let id = spec.id();
            if !schedule.agent_alive(id, k) {
                *slot = None;
            } else if slot.is_none() {
                // agent_restart: a fresh agent with fresh controller state.
                *slot = Some(spec.build());
            }
            let vehicle = self.vehicle_slot[idx];
            let Some(agent) = slot.as_mut() else {
                // A crashed agent's vehicle holds τ = 0.
                if let Some(v) = vehicle {
                    self.commands[v] = [0.0; 6];
                    self.telemetry[v] = AgentTelemetry::NONE;
                }
                continue;
            };
            let own = vehicle.map(|v| &self.plant.states()[v]);
            probe.enter(Phase::Agent);
            let out = agent.step(k, own, addressed_to(&self.deliveries, id));
            probe.leave(Phase::Agent);
            let out = out?;
            if let Some(s) = out.sample {
                self.samples.push(s);
            }
            if let Some(v) = vehicle {
                self.commands[v] = out.tau;
                self.telemetry[v] = out.telemetry;
            }
        }
        probe.enter(Phase::Channel);
        self.channel.send(k, &self.samples, &mut self.events);
        probe.leave(Phase::Channel);

        self.records.clear();
        for (v, s) in self.plant.states().iter().enumerate() {
            self.records.push(VehicleRecord {
                state: *s,
                tau: self.commands[v],
                tau_act: [0.0; 6],
                telemetry: self.telemetry[v],
            });
        }
        probe.enter(Phase::Plant);
        let stepped = self.plant.step(&self.commands, &mut self.tau_act);
        probe.leave(Phase::Plant);
        stepped?;
        for (r, a) in self.records.iter_mut().zip(&self.tau_act) {
            r.tau_act = *a;
        }
        Ok(TickOutput {
            records: &self.records,
            events: &self.events,
        })
    }
}
