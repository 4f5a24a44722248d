//! The phases on a small hand-built plan: the leader, a DAFTC USV follower (id 1) and an
//! open-loop USV (id 2) driven at τ = (10, 0, 0).

use shoal_agents::{
    Agent, AgentSpec, ConsensusForm, ControlGains, CrabMode, Feedforward, FollowerConfig,
    LeaderPath, ReferenceMode, TriggerRule,
};
use shoal_channel::{ChannelConfig, ChannelCore, ChannelNode, Medium, addressed_to};
use shoal_plant::{PlantConfig, PlantCore, PlantVehicle};
use shoal_protocol::time::tick_time;
use shoal_protocol::{
    AgentTelemetry, Delivery, Dof6, Event, EventKind, FaultAction, FaultSchedule, Hold,
    LeaderEstimate, ScheduledFault, StateSample, TELEMETRY_NONE, VehicleKind, VehicleRecord,
    VehicleState,
};

use super::{Admission, AgentPhase, ChannelPhase, PlantPhase, alive_until};
use crate::lockstep::Lockstep;
use crate::plan::RunPlan;
use crate::roster::{Member, Role, Roster};

const DT: f64 = 0.01;
/// The open-loop vehicle's command.
const PUSH: Dof6 = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0];

fn path() -> LeaderPath {
    LeaderPath::Line {
        speed_mps: 1.0,
        heading_rad: 0.0,
        start_ned_m: [0.0; 3],
    }
}

fn follower() -> FollowerConfig {
    FollowerConfig {
        id: 1,
        dt: DT,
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
    }
}

/// The plan of `ticks` ticks with `faults` in all three of its schedules, as the scenario layer
/// builds it.
fn plan(ticks: u64, faults: Vec<ScheduledFault>) -> RunPlan {
    let schedule = FaultSchedule { faults };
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
    let node = |id: u32| ChannelNode {
        id,
        medium: Medium::Surface,
    };
    RunPlan {
        name: "phases".into(),
        seed: 7,
        dt: DT,
        duration_s: ticks as f64 * DT,
        ticks,
        record_every: 1,
        window_s: [0.0, ticks as f64 * DT],
        roster: Roster {
            members: vec![
                member(0, "leader", Role::Leader),
                member(1, "USV 1", Role::Daftc),
                member(2, "USV 2", Role::OpenLoop),
            ],
        },
        leader_path: path(),
        leader_period_s: 0.1,
        plant: PlantConfig {
            dt: DT,
            current_ned_mps: [0.0; 3],
            vehicles: vec![vehicle(1), vehicle(2)],
            faults: schedule.clone(),
        },
        channel: ChannelConfig {
            dt: DT,
            seed: 7,
            nodes: vec![node(0), node(1)],
            edges: None,
            p_link: 1.0,
            switch_every: 1,
            enforce_spanning_tree: true,
            radio_s: [0.1, 0.3],
            acoustic_s: [0.8, 1.2],
            max_rate: 0.5,
            faults: schedule.clone(),
        },
        agents: vec![
            AgentSpec::Leader {
                path: path(),
                dt: DT,
                period_ticks: 10,
            },
            AgentSpec::Follower(Box::new(follower())),
            AgentSpec::OpenLoop {
                id: 2,
                schedule: vec![(0, PUSH)],
            },
        ],
        schedule,
    }
}

fn fault(index: usize, start: u64, end: Option<u64>, action: FaultAction) -> ScheduledFault {
    ScheduledFault {
        index,
        at_s: tick_time(start, DT),
        until_s: end.map(|e| tick_time(e, DT)),
        start_tick: start,
        end_tick: end,
        action,
    }
}

fn crash(index: usize, vehicle: u32, start: u64, end: Option<u64>) -> ScheduledFault {
    fault(index, start, end, FaultAction::AgentCrash { vehicle })
}

fn restart(index: usize, vehicle: u32, start: u64) -> ScheduledFault {
    fault(index, start, None, FaultAction::AgentRestart { vehicle })
}

