//! The recorder: one per run, fed tick by tick by either engine with exactly the same data, so
//! that `trajectory.csv`, `events.csv`, `trajectory.mcap`, `metrics.json` and the trace digest do
//! not depend on the engine. Per tick it derives what the sinks share – the leader's reference,
//! every vehicle's true formation error, the tick's complete event list (faults, triggers, the
//! channel's events) in a fixed order – and hands that one [`TickView`] to each sink: the
//! [`TraceDigest`](digest::TraceDigest), the [`Tally`](tally::Tally) of the metrics, the
//! [`Csv`](csv::Csv) files, the MCAP writer and, with `--live`, the
//! [`LiveSink`](live::LiveSink) of Foxglove's WebSocket server. The whole recorder runs on its own
//! thread ([`RecorderThread`]); the MCAP writer, as costly as the rest, on one more, both through
//! the one [`Threaded`](threaded::Threaded) wrapper. What Foxglove is shown, in a recording or
//! live, is built in one place ([`scene`]).

mod csv;
mod digest;
pub mod live;
pub(crate) mod mcap;
pub(crate) mod scene;
mod tally;
mod threaded;

use std::io;
use std::path::Path;
use std::sync::{Arc, Mutex};

use shoal_agents::{LeaderReference, LeaderState};
use shoal_engine::{Member, Roster, TickSink};
use shoal_protocol::time::{period_ticks, tick_time};
use shoal_protocol::{
    AgentTelemetry, Event, EventKind, FaultAction, FaultSchedule, LinkSelector, ScheduledFault,
    VehicleKind, VehicleRecord, VehicleState,
};

use crate::metrics::{Communication, FaultMetrics, FollowerMetrics};
use mcap::{McapFeed, McapRecorder};
use threaded::{Pool, Threaded, Worker};

/// What the recorder needs to know about a run before tick 0.
#[derive(Debug, Clone)]
pub struct RecorderSetup {
    /// Tick length, s.
    pub dt: f64,
    /// K: ticks 0..K−1 carry commands, tick K only the final state.
    pub ticks: u64,
    /// Every how many ticks a trajectory row (and an MCAP pose) is written.
    pub record_every: u64,
    /// The metrics window [start, end], s.
    pub window_s: [f64; 2],
    /// Who is in the run.
    pub roster: Roster,
    /// Every scripted fault (live ones are added as they come).
    pub schedule: FaultSchedule,
    /// The leader's reference, evaluated at every tick.
    pub leader: LeaderReference,
    /// The leader's broadcast period, s.
    pub leader_period_s: f64,
}

/// Everything a sink gets about one tick.
pub(crate) struct TickView<'a> {
    /// The tick (K for the final states).
    pub(crate) k: u64,
    /// t_k.
    pub(crate) t: f64,
    /// Whether this is tick K: the final states, with the last applied values.
    pub(crate) last: bool,
    /// The leader's reference at t_k.
    pub(crate) leader: &'a LeaderState,
    /// The vehicles in plant order.
    pub(crate) vehicles: &'a [Member],
    /// Every vehicle's record (plant order).
    pub(crate) records: &'a [VehicleRecord],
    /// Every vehicle's true formation error ‖p_i − p₀ − h_i‖ (None without a slot).
    pub(crate) errors: &'a [Option<f64>],
    /// The tick's events: fault starts and ends, triggers, the channel's, in kind order.
    pub(crate) events: &'a [Event],
}

