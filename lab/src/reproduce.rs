//! `shoal reproduce --seeds 1..20`: the documented study behind `docs/reproduction.md`, written by
//! this command, never by hand. Sweeps on the inline engine (all cores, metrics only): the paper
//! scenario over every seed (Table 2 as mean ± sd); the paper scenario with the real actuator
//! limits (`scenarios/paper-thrust-limited.toml`, with and without crab guidance); consensus
//! mode in its delay-robust and its reconstructed form with every hold, on the paper scenario
//! and on the sparse swarm8 scenario; every trigger and hold in both reference modes; a sweep of
//! the DETM parameters (α, γ, σ_min) in consensus mode, where the samples enter the control law;
//! and two probes of the paper scenario (no nominal feed-forward; no current).

mod template;

use crate::sweep::{self, Axis, Setting, SweepRun, mean_sd, pm, worst_rmse};
use shoal_engine::Stop;
use shoal_orchestrator::metrics::{FaultMetrics, FollowerMetrics, Metrics};
use shoal_orchestrator::scenario::Scenario;
use shoal_orchestrator::summary::{PAPER_FAULT_PEAK_M, PAPER_REDUCTION, PAPER_TABLE2};
use template::{fill, phrase};

/// The RMSE bound of the paper's claim (and of the DETM sweep's search).
pub(crate) const RMSE_BOUND_M: f64 = 0.15;

/// Every sweep of the study.
pub(crate) struct StudyResults {
    pub seeds: Vec<u64>,
    pub paper: Vec<SweepRun>,
    pub triggers: Vec<SweepRun>,
    pub detm: Vec<SweepRun>,
    /// The DETM grid of `sparse_axes` on the sparse swarm8 scenario.
    pub sparse: Vec<SweepRun>,
    pub probes: Vec<SweepRun>,
    /// `paper-thrust-limited` as written and with `limited_settings`.
    pub limited: Vec<SweepRun>,
    /// `consensus_settings` on the paper scenario.
    pub consensus_paper: Vec<SweepRun>,
    /// `consensus_settings` on the sparse swarm8 scenario.
    pub consensus_sparse: Vec<SweepRun>,
    /// Wall-clock time of the whole study, s.
    pub elapsed_s: f64,
}

