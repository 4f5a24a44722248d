//! `shoal bench taps`: what outside readers and outside agents cost the lockstep.
//!
//! # Method
//! * The paper scenario (`--quick`: its first 100 s), process engine, `--pace max`, each run a
//!   real run with its recorder (as `shoal bench lockstep` runs it).
//! * Rows: `none` (no tap, every agent the run's own); `2 taps` (two Rust taps of
//!   `shoal_processes::tap` on `records`, each on its own thread and iceoryx2 node in this
//!   process: one reads every message as it comes, polling every millisecond; the other attaches
//!   and never reads, a stopped reader); `USV 2 joined` (USV 2 external, driven by the built-in
//!   agent started as `shoal agent --join`); `USV 2 in Python` (USV 2 external, driven by
//!   `examples/python/pd_follower.py`, a PD formation keeper on the Python client, when python3
//!   with iceoryx2 is there: another controller, so another trace); with the `zenoh` feature,
//!   `USV 2 zenoh lo` and `USV 2 zenoh veth` (USV 2 driven by `shoal agent --join … --connect`
//!   through the run's zenoh bridge, on loopback, and from a network namespace of its own over a
//!   veth pair when `ip netns` is allowed). Taps and agents attach while the run starts up.
//! * `added_us_per_tick` (the zenoh rows) = 1e6/ticks_per_s − 1e6/(the `USV 2 joined` row's):
//!   what carrying USV 2's tick over zenoh adds to a tick, one round trip bridge → agent →
//!   bridge, that is two hops.
//! * The runs alternate (none, taps, joined, Python, none, …) so that a change of load on the
//!   shared machine hits every row alike; `ticks_per_s` = ticks / the tick loop's wall time,
//!   median over the repeats; `ratio_to_none` = the row's median over the `none` row's.
//! * The checks (taps: `ratio ≥ 0.9` and the same trace; joined: the same trace; Python: the
//!   same trace in every repeat) are reported, never asserted.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use serde::Serialize;
use shoal_engine::Stop;
use shoal_processes::tap::{self, TapMode, TapReport};

use super::lockstep::{TempRuns, leftover_shm, process_once_as};
use super::{BenchDoc, Check, attached_checks, median, write_footer};
use shoal_orchestrator::scenario::Scenario;

/// Options of `shoal bench taps`.
#[derive(Debug, Clone, Default)]
pub(crate) struct TapsOpts {
    pub quick: bool,
    pub progress: bool,
    /// Runs per row (default 3, `--quick` 1).
    pub repeats: Option<usize>,
    /// The Python agent of the `USV 2 in Python` row (None: no such row).
    pub python_agent: Option<PathBuf>,
}

/// The rows, in the order each repeat runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Row {
    None,
    Taps,
    Joined,
    Python,
    // Measured only with the `zenoh` feature.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    ZenohLoopback,
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    ZenohVeth,
}

impl Row {
    fn label(self) -> &'static str {
        match self {
            Row::None => "none",
            Row::Taps => "2 taps",
            Row::Joined => "USV 2 joined",
            Row::Python => "USV 2 in Python",
            Row::ZenohLoopback => "USV 2 zenoh lo",
            Row::ZenohVeth => "USV 2 zenoh veth",
        }
    }
}

/// The vehicle the agent rows drive from outside.
const EXTERNAL: &str = "USV 2";

/// The JSON document of `shoal bench taps --json`.
pub(crate) type TapsReport = BenchDoc<TapsResult, TapsSettings>;

#[derive(Debug, Clone, Serialize)]
pub(crate) struct TapsSettings {
    pub quick: bool,
    pub repeats: usize,
    pub scenario: String,
    pub ticks: u64,
    pub dt_s: f64,
    pub method: String,
    pub elapsed_s: f64,
}

