//! The figures and Markdown tables of `BENCHMARKS.md`, drawn from the benches' JSON documents
//! (`shoal bench lockstep --plot DIR [--from lockstep.json] [--comm comm.json …] [--channel
//! channel.json]`): every figure as PNG and SVG, the tables printed as Markdown.
//!
//! * `bench-comm-latency`: one-hop p50 latency against payload size, byte payloads, one column
//!   per placement (unpinned, same core, cross core: whichever the documents hold), handed over
//!   untouched (top) and written in full (bottom).
//! * `bench-lockstep-ticks`: ticks/s against the number of followers, both engines (medians,
//!   every repeat as a dot), the paper scenario marked apart, real time as a reference.
//! * `bench-lockstep-breakdown`: where a tick goes (mean latency, critical-path compute and
//!   overhead per tick) and the per-tick latency percentiles, against the number of followers.
//!
//! Everything reads the documents as plain JSON, so a saved document of an older run plots as
//! long as it has the fields used here. Text uses the DejaVu Sans bundled in
//! `orchestrator/assets/` (no system fonts).

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use serde_json::Value;

use super::human_bytes;
use super::lockstep::LockstepReport;

type DrawResult = std::result::Result<(), Box<dyn std::error::Error + Send + Sync>>;

const FONT: &str = shoal_orchestrator::font::FAMILY;

fn ensure_font() -> Result<()> {
    shoal_orchestrator::font::ensure().map_err(|e| anyhow!(e))
}

fn font(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().color(&BLACK)
}

/// Draw one figure twice, as `DIR/STEM.png` and `DIR/STEM.svg` (the body is generic over the
/// backend, so it is expanded once per backend); evaluates to the two paths.
macro_rules! figure {
    ($dir:expr, $stem:expr, $size:expr, |$root:ident| $body:expr) => {{
        let png = $dir.join(format!("{}.png", $stem));
        {
            let $root = BitMapBackend::new(&png, $size).into_drawing_area();
            $root
                .fill(&WHITE)
                .map_err(|e| anyhow!("{}: {e}", png.display()))?;
            let drawn: DrawResult = $body;
            drawn.map_err(|e| anyhow!("{}: {e}", png.display()))?;
            $root
                .present()
                .map_err(|e| anyhow!("{}: {e}", png.display()))?;
        }
        let svg = $dir.join(format!("{}.svg", $stem));
        {
            let $root = SVGBackend::new(&svg, $size).into_drawing_area();
            $root
                .fill(&WHITE)
                .map_err(|e| anyhow!("{}: {e}", svg.display()))?;
            let drawn: DrawResult = $body;
            drawn.map_err(|e| anyhow!("{}: {e}", svg.display()))?;
            $root
                .present()
                .map_err(|e| anyhow!("{}: {e}", svg.display()))?;
        }
        vec![png.display().to_string(), svg.display().to_string()]
    }};
}

/// Read a JSON document a bench wrote (`--json`), checking its `bench` field.
pub(crate) fn read_doc(path: &Path, bench: &str) -> Result<Value> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let v: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a JSON document", path.display()))?;
    let got = v["bench"].as_str().unwrap_or("");
    if got != bench {
        bail!(
            "{}: a `shoal bench {bench} --json` document was expected (its bench is {got:?})",
            path.display()
        );
    }
    if !v["results"].is_array() {
        bail!("{}: no results array", path.display());
    }
    Ok(v)
}

/// `--plot DIR --from FILE`: figures and tables from saved documents.
pub(crate) fn from_files(
    dir: &Path,
    lockstep: &Path,
    comm: &[PathBuf],
    channel: Option<&Path>,
) -> Result<String> {
    let l = read_doc(lockstep, "lockstep")?;
    let c: Vec<Value> = comm
        .iter()
        .map(|p| read_doc(p, "comm"))
        .collect::<Result<_>>()?;
    let ch = channel.map(|p| read_doc(p, "channel")).transpose()?;
    render(dir, &l, &c, ch.as_ref())
}

/// `--plot DIR` after a measurement: figures and tables of `report` (plus saved documents).
pub(crate) fn draw(
    dir: &Path,
    report: &LockstepReport,
    comm: &[PathBuf],
    channel: Option<&Path>,
) -> Result<String> {
    let l = serde_json::to_value(report).context("encoding the lockstep document")?;
    let c: Vec<Value> = comm
        .iter()
        .map(|p| read_doc(p, "comm"))
        .collect::<Result<_>>()?;
    let ch = channel.map(|p| read_doc(p, "channel")).transpose()?;
    render(dir, &l, &c, ch.as_ref())
}

fn render(dir: &Path, lockstep: &Value, comm: &[Value], channel: Option<&Value>) -> Result<String> {
    ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let mut md = String::new();
    let mut wrote = Vec::new();
    let ls = Lockstep::from_value(lockstep)?;
    wrote.extend(figure!(dir, "bench-lockstep-ticks", (1500, 950), |root| {
        draw_ticks(&root, &ls)
    }));
    wrote.extend(figure!(
        dir,
        "bench-lockstep-breakdown",
        (1800, 800),
        |root| { draw_breakdown(&root, &ls) }
    ));
    md.push_str(&lockstep_tables(lockstep, &ls));
    if !comm.is_empty() {
        let rows = comm_rows(comm);
        if rows.is_empty() {
            bail!("the comm documents hold no byte-payload rows");
        }
        wrote.extend(figure!(dir, "bench-comm-latency", (1900, 1150), |root| {
            draw_comm(&root, &rows)
        }));
        md.push_str(&comm_tables(comm, &rows));
    }
    if let Some(ch) = channel {
        md.push_str(&channel_table(ch));
    }
    let _ = writeln!(md, "<!-- figures written: {} -->", wrote.join(", "));
    Ok(md)
}

