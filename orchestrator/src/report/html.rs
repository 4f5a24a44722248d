//! `report.html`: one self-contained page (styles inline, figures as base64 PNG data URIs) with
//! Table 2 beside the paper's, the communication block, the faults with their metrics, the
//! figures and the resolved scenario.

use std::fmt::Write as _;

use base64::Engine as _;

use crate::metrics::{FaultMetrics, FollowerMetrics, Metrics};
use crate::summary::{PAPER_FAULT_PEAK_M, PAPER_REDUCTION, PAPER_TABLE2, PaperColumn};

use super::data::RunData;

/// A rendered figure for the page.
pub(super) struct Figure {
    pub title: String,
    pub caption: String,
    pub png: Vec<u8>,
    pub svg_name: String,
    pub width: u32,
}

pub(super) fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
    out
}

/// The paper's Table 2 applies only to the paper scenario with its five followers (docs/design.md §4.11).
pub(super) fn paper_columns(m: &Metrics) -> Option<&'static [PaperColumn; 5]> {
    let same = m.scenario == "paper"
        && m.followers.len() == PAPER_TABLE2.len()
        && m.followers
            .iter()
            .zip(PAPER_TABLE2.iter())
            .all(|(f, p)| f.name == p.name);
    same.then_some(&PAPER_TABLE2)
}

fn num(v: Option<f64>, prec: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or_else(|| "–".into(), |x| format!("{x:.prec$}"))
}

/// Metres with enough digits for Shoal's millimetre errors.
fn metres(v: Option<f64>) -> String {
    match v.filter(|x| x.is_finite()) {
        None => "–".into(),
        Some(x) if x.abs() >= 0.1 => format!("{x:.3}"),
        Some(x) => format!("{x:.4}"),
    }
}

