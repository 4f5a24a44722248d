//! The channel core (docs/design.md §4.9, §3): per-link FIFO delay queues,
//! topology switching with the Assumption 1 redraw, link faults and loss (docs/scenario.md).
//!
//! Sans-IO: every call is handed the tick; the core never reads a clock or a socket, and all
//! randomness comes from the seeded per-purpose, per-link streams of [`shoal_protocol::rng`]. After
//! warm-up (queues and scratch at their working size) no call allocates.
//!
//! Per tick k the engine calls, in this order: [`ChannelCore::begin_tick`] (topology switch,
//! fault windows, delays at t_k), [`ChannelCore::deliver`] (copies with arrival_t ≤ t_k), then –
//! after the agents ran – [`ChannelCore::send`] with the samples stamped t_k.
//!
//! Decisions where the paper is silent (docs/design.md §4.9 has the model):
//! - The link state matters when a copy is sent. A copy already in flight when its link goes
//!   down is still delivered (with switching every tick and acoustic delays of ~100 ticks nothing
//!   would arrive otherwise); one sent while the link is down is lost.
//! - Before the first switch no link has been drawn up, so a first switch that fails Assumption 1
//!   keeps an all-down drawn state.
//! - The Assumption 1 check sees the effective topology (forced states of `link_down` /
//!   `link_up` applied to the draw). If no draw passes, the previous drawn state is kept (forced
//!   states still apply) and a violation is counted. When a link fault starts or ends between two
//!   switches the effective topology is checked too and a violation counted if it breaks
//!   Assumption 1 (no redraw: switches happen only at their instants).
//! - With p_link ∈ {0, 1} a draw is deterministic, so a rejected draw is not repeated (99 identical
//!   repeats could not pass): one redraw, then the violation.
//! - Without `enforce_spanning_tree` there is one draw per switch and no redraw or violation.
//! - Overlapping faults on a link: delay spikes add up; loss faults combine as independent losses,
//!   p = 1 − Π(1 − p_i), with one draw per copy.
//! - `Loss` events carry node = the receiver, like `Delivery` events.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use shoal_protocol::event::{DETAIL_LEN, Event, EventKind};
use shoal_protocol::rng::{ChaCha8Rng, Purpose, Rng, RngExt, stream};
use shoal_protocol::schedule::{FaultAction, FaultSchedule, LinkSelector, ScheduledFault};
use shoal_protocol::time::tick_time;
use shoal_protocol::wire::{Delivery, StateSample};

use crate::delay::DelayProcess;
use crate::digest::{ChannelDigest, LossReason};
use crate::error::ChannelError;
use crate::topology::{BaseGraph, ChannelNode, LinkClass, LinkEnds, Reachability};

/// At most this many draws per switch with `enforce_spanning_tree` (docs/design.md §4.9).
pub(crate) const MAX_DRAWS: u32 = 100;

/// Everything the channel needs, resolved from the scenario. Crosses to the channel process
/// with bincode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelConfig {
    /// Tick length, s.
    pub dt: f64,
    /// Scenario seed; every stream is derived from it.
    pub seed: u64,
    /// Graph nodes: the leader (id 0) and every closed-loop follower.
    pub nodes: Vec<ChannelNode>,
    /// Directed base graph `(from, to)`; `None` = fully connected. Never an edge into 0.
    pub edges: Option<Vec<(u32, u32)>>,
    /// Probability that a directed link is up at a switch.
    pub p_link: f64,
    /// Ticks between topology switches (≥ 1); a switch at every k with k % switch_every == 0.
    pub switch_every: u64,
    /// Redraw until C = L + B is nonsingular (Assumption 1), at most 100 draws per switch.
    pub enforce_spanning_tree: bool,
    /// Delay range of radio links (both ends on the surface), s.
    pub radio_s: [f64; 2],
    /// Delay range of acoustic links (any end underwater), s.
    pub acoustic_s: [f64; 2],
    /// Bound on |dτ/dt| of every link delay, in [0, 1).
    pub max_rate: f64,
    /// Link faults and agent crash/restart (receivers that are down) are used; the rest ignored.
    pub faults: FaultSchedule,
}

/// What the channel counted, for the channel bench and the tests. The recorder derives the
/// `communication` metrics from the events instead (docs/design.md §7).
/// Invariant: `copies == deliveries + lost + queued()`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ChannelCounters {
    /// Samples handed to `send` by graph nodes.
    pub samples: u64,
    /// Directed copies made (one per base-graph link out of the sender per sample).
    pub copies: u64,
    /// Copies handed to their receiver.
    pub deliveries: u64,
    /// lost = lost_link_down + lost_random + lost_receiver_down.
    pub(crate) lost: u64,
    /// Copies sent while their link was down.
    pub(crate) lost_link_down: u64,
    /// Copies dropped by a loss fault's draw.
    pub(crate) lost_random: u64,
    /// Copies that arrived while their receiver's agent was down.
    pub(crate) lost_receiver_down: u64,
    /// Switch instants.
    pub topology_switches: u64,
    /// Draws rejected by the Assumption 1 check.
    pub topology_redraws: u64,
    /// Switches where no draw passed, plus fault changes between switches that broke Assumption 1.
    pub assumption1_violations: u64,
    /// `(node id, samples sent)` for every graph node, ascending id.
    pub(crate) sent_by_sender: Vec<(u32, u64)>,
    /// `(node id, copies lost)` for every graph node by sender, ascending id.
    pub(crate) lost_by_sender: Vec<(u32, u64)>,
}

/// A copy in flight on one link: its arrival and the slab slot of its sample. 16 bytes, so a
/// sample fanned out to many links is stored once, not once per copy.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    arrival_t: f64,
    slot: u32,
}

/// Samples with copies in flight, reference-counted by their copies. Slots are recycled, so
/// once it has grown to the peak number of samples in flight it never allocates.
#[derive(Debug, Clone, Default)]
struct SampleSlab {
    samples: Vec<StateSample>,
    refs: Vec<u32>,
    free: Vec<u32>,
}

impl SampleSlab {
    /// Store `s` with no copies yet.
    fn insert(&mut self, s: StateSample) -> u32 {
        match self.free.pop() {
            Some(slot) => {
                self.samples[slot as usize] = s;
                slot
            }
            None => {
                self.samples.push(s);
                self.refs.push(0);
                (self.samples.len() - 1) as u32
            }
        }
    }

    fn get(&self, slot: u32) -> &StateSample {
        &self.samples[slot as usize]
    }

    fn retain(&mut self, slot: u32) {
        self.refs[slot as usize] += 1;
    }

    /// One copy left the channel; the slot is recycled with the last one.
    fn release(&mut self, slot: u32) {
        let r = &mut self.refs[slot as usize];
        *r -= 1;
        if *r == 0 {
            self.free.push(slot);
        }
    }
}

/// Per-link state; the index is the base graph's link index.
#[derive(Debug, Clone)]
struct LinkState {
    delay: DelayProcess,
    queue: VecDeque<InFlight>,
    /// Latest arrival ever enqueued (FIFO: the next one is never earlier).
    last_arrival: f64,
    /// Sum of the active delay spikes, s.
    extra_s: f64,
    /// Combined probability of the active loss faults; `None` when none applies (no draw).
    loss_p: Option<f64>,
    /// The link's `Purpose::Loss` stream, created the first time a loss fault applies (boxed:
    /// most links never need one, and the per-link state stays small for the delivery scan).
    loss_rng: Option<Box<ChaCha8Rng>>,
}

/// The channel state machine (docs/design.md §4.9).
#[derive(Debug, Clone)]
pub struct ChannelCore {
    dt: f64,
    seed: u64,
    graph: BaseGraph,
    switch_every: u64,
    enforce: bool,
    /// `Some(state)` when p_link ∈ {0, 1}: every draw gives that state and uses no randomness.
    p_fixed: Option<bool>,
    /// A link is up when a u32 draw is below this (p_link·2³²).
    p_threshold: u64,
    faults: FaultSchedule,
    has_agent_faults: bool,
    topo_rng: ChaCha8Rng,

    links: Vec<LinkState>,
    slab: SampleSlab,
    /// Arrival of each link's queue head, +∞ when empty (a flat array the delivery scan reads).
    head: Vec<f64>,
    /// Last accepted draw.
    drawn: Vec<bool>,
    /// Draw under test (scratch, swapped into `drawn` when accepted).
    candidate: Vec<bool>,
    /// Forced state from active link_down / link_up faults.
    forced: Vec<Option<bool>>,
    forced_scratch: Vec<Option<bool>>,
    /// Effective state: forced, else drawn.
    up: Vec<bool>,
    /// Whether each node's agent runs at the current tick (receivers that are down drop copies).
    alive: Vec<bool>,
    reach: Reachability,
    /// Scratch: sample indices in processing order.
    order: Vec<usize>,

    /// The tick begun last, `None` before the first `begin_tick`.
    tick: Option<u64>,
    t: f64,
    /// Earliest tick after the current one at which a fault window opens or closes.
    next_change: u64,
    faults_dirty: bool,
    queued: usize,
    counters: ChannelCounters,
    digest: ChannelDigest,
}

