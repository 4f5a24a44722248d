//! The plant phase: steps 1 and 5 of a tick (docs/design.md §3).

use shoal_plant::{PlantConfig, PlantCore, PlantError};
use shoal_protocol::{
    AgentTelemetry, Dof6, FaultSchedule, ScheduledFault, VehicleRecord, VehicleState,
};

use super::roll_call::RollCall;
use super::{Admission, Phase, Probe};

/// The plant's side of a tick: the states at t_k (step 1), the commands τ_k of the tick from
/// every vehicle whose agent runs at k – τ = 0 and [`AgentTelemetry::NONE`] held for a vehicle
/// whose agent is down or did not send one – and the integration to t_k+1 with the tick's
/// records (step 5). Owns the [`PlantCore`] and the run's fault schedule (for who is alive, and
/// the live faults added to it).
///
/// Per tick: [`PlantPhase::begin`], then [`PlantPhase::admit`] for each command, then
/// [`PlantPhase::step`]. Nothing allocates after construction.
#[derive(Debug, Clone)]
pub struct PlantPhase {
    core: PlantCore,
    schedule: FaultSchedule,
    /// The vehicles (plant order) whose agents send τ, and who was heard at the current tick.
    agents: RollCall,
    tau: Vec<Dof6>,
    tau_act: Vec<Dof6>,
    telemetry: Vec<AgentTelemetry>,
    records: Vec<VehicleRecord>,
}

impl PlantPhase {
    /// The plant of `cfg` at t = 0; `cfg.faults` is the run's schedule (its actuator faults act
    /// on the plant, its agent crashes and restarts say whose commands are expected).
    pub fn new(cfg: PlantConfig) -> Result<Self, PlantError> {
        let schedule = cfg.faults.clone();
        let ids: Vec<u32> = cfg.vehicles.iter().map(|v| v.id).collect();
        let n = ids.len();
        let core = PlantCore::new(cfg)?;
        Ok(Self {
            core,
            agents: RollCall::new(ids),
            schedule,
            tau: vec![[0.0; 6]; n],
            tau_act: vec![[0.0; 6]; n],
            telemetry: vec![AgentTelemetry::NONE; n],
            records: Vec::with_capacity(n),
        })
    }

    /// The states at t_k, k = [`PlantPhase::tick`] (t_K once the last tick was stepped).
    #[inline]
    pub fn states(&self) -> &[VehicleState] {
        self.core.states()
    }

    /// k: the tick whose states [`PlantPhase::states`] are.
    pub fn tick(&self) -> u64 {
        self.core.tick()
    }

    /// The vehicles' node ids, plant order.
    pub fn vehicles(&self) -> &[u32] {
        self.agents.ids()
    }

    /// The plant slot of vehicle `id`.
    pub fn slot_of(&self, id: u32) -> Option<usize> {
        self.agents.ids().iter().position(|&v| v == id)
    }

    /// A fault injected into the running simulation (its start tick not stepped yet): an
    /// actuator fault acts on the plant, an agent crash or restart changes whose commands are
    /// expected. On an error nothing changes.
    pub fn add_fault(&mut self, fault: ScheduledFault) -> Result<(), PlantError> {
        self.core.try_add_fault(fault)?;
        self.agents.note_fault(&fault);
        self.schedule.faults.push(fault);
        Ok(())
    }

    /// Start collecting τ_k (k = [`PlantPhase::tick`]): every vehicle holds τ = 0 and telemetry
    /// NONE until its agent's command is admitted; the vehicles whose agent runs at k are
    /// expected.
    #[inline]
    pub fn begin(&mut self, k: u64) {
        debug_assert_eq!(k, self.core.tick(), "begin(k) at the plant's tick");
        self.agents.begin(&self.schedule, k);
        self.tau.fill([0.0; 6]);
        self.telemetry.fill(AgentTelemetry::NONE);
    }

    /// The command of vehicle `id` for tick `tick`: taken if it is for the tick begun, the
    /// vehicle's agent is expected and was not heard from yet.
    #[inline]
    pub fn admit(
        &mut self,
        id: u32,
        tick: u64,
        tau: &Dof6,
        telemetry: &AgentTelemetry,
    ) -> Admission {
        let slot = self.slot_of(id);
        self.take(slot, tick, tau, telemetry)
    }

    /// [`PlantPhase::admit`] for the vehicle in plant slot `slot` (a driver that knows it).
    #[inline]
    pub fn admit_slot(
        &mut self,
        slot: usize,
        tick: u64,
        tau: &Dof6,
        telemetry: &AgentTelemetry,
    ) -> Admission {
        self.take(Some(slot), tick, tau, telemetry)
    }

    #[inline]
    fn take(
        &mut self,
        slot: Option<usize>,
        tick: u64,
        tau: &Dof6,
        telemetry: &AgentTelemetry,
    ) -> Admission {
        let a = self.agents.admit(slot, tick);
        if a == Admission::Admitted
            && let Some(s) = slot
        {
            self.tau[s] = *tau;
            self.telemetry[s] = *telemetry;
        }
        a
    }

    /// Expected commands not admitted yet.
    #[inline]
    pub fn missing(&self) -> usize {
        self.agents.missing()
    }

    /// The vehicles whose agent is expected at the tick and whose command is not admitted yet,
    /// plant order.
    pub fn lacking(&self) -> impl Iterator<Item = u32> + '_ {
        self.agents.lacking()
    }

    /// Step 5: saturate, apply the actuator faults at t_k and integrate every vehicle to t_k+1
    /// under the commands held (τ = 0 where none was admitted). Returns the tick's records:
    /// the state at t_k, τ_k, τ_act,k (written by the step) and the telemetry, plant order.
    /// `probe` brackets the integration alone with [`Phase::Plant`].
    pub fn step(&mut self, probe: &mut impl Probe) -> Result<&[VehicleRecord], PlantError> {
        self.records.clear();
        for ((s, tau), telemetry) in self
            .core
            .states()
            .iter()
            .zip(&self.tau)
            .zip(&self.telemetry)
        {
            self.records.push(VehicleRecord {
                state: *s,
                tau: *tau,
                tau_act: [0.0; 6],
                telemetry: *telemetry,
            });
        }
        probe.enter(Phase::Plant);
        let stepped = self.core.step(&self.tau, &mut self.tau_act);
        probe.leave(Phase::Plant);
        stepped?;
        for (r, a) in self.records.iter_mut().zip(&self.tau_act) {
            r.tau_act = *a;
        }
        Ok(&self.records)
    }

    /// The records of t_K that close a recording: every state, no command, no telemetry.
    pub fn final_records(&mut self) -> &[VehicleRecord] {
        self.records.clear();
        for s in self.core.states() {
            self.records.push(VehicleRecord {
                state: *s,
                tau: [0.0; 6],
                tau_act: [0.0; 6],
                telemetry: AgentTelemetry::NONE,
            });
        }
        &self.records
    }
}
