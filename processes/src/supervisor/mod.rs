//! The process engine's supervisor: one plant, one channel and one agent process per node, in
//! lockstep over iceoryx2, supervised by this process, which owns simulated time (it grants
//! ticks), hands what the plant and the channel publish to the run's sink, and shuts everything
//! down – on success, on a child's death, on a stall and on a signal – leaving no process and no
//! file behind. Its decisions are the sans-IO units of [`units`]; this module does the I/O.

mod units;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::prelude::Node;
use shoal_engine::{Interrupted, LoopOutcome, RunPlan, Stop, TickSink};
use shoal_protocol::{Event, ScheduledFault, VehicleRecord, VehicleState};
use shoal_transport::lockstep::{
    Grant, InjectReply, InjectRequest, LiveFaultMsg, PHASE_DONE, PHASE_READY, READY_AGENT,
    READY_CHANNEL, READY_PLANT, Ready, TickHeader,
};
use shoal_transport::names;

use crate::children::{BridgeProc, ChildProc, shut_down};
use crate::control::{ChildInit, ChildRole};
use crate::join::{Holder, JoinDesk, Verdict as JoinVerdict};
use crate::registry::{self, RunEntry};
use shoal_transport::ipc::{self, IpcError, ParkWatch, RunLayout, RunServices, Svc, Waker};
use shoal_transport::wait::WaitStrategy;
pub use units::Pace;
use units::{
    AgentAction, CrashSchedule, Every, GrantPolicy, Look, StallWatch, TickAssembler, Verdict,
};

/// A process-engine run failed; the message is the one line the user sees.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// A child died, stalled or could not be started; the text names it.
    #[error("{0}")]
    Failed(String),
    /// The run's stop token was set.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
    /// An iceoryx2 call failed in the orchestrator.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The sink failed (a full disk).
    #[error("writing the recording: {0}")]
    Io(std::io::Error),
    /// The run is larger than this machine can hold; nothing was started.
    #[error(transparent)]
    TooLarge(#[from] crate::capacity::TooLarge),
}

/// Accepts faults injected into a running simulation (`shoal inject`): the orchestrator's
/// scenario layer validates them exactly as scripted ones.
pub trait FaultIntake {
    /// Validate `text` (a `[[fault]]` document); every fault starts at `earliest` or later.
    /// Returns them scheduled, or the one-line reason they were refused.
    fn accept(&mut self, text: &str, earliest: u64, dt: f64)
    -> Result<Vec<ScheduledFault>, String>;
}

/// Options of the process engine.
pub struct ProcessOptions<'a> {
    /// The run id: the iceoryx2 prefix of every service of the run.
    pub run_id: String,
    /// How fast simulated time runs.
    pub pace: Pace,
    /// The run folder (children's logs go to `logs/`).
    pub out_dir: PathBuf,
    /// The scenario's name, for `shoal ps`.
    pub scenario: String,
    /// Keep every record's header (benchmarks: per-tick latency and compute).
    pub collect_ticks: bool,
    /// Outside readers each tappable service admits (`ipc::DEFAULT_TAPS` unless asked).
    pub taps: usize,
    /// Where live faults are validated (None: the run refuses them).
    pub intake: Option<&'a mut dyn FaultIntake>,
    /// Vehicles driven from outside the run, and how long the run waits for them.
    pub external: ExternalAgents,
    /// Open the run to the network (`shoal run --listen`; needs the `zenoh` feature): the
    /// endpoint its bridge listens on and everybody the bridge admits.
    pub listen: Option<crate::access::Listen>,
}

/// Vehicles whose agent the run does not start: an agent from outside joins for each
/// (docs/protocol.md §6).
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalAgents {
    /// Their node ids.
    pub ids: Vec<u32>,
    /// How long start-up waits for each one's agent to join.
    pub join_timeout: Duration,
    /// How long one may take over a tick before the run declares it gone.
    pub tick_timeout: Duration,
}

impl Default for ExternalAgents {
    fn default() -> Self {
        Self {
            ids: Vec::new(),
            join_timeout: DEFAULT_JOIN_TIMEOUT,
            tick_timeout: DEFAULT_TICK_TIMEOUT,
        }
    }
}

/// How long start-up waits for an external agent by default: time to start one by hand.
pub const DEFAULT_JOIN_TIMEOUT: Duration = Duration::from_secs(60);
/// How long an external agent may take over one tick by default.
pub const DEFAULT_TICK_TIMEOUT: Duration = Duration::from_secs(5);

/// An external agent's place in the run, as the supervisor follows it.
struct External {
    id: u32,
    /// Who joined for it.
    pid: Option<u32>,
    /// When it joined.
    joined_at: Option<Instant>,
    /// It said it opened its ports.
    ready: bool,
    /// It said it ran its last tick.
    said_done: bool,
}

/// What the engine hands back: the loop figures and the final states for the recorder.
pub struct ProcessOutcome {
    /// Ticks, wall time, start-up time, final states.
    pub outcome: LoopOutcome,
    /// The plant's record headers in tick order, when asked for (`collect_ticks`).
    pub ticks: Vec<TickHeader>,
    /// Every process's lost wake-ups (waits the 100 ms safety net ended), by process, as they
    /// reported them when done.
    pub rescued: Vec<(String, u64)>,
}

/// After this long without a completed tick the supervisor looks at every child.
const STALL: Duration = Duration::from_millis(1500);
/// It looks twice, this far apart, before it judges (a hung child is named within
/// STALL + LOOK_WINDOW, a starved run is let go on).
const LOOK_WINDOW: Duration = Duration::from_millis(300);
/// A run starved this long without a single tick fails all the same (the children's own
/// deadlines, 90 s, stay behind this one).
const STARVED_LIMIT: Duration = Duration::from_secs(60);

