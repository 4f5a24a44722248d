//! File form → resolved [`Scenario`]: defaults filled in, every value checked against docs/scenario.md.
//! The first problem found is returned, located by key path (see `source`). Checks run in file
//! order, top-level keys first, so the error a user sees is the one nearest the top.

use std::collections::HashMap;

use shoal_channel::ChannelError;

use super::faults;
use super::graph::{LEADER_NAME, base_graph, node_problem};
use super::raw::*;
use super::rules::{
    MAX_TICKS, R, entries, exact_len, is_multiple, multiple_of_dt, non_negative, num, positive,
    unit_interval, vector,
};
use super::source::{KeyPath, Source};
use super::types::*;

/// Largest `rbf_neurons`: every vehicle holds an N×(m+1) weight matrix, updated every tick.
const MAX_RBF_NEURONS: u32 = 10_000;

/// Names end up in one-line messages, CSV detail columns and (the scenario's) a folder name.
fn check_name(src: &Source, p: &KeyPath, name: &str, what: &str) -> R<()> {
    if name.trim().is_empty() {
        return Err(src.bad(p, format!("{what} must not be empty"), format!("{name:?}")));
    }
    if name.chars().any(char::is_control) {
        return Err(src.bad(
            p,
            format!("{what} must not contain control characters"),
            format!("{name:?}"),
        ));
    }
    if name.chars().count() > 64 {
        return Err(src.bad(
            p,
            format!("{what} must be at most 64 characters"),
            format!("{} characters", name.chars().count()),
        ));
    }
    Ok(())
}

pub(crate) fn scenario(raw: RawScenario, src: &Source, default_name: &str) -> R<Scenario> {
    let top = KeyPath::root();
    let name = scenario_name(src, raw.name.as_deref(), default_name)?;
    let seed = match raw.seed {
        None => 1,
        Some(s) => u64::try_from(s).map_err(|_| src.bad(&top.key("seed"), "must be >= 0", s))?,
    };
    let (dt, duration) = timing(src, raw.dt_s, raw.duration_s)?;

    let metrics = metrics(src, raw.metrics.unwrap_or_default(), duration)?;
    let environment = raw.environment.unwrap_or_default();
    let leader = leader(src, raw.leader.unwrap_or_default(), dt)?;

    let trigger = raw.trigger.unwrap_or_default();
    check_trigger(src, &trigger, dt, &|k| top.key("trigger").key(k))?;
    let control = raw.control.unwrap_or_default();
    check_control(src, &control, &|k| top.key("control").key(k))?;

    let topology = topology(src, raw.topology.unwrap_or_default(), dt)?;
    let delay = raw.delay.unwrap_or_default();
    check_delay(src, &delay)?;
    let output = raw.output.unwrap_or_default();
    if output.record_every == 0 {
        return Err(src.bad(&top.key("output").key("record_every"), "must be >= 1", 0));
    }

    let vehicles = vehicles(src, &raw.vehicle, &trigger, &control, dt)?;
    check_graph(
        src,
        topology.edges.as_deref(),
        topology.enforce_spanning_tree,
        &vehicles,
    )?;

    let mut s = Scenario {
        name,
        seed,
        dt_s: dt,
        duration_s: duration,
        metrics,
        environment,
        leader,
        trigger,
        control,
        topology,
        delay,
        output,
        vehicles,
        faults: Vec::new(),
    };
    s.faults = faults::resolve(src, &raw.fault, &s, "", false)?;
    s.vehicles.sort_by_key(|v| v.id);
    Ok(s)
}

/// `name`, or the file's stem when it has none.
fn scenario_name(src: &Source, name: Option<&str>, default_name: &str) -> R<String> {
    let p = KeyPath::root().key("name");
    let name = name.unwrap_or(default_name).to_string();
    check_name(src, &p, &name, "the name")?;
    if name.contains(['/', '\\']) {
        return Err(src.bad(
            &p,
            "must not contain / or \\ (it names the run folder)",
            format!("{name:?}"),
        ));
    }
    Ok(name)
}

