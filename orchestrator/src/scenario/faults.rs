//! `[[fault]]` entries → [`Fault`]s: targets resolved to ids, channel names to native τ indices,
//! link selectors built, and the checks that need the whole fault list (contradictory actuator
//! faults at the same time, restarts of agents that are not down). Also the resolved schedule.

use shoal_protocol::time::first_tick_at_or_after;
use shoal_protocol::{FaultAction, FaultQuantity, FaultSchedule, LinkSelector, ScheduledFault};

use super::graph::{LEADER_NAME, base_graph, node_problem};
use super::raw::{FaultKind, RawFault, RawTarget};
use super::rules::{R, multiple_of_dt, num, positive, unit_interval};
use super::source::{KeyPath, Source};
use super::types::*;

/// First tick with t_k ≥ t, for any finite or infinite t. `first_tick_at_or_after` walks up from
/// ⌊t/dt⌋, which never ends once ticks are beyond f64's integer precision; such a tick is never
/// reached anyway (runs are capped far below).
pub(crate) fn tick_at_or_after(t: f64, dt: f64) -> u64 {
    if t / dt < 1e15 {
        first_tick_at_or_after(t, dt)
    } else {
        u64::MAX
    }
}

/// Which keys each kind takes besides `at_s`/`kind`; the first list is required, the second
/// optional. Everything else is an error.
fn keys_of(kind: FaultKind) -> (&'static [&'static str], &'static [&'static str]) {
    match kind {
        FaultKind::Effectiveness | FaultKind::Bias | FaultKind::Stuck => {
            (&["target", "channel", "value"], &["until_s"])
        }
        FaultKind::Ramp => (&["target", "channel", "of", "value", "until_s"], &[]),
        FaultKind::Intermittent => (
            &["target", "channel", "of", "value", "duty", "period_s"],
            &["until_s"],
        ),
        FaultKind::LinkDown | FaultKind::LinkUp => (&["from", "to"], &["until_s"]),
        FaultKind::DelaySpike => (&["extra_s"], &["link_class", "from", "to", "until_s"]),
        FaultKind::Loss => (&["probability"], &["link_class", "from", "to", "until_s"]),
        FaultKind::AgentCrash => (&["target"], &["until_s"]),
        FaultKind::AgentRestart => (&["target"], &[]),
    }
}

fn is_link(kind: FaultKind) -> bool {
    matches!(
        kind,
        FaultKind::LinkDown | FaultKind::LinkUp | FaultKind::DelaySpike | FaultKind::Loss
    )
}

/// Resolves and checks `raws` (the `[[fault]]` entries of one file) against `s`, whose
/// `faults` are the ones already accepted. `existing_label` names those in messages when they
/// come from another file; with `only_firing` (live injection) the overlap check skips the
/// existing faults that never fire in this run.
pub(crate) fn resolve(
    src: &Source,
    raws: &[RawFault],
    s: &Scenario,
    existing_label: &str,
    only_firing: bool,
) -> R<Vec<Fault>> {
    let mut out = Vec::with_capacity(raws.len());
    for (i, rf) in raws.iter().enumerate() {
        out.push(one(src, &KeyPath::root().key("fault").index(i), rf, s)?);
    }
    check_overlaps(src, s, &out, existing_label, only_firing)?;
    check_restarts(src, s, &out)?;
    Ok(out)
}

fn one(src: &Source, fp: &KeyPath, rf: &RawFault, s: &Scenario) -> R<Fault> {
    check_times(src, fp, rf)?;
    check_keys(src, fp, rf)?;
    let action = match rf.kind {
        FaultKind::Effectiveness
        | FaultKind::Bias
        | FaultKind::Stuck
        | FaultKind::Ramp
        | FaultKind::Intermittent => actuator_action(src, fp, rf, s)?,
        FaultKind::LinkDown | FaultKind::LinkUp => {
            let (from, to) = link(src, fp, rf, s)?.unwrap_or_default();
            if rf.kind == FaultKind::LinkDown {
                FaultAction::LinkDown { from, to }
            } else {
                FaultAction::LinkUp { from, to }
            }
        }
        FaultKind::DelaySpike | FaultKind::Loss => link_quality_action(src, fp, rf, s)?,
        FaultKind::AgentCrash | FaultKind::AgentRestart => {
            let vehicle = target(src, fp, rf, s)?;
            if rf.kind == FaultKind::AgentCrash {
                FaultAction::AgentCrash { vehicle }
            } else {
                FaultAction::AgentRestart { vehicle }
            }
        }
    };
    Ok(Fault {
        at_s: rf.at_s,
        until_s: rf.until_s,
        action,
    })
}

