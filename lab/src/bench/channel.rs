//! `shoal bench channel`: how many samples per second the channel routes through its per-link
//! delay queues with 100 agents (the leader and 99 followers) sending at 10 Hz each, and what a
//! sample and a copy cost.
//!
//! # Method
//! * `core` rows: the channel core ([`ChannelCore`], in this process, release build), configured
//!   from a generated swarm of 99 followers ([`super::swarm`]; the paper's topology settings:
//!   p_link 0.8 redrawn every tick with the Assumption 1 check, radio 0.1–0.3 s and acoustic
//!   0.8–1.2 s delays), driven exactly as the channel process drives it: per tick `begin_tick`,
//!   `deliver`, the sort of the deliveries by receiver and their split per receiver, then `send`
//!   with the tick's samples. Each of the 100 senders sends every 10th tick: `staggered` (sender
//!   i at ticks k ≡ i mod 10: 10 samples every tick) or `in-phase` (all 100 at k ≡ 0 mod 10,
//!   which is what `trigger.kind = "periodic"` does). `full`: every node to every follower
//!   (9 900 links, 98–99 copies per sample); `sparse`: the benchmark grid graph (≈ 3 per sample).
//!   2 s of simulated time warm the queues up before the measured ticks. The per-tick cost is
//!   timed with `Instant` around those calls (HDR histogram); `ns_per_sample` and `ns_per_copy`
//!   divide the total time by the samples sent and the copies made.
//! * `process` rows: a real process-engine run of that swarm with `trigger.kind = "periodic"`,
//!   `period_s = 0.1` (every follower and the leader at 10 Hz, in phase): the channel process
//!   routes the same load while the plant and 100 agent processes run in lockstep beside it.
//!   Rates are the run's counts (samples sent, copies delivered or lost) over its tick-loop wall
//!   time, so they are bounded by the whole lockstep, not by the channel; the percentiles are the
//!   run's per-tick latency. `inline` rows: the same scenario on the inline engine.
//! * Every figure is a median over the repeats (percentiles pool them).

use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use serde::Serialize;
use shoal_channel::ChannelCore;
use shoal_engine::phases::ChannelPhase;
use shoal_protocol::{LeaderEstimate, StateSample};

use super::lockstep::{Load, LoadMeter, TempRuns, inline_once, leftover_shm, process_once};
use super::swarm::{self, Graph, SwarmSpec, Trigger};
use super::{BenchDoc, Check, Percentiles, goals, median, ns_histogram};
use shoal_engine::RunPlan;
use shoal_engine::{Interrupted, Stop};

/// Followers of the bench's swarm: with the leader, 100 agents.
pub(crate) const FOLLOWERS: usize = 99;
/// Ticks between two samples of one sender (10 Hz at dt = 0.01 s).
pub(crate) const PERIOD_TICKS: u64 = 10;

/// Options of `shoal bench channel`.
#[derive(Debug, Clone)]
pub(crate) struct ChannelOpts {
    pub quick: bool,
    pub progress: bool,
    /// Also run the process (and inline) rows.
    pub engines: bool,
    /// Repeats per row (default 3, `--quick` 1).
    pub repeats: Option<usize>,
}

impl Default for ChannelOpts {
    fn default() -> Self {
        ChannelOpts {
            quick: false,
            progress: false,
            engines: true,
            repeats: None,
        }
    }
}

/// The JSON document of `shoal bench channel --json`.
pub(crate) type ChannelReport = BenchDoc<ChannelResult, ChannelSettings>;

#[derive(Debug, Clone, Serialize)]
pub(crate) struct ChannelSettings {
    pub quick: bool,
    pub repeats: usize,
    pub agents: usize,
    pub rate_hz: f64,
    pub dt_s: f64,
    pub core_warmup_ticks: u64,
    pub core_ticks: u64,
    pub engine_ticks: u64,
    pub method: String,
    pub load: Load,
    pub elapsed_s: f64,
}