/// One consumer of the recorded stream.
pub(crate) trait Sink {
    /// One tick (the last one with `view.last`).
    fn tick(&mut self, view: &TickView<'_>) -> io::Result<()>;
    /// Make everything so far durable.
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The recorder of one run (see the module doc).
pub struct Recorder {
    setup: RecorderSetup,
    vehicles: Vec<Member>,
    leader_period: u64,
    digest: digest::TraceDigest,
    tally: tally::Tally,
    /// None for a metrics-only recorder (sweeps).
    csv: Option<csv::Csv>,
    mcap: Option<McapFeed>,
    /// The live view (`--live`).
    live: Option<live::LiveSink>,
    /// Scratch for the tick being recorded.
    events: Vec<Event>,
    errors: Vec<Option<f64>>,
    /// Ticks k < K recorded so far.
    recorded: u64,
    /// Whether the final states at t_K were recorded.
    finished: bool,
    /// The first failure of a file sink. The sink is dropped and the others go on, so that an
    /// interrupted run still gets its metrics; the engine reads this and stops the run.
    failure: Arc<Mutex<Option<String>>>,
    /// On its thread: where a recorded tick's buffers go back to the engine's side for the next
    /// tick (see [`RecorderThread`]).
    spare: Option<Pool<TickBuffers>>,
}

/// A tick's records and events as they cross to the recorder's thread.
type TickBuffers = (Vec<VehicleRecord>, Vec<Event>);

/// ‖p_i − p₀ − h_i‖, the error every metric uses (docs/design.md §4).
fn true_error(kind: VehicleKind, state: &VehicleState, lead: &LeaderState, h: &[f64; 3]) -> f64 {
    let p = kind.native_to_full(&state.eta);
    let d = [
        p[0] - lead.eta[0] - h[0],
        p[1] - lead.eta[1] - h[1],
        p[2] - lead.eta[2] - h[2],
    ];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

impl Recorder {
    /// A recorder writing `trajectory.csv`, `events.csv` and `trajectory.mcap` into `dir`.
    pub fn create(dir: &Path, setup: RecorderSetup) -> io::Result<Self> {
        let csv = csv::Csv::create(dir, setup.record_every, setup.dt)?;
        let mcap = McapRecorder::create(&dir.join("trajectory.mcap"), &setup.roster, setup.dt)
            .map_err(io::Error::other)?;
        let mut r = Self::metrics_only(setup);
        r.csv = Some(csv);
        r.mcap = Some(McapFeed::spawn(mcap)?);
        Ok(r)
    }

    /// A recorder that keeps the metrics and the digest but writes no file (sweeps: the
    /// formatting is most of its cost).
    pub(crate) fn metrics_only(setup: RecorderSetup) -> Self {
        let vehicles: Vec<Member> = setup.roster.vehicles().cloned().collect();
        Self {
            tally: tally::Tally::new(&setup.roster, &setup.schedule, setup.window_s, setup.dt),
            leader_period: period_ticks(setup.leader_period_s, setup.dt),
            digest: digest::TraceDigest::default(),
            csv: None,
            mcap: None,
            live: None,
            events: Vec::with_capacity(256),
            errors: vec![None; vehicles.len()],
            recorded: 0,
            finished: false,
            failure: Arc::new(Mutex::new(None)),
            spare: None,
            vehicles,
            setup,
        }
    }

    /// Show the run live as well (`--live`).
    pub fn set_live(&mut self, sink: live::LiveSink) {
        self.live = Some(sink);
    }

    /// Frames the live view showed (None without `--live`).
    pub fn live_frames(&self) -> Option<u64> {
        self.live.as_ref().map(live::LiveSink::frames)
    }

    /// A fault injected into the running simulation (its start tick is still ahead of the
    /// recorder): from now on it is reported like a scripted one.
    pub(crate) fn add_fault(&mut self, fault: ScheduledFault) {
        self.setup.schedule.faults.push(fault);
        self.tally.add_fault(fault);
    }

    /// The events of the schedule at tick k: fault starts (unless `ends_only`) and ends.
    fn fault_events(&mut self, k: u64, ends_only: bool) {
        for f in self.setup.schedule.faults.iter() {
            if f.start_tick == k && !ends_only {
                self.events
                    .push(fault_event(k, f, EventKind::FaultStart, &self.setup.roster));
            }
            if f.end_tick == Some(k) {
                self.events
                    .push(fault_event(k, f, EventKind::FaultEnd, &self.setup.roster));
            }
        }
    }

    /// Tick k < K: every vehicle's record (plant order) and the channel's events of tick k.
    pub(crate) fn tick(
        &mut self,
        k: u64,
        records: &[VehicleRecord],
        channel_events: &[Event],
    ) -> io::Result<()> {
        let t = tick_time(k, self.setup.dt);
        self.events.clear();
        self.fault_events(k, false);
        if k.is_multiple_of(self.leader_period) && self.setup.schedule.agent_alive(0, k) {
            self.events.push(
                Event::new(k, EventKind::Trigger)
                    .node(0)
                    .seq(k / self.leader_period)
                    .sent(t),
            );
        }
        for (member, rec) in self.vehicles.iter().zip(records) {
            let tel = &rec.telemetry;
            // By `triggered` alone: an agent from outside sends telemetry kind 0 (none of the
            // DAFTC's figures) and still says when it sampled.
            if tel.triggered != 0 {
                self.events.push(
                    Event::new(k, EventKind::Trigger)
                        .node(member.id)
                        .seq(tel.sample_seq)
                        .sent(t)
                        .value(tel.xi_sq),
                );
            }
        }
        self.events.extend_from_slice(channel_events);
        self.record(k, false, records)?;
        self.recorded = k + 1;
        Ok(())
    }

    /// Tick K: the final states; the rows carry the last applied values.
    pub(crate) fn finish(&mut self, states: &[VehicleState]) -> io::Result<()> {
        let k = self.setup.ticks;
        let records: Vec<VehicleRecord> = self
            .tally
            .last_records()
            .zip(states)
            .map(|(last, s)| {
                let mut r = last.unwrap_or(VehicleRecord {
                    state: *s,
                    tau: [0.0; 6],
                    tau_act: [0.0; 6],
                    telemetry: AgentTelemetry::NONE,
                });
                r.state = *s;
                r
            })
            .collect();
        self.events.clear();
        self.fault_events(k, true);
        self.record(k, true, &records)?;
        self.finished = true;
        self.close()
    }

    /// Close every file where the recording stands: the CSVs flushed, the MCAP finished with its
    /// summary and footer. What a run that stops early (a signal, a dead process, a divergence,
    /// a full disk) leaves behind is then a folder every reader accepts.
    /// A failure to close a file is kept like any sink failure ([`Recorder::failure`]).
    pub(crate) fn close(&mut self) -> io::Result<()> {
        if let Some(c) = self.csv.as_mut()
            && let Err(e) = c.flush()
        {
            self.sink_failed(e);
        }
        self.csv = None;
        if let Some(m) = self.mcap.take()
            && let Err(e) = m.finish()
        {
            self.sink_failed(e);
        }
        Ok(())
    }

    /// The simulated time of the last state recorded: t_K once the run finished.
    pub(crate) fn t_reached(&self) -> f64 {
        let k = if self.finished {
            self.setup.ticks
        } else {
            self.recorded.saturating_sub(1)
        };
        shoal_protocol::time::tick_seconds(k, self.setup.dt)
    }

    /// Ticks k < K recorded.
    pub(crate) fn ticks_recorded(&self) -> u64 {
        self.recorded
    }

    /// Whether the final states at t_K were recorded.
    pub(crate) fn complete(&self) -> bool {
        self.finished
    }

    /// The first failure of a file sink, if one failed.
    pub(crate) fn failure(&self) -> Option<String> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }

    /// A file sink failed: keep the first failure, drop the sink.
    fn sink_failed(&self, e: io::Error) {
        if let Ok(mut f) = self.failure.lock()
            && f.is_none()
        {
            *f = Some(e.to_string());
        }
    }

    /// Hand the tick to every sink.
    fn record(&mut self, k: u64, last: bool, records: &[VehicleRecord]) -> io::Result<()> {
        let t = tick_time(k, self.setup.dt);
        let leader = self.setup.leader.state(t);
        for ((err, member), rec) in self.errors.iter_mut().zip(&self.vehicles).zip(records) {
            *err = member
                .offset_ned_m
                .map(|h| true_error(member.kind, &rec.state, &leader, &h));
        }
        // A tick's events in a fixed kind order; within a kind, production order (the same in
        // both engines).
        self.events.sort_by_key(|e| e.kind);
        let view = TickView {
            k,
            t,
            last,
            leader: &leader,
            vehicles: &self.vehicles,
            records,
            errors: &self.errors,
            events: &self.events,
        };
        self.digest.tick(&view)?;
        self.tally.tick(&view)?;
        if let Some(m) = self.mcap.as_mut()
            && let Err(e) = m.send(&view, self.setup.record_every)
        {
            self.mcap = None;
            self.sink_failed(e);
        }
        if let Some(c) = self.csv.as_mut()
            && let Err(e) = c.tick(&view)
        {
            self.csv = None;
            self.sink_failed(e);
        }
        // The live view never fails the run (it cannot: a viewer's trouble stays in its queue).
        if let Some(l) = self.live.as_mut() {
            let _ = l.tick(&view);
        }
        Ok(())
    }

    /// Make everything recorded so far durable.
    pub(crate) fn flush(&mut self) -> io::Result<()> {
        if let Some(m) = self.mcap.as_mut()
            && let Err(e) = m.flush()
        {
            self.mcap = None;
            self.sink_failed(e);
        }
        if let Some(c) = self.csv.as_mut()
            && let Err(e) = c.flush()
        {
            self.csv = None;
            self.sink_failed(e);
        }
        Ok(())
    }

    /// The figures of every follower and fault, the communication block and the trace digest.
    pub fn summarize(
        &self,
        duration_s: f64,
    ) -> (
        Vec<FollowerMetrics>,
        Vec<FaultMetrics>,
        Communication,
        String,
    ) {
        let s = self.tally.summary(duration_s);
        (s.followers, s.faults, s.communication, self.digest.hex())
    }
}

fn fault_event(k: u64, f: &ScheduledFault, kind: EventKind, roster: &Roster) -> Event {
    let mut e = Event::new(k, kind);
    let name = f.action.kind_name();
    let detail = match f.action {
        FaultAction::Effectiveness {
            vehicle,
            actuator: channel,
            value,
        }
        | FaultAction::Bias {
            vehicle,
            actuator: channel,
            value,
        }
        | FaultAction::Stuck {
            vehicle,
            actuator: channel,
            value,
        }
        | FaultAction::Ramp {
            vehicle,
            actuator: channel,
            value,
            ..
        }
        | FaultAction::Intermittent {
            vehicle,
            actuator: channel,
            value,
            ..
        } => {
            let kind = roster.get(vehicle).map_or(VehicleKind::Auv, |m| m.kind);
            e = e.node(vehicle).value(value);
            format!(
                "{name} {}",
                kind.actuator_names().get(channel).copied().unwrap_or("?")
            )
        }
        FaultAction::LinkDown { from, to } | FaultAction::LinkUp { from, to } => {
            e = e.link(from, to);
            name.to_string()
        }
        FaultAction::DelaySpike { links, extra_s } => {
            e = e.value(extra_s);
            if let LinkSelector::Link { from, to } = links {
                e = e.link(from, to);
            }
            format!("{name} {}", links.describe())
        }
        FaultAction::Loss { links, probability } => {
            e = e.value(probability);
            if let LinkSelector::Link { from, to } = links {
                e = e.link(from, to);
            }
            format!("{name} {}", links.describe())
        }
        FaultAction::AgentCrash { vehicle } | FaultAction::AgentRestart { vehicle } => {
            e = e.node(vehicle);
            name.to_string()
        }
    };
    e.detail(&detail)
}

/// What crosses to the recorder's thread.
pub(crate) enum RecorderInput {
    Tick {
        k: u64,
        records: Vec<VehicleRecord>,
        events: Vec<Event>,
    },
    AddFault(ScheduledFault),
    Finish(Vec<VehicleState>),
    Close,
}

impl Worker for Recorder {
    type Item = RecorderInput;
    type Output = Recorder;

    fn item(&mut self, item: RecorderInput) -> io::Result<()> {
        match item {
            RecorderInput::Tick { k, records, events } => {
                self.tick(k, &records, &events)?;
                if let Some(spare) = &self.spare {
                    spare.give((records, events));
                }
                Ok(())
            }
            RecorderInput::AddFault(f) => {
                self.add_fault(f);
                Ok(())
            }
            RecorderInput::Finish(states) => Recorder::finish(self, &states),
            RecorderInput::Close => self.close(),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        Recorder::flush(self)
    }

    fn finish(self) -> io::Result<Recorder> {
        Ok(self)
    }
}

/// Ticks per hand-over: large enough to amortise the channel, small enough that a crash loses
/// little (a flush drains it anyway).
const BATCH_TICKS: usize = 128;

/// The recorder on its own thread: formatting the CSV rows and hashing the trace cost about as
/// much as stepping the cores, so the engine hands them over in batches and keeps going. A tick's
/// buffers come back once recorded and carry a later tick: allocated on one thread and freed on
/// the other, they cost the engine's thread a tenth of its time in glibc's allocator (perf,
/// docs/decisions.md "Outputs").
pub struct RecorderThread {
    thread: Threaded<Recorder>,
    failure: Arc<Mutex<Option<String>>>,
    spare: Pool<TickBuffers>,
}

/// Batches queued for the recorder at most.
const QUEUE_BATCHES: usize = 64;

/// Recorded ticks' buffers kept for reuse: every tick a full queue holds and the two batches
/// being filled and recorded (fewer for a large swarm, `threaded::POOL_BYTES`). Two batches
/// alone ran dry while the recorder idled (`SCHED_IDLE` until half its queue waits), and the
/// engine's thread allocated every tick again.
const SPARE_TICKS: usize = (QUEUE_BATCHES + 2) * BATCH_TICKS;

impl RecorderThread {
    /// Start `recorder` on its thread.
    pub fn spawn(mut recorder: Recorder) -> io::Result<Self> {
        // A live view needs the ticks while they are fresh: a batch is handed over after at most
        // a few milliseconds even when it is not full (at `--pace realtime` 128 ticks are 1.28 s).
        let max_delay = recorder
            .live
            .is_some()
            .then(|| std::time::Duration::from_secs_f64(0.5 / live::LIVE_HZ));
        let failure = recorder.failure.clone();
        let tick_bytes = recorder.vehicles.len() * std::mem::size_of::<VehicleRecord>();
        let spare = Pool::new(threaded::pool_capacity(
            SPARE_TICKS,
            2 * BATCH_TICKS,
            tick_bytes,
        ));
        recorder.spare = Some(spare.clone());
        Threaded::spawn_with_delay(recorder, "recorder", BATCH_TICKS, QUEUE_BATCHES, max_delay).map(
            |thread| Self {
                thread,
                failure,
                spare,
            },
        )
    }

    /// A file sink failed: the run must stop (with the recording closed where it stands).
    fn check(&self) -> io::Result<()> {
        match self.failure.lock().ok().and_then(|f| f.clone()) {
            Some(msg) => Err(io::Error::other(msg)),
            None => Ok(()),
        }
    }

    /// Queue tick k.
    pub(crate) fn tick(
        &mut self,
        k: u64,
        records: &[VehicleRecord],
        events: &[Event],
    ) -> io::Result<()> {
        let (mut r, mut e) = self.spare.take();
        r.clear();
        r.extend_from_slice(records);
        e.clear();
        e.extend_from_slice(events);
        self.thread.push(RecorderInput::Tick {
            k,
            records: r,
            events: e,
        })?;
        self.check()
    }

    /// A live fault, in order with the ticks already queued.
    pub(crate) fn add_fault(&mut self, fault: ScheduledFault) -> io::Result<()> {
        self.thread.push(RecorderInput::AddFault(fault))
    }

    /// The final states at t_K; returns the recorder for the summary (check
    /// [`Recorder::failure`]: a file sink may have failed on the way).
    pub fn finish(mut self, states: &[VehicleState]) -> io::Result<Recorder> {
        self.thread.push(RecorderInput::Finish(states.to_vec()))?;
        self.thread.finish()
    }

    /// Stop where the recording stands (a run that ended early): every queued tick recorded,
    /// every file closed; returns the recorder for the partial summary.
    pub fn close(mut self) -> io::Result<Recorder> {
        self.thread.push(RecorderInput::Close)?;
        self.thread.finish()
    }
}

impl TickSink for RecorderThread {
    fn tick(&mut self, k: u64, records: &[VehicleRecord], events: &[Event]) -> io::Result<()> {
        RecorderThread::tick(self, k, records, events)
    }

    fn add_fault(&mut self, fault: ScheduledFault) -> io::Result<()> {
        RecorderThread::add_fault(self, fault)
    }
}
