//! The channel process: a thin shell around the channel core. Per tick k it publishes to every
//! live receiver the copies that arrive by t_k, waits for every live graph agent's sample message
//! of tick k, enqueues the samples and publishes the tick's events for the recorder.

use std::time::Duration;

use iceoryx2::prelude::Node;
use shoal_channel::{ChannelConfig, ChannelCore, ChannelError, addressed_to};
use shoal_protocol::{Delivery, Event, StateSample};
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
    let mut schedule = cfg.faults.clone();
    let graph = layout.graph.clone();
    let max_copies = graph.len().max(1) * 4;
    let mut core = ChannelCore::new(cfg)?;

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

    let mut events: Vec<Event> = Vec::with_capacity(1024);
    let mut deliveries: Vec<Delivery> = Vec::with_capacity(1024);
    let mut samples_buf: Vec<StateSample> = Vec::with_capacity(graph.len());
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
                core.add_fault(f)?;
                schedule.faults.push(f);
            }
        }
        events.clear();
        core.begin_tick(k, &mut events);
        deliveries.clear();
        core.deliver(k, &mut deliveries, &mut events);
        for (id, _, publisher, waker) in receivers.iter_mut() {
            if !schedule.agent_alive(*id, k) {
                continue;
            }
            ipc::send_slice(publisher, k, addressed_to(&deliveries, *id), "deliveries")?;
            waker.wake(k)?;
        }

        let expected: Vec<u32> = graph
            .iter()
            .copied()
            .filter(|&id| schedule.agent_alive(id, k))
            .collect();
        let mut done: Vec<u32> = Vec::with_capacity(expected.len());
        samples_buf.clear();
        for m in std::mem::take(&mut ahead) {
            take(m, k, &expected, &mut done, &mut samples_buf, &mut ahead);
        }
        if done.len() < expected.len() {
            let result = waiter.wait(k, "samples", deadline, abandoned, || {
                while let Some(m) = samples_sub
                    .receive()
                    .map_err(|e| IpcError::new("samples", e))?
                {
                    take(*m, k, &expected, &mut done, &mut samples_buf, &mut ahead);
                }
                Ok(done.len() >= expected.len())
            });
            if let Err(WaitError::Deadline { tick, secs, .. }) = result {
                let lacking: Vec<String> = expected
                    .iter()
                    .filter(|id| !done.contains(id))
                    .map(|id| id.to_string())
                    .collect();
                let what = format!("sample message from agent {}", lacking.join(", agent "));
                return Err(WaitError::Deadline { what, tick, secs }.into());
            }
            result?;
        }
        core.send(k, &samples_buf, &mut events);
        ipc::send_slice(&events_pub, k, &events, "channel events")?;
    }
    hello.done(waiter.rescued(), core.digest())?;
    waiter.linger(ticks, abandoned);
    Ok(())
}

/// Account one sample message for the tick being collected.
fn take(
    m: SampleMsg,
    k: u64,
    expected: &[u32],
    done: &mut Vec<u32>,
    samples: &mut Vec<StateSample>,
    ahead: &mut Vec<SampleMsg>,
) {
    if m.tick > k {
        ahead.push(m);
        return;
    }
    // Older messages are a crashed agent's leftovers.
    if m.tick < k || !expected.contains(&m.sender) || done.contains(&m.sender) {
        return;
    }
    done.push(m.sender);
    if m.triggered != 0 {
        samples.push(m.sample);
    }
}
