//! `shoal run`: the run folder, the engine, the progress bar, `metrics.json` and the Table-2
//! summary beside the paper's numbers.

use crate::term::out;
use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The git commit this build was made from (`git describe --always --dirty`, by build.rs).
pub const BUILD_GIT: &str = env!("SHOAL_GIT");

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use shoal_agents::LeaderReference;
use shoal_engine::inline::{self, EngineError};
use shoal_engine::{LoopOutcome, RunPlan, Stop};
use shoal_processes::{Pace, ProcessError, ProcessOptions};

use crate::live::LiveControl;
use crate::metrics::{Metrics, Wakeups};
use crate::record::live::LiveServer;
use crate::record::{Recorder, RecorderSetup, RecorderThread};
use crate::scenario::Scenario;
use crate::summary;

/// Which engine runs the cores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EngineKind {
    /// One process per vehicle over iceoryx2.
    Processes,
    /// Every core in this process: the reference and the fast path.
    Inline,
}

impl EngineKind {
    pub(crate) fn name(self) -> &'static str {
        match self {
            EngineKind::Processes => "processes",
            EngineKind::Inline => "inline",
        }
    }
}

/// Everything `shoal run` was asked for, after parsing.
#[derive(Debug, Clone)]
pub struct RunRequest {
    /// The resolved scenario, after `--seed`, `--duration` and `--faults`.
    pub scenario: Scenario,
    /// `--engine`.
    pub engine: EngineKind,
    /// `--pace` (process engine).
    pub pace: Pace,
    /// `--out`: the run folder; `runs/<scenario>-<run id>/` when `None`.
    pub out: Option<PathBuf>,
    /// `--force`: write into a non-empty `--out` folder.
    pub force: bool,
    /// `--quiet`: no progress bar.
    pub quiet: bool,
    /// What `--duration` changed and what looked implausible before the run
    /// (`checks::before_run`): printed before the run, and the first of metrics.json's `notes`.
    pub notes: Vec<String>,
    /// Write the figures and report.html at the end.
    pub report: bool,
    /// `--live`: serve the run to Foxglove on this address.
    pub live: Option<std::net::SocketAddr>,
    /// `--wait-viewer`: start tick 0 once a viewer subscribed.
    pub wait_viewer: bool,
    /// `--taps`: outside readers the run's tappable services admit.
    pub taps: usize,
    /// `--external` and the scenario's external vehicles, with their timeouts.
    pub external: shoal_processes::ExternalAgents,
    /// `--listen`: the zenoh endpoint the run's bridge listens on, and its secrets.
    pub listen: Option<shoal_processes::access::Listen>,
}

/// How a run ended, mapped to the exit code by `main`.
#[derive(Debug)]
pub enum RunEnd {
    /// Every tick ran.
    Done(Box<Metrics>),
    /// It ended early – a signal (exit 130/143) or a failure (exit 3) – and the folder holds
    /// what was recorded up to there, closed so that every reader accepts it.
    Stopped {
        /// 130 (SIGINT), 143 (SIGTERM) or 3.
        exit_code: u8,
        /// The one line that says where the run stopped and why.
        line: String,
        /// `metrics.json` of the partial run, when it could be written.
        metrics: Option<Box<Metrics>>,
    },
}

/// A unique, short run id: also the iceoryx2 prefix of the process engine.
pub fn new_run_id() -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos()),
    );
    h.write_u32(std::process::id());
    format!("{:08x}", h.finish() as u32)
}

/// A [`Stop`] that SIGINT and SIGTERM set: the first signal asks the run to stop (flush,
/// clean up, exit 130/143).
pub fn stop_on_signals() -> anyhow::Result<Stop> {
    let stop = Stop::new();
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let s = stop.clone();
        // SAFETY: the handler only stores to atomics, which is async-signal-safe.
        unsafe { signal_hook::low_level::register(sig, move || s.request(sig)) }
            .context("installing the signal handler")?;
    }
    Ok(stop)
}