fn list(v: &[f64], prec: usize) -> String {
    let parts: Vec<String> = v
        .iter()
        .map(|x| {
            let s = format!("{x:.prec$}");
            // "-0.00" says nothing "0.00" does not.
            match s.strip_prefix('-') {
                Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
                _ => s,
            }
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

fn paper_cell(s: &mut String, paper: Option<String>) {
    if let Some(p) = paper {
        let _ = write!(s, "<td class=paper>{}</td>", escape(&p));
    }
}

/// A column of the page's Table 2 after id, follower and kind: its heading, Shoal's figure, and
/// the paper's figure where the paper's Table 2 has one.
struct Column {
    head: &'static str,
    shoal: fn(&FollowerMetrics) -> String,
    paper: Option<fn(&PaperColumn) -> String>,
}

const TABLE2_COLUMNS: [Column; 8] = [
    Column {
        head: "RMSE (m)",
        shoal: |f| metres(f.rmse_m),
        paper: Some(|c| format!("{:.2}", c.rmse_m)),
    },
    Column {
        head: "MAE (m)",
        shoal: |f| metres(f.mae_m),
        paper: Some(|c| format!("{:.2}", c.mae_m)),
    },
    Column {
        head: "max error (m)",
        shoal: |f| metres(f.max_error_m),
        paper: None,
    },
    Column {
        head: "triggers",
        shoal: |f| f.triggers.to_string(),
        paper: Some(|c| c.triggers.to_string()),
    },
    Column {
        head: "mean interval (s)",
        shoal: |f| num(f.mean_trigger_interval_s, 1),
        paper: Some(|c| format!("{:.1}", c.mean_interval_s)),
    },
    Column {
        head: "min interval (s)",
        shoal: |f| num(f.min_trigger_interval_s, 2),
        paper: None,
    },
    Column {
        head: "samples lost",
        shoal: |f| f.samples_lost.to_string(),
        paper: None,
    },
    Column {
        head: "crashed at (s)",
        shoal: |f| num(f.crashed_at_s, 2),
        paper: None,
    },
];

/// Table 2 and the per-channel tables after it.
fn table2(s: &mut String, m: &Metrics) {
    let paper = paper_columns(m);
    table2_intro(s, m, paper.is_some());
    table2_followers(s, m, paper);
    final_estimates(s, m);
    feasibility(s, m);
}

/// Table 2's heading and what it compares.
fn table2_intro(s: &mut String, m: &Metrics, paper: bool) {
    let _ = writeln!(
        s,
        "<h2 id=table2>Table 2 — followers over [{}, {}] s</h2>",
        m.window_s[0], m.window_s[1]
    );
    if paper {
        s.push_str(
            "<p>Shoal's figures beside the paper's (grey columns; its AUV 1–3 are AUV 3–5 \
             here). Errors are the true position error ‖p<sub>i</sub> − p<sub>0</sub> − \
             h<sub>i</sub>‖.</p>\n",
        );
        if let Some(why) = crate::summary::not_comparable_because(m) {
            let _ = writeln!(
                s,
                "<p class=partial><b>Not comparable:</b> {}.</p>",
                escape(&why)
            );
        }
    } else {
        s.push_str(
            "<p>Errors are the true position error ‖p<sub>i</sub> − p<sub>0</sub> − \
             h<sub>i</sub>‖. The paper's Table 2 is shown only for the paper scenario.</p>\n",
        );
    }
}

/// Table 2 itself: a row per follower, the paper's figure beside Shoal's where it has one.
fn table2_followers(s: &mut String, m: &Metrics, paper: Option<&[PaperColumn; 5]>) {
    s.push_str("<table><thead><tr><th>id</th><th>follower</th><th>kind</th>");
    for c in &TABLE2_COLUMNS {
        let _ = write!(s, "<th>{}</th>", c.head);
        if paper.is_some() && c.paper.is_some() {
            s.push_str("<th class=paper>paper</th>");
        }
    }
    s.push_str("</tr></thead><tbody>\n");
    for f in &m.followers {
        let beside = paper.map(|p| p.iter().find(|c| c.name == f.name));
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td>",
            f.id,
            escape(&f.name),
            escape(&f.kind)
        );
        for c in &TABLE2_COLUMNS {
            let _ = write!(s, "<td>{}</td>", (c.shoal)(f));
            if let (Some(column), Some(figure)) = (beside, c.paper) {
                paper_cell(s, Some(column.map_or("–".into(), figure)));
            }
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody></table>\n");
}

/// The per-channel vectors apart, so Table 2 itself stays one screen wide.
fn final_estimates(s: &mut String, m: &Metrics) {
    s.push_str(
        "<h3>Final estimates and peak commands</h3>\n<table><thead><tr><th>id</th>\
         <th>follower</th><th>kind</th><th>λ̂ final</th><th>b̂ final</th><th>|b̂| peak</th>\
         <th>|τ| peak</th><th>time at tau_max (s)</th></tr></thead><tbody>\n",
    );
    for f in &m.followers {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td class=vec>{}</td><td class=vec>{}</td>\
             <td class=vec>{}</td><td class=vec>{}</td><td class=vec>{}</td></tr>",
            f.id,
            escape(&f.name),
            escape(&f.kind),
            list(&f.lambda_hat_final, 3),
            list(&f.bhat_final, 2),
            list(&f.bhat_peak, 2),
            list(&f.tau_peak, 0),
            f.saturated_s
                .as_ref()
                .map_or_else(|| "no limit".to_string(), |v| list(v, 1)),
        );
    }
    s.push_str("</tbody></table>\n");
    s.push_str(
        "<p class=note>mean interval = duration / triggers (the paper's definition); triggers \
         count the sample at t = 0. λ̂, b̂, |τ| peak and the time at tau_max are per native \
         channel (USV: surge, sway, yaw; AUV: surge, sway, heave, roll, pitch, yaw).</p>\n",
    );
}

/// The feasibility verdict of before the run, when it found a shortfall.
fn feasibility(s: &mut String, m: &Metrics) {
    if m.feasibility.is_empty() {
        return;
    }
    s.push_str(
        "<h3>Feasibility verdict (before the run)</h3>\n<table><thead><tr><th>follower</th>\
         <th>channel</th><th>needed</th><th>tau_max</th><th>ratio</th><th>share of the run \
         beyond it</th><th>peak at (s)</th></tr></thead><tbody>\n",
    );
    for f in &m.feasibility {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{:.3}</td><td>{}</td><td>{:.2}×</td><td>{:.0} %</td>\
             <td>{:.1}</td></tr>",
            escape(&f.name),
            escape(&f.channel),
            f.needed,
            f.limit,
            f.needed / f.limit,
            100.0 * f.share,
            f.at_s
        );
    }
    s.push_str(
        "</tbody></table>\n<p class=note>What holding the slot on the leader's path needs \
         (the vehicle model run backwards along the path, in the current), against the \
         vehicle's limits.</p>\n",
    );
}

fn communication(s: &mut String, m: &Metrics) {
    let c = &m.communication;
    let paper = paper_columns(m).is_some();
    s.push_str("<h2 id=comm>Communication</h2>\n<table class=kv><tbody>\n");
    let row = |s: &mut String, k: &str, v: String| {
        let _ = writeln!(s, "<tr><th>{k}</th><td>{}</td></tr>", escape(&v));
    };
    row(
        s,
        "follower samples (triggers)",
        c.follower_triggers.to_string(),
    );
    row(
        s,
        "periodic baseline (10 Hz per follower)",
        c.periodic_baseline.to_string(),
    );
    let reduction = c.reduction.map_or_else(
        || "–".to_string(),
        |r| {
            if paper {
                format!(
                    "{:.2} % (paper ≈ {:.1} %)",
                    100.0 * r,
                    100.0 * PAPER_REDUCTION
                )
            } else {
                format!("{:.2} %", 100.0 * r)
            }
        },
    );
    row(s, "communication reduction", reduction);
    row(s, "leader samples sent", c.leader_samples_sent.to_string());
    row(s, "sample copies delivered", c.deliveries.to_string());
    row(s, "sample copies lost", c.lost.to_string());
    row(s, "topology switches", c.topology_switches.to_string());
    row(
        s,
        "topology redraws (Assumption 1)",
        c.topology_redraws.to_string(),
    );
    row(
        s,
        "Assumption 1 violations",
        c.assumption1_violations.to_string(),
    );
    s.push_str("</tbody></table>\n");
}

fn faults(s: &mut String, m: &Metrics, run: &RunData) {
    let paper = paper_columns(m).is_some();
    s.push_str("<h2 id=faults>Faults</h2>\n");
    let late = run.scenario.faults.len().saturating_sub(m.faults.len());
    if m.faults.is_empty() {
        s.push_str("<p>No fault fired in this run.");
        if late > 0 {
            let _ = write!(
                s,
                " The scenario lists {late} fault(s) after the end of the run, which never fire."
            );
        }
        s.push_str("</p>\n");
        return;
    }
    let name = |id: u32| {
        run.scenario
            .vehicles
            .iter()
            .find(|v| v.id == id)
            .map_or_else(|| format!("node {id}"), |v| v.name.clone())
    };
    let _ = writeln!(
        s,
        "<table><thead><tr><th>at (s)</th><th>until (s)</th><th>target</th><th>kind</th>\
         <th>channel</th><th>value</th><th>peak error in 50 s (m){}</th>\
         <th>response</th><th>recovery (s)</th><th>b̂ shift</th><th>λ̂ at the end</th></tr>\
         </thead><tbody>",
        if paper { " (paper ≤ 0.19)" } else { "" }
    );
    for f in &m.faults {
        let FaultMetrics {
            at_s,
            until_s,
            target,
            link,
            kind,
            channel,
            value,
            peak_error_m,
            noise_m,
            response,
            bhat_shift,
            lambda_hat_after,
            recovery_s,
        } = f;
        let response = match (response, noise_m, peak_error_m) {
            (Some(true), Some(n), Some(p)) if *n > 0.0 => format!("{:.1}× the noise", p / n),
            (Some(false), Some(n), _) => {
                format!("none measurable (noise {})", metres(Some(*n)))
            }
            _ => "–".into(),
        };
        let who = match (target, link) {
            (Some(id), _) => name(*id),
            (None, Some(l)) => l.clone(),
            (None, None) => "–".into(),
        };
        let _ = writeln!(
            s,
            "<tr><td>{at_s}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            num(*until_s, 2),
            escape(&who),
            escape(kind),
            escape(channel.as_deref().unwrap_or("–")),
            value.map_or_else(|| "–".into(), |v| format!("{v}")),
            metres(*peak_error_m),
            response,
            num(*recovery_s, 2),
            num(*bhat_shift, 3),
            num(*lambda_hat_after, 3),
        );
    }
    s.push_str("</tbody></table>\n");
    let _ = writeln!(
        s,
        "<p class=note>The noise is the larger of the same error's peak over the 50 s before \
         the fault and the peak, over the 50 s after it, of the followers of the target's kind \
         that no fault touches then. A response counts when the peak exceeds 1.5× the noise; \
         the recovery is, from the peak on, the first time the error is back inside the noise \
         for 10 s. b̂ shift: mean b̂ over the last 10 s of the fault (or of its first 50 s) \
         minus the 10 s before it.</p>"
    );
    if paper {
        let _ = writeln!(
            s,
            "<p class=note>The paper reports fault peaks ≤ {PAPER_FAULT_PEAK_M} m and λ̂ of \
             USV 2 surge → 0.75 (its Figure 9).</p>"
        );
    }
    if late > 0 {
        let _ = writeln!(
            s,
            "<p class=note>{late} more fault(s) of the scenario fall after the end of the run \
             and never fire.</p>"
        );
    }
}

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0 auto;max-width:1500px;padding:0 24px 48px;color:#1b1b1b;line-height:1.45}
h1{margin:24px 0 4px}h2{margin-top:36px;border-bottom:1px solid #ddd;padding-bottom:4px}
.meta{color:#555;margin:0 0 12px}nav a{margin-right:14px}
table{border-collapse:collapse;font-size:14px;margin:8px 0;display:block;max-width:100%;overflow-x:auto}th,td{border:1px solid #d5d5d5;padding:4px 8px;text-align:right;vertical-align:top}
thead th{background:#f2f2f2}td:nth-child(2),td:nth-child(3){text-align:left}
.kv th{text-align:left;background:#f7f7f7;font-weight:600}.kv td{text-align:left}
.paper{background:#eeeeee;color:#444}.partial{background:#fff4e5;border-left:4px solid #e8a33d;padding:8px 12px}td.vec{white-space:nowrap;font-size:12px;font-family:ui-monospace,monospace}.note{color:#555;font-size:14px}
figure{margin:24px 0}figure img{max-width:100%;height:auto;border:1px solid #e3e3e3}figcaption{font-size:14px;color:#333;max-width:1100px}
pre{background:#f7f7f7;border:1px solid #e3e3e3;padding:12px;white-space:pre-wrap;font-size:13px}
@media (max-width:900px){body{padding:0 10px 32px}table{font-size:13px}th,td{padding:3px 4px}td.vec{white-space:normal;font-size:11px}}";

/// The whole page.
pub(super) fn page(run: &RunData, figures: &[Figure]) -> String {
    let m = &run.metrics;
    let mut s = String::with_capacity(1 << 20);
    let title = format!("Shoal report — {} (run {})", m.scenario, m.run_id);
    let _ = writeln!(
        s,
        "<!doctype html>\n<html lang=en><head><meta charset=utf-8>\
         <meta name=viewport content=\"width=device-width, initial-scale=1\">\
         <title>{}</title><style>{STYLE}</style></head><body>",
        escape(&title)
    );
    let _ = writeln!(s, "<h1>{}</h1>", escape(&title));
    let rate = if m.wall_s > 0.0 {
        format!(" ({:.0} ticks/s)", m.ticks as f64 / m.wall_s)
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "<p class=meta>scenario <b>{}</b> · seed {} · {} engine · dt {} s · {} s = {} ticks in \
         {:.2} s{rate} · shoal {} ({}) · {}, {} cores</p>",
        escape(&m.scenario),
        m.seed,
        escape(&m.engine),
        m.dt_s,
        m.duration_s,
        m.ticks,
        m.wall_s,
        escape(&m.shoal_version),
        escape(&m.git),
        escape(&m.hardware.cpu),
        m.hardware.cores
    );
    s.push_str(
        "<nav><a href=#table2>Table 2</a><a href=#comm>Communication</a><a href=#faults>Faults</a>\
         <a href=#figures>Figures</a><a href=#scenario>Scenario</a><a href=#run>Run</a></nav>\n",
    );
    if !m.complete {
        let _ = writeln!(
            s,
            "<p class=partial><b>Partial run.</b> It stopped at t = {} s of {} s: {}. The tables \
             and figures cover what was recorded up to there.</p>",
            m.t_reached_s,
            m.duration_s,
            escape(m.stopped.as_deref().unwrap_or("stopped early"))
        );
    }
    for u in &run.unreadable {
        let _ = writeln!(
            s,
            "<p class=partial>Not drawn from: {} (the figures go without it).</p>",
            escape(u)
        );
    }
    for n in &m.notes {
        let _ = writeln!(s, "<p class=note>note: {}</p>", escape(n));
    }
    table2(&mut s, m);
    communication(&mut s, m);
    faults(&mut s, m, run);

    s.push_str("<h2 id=figures>Figures</h2>\n");
    let b64 = base64::engine::general_purpose::STANDARD;
    for f in figures {
        let _ = writeln!(
            s,
            "<figure><img width={} alt=\"{}\" src=\"data:image/png;base64,{}\">\
             <figcaption><b>{}</b> {} <span class=note>(vector: figures/{})</span></figcaption></figure>",
            f.width,
            escape(&f.title),
            b64.encode(&f.png),
            escape(&f.title),
            escape(&f.caption),
            escape(&f.svg_name),
        );
    }

    s.push_str("<h2 id=scenario>Scenario (resolved)</h2>\n");
    let _ = writeln!(s, "<pre>{}</pre>", escape(&run.scenario_summary));

    s.push_str("<h2 id=run>Run</h2>\n<table class=kv><tbody>\n");
    let rows: [(&str, String); 8] = [
        ("run id", m.run_id.clone()),
        ("run folder", run.dir.display().to_string()),
        ("engine", m.engine.clone()),
        ("wall time of the tick loop (s)", format!("{:.3}", m.wall_s)),
        (
            "start-up (s)",
            m.startup_s
                .map_or_else(|| "–".to_string(), |s| format!("{s:.3}")),
        ),
        ("trajectory rows", run.trajectory.rows.to_string()),
        (
            "events",
            run.events
                .kinds
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", "),
        ),
        ("trace digest", m.trace_digest.clone()),
    ];
    for (k, v) in rows {
        let _ = writeln!(s, "<tr><th>{k}</th><td>{}</td></tr>", escape(&v));
    }
    s.push_str("</tbody></table>\n</body></html>\n");
    s
}
