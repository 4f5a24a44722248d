//! `shoal-transport` owns how the processes of a run talk over iceoryx2: the one per-run iceoryx2
//! configuration and node set-up, the run's services and their ports, the waits and wake-ups of
//! the lockstep (spin, yield, park) and the process-only protocol — the lockstep payloads
//! ([`lockstep`]), the join handshake's fixed layouts ([`join`]) and the service names
//! ([`names`]). The role shells of `shoal-processes` and the lab's benches use it alike; the
//! cores (plant, channel, agents, engine) never see it.

pub mod ipc;
pub mod join;
pub mod lockstep;
pub mod names;
pub mod wait;