/// `dt_s` and `duration_s`: the run is a whole number of ticks, and not too many.
fn timing(src: &Source, dt_s: Option<f64>, duration_s: Option<f64>) -> R<(f64, f64)> {
    let top = KeyPath::root();
    let dt = dt_s.unwrap_or(0.01);
    positive(src, &top.key("dt_s"), dt)?;
    let duration = duration_s.unwrap_or(800.0);
    positive(src, &top.key("duration_s"), duration)?;
    if dt > duration {
        return Err(src.bad(
            &top.key("dt_s"),
            format!("must not exceed duration_s = {}", num(duration)),
            num(dt),
        ));
    }
    if !is_multiple(duration, dt) {
        return Err(src.bad(
            &top.key("duration_s"),
            format!("must be a multiple of dt_s = {}", num(dt)),
            num(duration),
        ));
    }
    if duration / dt > MAX_TICKS {
        return Err(src.bad(
            &top.key("duration_s"),
            format!("is too long: more than {} ticks", num(MAX_TICKS)),
            num(duration),
        ));
    }
    Ok((dt, duration))
}

/// `[topology]` but its edges, which are checked once the vehicles are known.
fn topology(src: &Source, raw: RawTopology, dt: f64) -> R<Topology> {
    let tp = KeyPath::root().key("topology");
    let p_link = raw.p_link.unwrap_or(0.8);
    unit_interval(src, &tp.key("p_link"), p_link)?;
    let switch_period_s = raw.switch_period_s.unwrap_or(dt);
    multiple_of_dt(src, &tp.key("switch_period_s"), switch_period_s, dt)?;
    Ok(Topology {
        p_link,
        switch_period_s,
        enforce_spanning_tree: raw.enforce_spanning_tree.unwrap_or(true),
        edges: raw.edges,
    })
}

fn check_delay(src: &Source, delay: &Delay) -> R<()> {
    let dp = KeyPath::root().key("delay");
    for (key, range) in [("radio_s", delay.radio_s), ("acoustic_s", delay.acoustic_s)] {
        let p = dp.key(key);
        if range[0] < 0.0 || range[1] < 0.0 {
            return Err(src.bad(&p, "delays must be >= 0", vector(&range)));
        }
        if range[0] > range[1] {
            return Err(src.bad(&p, "must be [lo, hi] with lo <= hi", vector(&range)));
        }
    }
    if !(0.0..1.0).contains(&delay.max_rate) {
        return Err(src.bad(
            &dp.key("max_rate"),
            "must be in [0, 1) (a delay may not grow as fast as time)",
            num(delay.max_rate),
        ));
    }
    Ok(())
}

/// Every `[[vehicle]]`, each checked on its own, then their ids and names together.
fn vehicles(
    src: &Source,
    raws: &[RawVehicle],
    trigger: &Trigger,
    control: &Control,
    dt: f64,
) -> R<Vec<Vehicle>> {
    if raws.is_empty() {
        return Err(src.err(
            &KeyPath::root().key("vehicle"),
            "at least one [[vehicle]] is required",
        ));
    }
    let mut vehicles = Vec::with_capacity(raws.len());
    for (i, rv) in raws.iter().enumerate() {
        vehicles.push(vehicle(src, i, rv, trigger, control, dt)?);
    }
    check_ids_and_names(src, &vehicles)?;
    Ok(vehicles)
}

fn metrics(src: &Source, raw: RawMetrics, duration: f64) -> R<Metrics> {
    let Some(w) = raw.window_s else {
        // The paper's [100, 800], clipped to this run the way `--duration` clips it.
        return Ok(Metrics {
            window_s: clip_window([100.0, 800.0], duration).0,
        });
    };
    let p = KeyPath::root().key("metrics").key("window_s");
    if w[0] >= w[1] {
        return Err(src.bad(&p, "must be [start, end] with start < end", vector(&w)));
    }
    if w[0] < 0.0 || w[1] > duration {
        return Err(src.bad(
            &p,
            format!("must lie inside [0, duration_s = {}]", num(duration)),
            vector(&w),
        ));
    }
    Ok(Metrics { window_s: w })
}

/// Clips a metrics window to [0, duration]; an empty result becomes [0, duration]. The flag says
/// the window was replaced rather than clipped.
pub(crate) fn clip_window(w: [f64; 2], duration: f64) -> ([f64; 2], bool) {
    let lo = w[0].clamp(0.0, duration);
    let hi = w[1].clamp(0.0, duration);
    if lo < hi {
        ([lo, hi], false)
    } else {
        ([0.0, duration], true)
    }
}

