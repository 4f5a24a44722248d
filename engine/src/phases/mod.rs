//! The phases of one tick (docs/design.md §3) as sans-IO types, coded once for every driver: the
//! inline engine's `Lockstep` composes them in one thread, the process engine's role shells run
//! one each in its own process and only move their inputs and outputs, and the channel bench
//! drives the channel phase alone. Each phase is handed the tick k; none reads a clock or does
//! I/O.
//!
//! * [`ChannelPhase`]: steps 2 and 4 – begin the tick and deliver, collect the tick's samples,
//!   enqueue them.
//! * [`AgentPhase`]: step 3 for one node – whether its agent runs at tick k (crash, restart) and
//!   its step.
//! * [`PlantPhase`]: steps 1 and 5 – the states at t_k, the commands of the tick (τ = 0 for a
//!   vehicle whose agent is down), the integration to t_k+1 and the tick's records.

mod agent;
mod channel;
mod plant;
mod roll_call;

pub use agent::{AgentPhase, alive_until};
pub use channel::ChannelPhase;
pub use plant::PlantPhase;

/// The parts of a tick a [`Probe`] can time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The channel's topology switch and deliveries at the start of the tick, and its enqueueing
    /// of the tick's samples at the end.
    Channel,
    /// One agent's step.
    Agent,
    /// The plant's RK4 step.
    Plant,
}

/// Hooks around the phases of a tick (rapier's counters in spirit): the inline engine passes
/// `()`, whose empty hooks compile away; the lockstep bench passes a timer, and the plant
/// process times its step with one.
pub trait Probe {
    /// `phase` starts.
    fn enter(&mut self, _phase: Phase) {}
    /// `phase` ended.
    fn leave(&mut self, _phase: Phase) {}
}

impl Probe for () {}

/// What a collecting phase made of one message (a command, a sample message) handed to it for
/// the tick it collects; what to do with it is the driver's call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Taken for the tick.
    Admitted,
    /// For a later tick: a driver that receives messages out of order keeps it for its tick.
    Early,
    /// For an earlier tick, or from a node that is not expected at this tick (not in the phase,
    /// or its agent is down): a crashed or restarted agent's leftover, ignored.
    Stale,
    /// From a node already heard from at this tick.
    Repeated,
}

#[cfg(test)]
mod tests;
