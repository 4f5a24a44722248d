//! The join handshake (docs/protocol.md §6): the orchestrator's desk that hands a vehicle to the
//! agent process that asks for it, and the agent's side of the request. Every vehicle's agent
//! joins this way – the orchestrator's own children and agents started by hand or written in
//! another language alike – so the reply is all an agent is built from.

use crate::agent_wire::{JoinCodec, PathWire};
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::{Node, PortFactory};
use shoal_agents::AgentSpec;
use shoal_engine::RunPlan;
use shoal_engine::phases::alive_until;
use shoal_protocol::{PROTOCOL_VERSION, VehicleState};
use shoal_transport::join::{JOIN_ACCEPTED, JoinReply, JoinRequest};
use shoal_transport::names;

use shoal_transport::ipc::{IpcError, Svc, service_name};

/// Who may take a vehicle's seat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Holder {
    /// The orchestrator's own child with this pid.
    Child(u32),
    /// Anybody: the vehicle is driven from outside.
    Outside,
}

/// One vehicle agent the run waits for.
#[derive(Debug, Clone)]
pub(crate) struct Seat {
    /// The vehicle's node id.
    pub(crate) id: u32,
    /// Who may take it.
    pub(crate) holder: Holder,
    /// The tick its agent starts at (0, or an `agent_restart` tick).
    pub(crate) start_tick: u64,
    /// The pid that took it, once taken.
    pub(crate) taken_by: Option<u32>,
}

/// What the desk did with one request, for the orchestrator to say and act on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Verdict {
    /// The seat of vehicle `id` went to `pid`.
    Accepted { id: u32, pid: u32 },
    /// Refused with this message (also sent to the joiner).
    Refused { pid: u32, message: String },
}

/// The reply that hands vehicle `id` to its agent, or why there is none.
pub(crate) fn reply_for(
    plan: &RunPlan,
    id: u32,
    start_tick: u64,
    tick_timeout: Duration,
) -> Result<Box<JoinReply>, String> {
    let spec = plan
        .agent(id)
        .ok_or_else(|| format!("node {id} is not in the run"))?;
    let slot = plan
        .vehicle_slot(id)
        .ok_or_else(|| format!("node {id} is not a vehicle"))?;
    let vehicle = &plan.plant.vehicles[slot];
    let mut r = Box::new(JoinReply::EMPTY);
    r.status = JOIN_ACCEPTED;
    r.orchestrator_pid = std::process::id();
    r.dof = vehicle.kind.dof() as u32;
    spec.write_join(&mut r).map_err(|e| e.to_string())?;
    r.vehicle_id = id;
    r.vehicle_slot = slot as u32;
    r.sends_samples = plan.sends_samples(id) as u32;
    r.receives = plan.is_follower(id) as u32;
    r.start_tick = start_tick;
    r.stop_tick = stop_tick(plan, id, start_tick);
    r.ticks = plan.ticks;
    r.dt = plan.dt;
    r.tick_timeout_s = tick_timeout.as_secs_f64();
    r.leader_path = plan.leader_path.to_wire();
    r.leader_period_s = plan.leader_period_s;
    r.initial_state = VehicleState {
        id,
        dof: r.dof,
        eta: vehicle.eta0,
        nu: vehicle.nu0,
    };
    let welcome = format!(
        "joined run as {} (node {id}), ticks {start_tick}..{}",
        plan.roster.get(id).map_or("?", |m| m.name.as_str()),
        r.stop_tick
    );
    r.message_len = shoal_transport::lockstep::put_text(&mut r.message, &welcome);
    Ok(r)
}

/// The first tick at or after `start` at which the schedule has agent `id` down, or K (the
/// agent phase's [`alive_until`]).
pub(crate) fn stop_tick(plan: &RunPlan, id: u32, start: u64) -> u64 {
    alive_until(&plan.schedule, id, start, plan.ticks)
}

