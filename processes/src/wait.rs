//! The one way a receiver waits for its next message, for the lockstep's processes and for the
//! benches: busy-poll, block, or the hybrid that measured best on the 2-vCPU machines
//! (`BENCHMARKS.md`): a bounded spin (wins when the sender is on another core and answers within
//! microseconds), then bounded `sched_yield` (wins when the sender shares this core: it gets the
//! CPU at once instead of after a timeslice), then blocking on the transport's wake-up primitive
//! (an iceoryx2 event listener, a channel's `recv_timeout`) so an idle receiver costs nothing.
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

/// A wait that did not end with a message.
#[derive(Debug)]
pub enum WaitError<E> {
    /// The deadline passed first; the waiter waited this long.
    Timeout(Duration),
    /// `poll` or `block` failed.
    Source(E),
}

impl<E: fmt::Display> fmt::Display for WaitError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WaitError::Timeout(d) => write!(f, "nothing arrived within {d:.1?}"),
            WaitError::Source(e) => write!(f, "{e}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> std::error::Error for WaitError<E> {}

/// A reusable receive waiter; see the module doc.
#[derive(Debug, Clone)]
pub struct Waiter {
    strategy: WaitStrategy,
    max_block: Duration,
    counts: WakeCounts,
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
        }
    }

    /// The longest single `block` call (default 50 ms); the waiter re-polls after each.
    pub fn with_max_block(mut self, d: Duration) -> Self {
        self.max_block = d.max(Duration::from_micros(1));
        self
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
    ) -> Result<T, WaitError<E>> {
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
    ) -> Result<T, WaitError<E>> {
        self.wait_until(Until::After(timeout), poll, block)
    }

    fn wait_until<T, E>(
        &mut self,
        until: Until,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
        block: impl FnMut(Duration) -> Result<Option<T>, E>,
    ) -> Result<T, WaitError<E>> {
        if let Some(v) = poll().map_err(WaitError::Source)? {
            self.counts.spin += 1;
            return Ok(v);
        }
        if self.strategy == WaitStrategy::Spin {
            let mut start = None;
            loop {
                for _ in 0..SPIN_POLLS_PER_CLOCK {
                    if let Some(v) = poll().map_err(WaitError::Source)? {
                        self.counts.spin += 1;
                        return Ok(v);
                    }
                    std::hint::spin_loop();
                }
                let now = Instant::now();
                let start = *start.get_or_insert(now);
                if now >= until.deadline(start) {
                    return Err(WaitError::Timeout(now.saturating_duration_since(start)));
                }
            }
        }
        let start = Instant::now();
        let deadline = until.deadline(start);
        let timeout = |now: Instant| WaitError::Timeout(now.saturating_duration_since(start));
        match self.strategy {
            WaitStrategy::Hybrid { spin, yield_for } => {
                let spin_end = start + spin;
                let yield_end = spin_end + yield_for;
                let mut now = start;
                while now < spin_end {
                    for _ in 0..SPIN_POLLS_PER_CHECK {
                        if let Some(v) = poll().map_err(WaitError::Source)? {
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
                while now < yield_end {
                    std::thread::yield_now();
                    if let Some(v) = poll().map_err(WaitError::Source)? {
                        self.counts.yielded += 1;
                        return Ok(v);
                    }
                    now = Instant::now();
                    if now >= deadline {
                        return Err(timeout(now));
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
    ) -> Result<T, WaitError<E>> {
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(WaitError::Timeout(now.saturating_duration_since(start)));
            }
            let slice = (deadline - now).min(self.max_block);
            if let Some(v) = block(slice).map_err(WaitError::Source)? {
                self.counts.blocked += 1;
                return Ok(v);
            }
            if let Some(v) = poll().map_err(WaitError::Source)? {
                self.counts.blocked += 1;
                return Ok(v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    fn run(strategy: WaitStrategy, ready_after_polls: u32) -> (Result<u32, WaitError<()>>, Waiter) {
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
            assert!(matches!(r, Err(WaitError::Timeout(_))), "{s:?}");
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
            assert!(matches!(r, Err(WaitError::Timeout(_))), "{s:?}");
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
