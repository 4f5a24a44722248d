"""`ctypes` mirrors of every payload of Shoal's process protocol (docs/protocol.md §4, and the
join handshake of `transport/src/join.rs`).

iceoryx2 checks a payload by its type name, size and alignment when a port opens a service, so
each mirror has the Rust type's `type_name()` and exactly its layout: fields in the same order
with the same C types, which on 64-bit Linux gives the same offsets (every payload is
`#[repr(C)]` and has no implicit padding). `python/tests/test_layout.py` pins every size,
alignment and offset against the numbers the Rust tests pin (`protocol/tests/layout.rs`).

Conventions (docs/models.md): NED inertial frame {n}, body frame {b} x forward, y starboard,
z down; angles in rad, never wrapped. A `Dof6` is six doubles in one of two layouts:
*native* (the vehicle's own DOFs, zero-padded: a USV's η is [x, y, ψ], ν [u, v, r], τ [X, Y, N])
or *full* ([x, y, z, φ, θ, ψ] and its inertial rates; a USV leaves z, φ, θ at 0).

This module needs only the standard library, so it imports without the iceoryx2 bindings.
"""

from __future__ import annotations

import ctypes
from typing import List, Sequence

#: The protocol version this package speaks (`shoal_protocol::PROTOCOL_VERSION`).
PROTOCOL_VERSION = 1

#: Six doubles: a pose, a velocity or a force vector (native or full layout, see above).
Dof6 = ctypes.c_double * 6

# Lockstep constants (transport/src/lockstep.rs).
#: `ParkWord.tick` of a process that is not blocked.
NOT_PARKED = 2**64 - 1
#: `Ready.role` values.
READY_PLANT, READY_CHANNEL, READY_AGENT = 0, 1, 2
#: `Ready.phase` values: ports open, last tick run.
PHASE_READY, PHASE_DONE = 0, 1
#: `AgentTelemetry.kind` values: none (open loop, crashed, external), waiting, DAFTC running.
TELEMETRY_NONE, TELEMETRY_WAITING, TELEMETRY_DAFTC = 0, 1, 2
#: `StateSample.hold` values.
HOLD_ZERO_ORDER, HOLD_PREDICTIVE, HOLD_FORMATION = 0, 1, 2
#: `Event.kind` values, by name (events.csv spells them so).
EVENT_KINDS = (
    "fault_start", "fault_end", "topology", "redraw", "violation", "delivery", "trigger", "loss",
)
#: Byte capacities of the text and blob fields.
DETAIL_LEN = 40
LIVE_FAULT_BYTES = 512
INJECT_TEXT_BYTES = 4096
INJECT_REPLY_BYTES = 1024

# Join constants (transport/src/join.rs).
JOIN_NAME_BYTES = 48
JOIN_MESSAGE_BYTES = 256
MAX_JOIN_OFFSETS = 512
MAX_JOIN_STEPS = 128
MAX_JOIN_POINTS = 64
#: `LeaderPath.kind` codes.
PATH_SINE, PATH_LINE, PATH_CIRCLE, PATH_WAYPOINTS, PATH_NOT_CARRIED = 0, 1, 2, 3, 4
#: `JoinReply.status` values.
JOIN_REFUSED, JOIN_ACCEPTED = 0, 1
#: `JoinReply.agent_kind` values: the scenario runs the DAFTC follower, or an open-loop schedule.
AGENT_DAFTC, AGENT_OPEN_LOOP = 1, 2


def put_text(buf: ctypes.Array, text: str) -> int:
    """Write `text` as UTF-8 into the zero-padded byte array `buf`, cut on a character boundary
    so that it fits (as `lockstep::put_text` does); returns the bytes used."""
    data = text.encode("utf-8")
    cap = len(buf)
    while len(data) > cap:
        text = text[:-1]
        data = text.encode("utf-8")
    ctypes.memset(ctypes.addressof(buf), 0, cap)
    ctypes.memmove(ctypes.addressof(buf), data, len(data))
    return len(data)


def get_text(buf: ctypes.Array, length: int) -> str:
    """The first `length` bytes of `buf` as text (invalid UTF-8 replaced, never an error: the
    text comes from another process)."""
    return bytes(buf)[: min(int(length), len(buf))].decode("utf-8", errors="replace")


def dof6(values: Sequence[float] = ()) -> ctypes.Array:
    """A `Dof6` holding `values`, zero-padded to six (more than six is an error)."""
    if len(values) > 6:
        raise ValueError(f"a Dof6 holds at most 6 values, not {len(values)}")
    return Dof6(*[float(v) for v in values])


