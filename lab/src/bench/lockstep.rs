//! `shoal bench lockstep`: how fast the process engine runs a swarm in lockstep, against the
//! inline engine, from 1 to 100 followers and on the paper scenario, and where the tick time goes.
//!
//! # Method
//! * Cases: generated swarms ([`super::swarm::generated`]: sparse graph, dynamic trigger, no
//!   faults) of 1, 5, 10, 20, 50 and 100 followers with a fixed tick count per size, then the
//!   paper scenario (its 80 000 ticks; fewer with `--quick`). Each case runs `repeats` times,
//!   interleaved (inline, instrumented inline, processes, inline, …) so that a change of load on
//!   the shared machine hits both engines alike.
//! * Every run is a real run: its plan from [`RunPlan::from_scenario`], a [`RecorderThread`]
//!   writing `trajectory.csv` / `events.csv` into a temporary run folder (deleted afterwards) and
//!   hashing the trace on its own thread, exactly as `shoal run` does. The recorder's thread
//!   competes with the engine for the same two CPUs in both engines.
//! * `ticks_per_s` = ticks / the tick loop's wall time (`LoopStats`), the median over the
//!   repeats; `ratio_to_inline` = the process engine's median over the inline engine's.
//! * **Process engine, per tick** (from the plant's record headers, `collect_ticks`): latency
//!   L_k = t_k − t_(k−1), the CLOCK_MONOTONIC times at which the plant published records k−1
//!   and k (so one full plant → agents → plant cycle, including any wait for a grant);
//!   compute C_k = the plant's step + the sum of the agents' `Agent::step` times of tick k
//!   (CPU work, summed over processes). The critical path is estimated as
//!   P_k = p + (C_k − p) / c, with p the plant's step time measured at the same size by the
//!   instrumented inline loop (the header holds only the sum) and c = min(usable CPUs, agents):
//!   the agents of a tick run in parallel on the c CPUs, the plant steps after the last one.
//!   `overhead_us_per_tick` = mean L − mean P: the lockstep's handoffs (publish, wake, wait,
//!   context switches), the channel process (which runs beside the plant and is not in C),
//!   the orchestrator and the recorder thread taking CPU time, and any imbalance of the agents.
//! * **Inline engine, per tick**: the same loop as `inline::run` with timers around the channel
//!   calls, each `Agent::step`, the plant step and the recorder handoff (an *instrumented*
//!   copy: `inline::run` has no per-tick hook). Its trace digest is checked against the real
//!   engine's, and its speed reported as `instrumented_ticks_per_s`. Latency = one iteration of
//!   the loop; compute = plant + agents (as in the header); the critical path adds the channel
//!   (everything is serial); the overhead is the rest (recorder handoff, bookkeeping).
//! * Latency percentiles pool every tick of every repeat (tick 0, which includes the start-up,
//!   is left out); the per-tick means pool the same ticks.
//! * `startup_s`: the process engine's time before tick 0 (spawning and connecting every child,
//!   median over the repeats); inline: building the cores and the first tick's set-up.
//! * **`--load N`** (how the engines fare when other work fills the CPUs): after the
//!   quiet runs above, the bench starts N CPU-bound busy loops ([`BusyLoops`]: `shoal
//!   busy-loop`, each its own process, nice 0, SCHED_OTHER, unpinned, in the bench's session
//!   and cgroup, so each loop weighs exactly as much with the scheduler as any one process of
//!   the engine) and runs every case again, `repeats` times, both engines, beside them. Each row
//!   gets `loaded`: the loaded median ticks/s, `ratio_to_quiet` = loaded / quiet medians, and
//!   whether every loaded run finished and traced the quiet runs' digest. Only the real
//!   engines run loaded (not the instrumented loop: the per-tick breakdown is the quiet one's).
//!   Loaded runs that fail are recorded, not fatal: failing under load is what is measured.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use hdrhistogram::Histogram;
use serde::Serialize;
use shoal_engine::inline::{self, EngineError};
use shoal_engine::{Phase, Probe, RunPlan};
use shoal_processes::{Pace, ProcessError, ProcessOptions};
use shoal_protocol::VehicleState;
use shoal_transport::wait::WaitStrategy;

use super::{BenchDoc, Check, Percentiles, affinity, goals, median, ns_histogram, swarm};
use shoal_engine::{Interrupted, Stop};
use shoal_orchestrator::metrics::Communication;
use shoal_orchestrator::record::{Recorder, RecorderThread};
use shoal_orchestrator::scenario::Scenario;

/// The spin and yield budgets (µs) of the lockstep's waits at full pace.
fn lockstep_budget() -> (u64, u64) {
    match WaitStrategy::LOCKSTEP {
        WaitStrategy::Hybrid { spin, yield_for } => {
            (spin.as_micros() as u64, yield_for.as_micros() as u64)
        }
        WaitStrategy::Spin | WaitStrategy::Blocking => (0, 0),
    }
}

/// Swarm sizes of the default run.
pub(crate) const SIZES: [usize; 6] = [1, 5, 10, 20, 50, 100];
/// Swarm sizes of `--quick`.
pub(crate) const QUICK_SIZES: [usize; 3] = [1, 5, 20];

/// Options of `shoal bench lockstep`.
#[derive(Debug, Clone)]
pub(crate) struct LockstepOpts {
    pub quick: bool,
    /// Repeats per case (default 5, `--quick` 1).
    pub repeats: Option<usize>,
    /// Swarm sizes (default [`SIZES`] / [`QUICK_SIZES`]).
    pub sizes: Option<Vec<usize>>,
    /// Also run the paper scenario.
    pub paper: bool,
    /// One line per finished case on stderr.
    pub progress: bool,
    /// Busy loops of the loaded phase; 0 = no loaded phase (the bench as without `--load`).
    pub load: usize,
}

impl Default for LockstepOpts {
    fn default() -> Self {
        LockstepOpts {
            quick: false,
            repeats: None,
            sizes: None,
            paper: true,
            progress: false,
            load: 0,
        }
    }
}

/// Ticks per run of a generated swarm of `n` followers.
pub(crate) fn ticks_for(n: usize, quick: bool) -> u64 {
    match (quick, n) {
        (false, 0..=10) => 20_000,
        (false, 11..=20) => 10_000,
        (false, 21..=50) => 5_000,
        (false, _) => 2_000,
        (true, 0..=10) => 2_000,
        (true, _) => 1_000,
    }
}

/// Ticks of the paper scenario's row.
pub(crate) fn paper_ticks(quick: bool) -> u64 {
    if quick { 4_000 } else { 80_000 }
}

/// The JSON document of `shoal bench lockstep --json`.
pub(crate) type LockstepReport = BenchDoc<LockstepResult, LockstepSettings>;

/// How the run was made.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LockstepSettings {
    pub quick: bool,
    pub repeats: usize,
    pub sizes: Vec<usize>,
    /// Ticks per run of each case, in case order.
    pub ticks: Vec<CaseTicks>,
    pub pace: String,
    /// The process engine's wait budget at full pace (spin, then yield, then block).
    pub wait_spin_us: u64,
    pub wait_yield_us: u64,
    pub swarm: String,
    pub ticks_per_s_metric: String,
    pub latency_metric: String,
    pub compute_metric: String,
    pub overhead_metric: String,
    pub load: Load,
    /// `--load N`: the busy loops and the machine during the loaded phase; absent without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loaded: Option<LoadedSettings>,
    pub elapsed_s: f64,
}

/// How the loaded phase of `--load N` was loaded: read back from the loops themselves, so that
/// a loop that ran niced, under another policy or died shows here instead of flattering the
/// ratio unseen.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LoadedSettings {
    pub busy_loops: usize,
    /// What each loop runs (`<shoal> busy-loop --parent <bench pid>`).
    pub command: String,
    pub pids: Vec<u32>,
    /// Each loop's nice value and scheduling policy right after it started (/proc/<pid>/stat).
    pub nice: Vec<Option<i64>>,
    pub policy: Vec<String>,
    /// CPUs the loops used on average over the loaded phase (their CPU time / the phase's wall
    /// time): close to min(N, CPUs) when nothing else wanted the CPUs, less when the engine won
    /// its share.
    pub busy_loop_cpus: f64,
    /// Loops still running when the phase ended (all of them unless someone killed one).
    pub alive_at_end: usize,
    /// The machine during the loaded phase (the loops count as this bench: they are its
    /// children, reaped before this is read).
    pub load: Load,
    pub ratio_metric: String,
}

