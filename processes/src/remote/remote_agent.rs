//! `shoal agent --join RUN_ID --vehicle NAME --connect ENDPOINT`: the built-in agent of one
//! external vehicle, on a host that shares nothing with the run but a zenoh endpoint. It joins
//! through the run's bridge (the same `JoinRequest` and `JoinReply` as over iceoryx2), then
//! answers every tick's inputs with the step of the agent the reply describes.

use crate::agent_wire::JoinCodec;
use std::time::{Duration, Instant};

use shoal_agents::AgentSpec;
use shoal_transport::join::{JOIN_ACCEPTED, JoinReply, JoinRequest};
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zerocopy::{FromBytes, IntoBytes};

use super::{
    BRIDGE_ALIVE, JOIN_KEY, POLL, Side, agent_alive_key, command_key, key, open_session, tick_key,
    wire, zerr,
};
use crate::access::{Credential, vehicle_of};

/// How long the agent tries to reach the endpoint.
const CONNECT_PATIENCE: Duration = Duration::from_secs(10);
/// How long the join waits for the bridge's answer (the bridge itself waits up to 30 s for the
/// run's).
const JOIN_PATIENCE: Duration = Duration::from_secs(40);
/// After its last tick the agent stays until the run's bridge goes, at most this long, so that
/// its last command is not lost with its session.
const LINGER: Duration = Duration::from_secs(10);

/// Join with `secret` (`vehicle-<id>:<password>`, as the run printed it). Returns the exit
/// code: 0 done, 2 no such run at the endpoint, a bad secret, or refused, 3 failed.
pub fn main(run_id: &str, vehicle: &str, connect: &str, secret: &str, version: u32) -> u8 {
    match drive(run_id, vehicle, connect, secret, version) {
        Ok(()) => 0,
        Err((code, e)) => {
            eprintln!("error: {vehicle}: {e}");
            code
        }
    }
}

/// Why the agent stopped: its exit code and the one-line reason.
type Failure = (u8, String);

fn drive(
    run_id: &str,
    vehicle: &str,
    connect: &str,
    secret: &str,
    version: u32,
) -> Result<(), Failure> {
    let credential = Credential::parse(secret).map_err(|e| (2, format!("--secret {e}")))?;
    let Some(seat) = vehicle_of(&credential.user) else {
        return Err((
            2,
            format!(
                "--secret: {} is no vehicle's user (the run prints a vehicle-<id> secret for each external vehicle)",
                credential.user
            ),
        ));
    };
    let session = connect_session(connect, &credential)?;
    let reply = join(&session, run_id, seat, vehicle, connect, version)?;
    let spec = AgentSpec::from_join(&reply).map_err(|e| (3, format!("the join reply: {e}")))?;
    eprintln!("{vehicle}: {} (over zenoh, {connect})", reply.message());
    serve(&session, run_id, &reply, &spec)
}

/// A zenoh session at `connect`, retried for a while: a run that was just started opens its
/// bridge a moment after it prints its id.
fn connect_session(connect: &str, credential: &Credential) -> Result<zenoh::Session, Failure> {
    let until = Instant::now() + CONNECT_PATIENCE;
    loop {
        match open_session(&Side::Connect {
            endpoint: connect,
            credential,
        }) {
            Ok(s) => return Ok(s),
            // Not faster: the bridge logs every session it refuses.
            Err(_) if Instant::now() < until => std::thread::sleep(Duration::from_millis(500)),
            Err(e) => {
                return Err((
                    2,
                    format!(
                        "no session at {connect} within {:.0} s: nothing listens there, or it refused the secret ({e})",
                        CONNECT_PATIENCE.as_secs_f64()
                    ),
                ));
            }
        }
    }
}

