//! `shoal bench taps`: what outside readers cost the lockstep.
//!
//! # Method
//! * The paper scenario (`--quick`: its first 100 s), process engine, `--pace max`, each run a
//!   real run with its recorder (as `shoal bench lockstep` runs it).
//! * Two rows: `none` (no tap attached) and `2 taps` (two Rust taps of `shoal_processes::tap`
//!   on `records`, each on its own thread and iceoryx2 node in this process: one reads every
//!   message as it comes, polling every millisecond; the other attaches and never reads, a
//!   stopped reader). The taps attach while the run starts up and are stopped once it is done.
//! * The runs alternate (none, taps, none, …) so that a change of load on the shared machine
//!   hits both rows alike; `ticks_per_s` = ticks / the tick loop's wall time, median over the
//!   repeats; `ratio_to_none` = the tapped row's median over the untapped one's.
//! * The checks (`ratio ≥ 0.9`, the same trace) are reported, never asserted.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Result, anyhow, bail};
use serde::Serialize;
use shoal_engine::Stop;
use shoal_processes::tap::{self, TapMode, TapReport};

use super::lockstep::{TempRuns, leftover_shm, process_once_as};
use super::{BenchDoc, Check, attached_checks, median, write_footer};
use crate::scenario::Scenario;

/// Options of `shoal bench taps`.
#[derive(Debug, Clone, Default)]
pub(crate) struct TapsOpts {
    pub quick: bool,
    pub progress: bool,
    /// Runs per row (default 3, `--quick` 1).
    pub repeats: Option<usize>,
}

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
    /// `none` or `2 taps`.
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
    /// Whether every run of the row traced the first untapped run's digest.
    pub same_trace: bool,
    pub trace_digest: String,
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
    tapped: bool,
    tmp: &mut TempRuns,
    stop: &Stop,
) -> Result<Once> {
    let run_id = crate::run::new_run_id();
    let done = Arc::new(AtomicBool::new(false));
    let taps = if tapped {
        vec![
            tap::spawn(&run_id, TapMode::Read, Arc::clone(&done)),
            tap::spawn(&run_id, TapMode::Hold, Arc::clone(&done)),
        ]
    } else {
        Vec::new()
    };
    let run = process_once_as(plan, run_id.clone(), tmp, stop);
    done.store(true, Ordering::Relaxed);
    let mut reports = Vec::new();
    for t in taps {
        let report = t
            .join()
            .map_err(|_| anyhow!("a tap thread panicked"))?
            .map_err(|e| anyhow!("tap: {e}"))?;
        reports.push(report);
    }
    let run = run?;
    if tapped && !reports.iter().all(|r| r.attached) {
        bail!("run {run_id}: a tap never attached");
    }
    Ok(Once {
        run_id,
        ticks_per_s: run.ticks_per_s,
        digest: run.digest,
        reading: reports.first().copied().unwrap_or_default(),
    })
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
    let plan = crate::plan::build(&sc);
    let mut tmp = TempRuns::new("taps")?;
    let mut runs: [Vec<Once>; 2] = [Vec::new(), Vec::new()];
    for r in 0..repeats {
        for (i, tapped) in [false, true].into_iter().enumerate() {
            stop.check()?;
            let once = run_once(&plan, tapped, &mut tmp, stop)?;
            if opts.progress {
                eprintln!(
                    "[{}/{repeats}] {:<6} {:>9.0} ticks/s",
                    r + 1,
                    if tapped { "2 taps" } else { "none" },
                    once.ticks_per_s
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
    let mut results = Vec::new();
    for (i, label) in ["none", "2 taps"].into_iter().enumerate() {
        let tps: Vec<f64> = runs[i].iter().map(|o| o.ticks_per_s).collect();
        let m = median(&tps);
        let run_ids: Vec<String> = runs[i].iter().map(|o| o.run_id.clone()).collect();
        let left = leftover_shm(run_ids.iter().map(String::as_str));
        if !left.is_empty() {
            bail!("runs left /dev/shm entries: {left:?}");
        }
        results.push(TapsResult {
            taps: label.to_string(),
            ticks: plan.ticks,
            repeats,
            ticks_per_s: m,
            ticks_per_s_runs: tps,
            ratio_to_none: m / none_median.max(1e-12),
            tap_messages: runs[i].iter().map(|o| o.reading.messages).sum(),
            tap_missed: runs[i].iter().map(|o| o.reading.missed).sum(),
            same_trace: runs[i].iter().all(|o| o.digest == reference),
            trace_digest: reference.clone(),
            run_ids,
        });
    }
    let checks = checks(&results);
    let settings = TapsSettings {
        quick: opts.quick,
        repeats,
        scenario: plan.name.clone(),
        ticks: plan.ticks,
        dt_s: plan.dt,
        method: "paper scenario, process engine, --pace max; runs alternate without a tap and \
                 with two taps on records (one reading every message, one attached and never \
                 reading); ticks/s = ticks / tick-loop wall time, median over repeats"
            .into(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    let mut doc = BenchDoc::new("taps", settings, results);
    doc.checks = checks;
    doc.notes
        .push("a measurement on a shared machine: the checks are reported, never asserted".into());
    Ok(doc)
}

fn checks(rs: &[TapsResult]) -> Vec<Check> {
    let mut out = Vec::new();
    for r in rs.iter().filter(|r| r.taps != "none") {
        out.extend(attached_checks(
            "ticks/s with 2 taps / without",
            "trace with 2 taps = without (share)",
            r.ratio_to_none,
            r.ticks_per_s,
            r.repeats,
            r.same_trace,
            &r.trace_digest,
        ));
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
            "shoal bench taps: {} ({} ticks, process engine, --pace max), two taps on records \
             (one reading, one stopped) against none, median of {}",
            self.settings.scenario, self.settings.ticks, self.settings.repeats
        );
        let _ = writeln!(s, "{}", self.hardware.summary());
        let _ = writeln!(
            s,
            "{:<8} {:>12} {:>8} {:>14} {:>12} {:>6}",
            "taps", "ticks/s", "ratio", "tap messages", "tap missed", "trace"
        );
        for r in &self.results {
            let _ = writeln!(
                s,
                "{:<8} {:>12.0} {:>8.3} {:>14} {:>12} {:>6}",
                r.taps,
                r.ticks_per_s,
                r.ratio_to_none,
                r.tap_messages,
                r.tap_missed,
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
