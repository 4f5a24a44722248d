//! Who a collecting phase waits for at tick k: the nodes whose agent runs at k per the fault
//! schedule, and which of them were heard from.

use shoal_protocol::{FaultAction, FaultSchedule, ScheduledFault};

use super::Admission;

/// The roll call of one tick over a fixed list of nodes (no allocation after construction).
#[derive(Debug, Clone)]
pub(super) struct RollCall {
    /// The nodes, in the owner's order.
    ids: Vec<u32>,
    /// Whether each node's agent runs at the tick begun last.
    expected: Vec<bool>,
    /// Whether each node was heard from at that tick.
    heard: Vec<bool>,
    /// Expected nodes not heard from yet.
    missing: usize,
    /// Expected nodes at the tick begun last.
    expected_count: usize,
    /// `expected` holds for ticks `valid.0..valid.1`: who runs changes only at the start or end
    /// tick of an agent crash or restart, so it is recomputed only when the tick leaves that
    /// window or a fault is added (`valid` is empty then).
    valid: (u64, u64),
    /// The tick begun last.
    k: u64,
}

fn is_agent_fault(f: &ScheduledFault) -> bool {
    matches!(
        f.action,
        FaultAction::AgentCrash { .. } | FaultAction::AgentRestart { .. }
    )
}

impl RollCall {
    /// A roll call over `ids`; nobody is expected before the first [`RollCall::begin`].
    pub(super) fn new(ids: Vec<u32>) -> Self {
        let n = ids.len();
        Self {
            ids,
            expected: vec![false; n],
            heard: vec![false; n],
            missing: 0,
            expected_count: 0,
            valid: (0, 0),
            k: 0,
        }
    }

    /// A fault added to the schedule the roll call is taken from.
    pub(super) fn note_fault(&mut self, f: &ScheduledFault) {
        if is_agent_fault(f) {
            self.valid = (0, 0);
        }
    }

    /// The nodes, in the owner's order.
    pub(super) fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// Start the roll call of tick k: every node whose agent runs at k, none heard from.
    #[inline]
    pub(super) fn begin(&mut self, schedule: &FaultSchedule, k: u64) {
        self.k = k;
        self.heard.fill(false);
        if !(self.valid.0..self.valid.1).contains(&k) {
            self.recompute(schedule, k);
        }
        self.missing = self.expected_count;
    }

    fn recompute(&mut self, schedule: &FaultSchedule, k: u64) {
        for (e, &id) in self.expected.iter_mut().zip(&self.ids) {
            *e = schedule.agent_alive(id, k);
        }
        self.expected_count = self.expected.iter().filter(|&&e| e).count();
        let next = schedule
            .faults
            .iter()
            .filter(|f| is_agent_fault(f))
            .flat_map(|f| [Some(f.start_tick), f.end_tick])
            .flatten()
            .filter(|&t| t > k)
            .min();
        self.valid = (k, next.unwrap_or(u64::MAX));
    }

    /// The tick begun last.
    pub(super) fn tick(&self) -> u64 {
        self.k
    }

    /// Whether node index `i` is expected at the current tick.
    #[inline]
    pub(super) fn expected(&self, i: usize) -> bool {
        self.expected.get(i).copied().unwrap_or(false)
    }

    /// A message of node index `i` (None: not a node of the roll call) for tick `tick`; marks
    /// the node heard when it is admitted.
    #[inline]
    pub(super) fn admit(&mut self, i: Option<usize>, tick: u64) -> Admission {
        if tick > self.k {
            return Admission::Early;
        }
        let Some(i) = i.filter(|&i| tick == self.k && self.expected(i)) else {
            return Admission::Stale;
        };
        if self.heard[i] {
            return Admission::Repeated;
        }
        self.heard[i] = true;
        self.missing -= 1;
        Admission::Admitted
    }

    /// Expected nodes not heard from yet.
    #[inline]
    pub(super) fn missing(&self) -> usize {
        self.missing
    }

    /// The expected nodes not heard from yet, in the owner's order.
    pub(super) fn lacking(&self) -> impl Iterator<Item = u32> + '_ {
        self.ids
            .iter()
            .zip(self.expected.iter().zip(&self.heard))
            .filter(|(_, (e, h))| **e && !**h)
            .map(|(&id, _)| id)
    }
}