/// Create the run folder: `--out DIR` (new, or existing and empty; non-empty needs `--force`), or
/// `runs/<scenario>-<run id>/`.
pub fn prepare_dir(
    out: Option<&Path>,
    force: bool,
    scenario: &str,
    run_id: &str,
) -> Result<PathBuf, String> {
    let dir = match out {
        Some(d) => d.to_path_buf(),
        None => PathBuf::from("runs").join(format!("{scenario}-{run_id}")),
    };
    if dir.exists() {
        if !dir.is_dir() {
            return Err(format!("{}: exists and is not a folder", dir.display()));
        }
        let non_empty = fs::read_dir(&dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?
            .next()
            .is_some();
        if non_empty && !force {
            return Err(format!(
                "{}: folder is not empty (use --force to write into it)",
                dir.display()
            ));
        }
    }
    fs::create_dir_all(&dir)
        .map_err(|e| format!("{}: cannot create the run folder: {e}", dir.display()))?;
    Ok(dir)
}

/// Why a run's loop ended before its last tick.
enum Early {
    /// A signal, during the loop or while waiting for a viewer.
    Interrupted,
    /// The engine failed.
    Failed(anyhow::Error),
}

/// A `shoal run` under way: what each stage of [`execute`] needs.
struct Run<'a> {
    req: &'a RunRequest,
    plan: RunPlan,
    dir: &'a Path,
    run_id: &'a str,
    stop: &'a Stop,
    /// When `execute` was called: start-up is the time from here not spent in the loop.
    started: Instant,
}

/// Run a prepared request. Prints the run id first; returns the metrics or the signal.
pub fn execute(req: &RunRequest, dir: &Path, run_id: &str, stop: &Stop) -> anyhow::Result<RunEnd> {
    let started = Instant::now();
    let sc = &req.scenario;
    fs::write(dir.join("scenario.resolved.toml"), sc.to_resolved_toml())
        .with_context(|| format!("{}: writing scenario.resolved.toml", dir.display()))?;
    let run = Run {
        req,
        plan: crate::plan::build(sc),
        dir,
        run_id,
        stop,
        started,
    };
    let (mut recorder, live) = run.start_recording()?;
    let waited = match &live {
        Some(server) if req.wait_viewer => {
            out!("live: waiting for a viewer to subscribe");
            server.wait_for_viewer(stop)
        }
        _ => Ok(()),
    };
    let bar = run.progress_bar();
    let tick_progress = |k: u64| {
        if let Some(b) = &bar {
            b.at(k);
        }
    };
    let (result, wakeups) = if waited.is_err() {
        (Err(Early::Interrupted), None)
    } else {
        run.run_engine(&mut recorder, tick_progress)
    };
    if let Some(b) = &bar {
        b.clear();
    }
    match result {
        Ok(outcome) => run.finish(recorder, live, &outcome, wakeups),
        Err(early) => run.stopped_early(recorder, live, early),
    }
}