/// One engine on one case beside the busy loops of `--load N`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LoadedResult {
    pub busy_loops: usize,
    /// The row's `ticks_per_s` (the quiet runs' median), repeated so that the ratio reads alone.
    pub quiet_ticks_per_s: f64,
    /// Median over the loaded runs that finished (0 if none did).
    pub ticks_per_s: f64,
    pub ticks_per_s_runs: Vec<f64>,
    /// `ticks_per_s` / `quiet_ticks_per_s`.
    pub ratio_to_quiet: f64,
    /// Loaded runs started and finished (the rest failed: `errors`).
    pub runs: usize,
    pub finished: usize,
    pub errors: Vec<String>,
    /// The first finished loaded run's trace digest.
    pub trace_digest: String,
    /// Whether every loaded run finished with the quiet runs' digest (the row's `trace_digest`).
    pub same_trace_as_quiet: bool,
    /// Process engine: lost wake-ups over every process of every loaded run.
    pub rescued_wakeups: Option<u64>,
    /// Process engine: the loaded runs' ids.
    pub run_ids: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub(crate) struct CaseTicks {
    pub scenario: String,
    pub followers: usize,
    pub ticks: u64,
}

/// One engine on one case.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LockstepResult {
    /// `processes` or `inline`.
    pub engine: String,
    /// `swarm-<N>` or `paper`.
    pub scenario: String,
    pub followers: usize,
    /// Agents: the leader and every vehicle (one process each in the process engine).
    pub agents: usize,
    /// OS processes of a run: the orchestrator, the plant, the channel and the agents; 1 inline.
    pub processes: usize,
    /// Ticks per run.
    pub ticks: u64,
    pub repeats: usize,
    /// Median over the repeats of ticks / tick-loop wall time.
    pub ticks_per_s: f64,
    pub ticks_per_s_runs: Vec<f64>,
    /// `ticks_per_s` over the inline engine's on the same case (1 for the inline rows).
    pub ratio_to_inline: f64,
    /// Per-tick latency (µs), every tick of every repeat but tick 0.
    #[serde(flatten)]
    pub latency: Percentiles,
    /// The longest per-tick latencies (µs), longest first: stalls show here.
    pub longest_us: Vec<f64>,
    /// Mean CPU time of the plant step plus every agent step, per tick (summed over processes).
    pub compute_us_per_tick: f64,
    /// Mean plant step (inline: measured; processes: the inline figure used for the estimate).
    pub plant_us_per_tick: f64,
    /// Mean sum of the agents' steps.
    pub agents_us_per_tick: f64,
    /// Mean channel work (begin_tick, deliver, sort, send); inline only (the channel process
    /// does not report it).
    pub channel_us_per_tick: Option<f64>,
    /// Mean estimated critical-path compute (see the module doc).
    pub critical_path_us_per_tick: f64,
    /// Mean latency − mean critical path: what the lockstep itself costs per tick.
    pub overhead_us_per_tick: f64,
    /// Median start-up (s): the process engine's time before tick 0; inline: building the cores.
    pub startup_s: f64,
    /// Inline rows: the instrumented loop's median speed (the latency figures come from it).
    pub instrumented_ticks_per_s: Option<f64>,
    /// SHA-256 of the trace (the recorder's `trace_digest`), the same in every repeat.
    pub trace_digest: String,
    /// Process rows: whether the trace equals the inline engine's bit for bit; inline rows:
    /// whether the instrumented loop's equals the engine's.
    pub same_trace: bool,
    /// Process engine: lost wake-ups over every process of every repeat (0 when the park
    /// protocol works; a wait the 100 ms safety net ended counts one).
    pub rescued_wakeups: Option<u64>,
    /// Samples sent (leader and followers) and copies delivered per run.
    pub samples_sent: u64,
    pub deliveries: u64,
    /// Process rows: the run ids (iceoryx2 prefix `shoal_<id>_`; all were removed).
    pub run_ids: Vec<String>,
    /// `--load N`: the same case beside the busy loops; absent without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loaded: Option<LoadedResult>,
}

// ---------------------------------------------------------------------------------------------
// Load of the shared machine

/// What else ran on the machine during a bench: the two vCPUs are shared with other users.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub(crate) struct Load {
    pub loadavg_1m_start: f64,
    pub loadavg_1m_end: f64,
    /// Busy CPUs on average over the bench, every process of the machine (/proc/stat).
    pub machine_busy_cpus: f64,
    /// CPUs this bench and its reaped children used on average (getrusage).
    pub bench_busy_cpus: f64,
    /// machine − bench (≥ 0): other users' load during the bench.
    pub others_busy_cpus: f64,
    /// Share of the guest's CPU time the hypervisor gave to someone else (steal).
    pub steal_fraction: f64,
    pub elapsed_s: f64,
}

/// Samples the counters at the start; [`LoadMeter::finish`] gives the [`Load`] since then.
pub(crate) struct LoadMeter {
    started: Instant,
    stat: Option<[u64; 8]>,
    cpu_s: f64,
    loadavg: f64,
}

fn loadavg_1m() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// user nice system idle iowait irq softirq steal of the `cpu` line, in clock ticks.
fn proc_stat() -> Option<[u64; 8]> {
    let s = std::fs::read_to_string("/proc/stat").ok()?;
    let line = s.lines().find(|l| l.starts_with("cpu "))?;
    let v: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .take(8)
        .filter_map(|x| x.parse().ok())
        .collect();
    v.try_into().ok()
}

fn own_cpu_s() -> f64 {
    let mut total = 0.0;
    for who in [libc::RUSAGE_SELF, libc::RUSAGE_CHILDREN] {
        // SAFETY: getrusage fills the struct we own.
        unsafe {
            let mut u: libc::rusage = std::mem::zeroed();
            if libc::getrusage(who, &mut u) == 0 {
                let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
                total += tv(u.ru_utime) + tv(u.ru_stime);
            }
        }
    }
    total
}

impl LoadMeter {
    pub(crate) fn start() -> Self {
        LoadMeter {
            started: Instant::now(),
            stat: proc_stat(),
            cpu_s: own_cpu_s(),
            loadavg: loadavg_1m(),
        }
    }

    pub(crate) fn finish(&self) -> Load {
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
        let (busy, steal) = match (self.stat, proc_stat()) {
            (Some(a), Some(b)) => {
                let d: Vec<f64> = a
                    .iter()
                    .zip(&b)
                    .map(|(x, y)| y.saturating_sub(*x) as f64)
                    .collect();
                let busy = d[0] + d[1] + d[2] + d[5] + d[6];
                let total: f64 = d.iter().sum();
                (
                    busy / hz / elapsed,
                    if total > 0.0 { d[7] / total } else { 0.0 },
                )
            }
            _ => (f64::NAN, f64::NAN),
        };
        let own = (own_cpu_s() - self.cpu_s) / elapsed;
        Load {
            loadavg_1m_start: self.loadavg,
            loadavg_1m_end: loadavg_1m(),
            machine_busy_cpus: busy,
            bench_busy_cpus: own,
            others_busy_cpus: (busy - own).max(0.0),
            steal_fraction: steal,
            elapsed_s: elapsed,
        }
    }
}

