//! The channel process: a thin shell around the channel phase ([`ChannelPhase`] codes the
//! tick). Per tick k it publishes to every live receiver the copies that arrive by t_k, waits for
//! every live graph agent's sample message of tick k, enqueues the samples and publishes the
//! tick's events for the recorder.

use std::time::Duration;

use iceoryx2::prelude::Node;
use shoal_channel::{ChannelConfig, ChannelError};
use shoal_engine::phases::{Admission, ChannelPhase};
use shoal_protocol::{Delivery, Event};
use shoal_transport::lockstep::{Grant, SampleMsg};
use shoal_transport::names;

use shoal_transport::ipc::{self, IpcError, Parker, RunLayout, Svc, WaitError, Waker};
use shoal_transport::wait::WaitStrategy;

/// Everything the channel process is started with.
#[derive(Debug, Clone)]
pub(crate) struct ChannelNodeArgs {
    /// The channel core's configuration (graph, delays, scripted link faults).
    pub(crate) cfg: ChannelConfig,
    /// Who is in the run: the graph agents it collects samples from, the receivers it delivers to.
    pub(crate) layout: RunLayout,
    /// K: ticks 0..K−1 are stepped.
    pub(crate) ticks: u64,
    /// Deadline of every wait once the run is going.
    pub(crate) deadline: Duration,
    /// Deadline of the first wait, which covers the start-up of every other process.
    pub(crate) startup_deadline: Duration,
    /// How its waits spin, yield and park.
    pub(crate) wait: WaitStrategy,
}

/// Why the channel process failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ChannelNodeError {
    #[error(transparent)]
    Channel(#[from] ChannelError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// Run the channel for ticks 0..K−1.
pub(crate) fn run(
    node: &Node<Svc>,
    args: ChannelNodeArgs,
    abandoned: &dyn Fn() -> bool,
) -> Result<(), ChannelNodeError> {
    let ChannelNodeArgs {
        cfg,
        layout,
        ticks,
        deadline,
        startup_deadline,
        wait,
    } = args;
    let max_copies = layout.graph.len().max(1) * 4;
    let mut phase = ChannelPhase::new(cfg)?;

    let clock = ipc::open_pubsub::<Grant>(node, names::CLOCK)?;
    let clock_sub = ipc::subscriber(&clock, "clock subscriber")?;
    let samples = ipc::open_pubsub::<SampleMsg>(node, names::SAMPLES)?;
    let samples_sub = ipc::subscriber(&samples, "samples subscriber")?;
    let mut receivers = Vec::with_capacity(layout.receivers.len());
    for &id in &layout.receivers {
        let svc = ipc::open_ticked::<Delivery>(node, &names::deliveries(id))?;
        let publisher = ipc::slice_publisher(&svc, max_copies, "deliveries publisher")?;
        let waker = Waker::open(node, &names::agent(id))?;
        receivers.push((id, svc, publisher, waker));
    }
    let events_svc = ipc::open_ticked::<Event>(node, names::CHANNEL_EVENTS)?;
    let events_pub = ipc::slice_publisher(&events_svc, max_copies * 4, "channel events publisher")?;
    let mut live = ipc::LiveFaultInbox::open(node)?;
    let mut announced = 0u64;
    let mut waiter = Parker::open(node, names::CHANNEL, wait)?;
    let hello = ipc::announce(node, shoal_transport::lockstep::READY_CHANNEL, 0)?;

    // Nothing is published before the orchestrator's first grant: by then every child has opened
    // its ports, so no delivery goes to a subscriber that does not exist yet.
    waiter.wait(
        0,
        "first grant from the orchestrator",
        startup_deadline,
        abandoned,
        || {
            Ok(clock_sub
                .receive()
                .map_err(|e| IpcError::new("clock", e))?
                .is_some())
        },
    )?;

    // Sample messages that arrived for a later tick than the one being collected.
    let mut ahead: Vec<SampleMsg> = Vec::new();
    for k in 0..ticks {
        // Live faults start at least one tick after the grant that announced them, and that
        // grant happened before the samples of the tick just finished: read them all now.
        while let Some(g) = clock_sub.receive().map_err(|e| IpcError::new("clock", e))? {
            announced = announced.max(g.live_faults);
        }
        if live.received() < announced {
            for f in live.catch_up(announced, deadline)? {
                phase.add_fault(f)?;
            }
        }
        phase.deliver(k);
        for (id, _, publisher, waker) in receivers.iter_mut() {
            if !phase.alive(*id) {
                continue;
            }
            ipc::send_slice(publisher, k, phase.addressed_to(*id), "deliveries")?;
            waker.wake(k)?;
        }

        for m in std::mem::take(&mut ahead) {
            take(&mut phase, m, &mut ahead);
        }
        if phase.missing() > 0 {
            let result = waiter.wait(k, "samples", deadline, abandoned, || {
                while let Some(m) = samples_sub
                    .receive()
                    .map_err(|e| IpcError::new("samples", e))?
                {
                    take(&mut phase, *m, &mut ahead);
                }
                Ok(phase.missing() == 0)
            });
            if let Err(WaitError::Deadline { tick, secs, .. }) = result {
                let lacking: Vec<String> = phase.lacking().map(|id| id.to_string()).collect();
                let what = format!("sample message from agent {}", lacking.join(", agent "));
                return Err(WaitError::Deadline { what, tick, secs }.into());
            }
            result?;
        }
        phase.send();
        ipc::send_slice(&events_pub, k, phase.events(), "channel events")?;
    }
    hello.done(waiter.rescued(), phase.digest())?;
    waiter.linger(ticks, abandoned);
    Ok(())
}

/// Hand one sample message to the phase collecting its tick; keep it if it is for a later tick
/// (older messages and repeats are a crashed agent's leftovers).
fn take(phase: &mut ChannelPhase, m: SampleMsg, ahead: &mut Vec<SampleMsg>) {
    let sample = (m.triggered != 0).then_some(&m.sample);
    if phase.admit(m.sender, m.tick, sample) == Admission::Early {
        ahead.push(m);
    }
}