fn leader_sample(seq: u64, t: f64) -> StateSample {
    StateSample {
        sender: 0,
        hold: Hold::Formation as u32,
        seq,
        t_sent: t,
        eta: [t, 0.0, 0.0, 0.0, 0.0, 0.0],
        eta_dot: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        leader: LeaderEstimate::NONE,
    }
}

// ---------------------------------------------------------------------------------------------
// The plant phase

#[test]
fn records_carry_the_state_at_tk_the_command_and_the_actuator_output_of_the_step() {
    // Vehicle 2's surge thruster gives half of its command from tick 0.
    let half = FaultAction::Effectiveness {
        vehicle: 2,
        actuator: 0,
        value: 0.5,
    };
    let p = plan(10, vec![fault(0, 0, None, half)]);
    let mut plant = PlantPhase::new(p.plant.clone()).unwrap();
    let telemetry = AgentTelemetry {
        kind: 2,
        sigma: 0.25,
        ..AgentTelemetry::NONE
    };
    let at_t0: Vec<VehicleState> = plant.states().to_vec();
    plant.begin(0);
    let tau1 = [3.0, 0.0, 0.5, 0.0, 0.0, 0.0];
    assert_eq!(plant.admit(1, 0, &tau1, &telemetry), Admission::Admitted);
    assert_eq!(
        plant.admit(2, 0, &PUSH, &AgentTelemetry::NONE),
        Admission::Admitted
    );
    let records = plant.step(&mut ()).unwrap().to_vec();
    assert_eq!(plant.tick(), 1);
    assert_eq!(records.len(), 2);
    for (r, s) in records.iter().zip(&at_t0) {
        assert_eq!(r.state, *s, "the state at t_0, not at t_1");
    }
    assert_eq!(records[0].tau, tau1);
    assert_eq!(
        records[0].tau_act, tau1,
        "a healthy vehicle's τ_act is its τ"
    );
    assert_eq!(records[0].telemetry, telemetry);
    assert_eq!(records[1].tau, PUSH);
    assert_eq!(records[1].tau_act, [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // The step moved the vehicles: the states are at t_1 now.
    assert!(plant.states()[1].nu[0] > 0.0);
    assert_ne!(plant.states()[1], at_t0[1]);

    // The closing records: the states at t_1 and nothing else.
    let after: Vec<VehicleState> = plant.states().to_vec();
    let last = plant.final_records();
    assert_eq!(last.len(), 2);
    for (r, s) in last.iter().zip(&after) {
        assert_eq!(r.state, *s);
        assert_eq!((r.tau, r.tau_act), ([0.0; 6], [0.0; 6]));
        assert_eq!(r.telemetry, AgentTelemetry::NONE);
    }
}

#[test]
fn a_crashed_agents_vehicle_holds_zero_tau_and_no_telemetry() {
    let p = plan(10, vec![crash(0, 2, 1, Some(3))]);
    let mut plant = PlantPhase::new(p.plant.clone()).unwrap();
    let mut tau_of_2 = Vec::new();
    for k in 0..4 {
        plant.begin(k);
        let expected: Vec<u32> = plant.lacking().collect();
        let admitted = plant.admit(2, k, &PUSH, &AgentTelemetry::NONE);
        plant.admit(1, k, &[1.0; 6], &AgentTelemetry::NONE);
        let records = plant.step(&mut ()).unwrap();
        tau_of_2.push((expected, admitted, records[1].tau, records[1].tau_act));
    }
    let zero = [0.0; 6];
    assert_eq!(
        tau_of_2,
        [
            (vec![1, 2], Admission::Admitted, PUSH, PUSH),
            // Down at ticks 1 and 2: its command (a leftover) is not taken.
            (vec![1], Admission::Stale, zero, zero),
            (vec![1], Admission::Stale, zero, zero),
            (vec![1, 2], Admission::Admitted, PUSH, PUSH),
        ]
    );
}

#[test]
fn a_vehicle_not_heard_from_holds_zero_tau_and_is_named_lacking() {
    let p = plan(10, Vec::new());
    let mut plant = PlantPhase::new(p.plant.clone()).unwrap();
    plant.begin(0);
    assert_eq!(plant.missing(), 2);
    assert_eq!(
        plant.admit(2, 1, &PUSH, &AgentTelemetry::NONE),
        Admission::Early
    );
    assert_eq!(
        plant.admit(7, 0, &PUSH, &AgentTelemetry::NONE),
        Admission::Stale
    );
    assert_eq!(plant.missing(), 2);
    assert_eq!(
        plant.admit(2, 0, &PUSH, &AgentTelemetry::NONE),
        Admission::Admitted
    );
    assert_eq!(
        plant.admit(2, 0, &[1.0; 6], &AgentTelemetry::NONE),
        Admission::Repeated
    );
    assert_eq!(plant.missing(), 1);
    assert_eq!(plant.lacking().collect::<Vec<_>>(), [1]);
    let records = plant.step(&mut ()).unwrap();
    assert_eq!(records[0].tau, [0.0; 6], "vehicle 1 sent nothing");
    assert_eq!(
        records[1].tau, PUSH,
        "the repeat did not overwrite the command"
    );
    // A command of tick 0 is stale at tick 1.
    plant.begin(1);
    assert_eq!(
        plant.admit(1, 0, &PUSH, &AgentTelemetry::NONE),
        Admission::Stale
    );
    assert_eq!(plant.missing(), 2);
}

#[test]
fn live_faults_change_whose_commands_are_expected_and_what_the_actuators_give() {
    let p = plan(10, Vec::new());
    let mut plant = PlantPhase::new(p.plant.clone()).unwrap();
    // Tick 0 is stepped before the faults come.
    plant.begin(0);
    assert_eq!(plant.missing(), 2);
    plant.admit(2, 0, &PUSH, &AgentTelemetry::NONE);
    assert_eq!(plant.step(&mut ()).unwrap()[1].tau_act, PUSH);
    plant.add_fault(crash(0, 1, 2, None)).unwrap();
    let stuck = FaultAction::Stuck {
        vehicle: 2,
        actuator: 0,
        value: -4.0,
    };
    plant.add_fault(fault(1, 2, None, stuck)).unwrap();
    let bad = FaultAction::Bias {
        vehicle: 9,
        actuator: 0,
        value: 1.0,
    };
    assert!(plant.add_fault(fault(2, 2, None, bad)).is_err());
    for k in 1..4 {
        plant.begin(k);
        assert_eq!(plant.missing(), if k < 2 { 2 } else { 1 }, "tick {k}");
        plant.admit(2, k, &PUSH, &AgentTelemetry::NONE);
        let r = plant.step(&mut ()).unwrap();
        let want = if k < 2 { PUSH[0] } else { -4.0 };
        assert_eq!(r[1].tau_act[0], want, "tick {k}");
    }
}

#[test]
fn the_probe_brackets_the_integration_alone() {
    #[derive(Default)]
    struct Seen(Vec<(bool, super::Phase, usize)>);
    struct Tap<'a>(&'a mut Seen, usize);
    impl super::Probe for Tap<'_> {
        fn enter(&mut self, phase: super::Phase) {
            self.0.0.push((true, phase, self.1));
        }
        fn leave(&mut self, phase: super::Phase) {
            self.0.0.push((false, phase, self.1));
        }
    }
    let p = plan(10, Vec::new());
    let mut plant = PlantPhase::new(p.plant.clone()).unwrap();
    let mut seen = Seen::default();
    plant.begin(0);
    plant.step(&mut Tap(&mut seen, 0)).unwrap();
    assert_eq!(
        seen.0,
        [
            (true, super::Phase::Plant, 0),
            (false, super::Phase::Plant, 0)
        ]
    );
}

