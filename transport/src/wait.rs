//! The one way a receiver waits for its next message, for the lockstep's processes and for the
//! benches: busy-poll, block, or the hybrid that measured best on the 2-vCPU machines
//! (`BENCHMARKS.md`): a bounded spin (wins when the sender is on another core and answers within
//! microseconds), then bounded `sched_yield` (wins when the sender shares this core: it gets the
//! CPU at once instead of after a timeslice), then blocking on the transport's wake-up primitive
//! (an iceoryx2 event listener, a channel's `recv_timeout`) so an idle receiver costs nothing.
//! A yield that comes back late means another program's busy task got the CPU: the waiter then
//! parks at once for a while (`YieldGate`), where the lockstep's trials find that this pays
//! (`GateTrial`).
//!
//! [`Waiter`] knows nothing about the transport: it is handed a non-blocking `poll` and a
//! `block(timeout)` and always has a deadline, so a dead peer is an error, never a hang. The
//! lockstep's park-word protocol (`ipc::Parker`) is a `block` built on it.
//! The sender's side of the contract: in `Hybrid` and `Blocking` mode it must signal the wake-up
//! primitive after every send (iceoryx2: `notify()` after `send()`; cheap while the receiver is
//! not blocked, because iceoryx2 only writes its wake-up datagram when the listener has
//! consumed the previous one).

use std::fmt;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// The wait strategy and its budgets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WaitStrategy {
    /// Busy-poll until the message arrives (or the deadline passes). Never sleeps.
    Spin,
    /// Busy-poll for `spin`, then poll + `sched_yield` until `spin + yield_for` has passed, then
    /// block in slices until the deadline.
    Hybrid {
        /// How long to busy-poll first.
        spin: Duration,
        /// How long to poll and `sched_yield` after that, before blocking.
        yield_for: Duration,
    },
    /// Poll once, then block on the wake-up primitive every time.
    Blocking,
}

impl WaitStrategy {
    /// The budgets `shoal bench comm` uses for `hybrid`.
    pub const HYBRID_DEFAULT: WaitStrategy = WaitStrategy::Hybrid {
        spin: Duration::from_micros(2),
        yield_for: Duration::from_micros(100),
    };

    /// The lockstep's processes at full pace: no spin (with more processes than cores a spinning
    /// waiter holds the core its producer needs), 50 µs of yields, then park.
    pub const LOCKSTEP: WaitStrategy = WaitStrategy::Hybrid {
        spin: Duration::ZERO,
        yield_for: Duration::from_micros(50),
    };

    /// `spin`, `hybrid`, `blocking`.
    pub fn name(&self) -> &'static str {
        match self {
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid { .. } => "hybrid",
            WaitStrategy::Blocking => "blocking",
        }
    }

    /// Whether a sender must signal the wake-up primitive for a receiver using this strategy.
    pub fn needs_wakeup(&self) -> bool {
        !matches!(self, WaitStrategy::Spin)
    }
}

/// In which phase waits ended (for a `Hybrid` waiter: how often each budget paid off).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct WakeCounts {
    /// Found by the first poll or during the spin phase.
    pub spin: u64,
    /// Found during the yield phase.
    #[serde(rename = "yield")]
    pub yielded: u64,
    /// Found after (or by) blocking.
    pub blocked: u64,
}

/// Why the generic [`Waiter`] gave up (the run-level error, with what was awaited and for
/// which tick, is `ipc::WaitError`).
#[derive(Debug)]
pub enum WaiterError<E> {
    /// The deadline passed first; the waiter waited this long.
    Timeout(Duration),
    /// `poll` or `block` failed.
    Source(E),
}