impl Load {
    /// One line for tables and notes.
    pub(crate) fn describe(&self) -> String {
        format!(
            "load: 1-min load average {:.2} at the start, {:.2} at the end; on average {:.2} CPUs \
             busy, {:.2} of them this bench, {:.2} other users; steal {:.1} %",
            self.loadavg_1m_start,
            self.loadavg_1m_end,
            self.machine_busy_cpus,
            self.bench_busy_cpus,
            self.others_busy_cpus,
            self.steal_fraction * 100.0
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Busy loops of `--load N`

/// The hidden subcommand that runs one busy loop ([`busy_loop_main`]).
pub(crate) const BUSY_LOOP_COMMAND: &str = "busy-loop";

/// `shoal busy-loop --parent PID`: spin on a counter until killed. Started only by
/// [`BusyLoops`]; refuses to run unless PID is its parent, and dies with that parent, so a loop
/// typed by hand or orphaned cannot keep a CPU busy for ever.
pub(crate) fn busy_loop_main(parent: u32) -> u8 {
    // Already set by the bench before exec; again here for a loop started any other way.
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of this process.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    // SAFETY: getppid has no preconditions.
    let ppid = unsafe { libc::getppid() };
    if ppid as u32 != parent {
        eprintln!(
            "error: busy-loop: pid {parent} is not this process's parent (the loops are started \
             by `shoal bench lockstep --load N`)"
        );
        return 2;
    }
    // black_box: the compiler may neither drop the loop's work nor turn it into a pause.
    let mut n: u64 = 0;
    loop {
        n = std::hint::black_box(n.wrapping_add(1));
    }
}

/// The CPU-bound busy loops of the loaded phase: child processes of the bench (this binary's
/// hidden `busy-loop` subcommand), killed and reaped on drop – at the end of the phase, on an
/// error and on Ctrl-C (the bench's `Stop` ends the running case and unwinds through here) –
/// and killed by the kernel if the bench dies any other way (`PR_SET_PDEATHSIG`, which fires
/// when the spawning *thread* ends: the bench runs on the thread that calls `run_until` and
/// keeps this guard there).
///
/// Nothing may flatter the loaded figures: each loop is set to SCHED_OTHER at nice 0 before it
/// runs, stays in the bench's session, process group and cgroup (a new session would get its
/// own autogroup, and the scheduler would then split the CPUs between the bench and *all* loops
/// as two equal groups, whatever N is), and is not pinned. What each loop really got is read
/// back ([`LoadedSettings`]).
pub(crate) struct BusyLoops {
    children: Vec<std::process::Child>,
    started: Instant,
}

/// nice, policy and CPU seconds of a process, from `/proc/<pid>/stat`.
fn proc_sched(pid: u32) -> Option<(i64, u32, f64)> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces and parentheses): field 3 onwards.
    let rest = s.get(s.rfind(')')? + 1..)?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |n: usize| f.get(n - 3).copied();
    let utime: u64 = field(14)?.parse().ok()?;
    let stime: u64 = field(15)?.parse().ok()?;
    let nice: i64 = field(19)?.parse().ok()?;
    let policy: u32 = field(41)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some((nice, policy, (utime + stime) as f64 / hz))
}

fn policy_name(p: u32) -> String {
    match p as i32 {
        libc::SCHED_OTHER => "SCHED_OTHER".into(),
        libc::SCHED_FIFO => "SCHED_FIFO".into(),
        libc::SCHED_RR => "SCHED_RR".into(),
        libc::SCHED_BATCH => "SCHED_BATCH".into(),
        libc::SCHED_IDLE => "SCHED_IDLE".into(),
        _ => format!("policy {p}"),
    }
}

impl BusyLoops {
    /// Start `n` loops; the ones already started are killed if a later one fails to start.
    pub(crate) fn start(n: usize) -> Result<Self> {
        use std::os::unix::process::CommandExt as _;
        let exe = std::env::current_exe().context("locating the current executable")?;
        let parent = std::process::id();
        let mut loops = BusyLoops {
            children: Vec::with_capacity(n),
            started: Instant::now(),
        };
        for k in 0..n {
            let mut cmd = std::process::Command::new(&exe);
            cmd.args([BUSY_LOOP_COMMAND, "--parent", &parent.to_string()])
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::null());
            // SAFETY: only async-signal-safe system calls, between fork and exec in the child.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    // The bench may have died between fork and prctl: nobody would kill us.
                    if libc::getppid() as u32 != parent {
                        return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                    }
                    // Whatever the bench runs at, the loops run as ordinary work. Either call
                    // fails only if the bench itself runs niced or SCHED_IDLE and may not undo
                    // it; the loops then share the bench's own setting, which is read back and
                    // checked.
                    let param = libc::sched_param { sched_priority: 0 };
                    let _ = libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
                    let _ = libc::setpriority(libc::PRIO_PROCESS, 0, 0);
                    Ok(())
                });
            }
            let child = cmd.spawn().with_context(|| {
                format!("starting busy loop {} of {n} ({})", k + 1, exe.display())
            })?;
            loops.children.push(child);
        }
        loops.started = Instant::now();
        Ok(loops)
    }

    pub(crate) fn pids(&self) -> Vec<u32> {
        self.children.iter().map(std::process::Child::id).collect()
    }

    /// Each loop's (nice, policy) as the kernel has it now (`None`: unreadable, i.e. gone).
    fn sched(&self) -> Vec<Option<(i64, u32)>> {
        self.pids()
            .into_iter()
            .map(|pid| proc_sched(pid).map(|(n, p, _)| (n, p)))
            .collect()
    }

    /// Stop the loops: (CPUs they used on average since they started, loops still alive).
    fn finish(mut self) -> (f64, usize) {
        let cpu_s: f64 = self
            .pids()
            .into_iter()
            .filter_map(|pid| proc_sched(pid).map(|(_, _, s)| s))
            .sum();
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        let alive = self
            .children
            .iter_mut()
            .map(|c| matches!(c.try_wait(), Ok(None)))
            .filter(|&running| running)
            .count();
        self.stop();
        (cpu_s / elapsed, alive)
    }

    /// SIGKILL every loop, then reap them all (killing first so that they stop together).
    fn stop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
        }
        for c in &mut self.children {
            let _ = c.wait();
        }
        self.children.clear();
    }
}

impl Drop for BusyLoops {
    fn drop(&mut self) {
        self.stop();
    }
}

// ---------------------------------------------------------------------------------------------
// Runs

/// A temporary folder for the run folders of one bench, removed on drop.
pub(crate) struct TempRuns {
    pub root: PathBuf,
    next: usize,
}

