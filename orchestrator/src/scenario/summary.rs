//! The text `shoal check` prints: the resolved scenario in a form a person can check against
//! what they meant, one concern per line, faults in time order.

use std::fmt::Write;

use super::faults;
use super::rules::{num, vector};
use super::types::*;

/// `k = 2.0, hold = "zoh"` for the keys an override sets.
fn overrides<T: serde::Serialize>(table: &str, over: &T) -> Vec<String> {
    toml::to_string(over)
        .map(|s| {
            s.lines()
                .filter(|l| !l.trim().is_empty())
                .map(|l| format!("{table}.{}", l.trim()))
                .collect()
        })
        .unwrap_or_default()
}

/// An angle as people read it: radians to 4 decimals and degrees (`0.7854 rad (45°)`).
fn angle(rad: f64) -> String {
    let deg = rad.to_degrees();
    let deg = if (deg - deg.round()).abs() < 1e-9 {
        format!("{}", deg.round())
    } else {
        format!("{deg:.2}")
    };
    format!("{rad:.4} rad ({deg}°)")
}

fn trajectory(t: &LeaderPath) -> String {
    match t {
        LeaderPath::Sine {
            speed_mps,
            amplitude_m,
            omega_radps,
            start_ned_m,
        } => format!(
            "sine from {}: {} m/s along x, amplitude {} m, omega {} rad/s",
            vector(start_ned_m),
            num(*speed_mps),
            num(*amplitude_m),
            num(*omega_radps)
        ),
        LeaderPath::Line {
            speed_mps,
            heading_rad,
            start_ned_m,
        } => format!(
            "line from {}: {} m/s, heading {}",
            vector(start_ned_m),
            num(*speed_mps),
            angle(*heading_rad)
        ),
        LeaderPath::Circle {
            center_ned_m,
            radius_m,
            speed_mps,
            phase_rad,
        } => format!(
            "circle around {}: radius {} m, {} m/s, phase {}",
            vector(center_ned_m),
            num(*radius_m),
            num(*speed_mps),
            angle(*phase_rad)
        ),
        LeaderPath::Waypoints {
            points_ned_m,
            speed_mps,
            turn_radius_m,
        } => {
            let pts: Vec<String> = points_ned_m.iter().map(|p| vector(p)).collect();
            format!(
                "waypoints {}: {} m/s, turn radius {} m, then station keeping",
                pts.join(" "),
                num(*speed_mps),
                num(*turn_radius_m)
            )
        }
    }
}

fn trigger(t: &Trigger) -> String {
    let hold = match t.hold {
        Hold::Zoh => "zoh",
        Hold::Predictive => "predictive",
        Hold::Formation => "formation",
    };
    let mut s = match t.kind {
        TriggerKind::Dynamic => format!(
            "dynamic (hold {hold}): alpha {}, beta {}, gamma {}, sigma0 {}, sigma_min {}",
            num(t.alpha),
            num(t.beta),
            num(t.gamma),
            num(t.sigma0),
            num(t.sigma_min)
        ),
        TriggerKind::Static => format!("static (hold {hold}): threshold {}", num(t.threshold)),
        TriggerKind::Periodic => format!("periodic (hold {hold}): every {} s", num(t.period_s)),
    };
    if t.weights.iter().any(|&w| w != 1.0) {
        let _ = write!(s, ", weights {}", vector(&t.weights));
    }
    s
}

fn control(c: &Control) -> String {
    let reference = match (c.reference, c.consensus) {
        (Reference::Leader, _) => "leader".to_owned(),
        (Reference::Consensus, Consensus::DelayRobust) => format!(
            "consensus (delay_robust, terms bounded at {} m, heartbeat every {} s)",
            num(c.consensus_bound_m),
            num(c.heartbeat_s)
        ),
        (Reference::Consensus, Consensus::Reconstructed) => format!(
            "consensus (reconstructed, heartbeat every {} s)",
            num(c.heartbeat_s)
        ),
    };
    let ff = match c.feedforward {
        Feedforward::Nominal => "nominal",
        Feedforward::None => "none",
    };
    format!(
        "reference {reference}, feedforward {ff}: k {}, k_s {}, k_r {}, epsilon {}, gamma_w {}, sigma_w {}, gamma_lambda {}, sigma_lambda {}, lambda_min {}, lambda_deadzone {}, {} RBF neurons of width {}, neighbour timeout {} s",
        num(c.k),
        num(c.k_s),
        num(c.k_r),
        num(c.epsilon),
        num(c.gamma_w),
        num(c.sigma_w),
        num(c.gamma_lambda),
        num(c.sigma_lambda),
        num(c.lambda_min),
        num(c.lambda_deadzone),
        c.rbf_neurons,
        num(c.rbf_width),
        num(c.neighbor_timeout_s)
    )
}

fn start(v: &Vehicle) -> String {
    match &v.start {
        Start::Spread { spread_m, around } => format!(
            "start within {} m of the {}",
            num(*spread_m),
            match around {
                SpreadAround::Slot => "slot",
                SpreadAround::Leader => "leader",
            }
        ),
        Start::Exact { pose, velocity } => {
            format!("start at {} moving {}", vector(pose), vector(velocity))
        }
    }
}