/// One measured row.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct TapsResult {
    /// `none`, `2 taps`, `USV 2 joined` or `USV 2 in Python`.
    pub taps: String,
    pub ticks: u64,
    pub repeats: usize,
    /// Ticks per wall second of the tick loop (median over repeats).
    pub ticks_per_s: f64,
    /// Every repeat's figure, in run order.
    pub ticks_per_s_runs: Vec<f64>,
    /// This row's median over the `none` row's.
    pub ratio_to_none: f64,
    /// The reading tap: `records` messages read and ticks it missed, summed over the repeats.
    pub tap_messages: u64,
    pub tap_missed: u64,
    /// Whether every run of the row traced the first untapped run's digest (the Python row:
    /// its own first run's).
    pub same_trace: bool,
    pub trace_digest: String,
    /// The zenoh rows: µs a tick takes more than with USV 2 joined over iceoryx2 (one round
    /// trip, two hops).
    pub added_us_per_tick: Option<f64>,
    pub run_ids: Vec<String>,
}

struct Once {
    run_id: String,
    ticks_per_s: f64,
    digest: String,
    reading: TapReport,
}

fn run_once(
    plan: &shoal_engine::RunPlan,
    row: Row,
    python_agent: Option<&Path>,
    veth: Option<&Veth>,
    tmp: &mut TempRuns,
    stop: &Stop,
) -> Result<Once> {
    let run_id = shoal_orchestrator::run::new_run_id();
    let done = Arc::new(AtomicBool::new(false));
    let taps = if row == Row::Taps {
        vec![
            tap::spawn(&run_id, TapMode::Read, Arc::clone(&done)),
            tap::spawn(&run_id, TapMode::Hold, Arc::clone(&done)),
        ]
    } else {
        Vec::new()
    };
    let mut external = shoal_processes::ExternalAgents::default();
    let usv2 = plan
        .roster
        .vehicles()
        .find(|m| m.name == EXTERNAL)
        .map(|m| m.id)
        .ok_or_else(|| anyhow!("the paper scenario has no {EXTERNAL}"))?;
    let mut listen = None;
    let agent = match (row, python_agent) {
        (Row::Joined, _) => Some(joined_agent(&run_id)?),
        (Row::Python, Some(script)) => Some(python_agent_process(script, &run_id)?),
        (Row::ZenohLoopback | Row::ZenohVeth, _) => {
            let (l, child) = zenoh_agent(&run_id, usv2, row, veth)?;
            listen = Some(l);
            Some(child)
        }
        _ => None,
    };
    if agent.is_some() {
        external.ids.push(usv2);
        external.join_timeout = Duration::from_secs(30);
    }
    let run = process_once_as(plan, run_id.clone(), external, listen, tmp, stop);
    done.store(true, Ordering::Relaxed);
    let agent_err = agent.map(finish_agent);
    let mut reports = Vec::new();
    for t in taps {
        let report = t
            .join()
            .map_err(|_| anyhow!("a tap thread panicked"))?
            .map_err(|e| anyhow!("tap: {e}"))?;
        reports.push(report);
    }
    let run = match (run, agent_err) {
        (Ok(r), _) => r,
        (Err(e), Some(err)) if !err.is_empty() => bail!("{e} (the agent said: {err})"),
        (Err(e), _) => return Err(e),
    };
    if row == Row::Taps && !reports.iter().all(|r| r.attached) {
        bail!("run {run_id}: a tap never attached");
    }
    Ok(Once {
        run_id,
        ticks_per_s: run.ticks_per_s,
        digest: run.digest,
        reading: reports.first().copied().unwrap_or_default(),
    })
}

/// `shoal agent --join RUN --vehicle "USV 2"`: the built-in agent, joined by hand.
fn joined_agent(run_id: &str) -> Result<Child> {
    let exe = std::env::current_exe().map_err(|e| anyhow!("locating the shoal binary: {e}"))?;
    Command::new(exe)
        .args(["agent", "--join", run_id, "--vehicle", EXTERNAL])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| anyhow!("starting shoal agent --join: {e}"))
}

/// The network namespace of the `USV 2 zenoh veth` row (a unit type without the feature).
#[cfg(feature = "zenoh")]
type Veth = shoal_processes::remote::netns::VethNamespace;
#[cfg(not(feature = "zenoh"))]
type Veth = ();