impl TempRuns {
    pub(crate) fn new(bench: &str) -> Result<Self> {
        let root = std::env::temp_dir().join(format!("shoal-bench-{bench}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).with_context(|| format!("creating {}", root.display()))?;
        Ok(TempRuns { root, next: 0 })
    }

    /// A fresh, empty run folder.
    pub(crate) fn dir(&mut self, label: &str) -> Result<PathBuf> {
        self.next += 1;
        let d = self.root.join(format!("{:03}-{label}", self.next));
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        Ok(d)
    }
}

impl Drop for TempRuns {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// The recorder of a run, set up exactly as `shoal run` sets it up.
pub(crate) fn recorder_for(plan: &RunPlan, dir: &Path) -> Result<RecorderThread> {
    let recorder = Recorder::create(dir, shoal_orchestrator::run::recorder_setup(plan))
        .with_context(|| format!("{}: creating the recording", dir.display()))?;
    RecorderThread::spawn(recorder).context("starting the recorder")
}

/// What the recorder made of a finished run.
pub(crate) struct Recorded {
    pub digest: String,
    pub communication: Communication,
    /// Samples sent per graph node `(id, samples)`: the leader's, then every follower's triggers.
    pub sent_by: Vec<(u32, u64)>,
}

fn finish_recording(
    rec: RecorderThread,
    states: &[VehicleState],
    plan: &RunPlan,
) -> Result<Recorded> {
    let recorder = rec.finish(states).context("writing the recording")?;
    let (followers, _, communication, digest) = recorder.summarize(plan.duration_s);
    let mut sent_by = vec![(0, communication.leader_samples_sent)];
    sent_by.extend(followers.iter().map(|f| (f.id, f.triggers)));
    Ok(Recorded {
        digest,
        communication,
        sent_by,
    })
}

/// One run of the real inline engine.
pub(crate) struct InlineRun {
    pub ticks_per_s: f64,
    pub wall_s: f64,
    pub digest: String,
    pub communication: Communication,
    pub sent_by: Vec<(u32, u64)>,
}

/// Run `plan` on the inline engine with a temporary run folder.
pub(crate) fn inline_once(plan: &RunPlan, tmp: &mut TempRuns, stop: &Stop) -> Result<InlineRun> {
    let dir = tmp.dir("inline")?;
    let mut rec = recorder_for(plan, &dir)?;
    let outcome = match inline::run(plan, &mut rec, stop, |_| {}) {
        Ok(x) => x,
        Err(EngineError::Interrupted(i)) => return Err(i.into()),
        Err(e) => return Err(anyhow!(e).context("inline engine")),
    };
    let recorded = finish_recording(rec, &outcome.final_states, plan)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(InlineRun {
        ticks_per_s: outcome.ticks as f64 / outcome.wall_s.max(1e-12),
        wall_s: outcome.wall_s,
        digest: recorded.digest,
        communication: recorded.communication,
        sent_by: recorded.sent_by,
    })
}

/// How many of the longest tick latencies a row lists.
const LONGEST: usize = 5;

/// Per-tick figures pooled over repeats.
struct TickPool {
    latency: Histogram<u64>,
    n: u64,
    latency_sum: f64,
    compute_sum: f64,
    plant_sum: f64,
    agents_sum: f64,
    channel_sum: f64,
    critical_sum: f64,
    /// The longest latencies, ns, longest first.
    longest: Vec<u64>,
}

impl TickPool {
    fn new() -> Self {
        TickPool {
            latency: ns_histogram(),
            n: 0,
            latency_sum: 0.0,
            compute_sum: 0.0,
            plant_sum: 0.0,
            agents_sum: 0.0,
            channel_sum: 0.0,
            critical_sum: 0.0,
            longest: Vec::new(),
        }
    }

    /// Account one tick's latency.
    fn latency(&mut self, ns: u64) {
        self.latency.saturating_record(ns.max(1));
        self.n += 1;
        self.latency_sum += ns as f64;
        if self.longest.len() < LONGEST || ns > self.longest[LONGEST - 1] {
            let at = self.longest.partition_point(|&x| x >= ns);
            self.longest.insert(at, ns);
            self.longest.truncate(LONGEST);
        }
    }

    fn mean_us(&self, sum: f64) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            sum / self.n as f64 / 1000.0
        }
    }
}

/// One run of the instrumented inline loop.
struct TimedRun {
    ticks_per_s: f64,
    startup_s: f64,
    digest: String,
    communication: Communication,
}

/// Times the phases of every tick of the one tick loop: a tick starts at the channel's first
/// phase after the previous tick's plant step, and its latency runs to the next tick's start
/// (so it includes handing the tick to the recorder).
struct TickTimer<'a> {
    pool: &'a mut TickPool,
    phase_start: Instant,
    tick_start: Option<Instant>,
    new_tick: bool,
    plant_ns: u64,
    agents_ns: u64,
    channel_ns: u64,
}

impl<'a> TickTimer<'a> {
    fn new(pool: &'a mut TickPool) -> Self {
        Self {
            pool,
            phase_start: Instant::now(),
            tick_start: None,
            new_tick: true,
            plant_ns: 0,
            agents_ns: 0,
            channel_ns: 0,
        }
    }
}

impl Probe for TickTimer<'_> {
    fn enter(&mut self, phase: Phase) {
        let now = Instant::now();
        if phase == Phase::Channel && self.new_tick {
            if let Some(prev) = self.tick_start {
                let compute = (self.plant_ns + self.agents_ns) as f64;
                self.pool
                    .latency(now.duration_since(prev).as_nanos() as u64);
                self.pool.compute_sum += compute;
                self.pool.plant_sum += self.plant_ns as f64;
                self.pool.agents_sum += self.agents_ns as f64;
                self.pool.channel_sum += self.channel_ns as f64;
                self.pool.critical_sum += compute + self.channel_ns as f64;
            }
            self.tick_start = Some(now);
            self.new_tick = false;
            (self.plant_ns, self.agents_ns, self.channel_ns) = (0, 0, 0);
        }
        self.phase_start = now;
    }

    fn leave(&mut self, phase: Phase) {
        let ns = self.phase_start.elapsed().as_nanos() as u64;
        match phase {
            Phase::Channel => self.channel_ns += ns,
            Phase::Agent => self.agents_ns += ns,
            Phase::Plant => {
                self.plant_ns += ns;
                self.new_tick = true;
            }
        }
    }
}

/// The inline engine with a [`TickTimer`] around every phase: the same tick loop, so the same
/// trace; each tick's phases go into `pool`.
fn inline_timed(
    plan: &RunPlan,
    tmp: &mut TempRuns,
    pool: &mut TickPool,
    stop: &Stop,
) -> Result<TimedRun> {
    let dir = tmp.dir("inline-timed")?;
    let mut recorder = recorder_for(plan, &dir)?;
    let mut timer = TickTimer::new(pool);
    let outcome = match inline::run_probed(plan, &mut recorder, stop, &mut timer, |_| {}) {
        Ok(o) => o,
        Err(EngineError::Interrupted(i)) => return Err(i.into()),
        Err(e) => return Err(anyhow!(e).context("inline engine, timed")),
    };
    let recorded = finish_recording(recorder, &outcome.final_states, plan)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(TimedRun {
        ticks_per_s: plan.ticks as f64 / outcome.wall_s.max(1e-12),
        startup_s: outcome.startup_s,
        digest: recorded.digest,
        communication: recorded.communication,
    })
}

/// One run of the process engine.
pub(crate) struct ProcessRun {
    pub run_id: String,
    pub ticks_per_s: f64,
    pub wall_s: f64,
    pub startup_s: f64,
    pub headers: Vec<shoal_transport::lockstep::TickHeader>,
    pub digest: String,
    pub communication: Communication,
    pub sent_by: Vec<(u32, u64)>,
    /// Lost wake-ups over every process of the run (waits the 100 ms safety net ended).
    pub rescued: u64,
}

/// Run `plan` on the process engine at full pace with a temporary run folder (kept, with the
/// children's logs, only if the run fails).
pub(crate) fn process_once(plan: &RunPlan, tmp: &mut TempRuns, stop: &Stop) -> Result<ProcessRun> {
    process_once_as(
        plan,
        shoal_orchestrator::run::new_run_id(),
        Default::default(),
        None,
        tmp,
        stop,
    )
}

/// [`process_once`] under a run id chosen beforehand (so that a tap or an external agent can
/// look for it), with `external` vehicles, opened to the network if `listen` says so.
pub(crate) fn process_once_as(
    plan: &RunPlan,
    run_id: String,
    external: shoal_processes::ExternalAgents,
    listen: Option<shoal_processes::access::Listen>,
    tmp: &mut TempRuns,
    stop: &Stop,
) -> Result<ProcessRun> {
    let dir = tmp.dir(&format!("processes-{run_id}"))?;
    let mut rec = recorder_for(plan, &dir)?;
    let opts = ProcessOptions {
        run_id: run_id.clone(),
        pace: Pace::Max,
        out_dir: dir.clone(),
        scenario: plan.name.clone(),
        collect_ticks: true,
        taps: shoal_transport::ipc::DEFAULT_TAPS,
        intake: None,
        external,
        listen,
    };
    let outcome = match shoal_processes::run(plan, opts, &mut rec, stop, |_| {}) {
        Ok(o) => o,
        Err(ProcessError::Interrupted(i)) => {
            let _ = rec.close();
            return Err(i.into());
        }
        Err(e) => {
            let _ = rec.close();
            // Keep the children's logs for the report.
            let keep = std::env::temp_dir().join(format!("shoal-bench-failed-{run_id}"));
            let kept = std::fs::rename(&dir, &keep).is_ok();
            bail!(
                "process engine, {} agents (run {run_id}): {e}{}",
                plan.agents.len(),
                if kept {
                    format!(" (logs in {})", keep.join("logs").display())
                } else {
                    String::new()
                }
            );
        }
    };
    let recorded = finish_recording(rec, &outcome.outcome.final_states, plan)?;
    let _ = std::fs::remove_dir_all(&dir);
    let o = &outcome.outcome;
    Ok(ProcessRun {
        run_id,
        ticks_per_s: o.ticks as f64 / o.wall_s.max(1e-12),
        wall_s: o.wall_s,
        startup_s: o.startup_s,
        rescued: outcome.rescued.iter().map(|(_, n)| n).sum(),
        headers: outcome.ticks,
        digest: recorded.digest,
        communication: recorded.communication,
        sent_by: recorded.sent_by,
    })
}