pub(crate) fn summary(s: &Scenario) -> String {
    let mut out = String::new();
    // Writing to a String cannot fail; the results are ignored for that reason.
    let _ = writeln!(out, "scenario {:?}, seed {}", s.name, s.seed);
    let _ = writeln!(out, "  time       {}", time(s));
    let _ = writeln!(
        out,
        "  current    {} m/s (NED)",
        vector(&s.environment.current_ned_mps)
    );
    let _ = writeln!(
        out,
        "  leader     {}; broadcast every {} s",
        trajectory(&s.leader.trajectory),
        num(s.leader.period_s)
    );
    let _ = writeln!(out, "  trigger    {}", trigger(&s.trigger));
    let _ = writeln!(out, "  control    {}", control(&s.control));
    let _ = writeln!(out, "  topology   {}", topology(&s.topology));
    let _ = writeln!(
        out,
        "  delays     radio {} s, acoustic {} s, |rate| <= {}",
        vector(&s.delay.radio_s),
        vector(&s.delay.acoustic_s),
        num(s.delay.max_rate)
    );
    let _ = writeln!(out, "  vehicles   {}", s.vehicles.len());
    vehicle_lines(&mut out, &s.vehicles);
    let _ = writeln!(out, "  faults     {}", s.faults.len());
    fault_lines(&mut out, s);
    out
}

fn time(s: &Scenario) -> String {
    format!(
        "dt {} s, {} s = {} ticks; metrics over [{}, {}] s; a trajectory row every {}",
        num(s.dt_s),
        num(s.duration_s),
        s.ticks(),
        num(s.metrics.window_s[0]),
        num(s.metrics.window_s[1]),
        match s.output.record_every {
            1 => "tick".to_string(),
            n => format!("{n} ticks"),
        }
    )
}

fn topology(t: &Topology) -> String {
    let graph = match &t.edges {
        None => "fully connected".to_string(),
        Some(e) => {
            let edges: Vec<String> = e.iter().map(|[f, t]| format!("{f}->{t}")).collect();
            format!("edges {}", edges.join(" "))
        }
    };
    format!(
        "{graph}; each link up with p {}, redrawn every {} s; spanning tree {}",
        num(t.p_link),
        num(t.switch_period_s),
        if t.enforce_spanning_tree {
            "enforced"
        } else {
            "not enforced"
        }
    )
}

/// One line per vehicle in a column layout, then one indented line per setting it changes.
fn vehicle_lines(out: &mut String, vehicles: &[Vehicle]) {
    let width = vehicles
        .iter()
        .map(|v| v.name.chars().count() + 2)
        .max()
        .unwrap_or(0);
    for v in vehicles {
        let slot = v
            .offset_ned_m
            .map_or_else(|| "no slot".to_string(), |o| format!("slot {}", vector(&o)));
        let quoted = format!("{:?}", v.name);
        let _ = writeln!(
            out,
            "    {:>3} {quoted:<width$}  {} {:<8} {:<9} {slot}, {}",
            v.id,
            v.kind.name(),
            v.kind.model_name(),
            v.controller.name(),
            start(v),
        );
        for e in extras(v) {
            let _ = writeln!(out, "        {e}");
        }
    }
}

/// What a vehicle sets beyond its defaults and the scenario's tables.
fn extras(v: &Vehicle) -> Vec<String> {
    let mut extras = Vec::new();
    if let Some(b) = v.buoyancy_ratio
        && b != 1.0
    {
        extras.push(format!("buoyancy_ratio {}", num(b)));
    }
    if v.nominal_model_error != 0.0 {
        extras.push(format!(
            "nominal_model_error {}",
            num(v.nominal_model_error)
        ));
    }
    if let Some(t) = &v.tau_max {
        extras.push(format!("tau_max {}", vector(t)));
    }
    if !v.tau_schedule.is_empty() {
        let steps: Vec<String> = v
            .tau_schedule
            .iter()
            .map(|st| format!("{} s {}", num(st.at_s), vector(&st.tau)))
            .collect();
        extras.push(format!("tau_schedule {}", steps.join("; ")));
    }
    extras.extend(overrides("control", &v.control));
    extras.extend(overrides("trigger", &v.trigger));
    extras
}

/// The faults in time order, each with its index in the file.
fn fault_lines(out: &mut String, s: &Scenario) {
    let mut order: Vec<usize> = (0..s.faults.len()).collect();
    order.sort_by(|&a, &b| s.faults[a].at_s.total_cmp(&s.faults[b].at_s));
    for i in order {
        let f = &s.faults[i];
        let until = f
            .until_s
            .map_or_else(String::new, |u| format!(" until {} s", num(u)));
        let late = if faults::fires(f, s) {
            ""
        } else {
            " (after the end: never fires)"
        };
        let _ = writeln!(
            out,
            "    fault[{i}] at {} s{until}: {}{late}",
            num(f.at_s),
            faults::summary_line(f, s)
        );
    }
}