// ---------------------------------------------------------------------------------------------
// Data

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or(f64::NAN)
}

fn text<'a>(v: &'a Value, key: &str) -> &'a str {
    v[key].as_str().unwrap_or("")
}

/// One engine at one size.
#[derive(Debug, Clone)]
struct Point {
    followers: f64,
    ticks: u64,
    ticks_per_s: f64,
    runs: Vec<f64>,
    ratio: f64,
    p50: f64,
    p99: f64,
    p999: f64,
    mean: f64,
    compute: f64,
    critical: f64,
    overhead: f64,
}

impl Point {
    fn from_value(r: &Value) -> Self {
        Point {
            followers: num(r, "followers"),
            ticks: r["ticks"].as_u64().unwrap_or(0),
            ticks_per_s: num(r, "ticks_per_s"),
            runs: r["ticks_per_s_runs"]
                .as_array()
                .map(|a| a.iter().filter_map(Value::as_f64).collect())
                .unwrap_or_default(),
            ratio: num(r, "ratio_to_inline"),
            p50: num(r, "p50_us"),
            p99: num(r, "p99_us"),
            p999: num(r, "p999_us"),
            mean: num(r, "mean_us"),
            compute: num(r, "compute_us_per_tick"),
            critical: num(r, "critical_path_us_per_tick"),
            overhead: num(r, "overhead_us_per_tick"),
        }
    }
}

struct Lockstep {
    /// Generated swarms, by size.
    inline: Vec<Point>,
    processes: Vec<Point>,
    /// The paper scenario's rows (inline, processes).
    paper: Option<(Point, Point)>,
    subtitle: String,
}

fn hardware_line(doc: &Value) -> String {
    let h = &doc["hardware"];
    format!(
        "{} × {}{}",
        h["cores"].as_u64().unwrap_or(0),
        text(h, "cpu"),
        if h["virtualized"].as_bool().unwrap_or(false) {
            format!(
                ", virtualized ({})",
                h["hypervisor"].as_str().unwrap_or("unknown hypervisor")
            )
        } else {
            String::new()
        }
    )
}

impl Lockstep {
    /// The swarm sizes, for the x axis ticks.
    fn sizes(&self) -> Vec<f64> {
        self.processes.iter().map(|p| p.followers).collect()
    }