impl<E: fmt::Display> fmt::Display for WaiterError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WaiterError::Timeout(d) => write!(f, "nothing arrived within {d:.1?}"),
            WaiterError::Source(e) => write!(f, "{e}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> std::error::Error for WaiterError<E> {}

/// A reusable receive waiter; see the module doc.
#[derive(Debug, Clone)]
pub struct Waiter {
    strategy: WaitStrategy,
    max_block: Duration,
    counts: WakeCounts,
    /// Whether its yields go to the lockstep's peers or to another program's busy task.
    gate: YieldGate,
    /// Whether it obeys its gate (it watches its yields either way).
    gated: bool,
}

/// A `sched_yield` that comes back this late gave the CPU to a task that kept it for a slice; a
/// lockstep peer hands it back within microseconds. Beside two busy loops most late yields took
/// 1–4 ms; with 2 ms as the bound the gate caught too few of them to pay (2 361–2 717 ticks/s).
const LATE_YIELD: Duration = Duration::from_millis(1);
/// The back-off after a late yield on its own.
const FIRST_BACKOFF: Duration = Duration::from_micros(500);
/// The longest back-off: a try costs up to one busy task's slice, once a second at most.
const MAX_BACKOFF: Duration = Duration::from_secs(1);
/// FIRST_BACKOFF · 2^(MAX_LEVEL − 1) ≥ MAX_BACKOFF.
const MAX_LEVEL: u32 = 12;
/// A late yield within this many on-time yields of the last one doubles the back-off.
const PERSIST: u32 = 64;

/// Whether a `Hybrid` waiter yields. Beside a CPU-bound task of another program a yield hands
/// that task the CPU, and on EEVDF nothing takes it back before the next scheduler tick (4 ms
/// at HZ = 250) or a wake-up on that CPU, while a parked waiter is woken at once: beside two
/// busy loops the paper mission ran 4 478–4 761 ticks/s parking at once against 1 938–2 056
/// yielding first (and 10 268 against 31 149 on a quiet machine, where yielding wins). A late
/// yield is the sign. One on its own (the recording threads' bursts in a quiet run, a page
/// fault) costs FIRST_BACKOFF of parking; late yields that keep coming after each back-off mean
/// a busy machine, and the back-off doubles up to MAX_BACKOFF so that the tries cost little.
/// Tried first: a fixed 20 ms back-off (no better than always yielding: nine processes each
/// try every 20 ms) and a fixed 1 s one (a quiet run parked throughout after one late yield at
/// start-up, and for a second after every recording burst: 10 958–11 692 ticks/s).
#[derive(Debug, Clone, Copy, Default)]
struct YieldGate {
    /// No yields before this instant.
    off_until: Option<Instant>,
    /// How many times the back-off has doubled, plus one (0 before the first late yield, which
    /// has no on-time yields before it and so starts at 1).
    level: u32,
    /// On-time yields since the last late one.
    on_time: u32,
}

impl YieldGate {
    fn open(&self, now: Instant) -> bool {
        self.off_until.is_none_or(|t| now >= t)
    }

    /// One yield took `took`, ending at `now`.
    fn observe(&mut self, took: Duration, now: Instant) {
        if took < LATE_YIELD {
            self.on_time = self.on_time.saturating_add(1);
            return;
        }
        self.level = if self.on_time < PERSIST {
            (self.level + 1).min(MAX_LEVEL)
        } else {
            1
        };
        self.on_time = 0;
        let backoff = (FIRST_BACKOFF * (1 << (self.level - 1))).min(MAX_BACKOFF);
        self.off_until = Some(now + backoff);
    }
}

/// Every TRIAL_EVERY ticks, from tick TRIAL_AT on, the lockstep's waiters run TRIAL_TICKS ticks
/// yielding regardless and TRIAL_TICKS obeying their gates, and keep the faster way until the
/// next trial. Ticks, not time, mark the windows, so that every process tries the same way at
/// once (each measures the whole lockstep's pace, which its own choice is only a part of).
/// Windows of 64 ticks (a few ms) misled: the way tried second ran on the scheduler's credit
/// from the first and won beside a build where it loses over a run; 512 chose right beside two
/// busy loops, beside a build and quiet, in every run looked at.
const TRIAL_EVERY: u64 = 16_384;
const TRIAL_AT: u64 = 256;
const TRIAL_TICKS: u64 = 512;

/// Whether the lockstep's waiters obey their yield gates, found by trying both. The gate pays
/// beside CPU-bound loops, where a late yield means the CPU is gone for a slice, and costs
/// beside a build, whose many short tasks give a yielder the CPU back sooner than a parked
/// process is woken; quiet, both ways are alike (measured in `BENCHMARKS.md`). The measured
/// pace decides, not a rule about the load. Sans-IO: the tick and the time are handed in.
#[derive(Debug, Clone, Copy)]
pub struct GateTrial {
    obey: bool,
    /// The first tick and time of the current trial's two windows, each as this process saw it
    /// (a restarted agent may join mid-trial); both are taken when the trial is decided.
    plain_from: Option<(u64, Instant)>,
    gated_from: Option<(u64, Instant)>,
}

impl Default for GateTrial {
    fn default() -> Self {
        GateTrial {
            obey: true,
            plain_from: None,
            gated_from: None,
        }
    }
}

impl GateTrial {
    /// Whether a wait for `tick`, starting at `now`, obeys the gate.
    pub fn obey(&mut self, tick: u64, now: Instant) -> bool {
        let phase = tick % TRIAL_EVERY;
        if phase < TRIAL_AT {
            return self.obey;
        }
        if phase < TRIAL_AT + TRIAL_TICKS {
            self.plain_from.get_or_insert((tick, now));
            return false;
        }
        if phase < TRIAL_AT + 2 * TRIAL_TICKS {
            self.gated_from.get_or_insert((tick, now));
            return true;
        }
        // The first wait after the trial; a process that saw only one window keeps its way.
        // The windows' phases make pk < gk < tick.
        if let (Some((pk, pt)), Some((gk, gt))) = (self.plain_from.take(), self.gated_from.take()) {
            let plain = gt.saturating_duration_since(pt).as_secs_f64() / (gk - pk) as f64;
            let gated = now.saturating_duration_since(gt).as_secs_f64() / (tick - gk) as f64;
            self.obey = gated <= plain;
        }
        self.obey
    }
}

/// Polls between two clock reads in the spin phase of `Hybrid` (its budget is a few µs).
const SPIN_POLLS_PER_CHECK: u32 = 8;

/// Polls between two clock reads in `Spin` mode, and before the first: a clock read is not free
/// (`shoal bench comm` measures it as `clock_read_ns`: tens of ns on a vDSO clock, hundreds where
/// the hypervisor traps `rdtsc`), and a message that arrives during one waits for it to end, so
/// a busy-waiting receiver reads the clock only to notice its deadline.
const SPIN_POLLS_PER_CLOCK: u32 = 256;

/// When a wait gives up.
#[derive(Debug, Clone, Copy)]
enum Until {
    /// At this instant.
    At(Instant),
    /// This long after the wait's first clock read.
    After(Duration),
}

impl Until {
    fn deadline(self, start: Instant) -> Instant {
        match self {
            Until::At(d) => d,
            Until::After(t) => start
                .checked_add(t)
                .unwrap_or_else(|| start + Duration::from_secs(1 << 30)),
        }
    }
}

impl Waiter {
    /// A waiter with `strategy`, blocking at most 50 ms per `block` call.
    pub fn new(strategy: WaitStrategy) -> Self {
        Waiter {
            strategy,
            max_block: Duration::from_millis(50),
            counts: WakeCounts::default(),
            gate: YieldGate::default(),
            gated: true,
        }
    }

    /// The longest single `block` call (default 50 ms); the waiter re-polls after each.
    pub fn with_max_block(mut self, d: Duration) -> Self {
        self.max_block = d.max(Duration::from_micros(1));
        self
    }

    /// Whether a `Hybrid` waiter parks at once while its yields come back late (the default) or
    /// yields regardless; [`GateTrial`] chooses.
    pub fn set_gated(&mut self, gated: bool) {
        self.gated = gated;
    }

    /// Counts since creation or the last [`Waiter::take_counts`].
    pub fn counts(&self) -> WakeCounts {
        self.counts
    }

    /// The counts so far, resetting them.
    pub fn take_counts(&mut self) -> WakeCounts {
        std::mem::take(&mut self.counts)
    }

    /// Wait for the next item. `poll` must not block; `block(t)` may return early (spurious or
    /// stale wake-ups are fine: the waiter polls again) and may itself return an item (a channel's
    /// `recv_timeout`) or `None` (an event listener: the item is then fetched by `poll`).
    pub fn wait<T, E>(
        &mut self,
        deadline: Instant,
        poll: impl FnMut() -> Result<Option<T>, E>,
        block: impl FnMut(Duration) -> Result<Option<T>, E>,
    ) -> Result<T, WaiterError<E>> {
        self.wait_until(Until::At(deadline), poll, block)
    }

    /// [`Waiter::wait`] with a timeout instead of a deadline, counted from the wait's first clock
    /// read: a wait whose first poll finds the item reads no clock (and neither does the caller,
    /// who computes no deadline), and a `Spin` wait reads none before its first
    /// `SPIN_POLLS_PER_CLOCK` polls (256), so the timeout may start that many polls late.
    pub fn wait_for<T, E>(
        &mut self,
        timeout: Duration,
        poll: impl FnMut() -> Result<Option<T>, E>,
        block: impl FnMut(Duration) -> Result<Option<T>, E>,
    ) -> Result<T, WaiterError<E>> {
        self.wait_until(Until::After(timeout), poll, block)
    }

    fn wait_until<T, E>(
        &mut self,
        until: Until,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
        block: impl FnMut(Duration) -> Result<Option<T>, E>,
    ) -> Result<T, WaiterError<E>> {
        if let Some(v) = poll().map_err(WaiterError::Source)? {
            self.counts.spin += 1;
            return Ok(v);
        }
        if self.strategy == WaitStrategy::Spin {
            let mut start = None;
            loop {
                for _ in 0..SPIN_POLLS_PER_CLOCK {
                    if let Some(v) = poll().map_err(WaiterError::Source)? {
                        self.counts.spin += 1;
                        return Ok(v);
                    }
                    std::hint::spin_loop();
                }
                let now = Instant::now();
                let start = *start.get_or_insert(now);
                if now >= until.deadline(start) {
                    return Err(WaiterError::Timeout(now.saturating_duration_since(start)));
                }
            }
        }
        let start = Instant::now();
        let deadline = until.deadline(start);
        let timeout = |now: Instant| WaiterError::Timeout(now.saturating_duration_since(start));
        match self.strategy {
            WaitStrategy::Hybrid { spin, yield_for } => {
                let spin_end = start + spin;
                let yield_end = spin_end + yield_for;
                let mut now = start;
                while now < spin_end {
                    for _ in 0..SPIN_POLLS_PER_CHECK {
                        if let Some(v) = poll().map_err(WaiterError::Source)? {
                            self.counts.spin += 1;
                            return Ok(v);
                        }
                        std::hint::spin_loop();
                    }
                    now = Instant::now();
                    if now >= deadline {
                        return Err(timeout(now));
                    }
                }
                if self.gated && !self.gate.open(now) {
                    return self.block_phase(start, deadline, poll, block);
                }
                while now < yield_end {
                    let before = now;
                    std::thread::yield_now();
                    now = Instant::now();
                    // Counted even when the message came meanwhile: its producer ran only
                    // after the other task's slice. (`before` was read before the last poll,
                    // which the interval covers too: a few hundred ns against LATE_YIELD.)
                    self.gate
                        .observe(now.saturating_duration_since(before), now);
                    if let Some(v) = poll().map_err(WaiterError::Source)? {
                        self.counts.yielded += 1;
                        return Ok(v);
                    }
                    if now >= deadline {
                        return Err(timeout(now));
                    }
                    if self.gated && !self.gate.open(now) {
                        break;
                    }
                }
                self.block_phase(start, deadline, poll, block)
            }
            WaitStrategy::Spin | WaitStrategy::Blocking => {
                self.block_phase(start, deadline, poll, block)
            }
        }
    }

    fn block_phase<T, E>(
        &mut self,
        start: Instant,
        deadline: Instant,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
        mut block: impl FnMut(Duration) -> Result<Option<T>, E>,
    ) -> Result<T, WaiterError<E>> {
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(WaiterError::Timeout(now.saturating_duration_since(start)));
            }
            let slice = (deadline - now).min(self.max_block);
            if let Some(v) = block(slice).map_err(WaiterError::Source)? {
                self.counts.blocked += 1;
                return Ok(v);
            }
            if let Some(v) = poll().map_err(WaiterError::Source)? {
                self.counts.blocked += 1;
                return Ok(v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ON_TIME: Duration = Duration::from_micros(5);

    #[test]
    fn a_hybrid_waiter_behind_a_closed_gate_parks_without_yielding() {
        let strategy = WaitStrategy::Hybrid {
            spin: Duration::ZERO,
            yield_for: Duration::from_secs(5),
        };
        for (closed, obeyed) in [(false, true), (true, true), (true, false)] {
            let mut w = Waiter::new(strategy);
            w.set_gated(obeyed);
            if closed {
                w.gate.observe(LATE_YIELD, Instant::now());
            }
            // Only a closed gate that is obeyed skips the yields.
            let closed = closed && obeyed;
            let polls = Cell::new(0u32);
            let r = w.wait(
                Instant::now() + Duration::from_secs(10),
                || {
                    polls.set(polls.get() + 1);
                    Ok::<_, ()>((polls.get() > 1).then_some(1))
                },
                |_| Ok(Some(2)),
            );
            // Open: the poll after the first yield finds the item (even if that yield was late);
            // closed: the first block gives it.
            assert_eq!(r.ok(), Some(if closed { 2 } else { 1 }), "closed {closed}");
            assert_eq!(w.counts().yielded, u64::from(!closed));
            assert_eq!(w.counts().blocked, u64::from(closed));
        }
    }

    /// Run the trial of `epoch` from `t0`, each tick of its plain window taking `plain` and
    /// each of its gated window `gated`, up to the first tick after it.
    fn trial_in(t: &mut GateTrial, epoch: u64, t0: Instant, plain: Duration, gated: Duration) {
        let base = epoch * TRIAL_EVERY + TRIAL_AT;
        let mut now = t0;
        for k in base..base + TRIAL_TICKS {
            assert!(!t.obey(k, now), "tick {k} is in the plain window");
            now += plain;
        }
        for k in base + TRIAL_TICKS..base + 2 * TRIAL_TICKS {
            assert!(t.obey(k, now), "tick {k} is in the gated window");
            now += gated;
        }
        t.obey(base + 2 * TRIAL_TICKS, now);
    }

    #[test]
    fn the_trial_keeps_the_faster_way_until_the_next_one() {
        let us = Duration::from_micros;
        let t0 = Instant::now();
        let mut t = GateTrial::default();
        assert!(t.obey(0, t0), "obeys the gate before the first trial");
        assert!(t.obey(TRIAL_AT - 1, t0));
        trial_in(&mut t, 0, t0, us(20), us(21));
        assert!(
            !t.obey(TRIAL_AT + 2 * TRIAL_TICKS + 1, t0),
            "plain was faster"
        );
        assert!(
            !t.obey(TRIAL_EVERY + TRIAL_AT - 1, t0),
            "until the next trial"
        );
        trial_in(&mut t, 1, t0, us(400), us(190));
        assert!(
            t.obey(TRIAL_EVERY + TRIAL_AT + 2 * TRIAL_TICKS + 1, t0),
            "gated was faster"
        );
        // A tie keeps the gate.
        trial_in(&mut t, 2, t0, us(30), us(30));
        assert!(t.obey(3 * TRIAL_EVERY - 1, t0));
    }

    #[test]
    fn a_trial_seen_only_in_part_changes_nothing() {
        let us = Duration::from_micros;
        let t0 = Instant::now();
        let mut t = GateTrial::default();
        trial_in(&mut t, 0, t0, us(20), us(40));
        assert!(!t.obey(TRIAL_AT + 2 * TRIAL_TICKS, t0));
        // A process that joins in epoch 1's gated window (a restarted agent) has no plain
        // window of that epoch to compare with, and the one of epoch 0 does not count.
        let late = TRIAL_EVERY + TRIAL_AT + TRIAL_TICKS + 10;
        assert!(t.obey(late, t0));
        assert!(
            !t.obey(late + TRIAL_TICKS, t0 + Duration::from_secs(5)),
            "kept plain"
        );
    }

    #[test]
    fn on_time_yields_keep_the_gate_open() {
        let t0 = Instant::now();
        let mut g = YieldGate::default();
        for i in 0..1000 {
            g.observe(ON_TIME, t0 + ON_TIME * i);
        }
        assert!(g.open(t0 + ON_TIME * 1000));
        assert_eq!(g.level, 0);
    }

    #[test]
    fn a_late_yield_on_its_own_closes_the_gate_for_the_first_backoff() {
        let t0 = Instant::now();
        let mut g = YieldGate::default();
        g.observe(LATE_YIELD - Duration::from_nanos(1), t0);
        assert!(g.open(t0), "just under the bound is on time");
        g.observe(LATE_YIELD, t0);
        assert!(!g.open(t0 + FIRST_BACKOFF - Duration::from_nanos(1)));
        assert!(g.open(t0 + FIRST_BACKOFF));
    }

    #[test]
    fn late_yields_that_keep_coming_double_the_backoff_up_to_its_cap() {
        let mut now = Instant::now();
        let mut g = YieldGate::default();
        let mut backoffs = Vec::new();
        for _ in 0..16 {
            g.observe(LATE_YIELD, now);
            let until = g.off_until.expect("closed");
            backoffs.push(until - now);
            // The try after the back-off: a few on-time yields, then a late one again.
            now = until;
            for _ in 0..PERSIST - 1 {
                g.observe(ON_TIME, now);
            }
        }
        let ms = |d: &Duration| d.as_micros() as f64 / 1000.0;
        let got: Vec<f64> = backoffs.iter().map(ms).collect();
        assert_eq!(
            &got[..4],
            &[0.5, 1.0, 2.0, 4.0],
            "doubling from FIRST_BACKOFF: {got:?}"
        );
        assert_eq!(backoffs[10], Duration::from_micros(512_000));
        assert!(backoffs[11..].iter().all(|&b| b == MAX_BACKOFF), "{got:?}");
    }

    #[test]
    fn a_late_yield_after_enough_on_time_ones_starts_again_at_the_first_backoff() {
        let t0 = Instant::now();
        let mut g = YieldGate::default();
        g.observe(LATE_YIELD, t0);
        g.observe(LATE_YIELD, t0);
        g.observe(LATE_YIELD, t0);
        assert_eq!(g.off_until, Some(t0 + FIRST_BACKOFF * 4));
        let t1 = t0 + Duration::from_secs(1);
        for _ in 0..PERSIST {
            g.observe(ON_TIME, t1);
        }
        g.observe(LATE_YIELD, t1);
        assert_eq!(g.off_until, Some(t1 + FIRST_BACKOFF));
    }
    use std::cell::Cell;

    fn run(
        strategy: WaitStrategy,
        ready_after_polls: u32,
    ) -> (Result<u32, WaiterError<()>>, Waiter) {
        let mut w = Waiter::new(strategy).with_max_block(Duration::from_millis(1));
        let polls = Cell::new(0u32);
        let r = w.wait(
            Instant::now() + Duration::from_millis(200),
            || {
                polls.set(polls.get() + 1);
                Ok::<_, ()>((polls.get() > ready_after_polls).then_some(7))
            },
            |d| {
                std::thread::sleep(d);
                Ok(None)
            },
        );
        (r, w)
    }

    #[test]
    fn immediate_item_counts_as_spin() {
        for s in [
            WaitStrategy::Spin,
            WaitStrategy::HYBRID_DEFAULT,
            WaitStrategy::Blocking,
        ] {
            let (r, w) = run(s, 0);
            assert_eq!(r.unwrap(), 7);
            assert_eq!(w.counts().spin, 1, "{s:?}");
        }
    }

    #[test]
    fn an_item_found_while_spinning_counts_as_spin() {
        // A spin budget far longer than 20 polls take: the item comes within it, whatever the
        // machine's speed, and neither the yield nor the block phase is reached.
        let hybrid = WaitStrategy::Hybrid {
            spin: Duration::from_secs(10),
            yield_for: Duration::ZERO,
        };
        for s in [WaitStrategy::Spin, hybrid] {
            let (r, w) = run(s, 20);
            assert_eq!(r.unwrap(), 7);
            let c = w.counts();
            assert_eq!((c.spin, c.yielded, c.blocked), (1, 0, 0), "{s:?}");
        }
    }

    #[test]
    fn blocking_blocks_then_polls() {
        let (r, w) = run(WaitStrategy::Blocking, 3);
        assert_eq!(r.unwrap(), 7);
        assert_eq!(w.counts().blocked, 1);
    }

    #[test]
    fn hybrid_with_zero_budgets_blocks() {
        let s = WaitStrategy::Hybrid {
            spin: Duration::ZERO,
            yield_for: Duration::ZERO,
        };
        let (r, w) = run(s, 5);
        assert_eq!(r.unwrap(), 7);
        assert_eq!(w.counts().blocked, 1);
    }

    #[test]
    fn a_silent_source_times_out() {
        for s in [
            WaitStrategy::Spin,
            WaitStrategy::HYBRID_DEFAULT,
            WaitStrategy::Blocking,
        ] {
            let mut w = Waiter::new(s).with_max_block(Duration::from_millis(2));
            let r: Result<(), _> = w.wait(
                Instant::now() + Duration::from_millis(20),
                || Ok::<_, ()>(None),
                |d| {
                    std::thread::sleep(d);
                    Ok(None)
                },
            );
            assert!(matches!(r, Err(WaiterError::Timeout(_))), "{s:?}");
        }
    }

    #[test]
    fn wait_for_times_out_and_finds_late_items() {
        for s in [
            WaitStrategy::Spin,
            WaitStrategy::HYBRID_DEFAULT,
            WaitStrategy::Blocking,
        ] {
            let mut w = Waiter::new(s).with_max_block(Duration::from_millis(2));
            let t = Instant::now();
            let r: Result<(), _> = w.wait_for(
                Duration::from_millis(20),
                || Ok::<_, ()>(None),
                |d| {
                    std::thread::sleep(d);
                    Ok(None)
                },
            );
            assert!(matches!(r, Err(WaiterError::Timeout(_))), "{s:?}");
            assert!(t.elapsed() >= Duration::from_millis(20), "{s:?}");
            // An item after more polls than a spin takes between two clock reads.
            let polls = Cell::new(0u32);
            let r = w.wait_for(
                Duration::from_secs(5),
                || {
                    polls.set(polls.get() + 1);
                    Ok::<_, ()>((polls.get() > 1000).then_some(9))
                },
                |_| Ok(None),
            );
            assert_eq!(r.unwrap(), 9, "{s:?}");
        }
    }

    #[test]
    fn block_may_deliver_the_item() {
        let mut w = Waiter::new(WaitStrategy::Blocking);
        let r = w.wait(
            Instant::now() + Duration::from_millis(100),
            || Ok::<_, ()>(None),
            |_| Ok(Some(3)),
        );
        assert_eq!(r.unwrap(), 3);
        assert_eq!(w.counts().blocked, 1);
    }
}