impl Run<'_> {
    /// The recorder on its thread, and the live view when `--live` asks for one.
    fn start_recording(&self) -> anyhow::Result<(RecorderThread, Option<LiveServer>)> {
        let dir = self.dir;
        let setup = recorder_setup(&self.plan);
        let live = match self.req.live {
            Some(addr) => Some(LiveServer::start(addr, &setup.roster)?),
            None => None,
        };
        let mut recorder = Recorder::create(dir, setup)
            .with_context(|| format!("{}: creating the recording", dir.display()))?;
        let live = live.map(|(server, sink)| {
            recorder.set_live(sink);
            out!(
                "live: {} (Foxglove: Open connection → Foxglove WebSocket; layout docs/foxglove/shoal.layout.json)",
                server.url()
            );
            server
        });
        let recorder = RecorderThread::spawn(recorder).context("starting the recorder")?;
        Ok((recorder, live))
    }

    /// The progress bar, unless `--quiet` or stderr is not a terminal.
    fn progress_bar(&self) -> Option<Progress> {
        let plan = &self.plan;
        (!self.req.quiet && std::io::stderr().is_terminal()).then(|| {
            let starting = match self.req.engine {
                EngineKind::Inline => "building the cores".to_string(),
                EngineKind::Processes => format!(
                    "starting {} processes (plant, channel, {} agents)",
                    plan.agents.len() + 2,
                    plan.agents.len()
                ),
            };
            Progress::new(plan.ticks, plan.dt, &starting)
        })
    }

    /// The loop on the requested engine: its outcome, and the process engine's wake-ups.
    fn run_engine(
        &self,
        recorder: &mut RecorderThread,
        tick_progress: impl FnMut(u64),
    ) -> (Result<LoopOutcome, Early>, Option<Wakeups>) {
        if self.req.engine == EngineKind::Processes {
            return self.run_processes(recorder, tick_progress);
        }
        let result = match inline::run(&self.plan, recorder, self.stop, tick_progress) {
            Ok(mut o) => {
                o.startup_s = (self.started.elapsed().as_secs_f64() - o.wall_s).max(0.0);
                Ok(o)
            }
            Err(EngineError::Interrupted(_)) => Err(Early::Interrupted),
            Err(e) => Err(Early::Failed(anyhow::Error::new(e))),
        };
        (result, None)
    }

    fn run_processes(
        &self,
        recorder: &mut RecorderThread,
        tick_progress: impl FnMut(u64),
    ) -> (Result<LoopOutcome, Early>, Option<Wakeups>) {
        let req = self.req;
        let mut live = LiveControl::new(req.scenario.clone(), self.dir);
        let opts = ProcessOptions {
            run_id: self.run_id.to_string(),
            pace: req.pace,
            out_dir: self.dir.to_path_buf(),
            scenario: req.scenario.name.clone(),
            collect_ticks: false,
            taps: req.taps,
            intake: Some(&mut live),
            external: req.external.clone(),
            listen: req.listen.clone(),
        };
        match shoal_processes::run(&self.plan, opts, recorder, self.stop, tick_progress) {
            Ok(o) => {
                let wakeups = Wakeups {
                    rescued: o.rescued.iter().map(|(_, n)| n).sum(),
                    processes_reporting: o.rescued.len(),
                    by_process: o.rescued.into_iter().collect(),
                };
                (Ok(o.outcome), Some(wakeups))
            }
            Err(ProcessError::Interrupted(_)) => (Err(Early::Interrupted), None),
            Err(e) => (Err(Early::Failed(anyhow::Error::new(e))), None),
        }
    }

    /// Close what was recorded so far and write the partial run's metrics.json.
    fn stopped_early(
        &self,
        recorder: RecorderThread,
        live: Option<LiveServer>,
        early: Early,
    ) -> anyhow::Result<RunEnd> {
        let (dir, dt) = (self.dir, self.plan.dt);
        let recorder = recorder.close().context("closing the recording")?;
        stop_live(live, &recorder);
        let t = recorder.t_reached();
        let interrupted = matches!(early, Early::Interrupted);
        let (exit_code, why) = match early {
            Early::Interrupted => (
                self.stop.exit_code() as u8,
                format!("interrupted by {}", signal_name(self.stop.exit_code())),
            ),
            Early::Failed(e) => (3, format!("{e:#}")),
        };
        let why = match recorder.failure() {
            Some(f) if interrupted || !why.contains(&f) => format!("{why} ({f})"),
            _ => why,
        };
        let partial = LoopOutcome {
            ticks: recorder.ticks_recorded(),
            wall_s: self.started.elapsed().as_secs_f64(),
            startup_s: 0.0,
            final_states: Vec::new(),
            channel_digest: None,
        };
        let mut m = self.metrics(&recorder, &partial);
        m.complete = false;
        m.startup_s = None;
        m.stopped = Some(why.clone());
        let written = write_metrics(dir, &m);
        let line = match &written {
            Ok(()) => format!(
                "{why}; stopped at t = {} s, the recording up to there is in {} (metrics.json: \"complete\": false)",
                fmt_time(t, dt),
                dir.display()
            ),
            Err(w) => format!("{why}; stopped at t = {} s ({w:#})", fmt_time(t, dt)),
        };
        Ok(RunEnd::Stopped {
            exit_code,
            line,
            metrics: written.ok().map(|()| Box::new(m)),
        })
    }

    /// Write the recording's last pieces and metrics.json of a run whose every tick ran.
    fn finish(
        &self,
        recorder: RecorderThread,
        live: Option<LiveServer>,
        outcome: &LoopOutcome,
        wakeups: Option<Wakeups>,
    ) -> anyhow::Result<RunEnd> {
        let dir = self.dir;
        let recorder = recorder
            .finish(&outcome.final_states)
            .with_context(|| format!("{}: writing the recording", dir.display()))?;
        stop_live(live, &recorder);
        let mut metrics = self.metrics(&recorder, outcome);
        metrics.wakeups = wakeups;
        metrics.notes.extend(crate::checks::after_run(
            &self.req.scenario,
            &metrics.followers,
        ));
        if let Some(f) = recorder.failure() {
            metrics.complete = false;
            metrics.stopped = Some(f.clone());
            let written = write_metrics(dir, &metrics);
            return Ok(RunEnd::Stopped {
                exit_code: 3,
                line: format!("writing the recording: {f}"),
                metrics: written.ok().map(|()| Box::new(metrics)),
            });
        }
        write_metrics(dir, &metrics)?;
        Ok(RunEnd::Done(Box::new(metrics)))
    }

    /// metrics.json of the run so far, with the request's notes.
    fn metrics(&self, recorder: &Recorder, outcome: &LoopOutcome) -> Metrics {
        let req = self.req;
        let mut m = assemble_metrics(
            recorder,
            &self.plan,
            &req.scenario,
            self.run_id,
            req.engine,
            outcome,
        );
        m.notes = req.notes.clone();
        m
    }
}

