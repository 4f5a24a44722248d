//! One side ("end") of each transport of `shoal bench comm`, and the bench wire format: every
//! frame starts with a [`Header`]; typed frames wrap the project's own messages.

use std::fmt::Debug;
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail, ensure};
use crossbeam::channel::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shoal_protocol::{Delivery, LeaderEstimate, StateSample, VehicleState};

use super::super::monotonic_ns;
use super::{BATCH, Payload, SMALL, WAIT_DEADLINE};
use shoal_transport::wait::{WaitStrategy, Waiter, WaiterError, WakeCounts};

// ---------------------------------------------------------------------------------------------
// Wire: header and typed frames

/// The bench header at the start of every frame (32 bytes: the instrumentation a frame carries
/// beyond its payload; an untouched frame writes nothing else). Timestamps are CLOCK_MONOTONIC ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub(crate) struct Header {
    pub kind: u16,
    /// Pong: the CPU the peer ran on when it saw the ping (`u16::MAX`: unknown).
    pub cpu: u16,
    /// Length of the whole frame in bytes.
    pub len: u32,
    /// Ping / pong sequence number; in an ack, the number of batch frames received.
    pub seq: u64,
    /// When the writer of this frame started to produce it (before its loan).
    pub t_send: u64,
    /// Pong: the ping's one-hop latency as the peer measured it (its arrival − its `t_send`).
    pub fwd_ns: u64,
}

/// The CPU the calling thread runs on now (`u16::MAX` if unknown).
pub(super) fn current_cpu() -> u16 {
    // SAFETY: sched_getcpu has no preconditions.
    let c = unsafe { libc::sched_getcpu() };
    u16::try_from(c).unwrap_or(u16::MAX)
}

pub(super) const HDR: usize = std::mem::size_of::<Header>();

pub(super) const PING: u16 = 1;
pub(super) const PONG: u16 = 2;
pub(super) const BATCH_FRAME: u16 = 3;
pub(super) const BATCH_END: u16 = 4;
pub(super) const ACK: u16 = 5;
pub(super) const STOP: u16 = 6;
pub(super) const READY: u16 = 7;

pub(super) fn header(kind: u16, seq: u64) -> Header {
    Header {
        kind,
        seq,
        ..Header::default()
    }
}

/// A typed bench frame: the bench header plus one of the project's messages.
pub(crate) trait Frame: Copy + Debug + Send + ZeroCopySend + 'static {
    const NAME: &'static str;
    /// A frame with every field written (derived from `seq`).
    fn make(seq: u64) -> Self;
    fn hdr(&self) -> Header;
    fn set_hdr(&mut self, h: Header);
}

/// `VehicleState` (plant state at t_k) as a bench frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub(crate) struct StateFrame {
    pub hdr: Header,
    pub msg: VehicleState,
}

/// `Delivery` (a sample copy handed to a receiver) as a bench frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub(crate) struct DeliveryFrame {
    pub hdr: Header,
    pub msg: Delivery,
}

pub(super) fn dof6(x: f64) -> [f64; 6] {
    [x, x + 1.0, x + 2.0, x + 3.0, x + 4.0, x + 5.0]
}

impl Frame for StateFrame {
    const NAME: &'static str = "VehicleState";
    fn make(seq: u64) -> Self {
        let x = seq as f64;
        StateFrame {
            hdr: Header::default(),
            msg: VehicleState {
                id: seq as u32,
                dof: 6,
                eta: dof6(x),
                nu: dof6(-x),
            },
        }
    }
    fn hdr(&self) -> Header {
        self.hdr
    }
    fn set_hdr(&mut self, h: Header) {
        self.hdr = h;
    }
}