/// `shoal agent --join RUN --vehicle "USV 2" --connect EP --secret S`, in the veth namespace
/// for that row, and what the run must listen with.
#[cfg(feature = "zenoh")]
fn zenoh_agent(
    run_id: &str,
    usv2: u32,
    row: Row,
    veth: Option<&Veth>,
) -> Result<(shoal_processes::access::Listen, Child)> {
    let (host, prefix) = match (row, veth) {
        (Row::ZenohVeth, Some(ns)) => (ns.host_ip.clone(), ns.exec_prefix().to_vec()),
        (Row::ZenohVeth, None) => bail!("no network namespace for the veth row"),
        _ => ("127.0.0.1".to_string(), Vec::new()),
    };
    let port = std::net::TcpListener::bind((host.as_str(), 0))
        .and_then(|l| l.local_addr())
        .map_err(|e| anyhow!("a free port on {host}: {e}"))?
        .port();
    let endpoint = format!("tcp/{host}:{port}");
    let listen = shoal_processes::access::Listen::new(&endpoint, &[usv2])
        .map_err(|e| anyhow!("drawing the secrets: {e}"))?;
    let secret = listen
        .vehicle(usv2)
        .map(ToString::to_string)
        .unwrap_or_default();
    let exe = std::env::current_exe().map_err(|e| anyhow!("locating the shoal binary: {e}"))?;
    let exe = exe.to_string_lossy().into_owned();
    let args = [
        exe.as_str(),
        "agent",
        "--join",
        run_id,
        "--vehicle",
        EXTERNAL,
        "--connect",
        &endpoint,
        "--secret",
        &secret,
    ];
    let argv: Vec<&str> = prefix.iter().map(String::as_str).chain(args).collect();
    let child = Command::new(argv[0])
        .args(&argv[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| anyhow!("starting {}: {e}", argv.join(" ")))?;
    Ok((listen, child))
}

#[cfg(not(feature = "zenoh"))]
fn zenoh_agent(
    _run_id: &str,
    _usv2: u32,
    _row: Row,
    _veth: Option<&Veth>,
) -> Result<(shoal_processes::access::Listen, Child)> {
    bail!("this shoal was built without the zenoh feature")
}

/// `python3 SCRIPT RUN` with the repository's Python client on the path.
fn python_agent_process(script: &Path, run_id: &str) -> Result<Child> {
    let mut cmd = Command::new("python3");
    cmd.arg(script)
        .arg(run_id)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if let Some(client) = python_client_dir(script) {
        cmd.env("PYTHONPATH", client);
    }
    cmd.spawn()
        .map_err(|e| anyhow!("starting python3 {}: {e}", script.display()))
}

/// `<repo>/python` for a script in `<repo>/examples/python/`, if it is there.
fn python_client_dir(script: &Path) -> Option<PathBuf> {
    let dir = script.parent()?.parent()?.parent()?.join("python");
    dir.join("shoal").is_dir().then_some(dir)
}

/// Reap an agent once its run is over (it leaves when its join ends); its stderr if it failed.
fn finish_agent(mut child: Child) -> String {
    let until = Instant::now() + Duration::from_secs(10);
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break Some(s),
            Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(10)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
        }
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read as _;
        let _ = e.read_to_string(&mut err);
    }
    match status {
        Some(s) if s.success() => String::new(),
        _ => err.lines().last().unwrap_or("no output").to_string(),
    }
}

/// Whether `python3` can import iceoryx2's bindings (the Python row needs them).
fn python_ready() -> std::result::Result<(), String> {
    match Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(s) if s.success() => Ok(()),
        Ok(_) => Err("python3 cannot import iceoryx2 (pip install iceoryx2==0.10.0)".into()),
        Err(e) => Err(format!("no python3: {e}")),
    }
}

/// The Python agent's script when its row can run; why not in `notes` otherwise.
fn python_agent(opts: &TapsOpts, notes: &mut Vec<String>) -> Option<PathBuf> {
    match &opts.python_agent {
        None => None,
        Some(script) if !script.is_file() => {
            notes.push(format!(
                "no `USV 2 in Python` row: {} is not a file",
                script.display()
            ));
            None
        }
        Some(script) => match python_ready() {
            Ok(()) => Some(script.clone()),
            Err(e) => {
                notes.push(format!("no `USV 2 in Python` row: {e}"));
                None
            }
        },
    }
}

