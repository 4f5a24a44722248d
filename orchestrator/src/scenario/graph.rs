//! The scenario's communication graph as the channel builds it: its nodes, its base graph and
//! whether a node can be an end of a link. Shared by the checks of `topology.edges`
//! (`validate`) and of link faults (`faults`).

use shoal_channel::{BaseGraph, ChannelError, ChannelNode, Medium};

use super::types::{Vehicle, VehicleKind};

/// Name reserved for node 0 in fault targets.
pub(crate) const LEADER_NAME: &str = "leader";

/// Why `node` cannot be an end of a link, if it cannot.
pub(crate) fn node_problem(node: u32, vehicles: &[Vehicle]) -> Option<String> {
    if node == 0 {
        return None;
    }
    match vehicles.iter().find(|v| v.id == node) {
        None => Some(format!(
            "node {node} does not exist (0 is the leader, vehicles are 1..={})",
            vehicles.len()
        )),
        Some(v) if !v.is_daftc() => Some(format!(
            "vehicle {node} ({:?}) is open_loop and not in the graph",
            v.name
        )),
        Some(_) => None,
    }
}

/// The nodes of the communication graph: the leader (a surface vehicle) and every daftc vehicle,
/// on the surface or underwater by its kind.
pub(crate) fn channel_nodes(vehicles: &[Vehicle]) -> Vec<ChannelNode> {
    std::iter::once(ChannelNode {
        id: 0,
        medium: Medium::Surface,
    })
    .chain(
        vehicles
            .iter()
            .filter(|v| v.is_daftc())
            .map(|v| ChannelNode {
                id: v.id,
                medium: match v.kind {
                    VehicleKind::Usv => Medium::Surface,
                    VehicleKind::Auv => Medium::Underwater,
                },
            }),
    )
    .collect()
}

/// The directed base graph of the scenario as the channel builds it – the one validation of a
/// graph: `topology.edges`, or every ordered pair of graph nodes (the leader and the daftc
/// vehicles) but those ending at the leader.
pub(crate) fn base_graph(
    edges: Option<&[[u32; 2]]>,
    vehicles: &[Vehicle],
) -> Result<BaseGraph, ChannelError> {
    let nodes = channel_nodes(vehicles);
    let pairs: Option<Vec<(u32, u32)>> = edges.map(|e| e.iter().map(|&[a, b]| (a, b)).collect());
    BaseGraph::new(&nodes, pairs.as_deref())
}