fn leader(src: &Source, raw: RawLeader, dt: f64) -> R<Leader> {
    let lp = KeyPath::root().key("leader");
    let period_s = raw.period_s.unwrap_or(0.1);
    multiple_of_dt(src, &lp.key("period_s"), period_s, dt)?;
    let trajectory = match raw.trajectory {
        None => LeaderPath::Sine {
            speed_mps: 3.0,
            amplitude_m: 20.0,
            omega_radps: 0.1,
            start_ned_m: [0.0; 3],
        },
        Some(t) => trajectory(src, &lp.key("trajectory"), t)?,
    };
    Ok(Leader {
        period_s,
        trajectory,
    })
}

fn trajectory(src: &Source, tp: &KeyPath, t: RawTrajectory) -> R<LeaderPath> {
    let Some(kind) = t.kind else {
        return Err(src.err(
            &tp.key("type"),
            "is required: sine, line, circle or waypoints",
        ));
    };
    let given: [(&str, bool); 10] = [
        ("speed_mps", t.speed_mps.is_some()),
        ("amplitude_m", t.amplitude_m.is_some()),
        ("omega_radps", t.omega_radps.is_some()),
        ("heading_rad", t.heading_rad.is_some()),
        ("start_ned_m", t.start_ned_m.is_some()),
        ("center_ned_m", t.center_ned_m.is_some()),
        ("radius_m", t.radius_m.is_some()),
        ("phase_rad", t.phase_rad.is_some()),
        ("points_ned_m", t.points_ned_m.is_some()),
        ("turn_radius_m", t.turn_radius_m.is_some()),
    ];
    let applies: &[&str] = match kind {
        TrajectoryType::Sine => &["speed_mps", "amplitude_m", "omega_radps", "start_ned_m"],
        TrajectoryType::Line => &["speed_mps", "heading_rad", "start_ned_m"],
        TrajectoryType::Circle => &["speed_mps", "center_ned_m", "radius_m", "phase_rad"],
        TrajectoryType::Waypoints => &["speed_mps", "points_ned_m", "turn_radius_m"],
    };
    for (key, set) in given {
        if set && !applies.contains(&key) {
            return Err(src.err(
                &tp.key(key),
                format!("does not apply to type = {:?}", kind.name()),
            ));
        }
    }

    let speed_mps = t.speed_mps.unwrap_or(3.0);
    positive(src, &tp.key("speed_mps"), speed_mps)?;
    let start = |src: &Source| -> R<[f64; 3]> {
        let p = tp.key("start_ned_m");
        let v = t.start_ned_m.clone().unwrap_or_else(|| vec![0.0; 3]);
        exact_len(src, &p, &v, 3, "[x, y, z]")?;
        if v[2] != 0.0 {
            return Err(src.bad(
                &p.index(2),
                "the leader is a surface vehicle: z must be 0",
                num(v[2]),
            ));
        }
        Ok([v[0], v[1], 0.0])
    };
    match kind {
        TrajectoryType::Sine => {
            let amplitude_m = t.amplitude_m.unwrap_or(20.0);
            non_negative(src, &tp.key("amplitude_m"), amplitude_m)?;
            Ok(LeaderPath::Sine {
                speed_mps,
                amplitude_m,
                omega_radps: t.omega_radps.unwrap_or(0.1),
                start_ned_m: start(src)?,
            })
        }
        TrajectoryType::Line => Ok(LeaderPath::Line {
            speed_mps,
            heading_rad: t.heading_rad.unwrap_or(0.0),
            start_ned_m: start(src)?,
        }),
        TrajectoryType::Circle => {
            let cp = tp.key("center_ned_m");
            let Some(c) = &t.center_ned_m else {
                return Err(src.err(&cp, "is required for type = \"circle\""));
            };
            exact_len(src, &cp, c, 2, "[x, y]")?;
            let rp = tp.key("radius_m");
            let Some(radius_m) = t.radius_m else {
                return Err(src.err(&rp, "is required for type = \"circle\""));
            };
            positive(src, &rp, radius_m)?;
            Ok(LeaderPath::Circle {
                center_ned_m: [c[0], c[1]],
                radius_m,
                speed_mps,
                phase_rad: t.phase_rad.unwrap_or(-std::f64::consts::FRAC_PI_2),
            })
        }
        TrajectoryType::Waypoints => {
            let pp = tp.key("points_ned_m");
            let Some(raw_points) = &t.points_ned_m else {
                return Err(src.err(&pp, "is required for type = \"waypoints\""));
            };
            let mut points = Vec::with_capacity(raw_points.len());
            for (i, p) in raw_points.iter().enumerate() {
                exact_len(src, &pp.index(i), p, 2, "[x, y]")?;
                points.push([p[0], p[1]]);
            }
            if points.len() < 2 {
                return Err(src.bad(&pp, "needs at least 2 points", entries(points.len())));
            }
            for i in 1..points.len() {
                if points[i] == points[i - 1] {
                    return Err(src.bad(
                        &pp.index(i),
                        format!("repeats points_ned_m[{}]: a leg needs a direction", i - 1),
                        vector(&points[i]),
                    ));
                }
            }
            let turn_radius_m = t.turn_radius_m.unwrap_or(20.0);
            let rp = tp.key("turn_radius_m");
            positive(src, &rp, turn_radius_m)?;
            check_fillets(src, &pp, &rp, &points, turn_radius_m)?;
            Ok(LeaderPath::Waypoints {
                points_ned_m: points,
                speed_mps,
                turn_radius_m,
            })
        }
    }
}