// ---------------------------------------------------------------------------------------------
// The agent phase

#[test]
fn a_restarted_agent_is_a_fresh_one() {
    // The leader broadcasts every 10 ticks with the next sequence number; down 25..40.
    let schedule = FaultSchedule {
        faults: vec![crash(0, 0, 25, Some(40))],
    };
    let p = plan(100, schedule.faults.clone());
    let mut restarted = AgentPhase::new(p.agents[0].clone(), None);
    let mut never_down = AgentPhase::new(p.agents[0].clone(), None);
    let mut seqs = Vec::new();
    for k in 0..60 {
        let alive = restarted.begin(&schedule, k);
        assert_eq!(alive, !(25..40).contains(&k), "tick {k}");
        assert_eq!(restarted.is_alive(), alive);
        let out = restarted.step(k, None, &[]).unwrap();
        let other = never_down.step(k, None, &[]).unwrap();
        if let Some(s) = out.sample {
            seqs.push((k, s.seq, other.sample.map(|o| o.seq)));
        }
    }
    // Fresh at tick 40: its first broadcast has sequence number 0 again.
    assert_eq!(
        seqs,
        [
            (0, 0, Some(0)),
            (10, 1, Some(1)),
            (20, 2, Some(2)),
            (40, 0, Some(4)),
            (50, 1, Some(5))
        ]
    );
}