    fn from_value(doc: &Value) -> Result<Self> {
        let results = doc["results"]
            .as_array()
            .ok_or_else(|| anyhow!("lockstep document: no results"))?;
        let pick = |engine: &str, paper: bool| -> Vec<Point> {
            let mut v: Vec<Point> = results
                .iter()
                .filter(|r| {
                    text(r, "engine") == engine && (text(r, "scenario") == "paper") == paper
                })
                .map(Point::from_value)
                .collect();
            v.sort_by(|a, b| a.followers.total_cmp(&b.followers));
            v
        };
        let inline = pick("inline", false);
        let processes = pick("processes", false);
        if inline.is_empty() || processes.is_empty() {
            bail!("lockstep document: no generated-swarm rows for both engines");
        }
        let paper = match (pick("inline", true).pop(), pick("processes", true).pop()) {
            (Some(i), Some(p)) => Some((i, p)),
            _ => None,
        };
        let load = &doc["settings"]["load"];
        let subtitle = format!(
            "{}; {} repeat(s), medians; other users' load {:.2} CPUs on average",
            hardware_line(doc),
            doc["settings"]["repeats"].as_u64().unwrap_or(1),
            num(load, "others_busy_cpus")
        );
        Ok(Lockstep {
            inline,
            processes,
            paper,
            subtitle,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Drawing helpers

const BLUE_: RGBColor = RGBColor(31, 119, 180);
const ORANGE_: RGBColor = RGBColor(255, 127, 14);
const GREEN_: RGBColor = RGBColor(44, 160, 44);
const RED_: RGBColor = RGBColor(214, 39, 40);
const PURPLE_: RGBColor = RGBColor(148, 103, 189);
const GREY_: RGBColor = RGBColor(110, 110, 110);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Marker {
    Circle,
    Square,
    Triangle,
    Cross,
}

#[derive(Debug, Clone, Copy)]
struct Style {
    color: RGBColor,
    dash: Dash,
    marker: Marker,
    width: u32,
}

/// The outline of a marker of radius `r` around (cx, cy), in pixels: every marker is a polygon,
/// so that markers of every shape have one element type.
fn marker_pts(m: Marker, cx: i32, cy: i32, r: i32) -> Vec<(i32, i32)> {
    let r = r as f64;
    let pts: Vec<(f64, f64)> = match m {
        Marker::Circle => (0..12)
            .map(|i| {
                let a = i as f64 * std::f64::consts::PI / 6.0;
                (r * a.cos(), r * a.sin())
            })
            .collect(),
        Marker::Square => {
            let h = r * 0.85;
            vec![(-h, -h), (h, -h), (h, h), (-h, h)]
        }
        Marker::Triangle => {
            let h = r * 1.25;
            vec![(0.0, -h), (h * 0.95, h * 0.6), (-h * 0.95, h * 0.6)]
        }
        Marker::Cross => {
            let w = r / 3.0;
            let plus = [
                (-w, -r),
                (w, -r),
                (w, -w),
                (r, -w),
                (r, w),
                (w, w),
                (w, r),
                (-w, r),
                (-w, w),
                (-r, w),
                (-r, -w),
                (-w, -w),
            ];
            let c = std::f64::consts::FRAC_1_SQRT_2;
            plus.iter()
                .map(|&(x, y)| (c * (x - y), c * (x + y)))
                .collect()
        }
    };
    pts.iter()
        .map(|&(x, y)| (cx + x.round() as i32, cy + y.round() as i32))
        .collect()
}

/// Dash and gap lengths (px) of a dash style.
fn dash_pattern(d: Dash) -> (u32, u32) {
    match d {
        Dash::Solid => (1000, 1),
        Dash::Dashed => (12, 7),
        Dash::Dotted => (3, 5),
    }
}

/// The legend swatch of a style at backend pixel (x, y): a 36-px stroke dashed as the line,
/// with its marker in the middle.
macro_rules! swatch {
    ($x:expr, $y:expr, $st:expr) => {{
        let st: Style = $st;
        let (size, gap) = dash_pattern(st.dash);
        EmptyElement::at(($x, $y))
            + DashedPathElement::new(
                vec![(0, 0), (36, 0)],
                size,
                gap,
                st.color.stroke_width(st.width),
            )
            + Polygon::new(marker_pts(st.marker, 18, 0, 6), st.color.filled())
    }};
}

/// A polyline with markers on a log–log or lin–log chart; `label` goes into the legend.
fn line<'c, DB, X, Y>(
    chart: &mut ChartContext<'c, DB, Cartesian2d<X, Y>>,
    points: &[(f64, f64)],
    st: Style,
    label: Option<&str>,
) -> DrawResult
where
    DB: DrawingBackend + 'c,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && *y > 0.0)
        .collect();
    if pts.is_empty() {
        return Ok(());
    }
    let shape = st.color.stroke_width(st.width);
    if st.dash == Dash::Solid {
        chart.draw_series(LineSeries::new(pts.clone(), shape))?;
    } else {
        let (size, gap) = dash_pattern(st.dash);
        chart.draw_series(DashedLineSeries::new(pts.clone(), size, gap, shape))?;
    }
    draw_markers(chart, &pts, st, 6)?;
    if let Some(label) = label {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(label.to_string())
            .legend(move |(x, y)| swatch!(x, y, st));
    }
    Ok(())
}

fn draw_markers<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    pts: &[(f64, f64)],
    st: Style,
    size: i32,
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let c = st.color;
    let m = st.marker;
    chart.draw_series(pts.iter().map(move |&p| {
        EmptyElement::at(p) + Polygon::new(marker_pts(m, 0, 0, size), c.filled())
    }))?;
    Ok(())
}

/// Log-scale bounds around positive values, padded by a factor.
fn log_bounds(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (1.0, 10.0);
    }
    (lo / pad, hi * pad)
}

/// "1", "10", "100", "1 k", "10 k", "1 M" … for log axes.
fn si(v: f64) -> String {
    let a = v.abs();
    let (x, unit) = if a >= 1e6 {
        (v / 1e6, " M")
    } else if a >= 1e3 {
        (v / 1e3, " k")
    } else {
        (v, "")
    };
    let s = if (x - x.round()).abs() < 1e-6 || x.abs() >= 10.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.1}")
    };
    format!("{s}{unit}")
}

/// The figure's title and subtitle in a band at the top of `root`; the area below it.
fn titled<DB>(
    root: &DrawingArea<DB, Shift>,
    heading: &str,
    subtitle: &str,
) -> std::result::Result<DrawingArea<DB, Shift>, Box<dyn std::error::Error + Send + Sync>>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (title, body) = root.split_vertically(70);
    title.draw(&Text::new(heading, (20, 8), font(28)))?;
    title.draw(&Text::new(
        subtitle.to_string(),
        (20, 42),
        font(18).color(&GREY_),
    ))?;
    Ok(body)
}

/// Every run of both engines as dots, their medians as lines, and the process engine's ratio
/// to the inline engine beside each of its points.
fn draw_engines<'c, DB, X, Y>(
    chart: &mut ChartContext<'c, DB, Cartesian2d<X, Y>>,
    ls: &Lockstep,
) -> DrawResult
where
    DB: DrawingBackend + 'c,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let inline_st = Style {
        color: BLUE_,
        dash: Dash::Solid,
        marker: Marker::Circle,
        width: 3,
    };
    let proc_st = Style {
        color: ORANGE_,
        dash: Dash::Solid,
        marker: Marker::Square,
        width: 3,
    };
    for (pts, st, label) in [
        (
            &ls.inline,
            inline_st,
            "inline engine (one thread + recorder thread)",
        ),
        (
            &ls.processes,
            proc_st,
            "process engine (one process per vehicle, iceoryx2)",
        ),
    ] {
        let runs: Vec<(f64, f64)> = pts
            .iter()
            .flat_map(|p| p.runs.iter().map(move |&r| (p.followers, r)))
            .collect();
        chart.draw_series(
            runs.iter()
                .map(|&p| Circle::new(p, 3, st.color.mix(0.45).filled())),
        )?;
        let med: Vec<(f64, f64)> = pts.iter().map(|p| (p.followers, p.ticks_per_s)).collect();
        line(chart, &med, st, Some(label))?;
    }
    for p in &ls.processes {
        chart.draw_series(std::iter::once(Text::new(
            format!("×{:.2}", p.ratio),
            (p.followers * 1.06, p.ticks_per_s / 1.55),
            font(17).color(&ORANGE_.mix(0.95)),
        )))?;
    }
    Ok(())
}