/// Add the zenoh rows this build and machine can run; the veth row's network namespace lives
/// as long as the returned value.
#[cfg(feature = "zenoh")]
fn zenoh_rows(rows: &mut Vec<Row>, notes: &mut Vec<String>) -> Option<Veth> {
    rows.push(Row::ZenohLoopback);
    match shoal_processes::remote::netns::VethNamespace::create("bench") {
        Ok(ns) => {
            rows.push(Row::ZenohVeth);
            Some(ns)
        }
        Err(e) => {
            notes.push(format!("no `USV 2 zenoh veth` row: {e}"));
            None
        }
    }
}

#[cfg(not(feature = "zenoh"))]
fn zenoh_rows(_rows: &mut Vec<Row>, notes: &mut Vec<String>) -> Option<Veth> {
    notes.push("no zenoh rows: this shoal was built without the zenoh feature".into());
    None
}

/// One result per row from its repeats: the median speed, the taps' counts and whether every
/// run's trace is the untapped one.
fn summarise(
    rows: &[Row],
    runs: &[Vec<Once>],
    plan: &shoal_engine::RunPlan,
    repeats: usize,
) -> Result<Vec<TapsResult>> {
    let reference = runs[0]
        .first()
        .map(|o| o.digest.clone())
        .unwrap_or_default();
    let none_median = median(&runs[0].iter().map(|o| o.ticks_per_s).collect::<Vec<_>>());
    let joined_median = rows
        .iter()
        .position(|&r| r == Row::Joined)
        .map(|i| median(&runs[i].iter().map(|o| o.ticks_per_s).collect::<Vec<_>>()));
    let mut results = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        // The Python agent is another controller: its runs agree with each other.
        let reference = match row {
            Row::Python => runs[i]
                .first()
                .map(|o| o.digest.clone())
                .unwrap_or_default(),
            _ => reference.clone(),
        };
        let tps: Vec<f64> = runs[i].iter().map(|o| o.ticks_per_s).collect();
        let m = median(&tps);
        let run_ids: Vec<String> = runs[i].iter().map(|o| o.run_id.clone()).collect();
        let left = leftover_shm(run_ids.iter().map(String::as_str));
        if !left.is_empty() {
            bail!("runs left /dev/shm entries: {left:?}");
        }
        results.push(TapsResult {
            taps: row.label().to_string(),
            ticks: plan.ticks,
            repeats,
            ticks_per_s: m,
            ticks_per_s_runs: tps,
            ratio_to_none: m / none_median.max(1e-12),
            tap_messages: runs[i].iter().map(|o| o.reading.messages).sum(),
            tap_missed: runs[i].iter().map(|o| o.reading.missed).sum(),
            same_trace: runs[i].iter().all(|o| o.digest == reference),
            trace_digest: reference.clone(),
            added_us_per_tick: match (row, joined_median) {
                (Row::ZenohLoopback | Row::ZenohVeth, Some(j)) => {
                    Some(1e6 / m.max(1e-12) - 1e6 / j.max(1e-12))
                }
                _ => None,
            },
            run_ids,
        });
    }
    Ok(results)
}

