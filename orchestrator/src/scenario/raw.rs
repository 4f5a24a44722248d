//! The file form: what serde reads from a scenario or faults file, key for key, before any value
//! is checked. Keys whose default depends on other keys (the metrics window, the switch period)
//! or on the kind of a thing (trajectory, vehicle, fault keys) are `Option`s here, so validation
//! can tell "absent" from "given" and reject keys that do not apply. Tables whose defaults are
//! fixed reuse the resolved types directly.
//!
//! The same structs, filled from a resolved [`Scenario`], write `scenario.resolved.toml`.

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use shoal_protocol::{FaultAction, FaultQuantity, LinkSelector};

use super::types::*;

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScenario {
    pub name: Option<String>,
    pub seed: Option<i64>,
    pub dt_s: Option<f64>,
    pub duration_s: Option<f64>,
    pub metrics: Option<RawMetrics>,
    pub environment: Option<Environment>,
    pub leader: Option<RawLeader>,
    pub trigger: Option<Trigger>,
    pub control: Option<Control>,
    pub topology: Option<RawTopology>,
    pub delay: Option<Delay>,
    pub output: Option<Output>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub vehicle: Vec<RawVehicle>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fault: Vec<RawFault>,
}

/// A `--faults FILE`: nothing but `[[fault]]` entries.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawFaultsFile {
    #[serde(default)]
    pub fault: Vec<RawFault>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMetrics {
    pub window_s: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLeader {
    pub period_s: Option<f64>,
    pub trajectory: Option<RawTrajectory>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum TrajectoryType {
    Sine,
    Line,
    Circle,
    Waypoints,
}

impl TrajectoryType {
    pub(super) fn name(self) -> &'static str {
        match self {
            TrajectoryType::Sine => "sine",
            TrajectoryType::Line => "line",
            TrajectoryType::Circle => "circle",
            TrajectoryType::Waypoints => "waypoints",
        }
    }
}

/// Flat on purpose: an internally tagged enum would make serde buffer the table and lose the
/// spans of its keys, and a key of the wrong type (e.g. `radius_m` on a sine) deserves its own
/// message rather than "unknown field".
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTrajectory {
    #[serde(rename = "type")]
    pub kind: Option<TrajectoryType>,
    pub speed_mps: Option<f64>,
    pub amplitude_m: Option<f64>,
    pub omega_radps: Option<f64>,
    pub heading_rad: Option<f64>,
    pub start_ned_m: Option<Vec<f64>>,
    pub center_ned_m: Option<Vec<f64>>,
    pub radius_m: Option<f64>,
    pub phase_rad: Option<f64>,
    pub points_ned_m: Option<Vec<Vec<f64>>>,
    pub turn_radius_m: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTopology {
    pub p_link: Option<f64>,
    pub switch_period_s: Option<f64>,
    pub enforce_spanning_tree: Option<bool>,
    pub edges: Option<Vec<[u32; 2]>>,
}

/// Vectors are `Vec`s here: their length depends on the vehicle's kind, and a wrong length gets a
/// message that says which length is right.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawVehicle {
    pub id: u32,
    pub name: String,
    pub kind: VehicleKind,
    pub model: Model,
    pub controller: Option<ControllerKind>,
    pub offset_ned_m: Option<Vec<f64>>,
    pub spread_m: Option<f64>,
    pub spread_around: Option<SpreadAround>,
    pub initial_pose: Option<Vec<f64>>,
    pub initial_velocity: Option<Vec<f64>>,
    pub tau_schedule: Option<Vec<TauStep>>,
    pub buoyancy_ratio: Option<f64>,
    pub nominal_model_error: Option<f64>,
    pub tau_max: Option<Vec<f64>>,
    pub control: Option<ControlOverride>,
    pub trigger: Option<TriggerOverride>,
    pub external: Option<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum FaultKind {
    Effectiveness,
    Bias,
    Stuck,
    Ramp,
    Intermittent,
    LinkDown,
    LinkUp,
    DelaySpike,
    Loss,
    AgentCrash,
    AgentRestart,
}

impl FaultKind {
    pub(super) fn name(self) -> &'static str {
        match self {
            FaultKind::Effectiveness => "effectiveness",
            FaultKind::Bias => "bias",
            FaultKind::Stuck => "stuck",
            FaultKind::Ramp => "ramp",
            FaultKind::Intermittent => "intermittent",
            FaultKind::LinkDown => "link_down",
            FaultKind::LinkUp => "link_up",
            FaultKind::DelaySpike => "delay_spike",
            FaultKind::Loss => "loss",
            FaultKind::AgentCrash => "agent_crash",
            FaultKind::AgentRestart => "agent_restart",
        }
    }
}

/// `of` of a ramp or intermittent fault, in its TOML spelling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Of {
    Effectiveness,
    Bias,
}