/// A corner of turning angle θ is rounded by an arc of the turn radius R that starts and ends
/// R·tan(θ/2) from the corner; the two arcs on a leg must fit inside it, and a full reversal
/// cannot be rounded at all.
fn check_fillets(
    src: &Source,
    pp: &KeyPath,
    rp: &KeyPath,
    points: &[[f64; 2]],
    radius: f64,
) -> R<()> {
    let n = points.len();
    let leg = |i: usize| {
        let d = [
            points[i + 1][0] - points[i][0],
            points[i + 1][1] - points[i][1],
        ];
        (d, d[0].hypot(d[1]))
    };
    // tangent[i]: distance from corner i at which its arc starts; 0 at the ends.
    let mut tangent = vec![0.0; n];
    for i in 1..n - 1 {
        let (a, la) = leg(i - 1);
        let (b, lb) = leg(i);
        let cos = ((a[0] * b[0] + a[1] * b[1]) / (la * lb)).clamp(-1.0, 1.0);
        let theta = cos.acos();
        if theta > std::f64::consts::PI - 1e-6 {
            return Err(src.bad(
                &pp.index(i),
                "the path reverses here; no turn radius can round a U-turn (add a point beside it)",
                vector(&points[i]),
            ));
        }
        tangent[i] = radius * (theta / 2.0).tan();
    }
    for i in 0..n - 1 {
        let (_, len) = leg(i);
        let need = tangent[i] + tangent[i + 1];
        if need > len * (1.0 + 1e-9) {
            return Err(src.bad(
                rp,
                format!(
                    "is too large: the turns at points_ned_m[{i}] and [{}] need {} m of the {} m leg between them",
                    i + 1,
                    num((need * 100.0).round() / 100.0),
                    num((len * 100.0).round() / 100.0),
                ),
                num(radius),
            ));
        }
    }
    Ok(())
}

pub(crate) fn check_trigger(
    src: &Source,
    t: &Trigger,
    dt: f64,
    path: &dyn Fn(&str) -> KeyPath,
) -> R<()> {
    for (key, v) in [
        ("alpha", t.alpha),
        ("beta", t.beta),
        ("gamma", t.gamma),
        ("sigma0", t.sigma0),
        ("threshold", t.threshold),
    ] {
        non_negative(src, &path(key), v)?;
    }
    positive(src, &path("sigma_min"), t.sigma_min)?;
    if t.kind == TriggerKind::Periodic {
        multiple_of_dt(src, &path("period_s"), t.period_s, dt)?;
    } else {
        positive(src, &path("period_s"), t.period_s)?;
    }
    for (i, &w) in t.weights.iter().enumerate() {
        non_negative(src, &path("weights").index(i), w)?;
    }
    if t.weights.iter().all(|&w| w == 0.0) {
        return Err(src.bad(
            &path("weights"),
            "must not all be 0 (nothing would ever trigger)",
            vector(&t.weights),
        ));
    }
    Ok(())
}

