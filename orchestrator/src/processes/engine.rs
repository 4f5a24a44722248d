//! The process engine: one plant, one channel and one agent process per node, in lockstep over
//! iceoryx2, supervised by this process, which owns simulated time (it grants ticks), records
//! what the plant and the channel publish, and shuts everything down – on success, on a child's
//! death, on a stall and on a signal – leaving no process and no file behind.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use shoal_channel::ipc::iceoryx2::prelude::Node;
use shoal_channel::ipc::{self, Grant, IpcError, RunLayout, RunServices, Svc, Waker, names};
use shoal_channel::{Event, FaultAction, VehicleRecord, VehicleState};

use super::children::{ChildProc, shut_down};
use super::control::{ChildInit, ChildRole};
use super::registry::{self, RunEntry};
use crate::inline::LoopStats;
use crate::plan::RunPlan;
use crate::record::RecorderThread;
use crate::roster::Role;

/// How fast simulated time runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// As fast as the processes go.
    Max,
    /// `factor` simulated seconds per wall second (1 = real time).
    Scaled(f64),
}

impl Pace {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "max" => Ok(Pace::Max),
            "realtime" => Ok(Pace::Scaled(1.0)),
            other => {
                let f = other
                    .strip_suffix('x')
                    .and_then(|n| n.parse::<f64>().ok())
                    .filter(|f| f.is_finite() && *f > 0.0)
                    .ok_or_else(|| {
                        format!(
                            "--pace: expected max, realtime or a factor such as 5x (got {other:?})"
                        )
                    })?;
                Ok(Pace::Scaled(f))
            }
        }
    }

    pub fn label(&self) -> String {
        match self {
            Pace::Max => "max".into(),
            Pace::Scaled(f) if *f == 1.0 => "realtime".into(),
            Pace::Scaled(f) => format!("{f}x"),
        }
    }
}

/// A process-engine run failed; `message` is the one line the user sees.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error("{0}")]
    Failed(String),
    #[error("interrupted")]
    Interrupted,
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("writing the recording: {0}")]
    Io(#[from] std::io::Error),
}

/// Options of the process engine.
#[derive(Debug, Clone)]
pub struct ProcessOptions {
    pub run_id: String,
    pub pace: Pace,
    pub out_dir: PathBuf,
    pub scenario: String,
    /// Keep every record's header (benchmarks: per-tick latency and compute).
    pub collect_ticks: bool,
    /// The run's scenario, for live faults (None: the run refuses them).
    pub resolved: Option<crate::scenario::Scenario>,
}

/// The orchestrator's own stall limit (the children's deadlines normally fire first).
const STALL: Duration = Duration::from_millis(1800);