/// One measured row.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ChannelResult {
    /// `core` (the channel core in this process), `process` (the channel process of a
    /// process-engine run), `inline` (the inline engine on the same scenario).
    pub mode: String,
    /// `full` or `sparse`.
    pub graph: String,
    /// `staggered` (10 senders per tick) or `in-phase` (100 senders every 10th tick).
    pub phase: String,
    /// Senders: the leader and the followers.
    pub agents: usize,
    /// Directed base-graph links.
    pub links: usize,
    pub ticks: u64,
    pub repeats: usize,
    pub samples_per_tick: f64,
    pub copies_per_tick: f64,
    /// Samples handed to the channel per wall second (median over repeats).
    pub samples_per_s: f64,
    /// Copies made (one per base-graph link out of the sender) per wall second.
    pub copies_per_s: f64,
    /// Copies handed to receivers per wall second.
    pub deliveries_per_s: f64,
    /// Wall time per sample sent / per copy made, ns (core: channel work only; process and
    /// inline: the whole tick loop).
    pub ns_per_sample: f64,
    pub ns_per_copy: f64,
    pub ticks_per_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// What the percentiles measure: `channel_tick_cost` (core) or `tick_latency` (a run).
    pub metric: String,
    #[serde(flatten)]
    pub tick: Percentiles,
    /// Core rows: mean time per tick, µs, of `begin_tick` + `deliver`, of the sort of the
    /// deliveries by receiver and their split (what the channel process does next), and of `send`.
    pub deliver_us_per_tick: Option<f64>,
    pub sort_us_per_tick: Option<f64>,
    pub send_us_per_tick: Option<f64>,
    /// Core rows: the most copies in flight at once.
    pub in_flight_peak: Option<usize>,
    /// Core rows: mean cost of a tick in which nobody sends (the topology switch and its
    /// Assumption 1 check), µs.
    pub fixed_us_per_tick: Option<f64>,
    /// Core rows: (mean tick cost − the fixed cost) / copies per tick, ns.
    pub marginal_ns_per_copy: Option<f64>,
    /// Core rows: draws rejected by the Assumption 1 check per topology switch (each costs a
    /// draw of every link and a reachability pass), and switches where no draw passed.
    pub redraws_per_switch: Option<f64>,
    pub assumption1_violations: Option<u64>,
    /// Process rows: the run ids (all their /dev/shm files were removed).
    pub run_ids: Vec<String>,
}

fn sample(sender: u32, seq: u64, t: f64) -> StateSample {
    let x = sender as f64;
    StateSample {
        sender,
        hold: 2,
        seq,
        t_sent: t,
        eta: [x, -x, 0.0, 0.0, 0.0, 0.1],
        eta_dot: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        leader: LeaderEstimate::NONE,
    }
}

/// When the senders of a core row send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pattern {
    /// Nobody: the fixed cost of a tick (the topology switch).
    Idle,
    /// Sender i at ticks k ≡ i (mod 10).
    Staggered,
    /// Everyone at k ≡ 0 (mod 10).
    InPhase,
}

struct CoreRun {
    seconds: f64,
    samples: u64,
    copies: u64,
    deliveries: u64,
    deliver_ns: f64,
    sort_ns: f64,
    send_ns: f64,
    peak: usize,
    redraws_per_switch: f64,
    violations: u64,
}