/// Pool the per-tick figures of a process run. `plant_ns` is the plant's mean step (from the
/// inline loop), `cpus` the CPUs the agents share.
fn pool_headers(
    pool: &mut TickPool,
    headers: &[shoal_transport::lockstep::TickHeader],
    ticks: u64,
    plant_ns: f64,
    cpus: f64,
) {
    let mut prev: Option<u64> = None;
    for h in headers.iter().filter(|h| h.tick < ticks) {
        if let Some(p) = prev {
            let lat = h.t_ns.saturating_sub(p);
            let c = h.compute_ns as f64;
            let plant = plant_ns.min(c);
            let critical = plant + (c - plant) / cpus;
            pool.latency(lat);
            pool.compute_sum += c;
            pool.plant_sum += plant;
            pool.agents_sum += c - plant;
            pool.critical_sum += critical;
        }
        prev = Some(h.t_ns);
    }
}

struct Case {
    scenario: Scenario,
    followers: usize,
}

fn cases(opts: &LockstepOpts) -> Result<Vec<Case>> {
    let sizes = opts.sizes.clone().unwrap_or_else(|| {
        if opts.quick {
            QUICK_SIZES.to_vec()
        } else {
            SIZES.to_vec()
        }
    });
    let mut out = Vec::new();
    for n in sizes {
        let mut sc = swarm::generated(n);
        let ticks = ticks_for(n, opts.quick);
        sc.clip_duration(ticks as f64 * sc.dt_s)
            .map_err(|e| anyhow!("{e}"))?;
        out.push(Case {
            scenario: sc,
            followers: n,
        });
    }
    if opts.paper {
        let mut sc = Scenario::paper().map_err(|e| anyhow!("{e}"))?;
        let ticks = paper_ticks(opts.quick);
        if ticks != sc.ticks() {
            sc.clip_duration(ticks as f64 * sc.dt_s)
                .map_err(|e| anyhow!("{e}"))?;
        }
        let followers = sc.followers().count();
        out.push(Case {
            scenario: sc,
            followers,
        });
    }
    Ok(out)
}

/// Every repeat of one case on the three loops: inline, timed inline and processes.
struct CaseRuns {
    inline_tps: Vec<f64>,
    timed_tps: Vec<f64>,
    timed_startup: Vec<f64>,
    inline_pool: TickPool,
    inline_digest: String,
    timed_same: bool,
    proc_tps: Vec<f64>,
    proc_startup: Vec<f64>,
    proc_digests: Vec<String>,
    proc_headers: Vec<Vec<shoal_transport::lockstep::TickHeader>>,
    run_ids: Vec<String>,
    rescued: u64,
    communication: Option<Communication>,
}

/// Run a case `repeats` times, the engines interleaved so that a slow spell of the machine
/// touches both.
fn repeat_case(
    case: &Case,
    plan: &RunPlan,
    repeats: usize,
    tmp: &mut TempRuns,
    stop: &Stop,
) -> Result<CaseRuns> {
    let mut c = CaseRuns {
        inline_tps: Vec::new(),
        timed_tps: Vec::new(),
        timed_startup: Vec::new(),
        inline_pool: TickPool::new(),
        inline_digest: String::new(),
        timed_same: true,
        proc_tps: Vec::new(),
        proc_startup: Vec::new(),
        proc_digests: Vec::new(),
        proc_headers: Vec::new(),
        run_ids: Vec::new(),
        rescued: 0,
        communication: None,
    };
    for _ in 0..repeats {
        if stop.requested() {
            return Err(Interrupted.into());
        }
        let r = inline_once(plan, tmp, stop)?;
        c.inline_tps.push(r.ticks_per_s);
        c.inline_digest = r.digest;
        let t = inline_timed(plan, tmp, &mut c.inline_pool, stop)?;
        c.timed_tps.push(t.ticks_per_s);
        c.timed_startup.push(t.startup_s);
        c.timed_same &= t.digest == c.inline_digest;
        c.communication = Some(t.communication);
        let p = process_once(plan, tmp, stop)
            .with_context(|| format!("bench lockstep: {}", case.scenario.name))?;
        c.proc_tps.push(p.ticks_per_s);
        c.proc_startup.push(p.startup_s);
        c.proc_digests.push(p.digest.clone());
        c.rescued += p.rescued;
        c.run_ids.push(p.run_id.clone());
        c.proc_headers.push(p.headers);
    }
    Ok(c)
}

/// One engine's figures of a case, for [`LockstepResult`].
struct EngineRuns<'a> {
    engine: &'a str,
    pool: &'a TickPool,
    runs: &'a [f64],
    processes: usize,
    startup: &'a [f64],
    channel: Option<f64>,
    digest: String,
    same: bool,
    ids: Vec<String>,
    instrumented: Option<f64>,
    rescued: Option<u64>,
}

/// The inline and the process rows of a case.
fn case_rows(
    case: &Case,
    plan: &RunPlan,
    c: CaseRuns,
    repeats: usize,
    cpus: usize,
) -> Result<[LockstepResult; 2]> {
    let agents = plan.agents.len();
    let plant_ns = c.inline_pool.plant_sum / c.inline_pool.n.max(1) as f64;
    let shared = cpus.min(agents).max(1) as f64;
    let mut proc_pool = TickPool::new();
    for h in &c.proc_headers {
        pool_headers(&mut proc_pool, h, plan.ticks, plant_ns, shared);
    }
    let Some(comm) = c.communication else {
        bail!("bench lockstep: no runs");
    };
    let samples = comm.follower_triggers + comm.leader_samples_sent;
    let inline_median = median(&c.inline_tps);
    let row = |e: EngineRuns| {
        let tps = median(e.runs);
        let latency_mean = e.pool.mean_us(e.pool.latency_sum);
        let critical = e.pool.mean_us(e.pool.critical_sum);
        LockstepResult {
            engine: e.engine.into(),
            scenario: case.scenario.name.clone(),
            followers: case.followers,
            agents,
            processes: e.processes,
            ticks: plan.ticks,
            repeats,
            ticks_per_s: tps,
            ticks_per_s_runs: e.runs.to_vec(),
            ratio_to_inline: tps / inline_median.max(1e-12),
            latency: Percentiles::from_ns(&e.pool.latency),
            longest_us: e
                .pool
                .longest
                .iter()
                .map(|&ns| ns as f64 / 1000.0)
                .collect(),
            compute_us_per_tick: e.pool.mean_us(e.pool.compute_sum),
            plant_us_per_tick: e.pool.mean_us(e.pool.plant_sum),
            agents_us_per_tick: e.pool.mean_us(e.pool.agents_sum),
            channel_us_per_tick: e.channel,
            critical_path_us_per_tick: critical,
            overhead_us_per_tick: latency_mean - critical,
            startup_s: median(e.startup),
            instrumented_ticks_per_s: e.instrumented,
            trace_digest: e.digest,
            same_trace: e.same,
            samples_sent: samples,
            deliveries: comm.deliveries,
            run_ids: e.ids,
            rescued_wakeups: e.rescued,
            loaded: None,
        }
    };
    let inline_row = row(EngineRuns {
        engine: "inline",
        pool: &c.inline_pool,
        runs: &c.inline_tps,
        processes: 1,
        startup: &c.timed_startup,
        channel: Some(c.inline_pool.mean_us(c.inline_pool.channel_sum)),
        digest: c.inline_digest.clone(),
        same: c.timed_same,
        ids: Vec::new(),
        instrumented: Some(median(&c.timed_tps)),
        rescued: None,
    });
    let proc_row = row(EngineRuns {
        engine: "processes",
        pool: &proc_pool,
        runs: &c.proc_tps,
        processes: agents + 3,
        startup: &c.proc_startup,
        channel: None,
        digest: c.proc_digests.first().cloned().unwrap_or_default(),
        same: c.proc_digests.iter().all(|d| *d == c.inline_digest),
        ids: c.run_ids,
        instrumented: None,
        rescued: Some(c.rescued),
    });
    Ok([inline_row, proc_row])
}