impl ChannelCore {
    /// Validate `cfg` and build the core; nothing happens until `begin_tick(0)`.
    pub fn new(cfg: ChannelConfig) -> Result<Self, ChannelError> {
        if !(cfg.dt.is_finite() && cfg.dt > 0.0) {
            return Err(ChannelError::BadDt(cfg.dt));
        }
        if !(0.0..=1.0).contains(&cfg.p_link) {
            return Err(ChannelError::BadProbability(cfg.p_link));
        }
        if cfg.switch_every == 0 {
            return Err(ChannelError::ZeroSwitchEvery);
        }
        for (class, [lo, hi]) in [("radio", cfg.radio_s), ("acoustic", cfg.acoustic_s)] {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
                return Err(ChannelError::BadDelayRange { class, lo, hi });
            }
        }
        if !(cfg.max_rate.is_finite() && (0.0..1.0).contains(&cfg.max_rate)) {
            return Err(ChannelError::BadMaxRate(cfg.max_rate));
        }
        let graph = BaseGraph::new(&cfg.nodes, cfg.edges.as_deref())?;
        let mut reach = Reachability::default();
        if cfg.enforce_spanning_tree {
            let unreachable = reach.unreachable_followers(&graph, |_| true);
            if unreachable > 0 {
                return Err(ChannelError::BaseGraphNotSpanning { unreachable });
            }
        }
        for f in &cfg.faults.faults {
            validate_fault(&graph, f)?;
        }

