//! Service names of a run (the run's prefix in the iceoryx2 configuration keeps runs apart).
//! The table of services, payloads and directions is docs/design.md §6.2.

/// Tick grants: orchestrator → plant, channel.
pub const CLOCK: &str = "clock";
/// Every vehicle's state at t_k: plant → every agent.
pub const STATES: &str = "states";
/// τ_k and the controller's telemetry: agents → plant.
pub const COMMANDS: &str = "commands";
/// Every agent's per-tick sample message: agents → channel.
pub const SAMPLES: &str = "samples";
/// Per-tick vehicle records: plant → orchestrator.
pub const RECORDS: &str = "records";
/// Per-tick channel events: channel → orchestrator.
pub const CHANNEL_EVENTS: &str = "channel-events";
/// Start-up announcements: every child → orchestrator.
pub const READY: &str = "ready";
/// Faults injected into the running simulation: orchestrator → plant, channel.
pub const LIVE_FAULTS: &str = "live-faults";
/// `shoal inject`'s request–response service to the orchestrator.
pub const INJECT: &str = "inject";
/// The join handshake: agent processes → orchestrator (request–response).
pub const JOIN: &str = "join";

/// The channel's per-tick deliveries to agent `id`.
pub fn deliveries(id: u32) -> String {
    format!("deliveries/{id}")
}

/// The event service a process is woken through.
pub fn wake(who: &str) -> String {
    format!("wake/{who}")
}

/// The blackboard holding a process's park word.
pub fn park(who: &str) -> String {
    format!("park/{who}")
}

/// The `who` of agent `id` in [`wake`] and [`park`].
pub fn agent(id: u32) -> String {
    format!("agent-{id}")
}

/// The `who` of the plant process in [`wake`] and [`park`].
pub const PLANT: &str = "plant";
/// The `who` of the channel process in [`wake`] and [`park`].
pub const CHANNEL: &str = "channel";
