//! The report's figures, one function per figure of the paper (§4.2, Figures 4–9), each drawing
//! onto any plotters backend. [`Ctx`] holds what every figure shares: the vehicles with their
//! styles, the faults that fired, the time axis and the decimation budget.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use shoal_protocol::{FaultAction, FaultQuantity};

use super::chart::{
    Dash, DrawResult, GREY, LABEL_PX, LEADER_RED, Line, LineStyle, Panel, TICK_PX, TITLE_PX, VLine,
    decimate, draw_line, font, in_time, legend_strip, log_span, panel, sig, span, tick,
    vehicle_color,
};
use super::data::{
    BHAT, DOF_SUFFIX, ERR, LAMBDA, NodeSeries, PSI, RunData, SPEED, T, TAU, THETA, W_HAT, X, Y, Z,
};
use crate::scenario::{ControllerKind, VehicleKind};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    Leader,
    Usv,
    Auv,
}

/// A node of the run as the figures draw it.
#[derive(Debug, Clone)]
pub(super) struct Vehicle<'a> {
    pub id: u32,
    pub name: String,
    pub kind: Kind,
    pub daftc: bool,
    pub offset: Option<[f64; 3]>,
    /// Time-series style (solid).
    pub style: LineStyle,
    /// Figure 4's track style: leader solid, USVs dashed, AUVs dotted (the paper's solid, dashed
    /// and dash-dotted).
    pub track: LineStyle,
    pub series: Option<&'a NodeSeries>,
}

/// A fault that fired, as the figures mark it.
#[derive(Debug, Clone)]
pub(super) struct FaultMark {
    pub at_s: f64,
    pub until_s: Option<f64>,
    pub target: Option<u32>,
    /// Full-layout channel index (0..6) of an actuator fault.
    pub channel: Option<usize>,
    pub action: Option<FaultAction>,
    pub label: String,
    /// For the markers on time axes, e.g. "USV 2 surge λ 0.75".
    pub short: String,
}

pub(super) struct Ctx<'a> {
    pub run: &'a RunData,
    /// The leader first, then every vehicle by id.
    pub vehicles: Vec<Vehicle<'a>>,
    pub faults: Vec<FaultMark>,
    pub t: (f64, f64),
    /// Decimation buckets per series (≈ half the points drawn per line).
    pub buckets: usize,
    /// Too many vehicles to name each in a legend: one entry per group instead.
    pub grouped: bool,
    /// Set while drawing the PNG (see [`super::chart::draw_line`]).
    pub bitmap: bool,
}

const FULL_CHANNEL: [&str; 6] = ["surge", "sway", "heave", "roll", "pitch", "yaw"];

/// Unit of a full-layout force/moment channel.
fn force_unit(i: usize) -> &'static str {
    if i < 3 { "N" } else { "N·m" }
}

impl<'a> Ctx<'a> {
    pub(super) fn new(run: &'a RunData) -> Self {
        let tr = &run.trajectory;
        let mut vehicles = vec![Vehicle {
            id: 0,
            name: "leader".into(),
            kind: Kind::Leader,
            daftc: false,
            offset: Some([0.0; 3]),
            style: LineStyle::solid(LEADER_RED, 2),
            track: LineStyle::solid(LEADER_RED, 2),
            series: tr.node(0),
        }];
        let (mut usvs, mut auvs) = (0, 0);
        for v in &run.scenario.vehicles {
            let is_auv = v.kind == VehicleKind::Auv;
            let n = if is_auv { &mut auvs } else { &mut usvs };
            let color = vehicle_color(is_auv, *n);
            *n += 1;
            let style = LineStyle::solid(color, 2);
            vehicles.push(Vehicle {
                id: v.id,
                name: v.name.clone(),
                kind: if is_auv { Kind::Auv } else { Kind::Usv },
                daftc: v.controller == ControllerKind::Daftc,
                offset: v.offset_ned_m,
                style,
                track: style.with_dash(if is_auv { Dash::Dotted } else { Dash::Dashed }),
                series: tr.node(v.id),
            });
        }
        let count = vehicles.len();
        let grouped = count > 12;
        if grouped {
            // The legend names groups, so each group is one colour.
            for v in vehicles.iter_mut().skip(1) {
                let color = vehicle_color(v.kind == Kind::Auv, 0);
                v.style.color = color;
                v.track.color = color;
            }
        }
        let faults = fault_marks(run);
        // ~60 000 points per panel in all keeps a 100-vehicle SVG in megabytes, not hundreds.
        let buckets = (30_000 / count.max(1)).clamp(150, 700);
        Self {
            run,
            vehicles,
            faults,
            t: {
                // A run of one recorded instant still needs a time axis of some width.
                let (t0, t1) = tr.t_range();
                (t0, if t1 > t0 { t1 } else { t0 + 1.0 })
            },
            buckets,
            grouped,
            bitmap: false,
        }
    }