        let links: Vec<LinkState> = graph
            .links()
            .iter()
            .map(|e| {
                let [lo, hi] = match e.class {
                    LinkClass::Radio => cfg.radio_s,
                    LinkClass::Acoustic => cfg.acoustic_s,
                };
                let rng = stream(
                    cfg.seed,
                    Purpose::Delay {
                        from: e.from,
                        to: e.to,
                    },
                );
                LinkState {
                    delay: DelayProcess::new(lo, hi, cfg.max_rate, cfg.dt, rng),
                    queue: VecDeque::new(),
                    last_arrival: f64::NEG_INFINITY,
                    extra_s: 0.0,
                    loss_p: None,
                    loss_rng: None,
                }
            })
            .collect();
        let n_links = links.len();
        let n_nodes = graph.node_count();
        let p_fixed = if cfg.p_link == 0.0 {
            Some(false)
        } else if cfg.p_link == 1.0 {
            Some(true)
        } else {
            None
        };
        let counters = ChannelCounters {
            sent_by_sender: graph.ids().iter().map(|&id| (id, 0)).collect(),
            lost_by_sender: graph.ids().iter().map(|&id| (id, 0)).collect(),
            ..ChannelCounters::default()
        };
        let has_agent_faults = cfg.faults.faults.iter().any(|f| is_agent_fault(&f.action));
        Ok(Self {
            dt: cfg.dt,
            seed: cfg.seed,
            switch_every: cfg.switch_every,
            enforce: cfg.enforce_spanning_tree,
            p_fixed,
            p_threshold: (cfg.p_link * 4_294_967_296.0) as u64,
            faults: cfg.faults,
            has_agent_faults,
            topo_rng: stream(cfg.seed, Purpose::Topology),
            links,
            slab: SampleSlab::default(),
            head: vec![f64::INFINITY; n_links],
            drawn: vec![false; n_links],
            candidate: vec![false; n_links],
            forced: vec![None; n_links],
            forced_scratch: vec![None; n_links],
            up: vec![false; n_links],
            alive: vec![true; n_nodes],
            reach,
            order: Vec::new(),
            tick: None,
            t: 0.0,
            next_change: 0,
            faults_dirty: true,
            queued: 0,
            counters,
            digest: ChannelDigest::default(),
            graph,
        })
    }

    /// Start of tick k (k = 0, 1, 2, … in order, before `deliver(k)` and `send(k)`): fault
    /// windows at k, the topology switch if k % switch_every == 0. Link delays at t_k are
    /// evaluated lazily, when a copy is sent.
    pub fn begin_tick(&mut self, k: u64, events: &mut Vec<Event>) {
        debug_assert!(self.tick.is_none_or(|p| k > p), "ticks must increase");
        self.tick = Some(k);
        self.t = tick_time(k, self.dt);
        let forced_changed = if self.faults_dirty || k >= self.next_change {
            self.apply_faults(k)
        } else {
            false
        };
        if k.is_multiple_of(self.switch_every) {
            self.switch(k, events);
        } else if forced_changed {
            self.refresh_effective();
            if self.enforce {
                let up = &self.up;
                let unreachable = self.reach.unreachable_followers(&self.graph, |l| up[l]);
                if unreachable > 0 {
                    self.counters.assumption1_violations += 1;
                    events.push(
                        Event::new(k, EventKind::Violation)
                            .value(unreachable as f64)
                            .detail("forced"),
                    );
                }
            }
        }
    }

    /// Append every queued copy with arrival_t ≤ t_k, grouped by receiver (ascending id; within a
    /// receiver by sender, FIFO within a link), so that [`addressed_to`] can hand each receiver
    /// its slice. Events follow the links in ascending (from, to). A copy whose receiver's agent
    /// is down at tick k is dropped ("receiver_down").
    pub fn deliver(&mut self, k: u64, out: &mut Vec<Delivery>, events: &mut Vec<Event>) {
        debug_assert_eq!(self.tick, Some(k), "deliver(k) must follow begin_tick(k)");
        let first = out.len();
        self.deliver_by_link(k, out, events);
        // Per receiver the links come in ascending sender order and a link is FIFO, so its copies
        // come in the sender's sequence order: (to, from, seq) is the order the links produced,
        // and a total one, so the sort need not be stable (a stable sort of more than 20
        // deliveries would allocate its scratch space on the heap every tick).
        out[first..].sort_unstable_by_key(|d| (d.to, d.from, d.sample.seq));
        for d in &out[first..] {
            self.digest.delivery(k, d);
        }
    }

    fn deliver_by_link(&mut self, k: u64, out: &mut Vec<Delivery>, events: &mut Vec<Event>) {
        if self.queued == 0 {
            return;
        }
        let t = tick_time(k, self.dt);
        for l in 0..self.head.len() {
            if self.head[l] > t {
                continue;
            }
            let ends = self.graph.links()[l];
            let link = &mut self.links[l];
            while let Some(c) = link.queue.front().copied()
                && c.arrival_t <= t
            {
                link.queue.pop_front();
                self.queued -= 1;
                let s = self.slab.get(c.slot);
                if self.alive[ends.to_idx] {
                    self.counters.deliveries += 1;
                    out.push(Delivery {
                        to: ends.to,
                        from: ends.from,
                        arrival_t: c.arrival_t,
                        sample: *s,
                    });
                    events.push(
                        Event::new(k, EventKind::Delivery)
                            .node(ends.to)
                            .link(ends.from, ends.to)
                            .seq(s.seq)
                            .sent(s.t_sent)
                            .arrival(c.arrival_t),
                    );
                } else {
                    self.counters.lost_receiver_down += 1;
                    count_loss(&mut self.counters, &ends);
                    self.digest
                        .loss(k, ends.from, ends.to, s, LossReason::ReceiverDown);
                    events.push(loss_event(k, &ends, s, "receiver_down"));
                }
                self.slab.release(c.slot);
            }
            self.head[l] = link.queue.front().map_or(f64::INFINITY, |c| c.arrival_t);
        }
    }

    /// Enqueue the samples stamped t_k, senders in ascending id (then seq) whatever the order of
    /// `samples`. Per base link out of the sender: lost if the link is down ("link_down"), else
    /// lost if an active loss fault draws it ("random"), else queued with
    /// arrival_t = max(t_k + τ(t_k) + spike, previous arrival on the link). Senders that are not
    /// graph nodes (open-loop vehicles) are ignored; `t_sent` is carried, t_k is used for timing.
    pub fn send(&mut self, k: u64, samples: &[StateSample], events: &mut Vec<Event>) {
        debug_assert_eq!(self.tick, Some(k), "send(k) must follow begin_tick(k)");
        let t = tick_time(k, self.dt);
        self.order.clear();
        self.order.extend(0..samples.len());
        self.order
            .sort_unstable_by_key(|&i| (samples[i].sender, samples[i].seq));
        for oi in 0..self.order.len() {
            let s = &samples[self.order[oi]];
            let Some(ni) = self.graph.node_index(s.sender) else {
                continue;
            };
            self.counters.samples += 1;
            self.counters.sent_by_sender[ni].1 += 1;
            // Stored on the first copy that is queued; lost copies need no slot.
            let mut slot: Option<u32> = None;
            for l in self.graph.out_links(ni) {
                let ends = self.graph.links()[l];
                self.counters.copies += 1;
                if !self.up[l] {
                    self.counters.lost_link_down += 1;
                    count_loss(&mut self.counters, &ends);
                    self.digest
                        .loss(k, ends.from, ends.to, s, LossReason::LinkDown);
                    events.push(loss_event(k, &ends, s, "link_down"));
                    continue;
                }
                let link = &mut self.links[l];
                if let (Some(p), Some(rng)) = (link.loss_p, link.loss_rng.as_deref_mut())
                    && rng.random::<f64>() < p
                {
                    self.counters.lost_random += 1;
                    count_loss(&mut self.counters, &ends);
                    self.digest
                        .loss(k, ends.from, ends.to, s, LossReason::Random);
                    events.push(loss_event(k, &ends, s, "random"));
                    continue;
                }
                let arrival = (t + link.delay.at(k) + link.extra_s).max(link.last_arrival);
                link.last_arrival = arrival;
                if link.queue.is_empty() {
                    self.head[l] = arrival;
                }
                let slot = *slot.get_or_insert_with(|| self.slab.insert(*s));
                self.slab.retain(slot);
                link.queue.push_back(InFlight {
                    arrival_t: arrival,
                    slot,
                });
                self.queued += 1;
            }
        }
    }

    /// Everything counted since tick 0.
    pub fn counters(&self) -> &ChannelCounters {
        &self.counters
    }

    /// The channel digest of every delivery and loss since tick 0 (see [`crate::digest`]).
    pub fn digest(&self) -> [u8; 32] {
        self.digest.bytes()
    }

    /// Current effective state of `from → to` (false for a link not in the base graph).
    #[cfg(test)]
    fn link_is_up(&self, from: u32, to: u32) -> bool {
        self.graph.link_index(from, to).is_some_and(|l| self.up[l])
    }

    /// τ of `from → to` at the current tick (tick 0 before the first `begin_tick`), without
    /// spikes. `&mut` because delays are evaluated lazily; the value does not depend on when or
    /// how often this is called.
    #[cfg(test)]
    fn link_delay_s(&mut self, from: u32, to: u32) -> Option<f64> {
        let l = self.graph.link_index(from, to)?;
        let k = self.tick.unwrap_or(0);
        Some(self.links[l].delay.at(k))
    }

    /// Every base-graph link `(from, to, class)` in the fixed link order.
    pub fn links(&self) -> impl Iterator<Item = (u32, u32, LinkClass)> + '_ {
        self.graph.links().iter().map(|e| (e.from, e.to, e.class))
    }

    /// Live injection (`shoal inject`): the fault must start at the next tick or later and is
    /// validated like a configured one; on an error the core is unchanged.
    pub fn add_fault(&mut self, fault: ScheduledFault) -> Result<(), ChannelError> {
        let next = self.tick.map_or(0, |k| k + 1);
        if fault.start_tick < next {
            return Err(ChannelError::FaultInPast {
                index: fault.index,
                start: fault.start_tick,
                next,
            });
        }
        validate_fault(&self.graph, &fault)?;
        self.has_agent_faults |= is_agent_fault(&fault.action);
        self.faults.faults.push(fault);
        self.faults_dirty = true;
        Ok(())
    }

    /// Copies in flight.
    pub fn queued(&self) -> usize {
        self.queued
    }

    /// Recompute everything the fault windows decide at tick k. Runs only when a window opens or
    /// closes (or a fault was added), so steady-state ticks skip it. Returns whether any forced
    /// link state changed.
    fn apply_faults(&mut self, k: u64) -> bool {
        self.faults_dirty = false;
        self.forced_scratch.fill(None);
        for link in &mut self.links {
            link.extra_s = 0.0;
            link.loss_p = None;
        }
        let mut next = u64::MAX;
        for f in &self.faults.faults {
            for edge in [Some(f.start_tick), f.end_tick].into_iter().flatten() {
                if edge > k {
                    next = next.min(edge);
                }
            }
            if !f.active_at(k) {
                continue;
            }
            match f.action {
                FaultAction::LinkDown { from, to } => {
                    if let Some(l) = self.graph.link_index(from, to)
                        && self.forced_scratch[l].is_none()
                    {
                        self.forced_scratch[l] = Some(false);
                    }
                }
                FaultAction::LinkUp { from, to } => {
                    // link_up wins over link_down.
                    if let Some(l) = self.graph.link_index(from, to) {
                        self.forced_scratch[l] = Some(true);
                    }
                }
                FaultAction::DelaySpike { links, extra_s } => {
                    for (l, e) in self.graph.links().iter().enumerate() {
                        if selects(links, e) {
                            self.links[l].extra_s += extra_s;
                        }
                    }
                }
                FaultAction::Loss { links, probability } => {
                    for (l, e) in self.graph.links().iter().enumerate() {
                        if selects(links, e) {
                            let link = &mut self.links[l];
                            // Combine as independent losses: keep with Π(1 − p_i).
                            let keep = 1.0 - link.loss_p.unwrap_or(0.0);
                            link.loss_p = Some(1.0 - keep * (1.0 - probability));
                            if link.loss_rng.is_none() {
                                let purpose = Purpose::Loss {
                                    from: e.from,
                                    to: e.to,
                                };
                                link.loss_rng = Some(Box::new(stream(self.seed, purpose)));
                            }
                        }
                    }
                }
                _ => {}
            }
        }
        self.next_change = next;
        if self.has_agent_faults {
            for (i, &id) in self.graph.ids().iter().enumerate() {
                self.alive[i] = self.faults.agent_alive(id, k);
            }
        }
        let changed = self.forced_scratch != self.forced;
        std::mem::swap(&mut self.forced, &mut self.forced_scratch);
        changed
    }

    /// Topology switch at tick k (docs/design.md §4): draw every link with p_link; with
    /// `enforce_spanning_tree` redraw until Assumption 1 holds on the effective topology.
    fn switch(&mut self, k: u64, events: &mut Vec<Event>) {
        self.counters.topology_switches += 1;
        let max_draws = match (self.enforce, self.p_fixed) {
            (false, _) => 1,
            (true, Some(_)) => 1, // a deterministic draw cannot change by repeating it
            (true, None) => MAX_DRAWS,
        };
        let mut accepted = None;
        for attempt in 1..=max_draws {
            for c in self.candidate.iter_mut() {
                *c = match self.p_fixed {
                    Some(state) => state,
                    None => u64::from(self.topo_rng.next_u32()) < self.p_threshold,
                };
            }
            if !self.enforce {
                accepted = Some(attempt);
                break;
            }
            let (forced, candidate) = (&self.forced, &self.candidate);
            let unreachable = self
                .reach
                .unreachable_followers(&self.graph, |l| forced[l].unwrap_or(candidate[l]));
            if unreachable == 0 {
                accepted = Some(attempt);
                break;
            }
            self.counters.topology_redraws += 1;
            events.push(
                Event::new(k, EventKind::Redraw)
                    .value(f64::from(attempt))
                    .detail(DetailBuf::num("unreachable=", unreachable as u64).as_str()),
            );
        }
        if accepted.is_some() {
            std::mem::swap(&mut self.drawn, &mut self.candidate);
        }
        self.refresh_effective();
        if accepted.is_none() {
            self.counters.assumption1_violations += 1;
            let up = &self.up;
            let unreachable = self.reach.unreachable_followers(&self.graph, |l| up[l]);
            events.push(
                Event::new(k, EventKind::Violation)
                    .value(unreachable as f64)
                    .detail("kept_previous"),
            );
        }
        let up_links = self.up.iter().filter(|&&u| u).count();
        let attempts = accepted.unwrap_or(max_draws);
        events.push(
            Event::new(k, EventKind::Topology)
                .value(up_links as f64)
                .detail(DetailBuf::num("attempts=", u64::from(attempts)).as_str()),
        );
    }

    fn refresh_effective(&mut self) {
        for ((u, f), d) in self.up.iter_mut().zip(&self.forced).zip(&self.drawn) {
            *u = f.unwrap_or(*d);
        }
    }
}

/// The copies addressed to node `id` in deliveries grouped by receiver, as
/// [`ChannelCore::deliver`] leaves them.
pub fn addressed_to(deliveries: &[Delivery], id: u32) -> &[Delivery] {
    let lo = deliveries.partition_point(|d| d.to < id);
    let hi = deliveries.partition_point(|d| d.to <= id);
    &deliveries[lo..hi]
}

fn is_agent_fault(a: &FaultAction) -> bool {
    matches!(
        a,
        FaultAction::AgentCrash { .. } | FaultAction::AgentRestart { .. }
    )
}

/// Whether a fault's link selector covers the link `e`.
fn selects(sel: LinkSelector, e: &LinkEnds) -> bool {
    match sel {
        LinkSelector::All => true,
        LinkSelector::Radio => e.class == LinkClass::Radio,
        LinkSelector::Acoustic => e.class == LinkClass::Acoustic,
        LinkSelector::Link { from, to } => e.from == from && e.to == to,
    }
}

