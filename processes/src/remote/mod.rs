//! Runs opened to the network over zenoh (docs/protocol.md §8), behind the `zenoh` feature.
//! [`bridge`] is the process `shoal run --listen` starts beside the run: it republishes the
//! run's taps under `shoal/<run id>/…` and seats remote agents, each as an external agent of the
//! run whose ticks it carries to and from zenoh. [`remote_agent`] is the far end:
//! `shoal agent --join RUN_ID --vehicle NAME --connect ENDPOINT` on any host that reaches the
//! endpoint, sharing no memory with the run. The lockstep stays on the run's host: a remote
//! agent computes what the built-in agent would, from the same inputs, so the trace is the
//! same.

pub mod bridge;
pub mod remote_agent;
mod wire;

use std::time::Duration;

use zenoh::Wait;

/// The zenoh key of `rest` in run `run_id`: every key of a run is under `shoal/<run id>/`.
pub fn key(run_id: &str, rest: &str) -> String {
    format!("shoal/{run_id}/{rest}")
}

/// What the bridge republishes, and its key under the run's prefix: (iceoryx2 service, key).
pub const TAPPED: [&str; 3] = [
    shoal_protocol::names::STATES,
    shoal_protocol::names::RECORDS,
    shoal_protocol::names::CHANNEL_EVENTS,
];

/// The join queryable: a query carries a `JoinRequest`, the reply a `JoinReply` (§6.2 bytes).
const JOIN_KEY: &str = "join";
/// The bridge's liveliness token: present while the run is going.
const BRIDGE_ALIVE: &str = "alive/bridge";

/// Agent `id`'s tick inputs (bridge → remote).
fn tick_key(run_id: &str, id: u32) -> String {
    key(run_id, &format!("agent/{id}/tick"))
}
/// Agent `id`'s outputs (remote → bridge).
fn command_key(run_id: &str, id: u32) -> String {
    key(run_id, &format!("agent/{id}/command"))
}
/// Agent `id`'s liveliness token: present while its remote agent's session is up.
fn agent_alive_key(run_id: &str, id: u32) -> String {
    key(run_id, &format!("alive/agent/{id}"))
}

/// How often a remote wait looks at what else could end it (liveliness, the run's end).
const POLL: Duration = Duration::from_millis(20);

/// Why a zenoh session could not be opened or used.
#[derive(Debug, thiserror::Error)]
#[error("zenoh: {what}: {source}")]
pub struct ZenohError {
    what: String,
    source: zenoh::Error,
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> ZenohError {
    let what = what.into();
    move |source| ZenohError { what, source }
}

/// A zenoh session that only talks to the endpoints it is given: no multicast or gossip
/// scouting, so a run is reached only where it listens and a joiner only where it connects.
fn open_session(listen: Option<&str>, connect: Option<&str>) -> Result<zenoh::Session, ZenohError> {
    let mut cfg = zenoh::Config::default();
    let set = |cfg: &mut zenoh::Config, k: &str, v: &str| {
        cfg.insert_json5(k, v)
            .map_err(zerr(format!("setting {k} to {v}")))
    };
    set(&mut cfg, "scouting/multicast/enabled", "false")?;
    set(&mut cfg, "scouting/gossip/enabled", "false")?;
    if let Some(ep) = listen {
        set(&mut cfg, "mode", "\"peer\"")?;
        set(&mut cfg, "listen/endpoints", &json_list(ep))?;
        // Fail at once when the endpoint cannot be bound instead of retrying in the background.
        set(&mut cfg, "listen/exit_on_failure", "true")?;
    }
    if let Some(ep) = connect {
        set(&mut cfg, "mode", "\"client\"")?;
        set(&mut cfg, "connect/endpoints", &json_list(ep))?;
        set(&mut cfg, "connect/exit_on_failure", "true")?;
    }
    let at = listen.or(connect).unwrap_or("(none)");
    zenoh::open(cfg)
        .wait()
        .map_err(zerr(format!("opening a session on {at}")))
}

fn json_list(endpoint: &str) -> String {
    serde_json::to_string(&[endpoint]).unwrap_or_else(|_| "[]".into())
}
