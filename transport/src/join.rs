//! The join handshake of the process protocol (docs/protocol.md §6): how an agent process –
//! the orchestrator's own child, `shoal agent --join`, or a program in another language – asks
//! the orchestrator for a vehicle and receives everything it needs to drive it, as fixed-layout
//! payloads (no bincode, no file of the run folder).
//!
//! The request is small and frozen: `protocol_version` stays its first field in every version,
//! so a joiner of another version is refused with a message rather than by a type mismatch.

use zerocopy::{FromBytes, Immutable, IntoBytes, KnownLayout};

use iceoryx2::prelude::ZeroCopySend;

use shoal_protocol::{Dof6, VehicleState};

/// Capacity of [`JoinRequest::name`], bytes.
pub const JOIN_NAME_BYTES: usize = 48;
/// Capacity of [`JoinReply::message`], bytes.
pub const JOIN_MESSAGE_BYTES: usize = 256;
/// Capacity of [`JoinReply::offsets`]: graph nodes whose formation offset a follower receives.
pub const MAX_JOIN_OFFSETS: usize = 512;
/// Capacity of [`JoinReply::schedule`]: steps of an open-loop τ schedule.
pub const MAX_JOIN_STEPS: usize = 128;
/// Capacity of [`LeaderPathWire::points_ned_m`]: waypoints of the leader's path.
pub const MAX_JOIN_POINTS: usize = 64;

/// [`LeaderPathWire::kind`]: x = x_s + V·t, y = y_s + A·sin(ωt).
pub const PATH_SINE: u32 = 0;
/// [`LeaderPathWire::kind`]: a straight line at `heading_rad`.
pub const PATH_LINE: u32 = 1;
/// [`LeaderPathWire::kind`]: a circle around `center_ned_m`.
pub const PATH_CIRCLE: u32 = 2;
/// [`LeaderPathWire::kind`]: straight legs between `points_ned_m` with fillets.
pub const PATH_WAYPOINTS: u32 = 3;
/// [`LeaderPathWire::kind`]: waypoints beyond [`MAX_JOIN_POINTS`]; not carried.
pub const PATH_NOT_CARRIED: u32 = 4;

/// The path the leader's reference follows (docs/scenario.md `[leader]`); `kind` says which
/// fields are in use, the others are 0.
#[derive(
    Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout, ZeroCopySend,
)]
#[type_name("shoal::LeaderPath")]
#[repr(C)]
pub struct LeaderPathWire {
    /// [`PATH_SINE`], [`PATH_LINE`], [`PATH_CIRCLE`], [`PATH_WAYPOINTS`] or
    /// [`PATH_NOT_CARRIED`].
    pub kind: u32,
    /// Waypoints of the path (in `points_ned_m` up to [`MAX_JOIN_POINTS`]).
    pub points_len: u32,
    /// V, m/s (every kind).
    pub speed_mps: f64,
    /// A, m (sine).
    pub amplitude_m: f64,
    /// ω, rad/s (sine).
    pub omega_radps: f64,
    /// h, rad (line).
    pub heading_rad: f64,
    /// R, m (circle).
    pub radius_m: f64,
    /// φ_c, the polar angle at t = 0, rad (circle).
    pub phase_rad: f64,
    /// R_t, the largest fillet radius, m (waypoints).
    pub turn_radius_m: f64,
    /// (x_s, y_s, z₀), NED, m (sine, line).
    pub start_ned_m: [f64; 3],
    /// (x_c, y_c), NED, m (circle).
    pub center_ned_m: [f64; 2],
    /// p_0 … p_{n−1}, NED (x, y), m (waypoints).
    pub points_ned_m: [[f64; 2]; MAX_JOIN_POINTS],
}

impl LeaderPathWire {
    /// Every field 0.
    pub const ZERO: Self = Self {
        kind: 0,
        points_len: 0,
        speed_mps: 0.0,
        amplitude_m: 0.0,
        omega_radps: 0.0,
        heading_rad: 0.0,
        radius_m: 0.0,
        phase_rad: 0.0,
        turn_radius_m: 0.0,
        start_ned_m: [0.0; 3],
        center_ned_m: [0.0; 2],
        points_ned_m: [[0.0; 2]; MAX_JOIN_POINTS],
    };
}