/// Drive the channel phase (its core) as the channel process does; time `ticks` ticks after
/// `warmup`.
fn core_once(
    plan: &RunPlan,
    pattern: Pattern,
    warmup: u64,
    ticks: u64,
    hist: &mut hdrhistogram::Histogram<u64>,
    stop: &Stop,
) -> Result<CoreRun> {
    let mut phase = ChannelPhase::new(plan.channel.clone()).context("channel core")?;
    let senders: Vec<u32> = plan.channel.nodes.iter().map(|n| n.id).collect();
    let receivers: Vec<u32> = senders.iter().copied().filter(|&id| id != 0).collect();
    let mut seq = vec![0u64; senders.len()];
    let dt = plan.dt;
    let mut run = CoreRun {
        seconds: 0.0,
        samples: 0,
        copies: 0,
        deliveries: 0,
        deliver_ns: 0.0,
        sort_ns: 0.0,
        send_ns: 0.0,
        peak: 0,
        redraws_per_switch: 0.0,
        violations: 0,
    };
    let mut sink = 0usize;
    let mut base = (0u64, 0u64, 0u64);
    for k in 0..warmup + ticks {
        if k.is_multiple_of(1024) && stop.requested() {
            return Err(Interrupted.into());
        }
        if k == warmup {
            let c = phase.core().counters();
            base = (c.copies, c.deliveries, c.samples);
        }
        for (i, &id) in senders.iter().enumerate() {
            let phase_ticks = match pattern {
                Pattern::Idle => break,
                Pattern::InPhase => 0,
                Pattern::Staggered => i as u64 % PERIOD_TICKS,
            };
            if (k + phase_ticks).is_multiple_of(PERIOD_TICKS) {
                phase.push(sample(id, seq[i], k as f64 * dt));
                seq[i] += 1;
            }
        }
        let t0 = Instant::now();
        phase.deliver(k);
        let ts = Instant::now();
        let deliveries = phase.deliveries_mut();
        deliveries.sort_by_key(|d| d.to);
        for &id in &receivers {
            let lo = deliveries.partition_point(|d| d.to < id);
            let hi = deliveries.partition_point(|d| d.to <= id);
            sink = sink.wrapping_add(hi - lo);
        }
        let t1 = Instant::now();
        phase.send();
        let t2 = Instant::now();
        if k >= warmup {
            let ns = t2.duration_since(t0).as_nanos() as u64;
            hist.saturating_record(ns.max(1));
            run.seconds += ns as f64 * 1e-9;
            run.deliver_ns += ts.duration_since(t0).as_nanos() as f64;
            run.sort_ns += t1.duration_since(ts).as_nanos() as f64;
            run.send_ns += t2.duration_since(t1).as_nanos() as f64;
            run.peak = run.peak.max(phase.core().queued());
        }
    }
    std::hint::black_box(sink);
    let c = phase.core().counters();
    run.copies = c.copies - base.0;
    run.deliveries = c.deliveries - base.1;
    run.samples = c.samples - base.2;
    run.redraws_per_switch = c.topology_redraws as f64 / c.topology_switches.max(1) as f64;
    run.violations = c.assumption1_violations;
    Ok(run)
}

fn swarm_plan(graph: Graph, trigger: Trigger, ticks: u64) -> Result<RunPlan> {
    let sc = swarm::generate(&SwarmSpec {
        followers: FOLLOWERS,
        graph,
        trigger,
        duration_s: ticks as f64 * 0.01,
    });
    let plan = shoal_orchestrator::plan::build(&sc);
    if plan.ticks != ticks {
        return Err(anyhow!(
            "{}: {} ticks, expected {ticks}",
            sc.name,
            plan.ticks
        ));
    }
    Ok(plan)
}

fn graph_name(g: Graph) -> &'static str {
    match g {
        Graph::Full => "full",
        Graph::Sparse => "sparse",
    }
}

