//! The byte layout of every payload of the process protocol, pinned: docs/protocol.md gives
//! these sizes and offsets to programs in other languages (which mirror them, e.g. with Python's
//! `ctypes`), so a field that moves must fail here and bump `PROTOCOL_VERSION`. The numbers
//! were worked out by hand from the `#[repr(C)]` rules (a Dof6 is 6 × f64 = 48 bytes, align 8).

use std::mem::{align_of, offset_of, size_of};

use shoal_protocol::event::DETAIL_LEN;
use shoal_protocol::{
    AgentTelemetry, Command, Delivery, Event, LeaderEstimate, StateSample, VehicleRecord,
    VehicleState,
};
use shoal_transport::lockstep::{
    Grant, INJECT_REPLY_BYTES, INJECT_TEXT_BYTES, InjectReply, InjectRequest, LIVE_FAULT_BYTES,
    LiveFaultMsg, ParkWord, Ready, SampleMsg, TickHeader,
};

/// `size_of`, `align_of` (8 unless given) and each field's offset of `$t`.
macro_rules! pin {
    ($t:ty, size $size:expr, $( $field:ident @ $off:expr ),+ $(,)?) => {{
        pin!($t, size $size, align 8, $( $field @ $off ),+)
    }};
    ($t:ty, size $size:expr, align $align:expr, $( $field:ident @ $off:expr ),+ $(,)?) => {{
        assert_eq!(size_of::<$t>(), $size, "size of {}", stringify!($t));
        assert_eq!(align_of::<$t>(), $align, "alignment of {}", stringify!($t));
        $( assert_eq!(offset_of!($t, $field), $off, "{}::{}", stringify!($t), stringify!($field)); )+
    }};
}

#[test]
fn the_sample_payloads_keep_their_layout() {
    pin!(LeaderEstimate, size 160,
        t_origin @ 0, eta @ 8, eta_dot @ 56, eta_ddot @ 104, valid @ 152, _pad @ 156);
    pin!(StateSample, size 280,
        sender @ 0, hold @ 4, seq @ 8, t_sent @ 16, eta @ 24, eta_dot @ 72, leader @ 120);
    pin!(Delivery, size 296, to @ 0, from @ 4, arrival_t @ 8, sample @ 16);
    pin!(SampleMsg, size 296, tick @ 0, sender @ 8, triggered @ 12, sample @ 16);
}

#[test]
fn the_state_and_command_payloads_keep_their_layout() {
    pin!(VehicleState, size 104, id @ 0, dof @ 4, eta @ 8, nu @ 56);
    pin!(AgentTelemetry, size 144,
        kind @ 0, triggered @ 4, sample_seq @ 8, sigma @ 16, xi_sq @ 24, s_norm @ 32,
        w_hat_norm @ 40, lambda_hat @ 48, bhat @ 96);
    pin!(Command, size 208, tick @ 0, id @ 8, compute_ns @ 12, tau @ 16, telemetry @ 64);
    pin!(VehicleRecord, size 344, state @ 0, tau @ 104, tau_act @ 152, telemetry @ 200);
    assert_eq!(DETAIL_LEN, 40);
    pin!(Event, size 96,
        tick @ 0, kind @ 8, node @ 12, from @ 16, to @ 20, seq @ 24, sent_t @ 32,
        arrival_t @ 40, value @ 48, detail @ 56);
}

#[test]
fn the_lockstep_payloads_keep_their_layout() {
    pin!(Grant, size 16, through @ 0, live_faults @ 8);
    pin!(TickHeader, size 24, tick @ 0, t_ns @ 8, compute_ns @ 16);
    pin!(Ready, size 56, role @ 0, id @ 4, pid @ 8, phase @ 12, rescued @ 16, channel_digest @ 24);
    pin!(ParkWord, size 8, tick @ 0);
    assert_eq!(LIVE_FAULT_BYTES, 512);
    pin!(LiveFaultMsg, size 16 + 512, seq @ 0, len @ 8, _pad @ 12, bytes @ 16);
    assert_eq!(INJECT_TEXT_BYTES, 4096);
    pin!(InjectRequest, size 8 + 4096, align 4, len @ 0, _pad @ 4, text @ 8);
    assert_eq!(INJECT_REPLY_BYTES, 1024);
    pin!(InjectReply, size 16 + 1024, accepted @ 0, len @ 4, tick @ 8, message @ 16);
}

#[test]
fn the_join_payloads_keep_their_layout() {
    use shoal_transport::join::{
        FollowerConfigWire, FormationSlot, JOIN_MESSAGE_BYTES, JOIN_NAME_BYTES, JoinReply,
        JoinRequest, LeaderPathWire, MAX_JOIN_OFFSETS, MAX_JOIN_STEPS, TauStep,
    };
    assert_eq!((JOIN_NAME_BYTES, JOIN_MESSAGE_BYTES), (48, 256));
    assert_eq!((MAX_JOIN_OFFSETS, MAX_JOIN_STEPS), (512, 128));
    pin!(JoinRequest, size 64, align 4,
        protocol_version @ 0, pid @ 4, vehicle_id @ 8, name_len @ 12, name @ 16);
    pin!(FormationSlot, size 32, id @ 0, _pad @ 4, offset_ned_m @ 8);
    pin!(TauStep, size 56, tick @ 0, tau @ 8);
    pin!(FollowerConfigWire, size 384,
        offset_ned_m @ 0, reference @ 24, consensus @ 28, crab @ 32, feedforward @ 36,
        hold @ 40, trigger_rule @ 44, has_tau_max @ 48, tau_max_len @ 52, neighbor_timeout_s @ 56,
        consensus_bound_m @ 64, heartbeat_s @ 72, nominal_model_error @ 80, k @ 88, k_s @ 96,
        k_r @ 104, epsilon @ 112, gamma_w @ 120, sigma_w @ 128, gamma_lambda @ 136,
        sigma_lambda @ 144, lambda_min @ 152, lambda_deadzone @ 160, rbf_neurons @ 168,
        rbf_width @ 176, trigger_alpha @ 184, trigger_beta @ 192, trigger_gamma @ 200,
        trigger_sigma0 @ 208, trigger_sigma_min @ 216, trigger_threshold @ 224,
        trigger_period_ticks @ 232, tau_max @ 240, trigger_weights @ 288);
    assert_eq!(shoal_transport::join::MAX_JOIN_POINTS, 64);
    pin!(LeaderPathWire, size 1128,
        kind @ 0, points_len @ 4, speed_mps @ 8, amplitude_m @ 16, omega_radps @ 24,
        heading_rad @ 32, radius_m @ 40, phase_rad @ 48, turn_radius_m @ 56, start_ned_m @ 64,
        center_ned_m @ 88, points_ned_m @ 104);
    pin!(JoinReply, size 25520,
        status @ 0, protocol_version @ 4, message_len @ 8, orchestrator_pid @ 12, message @ 16,
        vehicle_id @ 272, dof @ 276, agent_kind @ 280, vehicle_slot @ 284, sends_samples @ 288,
        receives @ 292, offsets_len @ 296, schedule_len @ 300, start_tick @ 304,
        stop_tick @ 312, ticks @ 320, dt @ 328, tick_timeout_s @ 336, initial_state @ 344,
        follower @ 448, offsets @ 832, schedule @ 17216, leader_path @ 24384,
        leader_period_s @ 25512);
}
