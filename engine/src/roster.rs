//! Who is in a run: the leader and every vehicle, in id order, with what the recorder and the
//! engines need to know about each.

use serde::{Deserialize, Serialize};
use shoal_protocol::VehicleKind;

/// What runs on a member of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    /// Node 0: the kinematic leader reference and its broadcast.
    Leader,
    /// A closed-loop DAFTC follower: a node of the communication graph.
    Daftc,
    /// Driven by its `tau_schedule`; not in the graph.
    OpenLoop,
}

/// One member of the run: the leader or a vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// Node id: 0 for the leader, 1..=N for the vehicles.
    pub id: u32,
    /// The scenario's name ("leader" for node 0).
    pub name: String,
    /// The hull; the leader is a surface vehicle (its reference has all six DOFs, full layout).
    pub kind: VehicleKind,
    /// What runs on it.
    pub role: Role,
    /// h_i, for closed-loop followers (and open-loop vehicles that declare one).
    pub offset_ned_m: Option<[f64; 3]>,
    /// The actuator limits the plant enforces, |τ_i| ≤ tau_max_i, one per DOF in native layout
    /// (None: no limit); the recorder counts the time each channel spends at its limit.
    pub tau_max: Option<Vec<f64>>,
}

/// The leader first, then every vehicle by ascending id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Roster {
    /// Members in id order.
    pub members: Vec<Member>,
}

impl Roster {
    /// Vehicles only (the plant's order).
    pub fn vehicles(&self) -> impl Iterator<Item = &Member> {
        self.members.iter().filter(|m| m.role != Role::Leader)
    }

    /// Closed-loop followers only.
    pub fn followers(&self) -> impl Iterator<Item = &Member> {
        self.members.iter().filter(|m| m.role == Role::Daftc)
    }

    /// The member with node id `id`.
    pub fn get(&self, id: u32) -> Option<&Member> {
        self.members.iter().find(|m| m.id == id)
    }

    /// How errors name a node: `agent 4 (AUV 4)`, `agent 0 (leader)`.
    pub fn agent_label(&self, id: u32) -> String {
        match self.get(id) {
            Some(m) => format!("agent {id} ({})", m.name),
            None => format!("agent {id}"),
        }
    }
}