/// Run the bench; stops with [`Interrupted`] once `stop` is set.
/// The core rows: the channel core in this process, idle and under each sending pattern, on
/// both graphs.
fn core_rows(
    opts: &ChannelOpts,
    stop: &Stop,
    repeats: usize,
    warmup: u64,
    core_ticks: u64,
) -> Result<Vec<ChannelResult>> {
    let mut results = Vec::new();
    for graph in [Graph::Full, Graph::Sparse] {
        // The core rows need no trigger (the samples are made here); the plan gives the graph.
        let plan = swarm_plan(graph, Trigger::Periodic10Hz, 100)?;
        let links = ChannelCore::new(plan.channel.clone())
            .context("channel core")?
            .links()
            .count();
        let mut idle_ns = 0.0;
        for _ in 0..repeats {
            let mut h = ns_histogram();
            let r = core_once(&plan, Pattern::Idle, warmup, core_ticks, &mut h, stop)?;
            idle_ns += r.seconds * 1e9 / core_ticks as f64;
        }
        let idle_ns = idle_ns / repeats as f64;
        for in_phase in [false, true] {
            let pattern = if in_phase {
                Pattern::InPhase
            } else {
                Pattern::Staggered
            };
            let mut hist = ns_histogram();
            let mut runs = Vec::new();
            for _ in 0..repeats {
                runs.push(core_once(
                    &plan, pattern, warmup, core_ticks, &mut hist, stop,
                )?);
            }
            let per_s = |f: &dyn Fn(&CoreRun) -> f64| {
                median(
                    &runs
                        .iter()
                        .map(|r| f(r) / r.seconds.max(1e-12))
                        .collect::<Vec<_>>(),
                )
            };
            let samples_per_s = per_s(&|r| r.samples as f64);
            let copies_per_s = per_s(&|r| r.copies as f64);
            let ticks_per_s = per_s(&|_| core_ticks as f64);
            let n = runs.len() as f64;
            let copies_per_tick =
                runs.iter().map(|r| r.copies as f64).sum::<f64>() / (n * core_ticks as f64);
            let mean_tick_ns =
                runs.iter().map(|r| r.seconds).sum::<f64>() * 1e9 / (n * core_ticks as f64);
            let row = ChannelResult {
                mode: "core".into(),
                graph: graph_name(graph).into(),
                phase: if in_phase { "in-phase" } else { "staggered" }.into(),
                agents: plan.channel.nodes.len(),
                links,
                ticks: core_ticks,
                repeats,
                samples_per_tick: runs.iter().map(|r| r.samples as f64).sum::<f64>()
                    / (n * core_ticks as f64),
                copies_per_tick,
                samples_per_s,
                copies_per_s,
                deliveries_per_s: per_s(&|r| r.deliveries as f64),
                ns_per_sample: 1e9 / samples_per_s.max(1e-12),
                ns_per_copy: 1e9 / copies_per_s.max(1e-12),
                ticks_per_s,
                realtime_factor: ticks_per_s * plan.dt,
                metric: "channel_tick_cost".into(),
                tick: Percentiles::from_ns(&hist),
                deliver_us_per_tick: Some(
                    runs.iter().map(|r| r.deliver_ns).sum::<f64>()
                        / (n * core_ticks as f64)
                        / 1000.0,
                ),
                sort_us_per_tick: Some(
                    runs.iter().map(|r| r.sort_ns).sum::<f64>() / (n * core_ticks as f64) / 1000.0,
                ),
                send_us_per_tick: Some(
                    runs.iter().map(|r| r.send_ns).sum::<f64>() / (n * core_ticks as f64) / 1000.0,
                ),
                in_flight_peak: runs.iter().map(|r| r.peak).max(),
                fixed_us_per_tick: Some(idle_ns / 1000.0),
                marginal_ns_per_copy: Some((mean_tick_ns - idle_ns) / copies_per_tick.max(1e-12)),
                redraws_per_switch: Some(median(
                    &runs
                        .iter()
                        .map(|r| r.redraws_per_switch)
                        .collect::<Vec<_>>(),
                )),
                assumption1_violations: runs.iter().map(|r| r.violations).max(),
                run_ids: Vec::new(),
            };
            if opts.progress {
                eprintln!(
                    "core {:<6} {:<9}: {:>10.0} samples/s {:>12.0} copies/s, {:>7.1} ns/copy, \
                     tick p50 {:.1} µs",
                    row.graph,
                    row.phase,
                    row.samples_per_s,
                    row.copies_per_s,
                    row.ns_per_copy,
                    row.tick.p50_us
                );
            }
            results.push(row);
        }
    }

    Ok(results)
}