/// Reject link faults on links outside the base graph and out-of-range values. Other faults
/// (actuator, agent) are not the channel's to check.
fn validate_fault(g: &BaseGraph, f: &ScheduledFault) -> Result<(), ChannelError> {
    let kind = f.action.kind_name();
    let need_link = |from: u32, to: u32| match g.link_index(from, to) {
        Some(_) => Ok(()),
        None => Err(ChannelError::UnknownLink {
            index: f.index,
            kind,
            from,
            to,
        }),
    };
    let need_selector = |sel: LinkSelector| match sel {
        LinkSelector::Link { from, to } => need_link(from, to),
        _ => Ok(()),
    };
    match f.action {
        FaultAction::LinkDown { from, to } | FaultAction::LinkUp { from, to } => {
            need_link(from, to)
        }
        FaultAction::DelaySpike { links, extra_s } => {
            if !(extra_s.is_finite() && extra_s >= 0.0) {
                return Err(ChannelError::BadSpike {
                    index: f.index,
                    extra_s,
                });
            }
            need_selector(links)
        }
        FaultAction::Loss { links, probability } => {
            if !(0.0..=1.0).contains(&probability) {
                return Err(ChannelError::BadLossProbability {
                    index: f.index,
                    probability,
                });
            }
            need_selector(links)
        }
        _ => Ok(()),
    }
}

fn count_loss(c: &mut ChannelCounters, ends: &LinkEnds) {
    c.lost += 1;
    c.lost_by_sender[ends.from_idx].1 += 1;
}

fn loss_event(k: u64, ends: &LinkEnds, s: &StateSample, why: &str) -> Event {
    Event::new(k, EventKind::Loss)
        .node(ends.to)
        .link(ends.from, ends.to)
        .seq(s.seq)
        .sent(s.t_sent)
        .detail(why)
}

/// Event detail text `prefix` + decimal `n`, built on the stack (no per-tick heap allocation,
/// no formatting machinery on the per-switch path).
struct DetailBuf {
    buf: [u8; DETAIL_LEN],
    len: usize,
}

impl DetailBuf {
    fn num(prefix: &str, mut n: u64) -> Self {
        let mut b = Self {
            buf: [0; DETAIL_LEN],
            len: 0,
        };
        let p = prefix.len().min(DETAIL_LEN - 20); // u64 has at most 20 digits
        b.buf[..p].copy_from_slice(&prefix.as_bytes()[..p]);
        let mut digits = [0u8; 20];
        let mut i = digits.len();
        loop {
            i -= 1;
            digits[i] = b'0' + (n % 10) as u8;
            n /= 10;
            if n == 0 {
                break;
            }
        }
        let d = digits.len() - i;
        b.buf[p..p + d].copy_from_slice(&digits[i..]);
        b.len = p + d;
        b
    }

    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::Medium;
    use shoal_protocol::time::first_tick_at_or_after;
    use shoal_protocol::wire::LeaderEstimate;

    const DT: f64 = 0.01;

    fn paper_nodes() -> Vec<ChannelNode> {
        // Leader and USV 1, 2 on the surface; AUV 3, 4, 5 underwater.
        (0..6)
            .map(|id| ChannelNode {
                id,
                medium: if id <= 2 {
                    Medium::Surface
                } else {
                    Medium::Underwater
                },
            })
            .collect()
    }

    fn cfg(nodes: Vec<ChannelNode>) -> ChannelConfig {
        ChannelConfig {
            dt: DT,
            seed: 1,
            nodes,
            edges: None,
            p_link: 1.0,
            switch_every: 1,
            enforce_spanning_tree: false,
            radio_s: [0.1, 0.3],
            acoustic_s: [0.8, 1.2],
            max_rate: 0.5,
            faults: FaultSchedule::default(),
        }
    }

    fn fault(index: usize, start: u64, end: Option<u64>, action: FaultAction) -> ScheduledFault {
        ScheduledFault {
            index,
            at_s: tick_time(start, DT),
            until_s: end.map(|e| tick_time(e, DT)),
            start_tick: start,
            end_tick: end,
            action,
        }
    }

    fn sample(sender: u32, seq: u64, k: u64) -> StateSample {
        StateSample {
            sender,
            hold: 0,
            seq,
            t_sent: tick_time(k, DT),
            eta: [sender as f64; 6],
            eta_dot: [0.0; 6],
            leader: LeaderEstimate::NONE,
        }
    }

    /// Everything a run produced: events, and deliveries with the tick they were handed out.
    #[derive(Default)]
    struct Trace {
        events: Vec<Event>,
        deliveries: Vec<(u64, Delivery)>,
    }

    /// Drive `core` over ticks `0..ticks`; `senders(k)` says who sends at tick k (seq = k).
    /// `check(core, k)` runs after begin_tick.
    fn drive(
        core: &mut ChannelCore,
        ticks: u64,
        mut senders: impl FnMut(u64) -> Vec<u32>,
        mut check: impl FnMut(&mut ChannelCore, u64),
    ) -> Trace {
        let mut tr = Trace::default();
        let mut out = Vec::new();
        for k in 0..ticks {
            core.begin_tick(k, &mut tr.events);
            check(core, k);
            out.clear();
            core.deliver(k, &mut out, &mut tr.events);
            tr.deliveries.extend(out.iter().map(|d| (k, *d)));
            let samples: Vec<StateSample> =
                senders(k).into_iter().map(|s| sample(s, k, k)).collect();
            core.send(k, &samples, &mut tr.events);
            let c = core.counters();
            assert_eq!(
                c.copies,
                c.deliveries + c.lost + core.queued() as u64,
                "k={k}"
            );
            assert_eq!(
                c.lost,
                c.lost_link_down + c.lost_random + c.lost_receiver_down
            );
        }
        tr
    }

    fn all_senders(_: u64) -> Vec<u32> {
        (0..6).collect()
    }

    fn no_check(_: &mut ChannelCore, _: u64) {}

    fn of_kind(events: &[Event], kind: EventKind) -> impl Iterator<Item = &Event> {
        events.iter().filter(move |e| e.kind() == Some(kind))
    }

    /// Bit-exact identity of an event (NaN fields make `==` useless).
    type EventKey = (u64, u32, i32, i32, i32, i64, [u64; 3], [u8; DETAIL_LEN]);

    fn event_key(e: &Event) -> EventKey {
        (
            e.tick,
            e.kind,
            e.node,
            e.from,
            e.to,
            e.seq,
            [e.sent_t.to_bits(), e.arrival_t.to_bits(), e.value.to_bits()],
            e.detail,
        )
    }

    fn keys(events: &[Event]) -> Vec<EventKey> {
        events.iter().map(event_key).collect()
    }

    fn class_range(from: u32, to: u32) -> [f64; 2] {
        if from <= 2 && to <= 2 {
            [0.1, 0.3]
        } else {
            [0.8, 1.2]
        }
    }

