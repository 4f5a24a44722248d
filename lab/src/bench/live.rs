//! `shoal bench live`: what a stalled Foxglove viewer costs the lockstep.
//!
//! # Method
//! * The paper scenario (`--quick`: its first 100 s, inline engine only; otherwise the whole
//!   800 s on both engines), `--pace max`, each run a real run as `shoal run` makes it: its
//!   plan, a [`RecorderThread`] writing `trajectory.csv`, `events.csv` and `trajectory.mcap`
//!   into a temporary run folder (deleted afterwards) and hashing the trace.
//! * Two rows per engine: `none` (no live view), `stalled` (`--live` on a loopback port with one
//!   viewer that connects, subscribes to every channel and then never reads again: a 4 KiB
//!   receive buffer, so the server's socket and then its bounded per-client queue fill up). The
//!   viewer ([`StalledViewer`]) speaks Foxglove's v1 protocol over `tungstenite`; the run starts
//!   once the server saw its subscription (as `--wait-viewer` does).
//! * The runs alternate (none, stalled, none, …) so that a change of load on the shared machine
//!   hits both rows alike; `ticks_per_s` = ticks / the tick loop's wall time, the median over
//!   the repeats; `ratio_to_none` = the stalled row's median over the `none` row's.
//! * The check (`≥ 0.9`) is reported, never asserted: it is a measurement of a shared machine.

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;
use shoal_engine::inline::{self, EngineError};
use shoal_engine::{RunPlan, Stop};
use shoal_processes::{Pace, ProcessError, ProcessOptions};
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::{Message, WebSocket};

use super::lockstep::{TempRuns, leftover_shm};
use super::{BenchDoc, Check, attached_checks, median, write_footer};
use shoal_orchestrator::record::live::LiveServer;
use shoal_orchestrator::record::{Recorder, RecorderThread};
use shoal_orchestrator::scenario::Scenario;

/// Options of `shoal bench live`.
#[derive(Debug, Clone, Default)]
pub(crate) struct LiveOpts {
    pub quick: bool,
    pub progress: bool,
    /// Runs per row (default 3, `--quick` 1).
    pub repeats: Option<usize>,
}

/// The JSON document of `shoal bench live --json`.
pub(crate) type LiveReport = BenchDoc<LiveResult, LiveSettings>;

#[derive(Debug, Clone, Serialize)]
pub(crate) struct LiveSettings {
    pub quick: bool,
    pub repeats: usize,
    pub scenario: String,
    pub ticks: u64,
    pub dt_s: f64,
    /// The live view's frame rate cap, frames per wall second.
    pub live_hz: f64,
    /// The server's per-client queue, messages.
    pub backlog: usize,
    /// The stalled viewer's socket receive buffer, bytes.
    pub viewer_rcvbuf: usize,
    pub method: String,
    pub elapsed_s: f64,
}

/// One measured row.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LiveResult {
    /// `inline` or `processes`.
    pub engine: String,
    /// `none` (no live view) or `stalled` (a viewer that subscribed and never reads).
    pub viewer: String,
    pub ticks: u64,
    pub repeats: usize,
    /// Ticks per wall second of the tick loop (median over repeats).
    pub ticks_per_s: f64,
    /// Every repeat's figure, in run order.
    pub ticks_per_s_runs: Vec<f64>,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// The stalled row's median over the `none` row's (1 for the `none` row).
    pub ratio_to_none: f64,
    /// Frames the live view showed (median; 0 without one).
    pub frames_shown: u64,
    /// Channels the stalled viewer subscribed to (0 without one).
    pub viewer_channels: usize,
    /// Every repeat's trace digest equals the `none` row's first.
    pub same_trace: bool,
    pub trace_digest: String,
    /// Process rows: the run ids (none of their /dev/shm files left).
    pub run_ids: Vec<String>,
}

/// What the stalled viewer's socket may hold before it stops the server's writes.
const VIEWER_RCVBUF: usize = 4096;

/// Foxglove's v1 protocol under the name the SDK's server accepts.
const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// A Foxglove viewer that subscribes to every advertised channel and never reads again; it
/// holds the connection until dropped.
pub(crate) struct StalledViewer {
    _ws: WebSocket<TcpStream>,
    /// Channels it subscribed to.
    pub channels: usize,
}