/// A would-be agent asks to drive one vehicle of the run.
#[derive(Debug, Clone, Copy, IntoBytes, FromBytes, Immutable, KnownLayout, ZeroCopySend)]
#[type_name("shoal::JoinRequest")]
#[repr(C)]
pub struct JoinRequest {
    /// The protocol version the joiner speaks (`PROTOCOL_VERSION`); a different one is refused.
    pub protocol_version: u32,
    /// The joiner's process id: the orchestrator watches it for liveness.
    pub pid: u32,
    /// The vehicle's node id, or 0 to name it by `name`.
    pub vehicle_id: u32,
    /// Bytes of `name` in use.
    pub name_len: u32,
    /// The vehicle's name as the scenario gives it (e.g. `USV 2`), UTF-8, zero-padded.
    pub name: [u8; JOIN_NAME_BYTES],
}

/// [`JoinReply::status`]: the joiner now drives the vehicle.
pub const JOIN_ACCEPTED: u32 = 1;
/// [`JoinReply::status`]: refused; `message` says why.
pub const JOIN_REFUSED: u32 = 0;

/// [`JoinReply::agent_kind`]: the paper's DAFTC follower, configured by [`FollowerConfigWire`].
pub const AGENT_DAFTC: u32 = 1;
/// [`JoinReply::agent_kind`]: an open-loop vehicle playing [`JoinReply::schedule`].
pub const AGENT_OPEN_LOOP: u32 = 2;

/// One graph node's formation offset h_j (NED, m; the leader's is 0).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    IntoBytes,
    FromBytes,
    Immutable,
    KnownLayout,
    ZeroCopySend,
)]
#[type_name("shoal::FormationSlot")]
#[repr(C)]
pub struct FormationSlot {
    /// The node id.
    pub id: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// h_j, NED, m.
    pub offset_ned_m: [f64; 3],
}

/// One step of an open-loop τ schedule: from `tick` on, τ (native layout).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    IntoBytes,
    FromBytes,
    Immutable,
    KnownLayout,
    ZeroCopySend,
)]
#[type_name("shoal::TauStep")]
#[repr(C)]
pub struct TauStep {
    /// First tick the step applies at.
    pub tick: u64,
    /// τ, N and N·m, native layout.
    pub tau: Dof6,
}