def to_list(values: ctypes.Array, n: int = 6) -> List[float]:
    """The first `n` entries of a `Dof6` as a Python list."""
    return [values[i] for i in range(n)]


class _Payload(ctypes.Structure):
    """Base of every mirror: a readable repr (ctypes' own shows only the address)."""

    def __repr__(self) -> str:
        parts = []
        for name, _ in self._fields_:
            v = getattr(self, name)
            if isinstance(v, ctypes.Array):
                v = list(v)
                if len(v) > 12:
                    v = f"[{len(v)} items]"
            parts.append(f"{name}={v!r}")
        return f"{type(self).__name__}({', '.join(parts)})"


# -------------------------------------------------------------------------------------------
# Lockstep payloads (transport/src/lockstep.rs)


class Grant(_Payload):
    """`shoal::Grant`, 16 B: ticks k < `through` may run; live faults published so far."""

    _fields_ = [("through", ctypes.c_uint64), ("live_faults", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "shoal::Grant"


class TickHeader(_Payload):
    """`shoal::TickHeader`, 24 B, the user header of every slice service: its tick, the
    publisher's CLOCK_MONOTONIC in ns, and (on `records`) the tick's compute time in ns."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::TickHeader"


class Ready(_Payload):
    """`shoal::Ready`, 56 B: a process announces its ports open (phase 0) or its last tick run
    (phase 1, with its lost wake-ups and, from the channel, its digest)."""

    _fields_ = [
        ("role", ctypes.c_uint32),
        ("id", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("phase", ctypes.c_uint32),
        ("rescued", ctypes.c_uint64),
        ("channel_digest", ctypes.c_uint8 * 32),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::Ready"


class ParkWord(_Payload):
    """`shoal::ParkWord`, 8 B: the tick its owner is blocked on, or `NOT_PARKED`."""

    _fields_ = [("tick", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "shoal::ParkWord"


class LiveFaultMsg(_Payload):
    """`shoal::LiveFaultMsg`, 528 B: the n-th live fault, a bincode-encoded `ScheduledFault`."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("len", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("bytes", ctypes.c_uint8 * LIVE_FAULT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::LiveFaultMsg"


class InjectRequest(_Payload):
    """`shoal::InjectRequest`, 4104 B, align 4: a `[[fault]]` TOML document for `inject`."""

    _fields_ = [
        ("len", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * INJECT_TEXT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::InjectRequest"


class InjectReply(_Payload):
    """`shoal::InjectReply`, 1040 B: accepted or not, the start tick, and why."""

    _fields_ = [
        ("accepted", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("tick", ctypes.c_uint64),
        ("message", ctypes.c_uint8 * INJECT_REPLY_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::InjectReply"


# -------------------------------------------------------------------------------------------
# Wire payloads (protocol/src/wire.rs, event.rs)


class VehicleState(_Payload):
    """`shoal::VehicleState`, 104 B: a vehicle's pose η ({n}) and body velocity over ground ν
    ({b}) at t_k, native layout (`dof` 3 for a USV, 6 for an AUV)."""

    _fields_ = [
        ("id", ctypes.c_uint32),
        ("dof", ctypes.c_uint32),
        ("eta", Dof6),
        ("nu", Dof6),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::VehicleState"


class AgentTelemetry(_Payload):
    """`shoal::AgentTelemetry`, 144 B: what a controller reports each tick (all zeros, kind 0,
    from a controller with nothing to report)."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("triggered", ctypes.c_uint32),
        ("sample_seq", ctypes.c_uint64),
        ("sigma", ctypes.c_double),
        ("xi_sq", ctypes.c_double),
        ("s_norm", ctypes.c_double),
        ("w_hat_norm", ctypes.c_double),
        ("lambda_hat", Dof6),
        ("bhat", Dof6),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::AgentTelemetry"


class Command(_Payload):
    """`shoal::Command`, 208 B: τ_k (native, N and N·m, held over [t_k, t_k+1)) for the plant."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("id", ctypes.c_uint32),
        ("compute_ns", ctypes.c_uint32),
        ("tau", Dof6),
        ("telemetry", AgentTelemetry),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::Command"


class VehicleRecord(_Payload):
    """`shoal::VehicleRecord`, 344 B: a vehicle's state, command, applied force and telemetry."""

    _fields_ = [
        ("state", VehicleState),
        ("tau", Dof6),
        ("tau_act", Dof6),
        ("telemetry", AgentTelemetry),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::VehicleRecord"


class LeaderEstimate(_Payload):
    """`shoal::LeaderEstimate`, 160 B: the leader's η₀, η̇₀, η̈₀ (full layout) at `t_origin`;
    `valid` 0 until the node has heard the leader."""

    _fields_ = [
        ("t_origin", ctypes.c_double),
        ("eta", Dof6),
        ("eta_dot", Dof6),
        ("eta_ddot", Dof6),
        ("valid", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::LeaderEstimate"


class StateSample(_Payload):
    """`shoal::StateSample`, 280 B: a triggered sample, the sender's η and η̇ (full layout) at
    `t_sent` and the leader estimate it held."""

    _fields_ = [
        ("sender", ctypes.c_uint32),
        ("hold", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("t_sent", ctypes.c_double),
        ("eta", Dof6),
        ("eta_dot", Dof6),
        ("leader", LeaderEstimate),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::StateSample"


class SampleMsg(_Payload):
    """`shoal::SampleMsg`, 296 B: what every graph agent sends the channel every tick
    (`triggered` 0: `sample` is all zeros and ignored)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("sender", ctypes.c_uint32),
        ("triggered", ctypes.c_uint32),
        ("sample", StateSample),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::SampleMsg"


class Delivery(_Payload):
    """`shoal::Delivery`, 296 B: a copy of `from`'s sample arriving at `to` at `arrival_t`."""

    _fields_ = [
        ("to", ctypes.c_uint32),
        ("from_", ctypes.c_uint32),
        ("arrival_t", ctypes.c_double),
        ("sample", StateSample),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::Delivery"


class Event(_Payload):
    """`shoal::Event`, 96 B: one row of events.csv (absent integers −1, absent reals NaN)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("node", ctypes.c_int32),
        ("from_", ctypes.c_int32),
        ("to", ctypes.c_int32),
        ("seq", ctypes.c_int64),
        ("sent_t", ctypes.c_double),
        ("arrival_t", ctypes.c_double),
        ("value", ctypes.c_double),
        ("detail", ctypes.c_uint8 * DETAIL_LEN),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::Event"

    def kind_name(self) -> str:
        """The kind as events.csv spells it."""
        return EVENT_KINDS[self.kind] if self.kind < len(EVENT_KINDS) else str(self.kind)

    def detail_text(self) -> str:
        """`detail` without its NUL padding."""
        return bytes(self.detail).split(b"\0", 1)[0].decode("utf-8", errors="replace")


# -------------------------------------------------------------------------------------------
# The join handshake (transport/src/join.rs)


class JoinRequest(_Payload):
    """`shoal::JoinRequest`, 64 B, align 4: a would-be agent asks for one vehicle, by node id
    or (`vehicle_id` 0) by name. `protocol_version` is its first field in every version."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("vehicle_id", ctypes.c_uint32),
        ("name_len", ctypes.c_uint32),
        ("name", ctypes.c_uint8 * JOIN_NAME_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::JoinRequest"

    @classmethod
    def new(cls, pid: int, vehicle_id: int = 0, name: str = "") -> "JoinRequest":
        """A request of this package's protocol version."""
        r = cls(protocol_version=PROTOCOL_VERSION, pid=pid, vehicle_id=vehicle_id)
        r.name_len = put_text(r.name, name)
        return r


class FormationSlot(_Payload):
    """`shoal::FormationSlot`, 32 B: graph node `id`'s formation offset h (NED, m)."""

    _fields_ = [
        ("id", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("offset_ned_m", ctypes.c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::FormationSlot"


class TauStep(_Payload):
    """`shoal::TauStep`, 56 B: from `tick` on, an open-loop vehicle commands `tau` (native)."""

    _fields_ = [("tick", ctypes.c_uint64), ("tau", Dof6)]

    @staticmethod
    def type_name() -> str:
        return "shoal::TauStep"


class FollowerConfig(_Payload):
    """`shoal::FollowerConfig` (Rust `FollowerConfigWire`), 384 B: a DAFTC follower's
    configuration as the scenario resolves it, every enum as a code. A Python controller uses
    what it likes of it: `offset_ned_m` (its slot), `tau_max` (the vehicle's limits, when
    `has_tau_max` is 1; its first `tau_max_len` entries are in use), the trigger settings."""

    _fields_ = [
        ("offset_ned_m", ctypes.c_double * 3),
        ("reference", ctypes.c_uint32),
        ("consensus", ctypes.c_uint32),
        ("crab", ctypes.c_uint32),
        ("feedforward", ctypes.c_uint32),
        ("hold", ctypes.c_uint32),
        ("trigger_rule", ctypes.c_uint32),
        ("has_tau_max", ctypes.c_uint32),
        ("tau_max_len", ctypes.c_uint32),
        ("neighbor_timeout_s", ctypes.c_double),
        ("consensus_bound_m", ctypes.c_double),
        ("heartbeat_s", ctypes.c_double),
        ("nominal_model_error", ctypes.c_double),
        ("k", ctypes.c_double),
        ("k_s", ctypes.c_double),
        ("k_r", ctypes.c_double),
        ("epsilon", ctypes.c_double),
        ("gamma_w", ctypes.c_double),
        ("sigma_w", ctypes.c_double),
        ("gamma_lambda", ctypes.c_double),
        ("sigma_lambda", ctypes.c_double),
        ("lambda_min", ctypes.c_double),
        ("lambda_deadzone", ctypes.c_double),
        ("rbf_neurons", ctypes.c_uint64),
        ("rbf_width", ctypes.c_double),
        ("trigger_alpha", ctypes.c_double),
        ("trigger_beta", ctypes.c_double),
        ("trigger_gamma", ctypes.c_double),
        ("trigger_sigma0", ctypes.c_double),
        ("trigger_sigma_min", ctypes.c_double),
        ("trigger_threshold", ctypes.c_double),
        ("trigger_period_ticks", ctypes.c_uint64),
        ("tau_max", Dof6),
        ("trigger_weights", ctypes.c_double * 12),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::FollowerConfig"


class LeaderPath(_Payload):
    """`shoal::LeaderPath`, 1 128 B: the path the leader's reference follows (docs/scenario.md
    `[leader]`); `kind` says which fields are in use (`PATH_*`). A waypoint path of more than
    `MAX_JOIN_POINTS` points is `PATH_NOT_CARRIED` with `points_len` its length."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("points_len", ctypes.c_uint32),
        ("speed_mps", ctypes.c_double),
        ("amplitude_m", ctypes.c_double),
        ("omega_radps", ctypes.c_double),
        ("heading_rad", ctypes.c_double),
        ("radius_m", ctypes.c_double),
        ("phase_rad", ctypes.c_double),
        ("turn_radius_m", ctypes.c_double),
        ("start_ned_m", ctypes.c_double * 3),
        ("center_ned_m", ctypes.c_double * 2),
        ("points_ned_m", (ctypes.c_double * 2) * MAX_JOIN_POINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::LeaderPath"


class JoinReply(_Payload):
    """`shoal::JoinReply`, 25 520 B: refused (`status` 0, `message` says why) or everything an
    accepted agent needs to drive its vehicle."""

    _fields_ = [
        ("status", ctypes.c_uint32),
        ("protocol_version", ctypes.c_uint32),
        ("message_len", ctypes.c_uint32),
        ("orchestrator_pid", ctypes.c_uint32),
        ("message", ctypes.c_uint8 * JOIN_MESSAGE_BYTES),
        ("vehicle_id", ctypes.c_uint32),
        ("dof", ctypes.c_uint32),
        ("agent_kind", ctypes.c_uint32),
        ("vehicle_slot", ctypes.c_uint32),
        ("sends_samples", ctypes.c_uint32),
        ("receives", ctypes.c_uint32),
        ("offsets_len", ctypes.c_uint32),
        ("schedule_len", ctypes.c_uint32),
        ("start_tick", ctypes.c_uint64),
        ("stop_tick", ctypes.c_uint64),
        ("ticks", ctypes.c_uint64),
        ("dt", ctypes.c_double),
        ("tick_timeout_s", ctypes.c_double),
        ("initial_state", VehicleState),
        ("follower", FollowerConfig),
        ("offsets", FormationSlot * MAX_JOIN_OFFSETS),
        ("schedule", TauStep * MAX_JOIN_STEPS),
        ("leader_path", LeaderPath),
        ("leader_period_s", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::JoinReply"

    def message_text(self) -> str:
        """`message` as text."""
        return get_text(self.message, self.message_len)


#: Every mirror, for the layout test and for tools that list them.
ALL_PAYLOADS = (
    Grant, TickHeader, Ready, ParkWord, LiveFaultMsg, InjectRequest, InjectReply,
    VehicleState, AgentTelemetry, Command, VehicleRecord, LeaderEstimate, StateSample,
    SampleMsg, Delivery, Event, JoinRequest, FormationSlot, TauStep, FollowerConfig, LeaderPath,
    JoinReply,
)
