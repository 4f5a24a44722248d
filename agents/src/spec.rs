//! What an agent is built from: the configuration both engines (and `agent_restart`) build an
//! agent with. How it crosses to an agent process (the join reply's fixed layout) is the process
//! engine's business (`shoal-processes`' `agent_wire`).

use serde::{Deserialize, Serialize};
use shoal_protocol::Dof6;

use crate::follower::{Follower, FollowerConfig};
use crate::leader::LeaderAgent;
use crate::open_loop::OpenLoopAgent;
use crate::reference::{LeaderPath, LeaderReference};
use crate::{Agent, AgentKind};

/// What one node's agent is built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum AgentSpec {
    /// Node 0: the kinematic reference and its broadcast (docs/design.md §5.14).
    Leader {
        /// The path η₀(t) follows.
        path: LeaderPath,
        /// Tick length, s.
        dt: f64,
        /// P_L: broadcast at every tick k with k mod P_L = 0 (clamped to ≥ 1).
        period_ticks: u64,
    },
    /// A closed-loop DAFTC follower (boxed: it is much larger than the other variants).
    Follower(Box<FollowerConfig>),
    /// A vehicle that plays a τ schedule (docs/scenario.md `tau_schedule`).
    OpenLoop {
        /// Node id of the vehicle.
        id: u32,
        /// (first tick, τ native layout); sorted when built, τ = 0 before the first entry.
        schedule: Vec<(u64, Dof6)>,
    },
}

impl AgentSpec {
    /// The node id (0 for the leader).
    pub fn id(&self) -> u32 {
        match self {
            AgentSpec::Leader { .. } => 0,
            AgentSpec::Follower(f) => f.id,
            AgentSpec::OpenLoop { id, .. } => *id,
        }
    }

    /// A fresh agent in its initial state (docs/design.md §5.3: Ŵ = 0, λ̂ = 1, σ = σ₀, nothing
    /// heard); also what `agent_restart` starts.
    pub fn build(&self) -> Agent {
        Agent(match self {
            AgentSpec::Leader {
                path,
                dt,
                period_ticks,
            } => AgentKind::Leader(LeaderAgent::new(
                LeaderReference::new(path.clone()),
                *dt,
                *period_ticks,
            )),
            AgentSpec::Follower(cfg) => {
                AgentKind::Follower(Box::new(Follower::new((**cfg).clone())))
            }
            AgentSpec::OpenLoop { schedule, .. } => {
                AgentKind::OpenLoop(OpenLoopAgent::new(schedule.clone()))
            }
        })
    }
}
