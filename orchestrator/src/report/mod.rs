//! `shoal report RUN_DIR`: the paper's Figures 4–9 drawn from a run folder, as
//! `figures/*.png` and `figures/*.svg`, and one self-contained `report.html` with Table 2 beside
//! the paper's, the communication block, the faults and the resolved scenario.
//!
//! Text is drawn by plotters' pure-Rust `ab_glyph` path with a bundled DejaVu Sans
//! (`orchestrator/assets/`), so the report needs no system font libraries. Long series are
//! decimated (min/max per bucket, so spikes survive) to keep big runs fast and the SVGs small.

mod chart;
pub(crate) mod data;
mod figures;
mod html;

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

pub(crate) use data::RunData;
use figures::Ctx;

/// Why a report could not be made. Each is one line naming the file and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The run folder is not a directory.
    #[error("{}: not a run folder (no such directory)", path.display())]
    NotADir {
        /// The folder given.
        path: PathBuf,
    },
    /// A file every run folder holds is not there.
    #[error(
        "{}: missing (a run folder holds metrics.json, scenario.resolved.toml, trajectory.csv and events.csv)",
        path.display()
    )]
    Missing {
        /// The file looked for.
        path: PathBuf,
    },
    /// A file could not be read or written.
    #[error("{}: {err}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        err: std::io::Error,
    },
    /// metrics.json does not parse.
    #[error("{}: {msg}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        msg: String,
    },
    /// The scenario loader's own one-line error (it names the file, line and key).
    #[error("{msg}")]
    Scenario {
        /// That line.
        msg: String,
    },
    /// A line of trajectory.csv or events.csv does not read.
    #[error("{}:{line}: {msg}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Its 1-based line.
        line: usize,
        /// What is wrong with it.
        msg: String,
    },
    /// The bundled font could not be registered with plotters.
    #[error(transparent)]
    Font(#[from] crate::font::FontError),
    /// plotters failed on a figure.
    #[error("{}: drawing failed: {msg}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// plotters' error.
        msg: String,
    },
}

/// What [`write_report`] wrote.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    /// The page, `report.html` in the run folder.
    pub html: PathBuf,
    /// Every PNG and SVG under `figures/`.
    pub figures: Vec<PathBuf>,
}

#[derive(Debug, Clone, Copy)]
enum Fig {
    F4,
    F5,
    F6,
    F7,
    F8,
    F9,
}

struct FigSpec {
    fig: Fig,
    stem: &'static str,
    size: (u32, u32),
    title: &'static str,
    caption: &'static str,
}

const FIGURES: [FigSpec; 6] = [
    FigSpec {
        fig: Fig::F4,
        stem: "fig4_trajectories",
        size: (1800, 1050),
        title: "Figure 4 — trajectories.",
        caption: "Left: 3D tracks (x north, y east, −z up, so AUVs run below the surface). \
                  Right, top: the x–y plane. The leader is red and solid, USVs dashed, AUVs \
                  dotted; black polygons join the followers in slot order at five instants from \
                  the start to the end. Right, bottom: the formation at the end of the run on \
                  equal axes, grey dashes from the leader to each follower.",
    },
    FigSpec {
        fig: Fig::F5,
        stem: "fig5_positions",
        size: (1500, 1150),
        title: "Figure 5 — positions over time.",
        caption: "x, y and −z of every vehicle; dashed grey verticals mark the faults.",
    },
    FigSpec {
        fig: Fig::F6,
        stem: "fig6_kinematics",
        size: (1500, 1150),
        title: "Figure 6 — speed, yaw and pitch.",
        caption: "Speed ‖(u, v, w)‖ of body velocity over ground, unwrapped yaw ψ and the \
                  AUVs' pitch θ. Where the first seconds' transient would flatten the rest, the \
                  axis is scaled to the rest of the run and the panel says so.",
    },
    FigSpec {
        fig: Fig::F7,
        stem: "fig7_error",
        size: (1500, 1250),
        title: "Figure 7 — formation error.",
        caption: "True error ‖p_i − p_0 − h_i‖ of every follower on a log axis (the metrics' \
                  error), USVs and AUVs apart; below, linear zooms on [at − 10 s, at + 40 s] \
                  around each fault (its target drawn thicker).",
    },
    FigSpec {
        fig: Fig::F8,
        stem: "fig8_control_triggers",
        size: (1500, 1300),
        title: "Figure 8 — control inputs and event-triggering intervals.",
        caption: "(a) Commanded τ of every follower per channel (surge, sway, heave for AUVs, \
                  yaw). (b) Time since each follower's previous trigger, at every trigger after \
                  the first (events.csv), on a log axis.",
    },
    FigSpec {
        fig: Fig::F9,
        stem: "fig9_estimators",
        size: (1600, 1150),
        title: "Figure 9 — adaptive fault-tolerant estimators.",
        caption: "(a) λ̂ of each faulted channel and of the channels that stray furthest from 1, \
                  with the true effectiveness dashed where a fault sets it. (b) ‖Ŵ‖ per \
                  follower. (c) ‖b̂‖ per follower. (d) b̂ of each faulted channel, with the true \
                  bias dashed for bias faults.",
    },
];