/// Who is in a run, as the services need it (the children rebuild it from the same plan).
pub(crate) fn layout_of(plan: &RunPlan) -> RunLayout {
    let vehicles: Vec<u32> = plan.plant.vehicles.iter().map(|v| v.id).collect();
    let mut agents = vec![0];
    agents.extend(vehicles.iter().copied());
    let receivers: Vec<u32> = plan.roster.followers().map(|m| m.id).collect();
    let mut graph = vec![0];
    graph.extend(receivers.iter().copied());
    // Recorder streams buffer 2 × window ticks: keep them near 8 k vehicle records.
    let grant_window = (8192 / (vehicles.len() as u64 + 1)).clamp(16, 1000);
    RunLayout {
        vehicles,
        agents,
        graph,
        receivers,
        grant_window,
    }
}

/// Which CPU each child runs on: at full pace the plant and the channel on different cores and
/// the agents spread over both (45 k ticks/s measured, against 26–31 k unpinned); paced, every
/// child on one core (3–5 % of a core against 7–10 %).
fn placement(pace: Pace, role: ChildRole, agent_index: usize, salt: usize) -> Option<usize> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cpus < 2 {
        return None;
    }
    let cpu = match (pace, role) {
        (Pace::Scaled(_), _) => salt % cpus,
        (Pace::Max, ChildRole::Plant) => 0,
        (Pace::Max, ChildRole::Channel) => 1,
        (Pace::Max, ChildRole::Agent { .. }) => agent_index % cpus,
    };
    Some(cpu)
}

/// Whether a child that was found ended is a casualty of the run: not an expected exit (a
/// scripted crash, shutdown), and not a child that finished its part (an agent exits 0 after
/// its last tick; once every tick is granted the plant and the channel do too – their last
/// messages may still be in flight, and a missing one is caught by the stall deadline).
fn is_casualty(success: bool, expected: bool, is_agent: bool, all_granted: bool) -> bool {
    let finished = success && (all_granted || is_agent);
    !expected && !finished
}

struct Supervisor<'a> {
    /// The plan, with live faults added as they are injected (a restarted agent gets them).
    plan: RunPlan,
    exe: PathBuf,
    logs: PathBuf,
    run_id: &'a str,
    pace: Pace,
    layout: RunLayout,
    children: Vec<ChildProc>,
    /// The join desk every vehicle's agent joins at.
    desk: JoinDesk,
    /// The vehicles driven from outside.
    externals: Vec<External>,
    tick_timeout: Duration,
    /// The zenoh bridge of a run opened to the network: it joins for every remote agent.
    bridge: Option<BridgeProc>,
}

