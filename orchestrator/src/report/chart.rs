//! Plot building blocks shared by the figures: vehicle styles, decimation, axis ranges, clipping
//! and one generic time-series panel. Everything is generic over the plotters backend so each
//! figure is drawn once for PNG and once for SVG from the same code.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// What drawing returns; plotters' errors are boxed (their type depends on the backend).
pub(super) type DrawResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

pub(super) const FONT: &str = crate::font::FAMILY;
pub(super) const TITLE_PX: u32 = 24;
pub(super) const LABEL_PX: u32 = 19;
pub(super) const TICK_PX: u32 = 16;
pub(super) const LEGEND_PX: u32 = 16;

pub(super) fn font(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().color(&BLACK)
}

/// How a line is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Dash {
    Solid,
    Dashed,
    Dotted,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct LineStyle {
    pub color: RGBColor,
    pub width: u32,
    pub dash: Dash,
}

impl LineStyle {
    pub(super) fn solid(color: RGBColor, width: u32) -> Self {
        Self {
            color,
            width,
            dash: Dash::Solid,
        }
    }

    pub(super) fn with_dash(mut self, dash: Dash) -> Self {
        self.dash = dash;
        self
    }

    pub(super) fn with_width(mut self, width: u32) -> Self {
        self.width = width;
        self
    }

    pub(super) fn shape(&self) -> ShapeStyle {
        self.color.stroke_width(self.width)
    }
}

