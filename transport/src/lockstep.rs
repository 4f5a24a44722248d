//! The payloads that exist only for the lockstep of the process engine: the orchestrator's tick
//! grants, the header of every per-tick slice, the agents' per-tick sample messages, start-up
//! announcements, park words, live faults and `shoal inject`'s request and reply.

use zerocopy::{FromBytes, Immutable, IntoBytes, KnownLayout};

use iceoryx2::prelude::ZeroCopySend;

use shoal_protocol::StateSample;

/// The orchestrator's clock: ticks k < `through` may run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("shoal::Grant")]
#[repr(C)]
pub struct Grant {
    /// Ticks k < `through` may run.
    pub through: u64,
    /// How many live faults the orchestrator has published so far (a process must have read
    /// them all before running a tick they apply to).
    pub live_faults: u64,
}

/// The header of every per-tick slice message.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    IntoBytes,
    FromBytes,
    Immutable,
    KnownLayout,
    ZeroCopySend,
)]
#[type_name("shoal::TickHeader")]
#[repr(C)]
pub struct TickHeader {
    /// Tick k the slice belongs to.
    pub tick: u64,
    /// CLOCK_MONOTONIC when it was published (benchmarks: per-tick latency).
    pub t_ns: u64,
    /// CPU time the publisher's tick took, ns (the plant adds its agents': where the tick goes).
    pub compute_ns: u64,
}

/// An agent's sample message for tick k, sent every tick so the channel knows the agent is done.
#[derive(
    Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout, ZeroCopySend,
)]
#[type_name("shoal::SampleMsg")]
#[repr(C)]
pub struct SampleMsg {
    /// Tick k the message belongs to.
    pub tick: u64,
    /// Node id of the agent.
    pub sender: u32,
    /// 1 when `sample` carries a triggered sample.
    pub triggered: u32,
    /// The sample stamped t_k; meaningful only when `triggered` is 1.
    pub sample: StateSample,
}

/// A child finished opening its ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("shoal::Ready")]
#[repr(C)]
pub struct Ready {
    /// [`READY_PLANT`], [`READY_CHANNEL`] or [`READY_AGENT`].
    pub role: u32,
    /// The agent's node id; 0 for the plant and the channel.
    pub id: u32,
    /// The child's process id.
    pub pid: u32,
    /// [`PHASE_READY`] once its ports are open, [`PHASE_DONE`] after its last tick.
    pub phase: u32,
    /// With [`PHASE_DONE`]: the waits that found their data only after the 100 ms safety net,
    /// not through a wake-up (lost wake-ups; 0 when the park protocol works).
    pub rescued: u64,
    /// With [`PHASE_DONE`] from the channel: its channel digest; zeros from everyone else.
    pub channel_digest: [u8; 32],
}

/// [`Ready::phase`]: the child has opened all its ports.
pub const PHASE_READY: u32 = 0;
/// [`Ready::phase`]: the child has run its last tick.
pub const PHASE_DONE: u32 = 1;

/// A fault injected into a running simulation, handed to the plant and the channel. The
/// `ScheduledFault` is bincode-encoded (it is control plane, not hot path).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("shoal::LiveFaultMsg")]
#[repr(C)]
pub struct LiveFaultMsg {
    /// 1-based: the n-th live fault of the run.
    pub seq: u64,
    /// Bytes of `bytes` in use.
    pub len: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// The bincode-encoded `ScheduledFault`, zero-padded.
    pub bytes: [u8; LIVE_FAULT_BYTES],
}

/// Capacity of [`LiveFaultMsg::bytes`]; a larger encoded fault is refused.
pub const LIVE_FAULT_BYTES: usize = 512;

/// `shoal inject`'s request: the fault as TOML text.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("shoal::InjectRequest")]
#[repr(C)]
pub struct InjectRequest {
    /// Bytes of `text` in use.
    pub len: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// UTF-8 TOML, zero-padded.
    pub text: [u8; INJECT_TEXT_BYTES],
}

/// Capacity of [`InjectRequest::text`]; longer text is cut (see [`put_text`]).
pub const INJECT_TEXT_BYTES: usize = 4096;

/// The orchestrator's answer: accepted at `tick`, or why not.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("shoal::InjectReply")]
#[repr(C)]
pub struct InjectReply {
    /// 1 when the fault was accepted.
    pub accepted: u32,
    /// Bytes of `message` in use.
    pub len: u32,
    /// The tick the fault starts at when accepted (0 when refused).
    pub tick: u64,
    /// UTF-8: when the fault takes effect, or the validation error; zero-padded.
    pub message: [u8; INJECT_REPLY_BYTES],
}

/// Capacity of [`InjectReply::message`]; a longer message is cut (see [`put_text`]).
pub const INJECT_REPLY_BYTES: usize = 1024;

/// Copy text into a fixed buffer (cut on a char boundary), returning the length.
pub fn put_text<const N: usize>(buf: &mut [u8; N], text: &str) -> u32 {
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    buf[..end].copy_from_slice(&text.as_bytes()[..end]);
    end as u32
}

/// The first `len` bytes of a fixed buffer as text (lossy: invalid UTF-8 becomes U+FFFD).
pub fn get_text(buf: &[u8], len: u32) -> String {
    String::from_utf8_lossy(&buf[..(len as usize).min(buf.len())]).into_owned()
}

/// [`Ready::role`] of the plant process.
pub const READY_PLANT: u32 = 0;
/// [`Ready::role`] of the channel process.
pub const READY_CHANNEL: u32 = 1;
/// [`Ready::role`] of an agent process.
pub const READY_AGENT: u32 = 2;

/// What a parked waiter is waiting for; `tick == NOT_PARKED` while it is not parked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("shoal::ParkWord")]
#[repr(C)]
pub struct ParkWord {
    /// The tick the waiter is blocked on, or [`NOT_PARKED`] (docs/design.md §6.3).
    pub tick: u64,
}

/// [`ParkWord::tick`] of a process that is not parked: no sender needs to notify it.
pub const NOT_PARKED: u64 = u64::MAX;