impl Supervisor<'_> {
    fn init(&self, role: ChildRole, start_tick: u64) -> ChildInit {
        let index = match role {
            ChildRole::Agent { id } => self
                .layout
                .agents
                .iter()
                .position(|&a| a == id)
                .unwrap_or(0),
            _ => 0,
        };
        ChildInit {
            run_id: self.run_id.to_string(),
            role,
            // A vehicle's agent gets its part from the join, as one from outside does.
            plan: match role {
                ChildRole::Agent { id } if id != 0 => None,
                _ => Some(self.plan.clone()),
            },
            start_tick,
            grant_window: self.layout.grant_window,
            wait: match self.pace {
                Pace::Max => WaitStrategy::LOCKSTEP,
                Pace::Scaled(_) => WaitStrategy::Blocking,
            },
            cpu: placement(self.pace, role, index, std::process::id() as usize),
        }
    }

    fn spawn(&mut self, role: ChildRole, start_tick: u64) -> Result<(), ProcessError> {
        let init = self.init(role, start_tick);
        let child = ChildProc::spawn(&self.exe, &self.logs, &init).map_err(|e| {
            ProcessError::Failed(format!("cannot start the {} process: {e}", role.label()))
        })?;
        if let ChildRole::Agent { id } = role
            && id != 0
        {
            self.desk.reseat(id, Holder::Child(child.pid()), start_tick);
        }
        self.children.push(child);
        Ok(())
    }

    /// Answer every join request; say what happened to those from outside.
    fn serve_joins(&mut self) -> Result<(), ProcessError> {
        for verdict in self.desk.serve(&self.plan)? {
            match verdict {
                JoinVerdict::Accepted { id, pid } => {
                    if let Some(x) = self.externals.iter_mut().find(|x| x.id == id) {
                        x.pid = Some(pid);
                        x.joined_at = Some(Instant::now());
                        eprintln!("{}: an agent joined (pid {pid})", self.vehicle_name(id));
                    }
                }
                JoinVerdict::Refused { pid, message } => {
                    eprintln!("refused a join from pid {pid}: {message}");
                }
            }
        }
        Ok(())
    }

    fn vehicle_name(&self, id: u32) -> String {
        self.plan
            .roster
            .get(id)
            .map_or_else(|| format!("node {id}"), |m| m.name.clone())
    }

    /// The one-line error for an external agent that is gone: its process ended.
    fn external_casualty(&self, t: f64) -> Option<String> {
        self.externals.iter().find_map(|x| {
            let pid = x.pid?;
            (!x.said_done && !registry::pid_alive(pid)).then(|| {
                let name = self.vehicle_name(x.id);
                match &self.bridge {
                    Some(b) if b.pid() == pid => format!(
                        "the remote agent of {name} (through the zenoh bridge, pid {pid}) is gone at t = {t:.2} s: {}",
                        b.last_error_line().map_or_else(
                            || "the bridge ended".into(),
                            |l| l.trim_start_matches("error: ").trim_start_matches(&format!("{name}: ")).to_string()
                        )
                    ),
                    _ => format!(
                        "the external agent of {name} (pid {pid}) is gone at t = {t:.2} s: its process ended"
                    ),
                }
            })
        })
    }

    /// External agents that may hold the run: every one not done. When every process of the
    /// run waits, one of them has the tick (one stopped while parked stays parked, so the park
    /// word cannot clear it).
    fn external_holders(&self, watches: &ParkWatches) -> Vec<String> {
        self.externals
            .iter()
            .filter(|x| !x.said_done)
            .map(|x| {
                let parked = watches
                    .of(ChildRole::Agent { id: x.id })
                    .and_then(ParkWatch::parked)
                    .map_or_else(String::new, |k| format!(", parked for tick {k}"));
                let pid = x.pid.map_or_else(|| "?".into(), |p| p.to_string());
                match (&self.bridge, x.pid) {
                    (Some(b), Some(p)) if b.pid() == p => format!(
                        "the remote agent of {} (through the zenoh bridge, pid {pid}{parked})",
                        self.vehicle_name(x.id)
                    ),
                    _ => format!(
                        "the external agent of {} (pid {pid}{parked})",
                        self.vehicle_name(x.id)
                    ),
                }
            })
            .collect()
    }

    fn name_of(&self, role: ChildRole) -> String {
        match role {
            ChildRole::Agent { id } => self.plan.roster.agent_label(id),
            other => other.label(),
        }
    }

    /// The first child that died unexpectedly, as the one-line error.
    fn casualty(&mut self, t: f64, all_granted: bool) -> Option<String> {
        let idx = (0..self.children.len()).find(|&i| {
            let c = &mut self.children[i];
            let Some(status) = c.poll() else {
                return false;
            };
            let is_agent = matches!(c.role, ChildRole::Agent { .. });
            is_casualty(status.success(), c.expected_exit, is_agent, all_granted)
        })?;
        let c = &self.children[idx];
        let mut msg = format!(
            "the {} process (pid {}) {} at t = {t:.2} s",
            self.name_of(c.role),
            c.pid(),
            c.describe_exit()
        );
        if c.status
            .and_then(|s| s.code())
            .is_some_and(|code| code != 0)
            && let Some(line) = c.last_error_line()
        {
            msg.push_str(": ");
            msg.push_str(line.strip_prefix("error: ").unwrap_or(&line));
        }
        Some(msg)
    }

    /// A look at every live child that may still have work (scripted crashes excluded), with
    /// its index in `children`.
    fn look(&self, watches: &ParkWatches) -> Vec<(usize, Look)> {
        self.children
            .iter()
            .enumerate()
            .filter(|(_, c)| c.status.is_none() && !c.expected_exit)
            .filter_map(|(i, c)| {
                let (state, run_delay_ns) = c.sched()?;
                Some((
                    i,
                    Look {
                        parked: watches.of(c.role).and_then(ParkWatch::parked),
                        state,
                        run_delay_ns,
                        starting: !c.joined,
                    },
                ))
            })
            .collect()
    }

    /// Judge a run that made no progress for `stalled`, from two looks LOOK_WINDOW apart: the
    /// one-line error naming a hung child or the deadlock, or Ok with `Starved` (the machine is
    /// busy) or `Unclear` (look again), on which the run goes on.
    fn judge_stall(
        &self,
        before: &[(usize, Look)],
        after: &[(usize, Look)],
        stalled: Duration,
        at: &str,
        holders: &[String],
    ) -> Result<Verdict, ProcessError> {
        if after.is_empty() {
            return Err(ProcessError::Failed(format!(
                "the run stalled {at}: every process has ended but the tick never completed"
            )));
        }
        let same = before.len() == after.len() && before.iter().zip(after).all(|(b, a)| b.0 == a.0);
        if !same {
            return Ok(Verdict::Unclear);
        }
        let b: Vec<Look> = before.iter().map(|x| x.1).collect();
        let a: Vec<Look> = after.iter().map(|x| x.1).collect();
        match units::judge(&b, &a, LOOK_WINDOW) {
            Verdict::Hung { index, why } => {
                let c = &self.children[after[index].0];
                Err(ProcessError::Failed(format!(
                    "the {} process (pid {}) {why}: the run made no progress for {:.1} s {at}",
                    self.name_of(c.role),
                    c.pid(),
                    stalled.as_secs_f64()
                )))
            }
            // Every process of the run waits, and an agent from outside is not done: it has
            // the tick, and may take up to its tick timeout over it.
            Verdict::AllWaiting if !holders.is_empty() => {
                if stalled < self.tick_timeout {
                    return Ok(Verdict::Unclear);
                }
                Err(ProcessError::Failed(format!(
                    "{} has not answered for {:.1} s {at}: the run declares it gone (its tick \
                     timeout is {:.1} s)",
                    holders.join(" and "),
                    stalled.as_secs_f64(),
                    self.tick_timeout.as_secs_f64()
                )))
            }
            Verdict::AllWaiting => {
                let list: Vec<String> = after
                    .iter()
                    .map(|(i, l)| {
                        let c = &self.children[*i];
                        format!(
                            "{} for tick {}",
                            self.name_of(c.role),
                            l.parked.unwrap_or(0)
                        )
                    })
                    .collect();
                Err(ProcessError::Failed(format!(
                    "the run is deadlocked {at}: every process waits ({})",
                    list.join(", ")
                )))
            }
            v => Ok(v),
        }
    }

    /// Note a ready or done message from an external agent; false if it is not from one.
    fn external_said(&mut self, msg: &Ready) -> bool {
        let Some(x) = self
            .externals
            .iter_mut()
            .find(|x| msg.role == READY_AGENT && x.id == msg.id && x.pid == Some(msg.pid))
        else {
            return false;
        };
        if msg.phase == PHASE_READY {
            x.ready = true;
        } else if msg.phase == PHASE_DONE {
            x.said_done = true;
        }
        true
    }

    /// The live child that sent `msg` (its role and id), if any.
    fn sender_of(&mut self, msg: &Ready) -> Option<&mut ChildProc> {
        let want = match msg.role {
            READY_PLANT => ChildRole::Plant,
            READY_CHANNEL => ChildRole::Channel,
            _ => ChildRole::Agent { id: msg.id },
        };
        self.children
            .iter_mut()
            .find(|c| c.role == want && c.status.is_none() && !c.expected_exit && !c.said_done)
    }

    /// A scripted crash: SIGKILL the agent once it has said it stopped (it releases its park
    /// word first, which its restarted successor needs), or after a second if it never says.
    fn act(
        &mut self,
        action: AgentAction,
        ready_sub: &ReadySubscriber,
        reports: &mut DoneReports,
    ) -> Result<(), ProcessError> {
        match action {
            AgentAction::Kill { vehicle } => {
                let role = ChildRole::Agent { id: vehicle };
                let until = Instant::now() + Duration::from_secs(1);
                loop {
                    drain_ready(ready_sub, self, reports)?;
                    let waiting = self.children.iter_mut().any(|c| {
                        c.role == role && !c.said_done && !c.expected_exit && c.poll().is_none()
                    });
                    if !waiting || Instant::now() >= until {
                        break;
                    }
                    std::thread::sleep(Duration::from_micros(200));
                }
                for c in self
                    .children
                    .iter_mut()
                    .filter(|c| c.role == role && c.status.is_none())
                {
                    c.expected_exit = true;
                    c.kill_and_reap();
                }
                Ok(())
            }
            AgentAction::Start { vehicle, tick } => {
                self.spawn(ChildRole::Agent { id: vehicle }, tick)
            }
        }
    }
}

