//! Plausibility notes: a valid scenario can still ask for something the real vehicles cannot do,
//! or hold what is probably a slip (an AUV slot above the surface, a heading of 45 rad). Shoal
//! never refuses such a scenario; it says so once before the run starts, again after it where
//! the run showed it (commanded forces the real actuators cannot give), and lists every note in
//! `metrics.json`. The vehicles' numbers come from `shoal_plant::RealActuators`
//! (`docs/models.md` §8).

use std::f64::consts::TAU;

use shoal_agents::{LeaderPath, LeaderReference};
use shoal_plant::{PlantCore, RealActuators, required_force};
use shoal_protocol::VehicleKind;
use shoal_protocol::time::first_tick_at_or_after;

use crate::metrics::{FollowerMetrics, Shortfall};
use crate::scenario::{Scenario, Start};

/// A delay longer than this is not a radio or acoustic link any more.
const LONGEST_PLAUSIBLE_DELAY_S: f64 = 10.0;

/// Everything implausible about `sc` that can be seen before it runs, one line each.
pub fn before_run(sc: &Scenario) -> Vec<String> {
    let mut notes = Vec::new();
    for (i, v) in sc.vehicles.iter().enumerate() {
        let key = format!("vehicle[{i}] ({:?})", v.name);
        if v.kind == VehicleKind::Auv
            && let Some(h) = v.offset_ned_m
            && h[2] < 0.0
        {
            notes.push(format!(
                "{key}.offset_ned_m: the slot is {} m above the surface (NED z is down, z = {}); \
                 an AUV cannot hold it",
                round(-h[2]),
                round(h[2])
            ));
        }
        if let Start::Exact { pose, .. } = &v.start {
            if v.kind == VehicleKind::Auv && pose[2] < 0.0 {
                notes.push(format!(
                    "{key}.initial_pose: starts {} m above the surface (NED z is down)",
                    round(-pose[2])
                ));
            }
            let angles: &[usize] = match v.kind {
                VehicleKind::Usv => &[2],
                VehicleKind::Auv => &[3, 4, 5],
            };
            for &a in angles {
                if let Some(note) = turns(&format!("{key}.initial_pose[{a}]"), pose[a]) {
                    notes.push(note);
                }
            }
        }
    }
    for (class, [_, hi]) in [
        ("radio", sc.delay.radio_s),
        ("acoustic", sc.delay.acoustic_s),
    ] {
        if hi > LONGEST_PLAUSIBLE_DELAY_S {
            notes.push(format!(
                "delay.{class}_s: up to {} s of delay; a {class} link takes about {} over the \
                 distances of a formation",
                round(hi),
                if class == "radio" { "0.1 s" } else { "1 s" }
            ));
        }
    }
    match &sc.leader.trajectory {
        LeaderPath::Line { heading_rad, .. } => {
            notes.extend(turns("leader.trajectory.heading_rad", *heading_rad));
        }
        LeaderPath::Circle { phase_rad, .. } => {
            notes.extend(turns("leader.trajectory.phase_rad", *phase_rad));
        }
        LeaderPath::Sine { .. } | LeaderPath::Waypoints { .. } => {}
    }
    notes.extend(leader_too_fast(sc));
    notes.extend(feasibility(sc).iter().map(shortfall_note));
    notes
}

/// How often the verdict samples the leader's path, s.
const VERDICT_STEP_S: f64 = 0.1;