fn draw<DB>(fig: Fig, ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> chart::DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    match fig {
        Fig::F4 => figures::fig4(ctx, root),
        Fig::F5 => figures::fig5(ctx, root),
        Fig::F6 => figures::fig6(ctx, root),
        Fig::F7 => figures::fig7(ctx, root),
        Fig::F8 => figures::fig8(ctx, root),
        Fig::F9 => figures::fig9(ctx, root),
    }
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Draw {
        path: path.to_path_buf(),
        msg: e.to_string(),
    }
}

/// Read the run folder `run_dir`, write `figures/` and `report.html` into it.
pub fn write_report(run_dir: &Path) -> Result<ReportSummary, ReportError> {
    crate::font::ensure()?;
    let run = RunData::load(run_dir)?;
    let mut ctx = Ctx::new(&run);

    let fig_dir = run_dir.join("figures");
    std::fs::create_dir_all(&fig_dir).map_err(|err| ReportError::Io {
        path: fig_dir.clone(),
        err,
    })?;
    let mut written = Vec::new();
    let mut page_figures = Vec::new();
    for spec in &FIGURES {
        let png = fig_dir.join(format!("{}.png", spec.stem));
        {
            ctx.bitmap = true;
            let root = BitMapBackend::new(&png, spec.size).into_drawing_area();
            draw(spec.fig, &ctx, &root).map_err(|e| draw_err(&png, e))?;
            root.present().map_err(|e| draw_err(&png, e))?;
        }
        let svg = fig_dir.join(format!("{}.svg", spec.stem));
        {
            ctx.bitmap = false;
            let root = SVGBackend::new(&svg, spec.size).into_drawing_area();
            draw(spec.fig, &ctx, &root).map_err(|e| draw_err(&svg, e))?;
            root.present().map_err(|e| draw_err(&svg, e))?;
        }
        let bytes = std::fs::read(&png).map_err(|err| ReportError::Io {
            path: png.clone(),
            err,
        })?;
        page_figures.push(html::Figure {
            title: spec.title.to_string(),
            caption: spec.caption.to_string(),
            png: bytes,
            svg_name: format!("{}.svg", spec.stem),
            width: spec.size.0,
        });
        written.push(png);
        written.push(svg);
    }

    let html_path = run_dir.join("report.html");
    std::fs::write(&html_path, html::page(&run, &page_figures)).map_err(|err| ReportError::Io {
        path: html_path.clone(),
        err,
    })?;
    Ok(ReportSummary {
        html: html_path,
        figures: written,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::OnceLock;

    use crate::metrics::{Communication, FaultMetrics, FollowerMetrics, Hardware, Metrics};
    use crate::scenario::Scenario;

    const TRAJECTORY_HEADER: &str = "t,id,x,y,z,phi,theta,psi,u,v,w,p,q,r,\
tau_X,tau_Y,tau_Z,tau_K,tau_M,tau_N,tauact_X,tauact_Y,tauact_Z,tauact_K,tauact_M,tauact_N,\
err_m,sigma,lambda_X,lambda_Y,lambda_Z,lambda_K,lambda_M,lambda_N,w_hat_norm,\
bhat_X,bhat_Y,bhat_Z,bhat_K,bhat_M,bhat_N";

    /// A run folder in docs/design.md §7's formats, made without running an engine (so these tests do
    /// not depend on one): the paper scenario cut to 30 s with both paper faults moved inside,
    /// a leader on its sine, followers converging onto their slots, a few triggers.
    fn write_fixture(dir: &Path) {
        let mut sc = Scenario::paper().unwrap_or_else(|e| panic!("{e}"));
        sc.clip_duration(30.0).unwrap_or_else(|e| panic!("{e}"));
        sc.faults.clear();
        sc.merge_faults_str(
            "[[fault]]\nat_s = 10.0\ntarget = 2\nkind = \"effectiveness\"\nchannel = \"surge\"\n\
             value = 0.75\n[[fault]]\nat_s = 20.0\ntarget = 4\nkind = \"bias\"\n\
             channel = \"yaw\"\nvalue = 5.0\n",
            "faults.toml",
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let write = |name: &str, text: String| {
            std::fs::write(dir.join(name), text).unwrap_or_else(|e| panic!("{name}: {e}"));
        };
        write("scenario.resolved.toml", sc.to_resolved_toml());

        let mut traj = format!("{TRAJECTORY_HEADER}\n");
        let mut events = "t,kind,node,from,to,seq,sent_t,arrival_t,value,detail\n".to_string();
        let cells = |v: &[Option<f64>]| -> String {
            v.iter()
                .map(|c| c.map_or(String::new(), |x| format!("{x}")))
                .collect::<Vec<_>>()
                .join(",")
        };
        for k in (0..=3000u64).step_by(10) {
            let t = k as f64 * 0.01;
            let (x0, y0) = (3.0 * t, 20.0 * (0.1 * t).sin());
            let psi0 = (2.0 * (0.1 * t).cos()).atan2(3.0);
            let mut lead = vec![
                Some(x0),
                Some(y0),
                Some(0.0),
                Some(0.0),
                Some(0.0),
                Some(psi0),
            ];
            lead.extend([
                Some(3.0),
                Some(0.0),
                Some(0.0),
                Some(0.0),
                Some(0.0),
                Some(0.0),
            ]);
            lead.extend(std::iter::repeat_n(None, 27));
            traj.push_str(&format!("{t:.6},0,{}\n", cells(&lead)));
            for v in &sc.vehicles {
                let h = v.offset_ned_m.unwrap_or_default();
                let auv = v.kind.dof() == 6;
                let e = 5.0 * (-t).exp() + 0.001 * (1.0 + (t + v.id as f64).sin().abs());
                let has = |i: usize| auv || [0, 1, 5].contains(&i);
                let per = |f: &dyn Fn(usize) -> f64| -> Vec<Option<f64>> {
                    (0..6).map(|i| has(i).then(|| f(i))).collect()
                };
                let mut row = vec![
                    Some(x0 + h[0] + e),
                    Some(y0 + h[1]),
                    Some(if auv { h[2] + 0.1 * e } else { 0.0 }),
                    Some(0.0),
                    Some(if auv { -2e-5 * (0.2 * t).sin() } else { 0.0 }),
                    Some(psi0),
                    Some(3.0 + e),
                    Some(0.01),
                    Some(0.0),
                    Some(0.0),
                    Some(0.0),
                    Some(0.01),
                ];
                let tau = per(&|i| (100.0 + 2000.0 * (-t).exp()) / (1.0 + i as f64));
                row.extend(tau.iter().copied());
                row.extend(tau.iter().copied());
                row.extend([Some(e), Some(10.0)]);
                let faulted = v.id == 2 && t >= 10.0;
                row.extend(per(&|i| if faulted && i == 0 { 0.9 } else { 1.0 }));
                row.push(Some((-t / 10.0).exp()));
                let biased = v.id == 4 && t >= 20.0;
                row.extend(per(&|i| {
                    if biased && i == 5 {
                        4.8
                    } else {
                        10.0 / (1.0 + i as f64)
                    }
                }));
                traj.push_str(&format!("{t:.6},{},{}\n", v.id, cells(&row)));
                // Triggers thin out as the error settles.
                if k == 0 || (k % (100 * v.id as u64) == 0 && t < 12.0) {
                    events.push_str(&format!(
                        "{t:.6},trigger,{},,,{},{t},,0.5,\n",
                        v.id,
                        k / 100
                    ));
                }
            }
            if k == 1000 {
                events.push_str("10.000000,fault_start,2,,,,,,0.75,effectiveness surge\n");
            }
            if k == 2000 {
                events.push_str("20.000000,fault_start,4,,,,,,5,bias yaw\n");
            }
            events.push_str(&format!("{t:.6},topology,,,,,,,20,attempts=1\n"));
            events.push_str(&format!("{t:.6},delivery,1,0,1,{k},{t},{t},,\n"));
        }
        write("trajectory.csv", traj);
        write("events.csv", events);

        let followers = sc
            .vehicles
            .iter()
            .map(|v| FollowerMetrics {
                id: v.id,
                name: v.name.clone(),
                kind: v.kind.name().to_string(),
                rmse_m: Some(0.0015),
                mae_m: Some(0.0014),
                max_error_m: Some(0.002),
                triggers: 3,
                mean_trigger_interval_s: Some(10.0),
                min_trigger_interval_s: Some(1.0),
                samples_lost: 0,
                lambda_hat_final: vec![1.0; v.kind.dof()],
                bhat_final: vec![1.0; v.kind.dof()],
                tau_peak: vec![2100.0; v.kind.dof()],
                bhat_peak: vec![40.0; v.kind.dof()],
                saturated_s: None,
                crashed_at_s: None,
            })
            .collect();
        let fault = |at_s: f64, target: u32, kind: &str, channel: &str, value: f64| FaultMetrics {
            at_s,
            until_s: None,
            target: Some(target),
            link: None,
            kind: kind.into(),
            channel: Some(channel.into()),
            value: Some(value),
            peak_error_m: Some(0.003),
            noise_m: Some(0.001),
            response: Some(true),
            bhat_shift: Some(-5.2),
            lambda_hat_after: Some(0.9),
            recovery_s: Some(2.5),
        };
        let metrics = Metrics {
            schema: 3,
            complete: true,
            t_reached_s: 800.0,
            stopped: None,
            run_id: "fixture".into(),
            shoal_version: "0.0.0".into(),
            git: "test".into(),
            hardware: Hardware {
                cpu: "test cpu".into(),
                cores: 2,
                usable_cores: 2,
                kernel: "Linux test".into(),
                virtualized: false,
                hypervisor: None,
                memory_gib: None,
            },
            scenario: "paper".into(),
            engine: "inline".into(),
            seed: 1,
            dt_s: 0.01,
            duration_s: 30.0,
            ticks: 3000,
            wall_s: 0.05,
            startup_s: Some(0.001),
            window_s: [0.0, 30.0],
            followers,
            faults: vec![
                fault(10.0, 2, "effectiveness", "surge", 0.75),
                fault(20.0, 4, "bias", "yaw", 5.0),
            ],
            wakeups: None,
            notes: Vec::new(),
            feasibility: Vec::new(),
            communication: Communication {
                follower_triggers: 15,
                leader_samples_sent: 300,
                deliveries: 301,
                lost: 0,
                periodic_baseline: 1500,
                reduction: Some(0.99),
                topology_switches: 301,
                topology_redraws: 0,
                assumption1_violations: 0,
            },
            trace_digest: "0".repeat(64),
            channel_digest: None,
        };
        write(
            "metrics.json",
            serde_json::to_string_pretty(&metrics).unwrap_or_else(|e| panic!("{e}")),
        );
    }

    /// The fixture run folder, made once per test process.
    fn fixture() -> &'static Path {
        static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
        DIR.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
            write_fixture(dir.path());
            dir
        })
        .path()
    }

    /// A copy of the fixture's four files, to spoil one of them.
    fn copy() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        for f in [
            "metrics.json",
            "scenario.resolved.toml",
            "trajectory.csv",
            "events.csv",
        ] {
            std::fs::copy(fixture().join(f), dir.path().join(f))
                .unwrap_or_else(|e| panic!("{f}: {e}"));
        }
        dir
    }

    fn error_of(dir: &Path) -> String {
        match write_report(dir) {
            Ok(s) => panic!("expected an error, wrote {s:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_run_folder_gets_every_figure_and_a_self_contained_page() {
        let dir = copy();
        let summary = write_report(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(summary.figures.len(), 12);
        for f in &summary.figures {
            let bytes = std::fs::read(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            assert!(
                bytes.len() > 10_000,
                "{} is {} bytes",
                f.display(),
                bytes.len()
            );
            if f.extension().is_some_and(|e| e == "png") {
                assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
            } else {
                let text = String::from_utf8_lossy(&bytes);
                assert!(
                    text.contains("<svg") && text.contains("Figure"),
                    "{}",
                    f.display()
                );
            }
        }
        for stem in ["fig4", "fig5", "fig6", "fig7", "fig8", "fig9"] {
            assert!(
                summary
                    .figures
                    .iter()
                    .any(|f| f.to_string_lossy().contains(stem)),
                "{stem}"
            );
        }

        let html = std::fs::read_to_string(&summary.html).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 6);
        // Self-contained: nothing fetched from anywhere.
        for bad in ["src=\"http", "href=\"http", "<link", "<script", "url("] {
            assert!(!html.contains(bad), "report.html contains {bad}");
        }
        // The embedded image is the PNG on disk.
        let png = std::fs::read(dir.path().join("figures/fig7_error.png"))
            .unwrap_or_else(|e| panic!("{e}"));
        let b64 = base64::engine::general_purpose::STANDARD;
        assert!(html.contains(&base64::Engine::encode(&b64, &png)));
        // Table 2 beside the paper's (the paper scenario with its five followers).
        for s in [
            "Table 2",
            "class=paper>0.09<",
            "class=paper>0.14<",
            "class=paper>34<",
            "class=paper>23.5<",
            "paper ≈ 99.6 %",
            "USV 2",
            "AUV 5",
        ] {
            assert!(html.contains(s), "report.html lacks {s:?}");
        }
        // Faults with their metrics, the communication block, the scenario.
        for s in [
            "effectiveness",
            "bias",
            "peak error",
            "recovery",
            "communication reduction",
            "sample copies delivered",
            "scenario &quot;paper&quot;, seed 1",
            "leader     sine",
            "trigger    dynamic (hold formation)",
            "trace digest",
        ] {
            assert!(html.contains(s), "report.html lacks {s:?}");
        }
    }

    #[test]
    fn no_paper_column_for_another_scenario() {
        let dir = copy();
        let path = dir.path().join("metrics.json");
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
        let text = text.replacen("\"scenario\": \"paper\"", "\"scenario\": \"mine\"", 1);
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
        let summary = write_report(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        let html = std::fs::read_to_string(&summary.html).unwrap_or_else(|e| panic!("{e}"));
        assert!(!html.contains("class=paper"), "no paper column");
        assert!(!html.contains("paper ≈"), "no paper reduction");
    }

    #[test]
    fn missing_and_garbled_files_are_one_line_errors_naming_the_file() {
        let check = |e: String, needles: &[&str]| {
            assert!(!e.contains('\n'), "one line: {e}");
            for n in needles {
                assert!(e.contains(n), "{e:?} lacks {n:?}");
            }
        };
        check(
            error_of(Path::new("/no/such/run")),
            &["/no/such/run", "not a run folder"],
        );
        for f in [
            "metrics.json",
            "scenario.resolved.toml",
            "trajectory.csv",
            "events.csv",
        ] {
            let dir = copy();
            std::fs::remove_file(dir.path().join(f)).unwrap_or_else(|e| panic!("{e}"));
            check(error_of(dir.path()), &[f, "missing"]);
        }
        let spoil = |file: &str, edit: &dyn Fn(String) -> String, needles: &[&str]| {
            let dir = copy();
            let path = dir.path().join(file);
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
            std::fs::write(&path, edit(text)).unwrap_or_else(|e| panic!("{e}"));
            check(error_of(dir.path()), needles);
        };
        spoil(
            "metrics.json",
            &|_| "{\"schema\": 1,".into(),
            &["metrics.json", "line 1"],
        );
        spoil("metrics.json", &|_| String::new(), &["metrics.json"]);
        spoil(
            "scenario.resolved.toml",
            &|t| t.replace("seed = 1", "seed = \"one\""),
            &["scenario.resolved.toml", "seed"],
        );
        spoil(
            "trajectory.csv",
            &|_| String::new(),
            &["trajectory.csv:1", "empty"],
        );
        spoil(
            "trajectory.csv",
            &|t| t.replacen(",err_m,", ",error,", 1),
            &["trajectory.csv:1", "no column `err_m`"],
        );
        spoil(
            "trajectory.csv",
            &|t| {
                let mut lines: Vec<String> = t.lines().map(String::from).collect();
                lines[3] = lines[3].replacen(",0,", ",zero,", 1);
                lines.join("\n")
            },
            &["trajectory.csv:4", "is not a number"],
        );
        spoil(
            "trajectory.csv",
            &|t| {
                let mut lines: Vec<String> = t.lines().map(String::from).collect();
                lines[5].truncate(20);
                lines.join("\n")
            },
            &["trajectory.csv:6", "cells"],
        );
        spoil(
            "trajectory.csv",
            &|t| {
                let mut lines: Vec<String> = t.lines().map(String::from).collect();
                lines[2] = lines[2].replacen(",1,", ",-1,", 1);
                lines.join("\n")
            },
            &["trajectory.csv:3", "not a node id"],
        );
        spoil(
            "trajectory.csv",
            &|t| t.lines().next().unwrap_or_default().to_string(),
            &["trajectory.csv", "no rows"],
        );
        spoil("events.csv", &|_| String::new(), &["events.csv:1", "empty"]);
        spoil(
            "events.csv",
            &|t| t.replacen("0.000000,trigger,1,", "0.000000,trigger,x,", 1),
            &["events.csv:", "node \"x\""],
        );
        spoil(
            "events.csv",
            &|_| "a,b\n".into(),
            &["events.csv:1", "header"],
        );
    }

    #[test]
    fn the_bundled_font_is_registered_and_lays_out_greek() {
        crate::font::ensure().unwrap_or_else(|e| panic!("{e}"));
        let f = FontDesc::new(
            FontFamily::Name(crate::font::FAMILY),
            20.0,
            FontStyle::Normal,
        );
        let (w, h) = f.box_size("λ ψ θ ‖Ŵ‖").unwrap_or_else(|e| panic!("{e}"));
        assert!(w > 40 && h > 10, "{w}×{h}");
    }

    /// Render the run folder named by `SHOAL_REPORT_DIR` (for looking at real runs):
    /// `SHOAL_REPORT_DIR=/tmp/run cargo test --release -p shoal-orchestrator --lib render_env -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn render_env() {
        let Some(dir) = std::env::var_os("SHOAL_REPORT_DIR") else {
            eprintln!("SHOAL_REPORT_DIR is not set");
            return;
        };
        match write_report(Path::new(&dir)) {
            Ok(s) => eprintln!("{s:?}"),
            Err(e) => panic!("{e}"),
        }
    }
}