fn layout_of(plan: &RunPlan) -> RunLayout {
    let vehicles: Vec<u32> = plan.plant.vehicles.iter().map(|v| v.id).collect();
    let mut agents = vec![0];
    agents.extend(vehicles.iter().copied());
    let receivers: Vec<u32> = plan.roster.followers().map(|n| n.id).collect();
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

struct Supervisor<'a> {
    /// The plan, with live faults added as they are injected (a restarted agent gets them).
    plan: RunPlan,
    exe: PathBuf,
    logs: PathBuf,
    opts: &'a ProcessOptions,
    layout: RunLayout,
    children: Vec<ChildProc>,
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
        let budget = match self.opts.pace {
            Pace::Max => ipc::WaitBudget::FAST,
            Pace::Scaled(_) => ipc::WaitBudget::PACED,
        };
        ChildInit {
            run_id: self.opts.run_id.clone(),
            role,
            plan: self.plan.clone(),
            start_tick,
            grant_window: self.layout.grant_window,
            wait: super::control::WaitBudget {
                spin_us: budget.spin_us,
                yield_us: budget.yield_us,
            },
            cpu: placement(self.opts.pace, role, index, std::process::id() as usize),
        }
    }

    fn spawn(&mut self, role: ChildRole, start_tick: u64) -> Result<(), ProcessError> {
        let init = self.init(role, start_tick);
        let child = ChildProc::spawn(&self.exe, &self.logs, &init).map_err(|e| {
            ProcessError::Failed(format!("cannot start the {} process: {e}", role.label()))
        })?;
        self.children.push(child);
        Ok(())
    }

    fn name_of(&self, role: ChildRole) -> String {
        match role {
            ChildRole::Agent { id } if id > 0 => {
                let name = self
                    .plan
                    .roster
                    .get(id)
                    .map_or_else(String::new, |n| format!(" ({})", n.name));
                format!("agent {id}{name}")
            }
            ChildRole::Agent { .. } => "agent 0 (leader)".into(),
            other => other.label(),
        }
    }

    /// The first child that died unexpectedly, as the one-line error. Once every tick is
    /// granted a child that exits 0 has finished its part: its last messages may still be in
    /// flight to us, and a missing one is caught by the stall deadline.
    fn casualty(&mut self, t: f64, all_granted: bool) -> Option<String> {
        let idx = (0..self.children.len()).find(|&i| {
            let c = &mut self.children[i];
            let Some(status) = c.poll() else {
                return false;
            };
            let finished =
                status.success() && (all_granted || matches!(c.role, ChildRole::Agent { .. }));
            !c.expected_exit && !finished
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
}

/// What the engine hands back: the loop figures and the final states for the recorder.
pub struct ProcessOutcome {
    pub stats: LoopStats,
    pub final_states: Vec<VehicleState>,
    pub startup_s: f64,
    /// The plant's record headers in tick order, when asked for (`collect_ticks`).
    pub ticks: Vec<ipc::TickHeader>,
}

/// Run `plan` as processes, feeding `recorder`; `progress(k)` is polled about every 10 ms and
/// stops the run by returning false.
pub fn run(
    plan: &RunPlan,
    opts: &ProcessOptions,
    recorder: &mut RecorderThread,
    mut progress: impl FnMut(u64) -> bool,
) -> Result<ProcessOutcome, ProcessError> {
    let setup_started = Instant::now();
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

    let result = (|| {
        let cfg = ipc::run_config(&prefix, &root)?;
        let node = ipc::run_node(&cfg, "orchestrator")?;
        let layout = layout_of(plan);
        let services = RunServices::create(&node, &layout)?;
        let exe = std::env::current_exe()
            .map_err(|e| ProcessError::Failed(format!("locating the shoal binary: {e}")))?;
        let mut sup = Supervisor {
            plan: plan.clone(),
            exe,
            logs: logs.clone(),
            opts,
            layout,
            children: Vec::new(),
        };
        let outcome = drive(
            &node,
            &services,
            &mut sup,
            recorder,
            setup_started,
            entry,
            &mut progress,
        );
        shut_down(&mut sup.children, Duration::from_millis(300));
        drop(services);
        drop(node);
        outcome
    })();
    registry::remove_iox_files(&opts.run_id);
    registry::remove_entry(&opts.run_id);
    result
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
            lim.rlim_cur = lim.rlim_max.min(65536);
            libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        }
    }
}

/// (tick, node id) pairs, sorted by tick.
type TickedNodes = Vec<(u64, u32)>;

/// Ticks at which each vehicle's agent crashes, and at which it restarts.
fn crash_plan(plan: &RunPlan) -> (TickedNodes, TickedNodes) {
    let mut crashes = Vec::new();
    let mut restarts = Vec::new();
    for f in &plan.schedule.faults {
        if let FaultAction::AgentCrash { vehicle } = f.action
            && f.start_tick < plan.ticks
        {
            crashes.push((f.start_tick, vehicle));
        }
    }
    for id in plan.roster.nodes.iter().map(|n| n.id) {
        for t in plan.schedule.restart_ticks(id) {
            if t < plan.ticks {
                restarts.push((t, id));
            }
        }
    }
    crashes.sort_unstable();
    restarts.sort_unstable();
    (crashes, restarts)
}