/// The feasibility verdict: for every follower with `tau_max`, the force its slot on the leader's
/// path needs (the model run backwards along η_d = η₀ + δ_i, level, in the scenario's current,
/// with ψ_d = ψ₀ or, for a follower that crabs (`control.crab = "ilos"`), ψ_d along its velocity
/// through the water; `shoal_plant::required_force`), sampled every 0.1 s, against what its
/// actuators give at that instant, scheduled actuator faults included
/// (`PlantCore::actuator_range`). One entry per channel that needs more than it gives at some
/// instant. It knows what the controller does not (the current, the true buoyancy), so it is the
/// physics' verdict, not the controller's; it ignores the start-up transient.
pub(crate) fn feasibility(sc: &Scenario) -> Vec<Shortfall> {
    let plan = crate::plan::build(sc);
    let Ok(plant) = PlantCore::new(plan.plant.clone()) else {
        return Vec::new();
    };
    let reference = LeaderReference::new(sc.leader.trajectory.clone());
    let steps = (sc.duration_s / VERDICT_STEP_S).floor() as u64;
    let mut out = Vec::new();
    for v in sc.followers() {
        let (Some(limit), Some(h)) = (&v.tau_max, v.offset_ned_m) else {
            continue;
        };
        let Some(index) = plan.plant.vehicles.iter().position(|p| p.id == v.id) else {
            continue;
        };
        let full = v.kind.full_index();
        let names = v.kind.actuator_names();
        let crab = sc.vehicle_control(v).crab == crate::scenario::Crab::Ilos;
        let current = sc.environment.current_ned_mps;
        // Per channel: (largest need over what it gives, when, its motion, first instant beyond,
        // instants beyond).
        let mut worst: Vec<(f64, f64, f64, Option<f64>, u64)> =
            vec![(0.0, 0.0, 0.0, None, 0); limit.len()];
        let mut samples = 0u64;
        for i in 0..=steps {
            let t = (i as f64 * VERDICT_STEP_S).min(sc.duration_s);
            let l = reference.state(t);
            let mut eta_full = l.eta;
            for (e, hh) in eta_full.iter_mut().zip(h) {
                *e += hh;
            }
            let (mut eta_dot, mut eta_ddot) = (l.eta_dot, l.eta_ddot);
            if crab {
                // A crabbing vehicle heads along its velocity through the water, so it needs no
                // sway force on a straight path (docs/design.md §4.13): ψ_d, ψ̇_d from it, ψ̈_d by a
                // central difference of ψ̇_d over ±VERDICT_STEP_S/2.
                let heading = |t: f64| water_heading(&reference.state(t), current);
                let (psi, r) = heading(t);
                let h2 = 0.5 * VERDICT_STEP_S;
                eta_full[5] = psi;
                eta_dot[5] = r;
                eta_ddot[5] = (heading(t + h2).1 - heading((t - h2).max(0.0)).1)
                    / (t + h2 - (t - h2).max(0.0));
            }
            let native = |x: &[f64; 6]| {
                let mut n = [0.0; 6];
                for (k, &f) in full.iter().enumerate() {
                    n[k] = x[f];
                }
                n
            };
            let Ok(need) = required_force(
                v.kind,
                v.buoyancy_ratio.unwrap_or(1.0),
                &native(&eta_full),
                &native(&eta_dot),
                &native(&eta_ddot),
                sc.environment.current_ned_mps,
            ) else {
                continue;
            };
            let Some(range) = plant.actuator_range(index, first_tick_at_or_after(t, sc.dt_s))
            else {
                continue;
            };
            samples += 1;
            for (c, w) in worst.iter_mut().enumerate() {
                let [lo, hi] = range[c];
                let half = 0.5 * (hi - lo);
                // A stuck channel gives no choice at all: not a limit the path can exceed.
                if half <= 0.0 {
                    continue;
                }
                // |need − b| / λ: the command the channel would need, against its limit.
                let command = (need.tau[c] - 0.5 * (hi + lo)).abs() / half * limit[c];
                if command > w.0 {
                    (w.0, w.1, w.2) = (command, t, need.nu_r[c]);
                }
                if command > limit[c] {
                    w.3.get_or_insert(t);
                    w.4 += 1;
                }
            }
        }
        for (c, (needed, at_s, motion, first, beyond)) in worst.into_iter().enumerate() {
            if let Some(first_s) = first {
                out.push(Shortfall {
                    vehicle: v.id,
                    name: v.name.clone(),
                    channel: names.get(c).copied().unwrap_or("?").to_string(),
                    needed,
                    limit: limit[c],
                    at_s,
                    first_s,
                    share: beyond as f64 / samples.max(1) as f64,
                    motion,
                });
            }
        }
    }
    out
}

