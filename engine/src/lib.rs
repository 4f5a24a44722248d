//! `shoal-engine` owns a run as the cores see it: the [`RunPlan`] every core is configured from,
//! the [`Roster`] of who is in the run, the [`phases`] of a tick (docs/design.md §3) coded once as
//! sans-IO types, the one tick loop (`Lockstep`, crate-private) that composes them in one
//! thread, the [`TickSink`] both engines feed, the [`Stop`] token every loop polls, and the
//! [`inline`] engine built from them: the only way to run that loop from outside, with a timing
//! [`Probe`] or without. No I/O, no transport: the process engine (`shoal-processes`) runs the
//! same phases in separate processes and only moves their inputs and outputs.

pub mod inline;
mod lockstep;
pub mod phases;
mod plan;
mod roster;
mod sink;
mod stop;

pub use lockstep::StepError;
pub use phases::{Phase, Probe};
pub use plan::RunPlan;
pub use roster::{Member, Role, Roster};
pub use sink::{LoopOutcome, TickSink};
pub use stop::{Interrupted, Stop};
