//! `shoal sweep SCENARIO --seeds A..B --set key=v1,v2 …`: the grid of every combination of the
//! `--set` values × every seed, run on the inline engine on all cores (metrics only, no files per
//! run), written as one CSV row per run and a markdown table of mean ± sd per setting.
//!
//! `--shard K/N` runs the runs of the plan whose index `i` has `i % N == K - 1`, so that N
//! machines share one grid; [`super::shard`] writes what each ran and merges them.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use shoal_engine::Stop;
use shoal_orchestrator::metrics::Metrics;
use shoal_orchestrator::run::metrics_only;
use shoal_orchestrator::scenario::Scenario;

/// One `--set key=v1,v2,…`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    pub key: String,
    pub values: Vec<String>,
}

/// `key=v1,v2`; commas inside brackets (`[0.0, 0.0]`) do not split.
pub(crate) fn parse_set(arg: &str) -> Result<Axis, String> {
    let (key, values) = arg
        .split_once('=')
        .ok_or_else(|| format!("--set {arg}: expected KEY=VALUE[,VALUE…]"))?;
    let mut out = Vec::new();
    let mut depth = 0i32;
    let mut cur = String::new();
    for c in values.chars() {
        match c {
            '[' | '{' => depth += 1,
            ']' | '}' => depth -= 1,
            _ => {}
        }
        if c == ',' && depth == 0 {
            out.push(std::mem::take(&mut cur).trim().to_string());
        } else {
            cur.push(c);
        }
    }
    out.push(cur.trim().to_string());
    if key.trim().is_empty() || out.iter().any(String::is_empty) {
        return Err(format!(
            "--set {arg}: expected KEY=VALUE[,VALUE…] with no empty value"
        ));
    }
    Ok(Axis {
        key: key.trim().to_string(),
        values: out,
    })
}

/// `A..B` (inclusive) or a single seed.
pub(crate) fn parse_seeds(arg: &str) -> Result<Vec<u64>, String> {
    let bad = || format!("--seeds {arg}: expected A..B (inclusive, A ≤ B) or one seed");
    match arg.split_once("..") {
        Some((a, b)) => {
            let a: u64 = a.trim().parse().map_err(|_| bad())?;
            let b: u64 = b.trim().parse().map_err(|_| bad())?;
            if a > b || b - a > 100_000 {
                return Err(bad());
            }
            Ok((a..=b).collect())
        }
        None => arg.trim().parse().map(|s| vec![s]).map_err(|_| bad()),
    }
}

/// The seeds as `--seeds` takes them back: `A..B`, or the one seed.
pub(crate) fn seeds_label(seeds: &[u64]) -> String {
    match (seeds.first(), seeds.last()) {
        (Some(a), Some(b)) if a != b => format!("{a}..{b}"),
        (Some(a), _) => a.to_string(),
        _ => String::new(),
    }
}

/// `--shard K/N`: the K-th of N disjoint slices of the plan, K counted from 1 (Slurm's
/// `--array=1-N` hands each task its K as `$SLURM_ARRAY_TASK_ID`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct Shard {
    pub k: usize,
    pub n: usize,
}

/// More shards than any cluster's job array holds; a bound keeps a merge's bookkeeping small.
pub(crate) const MAX_SHARDS: usize = 100_000;

impl Shard {
    pub(crate) fn parse(arg: &str) -> Result<Shard, String> {
        let bad = |why: &str| format!("--shard {arg}: {why}");
        let (k, n) = arg
            .split_once('/')
            .ok_or_else(|| bad("expected K/N, e.g. 2/3 (shard 2 of 3, K counted from 1)"))?;
        let num = |s: &str, what: &str| {
            s.trim().parse::<usize>().map_err(|_| {
                bad(&format!(
                    "{what} {s:?} is not a whole number (expected K/N)"
                ))
            })
        };
        let (k, n) = (num(k, "K")?, num(n, "N")?);
        if n == 0 {
            return Err(bad("N must be at least 1"));
        }
        if n > MAX_SHARDS {
            return Err(bad(&format!("N must be at most {MAX_SHARDS}")));
        }
        if !(1..=n).contains(&k) {
            return Err(bad(&format!(
                "K must be between 1 and N = {n} (K counts from 1, as --array=1-{n} does)"
            )));
        }
        Ok(Shard { k, n })
    }

    /// Round robin rather than blocks: the plan runs each setting's seeds in a row, and settings
    /// differ in cost, so blocks would give one shard all the slow runs.
    pub(crate) fn owns(self, index: usize) -> bool {
        index % self.n == self.k - 1
    }