/// The process and inline rows: real runs of the swarm in both engines, on both graphs; a
/// note names anything they left in /dev/shm.
fn engine_rows(
    opts: &ChannelOpts,
    stop: &Stop,
    repeats: usize,
    engine_ticks: u64,
    results: &mut Vec<ChannelResult>,
    notes: &mut Vec<String>,
) -> Result<()> {
    let mut tmp = TempRuns::new("channel")?;
    for graph in [Graph::Full, Graph::Sparse] {
        let plan = swarm_plan(graph, Trigger::Periodic10Hz, engine_ticks)?;
        let core = ChannelCore::new(plan.channel.clone()).context("channel core")?;
        let links = core.links().count();
        let mut out_degree = std::collections::BTreeMap::new();
        for (from, _, _) in core.links() {
            *out_degree.entry(from).or_insert(0u64) += 1;
        }
        let mut proc_runs = Vec::new();
        let mut inline_runs = Vec::new();
        let mut proc_hist = ns_histogram();
        let mut run_ids = Vec::new();
        for _ in 0..repeats {
            if stop.requested() {
                return Err(Interrupted.into());
            }
            let i = inline_once(&plan, &mut tmp, stop)?;
            inline_runs.push(EngineRun {
                wall_s: i.wall_s,
                samples: i.communication.follower_triggers + i.communication.leader_samples_sent,
                deliveries: i.communication.deliveries,
                copies: copies_made(&i.sent_by, &out_degree),
            });
            let p = process_once(&plan, &mut tmp, stop)
                .with_context(|| format!("bench channel: process engine, {}", graph_name(graph)))?;
            let mut prev = None;
            for h in p.headers.iter().filter(|h| h.tick < plan.ticks) {
                if let Some(t) = prev {
                    proc_hist.saturating_record(h.t_ns.saturating_sub(t).max(1));
                }
                prev = Some(h.t_ns);
            }
            let c = &p.communication;
            proc_runs.push(EngineRun {
                wall_s: p.wall_s,
                samples: c.follower_triggers + c.leader_samples_sent,
                deliveries: c.deliveries,
                copies: copies_made(&p.sent_by, &out_degree),
            });
            run_ids.push(p.run_id);
        }
        for (mode, runs, hist, ids) in [
            ("inline", &inline_runs, None, Vec::new()),
            ("process", &proc_runs, Some(&proc_hist), run_ids),
        ] {
            let row = engine_row(mode, graph, &plan, links, repeats, runs, hist, ids);
            if opts.progress {
                eprintln!(
                    "{mode:<7} {:<6} {:<9}: {:>10.0} samples/s {:>12.0} copies/s, {:>8.0} \
                     ticks/s",
                    row.graph, row.phase, row.samples_per_s, row.copies_per_s, row.ticks_per_s
                );
            }
            results.push(row);
        }
    }
    drop(tmp);
    let left = leftover_shm(
        results
            .iter()
            .flat_map(|r| r.run_ids.iter().map(String::as_str)),
    );
    if !left.is_empty() {
        notes.push(format!("left in /dev/shm: {}", left.join(", ")));
    }
    Ok(())
}

