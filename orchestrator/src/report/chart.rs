//! Plot building blocks shared by the figures: vehicle styles, decimation, axis ranges, clipping
//! and one generic time-series panel. Everything is generic over the plotters backend so each
//! figure is drawn once for PNG and once for SVG from the same code.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// What drawing returns; plotters' errors are boxed (their type depends on the backend).
pub type DrawResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

pub const FONT: &str = "sans-serif";
pub const TITLE_PX: u32 = 24;
pub const LABEL_PX: u32 = 19;
pub const TICK_PX: u32 = 16;
pub const LEGEND_PX: u32 = 16;

pub fn font(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().color(&BLACK)
}

/// How a line is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Debug, Clone, Copy)]
pub struct LineStyle {
    pub color: RGBColor,
    pub width: u32,
    pub dash: Dash,
}

impl LineStyle {
    pub fn solid(color: RGBColor, width: u32) -> Self {
        Self {
            color,
            width,
            dash: Dash::Solid,
        }
    }

    pub fn with_dash(mut self, dash: Dash) -> Self {
        self.dash = dash;
        self
    }

    pub fn with_width(mut self, width: u32) -> Self {
        self.width = width;
        self
    }

    pub fn shape(&self) -> ShapeStyle {
        self.color.stroke_width(self.width)
    }
}

pub const LEADER_RED: RGBColor = RGBColor(214, 39, 40);
pub const GREY: RGBColor = RGBColor(110, 110, 110);

/// USVs in the paper's blue and orange (then more of the same family), AUVs in its green, yellow
/// and purple; yellow is darkened to goldenrod to stay readable on white.
const USV_COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];
const AUV_COLORS: [RGBColor; 5] = [
    RGBColor(44, 160, 44),
    RGBColor(204, 160, 0),
    RGBColor(148, 103, 189),
    RGBColor(127, 127, 127),
    RGBColor(0, 110, 90),
];

/// The colour of the `n`-th USV or AUV (0-based within its kind).
pub fn vehicle_color(is_auv: bool, n: usize) -> RGBColor {
    if is_auv {
        AUV_COLORS[n % AUV_COLORS.len()]
    } else {
        USV_COLORS[n % USV_COLORS.len()]
    }
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Line {
    /// None: not in the legend (grouped legends label one line per group).
    pub label: Option<String>,
    pub points: Vec<(f64, f64)>,
    pub style: LineStyle,
    /// Draw a circle at every point as well (sparse series such as trigger intervals).
    pub markers: bool,
}

/// Keep the shape of a long series with at most ~2·`buckets` points: per bucket of consecutive
/// samples the minimum and the maximum in time order, so spikes survive decimation.
pub fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    let buckets = buckets.max(2);
    if points.len() <= 2 * buckets {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(2 * buckets + 2);
    let n = points.len();
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = ((b + 1) * n / buckets).min(n);
        let chunk = &points[lo..hi];
        let Some(first) = chunk.first() else {
            continue;
        };
        let mut imin = 0;
        let mut imax = 0;
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = i;
            }
            if p.1 > chunk[imax].1 {
                imax = i;
            }
        }
        if b == 0 {
            out.push(*first);
        }
        let (a, c) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push(chunk[a]);
        if c != a {
            out.push(chunk[c]);
        }
    }
    if let Some(last) = points.last() {
        out.push(*last);
    }
    out
}

/// [lo, hi] of the finite values, padded by `pad` of the span; a flat series gets a unit span.
pub fn span(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let width = hi - lo;
    if width <= 1e-12 * lo.abs().max(1.0) {
        let half = (lo.abs() * 0.05).max(0.5);
        return (lo - half, hi + half);
    }
    (lo - pad * width, hi + pad * width)
}

/// [lo, hi] for a log axis: the positive values, widened to whole decades' edges.
pub fn log_span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    let lo = 10f64.powf(lo.log10().floor());
    let mut hi = 10f64.powf(hi.log10().ceil());
    if hi <= lo {
        hi = lo * 10.0;
    }
    (lo, hi)
}

/// The `q`-quantile (0..1) of the finite values.
pub fn quantile(values: &mut Vec<f64>, q: f64) -> Option<f64> {
    values.retain(|v| v.is_finite());
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let i = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    values.get(i).copied()
}