/// `at_s` and `until_s` on their own, before anything the kind decides.
fn check_times(src: &Source, fp: &KeyPath, rf: &RawFault) -> R<()> {
    if rf.at_s < 0.0 {
        return Err(src.bad(&fp.key("at_s"), "must be >= 0", num(rf.at_s)));
    }
    if let Some(u) = rf.until_s
        && u <= rf.at_s
    {
        return Err(src.bad(
            &fp.key("until_s"),
            format!("must be after at_s = {}", num(rf.at_s)),
            num(u),
        ));
    }
    Ok(())
}

/// Every key the entry gives applies to its kind, and every key its kind requires is given.
fn check_keys(src: &Source, fp: &KeyPath, rf: &RawFault) -> R<()> {
    let kind = rf.kind;
    let kind_name = kind.name();
    let (required, optional) = keys_of(kind);
    let present = rf.present_keys();
    for &key in &present {
        if required.contains(&key) || optional.contains(&key) {
            continue;
        }
        let why = if key == "target" && is_link(kind) {
            "link faults take no target; name the link with from and to".to_string()
        } else if key == "until_s" && kind == FaultKind::AgentRestart {
            "does not apply to agent_restart (give the agent_crash an until_s instead)".to_string()
        } else {
            format!("does not apply to kind = {kind_name:?}")
        };
        return Err(src.err(&fp.key(key), why));
    }
    for key in required {
        if !present.contains(key) {
            let why = if *key == "until_s" {
                "is required for kind = \"ramp\" (the ramp ends there, then holds)".to_string()
            } else {
                format!("is required for kind = {kind_name:?}")
            };
            return Err(src.err(&fp.key(key), why));
        }
    }
    Ok(())
}

/// An effectiveness, bias, stuck, ramp or intermittent fault on one channel of a vehicle.
fn actuator_action(src: &Source, fp: &KeyPath, rf: &RawFault, s: &Scenario) -> R<FaultAction> {
    let kind = rf.kind;
    let vehicle = actuator_target(src, fp, rf, s)?;
    let actuator = channel(src, fp, rf, vehicle)?;
    let value = rf.value.unwrap_or_default();
    let of = rf.of.map(FaultQuantity::from);
    let sets_effectiveness =
        kind == FaultKind::Effectiveness || of == Some(FaultQuantity::Effectiveness);
    if sets_effectiveness && !(value > 0.0 && value <= 1.0) {
        let why = if value <= 0.0 {
            "an effectiveness must be in (0, 1]: a dead channel violates Assumption 2"
        } else {
            "an effectiveness must be in (0, 1]: a fault cannot add thrust"
        };
        return Err(src.bad(&fp.key("value"), why, num(value)));
    }
    let vehicle = vehicle.id;
    let of = of.unwrap_or(FaultQuantity::Effectiveness);
    Ok(match kind {
        FaultKind::Effectiveness => FaultAction::Effectiveness {
            vehicle,
            actuator,
            value,
        },
        FaultKind::Bias => FaultAction::Bias {
            vehicle,
            actuator,
            value,
        },
        FaultKind::Stuck => FaultAction::Stuck {
            vehicle,
            actuator,
            value,
        },
        FaultKind::Ramp => FaultAction::Ramp {
            vehicle,
            actuator,
            of,
            value,
        },
        _ => {
            let duty = rf.duty.unwrap_or_default();
            if !(duty > 0.0 && duty <= 1.0) {
                return Err(src.bad(&fp.key("duty"), "must be in (0, 1]", num(duty)));
            }
            let period_s = rf.period_s.unwrap_or_default();
            multiple_of_dt(src, &fp.key("period_s"), period_s, s.dt_s)?;
            FaultAction::Intermittent {
                vehicle,
                actuator,
                of,
                value,
                duty,
                period_s,
            }
        }
    })
}