    /// A time-series panel over the run with the defaults every figure uses.
    fn panel<'p>(
        &self,
        title: &'p str,
        y_label: &'p str,
        y: (f64, f64),
        lines: &'p [Line],
        vlines: &'p [VLine],
    ) -> Panel<'p> {
        Panel {
            title,
            x_label: "t (s)",
            y_label,
            x: self.t,
            y,
            log_y: false,
            lines,
            vlines,
            legend: None,
            note: None,
            shade: None,
            bitmap: self.bitmap,
        }
    }

    /// The figure-wide legend: every node drawn (or only followers), by the legend policy.
    fn legend(&self, followers_only: bool, track: bool) -> Vec<(String, LineStyle)> {
        self.vehicles
            .iter()
            .filter(|v| v.series.is_some() && (!followers_only || v.daftc))
            .filter_map(|v| {
                self.label(v)
                    .map(|l| (l, if track { v.track } else { v.style }))
            })
            .collect()
    }

    pub(super) fn followers(&self) -> impl Iterator<Item = &Vehicle<'a>> {
        self.vehicles.iter().filter(|v| v.daftc)
    }

    fn has_auv(&self) -> bool {
        self.vehicles.iter().any(|v| v.kind == Kind::Auv)
    }

    /// The legend entry of vehicle `v` under the legend policy.
    fn label(&self, v: &Vehicle) -> Option<String> {
        if !self.grouped || v.kind == Kind::Leader {
            return Some(v.name.clone());
        }
        let first = self.vehicles.iter().find(|w| w.kind == v.kind)?;
        if first.id != v.id {
            return None;
        }
        let n = self.vehicles.iter().filter(|w| w.kind == v.kind).count();
        Some(match v.kind {
            Kind::Usv => format!("USVs ({n})"),
            Kind::Auv => format!("AUVs ({n})"),
            Kind::Leader => v.name.clone(),
        })
    }

    /// Every node's series of `slot` (mapped by `f`), the leader last and thin: it is the
    /// reference, and a follower with a zero offset on that axis would otherwise hide it.
    fn all_lines(&self, slot: usize, f: impl Fn(f64) -> f64) -> Vec<Line> {
        let mut lines: Vec<Line> = self
            .vehicles
            .iter()
            .skip(1)
            .filter_map(|v| self.line(v, slot, &f))
            .collect();
        if let Some(mut lead) = self.vehicles.first().and_then(|v| self.line(v, slot, &f)) {
            lead.style = lead.style.with_width(1);
            lines.push(lead);
        }
        lines
    }

    /// The decimated time series of `slot` (mapped by `f`) of vehicle `v`.
    fn line(&self, v: &Vehicle, slot: usize, f: &impl Fn(f64) -> f64) -> Option<Line> {
        let s = v.series?;
        if !s.has(slot) {
            return None;
        }
        let pts: Vec<(f64, f64)> = s.points(slot).into_iter().map(|(t, y)| (t, f(y))).collect();
        Some(Line {
            label: self.label(v),
            points: decimate(&pts, self.buckets),
            style: v.style,
            markers: false,
        })
    }

    fn fault_lines(&self) -> Vec<VLine> {
        self.faults
            .iter()
            .map(|f| VLine {
                x: f.at_s,
                label: Some(f.short.clone()),
            })
            .collect()
    }
}

/// The faults of metrics.json (the ones that fired), with the scenario's action for each.
fn fault_marks(run: &RunData) -> Vec<FaultMark> {
    let name = |id: u32| {
        run.scenario
            .vehicles
            .iter()
            .find(|v| v.id == id)
            .map_or_else(|| format!("node {id}"), |v| v.name.clone())
    };
    run.metrics
        .faults
        .iter()
        .map(|f| {
            let action = run
                .scenario
                .faults
                .iter()
                .find(|s| {
                    (s.at_s - f.at_s).abs() < 1e-9
                        && s.action.kind_name() == f.kind
                        && s.action.vehicle() == f.target
                })
                .map(|s| s.action);
            let channel = match (action, f.target) {
                (Some(a), Some(id)) => a.actuator().and_then(|c| {
                    let kind = run
                        .scenario
                        .vehicles
                        .iter()
                        .find(|v| v.id == id)
                        .map_or(shoal_protocol::VehicleKind::Auv, |v| v.kind);
                    kind.full_index().get(c).copied()
                }),
                _ => None,
            };
            let what = match (f.target, &f.link) {
                (Some(id), _) => name(id),
                (None, Some(link)) => link.clone(),
                (None, None) => String::new(),
            };
            let mut label = format!("{} {what}", f.kind);
            if let Some(c) = &f.channel {
                label.push(' ');
                label.push_str(c);
            }
            if let Some(v) = f.value {
                label.push_str(&format!(" {}", tick(v)));
            }
            let short = match (action, &f.channel, f.value) {
                (Some(FaultAction::Effectiveness { .. }), Some(c), Some(v)) => {
                    format!("{what} {c} λ {}", tick(v))
                }
                (Some(FaultAction::Bias { .. }), Some(c), Some(v)) => {
                    format!(
                        "{what} {c} b {}{}",
                        if v >= 0.0 { "+" } else { "" },
                        tick(v)
                    )
                }
                (_, Some(c), _) => format!("{what} {c} {}", f.kind),
                _ => format!("{} {what}", f.kind),
            };
            FaultMark {
                short,
                at_s: f.at_s,
                until_s: f.until_s,
                target: f.target,
                channel,
                action,
                label,
            }
        })
        .collect()
}

/// Split `area` into `n` rows of equal height.
fn rows<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    n: usize,
) -> Vec<DrawingArea<DB, Shift>> {
    area.split_evenly((n.max(1), 1))
}

/// Figure 5: x, y and −z of every node over time.
pub(super) fn fig5<DB>(ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(
        "Figure 5 — positions over time (NED; depth shown as −z)",
        font(TITLE_PX),
    )?;
    let root = legend_strip(&root, &ctx.legend(false, false))?;
    let areas = rows(&root, 3);
    let vlines = ctx.fault_lines();
    let specs: [(&str, &str, usize, f64); 3] = [
        ("x (north)", "x (m)", X, 1.0),
        ("y (east)", "y (m)", Y, 1.0),
        ("−z (AUVs below the surface)", "−z (m)", Z, -1.0),
    ];
    for (i, (title, ylab, slot, sign)) in specs.into_iter().enumerate() {
        let lines = ctx.all_lines(slot, |y| sign * y);
        let y = span(
            lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)),
            0.08,
        );
        panel(&areas[i], &ctx.panel(title, ylab, y, &lines, &vlines))?;
    }
    Ok(())
}

