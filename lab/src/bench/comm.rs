//! `shoal bench comm`: one-hop and round-trip latency and streaming throughput between two
//! processes over iceoryx2 publish-subscribe, against two baselines measured the same way: a
//! Unix domain stream socket between the same two processes and crossbeam channels between two
//! threads (the in-process floor).
//!
//! # Method
//! * The initiator (this process, or a thread for crossbeam) starts the other end per case: a
//!   child process re-executing the current binary as `<exe> bench-peer comm key=value…` (see
//!   [`peer_main`]). Each case has its own services / socket and its own child.
//! * **Latency**: ping-pong, one message in flight. Every frame starts with a 32-byte [`Header`]
//!   carrying CLOCK_MONOTONIC timestamps (shared by all processes on Linux), stamped by the
//!   writer *before* it loans and fills the buffer and by the reader as soon as receive returns
//!   the frame. The reported `p50_us`… are **one-hop** latencies from these timestamps, both
//!   directions pooled (`metric: "one_hop"`); `round_trip` runs from the ping's stamp to the
//!   pong's arrival stamp. A hop thus pays what a Shoal message pays (loan, header write, send,
//!   receive, release) plus one clock read (`clock_read_ns` in the settings); nothing else in
//!   the timed loop reads a clock or records (the histograms are filled after it).
//! * **pingpong** (`metric: "pingpong"`, [`pingpong`]): iceoryx2's own benchmark method –
//!   busy-wait A → B → A for N round trips, total / N / 2, the next sample loaned while waiting,
//!   no clock in the loop – for iceoryx2, the Unix socket and crossbeam, between two threads of
//!   this process (like upstream's `benchmark-publish-subscribe`) and between two processes (like
//!   the one-hop rows), so each can be held against upstream's figure and against the one-hop.
//! * **Throughput**: the initiator streams batches of [`BATCH`] frames and waits for the peer's
//!   ack of each batch before the next (at most [`BATCH`] frames in flight); `msgs_per_s` counts
//!   the streamed frames. `gb_per_s = msgs_per_s × payload_bytes` only where the sender wrote
//!   every byte (`touch`); otherwise `data` says what moved: `zero-copy` (buffers handed over,
//!   only the header written) or `kernel copy` (uds: the kernel copied bytes nobody wrote).
//! * `touch: true`: the writer writes every payload byte of each frame (a memset; typed messages
//!   are built field by field); readers read only the header, except UDS, whose reader necessarily
//!   receives every byte through the kernel.
//! * iceoryx2 services are `[u8]` slices preallocated for the payload (Static allocation, no
//!   regrow), one publisher, one subscriber, history 0, subscriber buffer [`BATCH`], the sample
//!   dropped right after its header is read. The project's own messages (`VehicleState`,
//!   `Delivery`) go over typed services. `hybrid` and `blocking` receivers block on an iceoryx2
//!   event listener; their senders `notify()` after every send.
//! * UDS: one `UnixStream`, blocking `write_all` / `read` of whole frames (`wait` is always
//!   `blocking`). crossbeam: `bounded` channels between two threads; byte payloads move as owned
//!   `Box<[u8]>` (zero copy; each end writes only its own buffers, as an iceoryx2 publisher writes
//!   only its own chunks), typed messages by value. crossbeam's `recv_timeout` (its `blocking`)
//!   spins briefly before parking, so cross-core it is bimodal.
//! * `1cpu` / `same_cpu_fraction`: the share of round trips with both ends on one CPU
//!   (`sched_getcpu`), which tells where an `unpinned` case really ran.
//!
//! # Hygiene
//! Per run: iceoryx2 prefix `shoal_bench_<pid>_`, root `/dev/shm/shoal_bench_<pid>_root/`,
//! signal handling disabled, log level Error. Every wait has a deadline ([`WAIT_DEADLINE`], and
//! the peer's liveness is checked after every 100 ms of silence); a child that dies or goes silent
//! is named in the error, killed and reaped; a child whose initiator dies is killed by the kernel
//! (`PR_SET_PDEATHSIG`). Everything under the
//! prefix is removed at the end (also on errors), and stale files of dead bench runs are removed at
//! start.

mod ends;
mod pingpong;

use std::io::Read;
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail, ensure};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use serde::Serialize;

use shoal_engine::{Interrupted, Stop};

use super::affinity::{self, AffinityGuard};
use super::lockstep::{Load, LoadMeter};
use super::{BenchDoc, Check, Percentiles, human_bytes, monotonic_ns, ns_histogram};
use ends::*;
pub(crate) use ends::{DeliveryFrame, Frame, Header, StateFrame};
use pingpong::{
    IcePing, PingBudget, PingMeasured, UdsPing, follow_process, ice_services, in_threads,
    lead_process, xping_pair,
};
use shoal_transport::wait::{WaitStrategy, WakeCounts};

/// Frames per throughput batch, and the subscriber buffer / channel capacity that holds them.
pub(crate) const BATCH: usize = 8;
/// Longest wait for any single message (a dead or stuck peer is an error after this).
pub(crate) const WAIT_DEADLINE: Duration = Duration::from_secs(5);
/// A peer exits (code 3) when the initiator says nothing for this long.
const PEER_IDLE: Duration = Duration::from_secs(10);
/// Time for a child to start, create its ports and say READY.
const STARTUP_DEADLINE: Duration = Duration::from_secs(10);
/// Size of header-only frames (acks, READY) on transports that allow short frames.
const SMALL: usize = 64;

/// Options of `shoal bench comm`.
#[derive(Debug, Clone)]
pub(crate) struct CommOpts {
    /// Fewer sizes and shorter budgets (every transport still runs); about 10 s.
    pub quick: bool,
    /// Run every case twice: both ends on one CPU, and on two different CPUs.
    pub pin: bool,
    /// One line per finished case on stderr.
    pub progress: bool,
    /// Budgets of the `hybrid` wait.
    pub hybrid: WaitStrategy,
    /// Executable of the peer role; `None` = `std::env::current_exe()`.
    pub peer_exe: Option<PathBuf>,
    /// Arguments that select the peer role, before `comm key=value…` (default `["bench-peer"]`).
    pub peer_args: Vec<String>,
}

impl Default for CommOpts {
    fn default() -> Self {
        CommOpts {
            quick: false,
            pin: false,
            progress: false,
            hybrid: WaitStrategy::HYBRID_DEFAULT,
            peer_exe: None,
            peer_args: vec!["bench-peer".into()],
        }
    }
}

/// The JSON document of `shoal bench comm --json`.
pub(crate) type BenchReport = BenchDoc<CommRow, CommSettings>;

/// How the run was made (the `settings` of the document).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct CommSettings {
    pub quick: bool,
    pub pin: bool,
    /// iceoryx2 prefix of this run (every file it made started with it; all were removed).
    pub iceoryx2_prefix: String,
    pub hybrid_spin_us: f64,
    pub hybrid_yield_us: f64,
    pub batch: usize,
    pub warmup_s: f64,
    pub latency_s: f64,
    pub latency_max_round_trips: u64,
    pub throughput_s: f64,
    pub wait_deadline_s: f64,
    /// CPUs used by `--pin` (first two of this process's affinity mask).
    pub cpus: Vec<usize>,
    /// What one CLOCK_MONOTONIC read costs on this machine (ns; the median of 15 batches of
    /// 20 000 back-to-back reads, at the start of the run). A one-hop latency contains about one.
    pub clock_read_ns: f64,
    /// `pingpong` rows: at most this many round trips per case (upstream's `-i`) ...
    pub pingpong_max_iterations: u64,
    /// ... and as many as fit in this time after calibration.
    pub pingpong_budget_s: f64,
    pub latency_metric: String,
    pub pingpong_metric: String,
    pub throughput_metric: String,
    /// Frames in flight at most while streaming.
    pub throughput_window: usize,
    pub throughput_backpressure: String,
    /// What else ran on the machine meanwhile.
    pub load: Load,
    pub elapsed_s: f64,
}

/// One row of `results`: a one-hop case or a `pingpong` case (`metric` tells which).
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub(crate) enum CommRow {
    OneHop(CommResult),
    Pingpong(PingpongResult),
}

impl CommRow {
    fn one_hop(&self) -> Option<&CommResult> {
        match self {
            CommRow::OneHop(r) => Some(r),
            CommRow::Pingpong(_) => None,
        }
    }
    fn pingpong(&self) -> Option<&PingpongResult> {
        match self {
            CommRow::Pingpong(r) => Some(r),
            CommRow::OneHop(_) => None,
        }
    }
}

