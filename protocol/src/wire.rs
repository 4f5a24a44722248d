//! Fixed-size `#[repr(C)]` messages. They are iceoryx2 payloads on the hot paths of the process
//! engine and plain values in the inline engine, so both engines move exactly the same bytes.
//!
//! Two layouts are used and never mixed:
//! - **full** 6-DOF pose layout `[x, y, z, φ, θ, ψ]` (NED, rad) and its inertial rates, used by
//!   everything that crosses between vehicles (samples, leader estimates). A USV fills z, φ, θ with 0.
//! - **native** layout: the vehicle's own DOFs in order (`[x, y, ψ]` / `[u, v, r]` / `[X, Y, N]` for a
//!   USV, all six for an AUV), padded with zeros to six entries. Used for plant state, τ, λ̂, b̂.

use zerocopy::{FromBytes, Immutable, IntoBytes, KnownLayout};

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// Six f64 slots; see the module doc for which layout a field uses.
pub type Dof6 = [f64; 6];

/// The leader reference as some node last heard it: η₀, η̇₀, η̈₀ at `t_origin` (full layout).
/// Receivers extrapolate it to their own time with a second-order hold.
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::LeaderEstimate")
)]
#[repr(C)]
pub struct LeaderEstimate {
    /// The time the estimate holds at (the `t_sent` of the leader broadcast it came from), s.
    pub t_origin: f64,
    /// η₀ at `t_origin`.
    pub eta: Dof6,
    /// η̇₀ at `t_origin` (inertial rates).
    pub eta_dot: Dof6,
    /// η̈₀ at `t_origin`.
    pub eta_ddot: Dof6,
    /// 0 until the node has heard the leader (directly or relayed).
    pub valid: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
}

impl LeaderEstimate {
    /// Nothing heard yet: invalid, every number 0.
    pub const NONE: Self = Self {
        t_origin: 0.0,
        eta: [0.0; 6],
        eta_dot: [0.0; 6],
        eta_ddot: [0.0; 6],
        valid: 0,
        _pad: 0,
    };

    /// Whether the node has heard the leader.
    pub fn is_valid(&self) -> bool {
        self.valid != 0
    }
}

/// One triggered state sample (paper eq. 15–16): the sender's pose and inertial velocity at
/// `t_sent`, full layout, plus the leader estimate it held at that instant so that leader
/// information travels along the graph. The leader's own broadcasts use the same type.
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::StateSample")
)]
#[repr(C)]
pub struct StateSample {
    /// Node id of the sender (0 = the leader).
    pub sender: u32,
    /// How receivers reconstruct the sender between samples: a [`Hold`] code (the sender's own
    /// setting travels with the sample, so a per-vehicle override needs no agreement elsewhere).
    pub hold: u32,
    /// Per-sender sequence number, 0 for the sample at t = 0.
    pub seq: u64,
    /// t_k of the tick it was triggered at, s.
    pub t_sent: f64,
    /// η at `t_sent`.
    pub eta: Dof6,
    /// η̇ = J(η)ν at `t_sent` (inertial rates).
    pub eta_dot: Dof6,
    /// The leader estimate the sender held after that tick's ingest (in a leader broadcast, the
    /// reference itself).
    pub leader: LeaderEstimate,
}

/// How a sample is held between triggers (docs/design.md §4.8), shared by sender and receivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Hold {
    /// The paper's zero-order hold: η̂ = η(t_k), η̂̇ = η̇(t_k).
    Zoh = 0,
    /// First-order extrapolation: η̂ = η(t_k) + η̇(t_k)(t − t_k).
    Predictive = 1,
    /// The sender's slot moves with its own leader estimate: η̂ = η̂₀(t) + δ + e_η(t_k).
    Formation = 2,
}

impl Hold {
    /// The hold with wire code `code` (its discriminant); `None` for an unknown code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Hold::Zoh),
            1 => Some(Hold::Predictive),
            2 => Some(Hold::Formation),
            _ => None,
        }
    }
}