/// Figure 6: speed, yaw and AUV pitch over time.
pub(super) fn fig6<DB>(ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled("Figure 6 — speed, heading and AUV pitch", font(TITLE_PX))?;
    let root = legend_strip(&root, &ctx.legend(false, false))?;
    let areas = rows(&root, 3);
    let vlines = ctx.fault_lines();

    let speed = ctx.all_lines(SPEED, |y| y);
    // The first seconds' transients would flatten the tracking; scale to the rest and say so.
    let (y, note) = robust_span(&speed, ctx.t, 0.1, "m/s");
    let (y, note) = at_least(y, MIN_SPEED_SPAN, "m/s", note);
    let mut p = ctx.panel("speed ‖(u, v, w)‖", "speed (m/s)", y, &speed, &vlines);
    p.note = note;
    panel(&areas[0], &p)?;

    let yaw = ctx.all_lines(PSI, |y| y);
    let y = span(yaw.iter().flat_map(|l| l.points.iter().map(|p| p.1)), 0.08);
    let (y, note) = at_least(y, MIN_ANGLE_SPAN, "rad", None);
    let mut p = ctx.panel("yaw ψ (unwrapped)", "ψ (rad)", y, &yaw, &vlines);
    p.note = note;
    panel(&areas[1], &p)?;

    let pitch: Vec<Line> = ctx
        .vehicles
        .iter()
        .filter(|v| v.kind == Kind::Auv)
        .filter_map(|v| ctx.line(v, THETA, &|y| y))
        .collect();
    let (y, note) = robust_span(&pitch, ctx.t, 0.1, "rad");
    let (y, note) = at_least(y, MIN_ANGLE_SPAN, "rad", note);
    let mut p = ctx.panel("AUV pitch θ", "θ (rad)", y, &pitch, &vlines);
    p.note = if pitch.is_empty() {
        Some("no AUVs in this run".to_string())
    } else {
        note
    };
    panel(&areas[2], &p)?;
    Ok(())
}

/// The y span of `lines` after the initial transient (the first 5 % of the run, at most 20 s),
/// and a note giving the whole run's range when that does not fit: only when clipping buys a
/// lot of resolution, so faults and later spikes stay in view.
fn robust_span(
    lines: &[Line],
    t: (f64, f64),
    pad: f64,
    unit: &str,
) -> ((f64, f64), Option<String>) {
    let skip = t.0 + (0.05 * (t.1 - t.0)).min(20.0);
    let raw = |late: bool| {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for l in lines {
            for p in l.points.iter().filter(|p| !late || p.0 >= skip) {
                if p.1.is_finite() {
                    lo = lo.min(p.1);
                    hi = hi.max(p.1);
                }
            }
        }
        (lo, hi)
    };
    let (alo, ahi) = raw(false);
    let (llo, lhi) = raw(true);
    let all = span([alo, ahi].into_iter(), pad);
    if !llo.is_finite() || !alo.is_finite() {
        return (all, None);
    }
    let late = span([llo, lhi].into_iter(), pad);
    if (late.1 - late.0) * 3.0 < all.1 - all.0 {
        (
            late,
            Some(format!(
                "y axis fitted to t ≥ {} s; the first {} s reach [{}, {}] {unit}",
                tick(skip),
                tick(skip - t.0),
                sig(alo),
                sig(ahi)
            )),
        )
    } else {
        (all, None)
    }
}

/// Widens `y` to at least `min_width` around its middle, so a quantity that barely moves (a
/// pitch of 1e-5 rad, a few hundredths of a newton) is not drawn as a violent swing. The note
/// states the scale and what the values really span; `prev` is a note already attached.
fn at_least(
    y: (f64, f64),
    min_width: f64,
    unit: &str,
    prev: Option<String>,
) -> ((f64, f64), Option<String>) {
    if y.1 - y.0 >= min_width {
        return (y, prev);
    }
    let mid = 0.5 * (y.0 + y.1);
    let note = format!(
        "y axis widened from [{}, {}] to {} {unit}",
        sig(y.0),
        sig(y.1),
        sig(min_width)
    );
    (
        (mid - 0.5 * min_width, mid + 0.5 * min_width),
        Some(prev.map_or(note.clone(), |p| format!("{p}; {note}"))),
    )
}

/// The narrowest axes: an angle over 2° (0.035 rad), a speed over 0.2 m/s, a force or moment
/// over 10 N or N·m – below those a vehicle is, to the eye, holding still.
const MIN_ANGLE_SPAN: f64 = 0.035;
const MIN_SPEED_SPAN: f64 = 0.2;
const MIN_FORCE_SPAN: f64 = 10.0;

