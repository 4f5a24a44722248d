//! The agent phase: step 3 of a tick (docs/design.md §3) for one node.

use shoal_agents::{Agent, AgentError, AgentOutput, AgentSpec};
use shoal_protocol::{AgentTelemetry, Delivery, FaultSchedule, VehicleState};

/// One node's agent slot: whether its agent runs at tick k (an `agent_crash` stops it; the
/// agent that runs again after an `agent_restart`, or after the crash's `until_s`, is a fresh
/// [`AgentSpec::build`] with fresh controller state), and its step: its own state at t_k and its
/// deliveries in, τ_k and maybe a sample stamped t_k out.
pub struct AgentPhase {
    spec: AgentSpec,
    /// `None` while the agent is down.
    agent: Option<Agent>,
    /// The node's vehicle in the plant (None for the leader).
    vehicle: Option<usize>,
}

/// What a down agent emits: τ = 0, no sample, no telemetry (its vehicle holds τ = 0).
const IDLE: AgentOutput = AgentOutput {
    tau: [0.0; 6],
    sample: None,
    telemetry: AgentTelemetry::NONE,
};

impl AgentPhase {
    /// The agent of `spec`, running, built fresh; `vehicle` is its vehicle's plant slot (None
    /// for the leader).
    pub fn new(spec: AgentSpec, vehicle: Option<usize>) -> Self {
        Self {
            agent: Some(spec.build()),
            spec,
            vehicle,
        }
    }

    /// The node id.
    #[inline]
    pub fn id(&self) -> u32 {
        self.spec.id()
    }

    /// The node's vehicle's plant slot (None for the leader).
    #[inline]
    pub fn vehicle_slot(&self) -> Option<usize> {
        self.vehicle
    }

    /// Whether the agent runs.
    pub fn is_alive(&self) -> bool {
        self.agent.is_some()
    }

    /// Tick k per `schedule`: the agent is dropped while it is down and built fresh when it runs
    /// again. Returns whether it runs at k.
    #[inline]
    pub fn begin(&mut self, schedule: &FaultSchedule, k: u64) -> bool {
        self.set_alive(schedule.agent_alive(self.id(), k))
    }

    /// [`AgentPhase::begin`] with the decision made elsewhere (a process whose run window says
    /// it): down drops the agent, up after down builds a fresh one. Returns `alive`.
    #[inline]
    pub fn set_alive(&mut self, alive: bool) -> bool {
        if !alive {
            self.agent = None;
        } else if self.agent.is_none() {
            self.agent = Some(self.spec.build());
        }
        alive
    }

    /// Step 3 at tick k: `own` is the vehicle's state at t_k (None for the leader),
    /// `deliveries` the copies delivered to this node at the tick. A down agent emits τ = 0, no
    /// sample and telemetry NONE.
    #[inline]
    pub fn step(
        &mut self,
        k: u64,
        own: Option<&VehicleState>,
        deliveries: &[Delivery],
    ) -> Result<AgentOutput, AgentError> {
        match self.agent.as_mut() {
            Some(agent) => agent.step(k, own, deliveries),
            None => Ok(IDLE),
        }
    }

    /// The node's own state in the plant's `states` (None for the leader).
    #[inline]
    pub fn own_state<'s>(&self, states: &'s [VehicleState]) -> Option<&'s VehicleState> {
        self.vehicle.and_then(|v| states.get(v))
    }
}

/// The first tick at or after `start` at which `schedule` has node `id`'s agent down, or
/// `ticks` (K): an agent started at `start` runs ticks `start..alive_until(…)`. Being alive
/// changes only at a crash or restart tick, so those (and `start`) are the candidates.
pub fn alive_until(schedule: &FaultSchedule, id: u32, start: u64, ticks: u64) -> u64 {
    let mut candidates: Vec<u64> = vec![start];
    for f in &schedule.faults {
        if f.action.vehicle() == Some(id) {
            candidates.push(f.start_tick);
            candidates.extend(f.end_tick);
        }
    }
    candidates.sort_unstable();
    candidates
        .into_iter()
        .filter(|&k| k >= start && k < ticks)
        .find(|&k| !schedule.agent_alive(id, k))
        .unwrap_or(ticks)
}
