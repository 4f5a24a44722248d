//! Runs opened to the network over zenoh (docs/protocol.md §8), behind the `zenoh` feature.
//! [`bridge`] is the process `shoal run --listen` starts beside the run: it republishes the
//! run's taps under `shoal/<run id>/…` and seats remote agents, each as an external agent of the
//! run whose ticks it carries to and from zenoh. [`remote_agent`] is the far end:
//! `shoal agent --join RUN_ID --vehicle NAME --connect ENDPOINT` on any host that reaches the
//! endpoint, sharing no memory with the run. The lockstep stays on the run's host: a remote
//! agent computes what the built-in agent would, from the same inputs, so the trace is the
//! same.

pub mod bridge;
pub mod netns;
pub mod remote_agent;
mod wire;

use std::time::Duration;

use zenoh::Wait;

/// The zenoh key of `rest` in run `run_id`: every key of a run is under `shoal/<run id>/`.
pub fn key(run_id: &str, rest: &str) -> String {
    format!("shoal/{run_id}/{rest}")
}

/// The services the bridge republishes, each on the key of its own name under the run's prefix.
pub const TAPPED: [&str; 3] = [
    shoal_transport::names::STATES,
    shoal_transport::names::RECORDS,
    shoal_transport::names::CHANNEL_EVENTS,
];

/// The join queryables, `join/<node id>`: a query carries a `JoinRequest`, the reply a
/// `JoinReply` (§6.2 bytes).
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
pub struct ZenohError {
    what: String,
    source: zenoh::Error,
}

impl std::fmt::Display for ZenohError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // zenoh's errors end with the source file they were raised in: not the user's business.
        let text = self.source.to_string();
        let text = text.split(" at /").next().unwrap_or_default().trim_end();
        write!(f, "zenoh: {}: {text}", self.what)
    }
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> ZenohError {
    let what = what.into();
    move |source| ZenohError { what, source }
}

/// Which end of a run's zenoh link a session is.
enum Side<'a> {
    /// The bridge: listens on `endpoint`, admits the users of the `users` dictionary file and
    /// lets each do what `acl` (zenoh's access-control configuration) allows.
    Listen {
        endpoint: &'a str,
        users: &'a std::path::Path,
        acl: String,
    },
    /// A remote tap or agent: connects to `endpoint` as `credential`.
    Connect {
        endpoint: &'a str,
        credential: &'a crate::access::Credential,
    },
}

/// A zenoh session that only talks to the endpoint it is given: no multicast or gossip
/// scouting, so a run is reached only where it listens and a joiner only where it connects.
fn open_session(side: &Side<'_>) -> Result<zenoh::Session, ZenohError> {
    let mut cfg = zenoh::Config::default();
    let set = |cfg: &mut zenoh::Config, k: &str, v: &str| {
        cfg.insert_json5(k, v).map_err(zerr(format!("setting {k}")))
    };
    set(&mut cfg, "scouting/multicast/enabled", "false")?;
    set(&mut cfg, "scouting/gossip/enabled", "false")?;
    let at = match side {
        Side::Listen {
            endpoint,
            users,
            acl,
        } => {
            set(&mut cfg, "mode", "\"peer\"")?;
            set(&mut cfg, "listen/endpoints", &json(&[endpoint]))?;
            // Fail at once when the endpoint cannot be bound instead of retrying in the
            // background.
            set(&mut cfg, "listen/exit_on_failure", "true")?;
            set(
                &mut cfg,
                "transport/auth/usrpwd/dictionary_file",
                &json(&users.display().to_string()),
            )?;
            set(&mut cfg, "access_control", acl)?;
            endpoint
        }
        Side::Connect {
            endpoint,
            credential,
        } => {
            set(&mut cfg, "mode", "\"client\"")?;
            set(&mut cfg, "connect/endpoints", &json(&[endpoint]))?;
            set(&mut cfg, "connect/exit_on_failure", "true")?;
            set(
                &mut cfg,
                "transport/auth/usrpwd/user",
                &json(&credential.user),
            )?;
            set(
                &mut cfg,
                "transport/auth/usrpwd/password",
                &json(&credential.password),
            )?;
            endpoint
        }
    };
    zenoh::open(cfg)
        .wait()
        .map_err(zerr(format!("opening a session on {at}")))
}

fn json<T: serde::Serialize + ?Sized>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// zenoh's access control for a run's bridge (docs/protocol.md §8.4): everything is denied
/// but, for the taps' user, subscribing to the tapped services and the bridge's liveliness and
/// receiving them; for vehicle N's user, its own join, ticks, commands and liveliness.
fn access_control(run_id: &str, users: &[String]) -> String {
    use serde_json::json;
    let k = |rest: &str| key(run_id, rest);
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for user in users {
        let (inbound, outbound): (Vec<(&str, String)>, Vec<String>) =
            match crate::access::vehicle_of(user) {
                Some(id) => (
                    vec![
                        ("query", k(&format!("{JOIN_KEY}/{id}"))),
                        ("declare_subscriber", tick_key(run_id, id)),
                        ("put", command_key(run_id, id)),
                        ("liveliness_token", agent_alive_key(run_id, id)),
                        ("declare_liveliness_subscriber", k(BRIDGE_ALIVE)),
                    ],
                    vec![
                        k(&format!("{JOIN_KEY}/{id}")),
                        tick_key(run_id, id),
                        command_key(run_id, id),
                        agent_alive_key(run_id, id),
                        k(BRIDGE_ALIVE),
                    ],
                ),
                None if user == crate::access::TAP_USER => {
                    let mut inbound: Vec<(&str, String)> = TAPPED
                        .iter()
                        .map(|s| ("declare_subscriber", k(s)))
                        .collect();
                    inbound.push(("declare_liveliness_subscriber", k(BRIDGE_ALIVE)));
                    let mut outbound: Vec<String> = TAPPED.iter().map(|s| k(s)).collect();
                    outbound.push(k(BRIDGE_ALIVE));
                    (inbound, outbound)
                }
                None => continue,
            };
        let mut names = Vec::new();
        for (i, (message, key_expr)) in inbound.iter().enumerate() {
            let id = format!("{user}-in-{i}");
            rules.push(
                json!({"id": id, "messages": [message], "flows": ["ingress"],
                              "permission": "allow", "key_exprs": [key_expr]}),
            );
            names.push(id);
        }
        let id = format!("{user}-out");
        rules.push(json!({"id": id, "flows": ["egress"], "permission": "allow",
            "messages": ["put", "delete", "declare_subscriber", "query", "reply",
                         "declare_queryable", "liveliness_token", "liveliness_query",
                         "declare_liveliness_subscriber"],
            "key_exprs": outbound}));
        names.push(id);
        subjects.push(json!({"id": user, "usernames": [user]}));
        policies.push(json!({"rules": names, "subjects": [user]}));
    }
    json!({"enabled": true, "default_permission": "deny", "rules": rules,
           "subjects": subjects, "policies": policies})
    .to_string()
}