/// Figure 7: formation-error norm of every follower, USVs and AUVs apart (log y), and one zoomed
/// panel around each fault.
pub(super) fn fig7<DB>(ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(
        "Figure 7 — formation error ‖p_i − p_0 − h_i‖ of every follower",
        font(TITLE_PX),
    )?;
    let root = legend_strip(&root, &ctx.legend(true, false))?;
    let vlines = ctx.fault_lines();
    let groups: Vec<(&str, Kind)> = [("USVs", Kind::Usv), ("AUVs", Kind::Auv)]
        .into_iter()
        .filter(|(_, k)| ctx.followers().any(|v| v.kind == *k))
        .collect();
    let insets: Vec<&FaultMark> = ctx.faults.iter().take(4).collect();
    let (top, bottom) = if insets.is_empty() {
        (root.clone(), None)
    } else {
        let h = root.dim_in_pixel().1 as i32;
        let (a, b) = root.split_vertically(h * 62 / 100);
        (a, Some(b))
    };
    let areas = rows(&top, groups.len().max(1));
    if groups.is_empty() {
        panel(
            &areas[0],
            &ctx.panel(
                "no closed-loop followers in this run",
                "error (m)",
                (0.0, 1.0),
                &[],
                &vlines,
            ),
        )?;
    }
    let window = ctx.run.metrics.window_s;
    for (i, (name, kind)) in groups.iter().enumerate() {
        let lines: Vec<Line> = ctx
            .followers()
            .filter(|v| v.kind == *kind)
            .filter_map(|v| ctx.line(v, ERR, &|y| y))
            .collect();
        let y = log_span(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
        let title = format!(
            "{name} (log scale; shaded: metrics window [{}, {}] s)",
            tick(window[0]),
            tick(window[1])
        );
        let mut p = ctx.panel(&title, "error (m)", y, &lines, &vlines);
        p.log_y = true;
        p.shade = Some((window[0], window[1]));
        panel(&areas[i], &p)?;
    }
    if let Some(bottom) = bottom {
        let cells = bottom.split_evenly((1, insets.len()));
        for (cell, f) in cells.iter().zip(insets) {
            let t0 = (f.at_s - 10.0).max(ctx.t.0);
            let t1 = (f.at_s + 40.0).min(ctx.t.1);
            // The target among its own kind: USV and AUV errors differ by an order of magnitude.
            let kind = f
                .target
                .and_then(|id| ctx.vehicles.iter().find(|v| v.id == id))
                .map(|v| v.kind);
            let mut lines: Vec<Line> = ctx
                .followers()
                .filter(|v| kind.is_none_or(|k| k == v.kind))
                .filter_map(|v| {
                    let s = v.series?;
                    let pts = in_time(&s.points(ERR), t0, t1);
                    if pts.is_empty() {
                        return None;
                    }
                    let target = f.target == Some(v.id);
                    Some(Line {
                        label: Some(if target {
                            format!("{} (target)", v.name)
                        } else {
                            v.name.clone()
                        })
                        .filter(|_| target || !ctx.grouped),
                        points: decimate(&pts, ctx.buckets),
                        style: match (target, ctx.grouped) {
                            (true, true) => LineStyle::solid(BLACK, 2),
                            (true, false) => v.style.with_width(2),
                            (false, _) => v.style.with_width(1),
                        },
                        markers: false,
                    })
                })
                .collect();
            // The target on top.
            lines.sort_by_key(|l| l.style.width);
            let hi = lines
                .iter()
                .flat_map(|l| l.points.iter().map(|p| p.1))
                .fold(0.0f64, f64::max);
            let title = format!("zoom t = {} s: {}", tick(f.at_s), f.label);
            let marker = [VLine {
                x: f.at_s,
                label: None,
            }];
            let mut p = ctx.panel(
                &title,
                "error (m)",
                (0.0, if hi > 0.0 { hi * 1.15 } else { 1.0 }),
                &lines,
                &marker,
            );
            p.x = (t0, t1.max(t0 + 1.0));
            p.legend = Some(SeriesLabelPosition::UpperRight);
            panel(cell, &p)?;
        }
    }
    Ok(())
}

/// The intervals between consecutive triggers of a follower, at the later trigger.
fn intervals(times: &[f64]) -> Vec<(f64, f64)> {
    times.windows(2).map(|w| (w[1], w[1] - w[0])).collect()
}

/// Figure 8: (a) control inputs per channel, every follower; (b) inter-event intervals.
pub(super) fn fig8<DB>(ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(
        "Figure 8 — (a) control inputs τ, (b) event-triggering intervals",
        font(TITLE_PX),
    )?;
    let root = legend_strip(&root, &ctx.legend(true, false))?;
    let h = root.dim_in_pixel().1 as i32;
    let (top, bottom) = root.split_vertically(h * 64 / 100);
    let mut channels = vec![0usize, 1];
    if ctx.has_auv() {
        channels.push(2);
    }
    channels.push(5);
    let cells = top.split_evenly((2, 2));
    let vlines = ctx.fault_lines();
    for (cell, &c) in cells.iter().zip(&channels) {
        let lines: Vec<Line> = ctx
            .followers()
            .filter_map(|v| ctx.line(v, TAU + c, &|y| y))
            .collect();
        let unit = force_unit(c);
        let (y, note) = robust_span(&lines, ctx.t, 0.1, unit);
        let (y, note) = at_least(y, MIN_FORCE_SPAN, unit, note);
        let title = format!("(a) τ_{} ({})", DOF_SUFFIX[c], FULL_CHANNEL[c]);
        let ylab = format!("τ_{} ({unit})", DOF_SUFFIX[c]);
        let mut p = ctx.panel(&title, &ylab, y, &lines, &vlines);
        p.note = note;
        panel(cell, &p)?;
    }

    let mut last: Option<f64> = None;
    let lines: Vec<Line> = ctx
        .followers()
        .filter_map(|v| {
            let times = ctx.run.events.triggers.get(&v.id)?;
            if let Some(&t) = times.last() {
                last = Some(last.map_or(t, |l: f64| l.max(t)));
            }
            let pts = intervals(times);
            if pts.is_empty() {
                return None;
            }
            Some(Line {
                label: None,
                points: pts,
                style: v.style.with_width(1),
                markers: true,
            })
        })
        .collect();
    let y = log_span(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    let total: usize = ctx
        .followers()
        .map(|v| ctx.run.events.triggers.get(&v.id).map_or(0, Vec::len))
        .sum();
    let note = format!(
        "{total} follower triggers in all{}",
        last.map_or_else(String::new, |t| format!("; the last at t = {} s", tick(t)))
    );
    let title = "(b) interval since the previous trigger, per follower (log scale)";
    // When every trigger falls in the first part of the run, a zoom on it beside the whole run
    // keeps the points readable.
    let zoom_to = last
        .map(|t| t.max(ctx.t.0 + 1.0) * 1.1)
        .filter(|&t| t < ctx.t.0 + 0.2 * (ctx.t.1 - ctx.t.0));
    let mut p = ctx.panel(title, "interval (s)", y, &lines, &vlines);
    p.log_y = true;
    p.note = Some(note);
    if let Some(t1) = zoom_to {
        let w = bottom.dim_in_pixel().0 as i32;
        let (left, right) = bottom.split_horizontally(w * 38 / 100);
        let zoom_title = format!("(b) zoom on t ≤ {} s, where every trigger is", sig(t1));
        let mut z = ctx.panel(&zoom_title, "interval (s)", y, &lines, &vlines);
        z.log_y = true;
        z.x = (ctx.t.0, t1);
        panel(&left, &z)?;
        p.title = "(b) the whole run";
        panel(&right, &p)?;
    } else {
        panel(&bottom, &p)?;
    }
    Ok(())
}

/// The true value of λ (`of_lambda`) or b of channel `c` of vehicle `id` over time, from the
/// faults that set it: (t, value) steps, or None if no fault sets it (intermittent faults are
/// not drawn).
fn truth(ctx: &Ctx, id: u32, c: usize, of_lambda: bool) -> Option<Vec<(f64, f64)>> {
    let base = if of_lambda { 1.0 } else { 0.0 };
    let mut pts = Vec::new();
    for f in ctx
        .faults
        .iter()
        .filter(|f| f.target == Some(id) && f.channel == Some(c))
    {
        let end = f.until_s.unwrap_or(ctx.t.1).min(ctx.t.1);
        let step = |pts: &mut Vec<(f64, f64)>, value: f64| {
            pts.extend([
                (ctx.t.0, base),
                (f.at_s, base),
                (f.at_s, value),
                (end, value),
            ]);
            if end < ctx.t.1 {
                pts.extend([(end, base), (ctx.t.1, base)]);
            }
        };
        match f.action? {
            FaultAction::Effectiveness { value, .. } if of_lambda => step(&mut pts, value),
            FaultAction::Bias { value, .. } if !of_lambda => step(&mut pts, value),
            FaultAction::Ramp { of, value, .. }
                if (of == FaultQuantity::Effectiveness) == of_lambda =>
            {
                pts.extend([
                    (ctx.t.0, base),
                    (f.at_s, base),
                    (end, value),
                    (ctx.t.1, value),
                ]);
            }
            _ => {}
        }
    }
    (!pts.is_empty()).then_some(pts)
}

/// Channels Figure 9 (a) shows at most.
const MAX_PICKS: usize = 8;

fn dashed_black() -> LineStyle {
    LineStyle::solid(BLACK, 2).with_dash(Dash::Dashed)
}

/// The channels Figure 9 follows.
struct Picks {
    /// The faults' (vehicle, channel) pairs, in the order they fired: panel (d) shows these.
    faulted: Vec<(u32, usize)>,
    /// The faulted pairs, then the ones whose λ̂ strays furthest from 1, up to [`MAX_PICKS`]
    /// (the first followers' surge when there are none): panel (a) shows these.
    shown: Vec<(u32, usize)>,
}

impl Picks {
    fn of(ctx: &Ctx) -> Self {
        let mut shown: Vec<(u32, usize)> = Vec::new();
        for f in &ctx.faults {
            if let (Some(id), Some(c)) = (f.target, f.channel)
                && !shown.contains(&(id, c))
            {
                shown.push((id, c));
            }
        }
        let faulted = shown.clone();
        let mut straying: Vec<(f64, u32, usize)> = Vec::new();
        for v in ctx.followers() {
            let Some(s) = v.series else { continue };
            for c in 0..6 {
                let lowest = s
                    .rows
                    .iter()
                    .map(|r| r[LAMBDA + c])
                    .filter(|x| x.is_finite())
                    .fold(f64::INFINITY, f64::min);
                if lowest.is_finite() && lowest < 0.99 && !shown.contains(&(v.id, c)) {
                    straying.push((lowest, v.id, c));
                }
            }
        }
        straying.sort_by(|a, b| a.0.total_cmp(&b.0));
        shown.extend(straying.iter().map(|&(_, id, c)| (id, c)));
        shown.truncate(MAX_PICKS);
        if shown.is_empty() {
            shown.extend(ctx.followers().take(MAX_PICKS).map(|v| (v.id, 0)));
        }
        Self { faulted, shown }
    }

    /// A vehicle keeps its colour; its second and third channels are dashed and dotted.
    fn style(&self, ctx: &Ctx, id: u32, c: usize) -> LineStyle {
        let color = ctx
            .vehicles
            .iter()
            .find(|v| v.id == id)
            .map_or(GREY, |v| v.style.color);
        let nth = self
            .shown
            .iter()
            .take_while(|&&p| p != (id, c))
            .filter(|p| p.0 == id)
            .count();
        let dash = [Dash::Solid, Dash::Dashed, Dash::Dotted][nth % 3];
        LineStyle::solid(color, 2).with_dash(dash)
    }
}

/// The estimate of each of `channels`, λ̂ (`of_lambda`) or b̂, each followed by its true value
/// dashed black where a fault sets one.
fn estimate_lines(
    ctx: &Ctx,
    picks: &Picks,
    channels: &[(u32, usize)],
    of_lambda: bool,
) -> Vec<Line> {
    let (slot, symbol) = if of_lambda {
        (LAMBDA, "λ")
    } else {
        (BHAT, "b")
    };
    let mut lines: Vec<Line> = Vec::new();
    for &(id, c) in channels {
        let Some(v) = ctx.vehicles.iter().find(|v| v.id == id) else {
            continue;
        };
        let Some(s) = v.series else { continue };
        let pts = s.points(slot + c);
        if pts.is_empty() {
            continue;
        }
        let label = if of_lambda {
            format!("{} {}", v.name, FULL_CHANNEL[c])
        } else {
            format!("{} {} ({})", v.name, FULL_CHANNEL[c], force_unit(c))
        };
        lines.push(Line {
            label: Some(label),
            points: decimate(&pts, ctx.buckets),
            style: picks.style(ctx, id, c),
            markers: false,
        });
        if let Some(tp) = truth(ctx, id, c, of_lambda) {
            lines.push(Line {
                label: Some(format!("true {symbol} of {} {}", v.name, FULL_CHANNEL[c])),
                points: tp,
                style: dashed_black(),
                markers: false,
            });
        }
    }
    lines
}

/// Figure 9: λ̂ of the faulted (and any straying) channels with their true values, ‖Ŵ‖ and ‖b̂‖
/// per follower, and b̂ of the faulted channels with their true bias. (Figure text avoids
/// combining accents: plotters' glyph placement drops their negative bearing.)
pub(super) fn fig9<DB>(ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(
        "Figure 9 — adaptive estimates of λ, W and b",
        font(TITLE_PX),
    )?;
    let root = legend_strip(&root, &ctx.legend(true, false))?;
    let cells = root.split_evenly((2, 2));
    let vlines = ctx.fault_lines();
    let picks = Picks::of(ctx);
    fig9_lambda(ctx, &cells[0], &picks, &vlines)?;
    fig9_weights(ctx, &cells[1], &vlines)?;
    fig9_bias_norm(ctx, &cells[2], &vlines)?;
    fig9_bias(ctx, &cells[3], &picks, &vlines)
}

/// Figure 9 (a): λ̂ of the faulted channels first, then of the channels that stray furthest
/// from 1.
fn fig9_lambda<DB>(
    ctx: &Ctx,
    area: &DrawingArea<DB, Shift>,
    picks: &Picks,
    vlines: &[VLine],
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let lam = estimate_lines(ctx, picks, &picks.shown, true);
    let (lo, _) = span(lam.iter().flat_map(|l| l.points.iter().map(|p| p.1)), 0.05);
    let title = if picks.faulted.is_empty() {
        "(a) effectiveness estimate λ: the channels furthest from 1"
    } else {
        "(a) effectiveness estimate λ: faulted channels, then any straying"
    };
    let mut p = ctx.panel(title, "λ estimate", (lo.min(0.95), 1.02), &lam, vlines);
    p.legend = Some(SeriesLabelPosition::LowerLeft);
    panel(area, &p)
}

/// Figure 9 (b): ‖Ŵ‖ per follower.
fn fig9_weights<DB>(ctx: &Ctx, area: &DrawingArea<DB, Shift>, vlines: &[VLine]) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let w: Vec<Line> = ctx
        .followers()
        .filter_map(|v| ctx.line(v, W_HAT, &|y| y))
        .collect();
    let y = span(w.iter().flat_map(|l| l.points.iter().map(|p| p.1)), 0.08);
    panel(
        area,
        &ctx.panel(
            "(b) RBFNN weight norm ‖Ŵ‖ per follower",
            "‖Ŵ‖",
            (y.0.max(0.0), y.1),
            &w,
            vlines,
        ),
    )
}

/// Figure 9 (c): ‖b̂‖ over the six channels, per follower.
fn fig9_bias_norm<DB>(ctx: &Ctx, area: &DrawingArea<DB, Shift>, vlines: &[VLine]) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let bnorm: Vec<Line> = ctx
        .followers()
        .filter_map(|v| {
            let s = v.series?;
            let pts: Vec<(f64, f64)> = s
                .rows
                .iter()
                .map(|r| {
                    let n2: f64 = (0..6)
                        .map(|c| r[BHAT + c])
                        .filter(|x| x.is_finite())
                        .map(|x| x * x)
                        .sum();
                    (r[T], n2.sqrt())
                })
                .collect();
            s.has(BHAT).then(|| Line {
                label: None,
                points: decimate(&pts, ctx.buckets),
                style: v.style,
                markers: false,
            })
        })
        .collect();
    let (y, note) = robust_span(&bnorm, ctx.t, 0.08, "");
    let mut p = ctx.panel(
        "(c) norm of the compensation estimate b, per follower",
        "‖b estimate‖",
        (y.0.max(0.0), y.1),
        &bnorm,
        vlines,
    );
    p.note = note;
    panel(area, &p)
}