/// The supervisor's watch on every child's park word, by role.
struct ParkWatches {
    plant: ParkWatch,
    channel: ParkWatch,
    agents: Vec<(u32, ParkWatch)>,
}

impl ParkWatches {
    fn open(node: &Node<Svc>, layout: &RunLayout) -> Result<Self, IpcError> {
        Ok(Self {
            plant: ParkWatch::open(node, names::PLANT)?,
            channel: ParkWatch::open(node, names::CHANNEL)?,
            agents: layout
                .agents
                .iter()
                .map(|&id| Ok((id, ParkWatch::open(node, &names::agent(id))?)))
                .collect::<Result<_, IpcError>>()?,
        })
    }

    fn of(&self, role: ChildRole) -> Option<&ParkWatch> {
        match role {
            ChildRole::Plant => Some(&self.plant),
            ChildRole::Channel => Some(&self.channel),
            ChildRole::Agent { id } => self.agents.iter().find(|(a, _)| *a == id).map(|(_, w)| w),
        }
    }
}

/// A stall under examination: the first look at the children, and when it was taken.
struct Suspicion {
    at: Instant,
    looks: Vec<(usize, Look)>,
}

/// Run `plan` as processes, feeding `sink`; `progress(k)` is called about every few
/// milliseconds with the recorder's next tick, and `stop` ends the run early.
pub fn run(
    plan: &RunPlan,
    opts: ProcessOptions<'_>,
    sink: &mut impl TickSink,
    stop: &Stop,
    mut progress: impl FnMut(u64),
) -> Result<ProcessOutcome, ProcessError> {
    let setup_started = Instant::now();
    let agents = layout_of(plan).agents.len() as u64;
    crate::capacity::check(agents, crate::capacity::machine_limits())?;
    check_externals(plan, &opts.external.ids)?;
    // Register before creating any file, so a concurrent start-up's clean-up leaves ours alone.
    let entry = RunEntry {
        run_id: opts.run_id.clone(),
        pid: std::process::id(),
        pid_start: registry::process_start(std::process::id()).unwrap_or(0),
        scenario: opts.scenario.clone(),
        pace: opts.pace.label(),
        out_dir: opts.out_dir.display().to_string(),
        ticks: plan.ticks,
        dt: plan.dt,
        tick: 0,
        started_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
        protocol_version: shoal_protocol::PROTOCOL_VERSION,
        vehicles: plan
            .roster
            .vehicles()
            .map(|m| registry::RunVehicle {
                id: m.id,
                name: m.name.clone(),
                kind: m.kind,
                external: opts.external.ids.contains(&m.id),
            })
            .collect(),
    };
    entry.store().map_err(|e| {
        ProcessError::Failed(format!("{}: {e}", registry::registry_dir().display()))
    })?;
    registry::clean_stale();
    let prefix = registry::iox_prefix(&opts.run_id);
    let root = registry::iox_root(&opts.run_id);
    std::fs::create_dir_all(&root)
        .map_err(|e| ProcessError::Failed(format!("{}: {e}", root.display())))?;
    let logs = opts.out_dir.join("logs");
    std::fs::create_dir_all(&logs)
        .map_err(|e| ProcessError::Failed(format!("{}: {e}", logs.display())))?;
    raise_fd_limit();

    let run_id = opts.run_id.clone();
    let result = (|| {
        let cfg = ipc::run_config(&prefix, &root)?;
        let node = ipc::run_node(&cfg, "orchestrator")?;
        let layout = layout_of(plan);
        let services = RunServices::create(&node, &layout, opts.taps)?;
        let exe = std::env::current_exe()
            .map_err(|e| ProcessError::Failed(format!("locating the shoal binary: {e}")))?;
        let mut desk = JoinDesk::open(&services, opts.external.tick_timeout)?;
        for &id in &opts.external.ids {
            desk.reseat(id, Holder::Outside, 0);
        }
        let mut sup = Supervisor {
            plan: plan.clone(),
            exe,
            logs: logs.clone(),
            run_id: &run_id,
            pace: opts.pace,
            layout,
            children: Vec::new(),
            desk,
            externals: opts
                .external
                .ids
                .iter()
                .map(|&id| External {
                    id,
                    pid: None,
                    joined_at: None,
                    ready: false,
                    said_done: false,
                })
                .collect(),
            tick_timeout: opts.external.tick_timeout,
            bridge: None,
        };
        if let Some(listen) = &opts.listen {
            sup.bridge = Some(
                BridgeProc::start(&sup.exe, &logs, &run_id, listen)
                    .map_err(ProcessError::Failed)?,
            );
        }
        let outcome = drive(
            &node,
            &services,
            &mut sup,
            opts,
            sink,
            stop,
            setup_started,
            entry,
            &mut progress,
        );
        if let Some(bridge) = sup.bridge.as_mut() {
            // Its joins end with the desk; it goes once its stdin closes.
            sup.desk.close();
            bridge.stop(Duration::from_secs(1));
        }
        sup.release_externals(Duration::from_secs(1));
        shut_down(&mut sup.children, Duration::from_millis(300));
        drop(services);
        drop(node);
        outcome
    })();
    registry::remove_iox_files(&run_id);
    registry::remove_entry(&run_id);
    result
}