/// ψ and ψ̇ of the velocity through the water of a point moving with `l` (its NED velocity
/// less the current): the heading of a vehicle that crabs. Held at the path's own heading where
/// the velocity through the water vanishes.
fn water_heading(l: &shoal_agents::LeaderState, current: [f64; 3]) -> (f64, f64) {
    let (vx, vy) = (l.eta_dot[0] - current[0], l.eta_dot[1] - current[1]);
    let speed_sq = vx * vx + vy * vy;
    if speed_sq < 1e-12 {
        return (l.eta[5], l.eta_dot[5]);
    }
    let (ax, ay) = (l.eta_ddot[0], l.eta_ddot[1]);
    (vy.atan2(vx), (vx * ay - vy * ax) / speed_sq)
}

/// One line of the verdict.
fn shortfall_note(f: &Shortfall) -> String {
    let (what, unit) = match f.channel.as_str() {
        "surge" => ("speed through the water", "m/s"),
        "sway" => ("sideways speed through the water", "m/s"),
        "heave" => ("depth rate through the water", "m/s"),
        "roll" => ("roll rate", "rad/s"),
        "pitch" => ("pitch rate", "rad/s"),
        _ => ("turn rate", "rad/s"),
    };
    format!(
        "feasibility: {} {}: holding its slot on the leader's path needs a command of up to {}, \
         its tau_max gives {} ({}×; beyond it from t = {} s, {} % of the run; the peak at t = {} \
         s, {what} {} {unit}; actuator faults included)",
        f.name,
        f.channel,
        force(f.needed, &f.channel),
        force(f.limit, &f.channel),
        round(f.needed / f.limit),
        round(f.first_s),
        round(100.0 * f.share),
        round(f.at_s),
        round(f.motion)
    )
}

/// An angle of more than a full turn is valid but rarely meant: degrees typed as radians.
fn turns(key: &str, rad: f64) -> Option<String> {
    (rad.abs() > TAU).then(|| {
        format!(
            "{key} = {} rad is {:.1} turns; if {} was meant in degrees, write {:.4}",
            round(rad),
            rad / TAU,
            round(rad),
            rad.to_radians()
        )
    })
}

/// The leader's fastest speed over the run against the slowest follower's top speed with its
/// real actuators: a formation the followers cannot keep up with.
fn leader_too_fast(sc: &Scenario) -> Option<String> {
    let reference = LeaderReference::new(sc.leader.trajectory.clone());
    let steps = (sc.duration_s / 0.1).ceil().max(1.0) as u64;
    let fastest = (0..=steps)
        .map(|i| {
            let s = reference.state((i as f64 * 0.1).min(sc.duration_s));
            s.eta_dot[0].hypot(s.eta_dot[1])
        })
        .fold(0.0, f64::max);
    let slowest = sc
        .followers()
        .map(|v| (v, RealActuators::of(v.kind).top_speed_mps))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let (v, top) = slowest;
    (fastest > top).then(|| {
        format!(
            "leader.trajectory: the leader moves at up to {} m/s, beyond the {} m/s a real {} \
             ({:?}) reaches at full thrust in still water (docs/models.md §8.6); the formation \
             holds only because the run has no thrust limit",
            round(fastest),
            round(top),
            match v.kind {
                VehicleKind::Usv => "Otter",
                VehicleKind::Auv => "REMUS 100",
            },
            v.name
        )
    })
}

/// After the run: for every follower without `tau_max`, the channel whose commanded force went
/// furthest beyond what the real vehicle's actuators give, all in one note; for every follower
/// with `tau_max`, the time each channel spent at its limit, in another.
pub(crate) fn after_run(sc: &Scenario, followers: &[FollowerMetrics]) -> Vec<String> {
    let mut notes = saturation_note(sc, followers);
    notes.extend(beyond_real(sc, followers));
    notes
}

/// The channels that spent time at their limit, per follower.
fn saturation_note(sc: &Scenario, followers: &[FollowerMetrics]) -> Vec<String> {
    let parts: Vec<String> = followers
        .iter()
        .filter_map(|f| {
            let saturated = f.saturated_s.as_ref()?;
            let kind = sc.vehicles.iter().find(|v| v.id == f.id)?.kind;
            let channels: Vec<String> = saturated
                .iter()
                .zip(kind.actuator_names())
                .filter(|(s, _)| **s > 0.0)
                .map(|(s, name)| {
                    format!(
                        "{name} {} s ({} %)",
                        round(*s),
                        round(100.0 * s / sc.duration_s)
                    )
                })
                .collect();
            (!channels.is_empty()).then(|| format!("{} {}", f.name, channels.join(", ")))
        })
        .collect();
    if parts.is_empty() {
        return Vec::new();
    }
    vec![format!(
        "time at the actuator limits (tau_max): {}",
        parts.join("; ")
    )]
}