/// One measured one-hop case.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct CommResult {
    /// `iceoryx2`, `uds`, `crossbeam`.
    pub transport: String,
    /// `spin`, `hybrid`, `blocking`.
    pub wait: String,
    /// `same-core`, `cross-core`, `unpinned`.
    pub placement: String,
    /// `[initiator, peer]` CPUs when pinned.
    pub cpus: Option<[usize; 2]>,
    /// `processes` (iceoryx2, uds) or `threads` (crossbeam).
    pub ends: String,
    pub touch: bool,
    /// Bytes per frame (for typed messages: the message plus the 32-byte bench header).
    pub payload_bytes: usize,
    /// `bytes`, `VehicleState`, `Delivery`.
    pub message_type: String,
    /// What `p50_us`… measure: `one_hop` (CLOCK_MONOTONIC timestamps, both directions pooled).
    pub metric: String,
    #[serde(flatten)]
    pub one_hop: Percentiles,
    /// The same ping-pongs from the ping's `t_send` to the pong's arrival, in the initiator.
    pub round_trip: Percentiles,
    /// Measured round trips (after warm-up).
    pub iterations: u64,
    /// Fraction of those round trips in which both ends ran on the same CPU (observed with
    /// `sched_getcpu` when unpinned; tells where an `unpinned` case actually ran).
    pub same_cpu_fraction: f64,
    /// What the streamed frames' bytes cost: `written` (touch: every byte written by the
    /// sender), `zero-copy` (iceoryx2, crossbeam untouched: buffers handed over, only the
    /// header written), `kernel copy` (uds untouched: the kernel copies bytes nobody wrote).
    pub data: String,
    /// Streaming throughput, frames per second (one direction; window and backpressure in the
    /// settings).
    pub msgs_per_s: f64,
    /// `msgs_per_s × payload_bytes / 1e9`, only where the bytes were written (`data: written`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gb_per_s: Option<f64>,
    pub throughput_msgs: u64,
    /// Where the initiator's waits ended during the latency phase (`hybrid` only).
    pub wake: Option<WakeCounts>,
}

/// One measured `pingpong` case: upstream's method (see `comm/pingpong.rs`).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct PingpongResult {
    pub transport: String,
    /// Always `spin`: both sides busy-wait (uds: poll the non-blocking socket).
    pub wait: String,
    /// `cross-core` or `unpinned`.
    pub placement: String,
    pub cpus: Option<[usize; 2]>,
    /// `threads` (two threads of one process, like upstream's benchmark) or `processes`.
    pub ends: String,
    pub touch: bool,
    pub payload_bytes: usize,
    pub message_type: String,
    /// `pingpong`.
    pub metric: String,
    /// Round trips A → B → A of the timed run (after calibration runs).
    pub iterations: u64,
    /// Their total time, s.
    pub total_s: f64,
    /// total / iterations / 2, ns (upstream's "Latency").
    pub latency_ns: f64,
}

// ---------------------------------------------------------------------------------------------
// Cases

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Iceoryx2,
    Uds,
    Crossbeam,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::Crossbeam => "crossbeam",
        }
    }
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "iceoryx2" => Transport::Iceoryx2,
            "uds" => Transport::Uds,
            "crossbeam" => Transport::Crossbeam,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Payload {
    Bytes(usize),
    State,
    Delivery,
}

impl Payload {
    fn bytes(self) -> usize {
        match self {
            Payload::Bytes(n) => n,
            Payload::State => std::mem::size_of::<StateFrame>(),
            Payload::Delivery => std::mem::size_of::<DeliveryFrame>(),
        }
    }
    fn type_name(self) -> &'static str {
        match self {
            Payload::Bytes(_) => "bytes",
            Payload::State => StateFrame::NAME,
            Payload::Delivery => DeliveryFrame::NAME,
        }
    }
    fn arg(self) -> &'static str {
        match self {
            Payload::Bytes(_) => "bytes",
            Payload::State => "state",
            Payload::Delivery => "delivery",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placement {
    Unpinned,
    SameCore(usize),
    CrossCore(usize, usize),
}

impl Placement {
    fn name(self) -> &'static str {
        match self {
            Placement::Unpinned => "unpinned",
            Placement::SameCore(_) => "same-core",
            Placement::CrossCore(..) => "cross-core",
        }
    }
    fn cpus(self) -> Option<[usize; 2]> {
        match self {
            Placement::Unpinned => None,
            Placement::SameCore(a) => Some([a, a]),
            Placement::CrossCore(a, b) => Some([a, b]),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Case {
    transport: Transport,
    wait: WaitStrategy,
    placement: Placement,
    payload: Payload,
    touch: bool,
}

impl Case {
    fn label(&self) -> String {
        format!(
            "{} {} {} {} {}{}",
            self.transport.name(),
            self.wait.name(),
            self.placement.name(),
            self.payload.type_name(),
            human_bytes(self.payload.bytes()),
            if self.touch { " touched" } else { "" }
        )
    }
}

/// Where the two ends of a case run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ends {
    /// Two threads of this process.
    Threads,
    /// This process and a peer process.
    Processes,
}

impl Ends {
    fn name(self) -> &'static str {
        match self {
            Ends::Threads => "threads",
            Ends::Processes => "processes",
        }
    }
    /// Where a one-hop case of `t` runs (crossbeam has no cross-process form).
    fn of(t: Transport) -> Self {
        match t {
            Transport::Crossbeam => Ends::Threads,
            _ => Ends::Processes,
        }
    }
}

/// A `pingpong` case: untouched byte payloads, both sides busy-waiting.
#[derive(Debug, Clone, Copy)]
struct PingCase {
    transport: Transport,
    ends: Ends,
    placement: Placement,
    size: usize,
}

impl PingCase {
    fn label(&self) -> String {
        format!(
            "pingpong {} {} {} {}",
            self.transport.name(),
            self.ends.name(),
            self.placement.name(),
            human_bytes(self.size)
        )
    }
}

#[derive(Debug, Clone, Copy)]
struct Budget {
    warmup: Duration,
    warmup_max: u64,
    latency: Duration,
    latency_max: u64,
    throughput: Duration,
}

impl Budget {
    fn for_opts(quick: bool) -> Self {
        if quick {
            Budget {
                warmup: Duration::from_millis(20),
                warmup_max: 500,
                latency: Duration::from_millis(100),
                latency_max: 20_000,
                throughput: Duration::from_millis(40),
            }
        } else {
            Budget {
                warmup: Duration::from_millis(50),
                warmup_max: 2_000,
                latency: Duration::from_millis(400),
                latency_max: 100_000,
                throughput: Duration::from_millis(150),
            }
        }
    }
}

fn sizes(quick: bool) -> &'static [usize] {
    if quick {
        &[64, 1 << 20]
    } else {
        &[64, 1 << 10, 64 << 10, 1 << 20]
    }
}

fn ping_budget(quick: bool) -> PingBudget {
    if quick {
        PingBudget {
            max: 100_000,
            time: Duration::from_millis(100),
        }
    } else {
        PingBudget {
            max: 1_000_000,
            time: Duration::from_millis(1500),
        }
    }
}

/// The `pingpong` cases: every transport between two threads, iceoryx2 and uds also between two
/// processes, each size; cross-core with `--pin` (busy-waiting sides on one CPU would measure the
/// scheduler's time slice: see the same-core spin rows), unpinned otherwise.
fn ping_case_list(opts: &CommOpts, cpus: &[usize]) -> (Vec<PingCase>, Vec<String>) {
    let mut notes = Vec::new();
    let placement = if !opts.pin {
        Placement::Unpinned
    } else if cpus.len() >= 2 {
        Placement::CrossCore(cpus[0], cpus[1])
    } else {
        notes.push(
            "--pin with fewer than two usable CPUs: no pingpong rows (both sides busy-wait)".into(),
        );
        return (Vec::new(), notes);
    };
    let mut cases = Vec::new();
    for (transport, ends) in [
        (Transport::Iceoryx2, Ends::Threads),
        (Transport::Iceoryx2, Ends::Processes),
        (Transport::Crossbeam, Ends::Threads),
        (Transport::Uds, Ends::Threads),
        (Transport::Uds, Ends::Processes),
    ] {
        for &size in sizes(opts.quick) {
            cases.push(PingCase {
                transport,
                ends,
                placement,
                size,
            });
        }
    }
    (cases, notes)
}

fn case_list(opts: &CommOpts, cpus: &[usize]) -> (Vec<Case>, Vec<String>) {
    let mut notes = Vec::new();
    let sizes = sizes(opts.quick);
    let mut payloads = Vec::new();
    for &n in sizes {
        payloads.push((Payload::Bytes(n), false));
        payloads.push((Payload::Bytes(n), true));
    }
    payloads.push((Payload::State, true));
    if !opts.quick {
        payloads.push((Payload::Delivery, true));
    }
    let hybrid = opts.hybrid;
    let transports = [
        (Transport::Iceoryx2, WaitStrategy::Spin),
        (Transport::Iceoryx2, hybrid),
        (Transport::Iceoryx2, WaitStrategy::Blocking),
        (Transport::Uds, WaitStrategy::Blocking),
        (Transport::Crossbeam, WaitStrategy::Spin),
        (Transport::Crossbeam, hybrid),
        (Transport::Crossbeam, WaitStrategy::Blocking),
    ];
    let placements = if !opts.pin {
        vec![Placement::Unpinned]
    } else if cpus.len() >= 2 {
        vec![
            Placement::SameCore(cpus[0]),
            Placement::CrossCore(cpus[0], cpus[1]),
        ]
    } else if let Some(&c) = cpus.first() {
        notes.push(format!(
            "--pin: only CPU {c} is usable, cross-core placement skipped"
        ));
        vec![Placement::SameCore(c)]
    } else {
        notes.push("--pin: the affinity mask is unreadable, runs are unpinned".into());
        vec![Placement::Unpinned]
    };
    let mut cases = Vec::new();
    for &placement in &placements {
        for &(transport, wait) in &transports {
            for &(payload, touch) in &payloads {
                cases.push(Case {
                    transport,
                    wait,
                    placement,
                    payload,
                    touch,
                });
            }
        }
    }
    (cases, notes)
}