impl Frame for DeliveryFrame {
    const NAME: &'static str = "Delivery";
    fn make(seq: u64) -> Self {
        let x = seq as f64;
        DeliveryFrame {
            hdr: Header::default(),
            msg: Delivery {
                to: seq as u32,
                from: seq as u32 ^ 1,
                arrival_t: x * 0.1,
                sample: StateSample {
                    sender: seq as u32 ^ 1,
                    hold: 0,
                    seq,
                    t_sent: x * 0.1 - 0.05,
                    eta: dof6(x),
                    eta_dot: dof6(-x),
                    leader: LeaderEstimate {
                        t_origin: x * 0.1 - 0.1,
                        eta: dof6(2.0 * x),
                        eta_dot: dof6(3.0 * x),
                        eta_ddot: dof6(4.0 * x),
                        valid: 1,
                        _pad: 0,
                    },
                },
            },
        }
    }
    fn hdr(&self) -> Header {
        self.hdr
    }
    fn set_hdr(&mut self, h: Header) {
        self.hdr = h;
    }
}

// ---------------------------------------------------------------------------------------------
// Ends: one side of a transport

/// No message within the wait deadline.
#[derive(Debug, thiserror::Error)]
#[error("no message within {0:.1?}")]
pub(super) struct Silent(pub(super) Duration);

pub(super) fn wait_err(e: WaiterError<anyhow::Error>) -> anyhow::Error {
    match e {
        WaiterError::Timeout(d) => Silent(d).into(),
        WaiterError::Source(e) => e,
    }
}

pub(super) fn iox<E: Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("iceoryx2: {what}: {e:?}")
}

pub(super) trait End {
    /// Send one frame (`full`: the whole payload; otherwise a header-only frame where the
    /// transport allows it). Stamps and returns `t_send`.
    fn send(&mut self, h: Header, full: bool) -> Result<u64>;
    /// The next frame and when it became visible (CLOCK_MONOTONIC ns, read before the frame's
    /// header is); a [`Silent`] error after `timeout` without one.
    fn recv(&mut self, timeout: Duration) -> Result<(Header, u64)>;
    /// Wake counts of this end's waiter since the last call.
    fn take_wake(&mut self) -> WakeCounts;
}

/// The event ports of one end: notify the other end's listener after each send; block on ours.
pub(super) struct Wake {
    notifier: Option<Notifier<ipc::Service>>,
    listener: Option<Listener<ipc::Service>>,
}

impl Wake {
    fn none() -> Self {
        Wake {
            notifier: None,
            listener: None,
        }
    }

    /// `initiator`: create both event services (the peer opens them).
    pub(super) fn new(
        node: &Node<ipc::Service>,
        base: &str,
        initiator: bool,
        w: WaitStrategy,
    ) -> Result<Self> {
        if !w.needs_wakeup() {
            return Ok(Wake::none());
        }
        let svc = |name: &str| -> Result<_> {
            let name = ServiceName::new(name).map_err(iox("service name"))?;
            let b = node
                .service_builder(&name)
                .event()
                .max_listeners(1)
                .max_notifiers(1)
                .max_nodes(2);
            if initiator {
                b.create().map_err(iox("creating an event service"))
            } else {
                b.open().map_err(iox("opening an event service"))
            }
        };
        let to_peer = svc(&format!("{base}/ping_ev"))?;
        let to_initiator = svc(&format!("{base}/pong_ev"))?;
        let (mine, theirs) = if initiator {
            (to_initiator, to_peer)
        } else {
            (to_peer, to_initiator)
        };
        Ok(Wake {
            listener: Some(
                mine.listener_builder()
                    .create()
                    .map_err(iox("creating a listener"))?,
            ),
            notifier: Some(
                theirs
                    .notifier_builder()
                    .create()
                    .map_err(iox("creating a notifier"))?,
            ),
        })
    }

    fn notify(&self) -> Result<()> {
        if let Some(n) = &self.notifier {
            n.notify().map_err(iox("notify"))?;
        }
        Ok(())
    }

    fn block(&self, d: Duration) -> Result<Option<()>> {
        match &self.listener {
            Some(l) => {
                l.timed_wait(|_| {}, d).map_err(iox("listener wait"))?;
            }
            None => std::thread::yield_now(),
        }
        Ok(None)
    }
}

