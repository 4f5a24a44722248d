//! The one threaded wrapper of the recording: a worker (the recorder, the MCAP writer) runs on a
//! thread of its own and is fed batches of items over a bounded channel, so that formatting,
//! hashing and compressing never sit in the engine's tick loop. A failed worker stops its thread;
//! the next call on the wrapper joins it and returns its error.
//!
//! The worker's thread runs in the background while it keeps up: as `SCHED_IDLE` while its queue
//! is empty, so that it takes only CPU time nothing else wants and never preempts the engine's
//! thread or a lockstep process; the feeding side moves it back to `SCHED_OTHER` once half its
//! queue is full and whenever it waits for the worker (a flush, the end), so that a busy machine
//! slows the recording down no more than before instead of starving it (docs/decisions.md,
//! "Outputs").

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, Sender, bounded};

/// Set `tid`'s scheduling policy (0: the calling thread); false if the kernel refused.
fn set_policy(tid: libc::pid_t, policy: libc::c_int) -> bool {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler reads the parameter we own; a stale tid is refused (ESRCH).
    unsafe { libc::sched_setscheduler(tid, policy, &param) == 0 }
}

/// The worker thread's policy as the feeding side steers it.
struct Background {
    /// The worker's thread id, once it has shown it can go back to `SCHED_OTHER` (0 until then,
    /// and for good if it cannot).
    tid: Arc<AtomicI32>,
    idle: bool,
    /// Queue length at which the worker is moved back to `SCHED_OTHER`.
    high: usize,
}

impl Background {
    /// On the worker's thread at its start: go idle if the way back is allowed (an unprivileged
    /// thread may return to `SCHED_OTHER` within its RLIMIT_NICE; tried once, so that a worker
    /// is never left idle without it).
    fn enter(tid: &AtomicI32) {
        if set_policy(0, libc::SCHED_IDLE)
            && set_policy(0, libc::SCHED_OTHER)
            && set_policy(0, libc::SCHED_IDLE)
        {
            // SAFETY: gettid has no preconditions.
            tid.store(unsafe { libc::gettid() }, Ordering::Release);
        } else {
            let _ = set_policy(0, libc::SCHED_OTHER);
        }
    }

    /// Back to `SCHED_OTHER` before the feeder waits for the worker (a flush, the end): an idle
    /// worker would drain its queue only when nothing else wants the CPU.
    fn promote(&mut self) {
        self.steer(usize::MAX);
    }

    /// Before a hand-over, with `queued` batches waiting: back to `SCHED_OTHER` from half the
    /// queue on, idle again once the worker has caught up.
    fn steer(&mut self, queued: usize) {
        let tid = self.tid.load(Ordering::Acquire);
        if tid == 0 {
            return;
        }
        if self.idle && queued >= self.high {
            if set_policy(tid, libc::SCHED_OTHER) {
                self.idle = false;
            }
        } else if !self.idle && queued == 0 && set_policy(tid, libc::SCHED_IDLE) {
            self.idle = true;
        }
    }
}

/// Buffers that go back to the side that fills them once a worker is done with them: a buffer
/// allocated on one thread and freed on the other costs both glibc's allocator time (perf,
/// docs/decisions.md "Outputs"). Sized for what a full queue holds, so that a worker that fell
/// behind (idle, see [`Background`]) does not leave its feeder allocating again.
#[derive(Debug, Clone)]
pub(crate) struct Pool<T> {
    tx: Sender<T>,
    rx: Receiver<T>,
}

/// The most bytes of record buffers a pool keeps: a full queue of a large swarm's ticks is
/// hundreds of MB, which a pool must not hold for the rest of the run.
pub(crate) const POOL_BYTES: usize = 64 << 20;

/// Buffers a pool keeps: `wanted`, or fewer when each holds `bytes_each` bytes and `wanted` of
/// them would pass [`POOL_BYTES`] (never fewer than `floor`).
pub(crate) fn pool_capacity(wanted: usize, floor: usize, bytes_each: usize) -> usize {
    (POOL_BYTES / bytes_each.max(1)).clamp(floor.min(wanted), wanted)
}

impl<T: Default> Pool<T> {
    /// A pool that keeps up to `capacity` buffers; more are freed.
    pub(crate) fn new(capacity: usize) -> Self {
        let (tx, rx) = bounded(capacity);
        Self { tx, rx }
    }

    /// A kept buffer, or a new empty one.
    pub(crate) fn take(&self) -> T {
        self.rx.try_recv().unwrap_or_default()
    }

    /// Keep `buf` for a later [`take`](Self::take) (freed when the pool is full).
    pub(crate) fn give(&self, buf: T) {
        let _ = self.tx.try_send(buf);
    }
}