#[test]
fn a_down_agent_emits_zero_tau_no_sample_and_no_telemetry() {
    let p = plan(100, Vec::new());
    let mut agent = AgentPhase::new(p.agents[2].clone(), Some(1));
    assert_eq!((agent.id(), agent.vehicle_slot()), (2, Some(1)));
    assert_eq!(agent.step(0, None, &[]).unwrap().tau, PUSH);
    assert!(!agent.set_alive(false));
    let out = agent.step(1, None, &[]).unwrap();
    assert_eq!(out.tau, [0.0; 6]);
    assert!(out.sample.is_none());
    assert_eq!(out.telemetry.kind, TELEMETRY_NONE);
    assert!(agent.set_alive(true));
    assert_eq!(agent.step(2, None, &[]).unwrap().tau, PUSH);
}

#[test]
fn an_agents_own_state_is_its_vehicles_slot() {
    let p = plan(10, Vec::new());
    let plant = PlantPhase::new(p.plant.clone()).unwrap();
    let leader = AgentPhase::new(p.agents[0].clone(), None);
    let open = AgentPhase::new(p.agents[2].clone(), p.vehicle_slot(2));
    assert!(leader.own_state(plant.states()).is_none());
    assert_eq!(open.own_state(plant.states()), Some(&plant.states()[1]));
    assert_eq!(open.own_state(plant.states()).unwrap().eta[0], -20.0);
}