pub(crate) fn check_control(src: &Source, c: &Control, path: &dyn Fn(&str) -> KeyPath) -> R<()> {
    positive(src, &path("k"), c.k)?;
    for (key, v) in [
        ("k_s", c.k_s),
        ("k_r", c.k_r),
        ("gamma_w", c.gamma_w),
        ("sigma_w", c.sigma_w),
        ("gamma_lambda", c.gamma_lambda),
        ("sigma_lambda", c.sigma_lambda),
        ("lambda_deadzone", c.lambda_deadzone),
    ] {
        non_negative(src, &path(key), v)?;
    }
    positive(src, &path("epsilon"), c.epsilon)?;
    if !(c.lambda_min > 0.0 && c.lambda_min <= 1.0) {
        return Err(src.bad(
            &path("lambda_min"),
            "must be in (0, 1] (the controller divides by the effectiveness estimate)",
            num(c.lambda_min),
        ));
    }
    if c.rbf_neurons == 0 || c.rbf_neurons > MAX_RBF_NEURONS {
        return Err(src.bad(
            &path("rbf_neurons"),
            format!("must be in 1..={MAX_RBF_NEURONS}"),
            c.rbf_neurons,
        ));
    }
    positive(src, &path("rbf_width"), c.rbf_width)?;
    positive(src, &path("neighbor_timeout_s"), c.neighbor_timeout_s)?;
    positive(src, &path("consensus_bound_m"), c.consensus_bound_m)?;
    positive(src, &path("heartbeat_s"), c.heartbeat_s)?;
    if c.reference == Reference::Consensus && c.heartbeat_s >= c.neighbor_timeout_s {
        return Err(src.bad(
            &path("heartbeat_s"),
            format!(
                "must be below neighbor_timeout_s ({} s) in consensus mode, or neighbours drop a quiet follower as dead",
                num(c.neighbor_timeout_s)
            ),
            num(c.heartbeat_s),
        ));
    }
    Ok(())
}

fn layout(kind: VehicleKind, what: &str) -> &'static str {
    match (kind, what) {
        (VehicleKind::Usv, "pose") => "[x, y, psi] for a usv",
        (VehicleKind::Auv, "pose") => "[x, y, z, phi, theta, psi] for an auv",
        (VehicleKind::Usv, "velocity") => "[u, v, r] for a usv",
        (VehicleKind::Auv, "velocity") => "[u, v, w, p, q, r] for an auv",
        (VehicleKind::Usv, _) => "[X, Y, N] for a usv",
        (VehicleKind::Auv, _) => "[X, Y, Z, K, M, N] for an auv",
    }
}

fn vehicle(
    src: &Source,
    i: usize,
    rv: &RawVehicle,
    trigger: &Trigger,
    control: &Control,
    dt: f64,
) -> R<Vehicle> {
    let vp = KeyPath::root().key("vehicle").index(i).named(&rv.name);
    let kind = rv.kind;
    let controller = rv.controller.unwrap_or(ControllerKind::Daftc);
    check_identity(src, &vp, rv)?;
    let buoyancy_ratio = buoyancy_ratio(src, &vp, rv)?;
    let offset_ned_m = offset(src, &vp, rv)?;
    let start = start(src, &vp, rv, kind)?;
    match controller {
        ControllerKind::Daftc => check_daftc(src, &vp, rv, offset_ned_m.is_some())?,
        ControllerKind::OpenLoop => check_open_loop(src, &vp, rv, &start, offset_ned_m.is_some())?,
    }
    let tau_schedule = tau_schedule(src, &vp, rv)?;
    let nominal_model_error = rv.nominal_model_error.unwrap_or(0.0);
    if nominal_model_error <= -1.0 {
        return Err(src.bad(
            &vp.key("nominal_model_error"),
            "must be > -1 (the nominal mass (1 + e)·M must stay positive)",
            num(nominal_model_error),
        ));
    }
    if let Some(t) = &rv.tau_max {
        let p = vp.key("tau_max");
        exact_len(src, &p, t, kind.dof(), layout(kind, "tau"))?;
        for (j, &v) in t.iter().enumerate() {
            positive(src, &p.index(j), v)?;
        }
    }
    let (control_over, trigger_over) = overrides(src, &vp, rv, trigger, control, dt)?;
    Ok(Vehicle {
        id: rv.id,
        name: rv.name.clone(),
        kind,
        controller,
        offset_ned_m,
        start,
        tau_schedule,
        buoyancy_ratio,
        nominal_model_error,
        tau_max: rv.tau_max.clone(),
        control: control_over,
        trigger: trigger_over,
        external: rv.external.unwrap_or(false),
    })
}

