//! Where the ticks of a run go: the recorder of the orchestrator implements [`TickSink`], and
//! both engines feed it exactly the same data, so what is recorded does not depend on the engine.

use shoal_protocol::{Event, ScheduledFault, VehicleRecord, VehicleState};

/// The consumer of a run's ticks.
pub trait TickSink {
    /// Tick k < K: every vehicle's record (plant order) and the channel's events of the tick.
    fn tick(&mut self, k: u64, records: &[VehicleRecord], events: &[Event]) -> std::io::Result<()>;

    /// A fault injected into the running simulation, in order with the ticks already handed
    /// over (its start tick is still ahead of them).
    fn add_fault(&mut self, fault: ScheduledFault) -> std::io::Result<()>;
}

/// How the tick loop of a finished run went.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopOutcome {
    /// Ticks stepped.
    pub ticks: u64,
    /// Wall time of the tick loop, s.
    pub wall_s: f64,
    /// Wall time before tick 0 (building the cores, starting processes), s.
    pub startup_s: f64,
    /// The states at t_K, for the recorder's last row.
    pub final_states: Vec<VehicleState>,
    /// The channel digest of the whole run (`shoal_channel::digest`); `None` when the channel
    /// did not report it (a process engine whose channel process died before its last word).
    pub channel_digest: Option<[u8; 32]>,
}