/// Figure 9 (d): b̂ of the faulted channels (bias identification), the true bias dashed.
fn fig9_bias<DB>(
    ctx: &Ctx,
    area: &DrawingArea<DB, Shift>,
    picks: &Picks,
    vlines: &[VLine],
) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let bl = estimate_lines(ctx, picks, &picks.faulted, false);
    let (y, note) = robust_span(&bl, ctx.t, 0.1, "");
    let (y, note) = at_least(y, MIN_FORCE_SPAN, "N or N·m", note);
    let mut p = ctx.panel(
        "(d) compensation estimate b of each faulted channel",
        "b estimate (N or N·m)",
        y,
        &bl,
        vlines,
    );
    p.note = if bl.is_empty() {
        Some("no actuator fault in this run".to_string())
    } else {
        note
    };
    p.legend = Some(SeriesLabelPosition::UpperLeft);
    panel(area, &p)
}

/// Instants at which Figure 4 draws the formation: the start, three in between and the end.
fn snapshot_times(t: (f64, f64)) -> Vec<f64> {
    (0..5).map(|i| t.0 + (t.1 - t.0) * i as f64 / 4.0).collect()
}

/// Followers in polygon order: by the angle of their slot around the slots' centroid.
fn polygon_order<'a>(ctx: &'a Ctx) -> Vec<&'a Vehicle<'a>> {
    let mut f: Vec<&Vehicle> = ctx.followers().filter(|v| v.offset.is_some()).collect();
    let n = f.len().max(1) as f64;
    let (cx, cy) = f.iter().fold((0.0, 0.0), |(a, b), v| {
        let h = v.offset.unwrap_or_default();
        (a + h[0] / n, b + h[1] / n)
    });
    f.sort_by(|a, b| {
        let ang = |v: &Vehicle| {
            let h = v.offset.unwrap_or_default();
            (h[1] - cy).atan2(h[0] - cx)
        };
        ang(a).total_cmp(&ang(b))
    });
    f
}