/// A delay spike or a loss, on one link, one class of links or all of them.
fn link_quality_action(src: &Source, fp: &KeyPath, rf: &RawFault, s: &Scenario) -> R<FaultAction> {
    let links = match (link(src, fp, rf, s)?, rf.link_class) {
        (Some(_), Some(_)) => {
            return Err(src.err(
                &fp.key("link_class"),
                "give link_class or from/to, not both",
            ));
        }
        (Some((from, to)), None) => LinkSelector::Link { from, to },
        (None, Some(LinkClass::Radio)) => LinkSelector::Radio,
        (None, Some(LinkClass::Acoustic)) => LinkSelector::Acoustic,
        (None, None) => LinkSelector::All,
    };
    if rf.kind == FaultKind::DelaySpike {
        let extra_s = rf.extra_s.unwrap_or_default();
        positive(src, &fp.key("extra_s"), extra_s)?;
        Ok(FaultAction::DelaySpike { links, extra_s })
    } else {
        let probability = rf.probability.unwrap_or_default();
        unit_interval(src, &fp.key("probability"), probability)?;
        Ok(FaultAction::Loss { links, probability })
    }
}

/// `target` → node id (0 for the leader).
fn target(src: &Source, fp: &KeyPath, rf: &RawFault, s: &Scenario) -> R<u32> {
    let p = fp.key("target");
    match &rf.target {
        None => Err(src.err(&p, "is required")),
        Some(RawTarget::Id(0)) => Ok(0),
        Some(RawTarget::Name(n)) if n == LEADER_NAME => Ok(0),
        Some(RawTarget::Id(id)) => s
            .vehicles
            .iter()
            .find(|v| i64::from(v.id) == *id)
            .map(|v| v.id)
            .ok_or_else(|| src.bad(&p, "no vehicle has this id", id)),
        Some(RawTarget::Name(n)) => s
            .vehicles
            .iter()
            .find(|v| v.name == *n)
            .map(|v| v.id)
            .ok_or_else(|| src.bad(&p, "no vehicle has this name", format!("{n:?}"))),
    }
}

fn actuator_target<'s>(
    src: &Source,
    fp: &KeyPath,
    rf: &RawFault,
    s: &'s Scenario,
) -> R<&'s Vehicle> {
    let id = target(src, fp, rf, s)?;
    match s.vehicles.iter().find(|v| v.id == id) {
        Some(v) => Ok(v),
        None => Err(src.err(
            &fp.key("target"),
            "the leader is a kinematic reference without actuators; actuator faults need a vehicle",
        )),
    }
}

fn channel(src: &Source, fp: &KeyPath, rf: &RawFault, v: &Vehicle) -> R<usize> {
    let p = fp.key("channel");
    let Some(c) = rf.channel else {
        return Err(src.err(&p, "is required"));
    };
    c.native_index(v.kind).ok_or_else(|| {
        let has = v.kind.actuator_names();
        src.bad(
            &p,
            format!(
                "{:?} is a {} and has no such channel (it has {})",
                v.name,
                v.kind.name(),
                has.join(", ")
            ),
            format!("{:?}", c.name()),
        )
    })
}

/// `from`/`to` → a directed link of the base graph, or `None` when neither is given.
fn link(src: &Source, fp: &KeyPath, rf: &RawFault, s: &Scenario) -> R<Option<(u32, u32)>> {
    let (from, to) = match (rf.from, rf.to) {
        (None, None) => return Ok(None),
        (Some(_), None) => return Err(src.err(&fp.key("to"), "is required with from")),
        (None, Some(_)) => return Err(src.err(&fp.key("from"), "is required with to")),
        (Some(f), Some(t)) => (f, t),
    };
    for (key, node) in [("from", from), ("to", to)] {
        if let Some(why) = node_problem(node, &s.vehicles) {
            return Err(src.bad(&fp.key(key), why, node));
        }
    }
    if to == 0 {
        return Err(src.bad(
            &fp.key("to"),
            "the leader receives nothing: no link ends at node 0",
            to,
        ));
    }
    if from == to {
        return Err(src.bad(&fp.key("to"), "must differ from from", to));
    }
    let in_graph =
        base_graph(s.topology.edges.as_deref(), &s.vehicles).is_ok_and(|g| g.has_link(from, to));
    if !in_graph {
        return Err(src.bad(
            &fp.key("to"),
            "this link is not in topology.edges",
            format!("{from}->{to}"),
        ));
    }
    Ok(Some((from, to)))
}

/// What an actuator fault sets on its channel: λ, b, or τ_act itself.
#[derive(Clone, Copy, PartialEq)]
enum Sets {
    Effectiveness,
    Bias,
    Output,
}