/// Run the bench; stops with [`Interrupted`] once `stop` is set.
pub(crate) fn run_until(opts: &LockstepOpts, stop: &Stop) -> Result<LockstepReport> {
    let started = Instant::now();
    let meter = LoadMeter::start();
    let repeats = opts
        .repeats
        .unwrap_or(if opts.quick { 1 } else { 5 })
        .max(1);
    let cases = cases(opts)?;
    let mut tmp = TempRuns::new("lockstep")?;
    let cpus = affinity::allowed_cpus().len().max(1);
    let mut results = Vec::new();
    let mut notes = Vec::new();
    for (ci, case) in cases.iter().enumerate() {
        let plan = shoal_orchestrator::plan::build(&case.scenario);
        let runs = repeat_case(case, &plan, repeats, &mut tmp, stop)?;
        let [inline_row, proc_row] = case_rows(case, &plan, runs, repeats, cpus)?;
        if opts.progress {
            let (inline_median, proc_median) = (inline_row.ticks_per_s, proc_row.ticks_per_s);
            eprintln!(
                "[{}/{}] {:<10} {:>3} followers {:>6} ticks × {repeats}: inline {:>9.0} ticks/s, \
                 processes {:>8.0} ticks/s ({:.3}×), p50 {:.1} µs, overhead {:.1} µs/tick",
                ci + 1,
                cases.len(),
                case.scenario.name,
                case.followers,
                plan.ticks,
                inline_median,
                proc_median,
                proc_median / inline_median.max(1e-12),
                proc_row.latency.p50_us,
                proc_row.overhead_us_per_tick,
            );
        }
        if !proc_row.same_trace {
            notes.push(format!(
                "{}: the process engine's trace differs from the inline engine's",
                case.scenario.name
            ));
        }
        results.push(inline_row);
        results.push(proc_row);
    }
    let loaded = if opts.load > 0 {
        let (settings, more) = loaded_phase(opts, &cases, repeats, &mut results, &mut tmp, stop)?;
        notes.extend(more);
        Some(settings)
    } else {
        None
    };
    drop(tmp);
    let left = leftover_shm(results.iter().flat_map(|r| {
        let loaded = r.loaded.iter().flat_map(|l| l.run_ids.iter());
        r.run_ids.iter().chain(loaded).map(String::as_str)
    }));
    if !left.is_empty() {
        notes.push(format!("left in /dev/shm: {}", left.join(", ")));
    }
    let load = meter.finish();
    notes.push(load.describe());
    notes.push(
        "the recorder (CSV rows and the trace digest) runs on its own thread in the benching \
         process in both engines, sharing the same CPUs"
            .into(),
    );
    let settings = lockstep_settings(opts, &cases, repeats, load, loaded, started);
    let mut doc = BenchDoc::new("lockstep", settings, results);
    doc.checks = checks(&doc.results);
    if let Some(l) = &doc.settings.loaded {
        doc.checks.extend(loaded_checks(&doc.results, l));
    }
    doc.notes = notes;
    Ok(doc)
}

/// The settings block of the JSON document: what ran, and what each figure means.
fn lockstep_settings(
    opts: &LockstepOpts,
    cases: &[Case],
    repeats: usize,
    load: Load,
    loaded: Option<LoadedSettings>,
    started: Instant,
) -> LockstepSettings {
    LockstepSettings {
        quick: opts.quick,
        repeats,
        sizes: cases
            .iter()
            .filter(|c| c.scenario.name != "paper")
            .map(|c| c.followers)
            .collect(),
        ticks: cases
            .iter()
            .map(|c| CaseTicks {
                scenario: c.scenario.name.clone(),
                followers: c.followers,
                ticks: c.scenario.ticks(),
            })
            .collect(),
        pace: "max".into(),
        wait_spin_us: lockstep_budget().0,
        wait_yield_us: lockstep_budget().1,
        swarm: "generated: followers on a grid behind the paper's sine leader (10 per row), odd \
            ids USVs, even ids AUVs, leader reference, dynamic trigger with the formation \
            hold, sparse base graph (leader to 3 of the first row; each follower to its row \
            neighbours and the one behind), no faults"
            .into(),
        ticks_per_s_metric: "ticks / tick-loop wall time, median over the repeats; \
                         ratio_to_inline = processes / inline medians"
            .into(),
        latency_metric: "p50_us..max_us: per-tick latency pooled over every tick but tick 0 of \
                     every repeat. processes: difference of the CLOCK_MONOTONIC times at \
                     which the plant published consecutive records; inline: one iteration \
                     of the instrumented inline loop"
            .into(),
        compute_metric: "compute_us_per_tick: mean plant step + sum of agent steps (CPU time \
                     summed over processes); critical_path_us_per_tick: inline = compute + \
                     channel (serial); processes = p + (compute − p) / min(CPUs, agents), p = \
                     the plant step measured inline at the same size"
            .into(),
        overhead_metric: "overhead_us_per_tick = mean latency − mean critical path: handoffs \
                      (publish, wake, wait, context switches), the channel process, the \
                      orchestrator and recorder threads' CPU share; inline: the recorder \
                      handoff and loop bookkeeping"
            .into(),
        load,
        loaded,
        elapsed_s: started.elapsed().as_secs_f64(),
    }
}