/// What runs on the thread.
pub(crate) trait Worker: Send + 'static {
    /// One unit of work, sent across.
    type Item: Send + 'static;
    /// What the worker hands back when it is finished.
    type Output: Send + 'static;
    /// Do one item.
    fn item(&mut self, item: Self::Item) -> io::Result<()>;
    /// Make everything so far durable.
    fn flush(&mut self) -> io::Result<()>;
    /// The last call: close the files.
    fn finish(self) -> io::Result<Self::Output>;
}

enum Message<I> {
    Items(Vec<I>),
    Flush(Sender<io::Result<()>>),
}

/// A [`Worker`] on its own thread.
pub(crate) struct Threaded<W: Worker> {
    tx: Option<Sender<Message<W::Item>>>,
    batch: Vec<W::Item>,
    batch_len: usize,
    handle: Option<JoinHandle<io::Result<W::Output>>>,
    name: &'static str,
    /// Hand a batch over once its first item waited this long, full or not.
    max_delay: Option<Duration>,
    /// When the batch's first item came.
    batch_started: Option<Instant>,
    background: Background,
}

impl<W: Worker> Threaded<W> {
    /// Start `worker` on a thread called `name`; items are handed over `batch_len` at a time,
    /// at most `queue` batches ahead of the worker.
    pub(crate) fn spawn(
        worker: W,
        name: &'static str,
        batch_len: usize,
        queue: usize,
    ) -> io::Result<Self> {
        Self::spawn_with_delay(worker, name, batch_len, queue, None)
    }

    /// [`spawn`](Self::spawn), and with `max_delay` a batch is also handed over (at the next
    /// push) once its first item waited that long.
    pub(crate) fn spawn_with_delay(
        mut worker: W,
        name: &'static str,
        batch_len: usize,
        queue: usize,
        max_delay: Option<Duration>,
    ) -> io::Result<Self> {
        let (tx, rx) = bounded::<Message<W::Item>>(queue);
        let tid = Arc::new(AtomicI32::new(0));
        let worker_tid = tid.clone();
        let handle = std::thread::Builder::new().name(name.into()).spawn(
            move || -> io::Result<W::Output> {
                Background::enter(&worker_tid);
                for msg in rx {
                    match msg {
                        Message::Items(items) => {
                            for item in items {
                                worker.item(item)?;
                            }
                        }
                        Message::Flush(done) => {
                            let _ = done.send(worker.flush());
                        }
                    }
                }
                worker.finish()
            },
        )?;
        Ok(Self {
            tx: Some(tx),
            batch: Vec::with_capacity(batch_len),
            batch_len: batch_len.max(1),
            handle: Some(handle),
            name,
            max_delay,
            batch_started: None,
            background: Background {
                tid,
                idle: true,
                high: queue.div_ceil(2),
            },
        })
    }

    fn send(&mut self, msg: Message<W::Item>) -> io::Result<()> {
        let Some(tx) = self.tx.as_ref() else {
            return Err(self.join_error());
        };
        // Steered before the send, which blocks on a full queue: by then the worker must run at
        // its fair share.
        self.background.steer(tx.len());
        if tx.send(msg).is_ok() {
            Ok(())
        } else {
            Err(self.join_error())
        }
    }