/// The paper scenario's two speeds, beside the generated swarm of its size, with their legend.
fn draw_paper<'c, DB, X, Y>(
    chart: &mut ChartContext<'c, DB, Cartesian2d<X, Y>>,
    ls: &Lockstep,
) -> DrawResult
where
    DB: DrawingBackend + 'c,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    if let Some((i, p)) = &ls.paper {
        for (pt, color) in [(i, BLUE_), (p, ORANGE_)] {
            let st = Style {
                color,
                dash: Dash::Solid,
                marker: Marker::Triangle,
                width: 2,
            };
            // Beside the generated swarm of the same size.
            draw_markers(chart, &[(pt.followers * 1.1, pt.ticks_per_s)], st, 8)?;
        }
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(format!(
                "paper scenario ({} followers, {} ticks): inline {} / processes {} ticks/s",
                i.followers,
                i.ticks,
                si(i.ticks_per_s),
                si(p.ticks_per_s)
            ))
            .legend(|(x, y)| {
                EmptyElement::at((x, y))
                    + Polygon::new(marker_pts(Marker::Triangle, 18, 0, 8), BLACK.filled())
            });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// bench-lockstep-ticks

fn draw_ticks<DB>(root: &DrawingArea<DB, Shift>, ls: &Lockstep) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let body = titled(
        root,
        "Lockstep speed against swarm size: process engine vs inline engine",
        &ls.subtitle,
    )?;
    let all = ls
        .inline
        .iter()
        .chain(&ls.processes)
        .flat_map(|p| p.runs.iter().copied().chain([p.ticks_per_s]));
    let (ylo, yhi) = log_bounds(all.chain([100.0]), 1.6);
    // Head room for the legend.
    let yhi = yhi * 3.0;
    let xmax = ls.processes.iter().map(|p| p.followers).fold(1.0, f64::max) * 1.35;
    let mut chart = ChartBuilder::on(&body)
        .margin(20)
        .margin_right(40)
        .x_label_area_size(60)
        .y_label_area_size(100)
        .build_cartesian_2d(
            (0.8f64..xmax).log_scale().with_key_points(ls.sizes()),
            (ylo..yhi).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("followers (agents = followers + leader; processes = agents + plant + channel + orchestrator)")
        .y_desc("ticks per second (wall clock)")
        .axis_desc_style(font(20))
        .label_style(font(18))
        .x_label_formatter(&|v| si(*v))
        .y_label_formatter(&|v| si(*v))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.12))
        .draw()?;
    // Real time: dt = 0.01 s, so 100 ticks/s.
    chart
        .draw_series(DashedLineSeries::new(
            vec![(0.8, 100.0), (xmax, 100.0)],
            10,
            8,
            GREY_.stroke_width(2),
        ))?
        .label("real time (100 ticks/s at dt = 0.01 s)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 36, y)], GREY_.stroke_width(2)));
    draw_engines(&mut chart, ls)?;
    draw_paper(&mut chart, ls)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(font(18))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .margin(12)
        .legend_area_size(50)
        .draw()?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// bench-lockstep-breakdown

/// A labelled polyline: (label, points, style).
type Series = (String, Vec<(f64, f64)>, Style);

fn draw_breakdown<DB>(root: &DrawingArea<DB, Shift>, ls: &Lockstep) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let body = titled(
        root,
        "Where a tick goes, and how its latency spreads",
        &ls.subtitle,
    )?;
    let (left, right) = body.split_horizontally(900);
    let xmax = ls.processes.iter().map(|p| p.followers).fold(1.0, f64::max) * 1.35;

    let series = breakdown_series(ls);
    log_panel(&left, "mean per tick", "µs per tick", ls, xmax, &series)?;

    let pct = percentile_series(ls);
    log_panel(&right, "per-tick latency percentiles", "µs", ls, xmax, &pct)
}