impl From<Of> for FaultQuantity {
    fn from(of: Of) -> Self {
        match of {
            Of::Effectiveness => FaultQuantity::Effectiveness,
            Of::Bias => FaultQuantity::Bias,
        }
    }
}

impl From<FaultQuantity> for Of {
    fn from(q: FaultQuantity) -> Self {
        match q {
            FaultQuantity::Effectiveness => Of::Effectiveness,
            FaultQuantity::Bias => Of::Bias,
        }
    }
}

/// `target = 2` or `target = "USV 2"`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RawTarget {
    Id(i64),
    Name(String),
}

impl std::fmt::Display for RawTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RawTarget::Id(id) => write!(f, "{id}"),
            RawTarget::Name(name) => write!(f, "{name:?}"),
        }
    }
}

impl Serialize for RawTarget {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            RawTarget::Id(id) => s.serialize_i64(*id),
            RawTarget::Name(name) => s.serialize_str(name),
        }
    }
}

// Hand-written so a wrong type says "a vehicle id or name" instead of serde's untagged-enum
// "data did not match any variant".
impl<'de> Deserialize<'de> for RawTarget {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct TargetVisitor;
        impl Visitor<'_> for TargetVisitor {
            type Value = RawTarget;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a vehicle id (integer) or name (string)")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<RawTarget, E> {
                Ok(RawTarget::Id(v))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<RawTarget, E> {
                Ok(RawTarget::Id(i64::try_from(v).unwrap_or(i64::MAX)))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<RawTarget, E> {
                Ok(RawTarget::Name(v.to_string()))
            }
        }
        d.deserialize_any(TargetVisitor)
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawFault {
    pub at_s: f64,
    pub until_s: Option<f64>,
    pub target: Option<RawTarget>,
    pub kind: FaultKind,
    pub channel: Option<Actuator>,
    pub value: Option<f64>,
    pub of: Option<Of>,
    pub duty: Option<f64>,
    pub period_s: Option<f64>,
    pub from: Option<u32>,
    pub to: Option<u32>,
    pub link_class: Option<LinkClass>,
    pub extra_s: Option<f64>,
    pub probability: Option<f64>,
}

impl RawFault {
    fn empty(at_s: f64, until_s: Option<f64>, kind: FaultKind) -> Self {
        Self {
            at_s,
            until_s,
            target: None,
            kind,
            channel: None,
            value: None,
            of: None,
            duty: None,
            period_s: None,
            from: None,
            to: None,
            link_class: None,
            extra_s: None,
            probability: None,
        }
    }

    /// Which keys are set, by TOML name (for "does not apply" checks).
    pub(super) fn present_keys(&self) -> Vec<&'static str> {
        let mut keys = Vec::new();
        let mut add = |set: bool, key: &'static str| {
            if set {
                keys.push(key);
            }
        };
        add(self.until_s.is_some(), "until_s");
        add(self.target.is_some(), "target");
        add(self.channel.is_some(), "channel");
        add(self.value.is_some(), "value");
        add(self.of.is_some(), "of");
        add(self.duty.is_some(), "duty");
        add(self.period_s.is_some(), "period_s");
        add(self.from.is_some(), "from");
        add(self.to.is_some(), "to");
        add(self.link_class.is_some(), "link_class");
        add(self.extra_s.is_some(), "extra_s");
        add(self.probability.is_some(), "probability");
        keys
    }
}