/// The same QoS on create and open: one publisher, one subscriber, buffer BATCH, history 0.
macro_rules! ps_service {
    ($node:expr, $name:expr, $ty:ty, $create:expr) => {{
        let name = ServiceName::new($name).map_err(iox("service name"))?;
        let b = $node
            .service_builder(&name)
            .publish_subscribe::<$ty>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(2)
            .history_size(0)
            .subscriber_max_buffer_size(BATCH)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true);
        if $create {
            b.create()
                .map_err(iox("creating a publish-subscribe service"))?
        } else {
            b.open()
                .map_err(iox("opening a publish-subscribe service"))?
        }
    }};
}

pub(super) struct IceBytes {
    publisher: Publisher<ipc::Service, [u8], ()>,
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    wake: Wake,
    waiter: Waiter,
    size: usize,
    touch: bool,
}

impl IceBytes {
    pub(super) fn new(
        node: &Node<ipc::Service>,
        base: &str,
        initiator: bool,
        w: WaitStrategy,
        size: usize,
        touch: bool,
    ) -> Result<Self> {
        let ping = ps_service!(node, &format!("{base}/ping"), [u8], initiator);
        let pong = ps_service!(node, &format!("{base}/pong"), [u8], initiator);
        let (tx, rx) = if initiator {
            (ping, pong)
        } else {
            (pong, ping)
        };
        let publisher = tx
            .publisher_builder()
            .initial_max_slice_len(size)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(iox("creating a publisher"))?;
        let subscriber = rx
            .subscriber_builder()
            .buffer_size(BATCH)
            .create()
            .map_err(iox("creating a subscriber"))?;
        Ok(IceBytes {
            publisher,
            subscriber,
            wake: Wake::new(node, base, initiator, w)?,
            waiter: Waiter::new(w),
            size,
            touch,
        })
    }
}

impl End for IceBytes {
    fn send(&mut self, mut h: Header, full: bool) -> Result<u64> {
        let t = monotonic_ns();
        let len = if full {
            self.size
        } else {
            SMALL.min(self.size)
        };
        h.t_send = t;
        h.len = len as u32;
        let mut s = self.publisher.loan_slice_uninit(len).map_err(iox("loan"))?;
        let p = s.payload_mut();
        assert!(p.len() >= HDR);
        // SAFETY: `p` is `len >= HDR` writable bytes of the loaned chunk.
        unsafe {
            let base = p.as_mut_ptr() as *mut u8;
            if self.touch && full {
                std::ptr::write_bytes(base, h.seq as u8, len);
            }
            std::ptr::write_unaligned(base as *mut Header, h);
        }
        // SAFETY: the chunk lives in a mapped shared-memory segment whose bytes are initialised
        // (zero pages from the kernel or earlier frames); an untouched frame deliberately leaves
        // old bytes after the header, and the reader reads only the header.
        let s = unsafe { s.assume_init() };
        s.send().map_err(iox("send"))?;
        self.wake.notify()?;
        Ok(t)
    }

    fn recv(&mut self, timeout: Duration) -> Result<(Header, u64)> {
        let sub = &self.subscriber;
        let wake = &self.wake;
        let sample = self
            .waiter
            .wait_for(
                timeout,
                || sub.receive().map_err(iox("receive")),
                |d| wake.block(d).map(|_| None),
            )
            .map_err(wait_err)?;
        let t = monotonic_ns();
        let p = sample.payload();
        ensure!(p.len() >= HDR, "short frame of {} bytes", p.len());
        // SAFETY: at least HDR bytes; Header is plain integers, any bit pattern is valid.
        let h = unsafe { std::ptr::read_unaligned(p.as_ptr() as *const Header) };
        drop(sample);
        Ok((h, t))
    }

    fn take_wake(&mut self) -> WakeCounts {
        self.waiter.take_counts()
    }
}

pub(super) struct IceTyped<F: Frame> {
    publisher: Publisher<ipc::Service, F, ()>,
    subscriber: Subscriber<ipc::Service, F, ()>,
    wake: Wake,
    waiter: Waiter,
}

