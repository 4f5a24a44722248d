//! The scenario turned into a [`RunPlan`]: the configuration of every core, initial states
//! drawn. Both engines build their cores from the same plan, and the process engine hands it to
//! its children, so no child re-parses a file or redraws a random state.

use shoal_agents::{
    AgentSpec, ConsensusForm, ControlGains, CrabMode, Feedforward, FollowerConfig, LeaderReference,
    ReferenceMode, TriggerRule,
};
use shoal_channel::ChannelConfig;
use shoal_engine::{Member, Role, Roster, RunPlan};
use shoal_plant::{PlantConfig, PlantVehicle};
use shoal_protocol::rng::{Purpose, stream, uniform};
use shoal_protocol::time::{first_tick_at_or_after, period_ticks, tick_count};
use shoal_protocol::{Dof6, Hold, VehicleKind};

use crate::scenario::{self, Scenario, SpreadAround, Start, TriggerKind};

/// The initial native η and ν of a vehicle (docs/design.md §4.5): a uniform draw in a cube
/// of half-width spread_m around the slot (or the leader), an AUV at least 1 m deep, heading
/// ψ₀(0) ± 0.2 rad, linear velocity ±0.5 m/s per axis, no rotation, level.
fn initial_state(
    seed: u64,
    v: &scenario::Vehicle,
    leader0: &shoal_agents::LeaderState,
) -> (Dof6, Dof6) {
    match &v.start {
        Start::Exact { pose, velocity } => {
            let mut eta = [0.0; 6];
            let mut nu = [0.0; 6];
            eta[..pose.len()].copy_from_slice(pose);
            nu[..velocity.len()].copy_from_slice(velocity);
            (eta, nu)
        }
        Start::Spread { spread_m, around } => {
            let h = match around {
                SpreadAround::Slot => v.offset_ned_m.unwrap_or([0.0; 3]),
                SpreadAround::Leader => [0.0; 3],
            };
            let centre = [
                leader0.eta[0] + h[0],
                leader0.eta[1] + h[1],
                leader0.eta[2] + h[2],
            ];
            let mut rng = stream(seed, Purpose::InitialState { vehicle: v.id });
            let s = *spread_m;
            let x = centre[0] + uniform(&mut rng, -s, s);
            let y = centre[1] + uniform(&mut rng, -s, s);
            let z = match v.kind {
                VehicleKind::Auv => (centre[2] + uniform(&mut rng, -s, s)).max(1.0),
                VehicleKind::Usv => 0.0,
            };
            let psi = leader0.eta[5] + uniform(&mut rng, -0.2, 0.2);
            let u = uniform(&mut rng, -0.5, 0.5);
            let sway = uniform(&mut rng, -0.5, 0.5);
            match v.kind {
                VehicleKind::Usv => ([x, y, psi, 0.0, 0.0, 0.0], [u, sway, 0.0, 0.0, 0.0, 0.0]),
                VehicleKind::Auv => {
                    let w = uniform(&mut rng, -0.5, 0.5);
                    ([x, y, z, 0.0, 0.0, psi], [u, sway, w, 0.0, 0.0, 0.0])
                }
            }
        }
    }
}