/// Split a polyline into the pieces inside [y0, y1] (x is always inside: series are cut to the
/// time axis beforehand), interpolating the crossings. plotters does not clip to the plot area,
/// so a line leaving a zoomed axis would otherwise be drawn over the labels.
pub fn clip_y(points: &[(f64, f64)], y0: f64, y1: f64, log: bool) -> Vec<Vec<(f64, f64)>> {
    let tf = |y: f64| if log { y.max(f64::MIN_POSITIVE).log10() } else { y };
    let inv = |y: f64| if log { 10f64.powf(y) } else { y };
    let (a, b) = (tf(y0), tf(y1));
    let inside = |y: f64| y >= a && y <= b;
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut prev: Option<(f64, f64)> = None;
    for &(x, y) in points {
        if !x.is_finite() || !y.is_finite() || (log && y <= 0.0) {
            if cur.len() > 1 {
                out.push(std::mem::take(&mut cur));
            }
            cur.clear();
            prev = None;
            continue;
        }
        let ty = tf(y);
        if let Some((px, py)) = prev {
            let (pin, cin) = (inside(py), inside(ty));
            let cross = |edge: f64| {
                let s = (edge - py) / (ty - py);
                (px + s * (x - px), inv(edge))
            };
            match (pin, cin) {
                (true, true) => cur.push((x, y)),
                (true, false) => {
                    cur.push(cross(if ty > b { b } else { a }));
                    if cur.len() > 1 {
                        out.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                }
                (false, true) => {
                    cur.clear();
                    cur.push(cross(if py > b { b } else { a }));
                    cur.push((x, y));
                }
                (false, false) => {
                    // Straight through the band from one side to the other.
                    if (py > b && ty < a) || (py < a && ty > b) {
                        let (e0, e1) = if py > b { (b, a) } else { (a, b) };
                        out.push(vec![cross(e0), cross(e1)]);
                    }
                }
            }
        } else if inside(ty) {
            cur.push((x, y));
        }
        prev = Some((x, ty));
    }
    if cur.len() > 1 {
        out.push(cur);
    } else if cur.len() == 1 {
        // A lone point inside still deserves a dot-length line.
        out.push(vec![cur[0], cur[0]]);
    }
    out
}

/// The points of a series within [t0, t1].
pub fn in_time(points: &[(f64, f64)], t0: f64, t1: f64) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|(t, _)| *t >= t0 && *t <= t1)
        .collect()
}

/// A compact tick label: no trailing zeros, scientific outside [1e-3, 1e5).
pub fn tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.0e}");
        return s.replace("e-0", "e-").replace("e0", "");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// A vertical marker (fault times) with an optional label at the top.
#[derive(Debug, Clone)]
pub struct VLine {
    pub x: f64,
    pub label: Option<String>,
}

/// A time-series panel's description.
pub struct Panel<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub log_y: bool,
    pub lines: &'a [Line],
    pub vlines: &'a [VLine],
    pub legend: Option<SeriesLabelPosition>,
    /// Text drawn at the lower left inside the plot (e.g. "transient off scale").
    pub note: Option<String>,
}

/// Draw `p` into `area` (linear or log y).
pub fn panel<DB>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    if p.log_y {
        panel_with(area, p, (p.y.0..p.y.1).log_scale())
    } else {
        panel_with(area, p, p.y.0..p.y.1)
    }
}

fn panel_with<DB, YR>(area: &DrawingArea<DB, Shift>, p: &Panel, y: YR) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    YR: AsRangedCoord<Value = f64>,
    YR::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(p.title, font(TITLE_PX - 2))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(84)
        .build_cartesian_2d(p.x.0..p.x.1, y)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label)
        .y_desc(p.y_label)
        .axis_desc_style(font(LABEL_PX))
        .label_style(font(TICK_PX))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(10)
        .y_labels(8)
        .draw()?;

    for v in p.vlines {
        let style = GREY.stroke_width(1);
        chart.draw_series(std::iter::once(DashedPathElement::new(
            vec![(v.x, p.y.0), (v.x, p.y.1)],
            6,
            4,
            style,
        )))?;
        if let Some(label) = &v.label {
            let top = if p.log_y {
                p.y.1 / (p.y.1 / p.y.0).powf(0.04)
            } else {
                p.y.1 - 0.04 * (p.y.1 - p.y.0)
            };
            chart.draw_series(std::iter::once(Text::new(
                format!(" {label}"),
                (v.x, top),
                font(TICK_PX - 1).color(&GREY),
            )))?;
        }
    }

    for line in p.lines {
        draw_line(&mut chart, line, p.y, p.log_y)?;
    }

    if let Some(note) = &p.note {
        let bottom = if p.log_y {
            p.y.0 * (p.y.1 / p.y.0).powf(0.04)
        } else {
            p.y.0 + 0.04 * (p.y.1 - p.y.0)
        };
        chart.draw_series(std::iter::once(Text::new(
            note.clone(),
            (p.x.0 + 0.01 * (p.x.1 - p.x.0), bottom),
            font(TICK_PX - 1).color(&GREY),
        )))?;
    }

    if let Some(pos) = p.legend
        && p.lines.iter().any(|l| l.label.is_some())
    {
        chart
            .configure_series_labels()
            .position(pos)
            .label_font(font(LEGEND_PX))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .margin(8)
            .draw()?;
    }
    Ok(())
}