fn beyond_real(sc: &Scenario, followers: &[FollowerMetrics]) -> Vec<String> {
    let mut beyond = Vec::new();
    for f in followers {
        let Some(v) = sc.vehicles.iter().find(|v| v.id == f.id) else {
            continue;
        };
        if v.tau_max.is_some() {
            continue;
        }
        let real = RealActuators::of(v.kind);
        let worst = f
            .tau_peak
            .iter()
            .zip(real.tau_max)
            .zip(v.kind.actuator_names())
            .map(|((peak, limit), name)| (peak / limit, *peak, *limit, *name))
            .max_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((ratio, peak, limit, name)) = worst
            && ratio > 1.0
        {
            beyond.push(format!(
                "{} {name} {} ({:.0}× its {})",
                f.name,
                force(peak, name),
                ratio,
                force(limit, name)
            ));
        }
    }
    if beyond.is_empty() {
        return Vec::new();
    }
    // A note is one line: a large swarm lists its first vehicles and counts the rest.
    const LISTED: usize = 8;
    let more = beyond.len().saturating_sub(LISTED);
    beyond.truncate(LISTED);
    if more > 0 {
        beyond.push(format!("and {more} more vehicles"));
    }
    vec![format!(
        "commanded forces beyond what the real vehicles' actuators give: {}; this run has no \
         thrust limit (tau_max with the real limits of docs/models.md §8.5 gives one)",
        beyond.join(", ")
    )]
}

/// A generalized force with its unit (N, or N·m for the moments), in kN above 10 kN.
fn force(value: f64, channel: &str) -> String {
    let unit = if matches!(channel, "roll" | "pitch" | "yaw") {
        "N·m"
    } else {
        "N"
    };
    if value >= 10_000.0 {
        format!("{:.1} k{unit}", value / 1000.0)
    } else {
        format!("{} {unit}", round(value))
    }
}

