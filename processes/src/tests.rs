//! A small hand-built plan for the unit tests (the scenario layer that builds real plans sits
//! above this crate).

use shoal_agents::{
    AgentSpec, ConsensusForm, ControlGains, CrabMode, Feedforward, FollowerConfig, LeaderPath,
    ReferenceMode, TriggerRule,
};
use shoal_channel::{ChannelConfig, ChannelNode, Medium};
use shoal_engine::{Member, Role, Roster, RunPlan};
use shoal_plant::{PlantConfig, PlantVehicle};
use shoal_protocol::{FaultSchedule, Hold, VehicleKind};

/// The leader, one DAFTC USV follower (id 1) and one open-loop USV (id 2), 1 s at dt 0.01.
pub(crate) fn small_plan() -> RunPlan {
    let dt = 0.01;
    let member = |id: u32, name: &str, role: Role| Member {
        id,
        name: name.into(),
        kind: VehicleKind::Usv,
        role,
        offset_ned_m: Some([-10.0 * id as f64, 0.0, 0.0]),
        tau_max: None,
    };
    let vehicle = |id: u32| PlantVehicle {
        id,
        kind: VehicleKind::Usv,
        buoyancy_ratio: 1.0,
        eta0: [-10.0 * id as f64, 0.0, 0.0, 0.0, 0.0, 0.0],
        nu0: [0.0; 6],
        tau_max: None,
    };
    let path = LeaderPath::Line {
        speed_mps: 1.0,
        heading_rad: 0.0,
        start_ned_m: [0.0; 3],
    };
    let follower = FollowerConfig {
        id: 1,
        dt,
        kind: VehicleKind::Usv,
        offset_ned_m: [-10.0, 0.0, 0.0],
        offsets: vec![(0, [0.0; 3]), (1, [-10.0, 0.0, 0.0])],
        reference: ReferenceMode::Leader,
        consensus: ConsensusForm::DelayRobust,
        crab: CrabMode::Ilos,
        neighbor_timeout_s: 5.0,
        consensus_bound_m: 5.0,
        heartbeat_s: 2.5,
        feedforward: Feedforward::Nominal,
        gains: ControlGains::PAPER,
        nominal_model_error: 0.0,
        tau_max: None,
        trigger: TriggerRule::Periodic { period_ticks: 10 },
        hold: Hold::Zoh,
        trigger_weights: [1.0; 12],
    };
    RunPlan {
        name: "small".into(),
        seed: 1,
        dt,
        duration_s: 1.0,
        ticks: 100,
        record_every: 1,
        window_s: [0.0, 1.0],
        roster: Roster {
            members: vec![
                member(0, "leader", Role::Leader),
                member(1, "USV 1", Role::Daftc),
                member(2, "USV 2", Role::OpenLoop),
            ],
        },
        leader_path: path.clone(),
        leader_period_s: 0.1,
        plant: PlantConfig {
            dt,
            current_ned_mps: [0.0; 3],
            vehicles: vec![vehicle(1), vehicle(2)],
            faults: FaultSchedule::default(),
        },
        channel: ChannelConfig {
            dt,
            seed: 1,
            nodes: vec![
                ChannelNode {
                    id: 0,
                    medium: Medium::Surface,
                },
                ChannelNode {
                    id: 1,
                    medium: Medium::Surface,
                },
            ],
            edges: None,
            p_link: 1.0,
            switch_every: 1,
            enforce_spanning_tree: true,
            radio_s: [0.1, 0.3],
            acoustic_s: [0.8, 1.2],
            max_rate: 0.5,
            faults: FaultSchedule::default(),
        },
        agents: vec![
            AgentSpec::Leader {
                path,
                dt,
                period_ticks: 10,
            },
            AgentSpec::Follower(Box::new(follower)),
            AgentSpec::OpenLoop {
                id: 2,
                schedule: vec![(0, [10.0, 0.0, 0.0, 0.0, 0.0, 0.0])],
            },
        ],
        schedule: FaultSchedule::default(),
    }
}