impl StalledViewer {
    /// Connect to `addr`, take the advertisement, subscribe to everything.
    pub(crate) fn connect(addr: SocketAddr) -> Result<Self> {
        let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(10))
            .with_context(|| format!("stalled viewer: connecting to {addr}"))?;
        shrink_receive_buffer(&stream, VIEWER_RCVBUF)
            .context("stalled viewer: setting SO_RCVBUF")?;
        // A bound on every read of the handshake: a server that never advertises fails the
        // bench instead of hanging it.
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .context("stalled viewer: read timeout")?;
        let mut request = format!("ws://{addr}/")
            .into_client_request()
            .context("stalled viewer: request")?;
        request.headers_mut().insert(
            "sec-websocket-protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        let (mut ws, _) = tungstenite::client(request, stream)
            .map_err(|e| anyhow!("stalled viewer: WebSocket handshake with {addr}: {e}"))?;
        let ids = loop {
            let msg = ws
                .read()
                .with_context(|| format!("stalled viewer: no advertisement from {addr}"))?;
            let Message::Text(text) = msg else { continue };
            let doc: serde_json::Value = serde_json::from_str(text.as_str())
                .context("stalled viewer: a text message that is not JSON")?;
            if doc["op"] == "advertise" {
                let ids: Vec<u64> = doc["channels"]
                    .as_array()
                    .map(|a| a.iter().filter_map(|c| c["id"].as_u64()).collect())
                    .unwrap_or_default();
                if ids.is_empty() {
                    bail!("stalled viewer: {addr} advertised no channel");
                }
                break ids;
            }
        };
        let subscriptions: Vec<serde_json::Value> = ids
            .iter()
            .enumerate()
            .map(|(i, c)| serde_json::json!({"id": i, "channelId": c}))
            .collect();
        let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
        ws.send(Message::text(subscribe.to_string()))
            .context("stalled viewer: subscribing")?;
        Ok(Self {
            _ws: ws,
            channels: ids.len(),
        })
    }
}

/// SO_RCVBUF of a connected socket (the kernel doubles it and keeps a floor of its own).
fn shrink_receive_buffer(stream: &TcpStream, bytes: usize) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let value = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    // SAFETY: the fd is the live socket `stream` owns; the option value is a c_int on our stack
    // whose size is passed with it.
    let r = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&value as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// One run's figures.
struct Once {
    ticks_per_s: f64,
    channels: usize,
    digest: String,
    frames: u64,
    run_id: Option<String>,
}

/// One run of `plan` on `engine`, with a stalled viewer or without a live view.
fn run_once(
    plan: &RunPlan,
    engine: &str,
    stalled: bool,
    tmp: &mut TempRuns,
    stop: &Stop,
) -> Result<Once> {
    let run_id = shoal_orchestrator::run::new_run_id();
    let dir = tmp.dir(&format!(
        "{engine}-{}-{run_id}",
        if stalled { "stalled" } else { "none" }
    ))?;
    let setup = shoal_orchestrator::run::recorder_setup(plan);
    let live = if stalled {
        let addr: SocketAddr = ([127, 0, 0, 1], 0).into();
        Some(LiveServer::start(addr, &setup.roster)?)
    } else {
        None
    };
    let mut recorder = Recorder::create(&dir, setup)
        .with_context(|| format!("{}: creating the recording", dir.display()))?;
    let (server, viewer) = match live {
        Some((server, sink)) => {
            recorder.set_live(sink);
            let viewer = StalledViewer::connect(server.addr())?;
            (Some(server), Some(viewer))
        }
        None => (None, None),
    };
    let mut rec = RecorderThread::spawn(recorder).context("starting the recorder")?;
    if let Some(s) = &server
        && let Err(i) = wait_subscribed(s, stop)
    {
        let _ = rec.close();
        return Err(i);
    }
    let (ticks, wall_s, states) = match engine {
        "inline" => match inline::run(plan, &mut rec, stop, |_| {}) {
            Ok(o) => (o.ticks, o.wall_s, o.final_states),
            Err(e) => {
                let _ = rec.close();
                return Err(match e {
                    EngineError::Interrupted(i) => i.into(),
                    e => anyhow!(e).context("inline engine"),
                });
            }
        },
        _ => {
            let opts = ProcessOptions {
                run_id: run_id.clone(),
                pace: Pace::Max,
                out_dir: dir.clone(),
                scenario: plan.name.clone(),
                collect_ticks: false,
                taps: shoal_transport::ipc::DEFAULT_TAPS,
                intake: None,
                external: Default::default(),
                listen: None,
            };
            match shoal_processes::run(plan, opts, &mut rec, stop, |_| {}) {
                Ok(o) => (o.outcome.ticks, o.outcome.wall_s, o.outcome.final_states),
                Err(e) => {
                    let _ = rec.close();
                    return Err(match e {
                        ProcessError::Interrupted(i) => i.into(),
                        e => anyhow!(e).context(format!("process engine (run {run_id})")),
                    });
                }
            }
        }
    };
    let recorder = rec.finish(&states).context("writing the recording")?;
    let frames = recorder.live_frames().unwrap_or(0);
    let channels = viewer.as_ref().map_or(0, |v| v.channels);
    let (_, _, _, digest) = recorder.summarize(plan.duration_s);
    // The viewer stays stalled to the end: the server is stopped with its queue full.
    if let Some(s) = server {
        s.stop();
    }
    drop(viewer);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(Once {
        ticks_per_s: ticks as f64 / wall_s.max(1e-12),
        channels,
        digest,
        frames,
        run_id: (engine == "processes").then_some(run_id),
    })
}