// ---------------------------------------------------------------------------------------------
// The protocol

/// The peer's loop: say READY, answer pings, ack batches, stop on STOP. `cpu`: the CPU this
/// thread is pinned to (`None`: unpinned, asked with `sched_getcpu` on every ping).
fn serve(end: &mut dyn End, idle: Duration, cpu: Option<u16>) -> Result<()> {
    end.send(header(READY, 0), false)?;
    let mut count = 0u64;
    loop {
        let (h, t) = end.recv(idle).context("waiting for the initiator")?;
        match h.kind {
            PING => {
                let mut p = header(PONG, h.seq);
                p.fwd_ns = t.saturating_sub(h.t_send);
                p.cpu = cpu.unwrap_or_else(current_cpu);
                end.send(p, true)?;
            }
            BATCH_FRAME => count += 1,
            BATCH_END => {
                count += 1;
                end.send(header(ACK, count), false)?;
                count = 0;
            }
            STOP => {
                end.send(header(ACK, 0), false)?;
                return Ok(());
            }
            k => bail!("unexpected frame kind {k}"),
        }
    }
}

/// The other end of a case, for liveness checks and the final reap.
enum PeerSide {
    Process(PeerProcess),
    Thread(Option<std::thread::JoinHandle<Result<()>>>),
}

impl PeerSide {
    /// Err if the peer already ended (with its reason).
    fn check(&mut self) -> Result<()> {
        match self {
            PeerSide::Process(p) => p.check(),
            PeerSide::Thread(h) => {
                if h.as_ref().is_some_and(|h| h.is_finished()) {
                    let r = h.take().map(|h| h.join());
                    return match r {
                        Some(Ok(Ok(()))) => Err(anyhow!("the peer thread ended early")),
                        Some(Ok(Err(e))) => Err(e.context("the peer thread failed")),
                        _ => Err(anyhow!("the peer thread panicked")),
                    };
                }
                Ok(())
            }
        }
    }

    /// Wait for a clean end (after STOP).
    fn finish(&mut self) -> Result<()> {
        match self {
            PeerSide::Process(p) => p.finish(),
            PeerSide::Thread(h) => match h.take().map(|h| h.join()) {
                None | Some(Ok(Ok(()))) => Ok(()),
                Some(Ok(Err(e))) => Err(e.context("the peer thread failed")),
                Some(Err(_)) => Err(anyhow!("the peer thread panicked")),
            },
        }
    }

    /// After a failure: kill and reap a process at once; join a thread (whose channels the
    /// caller has dropped, so it ends at its next receive).
    fn abort(&mut self) {
        match self {
            PeerSide::Process(p) => {
                if let Some(mut c) = p.child.take() {
                    let _ = c.kill();
                    let _ = c.wait();
                }
            }
            PeerSide::Thread(h) => {
                if let Some(h) = h.take() {
                    let _ = h.join();
                }
            }
        }
    }

    /// Add what is known about the peer to an error of the initiator.
    fn explain(&mut self, e: anyhow::Error) -> anyhow::Error {
        match self.check() {
            Err(pe) if format!("{e:#}").contains(&format!("{pe:#}")) => e,
            Err(pe) => e.context(format!("{pe:#}")),
            Ok(()) => e,
        }
    }
}

/// A child process running [`peer_main`]; killed and reaped on drop unless it finished.
struct PeerProcess {
    child: Option<Child>,
    /// Why the child ended, once it did (repeated by later checks).
    ended: Option<String>,
}

impl PeerProcess {
    fn spawn(exe: &Path, args: &[String]) -> Result<Self> {
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn()
            .with_context(|| format!("starting the bench peer {}", exe.display()))?;
        Ok(PeerProcess {
            child: Some(child),
            ended: None,
        })
    }