/// Three significant digits, no float noise (114.004 → 114, 2.4698 → 2.47, 0.06813 → 0.0681).
fn round(v: f64) -> String {
    let magnitude = if v == 0.0 {
        0
    } else {
        v.abs().log10().floor() as i32
    };
    let decimals = (2 - magnitude).clamp(0, 9) as usize;
    let s = format!("{v:.decimals$}");
    if !s.contains('.') {
        return s;
    }
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        Scenario::paper().expect("the paper scenario")
    }

    #[test]
    fn the_paper_scenario_is_only_too_fast_for_a_remus() {
        let notes = before_run(&paper());
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(notes[0].contains("REMUS 100"), "{}", notes[0]);
        assert!(notes[0].contains("2.47 m/s"), "{}", notes[0]);
    }

    #[test]
    fn slips_are_named_by_their_key() {
        let mut sc = paper();
        if let Some(h) = sc.vehicles[2].offset_ned_m.as_mut() {
            h[2] = -5.0;
        }
        sc.delay.acoustic_s = [100.0, 300.0];
        sc.leader.trajectory = LeaderPath::Line {
            speed_mps: 1.0,
            heading_rad: 45.0,
            start_ned_m: [0.0; 3],
        };
        let notes = before_run(&sc).join("\n");
        assert!(notes.contains("vehicle[2] (\"AUV 3\").offset_ned_m: the slot is 5 m above"));
        assert!(notes.contains("delay.acoustic_s: up to 300 s"));
        assert!(notes.contains("heading_rad = 45 rad is 7.2 turns"));
        assert!(notes.contains("write 0.7854"));
        // 1 m/s is within every vehicle's reach.
        assert!(!notes.contains("leader moves"), "{notes}");
    }

    fn limited() -> Scenario {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/paper-thrust-limited.toml"
        );
        Scenario::load(std::path::Path::new(file)).expect("paper-thrust-limited")
    }

    #[test]
    fn on_the_thrust_limited_scenario_only_the_yaw_bias_beyond_the_rudder_is_infeasible() {
        // The leader at 80 % of the REMUS 100's top speed is within every vehicle's limits for a
        // vehicle that crabs; the +5 N·m yaw bias on AUV 4 exceeds its 4.47 N·m rudder from 500 s.
        let verdict = feasibility(&limited());
        assert_eq!(verdict.len(), 1, "{verdict:?}");
        let f = &verdict[0];
        assert_eq!((f.vehicle, f.channel.as_str()), (4, "yaw"));
        assert_eq!(f.first_s, 500.0);
        // What must be commanded so that the rudder plus the bias gives the need: more than the
        // bias alone can leave, 5 − 4.47 = 0.53 N·m, over the limit.
        assert!(f.needed > 5.0 && f.needed < 6.0, "{f:?}");
        // 300 of the 800 s are after the fault.
        assert!((f.share - 0.375).abs() < 0.01, "{f:?}");
        // Holding ψ₀ instead (no crab) the USVs' 12 N sway stand-in cannot hold the cross flow.
        let mut held = limited();
        held.control.crab = crate::scenario::Crab::None;
        let names: Vec<(u32, String)> = feasibility(&held)
            .into_iter()
            .map(|f| (f.vehicle, f.channel))
            .collect();
        assert!(names.contains(&(1, "sway".into())), "{names:?}");
        assert!(names.contains(&(2, "sway".into())), "{names:?}");
    }

    #[test]
    fn a_vehicle_too_weak_for_the_path_is_named_with_its_channel() {
        // AUV 5 with a third of its surge thrust: 13.7 N gives about 1.3 m/s through the water,
        // the path needs up to 1.98 m/s over ground in a 0.3 m/s current (21 N measured); its speed
        // through the water where the need peaks is 1.73 m/s.
        let mut sc = limited();
        sc.faults.clear();
        if let Some(t) = sc.vehicles[4].tau_max.as_mut() {
            t[0] = 41.2 / 3.0;
        }
        let verdict = feasibility(&sc);
        assert_eq!(verdict.len(), 1, "{verdict:?}");
        let f = &verdict[0];
        assert_eq!((f.name.as_str(), f.channel.as_str()), ("AUV 5", "surge"));
        assert!(f.needed / f.limit > 1.5, "{f:?}");
        assert!(
            f.motion > 1.5,
            "the speed through the water at the peak: {f:?}"
        );
        let note = shortfall_note(f);
        assert!(note.contains("AUV 5 surge"), "{note}");
    }

    #[test]
    fn a_fast_sine_is_too_fast_whatever_its_mean_speed() {
        let mut sc = paper();
        sc.leader.trajectory = LeaderPath::Sine {
            speed_mps: 1.0,
            amplitude_m: 20.0,
            omega_radps: 5.7,
            start_ned_m: [0.0; 3],
        };
        let notes = before_run(&sc).join("\n");
        // Lateral speed A ω = 114 m/s.
        assert!(notes.contains("up to 114 m/s"), "{notes}");
    }

    #[test]
    fn commanded_forces_beyond_the_real_actuators_are_reported_after_the_run() {
        let sc = paper();
        let mut f = FollowerMetrics {
            id: 4,
            name: "AUV 4".into(),
            kind: "auv".into(),
            rmse_m: None,
            mae_m: None,
            max_error_m: None,
            triggers: 0,
            mean_trigger_interval_s: None,
            min_trigger_interval_s: None,
            samples_lost: 0,
            lambda_hat_final: vec![1.0; 6],
            bhat_final: vec![0.0; 6],
            tau_peak: vec![30.0, 14_000.0, 1.0, 0.1, 1.0, 1.0],
            bhat_peak: vec![0.0; 6],
            saturated_s: None,
            crashed_at_s: None,
        };
        let notes = after_run(&sc, std::slice::from_ref(&f));
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(
            notes[0].contains("AUV 4 sway 14.0 kN (2500× its 5.6 N)"),
            "{}",
            notes[0]
        );
        f.tau_peak = vec![30.0, 1.0, 1.0, 0.1, 1.0, 1.0];
        assert!(after_run(&sc, &[f]).is_empty());
    }
}
