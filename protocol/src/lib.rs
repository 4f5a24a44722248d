//! `shoal-protocol` is Shoal's message layer: every value that crosses between the cores and
//! between the processes of a run, and the shared vocabulary they are built from.
//!
//! - [`wire`]: the fixed-size `#[repr(C)]` messages (states, samples, deliveries, commands,
//!   telemetry, records) that both engines move unchanged.
//! - [`event`]: the rows of `events.csv`.
//! - [`schedule`]: the resolved fault schedule plant, channel and orchestrator agree on.
//! - [`kind`], [`time`], [`rng`]: vehicle kinds, lockstep time and the seeded random streams.
//!
//! The process engine's own payloads (the lockstep, the join, the service names) are
//! `shoal-transport`'s. Nothing here does I/O. With the `iceoryx2` feature every payload derives iceoryx2's
//! `ZeroCopySend` under a stable cross-language type name (`shoal::<Type>`); without it, the
//! physics and control crates build with no transport at all.

/// The version of the process protocol (docs/protocol.md): bumped whenever a payload's layout, a
/// service's name or shape, or a rule of the tick contract changes. `shoal ps --json` reports
/// it per run.
pub const PROTOCOL_VERSION: u32 = 1;

pub mod event;
pub mod kind;
pub mod rng;
pub mod schedule;
pub mod time;
pub mod wire;

pub use event::{Event, EventKind};
pub use kind::VehicleKind;
pub use schedule::{FaultAction, FaultQuantity, FaultSchedule, LinkSelector, ScheduledFault};
pub use wire::*;
