//! `shoal-channel` owns what crosses between Shoal's processes: every wire message type
//! (fixed-size `#[repr(C)]` iceoryx2 payloads), every event record, the resolved fault schedule
//! that plant, channel and orchestrator share, the seeded random streams, and the channel core
//! itself: per-link delay queues, topology switching with the Assumption 1 redraw, and loss.
//!
//! The core is a sans-IO state machine: it is handed the tick and the samples, never reads a
//! clock or a socket. The channel process only moves its inputs and outputs over iceoryx2.

pub mod core;
pub mod delay;
pub mod event;
pub mod ipc;
pub mod node;
pub mod rng;
pub mod schedule;
pub mod time;
pub mod topology;
pub mod wire;

pub use crate::core::{ChannelConfig, ChannelCore, ChannelCounters, ChannelError, MAX_DRAWS};
pub use event::{Event, EventKind};
pub use schedule::{FaultAction, FaultQuantity, FaultSchedule, LinkSelector, ScheduledFault};
pub use topology::{ChannelNode, LinkClass, Medium};
pub use wire::*;
