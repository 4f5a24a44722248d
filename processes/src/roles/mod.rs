//! The hidden role subcommands (`shoal plant|channel|agent … --run ID`): receive the start-up
//! message, pin, open the run's iceoryx2 node and run the crate's process shell. Every failure
//! is one `error:` line on stderr (the orchestrator quotes it) and exit 3; a role started by hand
//! exits 2 within a second.

use std::time::Duration;

pub(crate) mod agent;
mod channel;
mod plant;

use agent::{AgentEnd, AgentNodeArgs};
use channel::ChannelNodeArgs;
use plant::PlantNodeArgs;

use crate::control::{ChildInit, ChildRole, OrchestratorGone, receive_init};
use crate::registry::{iox_prefix, iox_root};
use crate::supervisor::layout_of;
use iceoryx2::prelude::Node;
use shoal_engine::RunPlan;
use shoal_transport::ipc;
use shoal_transport::ipc::Svc;
use shoal_transport::wait::WaitStrategy;

/// Backstop of every wait once the run is going. Liveness is the supervisor's: it names a
/// stopped or silent process within about 2 s and lets a starved one go slowly (up to a minute
/// without a tick), so a child gives up on its own only if the supervisor cannot judge.
const WAIT_DEADLINE: Duration = Duration::from_secs(90);
/// The time slice every child asks the scheduler for. Beside CPU hogs a woken lockstep process
/// otherwise waits out a hog's default slice (1.4 ms on two CPUs) at every hop: measured in one
/// `shoal bench lockstep --load 2` each, the paper mission in the process engine ran at 355
/// ticks/s loaded with the default slice and 2 015 with this one, for a quiet cost within the
/// noise (medians of 5 quiet runs 21 437 against 20 756 ticks/s). 100 µs is the kernel's floor.
const LOCKSTEP_SLICE: Duration = Duration::from_micros(100);
/// Overrides LOCKSTEP_SLICE, in µs (0: keep the kernel's default), to measure the difference.
const SLICE_VAR: &str = "SHOAL_SLICE_US";

fn lockstep_slice() -> Option<Duration> {
    let slice = match std::env::var(SLICE_VAR)
        .ok()
        .and_then(|v| v.trim().parse().ok())
    {
        Some(us) => Duration::from_micros(us),
        None => LOCKSTEP_SLICE,
    };
    (!slice.is_zero()).then_some(slice)
}

/// The test hook that mutes one agent: `SHOAL_TEST_MUTE_AGENT=<agent id>:<tick>`.
const MUTE_HOOK: &str = "SHOAL_TEST_MUTE_AGENT";

/// The tick at which agent `id` goes silent under the mute test hook, if it is set for it.
fn mute_tick(id: u32) -> Option<u64> {
    let value = std::env::var(MUTE_HOOK).ok()?;
    let (who, tick) = value.split_once(':')?;
    (who.trim().parse::<u32>().ok()? == id).then_some(())?;
    tick.trim().parse().ok()
}
/// The first wait also covers every other process's start-up (seconds for 100 agents).
const STARTUP_DEADLINE: Duration = Duration::from_secs(60);
/// How long `shoal agent --join` waits for a run it was given to show up in the registry.
const REGISTER_PATIENCE: Duration = Duration::from_secs(5);
/// How long an agent waits for the run's join service and its answer.
pub(crate) const JOIN_PATIENCE: Duration = Duration::from_secs(30);

/// What the agent shell runs, from a granted join.
pub(crate) fn agent_args(
    joined: &crate::join::Joined,
    wait: WaitStrategy,
    mute_at: Option<u64>,
) -> AgentNodeArgs {
    let r = &joined.reply;
    AgentNodeArgs {
        spec: joined.spec.clone(),
        stop_tick: r.stop_tick,
        vehicle_slot: Some(r.vehicle_slot as usize),
        sends_samples: r.sends_samples == 1,
        receives: r.receives == 1,
        start_tick: r.start_tick,
        ticks: r.ticks,
        deadline: WAIT_DEADLINE,
        startup_deadline: STARTUP_DEADLINE,
        wait,
        mute_at,
    }
}