/// Refuse what an external vehicle cannot do: the run cannot crash or restart an agent it did
/// not start. `shoal run` checks it before it creates anything; the engine checks again.
pub fn check_externals(plan: &RunPlan, ids: &[u32]) -> Result<(), ProcessError> {
    for &id in ids {
        let Some(m) = plan
            .roster
            .get(id)
            .filter(|_| id != 0 && plan.vehicle_slot(id).is_some())
        else {
            return Err(ProcessError::Failed(format!(
                "external node {id}: not a vehicle of the run"
            )));
        };
        if let Some(f) = plan.schedule.faults.iter().find(|f| {
            f.action.vehicle() == Some(id)
                && matches!(
                    f.action,
                    shoal_protocol::FaultAction::AgentCrash { .. }
                        | shoal_protocol::FaultAction::AgentRestart { .. }
                )
        }) {
            return Err(ProcessError::Failed(format!(
                "{} is driven from outside, but fault #{} ({}) crashes or restarts its agent: \
                 the run can only do that to an agent it starts",
                m.name,
                f.index,
                f.action.kind_name()
            )));
        }
    }
    Ok(())
}

impl Supervisor<'_> {
    /// End every join and give the agents from outside up to `grace` to leave (they drop their
    /// ports before the run's files go).
    fn release_externals(&mut self, grace: Duration) {
        self.desk.close();
        let until = Instant::now() + grace;
        while Instant::now() < until
            && self
                .externals
                .iter()
                .any(|x| x.pid.is_some_and(registry::pid_alive))
        {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

fn raise_fd_limit() {
    // Every port and listener holds descriptors; a 100-agent run needs a few thousand.
    // SAFETY: getrlimit/setrlimit with a valid struct.
    unsafe {
        let mut lim = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) == 0 && lim.rlim_cur < lim.rlim_max {
            lim.rlim_cur = lim.rlim_max.min(crate::capacity::FILES_RAISED_TO);
            libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        }
    }
}

type ReadySubscriber = iceoryx2::port::subscriber::Subscriber<Svc, Ready, ()>;

/// Start every child and wait until each has opened its ports and said so; returns the
/// subscriber that later hears each child's last word.
fn start_children(
    services: &RunServices,
    sup: &mut Supervisor<'_>,
    stop: &Stop,
    setup_started: Instant,
    join_timeout: Duration,
) -> Result<ReadySubscriber, ProcessError> {
    let ready_sub = ipc::subscriber(&services.ready, "ready subscriber")?;
    sup.spawn(ChildRole::Plant, 0)?;
    sup.spawn(ChildRole::Channel, 0)?;
    for id in sup.layout.agents.clone() {
        if sup.externals.iter().all(|x| x.id != id) {
            sup.spawn(ChildRole::Agent { id }, 0)?;
        }
    }
    let expected = sup.children.len();
    let mut ready = 0usize;
    // A stall, not a total, so that a large swarm on a busy machine (a hundred processes, each
    // mapping its shared memory while a build runs beside it) starts as long as it progresses;
    // a child that hangs still ends the start-up within the limit of the last one that came up.
    let mut last_progress = setup_started;
    while ready < expected || sup.externals.iter().any(|x| !x.ready) {
        sup.serve_joins()?;
        while let Some(msg) = ready_sub.receive().map_err(|e| IpcError::new("ready", e))? {
            if sup.external_said(&msg) {
                continue;
            }
            if let Some(c) = sup.sender_of(&msg) {
                c.joined = true;
            }
            ready += 1;
            last_progress = Instant::now();
        }
        if let Some(msg) = sup
            .casualty(0.0, false)
            .or_else(|| sup.external_casualty(0.0))
        {
            return Err(ProcessError::Failed(format!("{msg} (during start-up)")));
        }
        stop.check()?;
        for x in &sup.externals {
            let name = sup.vehicle_name(x.id);
            match x.joined_at {
                None if setup_started.elapsed() > join_timeout => {
                    return Err(ProcessError::Failed(format!(
                        "no agent joined for {name} within {:.0} s (start one with: shoal agent \
                         --join {} --vehicle {name:?})",
                        join_timeout.as_secs_f64(),
                        sup.run_id
                    )));
                }
                Some(at) if !x.ready && at.elapsed() > STARTUP_STALL => {
                    return Err(ProcessError::Failed(format!(
                        "the external agent of {name} joined but did not open its ports within \
                         {:.0} s",
                        STARTUP_STALL.as_secs_f64()
                    )));
                }
                _ => {}
            }
        }
        if ready < expected && last_progress.elapsed() > STARTUP_STALL {
            return Err(ProcessError::Failed(format!(
                "only {ready} of {expected} processes started: none came up in the last {:.0} s",
                STARTUP_STALL.as_secs_f64()
            )));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(ready_sub)
}

/// What the children said when they were done: lost wake-ups by process, the channel digest.
#[derive(Default)]
struct DoneReports {
    rescued: Vec<(String, u64)>,
    channel_digest: Option<[u8; 32]>,
}

impl DoneReports {
    fn take(&mut self, sup: &Supervisor<'_>, msg: &Ready) {
        if msg.phase != PHASE_DONE {
            return;
        }
        self.rescued.push((done_label(sup, msg), msg.rescued));
        if msg.role == READY_CHANNEL {
            self.channel_digest = Some(msg.channel_digest);
        }
    }
}

/// Take every message on the ready service: a child that says it is ready has joined, one that
/// says it is done has run its part (and its report is kept).
fn drain_ready(
    ready_sub: &ReadySubscriber,
    sup: &mut Supervisor<'_>,
    reports: &mut DoneReports,
) -> Result<(), ProcessError> {
    while let Some(msg) = ready_sub.receive().map_err(|e| IpcError::new("ready", e))? {
        if !sup.external_said(&msg)
            && let Some(c) = sup.sender_of(&msg)
        {
            if msg.phase == PHASE_READY {
                c.joined = true;
            } else if msg.phase == PHASE_DONE {
                c.said_done = true;
            }
        }
        reports.take(sup, &msg);
    }
    Ok(())
}

/// After the last tick: every child's report, as each sends it when it is done (a child that
/// does not report within `grace` is left out).
fn collect_done(
    ready_sub: &ReadySubscriber,
    sup: &Supervisor<'_>,
    mut reports: DoneReports,
    grace: Duration,
) -> Result<DoneReports, ProcessError> {
    let until = Instant::now() + grace;
    while reports.rescued.len() < sup.children.len() + sup.externals.len() && Instant::now() < until
    {
        while let Some(msg) = ready_sub.receive().map_err(|e| IpcError::new("ready", e))? {
            reports.take(sup, &msg);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    reports.rescued.sort();
    Ok(reports)
}

fn done_label(sup: &Supervisor<'_>, msg: &Ready) -> String {
    match msg.role {
        READY_PLANT => "plant".to_string(),
        READY_CHANNEL => "channel".to_string(),
        _ => sup.plan.roster.agent_label(msg.id),
    }
}

/// How long start-up may go without one more child reporting ready.
const STARTUP_STALL: Duration = Duration::from_secs(15);

type Publisher<T> = iceoryx2::port::publisher::Publisher<Svc, T, ()>;
type TickSubscriber<T> = iceoryx2::port::subscriber::Subscriber<Svc, [T], TickHeader>;
type InjectServer = iceoryx2::port::server::Server<Svc, InjectRequest, (), InjectReply, ()>;

/// The supervisor's tick loop: the ports it grants, reads and answers on, and where it stands.
struct TickLoop {
    clock_pub: Publisher<Grant>,
    records_sub: TickSubscriber<VehicleRecord>,
    events_sub: TickSubscriber<Event>,
    plant_waker: Waker,
    /// The channel waits for the first grant only (later ones it reads as they come).
    channel_waker: Waker,
    inject_server: InjectServer,
    ready_sub: ReadySubscriber,
    live_pub: Publisher<LiveFaultMsg>,
    watches: ParkWatches,
    reports: DoneReports,
    crashes: CrashSchedule,
    policy: GrantPolicy,
    startup_s: f64,
    loop_started: Instant,
    granted: u64,
    live_count: u64,
    headers: Vec<TickHeader>,
    assembler: TickAssembler,
    stall: StallWatch,
    suspicion: Option<Suspicion>,
    last_tick_at: Instant,
    heartbeat: Every,
}

#[allow(
    clippy::too_many_arguments,
    reason = "the I/O shell of the units: every argument is one resource of the run"
)]
fn drive(
    node: &Node<Svc>,
    services: &RunServices,
    sup: &mut Supervisor<'_>,
    mut opts: ProcessOptions<'_>,
    sink: &mut impl TickSink,
    stop: &Stop,
    setup_started: Instant,
    mut entry: RunEntry,
    progress: &mut impl FnMut(u64),
) -> Result<ProcessOutcome, ProcessError> {
    let dt = sup.plan.dt;
    let mut lp = TickLoop::start(
        node,
        services,
        sup,
        stop,
        setup_started,
        opts.external.join_timeout,
        &mut entry,
    )?;
    loop {
        lp.grant()?;
        lp.serve_injections(sup, opts.intake.as_deref_mut(), sink)?;
        lp.take_published(opts.collect_ticks)?;
        // Restarted agents say they are ready, crashed ones that they are done.
        sup.serve_joins()?;
        lp.follow_children(sup)?;
        let moved = lp.hand_on(sink)?;
        let now = Instant::now();
        if moved {
            lp.stall.moved(now);
            lp.suspicion = None;
            lp.last_tick_at = now;
        }
        let next = lp.assembler.next();
        let t = next as f64 * dt;

        for action in lp.crashes.due(next) {
            sup.act(action, &lp.ready_sub, &mut lp.reports)?;
        }

        if let Some(states) = lp.assembler.finished() {
            let states = states.to_vec();
            return lp.finish(sup, states);
        }
        if let Some(msg) = sup
            .casualty(t, lp.granted == sup.plan.ticks)
            .or_else(|| sup.external_casualty(t))
        {
            return Err(ProcessError::Failed(msg));
        }
        stop.check()?;
        progress(next);
        if lp.stall.stalled(now) {
            lp.judge_stall(sup, now, next, t)?;
        }
        if lp.heartbeat.due(now) {
            entry.tick = next;
            let _ = entry.store();
        }
        let nap = match sup.pace {
            Pace::Max => Duration::from_millis(2),
            Pace::Scaled(f) => Duration::from_secs_f64((dt / f).clamp(0.001, 0.010)),
        };
        std::thread::sleep(nap);
    }
}

impl TickLoop {
    /// Open the loop's ports, start every child and store the run's registry entry.
    fn start(
        node: &Node<Svc>,
        services: &RunServices,
        sup: &mut Supervisor<'_>,
        stop: &Stop,
        setup_started: Instant,
        join_timeout: Duration,
        entry: &mut RunEntry,
    ) -> Result<Self, ProcessError> {
        let ticks = sup.plan.ticks;
        let clock_pub = ipc::publisher(&services.clock, "clock publisher")?;
        let records_sub = ipc::subscriber(&services.records, "records subscriber")?;
        let events_sub = ipc::subscriber(&services.channel_events, "channel events subscriber")?;
        let plant_waker = Waker::open(node, names::PLANT)?;
        let channel_waker = Waker::open(node, names::CHANNEL)?;

        // Before the children and the registry entry: `shoal ps` lists the run as soon as it is
        // stored, and an injection sent then must find a server, not vanish.
        let inject_server = services
            .inject
            .server_builder()
            .create()
            .map_err(|e| IpcError::new("inject server", e))?;
        let ready_sub = start_children(services, sup, stop, setup_started, join_timeout)?;
        let reports = DoneReports::default();
        let _ = entry.store();
        let startup_s = setup_started.elapsed().as_secs_f64();

        let crashes = CrashSchedule::new(
            &sup.plan.schedule,
            sup.plan.roster.members.iter().map(|m| m.id),
            ticks,
        );
        let live_pub = ipc::publisher(&services.live_faults, "live-fault publisher")?;
        let policy = GrantPolicy {
            pace: sup.pace,
            window: sup.layout.grant_window,
            ticks,
            dt: sup.plan.dt,
        };
        let loop_started = Instant::now();
        let assembler = TickAssembler::new(ticks);
        let stall = StallWatch::new(STALL, Instant::now());
        let watches = ParkWatches::open(node, &sup.layout)?;
        Ok(Self {
            clock_pub,
            records_sub,
            events_sub,
            plant_waker,
            channel_waker,
            inject_server,
            ready_sub,
            live_pub,
            watches,
            reports,
            crashes,
            policy,
            startup_s,
            loop_started,
            granted: 0,
            live_count: 0,
            headers: Vec::new(),
            assembler,
            stall,
            suspicion: None,
            last_tick_at: Instant::now(),
            heartbeat: Every::new(Duration::from_millis(500), Instant::now()),
        })
    }

    /// Grant the next ticks, if the policy allows more, and wake the plant (and, at the first
    /// grant, the channel).
    fn grant(&mut self) -> Result<(), ProcessError> {
        let Some(through) = self.policy.next_grant(
            self.assembler.next(),
            self.granted,
            self.loop_started.elapsed(),
            self.crashes.grant_ceiling(),
        ) else {
            return Ok(());
        };
        let first = self.granted == 0;
        self.granted = through;
        self.clock_pub
            .send_copy(Grant {
                through,
                live_faults: self.live_count,
            })
            .map_err(|e| IpcError::new("grant", e))?;
        self.plant_waker.wake(through.saturating_sub(1))?;
        if first {
            self.channel_waker.wake(0)?;
        }
        Ok(())
    }

    /// Answer every `shoal inject` request waiting: refused, or accepted and sent on to the
    /// plant and the channel.
    fn serve_injections(
        &mut self,
        sup: &mut Supervisor<'_>,
        mut intake: Option<&mut (dyn FaultIntake + '_)>,
        sink: &mut impl TickSink,
    ) -> Result<(), ProcessError> {
        let dt = sup.plan.dt;
        while let Some(request) = self
            .inject_server
            .receive()
            .map_err(|e| IpcError::new("inject", e))?
        {
            let text = shoal_transport::lockstep::get_text(&request.text, request.len);
            let earliest = units::first_live_tick(self.granted, self.assembler.next());
            let answer = match intake.as_deref_mut() {
                None => crate::live::reply(false, 0, "this run does not take live faults"),
                Some(intake) => match intake.accept(&text, earliest, dt) {
                    Err(e) => crate::live::reply(false, 0, &e),
                    Ok(faults) => {
                        let first = self.inject(sup, faults, sink)?;
                        let msg = format!(
                            "accepted: takes effect at t = {} s (tick {first})",
                            shoal_protocol::time::tick_seconds(first, dt)
                        );
                        crate::live::reply(true, first, &msg)
                    }
                },
            };
            let _ = request.send_copy(answer);
        }
        Ok(())
    }

    /// Send accepted live faults on and schedule them; returns the first tick they act at.
    fn inject(
        &mut self,
        sup: &mut Supervisor<'_>,
        faults: Vec<ScheduledFault>,
        sink: &mut impl TickSink,
    ) -> Result<u64, ProcessError> {
        let mut first = u64::MAX;
        for f in faults {
            self.live_count += 1;
            self.live_pub
                .send_copy(ipc::encode_live_fault(self.live_count, &f)?)
                .map_err(|e| IpcError::new("live fault", e))?;
            sink.add_fault(f)?;
            sup.plan.schedule.faults.push(f);
            self.crashes.add_live(&f);
            first = first.min(f.start_tick);
        }
        Ok(first)
    }

    /// Read what the plant and the channel published into the assembler.
    fn take_published(&mut self, collect_ticks: bool) -> Result<(), ProcessError> {
        while let Some(msg) = self
            .records_sub
            .receive()
            .map_err(|e| IpcError::new("records", e))?
        {
            if collect_ticks {
                self.headers.push(*msg.user_header());
            }
            self.assembler
                .records(msg.user_header().tick, msg.payload());
        }
        while let Some(msg) = self
            .events_sub
            .receive()
            .map_err(|e| IpcError::new("channel events", e))?
        {
            self.assembler.events(msg.user_header().tick, msg.payload());
        }
        Ok(())
    }

    /// What the children said on the ready service; an agent that is up again tells the crash
    /// schedule.
    fn follow_children(&mut self, sup: &mut Supervisor<'_>) -> Result<(), ProcessError> {
        drain_ready(&self.ready_sub, sup, &mut self.reports)?;
        for c in sup
            .children
            .iter()
            .filter(|c| c.joined && c.status.is_none())
        {
            if let ChildRole::Agent { id } = c.role {
                self.crashes.ready(id);
            }
        }
        Ok(())
    }

    /// Hand every complete tick to the sink; whether there was one.
    fn hand_on(&mut self, sink: &mut impl TickSink) -> Result<bool, ProcessError> {
        let mut moved = false;
        while let Some(t) = self.assembler.pop() {
            sink.tick(t.k, &t.records, &t.events)?;
            moved = true;
        }
        Ok(moved)
    }

    /// After the last tick: the children finish on their own and are reaped (a straggler is
    /// killed by shut_down); their reports come in within a second.
    fn finish(
        self,
        sup: &mut Supervisor<'_>,
        final_states: Vec<VehicleState>,
    ) -> Result<ProcessOutcome, ProcessError> {
        for c in sup.children.iter_mut() {
            c.expected_exit = true;
        }
        let wall_s = self.loop_started.elapsed().as_secs_f64();
        let reports = collect_done(&self.ready_sub, sup, self.reports, Duration::from_secs(1))?;
        Ok(ProcessOutcome {
            outcome: LoopOutcome {
                ticks: sup.plan.ticks,
                wall_s,
                startup_s: self.startup_s,
                final_states,
                channel_digest: reports.channel_digest,
            },
            ticks: self.headers,
            rescued: reports.rescued,
        })
    }

    /// No tick for STALL: look at the children, look again LOOK_WINDOW later, and let the
    /// supervisor judge the two looks. A starved run may go on, up to STARVED_LIMIT.
    fn judge_stall(
        &mut self,
        sup: &mut Supervisor<'_>,
        now: Instant,
        next: u64,
        t: f64,
    ) -> Result<(), ProcessError> {
        let at = format!("at t = {t:.2} s (tick {next})");
        match self.suspicion.take() {
            None => {
                self.suspicion = Some(Suspicion {
                    at: now,
                    looks: sup.look(&self.watches),
                });
            }
            Some(s) if now.duration_since(s.at) < LOOK_WINDOW => self.suspicion = Some(s),
            Some(s) => {
                let looks = sup.look(&self.watches);
                let stalled = now.duration_since(self.last_tick_at);
                match sup.judge_stall(
                    &s.looks,
                    &looks,
                    stalled,
                    &at,
                    &sup.external_holders(&self.watches),
                )? {
                    Verdict::Starved => {
                        if stalled > STARVED_LIMIT {
                            return Err(ProcessError::Failed(format!(
                                "the run made no progress for {:.0} s {at}: the machine is \
                                 too busy for it (its processes wait for a CPU)",
                                stalled.as_secs_f64()
                            )));
                        }
                        // A busy machine, not a broken run: look again after STALL.
                        self.stall.moved(now);
                    }
                    _ => self.suspicion = Some(Suspicion { at: now, looks }),
                }
            }
        }
        Ok(())
    }
}

// By hand rather than `#[from]`, which would make the I/O error also the error's source: the
// one-line report (`{e:#}`) would then print its text twice.
impl From<std::io::Error> for ProcessError {
    fn from(e: std::io::Error) -> Self {
        ProcessError::Io(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_is_a_casualty_unless_expected_or_finished() {
        // An agent that exits 0 has run its last tick.
        assert!(!is_casualty(true, false, true, false));
        // The plant exiting 0 before every tick is granted has not finished.
        assert!(is_casualty(true, false, false, false));
        assert!(!is_casualty(true, false, false, true));
        // A failure is a casualty whenever it happens, unless it was expected.
        assert!(is_casualty(false, false, true, true));
        assert!(!is_casualty(false, true, true, false));
    }

    #[test]
    fn layout_lists_every_process_of_the_plan() {
        let plan = crate::tests::small_plan();
        let l = layout_of(&plan);
        assert_eq!(l.vehicles, vec![1, 2]);
        assert_eq!(l.agents, vec![0, 1, 2]);
        assert_eq!(l.receivers, vec![1]);
        assert_eq!(l.graph, vec![0, 1]);
        assert!((16..=1000).contains(&l.grant_window));
    }
}