/// Active tick window [start, end) of a fault, whether or not the run lasts that long: a
/// script that contradicts itself after the end is still wrong, and `--duration` may lengthen
/// the run. A ramp holds its end value, so it stays in force for good.
fn window(f: &Fault, dt: f64) -> (u64, u64) {
    let start = tick_at_or_after(f.at_s, dt);
    let end = match (f.action, f.until_s) {
        (FaultAction::Ramp { .. }, _) | (_, None) => u64::MAX,
        (_, Some(u)) => tick_at_or_after(u, dt),
    };
    (start, end)
}

fn actuator_key(action: &FaultAction) -> Option<(u32, usize, Sets)> {
    let sets = match *action {
        FaultAction::Effectiveness { .. } => Sets::Effectiveness,
        FaultAction::Bias { .. } => Sets::Bias,
        FaultAction::Stuck { .. } => Sets::Output,
        FaultAction::Ramp { of, .. } | FaultAction::Intermittent { of, .. } => match of {
            FaultQuantity::Effectiveness => Sets::Effectiveness,
            FaultQuantity::Bias => Sets::Bias,
        },
        _ => return None,
    };
    Some((action.vehicle()?, action.actuator()?, sets))
}

fn describe(f: &Fault, s: &Scenario) -> String {
    let (vehicle, channel) = match (f.action.vehicle(), f.action.actuator()) {
        (Some(v), Some(c)) => (v, c),
        _ => return f.action.kind_name().to_string(),
    };
    let v = s.vehicles.iter().find(|x| x.id == vehicle);
    let name = v.map_or_else(|| vehicle.to_string(), |v| format!("{:?}", v.name));
    let ch = v
        .and_then(|v| Actuator::from_native(v.kind, channel))
        .map_or("?", Actuator::name);
    let until = match (f.action, f.until_s) {
        (FaultAction::Ramp { .. }, _) | (_, None) => "on".to_string(),
        (_, Some(u)) => format!("to {} s", num(u)),
    };
    format!(
        "{} on {name} {ch} from {} s {until}",
        f.action.kind_name(),
        num(f.at_s)
    )
}

/// Two faults on the same quantity of one channel at the same time: constant `effectiveness`
/// faults compose (their values multiply) and so do constant `bias` faults (they add), as two
/// independent faults of one actuator do; a ramp or an intermittent fault *sets* its quantity,
/// so it contradicts any other fault on it; a stuck channel ignores every other fault on it.
/// `only_firing`: existing faults that never fire in this run (they start after its end) are
/// left out – live injection checks against the run as it is, not as it might be lengthened.
fn check_overlaps(
    src: &Source,
    s: &Scenario,
    new: &[Fault],
    existing_label: &str,
    only_firing: bool,
) -> R<()> {
    let all: Vec<&Fault> = s.faults.iter().chain(new).collect();
    let old = s.faults.len();
    let constant = |f: &Fault| {
        matches!(
            f.action,
            FaultAction::Effectiveness { .. } | FaultAction::Bias { .. }
        )
    };
    for (bi, b) in all.iter().enumerate().skip(old) {
        let Some((bv, bc, bs)) = actuator_key(&b.action) else {
            continue;
        };
        let (b0, b1) = window(b, s.dt_s);
        for (ai, a) in all.iter().enumerate().take(bi) {
            let Some((av, ac, as_)) = actuator_key(&a.action) else {
                continue;
            };
            if only_firing && ai < old && !fires(a, s) {
                continue;
            }
            let (a0, a1) = window(a, s.dt_s);
            if av != bv || ac != bc || !(a0 < b1 && b0 < a1) {
                continue;
            }
            let why = if as_ == Sets::Output || bs == Sets::Output {
                "a stuck channel ignores every other fault on it"
            } else if as_ != bs || (constant(a) && constant(b)) {
                continue;
            } else if bs == Sets::Effectiveness {
                "a ramp or an intermittent fault sets the effectiveness, so no other fault may act \
                 on it at the same time (constant effectiveness faults multiply)"
            } else {
                "a ramp or an intermittent fault sets the bias, so no other fault may act on it at \
                 the same time (constant biases add)"
            };
            let other = if ai < old {
                format!("fault[{ai}]{existing_label}")
            } else {
                format!("fault[{}]", ai - old)
            };
            return Err(src.err(
                &KeyPath::root().key("fault").index(bi - old).key("at_s"),
                format!("overlaps {other} ({}): {why}", describe(a, s)),
            ));
        }
    }
    Ok(())
}