fn set(pairs: &[(&str, &str)]) -> Setting {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

/// Both reference modes × (the dynamic trigger with each hold, the static and periodic
/// baselines with the paper's zero-order hold and with the formation hold).
pub(crate) fn trigger_settings() -> Vec<Setting> {
    let mut out = Vec::new();
    for mode in ["consensus", "leader"] {
        for hold in ["formation", "predictive", "zoh"] {
            out.push(set(&[
                ("control.reference", mode),
                ("trigger.kind", "dynamic"),
                ("trigger.hold", hold),
            ]));
        }
        for kind in ["static", "periodic"] {
            for hold in ["formation", "zoh"] {
                out.push(set(&[
                    ("control.reference", mode),
                    ("trigger.kind", kind),
                    ("trigger.hold", hold),
                ]));
            }
        }
    }
    out
}

/// α × γ × σ_min around the paper's (0.5, 5, 0.001), consensus mode, formation hold.
pub(crate) fn detm_axes() -> Vec<Axis> {
    let axis = |k: &str, v: &[&str]| Axis {
        key: k.into(),
        values: v.iter().map(|s| s.to_string()).collect(),
    };
    vec![
        axis("control.reference", &["consensus"]),
        // σ_min barely moves anything (the rows at 0.001/0.01/0.1 agreed within their sd in a
        // first 27-setting sweep), so its axis is two points and α, γ reach further: the best
        // setting of a 4 × 4 grid sat at its corner (α 0.25, γ 10).
        axis("trigger.alpha", &["0.1", "0.25", "0.5", "1.0", "2.0"]),
        axis("trigger.gamma", &["1.0", "2.5", "5.0", "10.0", "20.0"]),
        axis("trigger.sigma_min", &["0.001", "0.1"]),
    ]
}

/// The sparse graph where the consensus terms carry the leader information: only USV 1 and
/// USV 2 hear the leader (with a link outage, a thrust loss, an agent crash and acoustic loss).
pub(crate) const SPARSE_SCENARIO: &str = "scenarios/swarm8-consensus-circle.toml";

pub(crate) fn sparse_scenario() -> Result<Scenario, String> {
    Scenario::from_toml_str(
        include_str!("../../scenarios/swarm8-consensus-circle.toml"),
        SPARSE_SCENARIO,
    )
    .map_err(|e| e.to_string())
}

/// A coarser α × γ grid for the sparse scenario: σ ≈ γ/α from 0.5 to 200.
pub(crate) fn sparse_axes() -> Vec<Axis> {
    let axis = |k: &str, v: &[&str]| Axis {
        key: k.into(),
        values: v.iter().map(|s| s.to_string()).collect(),
    };
    vec![
        axis("trigger.alpha", &["0.1", "0.5", "2.0"]),
        axis("trigger.gamma", &["1.0", "5.0", "20.0"]),
    ]
}

/// The paper scenario with the real vehicles' actuator limits.
pub(crate) const LIMITED_SCENARIO: &str = "scenarios/paper-thrust-limited.toml";

pub(crate) fn limited_scenario() -> Result<Scenario, String> {
    Scenario::from_toml_str(
        include_str!("../../scenarios/paper-thrust-limited.toml"),
        LIMITED_SCENARIO,
    )
    .map_err(|e| e.to_string())
}

/// The limited scenario as written, and without crab guidance (the heading held at ψ₀ as a fully
/// actuated vehicle would).
pub(crate) fn limited_settings() -> Vec<Setting> {
    vec![Vec::new(), set(&[("control.crab", "none")])]
}

/// Consensus mode in both forms with the dynamic trigger and every hold.
pub(crate) fn consensus_settings() -> Vec<Setting> {
    let mut out = Vec::new();
    for form in ["delay_robust", "reconstructed"] {
        for hold in ["zoh", "predictive", "formation"] {
            out.push(set(&[
                ("control.reference", "consensus"),
                ("control.consensus", form),
                ("trigger.hold", hold),
            ]));
        }
    }
    out
}

pub(crate) fn probe_settings() -> Vec<Setting> {
    vec![
        set(&[("control.feedforward", "none")]),
        set(&[("environment.current_ned_mps", "[0.0, 0.0, 0.0]")]),
    ]
}

/// Run the whole study. `progress(section, done, total)`.
pub(crate) fn run_study(
    seeds: &[u64],
    stop: &Stop,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<StudyResults, String> {
    let paper = Scenario::paper().map_err(|e| e.to_string())?;
    let sparse = sparse_scenario()?;
    let limited = limited_scenario()?;
    let on = |base: &Scenario, name: &str, settings: &[Setting]| -> Result<Vec<SweepRun>, String> {
        let jobs = sweep::plan(base, seeds, settings)?;
        let runs = sweep::run(jobs, stop, &|d, t| progress(name, d, t));
        if stop.requested() {
            return Err("interrupted".into());
        }
        Ok(runs)
    };
    let section = |name: &str, settings: &[Setting]| on(&paper, name, settings);
    let started = std::time::Instant::now();
    let mut results = StudyResults {
        seeds: seeds.to_vec(),
        paper: section("paper scenario", &[Vec::new()])?,
        limited: on(
            &limited,
            "thrust-limited paper scenario",
            &limited_settings(),
        )?,
        consensus_paper: section("consensus forms", &consensus_settings())?,
        consensus_sparse: on(
            &sparse,
            "consensus forms, sparse graph",
            &consensus_settings(),
        )?,
        triggers: section("triggers and holds", &trigger_settings())?,
        detm: section("DETM parameters", &sweep::settings(&detm_axes()))?,
        sparse: on(
            &sparse,
            "DETM parameters, sparse graph",
            &sweep::settings(&sparse_axes()),
        )?,
        probes: section("probes", &probe_settings())?,
        elapsed_s: 0.0,
    };
    results.elapsed_s = started.elapsed().as_secs_f64();
    Ok(results)
}

fn ok(runs: &[SweepRun]) -> Vec<&Metrics> {
    runs.iter()
        .filter_map(|r| r.outcome.as_ref().ok())
        .collect()
}

fn of(runs: &[SweepRun], setting: &Setting) -> Vec<SweepRun> {
    runs.iter()
        .filter(|r| &r.setting == setting)
        .cloned()
        .collect()
}

fn fault_of(m: &Metrics, target: u32) -> Option<&FaultMetrics> {
    m.faults.iter().find(|f| f.target == Some(target))
}

fn col(ms: &[&Metrics], f: impl Fn(&Metrics) -> Option<f64>) -> Vec<f64> {
    ms.iter().filter_map(|m| f(m)).collect()
}

fn mean_of(ms: &[&Metrics], f: impl Fn(&Metrics) -> Option<f64>) -> Option<f64> {
    mean_sd(&col(ms, f)).map(|(m, _)| m)
}

fn diverged(runs: &[SweepRun]) -> String {
    let bad: Vec<String> = runs
        .iter()
        .filter(|r| r.outcome.is_err())
        .map(|r| r.seed.to_string())
        .collect();
    if bad.is_empty() {
        String::new()
    } else {
        phrase("diverged", &[("seeds", &bad.join(", "))])
    }
}

fn label(s: &Setting) -> String {
    s.iter()
        .map(|(_, v)| v.as_str())
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The markdown document. Its sentences are the snippets of `reproduce/reproduction.md`; the
/// functions below compute what fills them.
pub(crate) fn render(r: &StudyResults, command: &str) -> String {
    let paper = ok(&r.paper);
    let Some(first) = paper.first() else {
        return fill("no-run", &[("diverged", &diverged(&r.paper))]);
    };
    let mut s = intro(r, first, command);
    s.push_str(&paper_section(r, &paper, first));
    s.push_str(&limited_section(r));
    s.push_str(&consensus_section(r));
    s.push_str(&sweeps_section(r));
    s
}

/// The title and what produced the document.
fn intro(r: &StudyResults, first: &Metrics, command: &str) -> String {
    let seed_range = match (r.seeds.first(), r.seeds.last()) {
        (Some(a), Some(b)) => format!("{a}..{b}"),
        _ => String::new(),
    };
    let runs: usize = [
        &r.paper,
        &r.limited,
        &r.consensus_paper,
        &r.consensus_sparse,
        &r.triggers,
        &r.detm,
        &r.sparse,
        &r.probes,
    ]
    .iter()
    .map(|v| v.len())
    .sum();
    fill(
        "intro",
        &[
            ("command", &command),
            ("version", &first.shoal_version),
            ("git", &first.git),
            ("seeds", &r.seeds.len()),
            ("seed_range", &seed_range),
            ("duration", &first.duration_s),
            ("dt", &first.dt_s),
            ("cpu", &first.hardware.cpu),
            ("cores", &first.hardware.cores),
            ("runs", &runs),
            ("minutes", &format!("{:.0}", r.elapsed_s / 60.0)),
        ],
    )
}

/// The share of periodic broadcasting a run saved, %.
fn reduction_pct(m: &Metrics) -> Option<f64> {
    m.communication.reduction.map(|x| 100.0 * x)
}

fn per_follower(m: &Metrics) -> Option<f64> {
    Some(sweep::triggers_per_follower(m))
}

/// Table 2, the communication and the two faults of the paper scenario.
fn paper_section(r: &StudyResults, paper: &[&Metrics], first: &Metrics) -> String {
    let by_follower = |i: usize, f: &dyn Fn(&FollowerMetrics) -> Option<f64>| -> Vec<f64> {
        paper
            .iter()
            .filter_map(|m| m.followers.get(i).and_then(f))
            .collect()
    };
    let columns = 0..PAPER_TABLE2.len();
    let cells = |cell: &dyn Fn(usize) -> String| -> String {
        columns.clone().map(|i| format!(" {} |", cell(i))).collect()
    };
    let bold = |cell: &dyn Fn(usize) -> String| -> String {
        columns
            .clone()
            .map(|i| format!(" **{}** |", cell(i)))
            .collect()
    };
    let names: String = PAPER_TABLE2
        .iter()
        .map(|p| format!(" {} |", p.name))
        .collect();
    let f2 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(paper, |m| fault_of(m, 2).and_then(g));
    let f4 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(paper, |m| fault_of(m, 4).and_then(g));
    let responded = |n: u32| {
        let with = paper
            .iter()
            .filter(|m| fault_of(m, n).and_then(|f| f.response) == Some(true))
            .count();
        format!("{with} of {}", paper.len())
    };
    let ratio = |f: &FaultMetrics| match (f.peak_error_m, f.noise_m) {
        (Some(p), Some(n)) if n > 0.0 => Some(p / n),
        _ => None,
    };
    let column = |f: &dyn Fn(&FollowerMetrics) -> Option<f64>, prec: usize| {
        bold(&|i| pm(&by_follower(i, f), prec))
    };
    fill(
        "paper",
        &[
            ("finished", &paper.len()),
            ("runs", &r.paper.len()),
            ("diverged", &diverged(&r.paper)),
            ("names", &names),
            (
                "paper_rmse",
                &cells(&|i| format!("{:.2}", PAPER_TABLE2[i].rmse_m)),
            ),
            ("rmse", &column(&|f| f.rmse_m, 4)),
            (
                "paper_mae",
                &cells(&|i| format!("{:.2}", PAPER_TABLE2[i].mae_m)),
            ),
            ("mae", &column(&|f| f.mae_m, 4)),
            (
                "paper_triggers",
                &cells(&|i| PAPER_TABLE2[i].triggers.to_string()),
            ),
            ("triggers", &column(&|f| Some(f.triggers as f64), 1)),
            (
                "paper_interval",
                &cells(&|i| format!("{:.1}", PAPER_TABLE2[i].mean_interval_s)),
            ),
            ("interval", &column(&|f| f.mean_trigger_interval_s, 1)),
            (
                "samples",
                &pm(
                    &col(paper, |m| Some(m.communication.follower_triggers as f64)),
                    1,
                ),
            ),
            ("baseline", &first.communication.periodic_baseline),
            ("reduction", &pm(&col(paper, reduction_pct), 2)),
            (
                "paper_reduction",
                &format!("{:.1}", 100.0 * PAPER_REDUCTION),
            ),
            ("paper_peak", &PAPER_FAULT_PEAK_M),
            ("usv2_peak", &pm(&f2(&|f| f.peak_error_m), 4)),
            ("usv2_lambda", &pm(&f2(&|f| f.lambda_hat_after), 3)),
            ("auv4_peak", &pm(&f4(&|f| f.peak_error_m), 4)),
            ("auv4_shift", &pm(&f4(&|f| f.bhat_shift), 3)),
            ("usv2_ratio", &pm(&f2(&ratio), 1)),
            ("usv2_responded", &responded(2)),
            ("auv4_ratio", &pm(&f4(&ratio), 1)),
            ("auv4_responded", &responded(4)),
            ("usv2_recovery", &pm(&f2(&|f| f.recovery_s), 1)),
            ("auv4_recovery", &pm(&f4(&|f| f.recovery_s), 1)),
        ],
    )
}

/// The bound of the issue on the network's compensation: |b̂_i| ≤ 2·tau_max_i.
const BHAT_BOUND: f64 = 2.0;

/// The largest |b̂| / tau_max of one follower over its channels.
fn follower_bhat_ratio(f: &FollowerMetrics, sc: &Scenario) -> Option<f64> {
    let limit = sc
        .vehicles
        .iter()
        .find(|v| v.id == f.id)?
        .tau_max
        .as_ref()?;
    f.bhat_peak
        .iter()
        .zip(limit)
        .map(|(b, l)| b / l)
        .reduce(f64::max)
}

/// The largest |b̂_i| / tau_max_i of a run, over every follower and channel.
fn bhat_ratio(m: &Metrics, sc: &Scenario) -> Option<f64> {
    m.followers
        .iter()
        .filter_map(|f| follower_bhat_ratio(f, sc))
        .reduce(f64::max)
}

/// `paper-thrust-limited`: the paper's figures with the real actuators.
fn limited_section(r: &StudyResults) -> String {
    let Ok(sc) = limited_scenario() else {
        return String::new();
    };
    let settings = limited_settings();
    let runs = of(&r.limited, &settings[0]);
    let ms = ok(&runs);
    let finished = !runs.is_empty() && ms.len() == runs.len();
    let mut s = fill(
        "limited",
        &[
            ("scenario", &LIMITED_SCENARIO),
            ("finished", &ms.len()),
            ("runs", &runs.len()),
            ("diverged", &diverged(&runs)),
        ],
    );
    if let Some(first) = ms.first() {
        s.push_str(&feasibility(first));
    }
    s.push_str(&limited_table(&ms, runs.len(), finished, &sc));
    s.push_str(&limited_named(&ms, finished));
    s.push_str(&limited_faults(&ms, &of(&r.limited, &settings[1]), &sc));
    s
}

/// The feasibility verdict of the first run (the same for every seed).
fn feasibility(first: &Metrics) -> String {
    if first.feasibility.is_empty() {
        return fill("limited.feasible", &[]);
    }
    let rows: Vec<String> = first
        .feasibility
        .iter()
        .map(|f| {
            format!(
                "| {} | {} | {:.2} | {} | {:.2}× | {:.0} % |",
                f.name,
                f.channel,
                f.needed,
                f.limit,
                f.needed / f.limit,
                100.0 * f.share
            )
        })
        .collect();
    fill("limited.shortfalls", &[("rows", &rows.join("\n"))])
}

/// The per-follower table of the thrust-limited runs and the goals checked on it.
fn limited_table(ms: &[&Metrics], runs: usize, finished: bool, sc: &Scenario) -> String {
    let names: Vec<String> = ms
        .first()
        .map(|m| m.followers.iter().map(|f| f.name.clone()).collect())
        .unwrap_or_default();
    let follower_col = |i: usize, f: &dyn Fn(&FollowerMetrics) -> Option<f64>| {
        col(ms, |m| m.followers.get(i).and_then(f))
    };
    let row = |cell: &dyn Fn(usize) -> String| -> String {
        (0..names.len())
            .map(|i| format!(" {} |", cell(i)))
            .collect()
    };
    let saturated = |i: usize| -> String {
        let Some(kind) = ms
            .first()
            .and_then(|m| m.followers.get(i))
            .and_then(|f| shoal_protocol::VehicleKind::from_dof(f.lambda_hat_final.len()))
        else {
            return "–".into();
        };
        kind.actuator_names()
            .iter()
            .enumerate()
            .map(|(c, name)| {
                let v = follower_col(i, &|f| {
                    f.saturated_s.as_ref().and_then(|x| x.get(c).copied())
                });
                format!("{name} {}", pm(&v, 1))
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    let worst = col(ms, worst_rmse);
    let reduction = col(ms, reduction_pct);
    let worst_max = max_of(&worst);
    let reduction_min = reduction.iter().copied().fold(f64::NAN, f64::min);
    let ratio_max = max_of(&col(ms, |m| bhat_ratio(m, sc)));
    fill(
        "limited.table",
        &[
            ("names", &row(&|i| names[i].clone())),
            ("rule", &"---|".repeat(names.len())),
            ("rmse", &row(&|i| pm(&follower_col(i, &|f| f.rmse_m), 4))),
            (
                "max_error",
                &row(&|i| pm(&follower_col(i, &|f| f.max_error_m), 3)),
            ),
            (
                "triggers",
                &row(&|i| pm(&follower_col(i, &|f| Some(f.triggers as f64)), 1)),
            ),
            (
                "bhat",
                &row(&|i| pm(&follower_col(i, &|f| follower_bhat_ratio(f, sc)), 2)),
            ),
            ("saturated", &row(&saturated)),
            ("finished_verdict", &verdict(finished)),
            ("finished", &ms.len()),
            ("runs", &runs),
            ("rmse_bound", &RMSE_BOUND_M),
            (
                "rmse_verdict",
                &verdict(finished && worst_max <= RMSE_BOUND_M),
            ),
            ("worst", &pm(&worst, 4)),
            ("worst_max", &format!("{worst_max:.4}")),
            (
                "reduction_verdict",
                &verdict(finished && reduction_min >= 98.0),
            ),
            ("reduction", &pm(&reduction, 2)),
            ("reduction_min", &format!("{reduction_min:.2}")),
            ("bhat_bound", &BHAT_BOUND),
            (
                "bhat_verdict",
                &verdict(finished && ratio_max <= BHAT_BOUND),
            ),
            ("bhat_max", &format!("{ratio_max:.2}")),
        ],
    )
}

/// The nearest achievable version of the RMSE goal: the followers the feasibility verdict does
/// not name (nothing when it names none).
fn limited_named(ms: &[&Metrics], finished: bool) -> String {
    let named: Vec<u32> = ms
        .first()
        .map(|m| m.feasibility.iter().map(|f| f.vehicle).collect())
        .unwrap_or_default();
    if named.is_empty() {
        return String::new();
    }
    let feasible_worst = max_of(&col(ms, |m| {
        m.followers
            .iter()
            .filter(|f| !named.contains(&f.id))
            .filter_map(|f| f.rmse_m)
            .reduce(f64::max)
    }));
    let names: Vec<String> = ms
        .first()
        .map(|m| {
            m.followers
                .iter()
                .filter(|f| named.contains(&f.id))
                .map(|f| f.name.clone())
                .collect()
        })
        .unwrap_or_default();
    fill(
        "limited.named",
        &[
            ("names", &names.join(", ")),
            ("rmse_bound", &RMSE_BOUND_M),
            (
                "verdict",
                &verdict(finished && feasible_worst <= RMSE_BOUND_M),
            ),
            ("worst_max", &format!("{feasible_worst:.4}")),
        ],
    )
}

/// The faults with the real actuators, and the runs without crab guidance (`none`).
fn limited_faults(ms: &[&Metrics], none: &[SweepRun], sc: &Scenario) -> String {
    let f2 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(ms, |m| fault_of(m, 2).and_then(g));
    let f4 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(ms, |m| fault_of(m, 4).and_then(g));
    let nm = ok(none);
    fill(
        "limited.faults",
        &[
            ("usv2_peak", &pm(&f2(&|f| f.peak_error_m), 4)),
            ("usv2_recovery", &pm(&f2(&|f| f.recovery_s), 1)),
            ("usv2_recovered", &f2(&|f| f.recovery_s).len()),
            ("finished", &ms.len()),
            ("usv2_lambda", &pm(&f2(&|f| f.lambda_hat_after), 3)),
            ("auv4_peak", &pm(&f4(&|f| f.peak_error_m), 4)),
            ("auv4_recovery", &pm(&f4(&|f| f.recovery_s), 1)),
            ("auv4_recovered", &f4(&|f| f.recovery_s).len()),
            ("auv4_shift", &pm(&f4(&|f| f.bhat_shift), 3)),
            ("none_finished", &nm.len()),
            ("none_runs", &none.len()),
            ("none_diverged", &diverged(none)),
            ("none_worst", &pm(&col(&nm, worst_rmse), 4)),
            ("none_mean", &pm(&col(&nm, sweep::mean_rmse), 4)),
            ("none_reduction", &pm(&col(&nm, reduction_pct), 2)),
            (
                "none_bhat",
                &format!("{:.2}", max_of(&col(&nm, |m| bhat_ratio(m, sc)))),
            ),
        ],
    )
}

/// The goals of consensus mode: every run finishes and the mean follower RMSE stays at or below
/// `goal_m` with every hold.
const CONSENSUS_GOALS: [(&str, f64); 2] = [("paper", 0.5), ("swarm8-consensus-circle", 1.0)];

/// Consensus mode, delay-robust against reconstructed, every hold, both graphs.
fn consensus_section(r: &StudyResults) -> String {
    let graphs = [
        (CONSENSUS_GOALS[0], &r.consensus_paper),
        (CONSENSUS_GOALS[1], &r.consensus_sparse),
    ];
    let mut rows = Vec::new();
    for ((name, _), runs) in graphs {
        for setting in consensus_settings() {
            rows.push(consensus_row(name, runs, &setting));
        }
    }
    let mut goals = Vec::new();
    for ((name, goal), runs) in graphs {
        for setting in consensus_settings()
            .into_iter()
            .filter(|st| st.iter().any(|(_, v)| v == "delay_robust"))
        {
            goals.push(consensus_goal(name, goal, runs, &setting));
        }
    }
    fill(
        "consensus",
        &[
            ("sparse_scenario", &SPARSE_SCENARIO),
            ("rows", &rows.join("\n")),
            ("goals", &goals.join("\n")),
        ],
    )
}

fn consensus_row(name: &str, runs: &[SweepRun], setting: &Setting) -> String {
    let rs = of(runs, setting);
    let ms = ok(&rs);
    let label = setting
        .iter()
        .filter(|(k, _)| k != "control.reference")
        .map(|(_, v)| v.as_str())
        .collect::<Vec<_>>()
        .join(" / ");
    format!(
        "| {name} | {label} | {}/{}{} | {} | {} | {} | {} | {} |",
        ms.len(),
        rs.len(),
        diverged(&rs),
        pm(&col(&ms, sweep::mean_rmse), 4),
        pm(&col(&ms, mean_rmse_uncrashed), 4),
        pm(&col(&ms, worst_rmse), 4),
        pm(&col(&ms, per_follower), 1),
        pm(&col(&ms, reduction_pct), 2),
    )
}

/// One goal line of the delay-robust form: a graph and a hold.
fn consensus_goal(name: &str, goal: f64, runs: &[SweepRun], setting: &Setting) -> String {
    let rs = of(runs, setting);
    let ms = ok(&rs);
    let hold = setting
        .iter()
        .find(|(k, _)| k == "trigger.hold")
        .map_or("", |(_, v)| v.as_str());
    let all = max_of(&col(&ms, sweep::mean_rmse));
    let without = max_of(&col(&ms, mean_rmse_uncrashed));
    let finished = ms.len() == rs.len() && !rs.is_empty();
    let down: Vec<u32> = ms.first().map(|m| crashed(m)).unwrap_or_default();
    let crashed_part = if down.is_empty() {
        String::new()
    } else {
        let share = col(&ms, |m| {
            let n = m.followers.len() as f64;
            let crashed_sum: f64 = m
                .followers
                .iter()
                .filter(|f| down.contains(&f.id))
                .filter_map(|f| f.rmse_m)
                .sum();
            Some(crashed_sum / n)
        });
        phrase(
            "consensus.goal-crashed",
            &[
                ("share", &pm(&share, 3)),
                ("without", &format!("{without:.4}")),
                ("verdict", &verdict(finished && without <= goal)),
            ],
        )
    };
    phrase(
        "consensus.goal",
        &[
            ("scenario", &name),
            ("hold", &hold),
            ("finished", &ms.len()),
            ("runs", &rs.len()),
            ("finished_verdict", &verdict(finished)),
            ("worst_mean", &format!("{all:.4}")),
            ("goal", &goal),
            ("verdict", &verdict(finished && all <= goal)),
            ("crashed", &crashed_part),
        ],
    )
}

/// Every trigger and hold, the DETM parameters on both graphs, and what the numbers say.
fn sweeps_section(r: &StudyResults) -> String {
    let triggers: Vec<String> = trigger_settings()
        .iter()
        .map(|setting| trigger_row(r, setting))
        .collect();
    let mut rows = detm_rows(r);
    let (detm, best) = detm_table(&mut rows, true);
    let mut sparse_rows: Vec<(Setting, Vec<SweepRun>)> = sweep::settings(&sparse_axes())
        .into_iter()
        .map(|st| (st.clone(), of(&r.sparse, &st)))
        .collect();
    let (sparse, _) = detm_table(&mut sparse_rows, false);
    let best = best.and_then(|i| rows.get(i)).map(|(st, _)| st.clone());
    fill(
        "sweeps",
        &[
            ("triggers", &triggers.join("\n")),
            ("rmse_bound", &RMSE_BOUND_M),
            ("detm", &detm),
            ("sparse_scenario", &SPARSE_SCENARIO),
            ("sparse", &sparse),
            ("notes", &notes(r, best).join("\n")),
        ],
    )
}

fn trigger_row(r: &StudyResults, setting: &Setting) -> String {
    let runs = of(&r.triggers, setting);
    let ms = ok(&runs);
    format!(
        "| {} | {}/{}{} | {} | {} | {} | {} |",
        label(setting),
        ms.len(),
        runs.len(),
        diverged(&runs),
        pm(&col(&ms, sweep::mean_rmse), 4),
        pm(&col(&ms, worst_rmse), 4),
        pm(&col(&ms, per_follower), 1),
        pm(&col(&ms, reduction_pct), 2),
    )
}

/// A DETM table sorted by communication; with `mark_best`, the least communication at mean
/// worst-follower RMSE ≤ the bound is marked and its index returned.
fn detm_table(rows: &mut [(Setting, Vec<SweepRun>)], mark_best: bool) -> (String, Option<usize>) {
    let trig = |runs: &[SweepRun]| mean_of(&ok(runs), per_follower).unwrap_or(f64::INFINITY);
    rows.sort_by(|a, b| trig(&a.1).total_cmp(&trig(&b.1)));
    let meets = |runs: &[SweepRun]| {
        let ms = ok(runs);
        ms.len() == runs.len() && mean_of(&ms, worst_rmse).is_some_and(|w| w <= RMSE_BOUND_M)
    };
    let best = if mark_best {
        rows.iter().position(|(_, runs)| meets(runs))
    } else {
        None
    };
    let mut lines = vec![phrase("detm.head", &[])];
    for (i, (setting, runs)) in rows.iter().enumerate() {
        let v = |k: &str| {
            setting
                .iter()
                .find(|(kk, _)| kk == k)
                .map_or("–", |(_, v)| v.as_str())
                .to_string()
        };
        let ratio = v("trigger.gamma").parse::<f64>().unwrap_or(f64::NAN)
            / v("trigger.alpha").parse::<f64>().unwrap_or(f64::NAN);
        let ms = ok(runs);
        let mark = if Some(i) == best {
            phrase("detm.best", &[("rmse_bound", &RMSE_BOUND_M)])
        } else {
            String::new()
        };
        lines.push(format!(
            "| {} | {} | {} | {ratio} | {}/{}{} | {} | {} | {} | {} | {mark} |",
            v("trigger.alpha"),
            v("trigger.gamma"),
            v("trigger.sigma_min"),
            ms.len(),
            runs.len(),
            diverged(runs),
            pm(&col(&ms, sweep::mean_rmse), 4),
            pm(&col(&ms, worst_rmse), 4),
            pm(&col(&ms, per_follower), 1),
            pm(&col(&ms, reduction_pct), 2),
        ));
    }
    (lines.join("\n"), best)
}

/// The followers whose agent a scenario crashes (an `agent_crash` fault names them).
fn crashed(m: &Metrics) -> Vec<u32> {
    m.faults
        .iter()
        .filter(|f| f.kind == "agent_crash")
        .filter_map(|f| f.target)
        .collect()
}

/// The mean follower RMSE over the followers whose agent never crashed.
fn mean_rmse_uncrashed(m: &Metrics) -> Option<f64> {
    let down = crashed(m);
    let v: Vec<f64> = m
        .followers
        .iter()
        .filter(|f| !down.contains(&f.id))
        .filter_map(|f| f.rmse_m)
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The largest value (NaN when there is none).
fn max_of(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::max)
}

/// "met" or "missed", the word a goal line prints.
fn verdict(met: bool) -> &'static str {
    if met { "met" } else { "**missed**" }
}

/// Every DETM setting with its runs, in the order of `detm_axes`.
fn detm_rows(r: &StudyResults) -> Vec<(Setting, Vec<SweepRun>)> {
    sweep::settings(&detm_axes())
        .into_iter()
        .map(|st| (st.clone(), of(&r.detm, &st)))
        .collect()
}

/// A comparison word computed from two numbers: how many times `a` is below or above `b`.
fn times(a: f64, b: f64) -> String {
    if !(a.is_finite() && b.is_finite()) || a <= 0.0 || b <= 0.0 {
        return "–".into();
    }
    let (ratio, word) = if a <= b {
        (b / a, "below")
    } else {
        (a / b, "above")
    };
    match ratio {
        r if r < 1.05 => "within 5 % of".into(),
        r if r < 10.0 => format!("{r:.1}× {word}"),
        r => format!("{r:.0}× {word}"),
    }
}

/// The run length of the first finished run, s.
fn first_duration(ms: &[&Metrics]) -> f64 {
    ms.first().map_or(f64::NAN, |m| m.duration_s)
}

/// The runs of one reference mode and hold with the dynamic trigger.
fn trigger_runs(r: &StudyResults, reference: &str, hold: &str) -> Vec<SweepRun> {
    let st = set(&[
        ("control.reference", reference),
        ("trigger.kind", "dynamic"),
        ("trigger.hold", hold),
    ]);
    of(&r.triggers, &st)
}

/// A DETM setting as `alpha = 0.25, gamma = 10.0, …`.
fn detm_label(st: &Setting) -> String {
    st.iter()
        .filter(|(k, _)| k != "control.reference")
        .map(|(k, v)| format!("{} = {v}", k.trim_start_matches("trigger.")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What the tables say, in words, one line each. Every number and every comparison in a
/// sentence is computed from this study's runs (or from the scenario and the paper's published
/// values); a claim the numbers do not support is printed the other way round, not left
/// standing.
fn notes(r: &StudyResults, best: Option<Setting>) -> Vec<String> {
    let paper = ok(&r.paper);
    let paper_sc = Scenario::paper().ok();
    vec![
        note_tracking(&paper),
        note_network(r, &paper),
        note_triggers(r, &paper, paper_sc.as_ref()),
        note_lambda(r, &paper),
        note_yaw_bias(&paper),
        note_consensus(r, &paper, paper_sc.as_ref()),
        note_detm(r, best),
        note_sparse(r),
        phrase("notes.initial", &[]),
    ]
}

/// The paper scenario's follower RMSEs against the paper's bound and its Table 2.
fn note_tracking(paper: &[&Metrics]) -> String {
    let per_follower_rmse: Vec<f64> = paper
        .iter()
        .flat_map(|m| m.followers.iter().filter_map(|f| f.rmse_m))
        .collect();
    let worst_any = max_of(&per_follower_rmse);
    let above = per_follower_rmse
        .iter()
        .filter(|&&x| x > RMSE_BOUND_M)
        .count();
    let paper_min = PAPER_TABLE2
        .iter()
        .map(|p| p.rmse_m)
        .fold(f64::INFINITY, f64::min);
    let paper_max = PAPER_TABLE2.iter().map(|p| p.rmse_m).fold(0.0, f64::max);
    let tau_peak = paper
        .iter()
        .flat_map(|m| m.followers.iter().flat_map(|f| f.tau_peak.iter().copied()))
        .fold(0.0, f64::max);
    let otter_surge = limited_scenario().ok().and_then(|sc| {
        sc.vehicles
            .iter()
            .find(|v| v.kind == shoal_protocol::VehicleKind::Usv)
            .and_then(|v| v.tau_max.as_ref())
            .and_then(|t| t.first().copied())
    });
    let worst = format!("{worst_any:.4}");
    let bound_claim = if above == 0 {
        phrase(
            "notes.within-bound",
            &[
                ("rmse_bound", &RMSE_BOUND_M),
                ("runs", &paper.len()),
                ("worst", &worst),
                ("compared", &times(worst_any, RMSE_BOUND_M)),
            ],
        )
    } else {
        phrase(
            "notes.above-bound",
            &[
                ("above", &above),
                ("rmses", &per_follower_rmse.len()),
                ("rmse_bound", &RMSE_BOUND_M),
                ("worst", &worst),
            ],
        )
    };
    let (lo, hi) = (format!("{paper_min:.2}"), format!("{paper_max:.2}"));
    let range: [(&str, &dyn std::fmt::Display); 2] = [("paper_min", &lo), ("paper_max", &hi)];
    let reproduced = if worst_any < paper_min {
        phrase("notes.beaten", &range)
    } else {
        phrase("notes.not-beaten", &range)
    };
    phrase(
        "notes.tracking",
        &[
            ("bound_claim", &bound_claim),
            ("reproduced", &reproduced),
            ("tau_peak", &format!("{tau_peak:.0}")),
            (
                "compared",
                &otter_surge.map_or("–".into(), |o| times(tau_peak, o)),
            ),
            (
                "otter_surge",
                &otter_surge.map_or("–".into(), |o| format!("{o}")),
            ),
        ],
    )
}

/// The probe without the nominal feed-forward.
fn note_network(r: &StudyResults, paper: &[&Metrics]) -> String {
    let ff_runs = of(&r.probes, &probe_settings()[0]);
    let ff = ok(&ff_runs);
    let worst_mean = mean_of(paper, worst_rmse).unwrap_or(f64::NAN);
    let ff_worst = mean_of(&ff, worst_rmse).unwrap_or(f64::NAN);
    phrase(
        "notes.network",
        &[
            ("finished", &ff.len()),
            ("runs", &ff_runs.len()),
            ("diverged", &diverged(&ff_runs)),
            ("worst", &pm(&col(&ff, worst_rmse), 4)),
            ("compared", &times(ff_worst, worst_mean)),
            ("worst_with", &format!("{worst_mean:.4}")),
            ("reduction", &pm(&col(&ff, reduction_pct), 2)),
        ],
    )
}

/// The paper scenario's triggers against the paper's, and what the other holds send.
fn note_triggers(r: &StudyResults, paper: &[&Metrics], paper_sc: Option<&Scenario>) -> String {
    let trig = mean_of(paper, per_follower).unwrap_or(f64::NAN);
    let paper_trig: Vec<f64> = PAPER_TABLE2.iter().map(|p| p.triggers as f64).collect();
    let (pt_lo, pt_hi) = (
        paper_trig.iter().copied().fold(f64::INFINITY, f64::min),
        max_of(&paper_trig),
    );
    let leader_trig = |hold: &str| {
        let ms = trigger_runs(r, "leader", hold);
        format!("{:.1}", mean_of(&ok(&ms), per_follower).unwrap_or(f64::NAN))
    };
    let sigma_ss = paper_sc.map(|sc| sc.trigger.gamma / sc.trigger.alpha);
    let compared = if trig > pt_hi {
        format!("{:.1}× more than", trig / pt_hi)
    } else if trig < pt_lo {
        "fewer than".to_string()
    } else {
        "within".to_string()
    };
    phrase(
        "notes.triggers",
        &[
            ("triggers", &pm(&col(paper, per_follower), 1)),
            ("compared", &compared),
            ("paper_lo", &format!("{pt_lo:.0}")),
            ("paper_hi", &format!("{pt_hi:.0}")),
            ("reduction", &pm(&col(paper, reduction_pct), 2)),
            (
                "paper_reduction",
                &format!("{:.1}", 100.0 * PAPER_REDUCTION),
            ),
            ("sigma", &sigma_ss.map_or("–".into(), |x| format!("{x}"))),
            ("zoh", &leader_trig("zoh")),
            ("predictive", &leader_trig("predictive")),
        ],
    )
}

/// Per run, the lowest final λ̂ of a channel no fault touches.
fn healthy_lambda_min(ms: &[&Metrics]) -> Vec<f64> {
    ms.iter()
        .filter_map(|m| {
            m.followers
                .iter()
                .flat_map(|f| {
                    let names = shoal_protocol::VehicleKind::from_dof(f.lambda_hat_final.len())
                        .map_or(&[][..], |k| k.actuator_names());
                    f.lambda_hat_final
                        .iter()
                        .enumerate()
                        .filter_map(move |(i, l)| {
                            let faulted = m.faults.iter().any(|x| {
                                x.target == Some(f.id)
                                    && x.channel.as_deref() == names.get(i).copied()
                            });
                            (!faulted).then_some(*l)
                        })
                })
                .reduce(f64::min)
        })
        .collect()
}

/// λ̂ after the USV 2 fault, with and without the current.
fn note_lambda(r: &StudyResults, paper: &[&Metrics]) -> String {
    let nocur_runs = of(&r.probes, &probe_settings()[1]);
    let nocur = ok(&nocur_runs);
    let lambda = |ms: &[&Metrics]| {
        pm(
            &col(ms, |m| fault_of(m, 2).and_then(|f| f.lambda_hat_after)),
            3,
        )
    };
    phrase(
        "notes.lambda",
        &[
            ("lambda", &lambda(paper)),
            ("lambda_no_current", &lambda(&nocur)),
            ("healthy", &pm(&healthy_lambda_min(paper), 3)),
            ("healthy_no_current", &pm(&healthy_lambda_min(&nocur), 3)),
        ],
    )
}

/// The AUV 4 bias and both fault peaks against the paper's.
fn note_yaw_bias(paper: &[&Metrics]) -> String {
    let peak2 = col(paper, |m| fault_of(m, 2).and_then(|f| f.peak_error_m));
    let peak4 = col(paper, |m| fault_of(m, 4).and_then(|f| f.peak_error_m));
    phrase(
        "notes.yaw-bias",
        &[
            (
                "shift",
                &pm(
                    &col(paper, |m| fault_of(m, 4).and_then(|f| f.bhat_shift)),
                    2,
                ),
            ),
            ("usv2_peak", &pm(&peak2, 4)),
            ("auv4_peak", &pm(&peak4, 4)),
            ("usv2_compared", &times(max_of(&peak2), 0.19)),
            ("auv4_compared", &times(max_of(&peak4), 0.18)),
        ],
    )
}

/// Consensus against leader mode with each hold, and the heartbeat's floor.
fn note_consensus(r: &StudyResults, paper: &[&Metrics], paper_sc: Option<&Scenario>) -> String {
    let holds: String = ["formation", "predictive", "zoh"]
        .iter()
        .map(|hold| {
            let (c_runs, l_runs) = (
                trigger_runs(r, "consensus", hold),
                trigger_runs(r, "leader", hold),
            );
            let (c, l) = (ok(&c_runs), ok(&l_runs));
            phrase(
                "notes.consensus-hold",
                &[
                    ("hold", hold),
                    ("consensus", &pm(&col(&c, worst_rmse), 4)),
                    ("leader", &pm(&col(&l, worst_rmse), 4)),
                    ("consensus_triggers", &pm(&col(&c, per_follower), 1)),
                    ("leader_triggers", &pm(&col(&l, per_follower), 1)),
                ],
            )
        })
        .collect();
    let duration = first_duration(paper);
    let heartbeat = match paper_sc.map(|sc| sc.control.heartbeat_s) {
        Some(h) => phrase(
            "notes.heartbeat",
            &[
                ("heartbeat", &h),
                ("samples", &format!("{:.0}", (duration / h).floor() + 1.0)),
                ("duration", &duration),
            ],
        ),
        None => String::new(),
    };
    phrase(
        "notes.consensus",
        &[("holds", &holds), ("heartbeat", &heartbeat)],
    )
}

/// The DETM setting the sweep marked, or the closest to the bound when none meets it.
fn note_detm(r: &StudyResults, best: Option<Setting>) -> String {
    if let Some(st) = best {
        let runs = of(&r.detm, &st);
        let ms = ok(&runs);
        let cf = trigger_runs(r, "consensus", "formation");
        return phrase(
            "notes.detm-best",
            &[
                ("rmse_bound", &RMSE_BOUND_M),
                ("setting", &detm_label(&st)),
                ("worst", &pm(&col(&ms, worst_rmse), 4)),
                ("triggers", &pm(&col(&ms, per_follower), 1)),
                ("reduction", &pm(&col(&ms, reduction_pct), 2)),
                ("paper_parameters", &pm(&col(&ok(&cf), worst_rmse), 4)),
            ],
        );
    }
    let closest = detm_rows(r)
        .into_iter()
        .filter_map(|(st, runs)| {
            let ms = ok(&runs);
            (ms.len() == runs.len())
                .then(|| mean_of(&ms, worst_rmse))
                .flatten()
                .map(|w| (st, w))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let closest = closest.map_or(String::new(), |(st, w)| {
        phrase(
            "notes.detm-closest",
            &[("setting", &detm_label(&st)), ("worst", &format!("{w:.4}"))],
        )
    });
    phrase(
        "notes.detm-none",
        &[("rmse_bound", &RMSE_BOUND_M), ("closest", &closest)],
    )
}

/// How often the sparse graph's runs finished, by the steady threshold σ ≈ γ/α.
fn note_sparse(r: &StudyResults) -> String {
    let mut by_sigma: Vec<(f64, usize, usize)> = sweep::settings(&sparse_axes())
        .into_iter()
        .map(|st| {
            let runs = of(&r.sparse, &st);
            let num = |k: &str| {
                st.iter()
                    .find(|(kk, _)| kk == k)
                    .and_then(|(_, v)| v.parse::<f64>().ok())
                    .unwrap_or(f64::NAN)
            };
            (
                num("trigger.gamma") / num("trigger.alpha"),
                ok(&runs).len(),
                runs.len(),
            )
        })
        .collect();
    by_sigma.sort_by(|a, b| a.0.total_cmp(&b.0));
    let all_done = by_sigma.iter().all(|(_, d, a)| d == a);
    let finished = phrase(
        if all_done {
            "notes.sparse-all"
        } else {
            "notes.sparse-some"
        },
        &[],
    );
    let by_sigma = by_sigma
        .iter()
        .map(|(sigma, done, all)| format!("{sigma} → {done}/{all}"))
        .collect::<Vec<_>>()
        .join(", ");
    phrase(
        "notes.sparse",
        &[("finished", &finished), ("by_sigma", &by_sigma)],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparisons_are_worded_from_the_numbers() {
        assert_eq!(times(0.0087, 0.15), "17× below");
        assert_eq!(times(0.3, 0.15), "2.0× above");
        assert_eq!(times(0.0084, 0.0087), "within 5 % of");
        assert_eq!(times(f64::NAN, 0.15), "–");
        assert_eq!(verdict(true), "met");
        assert_eq!(verdict(false), "**missed**");
    }

    #[test]
    fn the_study_renders_every_section_from_a_tiny_run() {
        // One seed, 20 s: the point is the document's shape, not its numbers.
        let mut base = Scenario::paper().expect("paper");
        base.clip_duration(20.0).expect("clip");
        let stop = Stop::new();
        let section = |settings: &[Setting]| {
            sweep::run(
                sweep::plan(&base, &[1], settings).expect("plan"),
                &stop,
                &|_, _| {},
            )
        };
        let r = StudyResults {
            seeds: vec![1],
            paper: section(&[Vec::new()]),
            triggers: section(&trigger_settings()),
            detm: section(&sweep::settings(&detm_axes())),
            sparse: {
                let mut sparse = sparse_scenario().expect("swarm8");
                sparse.clip_duration(5.0).expect("clip");
                sweep::run(
                    sweep::plan(&sparse, &[1], &sweep::settings(&sparse_axes())).expect("plan"),
                    &stop,
                    &|_, _| {},
                )
            },
            probes: section(&probe_settings()),
            limited: {
                let mut limited = limited_scenario().expect("limited");
                limited.clip_duration(5.0).expect("clip");
                sweep::run(
                    sweep::plan(&limited, &[1], &limited_settings()).expect("plan"),
                    &stop,
                    &|_, _| {},
                )
            },
            consensus_paper: section(&consensus_settings()),
            consensus_sparse: {
                let mut sparse = sparse_scenario().expect("swarm8");
                sparse.clip_duration(5.0).expect("clip");
                sweep::run(
                    sweep::plan(&sparse, &[1], &consensus_settings()).expect("plan"),
                    &stop,
                    &|_, _| {},
                )
            },
            elapsed_s: 1.0,
        };
        let doc = render(&r, "test");
        for heading in [
            "## The paper scenario",
            "## The paper scenario with the real actuator limits",
            "## Consensus mode under delay",
            "## Communication against error",
            "## The DETM parameters in consensus mode",
            "## The DETM parameters on a sparse graph",
            "## What the numbers say",
        ] {
            assert!(doc.contains(heading), "{heading} missing");
        }
        assert_eq!(doc.matches("| consensus / ").count(), 7);
        let detm_rows = doc
            .lines()
            .filter(|l| ["| 0.", "| 1.", "| 2."].iter().any(|p| l.starts_with(p)))
            .count();
        assert_eq!(
            detm_rows,
            50 + 9,
            "5 α × 5 γ × 2 σ_min DETM rows, 3 α × 3 γ on the sparse graph"
        );
    }
}

/// The document rendered from fixed, hand-shaped results, byte for byte against the fixtures in
/// `lab/tests/fixtures/` (captured from the render before its prose moved to the template).
/// `SHOAL_BLESS=1 cargo test -p shoal-lab reproduce` rewrites them after a deliberate change.
#[cfg(test)]
mod fixed {
    use super::*;

    /// One real run each of the paper, thrust-limited and sparse scenarios (seed 1): the shape
    /// of the metrics (followers, faults, feasibility verdict), whose figures are then set here.
    const BASES: &str = include_str!("../tests/fixtures/reproduce-bases.json");

    struct Bases {
        paper: Metrics,
        limited: Metrics,
        sparse: Metrics,
    }

    fn bases() -> Bases {
        let v: Vec<Metrics> = serde_json::from_str(BASES).expect("fixture");
        let [paper, limited, sparse] = <[Metrics; 3]>::try_from(v).expect("three runs");
        Bases {
            paper,
            limited,
            sparse,
        }
    }

    /// The base run with its figures set from a level `x` in [0, 1) and an RMSE scale.
    fn shaped(base: &Metrics, x: f64, scale: f64) -> Metrics {
        let mut m = base.clone();
        let duration = m.duration_s;
        let mut total = 0;
        for (i, f) in m.followers.iter_mut().enumerate() {
            let r = scale * (0.5 + x) * (1.0 + 0.1 * i as f64);
            f.rmse_m = Some(r);
            f.mae_m = Some(0.8 * r);
            f.max_error_m = Some(3.0 * r);
            f.triggers = 40 + (x * 300.0) as u64 + 7 * i as u64;
            f.mean_trigger_interval_s = Some(duration / f.triggers as f64);
            total += f.triggers;
            for b in f.bhat_peak.iter_mut() {
                *b *= 0.5 + x;
            }
            if let Some(sat) = f.saturated_s.as_mut() {
                for v in sat.iter_mut() {
                    *v = *v * (0.5 + x) + x;
                }
            }
            for l in f.lambda_hat_final.iter_mut() {
                *l = (*l - 0.05 * x).min(1.0);
            }
            for t in f.tau_peak.iter_mut() {
                *t *= 1.0 + x;
            }
        }
        m.communication.follower_triggers = total;
        m.communication.reduction =
            Some(1.0 - total as f64 / m.communication.periodic_baseline.max(1) as f64);
        for f in m.faults.iter_mut() {
            f.peak_error_m = Some(0.1 + 0.2 * x);
            f.noise_m = Some(0.05 + 0.1 * x);
            f.response = Some(x > 0.2);
            f.recovery_s = (x > 0.2).then_some(5.0 + 20.0 * x);
            f.bhat_shift = Some(4.0 + x);
            f.lambda_hat_after = Some(0.7 + 0.1 * x);
        }
        m
    }

    /// Every setting × seed as `sweep::plan` orders them; `scale` per setting, `fails` picks the
    /// runs that diverge.
    fn runs(
        base: &Metrics,
        settings: &[Setting],
        seeds: &[u64],
        salt: u64,
        scale: &dyn Fn(&Setting) -> f64,
        fails: &dyn Fn(usize, u64) -> bool,
    ) -> Vec<SweepRun> {
        let mut out = Vec::new();
        for (si, setting) in settings.iter().enumerate() {
            for &seed in seeds {
                let index = out.len();
                let x = ((salt * 31 + si as u64 * 17 + seed * 7) % 23) as f64 / 23.0;
                let outcome = if fails(si, seed) {
                    Err(format!("diverged at t = {} s", 10 + si))
                } else {
                    let mut m = shaped(base, x, scale(setting));
                    m.seed = seed;
                    Ok(m)
                };
                out.push(SweepRun {
                    index,
                    setting: setting.clone(),
                    seed,
                    outcome,
                });
            }
        }
        out
    }

    fn value<'a>(st: &'a Setting, key: &str) -> &'a str {
        st.iter().find(|(k, _)| k == key).map_or("", |(_, v)| v)
    }

    /// Every goal met, a DETM setting under the bound, a few diverged runs.
    fn met() -> StudyResults {
        let b = bases();
        let seeds = vec![1, 2, 3];
        let never = |_: usize, _: u64| false;
        let flat = |s: f64| move |_: &Setting| s;
        StudyResults {
            paper: runs(&b.paper, &[Vec::new()], &seeds, 1, &flat(0.05), &never),
            limited: runs(
                &b.limited,
                &limited_settings(),
                &seeds,
                2,
                &flat(0.08),
                &never,
            ),
            consensus_paper: runs(
                &b.paper,
                &consensus_settings(),
                &seeds,
                3,
                &flat(0.2),
                &never,
            ),
            consensus_sparse: runs(
                &b.sparse,
                &consensus_settings(),
                &seeds,
                4,
                &flat(0.6),
                &never,
            ),
            triggers: runs(
                &b.paper,
                &trigger_settings(),
                &seeds,
                5,
                &flat(0.1),
                &|i, s| i == 5 && s == 2,
            ),
            detm: runs(
                &b.paper,
                &sweep::settings(&detm_axes()),
                &seeds,
                6,
                &|st| {
                    if value(st, "trigger.alpha") == "0.25" {
                        0.05
                    } else {
                        0.3
                    }
                },
                &|i, s| i == 3 && s == 3,
            ),
            sparse: runs(
                &b.sparse,
                &sweep::settings(&sparse_axes()),
                &seeds,
                7,
                &flat(0.3),
                &|i, s| i == 2 && s == 1,
            ),
            probes: runs(&b.paper, &probe_settings(), &seeds, 8, &flat(0.1), &never),
            seeds,
            elapsed_s: 1234.5,
        }
    }

    /// Goals missed: follower RMSEs above the bound, no DETM setting under it, a diverged
    /// thrust-limited run, no feasibility shortfall, every sparse run finished.
    fn missed() -> StudyResults {
        let b = bases();
        let seeds = vec![4, 5];
        let never = |_: usize, _: u64| false;
        let flat = |s: f64| move |_: &Setting| s;
        let mut limited = b.limited.clone();
        limited.feasibility.clear();
        StudyResults {
            paper: runs(&b.paper, &[Vec::new()], &seeds, 11, &flat(0.2), &never),
            limited: runs(
                &limited,
                &limited_settings(),
                &seeds,
                12,
                &flat(0.3),
                &|i, s| i == 0 && s == 5,
            ),
            consensus_paper: runs(
                &b.paper,
                &consensus_settings(),
                &seeds,
                13,
                &flat(0.6),
                &never,
            ),
            consensus_sparse: runs(
                &b.sparse,
                &consensus_settings(),
                &seeds,
                14,
                &flat(1.5),
                &|i, s| i == 1 && s == 4,
            ),
            triggers: runs(
                &b.paper,
                &trigger_settings(),
                &seeds,
                15,
                &flat(0.4),
                &never,
            ),
            detm: runs(
                &b.paper,
                &sweep::settings(&detm_axes()),
                &seeds,
                16,
                &flat(0.3),
                &|i, _| i == 0,
            ),
            sparse: runs(
                &b.sparse,
                &sweep::settings(&sparse_axes()),
                &seeds,
                17,
                &flat(0.3),
                &never,
            ),
            probes: runs(&b.paper, &probe_settings(), &seeds, 18, &flat(0.5), &never),
            seeds,
            elapsed_s: 60.0,
        }
    }

    /// No run of the paper scenario finished.
    fn none_finished() -> StudyResults {
        let b = bases();
        let seeds = vec![7, 8];
        StudyResults {
            paper: runs(&b.paper, &[Vec::new()], &seeds, 21, &|_| 0.1, &|_, _| true),
            limited: Vec::new(),
            consensus_paper: Vec::new(),
            consensus_sparse: Vec::new(),
            triggers: Vec::new(),
            detm: Vec::new(),
            sparse: Vec::new(),
            probes: Vec::new(),
            seeds,
            elapsed_s: 1.0,
        }
    }

    fn check(name: &str, r: &StudyResults, expected: &str) {
        let doc = render(r, "shoal reproduce --seeds 1..3");
        if std::env::var_os("SHOAL_BLESS").is_some() {
            let path = format!(
                "{}/tests/fixtures/reproduction-{name}.md",
                env!("CARGO_MANIFEST_DIR")
            );
            std::fs::write(&path, &doc).expect("bless");
            return;
        }
        assert!(
            doc == expected,
            "reproduction-{name}.md differs; first differing line: {:?}",
            doc.lines().zip(expected.lines()).find(|(a, b)| a != b)
        );
    }

    #[test]
    fn goals_met_render_as_before() {
        check(
            "met",
            &met(),
            include_str!("../tests/fixtures/reproduction-met.md"),
        );
    }

    #[test]
    fn goals_missed_render_as_before() {
        check(
            "missed",
            &missed(),
            include_str!("../tests/fixtures/reproduction-missed.md"),
        );
    }

    #[test]
    fn no_finished_run_renders_as_before() {
        check(
            "none",
            &none_finished(),
            include_str!("../tests/fixtures/reproduction-none.md"),
        );
    }
}