impl<F: Frame> IceTyped<F> {
    pub(super) fn new(
        node: &Node<ipc::Service>,
        base: &str,
        initiator: bool,
        w: WaitStrategy,
    ) -> Result<Self> {
        let ping = ps_service!(node, &format!("{base}/ping"), F, initiator);
        let pong = ps_service!(node, &format!("{base}/pong"), F, initiator);
        let (tx, rx) = if initiator {
            (ping, pong)
        } else {
            (pong, ping)
        };
        let publisher = tx
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(iox("creating a publisher"))?;
        let subscriber = rx
            .subscriber_builder()
            .buffer_size(BATCH)
            .create()
            .map_err(iox("creating a subscriber"))?;
        Ok(IceTyped {
            publisher,
            subscriber,
            wake: Wake::new(node, base, initiator, w)?,
            waiter: Waiter::new(w),
        })
    }
}

impl<F: Frame> End for IceTyped<F> {
    fn send(&mut self, mut h: Header, _full: bool) -> Result<u64> {
        let t = monotonic_ns();
        h.t_send = t;
        h.len = std::mem::size_of::<F>() as u32;
        let mut v = F::make(h.seq);
        v.set_hdr(h);
        self.publisher
            .loan_uninit()
            .map_err(iox("loan"))?
            .write_payload(v)
            .send()
            .map_err(iox("send"))?;
        self.wake.notify()?;
        Ok(t)
    }

    fn recv(&mut self, timeout: Duration) -> Result<(Header, u64)> {
        let sub = &self.subscriber;
        let wake = &self.wake;
        let sample = self
            .waiter
            .wait_for(
                timeout,
                || sub.receive().map_err(iox("receive")),
                |d| wake.block(d).map(|_| None),
            )
            .map_err(wait_err)?;
        let t = monotonic_ns();
        let h = sample.payload().hdr();
        drop(sample);
        Ok((h, t))
    }

    fn take_wake(&mut self) -> WakeCounts {
        self.waiter.take_counts()
    }
}

/// Writes a typed frame's bytes (every field) into a buffer.
pub(super) type FillFn = fn(u64, &mut [u8]);

pub(super) fn fill_typed<F: Frame>(seq: u64, buf: &mut [u8]) {
    let v = F::make(seq);
    let n = std::mem::size_of::<F>();
    assert!(buf.len() >= n);
    // SAFETY: F is a #[repr(C)] POD frame without padding (ints and floats only); buf has n bytes.
    unsafe { std::ptr::copy_nonoverlapping(&v as *const F as *const u8, buf.as_mut_ptr(), n) };
}

/// The longest single blocking read of a [`UdsEnd`].
const UDS_READ_SLICE: Duration = Duration::from_millis(100);

/// A Unix stream socket, blocking reads and writes; frames are `Header.len` bytes.
pub(super) struct UdsEnd {
    stream: UnixStream,
    tx: Vec<u8>,
    rx: Vec<u8>,
    start: usize,
    end: usize,
    size: usize,
    touch: bool,
    fill: Option<FillFn>,
}

impl UdsEnd {
    pub(super) fn new(stream: UnixStream, payload: Payload, touch: bool) -> Result<Self> {
        stream.set_nonblocking(false)?;
        // Reads wake up at least every UDS_READ_SLICE to check the caller's timeout.
        stream.set_read_timeout(Some(UDS_READ_SLICE))?;
        stream.set_write_timeout(Some(WAIT_DEADLINE))?;
        let size = payload.bytes();
        let fill: Option<FillFn> = match payload {
            Payload::Bytes(_) => None,
            Payload::State => Some(fill_typed::<StateFrame>),
            Payload::Delivery => Some(fill_typed::<DeliveryFrame>),
        };
        Ok(UdsEnd {
            stream,
            tx: vec![0; size],
            rx: vec![0; 2 * size.max(SMALL)],
            start: 0,
            end: 0,
            size,
            touch: touch || fill.is_some(),
            fill,
        })
    }
}

