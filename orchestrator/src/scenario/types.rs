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
    /// `name`: names the run folder `runs/<name>-<run id>/` and the reports (the file name
    /// without `.toml` by default).
    pub name: String,
    /// `seed`: every random draw (initial states, topology, delays, loss) derives from it; same
    /// seed, same run. At most `i64::MAX` (TOML integers are signed 64-bit, and the resolved file
    /// must hold it).
    pub seed: u64,
    /// `dt_s`: the lockstep tick, s (default 0.01); the plant integrates with RK4 over it.
    pub dt_s: f64,
    /// `duration_s`: length of the run, s (default 800), a multiple of `dt_s`.
    pub duration_s: f64,
    /// `[metrics]`: the window of the error figures.
    pub metrics: Metrics,
    /// `[environment]`: the ocean current.
    pub environment: Environment,
    /// `[leader]`: the leader's broadcast period and path.
    pub leader: Leader,
    /// `[trigger]`: when each follower broadcasts its state.
    pub trigger: Trigger,
    /// `[control]`: the formation reference and the controller's gains.
    pub control: Control,
    /// `[topology]`: the communication graph and its random switching.
    pub topology: Topology,
    /// `[delay]`: the per-link delays of sample copies.
    pub delay: Delay,
    /// `[output]`: how often `trajectory.csv` gets a row.
    pub output: Output,
    /// Sorted by id; ids are exactly 1..=N.
    pub vehicles: Vec<Vehicle>,
    /// In file order (the index is the fault's stable id in events and metrics); `--faults`
    /// entries are appended.
    pub faults: Vec<Fault>,
}

/// `[metrics]`: what the error figures of `metrics.json` are computed over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// `window_s`: [start, end] in seconds, 0 ≤ start < end ≤ duration_s (default [100, 800],
    /// clipped to the run): RMSE, MAE and max error of each follower are over it; trigger counts
    /// always cover the whole run.
    pub window_s: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// `[environment]`: what the plant sees and the controllers do not know.
pub struct Environment {
    /// `current_ned_mps`: constant ocean current, inertial NED velocity in m/s (default
    /// [0.3, 0, 0]).
    pub current_ned_mps: [f64; 3],
}

impl Default for Environment {
    fn default() -> Self {
        Self {
            current_ned_mps: [0.3, 0.0, 0.0],
        }
    }
}