    fn stderr_of(child: &mut Child) -> String {
        let mut s = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut s);
        }
        let s = s.trim();
        if s.is_empty() {
            String::new()
        } else {
            format!(": {}", s.lines().last().unwrap_or(s))
        }
    }

    fn check(&mut self) -> Result<()> {
        let Some(child) = self.child.as_mut() else {
            bail!(
                "{}",
                self.ended.as_deref().unwrap_or("the peer process is gone")
            );
        };
        if let Some(st) = child.try_wait()? {
            let msg = format!(
                "the peer process (pid {}) exited with {st}{}",
                child.id(),
                Self::stderr_of(child)
            );
            self.child = None;
            self.ended = Some(msg.clone());
            bail!(msg);
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        let Some(mut child) = self.child.take() else {
            return Ok(());
        };
        let until = Instant::now() + WAIT_DEADLINE;
        loop {
            if let Some(st) = child.try_wait()? {
                ensure!(
                    st.success(),
                    "the peer process (pid {}) exited with {st}{}",
                    child.id(),
                    Self::stderr_of(&mut child)
                );
                return Ok(());
            }
            if Instant::now() >= until {
                let _ = child.kill();
                let _ = child.wait();
                bail!(
                    "the peer process (pid {}) did not exit within {WAIT_DEADLINE:?} after STOP; killed",
                    child.id()
                );
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

impl Drop for PeerProcess {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

struct Measured {
    hop: Histogram<u64>,
    rtt: Histogram<u64>,
    iterations: u64,
    same_cpu: u64,
    wake: WakeCounts,
    tput_msgs: u64,
    tput_secs: f64,
}

/// Receive within [`WAIT_DEADLINE`], checking every [`WATCH_SLICE`] of silence whether the peer
/// is still alive (a dead peer is reported within about one slice, not after the whole
/// deadline). A frame that is there, or arrives within the first slice, costs no clock read.
fn recv_watched(end: &mut dyn End, peer: &mut PeerSide) -> Result<(Header, u64)> {
    let mut waited = Duration::ZERO;
    loop {
        match end.recv(WATCH_SLICE) {
            Err(e) if e.is::<Silent>() => {
                peer.check()?;
                waited += WATCH_SLICE;
                if waited >= WAIT_DEADLINE {
                    return Err(Silent(WAIT_DEADLINE).into());
                }
            }
            r => return r,
        }
    }
}

/// How often a silent wait checks the peer's liveness.
const WATCH_SLICE: Duration = Duration::from_millis(100);

/// One ping-pong, from the two frames' own stamps (no clock read of its own).
#[derive(Debug, Clone, Copy)]
struct Trip {
    /// The ping's `t_send` (before its loan) to the pong's arrival, in the initiator.
    rtt: u64,
    fwd: u64,
    back: u64,
    /// When the pong arrived (CLOCK_MONOTONIC ns).
    t_recv: u64,
    /// Both ends were on the same CPU (the peer when it saw the ping, we when we saw the pong).
    same_cpu: bool,
}

fn ping(end: &mut dyn End, peer: &mut PeerSide, seq: u64, cpu: Option<u16>) -> Result<Trip> {
    let t_send = end.send(header(PING, seq), true)?;
    let (h, t_recv) = recv_watched(end, peer)?;
    ensure!(
        h.kind == PONG && h.seq == seq,
        "expected pong {seq}, got kind {} seq {} (lost or reordered frame)",
        h.kind,
        h.seq
    );
    Ok(Trip {
        rtt: t_recv.saturating_sub(t_send).max(1),
        fwd: h.fwd_ns.max(1),
        back: t_recv.saturating_sub(h.t_send).max(1),
        t_recv,
        same_cpu: h.cpu == cpu.unwrap_or_else(current_cpu),
    })
}

/// The latency phase, the throughput phase and STOP, over one end. `cpu`: the CPU this thread is
/// pinned to (`None`: unpinned).
fn measure(
    end: &mut dyn End,
    peer: &mut PeerSide,
    b: &Budget,
    stop: &Stop,
    cpu: Option<u16>,
) -> Result<Measured> {
    // READY, checking the peer while it starts.
    let start = Instant::now();
    loop {
        match end.recv(Duration::from_millis(20)) {
            Ok((h, _)) => {
                ensure!(h.kind == READY, "expected READY, got frame kind {}", h.kind);
                break;
            }
            Err(e) if e.is::<Silent>() => {
                peer.check()?;
                if start.elapsed() > STARTUP_DEADLINE {
                    bail!("the peer did not become ready within {STARTUP_DEADLINE:?}");
                }
                if stop.requested() {
                    return Err(Interrupted.into());
                }
            }
            Err(e) => return Err(e),
        }
    }
    let mut seq = 0u64;
    let t = Instant::now();
    while seq < b.warmup_max && (seq < 3 || t.elapsed() < b.warmup) {
        ping(end, peer, seq, cpu)?;
        seq += 1;
    }
    end.take_wake();

    // The timed loop only sends, receives and stores: the end of the budget is judged from the
    // pongs' arrival stamps, and the histograms are filled afterwards.
    let mut trips: Vec<Trip> = Vec::with_capacity(b.latency_max as usize);
    let until = monotonic_ns().saturating_add(b.latency.as_nanos() as u64);
    while (trips.len() as u64) < b.latency_max {
        let trip = ping(end, peer, seq, cpu)?;
        trips.push(trip);
        seq += 1;
        if trips.len() >= 5 && trip.t_recv >= until {
            break;
        }
        if trips.len().is_multiple_of(1024) && stop.requested() {
            return Err(Interrupted.into());
        }
    }
    let wake = end.take_wake();
    let mut hop = ns_histogram();
    let mut rtt = ns_histogram();
    let mut same_cpu = 0u64;
    for t in &trips {
        rtt.saturating_record(t.rtt);
        hop.saturating_record(t.fwd);
        hop.saturating_record(t.back);
        same_cpu += u64::from(t.same_cpu);
    }

    let mut tput_msgs = 0u64;
    let t = Instant::now();
    while tput_msgs == 0 || t.elapsed() < b.throughput {
        for j in 0..BATCH {
            let kind = if j + 1 == BATCH {
                BATCH_END
            } else {
                BATCH_FRAME
            };
            end.send(header(kind, seq), true)?;
            seq += 1;
        }
        let (h, _) = recv_watched(end, peer)?;
        ensure!(
            h.kind == ACK && h.seq == BATCH as u64,
            "batch of {BATCH}: the peer acked {} frames (kind {}): frames were lost",
            h.seq,
            h.kind
        );
        tput_msgs += BATCH as u64;
        if stop.requested() {
            return Err(Interrupted.into());
        }
    }
    let tput_secs = t.elapsed().as_secs_f64();

    end.send(header(STOP, seq), false)?;
    let (h, _) = recv_watched(end, peer)?;
    ensure!(h.kind == ACK, "expected the STOP ack, got kind {}", h.kind);
    Ok(Measured {
        hop,
        rtt,
        iterations: trips.len() as u64,
        same_cpu,
        wake,
        tput_msgs,
        tput_secs,
    })
}

// ---------------------------------------------------------------------------------------------
// The run

struct Ctx<'a> {
    opts: &'a CommOpts,
    exe: PathBuf,
    prefix: String,
    root: String,
    node: Node<ipc::Service>,
    budget: Budget,
    ping_budget: PingBudget,
    next_id: usize,
    stop: &'a Stop,
}

impl Ctx<'_> {
    fn peer_args(&self, case: &Case, id: usize, extra: &[String]) -> Vec<String> {
        let mut a = self.opts.peer_args.clone();
        a.push("comm".into());
        let (spin, yld) = match case.wait {
            WaitStrategy::Hybrid { spin, yield_for } => (spin.as_nanos(), yield_for.as_nanos()),
            _ => (0, 0),
        };
        a.extend([
            format!("transport={}", case.transport.name()),
            format!("wait={}", case.wait.name()),
            format!("spin_ns={spin}"),
            format!("yield_ns={yld}"),
            format!("payload={}", case.payload.arg()),
            format!("size={}", case.payload.bytes()),
            format!("touch={}", u8::from(case.touch)),
            format!("prefix={}", self.prefix),
            format!("root={}", self.root),
            format!("service=shoal-bench/c{id}"),
            format!("parent={}", std::process::id()),
        ]);
        if let Some([_, peer_cpu]) = case.placement.cpus() {
            a.push(format!("cpu={peer_cpu}"));
        }
        a.extend(extra.iter().cloned());
        a
    }

    fn run_case(&mut self, case: &Case) -> Result<Measured> {
        let id = self.next_id;
        self.next_id += 1;
        let base = format!("shoal-bench/c{id}");
        let cpus = case.placement.cpus();
        let (mut end, mut peer): (Box<dyn End>, PeerSide) = match case.transport {
            Transport::Iceoryx2 => {
                let end: Box<dyn End> = match case.payload {
                    Payload::Bytes(n) => Box::new(IceBytes::new(
                        &self.node, &base, true, case.wait, n, case.touch,
                    )?),
                    Payload::State => Box::new(IceTyped::<StateFrame>::new(
                        &self.node, &base, true, case.wait,
                    )?),
                    Payload::Delivery => Box::new(IceTyped::<DeliveryFrame>::new(
                        &self.node, &base, true, case.wait,
                    )?),
                };
                let args = self.peer_args(case, id, &[]);
                (
                    end,
                    PeerSide::Process(PeerProcess::spawn(&self.exe, &args)?),
                )
            }
            Transport::Uds => {
                let (stream, proc) = self.uds_peer(case, id, &[])?;
                (
                    Box::new(UdsEnd::new(stream, case.payload, case.touch)?),
                    PeerSide::Process(proc),
                )
            }
            Transport::Crossbeam => {
                let (a, mut b): (Box<dyn End>, Box<dyn End + Send>) = match case.payload {
                    Payload::Bytes(n) => {
                        let (a, b) = xbytes_pair(case.wait, n, case.touch);
                        (Box::new(a), Box::new(b))
                    }
                    Payload::State => {
                        let (a, b) = xtyped_pair::<StateFrame>(case.wait);
                        (Box::new(a), Box::new(b))
                    }
                    Payload::Delivery => {
                        let (a, b) = xtyped_pair::<DeliveryFrame>(case.wait);
                        (Box::new(a), Box::new(b))
                    }
                };
                let peer_cpu = cpus.map(|c| c[1]);
                let h = std::thread::Builder::new()
                    .name("bench-peer".into())
                    .spawn(move || -> Result<()> {
                        if let Some(c) = peer_cpu {
                            affinity::pin_current_thread(c).context("pinning the peer thread")?;
                        }
                        serve(b.as_mut(), PEER_IDLE, peer_cpu.map(cpu_id))
                    })
                    .context("starting the peer thread")?;
                (a, PeerSide::Thread(Some(h)))
            }
        };
        let _affinity = AffinityGuard::save();
        if let Some([mine, _]) = cpus {
            affinity::pin_current_thread(mine).with_context(|| format!("pinning to CPU {mine}"))?;
        }
        let my_cpu = cpus.map(|[mine, _]| cpu_id(mine));
        let m = measure(end.as_mut(), &mut peer, &self.budget, self.stop, my_cpu)
            .map_err(|e| peer.explain(e));
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                drop(end); // a thread peer sees the disconnect and ends
                peer.abort();
                return Err(e);
            }
        };
        peer.finish()?;
        drop(end);
        Ok(m)
    }

    /// A socket in the run's root, a peer process started with `socket=<it>`, and the peer's
    /// connection.
    fn uds_peer(
        &self,
        case: &Case,
        id: usize,
        extra: &[String],
    ) -> Result<(UnixStream, PeerProcess)> {
        let path = format!("{}c{id}.sock", self.root);
        let listener = UnixListener::bind(&path).with_context(|| format!("binding {path}"))?;
        listener.set_nonblocking(true)?;
        let mut args = vec![format!("socket={path}")];
        args.extend(extra.iter().cloned());
        let args = self.peer_args(case, id, &args);
        let mut proc = PeerProcess::spawn(&self.exe, &args)?;
        let t = Instant::now();
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    proc.check()?;
                    ensure!(
                        t.elapsed() < STARTUP_DEADLINE,
                        "the peer did not connect to {path} within {STARTUP_DEADLINE:?}"
                    );
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => return Err(e).context("accepting the peer's connection"),
            }
        };
        drop(listener);
        let _ = std::fs::remove_file(&path);
        Ok((stream, proc))
    }

    /// One `pingpong` case (see `pingpong.rs`): between two threads of this process or between
    /// this process and a peer process.
    fn run_pingpong(&mut self, pc: &PingCase) -> Result<PingMeasured> {
        let id = self.next_id;
        self.next_id += 1;
        let base = format!("shoal-bench/c{id}");
        let size = pc.size;
        let cpus = pc.placement.cpus();
        let _affinity = AffinityGuard::save();
        if let Some([mine, _]) = cpus {
            affinity::pin_current_thread(mine).with_context(|| format!("pinning to CPU {mine}"))?;
        }
        let peer_cpu = cpus.map(|c| c[1]);
        let budget = self.ping_budget;
        // The peer process's arguments: those of a one-hop case of the same transport and
        // placement, plus `mode=pingpong`.
        let as_case = Case {
            transport: pc.transport,
            wait: WaitStrategy::Spin,
            placement: pc.placement,
            payload: Payload::Bytes(size),
            touch: false,
        };
        let mode = ["mode=pingpong".to_string()];
        match (pc.transport, pc.ends) {
            (Transport::Iceoryx2, ends) => {
                let (a2b, b2a) = ice_services(&self.node, &base, true)?;
                let mut a = IcePing::new(&a2b, &b2a, size)?;
                match ends {
                    Ends::Threads => {
                        let (a2b, b2a) = (&a2b, &b2a);
                        in_threads(
                            &mut a,
                            move || IcePing::new(b2a, a2b, size),
                            peer_cpu,
                            budget,
                        )
                    }
                    Ends::Processes => {
                        let args = self.peer_args(&as_case, id, &mode);
                        let mut proc = PeerProcess::spawn(&self.exe, &args)?;
                        let m = lead_process(&mut a, budget, || proc.check(), STARTUP_DEADLINE)
                            .map_err(|e| match proc.check() {
                                Err(pe) => e.context(format!("{pe:#}")),
                                Ok(()) => e,
                            })?;
                        proc.finish()?;
                        Ok(m)
                    }
                }
            }
            (Transport::Uds, Ends::Threads) => {
                let (x, y) = UnixStream::pair().context("a unix socket pair")?;
                let mut a = UdsPing::new(x, size)?;
                in_threads(&mut a, move || UdsPing::new(y, size), peer_cpu, budget)
            }
            (Transport::Uds, Ends::Processes) => {
                let (stream, mut proc) = self.uds_peer(&as_case, id, &mode)?;
                let mut a = UdsPing::new(stream, size)?;
                let m = lead_process(&mut a, budget, || proc.check(), STARTUP_DEADLINE).map_err(
                    |e| match proc.check() {
                        Err(pe) => e.context(format!("{pe:#}")),
                        Ok(()) => e,
                    },
                )?;
                proc.finish()?;
                Ok(m)
            }
            (Transport::Crossbeam, Ends::Threads) => {
                let (mut a, b) = xping_pair(size);
                in_threads(&mut a, move || Ok(b), peer_cpu, budget)
            }
            (Transport::Crossbeam, Ends::Processes) => {
                bail!("crossbeam channels do not cross processes")
            }
        }
    }
}