    /// How many of `total` runs are this shard's: the indices K − 1, K − 1 + N, … below `total`.
    /// Counted, not enumerated: a merge asks it of every missing shard, up to [`MAX_SHARDS`].
    pub(crate) fn len_of(self, total: usize) -> usize {
        (total + self.n - self.k) / self.n
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// One combination of `--set` values.
pub(crate) type Setting = Vec<(String, String)>;

/// Every combination of the axes' values (one empty setting when there are none).
pub(crate) fn settings(axes: &[Axis]) -> Vec<Setting> {
    let mut out: Vec<Setting> = vec![Vec::new()];
    for axis in axes {
        let mut next = Vec::with_capacity(out.len() * axis.values.len());
        for s in &out {
            for v in &axis.values {
                let mut t = s.clone();
                t.push((axis.key.clone(), v.clone()));
                next.push(t);
            }
        }
        out = next;
    }
    out
}

pub(crate) fn setting_label(s: &Setting) -> String {
    if s.is_empty() {
        return "(scenario as given)".into();
    }
    s.iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// One run of the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct SweepRun {
    /// Its place in the plan ([`plan`]'s order).
    pub index: usize,
    pub setting: Setting,
    pub seed: u64,
    /// Its metrics, or why it did not finish (a divergence is a result).
    pub outcome: Result<Metrics, String>,
}

/// One run to make.
#[derive(Debug, Clone)]
pub(crate) struct Job {
    pub index: usize,
    pub setting: Setting,
    pub seed: u64,
    pub scenario: Scenario,
}

/// Build every run's scenario first, so a bad `--set` fails before anything runs. Settings
/// outer, seeds inner: job `i` is setting `i / seeds.len()` with seed `i % seeds.len()`. Each
/// grid point's settings are checked together, not one by one, so that the order of the `--set`s
/// never decides whether a valid combination is accepted.
pub(crate) fn plan(
    base: &Scenario,
    seeds: &[u64],
    settings: &[Setting],
) -> Result<Vec<Job>, String> {
    let mut jobs = Vec::new();
    for s in settings {
        let sc = if s.is_empty() {
            base.clone()
        } else {
            base.with_sets(s).map_err(|e| e.to_string())?
        };
        for &seed in seeds {
            let mut run = sc.clone();
            run.set_seed(seed).map_err(|e| e.to_string())?;
            jobs.push(Job {
                index: jobs.len(),
                setting: s.clone(),
                seed,
                scenario: run,
            });
        }
    }
    Ok(jobs)
}

/// Run the jobs on every core; `progress(done, total)` after each. The runs come back sorted by
/// index.
pub(crate) fn run(
    jobs: Vec<Job>,
    stop: &Stop,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<SweepRun> {
    let total = jobs.len();
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(total.max(1));
    let queue = Mutex::new(jobs.into_iter());
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<SweepRun>> = Mutex::new(Vec::with_capacity(total));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    if stop.requested() {
                        return;
                    }
                    let next = queue.lock().map_or(None, |mut q| q.next());
                    let Some(job) = next else {
                        return;
                    };
                    let outcome = metrics_only(&job.scenario, stop);
                    // A run cut short by Ctrl-C is no result: leave it out rather than count
                    // it as a failure.
                    if stop.requested() && outcome.is_err() {
                        return;
                    }
                    if let Ok(mut r) = results.lock() {
                        r.push(SweepRun {
                            index: job.index,
                            setting: job.setting,
                            seed: job.seed,
                            outcome,
                        });
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                }
            });
        }
    });
    let mut out = results.into_inner().unwrap_or_default();
    out.sort_by_key(|r| r.index);
    out
}

/// Mean and sample standard deviation.
pub(crate) fn mean_sd(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    Some((mean, var.sqrt()))
}

/// `mean ± sd` with `prec` decimals, or – when there is nothing.
pub(crate) fn pm(xs: &[f64], prec: usize) -> String {
    mean_sd(xs).map_or_else(|| "–".into(), |(m, s)| format!("{m:.prec$} ± {s:.prec$}"))
}

/// Figures a sweep table reports per run.
pub(crate) fn worst_rmse(m: &Metrics) -> Option<f64> {
    m.followers.iter().filter_map(|f| f.rmse_m).reduce(f64::max)
}