/// A DAFTC follower's configuration, every enum as a code (docs/protocol.md §4).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    IntoBytes,
    FromBytes,
    Immutable,
    KnownLayout,
    ZeroCopySend,
)]
#[type_name("shoal::FollowerConfig")]
#[repr(C)]
pub struct FollowerConfigWire {
    /// h_i, the follower's own offset from the leader, NED, m.
    pub offset_ned_m: [f64; 3],
    /// `control.reference`: 0 leader, 1 consensus.
    pub reference: u32,
    /// `control.consensus`: 0 delay_robust, 1 reconstructed.
    pub consensus: u32,
    /// `control.crab`: 0 ilos, 1 none.
    pub crab: u32,
    /// `control.feedforward`: 0 none, 1 nominal.
    pub feedforward: u32,
    /// The hold its samples name: 0 zero-order, 1 predictive, 2 formation.
    pub hold: u32,
    /// The trigger rule: 0 dynamic (DETM), 1 static, 2 periodic.
    pub trigger_rule: u32,
    /// 1 when the controller knows the vehicle's limits (`tau_max`, which also turns on the
    /// crab angle); 0: it does not.
    pub has_tau_max: u32,
    /// Entries of `tau_max` in use (a missing entry leaves its channel unclamped).
    pub tau_max_len: u32,
    /// T_nb, s.
    pub neighbor_timeout_s: f64,
    /// R, m.
    pub consensus_bound_m: f64,
    /// Heartbeat of a silent follower in consensus mode, s.
    pub heartbeat_s: f64,
    /// e of M̂ = (1 + e)·M.
    pub nominal_model_error: f64,
    /// K of the sliding surface (eq. 18).
    pub k: f64,
    /// K_s (eq. 24).
    pub k_s: f64,
    /// K_r, the robust gain (eq. 24).
    pub k_r: f64,
    /// ε, the boundary layer.
    pub epsilon: f64,
    /// Γ_W (eq. 26).
    pub gamma_w: f64,
    /// σ_W (eq. 26).
    pub sigma_w: f64,
    /// γ_λ (eq. 25).
    pub gamma_lambda: f64,
    /// σ_λ (eq. 25).
    pub sigma_lambda: f64,
    /// λ_min.
    pub lambda_min: f64,
    /// d, the dead-zone of the Λ̂ gradient.
    pub lambda_deadzone: f64,
    /// m, Gaussian neurons of the RBF network.
    pub rbf_neurons: u64,
    /// b, their width.
    pub rbf_width: f64,
    /// DETM α (eq. 17).
    pub trigger_alpha: f64,
    /// DETM β (eq. 17).
    pub trigger_beta: f64,
    /// DETM γ (eq. 17).
    pub trigger_gamma: f64,
    /// DETM σ₀.
    pub trigger_sigma0: f64,
    /// DETM σ_min.
    pub trigger_sigma_min: f64,
    /// Static threshold on ‖ξ‖².
    pub trigger_threshold: f64,
    /// Periodic trigger's period, ticks.
    pub trigger_period_ticks: u64,
    /// Per-channel command limits of the controller, native layout (N, N·m).
    pub tau_max: Dof6,
    /// Weights of ‖ξ‖², full layout [η (6), η̇ (6)].
    pub trigger_weights: [f64; 12],
}

/// The orchestrator's answer to a join: refused with a reason, or everything the agent needs.
#[derive(Debug, Clone, Copy, IntoBytes, FromBytes, Immutable, KnownLayout, ZeroCopySend)]
#[type_name("shoal::JoinReply")]
#[repr(C)]
pub struct JoinReply {
    /// [`JOIN_ACCEPTED`] or [`JOIN_REFUSED`].
    pub status: u32,
    /// The protocol version the run speaks.
    pub protocol_version: u32,
    /// Bytes of `message` in use.
    pub message_len: u32,
    /// The orchestrator's process id.
    pub orchestrator_pid: u32,
    /// Why it was refused, or a one-line welcome; UTF-8, zero-padded.
    pub message: [u8; JOIN_MESSAGE_BYTES],
    /// The vehicle's node id.
    pub vehicle_id: u32,
    /// 3 (USV) or 6 (AUV): the native DOFs.
    pub dof: u32,
    /// [`AGENT_DAFTC`] or [`AGENT_OPEN_LOOP`]: what the scenario runs on this vehicle.
    pub agent_kind: u32,
    /// The vehicle's index in every `states` and `records` slice.
    pub vehicle_slot: u32,
    /// 1 when the agent sends a `SampleMsg` every tick (a closed-loop follower).
    pub sends_samples: u32,
    /// 1 when the agent reads `deliveries/<id>` (a closed-loop follower).
    pub receives: u32,
    /// Entries of `offsets` in use.
    pub offsets_len: u32,
    /// Entries of `schedule` in use.
    pub schedule_len: u32,
    /// The first tick the agent runs.
    pub start_tick: u64,
    /// The first tick at or after `start_tick` at which the scenario crashes the agent
    /// (`agent_crash`), or K.
    pub stop_tick: u64,
    /// K: ticks 0 … K−1 run.
    pub ticks: u64,
    /// dt, s.
    pub dt: f64,
    /// How long the agent may take over one tick before the run declares it gone, s.
    pub tick_timeout_s: f64,
    /// The vehicle's state at t = 0.
    pub initial_state: VehicleState,
    /// The DAFTC configuration (zeros for an open-loop vehicle).
    pub follower: FollowerConfigWire,
    /// Every graph node's formation offset, by id (the consensus error needs neighbours').
    pub offsets: [FormationSlot; MAX_JOIN_OFFSETS],
    /// The open-loop τ schedule, sorted by tick.
    pub schedule: [TauStep; MAX_JOIN_STEPS],
    /// The leader's path: what the reference in the deliveries follows.
    pub leader_path: LeaderPathWire,
    /// How often the leader broadcasts its reference, s.
    pub leader_period_s: f64,
}