/// Run the agent shell; after a scripted crash (or the mute hook) it stays until the run ends
/// or the orchestrator kills it.
fn run_agent(
    node: &Node<Svc>,
    args: AgentNodeArgs,
    abandoned: &dyn Fn() -> bool,
) -> Result<(), String> {
    match agent::run(node, args, abandoned) {
        Ok(end) if end != AgentEnd::Finished => {
            while !abandoned() {
                std::thread::sleep(Duration::from_millis(20));
            }
            Ok(())
        }
        Ok(_) => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

/// `shoal agent --join RUN_ID --vehicle NAME`: the built-in agent of one vehicle of a running
/// simulation, started by hand; it joins through the protocol (speaking `version`) exactly as
/// the orchestrator's own agents do. Returns the exit code: 0 done, 2 no such run or refused,
/// 3 failed.
pub fn join_main(run_id: &str, vehicle: &str, version: u32) -> u8 {
    // A run prints its id before it registers: give one that was just started a moment.
    let until = std::time::Instant::now() + REGISTER_PATIENCE;
    while crate::registry::find_live(run_id).is_none() {
        if std::time::Instant::now() >= until {
            eprintln!("error: no running simulation has the id {run_id:?} (shoal ps lists them)");
            return 2;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let (prefix, root) = (iox_prefix(run_id), iox_root(run_id));
    let node = match ipc::run_config(&prefix, &root)
        .and_then(|cfg| ipc::run_node(&cfg, &format!("joiner-{}", std::process::id())))
    {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: run {run_id}: {e}");
            return 3;
        }
    };
    let joined = match crate::join::join(&node, version, 0, vehicle, JOIN_PATIENCE) {
        Ok(j) => j,
        Err(e @ crate::join::JoinError::Refused(_)) => {
            eprintln!("error: {vehicle}: {e}");
            return 2;
        }
        Err(e) => {
            eprintln!("error: {vehicle}: {e}");
            return 3;
        }
    };
    eprintln!("{vehicle}: {}", joined.reply.message());
    // As the run's own children do: beside CPU hogs the default slice costs every hop.
    if let Some(slice) = lockstep_slice() {
        let _ = crate::affinity::request_slice(slice);
    }
    let args = agent_args(&joined, WaitStrategy::LOCKSTEP, None);
    match run_agent(&node, args, &|| joined.ended()) {
        Ok(()) => 0,
        Err(_) if joined.ended() => {
            eprintln!("error: {vehicle}: run {run_id} ended before this agent's last tick");
            3
        }
        Err(e) => {
            eprintln!("error: {vehicle}: {e}");
            3
        }
    }
}

/// Run the role `want` of run `run_id` (`role_name` is its subcommand, for messages); returns
/// the process exit code: 0 done, 2 started by hand or handed another role's start-up message,
/// 3 failed (with one `error:` line on stderr, unless the orchestrator is already gone).
pub fn main(role_name: &str, want: ChildRole, run_id: &str) -> u8 {
    let (init, gone) = match start_up(role_name, want, run_id) {
        Ok(x) => x,
        Err(code) => return code,
    };
    if let Some(cpu) = init.cpu {
        // Best effort: a refused affinity only costs speed.
        let _ = crate::affinity::pin_current_thread(cpu);
    }
    if let Some(slice) = lockstep_slice() {
        // Best effort as well: a kernel without the request keeps its default slice.
        let _ = crate::affinity::request_slice(slice);
    }
    let abandoned = || gone.is_gone();
    let (prefix, root) = (iox_prefix(run_id), iox_root(run_id));
    let node_name = match init.role {
        ChildRole::Plant => "plant".to_string(),
        ChildRole::Channel => "channel".to_string(),
        ChildRole::Agent { id } => format!("agent-{id}"),
    };
    let node = match ipc::run_config(&prefix, &root).and_then(|cfg| ipc::run_node(&cfg, &node_name))
    {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: {}: {e}", init.role.label());
            return 3;
        }
    };
    match run_role(&node, &init, &abandoned) {
        Ok(()) => 0,
        Err(_) if gone.is_gone() => 3,
        Err(e) => {
            eprintln!("error: {}: {e}", init.role.label());
            3
        }
    }
}

/// The start-up message, if it came and is for this role of this run; else the exit code
/// (after its `error:` line).
fn start_up(
    role_name: &str,
    want: ChildRole,
    run_id: &str,
) -> Result<(ChildInit, OrchestratorGone), u8> {
    let (init, gone) = match receive_init(role_name, Duration::from_secs(1)) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("error: {e}");
            return Err(2);
        }
    };
    if init.run_id != run_id || init.role != want {
        eprintln!(
            "error: start-up message for {} of run {} reached {} of run {run_id}",
            init.role.label(),
            init.run_id,
            want.label()
        );
        return Err(2);
    }
    Ok((init, gone))
}

