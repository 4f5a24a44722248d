//! The `pingpong` metric: iceoryx2's own benchmark method (`benchmark-publish-subscribe` of the
//! iceoryx2 repository), applied to every transport of the bench.
//!
//! Side A sends a message to B, loans its next one while it waits, busy-waits for B's answer;
//! B has loaned its answer before it busy-waits for A's message, and sends it at once. Nothing is
//! written into the payloads, no clock is read inside the loop and nothing is recorded: A reads
//! the clock before the first send and after the last answer, and the result is total / N / 2.
//! Every wait is upstream's bare busy-poll ([`spin_for`]: no PAUSE between polls, unlike the
//! one [`shoal_transport::wait::Waiter`]'s `Spin`), with a deadline upstream does not have, so a
//! lost message is an error after [`WAIT_DEADLINE`], never a hang.
//!
//! iceoryx2 uses upstream's service settings: `[u8]` slices of the payload size, one publisher
//! and one subscriber, history 0, subscriber buffer 1, safe overflow, the default publisher
//! (static allocation, 2 loans). UDS: one stream socket, non-blocking, each side writes and reads
//! whole frames by polling. crossbeam: two `bounded(1)` channels moving owned `Box<[u8]>`
//! buffers (zero copy; crossbeam has no cross-process form, so it runs between threads only).
//!
//! Between processes the two sides also exchange header-only control frames over the same
//! transport (READY, RUN n, its ACK, STOP), always outside the timed loop.