#[test]
fn alive_until_is_the_first_tick_the_schedule_has_the_agent_down() {
    let schedule = FaultSchedule {
        faults: vec![
            crash(0, 3, 10, Some(20)),
            crash(1, 3, 50, None),
            restart(2, 3, 70),
            crash(3, 4, 5, None),
        ],
    };
    let ticks = 100;
    assert_eq!(alive_until(&schedule, 3, 0, ticks), 10);
    assert_eq!(alive_until(&schedule, 3, 20, ticks), 50);
    assert_eq!(alive_until(&schedule, 3, 70, ticks), ticks);
    assert_eq!(alive_until(&schedule, 4, 0, ticks), 5);
    assert_eq!(alive_until(&schedule, 1, 0, ticks), ticks);
    // Against the schedule tick by tick: alive on start..stop, down at stop (or stop = K).
    for id in [1, 3, 4] {
        for start in (0..ticks).filter(|&k| schedule.agent_alive(id, k)) {
            let stop = alive_until(&schedule, id, start, ticks);
            assert!(
                (start..stop).all(|k| schedule.agent_alive(id, k)),
                "{id} {start}"
            );
            assert!(
                stop == ticks || !schedule.agent_alive(id, stop),
                "{id} {start}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The channel phase

#[test]
fn a_sample_is_delivered_at_the_first_tick_at_or_after_its_arrival_never_before_its_delay() {
    let p = plan(100, Vec::new());
    let mut channel = ChannelPhase::new(p.channel.clone()).unwrap();
    let mut got: Vec<(u64, Delivery)> = Vec::new();
    for k in 0..60 {
        channel.deliver(k);
        for d in channel.deliveries() {
            got.push((k, *d));
        }
        assert_eq!(
            channel.deliveries(),
            channel.addressed_to(1),
            "only 1 receives"
        );
        if k == 3 {
            let s = leader_sample(0, tick_time(k, DT));
            assert_eq!(channel.admit(0, k, Some(&s)), Admission::Admitted);
        } else {
            assert_eq!(channel.admit(0, k, None), Admission::Admitted);
        }
        channel.send();
    }
    assert_eq!(got.len(), 1, "{got:?}");
    let (k, d) = got[0];
    assert_eq!((d.from, d.to, d.sample.seq), (0, 1, 0));
    let sent = tick_time(3, DT);
    // The radio delay is in [0.1, 0.3] s.
    assert!(d.arrival_t >= sent + 0.1 - 1e-12 && d.arrival_t <= sent + 0.3 + 1e-12);
    assert!(
        tick_time(k, DT) >= d.arrival_t,
        "delivered at {k} before its arrival"
    );
    assert!(
        tick_time(k - 1, DT) < d.arrival_t,
        "not delivered at the first tick"
    );
    assert!(k >= 3 + 10, "tick {k}: before the shortest delay");
}

#[test]
fn the_channel_collects_the_samples_of_the_graph_nodes_that_run() {
    // Follower 1 is down from tick 2 on.
    let p = plan(100, vec![crash(0, 1, 2, None)]);
    let mut channel = ChannelPhase::new(p.channel.clone()).unwrap();
    channel.deliver(0);
    assert!(channel.alive(0) && channel.alive(1) && !channel.alive(2));
    assert_eq!(channel.missing(), 2);
    assert_eq!(channel.admit(0, 1, None), Admission::Early);
    assert_eq!(
        channel.admit(2, 0, None),
        Admission::Stale,
        "not a graph node"
    );
    assert_eq!(channel.admit(1, 0, None), Admission::Admitted);
    assert_eq!(channel.admit(1, 0, None), Admission::Repeated);
    assert_eq!(channel.lacking().collect::<Vec<_>>(), [0]);
    assert_eq!(channel.admit(0, 0, None), Admission::Admitted);
    assert_eq!(channel.missing(), 0);
    channel.send();
    channel.deliver(1);
    assert_eq!(
        channel.admit(0, 0, None),
        Admission::Stale,
        "a leftover of tick 0"
    );
    channel.send();
    channel.deliver(2);
    assert!(!channel.alive(1));
    assert_eq!(channel.missing(), 1);
    assert_eq!(channel.lacking().collect::<Vec<_>>(), [0]);
    assert_eq!(
        channel.admit(1, 2, None),
        Admission::Stale,
        "its agent is down"
    );
}

#[test]
fn pushed_samples_go_out_with_the_next_send_and_only_then() {
    let p = plan(100, Vec::new());
    let mut channel = ChannelPhase::new(p.channel.clone()).unwrap();
    // Pushed before the tick is delivered, as the channel bench does.
    channel.push(leader_sample(0, 0.0));
    channel.deliver(0);
    channel.send();
    assert_eq!(channel.core().counters().samples, 1);
    assert_eq!(channel.core().queued(), 1);
    for k in 1..5 {
        channel.deliver(k);
        channel.send();
    }
    assert_eq!(channel.core().counters().samples, 1, "sent once");
    // Delivered, the copy shows in the tick's events.
    let mut delivered_at = None;
    for k in 5..40 {
        channel.deliver(k);
        if channel
            .events()
            .iter()
            .any(|e| e.kind == EventKind::Delivery as u32)
        {
            delivered_at = Some(k);
            assert_eq!(channel.deliveries().len(), 1);
        }
        channel.send();
    }
    assert!(delivered_at.is_some_and(|k| k >= 10));
}

#[test]
fn a_live_fault_on_the_channel_acts_from_its_start_tick() {
    let p = plan(100, Vec::new());
    let mut channel = ChannelPhase::new(p.channel.clone()).unwrap();
    channel.deliver(0);
    channel.send();
    let down = FaultAction::LinkDown { from: 0, to: 1 };
    assert!(
        channel.add_fault(fault(0, 0, None, down)).is_err(),
        "in the past"
    );
    channel.add_fault(fault(0, 1, None, down)).unwrap();
    channel.add_fault(crash(1, 1, 3, None)).unwrap();
    channel.deliver(1);
    channel.admit(0, 1, Some(&leader_sample(0, tick_time(1, DT))));
    channel.send();
    // The copy to 1 was lost on its downed link: made, not queued, never delivered.
    let c = channel.core().counters();
    assert_eq!((c.copies, c.deliveries, channel.core().queued()), (1, 0, 0));
    channel.send_tick_check(2, true);
    channel.send_tick_check(3, false);
}

impl ChannelPhase {
    /// Deliver tick k and check whether node 1 is expected at it.
    fn send_tick_check(&mut self, k: u64, one_alive: bool) {
        self.deliver(k);
        assert_eq!(self.alive(1), one_alive, "tick {k}");
        assert_eq!(self.missing(), 1 + one_alive as usize, "tick {k}");
        self.send();
    }
}

// ---------------------------------------------------------------------------------------------
// The phases composed

/// Everything a run produced, tick by tick.
#[derive(Debug)]
struct Trace {
    records: Vec<Vec<VehicleRecord>>,
    events: Vec<Vec<Event>>,
    final_states: Vec<VehicleState>,
    digest: [u8; 32],
}

fn lockstep_trace(p: &RunPlan) -> Trace {
    let mut cores = Lockstep::new(p).unwrap();
    let mut t = Trace {
        records: Vec::new(),
        events: Vec::new(),
        final_states: Vec::new(),
        digest: [0; 32],
    };
    for k in 0..p.ticks {
        let out = cores.step(k, &mut ()).unwrap();
        t.records.push(out.records.to_vec());
        t.events.push(out.events.to_vec());
    }
    t.final_states = cores.states().to_vec();
    t.digest = cores.channel_digest();
    t
}

/// The tick of docs/design.md §3 on the cores themselves, as the one loop stepped them before it
/// was made of phases: the reference the phases must reproduce.
fn cores_trace(p: &RunPlan) -> Trace {
    let mut plant = PlantCore::new(p.plant.clone()).unwrap();
    let mut channel = ChannelCore::new(p.channel.clone()).unwrap();
    let mut agents: Vec<Option<Agent>> = p.agents.iter().map(|a| Some(a.build())).collect();
    let n = plant.states().len();
    let (mut commands, mut tau_act) = (vec![[0.0; 6]; n], vec![[0.0; 6]; n]);
    let mut telemetry = vec![AgentTelemetry::NONE; n];
    let mut t = Trace {
        records: Vec::new(),
        events: Vec::new(),
        final_states: Vec::new(),
        digest: [0; 32],
    };
    for k in 0..p.ticks {
        let (mut events, mut deliveries, mut samples) = (Vec::new(), Vec::new(), Vec::new());
        channel.begin_tick(k, &mut events);
        channel.deliver(k, &mut deliveries, &mut events);
        for (spec, slot) in p.agents.iter().zip(agents.iter_mut()) {
            let id = spec.id();
            if !p.schedule.agent_alive(id, k) {
                *slot = None;
            } else if slot.is_none() {
                *slot = Some(spec.build());
            }
            let vehicle = p.vehicle_slot(id);
            let Some(agent) = slot.as_mut() else {
                if let Some(v) = vehicle {
                    commands[v] = [0.0; 6];
                    telemetry[v] = AgentTelemetry::NONE;
                }
                continue;
            };
            let own = vehicle.map(|v| plant.states()[v]);
            let out = agent
                .step(k, own.as_ref(), addressed_to(&deliveries, id))
                .unwrap();
            samples.extend(out.sample);
            if let Some(v) = vehicle {
                commands[v] = out.tau;
                telemetry[v] = out.telemetry;
            }
        }
        channel.send(k, &samples, &mut events);
        let mut records: Vec<VehicleRecord> = (0..n)
            .map(|v| VehicleRecord {
                state: plant.states()[v],
                tau: commands[v],
                tau_act: [0.0; 6],
                telemetry: telemetry[v],
            })
            .collect();
        plant.step(&commands, &mut tau_act).unwrap();
        for (r, a) in records.iter_mut().zip(&tau_act) {
            r.tau_act = *a;
        }
        t.records.push(records);
        t.events.push(events);
    }
    t.final_states = plant.states().to_vec();
    t.digest = channel.digest();
    t
}

#[test]
fn the_lockstep_of_phases_steps_the_cores_exactly_as_the_tick_says() {
    let faults = vec![
        // The follower down 60..80 (then a fresh one), the open-loop vehicle from 150 until its
        // restart at 170, a link fault and an actuator fault on top.
        crash(0, 1, 60, Some(80)),
        crash(1, 2, 150, None),
        restart(2, 2, 170),
        fault(3, 100, Some(120), FaultAction::LinkDown { from: 0, to: 1 }),
        fault(
            4,
            30,
            None,
            FaultAction::Effectiveness {
                vehicle: 1,
                actuator: 0,
                value: 0.6,
            },
        ),
    ];
    let p = plan(300, faults);
    let phases = lockstep_trace(&p);
    let cores = cores_trace(&p);
    assert_eq!(phases.records.len(), 300);
    for k in 0..300 {
        assert_eq!(phases.records[k], cores.records[k], "records of tick {k}");
        // Events hold NaN for fields they do not use: compare what they print.
        let (a, b) = (&phases.events[k], &cores.events[k]);
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "events of tick {k}");
    }
    assert_eq!(phases.final_states, cores.final_states);
    assert_eq!(phases.digest, cores.digest);

    // What the schedule says shows in the records: the follower heard the leader and ran its
    // control law before its crash, held τ = 0 and no telemetry while down.
    let follower = |k: usize| phases.records[k][0];
    assert_ne!(follower(59).telemetry.kind, TELEMETRY_NONE);
    assert_ne!(follower(59).tau, [0.0; 6]);
    for k in 60..80 {
        assert_eq!(follower(k).tau, [0.0; 6], "tick {k}");
        assert_eq!(follower(k).telemetry, AgentTelemetry::NONE, "tick {k}");
    }
    assert_ne!(
        follower(80).telemetry.kind,
        TELEMETRY_NONE,
        "restarted at 80"
    );
    let open = |k: usize| phases.records[k][1].tau;
    assert_eq!(
        (open(149), open(150), open(169), open(170)),
        (PUSH, [0.0; 6], [0.0; 6], PUSH)
    );
}

#[test]
fn the_reference_loop_tells_a_different_schedule_apart() {
    // The comparison above can fail: the same plan without the crashes gives other records.
    let with = plan(100, vec![crash(0, 1, 20, Some(40))]);
    let without = plan(100, Vec::new());
    let a = lockstep_trace(&with);
    let b = cores_trace(&without);
    assert_eq!(a.records[19], b.records[19]);
    assert_ne!(a.records[20], b.records[20]);
    assert_ne!(a.final_states, b.final_states);
}

#[test]
fn the_lockstep_probes_the_channel_each_live_agent_and_the_plant_in_tick_order() {
    use super::{Phase, Probe};
    struct Log(Vec<(bool, Phase)>);
    impl Probe for Log {
        fn enter(&mut self, phase: Phase) {
            self.0.push((true, phase));
        }
        fn leave(&mut self, phase: Phase) {
            self.0.push((false, phase));
        }
    }
    // The open-loop vehicle's agent is down at tick 1.
    let p = plan(10, vec![crash(0, 2, 1, Some(2))]);
    let mut cores = Lockstep::new(&p).unwrap();
    let around = |phase| [(true, phase), (false, phase)];
    for (k, agents) in [(0u64, 3), (1, 2), (2, 3)] {
        let mut log = Log(Vec::new());
        cores.step(k, &mut log).unwrap();
        let mut want = around(Phase::Channel).to_vec();
        for _ in 0..agents {
            want.extend(around(Phase::Agent));
        }
        want.extend(around(Phase::Channel));
        want.extend(around(Phase::Plant));
        assert_eq!(log.0, want, "tick {k}");
    }
}