/// Dash length and gap in pixels; a solid line is one dash longer than any swatch.
fn dash_pattern(dash: Dash) -> (i32, i32) {
    match dash {
        Dash::Solid => (1000, 1),
        Dash::Dashed => (7, 4),
        Dash::Dotted => (2, 4),
    }
}

/// A legend swatch for a line style at (x, y).
pub fn swatch(
    style: LineStyle,
    x: i32,
    y: i32,
) -> DashedPathElement<std::vec::IntoIter<(i32, i32)>, i32> {
    let (size, gap) = dash_pattern(style.dash);
    DashedPathElement::new(vec![(x, y), (x + 24, y)], size, gap, style.shape())
}

/// Draw one line (clipped to the y range), its markers and its legend entry.
pub fn draw_line<DB, XR, YR>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<XR, YR>>,
    line: &Line,
    y: (f64, f64),
    log_y: bool,
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    XR: Ranged<ValueType = f64>,
    YR: Ranged<ValueType = f64>,
{
    let pieces = clip_y(&line.points, y.0, y.1, log_y);
    let style = line.style;
    let mut labelled = false;
    let label_first = |anno: &mut SeriesAnno<'_, DB>, labelled: &mut bool| {
        if let (Some(label), false) = (&line.label, *labelled) {
            anno.label(label.clone())
                .legend(move |(x, y)| swatch(style, x, y));
            *labelled = true;
        }
    };
    for piece in &pieces {
        let anno = match style.dash {
            Dash::Solid => chart.draw_series(LineSeries::new(piece.clone(), style.shape()))?,
            dash => {
                let (size, gap) = dash_pattern(dash);
                chart.draw_series(DashedLineSeries::new(
                    piece.clone(),
                    size,
                    gap,
                    style.shape(),
                ))?
            }
        };
        label_first(anno, &mut labelled);
    }
    if line.markers {
        let inside: Vec<(f64, f64)> = line
            .points
            .iter()
            .copied()
            .filter(|&(_, v)| v >= y.0 && v <= y.1)
            .collect();
        let color = style.color;
        let anno = chart.draw_series(
            inside
                .into_iter()
                .map(move |p| Circle::new(p, 3, color.filled())),
        )?;
        label_first(anno, &mut labelled);
    }
    if !labelled && let Some(label) = &line.label {
        // Nothing inside the axes: still list the series.
        let anno = chart.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?;
        anno.label(label.clone())
            .legend(move |(x, y)| swatch(style, x, y));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_spikes_and_ends() {
        let mut pts: Vec<(f64, f64)> = (0..10_000).map(|i| (i as f64, 0.0)).collect();
        pts[5_123].1 = 7.0;
        let d = decimate(&pts, 100);
        assert!(d.len() <= 202, "{}", d.len());
        assert!(d.contains(&(5_123.0, 7.0)));
        assert_eq!(d.first(), Some(&(0.0, 0.0)));
        assert_eq!(d.last(), Some(&(9_999.0, 0.0)));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0), "time order kept");
    }

    #[test]
    fn clipping_cuts_at_the_band_edges() {
        let pts = [(0.0, 0.0), (1.0, 10.0), (2.0, 0.0)];
        let pieces = clip_y(&pts, -1.0, 5.0, false);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[0], vec![(0.0, 0.0), (0.5, 5.0)]);
        assert_eq!(pieces[1], vec![(1.5, 5.0), (2.0, 0.0)]);
        // Straight through.
        let pieces = clip_y(&[(0.0, -10.0), (1.0, 10.0)], -1.0, 1.0, false);
        assert_eq!(pieces, vec![vec![(0.45, -1.0), (0.55, 1.0)]]);
        // Log: non-positive values break the line.
        let pieces = clip_y(&[(0.0, 1.0), (1.0, 0.0), (2.0, 1.0), (3.0, 1.0)], 0.1, 10.0, true);
        assert_eq!(pieces.len(), 2);
    }

    #[test]
    fn spans_and_ticks() {
        assert_eq!(span([1.0, 1.0].into_iter(), 0.1), (0.5, 1.5));
        assert_eq!(log_span([0.002, 3.0].into_iter()), (1e-3, 10.0));
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(200.0), "200");
        assert_eq!(tick(1e-4), "1e-4");
        assert_eq!(tick(-0.0), "0");
    }
}