/// Decide a request against the seats (sans-IO): which seat it takes, or why not.
pub(crate) fn decide(plan: &RunPlan, seats: &[Seat], req: &JoinRequest) -> Result<usize, String> {
    if req.protocol_version != PROTOCOL_VERSION {
        return Err(format!(
            "protocol version {} is not this run's: it speaks version {PROTOCOL_VERSION}",
            req.protocol_version
        ));
    }
    let name = req.name();
    let member = if req.vehicle_id != 0 {
        plan.roster.get(req.vehicle_id)
    } else {
        plan.roster
            .members
            .iter()
            .find(|m| m.id != 0 && m.name == name)
    };
    let Some(member) = member.filter(|m| m.id != 0) else {
        let names: Vec<&str> = plan.roster.vehicles().map(|m| m.name.as_str()).collect();
        let asked = if req.vehicle_id != 0 {
            format!("node {}", req.vehicle_id)
        } else {
            format!("{name:?}")
        };
        return Err(format!(
            "no vehicle {asked} in this run (it has {})",
            names.join(", ")
        ));
    };
    let Some(i) = seats.iter().position(|s| s.id == member.id) else {
        return Err(format!("{} is not waiting for an agent now", member.name));
    };
    let seat = &seats[i];
    match seat.holder {
        Holder::Child(pid) if pid != req.pid => {
            return Err(format!(
                "{} is not driven from outside: the run starts its own agent for it (run it with \
                 --external {:?} to drive it yourself)",
                member.name, member.name
            ));
        }
        _ => {}
    }
    if let Some(pid) = seat.taken_by {
        return Err(format!("{} already has an agent (pid {pid})", member.name));
    }
    Ok(i)
}

type JoinServer = Server<Svc, JoinRequest, (), JoinReply, ()>;
type Accepted = ActiveRequest<Svc, JoinRequest, (), JoinReply, ()>;

/// The orchestrator's join desk: its server, the seats it still has, and the joins it granted
/// (kept for the life of the run: dropping them tells every agent the run is over).
pub(crate) struct JoinDesk {
    server: JoinServer,
    pub(crate) seats: Vec<Seat>,
    granted: Vec<(u32, Accepted)>,
    tick_timeout: Duration,
}

impl JoinDesk {
    pub(crate) fn open(
        services: &shoal_transport::ipc::RunServices,
        tick_timeout: Duration,
    ) -> Result<Self, IpcError> {
        let server = services
            .join
            .server_builder()
            // One reply per request: a loan of more only costs shared memory.
            .max_loaned_responses_per_request(1)
            .create()
            .map_err(|e| IpcError::new("join server", e))?;
        Ok(Self {
            server,
            seats: Vec::new(),
            granted: Vec::new(),
            tick_timeout,
        })
    }

    /// Answer every waiting request.
    pub(crate) fn serve(&mut self, plan: &RunPlan) -> Result<Vec<Verdict>, IpcError> {
        let mut verdicts = Vec::new();
        while let Some(request) = self
            .server
            .receive()
            .map_err(|e| IpcError::new("join", e))?
        {
            let req = *request.payload();
            let answer = decide(plan, &self.seats, &req).and_then(|i| {
                let seat = &self.seats[i];
                reply_for(plan, seat.id, seat.start_tick, self.tick_timeout).map(|r| (i, r))
            });
            // A joiner that left before its answer must not fail the run: its seat stays free.
            match answer {
                Ok((i, reply)) => {
                    if send(&request, &reply).is_err() {
                        continue;
                    }
                    self.seats[i].taken_by = Some(req.pid);
                    verdicts.push(Verdict::Accepted {
                        id: self.seats[i].id,
                        pid: req.pid,
                    });
                    self.granted.push((self.seats[i].id, request));
                }
                Err(message) => {
                    let reply = Box::new(JoinReply::refused(std::process::id(), &message));
                    let _ = send(&request, &reply);
                    verdicts.push(Verdict::Refused {
                        pid: req.pid,
                        message,
                    });
                }
            }
        }
        Ok(verdicts)
    }

    /// Free vehicle `id`'s seat for a new agent starting at `start_tick` (`agent_restart`),
    /// ending the old agent's join.
    pub(crate) fn reseat(&mut self, id: u32, holder: Holder, start_tick: u64) {
        self.granted.retain(|(v, _)| *v != id);
        self.seats.retain(|s| s.id != id);
        self.seats.push(Seat {
            id,
            holder,
            start_tick,
            taken_by: None,
        });
    }