/// The left panel of the breakdown: the mean tick latency of both engines and, for the process
/// engine, what it is made of.
fn breakdown_series(ls: &Lockstep) -> Vec<Series> {
    vec![
        (
            "process engine: mean tick latency".to_string(),
            ls.processes.iter().map(|p| (p.followers, p.mean)).collect(),
            Style {
                color: ORANGE_,
                dash: Dash::Solid,
                marker: Marker::Square,
                width: 3,
            },
        ),
        (
            "   of which lockstep overhead (latency − critical path)".to_string(),
            ls.processes
                .iter()
                .map(|p| (p.followers, p.overhead))
                .collect(),
            Style {
                color: RED_,
                dash: Dash::Dashed,
                marker: Marker::Cross,
                width: 3,
            },
        ),
        (
            "   critical-path compute (plant + agents / CPUs)".to_string(),
            ls.processes
                .iter()
                .map(|p| (p.followers, p.critical))
                .collect(),
            Style {
                color: GREEN_,
                dash: Dash::Dashed,
                marker: Marker::Triangle,
                width: 3,
            },
        ),
        (
            "compute: plant + Σ agent steps (CPU time)".to_string(),
            ls.processes
                .iter()
                .map(|p| (p.followers, p.compute))
                .collect(),
            Style {
                color: PURPLE_,
                dash: Dash::Dotted,
                marker: Marker::Circle,
                width: 3,
            },
        ),
        (
            "inline engine: mean tick latency".to_string(),
            ls.inline.iter().map(|p| (p.followers, p.mean)).collect(),
            Style {
                color: BLUE_,
                dash: Dash::Solid,
                marker: Marker::Circle,
                width: 3,
            },
        ),
    ]
}

/// The right panel of the breakdown: p50, p99 and p99.9 of both engines.
fn percentile_series(ls: &Lockstep) -> Vec<Series> {
    [
        ("p50", RGBColor(60, 60, 60), Marker::Circle),
        ("p99", ORANGE_, Marker::Square),
        ("p99.9", RED_, Marker::Triangle),
    ]
    .iter()
    .flat_map(|&(name, color, marker)| {
        let get = move |p: &Point| match name {
            "p50" => p.p50,
            "p99" => p.p99,
            _ => p.p999,
        };
        [
            (
                format!("processes {name}"),
                ls.processes.iter().map(|p| (p.followers, get(p))).collect(),
                Style {
                    color,
                    dash: Dash::Solid,
                    marker,
                    width: 3,
                },
            ),
            (
                format!("inline {name}"),
                ls.inline.iter().map(|p| (p.followers, get(p))).collect(),
                Style {
                    color: color.mix(0.55).to_rgba().into_rgb(),
                    dash: Dash::Dashed,
                    marker,
                    width: 2,
                },
            ),
        ]
    })
    .collect()
}

/// A log–log panel of `series` against the number of followers, legend upper left.
fn log_panel<DB>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    ls: &Lockstep,
    xmax: f64,
    series: &[Series],
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (ylo, yhi) = log_bounds(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)), 1.8);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(22))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(90)
        .build_cartesian_2d(
            (0.8f64..xmax).log_scale().with_key_points(ls.sizes()),
            (ylo..yhi * 4.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("followers")
        .y_desc(y_desc)
        .axis_desc_style(font(20))
        .label_style(font(18))
        .x_label_formatter(&|v| si(*v))
        .y_label_formatter(&|v| si(*v))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.12))
        .draw()?;
    for (label, pts, st) in series {
        line(&mut chart, pts, *st, Some(label))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(font(17))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .margin(10)
        .legend_area_size(50)
        .draw()?;
    Ok(())
}

trait IntoRgb {
    fn into_rgb(self) -> RGBColor;
}

impl IntoRgb for RGBAColor {
    /// Blend onto white.
    fn into_rgb(self) -> RGBColor {
        let RGBAColor(r, g, b, a) = self;
        let f = |c: u8| (c as f64 * a + 255.0 * (1.0 - a)).round() as u8;
        RGBColor(f(r), f(g), f(b))
    }
}

// ---------------------------------------------------------------------------------------------
// bench-comm-latency

/// One byte-payload row of a comm document.
#[derive(Debug, Clone)]
struct CommRow {
    transport: String,
    wait: String,
    placement: String,
    touch: bool,
    bytes: f64,
    p50: f64,
    p99: f64,
}

fn comm_rows(docs: &[Value]) -> Vec<CommRow> {
    let mut out: Vec<CommRow> = Vec::new();
    for d in docs {
        for r in d["results"].as_array().into_iter().flatten() {
            if text(r, "message_type") != "bytes" || text(r, "metric") == "pingpong" {
                continue;
            }
            let row = CommRow {
                transport: text(r, "transport").into(),
                wait: text(r, "wait").into(),
                placement: text(r, "placement").into(),
                touch: r["touch"].as_bool().unwrap_or(false),
                bytes: num(r, "payload_bytes"),
                p50: num(r, "p50_us"),
                p99: num(r, "p99_us"),
            };
            // A later document replaces an earlier one's row of the same case.
            out.retain(|o| {
                !(o.transport == row.transport
                    && o.wait == row.wait
                    && o.placement == row.placement
                    && o.touch == row.touch
                    && o.bytes == row.bytes)
            });
            out.push(row);
        }
    }
    out
}

const TRANSPORTS: [(&str, &str); 7] = [
    ("iceoryx2", "spin"),
    ("iceoryx2", "hybrid"),
    ("iceoryx2", "blocking"),
    ("uds", "blocking"),
    ("crossbeam", "spin"),
    ("crossbeam", "hybrid"),
    ("crossbeam", "blocking"),
];