pub(crate) fn mean_rmse(m: &Metrics) -> Option<f64> {
    let v: Vec<f64> = m.followers.iter().filter_map(|f| f.rmse_m).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

pub(crate) fn triggers_per_follower(m: &Metrics) -> f64 {
    m.communication.follower_triggers as f64 / m.followers.len().max(1) as f64
}

/// One CSV row per run.
pub(crate) fn write_csv(runs: &[SweepRun], axes: &[Axis], path: &Path) -> std::io::Result<()> {
    let mut s = String::new();
    let keys: Vec<&str> = axes.iter().map(|a| a.key.as_str()).collect();
    let follower_names: Vec<String> = runs
        .iter()
        .find_map(|r| r.outcome.as_ref().ok())
        .map_or_else(Vec::new, |m| {
            m.followers.iter().map(|f| f.name.clone()).collect()
        });
    let n_faults = runs
        .iter()
        .filter_map(|r| r.outcome.as_ref().ok())
        .map(|m| m.faults.len())
        .max()
        .unwrap_or(0);
    for k in &keys {
        let _ = write!(s, "{k},");
    }
    s.push_str("seed,status,mean_rmse_m,worst_rmse_m,worst_mae_m,triggers_per_follower,reduction,deliveries,lost");
    for n in &follower_names {
        let _ = write!(s, ",rmse_m {n},mae_m {n},triggers {n}");
    }
    for i in 0..n_faults {
        let _ = write!(
            s,
            ",fault{i}_peak_error_m,fault{i}_lambda_hat_after,fault{i}_bhat_shift,fault{i}_recovery_s"
        );
    }
    s.push_str(",trace_digest\n");
    let opt = |v: Option<f64>| v.map_or_else(String::new, |x| x.to_string());
    for r in runs {
        for k in &keys {
            let v = r
                .setting
                .iter()
                .find(|(kk, _)| kk == k)
                .map_or("", |(_, v)| v.as_str());
            let _ = write!(s, "\"{}\",", v.replace('"', "\"\""));
        }
        match &r.outcome {
            Err(e) => {
                let _ = writeln!(s, "{},\"failed: {}\"", r.seed, e.replace('"', "'"));
            }
            Ok(m) => {
                let worst_mae = m.followers.iter().filter_map(|f| f.mae_m).reduce(f64::max);
                let _ = write!(
                    s,
                    "{},ok,{},{},{},{},{},{},{}",
                    r.seed,
                    opt(mean_rmse(m)),
                    opt(worst_rmse(m)),
                    opt(worst_mae),
                    triggers_per_follower(m),
                    opt(m.communication.reduction),
                    m.communication.deliveries,
                    m.communication.lost
                );
                for f in &m.followers {
                    let _ = write!(s, ",{},{},{}", opt(f.rmse_m), opt(f.mae_m), f.triggers);
                }
                for i in 0..n_faults {
                    let f = m.faults.get(i);
                    let _ = write!(
                        s,
                        ",{},{},{},{}",
                        opt(f.and_then(|f| f.peak_error_m)),
                        opt(f.and_then(|f| f.lambda_hat_after)),
                        opt(f.and_then(|f| f.bhat_shift)),
                        opt(f.and_then(|f| f.recovery_s))
                    );
                }
                let _ = writeln!(s, ",{}", m.trace_digest);
            }
        }
    }
    std::fs::write(path, s)
}

/// The runs of one setting, in input order.
pub(crate) fn group(runs: &[SweepRun]) -> Vec<(Setting, Vec<&SweepRun>)> {
    let mut out: Vec<(Setting, Vec<&SweepRun>)> = Vec::new();
    for r in runs {
        match out.iter_mut().find(|(s, _)| *s == r.setting) {
            Some((_, v)) => v.push(r),
            None => out.push((r.setting.clone(), vec![r])),
        }
    }
    out
}

/// The markdown summary: mean ± sd over seeds of every setting.
pub(crate) fn markdown(runs: &[SweepRun]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| setting | runs ok | mean RMSE (m) | worst RMSE (m) | triggers per follower | reduction | fault peaks (m) | λ̂ after faults | b̂ shifts |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for (setting, rs) in group(runs) {
        let ok: Vec<&Metrics> = rs.iter().filter_map(|r| r.outcome.as_ref().ok()).collect();
        let col = |f: &dyn Fn(&Metrics) -> Option<f64>| {
            ok.iter().filter_map(|m| f(m)).collect::<Vec<f64>>()
        };
        let n_faults = ok.iter().map(|m| m.faults.len()).max().unwrap_or(0);
        let per_fault =
            |get: &dyn Fn(&shoal_orchestrator::metrics::FaultMetrics) -> Option<f64>,
             prec: usize|
             -> String {
                (0..n_faults)
                    .map(|i| {
                        pm(
                            &ok.iter()
                                .filter_map(|m| m.faults.get(i).and_then(get))
                                .collect::<Vec<_>>(),
                            prec,
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            };
        let failed: Vec<String> = rs
            .iter()
            .filter(|r| r.outcome.is_err())
            .map(|r| r.seed.to_string())
            .collect();
        let ok_cell = if failed.is_empty() {
            format!("{}/{}", ok.len(), rs.len())
        } else {
            format!(
                "{}/{} (diverged: seed {})",
                ok.len(),
                rs.len(),
                failed.join(", ")
            )
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            setting_label(&setting),
            ok_cell,
            pm(&col(&mean_rmse), 4),
            pm(&col(&worst_rmse), 4),
            pm(&col(&|m| Some(triggers_per_follower(m))), 1),
            pm(&col(&|m| m.communication.reduction.map(|r| 100.0 * r)), 2),
            per_fault(&|f| f.peak_error_m, 4),
            per_fault(&|f| f.lambda_hat_after, 3),
            per_fault(&|f| f.bhat_shift, 2),
        );
    }
    s
}

/// What shapes a sweep's runs and its `sweep.md` header, as the command line spelled it: equal
/// for every shard of one sweep, so that a merge writes the header of the unsharded sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Grid {
    /// The SCENARIO argument ("paper" or a path).
    pub scenario: String,
    pub scenario_name: String,
    /// `A..B` or one seed ([`seeds_label`]).
    pub seeds: String,
    /// Every `--set`, as given.
    pub sets: Vec<String>,
    pub duration: Option<f64>,
    /// The scenario's after `--duration`.
    pub duration_s: f64,
    pub dt_s: f64,
    pub window_s: [f64; 2],
    /// The scenario's faults that start before the end.
    pub faults_firing: usize,
    /// Runs of the whole grid.
    pub runs: usize,
}

impl Grid {
    /// `base` is the scenario after `--duration`.
    pub(crate) fn new(
        scenario: &str,
        base: &Scenario,
        seeds: &[u64],
        sets: &[String],
        duration: Option<f64>,
        runs: usize,
    ) -> Grid {
        Grid {
            scenario: scenario.to_string(),
            scenario_name: base.name.clone(),
            seeds: seeds_label(seeds),
            sets: sets.to_vec(),
            duration,
            duration_s: base.duration_s,
            dt_s: base.dt_s,
            window_s: base.metrics.window_s,
            faults_firing: base
                .faults
                .iter()
                .filter(|f| f.at_s < base.duration_s)
                .count(),
            runs,
        }
    }

    /// The command that makes the sweep again: what shapes the runs, so neither `--out` nor
    /// `--shard`.
    pub(crate) fn command(&self) -> String {
        let mut command = format!("shoal sweep {} --seeds {}", self.scenario, self.seeds);
        for a in &self.sets {
            let _ = write!(command, " --set '{a}'");
        }
        if let Some(d) = self.duration {
            let _ = write!(command, " --duration {d}");
        }
        command
    }

    /// `sweep.md`'s header over `done` runs; `note` follows the parenthesis (an interruption, a
    /// shard).
    pub(crate) fn header(&self, done: usize, note: &str) -> String {
        format!(
            "# Sweep of {} over seeds {}\n\nGenerated by `{}` (Shoal {}; {done} runs, inline \
             engine){note}. Every run: {} s at dt = {} s, metrics window [{}, {}] s, {} fault(s) \
             of the scenario firing.\n\n",
            self.scenario_name,
            self.seeds,
            self.command(),
            env!("CARGO_PKG_VERSION"),
            self.duration_s,
            self.dt_s,
            self.window_s[0],
            self.window_s[1],
            self.faults_firing,
        )
    }

    pub(crate) fn axes(&self) -> Result<Vec<Axis>, String> {
        self.sets.iter().map(|a| parse_set(a)).collect()
    }

    /// Every run's setting and seed in plan order, from the options alone (no scenario needed).
    pub(crate) fn layout(&self) -> Result<Vec<(Setting, u64)>, String> {
        let seeds = parse_seeds(&self.seeds)?;
        Ok(settings(&self.axes()?)
            .into_iter()
            .flat_map(|s| seeds.iter().map(move |&seed| (s.clone(), seed)))
            .collect())
    }
}

/// `sweep.csv` and `sweep.md` (the header, then the table) into `dir`; returns the table.
pub(crate) fn write_outputs(
    dir: &Path,
    runs: &[SweepRun],
    axes: &[Axis],
    header: &str,
) -> std::io::Result<String> {
    let md = markdown(runs);
    write_csv(runs, axes, &dir.join("sweep.csv"))?;
    std::fs::write(dir.join("sweep.md"), format!("{header}{md}"))?;
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_and_seeds_parse() {
        assert_eq!(parse_seeds("1..3"), Ok(vec![1, 2, 3]));
        assert_eq!(parse_seeds("7"), Ok(vec![7]));
        assert!(parse_seeds("3..1").is_err());
        assert!(parse_seeds("x").is_err());
        let a = parse_set("trigger.hold=zoh,predictive").expect("set");
        assert_eq!(a.values, ["zoh", "predictive"]);
        let b =
            parse_set("environment.current_ned_mps=[0.0, 0.0, 0.0],[0.3, 0.0, 0.0]").expect("set");
        assert_eq!(b.values.len(), 2);
        assert!(parse_set("trigger.hold").is_err());
        assert!(parse_set("trigger.hold=zoh,").is_err());
        let grid = settings(&[a, b]);
        assert_eq!(grid.len(), 4);
        assert_eq!(
            grid[1],
            vec![
                ("trigger.hold".into(), "zoh".into()),
                (
                    "environment.current_ned_mps".into(),
                    "[0.3, 0.0, 0.0]".into()
                )
            ]
        );
    }

    #[test]
    fn shards_parse_and_split_the_plan_round_robin() {
        assert_eq!(Shard::parse("2/3"), Ok(Shard { k: 2, n: 3 }));
        assert_eq!(Shard::parse(" 1 / 1 "), Ok(Shard { k: 1, n: 1 }));
        assert_eq!(
            Shard::parse("4/3"),
            Err(
                "--shard 4/3: K must be between 1 and N = 3 (K counts from 1, as --array=1-3 does)"
                    .into()
            )
        );
        assert!(Shard::parse("0/3").is_err_and(|e| e.contains("between 1 and N = 3")));
        assert_eq!(
            Shard::parse("1/0"),
            Err("--shard 1/0: N must be at least 1".into())
        );
        assert_eq!(
            Shard::parse("1/100000"),
            Ok(Shard {
                k: 1,
                n: MAX_SHARDS
            })
        );
        assert_eq!(
            Shard::parse("1/100001"),
            Err("--shard 1/100001: N must be at most 100000".into())
        );
        for bad in ["x", "2", "2/x", "-1/3", "1/3/4", "/3", ""] {
            let e = Shard::parse(bad).expect_err(bad);
            assert!(e.starts_with(&format!("--shard {bad}: ")), "{e}");
        }
        assert_eq!(Shard { k: 2, n: 3 }.to_string(), "2/3");
        let s = Shard { k: 1, n: 3 };
        assert_eq!((0..7).filter(|&i| s.owns(i)).collect::<Vec<_>>(), [0, 3, 6]);
        for n in 1..=5 {
            for total in 0..12 {
                let shards: Vec<Shard> = (1..=n).map(|k| Shard { k, n }).collect();
                for i in 0..total {
                    let owners = shards.iter().filter(|s| s.owns(i)).count();
                    assert_eq!(owners, 1, "run {i} of {total} in {owners} of {n} shards");
                }
                for s in &shards {
                    let owned = (0..total).filter(|&i| s.owns(i)).count();
                    assert_eq!(s.len_of(total), owned, "shard {s} of {total} runs");
                }
                let sizes: Vec<usize> = shards.iter().map(|s| s.len_of(total)).collect();
                assert_eq!(sizes.iter().sum::<usize>(), total);
                let (lo, hi) = (sizes.iter().min(), sizes.iter().max());
                assert!(hi.zip(lo).is_some_and(|(h, l)| h - l <= 1), "{sizes:?}");
            }
        }
    }

    #[test]
    fn the_header_names_what_shapes_the_runs_only() {
        let mut base = Scenario::paper().expect("paper");
        base.clip_duration(2.0).expect("clip");
        let sets = vec!["trigger.hold=zoh,formation".to_string()];
        let grid = Grid::new(
            "paper",
            &base,
            &parse_seeds("1..3").expect("seeds"),
            &sets,
            Some(2.0),
            6,
        );
        assert_eq!(
            grid.header(6, ""),
            format!(
                "# Sweep of paper over seeds 1..3\n\nGenerated by `shoal sweep paper --seeds 1..3 \
                 --set 'trigger.hold=zoh,formation' --duration 2` (Shoal {}; 6 runs, inline \
                 engine). Every run: 2 s at dt = 0.01 s, metrics window [0, 2] s, 0 fault(s) of \
                 the scenario firing.\n\n",
                env!("CARGO_PKG_VERSION")
            )
        );
        assert_eq!(
            grid.layout().expect("layout")[4],
            (vec![("trigger.hold".into(), "formation".into())], 2)
        );
        assert_eq!(seeds_label(&[7]), "7");
        assert_eq!(seeds_label(&parse_seeds("3..5").expect("seeds")), "3..5");
    }

    #[test]
    fn mean_and_sample_sd() {
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0, 4.0]).expect("values");
        assert!((m - 2.5).abs() < 1e-12);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[]), None);
        assert_eq!(pm(&[2.0], 1), "2.0 ± 0.0");
    }

    #[test]
    fn a_grid_point_is_checked_as_a_whole_whatever_the_order_of_its_sets() {
        let base = Scenario::paper()
            .and_then(|s| s.with_set("control.reference", "consensus"))
            .expect("consensus");
        let heartbeat = "control.heartbeat_s=30";
        let timeout = "control.neighbor_timeout_s=500";
        for order in [[heartbeat, timeout], [timeout, heartbeat]] {
            let axes: Vec<Axis> = order.iter().map(|a| parse_set(a).expect("set")).collect();
            let jobs =
                plan(&base, &[1], &settings(&axes)).unwrap_or_else(|e| panic!("{order:?}: {e}"));
            assert_eq!(jobs.len(), 1);
            assert_eq!(jobs[0].scenario.control.heartbeat_s, 30.0);
            assert_eq!(jobs[0].scenario.control.neighbor_timeout_s, 500.0);
        }
        // Still refused when the combination is invalid, naming the key, on one line.
        let axes =
            [heartbeat, "control.neighbor_timeout_s=500,20"].map(|a| parse_set(a).expect("set"));
        let e = plan(&base, &[1], &settings(&axes)).expect_err("timeout 20 < heartbeat 30");
        assert!(
            e.starts_with("--set control.heartbeat_s=30: control.heartbeat_s: must be below"),
            "{e}"
        );
        assert_eq!(e.lines().count(), 1, "{e}");
    }

    #[test]
    fn a_small_grid_runs_and_is_summarised() {
        let mut base = Scenario::paper().expect("paper");
        base.clip_duration(5.0).expect("clip");
        let axes = vec![parse_set("trigger.hold=zoh,formation").expect("set")];
        let jobs = plan(&base, &[1, 2], &settings(&axes)).expect("plan");
        assert_eq!(jobs.len(), 4);
        let stop = Stop::new();
        let runs = run(jobs, &stop, &|_, _| {});
        assert_eq!(runs.len(), 4);
        assert!(runs.iter().all(|r| r.outcome.is_ok()));
        // Same setting and seed as a solo run: same digest; the two holds differ.
        let zoh1 = runs[0].outcome.as_ref().expect("ok");
        let mut solo = base.with_set("trigger.hold", "zoh").expect("set");
        solo.set_seed(1).expect("seed");
        assert_eq!(
            metrics_only(&solo, &stop).expect("ok").trace_digest,
            zoh1.trace_digest
        );
        // Another seed is another run; another hold triggers differently (in leader mode the
        // samples do not enter the control law, so the states themselves may agree).
        assert_ne!(
            zoh1.trace_digest,
            runs[1].outcome.as_ref().expect("ok").trace_digest
        );
        assert_ne!(
            zoh1.communication.follower_triggers,
            runs[2]
                .outcome
                .as_ref()
                .expect("ok")
                .communication
                .follower_triggers
        );
        let md = markdown(&runs);
        assert_eq!(md.lines().count(), 4, "{md}");
        assert!(md.contains("trigger.hold=zoh") && md.contains("2/2"));
        let tmp = tempfile::tempdir().expect("tmp");
        write_csv(&runs, &axes, &tmp.path().join("s.csv")).expect("csv");
        let csv = std::fs::read_to_string(tmp.path().join("s.csv")).expect("read");
        assert_eq!(csv.lines().count(), 5);
    }
}
