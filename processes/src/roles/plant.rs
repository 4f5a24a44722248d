//! The plant process: a thin shell that moves the plant core's inputs and outputs over iceoryx2.
//! Per tick k it waits for the orchestrator's grant, publishes every vehicle's state at t_k,
//! collects τ_k from every live agent, steps the core and publishes the tick's record.

use std::time::{Duration, Instant};

use iceoryx2::prelude::Node;
use shoal_plant::{PlantConfig, PlantCore, PlantError};
use shoal_protocol::{AgentTelemetry, Command, Dof6, FaultSchedule, VehicleRecord, VehicleState};
use shoal_transport::lockstep::Grant;
use shoal_transport::names;

use shoal_transport::ipc::{self, IpcError, Parker, RunLayout, Svc, WaitError, Waker};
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

fn alive_agents_with_vehicles(schedule: &FaultSchedule, vehicles: &[u32], k: u64) -> Vec<u32> {
    vehicles
        .iter()
        .copied()
        .filter(|&v| schedule.agent_alive(v, k))
        .collect()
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
    let mut schedule = cfg.faults.clone();
    let vehicles: Vec<u32> = cfg.vehicles.iter().map(|v| v.id).collect();
    let mut plant = PlantCore::new(cfg)?;
    let n = vehicles.len();

    let clock = ipc::open_pubsub::<Grant>(node, names::CLOCK)?;
    let clock_sub = ipc::subscriber(&clock, "clock subscriber")?;
    let states = ipc::open_ticked::<VehicleState>(node, names::STATES)?;
    let states_pub = ipc::slice_publisher(&states, n, "states publisher")?;
    let commands = ipc::open_pubsub::<Command>(node, names::COMMANDS)?;
    let commands_sub = ipc::subscriber(&commands, "commands subscriber")?;
    let records = ipc::open_ticked::<VehicleRecord>(node, names::RECORDS)?;
    let records_pub = ipc::slice_publisher(&records, n, "records publisher")?;
    let mut live = ipc::LiveFaultInbox::open(node)?;
    let mut announced = 0u64;
    let mut waiter = Parker::open(node, names::PLANT, wait)?;
    let mut agents: Vec<(u32, Waker)> = layout
        .agents
        .iter()
        .map(|&id| Waker::open(node, &names::agent(id)).map(|w| (id, w)))
        .collect::<Result<_, _>>()?;
    let hello = ipc::announce(node, shoal_transport::lockstep::READY_PLANT, 0)?;

    let slot_of = |id: u32| vehicles.iter().position(|&v| v == id);
    let mut granted = 0u64;
    let mut tau: Vec<Dof6> = vec![[0.0; 6]; n];
    let mut tau_act: Vec<Dof6> = vec![[0.0; 6]; n];
    let mut telemetry: Vec<AgentTelemetry> = vec![AgentTelemetry::NONE; n];
    let mut got: Vec<bool> = vec![false; n];
    let mut records_buf: Vec<VehicleRecord> = Vec::with_capacity(n);
    let mut early: Vec<Command> = Vec::new();
    let mut agents_ns;

    for k in 0..ticks {
        if k >= granted {
            let limit = if k == 0 { startup_deadline } else { deadline };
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
        if live.received() < announced {
            for f in live.catch_up(announced, deadline)? {
                plant.try_add_fault(f)?;
                schedule.faults.push(f);
            }
        }
        ipc::send_slice(&states_pub, k, plant.states(), "states")?;
        for (_, w) in agents.iter_mut() {
            w.wake(k)?;
        }

        // τ_k from every live agent; a crashed agent's vehicle holds τ = 0.
        let expected = alive_agents_with_vehicles(&schedule, &vehicles, k);
        for i in 0..n {
            got[i] = false;
            tau[i] = [0.0; 6];
            telemetry[i] = AgentTelemetry::NONE;
        }
        let mut missing = expected.len();
        agents_ns = 0;
        for c in std::mem::take(&mut early) {
            if c.tick == k
                && let Some(s) = slot_of(c.id)
                && !got[s]
            {
                got[s] = true;
                tau[s] = c.tau;
                telemetry[s] = c.telemetry;
                agents_ns += c.compute_ns as u64;
                missing -= 1;
            }
        }
        let mut out_of_step = None;
        if missing > 0 {
            let result = waiter.wait(k, "commands", deadline, abandoned, || {
                while let Some(c) = commands_sub
                    .receive()
                    .map_err(|e| IpcError::new("commands", e))?
                {
                    let c = *c;
                    if c.tick > k {
                        early.push(c);
                        continue;
                    }
                    if c.tick < k || !expected.contains(&c.id) {
                        // A stale command of a crashed or restarted agent: ignore it.
                        continue;
                    }
                    match slot_of(c.id) {
                        Some(s) if !got[s] => {
                            got[s] = true;
                            tau[s] = c.tau;
                            telemetry[s] = c.telemetry;
                            agents_ns += c.compute_ns as u64;
                            missing -= 1;
                        }
                        Some(_) => out_of_step = Some((c.id, c.tick)),
                        None => {}
                    }
                }
                Ok(missing == 0)
            });
            match result {
                Err(WaitError::Deadline { tick, secs, .. }) => {
                    let lacking: Vec<String> = expected
                        .iter()
                        .filter(|&&id| slot_of(id).is_some_and(|s| !got[s]))
                        .map(|id| id.to_string())
                        .collect();
                    let what = format!("command from agent {}", lacking.join(", agent "));
                    return Err(WaitError::Deadline { what, tick, secs }.into());
                }
                other => other?,
            }
        }
        if let Some((id, t)) = out_of_step {
            return Err(PlantNodeError::OutOfStep(id, t, k));
        }

        records_buf.clear();
        records_buf.extend(
            plant
                .states()
                .iter()
                .enumerate()
                .map(|(i, s)| VehicleRecord {
                    state: *s,
                    tau: tau[i],
                    tau_act: [0.0; 6],
                    telemetry: telemetry[i],
                }),
        );
        let t0 = Instant::now();
        plant.step(&tau, &mut tau_act)?;
        let plant_ns = t0.elapsed().as_nanos() as u64;
        for (r, a) in records_buf.iter_mut().zip(&tau_act) {
            r.tau_act = *a;
        }
        ipc::send_slice_timed(
            &records_pub,
            k,
            plant_ns + agents_ns,
            &records_buf,
            "records",
        )?;
    }
    // The final state at t_K closes the recording.
    let final_records: Vec<VehicleRecord> = plant
        .states()
        .iter()
        .map(|s| VehicleRecord {
            state: *s,
            tau: [0.0; 6],
            tau_act: [0.0; 6],
            telemetry: AgentTelemetry::NONE,
        })
        .collect();
    ipc::send_slice(&records_pub, ticks, &final_records, "records")?;
    hello.done(waiter.rescued(), [0; 32])?;
    waiter.linger(ticks, abandoned);
    Ok(())
}
