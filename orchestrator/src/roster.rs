//! Who is in a run: the leader and every vehicle, in id order, with what the recorder and the
//! engines need to know about each.

use serde::{Deserialize, Serialize};

/// What runs on a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    Leader,
    /// A closed-loop DAFTC follower.
    Daftc,
    /// Driven by its `tau_schedule`.
    OpenLoop,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Node {
    pub id: u32,
    pub name: String,
    /// "usv" or "auv" ("usv" for the leader).
    pub kind: String,
    /// Native DOFs: 3 or 6 (6 for the leader's reference).
    pub dof: usize,
    pub role: Role,
    /// h_i, for closed-loop followers (and open-loop vehicles that declare one).
    pub offset_ned_m: Option<[f64; 3]>,
}

impl Node {
    /// Actuator channel names in native order.
    pub fn channel_names(&self) -> &'static [&'static str] {
        channel_names(self.dof)
    }
}

/// Actuator channel names of a vehicle with `dof` DOFs, native order.
pub fn channel_names(dof: usize) -> &'static [&'static str] {
    if dof == 3 {
        &["surge", "sway", "yaw"]
    } else {
        &["surge", "sway", "heave", "roll", "pitch", "yaw"]
    }
}

/// The leader first, then every vehicle by ascending id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Roster {
    pub nodes: Vec<Node>,
}

impl Roster {
    /// Vehicles only (the plant's order).
    pub fn vehicles(&self) -> impl Iterator<Item = &Node> {
        self.nodes.iter().filter(|n| n.role != Role::Leader)
    }

    pub fn followers(&self) -> impl Iterator<Item = &Node> {
        self.nodes.iter().filter(|n| n.role == Role::Daftc)
    }

    pub fn get(&self, id: u32) -> Option<&Node> {
        self.nodes.iter().find(|n| n.id == id)
    }
}