/// Ask the run, through its bridge, for vehicle seat `seat`; its reply if it accepted.
fn join(
    session: &zenoh::Session,
    run_id: &str,
    seat: u32,
    vehicle: &str,
    connect: &str,
    version: u32,
) -> Result<JoinReply, Failure> {
    let request = JoinRequest::new(version, std::process::id(), 0, vehicle);
    let replies = session
        .get(key(run_id, &format!("{JOIN_KEY}/{seat}")))
        .payload(request.as_bytes().to_vec())
        .timeout(JOIN_PATIENCE)
        .wait()
        .map_err(|e| fail(zerr("sending the join")(e)))?;
    let Ok(answer) = replies.recv() else {
        return Err((
            2,
            format!(
                "no run {run_id} answers at {connect} (is it running with --listen {connect}?)"
            ),
        ));
    };
    let sample = answer
        .into_result()
        .map_err(|e| (3, format!("the join failed: {e:?}")))?;
    let bytes = sample.payload().to_bytes();
    let reply = JoinReply::read_from_bytes(&bytes).map_err(|_| {
        (
            3,
            format!(
                "the join reply has {} bytes, not {}",
                bytes.len(),
                size_of::<JoinReply>()
            ),
        )
    })?;
    if reply.status != JOIN_ACCEPTED {
        return Err((2, format!("the run refused the join: {}", reply.message())));
    }
    Ok(reply)
}

/// Answer every tick from the join's start to the run's end with the agent's step, then stay
/// until the bridge goes (at most LINGER).
fn serve(
    session: &zenoh::Session,
    run_id: &str,
    reply: &JoinReply,
    spec: &AgentSpec,
) -> Result<(), Failure> {
    let id = spec.id();
    let mut agent = spec.build();
    let ticks = session
        .declare_subscriber(tick_key(run_id, id))
        .wait()
        .map_err(|e| fail(zerr("declaring the tick subscriber")(e)))?;
    let commands = session
        .declare_publisher(command_key(run_id, id))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| fail(zerr("declaring the command publisher")(e)))?;
    let bridge = session
        .liveliness()
        .declare_subscriber(key(run_id, BRIDGE_ALIVE))
        .history(true)
        .wait()
        .map_err(|e| fail(zerr("watching the run's bridge")(e)))?;
    // Declared last: the bridge starts the ticks once it sees it, and our subscriber is up.
    let _alive = session
        .liveliness()
        .declare_token(agent_alive_key(run_id, id))
        .wait()
        .map_err(|e| fail(zerr("declaring the agent's liveliness")(e)))?;

    let bridge_gone = || {
        let mut gone = false;
        while let Ok(Some(s)) = bridge.try_recv() {
            gone = s.kind() == SampleKind::Delete;
        }
        gone
    };
    let mut next = reply.start_tick;
    while next < reply.ticks {
        match ticks.recv_timeout(POLL) {
            Ok(Some(sample)) => {
                let (k, own, inbox) =
                    wire::decode_in(&sample.payload().to_bytes()).map_err(|e| (3, e))?;
                let t0 = Instant::now();
                let out = agent
                    .step(k, own.as_ref(), &inbox)
                    .map_err(|e| (3, e.to_string()))?;
                let compute_ns = t0.elapsed().as_nanos().min(u32::MAX as u128) as u32;
                commands
                    .put(wire::encode_out(k, id, compute_ns, &out))
                    .wait()
                    .map_err(|e| fail(zerr("sending a command")(e)))?;
                next = k + 1;
            }
            Ok(None) => {
                if bridge_gone() {
                    return Err((3, format!("the run's bridge left at tick {next}")));
                }
            }
            Err(e) => return Err(fail(zerr("receiving a tick")(e))),
        }
    }
    let until = Instant::now() + LINGER;
    while Instant::now() < until && !bridge_gone() {
        std::thread::sleep(POLL);
    }
    Ok(())
}

/// A zenoh call that failed: the run cannot go on (exit 3).
fn fail(e: super::ZenohError) -> Failure {
    (3, e.to_string())
}