/// Close the live view's connections once the recorder is done.
fn stop_live(live: Option<LiveServer>, recorder: &Recorder) {
    if let Some(server) = live {
        server.stop();
        if let Some(n) = recorder.live_frames() {
            out!("live: {n} frames shown");
        }
    }
}

/// SIGINT or SIGTERM, from the exit code it maps to.
fn signal_name(exit_code: i32) -> &'static str {
    match exit_code - 128 {
        2 => "SIGINT",
        15 => "SIGTERM",
        _ => "a signal",
    }
}

fn write_metrics(dir: &Path, m: &Metrics) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(m).context("encoding metrics.json")?;
    fs::write(dir.join("metrics.json"), json + "\n")
        .with_context(|| format!("{}: writing metrics.json", dir.display()))
}

/// A simulated time as it is printed: the start of its tick, without float noise.
pub(crate) fn fmt_time(t: f64, dt: f64) -> String {
    shoal_protocol::time::tick_seconds((t / dt).round() as u64, dt).to_string()
}

/// What the recorder of a run needs to know before tick 0.
pub fn recorder_setup(plan: &RunPlan) -> RecorderSetup {
    RecorderSetup {
        dt: plan.dt,
        ticks: plan.ticks,
        record_every: plan.record_every,
        window_s: plan.window_s,
        roster: plan.roster.clone(),
        schedule: plan.schedule.clone(),
        leader: LeaderReference::new(plan.leader_path.clone()),
        leader_period_s: plan.leader_period_s,
    }
}