    /// Followers not reachable from the leader, computed from `link_is_up` alone.
    fn unreachable(core: &ChannelCore, n: u32) -> usize {
        let mut seen = vec![false; n as usize];
        seen[0] = true;
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            for j in 1..n {
                if !seen[j as usize] && core.link_is_up(i, j) {
                    seen[j as usize] = true;
                    stack.push(j);
                }
            }
        }
        seen.iter().filter(|s| !**s).count()
    }

    #[test]
    fn detail_numbers() {
        assert_eq!(DetailBuf::num("attempts=", 0).as_str(), "attempts=0");
        assert_eq!(DetailBuf::num("attempts=", 100).as_str(), "attempts=100");
        let max = DetailBuf::num("unreachable=", u64::MAX);
        assert_eq!(max.as_str(), format!("unreachable={}", u64::MAX));
    }

    #[test]
    fn fifo_holds_per_link_even_with_spikes() {
        let mut c = cfg(paper_nodes());
        c.faults.faults = vec![
            fault(
                0,
                200,
                Some(260),
                FaultAction::DelaySpike {
                    links: LinkSelector::All,
                    extra_s: 1.0,
                },
            ),
            fault(
                1,
                300,
                Some(400),
                FaultAction::DelaySpike {
                    links: LinkSelector::Radio,
                    extra_s: 0.5,
                },
            ),
            fault(
                2,
                500,
                Some(505),
                FaultAction::DelaySpike {
                    links: LinkSelector::Link { from: 0, to: 1 },
                    extra_s: 2.0,
                },
            ),
        ];
        let mut core = ChannelCore::new(c).unwrap();
        let tr = drive(&mut core, 1500, all_senders, no_check);
        let mut last: std::collections::HashMap<(u32, u32), (f64, u64)> = Default::default();
        let mut clamped = 0;
        for (_, d) in &tr.deliveries {
            if let Some(&(arr, seq)) = last.get(&(d.from, d.to)) {
                assert!(d.arrival_t >= arr, "{}->{} arrival went back", d.from, d.to);
                assert!(d.sample.seq > seq, "{}->{} overtaken", d.from, d.to);
                if d.arrival_t == arr {
                    clamped += 1;
                }
            }
            last.insert((d.from, d.to), (d.arrival_t, d.sample.seq));
            let [lo, hi] = class_range(d.from, d.to);
            let delay = d.arrival_t - d.sample.t_sent;
            assert!(
                delay >= lo - 1e-9 && delay <= hi + 3.5 + 1e-9,
                "delay {delay}"
            );
        }
        // The spikes' ends must have forced FIFO clamping, or this test checked nothing.
        assert!(clamped > 100, "clamped = {clamped}");
        assert_eq!(tr.deliveries.len() as u64, core.counters().deliveries);
    }

    #[test]
    fn delays_stay_in_class_range_and_rate_bound() {
        let mut c = cfg(paper_nodes());
        c.faults.faults = vec![fault(
            0,
            1000,
            Some(1100),
            FaultAction::DelaySpike {
                links: LinkSelector::Radio,
                extra_s: 0.4,
            },
        )];
        let mut core = ChannelCore::new(c).unwrap();
        let links: Vec<(u32, u32, LinkClass)> = core.links().collect();
        // 0 → each of 5 followers, each follower → the 4 others; none into the leader.
        assert_eq!(links.len(), 25);
        let mut prev: Vec<f64> = Vec::new();
        let mut seen_min = vec![f64::INFINITY; links.len()];
        let mut seen_max = vec![f64::NEG_INFINITY; links.len()];
        let tr = drive(&mut core, 6000, all_senders, |core, _| {
            let now: Vec<f64> = links
                .iter()
                .map(|&(f, t, _)| core.link_delay_s(f, t).unwrap())
                .collect();
            for (i, &tau) in now.iter().enumerate() {
                let (f, t, _) = links[i];
                let [lo, hi] = class_range(f, t);
                assert!(tau >= lo && tau <= hi, "{f}->{t} tau {tau}");
                if let Some(&p) = prev.get(i) {
                    assert!((tau - p).abs() <= 0.5 * DT + 1e-12, "{f}->{t} jumped");
                }
                seen_min[i] = seen_min[i].min(tau);
                seen_max[i] = seen_max[i].max(tau);
            }
            prev = now;
        });
        for i in 0..links.len() {
            let [lo, hi] = class_range(links[i].0, links[i].1);
            assert!(
                seen_max[i] - seen_min[i] > 0.6 * (hi - lo),
                "link {i} barely moves"
            );
        }
        for (_, d) in &tr.deliveries {
            let [lo, hi] = class_range(d.from, d.to);
            let delay = d.arrival_t - d.sample.t_sent;
            let sent_k = d.sample.seq;
            let radio = d.from <= 2 && d.to <= 2;
            let (lo, hi) = if radio && (1000..1100).contains(&sent_k) {
                (lo + 0.4, hi + 0.4)
            } else if radio && sent_k >= 1100 {
                (lo, hi + 0.4) // FIFO behind the spike's last copies
            } else {
                (lo, hi)
            };
            assert!(
                delay >= lo - 1e-9 && delay <= hi + 1e-9,
                "{}->{} sent {sent_k}: {delay}",
                d.from,
                d.to
            );
        }
    }

    #[test]
    fn radio_and_acoustic_classes() {
        let core = ChannelCore::new(cfg(paper_nodes())).unwrap();
        for (f, t, class) in core.links() {
            let want = if f <= 2 && t <= 2 {
                LinkClass::Radio
            } else {
                LinkClass::Acoustic
            };
            assert_eq!(class, want, "{f}->{t}");
        }
    }

    #[test]
    fn delivered_exactly_at_first_tick_at_or_after_arrival() {
        for dt in [0.01, 0.003, 0.1, 0.25] {
            let mut c = cfg(paper_nodes());
            c.dt = dt;
            let mut core = ChannelCore::new(c).unwrap();
            let mut expected: Vec<(u32, u64, u64, f64)> = Vec::new(); // to, seq, tick, arrival
            let mut events = Vec::new();
            let mut out = Vec::new();
            let mut got: Vec<(u32, u64, u64, f64)> = Vec::new();
            for k in 0..3000u64 {
                core.begin_tick(k, &mut events);
                out.clear();
                core.deliver(k, &mut out, &mut events);
                got.extend(
                    out.iter()
                        .filter(|d| d.from == 0)
                        .map(|d| (d.to, d.sample.seq, k, d.arrival_t)),
                );
                if k < 2000 && k % 7 == 0 {
                    let t_k = tick_time(k, dt);
                    for to in 1..6 {
                        let d = core.link_delay_s(0, to).unwrap();
                        let arrival = t_k + d;
                        expected.push((to, k, first_tick_at_or_after(arrival, dt), arrival));
                    }
                    let mut s = sample(0, k, k);
                    s.t_sent = t_k;
                    core.send(k, &[s], &mut events);
                }
            }
            expected.sort_by_key(|e| (e.2, e.0, e.1));
            got.sort_by_key(|e| (e.2, e.0, e.1));
            assert_eq!(expected.len(), got.len(), "dt={dt}");
            for (e, g) in expected.iter().zip(&got) {
                assert_eq!((e.0, e.1, e.2), (g.0, g.1, g.2), "dt={dt}");
                assert_eq!(e.3.to_bits(), g.3.to_bits(), "dt={dt}");
                assert!(tick_time(g.2, dt) >= g.3 && tick_time(g.2 - 1, dt) < g.3);
            }
        }
    }

    #[test]
    fn arrival_exactly_on_a_tick_is_delivered_at_that_tick() {
        // Binary-exact numbers: t_k + d is exactly a later tick time, so `≤ t_k` is what decides.
        let mut c = cfg(paper_nodes());
        c.dt = 0.25;
        c.radio_s = [0.5, 0.5];
        c.acoustic_s = [1.0, 1.0];
        let mut core = ChannelCore::new(c).unwrap();
        let (mut events, mut out) = (Vec::new(), Vec::new());
        let mut got = Vec::new();
        for k in 0..20u64 {
            core.begin_tick(k, &mut events);
            out.clear();
            core.deliver(k, &mut out, &mut events);
            got.extend(out.iter().map(|d| (d.to, d.sample.seq, k)));
            if k == 3 {
                let mut s = sample(0, 3, 3);
                s.t_sent = 0.75;
                core.send(k, &[s], &mut events);
            }
        }
        got.sort_unstable();
        assert_eq!(
            got,
            vec![(1, 3, 5), (2, 3, 5), (3, 3, 7), (4, 3, 7), (5, 3, 7)]
        );
    }

    #[test]
    fn link_down_loses_copies_and_blocks_the_link() {
        let mut c = cfg(paper_nodes());
        c.faults.faults = vec![fault(
            0,
            100,
            Some(200),
            FaultAction::LinkDown { from: 0, to: 1 },
        )];
        let mut core = ChannelCore::new(c).unwrap();
        let tr = drive(
            &mut core,
            400,
            |_| vec![0],
            |core, k| {
                assert_eq!(core.link_is_up(0, 1), !(100..200).contains(&k), "k={k}");
                assert!(core.link_is_up(0, 2));
            },
        );
        let losses: Vec<&Event> = of_kind(&tr.events, EventKind::Loss).collect();
        assert_eq!(losses.len(), 100);
        for (i, e) in losses.iter().enumerate() {
            assert_eq!((e.from, e.to, e.node, e.seq), (0, 1, 1, 100 + i as i64));
            assert_eq!(e.detail_str(), "link_down");
            assert_eq!(e.tick, 100 + i as u64);
        }
        assert_eq!(core.counters().lost_link_down, 100);
        assert_eq!(core.counters().lost_by_sender[0], (0, 100));
        for (k, d) in tr.deliveries.iter().filter(|(_, d)| d.to == 1) {
            assert!(
                !(100..200).contains(&d.sample.seq),
                "sent while down, delivered"
            );
            // Copies in flight at the fault start (≤ 0.3 s = 30 ticks) are the only arrivals.
            assert!(!(131..200).contains(k), "delivery on a down link at {k}");
        }
        let to2 = tr.deliveries.iter().filter(|(_, d)| d.to == 2).count();
        assert!(to2 > 300, "other links unaffected: {to2}");
    }

    #[test]
    fn link_up_forces_and_wins_over_link_down() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.0;
        c.faults.faults = vec![
            fault(0, 0, None, FaultAction::LinkDown { from: 0, to: 1 }),
            fault(1, 50, Some(150), FaultAction::LinkUp { from: 0, to: 1 }),
            fault(2, 0, None, FaultAction::LinkDown { from: 0, to: 2 }),
        ];
        let mut core = ChannelCore::new(c).unwrap();
        let tr = drive(&mut core, 400, all_senders, |core, k| {
            assert_eq!(core.link_is_up(0, 1), (50..150).contains(&k), "k={k}");
            assert!(!core.link_is_up(0, 2) && !core.link_is_up(1, 2));
        });
        assert_eq!(tr.deliveries.len(), 100);
        for (_, d) in &tr.deliveries {
            assert_eq!((d.from, d.to), (0, 1));
            assert!((50..150).contains(&d.sample.seq));
        }
    }

    #[test]
    fn spanning_tree_keeps_every_follower_reachable() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.3;
        c.enforce_spanning_tree = true;
        let mut core = ChannelCore::new(c.clone()).unwrap();
        let tr = drive(
            &mut core,
            5000,
            |_| vec![],
            |core, k| {
                assert_eq!(unreachable(core, 6), 0, "Assumption 1 broken at {k}");
            },
        );
        let n = core.counters();
        assert_eq!(n.topology_switches, 5000);
        assert_eq!(n.assumption1_violations, 0);
        assert!(n.topology_redraws > 1000, "redraws {}", n.topology_redraws);
        assert_eq!(of_kind(&tr.events, EventKind::Topology).count(), 5000);
        assert_eq!(
            of_kind(&tr.events, EventKind::Redraw).count() as u64,
            n.topology_redraws
        );
        let attempts: u64 = of_kind(&tr.events, EventKind::Topology)
            .map(|e| {
                e.detail_str()
                    .trim_start_matches("attempts=")
                    .parse::<u64>()
                    .unwrap()
            })
            .sum();
        assert_eq!(attempts, 5000 + n.topology_redraws);

        // The same draws without enforcement do break Assumption 1, so the check above bites.
        c.enforce_spanning_tree = false;
        let mut free = ChannelCore::new(c).unwrap();
        let mut broken = 0;
        drive(
            &mut free,
            5000,
            |_| vec![],
            |core, _| broken += (unreachable(core, 6) > 0) as u32,
        );
        assert!(broken > 1000, "broken {broken}");
        assert_eq!(free.counters().topology_redraws, 0);
        assert_eq!(free.counters().assumption1_violations, 0);
    }

    #[test]
    fn switch_every_holds_the_topology_between_switches() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.5;
        c.switch_every = 25;
        let mut core = ChannelCore::new(c).unwrap();
        let links: Vec<(u32, u32, LinkClass)> = core.links().collect();
        let mut state: Vec<bool> = Vec::new();
        let mut changes = 0;
        drive(
            &mut core,
            1000,
            |_| vec![],
            |core, k| {
                let now: Vec<bool> = links
                    .iter()
                    .map(|&(f, t, _)| core.link_is_up(f, t))
                    .collect();
                if k % 25 != 0 {
                    assert_eq!(now, state, "changed between switches at {k}");
                } else if now != state {
                    changes += 1;
                }
                state = now;
            },
        );
        assert_eq!(core.counters().topology_switches, 40);
        assert!(changes > 30);
    }

    #[test]
    fn p_link_zero_counts_violations() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.0;
        c.enforce_spanning_tree = true;
        let mut core = ChannelCore::new(c).unwrap();
        let tr = drive(&mut core, 50, all_senders, |core, _| {
            assert_eq!(unreachable(core, 6), 5);
        });
        let n = core.counters();
        assert_eq!(n.assumption1_violations, 50);
        assert_eq!(n.topology_redraws, 50);
        assert_eq!(n.deliveries, 0);
        assert_eq!(n.lost_link_down, 50 * 25);
        let v: Vec<&Event> = of_kind(&tr.events, EventKind::Violation).collect();
        assert_eq!(v.len(), 50);
        assert!(
            v.iter()
                .all(|e| e.value == 5.0 && e.detail_str() == "kept_previous")
        );
    }

    #[test]
    fn spanning_tree_check_sees_forced_links() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.3;
        c.enforce_spanning_tree = true;
        // Every link into AUV 3 forced down for ticks [100, 200): no draw can pass.
        c.faults.faults = [0, 1, 2, 4, 5]
            .iter()
            .enumerate()
            .map(|(i, &from)| fault(i, 100, Some(200), FaultAction::LinkDown { from, to: 3 }))
            .collect();
        let mut core = ChannelCore::new(c).unwrap();
        let links: Vec<(u32, u32, LinkClass)> = core.links().collect();
        let mut kept: Vec<bool> = Vec::new();
        let mut cut = vec![0usize; 300];
        let tr = drive(
            &mut core,
            300,
            |_| vec![],
            |core, k| {
                let now: Vec<bool> = links
                    .iter()
                    .map(|&(f, t, _)| core.link_is_up(f, t))
                    .collect();
                if (100..200).contains(&k) {
                    // AUV 3 at least; followers relayed through it in the kept draw too.
                    cut[k as usize] = unreachable(core, 6);
                    assert!(cut[k as usize] >= 1, "k={k}");
                    // The previous drawn state is kept; only the forced links differ from tick 99.
                    for (i, &(_, t, _)) in links.iter().enumerate() {
                        if t != 3 {
                            assert_eq!(now[i], kept[i], "k={k} link {i}");
                        } else {
                            assert!(!now[i]);
                        }
                    }
                } else {
                    assert_eq!(unreachable(core, 6), 0, "k={k}");
                    kept = now;
                }
            },
        );
        let n = core.counters();
        assert_eq!(n.assumption1_violations, 100);
        let in_window = of_kind(&tr.events, EventKind::Redraw)
            .filter(|e| (100..200).contains(&e.tick))
            .count();
        assert_eq!(in_window, 100 * MAX_DRAWS as usize);
        let v: Vec<&Event> = of_kind(&tr.events, EventKind::Violation).collect();
        assert!(
            v.iter()
                .all(|e| (100..200).contains(&e.tick) && e.value == cut[e.tick as usize] as f64)
        );

        // Forced-up leader links satisfy Assumption 1 with p_link = 0 at the first draw.
        let mut c = cfg(paper_nodes());
        c.p_link = 0.0;
        c.enforce_spanning_tree = true;
        c.faults.faults = (1..6)
            .map(|to| fault(to as usize, 0, None, FaultAction::LinkUp { from: 0, to }))
            .collect();
        let mut core = ChannelCore::new(c).unwrap();
        drive(&mut core, 20, |_| vec![], no_check);
        assert_eq!(core.counters().assumption1_violations, 0);
        assert_eq!(core.counters().topology_redraws, 0);
    }

    #[test]
    fn forced_change_between_switches_is_checked() {
        let mut c = cfg(paper_nodes());
        c.switch_every = 100;
        c.enforce_spanning_tree = true;
        c.faults.faults = [0, 1, 2, 4, 5]
            .iter()
            .enumerate()
            .map(|(i, &from)| fault(i, 150, Some(160), FaultAction::LinkDown { from, to: 3 }))
            .collect();
        let mut core = ChannelCore::new(c).unwrap();
        let tr = drive(
            &mut core,
            300,
            |_| vec![],
            |core, k| {
                assert_eq!(
                    unreachable(core, 6),
                    usize::from((150..160).contains(&k)),
                    "k={k}"
                );
            },
        );
        let v: Vec<&Event> = of_kind(&tr.events, EventKind::Violation).collect();
        assert_eq!(v.len(), 1);
        assert_eq!((v[0].tick, v[0].detail_str()), (150, "forced"));
        assert_eq!(core.counters().assumption1_violations, 1);
    }

    #[test]
    fn loss_fraction_matches_probability() {
        let nodes = paper_nodes()[..2].to_vec(); // one link, 0 → 1
        let mut c = cfg(nodes);
        c.faults.faults = vec![fault(
            0,
            0,
            None,
            FaultAction::Loss {
                links: LinkSelector::All,
                probability: 0.2,
            },
        )];
        let mut core = ChannelCore::new(c.clone()).unwrap();
        let tr = drive(
            &mut core,
            10_050,
            |k| if k < 10_000 { vec![0] } else { vec![] },
            no_check,
        );
        let n = core.counters();
        let sigma = (10_000.0f64 * 0.2 * 0.8).sqrt();
        assert!(
            (n.lost_random as f64 - 2000.0).abs() <= 3.0 * sigma,
            "lost {}",
            n.lost_random
        );
        assert_eq!(n.lost, n.lost_random);
        assert_eq!(n.deliveries + n.lost, 10_000);
        assert!(of_kind(&tr.events, EventKind::Loss).all(|e| e.detail_str() == "random"));

        // Overlapping loss faults combine as independent losses: 1 − 0.8·0.5 = 0.6.
        c.faults.faults.push(fault(
            1,
            0,
            None,
            FaultAction::Loss {
                links: LinkSelector::Link { from: 0, to: 1 },
                probability: 0.5,
            },
        ));
        let mut core = ChannelCore::new(c).unwrap();
        drive(&mut core, 10_000, |_| vec![0], no_check);
        let sigma = (10_000.0f64 * 0.6 * 0.4).sqrt();
        let lost = core.counters().lost_random as f64;
        assert!((lost - 6000.0).abs() <= 3.0 * sigma, "lost {lost}");
    }

    #[test]
    fn receiver_down_drops_copies() {
        let mut c = cfg(paper_nodes());
        c.faults.faults = vec![fault(
            0,
            100,
            Some(300),
            FaultAction::AgentCrash { vehicle: 2 },
        )];
        let mut core = ChannelCore::new(c).unwrap();
        let tr = drive(&mut core, 500, |_| vec![0], no_check);
        let dropped: Vec<&Event> = of_kind(&tr.events, EventKind::Loss).collect();
        assert!(dropped.len() > 150, "{}", dropped.len());
        for e in &dropped {
            assert_eq!(
                (e.from, e.to, e.node, e.detail_str()),
                (0, 2, 2, "receiver_down")
            );
            assert!((100..300).contains(&e.tick));
        }
        assert_eq!(core.counters().lost_receiver_down, dropped.len() as u64);
        assert!(
            tr.deliveries
                .iter()
                .all(|(k, d)| d.to != 2 || !(100..300).contains(k))
        );
        assert!(
            tr.deliveries.iter().any(|(k, d)| d.to == 2 && *k >= 300),
            "restart delivers"
        );
        let to1 = tr.deliveries.iter().filter(|(_, d)| d.to == 1).count();
        assert!(to1 > 450, "receiver 1 unaffected: {to1}");
    }

    /// A faulty, random scenario for the determinism tests.
    fn busy_cfg(seed: u64) -> ChannelConfig {
        let mut c = cfg(paper_nodes());
        c.seed = seed;
        c.p_link = 0.6;
        c.enforce_spanning_tree = true;
        c.faults.faults = vec![
            fault(
                0,
                0,
                None,
                FaultAction::Loss {
                    links: LinkSelector::All,
                    probability: 0.1,
                },
            ),
            fault(
                1,
                300,
                Some(400),
                FaultAction::DelaySpike {
                    links: LinkSelector::Acoustic,
                    extra_s: 0.7,
                },
            ),
            fault(2, 500, Some(700), FaultAction::LinkDown { from: 0, to: 4 }),
            fault(3, 600, Some(800), FaultAction::AgentCrash { vehicle: 5 }),
        ];
        c
    }

    fn busy_sends(k: u64, s: u32) -> bool {
        (k + 3 * s as u64).is_multiple_of(4 + s as u64)
    }

    fn busy_senders(k: u64) -> Vec<u32> {
        (0..6u32).filter(|&s| busy_sends(k, s)).collect()
    }

    #[test]
    fn same_seed_same_events_other_seed_differs() {
        let run = |seed| {
            let mut core = ChannelCore::new(busy_cfg(seed)).unwrap();
            let tr = drive(&mut core, 1500, busy_senders, no_check);
            (
                keys(&tr.events),
                tr.deliveries.len(),
                core.counters().clone(),
            )
        };
        let (a, da, ca) = run(1);
        let (b, db, cb) = run(1);
        let (c, _, _) = run(2);
        assert!(a.len() > 5000);
        assert_eq!(a, b);
        assert_eq!((da, &ca), (db, &cb));
        assert_ne!(a, c);
        // Every stream must follow the seed, not just one of them.
        let only = |keys: &[EventKey], kind: EventKind| -> Vec<EventKey> {
            keys.iter()
                .filter(|e| e.1 == kind as u32)
                .copied()
                .collect()
        };
        for kind in [EventKind::Topology, EventKind::Delivery, EventKind::Loss] {
            assert_ne!(only(&a, kind), only(&c, kind), "{kind:?}");
        }
        assert!(ca.lost_random > 0 && ca.lost_link_down > 0 && ca.lost_receiver_down > 0);
    }

    #[test]
    fn send_order_does_not_matter() {
        let mut fwd = ChannelCore::new(busy_cfg(4)).unwrap();
        let mut rev = ChannelCore::new(busy_cfg(4)).unwrap();
        let (mut ef, mut er) = (Vec::new(), Vec::new());
        let (mut of, mut or) = (Vec::new(), Vec::new());
        for k in 0..1500u64 {
            fwd.begin_tick(k, &mut ef);
            rev.begin_tick(k, &mut er);
            fwd.deliver(k, &mut of, &mut ef);
            rev.deliver(k, &mut or, &mut er);
            let mut samples: Vec<StateSample> = busy_senders(k)
                .into_iter()
                .map(|s| sample(s, k, k))
                .collect();
            // An open-loop vehicle's sample is ignored wherever it sits.
            samples.push(sample(9, k, k));
            fwd.send(k, &samples, &mut ef);
            samples.reverse();
            let n = samples.len();
            samples.rotate_left(k as usize % n);
            rev.send(k, &samples, &mut er);
        }
        assert_eq!(keys(&ef), keys(&er));
        assert_eq!(of, or);
        assert!(of.len() > 1000);
        assert!(
            of.iter()
                .all(|d| d.from != 9 && d.to != 9 && d.from != d.to)
        );
        assert_eq!(fwd.counters(), rev.counters());
        assert_eq!(fwd.counters().sent_by_sender.len(), 6);
    }

    #[test]
    fn delays_do_not_depend_on_traffic() {
        let mut busy = ChannelCore::new(busy_cfg(7)).unwrap();
        let mut idle = ChannelCore::new(busy_cfg(7)).unwrap();
        let mut probes = Vec::new();
        drive(
            &mut idle,
            2000,
            |_| vec![],
            |core, k| {
                if k % 50 == 0 {
                    probes.push(core.link_delay_s(3, 1).unwrap().to_bits());
                }
            },
        );
        let mut i = 0;
        drive(&mut busy, 2000, all_senders, |core, k| {
            if k % 50 == 0 {
                assert_eq!(
                    core.link_delay_s(3, 1).unwrap().to_bits(),
                    probes[i],
                    "k={k}"
                );
                i += 1;
            }
        });
    }

    #[test]
    fn constant_delays() {
        let mut c = cfg(paper_nodes());
        c.radio_s = [0.2, 0.2];
        c.max_rate = 0.0;
        let mut core = ChannelCore::new(c).unwrap();
        let first = core.link_delay_s(0, 3).unwrap();
        drive(&mut core, 500, all_senders, |core, _| {
            assert_eq!(core.link_delay_s(1, 2), Some(0.2));
            assert_eq!(core.link_delay_s(0, 3), Some(first));
        });
    }

    #[test]
    fn live_fault_injection() {
        let mut core = ChannelCore::new(cfg(paper_nodes())).unwrap();
        let mut ev = Vec::new();
        for k in 0..=5 {
            core.begin_tick(k, &mut ev);
        }
        let past = fault(7, 5, None, FaultAction::LinkDown { from: 0, to: 1 });
        assert_eq!(
            core.add_fault(past),
            Err(ChannelError::FaultInPast {
                index: 7,
                start: 5,
                next: 6
            })
        );
        let bad = fault(8, 6, None, FaultAction::LinkDown { from: 1, to: 0 });
        assert!(matches!(
            core.add_fault(bad),
            Err(ChannelError::UnknownLink { .. })
        ));
        core.add_fault(fault(
            9,
            10,
            Some(12),
            FaultAction::LinkDown { from: 0, to: 1 },
        ))
        .unwrap();
        for k in 6..15 {
            core.begin_tick(k, &mut ev);
            assert_eq!(core.link_is_up(0, 1), !(10..12).contains(&k), "k={k}");
        }
    }

    #[test]
    fn rejects_inconsistent_config() {
        let base = cfg(paper_nodes());
        let bad = |f: &dyn Fn(&mut ChannelConfig)| {
            let mut c = base.clone();
            f(&mut c);
            ChannelCore::new(c).err()
        };
        use ChannelError as E;
        assert_eq!(bad(&|c| c.dt = 0.0), Some(E::BadDt(0.0)));
        assert!(matches!(bad(&|c| c.dt = f64::NAN), Some(E::BadDt(_))));
        assert_eq!(bad(&|c| c.p_link = 1.5), Some(E::BadProbability(1.5)));
        assert!(matches!(
            bad(&|c| c.p_link = f64::NAN),
            Some(E::BadProbability(_))
        ));
        assert_eq!(bad(&|c| c.switch_every = 0), Some(E::ZeroSwitchEvery));
        assert!(matches!(
            bad(&|c| c.radio_s = [0.3, 0.1]),
            Some(E::BadDelayRange { class: "radio", .. })
        ));
        assert!(matches!(
            bad(&|c| c.acoustic_s = [-0.1, 0.1]),
            Some(E::BadDelayRange {
                class: "acoustic",
                ..
            })
        ));
        assert!(matches!(
            bad(&|c| c.acoustic_s = [0.1, f64::INFINITY]),
            Some(E::BadDelayRange { .. })
        ));
        assert_eq!(bad(&|c| c.max_rate = 1.0), Some(E::BadMaxRate(1.0)));
        assert_eq!(bad(&|c| c.max_rate = -0.1), Some(E::BadMaxRate(-0.1)));
        assert_eq!(
            bad(&|c| c.nodes.push(c.nodes[2])),
            Some(E::DuplicateNode(2))
        );
        assert_eq!(
            bad(&|c| {
                c.nodes.remove(0);
            }),
            Some(E::NoLeader)
        );
        assert_eq!(
            bad(&|c| c.edges = Some(vec![(0, 1), (1, 7)])),
            Some(E::UnknownNode {
                from: 1,
                to: 7,
                node: 7
            })
        );
        assert_eq!(
            bad(&|c| c.edges = Some(vec![(1, 0)])),
            Some(E::EdgeIntoLeader { from: 1 })
        );
        assert_eq!(bad(&|c| c.edges = Some(vec![(2, 2)])), Some(E::SelfLoop(2)));
        assert_eq!(
            bad(&|c| c.edges = Some(vec![(0, 1), (0, 1)])),
            Some(E::DuplicateEdge { from: 0, to: 1 })
        );
        assert_eq!(
            bad(&|c| {
                c.enforce_spanning_tree = true;
                c.edges = Some(vec![(0, 1), (1, 2), (3, 4)]);
            }),
            Some(E::BaseGraphNotSpanning { unreachable: 3 })
        );
        assert!(matches!(
            bad(&|c| c.faults.faults =
                vec![fault(0, 0, None, FaultAction::LinkUp { from: 0, to: 9 })]),
            Some(E::UnknownLink {
                index: 0,
                kind: "link_up",
                ..
            })
        ));
        assert!(matches!(
            bad(&|c| c.faults.faults = vec![fault(
                1,
                0,
                None,
                FaultAction::DelaySpike {
                    links: LinkSelector::All,
                    extra_s: -1.0
                }
            )]),
            Some(E::BadSpike { index: 1, .. })
        ));
        assert!(matches!(
            bad(&|c| c.faults.faults = vec![fault(
                2,
                0,
                None,
                FaultAction::Loss {
                    links: LinkSelector::Radio,
                    probability: 2.0
                }
            )]),
            Some(E::BadLossProbability { index: 2, .. })
        ));
        // Consistent variants are accepted: a listed spanning graph, unsorted nodes, leader only.
        let mut ok = base.clone();
        ok.enforce_spanning_tree = true;
        ok.edges = Some(vec![(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]);
        ok.nodes.reverse();
        let core = ChannelCore::new(ok).unwrap();
        assert_eq!(core.links().count(), 5);
        assert!(ChannelCore::new(cfg(Vec::new())).is_ok());
        assert!(ChannelCore::new(cfg(paper_nodes()[..1].to_vec())).is_ok());
    }

    /// Counts heap allocations of the current thread, to check the steady state allocates nothing.
    struct CountingAlloc;

    thread_local! {
        static ALLOCS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
    }

    fn bump() {
        // `try_with`: allocations during thread teardown must not panic.
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
    }

    // SAFETY: forwards to the system allocator unchanged; only counts calls.
    unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
        unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
            bump();
            // SAFETY: same contract as the caller's.
            unsafe { std::alloc::System.alloc(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
            // SAFETY: same contract as the caller's.
            unsafe { std::alloc::System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(
            &self,
            ptr: *mut u8,
            layout: std::alloc::Layout,
            new_size: usize,
        ) -> *mut u8 {
            bump();
            // SAFETY: same contract as the caller's.
            unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
        }
    }

    #[global_allocator]
    static COUNTING: CountingAlloc = CountingAlloc;

    #[test]
    fn steady_state_does_not_allocate() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.7;
        c.enforce_spanning_tree = true;
        c.faults.faults = vec![
            fault(
                0,
                0,
                None,
                FaultAction::Loss {
                    links: LinkSelector::All,
                    probability: 0.1,
                },
            ),
            fault(
                1,
                100,
                Some(200),
                FaultAction::DelaySpike {
                    links: LinkSelector::All,
                    extra_s: 0.5,
                },
            ),
            fault(2, 300, Some(400), FaultAction::AgentCrash { vehicle: 4 }),
        ];
        let mut core = ChannelCore::new(c).unwrap();
        let mut events = Vec::with_capacity(10_000);
        let mut out = Vec::with_capacity(1_000);
        let mut samples = Vec::with_capacity(16);
        let mut allocs_after_warmup = 0;
        for k in 0..100_000u64 {
            if k == 5_000 {
                allocs_after_warmup = ALLOCS.with(|c| c.get());
            }
            events.clear();
            out.clear();
            samples.clear();
            core.begin_tick(k, &mut events);
            core.deliver(k, &mut out, &mut events);
            samples.extend(
                (0..6u32)
                    .filter(|&s| busy_sends(k, s))
                    .map(|s| sample(s, k, k)),
            );
            core.send(k, &samples, &mut events);
        }
        let during = ALLOCS.with(|c| c.get()) - allocs_after_warmup;
        // Containers only grow (by doubling) when the in-flight count reaches a new peak, so
        // after warm-up a handful of growths over 950 s is the most there can be.
        assert!(
            during <= 3,
            "the core allocated {during} times in steady state"
        );
        println!("allocations after warm-up: {during}");
        assert!(core.counters().deliveries > 10_000);
    }

    #[test]
    fn many_deliveries_a_tick_do_not_allocate() {
        // 30 surface followers, fully connected, everyone sending every tick: about 30 × 29
        // copies arrive every tick, far more than the 20 above which a stable sort would take
        // its scratch space from the heap.
        let nodes: Vec<ChannelNode> = (0..=30)
            .map(|id| ChannelNode {
                id,
                medium: Medium::Surface,
            })
            .collect();
        let mut core = ChannelCore::new(cfg(nodes)).unwrap();
        let mut events = Vec::with_capacity(100_000);
        let mut out = Vec::with_capacity(10_000);
        let mut samples = Vec::with_capacity(64);
        let mut allocs_after_warmup = 0;
        let mut most = 0;
        for k in 0..3_000u64 {
            if k == 1_000 {
                allocs_after_warmup = ALLOCS.with(|c| c.get());
            }
            events.clear();
            out.clear();
            samples.clear();
            core.begin_tick(k, &mut events);
            core.deliver(k, &mut out, &mut events);
            most = most.max(out.len());
            samples.extend((0..=30u32).map(|s| sample(s, k, k)));
            core.send(k, &samples, &mut events);
        }
        let during = ALLOCS.with(|c| c.get()) - allocs_after_warmup;
        assert!(most > 500, "only {most} deliveries in a tick");
        assert!(
            during <= 3,
            "the core allocated {during} times in 2000 ticks of steady state"
        );
    }

    /// Paper-like cost per tick: leader + 5 followers fully connected (25 directed links), switch every
    /// tick with the Assumption 1 redraw, leader broadcast every 10 ticks, a few follower triggers.
    /// `cargo test -p shoal-channel --release -- --ignored --nocapture perf`
    #[test]
    #[ignore]
    fn perf_paper_like_ns_per_tick() {
        let mut c = cfg(paper_nodes());
        c.p_link = 0.8;
        c.enforce_spanning_tree = true;
        let mut core = ChannelCore::new(c).unwrap();
        let ticks = 2_000_000u64;
        let (mut events, mut out, mut samples) = (Vec::new(), Vec::new(), Vec::new());
        let start = std::time::Instant::now();
        for k in 0..ticks {
            events.clear();
            out.clear();
            samples.clear();
            core.begin_tick(k, &mut events);
            core.deliver(k, &mut out, &mut events);
            if k % 10 == 0 {
                samples.push(sample(0, k / 10, k));
            }
            for s in 1..6u64 {
                if k % 2500 == s * 400 {
                    samples.push(sample(s as u32, k, k));
                }
            }
            core.send(k, &samples, &mut events);
            std::hint::black_box((&events, &out));
        }
        let ns = start.elapsed().as_nanos() as f64 / ticks as f64;
        println!(
            "paper-like: {ns:.0} ns/tick ({:.0} ticks/s), {} deliveries, {} redraws",
            1e9 / ns,
            core.counters().deliveries,
            core.counters().topology_redraws
        );
    }

    /// 100 agents (50 USVs, 50 AUVs) + leader fully connected (10 100 links), each at 10 Hz.
    #[test]
    #[ignore]
    fn perf_hundred_agents_ns_per_tick() {
        for switch_every in [1u64, 10] {
            let nodes: Vec<ChannelNode> = (0..=100)
                .map(|id| ChannelNode {
                    id,
                    medium: if id <= 50 {
                        Medium::Surface
                    } else {
                        Medium::Underwater
                    },
                })
                .collect();
            let mut c = cfg(nodes);
            c.p_link = 0.8;
            c.switch_every = switch_every;
            c.enforce_spanning_tree = true;
            let mut core = ChannelCore::new(c).unwrap();
            let ticks = 20_000u64;
            let (mut events, mut out, mut samples) = (Vec::new(), Vec::new(), Vec::new());
            let start = std::time::Instant::now();
            for k in 0..ticks {
                events.clear();
                out.clear();
                samples.clear();
                core.begin_tick(k, &mut events);
                core.deliver(k, &mut out, &mut events);
                for s in 0..=100u32 {
                    if (k + u64::from(s)) % 10 == 0 {
                        samples.push(sample(s, k, k));
                    }
                }
                core.send(k, &samples, &mut events);
                std::hint::black_box((&events, &out));
            }
            let ns = start.elapsed().as_nanos() as f64 / ticks as f64;
            let copies = core.counters().copies as f64 / ticks as f64;
            println!(
                "100 agents x 10 Hz, switch every {switch_every}: {ns:.0} ns/tick, {copies:.0} copies/tick, {:.1} ns/copy",
                ns / copies
            );
        }
    }
}
