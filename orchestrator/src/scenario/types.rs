//! The resolved scenario: every default filled in, every value checked. This is the only form the
//! engines see. Field names are the TOML keys of docs/scenario.md; closed sets of strings are enums whose
//! serde names are the TOML spellings.
//!
//! The same types also carry the scenario to child processes (bincode), so they derive serde
//! without `skip_serializing_if` (bincode's format is positional).

use serde::{Deserialize, Serialize};
pub use shoal_agents::LeaderPath;
use shoal_protocol::FaultAction;
pub use shoal_protocol::VehicleKind;

/// The whole run description. Built by [`Scenario::from_toml_str`](super::Scenario::from_toml_str)
/// and friends; a value of this type has passed validation (unless a caller mutated it since).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    pub name: String,
    /// At most `i64::MAX` (TOML integers are signed 64-bit, and the resolved file must hold it).
    pub seed: u64,
    pub dt_s: f64,
    pub duration_s: f64,
    pub metrics: Metrics,
    pub environment: Environment,
    pub leader: Leader,
    pub trigger: Trigger,
    pub control: Control,
    pub topology: Topology,
    pub delay: Delay,
    pub output: Output,
    /// Sorted by id; ids are exactly 1..=N.
    pub vehicles: Vec<Vehicle>,
    /// In file order (the index is the fault's stable id in events and metrics); `--faults`
    /// entries are appended.
    pub faults: Vec<Fault>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// [start, end] in seconds, 0 ≤ start < end ≤ duration_s.
    pub window_s: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Environment {
    /// Constant current, inertial NED velocity in m/s.
    pub current_ned_mps: [f64; 3],
}