/// The process shell of the role the start-up message gives.
fn run_role(
    node: &Node<Svc>,
    init: &ChildInit,
    abandoned: &dyn Fn() -> bool,
) -> Result<(), String> {
    let wait = init.wait;
    match (init.role, init.plan.as_ref()) {
        (ChildRole::Plant, Some(plan)) => plant::run(
            node,
            PlantNodeArgs {
                cfg: plan.plant.clone(),
                layout: layout_of(plan),
                ticks: plan.ticks,
                deadline: WAIT_DEADLINE,
                startup_deadline: STARTUP_DEADLINE,
                wait,
            },
            abandoned,
        )
        .map_err(|e| e.to_string()),
        (ChildRole::Channel, Some(plan)) => channel::run(
            node,
            ChannelNodeArgs {
                cfg: plan.channel.clone(),
                layout: layout_of(plan),
                ticks: plan.ticks,
                deadline: WAIT_DEADLINE,
                startup_deadline: STARTUP_DEADLINE,
                wait,
            },
            abandoned,
        )
        .map_err(|e| e.to_string()),
        (ChildRole::Agent { id: 0 }, Some(plan)) => run_leader(node, plan, init, abandoned),
        // A vehicle's agent joins the run like any agent from outside would.
        (ChildRole::Agent { id }, None) => {
            match crate::join::join(
                node,
                shoal_protocol::PROTOCOL_VERSION,
                id,
                "",
                JOIN_PATIENCE,
            ) {
                Err(e) => Err(e.to_string()),
                Ok(joined) => {
                    let args = agent_args(&joined, wait, mute_tick(id));
                    run_agent(node, args, &|| abandoned() || joined.ended())
                }
            }
        }
        (role, _) => Err(format!(
            "the start-up message for {} is malformed (plan {})",
            role.label(),
            if init.plan.is_some() {
                "given"
            } else {
                "missing"
            }
        )),
    }
}

/// The leader's agent, from the plan: the leader is not a vehicle and is never handed out by
/// a join.
fn run_leader(
    node: &Node<Svc>,
    plan: &RunPlan,
    init: &ChildInit,
    abandoned: &dyn Fn() -> bool,
) -> Result<(), String> {
    let Some(spec) = plan.agent(0).cloned() else {
        return Err("the plan has no leader".to_string());
    };
    let args = AgentNodeArgs {
        spec,
        stop_tick: crate::join::stop_tick(plan, 0, init.start_tick),
        vehicle_slot: None,
        sends_samples: true,
        receives: false,
        start_tick: init.start_tick,
        ticks: plan.ticks,
        deadline: WAIT_DEADLINE,
        startup_deadline: STARTUP_DEADLINE,
        wait: init.wait,
        mute_at: mute_tick(0),
    };
    run_agent(node, args, abandoned)
}