/// The plan of a validated scenario.
pub fn build(sc: &Scenario) -> RunPlan {
    let dt = sc.dt_s;
    let path = sc.leader.trajectory.clone();
    let reference = LeaderReference::new(path.clone());
    let leader0 = reference.state(0.0);
    let schedule = sc.fault_schedule();

    let mut members = vec![Member {
        id: 0,
        name: "leader".into(),
        kind: VehicleKind::Usv,
        role: Role::Leader,
        offset_ned_m: Some([0.0; 3]),
        tau_max: None,
    }];
    let mut plant_vehicles = Vec::new();
    let mut agents = vec![AgentSpec::Leader {
        path: path.clone(),
        dt,
        period_ticks: period_ticks(sc.leader.period_s, dt),
    }];
    let offsets: Vec<(u32, [f64; 3])> = std::iter::once((0, [0.0; 3]))
        .chain(
            sc.vehicles
                .iter()
                .filter(|v| v.is_daftc())
                .map(|v| (v.id, v.offset_ned_m.unwrap_or([0.0; 3]))),
        )
        .collect();

    for v in &sc.vehicles {
        let role = if v.is_daftc() {
            Role::Daftc
        } else {
            Role::OpenLoop
        };
        members.push(Member {
            id: v.id,
            name: v.name.clone(),
            kind: v.kind,
            role,
            offset_ned_m: v.offset_ned_m,
            tau_max: v.tau_max.clone(),
        });
        let (eta0, nu0) = initial_state(sc.seed, v, &leader0);
        plant_vehicles.push(PlantVehicle {
            id: v.id,
            kind: v.kind,
            buoyancy_ratio: v.buoyancy_ratio.unwrap_or(1.0),
            eta0,
            nu0,
            tau_max: v.tau_max.as_ref().map(|t| {
                let mut limit = [f64::INFINITY; 6];
                limit[..t.len()].copy_from_slice(t);
                limit
            }),
        });
        if v.is_daftc() {
            agents.push(AgentSpec::Follower(Box::new(follower_config(
                sc, v, &offsets,
            ))));
        } else {
            let schedule = v
                .tau_schedule
                .iter()
                .map(|step| {
                    let mut tau = [0.0; 6];
                    tau[..step.tau.len()].copy_from_slice(&step.tau);
                    (first_tick_at_or_after(step.at_s, dt), tau)
                })
                .collect();
            agents.push(AgentSpec::OpenLoop { id: v.id, schedule });
        }
    }

    let channel = ChannelConfig {
        dt,
        seed: sc.seed,
        nodes: scenario::channel_nodes(&sc.vehicles),
        edges: sc
            .topology
            .edges
            .as_ref()
            .map(|e| e.iter().map(|[a, b]| (*a, *b)).collect()),
        p_link: sc.topology.p_link,
        switch_every: period_ticks(sc.topology.switch_period_s, dt),
        enforce_spanning_tree: sc.topology.enforce_spanning_tree,
        radio_s: sc.delay.radio_s,
        acoustic_s: sc.delay.acoustic_s,
        max_rate: sc.delay.max_rate,
        faults: schedule.clone(),
    };
    let plant = PlantConfig {
        dt,
        current_ned_mps: sc.environment.current_ned_mps,
        vehicles: plant_vehicles,
        faults: schedule.clone(),
    };
    RunPlan {
        name: sc.name.clone(),
        seed: sc.seed,
        dt,
        duration_s: sc.duration_s,
        ticks: tick_count(sc.duration_s, dt),
        record_every: sc.output.record_every,
        window_s: sc.metrics.window_s,
        roster: Roster { members },
        leader_path: path,
        leader_period_s: sc.leader.period_s,
        plant,
        channel,
        agents,
        schedule,
    }
}

fn follower_config(
    sc: &Scenario,
    v: &scenario::Vehicle,
    offsets: &[(u32, [f64; 3])],
) -> FollowerConfig {
    let dt = sc.dt_s;
    let c = sc.vehicle_control(v);
    let t = sc.vehicle_trigger(v);
    FollowerConfig {
        id: v.id,
        dt,
        kind: v.kind,
        offset_ned_m: v.offset_ned_m.unwrap_or([0.0; 3]),
        offsets: offsets.to_vec(),
        reference: match c.reference {
            scenario::Reference::Leader => ReferenceMode::Leader,
            scenario::Reference::Consensus => ReferenceMode::Consensus,
        },
        consensus: match c.consensus {
            scenario::Consensus::DelayRobust => ConsensusForm::DelayRobust,
            scenario::Consensus::Reconstructed => ConsensusForm::Reconstructed,
        },
        crab: match c.crab {
            scenario::Crab::Ilos => CrabMode::Ilos,
            scenario::Crab::None => CrabMode::None,
        },
        neighbor_timeout_s: c.neighbor_timeout_s,
        consensus_bound_m: c.consensus_bound_m,
        heartbeat_s: c.heartbeat_s,
        feedforward: match c.feedforward {
            scenario::Feedforward::Nominal => Feedforward::Nominal,
            scenario::Feedforward::None => Feedforward::None,
        },
        gains: ControlGains {
            k: c.k,
            k_s: c.k_s,
            k_r: c.k_r,
            epsilon: c.epsilon,
            gamma_w: c.gamma_w,
            sigma_w: c.sigma_w,
            gamma_lambda: c.gamma_lambda,
            sigma_lambda: c.sigma_lambda,
            lambda_min: c.lambda_min,
            lambda_deadzone: c.lambda_deadzone,
            rbf_neurons: c.rbf_neurons as usize,
            rbf_width: c.rbf_width,
        },
        nominal_model_error: v.nominal_model_error,
        tau_max: v.tau_max.clone(),
        trigger: match t.kind {
            TriggerKind::Dynamic => TriggerRule::Dynamic {
                alpha: t.alpha,
                beta: t.beta,
                gamma: t.gamma,
                sigma0: t.sigma0,
                sigma_min: t.sigma_min,
            },
            TriggerKind::Static => TriggerRule::Static {
                threshold: t.threshold,
            },
            TriggerKind::Periodic => TriggerRule::Periodic {
                period_ticks: period_ticks(t.period_s, dt),
            },
        },
        hold: match t.hold {
            scenario::Hold::Zoh => Hold::Zoh,
            scenario::Hold::Predictive => Hold::Predictive,
            scenario::Hold::Formation => Hold::Formation,
        },
        trigger_weights: t.weights,
    }
}