/// (x, −z, y): plotters' 3D y axis is the vertical one.
type Point3 = (f64, f64, f64);

/// Formation polygons are drawn for up to this many followers; beyond, only markers.
const MAX_POLYGON: usize = 12;

/// What Figure 4's three views share: every track, the ranges over them, and the formation at
/// five instants.
struct Scene<'a> {
    /// Each node's track as (x, −z, y), decimated by time.
    tracks: Vec<(&'a Vehicle<'a>, Vec<Point3>)>,
    xr: (f64, f64),
    yr: (f64, f64),
    /// Of −z, at least [−1, 1] m so that a surface-only run still has a vertical axis.
    zr: (f64, f64),
    snaps: Vec<f64>,
    /// The followers in polygon order.
    order: Vec<&'a Vehicle<'a>>,
    /// Whether the formation is drawn as a polygon (3 to [`MAX_POLYGON`] followers).
    polygons: bool,
}

impl<'a> Scene<'a> {
    fn of(ctx: &'a Ctx) -> Self {
        let order = polygon_order(ctx);
        let polygons = order.len() >= 3 && order.len() <= MAX_POLYGON;
        let all_rows = || {
            ctx.vehicles
                .iter()
                .filter_map(|v| v.series)
                .flat_map(|s| s.rows.iter())
        };
        let zr = span(all_rows().map(|r| -r[Z]), 0.1);
        Self {
            tracks: ctx
                .vehicles
                .iter()
                .filter_map(|v| Some((v, track(v.series?))))
                .collect(),
            xr: span(all_rows().map(|r| r[X]), 0.03),
            yr: span(all_rows().map(|r| r[Y]), 0.05),
            zr: (zr.0.min(-1.0), zr.1.max(1.0)),
            snaps: snapshot_times(ctx.t),
            order,
            polygons,
        }
    }
}

