//! The end-of-run summary: Shoal's Table 2 beside the paper's (docs/design.md §4.11) when the run is the
//! paper scenario, otherwise Shoal's figures alone.

use std::fmt::Write as _;

use crate::metrics::{FaultMetrics, FollowerMetrics, Metrics};

/// One column of the paper's Table 2.
#[derive(Debug, Clone, Copy)]
pub struct PaperColumn {
    /// The follower's name in Shoal's paper scenario.
    pub name: &'static str,
    /// RMSE of the formation error, m.
    pub rmse_m: f64,
    /// MAE of the formation error, m.
    pub mae_m: f64,
    /// Samples sent.
    pub triggers: u64,
    /// Mission length / triggers, s.
    pub mean_interval_s: f64,
}

const fn col(
    name: &'static str,
    rmse_m: f64,
    mae_m: f64,
    triggers: u64,
    mean_interval_s: f64,
) -> PaperColumn {
    PaperColumn {
        name,
        rmse_m,
        mae_m,
        triggers,
        mean_interval_s,
    }
}

/// The paper's Table 2, by follower name (its AUV 1–3 are Shoal's AUV 3–5).
pub const PAPER_TABLE2: [PaperColumn; 5] = [
    col("USV 1", 0.09, 0.07, 28, 28.5),
    col("USV 2", 0.14, 0.11, 33, 24.2),
    col("AUV 3", 0.12, 0.09, 30, 26.7),
    col("AUV 4", 0.13, 0.10, 34, 23.5),
    col("AUV 5", 0.12, 0.09, 29, 27.6),
];
/// The paper's communication reduction against 10 Hz periodic broadcasting.
pub const PAPER_REDUCTION: f64 = 0.996;
/// The paper's fault peaks (USV 2 at 300 s, AUV 4 at 500 s), m.
pub const PAPER_FAULT_PEAK_M: f64 = 0.19;

/// The window and duration the paper's Table 2 is over.
pub(crate) const PAPER_WINDOW_S: [f64; 2] = [100.0, 800.0];
/// The paper's mission length, s.
pub(crate) const PAPER_DURATION_S: f64 = 800.0;

/// Whether the run's figures are over the paper's window of the paper's mission, so that they
/// compare with Table 2; a shortened or re-windowed run does not.
pub(crate) fn comparable_with_paper(m: &Metrics) -> bool {
    m.window_s == PAPER_WINDOW_S && m.duration_s == PAPER_DURATION_S && m.complete
}

/// Why a paper-scenario run's figures do not compare with the paper's, in one sentence.
pub(crate) fn not_comparable_because(m: &Metrics) -> Option<String> {
    (is_paper(m) && !comparable_with_paper(m)).then(|| {
        let run = if m.complete {
            format!("{} s", m.duration_s)
        } else {
            format!("{} s, stopped at {} s", m.duration_s, m.t_reached_s)
        };
        format!(
            "the paper's figures are over [{}, {}] s of its {} s mission; this run's are over \
             [{}, {}] s of {run}, so the two are not comparable",
            PAPER_WINDOW_S[0], PAPER_WINDOW_S[1], PAPER_DURATION_S, m.window_s[0], m.window_s[1]
        )
    })
}

pub(crate) fn is_paper(m: &Metrics) -> bool {
    m.scenario == "paper"
        && m.followers.len() == PAPER_TABLE2.len()
        && m.followers
            .iter()
            .zip(PAPER_TABLE2.iter())
            .all(|(f, p)| f.name == p.name)
}

fn cell(v: Option<f64>, prec: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.prec$}"))
}

/// A row of the summary's Table 2: its label, the paper's figure and Shoal's.
type Row = (
    &'static str,
    fn(&PaperColumn) -> String,
    fn(&FollowerMetrics) -> String,
);

const TABLE2_ROWS: [Row; 4] = [
    (
        "RMSE (m)",
        |p| format!("{:.2}", p.rmse_m),
        |f| cell(f.rmse_m, 4),
    ),
    (
        "MAE (m)",
        |p| format!("{:.2}", p.mae_m),
        |f| cell(f.mae_m, 4),
    ),
    (
        "triggers",
        |p| p.triggers.to_string(),
        |f| f.triggers.to_string(),
    ),
    (
        "mean interval (s)",
        |p| format!("{:.1}", p.mean_interval_s),
        |f| cell(f.mean_trigger_interval_s, 1),
    ),
];

/// The multi-line summary.
pub(crate) fn render(m: &Metrics) -> String {
    let paper = is_paper(m);
    let mut s = header(m);
    table2(&mut s, m, paper);
    communication(&mut s, m, paper);
    for f in &m.faults {
        let _ = writeln!(s, "{}", fault_line(m, f, paper));
    }
    let _ = write!(s, "trace_digest {}", m.trace_digest);
    s
}

