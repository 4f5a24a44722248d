//! `shoal-processes` is the process engine: the iceoryx2 transport of a run ([`ipc`]: its
//! services, and the one way every process waits and wakes), the role shells that move the
//! cores' inputs and outputs ([`roles`]: plant, channel, agent), the control plane to the
//! children ([`control`]: the start-up message over stdin and the watch on it), the registry of
//! running simulations ([`registry`]), the join handshake that hands every vehicle to its agent
//! ([`join`]), live fault injection ([`live`]) and the supervisor that owns simulated time
//! ([`run`]).
//!
//! The cores themselves (`shoal-plant`, `shoal-channel`, `shoal-agents`) know nothing of this
//! crate; the trace is bit-identical to the inline engine's.

pub mod access;
pub mod affinity;
pub mod agent_wire;
pub mod capacity;
mod children;
pub mod control;
pub mod join;
pub mod live;
pub mod registry;
#[cfg(feature = "zenoh")]
pub mod remote;
pub mod roles;
mod supervisor;
pub mod tap;

#[cfg(test)]
mod tests;

pub use supervisor::{
    DEFAULT_JOIN_TIMEOUT, DEFAULT_TICK_TIMEOUT, ExternalAgents, FaultIntake, Pace, ProcessError,
    ProcessOptions, ProcessOutcome, check_externals, run,
};