/// A CPU number as the bench header carries it.
fn cpu_id(c: usize) -> u16 {
    u16::try_from(c).unwrap_or(u16::MAX)
}

/// Removes every /dev/shm entry starting with the prefix when dropped.
struct ShmGuard {
    prefix: String,
}

impl Drop for ShmGuard {
    fn drop(&mut self) {
        remove_prefixed(&self.prefix);
    }
}

const SHM: &str = "/dev/shm";
const PREFIX_STEM: &str = "shoal_bench_";

/// Remove /dev/shm entries starting with `prefix`; returns how many.
fn remove_prefixed(prefix: &str) -> usize {
    let mut n = 0;
    if let Ok(rd) = std::fs::read_dir(SHM) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let p = e.path();
                let ok = if p.is_dir() {
                    std::fs::remove_dir_all(&p).is_ok()
                } else {
                    std::fs::remove_file(&p).is_ok()
                };
                n += usize::from(ok);
            }
        }
    }
    n
}

/// Entries left by bench runs whose process is gone (`shoal_bench_<pid>_…`).
fn clean_stale() -> usize {
    let mut dead = std::collections::BTreeSet::new();
    if let Ok(rd) = std::fs::read_dir(SHM) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = name.strip_prefix(PREFIX_STEM)
                && let Some((pid, _)) = rest.split_once('_')
                && let Ok(pid) = pid.parse::<u32>()
                && !Path::new(&format!("/proc/{pid}")).exists()
            {
                dead.insert(pid);
            }
        }
    }
    dead.iter()
        .map(|pid| remove_prefixed(&format!("{PREFIX_STEM}{pid}_")))
        .sum()
}

/// Files currently in /dev/shm with this prefix (for the tests and the run's own check).
pub(crate) fn leftover_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir(SHM)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// The run's one iceoryx2 configuration (the transport's), under the bench's own prefix and root.
fn ice_config(prefix: &str, root: &str) -> Result<Config> {
    Ok(shoal_transport::ipc::run_config(prefix, Path::new(root))?)
}

fn ice_node(cfg: &Config, name: &str) -> Result<Node<ipc::Service>> {
    Ok(shoal_transport::ipc::run_node(cfg, name)?)
}

