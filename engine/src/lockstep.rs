//! The one tick loop in one thread: the phases of a tick ([`crate::phases`]) composed in the
//! order of docs/design.md §3. The inline engine is this loop and a sink; the lockstep bench is
//! the same loop with a timing [`Probe`]. Every engine runs the same phases: the process engine's
//! role shells run the plant, channel and agent phases one per process, and the channel bench
//! drives the channel phase alone.
//!
//! Tick k covers [t_k, t_k+1): the channel delivers every copy with arrival ≤ t_k, each agent
//! reads its own state at t_k and its deliveries and emits τ_k and maybe a sample stamped t_k,
//! the channel enqueues the new samples, and the plant integrates to t_k+1 under τ_k held.

use shoal_agents::AgentError;
use shoal_channel::ChannelError;
use shoal_plant::PlantError;
use shoal_protocol::{Event, VehicleRecord, VehicleState};

use crate::phases::{AgentPhase, ChannelPhase, Phase, PlantPhase, Probe};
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

/// What a tick produced, borrowed from the loop until the next step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TickOutput<'a> {
    /// Every vehicle's record (plant order): state at t_k, τ_k, τ_act,k, telemetry.
    pub(crate) records: &'a [VehicleRecord],
    /// The channel's events of the tick.
    pub(crate) events: &'a [Event],
}

/// Every phase of a run (none allocates after warm-up).
pub(crate) struct Lockstep<'p> {
    plan: &'p RunPlan,
    plant: PlantPhase,
    channel: ChannelPhase,
    /// Agents in id order, the leader first.
    agents: Vec<AgentPhase>,
}

impl<'p> Lockstep<'p> {
    /// Build every phase of `plan` at t = 0.
    pub(crate) fn new(plan: &'p RunPlan) -> Result<Self, StepError> {
        let plant = PlantPhase::new(plan.plant.clone())?;
        let channel = ChannelPhase::new(plan.channel.clone())?;
        let agents = plan
            .agents
            .iter()
            .map(|a| AgentPhase::new(a.clone(), plan.vehicle_slot(a.id())))
            .collect();
        Ok(Self {
            plan,
            plant,
            channel,
            agents,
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
        probe.enter(Phase::Channel);
        self.channel.deliver(k);
        probe.leave(Phase::Channel);

        self.plant.begin(k);
        for agent in &mut self.agents {
            // A crashed agent's vehicle holds τ = 0 (the plant phase's default).
            if !agent.begin(&self.plan.schedule, k) {
                continue;
            }
            let id = agent.id();
            let own = agent.own_state(self.plant.states());
            probe.enter(Phase::Agent);
            let out = agent.step(k, own, self.channel.addressed_to(id));
            probe.leave(Phase::Agent);
            let out = out?;
            // The agents stepped here are the ones that run at k: their samples need none of
            // the collection's bookkeeping (a sender outside the graph is ignored by the send).
            if let Some(s) = out.sample {
                self.channel.push(s);
            }
            if let Some(v) = agent.vehicle_slot() {
                self.plant.admit_slot(v, k, &out.tau, &out.telemetry);
            }
        }
        probe.enter(Phase::Channel);
        self.channel.send();
        probe.leave(Phase::Channel);

        let records = self.plant.step(probe)?;
        Ok(TickOutput {
            records,
            events: self.channel.events(),
        })
    }
}