impl JoinReply {
    /// A refusal with `message` (cut to fit).
    pub fn refused(orchestrator_pid: u32, message: &str) -> Self {
        let mut r = Self::EMPTY;
        r.status = JOIN_REFUSED;
        r.orchestrator_pid = orchestrator_pid;
        r.message_len = crate::lockstep::put_text(&mut r.message, message);
        r
    }

    /// All zeros but the version.
    pub const EMPTY: Self = Self {
        status: JOIN_REFUSED,
        protocol_version: shoal_protocol::PROTOCOL_VERSION,
        message_len: 0,
        orchestrator_pid: 0,
        message: [0; JOIN_MESSAGE_BYTES],
        vehicle_id: 0,
        dof: 0,
        agent_kind: 0,
        vehicle_slot: 0,
        sends_samples: 0,
        receives: 0,
        offsets_len: 0,
        schedule_len: 0,
        start_tick: 0,
        stop_tick: 0,
        ticks: 0,
        dt: 0.0,
        tick_timeout_s: 0.0,
        initial_state: VehicleState {
            id: 0,
            dof: 0,
            eta: [0.0; 6],
            nu: [0.0; 6],
        },
        follower: FollowerConfigWire::ZERO,
        offsets: [FormationSlot {
            id: 0,
            _pad: 0,
            offset_ned_m: [0.0; 3],
        }; MAX_JOIN_OFFSETS],
        schedule: [TauStep {
            tick: 0,
            tau: [0.0; 6],
        }; MAX_JOIN_STEPS],
        leader_path: LeaderPathWire::ZERO,
        leader_period_s: 0.0,
    };

    /// The message as text.
    pub fn message(&self) -> String {
        crate::lockstep::get_text(&self.message, self.message_len)
    }
}

impl FollowerConfigWire {
    /// Every field 0.
    pub const ZERO: Self = Self {
        offset_ned_m: [0.0; 3],
        reference: 0,
        consensus: 0,
        crab: 0,
        feedforward: 0,
        hold: 0,
        trigger_rule: 0,
        has_tau_max: 0,
        tau_max_len: 0,
        neighbor_timeout_s: 0.0,
        consensus_bound_m: 0.0,
        heartbeat_s: 0.0,
        nominal_model_error: 0.0,
        k: 0.0,
        k_s: 0.0,
        k_r: 0.0,
        epsilon: 0.0,
        gamma_w: 0.0,
        sigma_w: 0.0,
        gamma_lambda: 0.0,
        sigma_lambda: 0.0,
        lambda_min: 0.0,
        lambda_deadzone: 0.0,
        rbf_neurons: 0,
        rbf_width: 0.0,
        trigger_alpha: 0.0,
        trigger_beta: 0.0,
        trigger_gamma: 0.0,
        trigger_sigma0: 0.0,
        trigger_sigma_min: 0.0,
        trigger_threshold: 0.0,
        trigger_period_ticks: 0,
        tau_max: [0.0; 6],
        trigger_weights: [0.0; 12],
    };
}

impl JoinRequest {
    /// A request for the vehicle with node id `vehicle_id` (0: by `name`).
    pub fn new(protocol_version: u32, pid: u32, vehicle_id: u32, name: &str) -> Self {
        let mut r = Self {
            protocol_version,
            pid,
            vehicle_id,
            name_len: 0,
            name: [0; JOIN_NAME_BYTES],
        };
        r.name_len = crate::lockstep::put_text(&mut r.name, name);
        r
    }

    /// The name as text.
    pub fn name(&self) -> String {
        crate::lockstep::get_text(&self.name, self.name_len)
    }
}