/// Run the benchmark (see the module doc), stopping with [`Interrupted`] (after cleaning up)
/// once `stop` is set.
pub(crate) fn run_until(opts: &CommOpts, stop: &Stop) -> Result<BenchReport> {
    let started = Instant::now();
    let meter = LoadMeter::start();
    set_log_level(LogLevel::Error);
    let clock_read_ns = clock_read_cost_ns();
    let prefix = format!("{PREFIX_STEM}{}_", std::process::id());
    let root = format!("{SHM}/{prefix}root/");
    let mut notes = Vec::new();
    let guard = claim_shm(&prefix, &root, &mut notes)?;
    let cfg = ice_config(&prefix, &root)?;
    let exe = match &opts.peer_exe {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("locating the current executable")?,
    };
    let cpus = affinity::allowed_cpus();
    let (cases, case_notes) = case_list(opts, &cpus);
    notes.extend(case_notes);
    let (ping_cases, ping_notes) = ping_case_list(opts, &cpus);
    notes.extend(ping_notes);
    let budget = Budget::for_opts(opts.quick);
    let ping_budget = ping_budget(opts.quick);
    let mut ctx = Ctx {
        opts,
        exe,
        prefix: prefix.clone(),
        root: root.clone(),
        node: ice_node(&cfg, "shoal-bench")?,
        budget,
        ping_budget,
        next_id: 0,
        stop,
    };
    let total = cases.len() + ping_cases.len();
    let mut results = Vec::with_capacity(total);
    run_one_hop_cases(&mut ctx, &cases, total, &mut results)?;
    run_ping_cases(&mut ctx, &ping_cases, cases.len(), total, &mut results)?;
    drop(ctx);
    drop(guard);
    let left = leftover_files(&prefix);
    if !left.is_empty() {
        notes.push(format!(
            "could not remove from /dev/shm: {}",
            left.join(", ")
        ));
    }
    let (spin, yld) = match opts.hybrid {
        WaitStrategy::Hybrid { spin, yield_for } => (spin, yield_for),
        _ => (Duration::ZERO, Duration::ZERO),
    };
    let settings = CommSettings {
        quick: opts.quick,
        pin: opts.pin,
        iceoryx2_prefix: prefix,
        hybrid_spin_us: spin.as_secs_f64() * 1e6,
        hybrid_yield_us: yld.as_secs_f64() * 1e6,
        batch: BATCH,
        warmup_s: budget.warmup.as_secs_f64(),
        latency_s: budget.latency.as_secs_f64(),
        latency_max_round_trips: budget.latency_max,
        throughput_s: budget.throughput.as_secs_f64(),
        wait_deadline_s: WAIT_DEADLINE.as_secs_f64(),
        cpus: cpus.iter().take(2).copied().collect(),
        clock_read_ns,
        pingpong_max_iterations: ping_budget.max,
        pingpong_budget_s: ping_budget.time.as_secs_f64(),
        latency_metric: "p50_us..max_us: one-hop latency from CLOCK_MONOTONIC timestamps, both \
                         directions of a ping-pong pooled: the writer stamps t_send before it loans \
                         and fills the frame (what a Shoal message pays: loan, write, send), the \
                         reader stamps the arrival as soon as receive returns the frame, before it \
                         reads the header; round_trip: the ping's t_send to the pong's arrival in \
                         the initiator. Nothing else in the loop reads a clock; the histograms are \
                         filled after it"
            .into(),
        pingpong_metric: "latency_ns = total / iterations / 2 of a busy-wait A -> B -> A loop, \
                          iceoryx2's own benchmark method (benchmark-publish-subscribe): payloads \
                          never written or read, the next message loaned while waiting, the clock \
                          read only before the first send and after the last answer"
            .into(),
        throughput_metric: format!(
            "msgs_per_s: one-way streaming in batches of {BATCH} frames, one small ack per batch; \
             gb_per_s = msgs_per_s × payload_bytes / 1e9, only where every byte was written \
             (touch); untouched rows are a rate of handing over buffers (data: zero-copy) or, for \
             uds, of the kernel copying bytes nobody wrote (data: kernel copy)"
        ),
        throughput_window: BATCH,
        throughput_backpressure: format!(
            "the sender waits for the ack of each batch before it sends the next, so at most \
             {BATCH} frames are in flight: iceoryx2's subscriber buffer ({BATCH}) never overflows, \
             crossbeam's bounded channel ({}) never blocks, the socket's buffer may block the \
             writer",
            BATCH + 4
        ),
        load: meter.finish(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    let mut doc = BenchDoc::new("comm", settings, results);
    doc.checks = checks(&doc.results, clock_read_ns);
    doc.notes = notes;
    Ok(doc)
}

/// Remove what earlier runs left in /dev/shm and make this run's root there; the guard removes
/// this run's entries when dropped, whichever way the bench ends.
fn claim_shm(prefix: &str, root: &str, notes: &mut Vec<String>) -> Result<ShmGuard> {
    let stale = clean_stale() + remove_prefixed(prefix);
    if stale > 0 {
        notes.push(format!(
            "removed {stale} stale /dev/shm entries of earlier bench runs"
        ));
    }
    let guard = ShmGuard {
        prefix: prefix.to_string(),
    };
    std::fs::create_dir_all(root).with_context(|| format!("creating {root}"))?;
    Ok(guard)
}

/// The one-hop cases in order, a progress line after each with `--progress`.
fn run_one_hop_cases(
    ctx: &mut Ctx<'_>,
    cases: &[Case],
    total: usize,
    results: &mut Vec<CommRow>,
) -> Result<()> {
    for (i, case) in cases.iter().enumerate() {
        if ctx.stop.requested() {
            return Err(Interrupted.into());
        }
        let m = ctx
            .run_case(case)
            .with_context(|| format!("bench comm: {}", case.label()))?;
        let r = to_result(case, &m);
        if ctx.opts.progress {
            eprintln!(
                "[{:>3}/{total}] {:<52} one-hop p50 {:>9.2} µs  rtt p50 {:>9.2} µs  {:>11.0} msg/s",
                i + 1,
                case.label(),
                r.one_hop.p50_us,
                r.round_trip.p50_us,
                r.msgs_per_s
            );
        }
        results.push(CommRow::OneHop(r));
    }
    Ok(())
}

/// The pingpong cases, numbered after the `before` one-hop cases in the progress lines.
fn run_ping_cases(
    ctx: &mut Ctx<'_>,
    ping_cases: &[PingCase],
    before: usize,
    total: usize,
    results: &mut Vec<CommRow>,
) -> Result<()> {
    for (i, pc) in ping_cases.iter().enumerate() {
        if ctx.stop.requested() {
            return Err(Interrupted.into());
        }
        let m = ctx
            .run_pingpong(pc)
            .with_context(|| format!("bench comm: {}", pc.label()))?;
        let r = to_ping_result(pc, &m);
        if ctx.opts.progress {
            eprintln!(
                "[{:>3}/{total}] {:<52} latency {:>9.1} ns  ({} round trips)",
                before + i + 1,
                pc.label(),
                r.latency_ns,
                r.iterations
            );
        }
        results.push(CommRow::Pingpong(r));
    }
    Ok(())
}

/// ns per CLOCK_MONOTONIC read: the median of 15 batches of 20 000 back-to-back reads.
fn clock_read_cost_ns() -> f64 {
    const READS: u64 = 20_000;
    let per_batch: Vec<f64> = (0..15)
        .map(|_| {
            let t0 = monotonic_ns();
            let mut acc = 0u64;
            for _ in 0..READS {
                acc = acc.wrapping_add(monotonic_ns());
            }
            let t1 = monotonic_ns();
            std::hint::black_box(acc);
            t1.saturating_sub(t0) as f64 / READS as f64
        })
        .collect();
    super::median(&per_batch)
}

fn to_result(case: &Case, m: &Measured) -> CommResult {
    let bytes = case.payload.bytes();
    let msgs_per_s = if m.tput_secs > 0.0 {
        m.tput_msgs as f64 / m.tput_secs
    } else {
        0.0
    };
    let data = if case.touch {
        "written"
    } else if case.transport == Transport::Uds {
        "kernel copy"
    } else {
        "zero-copy"
    };
    CommResult {
        transport: case.transport.name().into(),
        wait: case.wait.name().into(),
        placement: case.placement.name().into(),
        cpus: case.placement.cpus(),
        ends: Ends::of(case.transport).name().into(),
        touch: case.touch,
        payload_bytes: bytes,
        message_type: case.payload.type_name().into(),
        metric: "one_hop".into(),
        one_hop: Percentiles::from_ns(&m.hop),
        round_trip: Percentiles::from_ns(&m.rtt),
        iterations: m.iterations,
        same_cpu_fraction: m.same_cpu as f64 / m.iterations.max(1) as f64,
        data: data.into(),
        msgs_per_s,
        gb_per_s: case.touch.then(|| msgs_per_s * bytes as f64 / 1e9),
        throughput_msgs: m.tput_msgs,
        wake: matches!(case.wait, WaitStrategy::Hybrid { .. }).then_some(m.wake),
    }
}

fn to_ping_result(pc: &PingCase, m: &PingMeasured) -> PingpongResult {
    let total_s = m.total.as_secs_f64();
    PingpongResult {
        transport: pc.transport.name().into(),
        wait: "spin".into(),
        placement: pc.placement.name().into(),
        cpus: pc.placement.cpus(),
        ends: pc.ends.name().into(),
        touch: false,
        payload_bytes: pc.size,
        message_type: "bytes".into(),
        metric: "pingpong".into(),
        iterations: m.iterations,
        total_s,
        latency_ns: total_s * 1e9 / m.iterations.max(1) as f64 / 2.0,
    }
}

/// The claims the bench exists to show, on untouched byte payloads, each transport at its best
/// (wait, placement) for 1 MiB: iceoryx2's 1 MiB / 64 B one-hop p50 within that same
/// configuration (size independence; the detail lists every configuration's ratio), and UDS's
/// best 1 MiB p50 over iceoryx2's. Unpinned rows are only paired when both sizes ran with the
/// same observed placement (both mostly on one CPU, or both mostly on two). Then the one-hop
/// method against the round trips ([`bound_checks`]).
fn checks(rows: &[CommRow], clock_read_ns: f64) -> Vec<Check> {
    let rs: Vec<CommResult> = rows.iter().filter_map(CommRow::one_hop).cloned().collect();
    let mut out = size_checks(&rs);
    out.extend(bound_checks(&rs, clock_read_ns));
    out
}

/// iceoryx2 spin, untouched bytes, ends on two CPUs (cross-core, or unpinned without `--pin`):
/// the one-hop p50 exceeds half the round trip measured in the same loop by at most one clock
/// read (the one-way stamps add a clock read to each hop, nothing else). The `pingpong` of the
/// same case is shown beside the one-hop in the table but is no check: it is a mean over every
/// round trip, preemptions included, where the one-hop is a median, and a Shoal hop also pays
/// what upstream's loop leaves out (the loan on the critical path, the reader's header read).
fn bound_checks(rs: &[CommResult], clock_read_ns: f64) -> Vec<Check> {
    let placement = if rs.iter().any(|r| r.placement == "cross-core") {
        "cross-core"
    } else {
        "unpinned"
    };
    let rows: Vec<&CommResult> = rs
        .iter()
        .filter(|r| {
            r.transport == "iceoryx2"
                && r.wait == "spin"
                && r.placement == placement
                && r.message_type == "bytes"
                && !r.touch
        })
        .collect();
    let mut out = Vec::new();
    let worst = |v: &[(f64, String)]| v.iter().map(|(x, _)| *x).fold(f64::NEG_INFINITY, f64::max);
    let excess: Vec<(f64, String)> = rows
        .iter()
        .map(|r| {
            let x = (r.one_hop.p50_us - r.round_trip.p50_us / 2.0) * 1e3;
            (
                x,
                format!(
                    "{}: one-hop {:.0} ns, round trip / 2 {:.0} ns",
                    human_bytes(r.payload_bytes),
                    r.one_hop.p50_us * 1e3,
                    r.round_trip.p50_us * 1e3 / 2.0
                ),
            )
        })
        .collect();
    if !excess.is_empty() {
        out.push(Check::at_most(
            "iceoryx2 spin: one-hop p50 − round trip p50 / 2, ns (at most one clock read)",
            worst(&excess),
            clock_read_ns,
            format!(
                "{placement}, untouched; {}; a clock read costs {clock_read_ns:.0} ns",
                excess
                    .iter()
                    .map(|(_, d)| d.as_str())
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
        ));
    }
    out
}

/// The size-independence and UDS-vs-iceoryx2 claims (see [`checks`]).
fn size_checks(rs: &[CommResult]) -> Vec<Check> {
    let mib = 1 << 20;
    let untouched = |transport: &str, bytes: usize| {
        rs.iter()
            .filter(move |r| {
                r.transport == transport
                    && r.payload_bytes == bytes
                    && r.message_type == "bytes"
                    && !r.touch
            })
            .collect::<Vec<_>>()
    };
    let best = |v: &[&'_ CommResult]| {
        v.iter()
            .copied()
            .min_by(|a, b| a.one_hop.p50_us.total_cmp(&b.one_hop.p50_us))
            .cloned()
    };
    let name = |r: &CommResult| format!("{} {} {}", r.transport, r.wait, r.placement);
    let mut out = Vec::new();
    let ice_big = untouched("iceoryx2", mib);
    let ice_small = untouched("iceoryx2", 64);
    let pair_up = |same_observed: bool| -> Vec<(&CommResult, &CommResult)> {
        ice_big
            .iter()
            .filter_map(|b| {
                ice_small
                    .iter()
                    .find(|s| {
                        s.wait == b.wait
                            && s.placement == b.placement
                            && (!same_observed
                                || (s.same_cpu_fraction >= 0.5) == (b.same_cpu_fraction >= 0.5))
                    })
                    .map(|s| (*b, *s))
            })
            .collect()
    };
    let mut pairs = pair_up(true);
    let mut caveat = "";
    if pairs.is_empty() {
        pairs = pair_up(false);
        caveat = "; no configuration ran both sizes with the same observed placement";
    }
    if let Some((big, small)) = pairs
        .iter()
        .min_by(|x, y| x.0.one_hop.p50_us.total_cmp(&y.0.one_hop.p50_us))
    {
        let all: Vec<String> = pairs
            .iter()
            .map(|(b, s)| {
                format!(
                    "{} {}: {:.2}",
                    b.wait,
                    b.placement,
                    b.one_hop.p50_us / s.one_hop.p50_us.max(1e-3)
                )
            })
            .collect();
        // The limit separates handing a buffer over from copying it: writing 1 MiB costs
        // 40–55 µs here (the `touch` rows), 30× or more a 64 B hop of 1–1.5 µs, while a
        // hand-over of either size is the same few cache lines; 3 leaves room for the noise.
        out.push(Check::at_most(
            "iceoryx2 zero copy: one-hop p50 at 1 MiB / at 64 B",
            big.one_hop.p50_us / small.one_hop.p50_us.max(1e-3),
            3.0,
            format!(
                "{}: {:.2} µs at 1 MiB vs {:.2} µs at 64 B, untouched (every configuration: {}{caveat})",
                name(big),
                big.one_hop.p50_us,
                small.one_hop.p50_us,
                all.join(", ")
            ),
        ));
    }
    if let (Some(uds), Some(ice)) = (best(&untouched("uds", mib)), best(&ice_big)) {
        // The socket copies the megabyte into the kernel and out again: two copies of
        // 40–55 µs each against a 1–1.5 µs hand-over is 50× or more; 20 is the claim "a
        // kernel copy costs an order of magnitude more" with room for a quick copy.
        out.push(Check::at_least(
            "uds / iceoryx2 best one-hop p50 at 1 MiB",
            uds.one_hop.p50_us / ice.one_hop.p50_us.max(1e-3),
            20.0,
            format!(
                "{} {:.1} µs vs {} {:.2} µs (untouched)",
                name(&uds),
                uds.one_hop.p50_us,
                name(&ice),
                ice.one_hop.p50_us
            ),
        ));
    }
    out
}

impl BenchDoc<CommRow, CommSettings> {
    /// The human-readable table (what `shoal bench comm` prints without `--json`).
    pub(crate) fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = self.table_heading();
        let pings: Vec<&PingpongResult> =
            self.results.iter().filter_map(CommRow::pingpong).collect();
        self.one_hop_tables(&mut s, &pings);
        if !pings.is_empty() {
            pingpong_table(&mut s, &pings);
        }
        if !self.checks.is_empty() {
            let _ = writeln!(s);
        }
        super::write_footer(
            &mut s,
            &self.checks,
            &self.notes,
            self.settings.elapsed_s,
            1,
        );
        s
    }

    /// The command, the machine and what each column measures.
    fn table_heading(&self) -> String {
        use std::fmt::Write as _;
        let h = &self.hardware;
        let st = &self.settings;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "shoal bench comm{}{} — {}",
            if st.quick { " --quick" } else { "" },
            if st.pin { " --pin" } else { "" },
            h.summary()
        );
        let _ = writeln!(
            s,
            "{}; a clock read costs {:.1} ns.",
            st.load.describe(),
            st.clock_read_ns
        );
        let _ = writeln!(
            s,
            "one-hop: CLOCK_MONOTONIC stamps in the frame (µs): the writer's before its loan, the \
             reader's when receive returns it; rtt = the same ping-pong, t_send to arrival; pingpong \
             = iceoryx2's own method, busy-wait A→B→A, total / N / 2 (µs), same transport and \
             ends, untouched. msgs/s: streaming, window {} frames, the sender waits for each \
             batch's ack; GB/s only where the sender wrote every byte (touch), zero-copy = buffers \
             handed over, kernel copy = the socket copied bytes nobody wrote. 1cpu = round trips \
             with both ends on one CPU. hybrid = spin {:.0} µs, yield {:.0} µs, then block.",
            st.throughput_window, st.hybrid_spin_us, st.hybrid_yield_us
        );
        s
    }

    /// One table per placement of the one-hop rows, each with the pingpong figure of its
    /// transport, ends and size where one was measured.
    fn one_hop_tables(&self, s: &mut String, pings: &[&PingpongResult]) {
        use std::fmt::Write as _;
        let pingpong_of = |r: &CommResult| {
            pings
                .iter()
                .find(|p| {
                    (r.wait == "spin" || r.transport == "uds")
                        && !r.touch
                        && r.message_type == "bytes"
                        && p.transport == r.transport
                        && p.ends == r.ends
                        && p.placement == r.placement
                        && p.payload_bytes == r.payload_bytes
                })
                .map_or_else(|| "-".to_string(), |p| format!("{:.2}", p.latency_ns / 1e3))
        };
        let mut placement = "";
        for r in self.results.iter().filter_map(CommRow::one_hop) {
            if r.placement != placement {
                placement = &r.placement;
                let cpus = r
                    .cpus
                    .map(|[a, b]| format!(" (CPUs {a},{b})"))
                    .unwrap_or_default();
                let _ = writeln!(s, "\n== {placement}{cpus}");
                let _ = writeln!(
                    s,
                    "{:<10} {:<8} {:<12} {:>7} {:<5} | {:>8} {:>8} {:>8} {:>8} {:>9} | {:>8} {:>8} | {:>11} {:>11} | {:>6} {:>5}",
                    "transport",
                    "wait",
                    "message",
                    "bytes",
                    "touch",
                    "p50",
                    "p90",
                    "p99",
                    "p99.9",
                    "max",
                    "rtt p50",
                    "pingpong",
                    "msgs/s",
                    "GB/s",
                    "iters",
                    "1cpu"
                );
            }
            let gbs = match r.gb_per_s {
                Some(g) => format!("{g:.3}"),
                None => r.data.clone(),
            };
            let size = if r.message_type == "bytes" {
                human_bytes(r.payload_bytes)
            } else {
                format!("{} B", r.payload_bytes)
            };
            let _ = writeln!(
                s,
                "{:<10} {:<8} {:<12} {:>7} {:<5} | {:>8.2} {:>8.2} {:>8.2} {:>8.1} {:>9.1} | {:>8.2} {:>8} | {:>11.0} {:>11} | {:>6} {:>4.0}%",
                r.transport,
                r.wait,
                r.message_type,
                size,
                if r.touch { "yes" } else { "no" },
                r.one_hop.p50_us,
                r.one_hop.p90_us,
                r.one_hop.p99_us,
                r.one_hop.p999_us,
                r.one_hop.max_us,
                r.round_trip.p50_us,
                pingpong_of(r),
                r.msgs_per_s,
                gbs,
                r.iterations,
                r.same_cpu_fraction * 100.0
            );
        }
    }
}

/// iceoryx2's own pingpong method, one row per case.
fn pingpong_table(s: &mut String, pings: &[&PingpongResult]) {
    use std::fmt::Write as _;
    let _ = writeln!(
        s,
        "\n== pingpong: iceoryx2's method (busy-wait A→B→A, total / N / 2), untouched"
    );
    let _ = writeln!(
        s,
        "{:<10} {:<10} {:<11} {:>7} | {:>12} {:>10} {:>9}",
        "transport", "ends", "placement", "bytes", "latency ns", "N", "total s"
    );
    for p in pings {
        let _ = writeln!(
            s,
            "{:<10} {:<10} {:<11} {:>7} | {:>12.1} {:>10} {:>9.3}",
            p.transport,
            p.ends,
            p.placement,
            human_bytes(p.payload_bytes),
            p.latency_ns,
            p.iterations,
            p.total_s
        );
    }
}

// ---------------------------------------------------------------------------------------------
// The peer role

/// Entry point of the peer role. `args` are the arguments AFTER the role selector (by default
/// `bench-peer`), i.e. `["comm", "transport=…", …]`. Returns the process exit code: 0 after a
/// clean STOP, 2 for bad arguments or no live initiator, 3 for a runtime failure.
pub(crate) fn peer_main(args: &[String]) -> i32 {
    match peer(args) {
        Ok(()) => 0,
        Err(PeerError::Usage(m)) => {
            eprintln!("error: bench-peer: {m}");
            2
        }
        Err(PeerError::Runtime(e)) => {
            eprintln!("error: bench-peer: {e:#}");
            3
        }
    }
}

enum PeerError {
    Usage(String),
    Runtime(anyhow::Error),
}

impl From<anyhow::Error> for PeerError {
    fn from(e: anyhow::Error) -> Self {
        PeerError::Runtime(e)
    }
}

fn peer(args: &[String]) -> std::result::Result<(), PeerError> {
    let usage = |m: String| PeerError::Usage(m);
    match args.first().map(String::as_str) {
        Some("comm") => {}
        other => {
            return Err(usage(format!(
                "expected `comm key=value…`, got {other:?} (this role is started by `shoal bench comm`)"
            )));
        }
    }
    let kv: std::collections::HashMap<&str, &str> =
        args[1..].iter().filter_map(|a| a.split_once('=')).collect();
    let get = |k: &str| {
        kv.get(k)
            .copied()
            .ok_or_else(|| usage(format!("missing {k}=…")))
    };
    let num = |k: &str| -> std::result::Result<u64, PeerError> {
        get(k)?
            .parse()
            .map_err(|_| usage(format!("{k}: not a number")))
    };
    // Die with the initiator; refuse to run without it.
    let parent = num("parent")?;
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of this process.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    // SAFETY: getppid has no preconditions.
    let ppid = unsafe { libc::getppid() };
    if u64::from(ppid as u32) != parent {
        return Err(usage(format!(
            "the initiator (pid {parent}) is not this process's parent: started by hand?"
        )));
    }
    set_log_level(LogLevel::Error);
    let transport =
        Transport::parse(get("transport")?).ok_or_else(|| usage("bad transport".into()))?;
    let wait = match get("wait")? {
        "spin" => WaitStrategy::Spin,
        "blocking" => WaitStrategy::Blocking,
        "hybrid" => WaitStrategy::Hybrid {
            spin: Duration::from_nanos(num("spin_ns")?),
            yield_for: Duration::from_nanos(num("yield_ns")?),
        },
        w => return Err(usage(format!("bad wait {w:?}"))),
    };
    let size = num("size")? as usize;
    let payload = match get("payload")? {
        "bytes" => Payload::Bytes(size),
        "state" => Payload::State,
        "delivery" => Payload::Delivery,
        p => return Err(usage(format!("bad payload {p:?}"))),
    };
    ensure_size(payload, size).map_err(|e| usage(format!("{e}")))?;
    let touch = num("touch")? != 0;
    let mut cpu = None;
    if let Some(c) = kv.get("cpu") {
        let c: usize = c.parse().map_err(|_| usage("cpu: not a number".into()))?;
        affinity::pin_current_thread(c).with_context(|| format!("pinning to CPU {c}"))?;
        cpu = Some(cpu_id(c));
    }
    match kv.get("mode").copied() {
        None | Some("onehop") => {}
        Some("pingpong") => {
            return match transport {
                Transport::Iceoryx2 => {
                    let cfg = ice_config(get("prefix")?, get("root")?)?;
                    let node = ice_node(&cfg, "shoal-bench-peer")?;
                    let (a2b, b2a) = ice_services(&node, get("service")?, false)?;
                    let mut b = IcePing::new(&b2a, &a2b, size)?;
                    Ok(follow_process(&mut b, PEER_IDLE)?)
                }
                Transport::Uds => {
                    let path = get("socket")?;
                    let stream = UnixStream::connect(path)
                        .with_context(|| format!("connecting to {path}"))?;
                    let mut b = UdsPing::new(stream, size)?;
                    Ok(follow_process(&mut b, PEER_IDLE)?)
                }
                Transport::Crossbeam => Err(usage(
                    "crossbeam runs in threads, not in a peer process".into(),
                )),
            };
        }
        Some(m) => return Err(usage(format!("bad mode {m:?}"))),
    }
    match transport {
        Transport::Iceoryx2 => {
            let cfg = ice_config(get("prefix")?, get("root")?)?;
            let node = ice_node(&cfg, "shoal-bench-peer")?;
            let base = get("service")?;
            let mut end: Box<dyn End> = match payload {
                Payload::Bytes(n) => Box::new(IceBytes::new(&node, base, false, wait, n, touch)?),
                Payload::State => Box::new(IceTyped::<StateFrame>::new(&node, base, false, wait)?),
                Payload::Delivery => {
                    Box::new(IceTyped::<DeliveryFrame>::new(&node, base, false, wait)?)
                }
            };
            serve(end.as_mut(), PEER_IDLE, cpu)?;
        }
        Transport::Uds => {
            let path = get("socket")?;
            let stream =
                UnixStream::connect(path).with_context(|| format!("connecting to {path}"))?;
            let mut end = UdsEnd::new(stream, payload, touch)?;
            serve(&mut end, PEER_IDLE, cpu)?;
        }
        Transport::Crossbeam => {
            return Err(usage(
                "crossbeam runs in threads, not in a peer process".into(),
            ));
        }
    }
    Ok(())
}

fn ensure_size(p: Payload, size: usize) -> Result<()> {
    ensure!(
        p.bytes() == size && size >= SMALL,
        "size {size} does not fit payload {p:?}"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_protocol::{Delivery, VehicleState};

    #[test]
    fn frames_have_no_padding() {
        assert_eq!(HDR, 32);
        assert_eq!(
            std::mem::size_of::<StateFrame>(),
            HDR + std::mem::size_of::<VehicleState>()
        );
        assert_eq!(
            std::mem::size_of::<DeliveryFrame>(),
            HDR + std::mem::size_of::<Delivery>()
        );
    }

    #[test]
    fn crossbeam_cases_run_in_process() {
        for (payload, touch) in [
            (Payload::Bytes(64), false),
            (Payload::Bytes(1 << 16), true),
            (Payload::State, true),
        ] {
            for wait in [
                WaitStrategy::Spin,
                WaitStrategy::HYBRID_DEFAULT,
                WaitStrategy::Blocking,
            ] {
                let (mut a, mut b): (Box<dyn End>, Box<dyn End + Send>) = match payload {
                    Payload::Bytes(n) => {
                        let (a, b) = xbytes_pair(wait, n, touch);
                        (Box::new(a), Box::new(b))
                    }
                    _ => {
                        let (a, b) = xtyped_pair::<StateFrame>(wait);
                        (Box::new(a), Box::new(b))
                    }
                };
                let h = std::thread::spawn(move || serve(b.as_mut(), PEER_IDLE, None));
                let mut peer = PeerSide::Thread(Some(h));
                let budget = Budget::for_opts(true);
                let m = measure(a.as_mut(), &mut peer, &budget, &Stop::new(), None).unwrap();
                peer.finish().unwrap();
                let case = Case {
                    transport: Transport::Crossbeam,
                    wait,
                    placement: Placement::Unpinned,
                    payload,
                    touch,
                };
                let r = to_result(&case, &m);
                assert!(r.iterations >= 5 && r.msgs_per_s > 0.0, "{r:?}");
                assert!(r.one_hop.p50_us > 0.0 && r.one_hop.p50_us <= r.one_hop.max_us);
            }
        }
    }

    #[test]
    fn a_dead_thread_peer_is_an_error_not_a_hang() {
        let (mut a, b) = xbytes_pair(WaitStrategy::Blocking, 64, false);
        drop(b);
        let h = std::thread::spawn(|| -> Result<()> { bail!("died") });
        let mut peer = PeerSide::Thread(Some(h));
        let e = measure(
            &mut a,
            &mut peer,
            &Budget::for_opts(true),
            &Stop::new(),
            None,
        )
        .map_err(|e| peer.explain(e))
        .err()
        .expect("must fail");
        assert!(format!("{e:#}").contains("disconnected"), "{e:#}");
    }

    #[test]
    fn checks_pick_the_best_rows() {
        let mk = |t: &str, w: &str, bytes: usize, p50: f64| CommResult {
            transport: t.into(),
            wait: w.into(),
            placement: "unpinned".into(),
            cpus: None,
            ends: "processes".into(),
            touch: false,
            payload_bytes: bytes,
            message_type: "bytes".into(),
            metric: "one_hop".into(),
            one_hop: Percentiles {
                p50_us: p50,
                ..Percentiles::default()
            },
            round_trip: Percentiles::default(),
            iterations: 1,
            same_cpu_fraction: 0.0,
            data: "zero-copy".into(),
            msgs_per_s: 1.0,
            gb_per_s: None,
            throughput_msgs: 8,
            wake: None,
        };
        let rs = vec![
            mk("iceoryx2", "spin", 64, 1.0),
            mk("iceoryx2", "spin", 1 << 20, 2.0),
            mk("iceoryx2", "blocking", 64, 40.0),
            mk("iceoryx2", "blocking", 1 << 20, 45.0),
            mk("uds", "blocking", 1 << 20, 100.0),
        ];
        let c = size_checks(&rs);
        assert_eq!(c.len(), 2);
        assert!((c[0].value - 2.0).abs() < 1e-9 && c[0].holds);
        assert!((c[1].value - 50.0).abs() < 1e-9 && c[1].holds);

        // Unpinned spin stacked on one core at 1 MiB: the ratio comes from one configuration
        // (blocking), not from mixing the best 64 B row of one with the best 1 MiB row of another.
        let rs = vec![
            mk("iceoryx2", "spin", 64, 0.6),
            mk("iceoryx2", "spin", 1 << 20, 4000.0),
            mk("iceoryx2", "blocking", 64, 3.6),
            mk("iceoryx2", "blocking", 1 << 20, 3.7),
            mk("uds", "blocking", 1 << 20, 85.0),
        ];
        let c = size_checks(&rs);
        assert!((c[0].value - 3.7 / 3.6).abs() < 1e-9 && c[0].holds, "{c:?}");
        assert!(
            c[0].detail.contains("spin unpinned: 6666.67"),
            "{}",
            c[0].detail
        );
        assert!((c[1].value - 85.0 / 3.7).abs() < 1e-9 && c[1].holds);

        // The one-hop bound: p50 − round trip p50 / 2 against one clock read, worst size.
        let with_rtt = |bytes: usize, hop: f64, rtt: f64| {
            let mut r = mk("iceoryx2", "spin", bytes, hop);
            r.round_trip.p50_us = rtt;
            r
        };
        let rs = vec![with_rtt(64, 1.10, 2.30), with_rtt(1 << 20, 1.20, 2.34)];
        let c = bound_checks(&rs, 40.0);
        assert_eq!(c.len(), 1);
        assert!((c[0].value - 30.0).abs() < 1e-6 && c[0].holds, "{c:?}");
        let c = bound_checks(&rs, 20.0);
        assert!(!c[0].holds, "{c:?}");
        let mut rows: Vec<CommRow> = rs.into_iter().map(CommRow::OneHop).collect();
        rows.push(CommRow::OneHop(mk("uds", "blocking", 1 << 20, 100.0)));
        assert_eq!(checks(&rows, 40.0).len(), 3);
    }
}