/// `id`, `name` and `model`: what names the vehicle and what it is.
fn check_identity(src: &Source, vp: &KeyPath, rv: &RawVehicle) -> R<()> {
    let kind = rv.kind;
    if rv.id == 0 {
        return Err(src.bad(&vp.key("id"), "must be >= 1 (0 is the leader)", 0));
    }
    check_name(src, &vp.key("name"), &rv.name, "a vehicle name")?;
    if rv.name == LEADER_NAME {
        return Err(src.bad(
            &vp.key("name"),
            "is reserved for node 0 in fault targets",
            format!("{:?}", rv.name),
        ));
    }
    if rv.model != Model::of(kind) {
        return Err(src.bad(
            &vp.key("model"),
            format!(
                "does not fit kind = {:?} (a {} is {:?})",
                kind.name(),
                kind.name(),
                Model::of(kind).name()
            ),
            format!("{:?}", rv.model.name()),
        ));
    }
    Ok(())
}

/// An auv's `buoyancy_ratio` (1 unless given); a usv has none.
fn buoyancy_ratio(src: &Source, vp: &KeyPath, rv: &RawVehicle) -> R<Option<f64>> {
    match (rv.kind, rv.buoyancy_ratio) {
        (VehicleKind::Usv, Some(_)) => Err(src.err(
            &vp.key("buoyancy_ratio"),
            "does not apply to a usv (auv only)",
        )),
        (VehicleKind::Usv, None) => Ok(None),
        (VehicleKind::Auv, b) => {
            let b = b.unwrap_or(1.0);
            positive(src, &vp.key("buoyancy_ratio"), b)?;
            Ok(Some(b))
        }
    }
}

/// `offset_ned_m`, the vehicle's slot in the formation, if it has one.
fn offset(src: &Source, vp: &KeyPath, rv: &RawVehicle) -> R<Option<[f64; 3]>> {
    let Some(o) = &rv.offset_ned_m else {
        return Ok(None);
    };
    let p = vp.key("offset_ned_m");
    exact_len(src, &p, o, 3, "[x, y, z]")?;
    if rv.kind == VehicleKind::Usv && o[2] != 0.0 {
        return Err(src.bad(
            &p.index(2),
            "a usv's z must be 0 (it stays on the surface)",
            num(o[2]),
        ));
    }
    Ok(Some([o[0], o[1], o[2]]))
}

/// A daftc vehicle holds a slot and follows no open-loop schedule.
fn check_daftc(src: &Source, vp: &KeyPath, rv: &RawVehicle, has_offset: bool) -> R<()> {
    if !has_offset {
        return Err(src.err(
            &vp.key("offset_ned_m"),
            "is required for a daftc vehicle (its slot in the formation)",
        ));
    }
    if rv.tau_schedule.is_some() {
        return Err(src.err(
            &vp.key("tau_schedule"),
            "applies only to controller = \"open_loop\"",
        ));
    }
    Ok(())
}

/// An open_loop vehicle has no controller to tune, and a slot only if it spreads around one.
fn check_open_loop(
    src: &Source,
    vp: &KeyPath,
    rv: &RawVehicle,
    start: &Start,
    has_offset: bool,
) -> R<()> {
    for (key, set) in [
        (
            "control",
            rv.control.as_ref().is_some_and(|c| !c.is_empty()),
        ),
        (
            "trigger",
            rv.trigger.as_ref().is_some_and(|t| !t.is_empty()),
        ),
        ("nominal_model_error", rv.nominal_model_error.is_some()),
    ] {
        if set {
            return Err(src.err(
                &vp.key(key),
                "does not apply to an open_loop vehicle (it has no controller)",
            ));
        }
    }
    let around_slot = matches!(
        start,
        Start::Spread {
            around: SpreadAround::Slot,
            ..
        }
    );
    if around_slot && !has_offset {
        return Err(src.err(
            &vp.key("offset_ned_m"),
            "is required to spread around the slot (or set spread_around = \"leader\")",
        ));
    }
    if !around_slot && has_offset {
        return Err(src.err(
            &vp.key("offset_ned_m"),
            "does not apply to an open_loop vehicle unless it spreads around its slot",
        ));
    }
    Ok(())
}