pub(super) const LEADER_RED: RGBColor = RGBColor(214, 39, 40);
pub(super) const GREY: RGBColor = RGBColor(110, 110, 110);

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
pub(super) fn vehicle_color(is_auv: bool, n: usize) -> RGBColor {
    if is_auv {
        AUV_COLORS[n % AUV_COLORS.len()]
    } else {
        USV_COLORS[n % USV_COLORS.len()]
    }
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub(super) struct Line {
    /// None: not in the legend (grouped legends label one line per group).
    pub label: Option<String>,
    pub points: Vec<(f64, f64)>,
    pub style: LineStyle,
    /// Draw a circle at every point as well (sparse series such as trigger intervals).
    pub markers: bool,
}

/// Keep the shape of a long series with at most ~2·`buckets` points: per bucket of consecutive
/// samples the minimum and the maximum in time order, so spikes survive decimation.
pub(super) fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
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
pub(super) fn span(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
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
pub(super) fn log_span(values: impl Iterator<Item = f64>) -> (f64, f64) {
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

/// Split a polyline into the pieces inside [y0, y1] (x is always inside: series are cut to the
/// time axis beforehand), interpolating the crossings. plotters does not clip to the plot area,
/// so a line leaving a zoomed axis would otherwise be drawn over the labels.
pub(super) fn clip_y(points: &[(f64, f64)], y0: f64, y1: f64, log: bool) -> Vec<Vec<(f64, f64)>> {
    let tf = |y: f64| {
        if log {
            y.max(f64::MIN_POSITIVE).log10()
        } else {
            y
        }
    };
    let inv = |y: f64| if log { 10f64.powf(y) } else { y };
    let (a, b) = (tf(y0), tf(y1));
    let inside = |y: f64| y >= a && y <= b;
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut prev: Option<(f64, f64)> = None;
    for &(x, y) in points {
        if !x.is_finite() || !y.is_finite() || (log && y <= 0.0) {
            match cur.len() {
                0 => {}
                // A lone point before a gap still deserves a dot.
                1 => out.push(vec![cur[0], cur[0]]),
                _ => out.push(std::mem::take(&mut cur)),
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
pub(super) fn in_time(points: &[(f64, f64)], t0: f64, t1: f64) -> Vec<(f64, f64)> {
    points
        .iter()
        .copied()
        .filter(|(t, _)| *t >= t0 && *t <= t1)
        .collect()
}

/// A compact tick label: no float noise, scientific outside [1e-3, 1e5).
pub(super) fn tick(v: f64) -> String {
    let a = v.abs();
    // Axis arithmetic leaves values like -1e-16 where 0 is meant.
    if a < 1e-12 {
        return "0".into();
    }
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.2e}");
        let (mantissa, exp) = s.split_once('e').unwrap_or((s.as_str(), "0"));
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        return format!("{mantissa}e{exp}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// A value for prose (notes): integers above 100, three significant digits below.
pub(super) fn sig(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() {
        "–".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        tick((v * 100.0).round() / 100.0)
    } else {
        tick(v)
    }
}

/// A vertical marker (fault times) with an optional label at the top.
#[derive(Debug, Clone)]
pub(super) struct VLine {
    pub x: f64,
    pub label: Option<String>,
}

/// A time-series panel's description.
pub(super) struct Panel<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub log_y: bool,
    pub lines: &'a [Line],
    pub vlines: &'a [VLine],
    /// In-panel legend of the labelled lines (figure-wide vehicle legends are a strip instead).
    pub legend: Option<SeriesLabelPosition>,
    /// Text drawn at the lower left inside the plot (e.g. "transient off scale").
    pub note: Option<String>,
    /// A light band over this x interval (the metrics window).
    pub shade: Option<(f64, f64)>,
    /// Drawing a bitmap: thick lines are stroked as offset hairlines (see [`draw_line`]).
    pub bitmap: bool,
}

/// Draw `p` into `area` (linear or log y).
pub(super) fn panel<DB>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    // Labelled markers get a band of their own above the data (the lines are clipped to
    // `p.y`), so a fault's label never covers a curve.
    let labelled = p
        .vlines
        .iter()
        .any(|v| v.label.is_some() && v.x >= p.x.0 && v.x <= p.x.1);
    let band = if labelled { LABEL_BAND } else { 0.0 };
    if p.log_y {
        let top = p.y.1 * (p.y.1 / p.y.0).powf(band);
        panel_with(area, p, (p.y.0, top), (p.y.0..top).log_scale())
    } else {
        let top = p.y.1 + band * (p.y.1 - p.y.0);
        panel_with(area, p, (p.y.0, top), p.y.0..top)
    }
}

/// The height of the marker-label band, as a fraction of the data's span: two rows of labels.
const LABEL_BAND: f64 = 0.2;

fn panel_with<DB, YR>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    axis: (f64, f64),
    y: YR,
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    YR: AsRangedCoord<Value = f64>,
    YR::CoordDescType: ValueFormatter<f64>,
{
    // A note gets its own lines under the x axis (drawn over the plot it would hide data), one
    // per "; "-separated part so that two notes in a half-width panel do not run off its edge.
    let parts: Vec<&str> = p
        .note
        .as_deref()
        .map_or_else(Vec::new, |n| n.split("; ").collect());
    let (area, note_strip) = if parts.is_empty() {
        (area.clone(), None)
    } else {
        let h = area.dim_in_pixel().1 as i32;
        let (a, b) = area.split_vertically(h - 4 - 18 * parts.len() as i32);
        (a, Some(b))
    };
    if let Some(strip) = &note_strip {
        for (i, part) in parts.iter().enumerate() {
            strip.draw(&Text::new(
                (*part).to_string(),
                (96, 2 + 18 * i as i32),
                font(TICK_PX - 1).color(&RGBColor(80, 80, 80)),
            ))?;
        }
    }
    let mut chart = ChartBuilder::on(&area)
        .caption(p.title, font(TITLE_PX - 2))
        .margin(12)
        .margin_right(20)
        .x_label_area_size(48)
        .y_label_area_size(84)
        .build_cartesian_2d(p.x.0..p.x.1, y)?;
    if let Some((s0, s1)) = p.shade {
        let (s0, s1) = (s0.max(p.x.0), s1.min(p.x.1));
        if s1 > s0 {
            chart.draw_series(std::iter::once(Rectangle::new(
                [(s0, axis.0), (s1, axis.1)],
                RGBColor(250, 246, 228).filled(),
            )))?;
        }
    }
    chart
        .configure_mesh()
        .x_desc(p.x_label)
        .y_desc(p.y_label)
        .axis_desc_style(font(LABEL_PX))
        .label_style(font(TICK_PX))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .max_light_lines(1)
        .x_labels(10)
        .y_labels(8)
        .draw()?;

    // Markers outside the time axis would be drawn beyond the plot (plotters does not clip).
    let inside = p.vlines.iter().filter(|v| v.x >= p.x.0 && v.x <= p.x.1);
    for (i, v) in inside.enumerate() {
        let style = GREY.stroke_width(1);
        chart.draw_series(std::iter::once(DashedPathElement::new(
            vec![(v.x, axis.0), (v.x, axis.1)],
            6,
            4,
            style,
        )))?;
        if let Some(label) = &v.label {
            // Alternate rows of the band, so labels of nearby markers do not run into each
            // other.
            let down = 0.01 + 0.45 * (i % 2) as f64;
            let top = if p.log_y {
                axis.1 / (axis.1 / p.y.1).powf(down)
            } else {
                axis.1 - down * (axis.1 - p.y.1)
            };
            // Near the right edge the label goes to the left of its line.
            let right = v.x > p.x.0 + 0.8 * (p.x.1 - p.x.0);
            let (text, anchor) = if right {
                (format!("{label} "), Pos::new(HPos::Right, VPos::Top))
            } else {
                (format!(" {label}"), Pos::new(HPos::Left, VPos::Top))
            };
            chart.draw_series(std::iter::once(Text::new(
                text,
                (v.x, top),
                font(TICK_PX - 1).color(&GREY).pos(anchor),
            )))?;
        }
    }

    for line in p.lines {
        draw_line(&mut chart, line, p.y, p.log_y, p.bitmap)?;
    }

    if let Some(pos) = p.legend.clone()
        && p.lines.iter().any(|l| l.label.is_some())
    {
        chart
            .configure_series_labels()
            .position(pos)
            .label_font(font(LEGEND_PX))
            .background_style(WHITE.mix(0.9))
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

/// A legend swatch for a line style at (x, y) (at least 2 px wide so the colour reads).
pub(super) fn swatch(
    style: LineStyle,
    x: i32,
    y: i32,
) -> DashedPathElement<std::vec::IntoIter<(i32, i32)>, i32> {
    let (size, gap) = dash_pattern(style.dash);
    DashedPathElement::new(
        vec![(x, y), (x + 24, y)],
        size,
        gap,
        style.color.stroke_width(style.width.max(2)),
    )
}

/// Pixel offsets that make a `width`-pixel stroke out of 1-pixel polylines.
fn hairline_offsets(width: u32) -> &'static [(i32, i32)] {
    match width {
        0 | 1 => &[(0, 0)],
        2 => &[(0, 0), (1, 0), (0, 1)],
        _ => &[(0, 0), (1, 0), (0, 1), (1, 1), (-1, 0), (0, -1)],
    }
}

/// Draw one line (clipped to the y range), its markers, and register its legend entry.
///
/// On a bitmap, a solid line wider than a pixel is drawn as 1-pixel polylines side by side:
/// plotters polygonises thick polylines, and a dense decimated series (sharp reversals,
/// repeated pixels) makes its joins shoot spikes far outside the plot.
pub(super) fn draw_line<DB, XR, YR>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<XR, YR>>,
    line: &Line,
    y: (f64, f64),
    log_y: bool,
    bitmap: bool,
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    XR: Ranged<ValueType = f64>,
    YR: Ranged<ValueType = f64>,
{
    let pieces = clip_y(&line.points, y.0, y.1, log_y);
    let style = line.style;
    if bitmap && style.dash == Dash::Solid && style.width > 1 {
        let base = chart.plotting_area().get_base_pixel();
        let pixels = chart.plotting_area().strip_coord_spec();
        for piece in &pieces {
            let mut px: Vec<(i32, i32)> = Vec::with_capacity(piece.len());
            for p in piece {
                let b = chart.backend_coord(p);
                let q = (b.0 - base.0, b.1 - base.1);
                if px.last() != Some(&q) {
                    px.push(q);
                }
            }
            if px.len() == 1 {
                px.push(px[0]);
            }
            for &(dx, dy) in hairline_offsets(style.width) {
                let shifted: Vec<(i32, i32)> = px.iter().map(|&(x, y)| (x + dx, y + dy)).collect();
                pixels.draw(&PathElement::new(shifted, style.color.stroke_width(1)))?;
            }
        }
    } else {
        for piece in &pieces {
            match style.dash {
                Dash::Solid => {
                    chart.draw_series(LineSeries::new(piece.clone(), style.shape()))?;
                }
                dash => {
                    let (size, gap) = dash_pattern(dash);
                    chart.draw_series(DashedLineSeries::new(
                        piece.clone(),
                        size,
                        gap,
                        style.shape(),
                    ))?;
                }
            }
        }
    }
    if line.markers {
        let color = style.color;
        chart.draw_series(
            line.points
                .iter()
                .copied()
                .filter(|&(_, v)| v >= y.0 && v <= y.1)
                .map(move |p| Circle::new(p, 3, color.filled())),
        )?;
    }
    if let Some(label) = &line.label {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(label.clone())
            .legend(move |(x, y)| swatch(style, x, y));
    }
    Ok(())
}

/// A figure-wide legend: the entries in rows across the top of `area`; returns the area below.
pub(super) fn legend_strip<DB>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, LineStyle)],
) -> Result<DrawingArea<DB, Shift>, Box<dyn std::error::Error + Send + Sync>>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    if entries.is_empty() {
        return Ok(area.clone());
    }
    let style = font(LEGEND_PX + 1);
    let (w, _) = area.dim_in_pixel();
    let usable = (w as i32 - 40).max(200);
    let mut rows: Vec<Vec<(usize, i32)>> = vec![Vec::new()];
    let mut row_w = 0;
    for (i, (text, _)) in entries.iter().enumerate() {
        let tw = area.estimate_text_size(text, &style)?.0 as i32;
        let ew = 30 + tw + 26;
        if row_w + ew > usable && !rows.last().is_some_and(Vec::is_empty) {
            rows.push(Vec::new());
            row_w = 0;
        }
        if let Some(r) = rows.last_mut() {
            r.push((i, ew));
        }
        row_w += ew;
    }
    let row_h = 28;
    let height = rows.len() as i32 * row_h + 10;
    let (strip, rest) = area.split_vertically(height);
    for (ri, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(_, ew)| ew).sum();
        let mut x = (w as i32 - total) / 2;
        let yc = 5 + ri as i32 * row_h + row_h / 2;
        for &(i, ew) in row {
            let (text, ls) = &entries[i];
            strip.draw(&swatch(*ls, x, yc))?;
            strip.draw(&Text::new(
                text.clone(),
                (x + 30, yc - (LEGEND_PX as i32 + 1) / 2 - 1),
                style.clone(),
            ))?;
            x += ew;
        }
    }
    Ok(rest)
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
        let pieces = clip_y(
            &[(0.0, 1.0), (1.0, 0.0), (2.0, 1.0), (3.0, 1.0)],
            0.1,
            10.0,
            true,
        );
        assert_eq!(pieces.len(), 2);
    }

    #[test]
    fn spans_and_ticks() {
        assert_eq!(span([1.0, 1.0].into_iter(), 0.1), (0.5, 1.5));
        assert_eq!(log_span([0.002, 3.0].into_iter()), (1e-3, 10.0));
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(200.0), "200");
        assert_eq!(tick(1e-4), "1e-4");
        assert_eq!(tick(-2.25e-5), "-2.25e-5");
        assert_eq!(tick(-1e-16), "0");
        assert_eq!(tick(-0.0), "0");
    }
}
