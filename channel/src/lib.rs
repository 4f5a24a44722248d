//! `shoal-channel` is the communication channel between the vehicles (paper §2.1): per-link
//! time-varying delay queues (FIFO per link), topology switching with the Assumption 1 redraw,
//! link faults, loss, and dropping copies addressed to a crashed agent.
//!
//! [`ChannelCore`] is a sans-IO state machine: it is handed the tick and the samples, never
//! reads a clock or a socket, and draws every random number from the seeded per-purpose,
//! per-link streams of `shoal_protocol::rng`. The channel process of the process engine only
//! moves its inputs and outputs.

mod channel_core;
mod delay;
pub mod digest;
mod error;
mod topology;

pub use channel_core::{ChannelConfig, ChannelCore, ChannelCounters, addressed_to};
pub use error::ChannelError;
pub use topology::{BaseGraph, ChannelNode, LinkClass, Medium};
