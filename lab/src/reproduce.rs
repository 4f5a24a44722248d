//! `shoal reproduce --seeds 1..20`: the documented study behind `docs/reproduction.md`, written by
//! this command, never by hand. Sweeps on the inline engine (all cores, metrics only): the paper
//! scenario over every seed (Table 2 as mean ± sd); the paper scenario with the real actuator
//! limits (`scenarios/paper-thrust-limited.toml`, with and without crab guidance); consensus
//! mode in its delay-robust and its reconstructed form with every hold, on the paper scenario
//! and on the sparse swarm8 scenario; every trigger and hold in both reference modes; a sweep of
//! the DETM parameters (α, γ, σ_min) in consensus mode, where the samples enter the control law;
//! and two probes of the paper scenario (no nominal feed-forward; no current).

use std::fmt::Write as _;

use crate::sweep::{self, Axis, Setting, SweepRun, mean_sd, pm, worst_rmse};
use shoal_orchestrator::metrics::{FaultMetrics, Metrics};
use shoal_orchestrator::scenario::Scenario;
use shoal_orchestrator::summary::{PAPER_FAULT_PEAK_M, PAPER_REDUCTION, PAPER_TABLE2};
use shoal_engine::Stop;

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
        format!(" (diverged: seed {})", bad.join(", "))
    }
}