/// `metrics.json` of a finished run.
pub(crate) fn assemble_metrics(
    recorder: &Recorder,
    plan: &RunPlan,
    sc: &Scenario,
    run_id: &str,
    engine: EngineKind,
    outcome: &LoopOutcome,
) -> Metrics {
    let complete = recorder.complete();
    let span_s = if complete {
        plan.duration_s
    } else {
        recorder.t_reached()
    };
    let (followers, faults, communication, trace_digest) = recorder.summarize(span_s);
    Metrics {
        schema: 3,
        complete,
        t_reached_s: recorder.t_reached(),
        stopped: None,
        run_id: run_id.to_string(),
        shoal_version: env!("CARGO_PKG_VERSION").to_string(),
        git: BUILD_GIT.to_string(),
        hardware: crate::hardware::detect(),
        scenario: sc.name.clone(),
        engine: engine.name().to_string(),
        seed: sc.seed,
        dt_s: plan.dt,
        duration_s: plan.duration_s,
        ticks: outcome.ticks,
        wall_s: outcome.wall_s,
        startup_s: Some(outcome.startup_s),
        window_s: plan.window_s,
        followers,
        faults,
        communication,
        wakeups: None,
        notes: Vec::new(),
        feasibility: crate::checks::feasibility(sc),
        trace_digest,
        channel_digest: outcome
            .channel_digest
            .as_ref()
            .map(shoal_channel::digest::hex),
    }
}

/// Run a scenario on the inline engine keeping only its metrics (no files): sweeps.
pub fn metrics_only(sc: &Scenario, stop: &Stop) -> Result<Metrics, String> {
    let started = Instant::now();
    let plan = crate::plan::build(sc);
    let mut recorder = RecorderThread::spawn(Recorder::metrics_only(recorder_setup(&plan)))
        .map_err(|e| e.to_string())?;
    let mut outcome = match inline::run(&plan, &mut recorder, stop, |_| {}) {
        Ok(x) => x,
        Err(e) => {
            let _ = recorder.finish(&[]);
            return Err(e.to_string());
        }
    };
    let recorder = recorder
        .finish(&outcome.final_states)
        .map_err(|e| e.to_string())?;
    outcome.startup_s = (started.elapsed().as_secs_f64() - outcome.wall_s).max(0.0);
    Ok(assemble_metrics(
        &recorder,
        &plan,
        sc,
        "sweep",
        EngineKind::Inline,
        &outcome,
    ))
}

/// The progress bar of `shoal run`: the simulated time reached of the total, the speed as a
/// multiple of real time, and the time left.
struct Progress {
    bar: ProgressBar,
    dt: f64,
    total_s: f64,
    /// When the first tick was reported (the loop started; start-up is not speed).
    started: std::cell::Cell<Option<Instant>>,
}

impl Progress {
    fn new(ticks: u64, dt: f64, starting: &str) -> Self {
        let bar = ProgressBar::new(ticks);
        let style = ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
        bar.set_style(style);
        bar.set_message(format!("{starting}…"));
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        Self {
            bar,
            dt,
            total_s: ticks as f64 * dt,
            started: std::cell::Cell::new(None),
        }
    }

    /// The loop is at tick k.
    fn at(&self, k: u64) {
        let now = Instant::now();
        let started = *self.started.get().get_or_insert(now);
        self.started.set(Some(started));
        self.bar.set_position(k);
        let t = k as f64 * self.dt;
        let wall = now.duration_since(started).as_secs_f64();
        let mut msg = format!("{t:.1} / {:.1} s simulated", self.total_s);
        if wall > 0.2 && t > 0.0 {
            let speed = t / wall;
            let left = (self.total_s - t) / speed;
            msg.push_str(&format!(", {speed:.0}× real time, {left:.0} s left"));
        }
        self.bar.set_message(msg);
    }

    fn clear(&self) {
        self.bar.finish_and_clear();
    }
}

/// Print what the run found, beside the paper's Table 2 when the scenario is the paper's.
pub fn print_summary(m: &Metrics, dir: &Path, before_run: usize) {
    out!("{}", summary::render(m));
    for n in m.notes.iter().skip(before_run) {
        out!("note: {n}");
    }
    out!("run folder: {}", dir.display());
}

/// The figures and report.html of a finished run (a failure here does not fail the run).
pub fn write_report(dir: &Path) {
    match crate::report::write_report(dir) {
        Ok(s) => out!("report: {}", s.html.display()),
        Err(e) => eprintln!("warning: the report was not written: {e}"),
    }
}