/// A node's track as (x, −z, y), decimated by time only: tracks are smooth, and a few hundred
/// points keep consecutive points pixels apart (repeated pixels upset thick-line joins).
fn track(s: &NodeSeries) -> Vec<Point3> {
    let step = (s.rows.len() / 600).max(1);
    let mut pts: Vec<Point3> = s
        .rows
        .iter()
        .step_by(step)
        .map(|r| (r[X], -r[Z], r[Y]))
        .filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite())
        .collect();
    if let Some(last) = s.rows.last() {
        pts.push((last[X], -last[Z], last[Y]));
    }
    pts
}

/// Dash length and gap, in points, of a track drawn as a `DashedLineSeries`.
fn dash_pattern(dash: Dash) -> (u32, u32) {
    match dash {
        Dash::Solid => (1000, 1),
        Dash::Dashed => (7, 4),
        Dash::Dotted => (2, 4),
    }
}

/// The polygon through `points`, closed on its first point.
fn closed<P: Copy>(mut points: Vec<P>) -> Vec<P> {
    if let Some(first) = points.first().copied() {
        points.push(first);
    }
    points
}

/// Figure 4: 3D trajectories with the formation at five instants, the x–y view, and a zoom on the
/// formation at the end of the run.
pub(super) fn fig4<DB>(ctx: &Ctx, root: &DrawingArea<DB, Shift>) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(
        "Figure 4 — trajectories: 3D (x, y, −z) and x–y plane",
        font(TITLE_PX),
    )?;
    let root = legend_strip(&root, &ctx.legend(false, true))?;
    let (w, h) = root.dim_in_pixel();
    let (left, right) = root.split_horizontally((w as i32) * 52 / 100);
    let (top_right, bottom_right) = right.split_vertically((h as i32) * 50 / 100);
    let scene = Scene::of(ctx);
    fig4_3d(ctx, &left, &scene)?;
    fig4_plane(ctx, &top_right, &scene)?;
    fig4_zoom(ctx, &bottom_right, &scene)
}

/// Figure 4's 3D view: plotters' y axis is the vertical one, so (x, −z, y).
fn fig4_3d<DB>(ctx: &Ctx, area: &DrawingArea<DB, Shift>, sc: &Scene) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (xr, yr, zr) = (sc.xr, sc.yr, sc.zr);
    let mut chart = ChartBuilder::on(area)
        .caption("3D view", font(TITLE_PX - 2))
        .margin(16)
        .build_cartesian_3d(xr.0..xr.1, zr.0..zr.1, yr.0..yr.1)?;
    chart.with_projection(|mut p| {
        p.yaw = 0.62;
        p.pitch = 0.32;
        p.scale = 0.82;
        p.into_matrix()
    });
    chart
        .configure_axes()
        .label_style(font(TICK_PX - 2))
        .light_grid_style(RGBColor(232, 232, 232))
        .bold_grid_style(RGBColor(205, 205, 205))
        .max_light_lines(2)
        .x_labels(5)
        .y_labels(4)
        .z_labels(5)
        .x_formatter(&|v| tick(*v))
        .y_formatter(&|v| tick(*v))
        .z_formatter(&|v| tick(*v))
        .draw()?;
    for (v, pts) in &sc.tracks {
        let (size, gap) = dash_pattern(v.track.dash);
        chart.draw_series(DashedLineSeries::new(
            pts.clone(),
            size,
            gap,
            v.track.shape(),
        ))?;
    }
    for &t in &sc.snaps {
        let at = |v: &Vehicle| v.series.and_then(|s| s.at(t)).map(|r| (r[X], -r[Z], r[Y]));
        if sc.polygons {
            let poly = closed(sc.order.iter().filter_map(|v| at(v)).collect());
            chart.draw_series(LineSeries::new(poly, BLACK.mix(0.75).stroke_width(1)))?;
        }
        chart.draw_series(
            ctx.vehicles
                .iter()
                .filter_map(|v| at(v).map(|p| Circle::new(p, 4, v.style.color.filled()))),
        )?;
    }
    // Axis titles at the ends of the axes (plotters' 3D axes have none).
    let label = font(LABEL_PX - 2);
    let (dx, dy) = (xr.1 - xr.0, yr.1 - yr.0);
    chart.draw_series([
        Text::new(
            "x north (m)",
            (xr.0 + 0.35 * dx, zr.0, yr.1 + 0.2 * dy),
            label.clone(),
        ),
        Text::new(
            "y east (m)",
            (xr.1 + 0.12 * dx, zr.0, yr.0 + 0.35 * dy),
            label.clone(),
        ),
        Text::new(
            "−z (m)",
            (xr.0, zr.1 + 0.08 * (zr.1 - zr.0), yr.1),
            label.clone(),
        ),
    ])?;
    Ok(())
}

/// A chart of Figure 4's x–y views.
type PlaneChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart of the x–y plane over `x` × `y` with Figure 4's axes and grid.
fn plane_chart<'a, DB>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<PlaneChart<'a, DB>, Box<dyn std::error::Error + Send + Sync>>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(title, font(TITLE_PX - 4))
        .margin(12)
        .x_label_area_size(46)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc("x north (m)")
        .y_desc("y east (m)")
        .axis_desc_style(font(LABEL_PX - 1))
        .label_style(font(TICK_PX - 1))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .max_light_lines(1)
        .draw()?;
    Ok(chart)
}