/// `tau_schedule`: steps in time order, each a full τ of the vehicle's kind.
fn tau_schedule(src: &Source, vp: &KeyPath, rv: &RawVehicle) -> R<Vec<TauStep>> {
    let mut tau_schedule = Vec::new();
    let Some(steps) = &rv.tau_schedule else {
        return Ok(tau_schedule);
    };
    let sp = vp.key("tau_schedule");
    for (j, step) in steps.iter().enumerate() {
        let p = sp.index(j);
        non_negative(src, &p.key("at_s"), step.at_s)?;
        if j > 0 && step.at_s <= steps[j - 1].at_s {
            return Err(src.bad(
                &p.key("at_s"),
                format!(
                    "must be after the previous entry's at_s = {} (sorted, no repeats)",
                    num(steps[j - 1].at_s)
                ),
                num(step.at_s),
            ));
        }
        exact_len(
            src,
            &p.key("tau"),
            &step.tau,
            rv.kind.dof(),
            layout(rv.kind, "tau"),
        )?;
        tau_schedule.push(step.clone());
    }
    Ok(tau_schedule)
}

/// The vehicle's `[vehicle.control]` and `[vehicle.trigger]` keys, checked merged with the
/// scenario's tables; a problem is named where its key was set.
fn overrides(
    src: &Source,
    vp: &KeyPath,
    rv: &RawVehicle,
    trigger: &Trigger,
    control: &Control,
    dt: f64,
) -> R<(ControlOverride, TriggerOverride)> {
    let control_over = rv.control.clone().unwrap_or_default();
    let merged = control_over.apply(control);
    check_control(src, &merged, &|k| {
        if control_over.keys().contains(&k) {
            vp.key("control").key(k)
        } else {
            KeyPath::root().key("control").key(k)
        }
    })?;
    let trigger_over = rv.trigger.clone().unwrap_or_default();
    let merged = trigger_over.apply(trigger);
    check_trigger(src, &merged, dt, &|k| {
        if trigger_over.keys().contains(&k) {
            vp.key("trigger").key(k)
        } else {
            KeyPath::root().key("trigger").key(k)
        }
    })?;
    Ok((control_over, trigger_over))
}

fn start(src: &Source, vp: &KeyPath, rv: &RawVehicle, kind: VehicleKind) -> R<Start> {
    let dof = kind.dof();
    let exact = rv.initial_pose.is_some() || rv.initial_velocity.is_some();
    if let Some(spread_m) = rv.spread_m {
        if exact {
            let key = if rv.initial_pose.is_some() {
                "initial_pose"
            } else {
                "initial_velocity"
            };
            return Err(src.err(
                &vp.key(key),
                "give either spread_m or initial_pose and initial_velocity, not both",
            ));
        }
        positive(src, &vp.key("spread_m"), spread_m)?;
        return Ok(Start::Spread {
            spread_m,
            around: rv.spread_around.unwrap_or(SpreadAround::Slot),
        });
    }
    if rv.spread_around.is_some() {
        return Err(src.err(&vp.key("spread_around"), "applies only with spread_m"));
    }
    match (&rv.initial_pose, &rv.initial_velocity) {
        (None, None) => Err(src.err(
            &vp.key("spread_m"),
            "the vehicle needs a start: spread_m, or both initial_pose and initial_velocity",
        )),
        (Some(_), None) => {
            Err(src.err(&vp.key("initial_velocity"), "is required with initial_pose"))
        }
        (None, Some(_)) => {
            Err(src.err(&vp.key("initial_pose"), "is required with initial_velocity"))
        }
        (Some(pose), Some(velocity)) => {
            exact_len(
                src,
                &vp.key("initial_pose"),
                pose,
                dof,
                layout(kind, "pose"),
            )?;
            if kind == VehicleKind::Auv && pose[4].abs() >= 1.5 {
                // J(η) is singular at θ = ±π/2; 1.5 rad keeps the start clear of it.
                return Err(src.bad(
                    &vp.key("initial_pose").index(4),
                    "pitch theta must be inside (-1.5, 1.5) rad (J is singular at ±pi/2)",
                    num(pose[4]),
                ));
            }
            exact_len(
                src,
                &vp.key("initial_velocity"),
                velocity,
                dof,
                layout(kind, "velocity"),
            )?;
            Ok(Start::Exact {
                pose: pose.clone(),
                velocity: velocity.clone(),
            })
        }
    }
}

