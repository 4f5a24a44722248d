//! `shoal-agents` owns what runs on a vehicle: the leader reference and its broadcast, the
//! formation error, the dynamic event trigger (DETM) and the adaptive fault-tolerant controller
//! (DAFTC). Each piece is a sans-IO state machine stepped with the tick it is handed: the inline
//! engine calls [`Agent::step`] directly, the agent process calls it with what the transport
//! delivered. Nothing here depends on a transport.
//!
//! The public surface is what a run plan is made of ([`AgentSpec`] and its parts), the [`Agent`]
//! it builds, and the leader reference the recorder evaluates ([`LeaderReference`]).

mod controller;
mod crab;
mod follower;
mod hold;
mod leader;
mod open_loop;
mod reference;
mod spec;
mod trigger;

use shoal_protocol::{AgentTelemetry, Delivery, Dof6, StateSample, VehicleState};

pub use controller::{ControlGains, Feedforward};
pub use follower::{ConsensusForm, CrabMode, FollowerConfig, ReferenceMode};
pub use reference::{LeaderPath, LeaderReference, LeaderState};
pub use spec::AgentSpec;
pub use trigger::TriggerRule;

use follower::Follower;
use leader::LeaderAgent;
use open_loop::OpenLoopAgent;

/// A numerical failure inside an agent, named by vehicle and time.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AgentError {
    /// J(η), J⁻¹(η) or J̇ν of an AUV at |cos θ| < 10⁻⁹ (docs/design.md §5.4); also raised while
    /// the follower still waits for a reference, because J is computed first.
    #[error("vehicle {vehicle}: pitch singularity in the controller at t = {t} s")]
    Singularity {
        /// Node id of the follower.
        vehicle: u32,
        /// t_k of the failing tick, s.
        t: f64,
    },
    /// τ_k has a NaN or ±∞ entry. Ŵ and λ̂ were already updated on that tick.
    #[error("vehicle {vehicle}: non-finite command at t = {t} s")]
    NonFinite {
        /// Node id of the follower.
        vehicle: u32,
        /// t_k of the failing tick, s.
        t: f64,
    },
    /// A follower was stepped without its own plant state (an engine bug, not a numerical one).
    #[error("vehicle {vehicle}: its agent was stepped without the vehicle's state")]
    NoState {
        /// Node id of the follower.
        vehicle: u32,
    },
}

/// An agent's output for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentOutput {
    /// τ_k, native layout padded to six (0 for the leader; held over the tick by the plant).
    pub tau: Dof6,
    /// The sample stamped t_k, if the trigger fired (or the leader broadcast is due).
    pub sample: Option<StateSample>,
    /// The controller's and trigger's figures of the tick (docs/design.md §5.13);
    /// [`AgentTelemetry::NONE`] for the leader and open-loop agents.
    pub telemetry: AgentTelemetry,
}

/// The agent of one node: the leader, a closed-loop follower or an open-loop vehicle. Built by
/// [`AgentSpec::build`].
pub struct Agent(AgentKind);

/// The three kinds of agent a node can run.
enum AgentKind {
    Leader(LeaderAgent),
    Follower(Box<Follower>),
    OpenLoop(OpenLoopAgent),
}

impl Agent {
    /// One tick: `own` is the vehicle's plant state at t_k (the leader has no vehicle; an
    /// open-loop agent does not read it), `deliveries` the copies addressed to this node.
    pub fn step(
        &mut self,
        k: u64,
        own: Option<&VehicleState>,
        deliveries: &[Delivery],
    ) -> Result<AgentOutput, AgentError> {
        match &mut self.0 {
            AgentKind::Leader(l) => Ok(AgentOutput {
                tau: [0.0; 6],
                sample: l.step(k),
                telemetry: AgentTelemetry::NONE,
            }),
            AgentKind::Follower(f) => {
                let own = own.ok_or(AgentError::NoState { vehicle: f.id() })?;
                f.step(k, &own.eta, &own.nu, deliveries)
            }
            AgentKind::OpenLoop(o) => Ok(AgentOutput {
                tau: o.step(k),
                sample: None,
                telemetry: AgentTelemetry::NONE,
            }),
        }
    }
}
