//! The control plane between the orchestrator and its children: the child's start-up message
//! (bincode `=2.0.1` over the child's stdin) and the stdin watch that tells a child its
//! orchestrator is gone.
//!
//! A child is started with a pipe on stdin. The orchestrator writes one framed `ChildInit` and
//! keeps the pipe open for the life of the run; end-of-file on it means the orchestrator died
//! (even by SIGKILL), so the child stops instead of waiting for deadlines. A role started by hand
//! has a terminal or nothing on stdin and exits 2 within a second.

use std::io::{IsTerminal, Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use shoal_engine::RunPlan;

use shoal_transport::wait::WaitStrategy;

const MAGIC: &[u8; 8] = b"SHOALRUN";
/// Largest start-up message accepted (a 100-follower plan is well under 1 MiB).
const MAX_INIT_BYTES: usize = 64 << 20;

/// Which process this is: the role subcommand a child is started with (docs/design.md §6.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ChildRole {
    /// The plant process: every vehicle's dynamics.
    Plant,
    /// The channel process: delays, topology and link faults.
    Channel,
    /// The agent of one node.
    Agent {
        /// The node id (0 = the leader).
        id: u32,
    },
}

impl ChildRole {
    /// How errors and `ps` name it.
    pub(crate) fn label(&self) -> String {
        match self {
            ChildRole::Plant => "plant".into(),
            ChildRole::Channel => "channel".into(),
            ChildRole::Agent { id } => format!("agent {id}"),
        }
    }
}

/// Everything a child needs: no child re-parses a file or redraws a random state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct ChildInit {
    /// The run it belongs to; must match its `--run` argument.
    pub(crate) run_id: String,
    /// The role it is to play; must match its subcommand.
    pub(crate) role: ChildRole,
    /// The whole run plan (live faults injected so far included, for a restarted agent); None
    /// for a vehicle's agent, which gets everything it needs from the join (docs/protocol.md
    /// §6), as an agent started by hand does.
    pub(crate) plan: Option<RunPlan>,
    /// An agent started by `agent_restart` joins at this tick with fresh state (0 otherwise).
    pub(crate) start_tick: u64,
    /// Ticks the orchestrator grants at once at `--pace max`, for buffer sizing.
    pub(crate) grant_window: u64,
    /// How its waits spin, yield and park (by pace).
    pub(crate) wait: WaitStrategy,
    /// CPU the child pins itself to, if any.
    pub(crate) cpu: Option<usize>,
}

/// Why the start-up message did not get across.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ControlError {
    #[error("encoding the start-up message: {0}")]
    Encode(String),
    #[error("sending the start-up message: {0}")]
    Send(std::io::Error),
    #[error("{0}")]
    Receive(String),
}

fn bincode_config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Write the framed start-up message to a child's stdin.
pub(crate) fn send_init(stdin: &mut impl Write, init: &ChildInit) -> Result<(), ControlError> {
    let body = bincode::serde::encode_to_vec(init, bincode_config())
        .map_err(|e| ControlError::Encode(e.to_string()))?;
    let mut frame = Vec::with_capacity(body.len() + 16);
    frame.extend_from_slice(MAGIC);
    frame.extend_from_slice(&(body.len() as u64).to_le_bytes());
    frame.extend_from_slice(&body);
    stdin
        .write_all(&frame)
        .and_then(|()| stdin.flush())
        .map_err(ControlError::Send)
}

fn read_frame(input: &mut impl Read) -> Result<ChildInit, String> {
    let mut head = [0u8; 16];
    input
        .read_exact(&mut head)
        .map_err(|e| format!("no start-up message ({e})"))?;
    if &head[..8] != MAGIC {
        return Err("stdin does not carry a shoal start-up message".into());
    }
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&head[8..]);
    let len = u64::from_le_bytes(len_bytes) as usize;
    if len > MAX_INIT_BYTES {
        return Err(format!("start-up message of {len} bytes is too large"));
    }
    let mut body = vec![0u8; len];
    input
        .read_exact(&mut body)
        .map_err(|e| format!("truncated start-up message ({e})"))?;
    bincode::serde::decode_from_slice(&body, bincode_config())
        .map(|(init, _)| init)
        .map_err(|e| format!("undecodable start-up message: {e}"))
}

/// Set once the orchestrator's end of our stdin closed.
#[derive(Clone)]
pub(crate) struct OrchestratorGone(Arc<AtomicBool>);

impl OrchestratorGone {
    /// Whether the orchestrator closed our stdin (or died).
    pub(crate) fn is_gone(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Read our start-up message from stdin within `deadline`, then keep watching stdin for EOF.
/// The error text is what a user who started a role by hand should read.
pub(crate) fn receive_init(
    role_name: &str,
    deadline: Duration,
) -> Result<(ChildInit, OrchestratorGone), ControlError> {
    let hand_started = || {
        ControlError::Receive(format!(
            "`shoal {role_name}` is a role of a run and is started by `shoal run`, not by hand"
        ))
    };
    if std::io::stdin().is_terminal() {
        return Err(hand_started());
    }
    let gone = OrchestratorGone(Arc::new(AtomicBool::new(false)));
    let (tx, rx) = crossbeam::channel::bounded(1);
    let watch = gone.clone();
    std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            let mut stdin = std::io::stdin().lock();
            let _ = tx.send(read_frame(&mut stdin));
            // Then block until the orchestrator closes the pipe (or dies).
            let mut sink = [0u8; 64];
            loop {
                match stdin.read(&mut sink) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
            }
            watch.0.store(true, Ordering::Relaxed);
        })
        .map_err(|e| ControlError::Receive(format!("cannot start the control thread: {e}")))?;
    match rx.recv_timeout(deadline) {
        Ok(Ok(init)) => Ok((init, gone)),
        Ok(Err(why)) => Err(ControlError::Receive(format!("{}: {why}", hand_started()))),
        Err(_) => Err(hand_started()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_round_trips_and_rejects_garbage() {
        let init = ChildInit {
            run_id: "abcd1234".into(),
            role: ChildRole::Agent { id: 3 },
            plan: Some(crate::tests::small_plan()),
            start_tick: 0,
            grant_window: 512,
            wait: WaitStrategy::Hybrid {
                spin: std::time::Duration::from_micros(2),
                yield_for: std::time::Duration::from_micros(50),
            },
            cpu: Some(0),
        };
        let mut buf = Vec::new();
        send_init(&mut buf, &init).expect("encode");
        let back = read_frame(&mut buf.as_slice()).expect("decode");
        assert_eq!(back, init);
        assert!(read_frame(&mut &b"garbage!garbage!garbage"[..]).is_err());
        let mut truncated = buf.clone();
        truncated.truncate(buf.len() / 2);
        assert!(read_frame(&mut truncated.as_slice()).is_err());
    }
}