impl End for UdsEnd {
    fn send(&mut self, mut h: Header, full: bool) -> Result<u64> {
        let t = monotonic_ns();
        let len = if full { self.size } else { HDR };
        h.t_send = t;
        h.len = len as u32;
        let buf = &mut self.tx[..len];
        if full && self.touch {
            match self.fill {
                Some(f) => f(h.seq, buf),
                None => buf.fill(h.seq as u8),
            }
        }
        // SAFETY: len >= HDR.
        unsafe { std::ptr::write_unaligned(buf.as_mut_ptr() as *mut Header, h) };
        self.stream
            .write_all(buf)
            .context("unix socket write (peer gone or stuck?)")?;
        Ok(t)
    }

    fn recv(&mut self, timeout: Duration) -> Result<(Header, u64)> {
        // The clock is read only once a read came back empty: a frame that arrives within one
        // blocking read costs no clock read beyond its arrival stamp.
        let mut started: Option<Instant> = None;
        loop {
            let avail = self.end - self.start;
            let mut need = HDR;
            if avail >= HDR {
                // SAFETY: HDR bytes available at `start`.
                let h = unsafe {
                    std::ptr::read_unaligned(self.rx[self.start..].as_ptr() as *const Header)
                };
                let len = h.len as usize;
                ensure!(
                    (HDR..=self.rx.len() / 2).contains(&len),
                    "unix socket: bad frame length {len}"
                );
                if avail >= len {
                    let t = monotonic_ns();
                    self.start += len;
                    if self.start == self.end {
                        self.start = 0;
                        self.end = 0;
                    }
                    return Ok((h, t));
                }
                need = len;
            }
            if self.start + need > self.rx.len() {
                self.rx.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            match self.stream.read(&mut self.rx[self.end..]) {
                Ok(0) => bail!("unix socket closed by the other end"),
                Ok(n) => self.end += n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    let now = Instant::now();
                    // The first empty read began up to one read timeout ago.
                    let since = *started
                        .get_or_insert_with(|| now.checked_sub(UDS_READ_SLICE).unwrap_or(now));
                    let waited = now.saturating_duration_since(since);
                    if waited >= timeout {
                        return Err(Silent(waited).into());
                    }
                }
                Err(e) => return Err(e).context("unix socket read"),
            }
        }
    }

    fn take_wake(&mut self) -> WakeCounts {
        WakeCounts::default()
    }
}

pub(super) fn xpoll<T>(rx: &Receiver<T>) -> Result<Option<T>> {
    match rx.try_recv() {
        Ok(v) => Ok(Some(v)),
        Err(TryRecvError::Empty) => Ok(None),
        Err(TryRecvError::Disconnected) => bail!("channel disconnected (the other thread ended)"),
    }
}

pub(super) fn xblock<T>(rx: &Receiver<T>, d: Duration) -> Result<Option<T>> {
    match rx.recv_timeout(d) {
        Ok(v) => Ok(Some(v)),
        Err(RecvTimeoutError::Timeout) => Ok(None),
        Err(RecvTimeoutError::Disconnected) => {
            bail!("channel disconnected (the other thread ended)")
        }
    }
}

pub(super) fn xsend<T>(tx: &Sender<T>, v: T) -> Result<()> {
    tx.send_timeout(v, WAIT_DEADLINE)
        .map_err(|e| anyhow!("crossbeam send: {e}"))
}

/// A byte frame between threads: the header by value plus an owned buffer moved (not copied).
pub(super) struct XFrame {
    hdr: Header,
    buf: Option<Box<[u8]>>,
}

pub(super) struct XBytes {
    tx: Sender<XFrame>,
    rx: Receiver<XFrame>,
    /// Each end writes only its own buffers (as an iceoryx2 publisher writes only its own
    /// chunks): a received buffer goes straight back to its owner (`give`), and the owner picks
    /// its returned buffers up from `take` before it needs one.
    give: Sender<Box<[u8]>>,
    take: Receiver<Box<[u8]>>,
    pool: Vec<Box<[u8]>>,
    waiter: Waiter,
    size: usize,
    touch: bool,
}