pub(crate) fn run_until(opts: &TapsOpts, stop: &Stop) -> Result<TapsReport> {
    let started = Instant::now();
    let repeats = opts
        .repeats
        .unwrap_or(if opts.quick { 1 } else { 3 })
        .max(1);
    let mut sc = Scenario::paper().map_err(|e| anyhow!("{e}"))?;
    if opts.quick {
        sc.clip_duration(100.0).map_err(|e| anyhow!("{e}"))?;
    }
    let plan = shoal_orchestrator::plan::build(&sc);
    let mut tmp = TempRuns::new("taps")?;
    let mut notes = Vec::new();
    let python = python_agent(opts, &mut notes);
    let mut rows = vec![Row::None, Row::Taps, Row::Joined];
    if python.is_some() {
        rows.push(Row::Python);
    }
    let veth = zenoh_rows(&mut rows, &mut notes);
    let mut runs: Vec<Vec<Once>> = rows.iter().map(|_| Vec::new()).collect();
    for r in 0..repeats {
        for (i, &row) in rows.iter().enumerate() {
            stop.check()?;
            let once = run_once(&plan, row, python.as_deref(), veth.as_ref(), &mut tmp, stop)?;
            if opts.progress {
                eprintln!(
                    "[{}/{repeats}] {:<16} {:>9.0} ticks/s",
                    r + 1,
                    row.label(),
                    once.ticks_per_s
                );
            }
            runs[i].push(once);
        }
    }
    let results = summarise(&rows, &runs, &plan, repeats)?;
    let checks = checks(&results);
    let settings = TapsSettings {
        quick: opts.quick,
        repeats,
        scenario: plan.name.clone(),
        ticks: plan.ticks,
        dt_s: plan.dt,
        method: "paper scenario, process engine, --pace max; runs alternate without a tap, \
                 with two taps on records (one reading every message, one attached and never \
                 reading), with USV 2 driven by `shoal agent --join`, by the Python \
                 pd_follower example and through the zenoh bridge (loopback, veth); ticks/s = \
                 ticks / tick-loop wall time, median over repeats"
            .into(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    let mut doc = BenchDoc::new("taps", settings, results);
    doc.checks = checks;
    doc.notes
        .push("a measurement on a shared machine: the checks are reported, never asserted".into());
    doc.notes.extend(notes);
    Ok(doc)
}

fn checks(rs: &[TapsResult]) -> Vec<Check> {
    let mut out = Vec::new();
    for r in rs {
        let same = if r.same_trace { 1.0 } else { 0.0 };
        let digest = format!("digest {}", &r.trace_digest[..r.trace_digest.len().min(16)]);
        match r.taps.as_str() {
            "2 taps" => out.extend(attached_checks(
                "ticks/s with 2 taps / without",
                "trace with 2 taps = without (share)",
                r.ratio_to_none,
                r.ticks_per_s,
                r.repeats,
                r.same_trace,
                &r.trace_digest,
            )),
            "USV 2 joined" => out.push(Check::at_least(
                "trace with USV 2 joined = all internal (share)",
                same,
                1.0,
                digest,
            )),
            "USV 2 zenoh lo" | "USV 2 zenoh veth" => out.push(Check::at_least(
                "trace with USV 2 over zenoh = all internal (share)",
                same,
                1.0,
                digest,
            )),
            "USV 2 in Python" => out.push(Check::at_least(
                "Python agent: the same trace in every repeat (share)",
                same,
                1.0,
                digest,
            )),
            _ => {}
        }
    }
    out
}

impl TapsReport {
    /// The table `shoal bench taps` prints.
    pub(crate) fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "shoal bench taps: {} ({} ticks, process engine, --pace max): two taps on records \
             (one reading, one stopped), USV 2 driven from outside (shoal agent --join, Python), \
             against none; median of {}",
            self.settings.scenario, self.settings.ticks, self.settings.repeats
        );
        let _ = writeln!(s, "{}", self.hardware.summary());
        let _ = writeln!(
            s,
            "{:<16} {:>12} {:>8} {:>14} {:>12} {:>6} {:>16}",
            "row", "ticks/s", "ratio", "tap messages", "tap missed", "trace", "+µs/tick (2 hops)"
        );
        for r in &self.results {
            let _ = writeln!(
                s,
                "{:<16} {:>12.0} {:>8.3} {:>14} {:>12} {:>6} {:>16}",
                r.taps,
                r.ticks_per_s,
                r.ratio_to_none,
                r.tap_messages,
                r.tap_missed,
                if r.same_trace { "same" } else { "DIFF" },
                r.added_us_per_tick
                    .map_or_else(|| "–".to_string(), |us| format!("{us:.1}"))
            );
        }
        write_footer(
            &mut s,
            &self.checks,
            &self.notes,
            self.settings.elapsed_s,
            3,
        );
        s
    }
}