/// What ran and how fast, and why its figures may not stand beside the paper's.
fn header(m: &Metrics) -> String {
    let mut s = String::new();
    let rate = if m.wall_s > 0.0 {
        m.ticks as f64 / m.wall_s
    } else {
        f64::NAN
    };
    let _ = writeln!(
        s,
        "{} ({} engine, seed {}): {} ticks of {} s in {:.2} s ({:.0} ticks/s)",
        m.scenario, m.engine, m.seed, m.ticks, m.dt_s, m.wall_s, rate
    );
    if !m.complete {
        let _ = writeln!(
            s,
            "partial run: stopped at t = {} s of {} s ({}); the figures cover what was recorded",
            m.t_reached_s,
            m.duration_s,
            m.stopped.as_deref().unwrap_or("stopped early")
        );
    }
    if let Some(why) = not_comparable_because(m) {
        let _ = writeln!(s, "note: {why}");
    }
    s
}

/// Table 2: a column per follower, a row per figure, the paper's row above Shoal's on the paper
/// scenario ("paper*" when the run does not compare with it).
fn table2(s: &mut String, m: &Metrics, paper: bool) {
    let _ = write!(
        s,
        "{:<28}",
        format!("window [{}, {}] s", m.window_s[0], m.window_s[1])
    );
    for f in &m.followers {
        let _ = write!(s, "{:>10}", f.name);
    }
    s.push('\n');
    let who = if comparable_with_paper(m) {
        "paper"
    } else {
        "paper*"
    };
    for (label, of_paper, of_shoal) in TABLE2_ROWS {
        if paper {
            let _ = write!(s, "{label:<20}{who:>8}");
            for p in &PAPER_TABLE2 {
                let _ = write!(s, "{:>10}", of_paper(p));
            }
            s.push('\n');
            let _ = write!(s, "{:<20}{:>8}", "", "shoal");
        } else {
            let _ = write!(s, "{label:<28}");
        }
        for f in &m.followers {
            let _ = write!(s, "{:>10}", of_shoal(f));
        }
        s.push('\n');
    }
}

/// The communication reduction and the channel's counters.
fn communication(s: &mut String, m: &Metrics, paper: bool) {
    let c = &m.communication;
    let _ = writeln!(
        s,
        "communication: {} follower samples vs {} periodic (10 Hz): reduction {}{}",
        c.follower_triggers,
        c.periodic_baseline,
        c.reduction
            .map_or_else(|| "-".into(), |r| format!("{:.2} %", 100.0 * r)),
        if paper {
            format!(" (paper ≈ {:.1} %)", 100.0 * PAPER_REDUCTION)
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        s,
        "channel: {} deliveries, {} copies lost, {} topology switches, {} redraws, {} Assumption 1 violations",
        c.deliveries, c.lost, c.topology_switches, c.topology_redraws, c.assumption1_violations
    );
}

/// A fault's line: what it was, then each figure measured of it that the run has.
fn fault_line(m: &Metrics, f: &FaultMetrics, paper: bool) -> String {
    let response = match (f.response, f.noise_m) {
        (Some(false), Some(n)) => Some(format!(", no measurable response (noise {n:.4} m)")),
        (Some(true), Some(n)) => Some(format!(
            ", {:.1}× the noise {n:.4} m",
            f.peak_error_m.unwrap_or(0.0) / n
        )),
        _ => None,
    };
    let lambda = f.lambda_hat_after.map(|l| {
        let truth = if f.kind == "effectiveness" {
            format!(
                " (true {})",
                f.value.map_or_else(|| "-".into(), |v| v.to_string())
            )
        } else {
            String::new()
        };
        format!(", λ̂ after {l:.3}{truth}")
    });
    let clauses = [
        Some(format!("fault t = {} s {}", f.at_s, fault_what(m, f))),
        f.value.map(|v| format!(" {v}")),
        Some(format!(": peak error {} m", cell(f.peak_error_m, 4))),
        paper.then(|| format!(" (paper ≤ {PAPER_FAULT_PEAK_M})")),
        response,
        lambda,
        f.bhat_shift.map(|b| format!(", b̂ shift {b:.3}")),
        f.recovery_s.map(|r| format!(", recovered after {r:.1} s")),
    ];
    clauses.into_iter().flatten().collect()
}

/// A fault's target (by name) or link, kind and channel, e.g. "USV 2 effectiveness surge".
fn fault_what(m: &Metrics, f: &FaultMetrics) -> String {
    match (&f.target, &f.link) {
        (Some(t), _) => {
            let name = m
                .followers
                .iter()
                .find(|x| x.id == *t)
                .map_or_else(|| format!("vehicle {t}"), |x| x.name.clone());
            format!(
                "{name} {}{}",
                f.kind,
                f.channel
                    .as_ref()
                    .map_or_else(String::new, |c| format!(" {c}"))
            )
        }
        (None, Some(l)) => format!("{} {l}", f.kind),
        (None, None) => f.kind.clone(),
    }
}