/// The loaded phase of `--load N`: start the busy loops, run every case again (both engines,
/// `repeats` times, interleaved like the quiet runs) and attach the figures to the quiet rows
/// in `results`. Returns the phase's settings and its notes. The loops are stopped before this
/// returns, whichever way it returns.
fn loaded_phase(
    opts: &LockstepOpts,
    cases: &[Case],
    repeats: usize,
    results: &mut [LockstepResult],
    tmp: &mut TempRuns,
    stop: &Stop,
) -> Result<(LoadedSettings, Vec<String>)> {
    let meter = LoadMeter::start();
    let busy = BusyLoops::start(opts.load)?;
    let pids = busy.pids();
    let sched = busy.sched();
    let described: Vec<String> = pids
        .iter()
        .zip(&sched)
        .map(|(pid, s)| match s {
            Some((n, p)) => format!("pid {pid} nice {n} {}", policy_name(*p)),
            None => format!("pid {pid} unreadable"),
        })
        .collect();
    // Always (not only with `progress`): the loaded phase is the long one, and a log should say
    // which processes were the load and how they were scheduled.
    eprintln!(
        "bench lockstep: loaded phase: {} case(s) × {repeats} again beside {} busy loop(s) ({})",
        cases.len(),
        opts.load,
        described.join(", ")
    );
    for (ci, case) in cases.iter().enumerate() {
        let plan = shoal_orchestrator::plan::build(&case.scenario);
        let mut inline_runs = LoadedRuns::default();
        let mut proc_runs = LoadedRuns::default();
        for _ in 0..repeats {
            if stop.requested() {
                return Err(Interrupted.into());
            }
            match inline_once(&plan, tmp, stop) {
                Ok(r) => inline_runs.finished(r.ticks_per_s, r.digest),
                Err(e) if e.is::<Interrupted>() => return Err(e),
                Err(e) => inline_runs.failed(&e),
            }
            match process_once(&plan, tmp, stop) {
                Ok(p) => {
                    proc_runs.finished(p.ticks_per_s, p.digest);
                    proc_runs.rescued += p.rescued;
                    proc_runs.run_ids.push(p.run_id);
                }
                Err(e) if e.is::<Interrupted>() => return Err(e),
                Err(e) => proc_runs.failed(&e),
            }
        }
        let name = &case.scenario.name;
        let mut ratios = [0.0; 2];
        for (i, (engine, runs)) in [("inline", inline_runs), ("processes", proc_runs)]
            .into_iter()
            .enumerate()
        {
            let Some(row) = results
                .iter_mut()
                .find(|r| r.scenario == *name && r.engine == engine)
            else {
                bail!("bench lockstep: no quiet {engine} row for {name}");
            };
            let l = runs.result(opts.load, row, engine == "processes");
            ratios[i] = l.ratio_to_quiet;
            row.loaded = Some(l);
        }
        if opts.progress {
            eprintln!(
                "[{}/{}] {name:<10} beside {} busy loop(s): inline {:.3}× quiet, processes \
                 {:.3}× quiet",
                ci + 1,
                cases.len(),
                opts.load,
                ratios[0],
                ratios[1],
            );
        }
    }
    let (busy_loop_cpus, alive_at_end) = busy.finish();
    let load = meter.finish();
    let mut notes = vec![format!("loaded phase: {}", load.describe())];
    let niced: Vec<&String> = described
        .iter()
        .zip(&sched)
        .filter(|(_, s)| !matches!(s, Some((0, p)) if *p as i32 == libc::SCHED_OTHER))
        .map(|(d, _)| d)
        .collect();
    if !niced.is_empty() {
        notes.push(format!(
            "busy loops not at nice 0, SCHED_OTHER (the bench's own setting, which it may not \
             undo): {}",
            niced
                .iter()
                .map(|d| d.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let exe = std::env::current_exe().map_or_else(|_| "shoal".into(), |p| p.display().to_string());
    let settings = LoadedSettings {
        busy_loops: opts.load,
        command: format!("{exe} {BUSY_LOOP_COMMAND} --parent {}", std::process::id()),
        pids,
        nice: sched.iter().map(|s| s.map(|(n, _)| n)).collect(),
        policy: sched
            .iter()
            .map(|s| s.map_or_else(|| "unknown".into(), |(_, p)| policy_name(p)))
            .collect(),
        busy_loop_cpus,
        alive_at_end,
        load,
        ratio_metric: "loaded.ticks_per_s: median ticks / tick-loop wall time of the runs beside \
                       the busy loops; loaded.ratio_to_quiet = loaded / quiet medians of the \
                       same engine and case, measured in the same bench run"
            .into(),
    };
    Ok((settings, notes))
}

/// The loaded runs of one engine on one case.
#[derive(Default)]
struct LoadedRuns {
    tps: Vec<f64>,
    digests: Vec<String>,
    errors: Vec<String>,
    rescued: u64,
    run_ids: Vec<String>,
}

impl LoadedRuns {
    fn finished(&mut self, ticks_per_s: f64, digest: String) {
        self.tps.push(ticks_per_s);
        self.digests.push(digest);
    }

    fn failed(&mut self, e: &anyhow::Error) {
        self.errors.push(format!("{e:#}"));
    }

    /// The figures beside the quiet `row` of the same engine and case.
    fn result(self, busy_loops: usize, row: &LockstepResult, processes: bool) -> LoadedResult {
        let tps = median(&self.tps);
        let same = self.errors.is_empty() && self.digests.iter().all(|d| *d == row.trace_digest);
        LoadedResult {
            busy_loops,
            quiet_ticks_per_s: row.ticks_per_s,
            ticks_per_s: tps,
            ratio_to_quiet: tps / row.ticks_per_s.max(1e-12),
            runs: self.tps.len() + self.errors.len(),
            finished: self.tps.len(),
            errors: self.errors,
            trace_digest: self.digests.first().cloned().unwrap_or_default(),
            same_trace_as_quiet: same,
            rescued_wakeups: processes.then_some(self.rescued),
            ticks_per_s_runs: self.tps,
            run_ids: self.run_ids,
        }
    }
}

/// /dev/shm entries of the given process-engine runs that are still there.
pub(crate) fn leftover_shm<'a>(run_ids: impl Iterator<Item = &'a str>) -> Vec<String> {
    let prefixes: Vec<String> = run_ids.map(shoal_processes::registry::iox_prefix).collect();
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| prefixes.iter().any(|p| n.starts_with(p.as_str())))
                .collect()
        })
        .unwrap_or_default()
}

fn checks(rs: &[LockstepResult]) -> Vec<Check> {
    let mut out = Vec::new();
    let procs: Vec<&LockstepResult> = rs.iter().filter(|r| r.engine == "processes").collect();
    let same = procs.iter().filter(|r| r.same_trace).count();
    out.push(Check::at_least(
        "process engine trace = inline engine trace (cases)",
        same as f64 / procs.len().max(1) as f64,
        1.0,
        format!("{same} of {} cases bit-identical", procs.len()),
    ));
    let inl: Vec<&LockstepResult> = rs.iter().filter(|r| r.engine == "inline").collect();
    let ratios: Vec<f64> = inl
        .iter()
        .map(|r| r.instrumented_ticks_per_s.unwrap_or(0.0) / r.ticks_per_s.max(1e-12))
        .collect();
    if !ratios.is_empty() {
        let all: Vec<String> = inl
            .iter()
            .zip(&ratios)
            .map(|(r, q)| format!("{} {q:.2}", r.scenario))
            .collect();
        out.push(Check::at_least(
            "instrumented inline loop / inline engine speed (median over cases)",
            median(&ratios),
            0.85,
            format!("the timers cost little: {}", all.join(", ")),
        ));
    }
    if let Some(p) = procs.iter().find(|r| r.scenario == "paper") {
        out.push(goals::PAPER_PROCESSES.check(
            "process engine, paper scenario: ticks/s",
            p.ticks_per_s,
            format!(
                "{:.0} ticks/s, {:.3}× inline ({} ticks × {})",
                p.ticks_per_s, p.ratio_to_inline, p.ticks, p.repeats
            ),
        ));
    }
    if let Some(i) = inl.iter().find(|r| r.scenario == "paper") {
        out.push(goals::PAPER_INLINE.check(
            "inline engine, paper scenario, recorder on: ticks/s",
            i.ticks_per_s,
            format!(
                "{:.0} ticks/s ({} ticks × {})",
                i.ticks_per_s, i.ticks, i.repeats
            ),
        ));
    }
    if let Some(p) = procs
        .iter()
        .find(|r| r.followers == 100 && r.scenario != "paper")
    {
        out.push(goals::FOLLOWERS_100_PROCESSES.check(
            "process engine, 100 followers: ticks/s",
            p.ticks_per_s,
            format!(
                "{:.0} ticks/s, {} processes, {:.3}× inline",
                p.ticks_per_s, p.processes, p.ratio_to_inline
            ),
        ));
    }
    out
}