/// An `agent_restart` only acts on a crashed agent; one that finds its agent alive is a mistake
/// in the script, not a no-op to skip silently.
fn check_restarts(src: &Source, s: &Scenario, new: &[Fault]) -> R<()> {
    let schedule = schedule_within(s.faults.iter().chain(new), s.dt_s, u64::MAX);
    for (i, f) in new.iter().enumerate() {
        let FaultAction::AgentRestart { vehicle } = f.action else {
            continue;
        };
        let (start, _) = window(f, s.dt_s);
        if start == 0 || schedule.agent_alive(vehicle, start - 1) {
            return Err(src.bad(
                &KeyPath::root().key("fault").index(i).key("at_s"),
                format!(
                    "the agent of node {vehicle} is not down just before this restart (add an agent_crash before it)"
                ),
                num(f.at_s),
            ));
        }
    }
    Ok(())
}

/// The resolved schedule over `faults` (indices are positions in that sequence); faults that
/// never fire in the run are left out.
pub(crate) fn schedule<'f>(faults: impl Iterator<Item = &'f Fault>, s: &Scenario) -> FaultSchedule {
    schedule_within(faults, s.dt_s, s.ticks())
}

/// The schedule of the faults that start before tick `ticks`.
fn schedule_within<'f>(
    faults: impl Iterator<Item = &'f Fault>,
    dt: f64,
    ticks: u64,
) -> FaultSchedule {
    let faults = faults
        .enumerate()
        .filter_map(|(index, f)| {
            let start_tick = tick_at_or_after(f.at_s, dt);
            (start_tick < ticks).then(|| ScheduledFault {
                index,
                at_s: f.at_s,
                until_s: f.until_s,
                start_tick,
                end_tick: f.until_s.map(|u| tick_at_or_after(u, dt)),
                action: f.action,
            })
        })
        .collect();
    FaultSchedule { faults }
}

/// Whether the fault takes effect before the run ends.
pub(crate) fn fires(f: &Fault, s: &Scenario) -> bool {
    tick_at_or_after(f.at_s, s.dt_s) < s.ticks()
}

pub(crate) fn summary_line(f: &Fault, s: &Scenario) -> String {
    let name = |id: u32| {
        if id == 0 {
            "leader".to_string()
        } else {
            s.vehicles
                .iter()
                .find(|v| v.id == id)
                .map_or_else(|| id.to_string(), |v| format!("{:?}", v.name))
        }
    };
    let channel = |id: u32, c: usize| {
        s.vehicles
            .iter()
            .find(|v| v.id == id)
            .and_then(|v| Actuator::from_native(v.kind, c))
            .map_or("?", Actuator::name)
    };
    let q = |of: FaultQuantity| match of {
        FaultQuantity::Effectiveness => "effectiveness",
        FaultQuantity::Bias => "bias",
    };
    match f.action {
        FaultAction::Effectiveness {
            vehicle,
            actuator: c,
            value,
        } => format!(
            "effectiveness {} {} = {}",
            name(vehicle),
            channel(vehicle, c),
            num(value)
        ),
        FaultAction::Bias {
            vehicle,
            actuator: c,
            value,
        } => format!("bias {} {} {:+}", name(vehicle), channel(vehicle, c), value),
        FaultAction::Stuck {
            vehicle,
            actuator: c,
            value,
        } => format!(
            "stuck {} {} at {}",
            name(vehicle),
            channel(vehicle, c),
            num(value)
        ),
        FaultAction::Ramp {
            vehicle,
            actuator: c,
            of,
            value,
        } => format!(
            "ramp {} {} {} to {}",
            name(vehicle),
            channel(vehicle, c),
            q(of),
            num(value)
        ),
        FaultAction::Intermittent {
            vehicle,
            actuator: c,
            of,
            value,
            duty,
            period_s,
        } => format!(
            "intermittent {} {} {} = {} for {} % of every {} s",
            name(vehicle),
            channel(vehicle, c),
            q(of),
            num(value),
            num(duty * 100.0),
            num(period_s)
        ),
        FaultAction::LinkDown { from, to } => format!("link_down {from}->{to}"),
        FaultAction::LinkUp { from, to } => format!("link_up {from}->{to}"),
        FaultAction::DelaySpike { links, extra_s } => {
            format!("delay_spike +{} s on {}", num(extra_s), links.describe())
        }
        FaultAction::Loss { links, probability } => {
            format!("loss p = {} on {}", num(probability), links.describe())
        }
        FaultAction::AgentCrash { vehicle } => format!("agent_crash {}", name(vehicle)),
        FaultAction::AgentRestart { vehicle } => format!("agent_restart {}", name(vehicle)),
    }
}
