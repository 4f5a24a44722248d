//! The channel phase: steps 2 and 4 of a tick (docs/design.md §3).

use shoal_channel::{ChannelConfig, ChannelCore, ChannelError, addressed_to};
use shoal_protocol::{Delivery, Event, FaultSchedule, ScheduledFault, StateSample};

use super::Admission;
use super::roll_call::RollCall;

/// The channel's side of a tick: at its start the topology switch, the fault windows and the
/// delivery of every copy whose arrival is ≤ t_k (step 2); then the collection of the tick's
/// samples from the graph nodes whose agent runs at k, and their enqueueing (step 4). Owns the
/// [`ChannelCore`], the run's fault schedule (who is alive, and the live faults added to it) and
/// the tick's buffers: its deliveries, its events and its samples.
///
/// Per tick: [`ChannelPhase::deliver`], then [`ChannelPhase::admit`] (or
/// [`ChannelPhase::push`]) for each sample, then [`ChannelPhase::send`]. Nothing allocates after
/// warm-up.
#[derive(Debug, Clone)]
pub struct ChannelPhase {
    core: ChannelCore,
    schedule: FaultSchedule,
    /// The graph nodes, ascending id (the senders; every one but the leader also receives).
    nodes: RollCall,
    events: Vec<Event>,
    deliveries: Vec<Delivery>,
    samples: Vec<StateSample>,
}

impl ChannelPhase {
    /// The channel of `cfg` before tick 0; `cfg.faults` is the run's schedule (its link faults
    /// act on the channel, its agent crashes and restarts say who sends and receives).
    pub fn new(cfg: ChannelConfig) -> Result<Self, ChannelError> {
        let schedule = cfg.faults.clone();
        let mut ids: Vec<u32> = cfg.nodes.iter().map(|n| n.id).collect();
        ids.sort_unstable();
        let senders = ids.len();
        let core = ChannelCore::new(cfg)?;
        Ok(Self {
            core,
            nodes: RollCall::new(ids),
            schedule,
            events: Vec::with_capacity(1024),
            deliveries: Vec::with_capacity(1024),
            samples: Vec::with_capacity(senders),
        })
    }

    /// The core, for its counters, its digest and its links.
    pub fn core(&self) -> &ChannelCore {
        &self.core
    }

    /// The channel digest of every delivery and loss so far.
    pub fn digest(&self) -> [u8; 32] {
        self.core.digest()
    }

    /// A fault injected into the running simulation (starting at the next tick or later): a
    /// link fault acts on the channel, an agent crash or restart changes who sends and
    /// receives. On an error nothing changes.
    pub fn add_fault(&mut self, fault: ScheduledFault) -> Result<(), ChannelError> {
        self.core.add_fault(fault)?;
        self.nodes.note_fault(&fault);
        self.schedule.faults.push(fault);
        Ok(())
    }

    /// Step 2 at tick k (k = 0, 1, … in order): the events of the tick restart, the core begins
    /// the tick (topology switch, fault windows) and delivers every copy with arrival ≤ t_k; the
    /// collection of the tick's samples starts, expecting every graph node whose agent runs at
    /// k. Samples already [`pushed`](ChannelPhase::push) are kept for this tick's send.
    pub fn deliver(&mut self, k: u64) {
        self.events.clear();
        self.core.begin_tick(k, &mut self.events);
        self.deliveries.clear();
        self.core.deliver(k, &mut self.deliveries, &mut self.events);
        self.nodes.begin(&self.schedule, k);
    }

    /// The copies delivered at the tick, grouped by receiver (ascending id).
    pub fn deliveries(&self) -> &[Delivery] {
        &self.deliveries
    }

    /// The same, for a driver that measures reordering them (the channel bench sorts them by
    /// receiver, which leaves them as they are); [`ChannelPhase::addressed_to`] needs them
    /// grouped by receiver.
    pub fn deliveries_mut(&mut self) -> &mut [Delivery] {
        &mut self.deliveries
    }

    /// The copies delivered to node `id` at the tick.
    #[inline]
    pub fn addressed_to(&self, id: u32) -> &[Delivery] {
        addressed_to(&self.deliveries, id)
    }

    /// Whether node `id` is a graph node whose agent runs at the tick (a receiver that is down
    /// gets no deliveries: the core drops its copies).
    #[inline]
    pub fn alive(&self, id: u32) -> bool {
        self.index(id).is_some_and(|i| self.nodes.expected(i))
    }

    fn index(&self, id: u32) -> Option<usize> {
        self.nodes.ids().binary_search(&id).ok()
    }

    /// The sample message of node `sender` for tick `tick` (`sample`: what it triggered, if
    /// anything): counted and its sample kept for the send if it is for the tick delivered last,
    /// the sender is a graph node expected at the tick and was not heard from yet.
    #[inline]
    pub fn admit(&mut self, sender: u32, tick: u64, sample: Option<&StateSample>) -> Admission {
        let i = self.index(sender);
        let a = self.nodes.admit(i, tick);
        if a == Admission::Admitted
            && let Some(s) = sample
        {
            self.samples.push(*s);
        }
        a
    }

    /// A sample for the coming send without the collection's bookkeeping, for a driver that
    /// makes the samples itself (the channel bench); it may come before
    /// [`ChannelPhase::deliver`] of its tick.
    #[inline]
    pub fn push(&mut self, sample: StateSample) {
        self.samples.push(sample);
    }

    /// Expected graph nodes not heard from yet at the tick.
    #[inline]
    pub fn missing(&self) -> usize {
        self.nodes.missing()
    }

    /// The expected graph nodes not heard from yet, ascending id.
    pub fn lacking(&self) -> impl Iterator<Item = u32> + '_ {
        self.nodes.lacking()
    }

    /// Step 4: enqueue the tick's samples (senders in ascending id whatever the order they came
    /// in); the tick's events are complete. The samples are gone after it.
    pub fn send(&mut self) {
        let k = self.nodes.tick();
        self.core.send(k, &self.samples, &mut self.events);
        self.samples.clear();
    }

    /// The events of the tick so far (all of them after [`ChannelPhase::send`]).
    pub fn events(&self) -> &[Event] {
        &self.events
    }
}