pub(crate) fn run_until(opts: &ChannelOpts, stop: &Stop) -> Result<ChannelReport> {
    let started = Instant::now();
    let meter = LoadMeter::start();
    let repeats = opts
        .repeats
        .unwrap_or(if opts.quick { 1 } else { 3 })
        .max(1);
    let warmup = 200u64;
    let core_ticks = if opts.quick { 2_000 } else { 20_000 };
    let engine_ticks = if opts.quick { 300 } else { 2_000 };
    let mut results = Vec::new();
    let mut notes = Vec::new();

    results.extend(core_rows(opts, stop, repeats, warmup, core_ticks)?);
    if opts.engines {
        engine_rows(opts, stop, repeats, engine_ticks, &mut results, &mut notes)?;
    }

    let load = meter.finish();
    notes.push(load.describe());
    if opts.engines {
        notes.push(
            "process and inline rows: rates over the whole tick loop of a real run (plant, 100 \
             agents, recorder writing events.csv with a row per copy), not the channel alone"
                .into(),
        );
    }
    let settings = ChannelSettings {
        quick: opts.quick,
        repeats,
        agents: FOLLOWERS + 1,
        rate_hz: 1.0 / (PERIOD_TICKS as f64 * 0.01),
        dt_s: 0.01,
        core_warmup_ticks: warmup,
        core_ticks,
        engine_ticks: if opts.engines { engine_ticks } else { 0 },
        method: "core: ChannelCore in this process, per tick begin_tick + deliver + sort/split by \
                 receiver + send, as the channel process does; the percentiles are the per-tick \
                 cost. process/inline: a real run of the swarm with trigger.kind = \"periodic\" \
                 (10 Hz, in phase); rates = the run's sample and copy counts over its tick-loop \
                 wall time; the percentiles are its per-tick latency (process rows)"
            .into(),
        load,
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    let mut doc = BenchDoc::new("channel", settings, results);
    doc.checks = checks(&doc.results);
    doc.notes = notes;
    Ok(doc)
}

/// Copies a run made: every sample goes out on every base-graph link of its sender.
fn copies_made(sent_by: &[(u32, u64)], out_degree: &std::collections::BTreeMap<u32, u64>) -> u64 {
    sent_by
        .iter()
        .map(|(id, n)| n * out_degree.get(id).copied().unwrap_or(0))
        .sum()
}

struct EngineRun {
    wall_s: f64,
    samples: u64,
    deliveries: u64,
    copies: u64,
}

#[allow(clippy::too_many_arguments)]
fn engine_row(
    mode: &str,
    graph: Graph,
    plan: &RunPlan,
    links: usize,
    repeats: usize,
    runs: &[EngineRun],
    hist: Option<&hdrhistogram::Histogram<u64>>,
    run_ids: Vec<String>,
) -> ChannelResult {
    let per_s = |f: &dyn Fn(&EngineRun) -> f64| {
        median(
            &runs
                .iter()
                .map(|r| f(r) / r.wall_s.max(1e-12))
                .collect::<Vec<_>>(),
        )
    };
    let n = runs.len().max(1) as f64;
    let ticks = plan.ticks as f64;
    let samples_per_s = per_s(&|r| r.samples as f64);
    let copies_per_s = per_s(&|r| r.copies as f64);
    let ticks_per_s = per_s(&|_| ticks);
    ChannelResult {
        mode: mode.into(),
        graph: graph_name(graph).into(),
        phase: "in-phase".into(),
        agents: plan.channel.nodes.len(),
        links,
        ticks: plan.ticks,
        repeats,
        samples_per_tick: runs.iter().map(|r| r.samples as f64).sum::<f64>() / (n * ticks),
        copies_per_tick: runs.iter().map(|r| r.copies as f64).sum::<f64>() / (n * ticks),
        samples_per_s,
        copies_per_s,
        deliveries_per_s: per_s(&|r| r.deliveries as f64),
        ns_per_sample: 1e9 / samples_per_s.max(1e-12),
        ns_per_copy: 1e9 / copies_per_s.max(1e-12),
        ticks_per_s,
        realtime_factor: ticks_per_s * plan.dt,
        metric: if hist.is_some() {
            "tick_latency".into()
        } else {
            "none".into()
        },
        tick: hist.map(Percentiles::from_ns).unwrap_or_default(),
        deliver_us_per_tick: None,
        sort_us_per_tick: None,
        send_us_per_tick: None,
        in_flight_peak: None,
        fixed_us_per_tick: None,
        marginal_ns_per_copy: None,
        redraws_per_switch: None,
        assumption1_violations: None,
        run_ids,
    }
}

fn checks(rs: &[ChannelResult]) -> Vec<Check> {
    let mut out = Vec::new();
    let find = |mode: &str, graph: &str, phase: &str| {
        rs.iter()
            .find(|r| r.mode == mode && r.graph == graph && r.phase == phase)
    };
    if let Some(c) = find("core", "full", "staggered") {
        out.push(goals::CHANNEL_100_SAMPLES.check(
            "channel core, full graph: samples/s, what 100 followers at 2 000 ticks/s send",
            c.samples_per_s,
            format!(
                "{:.0} samples/s, {:.0} copies/s, {:.1} ns per copy",
                c.samples_per_s, c.copies_per_s, c.ns_per_copy
            ),
        ));
    }
    if let (Some(c), Some(p)) = (
        find("core", "full", "in-phase"),
        find("process", "full", "in-phase"),
    ) {
        out.push(Check::at_least(
            "channel core ticks/s over the process engine's (full graph): the channel is not the bottleneck",
            c.ticks_per_s / p.ticks_per_s.max(1e-12),
            2.0,
            format!(
                "core {:.0} ticks/s vs a whole process-engine run {:.0} ticks/s",
                c.ticks_per_s, p.ticks_per_s
            ),
        ));
    }
    out
}

impl BenchDoc<ChannelResult, ChannelSettings> {
    /// The human-readable table (what `shoal bench channel` prints without `--json`).
    pub(crate) fn table(&self) -> String {
        use std::fmt::Write as _;
        let h = &self.hardware;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "shoal bench channel{} — {} agents at {} Hz; {}; {} repeat(s), medians",
            if self.settings.quick { " --quick" } else { "" },
            self.settings.agents,
            self.settings.rate_hz,
            h.summary(),
            self.settings.repeats
        );
        let _ = writeln!(
            s,
            "core: the channel core alone, percentiles = per-tick cost; process/inline: a whole \
             run, percentiles = per-tick latency (µs). fixed = µs per tick with nobody sending \
             (topology switch); ns/cpy+ = (tick cost − fixed) / copies\n"
        );
        let _ = writeln!(
            s,
            "{:<8} {:<7} {:<9} {:>5} {:>6} | {:>7} {:>7} | {:>10} {:>11} {:>8} {:>8} | {:>8} {:>8} | {:>9} | {:>8} {:>8} {:>8} {:>9}",
            "mode",
            "graph",
            "phase",
            "links",
            "ticks",
            "smp/tk",
            "cpy/tk",
            "samples/s",
            "copies/s",
            "ns/smp",
            "ns/copy",
            "fixed",
            "ns/cpy+",
            "ticks/s",
            "p50",
            "p99",
            "p99.9",
            "max"
        );
        let opt = |v: Option<f64>, prec: usize| {
            v.map_or_else(|| "-".to_string(), |x| format!("{x:.prec$}"))
        };
        for r in &self.results {
            let pct = |x: f64| {
                if r.tick.samples == 0 {
                    "-".to_string()
                } else {
                    format!("{x:.1}")
                }
            };
            let _ = writeln!(
                s,
                "{:<8} {:<7} {:<9} {:>5} {:>6} | {:>7.1} {:>7.1} | {:>10.0} {:>11.0} {:>8.0} {:>8.1} | {:>8} {:>8} | {:>9.0} | {:>8} {:>8} {:>8} {:>9}",
                r.mode,
                r.graph,
                r.phase,
                r.links,
                r.ticks,
                r.samples_per_tick,
                r.copies_per_tick,
                r.samples_per_s,
                r.copies_per_s,
                r.ns_per_sample,
                r.ns_per_copy,
                opt(r.fixed_us_per_tick, 1),
                opt(r.marginal_ns_per_copy, 1),
                r.ticks_per_s,
                pct(r.tick.p50_us),
                pct(r.tick.p99_us),
                pct(r.tick.p999_us),
                pct(r.tick.max_us)
            );
        }
        let _ = writeln!(s);
        super::write_footer(
            &mut s,
            &self.checks,
            &self.notes,
            self.settings.elapsed_s,
            1,
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn staggered_senders_make_ten_samples_a_tick() {
        let plan = swarm_plan(Graph::Full, Trigger::Periodic10Hz, 100).expect("plan");
        assert_eq!(plan.channel.nodes.len(), 100);
        let mut hist = ns_histogram();
        let r =
            core_once(&plan, Pattern::Staggered, 200, 100, &mut hist, &Stop::new()).expect("core");
        assert_eq!(r.samples, 1000);
        // Full graph: the leader has 99 out-links, each follower 98.
        assert_eq!(r.copies, 10 * 99 + 990 * 98);
        assert!(r.deliveries > 0 && r.peak > 0);
        assert_eq!(hist.len(), 100);
    }
}