/// The checks of `--load N`.
fn loaded_checks(rs: &[LockstepResult], settings: &LoadedSettings) -> Vec<Check> {
    let mut out = Vec::new();
    let n = settings.busy_loops;
    let loaded: Vec<(&LockstepResult, &LoadedResult)> = rs
        .iter()
        .filter_map(|r| r.loaded.as_ref().map(|l| (r, l)))
        .collect();
    let good = loaded
        .iter()
        .filter(|(_, l)| l.finished == l.runs && l.runs > 0 && l.same_trace_as_quiet)
        .count();
    let bad: Vec<String> = loaded
        .iter()
        .filter(|(_, l)| !(l.finished == l.runs && l.runs > 0 && l.same_trace_as_quiet))
        .map(|(r, l)| {
            format!(
                "{} {}: {} of {} finished{}{}",
                r.scenario,
                r.engine,
                l.finished,
                l.runs,
                if l.same_trace_as_quiet {
                    ""
                } else {
                    ", trace differs from the quiet one"
                },
                l.errors
                    .first()
                    .map_or(String::new(), |e| format!(" ({e})"))
            )
        })
        .collect();
    out.push(Check::at_least(
        "loaded runs finished with the quiet run's trace digest (cases × engines)",
        good as f64 / loaded.len().max(1) as f64,
        1.0,
        if bad.is_empty() {
            format!(
                "{good} of {}: every loaded run finished, bit-identical to its quiet run",
                loaded.len()
            )
        } else {
            format!("{good} of {}; {}", loaded.len(), bad.join("; "))
        },
    ));
    if let Some((r, l)) = loaded
        .iter()
        .find(|(r, _)| r.scenario == "paper" && r.engine == "processes")
    {
        out.push(goals::PAPER_LOADED_RATIO.check(
            &format!(
                "process engine, paper scenario: loaded / quiet ticks/s beside {n} busy loop(s)"
            ),
            l.ratio_to_quiet,
            format!(
                "{:.0} loaded against {:.0} quiet ticks/s ({} ticks × {})",
                l.ticks_per_s, l.quiet_ticks_per_s, r.ticks, r.repeats,
            ),
        ));
    }
    let ordinary = settings
        .nice
        .iter()
        .zip(&settings.policy)
        .filter(|(nice, policy)| **nice == Some(0) && *policy == "SCHED_OTHER")
        .count();
    out.push(Check::at_least(
        "busy loops at nice 0, SCHED_OTHER, running through the loaded phase",
        ordinary.min(settings.alive_at_end) as f64 / n.max(1) as f64,
        1.0,
        format!(
            "{ordinary} of {n} at nice 0 SCHED_OTHER, {} alive at the end, {:.2} CPUs used on \
             average",
            settings.alive_at_end, settings.busy_loop_cpus
        ),
    ));
    out
}

impl BenchDoc<LockstepResult, LockstepSettings> {
    /// The human-readable table (what `shoal bench lockstep` prints without `--json`).
    pub(crate) fn table(&self) -> String {
        use std::fmt::Write as _;
        let h = &self.hardware;
        let mut s = String::new();
        let loaded = self.settings.loaded.as_ref();
        let _ = writeln!(
            s,
            "shoal bench lockstep{}{} — {}; {} repeat(s) per case, medians",
            if self.settings.quick { " --quick" } else { "" },
            loaded.map_or(String::new(), |l| format!(" --load {}", l.busy_loops)),
            h.summary(),
            self.settings.repeats
        );
        let _ = writeln!(
            s,
            "latency per tick (µs, pooled over repeats); compute = plant + Σ agent steps; \
             critical = estimated critical path; overhead = mean latency − critical"
        );
        if let Some(l) = loaded {
            let _ = writeln!(
                s,
                "loaded = ticks/s of the same case beside {} busy loop(s) (`shoal busy-loop`, \
                 nice 0, SCHED_OTHER; {:.2} CPUs used), ×quiet = loaded / quiet ticks/s",
                l.busy_loops, l.busy_loop_cpus
            );
        }
        let _ = write!(
            s,
            "\n{:<10} {:<10} {:>4} {:>5} {:>6} | {:>9} {:>7} | {:>8} {:>8} {:>8} {:>8} {:>9} | {:>8} {:>8} {:>8} {:>8} | {:>7} {:>7}",
            "scenario",
            "engine",
            "foll",
            "procs",
            "ticks",
            "ticks/s",
            "×inline",
            "p50",
            "p90",
            "p99",
            "p99.9",
            "max",
            "mean",
            "compute",
            "critical",
            "overhead",
            "startup",
            "rescued"
        );
        if loaded.is_some() {
            let _ = write!(s, " | {:>9} {:>7}", "loaded", "×quiet");
        }
        let _ = writeln!(s);
        for r in &self.results {
            let _ = write!(
                s,
                "{:<10} {:<10} {:>4} {:>5} {:>6} | {:>9.0} {:>7.3} | {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>9.1} | {:>8.1} {:>8.1} {:>8.1} {:>8.1} | {:>6.2}s {:>7}",
                r.scenario,
                r.engine,
                r.followers,
                r.processes,
                r.ticks,
                r.ticks_per_s,
                r.ratio_to_inline,
                r.latency.p50_us,
                r.latency.p90_us,
                r.latency.p99_us,
                r.latency.p999_us,
                r.latency.max_us,
                r.latency.mean_us,
                r.compute_us_per_tick,
                r.critical_path_us_per_tick,
                r.overhead_us_per_tick,
                r.startup_s,
                r.rescued_wakeups.map_or("–".to_string(), |n| n.to_string())
            );
            if let Some(l) = &r.loaded {
                if l.finished == 0 {
                    let _ = write!(s, " | {:>9} {:>7}", "failed", "–");
                } else {
                    let _ = write!(s, " | {:>9.0} {:>7.3}", l.ticks_per_s, l.ratio_to_quiet);
                }
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(s);
        super::write_footer(
            &mut s,
            &self.checks,
            &self.notes,
            self.settings.elapsed_s,
            3,
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_tick_budgets() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(ticks_for(10, false), 20_000);
        assert_eq!(ticks_for(100, false), 2_000);
        assert!(ticks_for(20, true) <= 1_000);
    }

    #[test]
    fn the_timed_inline_loop_reproduces_the_inline_engine() {
        let mut sc = swarm::generated(3);
        sc.clip_duration(3.0).expect("clip");
        let plan = shoal_orchestrator::plan::build(&sc);
        let mut tmp = TempRuns::new("lockstep-test").expect("tmp");
        let real = inline_once(&plan, &mut tmp, &Stop::new()).expect("inline");
        let mut pool = TickPool::new();
        let timed = inline_timed(&plan, &mut tmp, &mut pool, &Stop::new()).expect("timed");
        assert_eq!(real.digest, timed.digest);
        assert_eq!(pool.n, plan.ticks - 1);
        assert!(pool.compute_sum > 0.0 && pool.latency_sum >= pool.compute_sum);
    }

    #[test]
    fn proc_stat_gives_the_nice_and_policy_the_kernel_reports() {
        let Some((nice, policy, cpu_s)) = proc_sched(std::process::id()) else {
            panic!("/proc/<pid>/stat of this process unreadable");
        };
        // SAFETY: neither call has preconditions; both read this thread's settings, which it
        // inherited from the process's main thread.
        let (want_nice, want_policy) = unsafe {
            (
                libc::getpriority(libc::PRIO_PROCESS, 0),
                libc::sched_getscheduler(0),
            )
        };
        assert_eq!(nice, i64::from(want_nice));
        assert_eq!(policy as i32, want_policy);
        assert!(cpu_s >= 0.0);
        assert_eq!(policy_name(libc::SCHED_OTHER as u32), "SCHED_OTHER");
        assert!(proc_sched(u32::MAX).is_none());
    }

    #[test]
    fn headers_pool_into_latency_and_critical_path() {
        use shoal_transport::lockstep::TickHeader;
        let headers: Vec<TickHeader> = (0..=4)
            .map(|k| TickHeader {
                tick: k,
                t_ns: 1_000_000 + k * 50_000,
                compute_ns: 30_000,
            })
            .collect();
        let mut pool = TickPool::new();
        pool_headers(&mut pool, &headers, 4, 10_000.0, 2.0);
        // Ticks 1..3 (tick 4 is the final state): 50 µs each, critical 10 + 20/2 = 20 µs.
        assert_eq!(pool.n, 3);
        assert!((pool.mean_us(pool.latency_sum) - 50.0).abs() < 1e-9);
        assert!((pool.mean_us(pool.critical_sum) - 20.0).abs() < 1e-9);
        assert!((pool.mean_us(pool.compute_sum) - 30.0).abs() < 1e-9);
    }
}