/// Two connected byte ends: (initiator, peer).
pub(super) fn xbytes_pair(w: WaitStrategy, size: usize, touch: bool) -> (XBytes, XBytes) {
    let (a_tx, b_rx) = channel::bounded(BATCH + 4);
    let (b_tx, a_rx) = channel::bounded(BATCH + 4);
    let (a_give, b_take) = channel::unbounded();
    let (b_give, a_take) = channel::unbounded();
    let pool = || {
        (0..BATCH + 2)
            .map(|_| vec![0u8; size].into_boxed_slice())
            .collect()
    };
    let a = XBytes {
        tx: a_tx,
        rx: a_rx,
        give: a_give,
        take: a_take,
        pool: pool(),
        waiter: Waiter::new(w),
        size,
        touch,
    };
    let b = XBytes {
        tx: b_tx,
        rx: b_rx,
        give: b_give,
        take: b_take,
        pool: pool(),
        waiter: Waiter::new(w),
        size,
        touch,
    };
    (a, b)
}

impl End for XBytes {
    fn send(&mut self, mut h: Header, full: bool) -> Result<u64> {
        let t = monotonic_ns();
        h.t_send = t;
        let buf = if full {
            h.len = self.size as u32;
            while let Ok(b) = self.take.try_recv() {
                self.pool.push(b);
            }
            let mut b = match self.pool.pop() {
                Some(b) => b,
                None => self
                    .take
                    .recv_timeout(WAIT_DEADLINE)
                    .map_err(|e| anyhow!("crossbeam: no buffer came back: {e}"))?,
            };
            if self.touch {
                b.fill(h.seq as u8);
            }
            Some(b)
        } else {
            h.len = HDR as u32;
            None
        };
        xsend(&self.tx, XFrame { hdr: h, buf })?;
        Ok(t)
    }

    fn recv(&mut self, timeout: Duration) -> Result<(Header, u64)> {
        let rx = &self.rx;
        let f = self
            .waiter
            .wait_for(timeout, || xpoll(rx), |d| xblock(rx, d))
            .map_err(wait_err)?;
        let t = monotonic_ns();
        if let Some(b) = f.buf {
            let _ = self.give.send(b);
        }
        Ok((f.hdr, t))
    }

    fn take_wake(&mut self) -> WakeCounts {
        self.waiter.take_counts()
    }
}

/// A typed frame between threads, moved by value (a copy of the frame through the channel).
pub(super) struct XTyped<F: Frame> {
    tx: Sender<F>,
    rx: Receiver<F>,
    waiter: Waiter,
}

pub(super) fn xtyped_pair<F: Frame>(w: WaitStrategy) -> (XTyped<F>, XTyped<F>) {
    let (a_tx, b_rx) = channel::bounded(BATCH + 4);
    let (b_tx, a_rx) = channel::bounded(BATCH + 4);
    (
        XTyped {
            tx: a_tx,
            rx: a_rx,
            waiter: Waiter::new(w),
        },
        XTyped {
            tx: b_tx,
            rx: b_rx,
            waiter: Waiter::new(w),
        },
    )
}

impl<F: Frame> End for XTyped<F> {
    fn send(&mut self, mut h: Header, _full: bool) -> Result<u64> {
        let t = monotonic_ns();
        h.t_send = t;
        h.len = std::mem::size_of::<F>() as u32;
        let mut v = F::make(h.seq);
        v.set_hdr(h);
        xsend(&self.tx, v)?;
        Ok(t)
    }

    fn recv(&mut self, timeout: Duration) -> Result<(Header, u64)> {
        let rx = &self.rx;
        let v = self
            .waiter
            .wait_for(timeout, || xpoll(rx), |d| xblock(rx, d))
            .map_err(wait_err)?;
        let t = monotonic_ns();
        Ok((v.hdr(), t))
    }

    fn take_wake(&mut self) -> WakeCounts {
        self.waiter.take_counts()
    }
}