    /// End every join: each agent sees its request disconnected and leaves.
    pub(crate) fn close(&mut self) {
        self.granted.clear();
    }
}

fn send(request: &Accepted, reply: &JoinReply) -> Result<(), IpcError> {
    let response = request
        .loan_uninit()
        .map_err(|e| IpcError::new("join reply", e))?;
    response
        .write_payload(*reply)
        .send()
        .map_err(|e| IpcError::new("join reply", e))
}

/// Why a join failed on the agent's side.
#[derive(Debug, thiserror::Error)]
pub enum JoinError {
    /// The orchestrator refused; its reason.
    #[error("the run refused the join: {0}")]
    Refused(String),
    /// No answer in time.
    #[error("{0}")]
    NoAnswer(String),
    /// The reply does not describe an agent this binary can run.
    #[error("the join reply: {0}")]
    Reply(String),
    /// An iceoryx2 call failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// A granted join, held for the life of the agent: when the orchestrator ends it, the run is
/// over.
pub(crate) struct Joined {
    pub(crate) reply: Box<JoinReply>,
    pub(crate) spec: AgentSpec,
    pending: PendingResponse<Svc, JoinRequest, (), JoinReply, ()>,
    _client: Client<Svc, JoinRequest, (), JoinReply, ()>,
    /// When the orchestrator's process was last looked for, and whether it was gone.
    last_look: std::cell::Cell<(Instant, bool)>,
}

/// How often [`Joined::ended`] looks for the orchestrator's process: a read of /proc costs
/// microseconds, and the agent asks before every block of a wait.
const LOOK_EVERY: Duration = Duration::from_millis(100);

impl Joined {
    /// Whether the orchestrator has ended the join (the run is over), or is gone: a SIGKILLed
    /// orchestrator leaves the join looking connected, so its pid is looked for too.
    pub(crate) fn ended(&self) -> bool {
        if !self.pending.is_connected() {
            return true;
        }
        let (at, gone) = self.last_look.get();
        if at.elapsed() < LOOK_EVERY {
            return gone;
        }
        let gone = !crate::registry::pid_alive(self.reply.orchestrator_pid);
        self.last_look.set((Instant::now(), gone));
        gone
    }
}

/// Ask the run on `node` for a vehicle (by node id, or by name when `vehicle_id` is 0),
/// speaking protocol `version`; waits up to `patience` for the service and the answer.
pub(crate) fn join(
    node: &Node<Svc>,
    version: u32,
    vehicle_id: u32,
    name: &str,
    patience: Duration,
) -> Result<Joined, JoinError> {
    let until = Instant::now() + patience;
    let service = loop {
        match node
            .service_builder(&service_name(names::JOIN)?)
            .request_response::<JoinRequest, JoinReply>()
            .open()
        {
            Ok(s) => break s,
            // The run may still be creating its services.
            Err(_) if Instant::now() < until => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(IpcError::new("join", e).into()),
        }
    };
    // A request sent before the server exists reaches nobody: the service is created a moment
    // before the orchestrator's server, and a joiner started with the run can fall in between.
    while service.dynamic_config().number_of_servers() == 0 {
        if Instant::now() >= until {
            return Err(JoinError::NoAnswer(format!(
                "the run has no join server after {:.0} s",
                patience.as_secs_f64()
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let client = service
        .client_builder()
        .create()
        .map_err(|e| IpcError::new("join client", e))?;
    let request = JoinRequest::new(version, std::process::id(), vehicle_id, name);
    let pending = client
        .send_copy(request)
        .map_err(|e| IpcError::new("join request", e))?;
    loop {
        // Read before receiving: a refusal is sent and its request dropped at once.
        let connected = pending.is_connected();
        if let Some(response) = pending
            .receive()
            .map_err(|e| IpcError::new("join reply", e))?
        {
            let reply = Box::new(*response.payload());
            drop(response);
            if reply.status != JOIN_ACCEPTED {
                return Err(JoinError::Refused(reply.message()));
            }
            let spec = AgentSpec::from_join(&reply).map_err(|e| JoinError::Reply(e.to_string()))?;
            return Ok(Joined {
                reply,
                spec,
                pending,
                _client: client,
                last_look: std::cell::Cell::new((Instant::now(), false)),
            });
        }
        if !connected || Instant::now() >= until {
            return Err(JoinError::NoAnswer(format!(
                "no answer to the join within {:.0} s",
                patience.as_secs_f64()
            )));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_protocol::{FaultAction, ScheduledFault};

    fn seats(holder_of_2: Holder) -> Vec<Seat> {
        vec![
            Seat {
                id: 1,
                holder: Holder::Child(100),
                start_tick: 0,
                taken_by: None,
            },
            Seat {
                id: 2,
                holder: holder_of_2,
                start_tick: 0,
                taken_by: None,
            },
        ]
    }

    fn ask(name: &str, pid: u32) -> JoinRequest {
        JoinRequest::new(PROTOCOL_VERSION, pid, 0, name)
    }

    #[test]
    fn a_seat_goes_to_its_child_or_to_anybody_when_external_and_only_once() {
        let plan = crate::tests::small_plan();
        let mut s = seats(Holder::Outside);
        assert_eq!(decide(&plan, &s, &ask("USV 2", 7)), Ok(1));
        assert_eq!(
            decide(&plan, &s, &JoinRequest::new(PROTOCOL_VERSION, 100, 1, "")),
            Ok(0)
        );
        let e = decide(&plan, &s, &ask("USV 1", 7)).expect_err("not external");
        assert!(e.contains("USV 1 is not driven from outside"), "{e}");
        s[1].taken_by = Some(7);
        let e = decide(&plan, &s, &ask("USV 2", 8)).expect_err("taken");
        assert_eq!(e, "USV 2 already has an agent (pid 7)");
        let e = decide(&plan, &s, &ask("leader", 8)).expect_err("the leader");
        assert_eq!(e, "no vehicle \"leader\" in this run (it has USV 1, USV 2)");
        let wrong = JoinRequest::new(PROTOCOL_VERSION + 1, 9, 0, "USV 2");
        let e = decide(&plan, &seats(Holder::Outside), &wrong).expect_err("version");
        assert!(e.starts_with("protocol version 2 is not this run's"), "{e}");
    }

    #[test]
    fn the_reply_holds_what_the_plan_gives_the_vehicle() {
        let mut plan = crate::tests::small_plan();
        // A crash of USV 1 at tick 40 and its restart at 70.
        for (index, start, action) in [
            (0, 40, FaultAction::AgentCrash { vehicle: 1 }),
            (1, 70, FaultAction::AgentRestart { vehicle: 1 }),
        ] {
            plan.schedule.faults.push(ScheduledFault {
                index,
                at_s: start as f64 * plan.dt,
                until_s: None,
                start_tick: start,
                end_tick: None,
                action,
            });
        }
        let r = reply_for(&plan, 1, 0, Duration::from_secs(5)).expect("a reply");
        assert_eq!(
            (r.status, r.vehicle_id, r.dof, r.vehicle_slot),
            (JOIN_ACCEPTED, 1, 3, 0)
        );
        assert_eq!((r.sends_samples, r.receives), (1, 1));
        assert_eq!((r.start_tick, r.stop_tick, r.ticks), (0, 40, 100));
        assert_eq!(r.tick_timeout_s, 5.0);
        assert_eq!(r.initial_state.eta[0], -10.0);
        assert_eq!(
            shoal_agents::LeaderPath::from_wire(&r.leader_path).as_ref(),
            Some(&plan.leader_path)
        );
        assert_eq!(r.leader_period_s, 0.1);
        assert_eq!(AgentSpec::from_join(&r).as_ref(), Ok(&plan.agents[1]));
        // The restarted agent runs to the end.
        let r = reply_for(&plan, 1, 70, Duration::from_secs(5)).expect("a reply");
        assert_eq!((r.start_tick, r.stop_tick), (70, 100));
        // An open-loop vehicle sends and receives nothing.
        let r = reply_for(&plan, 2, 0, Duration::from_secs(5)).expect("a reply");
        assert_eq!((r.sends_samples, r.receives, r.vehicle_slot), (0, 0, 1));
        assert_eq!(AgentSpec::from_join(&r).as_ref(), Ok(&plan.agents[2]));
        assert!(reply_for(&plan, 0, 0, Duration::from_secs(5)).is_err());
    }
}