fn label(s: &Setting) -> String {
    s.iter()
        .map(|(_, v)| v.as_str())
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The markdown document.
pub(crate) fn render(r: &StudyResults, command: &str) -> String {
    let mut s = String::new();
    let paper = ok(&r.paper);
    let Some(first) = paper.first() else {
        let _ = writeln!(
            s,
            "# Reproducing the paper's Table 2\n\nNo run of the paper scenario finished{}.",
            diverged(&r.paper)
        );
        return s;
    };
    let seeds = match (r.seeds.first(), r.seeds.last()) {
        (Some(a), Some(b)) => format!("{a}..{b}"),
        _ => String::new(),
    };
    let _ = writeln!(s, "# Reproducing the paper's Table 2\n");
    let _ = writeln!(
        s,
        "Generated by `{command}` with shoal {} (git {}): {} seeds ({seeds}), inline engine, {} s at dt = {} s each, on {} \
         ({} cores). Every figure is mean ± sd over the seeds (sample sd); a run that diverged is counted apart, never \
         averaged in. Do not edit by hand: rerun the command ({} runs; this study took {:.0} min here).\n",
        first.shoal_version,
        first.git,
        r.seeds.len(),
        first.duration_s,
        first.dt_s,
        first.hardware.cpu,
        first.hardware.cores,
        r.paper.len()
            + r.limited.len()
            + r.consensus_paper.len()
            + r.consensus_sparse.len()
            + r.triggers.len()
            + r.detm.len()
            + r.sparse.len()
            + r.probes.len(),
        r.elapsed_s / 60.0
    );

    // 1. Table 2.
    let _ = writeln!(
        s,
        "## The paper scenario (docs/design.md §4.11): leader reference, dynamic trigger, formation hold\n\n{} of {} runs finished{}.\n",
        paper.len(),
        r.paper.len(),
        diverged(&r.paper)
    );
    let _ = write!(s, "| | |");
    for p in PAPER_TABLE2 {
        let _ = write!(s, " {} |", p.name);
    }
    let _ = writeln!(s, "\n|---|---|---|---|---|---|---|");
    let by_follower =
        |i: usize, f: &dyn Fn(&shoal_orchestrator::metrics::FollowerMetrics) -> Option<f64>| -> Vec<f64> {
            paper
                .iter()
                .filter_map(|m| m.followers.get(i).and_then(f))
                .collect()
        };
    type Row<'a> = (
        &'a str,
        &'a dyn Fn(usize) -> String,
        &'a dyn Fn(usize) -> String,
    );
    let rows: [Row; 4] = [
        (
            "RMSE (m)",
            &|i| format!("{:.2}", PAPER_TABLE2[i].rmse_m),
            &|i| pm(&by_follower(i, &|f| f.rmse_m), 4),
        ),
        (
            "MAE (m)",
            &|i| format!("{:.2}", PAPER_TABLE2[i].mae_m),
            &|i| pm(&by_follower(i, &|f| f.mae_m), 4),
        ),
        (
            "triggers in 800 s",
            &|i| PAPER_TABLE2[i].triggers.to_string(),
            &|i| pm(&by_follower(i, &|f| Some(f.triggers as f64)), 1),
        ),
        (
            "mean trigger interval (s)",
            &|i| format!("{:.1}", PAPER_TABLE2[i].mean_interval_s),
            &|i| pm(&by_follower(i, &|f| f.mean_trigger_interval_s), 1),
        ),
    ];
    for (name, p, o) in rows {
        let _ = write!(s, "| {name} | paper |");
        for i in 0..5 {
            let _ = write!(s, " {} |", p(i));
        }
        let _ = write!(s, "\n| | **shoal** |");
        for i in 0..5 {
            let _ = write!(s, " **{}** |", o(i));
        }
        s.push('\n');
    }
    let reduction = col(&paper, |m| m.communication.reduction.map(|x| 100.0 * x));
    let _ = writeln!(
        s,
        "\nCommunication: {} follower samples per run against {} for 10 Hz periodic broadcasting, a reduction of \
         **{} %** (paper ≈ {:.1} %). The leader's own 10 Hz broadcast is counted apart, as in the paper.\n",
        pm(
            &col(&paper, |m| Some(m.communication.follower_triggers as f64)),
            1
        ),
        first.communication.periodic_baseline,
        pm(&reduction, 2),
        100.0 * PAPER_REDUCTION
    );
    let _ = writeln!(s, "| fault | paper | shoal |\n|---|---|---|");
    let f2 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(&paper, |m| fault_of(m, 2).and_then(g));
    let f4 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(&paper, |m| fault_of(m, 4).and_then(g));
    let _ = writeln!(
        s,
        "| USV 2 surge effectiveness 0.75 at 300 s: peak error in [300, 350] s | 0.19 m (≤ {PAPER_FAULT_PEAK_M}) | {} m |",
        pm(&f2(&|f| f.peak_error_m), 4)
    );
    let _ = writeln!(
        s,
        "| USV 2 surge λ̂ after the fault | → 0.75 (Fig. 9) | {} |",
        pm(&f2(&|f| f.lambda_hat_after), 3)
    );
    let _ = writeln!(
        s,
        "| AUV 4 yaw bias +5 N·m at 500 s: peak error in [500, 550] s | 0.18 m | {} m |",
        pm(&f4(&|f| f.peak_error_m), 4)
    );
    let _ = writeln!(
        s,
        "| AUV 4 yaw `bhat_shift` (b̂ over [540, 550) s minus over [490, 500) s) | learns the bias (Fig. 9) | {} N·m |",
        pm(&f4(&|f| f.bhat_shift), 3)
    );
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
    let _ = writeln!(
        s,
        "| peak over the noise (the larger of the target's own peak in the 50 s before and its unfaulted same-kind peers' peak after; a response above 1.5×) | – | USV 2 {}× ({} runs), AUV 4 {}× ({} runs) |",
        pm(&f2(&ratio), 1),
        responded(2),
        pm(&f4(&ratio), 1),
        responded(4)
    );
    let _ = writeln!(
        s,
        "| recovery (from the peak, back inside the noise for 10 s; runs with a response) | \"quickly suppressed\" | USV 2 {} s, AUV 4 {} s |\n",
        pm(&f2(&|f| f.recovery_s), 1),
        pm(&f4(&|f| f.recovery_s), 1)
    );

    limited_section(&mut s, r);
    consensus_section(&mut s, r);

    // 2. Triggers and holds.
    let _ = writeln!(
        s,
        "## Communication against error: every trigger and hold, both reference modes\n"
    );
    let _ = writeln!(
        s,
        "Same scenario and faults; only `control.reference`, `trigger.kind` and `trigger.hold` change (static threshold \
         1.0, periodic 0.1 s). In `consensus` mode (the delay-robust form, with its heartbeat) the neighbours' samples \
         enter the control law, so the trigger and the hold shape the error; in `leader` mode they only decide how much is sent (the errors are \
         millimetres whatever the trigger). RMSE over [100, 800] s, triggers per follower over the whole run.\n"
    );
    let _ = writeln!(
        s,
        "| reference / trigger / hold | runs ok | mean RMSE (m) | worst follower RMSE (m) | triggers per follower | reduction (%) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for setting in trigger_settings() {
        let runs = of(&r.triggers, &setting);
        let ms = ok(&runs);
        let _ = writeln!(
            s,
            "| {} | {}/{}{} | {} | {} | {} | {} |",
            label(&setting),
            ms.len(),
            runs.len(),
            diverged(&runs),
            pm(&col(&ms, sweep::mean_rmse), 4),
            pm(&col(&ms, worst_rmse), 4),
            pm(&col(&ms, |m| Some(sweep::triggers_per_follower(m))), 1),
            pm(
                &col(&ms, |m| m.communication.reduction.map(|x| 100.0 * x)),
                2
            ),
        );
    }

    // 3. DETM parameters.
    let _ = writeln!(s, "\n## The DETM parameters in consensus mode\n");
    let _ = writeln!(
        s,
        "α, γ and σ_min of eq. 17 (the paper's: α = 0.5, γ = 5, σ_min = 0.001; β = 1, σ(0) = 10 unchanged), consensus \
         mode, formation hold. Sorted by communication; the setting with the least communication whose mean worst-follower \
         RMSE stays at or below {RMSE_BOUND_M} m is marked.\n"
    );
    let mut rows = detm_rows(r);
    let best = detm_table(&mut s, &mut rows, true);

    // 4. The same question on a sparse graph.
    let _ = writeln!(s, "\n## The DETM parameters on a sparse graph\n");
    let _ = writeln!(
        s,
        "`{SPARSE_SCENARIO}` as written (consensus mode, formation hold, 8 followers of which only USV 1 and USV 2 \
         hear the leader, a link outage, a thrust loss, an agent crash with restart, acoustic loss), 600 s, over the \
         same seeds. Here the neighbours' samples are how leader information reaches six of the eight followers. The \
         worst follower is the crashed AUV 7 (it drifts while its agent is down), so the mean over followers is the \
         column to compare.\n"
    );
    let mut sparse_rows: Vec<(Setting, Vec<SweepRun>)> = sweep::settings(&sparse_axes())
        .into_iter()
        .map(|st| (st.clone(), of(&r.sparse, &st)))
        .collect();
    detm_table(&mut s, &mut sparse_rows, false);

    notes(&mut s, r, best.map(|i| rows[i].0.clone()));
    s
}