fn drive(
    node: &Node<Svc>,
    services: &RunServices,
    sup: &mut Supervisor<'_>,
    recorder: &mut RecorderThread,
    setup_started: Instant,
    mut entry: RunEntry,
    progress: &mut impl FnMut(u64) -> bool,
) -> Result<ProcessOutcome, ProcessError> {
    let ticks = sup.plan.ticks;
    let dt = sup.plan.dt;
    let clock_pub = ipc::publisher(&services.clock, "clock publisher")?;
    let records_sub = ipc::subscriber(&services.records, "records subscriber")?;
    let events_sub = ipc::subscriber(&services.channel_events, "channel events subscriber")?;
    let ready_sub = ipc::subscriber(&services.ready, "ready subscriber")?;
    let mut plant_waker = Waker::open(node, names::PLANT)?;

    sup.spawn(ChildRole::Plant, 0)?;
    sup.spawn(ChildRole::Channel, 0)?;
    for id in sup.layout.agents.clone() {
        sup.spawn(ChildRole::Agent { id }, 0)?;
    }

    // Start-up handshake: every child opens its ports and says so.
    let expected = sup.children.len();
    let mut ready = 0usize;
    let startup_deadline = Duration::from_secs(10) + Duration::from_millis(60) * expected as u32;
    while ready < expected {
        while ready_sub
            .receive()
            .map_err(|e| IpcError::new("ready", e))?
            .is_some()
        {
            ready += 1;
        }
        if let Some(msg) = sup.casualty(0.0, false) {
            return Err(ProcessError::Failed(format!("{msg} (during start-up)")));
        }
        if !progress(0) {
            return Err(ProcessError::Interrupted);
        }
        if setup_started.elapsed() > startup_deadline {
            return Err(ProcessError::Failed(format!(
                "only {ready} of {expected} processes started within {:.0} s",
                startup_deadline.as_secs_f64()
            )));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = entry.store();
    let startup_s = setup_started.elapsed().as_secs_f64();

    let (mut crashes, mut restarts) = crash_plan(&sup.plan);
    let inject_server = services
        .inject
        .server_builder()
        .create()
        .map_err(|e| IpcError::new("inject server", e))?;
    let live_pub = ipc::publisher(&services.live_faults, "live-fault publisher")?;
    let mut live = sup
        .opts
        .resolved
        .clone()
        .map(|sc| super::live::LiveControl::new(sc, &sup.opts.out_dir));
    let mut live_count = 0u64;
    let window = sup.layout.grant_window;
    let loop_started = Instant::now();
    let mut granted = 0u64;
    let grant = |through: u64,
                 live_faults: u64,
                 granted: &mut u64,
                 waker: &mut Waker|
     -> Result<(), ProcessError> {
        if through > *granted {
            *granted = through;
            clock_pub
                .send_copy(Grant {
                    through,
                    live_faults,
                })
                .map_err(|e| IpcError::new("grant", e))?;
            waker.wake(through.saturating_sub(1))?;
        }
        Ok(())
    };

    let mut headers: Vec<ipc::TickHeader> = Vec::new();
    let mut records: BTreeMap<u64, Vec<VehicleRecord>> = BTreeMap::new();
    let mut events: BTreeMap<u64, Vec<Event>> = BTreeMap::new();
    let mut next = 0u64; // the next tick to hand to the recorder
    let mut final_states: Option<Vec<VehicleState>> = None;
    let mut last_progress = Instant::now();
    let mut last_status = Instant::now();
    let mut pending_spawns: VecDeque<(u64, u32)> = VecDeque::new();

    loop {
        // Grants: ahead of the recorder by at most a window; paced runs follow the wall clock.
        let limit = (next + window).min(ticks);
        let target = match sup.opts.pace {
            Pace::Max => limit,
            Pace::Scaled(f) => {
                ((loop_started.elapsed().as_secs_f64() * f / dt) as u64 + 1).min(limit)
            }
        };
        // At full pace re-grant in half windows (one message per ~500 ticks); paced, every tick.
        let due = match sup.opts.pace {
            Pace::Max => target >= granted + window / 2 || target == limit,
            Pace::Scaled(_) => target > granted,
        };
        if due {
            grant(target, live_count, &mut granted, &mut plant_waker)?;
        }

        // Live faults start at the first tick nobody has been granted yet (the channel runs a
        // tick behind the plant's grant, hence + 1).
        while let Some(request) = inject_server
            .receive()
            .map_err(|e| IpcError::new("inject", e))?
        {
            let text = ipc::get_text(&request.text, request.len);
            let earliest = granted.max(next) + 1;
            let answer = match live.as_mut() {
                None => super::live::reply(false, 0, "this run does not take live faults"),
                Some(l) => match l.accept(&text, earliest, dt) {
                    Err(e) => super::live::reply(false, 0, &e),
                    Ok(faults) => {
                        let mut first = u64::MAX;
                        for f in faults {
                            live_count += 1;
                            live_pub
                                .send_copy(ipc::encode_live_fault(live_count, &f)?)
                                .map_err(|e| IpcError::new("live fault", e))?;
                            recorder.add_fault(f)?;
                            sup.plan.schedule.faults.push(f);
                            match f.action {
                                FaultAction::AgentCrash { vehicle } => {
                                    crashes.push((f.start_tick, vehicle));
                                    crashes.sort_unstable();
                                    if let Some(e) = f.end_tick {
                                        restarts.push((e, vehicle));
                                    }
                                }
                                FaultAction::AgentRestart { vehicle } => {
                                    restarts.push((f.start_tick, vehicle))
                                }
                                _ => {}
                            }
                            restarts.sort_unstable();
                            first = first.min(f.start_tick);
                        }
                        let msg = format!(
                            "accepted: takes effect at t = {} s (tick {first})",
                            first as f64 * dt
                        );
                        super::live::reply(true, first, &msg)
                    }
                },
            };
            let _ = request.send_copy(answer);
        }

        // Drain what the plant and the channel published.
        while let Some(msg) = records_sub
            .receive()
            .map_err(|e| IpcError::new("records", e))?
        {
            let k = msg.user_header().tick;
            if sup.opts.collect_ticks {
                headers.push(*msg.user_header());
            }
            if k == ticks {
                final_states = Some(msg.payload().iter().map(|r| r.state).collect());
            } else {
                records.insert(k, msg.payload().to_vec());
            }
        }
        while let Some(msg) = events_sub
            .receive()
            .map_err(|e| IpcError::new("channel events", e))?
        {
            events.insert(msg.user_header().tick, msg.payload().to_vec());
        }
        let mut moved = false;
        while records.contains_key(&next) && events.contains_key(&next) {
            let r = records.remove(&next).unwrap_or_default();
            let e = events.remove(&next).unwrap_or_default();
            recorder.tick(next, &r, &e)?;
            next += 1;
            moved = true;
        }
        if moved {
            last_progress = Instant::now();
        }
        let t = next as f64 * dt;

        // Scripted agent crashes: SIGKILL once the run is past the tick (the agent stopped
        // itself there, so nothing it computes can reach the trace); a restart is started at
        // once and waits for its tick.
        while crashes.first().is_some_and(|&(k, _)| next >= k) {
            let (k, id) = crashes.remove(0);
            for c in sup
                .children
                .iter_mut()
                .filter(|c| c.role == ChildRole::Agent { id } && c.status.is_none())
            {
                c.expected_exit = true;
                c.kill_and_reap();
            }
            if let Some(pos) = restarts.iter().position(|&(r, rid)| rid == id && r > k) {
                pending_spawns.push_back(restarts.remove(pos));
            }
        }
        while let Some((k, id)) = pending_spawns.pop_front() {
            sup.spawn(ChildRole::Agent { id }, k)?;
        }

        if let Some(states) = final_states.as_ref().filter(|_| next == ticks) {
            let stats = LoopStats {
                ticks,
                wall_s: loop_started.elapsed().as_secs_f64(),
            };
            // Children finish on their own; reap them (a straggler is killed by shut_down).
            for c in sup.children.iter_mut() {
                c.expected_exit = true;
            }
            return Ok(ProcessOutcome {
                stats,
                final_states: states.clone(),
                startup_s,
                ticks: std::mem::take(&mut headers),
            });
        }
        if let Some(msg) = sup.casualty(t, granted == ticks) {
            return Err(ProcessError::Failed(msg));
        }
        if !progress(next) {
            return Err(ProcessError::Interrupted);
        }
        if last_progress.elapsed() > STALL {
            return Err(ProcessError::Failed(format!(
                "the run stalled at t = {t:.2} s: no process made progress for {:.1} s",
                STALL.as_secs_f64()
            )));
        }
        if last_status.elapsed() > Duration::from_millis(500) {
            entry.tick = next;
            let _ = entry.store();
            last_status = Instant::now();
        }
        let nap = match sup.opts.pace {
            Pace::Max => Duration::from_millis(2),
            Pace::Scaled(f) => Duration::from_secs_f64((dt / f).clamp(0.001, 0.010)),
        };
        std::thread::sleep(nap);
    }
}

/// Where a child's iceoryx2 files are, for the role side.
pub fn iox_paths(run_id: &str) -> (String, PathBuf) {
    (registry::iox_prefix(run_id), registry::iox_root(run_id))
}

/// The layout the children rebuild from the plan (same function as the orchestrator's).
pub fn child_layout(plan: &RunPlan) -> RunLayout {
    layout_of(plan)
}

/// The slot of a vehicle in the plant's state list.
pub fn vehicle_slot(plan: &RunPlan, id: u32) -> Option<usize> {
    plan.plant.vehicles.iter().position(|v| v.id == id)
}

/// Whether a node is a closed-loop follower.
pub fn is_follower(plan: &RunPlan, id: u32) -> bool {
    plan.roster.get(id).is_some_and(|n| n.role == Role::Daftc)
}