/// `[leader]`: node 0, a kinematic reference on the surface that broadcasts its state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Leader {
    /// `period_s`: the leader broadcasts η₀, η̇₀, η̈₀ every period from t = 0, s (default 0.1), a
    /// multiple of dt.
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
            $( $(#[$fmeta])* pub $field: Option<$ty>, )*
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

            /// Whether this override sets no key.
            pub fn is_empty(&self) -> bool {
                self.keys().is_empty()
            }
        }
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// `trigger.kind`: what decides that a follower sends a sample.
pub enum TriggerKind {
    /// The paper's dynamic event-triggered mechanism (eq. 15–17).
    Dynamic,
    /// ‖ξ‖² ≥ `threshold`.
    Static,
    /// Every `period_s`, first at t = 0.
    Periodic,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// `trigger.hold`: how sender and receivers reconstruct a follower between its samples.
pub enum Hold {
    /// Hold the sample as it is.
    Zoh,
    /// Extrapolate the sample linearly.
    Predictive,
    /// The leader estimate plus the slot plus the sampled formation error (docs/design.md §5.7).
    Formation,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// `control.reference`: what a follower's formation error is measured against.
pub enum Reference {
    /// The freshest leader estimate plus the slot (eq. 13).
    Leader,
    /// The average of the errors against every neighbour heard from recently and the leader
    /// (C = L + B).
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
/// `control.feedforward`: what of the dynamics the controller feeds forward.
pub enum Feedforward {
    /// The known part: the nominal model, without the current.
    Nominal,
    /// Nothing: the network learns it all (the paper).
    None,
}

overridable_table! {
    /// `[trigger]`: the event trigger (docs/design.md §4.8).
    pub struct Trigger;
    /// `[vehicle.trigger]`: single keys of `[trigger]` for one vehicle.
    pub struct TriggerOverride;
    {
        /// `kind`: dynamic (eq. 15–17), static or periodic.
        kind: TriggerKind = TriggerKind::Dynamic,
        /// `hold`: how a follower is reconstructed between samples.
        hold: Hold = Hold::Formation,
        /// `alpha`: decay of σ, 1/s (the paper's k_η,1; eq. 16).
        alpha: f64 = 0.5,
        /// `beta`: weight of ‖s‖² in σ's update (the paper's k_η,2; eq. 16).
        beta: f64 = 1.0,
        /// `gamma`: constant growth of σ, 1/s (the paper's σ_η; eq. 16).
        gamma: f64 = 5.0,
        /// `sigma0`: σ at t = 0.
        sigma0: f64 = 10.0,
        /// `sigma_min`: floor of σ.
        sigma_min: f64 = 0.001,
        /// `threshold`: the static trigger's bound on ‖ξ‖² (`kind = "static"` only).
        threshold: f64 = 1.0,
        /// `period_s`: the periodic trigger's period, s (`kind = "periodic"` only; then a
        /// multiple of dt).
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
        /// `reference`: track the leader plus the slot, or the consensus of the neighbours.
        reference: Reference = Reference::Leader,
        /// `consensus`: how neighbours enter in `consensus` mode.
        consensus: Consensus = Consensus::DelayRobust,
        /// `crab`: how a follower with `tau_max` steers.
        crab: Crab = Crab::Ilos,
        /// `feedforward`: what of the dynamics is fed forward.
        feedforward: Feedforward = Feedforward::Nominal,
        /// `k`: slope of the sliding surface s = e_v + k·e_η, 1/s.
        k: f64 = 1.5,
        /// `k_s`: linear gain on s.
        k_s: f64 = 10.0,
        /// `k_r`: robust gain on tanh(s/ε) (the paper's K_d).
        k_r: f64 = 0.5,
        /// `epsilon`: boundary layer ε of the tanh.
        epsilon: f64 = 0.5,
        /// `gamma_w`: RBF weight adaptation rate Γ_W.
        gamma_w: f64 = 5.0,
        /// `sigma_w`: RBF weight leakage σ_W.
        sigma_w: f64 = 0.01,
        /// `gamma_lambda`: effectiveness-estimate adaptation rate γ_λ.
        gamma_lambda: f64 = 0.8,
        /// `sigma_lambda`: leakage of the effectiveness estimate towards 1.
        sigma_lambda: f64 = 0.01,
        /// `lambda_min`: floor of the effectiveness estimate, in (0, 1].
        lambda_min: f64 = 0.2,
        /// `lambda_deadzone`: the effectiveness gradient acts only while ‖s‖, ‖e_v‖ and k·‖e_η‖
        /// are all below this (0 switches it off).
        lambda_deadzone: f64 = 0.5,
        /// `rbf_neurons`: Gaussian neurons of the RBF network (plus one constant neuron).
        rbf_neurons: u32 = 20,
        /// `rbf_width`: the Gaussians' width b.
        rbf_width: f64 = 2.0,
        /// `neighbor_timeout_s`: in consensus mode a neighbour (or the leader) counts while its
        /// last sample is younger than this, s.
        neighbor_timeout_s: f64 = 5.0,
        /// `consensus_bound_m`: in `delay_robust` consensus, each neighbour's (and the leader's)
        /// position disagreement is clipped to this length, m, so one vehicle far off its slot
        /// cannot drag its receivers.
        consensus_bound_m: f64 = 5.0,
        /// `heartbeat_s`: in consensus mode a follower silent this long samples anyway, s, so
        /// that neighbours never take a quiet follower for a dead one.
        heartbeat_s: f64 = 2.5,
    }
}

/// `[topology]`: the communication graph among the leader and the daftc followers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    /// `p_link`: each directed link of the base graph is up with this probability at each
    /// redraw, in [0, 1] (default 0.8).
    pub p_link: f64,
    /// `switch_period_s`: time between redraws, s, a multiple of dt (default: dt).
    pub switch_period_s: f64,
    /// `enforce_spanning_tree`: redraw (up to 100 times) until the leader reaches every follower
    /// (Assumption 1); if no draw succeeds the previous topology is kept and a violation counted.
    pub enforce_spanning_tree: bool,
    /// Directed base graph `[from, to]` (information flows from → to); `None` = fully connected
    /// among the leader and the daftc followers.
    pub edges: Option<Vec<[u32; 2]>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// `[delay]`: every sample copy is delayed by its link's delay, which varies in time inside its
/// class's range; links are FIFO.
pub struct Delay {
    /// `radio_s`: [lo, hi] seconds, USV–USV links (the leader is a USV); default [0.1, 0.3].
    pub radio_s: [f64; 2],
    /// `acoustic_s`: [lo, hi] seconds, any link with an AUV at either end; default [0.8, 1.2].
    pub acoustic_s: [f64; 2],
    /// `max_rate`: bound on how fast a delay changes, |dτ/dt|, in [0, 1) (default 0.5).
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
/// `[output]`: what the recording keeps.
pub struct Output {
    /// `record_every`: one `trajectory.csv` row per vehicle every this many ticks (≥ 1, default
    /// 10), from t = 0 through the end.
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
/// A vehicle's `model` (docs/models.md).
pub enum Model {
    /// Maritime Robotics' Otter USV, the only usv model.
    Otter,
    /// The REMUS 100 AUV, the only auv model.
    Remus100,
}

impl Model {
    /// The TOML spelling.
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
/// A vehicle's `controller`.
pub enum ControllerKind {
    /// The adaptive fault-tolerant formation controller; the vehicle is a graph node.
    Daftc,
    /// τ from `tau_schedule`; no trigger, not in the graph, not in `followers` metrics.
    OpenLoop,
}

impl ControllerKind {
    /// The TOML spelling.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Daftc => "daftc",
            ControllerKind::OpenLoop => "open_loop",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// A vehicle's `spread_around`: the centre of its random start.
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
    /// Force along the body x axis, N.
    Surge,
    /// Force along the body y axis, N.
    Sway,
    /// Force along the body z axis (down), N; AUVs only.
    Heave,
    /// Moment about the body x axis, N·m; AUVs only.
    Roll,
    /// Moment about the body y axis, N·m; AUVs only.
    Pitch,
    /// Moment about the body z axis, N·m.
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

    /// The TOML spelling.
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
/// A link's `link_class`, which sets the range of its delay (`[delay]`).
pub enum LinkClass {
    /// Between surface nodes (USVs and the leader).
    Radio,
    /// With an AUV at either end.
    Acoustic,
}

/// How a follower's state at t = 0 is chosen (docs/design.md §4.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Start {
    /// Uniform in a cube of half-width `spread_m` around the slot (or the leader).
    Spread {
        /// `spread_m`: the cube's half-width, m; an AUV starts at least 1 m deep, heading
        /// ψ₀(0) ± 0.2 rad, linear velocity ±0.5 m/s per axis, no rotation.
        spread_m: f64,
        /// `spread_around`: the cube's centre.
        around: SpreadAround,
    },
    /// Exact absolute native pose η and body velocity ν (one entry per DOF).
    Exact {
        /// `initial_pose`: η, m and rad: `[x, y, psi]` for a usv, `[x, y, z, phi, theta, psi]`
        /// for an auv.
        pose: Vec<f64>,
        /// `initial_velocity`: ν over ground in the body frame, m/s and rad/s: `[u, v, r]` for a
        /// usv, `[u, v, w, p, q, r]` for an auv.
        velocity: Vec<f64>,
    },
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

/// A `[[vehicle]]`: one follower.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    /// `id`: node id in the graph, the outputs and fault scripts, 1 … N (0 is the leader).
    pub id: u32,
    /// `name`: shown in reports; usable as a fault `target`.
    pub name: String,
    /// `kind`: usv (3 DOF η = [x, y, ψ], ν = [u, v, r]) or auv (6 DOF).
    pub kind: VehicleKind,
    /// `controller`: the formation controller, or a command schedule.
    pub controller: ControllerKind,
    /// `offset_ned_m`: the slot h_i, where the vehicle should be relative to the leader (NED,
    /// inertial), m; `Some` for every daftc vehicle, and for an open_loop vehicle that spreads
    /// around its slot.
    pub offset_ned_m: Option<[f64; 3]>,
    /// The state at t = 0: `spread_m` (and `spread_around`), or `initial_pose` and
    /// `initial_velocity`.
    pub start: Start,
    /// `tau_schedule`: an open_loop vehicle's commanded generalized forces, sorted by `at_s`;
    /// empty for daftc vehicles.
    pub tau_schedule: Vec<TauStep>,
    /// `buoyancy_ratio`: B / W; `Some` (default 1) exactly for an auv; above 1 it floats up.
    pub buoyancy_ratio: Option<f64>,
    /// `nominal_model_error` e: the controller's nominal mass is (1 + e)·M; 0 for open_loop
    /// vehicles.
    pub nominal_model_error: f64,
    /// `tau_max`: per-channel saturation of τ, one entry per DOF, N or N·m: the plant clips every
    /// command to it before the actuator faults act, and a daftc controller knows it.
    pub tau_max: Option<Vec<f64>>,
    /// Keys of `[control]` this vehicle overrides (use
    /// [`Scenario::vehicle_control`](super::Scenario::vehicle_control) for the merged table).
    pub control: ControlOverride,
    /// Keys of `[trigger]` this vehicle overrides.
    pub trigger: TriggerOverride,
    /// `external`: driven by an agent from outside the run (process engine, docs/protocol.md §6).
    pub external: bool,
}

impl Vehicle {
    /// Whether the formation controller drives it (it is a node of the graph).
    pub fn is_daftc(&self) -> bool {
        self.controller == ControllerKind::Daftc
    }
}

/// One scripted fault. `action` holds the resolved target id and native channel index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// `at_s`: it takes effect at the first tick with t_k ≥ at_s, s.
    pub at_s: f64,
    /// `until_s`: it is cleared at the first tick with t_k ≥ until_s, s; `None`: never.
    pub until_s: Option<f64>,
    /// What it does (`kind` and its keys).
    pub action: FaultAction,
}