use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail, ensure};
use crossbeam::channel::{self, Receiver, Sender, TryRecvError, TrySendError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::ends::{HDR, Header, Silent, iox};
use super::{SMALL, WAIT_DEADLINE};
use shoal_processes::affinity;

/// A publish-subscribe service of byte slices with upstream's settings.
pub(super) type IceService = PortFactory<ipc::Service, [u8], ()>;

/// One side of a pingpong.
pub(super) trait PingEnd {
    /// Side A: `n` round trips A → B → A; the time from before the first send to after the last
    /// answer.
    fn lead(&mut self, n: u64) -> Result<Duration>;
    /// Side B: answer `n` messages.
    fn follow(&mut self, n: u64) -> Result<()>;
}

/// Header-only control frames between the two processes of a pingpong (outside the timed loop).
pub(super) trait PingCtl: PingEnd {
    fn send_ctl(&mut self, h: Header) -> Result<()>;
    /// The next control frame, or a `Silent` error after `timeout`.
    fn recv_ctl(&mut self, timeout: Duration) -> Result<Header>;
}

/// Polls between two clock reads of [`spin_for`]: a poll costs tens of ns, so the deadline is
/// noticed within a fraction of a millisecond while the clock stays out of almost every wait.
const POLLS_PER_CLOCK: u32 = 4096;

/// Busy-poll until `poll` yields, as upstream's `while receive()?.is_none() {}` does: nothing
/// between two polls (the Waiter's `Spin` issues a PAUSE after each, which upstream's loop does
/// not, and which a hypervisor may turn into a VM exit), a clock read only every
/// [`POLLS_PER_CLOCK`] polls to notice `timeout`; a [`Silent`] error after it.
fn spin_for<T>(timeout: Duration, mut poll: impl FnMut() -> Result<Option<T>>) -> Result<T> {
    let mut start = None;
    loop {
        for _ in 0..POLLS_PER_CLOCK {
            if let Some(v) = poll()? {
                return Ok(v);
            }
        }
        let now = Instant::now();
        let waited = now.saturating_duration_since(*start.get_or_insert(now));
        if waited >= timeout {
            return Err(Silent(waited).into());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// iceoryx2

/// The two services of one pingpong case (`a2b`, `b2a`), created by the initiator, opened by a
/// peer process.
pub(super) fn ice_services(
    node: &Node<ipc::Service>,
    base: &str,
    create: bool,
) -> Result<(IceService, IceService)> {
    let svc = |name: String| -> Result<IceService> {
        let name = ServiceName::new(&name).map_err(iox("service name"))?;
        let b = node
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true);
        if create {
            b.create()
                .map_err(iox("creating a publish-subscribe service"))
        } else {
            b.open().map_err(iox("opening a publish-subscribe service"))
        }
    };
    Ok((svc(format!("{base}/a2b"))?, svc(format!("{base}/b2a"))?))
}

/// One side over iceoryx2: a publisher on `tx`, a subscriber on `rx`.
pub(super) struct IcePing {
    publisher: Publisher<ipc::Service, [u8], ()>,
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    size: usize,
}

impl IcePing {
    pub(super) fn new(tx: &IceService, rx: &IceService, size: usize) -> Result<Self> {
        Ok(IcePing {
            publisher: tx
                .publisher_builder()
                .initial_max_slice_len(size)
                .create()
                .map_err(iox("creating a publisher"))?,
            subscriber: rx
                .subscriber_builder()
                .create()
                .map_err(iox("creating a subscriber"))?,
            size,
        })
    }

    /// A sample of `len` bytes whose content is left as it is (upstream's default: no copy).
    fn loan(&self, len: usize) -> Result<iceoryx2::sample_mut::SampleMut<ipc::Service, [u8], ()>> {
        let s = self.publisher.loan_slice_uninit(len).map_err(iox("loan"))?;
        // SAFETY: the chunk lies in a mapped shared-memory segment whose bytes are initialised
        // (zero pages from the kernel or earlier frames); nobody reads the payload of a pingpong
        // frame.
        Ok(unsafe { s.assume_init() })
    }

    /// Busy-wait for the next sample and release it at once.
    fn arrive(&mut self) -> Result<()> {
        let sub = &self.subscriber;
        spin_for(WAIT_DEADLINE, || {
            sub.receive().map(|s| s.map(drop)).map_err(iox("receive"))
        })
    }
}

impl PingEnd for IcePing {
    fn lead(&mut self, n: u64) -> Result<Duration> {
        let mut sample = self.loan(self.size)?;
        let t0 = Instant::now();
        for _ in 0..n {
            sample.send().map_err(iox("send"))?;
            sample = self.loan(self.size)?;
            self.arrive()?;
        }
        let dt = t0.elapsed();
        drop(sample);
        Ok(dt)
    }

    fn follow(&mut self, n: u64) -> Result<()> {
        for _ in 0..n {
            let sample = self.loan(self.size)?;
            self.arrive()?;
            sample.send().map_err(iox("send"))?;
        }
        Ok(())
    }
}

impl PingCtl for IcePing {
    fn send_ctl(&mut self, h: Header) -> Result<()> {
        let mut s = self.loan(SMALL.min(self.size))?;
        let p = s.payload_mut();
        ensure!(p.len() >= HDR, "short control frame");
        // SAFETY: `p` has at least HDR writable bytes.
        unsafe { std::ptr::write_unaligned(p.as_mut_ptr() as *mut Header, h) };
        s.send().map_err(iox("send"))?;
        Ok(())
    }

    fn recv_ctl(&mut self, timeout: Duration) -> Result<Header> {
        let sub = &self.subscriber;
        let sample = spin_for(timeout, || sub.receive().map_err(iox("receive")))?;
        let p = sample.payload();
        ensure!(p.len() >= HDR, "short control frame of {} bytes", p.len());
        // SAFETY: at least HDR bytes; Header is plain integers, any bit pattern is valid.
        Ok(unsafe { std::ptr::read_unaligned(p.as_ptr() as *const Header) })
    }
}

// ---------------------------------------------------------------------------------------------
// Unix socket

/// One side over a Unix stream socket in non-blocking mode: frames of `size` bytes (control
/// frames: [`HDR`] bytes), written and read by polling.
pub(super) struct UdsPing {
    stream: UnixStream,
    tx: Vec<u8>,
    rx: Vec<u8>,
    size: usize,
}

impl UdsPing {
    pub(super) fn new(stream: UnixStream, size: usize) -> Result<Self> {
        stream.set_nonblocking(true)?;
        Ok(UdsPing {
            stream,
            tx: vec![0; size.max(HDR)],
            rx: vec![0; size.max(HDR)],
            size,
        })
    }

    /// Write the first `len` bytes of `tx`, polling while the socket buffer is full.
    fn put(&mut self, len: usize) -> Result<()> {
        let (stream, tx) = (&mut self.stream, &self.tx[..len]);
        let mut done = 0;
        spin_for(WAIT_DEADLINE, || -> Result<Option<()>> {
            while done < len {
                match stream.write(&tx[done..]) {
                    Ok(0) => bail!("unix socket closed by the other end"),
                    Ok(k) => done += k,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(e) => return Err(e).context("unix socket write"),
                }
            }
            Ok(Some(()))
        })
    }

    /// Read exactly `len` bytes into `rx`, polling.
    fn get(&mut self, len: usize, timeout: Duration) -> Result<()> {
        let (stream, rx) = (&mut self.stream, &mut self.rx[..len]);
        let mut done = 0;
        spin_for(timeout, || -> Result<Option<()>> {
            while done < len {
                match stream.read(&mut rx[done..]) {
                    Ok(0) => bail!("unix socket closed by the other end"),
                    Ok(k) => done += k,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(e) => return Err(e).context("unix socket read"),
                }
            }
            Ok(Some(()))
        })
    }
}

impl PingEnd for UdsPing {
    fn lead(&mut self, n: u64) -> Result<Duration> {
        let t0 = Instant::now();
        for _ in 0..n {
            self.put(self.size)?;
            self.get(self.size, WAIT_DEADLINE)?;
        }
        Ok(t0.elapsed())
    }

    fn follow(&mut self, n: u64) -> Result<()> {
        for _ in 0..n {
            self.get(self.size, WAIT_DEADLINE)?;
            self.put(self.size)?;
        }
        Ok(())
    }
}

impl PingCtl for UdsPing {
    fn send_ctl(&mut self, h: Header) -> Result<()> {
        // SAFETY: tx has at least HDR bytes.
        unsafe { std::ptr::write_unaligned(self.tx.as_mut_ptr() as *mut Header, h) };
        self.put(HDR)
    }

    fn recv_ctl(&mut self, timeout: Duration) -> Result<Header> {
        self.get(HDR, timeout)?;
        // SAFETY: rx has at least HDR bytes; Header is plain integers.
        Ok(unsafe { std::ptr::read_unaligned(self.rx.as_ptr() as *const Header) })
    }
}

// ---------------------------------------------------------------------------------------------
// crossbeam

/// One side over crossbeam: an owned buffer moves to the other thread and another comes back.
pub(super) struct XPing {
    tx: Sender<Box<[u8]>>,
    rx: Receiver<Box<[u8]>>,
    buf: Option<Box<[u8]>>,
}

/// Two connected sides (A, B), each holding one buffer of `size` bytes.
pub(super) fn xping_pair(size: usize) -> (XPing, XPing) {
    let (a_tx, b_rx) = channel::bounded(1);
    let (b_tx, a_rx) = channel::bounded(1);
    let end = |tx, rx| XPing {
        tx,
        rx,
        buf: Some(vec![0u8; size].into_boxed_slice()),
    };
    (end(a_tx, a_rx), end(b_tx, b_rx))
}

impl XPing {
    fn put(&mut self) -> Result<()> {
        let b = self
            .buf
            .take()
            .ok_or_else(|| anyhow!("crossbeam pingpong: no buffer to send"))?;
        self.tx.try_send(b).map_err(|e| match e {
            TrySendError::Full(_) => anyhow!("crossbeam pingpong: the channel is full"),
            TrySendError::Disconnected(_) => {
                anyhow!("channel disconnected (the other thread ended)")
            }
        })
    }

    fn get(&mut self) -> Result<()> {
        let rx = &self.rx;
        let b = spin_for(WAIT_DEADLINE, || match rx.try_recv() {
            Ok(b) => Ok(Some(b)),
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => {
                Err(anyhow!("channel disconnected (the other thread ended)"))
            }
        })?;
        self.buf = Some(b);
        Ok(())
    }
}

impl PingEnd for XPing {
    fn lead(&mut self, n: u64) -> Result<Duration> {
        let t0 = Instant::now();
        for _ in 0..n {
            self.put()?;
            self.get()?;
        }
        Ok(t0.elapsed())
    }

    fn follow(&mut self, n: u64) -> Result<()> {
        for _ in 0..n {
            let b = self.buf.take();
            self.get()?;
            let got = self.buf.take();
            self.buf = b;
            self.put()?;
            self.buf = got;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Running a case

/// How many iterations a case runs: calibration runs of 64, 256, … iterations until one takes
/// [`CALIBRATE`], then as many as fit the budget, at most `max` (upstream's `-i`).
#[derive(Debug, Clone, Copy)]
pub(super) struct PingBudget {
    pub max: u64,
    pub time: Duration,
}

/// A calibration run this long tells the cost of an iteration well enough.
const CALIBRATE: Duration = Duration::from_millis(20);

/// The outcome of one case: the main run's iterations and time.
#[derive(Debug, Clone, Copy)]
pub(super) struct PingMeasured {
    pub iterations: u64,
    pub total: Duration,
}

/// Calibrate, then run once: `run(n)` performs `n` round trips and returns their time.
pub(super) fn plan_and_run(
    budget: PingBudget,
    mut run: impl FnMut(u64) -> Result<Duration>,
) -> Result<PingMeasured> {
    // Each size runs twice and the faster run counts: on a shared machine one preempted run of
    // a few hundred round trips would otherwise look like a slow transport and shrink N.
    let mut n = 64u64.min(budget.max);
    let per = loop {
        let d = run(n)?.min(run(n)?);
        if d >= CALIBRATE || n >= budget.max {
            break d.as_secs_f64() / n as f64;
        }
        n = (n * 4).min(budget.max);
    };
    let fit = (budget.time.as_secs_f64() / per.max(1e-9)) as u64;
    let n = fit.clamp(100.min(budget.max), budget.max);
    let total = run(n)?;
    Ok(PingMeasured {
        iterations: n,
        total,
    })
}

/// Run a case between two threads of this process: this thread is A (pinned to `cpus[0]` by
/// the caller), a scoped thread is B (pinned to `cpus[1]`), built there by `make_b` (iceoryx2
/// ports belong to the thread that made them). Each run starts both sides at a barrier.
pub(super) fn in_threads<B: PingEnd>(
    a: &mut dyn PingEnd,
    make_b: impl FnOnce() -> Result<B> + Send,
    peer_cpu: Option<usize>,
    budget: PingBudget,
) -> Result<PingMeasured> {
    let (cmd_tx, cmd_rx) = std::sync::mpsc::channel::<u64>();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<()>>();
    let barrier = std::sync::Barrier::new(2);
    std::thread::scope(|s| {
        let barrier = &barrier;
        let h = s.spawn(move || -> Result<()> {
            if let Some(c) = peer_cpu {
                affinity::pin_current_thread(c).context("pinning the peer thread")?;
            }
            let mut b = match make_b() {
                Ok(b) => b,
                Err(e) => {
                    let _ = ready_tx.send(Err(anyhow!("{e:#}")));
                    return Err(e);
                }
            };
            let _ = ready_tx.send(Ok(()));
            while let Ok(n) = cmd_rx.recv() {
                barrier.wait();
                b.follow(n)?;
            }
            Ok(())
        });
        let r = (|| -> Result<PingMeasured> {
            ready_rx
                .recv()
                .map_err(|_| anyhow!("the peer thread ended before it was ready"))??;
            plan_and_run(budget, |n| {
                cmd_tx
                    .send(n)
                    .map_err(|_| anyhow!("the peer thread ended"))?;
                barrier.wait();
                a.lead(n)
            })
        })();
        drop(cmd_tx);
        let joined = h.join();
        let m = r?;
        match joined {
            Ok(Ok(())) => Ok(m),
            Ok(Err(e)) => Err(e.context("the peer thread failed")),
            Err(_) => Err(anyhow!("the peer thread panicked")),
        }
    })
}

/// Control frame kinds of the process form.
pub(super) const PP_READY: u16 = 11;
pub(super) const PP_RUN: u16 = 12;
pub(super) const PP_ACK: u16 = 13;
pub(super) const PP_STOP: u16 = 14;

fn ctl(kind: u16, seq: u64) -> Header {
    Header {
        kind,
        len: HDR as u32,
        seq,
        ..Header::default()
    }
}

/// The initiator's side of a case between two processes: wait for READY, then for each run
/// `RUN n` → ACK → `lead(n)`; STOP at the end. `check` reports a dead peer while waiting.
pub(super) fn lead_process(
    a: &mut dyn PingCtl,
    budget: PingBudget,
    mut check: impl FnMut() -> Result<()>,
    startup: Duration,
) -> Result<PingMeasured> {
    let mut recv = |a: &mut dyn PingCtl, want: u16, limit: Duration| -> Result<Header> {
        let t = Instant::now();
        loop {
            match a.recv_ctl(Duration::from_millis(50)) {
                Ok(h) => {
                    ensure!(
                        h.kind == want,
                        "pingpong: expected control frame {want}, got {}",
                        h.kind
                    );
                    return Ok(h);
                }
                Err(e) if e.is::<super::ends::Silent>() => {
                    check()?;
                    ensure!(
                        t.elapsed() < limit,
                        "pingpong: no control frame {want} within {limit:?}"
                    );
                }
                Err(e) => return Err(e),
            }
        }
    };
    recv(a, PP_READY, startup)?;
    let m = plan_and_run(budget, |n| {
        a.send_ctl(ctl(PP_RUN, n))?;
        let h = recv(a, PP_ACK, WAIT_DEADLINE)?;
        ensure!(h.seq == n, "pingpong: the peer acked {} for {n}", h.seq);
        a.lead(n)
    })?;
    a.send_ctl(ctl(PP_STOP, 0))?;
    recv(a, PP_ACK, WAIT_DEADLINE)?;
    Ok(m)
}

/// The peer process's side: READY, then answer runs until STOP (or `idle` of silence).
pub(super) fn follow_process(b: &mut dyn PingCtl, idle: Duration) -> Result<()> {
    b.send_ctl(ctl(PP_READY, 0))?;
    loop {
        let h = b.recv_ctl(idle).context("waiting for the initiator")?;
        match h.kind {
            PP_RUN => {
                b.send_ctl(ctl(PP_ACK, h.seq))?;
                b.follow(h.seq)?;
            }
            PP_STOP => {
                b.send_ctl(ctl(PP_ACK, 0))?;
                return Ok(());
            }
            k => bail!("pingpong: unexpected control frame {k}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossbeam_pingpong_runs_and_counts() {
        let (mut a, b) = xping_pair(64);
        let m = in_threads(
            &mut a,
            move || Ok(b),
            None,
            PingBudget {
                max: 2_000,
                time: Duration::from_millis(5),
            },
        )
        .unwrap();
        assert!(m.iterations >= 100 && m.iterations <= 2_000, "{m:?}");
        assert!(m.total > Duration::ZERO);
    }

    #[test]
    fn uds_pingpong_runs_in_threads_and_with_control_frames() {
        for size in [64, 1 << 20] {
            let (x, y) = UnixStream::pair().unwrap();
            let mut a = UdsPing::new(x, size).unwrap();
            let m = in_threads(
                &mut a,
                move || UdsPing::new(y, size),
                None,
                PingBudget {
                    max: 500,
                    time: Duration::from_millis(5),
                },
            )
            .unwrap();
            assert!(m.iterations >= 100, "{m:?}");
        }
        let (x, y) = UnixStream::pair().unwrap();
        let mut a = UdsPing::new(x, 4096).unwrap();
        let h = std::thread::spawn(move || {
            let mut b = UdsPing::new(y, 4096)?;
            follow_process(&mut b, Duration::from_secs(5))
        });
        let m = lead_process(
            &mut a,
            PingBudget {
                max: 300,
                time: Duration::from_millis(5),
            },
            || Ok(()),
            Duration::from_secs(5),
        )
        .unwrap();
        h.join().unwrap().unwrap();
        assert!(m.iterations >= 100 && m.iterations <= 300, "{m:?}");
    }

    #[test]
    fn a_silent_peer_is_an_error_not_a_hang() {
        let (mut a, b) = xping_pair(64);
        drop(b);
        assert!(a.lead(1).is_err());
        let (x, y) = UnixStream::pair().unwrap();
        let mut a = UdsPing::new(x, 64).unwrap();
        let e = lead_process(
            &mut a,
            PingBudget {
                max: 10,
                time: Duration::from_millis(1),
            },
            || Ok(()),
            Duration::from_millis(200),
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("within"), "{e:#}");
        drop(y);
    }
}