// ---- resolved scenario → file form (scenario.resolved.toml) ----

impl RawScenario {
    /// Every default written out; loading the result gives back an equal [`Scenario`].
    pub(super) fn from_resolved(s: &Scenario) -> Self {
        Self {
            name: Some(s.name.clone()),
            seed: Some(i64::try_from(s.seed).unwrap_or(i64::MAX)),
            dt_s: Some(s.dt_s),
            duration_s: Some(s.duration_s),
            metrics: Some(RawMetrics {
                window_s: Some(s.metrics.window_s),
            }),
            environment: Some(s.environment.clone()),
            leader: Some(RawLeader {
                period_s: Some(s.leader.period_s),
                trajectory: Some(RawTrajectory::from_resolved(&s.leader.trajectory)),
            }),
            trigger: Some(s.trigger.clone()),
            control: Some(s.control.clone()),
            topology: Some(RawTopology {
                p_link: Some(s.topology.p_link),
                switch_period_s: Some(s.topology.switch_period_s),
                enforce_spanning_tree: Some(s.topology.enforce_spanning_tree),
                edges: s.topology.edges.clone(),
            }),
            delay: Some(s.delay.clone()),
            output: Some(s.output.clone()),
            vehicle: s.vehicles.iter().map(RawVehicle::from_resolved).collect(),
            fault: s
                .faults
                .iter()
                .map(|f| RawFault::from_resolved(f, s))
                .collect(),
        }
    }
}

impl RawTrajectory {
    fn from_resolved(t: &LeaderPath) -> Self {
        let mut r = RawTrajectory::default();
        match t {
            LeaderPath::Sine {
                speed_mps,
                amplitude_m,
                omega_radps,
                start_ned_m,
            } => {
                r.kind = Some(TrajectoryType::Sine);
                r.speed_mps = Some(*speed_mps);
                r.amplitude_m = Some(*amplitude_m);
                r.omega_radps = Some(*omega_radps);
                r.start_ned_m = Some(start_ned_m.to_vec());
            }
            LeaderPath::Line {
                speed_mps,
                heading_rad,
                start_ned_m,
            } => {
                r.kind = Some(TrajectoryType::Line);
                r.speed_mps = Some(*speed_mps);
                r.heading_rad = Some(*heading_rad);
                r.start_ned_m = Some(start_ned_m.to_vec());
            }
            LeaderPath::Circle {
                center_ned_m,
                radius_m,
                speed_mps,
                phase_rad,
            } => {
                r.kind = Some(TrajectoryType::Circle);
                r.center_ned_m = Some(center_ned_m.to_vec());
                r.radius_m = Some(*radius_m);
                r.speed_mps = Some(*speed_mps);
                r.phase_rad = Some(*phase_rad);
            }
            LeaderPath::Waypoints {
                points_ned_m,
                speed_mps,
                turn_radius_m,
            } => {
                r.kind = Some(TrajectoryType::Waypoints);
                r.points_ned_m = Some(points_ned_m.iter().map(|p| p.to_vec()).collect());
                r.speed_mps = Some(*speed_mps);
                r.turn_radius_m = Some(*turn_radius_m);
            }
        }
        r
    }
}