/// Hold until the server saw the viewer's subscription (at most 10 s).
fn wait_subscribed(server: &LiveServer, stop: &Stop) -> Result<()> {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !server.has_subscriber() {
        stop.check().map_err(anyhow::Error::from)?;
        if Instant::now() > deadline {
            return Err(std::io::Error::new(
                ErrorKind::TimedOut,
                "the stalled viewer's subscription did not reach the server within 10 s",
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// Run the bench; stops with [`shoal_engine::Interrupted`] once `stop` is set.
pub(crate) fn run_until(opts: &LiveOpts, stop: &Stop) -> Result<LiveReport> {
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
    let engines: &[&str] = if opts.quick {
        &["inline"]
    } else {
        &["inline", "processes"]
    };
    let mut tmp = TempRuns::new("live")?;
    let mut results = Vec::new();
    for engine in engines {
        let mut runs: [Vec<Once>; 2] = [Vec::new(), Vec::new()];
        for r in 0..repeats {
            for (i, stalled) in [false, true].into_iter().enumerate() {
                stop.check()?;
                let once = run_once(&plan, engine, stalled, &mut tmp, stop)?;
                if opts.progress {
                    eprintln!(
                        "[{engine} {}/{repeats}] {:<7} {:>9.0} ticks/s, {} frames shown",
                        r + 1,
                        if stalled { "stalled" } else { "none" },
                        once.ticks_per_s,
                        once.frames
                    );
                }
                runs[i].push(once);
            }
        }
        let reference = runs[0]
            .first()
            .map(|o| o.digest.clone())
            .unwrap_or_default();
        let none_median = median(&runs[0].iter().map(|o| o.ticks_per_s).collect::<Vec<_>>());
        for (i, viewer) in ["none", "stalled"].into_iter().enumerate() {
            let tps: Vec<f64> = runs[i].iter().map(|o| o.ticks_per_s).collect();
            let m = median(&tps);
            let mut frames: Vec<f64> = runs[i].iter().map(|o| o.frames as f64).collect();
            frames.sort_by(f64::total_cmp);
            let run_ids: Vec<String> = runs[i].iter().filter_map(|o| o.run_id.clone()).collect();
            let left = leftover_shm(run_ids.iter().map(String::as_str));
            if !left.is_empty() {
                bail!("{engine} runs left /dev/shm entries: {left:?}");
            }
            results.push(LiveResult {
                engine: engine.to_string(),
                viewer: viewer.to_string(),
                ticks: plan.ticks,
                repeats,
                ticks_per_s: m,
                ticks_per_s_runs: tps,
                realtime_factor: m * plan.dt,
                ratio_to_none: m / none_median.max(1e-12),
                frames_shown: median(&frames).round() as u64,
                viewer_channels: runs[i].iter().map(|o| o.channels).max().unwrap_or(0),
                same_trace: runs[i].iter().all(|o| o.digest == reference),
                trace_digest: reference.clone(),
                run_ids,
            });
        }
    }
    let checks = checks(&results);
    let settings = LiveSettings {
        quick: opts.quick,
        repeats,
        scenario: plan.name.clone(),
        ticks: plan.ticks,
        dt_s: plan.dt,
        live_hz: shoal_orchestrator::record::live::LIVE_HZ,
        backlog: shoal_orchestrator::record::live::BACKLOG,
        viewer_rcvbuf: VIEWER_RCVBUF,
        method: "paper scenario at --pace max; per engine, runs alternate without a live view \
                 and with a viewer that subscribed to every channel and never reads; ticks/s = \
                 ticks / tick-loop wall time, median over repeats"
            .into(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    let mut doc = BenchDoc::new("live", settings, results);
    doc.checks = checks;
    doc.notes
        .push("a measurement on a shared machine: the check is reported, never asserted".into());
    Ok(doc)
}

fn checks(rs: &[LiveResult]) -> Vec<Check> {
    let mut out = Vec::new();
    for r in rs.iter().filter(|r| r.viewer == "stalled") {
        out.extend(attached_checks(
            &format!("{}: ticks/s with a stalled viewer / without", r.engine),
            &format!(
                "{}: trace with a stalled viewer = without (share)",
                r.engine
            ),
            r.ratio_to_none,
            r.ticks_per_s,
            r.repeats,
            r.same_trace,
            &r.trace_digest,
        ));
    }
    out
}

impl LiveReport {
    /// The table `shoal bench live` prints.
    pub(crate) fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "shoal bench live: {} ({} ticks, --pace max), a stalled Foxglove viewer against none, \
             median of {}",
            self.settings.scenario, self.settings.ticks, self.settings.repeats
        );
        let _ = writeln!(s, "{}", self.hardware.summary());
        let _ = writeln!(
            s,
            "{:<10} {:<8} {:>12} {:>10} {:>8} {:>8} {:>6}",
            "engine", "viewer", "ticks/s", "× realtime", "ratio", "frames", "trace"
        );
        for r in &self.results {
            let _ = writeln!(
                s,
                "{:<10} {:<8} {:>12.0} {:>10.1} {:>8.3} {:>8} {:>6}",
                r.engine,
                r.viewer,
                r.ticks_per_s,
                r.realtime_factor,
                r.ratio_to_none,
                r.frames_shown,
                if r.same_trace { "same" } else { "DIFF" }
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