/// A sample copy handed to one receiver at the first tick with t_k ≥ `arrival_t`.
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::Delivery")
)]
#[repr(C)]
pub struct Delivery {
    /// Receiver's node id.
    pub to: u32,
    /// Sender's node id.
    pub from: u32,
    /// t_k of the send + the link's delay τ(t_k) + active delay spikes, raised to the link's
    /// previous arrival so the link stays FIFO, s.
    pub arrival_t: f64,
    /// The sample as sent.
    pub sample: StateSample,
}

/// A vehicle's plant state at t_k, native layout: η (pose) and ν (body velocity over ground).
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::VehicleState")
)]
#[repr(C)]
pub struct VehicleState {
    /// The vehicle's node id.
    pub id: u32,
    /// 3 (USV) or 6 (AUV).
    pub dof: u32,
    /// η (m, rad).
    pub eta: Dof6,
    /// ν, body velocity over ground (m/s, rad/s).
    pub nu: Dof6,
}

/// What an agent reports about its controller each tick, for the recorder. Native layout.
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::AgentTelemetry")
)]
#[repr(C)]
pub struct AgentTelemetry {
    /// See the `TELEMETRY_*` constants.
    pub kind: u32,
    /// 1 when this tick produced a sample.
    pub triggered: u32,
    /// Sequence number of that sample (meaningful when `triggered` is 1).
    pub sample_seq: u64,
    /// Threshold σ_k this tick's trigger decision used, before its update (eq. 16–17); the fixed
    /// threshold of a static trigger, 0 for a periodic one.
    pub sigma: f64,
    /// Weighted ‖ξ_k‖², the trigger's measurement error (eq. 15–16); 0 before the first sample.
    pub xi_sq: f64,
    /// ‖s_k‖ of the sliding surface (eq. 18); 0 while waiting.
    pub s_norm: f64,
    /// Frobenius norm of Ŵ after this tick's update.
    pub w_hat_norm: f64,
    /// λ̂ per actuator channel after this tick's update.
    pub lambda_hat: Dof6,
    /// Compensation estimate b̂ = G⁻¹ŴΦ = M̂J⁻¹ŴΦ in actuator units, with Ŵ before this tick's
    /// update; 0 while waiting.
    pub bhat: Dof6,
}

/// The agent has no controller state to report (open loop, leader, crashed).
pub const TELEMETRY_NONE: u32 = 0;
/// A DAFTC follower that does not hold any reference yet (it commands τ = 0).
pub const TELEMETRY_WAITING: u32 = 1;
/// A DAFTC follower running its control law.
pub const TELEMETRY_DAFTC: u32 = 2;

impl AgentTelemetry {
    /// Nothing to report: [`TELEMETRY_NONE`], every number 0.
    pub const NONE: Self = Self {
        kind: TELEMETRY_NONE,
        triggered: 0,
        sample_seq: 0,
        sigma: 0.0,
        xi_sq: 0.0,
        s_norm: 0.0,
        w_hat_norm: 0.0,
        lambda_hat: [0.0; 6],
        bhat: [0.0; 6],
    };
}

/// An agent's output for tick k: the command τ_k (native layout, held over [t_k, t_k+1)).
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::Command")
)]
#[repr(C)]
pub struct Command {
    /// Tick k the command is for.
    pub tick: u64,
    /// The vehicle's node id.
    pub id: u32,
    /// How long the agent's step took, ns (benchmarks; not part of the trace).
    pub compute_ns: u32,
    /// τ_k (N, N·m).
    pub tau: Dof6,
    /// The controller's telemetry for tick k.
    pub telemetry: AgentTelemetry,
}

/// Everything the recorder needs about one vehicle at tick k: the state at t_k, the command τ_k
/// and the actuator output τ_act,k applied over the tick, and the agent's telemetry.
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("shoal::VehicleRecord")
)]
#[repr(C)]
pub struct VehicleRecord {
    /// The state at t_k.
    pub state: VehicleState,
    /// The command τ_k.
    pub tau: Dof6,
    /// τ_act,k = Λτ_k + b (eq. 7–8), a stuck channel's value in its place.
    pub tau_act: Dof6,
    /// The agent's telemetry for tick k.
    pub telemetry: AgentTelemetry,
}