impl RawVehicle {
    fn from_resolved(v: &Vehicle) -> Self {
        let daftc = v.is_daftc();
        let (spread_m, spread_around, initial_pose, initial_velocity) = match &v.start {
            Start::Spread { spread_m, around } => (Some(*spread_m), Some(*around), None, None),
            Start::Exact { pose, velocity } => {
                (None, None, Some(pose.clone()), Some(velocity.clone()))
            }
        };
        Self {
            id: v.id,
            name: v.name.clone(),
            kind: v.kind,
            model: Model::of(v.kind),
            controller: Some(v.controller),
            offset_ned_m: v.offset_ned_m.map(|o| o.to_vec()),
            spread_m,
            spread_around,
            initial_pose,
            initial_velocity,
            tau_schedule: (!daftc).then(|| v.tau_schedule.clone()),
            buoyancy_ratio: v.buoyancy_ratio,
            nominal_model_error: daftc.then_some(v.nominal_model_error),
            tau_max: v.tau_max.clone(),
            control: (!v.control.is_empty()).then(|| v.control.clone()),
            trigger: (!v.trigger.is_empty()).then(|| v.trigger.clone()),
            external: v.external.then_some(true),
        }
    }
}

impl RawFault {
    fn from_resolved(f: &Fault, s: &Scenario) -> Self {
        let channel_name = |vehicle: u32, channel: usize| {
            s.vehicles
                .iter()
                .find(|v| v.id == vehicle)
                .and_then(|v| Actuator::from_native(v.kind, channel))
        };
        let target = |vehicle: u32| Some(RawTarget::Id(i64::from(vehicle)));
        let r = |kind| RawFault::empty(f.at_s, f.until_s, kind);
        match f.action {
            FaultAction::Effectiveness {
                vehicle,
                actuator: channel,
                value,
            }
            | FaultAction::Bias {
                vehicle,
                actuator: channel,
                value,
            }
            | FaultAction::Stuck {
                vehicle,
                actuator: channel,
                value,
            } => {
                let kind = match f.action {
                    FaultAction::Effectiveness { .. } => FaultKind::Effectiveness,
                    FaultAction::Bias { .. } => FaultKind::Bias,
                    _ => FaultKind::Stuck,
                };
                RawFault {
                    target: target(vehicle),
                    channel: channel_name(vehicle, channel),
                    value: Some(value),
                    ..r(kind)
                }
            }
            FaultAction::Ramp {
                vehicle,
                actuator: channel,
                of,
                value,
            } => RawFault {
                target: target(vehicle),
                channel: channel_name(vehicle, channel),
                of: Some(of.into()),
                value: Some(value),
                ..r(FaultKind::Ramp)
            },
            FaultAction::Intermittent {
                vehicle,
                actuator: channel,
                of,
                value,
                duty,
                period_s,
            } => RawFault {
                target: target(vehicle),
                channel: channel_name(vehicle, channel),
                of: Some(of.into()),
                value: Some(value),
                duty: Some(duty),
                period_s: Some(period_s),
                ..r(FaultKind::Intermittent)
            },
            FaultAction::LinkDown { from, to } => RawFault {
                from: Some(from),
                to: Some(to),
                ..r(FaultKind::LinkDown)
            },
            FaultAction::LinkUp { from, to } => RawFault {
                from: Some(from),
                to: Some(to),
                ..r(FaultKind::LinkUp)
            },
            FaultAction::DelaySpike { links, extra_s } => RawFault {
                extra_s: Some(extra_s),
                ..with_links(r(FaultKind::DelaySpike), links)
            },
            FaultAction::Loss { links, probability } => RawFault {
                probability: Some(probability),
                ..with_links(r(FaultKind::Loss), links)
            },
            FaultAction::AgentCrash { vehicle } => RawFault {
                target: target(vehicle),
                ..r(FaultKind::AgentCrash)
            },
            FaultAction::AgentRestart { vehicle } => RawFault {
                target: target(vehicle),
                ..r(FaultKind::AgentRestart)
            },
        }
    }
}

fn with_links(mut r: RawFault, links: LinkSelector) -> RawFault {
    match links {
        LinkSelector::All => {}
        LinkSelector::Radio => r.link_class = Some(LinkClass::Radio),
        LinkSelector::Acoustic => r.link_class = Some(LinkClass::Acoustic),
        LinkSelector::Link { from, to } => {
            r.from = Some(from);
            r.to = Some(to);
        }
    }
    r
}