fn comm_style(transport: &str, wait: &str) -> Style {
    let color = match transport {
        "iceoryx2" => BLUE_,
        "uds" => RED_,
        _ => GREEN_,
    };
    let (dash, marker) = match wait {
        "spin" => (Dash::Solid, Marker::Circle),
        "hybrid" => (Dash::Dashed, Marker::Square),
        _ => (Dash::Dotted, Marker::Triangle),
    };
    Style {
        color,
        dash,
        marker,
        width: 3,
    }
}

fn placements(rows: &[CommRow]) -> Vec<String> {
    let have: BTreeSet<&str> = rows.iter().map(|r| r.placement.as_str()).collect();
    ["unpinned", "same-core", "cross-core"]
        .iter()
        .filter(|p| have.contains(*p))
        .map(|p| p.to_string())
        .collect()
}

fn draw_comm<DB>(root: &DrawingArea<DB, Shift>, rows: &[CommRow]) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (title, rest) = root.split_vertically(60);
    title.draw(&Text::new(
        "One-hop latency (p50) against payload size: iceoryx2 zero copy vs Unix socket vs crossbeam",
        (20, 14),
        font(28),
    ))?;
    // Legend strip.
    let (legend, body) = rest.split_vertically(50);
    let mut x = 30;
    for (t, w) in TRANSPORTS {
        if !rows.iter().any(|r| r.transport == t && r.wait == w) {
            continue;
        }
        let st = comm_style(t, w);
        legend.draw(&swatch!(x, 25, st))?;
        let label = format!("{t} {w}");
        legend.draw(&Text::new(label.clone(), (x + 44, 15), font(19)))?;
        x += 60 + 11 * label.chars().count() as i32;
    }
    let cols = placements(rows);
    let grid = body.split_evenly((2, cols.len().max(1)));
    let (ylo, yhi) = log_bounds(rows.iter().map(|r| r.p50), 1.8);
    for (ri, touch) in [false, true].into_iter().enumerate() {
        for (ci, placement) in cols.iter().enumerate() {
            let area = &grid[ri * cols.len() + ci];
            let caption = format!(
                "{placement}, {}",
                if touch {
                    "payload written (touch)"
                } else {
                    "handed over untouched"
                }
            );
            let mut chart = ChartBuilder::on(area)
                .caption(caption, font(21))
                .margin(14)
                .x_label_area_size(50)
                .y_label_area_size(80)
                .build_cartesian_2d(5.5f64..20.5, (ylo..yhi).log_scale())?;
            chart
                .configure_mesh()
                .x_desc("payload")
                .y_desc("one-hop p50 (µs)")
                .axis_desc_style(font(18))
                .label_style(font(16))
                .x_labels(8)
                .x_label_formatter(&|v| {
                    let e = v.round();
                    if (v - e).abs() < 1e-6 && e >= 0.0 {
                        human_bytes(1usize << (e as u32))
                    } else {
                        String::new()
                    }
                })
                .y_label_formatter(&|v| si(*v))
                .light_line_style(WHITE.mix(0.0))
                .bold_line_style(BLACK.mix(0.12))
                .draw()?;
            for (t, w) in TRANSPORTS {
                let mut pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| {
                        r.transport == t
                            && r.wait == w
                            && r.placement == *placement
                            && r.touch == touch
                    })
                    .map(|r| (r.bytes.log2(), r.p50))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                line(&mut chart, &pts, comm_style(t, w), None)?;
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Markdown

fn load_line(doc: &Value) -> String {
    let l = &doc["settings"]["load"];
    if l.is_null() {
        return String::new();
    }
    format!(
        "Load during the run: 1-min load average {:.2} → {:.2}; {:.2} CPUs busy on average, {:.2} \
         of them the bench, {:.2} other users; steal {:.1} %.",
        num(l, "loadavg_1m_start"),
        num(l, "loadavg_1m_end"),
        num(l, "machine_busy_cpus"),
        num(l, "bench_busy_cpus"),
        num(l, "others_busy_cpus"),
        num(l, "steal_fraction") * 100.0
    )
}

fn lockstep_tables(doc: &Value, ls: &Lockstep) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "### Lockstep: ticks/s and per-tick latency\n\n{} — `shoal bench lockstep`, {} repeat(s) per \
         case, medians. {}\n",
        hardware_line(doc),
        doc["settings"]["repeats"].as_u64().unwrap_or(1),
        load_line(doc)
    );
    let _ = writeln!(
        s,
        "| scenario | followers | processes | ticks | inline ticks/s | process ticks/s | process / inline | p50 µs | p90 µs | p99 µs | p99.9 µs | max µs | start-up s |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let results = doc["results"].as_array().cloned().unwrap_or_default();
    let mut cases: Vec<(String, u64)> = Vec::new();
    for r in &results {
        let key = (
            text(r, "scenario").to_string(),
            r["followers"].as_u64().unwrap_or(0),
        );
        if !cases.contains(&key) {
            cases.push(key);
        }
    }
    let find = |sc: &str, engine: &str| {
        results
            .iter()
            .find(|r| text(r, "scenario") == sc && text(r, "engine") == engine)
    };
    for (sc, n) in &cases {
        let (Some(i), Some(p)) = (find(sc, "inline"), find(sc, "processes")) else {
            continue;
        };
        let _ = writeln!(
            s,
            "| {sc} | {n} | {} | {} | {:.0} | {:.0} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | {:.2} |",
            p["processes"].as_u64().unwrap_or(0),
            p["ticks"].as_u64().unwrap_or(0),
            num(i, "ticks_per_s"),
            num(p, "ticks_per_s"),
            num(p, "ratio_to_inline"),
            num(p, "p50_us"),
            num(p, "p90_us"),
            num(p, "p99_us"),
            num(p, "p999_us"),
            num(p, "max_us"),
            num(p, "startup_s"),
        );
    }
    let _ = writeln!(
        s,
        "\nPercentiles are the process engine's per-tick latency (plant publish to plant publish), \
         pooled over every tick of every repeat.\n"
    );
    let _ = writeln!(s, "### Where a tick goes (means, µs per tick)\n");
    let _ = writeln!(
        s,
        "| scenario | followers | process latency | compute (plant + Σ agents) | critical path | lockstep overhead | overhead per agent | inline latency | inline compute | inline channel | inline p50 | inline p99 |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for (sc, n) in &cases {
        let (Some(i), Some(p)) = (find(sc, "inline"), find(sc, "processes")) else {
            continue;
        };
        let agents = num(p, "agents").max(1.0);
        let _ = writeln!(
            s,
            "| {sc} | {n} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            num(p, "mean_us"),
            num(p, "compute_us_per_tick"),
            num(p, "critical_path_us_per_tick"),
            num(p, "overhead_us_per_tick"),
            num(p, "overhead_us_per_tick") / agents,
            num(i, "mean_us"),
            num(i, "compute_us_per_tick"),
            num(i, "channel_us_per_tick"),
            num(i, "p50_us"),
            num(i, "p99_us"),
        );
    }
    let _ = writeln!(s);
    for c in doc["checks"].as_array().into_iter().flatten() {
        let _ = writeln!(
            s,
            "- check: {} = {:.3} (want {} {}): **{}** — {}",
            text(c, "name"),
            num(c, "value"),
            text(c, "op"),
            num(c, "limit"),
            if c["holds"].as_bool().unwrap_or(false) {
                "holds"
            } else {
                "does not hold"
            },
            text(c, "detail")
        );
    }
    let _ = writeln!(s);
    let _ = ls;
    s
}

fn comm_tables(docs: &[Value], rows: &[CommRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "### Communication: one-hop latency (µs), p50 / p99\n");
    for d in docs {
        let st = &d["settings"];
        let clock = st["clock_read_ns"]
            .as_f64()
            .map_or_else(String::new, |c| format!(" A clock read cost {c:.0} ns."));
        let _ = writeln!(
            s,
            "- {} — `shoal bench comm{}{}`. {}{clock}",
            hardware_line(d),
            if st["quick"].as_bool().unwrap_or(false) {
                " --quick"
            } else {
                ""
            },
            if st["pin"].as_bool().unwrap_or(false) {
                " --pin"
            } else {
                ""
            },
            load_line(d)
        );
    }
    let sizes: Vec<f64> = {
        let set: BTreeSet<u64> = rows.iter().map(|r| r.bytes as u64).collect();
        set.into_iter().map(|b| b as f64).collect()
    };
    for touch in [false, true] {
        let _ = writeln!(
            s,
            "\n{}:\n",
            if touch {
                "Payload written in full by the sender (touch)"
            } else {
                "Buffers handed over untouched (only the 32-byte bench header is written)"
            }
        );
        let mut head = "| placement | transport | wait |".to_string();
        let mut rule = "|---|---|---|".to_string();
        for b in &sizes {
            let _ = write!(head, " {} |", human_bytes(*b as usize));
            rule.push_str("---:|");
        }
        let _ = writeln!(s, "{head}\n{rule}");
        for p in placements(rows) {
            for (t, w) in TRANSPORTS {
                let cells: Vec<String> = sizes
                    .iter()
                    .map(|b| {
                        rows.iter()
                            .find(|r| {
                                r.transport == t
                                    && r.wait == w
                                    && r.placement == p
                                    && r.touch == touch
                                    && r.bytes == *b
                            })
                            .map_or_else(
                                || "–".to_string(),
                                |r| format!("{:.1} / {:.1}", r.p50, r.p99),
                            )
                    })
                    .collect();
                if cells.iter().all(|c| c == "–") {
                    continue;
                }
                let _ = writeln!(s, "| {p} | {t} | {w} | {} |", cells.join(" | "));
            }
        }
    }
    s.push_str(&pingpong_table(docs));
    let _ = writeln!(s);
    for d in docs {
        for c in d["checks"].as_array().into_iter().flatten() {
            let _ = writeln!(
                s,
                "- check: {} = {:.2} (want {} {}): **{}** — {}",
                text(c, "name"),
                num(c, "value"),
                text(c, "op"),
                num(c, "limit"),
                if c["holds"].as_bool().unwrap_or(false) {
                    "holds"
                } else {
                    "does not hold"
                },
                text(c, "detail")
            );
        }
    }
    let _ = writeln!(s);
    s
}

/// The `pingpong` rows of the comm documents: ns per hop by iceoryx2's own method, one row per
/// (placement, transport, ends), one column per size.
fn pingpong_table(docs: &[Value]) -> String {
    let rows: Vec<&Value> = docs
        .iter()
        .flat_map(|d| d["results"].as_array().into_iter().flatten())
        .filter(|r| text(r, "metric") == "pingpong")
        .collect();
    if rows.is_empty() {
        return String::new();
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n`pingpong` (ns): iceoryx2's own benchmark method for every transport – busy-wait \
         A→B→A, payloads never written or read, total time / N / 2 (N round trips, at most \
         1 000 000):\n"
    );
    let sizes: BTreeSet<u64> = rows
        .iter()
        .map(|r| num(r, "payload_bytes") as u64)
        .collect();
    let mut head = "| placement | transport | ends |".to_string();
    let mut rule = "|---|---|---|".to_string();
    for b in &sizes {
        let _ = write!(head, " {} |", human_bytes(*b as usize));
        rule.push_str("---:|");
    }
    let _ = writeln!(s, "{head} N |\n{rule}---:|");
    let mut keys: Vec<(String, String, String)> = Vec::new();
    for r in &rows {
        let k = (
            text(r, "placement").to_string(),
            text(r, "transport").to_string(),
            text(r, "ends").to_string(),
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (p, t, e) in &keys {
        let of = |b: u64| {
            rows.iter().find(|r| {
                text(r, "placement") == p
                    && text(r, "transport") == t
                    && text(r, "ends") == e
                    && num(r, "payload_bytes") as u64 == b
            })
        };
        let cells: Vec<String> = sizes
            .iter()
            .map(|b| of(*b).map_or_else(|| "–".into(), |r| format!("{:.0}", num(r, "latency_ns"))))
            .collect();
        let ns: Vec<u64> = sizes
            .iter()
            .filter_map(|b| of(*b).and_then(|r| r["iterations"].as_u64()))
            .collect();
        let n = match (ns.iter().min(), ns.iter().max()) {
            (Some(lo), Some(hi)) if lo == hi => format!("{lo}"),
            (Some(lo), Some(hi)) => format!("{lo}–{hi}"),
            _ => "–".into(),
        };
        let _ = writeln!(s, "| {p} | {t} | {e} | {} | {n} |", cells.join(" | "));
    }
    s
}

fn channel_table(doc: &Value) -> String {
    let mut s = String::new();
    let st = &doc["settings"];
    let _ = writeln!(
        s,
        "### Channel: {} agents at {} Hz\n\n{} — `shoal bench channel`, {} repeat(s), medians. {}\n",
        st["agents"].as_u64().unwrap_or(0),
        num(st, "rate_hz"),
        hardware_line(doc),
        st["repeats"].as_u64().unwrap_or(1),
        load_line(doc)
    );
    let _ = writeln!(
        s,
        "| mode | graph | phase | links | samples/tick | copies/tick | samples/s | copies/s | ns/sample | ns/copy | fixed µs/tick | marginal ns/copy | ticks/s | p50 µs | p99 µs | p99.9 µs |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let opt = |r: &Value, k: &str, prec: usize| {
        r[k].as_f64()
            .map_or_else(|| "–".to_string(), |x| format!("{x:.prec$}"))
    };
    for r in doc["results"].as_array().into_iter().flatten() {
        let has_pct = r["samples"].as_u64().unwrap_or(0) > 0;
        let pct = |k: &str| {
            if has_pct {
                format!("{:.1}", num(r, k))
            } else {
                "–".into()
            }
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {:.1} | {:.0} | {:.0} | {:.0} | {:.1} | {} | {} | {:.0} | {} | {} | {} |",
            text(r, "mode"),
            text(r, "graph"),
            text(r, "phase"),
            r["links"].as_u64().unwrap_or(0),
            num(r, "samples_per_tick"),
            num(r, "copies_per_tick"),
            num(r, "samples_per_s"),
            num(r, "copies_per_s"),
            num(r, "ns_per_sample"),
            num(r, "ns_per_copy"),
            opt(r, "fixed_us_per_tick", 1),
            opt(r, "marginal_ns_per_copy", 0),
            num(r, "ticks_per_s"),
            pct("p50_us"),
            pct("p99_us"),
            pct("p999_us"),
        );
    }
    let _ = writeln!(s);
    for c in doc["checks"].as_array().into_iter().flatten() {
        let _ = writeln!(
            s,
            "- check: {} = {:.1} (want {} {}): **{}** — {}",
            text(c, "name"),
            num(c, "value"),
            text(c, "op"),
            num(c, "limit"),
            if c["holds"].as_bool().unwrap_or(false) {
                "holds"
            } else {
                "does not hold"
            },
            text(c, "detail")
        );
    }
    let _ = writeln!(s);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn si_labels() {
        assert_eq!(si(1.0), "1");
        assert_eq!(si(100.0), "100");
        assert_eq!(si(1000.0), "1 k");
        assert_eq!(si(20000.0), "20 k");
        assert_eq!(si(1.5e6), "1.5 M");
        assert_eq!(si(0.5), "0.5");
    }

    #[test]
    fn wrong_documents_are_refused() {
        let dir = std::env::temp_dir().join(format!("shoal-plots-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        let f = dir.join("x.json");
        std::fs::write(&f, r#"{"bench": "comm", "results": []}"#).expect("write");
        let e = read_doc(&f, "lockstep").expect_err("wrong bench");
        assert!(e.to_string().contains("lockstep"), "{e}");
        std::fs::write(&f, "not json").expect("write");
        assert!(read_doc(&f, "comm").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