impl Default for Environment {
    fn default() -> Self {
        Self {
            current_ned_mps: [0.3, 0.0, 0.0],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Leader {
    /// Broadcast period of the leader reference, a multiple of dt.
    pub period_s: f64,
    /// The leader's path (`[leader.trajectory]`).
    pub trajectory: LeaderPath,
}

/// Defines a global table and its per-vehicle override from one field list, so that the two can
/// never disagree on a key, a type or a default.
macro_rules! overridable_table {
    (
        $(#[$meta:meta])*
        pub struct $name:ident;
        $(#[$ometa:meta])*
        pub struct $over:ident;
        { $( $(#[$fmeta:meta])* $field:ident : $ty:ty = $default:expr, )* }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }

        $(#[$ometa])*
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $over {
            $( pub $field: Option<$ty>, )*
        }

        impl $over {
            /// `base` with every key this override sets replaced.
            pub fn apply(&self, base: &$name) -> $name {
                $name {
                    $( $field: self.$field.clone().unwrap_or_else(|| base.$field.clone()), )*
                }
            }

            /// The keys this override sets, in declaration order.
            pub fn keys(&self) -> Vec<&'static str> {
                let mut keys = Vec::new();
                $( if self.$field.is_some() { keys.push(stringify!($field)); } )*
                keys
            }

            pub fn is_empty(&self) -> bool {
                self.keys().is_empty()
            }
        }
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerKind {
    /// The paper's dynamic event-triggered mechanism (eq. 15–17).
    Dynamic,
    /// ‖ξ‖² ≥ threshold.
    Static,
    /// Every `period_s`, first at t = 0.
    Periodic,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hold {
    Zoh,
    Predictive,
    Formation,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    Leader,
    Consensus,
}

/// How neighbours enter the consensus-mode error (docs/design.md §4.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Consensus {
    /// Neighbours' poses moved with the own leader estimate; velocity from the leader estimate.
    DelayRobust,
    /// Neighbours' reconstructed poses and velocities as they are (before issue 13).
    Reconstructed,
}

/// How a follower with `tau_max` steers (docs/design.md §4.13).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Crab {
    /// The integral line-of-sight crab angle.
    Ilos,
    /// Hold ψ₀ as a fully actuated vehicle would.
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feedforward {
    Nominal,
    None,
}

overridable_table! {
    /// `[trigger]`: the event trigger (docs/design.md §4.8).
    pub struct Trigger;
    /// `[vehicle.trigger]`: single keys of `[trigger]` for one vehicle.
    pub struct TriggerOverride;
    {
        kind: TriggerKind = TriggerKind::Dynamic,
        hold: Hold = Hold::Formation,
        alpha: f64 = 0.5,
        beta: f64 = 1.0,
        gamma: f64 = 5.0,
        sigma0: f64 = 10.0,
        sigma_min: f64 = 0.001,
        threshold: f64 = 1.0,
        period_s: f64 = 0.1,
        /// Per-component weights of ξ in the full layout [x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇];
        /// all ones is the unweighted norm.
        weights: [f64; 12] = [1.0; 12],
    }
}

overridable_table! {
    /// `[control]`: formation reference and the adaptive fault-tolerant controller (docs/design.md §4).
    pub struct Control;
    /// `[vehicle.control]`: single keys of `[control]` for one vehicle.
    pub struct ControlOverride;
    {
        reference: Reference = Reference::Leader,
        consensus: Consensus = Consensus::DelayRobust,
        crab: Crab = Crab::Ilos,
        feedforward: Feedforward = Feedforward::Nominal,
        k: f64 = 1.5,
        k_s: f64 = 10.0,
        k_r: f64 = 0.5,
        epsilon: f64 = 0.5,
        gamma_w: f64 = 5.0,
        sigma_w: f64 = 0.01,
        gamma_lambda: f64 = 0.8,
        sigma_lambda: f64 = 0.01,
        lambda_min: f64 = 0.2,
        lambda_deadzone: f64 = 0.5,
        rbf_neurons: u32 = 20,
        rbf_width: f64 = 2.0,
        neighbor_timeout_s: f64 = 5.0,
        consensus_bound_m: f64 = 5.0,
        heartbeat_s: f64 = 2.5,
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    pub p_link: f64,
    /// A multiple of dt (default: dt).
    pub switch_period_s: f64,
    pub enforce_spanning_tree: bool,
    /// Directed base graph `[from, to]` (information flows from → to); `None` = fully connected
    /// among the leader and the daftc followers.
    pub edges: Option<Vec<[u32; 2]>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Delay {
    /// [lo, hi] seconds, USV–USV links (the leader is a USV).
    pub radio_s: [f64; 2],
    /// [lo, hi] seconds, any link with an AUV at either end.
    pub acoustic_s: [f64; 2],
    /// Bound on |dτ/dt|, in [0, 1).
    pub max_rate: f64,
}

impl Default for Delay {
    fn default() -> Self {
        Self {
            radio_s: [0.1, 0.3],
            acoustic_s: [0.8, 1.2],
            max_rate: 0.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Record one trajectory row per vehicle every this many ticks (≥ 1).
    pub record_every: u64,
}

impl Default for Output {
    fn default() -> Self {
        Self { record_every: 10 }
    }
}

/// The actuator channels of a kind, in native τ order.
pub fn actuators(kind: VehicleKind) -> &'static [Actuator] {
    match kind {
        VehicleKind::Usv => &[Actuator::Surge, Actuator::Sway, Actuator::Yaw],
        VehicleKind::Auv => &Actuator::ALL,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Model {
    Otter,
    Remus100,
}

impl Model {
    pub fn name(self) -> &'static str {
        match self {
            Model::Otter => "otter",
            Model::Remus100 => "remus100",
        }
    }

    /// The only model `kind` accepts.
    pub fn of(kind: VehicleKind) -> Self {
        match kind {
            VehicleKind::Usv => Model::Otter,
            VehicleKind::Auv => Model::Remus100,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// The adaptive fault-tolerant formation controller; the vehicle is a graph node.
    Daftc,
    /// τ from `tau_schedule`; no trigger, not in the graph, not in `followers` metrics.
    OpenLoop,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Daftc => "daftc",
            ControllerKind::OpenLoop => "open_loop",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpreadAround {
    /// Centred on η₀(0) + h_i.
    Slot,
    /// Centred on η₀(0).
    Leader,
}

/// An actuator channel by its TOML name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Actuator {
    Surge,
    Sway,
    Heave,
    Roll,
    Pitch,
    Yaw,
}

impl Actuator {
    /// In AUV native order.
    pub const ALL: [Actuator; 6] = [
        Actuator::Surge,
        Actuator::Sway,
        Actuator::Heave,
        Actuator::Roll,
        Actuator::Pitch,
        Actuator::Yaw,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Actuator::Surge => "surge",
            Actuator::Sway => "sway",
            Actuator::Heave => "heave",
            Actuator::Roll => "roll",
            Actuator::Pitch => "pitch",
            Actuator::Yaw => "yaw",
        }
    }

    /// Index into the vehicle's native τ layout (usv: surge 0, sway 1, yaw 2; auv: 0..5 in
    /// `ALL` order); `None` if the vehicle has no such channel.
    pub fn native_index(self, kind: VehicleKind) -> Option<usize> {
        actuators(kind).iter().position(|&c| c == self)
    }

    /// Inverse of [`Actuator::native_index`].
    pub fn from_native(kind: VehicleKind, index: usize) -> Option<Actuator> {
        actuators(kind).get(index).copied()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkClass {
    Radio,
    Acoustic,
}

/// How a follower's state at t = 0 is chosen (docs/design.md §4.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Start {
    /// Uniform in a cube of half-width `spread_m` around the slot (or the leader).
    Spread { spread_m: f64, around: SpreadAround },
    /// Exact absolute native pose η and body velocity ν (one entry per DOF).
    Exact { pose: Vec<f64>, velocity: Vec<f64> },
}

/// One entry of an open-loop vehicle's command schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TauStep {
    /// Takes effect at the first tick with t_k ≥ at_s.
    pub at_s: f64,
    /// Native generalized force, one entry per DOF.
    pub tau: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    pub id: u32,
    pub name: String,
    pub kind: VehicleKind,
    pub controller: ControllerKind,
    /// Formation offset h_i (NED); `Some` for every daftc vehicle, and for an open_loop vehicle
    /// that spreads around its slot.
    pub offset_ned_m: Option<[f64; 3]>,
    pub start: Start,
    /// Sorted by `at_s`; empty for daftc vehicles.
    pub tau_schedule: Vec<TauStep>,
    /// B / W; `Some` (default 1) exactly for an auv.
    pub buoyancy_ratio: Option<f64>,
    /// The controller's nominal mass is (1 + e)·M; 0 for open_loop vehicles.
    pub nominal_model_error: f64,
    /// Per-channel saturation of τ, one entry per DOF.
    pub tau_max: Option<Vec<f64>>,
    /// Keys of `[control]` this vehicle overrides (use
    /// [`Scenario::vehicle_control`](super::Scenario::vehicle_control) for the merged table).
    pub control: ControlOverride,
    /// Keys of `[trigger]` this vehicle overrides.
    pub trigger: TriggerOverride,
    /// Driven by an agent from outside the run (process engine, docs/protocol.md §6).
    pub external: bool,
}

impl Vehicle {
    pub fn is_daftc(&self) -> bool {
        self.controller == ControllerKind::Daftc
    }
}

/// One scripted fault. `action` holds the resolved target id and native channel index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    pub at_s: f64,
    pub until_s: Option<f64>,
    pub action: FaultAction,
}
