//! The inline engine: every core of a run stepped in one process, in lockstep, with exactly the
//! tick semantics of SPEC §1. It is the reference the process engine must match bit for bit, the
//! fast path for tests and sweeps, and the baseline the process engine is measured against.

use std::time::Instant;

use shoal_agents::{Agent, AgentError};
use shoal_channel::{
    AgentTelemetry, Delivery, Dof6, Event, StateSample, VehicleRecord, VehicleState,
};
use shoal_plant::{PlantCore, PlantError};

use crate::plan::RunPlan;
use crate::record::RecorderThread;

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error(transparent)]
    Agent(#[from] AgentError),
    #[error("invalid run plan: {0}")]
    Setup(String),
    #[error("writing the recording: {0}")]
    Io(#[from] std::io::Error),
    #[error("interrupted")]
    Interrupted,
}

/// How the tick loop went.
#[derive(Debug, Clone, Copy)]
pub struct LoopStats {
    pub ticks: u64,
    pub wall_s: f64,
}

/// Run `plan` to the end, feeding `recorder` ticks 0..K−1; returns the final states at t_K for
/// the recorder's last row. `progress(k)` is called every few hundred ticks and may stop the run
/// by returning false (Ctrl-C).
pub fn run(
    plan: &RunPlan,
    recorder: &mut RecorderThread,
    mut progress: impl FnMut(u64) -> bool,
) -> Result<(LoopStats, Vec<VehicleState>), EngineError> {
    let mut plant = PlantCore::new(plan.plant.clone())?;
    let mut channel = shoal_channel::ChannelCore::new(plan.channel.clone())
        .map_err(|e| EngineError::Setup(e.to_string()))?;
    let schedule = &plan.schedule;

    // Agents in id order; the leader (id 0) first. `None` while crashed.
    let mut agents: Vec<Option<Agent>> = plan.agents.iter().map(|a| Some(a.build())).collect();
    let vehicle_slot: Vec<Option<usize>> = plan
        .agents
        .iter()
        .map(|a| plan.roster.vehicles().position(|v| v.id == a.id()))
        .collect();
    let n_vehicles = plant.states().len();

    let mut events: Vec<Event> = Vec::with_capacity(1024);
    let mut deliveries: Vec<Delivery> = Vec::with_capacity(1024);
    let mut samples: Vec<StateSample> = Vec::with_capacity(plan.agents.len());
    let mut commands: Vec<Dof6> = vec![[0.0; 6]; n_vehicles];
    let mut tau_act: Vec<Dof6> = vec![[0.0; 6]; n_vehicles];
    let mut telemetry: Vec<AgentTelemetry> = vec![AgentTelemetry::NONE; n_vehicles];
    let mut records: Vec<VehicleRecord> = Vec::with_capacity(n_vehicles);

    let started = Instant::now();
    let ticks = plan.ticks;
    for k in 0..ticks {
        if k.is_multiple_of(256) && !progress(k) {
            return Err(EngineError::Interrupted);
        }
        events.clear();
        channel.begin_tick(k, &mut events);
        deliveries.clear();
        channel.deliver(k, &mut deliveries, &mut events);
        // Per-receiver order is the channel's order; a stable sort keeps it.
        deliveries.sort_by_key(|d| d.to);

        samples.clear();
        for (idx, slot) in agents.iter_mut().enumerate() {
            let id = plan.agents[idx].id();
            let alive = schedule.agent_alive(id, k);
            if !alive {
                *slot = None;
            } else if slot.is_none() {
                // agent_restart: a fresh agent with fresh controller state.
                *slot = Some(plan.agents[idx].build());
            }
            let vehicle = vehicle_slot[idx];
            let Some(agent) = slot.as_mut() else {
                if let Some(v) = vehicle {
                    commands[v] = [0.0; 6];
                    telemetry[v] = AgentTelemetry::NONE;
                }
                continue;
            };
            let own = match vehicle {
                Some(v) => plant.states()[v],
                None => shoal_channel::VehicleState {
                    id,
                    dof: 6,
                    eta: [0.0; 6],
                    nu: [0.0; 6],
                },
            };
            let lo = deliveries.partition_point(|d| d.to < id);
            let hi = deliveries.partition_point(|d| d.to <= id);
            let out = agent.step(k, &own, &deliveries[lo..hi])?;
            if let Some(s) = out.sample {
                samples.push(s);
            }
            if let Some(v) = vehicle {
                commands[v] = out.tau;
                telemetry[v] = out.telemetry;
            }
        }
        channel.send(k, &samples, &mut events);

        records.clear();
        records.extend(
            plant
                .states()
                .iter()
                .enumerate()
                .map(|(v, s)| VehicleRecord {
                    state: *s,
                    tau: commands[v],
                    tau_act: [0.0; 6],
                    telemetry: telemetry[v],
                }),
        );
        plant.step(&commands, &mut tau_act)?;
        for (r, a) in records.iter_mut().zip(&tau_act) {
            r.tau_act = *a;
        }
        recorder.tick(k, &records, &events)?;
    }
    let wall_s = started.elapsed().as_secs_f64();
    Ok((LoopStats { ticks, wall_s }, plant.states().to_vec()))
}