    /// The thread stopped early: it failed; join it for its error.
    fn join_error(&mut self) -> io::Error {
        self.tx = None;
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => e,
            _ => io::Error::other(format!("the {} thread stopped", self.name)),
        }
    }

    fn send_batch(&mut self) -> io::Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        self.batch_started = None;
        let full = std::mem::replace(&mut self.batch, Vec::with_capacity(self.batch_len));
        self.send(Message::Items(full))
    }

    /// Queue one item.
    pub(crate) fn push(&mut self, item: W::Item) -> io::Result<()> {
        self.batch.push(item);
        let due = match self.max_delay {
            None => false,
            Some(d) => {
                let now = Instant::now();
                now.duration_since(*self.batch_started.get_or_insert(now)) >= d
            }
        };
        if due || self.batch.len() >= self.batch_len {
            self.send_batch()?;
        }
        Ok(())
    }

    /// Hand over everything queued and wait until the worker made it durable.
    pub(crate) fn flush(&mut self) -> io::Result<()> {
        self.send_batch()?;
        let (done_tx, done_rx) = bounded(1);
        self.send(Message::Flush(done_tx))?;
        self.background.promote();
        done_rx.recv().map_err(|_| self.join_error())?
    }

    /// Hand over everything queued, let the worker finish and return what it made.
    pub(crate) fn finish(mut self) -> io::Result<W::Output> {
        self.send_batch()?;
        self.background.promote();
        self.tx = None;
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            _ => Err(io::Error::other(format!(
                "the {} thread panicked",
                self.name
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pool_keeps_what_the_queue_holds_unless_that_passes_its_memory_bound() {
        // The paper mission: six ~0.5 KB records a tick, the whole queue fits.
        assert_eq!(pool_capacity(8448, 256, 6 * 500), 8448);
        // 250 followers: 125 KB a tick, 64 MiB hold 536 ticks.
        assert_eq!(pool_capacity(8448, 256, 250 * 500), 536);
        // Never below the floor, never above what is wanted.
        assert_eq!(pool_capacity(8448, 256, 64 << 20), 256);
        assert_eq!(pool_capacity(100, 256, 1), 100);
        let pool: Pool<Vec<u8>> = Pool::new(1);
        pool.give(vec![1]);
        pool.give(vec![2]);
        assert_eq!(
            pool.take(),
            vec![1],
            "the first buffer kept, the second freed"
        );
        assert!(
            pool.take().is_empty(),
            "an empty pool hands out a new buffer"
        );
    }

    /// Sums numbers; fails on a negative one.
    struct Sum(i64);

    impl Worker for Sum {
        type Item = i64;
        type Output = i64;
        fn item(&mut self, x: i64) -> io::Result<()> {
            if x < 0 {
                return Err(io::Error::other(format!("negative: {x}")));
            }
            self.0 += x;
            Ok(())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
        fn finish(self) -> io::Result<i64> {
            Ok(self.0)
        }
    }

    #[test]
    fn every_item_reaches_the_worker_in_order_and_its_error_comes_back() {
        let mut t = Threaded::spawn(Sum(0), "sum", 3, 2).expect("spawn");
        for x in 1..=10 {
            t.push(x).expect("push");
        }
        t.flush().expect("flush");
        assert_eq!(t.finish().expect("finish"), 55);

        let mut bad = Threaded::spawn(Sum(0), "sum", 1, 1).expect("spawn");
        bad.push(-4).expect("queued before the worker fails");
        let err = (0..100)
            .find_map(|x| bad.push(x).err())
            .or_else(|| bad.flush().err())
            .expect("the worker's failure surfaces");
        assert!(err.to_string().contains("negative: -4"), "{err}");
    }

    /// The worker idles in the background while it keeps up, is moved back to `SCHED_OTHER`
    /// once half its queue waits or the feeder waits for it, and idles again once it has caught
    /// up.
    #[test]
    fn a_worker_idles_while_it_keeps_up_and_runs_normally_when_behind() {
        use std::sync::atomic::AtomicBool;

        /// Holds every item until released.
        struct Gate(Arc<AtomicBool>);
        impl Worker for Gate {
            type Item = ();
            type Output = ();
            fn item(&mut self, (): ()) -> io::Result<()> {
                while !self.0.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Ok(())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
            fn finish(self) -> io::Result<()> {
                Ok(())
            }
        }
        let open = Arc::new(AtomicBool::new(false));
        let mut t = Threaded::spawn(Gate(open.clone()), "gate", 1, 4).expect("spawn");
        let policy = |t: &Threaded<Gate>| {
            // SAFETY: sched_getscheduler only reads the thread's policy.
            unsafe { libc::sched_getscheduler(t.background.tid.load(Ordering::Acquire)) }
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        while t.background.tid.load(Ordering::Acquire) == 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_ne!(
            t.background.tid.load(Ordering::Acquire),
            0,
            "this machine lets a thread go back from SCHED_IDLE"
        );
        assert_eq!(policy(&t), libc::SCHED_IDLE);
        // The first item holds the worker; the next ones wait in the queue.
        for _ in 0..4 {
            t.push(()).expect("push");
        }
        assert_eq!(policy(&t), libc::SCHED_OTHER, "behind by half its queue");
        open.store(true, Ordering::Release);
        t.flush().expect("flush");
        assert_eq!(
            policy(&t),
            libc::SCHED_OTHER,
            "waited for at its fair share"
        );
        t.push(()).expect("push");
        assert_eq!(policy(&t), libc::SCHED_IDLE, "caught up");
        t.finish().expect("finish");
    }

    /// With a delay, a batch far from full still reaches the worker: a push after the delay
    /// hands it over.
    #[test]
    fn a_delayed_batch_is_handed_over_before_it_is_full() {
        use std::sync::Arc;
        use std::sync::atomic::{AtomicI64, Ordering};

        struct Seen(Arc<AtomicI64>);
        impl Worker for Seen {
            type Item = i64;
            type Output = ();
            fn item(&mut self, x: i64) -> io::Result<()> {
                self.0.fetch_add(x, Ordering::SeqCst);
                Ok(())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
            fn finish(self) -> io::Result<()> {
                Ok(())
            }
        }
        let seen = Arc::new(AtomicI64::new(0));
        let mut t = Threaded::spawn_with_delay(
            Seen(seen.clone()),
            "seen",
            1000,
            4,
            Some(Duration::from_millis(1)),
        )
        .expect("spawn");
        t.push(1).expect("push");
        std::thread::sleep(Duration::from_millis(5));
        t.push(2).expect("push");
        let deadline = Instant::now() + Duration::from_secs(30);
        while seen.load(Ordering::SeqCst) != 3 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(
            seen.load(Ordering::SeqCst),
            3,
            "both items reached the worker"
        );
        t.finish().expect("finish");
    }
}