/// The bound of the issue on the network's compensation: |b̂_i| ≤ 2·tau_max_i.
const BHAT_BOUND: f64 = 2.0;

/// The largest |b̂_i| / tau_max_i of a run, over every follower and channel.
fn bhat_ratio(m: &Metrics, sc: &Scenario) -> Option<f64> {
    m.followers
        .iter()
        .filter_map(|f| {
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
        })
        .reduce(f64::max)
}

/// `paper-thrust-limited`: the paper's figures with the real actuators.
fn limited_section(s: &mut String, r: &StudyResults) {
    let Ok(sc) = limited_scenario() else {
        return;
    };
    let settings = limited_settings();
    let runs = of(&r.limited, &settings[0]);
    let ms = ok(&runs);
    let _ = writeln!(
        s,
        "## The paper scenario with the real actuator limits\n\n`{LIMITED_SCENARIO}`: the paper scenario with every \
         vehicle's real limits as `tau_max` (Otter [239.4 N, 12 N, 73.6 N·m], REMUS 100 [41.2 N, 5.6 N, 7.8 N, \
         0.3 N·m, 6.25 N·m, 4.47 N·m], docs/models.md §8.5), enforced by the plant, and the leader slowed to 80 % \
         of the REMUS 100's top speed (1.976 m/s at most, the paper's sine kept in space). The controller is the \
         saturation-aware DAFTC with crab guidance (docs/design.md §4.12–4.13). {} of {} runs finished{}.\n",
        ms.len(),
        runs.len(),
        diverged(&runs)
    );
    if let Some(first) = ms.first() {
        if first.feasibility.is_empty() {
            let _ = writeln!(
                s,
                "Feasibility verdict before the run: every channel's limit covers what holding the slot on this path needs.\n"
            );
        } else {
            let _ = writeln!(
                s,
                "Feasibility verdict before the run (the model run backwards along each slot's path in the current; the same for \
                 every seed):\n\n| follower | channel | needed | tau_max | ratio | share of the run beyond it |\n|---|---|---|---|---|---|"
            );
            for f in &first.feasibility {
                let _ = writeln!(
                    s,
                    "| {} | {} | {:.2} | {} | {:.2}× | {:.0} % |",
                    f.name,
                    f.channel,
                    f.needed,
                    f.limit,
                    f.needed / f.limit,
                    100.0 * f.share
                );
            }
            s.push('\n');
        }
    }
    let names: Vec<String> = ms
        .first()
        .map(|m| m.followers.iter().map(|f| f.name.clone()).collect())
        .unwrap_or_default();
    let _ = write!(s, "| |");
    for n in &names {
        let _ = write!(s, " {n} |");
    }
    let _ = write!(s, "\n|---|");
    for _ in &names {
        let _ = write!(s, "---|");
    }
    s.push('\n');
    let follower_col = |i: usize, f: &dyn Fn(&shoal_orchestrator::metrics::FollowerMetrics) -> Option<f64>| {
        col(&ms, |m| m.followers.get(i).and_then(f))
    };
    type Cell<'a> = &'a dyn Fn(usize) -> String;
    let rows: [(&str, Cell); 5] = [
        ("RMSE over [100, 800] s (m)", &|i| {
            pm(&follower_col(i, &|f| f.rmse_m), 4)
        }),
        ("max error over [100, 800] s (m)", &|i| {
            pm(&follower_col(i, &|f| f.max_error_m), 3)
        }),
        ("triggers in 800 s", &|i| {
            pm(&follower_col(i, &|f| Some(f.triggers as f64)), 1)
        }),
        (
            "largest \\|b̂\\| / tau_max over the run, worst channel",
            &|i| {
                let ratio = |f: &shoal_orchestrator::metrics::FollowerMetrics| {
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
                };
                pm(&follower_col(i, &ratio), 2)
            },
        ),
        ("time at tau_max (s), per channel", &|i| {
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
        }),
    ];
    for (name, cell) in rows {
        let _ = write!(s, "| {name} |");
        for i in 0..names.len() {
            let _ = write!(s, " {} |", cell(i));
        }
        s.push('\n');
    }
    let worst = col(&ms, worst_rmse);
    let reduction = col(&ms, |m| m.communication.reduction.map(|x| 100.0 * x));
    let ratios = col(&ms, |m| bhat_ratio(m, &sc));
    let finished = !runs.is_empty() && ms.len() == runs.len();
    let worst_max = max_of(&worst);
    let reduction_min = reduction.iter().copied().fold(f64::NAN, f64::min);
    let ratio_max = max_of(&ratios);
    let _ = writeln!(
        s,
        "\nGoals, checked on the numbers above: no run diverges ({}: {} of {}); every follower's RMSE ≤ {RMSE_BOUND_M} m \
         ({}: worst follower {} m, largest over the seeds {:.4} m); communication reduction ≥ 98 % ({}: {} %, smallest \
         {:.2} %); |b̂_i| ≤ {BHAT_BOUND}·tau_max_i on every follower, channel and tick ({}: largest ratio {:.2}).\n",
        verdict(finished),
        ms.len(),
        runs.len(),
        verdict(finished && worst_max <= RMSE_BOUND_M),
        pm(&worst, 4),
        worst_max,
        verdict(finished && reduction_min >= 98.0),
        pm(&reduction, 2),
        reduction_min,
        verdict(finished && ratio_max <= BHAT_BOUND),
        ratio_max,
    );
    // The nearest achievable version of the RMSE goal: the followers the verdict does not name.
    let named: Vec<u32> = ms
        .first()
        .map(|m| m.feasibility.iter().map(|f| f.vehicle).collect())
        .unwrap_or_default();
    if !named.is_empty() {
        let feasible_worst = col(&ms, |m| {
            m.followers
                .iter()
                .filter(|f| !named.contains(&f.id))
                .filter_map(|f| f.rmse_m)
                .reduce(f64::max)
        });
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
        let _ = writeln!(
            s,
            "The verdict names {}: holding the slot needs more than the limits give, so no controller meets the RMSE goal \
             there. Every other follower's RMSE ≤ {RMSE_BOUND_M} m: {} (largest over the seeds and followers {:.4} m).\n",
            names.join(", "),
            verdict(finished && max_of(&feasible_worst) <= RMSE_BOUND_M),
            max_of(&feasible_worst),
        );
    }
    let _ = writeln!(s, "| fault | shoal |\n|---|---|");
    let f2 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(&ms, |m| fault_of(m, 2).and_then(g));
    let f4 = |g: &dyn Fn(&FaultMetrics) -> Option<f64>| col(&ms, |m| fault_of(m, 4).and_then(g));
    let _ = writeln!(
        s,
        "| USV 2 surge effectiveness 0.75 at 300 s: peak error in [300, 350] s | {} m |",
        pm(&f2(&|f| f.peak_error_m), 4)
    );
    let _ = writeln!(
        s,
        "| USV 2: recovery (from the peak, back inside the noise for 10 s; runs with a response) | {} s ({} of {} runs recover) |",
        pm(&f2(&|f| f.recovery_s), 1),
        f2(&|f| f.recovery_s).len(),
        ms.len()
    );
    let _ = writeln!(
        s,
        "| USV 2 surge λ̂ after the fault | {} |",
        pm(&f2(&|f| f.lambda_hat_after), 3)
    );
    let _ = writeln!(
        s,
        "| AUV 4 yaw bias +5 N·m at 500 s (beyond its 4.47 N·m yaw limit): peak error in [500, 550] s | {} m |",
        pm(&f4(&|f| f.peak_error_m), 4)
    );
    let _ = writeln!(
        s,
        "| AUV 4: recovery | {} s ({} of {} runs recover) |",
        pm(&f4(&|f| f.recovery_s), 1),
        f4(&|f| f.recovery_s).len(),
        ms.len()
    );
    let _ = writeln!(
        s,
        "| AUV 4 yaw `bhat_shift` (b̂ over [540, 550) s minus over [490, 500) s) | {} N·m |\n",
        pm(&f4(&|f| f.bhat_shift), 3)
    );
    let none = of(&r.limited, &settings[1]);
    let nm = ok(&none);
    let _ = writeln!(
        s,
        "Without crab guidance (`control.crab = \"none\"`: the heading held at ψ₀ as a fully actuated vehicle would, \
         everything else the same): {} of {} runs finished{}, worst follower RMSE {} m, mean follower RMSE {} m, \
         reduction {} %, largest |b̂| / tau_max {:.2}.\n",
        nm.len(),
        none.len(),
        diverged(&none),
        pm(&col(&nm, worst_rmse), 4),
        pm(&col(&nm, sweep::mean_rmse), 4),
        pm(
            &col(&nm, |m| m.communication.reduction.map(|x| 100.0 * x)),
            2
        ),
        max_of(&col(&nm, |m| bhat_ratio(m, &sc))),
    );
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

/// The goals of consensus mode: every run finishes and the mean follower RMSE stays at or below
/// `goal_m` with every hold.
const CONSENSUS_GOALS: [(&str, f64); 2] = [("paper", 0.5), ("swarm8-consensus-circle", 1.0)];

/// Consensus mode, delay-robust against reconstructed, every hold, both graphs.
fn consensus_section(s: &mut String, r: &StudyResults) {
    let _ = writeln!(
        s,
        "## Consensus mode under delay: the delay-robust form against the reconstructed one\n\n`control.reference = \
         \"consensus\"` with the dynamic trigger. `delay_robust` (the default, docs/design.md §4.6): each neighbour's \
         sampled pose moved along with the receiver's own leader estimate over the sample's age, the velocity \
         reference from that leader estimate, each term's position part clipped to `consensus_bound_m`. \
         `reconstructed` (the form before): each neighbour's reconstructed pose and velocity, with the hold its sample \
         names, taken as the present state. Both with the consensus heartbeat (`heartbeat_s`). The paper scenario \
         (every follower hears the leader; radio 0.1–0.3 s, acoustic 0.8–1.2 s) and `{SPARSE_SCENARIO}` (only USV 1 \
         and USV 2 hear the leader; six followers get the leader's information only through neighbours). RMSE over \
         each scenario's metrics window; \"without crashed agents\" leaves out the followers whose agent the scenario \
         crashes (AUV 7 on swarm8: τ = 0 for 30 s).\n"
    );
    let _ = writeln!(
        s,
        "| scenario | form / hold | runs ok | mean follower RMSE (m) | without crashed agents (m) | worst follower RMSE (m) | triggers per follower | reduction (%) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    let graphs = [
        (CONSENSUS_GOALS[0], &r.consensus_paper),
        (CONSENSUS_GOALS[1], &r.consensus_sparse),
    ];
    for ((name, _), runs) in graphs {
        for setting in consensus_settings() {
            let rs = of(runs, &setting);
            let ms = ok(&rs);
            let label = setting
                .iter()
                .filter(|(k, _)| k != "control.reference")
                .map(|(_, v)| v.as_str())
                .collect::<Vec<_>>()
                .join(" / ");
            let _ = writeln!(
                s,
                "| {name} | {label} | {}/{}{} | {} | {} | {} | {} | {} |",
                ms.len(),
                rs.len(),
                diverged(&rs),
                pm(&col(&ms, sweep::mean_rmse), 4),
                pm(&col(&ms, mean_rmse_uncrashed), 4),
                pm(&col(&ms, worst_rmse), 4),
                pm(&col(&ms, |m| Some(sweep::triggers_per_follower(m))), 1),
                pm(
                    &col(&ms, |m| m.communication.reduction.map(|x| 100.0 * x)),
                    2
                ),
            );
        }
    }
    let _ = writeln!(
        s,
        "\nGoals of the delay-robust form (every run finishes; mean follower RMSE at or below the bound with every hold), \
         checked on the numbers above:\n"
    );
    for ((name, goal), runs) in graphs {
        for setting in consensus_settings()
            .into_iter()
            .filter(|st| st.iter().any(|(_, v)| v == "delay_robust"))
        {
            let rs = of(runs, &setting);
            let ms = ok(&rs);
            let hold = setting
                .iter()
                .find(|(k, _)| k == "trigger.hold")
                .map_or("", |(_, v)| v.as_str());
            let all = col(&ms, sweep::mean_rmse);
            let without = col(&ms, mean_rmse_uncrashed);
            let finished = ms.len() == rs.len() && !rs.is_empty();
            let mut line = format!(
                "- {name}, {hold}: {} of {} runs finished ({}); mean follower RMSE at most {:.4} m over the seeds against \
                 ≤ {goal} m ({})",
                ms.len(),
                rs.len(),
                verdict(finished),
                max_of(&all),
                verdict(finished && max_of(&all) <= goal),
            );
            let down: Vec<u32> = ms.first().map(|m| crashed(m)).unwrap_or_default();
            if !down.is_empty() {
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
                let _ = write!(
                    line,
                    "; the crashed agents' own RMSE adds {} m to that mean; without them at most {:.4} m ({})",
                    pm(&share, 3),
                    max_of(&without),
                    verdict(finished && max_of(&without) <= goal),
                );
            }
            let _ = writeln!(s, "{line}.");
        }
    }
    s.push('\n');
}

/// A DETM table sorted by communication; with `mark_best`, the least communication at mean
/// worst-follower RMSE ≤ the bound is marked and its index returned.
fn detm_table(
    s: &mut String,
    rows: &mut [(Setting, Vec<SweepRun>)],
    mark_best: bool,
) -> Option<usize> {
    let trig = |runs: &[SweepRun]| {
        mean_of(&ok(runs), |m| Some(sweep::triggers_per_follower(m))).unwrap_or(f64::INFINITY)
    };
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
    let _ = writeln!(
        s,
        "| α | γ | σ_min | γ/α | runs ok | mean follower RMSE (m) | worst follower RMSE (m) | triggers per follower | reduction (%) | |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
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
            format!("**least communication at RMSE ≤ {RMSE_BOUND_M} m**")
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {ratio} | {}/{}{} | {} | {} | {} | {} | {mark} |",
            v("trigger.alpha"),
            v("trigger.gamma"),
            v("trigger.sigma_min"),
            ms.len(),
            runs.len(),
            diverged(runs),
            pm(&col(&ms, sweep::mean_rmse), 4),
            pm(&col(&ms, worst_rmse), 4),
            pm(&col(&ms, |m| Some(sweep::triggers_per_follower(m))), 1),
            pm(
                &col(&ms, |m| m.communication.reduction.map(|x| 100.0 * x)),
                2
            ),
        );
    }
    best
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

/// What the tables say, in words. Every number and every comparison in a sentence below is
/// computed from this study's runs (or from the scenario and the paper's published values);
/// a claim the numbers do not support is printed the other way round, not left standing.
fn notes(s: &mut String, r: &StudyResults, best: Option<Setting>) {
    let paper = ok(&r.paper);
    let _ = writeln!(s, "\n## What the numbers say\n");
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
    let bound_claim = if above == 0 {
        format!(
            "every follower of every run stays inside the paper's RMSE ≤ {RMSE_BOUND_M} m: the largest follower RMSE over \
             all {} runs is {worst_any:.4} m, {} the bound",
            paper.len(),
            times(worst_any, RMSE_BOUND_M)
        )
    } else {
        format!(
            "{above} follower RMSEs of {} are above the paper's {RMSE_BOUND_M} m (largest {worst_any:.4} m)",
            per_follower_rmse.len()
        )
    };
    let reproduced = if worst_any < paper_min {
        format!(
            "below every one of the paper's {paper_min:.2}–{paper_max:.2} m, so the paper's error level is beaten rather than \
             reproduced"
        )
    } else {
        format!("not below the paper's {paper_min:.2}–{paper_max:.2} m")
    };
    let _ = writeln!(
        s,
        "- **Tracking error (leader mode).** In the paper scenario {bound_claim}; that is {reproduced}. The control \
         structure explains it (fully actuated models, the nominal feed-forward of docs/design.md §4, a leader reference \
         extrapolated over the delay); the start-up transient commands up to {tau_peak:.0} N, {} the {} N of a real \
         Otter's surge (the paper scenario has no thrust limit; the thrust-limited section above has).",
        otter_surge.map_or("–".into(), |o| times(tau_peak, o)),
        otter_surge.map_or("–".into(), |o| format!("{o}")),
    );
    let probes = probe_settings();
    let ff_runs = of(&r.probes, &probes[0]);
    let nocur_runs = of(&r.probes, &probes[1]);
    let ff = ok(&ff_runs);
    let nocur = ok(&nocur_runs);
    let worst_mean = mean_of(&paper, worst_rmse).unwrap_or(f64::NAN);
    let ff_worst = mean_of(&ff, worst_rmse).unwrap_or(f64::NAN);
    let _ = writeln!(
        s,
        "- **The network alone** (feed-forward none, the paper's eq. 21): {} of {} runs finished{}, worst follower RMSE {} m \
         ({} the {worst_mean:.4} m with the nominal feed-forward), reduction {} %.",
        ff.len(),
        ff_runs.len(),
        diverged(&ff_runs),
        pm(&col(&ff, worst_rmse), 4),
        times(ff_worst, worst_mean),
        pm(
            &col(&ff, |m| m.communication.reduction.map(|x| 100.0 * x)),
            2
        )
    );
    let trig = mean_of(&paper, |m| Some(sweep::triggers_per_follower(m))).unwrap_or(f64::NAN);
    let paper_trig: Vec<f64> = PAPER_TABLE2.iter().map(|p| p.triggers as f64).collect();
    let (pt_lo, pt_hi) = (
        paper_trig.iter().copied().fold(f64::INFINITY, f64::min),
        max_of(&paper_trig),
    );
    let leader_trig = |hold: &str| {
        let st = set(&[
            ("control.reference", "leader"),
            ("trigger.kind", "dynamic"),
            ("trigger.hold", hold),
        ]);
        mean_of(&ok(&of(&r.triggers, &st)), |m| {
            Some(sweep::triggers_per_follower(m))
        })
        .unwrap_or(f64::NAN)
    };
    let paper_sc = Scenario::paper().ok();
    let sigma_ss = paper_sc
        .as_ref()
        .map(|sc| sc.trigger.gamma / sc.trigger.alpha);
    let _ = writeln!(
        s,
        "- **Triggers.** {} per follower, {} the paper's {pt_lo:.0}–{pt_hi:.0}; a reduction of {} % against the paper's \
         {:.1} %. The formation hold extrapolates the leader estimate a sample carries, so a sample re-triggers once that \
         second-order extrapolation drifts from the sine by ‖ξ‖² ≈ σ (σ settles at γ/α = {} while s ≈ 0). With the same \
         dynamic trigger the zero-order hold sends {leader_trig_zoh:.1} and the predictive hold {leader_trig_pred:.1} \
         samples per follower (leader mode, table above). Moving samples with the receiver's fresher leader estimate would \
         trigger less here but starves sparse graphs of leader information (docs/decisions.md).",
        pm(&col(&paper, |m| Some(sweep::triggers_per_follower(m))), 1),
        if trig > pt_hi {
            format!("{:.1}× more than", trig / pt_hi)
        } else if trig < pt_lo {
            "fewer than".to_string()
        } else {
            "within".to_string()
        },
        pm(
            &col(&paper, |m| m.communication.reduction.map(|x| 100.0 * x)),
            2
        ),
        100.0 * PAPER_REDUCTION,
        sigma_ss.map_or("–".into(), |x| format!("{x}")),
        leader_trig_zoh = leader_trig("zoh"),
        leader_trig_pred = leader_trig("predictive"),
    );
    let healthy_min = |ms: &[&Metrics]| -> Vec<f64> {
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
    };
    let _ = writeln!(
        s,
        "- **λ̂ after the USV 2 fault** reaches {} (true 0.75; the paper's Fig. 9 shows 0.75); without the current {}. \
         The lowest λ̂ of a channel without a fault ends at {} with the current and {} without. With the thrust nearly \
         constant, a loss of effectiveness and a constant force deficit are the same signal, and the network (which \
         learns constant deficits through its constant neuron) can take part of it.",
        pm(
            &col(&paper, |m| fault_of(m, 2).and_then(|f| f.lambda_hat_after)),
            3
        ),
        pm(
            &col(&nocur, |m| fault_of(m, 2).and_then(|f| f.lambda_hat_after)),
            3
        ),
        pm(&healthy_min(&paper), 3),
        pm(&healthy_min(&nocur), 3),
    );
    let peak2 = col(&paper, |m| fault_of(m, 2).and_then(|f| f.peak_error_m));
    let peak4 = col(&paper, |m| fault_of(m, 4).and_then(|f| f.peak_error_m));
    let _ = writeln!(
        s,
        "- **The AUV 4 yaw bias** of 5 N·m: b̂ shifts by {} N·m. The fault peaks are {} m (USV 2) and {} m (AUV 4), {} and \
         {} the paper's 0.19 and 0.18 m.",
        pm(
            &col(&paper, |m| fault_of(m, 4).and_then(|f| f.bhat_shift)),
            2
        ),
        pm(&peak2, 4),
        pm(&peak4, 4),
        times(max_of(&peak2), 0.19),
        times(max_of(&peak4), 0.18),
    );
    let cons = |reference: &str, hold: &str| {
        let st = set(&[
            ("control.reference", reference),
            ("trigger.kind", "dynamic"),
            ("trigger.hold", hold),
        ]);
        of(&r.triggers, &st)
    };
    let heartbeat = paper_sc.as_ref().map(|sc| sc.control.heartbeat_s);
    let floor = heartbeat.map(|h| (first_duration(&paper) / h).floor() + 1.0);
    let mut line = String::from(
        "- **Consensus mode** (the delay-robust form) is where samples enter the control law. Worst follower RMSE, \
         consensus against leader mode, same dynamic trigger:",
    );
    for hold in ["formation", "predictive", "zoh"] {
        let (c_runs, l_runs) = (cons("consensus", hold), cons("leader", hold));
        let (c, l) = (ok(&c_runs), ok(&l_runs));
        let _ = write!(
            line,
            " {hold} {} against {} m ({} triggers per follower against {});",
            pm(&col(&c, worst_rmse), 4),
            pm(&col(&l, worst_rmse), 4),
            pm(&col(&c, |m| Some(sweep::triggers_per_follower(m))), 1),
            pm(&col(&l, |m| Some(sweep::triggers_per_follower(m))), 1),
        );
    }
    if let (Some(h), Some(f)) = (heartbeat, floor) {
        let _ = write!(
            line,
            " the heartbeat (a sample at least every {h} s) alone makes {f:.0} samples per follower in {} s, the floor \
             of consensus-mode communication.",
            first_duration(&paper)
        );
    }
    let _ = writeln!(s, "{line}");
    match best {
        Some(st) => {
            let runs = of(&r.detm, &st);
            let ms = ok(&runs);
            let cf = cons("consensus", "formation");
            let _ = writeln!(
                s,
                "- **The DETM sweep** finds the least communication at RMSE ≤ {RMSE_BOUND_M} m in consensus mode at {}: \
                 worst follower RMSE {} m with {} triggers per follower ({} %). With the paper's own parameters consensus \
                 mode gives {} m.",
                st.iter()
                    .filter(|(k, _)| k != "control.reference")
                    .map(|(k, v)| format!("{} = {v}", k.trim_start_matches("trigger.")))
                    .collect::<Vec<_>>()
                    .join(", "),
                pm(&col(&ms, worst_rmse), 4),
                pm(&col(&ms, |m| Some(sweep::triggers_per_follower(m))), 1),
                pm(
                    &col(&ms, |m| m.communication.reduction.map(|x| 100.0 * x)),
                    2
                ),
                pm(&col(&ok(&cf), worst_rmse), 4),
            );
        }
        None => {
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
            let _ = writeln!(
                s,
                "- **The DETM sweep** found no setting with a mean worst-follower RMSE ≤ {RMSE_BOUND_M} m in consensus mode{}.",
                closest.map_or(String::new(), |(st, w)| format!(
                    "; the closest is {} at {w:.4} m",
                    st.iter()
                        .filter(|(k, _)| k != "control.reference")
                        .map(|(k, v)| format!("{} = {v}", k.trim_start_matches("trigger.")))
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            );
        }
    }
    // How often the sparse graph's runs finished, by the steady threshold σ ≈ γ/α.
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
    let _ = writeln!(
        s,
        "- **The sparse graph**, where the neighbours carry the leader information: {} Runs finished by steady threshold \
         γ/α: {}.",
        if all_done {
            "every run of every DETM setting finished."
        } else {
            "not every run finished."
        },
        by_sigma
            .iter()
            .map(|(sigma, done, all)| format!("{sigma} → {done}/{all}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "- **Initial states.** The paper does not state them; docs/design.md §4.11 starts each follower within 10 m of its \
         slot."
    );
}

/// The run length of the first finished run, s.
fn first_duration(ms: &[&Metrics]) -> f64 {
    ms.first().map_or(f64::NAN, |m| m.duration_s)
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
            limited: runs(&b.limited, &limited_settings(), &seeds, 2, &flat(0.08), &never),
            consensus_paper: runs(&b.paper, &consensus_settings(), &seeds, 3, &flat(0.2), &never),
            consensus_sparse: runs(
                &b.sparse,
                &consensus_settings(),
                &seeds,
                4,
                &flat(0.6),
                &never,
            ),
            triggers: runs(&b.paper, &trigger_settings(), &seeds, 5, &flat(0.1), &|i, s| {
                i == 5 && s == 2
            }),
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
            limited: runs(&limited, &limited_settings(), &seeds, 12, &flat(0.3), &|i, s| {
                i == 0 && s == 5
            }),
            consensus_paper: runs(&b.paper, &consensus_settings(), &seeds, 13, &flat(0.6), &never),
            consensus_sparse: runs(
                &b.sparse,
                &consensus_settings(),
                &seeds,
                14,
                &flat(1.5),
                &|i, s| i == 1 && s == 4,
            ),
            triggers: runs(&b.paper, &trigger_settings(), &seeds, 15, &flat(0.4), &never),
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
            doc.lines()
                .zip(expected.lines())
                .find(|(a, b)| a != b)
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