/// Figure 4's x–y plane: every track, and the formation at five instants.
fn fig4_plane<DB>(ctx: &Ctx, area: &DrawingArea<DB, Shift>, sc: &Scene) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let title = if sc.polygons {
        "x–y plane (formation drawn at 5 instants)"
    } else {
        "x–y plane (positions marked at 5 instants)"
    };
    let (xr, yr) = (sc.xr, sc.yr);
    let mut chart = plane_chart(area, title, xr.0..xr.1, yr.0..yr.1)?;
    for (v, pts) in &sc.tracks {
        let line = Line {
            label: None,
            points: pts.iter().map(|p| (p.0, p.2)).collect(),
            style: v.track,
            markers: false,
        };
        draw_line(&mut chart, &line, yr, false, ctx.bitmap)?;
    }
    for &t in &sc.snaps {
        let at = |v: &Vehicle| v.series.and_then(|s| s.at(t)).map(|r| (r[X], r[Y]));
        if sc.polygons {
            let poly = closed(sc.order.iter().filter_map(|v| at(v)).collect());
            chart.draw_series(LineSeries::new(poly, BLACK.mix(0.7).stroke_width(1)))?;
        }
        chart.draw_series(
            ctx.vehicles
                .iter()
                .filter_map(|v| at(v).map(|p| Circle::new(p, 3, v.style.color.filled()))),
        )?;
    }
    Ok(())
}

/// The zoom's box: centred on the positions at the end, with equal metres per pixel on both
/// axes.
struct Zoom {
    centre: (f64, f64),
    /// Half the box's width (x) and height (y), m.
    half: (f64, f64),
    /// Metres per pixel.
    mpp: f64,
}

impl Zoom {
    fn around(pos: &[(f64, f64)], pixels: (u32, u32)) -> Self {
        let (x0, x1) = span(pos.iter().map(|p| p.0), 0.0);
        let (y0, y1) = span(pos.iter().map(|p| p.1), 0.0);
        let (pw, ph) = pixels;
        // Plot area ≈ the cell less label areas.
        let (aw, ah) = ((pw as f64 - 100.0).max(50.0), (ph as f64 - 110.0).max(50.0));
        let need_w = (x1 - x0) * 1.3 + 10.0;
        let need_h = (y1 - y0) * 1.3 + 10.0;
        let mpp = (need_w / aw).max(need_h / ah);
        Self {
            centre: ((x0 + x1) / 2.0, (y0 + y1) / 2.0),
            half: (mpp * aw / 2.0, mpp * ah / 2.0),
            mpp,
        }
    }

    fn contains(&self, p: (f64, f64)) -> bool {
        (p.1 - self.centre.1).abs() <= self.half.1 && (p.0 - self.centre.0).abs() <= self.half.0
    }

    /// The runs of a track's points from `t_tail` on that fall inside the box, each point at
    /// least 2 px from the last one kept (repeated pixels upset thick-line joins).
    fn runs(&self, s: &NodeSeries, t_tail: f64) -> Vec<Vec<(f64, f64)>> {
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for r in s.rows.iter().filter(|r| r[T] >= t_tail) {
            let p = (r[X], r[Y]);
            let Some(run) = runs.last_mut() else { break };
            if !self.contains(p) {
                if !run.is_empty() {
                    runs.push(Vec::new());
                }
                continue;
            }
            let far = run
                .last()
                .is_none_or(|q| (q.0 - p.0).hypot(q.1 - p.1) >= 2.0 * self.mpp);
            if far {
                run.push(p);
            }
        }
        runs.retain(|r| r.len() > 1);
        runs
    }
}

/// Figure 4's zoom on the end of the run, equal aspect, with the last 10 % of the tracks.
fn fig4_zoom<DB>(ctx: &Ctx, area: &DrawingArea<DB, Shift>, sc: &Scene) -> DrawResult
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let t_end = ctx.t.1;
    let t_tail = ctx.t.1 - 0.1 * (ctx.t.1 - ctx.t.0);
    let at = |v: &Vehicle| v.series.and_then(|s| s.at(t_end)).map(|r| (r[X], r[Y]));
    let pos: Vec<(f64, f64)> = ctx.vehicles.iter().filter_map(at).collect();
    let zoom = Zoom::around(&pos, area.dim_in_pixel());
    let ((cx, cy), (hw, hh)) = (zoom.centre, zoom.half);
    let title = format!(
        "{} at t = {} s (equal axes; last 10 % of tracks)",
        if sc.polygons {
            "formation"
        } else {
            "positions"
        },
        tick(t_end)
    );
    let mut chart = plane_chart(area, &title, (cx - hw)..(cx + hw), (cy - hh)..(cy + hh))?;
    for v in &ctx.vehicles {
        let Some(s) = v.series else { continue };
        let (size, gap) = dash_pattern(v.track.dash);
        for run in zoom.runs(s, t_tail) {
            chart.draw_series(DashedLineSeries::new(
                run,
                size,
                gap,
                v.track.color.mix(0.6).stroke_width(v.track.width),
            ))?;
        }
    }
    if sc.polygons {
        let poly = closed(sc.order.iter().filter_map(|v| at(v)).collect());
        chart.draw_series(LineSeries::new(poly, BLACK.stroke_width(2)))?;
        // Each slot relative to the leader, so the shape can be checked by eye.
        if let Some(lead) = ctx.vehicles.first().and_then(at) {
            for v in &sc.order {
                if let Some(p) = at(v) {
                    chart.draw_series(std::iter::once(DashedPathElement::new(
                        vec![lead, p],
                        4,
                        4,
                        GREY.stroke_width(1),
                    )))?;
                }
            }
        }
    }
    let show_names = ctx.vehicles.len() <= MAX_POLYGON + 1;
    for v in &ctx.vehicles {
        if let Some(p) = at(v) {
            chart.draw_series(std::iter::once(Circle::new(p, 6, v.style.color.filled())))?;
            if show_names {
                chart.draw_series(std::iter::once(Text::new(
                    format!("  {}", v.name),
                    p,
                    font(TICK_PX).color(&v.style.color),
                )))?;
            }
        }
    }
    Ok(())
}