fn check_ids_and_names(src: &Source, vehicles: &[Vehicle]) -> R<()> {
    let path = |i: usize| {
        KeyPath::root()
            .key("vehicle")
            .index(i)
            .named(&vehicles[i].name)
    };
    let mut ids: HashMap<u32, usize> = HashMap::new();
    let mut names: HashMap<&str, usize> = HashMap::new();
    for (i, v) in vehicles.iter().enumerate() {
        if let Some(&j) = ids.get(&v.id) {
            return Err(src.bad(
                &path(i).key("id"),
                format!(
                    "duplicate: vehicle[{j}] ({:?}) has this id",
                    vehicles[j].name
                ),
                v.id,
            ));
        }
        ids.insert(v.id, i);
        if let Some(&j) = names.get(v.name.as_str()) {
            return Err(src.bad(
                &path(i).key("name"),
                format!("duplicate: vehicle[{j}] has this name"),
                format!("{:?}", v.name),
            ));
        }
        names.insert(&v.name, i);
    }
    let n = vehicles.len();
    for (i, v) in vehicles.iter().enumerate() {
        if v.id as usize > n {
            return Err(src.bad(
                &path(i).key("id"),
                format!("vehicle ids must be 1..={n}, one per vehicle, without gaps"),
                v.id,
            ));
        }
    }
    Ok(())
}

/// `topology.edges` checked by the channel's own graph validation, its problems mapped to the
/// edge (and line) they are about; with `enforce_spanning_tree`, every daftc follower must be
/// reachable from the leader (Assumption 1 needs a spanning tree rooted at the leader in the
/// switching graph, which is a subgraph of the base graph, so otherwise no redraw can succeed).
fn check_graph(
    src: &Source,
    edges: Option<&[[u32; 2]]>,
    enforce_spanning_tree: bool,
    vehicles: &[Vehicle],
) -> R<()> {
    let ep = KeyPath::root().key("topology").key("edges");
    let list = edges.unwrap_or(&[]);
    let at = |j: usize| {
        let [from, to] = list[j];
        (ep.index(j), format!("[{from}, {to}]"))
    };
    for (j, &[from, to]) in list.iter().enumerate() {
        for node in [from, to] {
            if let Some(why) = node_problem(node, vehicles) {
                let (p, got) = at(j);
                return Err(src.bad(&p, why, got));
            }
        }
    }
    let first = |pred: &dyn Fn(&[u32; 2]) -> bool| list.iter().position(pred);
    let graph = match base_graph(edges, vehicles) {
        Ok(g) => g,
        Err(e) => {
            let (j, why) = match e {
                ChannelError::EdgeIntoLeader { from } => (
                    first(&|x| *x == [from, 0]),
                    "no edge may end at the leader (node 0 receives nothing)",
                ),
                ChannelError::SelfLoop(n) => (
                    first(&|x| *x == [n, n]),
                    "an edge needs two different nodes",
                ),
                ChannelError::DuplicateEdge { from, to } => (
                    list.iter()
                        .enumerate()
                        .filter(|(_, x)| **x == [from, to])
                        .nth(1)
                        .map(|(j, _)| j),
                    "duplicate edge",
                ),
                _ => (None, ""),
            };
            return Err(match j {
                Some(j) => {
                    let (p, got) = at(j);
                    src.bad(&p, why, got)
                }
                None => src.err(&ep, e),
            });
        }
    };
    if !enforce_spanning_tree {
        return Ok(());
    }
    let unreachable: Vec<String> = graph
        .unreachable_followers()
        .iter()
        .filter_map(|id| vehicles.iter().find(|v| v.id == *id))
        .map(|v| format!("{} ({:?})", v.id, v.name))
        .collect();
    if unreachable.is_empty() {
        return Ok(());
    }
    Err(src.err(
        &ep,
        format!(
            "with enforce_spanning_tree = true every daftc follower must be reachable from the leader (Assumption 1); unreachable: {}",
            unreachable.join(", ")
        ),
    ))
}
