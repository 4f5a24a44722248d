//! The supervisor's decisions as small sans-IO units, each handed the time (or the tick) it
//! decides on, so that each is unit-tested without a process: how far to grant, how ticks are
//! reassembled from the plant's and the channel's streams, when an agent is killed or
//! restarted, and when the run counts as stalled.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use shoal_protocol::{
    Event, FaultAction, FaultSchedule, ScheduledFault, VehicleRecord, VehicleState,
};

/// How fast simulated time runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// As fast as the processes go.
    Max,
    /// `factor` simulated seconds per wall second (1 = real time).
    Scaled(f64),
}

impl Pace {
    /// `max`, `realtime` or a factor such as `5x`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "max" => Ok(Pace::Max),
            "realtime" => Ok(Pace::Scaled(1.0)),
            other => {
                let f = other
                    .strip_suffix('x')
                    .and_then(|n| n.parse::<f64>().ok())
                    .filter(|f| f.is_finite() && *f > 0.0)
                    .ok_or_else(|| {
                        format!(
                            "--pace: expected max, realtime or a factor such as 5x (got {other:?})"
                        )
                    })?;
                Ok(Pace::Scaled(f))
            }
        }
    }

    /// How `shoal ps` shows it.
    pub(crate) fn label(&self) -> String {
        match self {
            Pace::Max => "max".into(),
            Pace::Scaled(f) if *f == 1.0 => "realtime".into(),
            Pace::Scaled(f) => format!("{f}x"),
        }
    }
}

/// How far ahead of the recorder the orchestrator lets the plant run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GrantPolicy {
    /// The pace of the run.
    pub(crate) pace: Pace,
    /// Ticks granted ahead of the recorder at most (bounds the recorder streams' buffers).
    pub(crate) window: u64,
    /// K: no tick at or past it is ever granted.
    pub(crate) ticks: u64,
    /// Tick length, s.
    pub(crate) dt: f64,
}

impl GrantPolicy {
    /// The new grant ("ticks k < through may run") when it moved, given the recorder's next
    /// tick, the current grant, the wall time since the loop started and the ceiling a
    /// restarting agent puts on it (`CrashSchedule::grant_ceiling`): a window ahead of the
    /// recorder at full pace, and no further than the wall clock allows when paced.
    pub(crate) fn next_grant(
        &self,
        next: u64,
        granted: u64,
        elapsed: Duration,
        ceiling: Option<u64>,
    ) -> Option<u64> {
        let limit = (next + self.window)
            .min(self.ticks)
            .min(ceiling.unwrap_or(u64::MAX));
        let target = match self.pace {
            Pace::Max => limit,
            Pace::Scaled(f) => ((elapsed.as_secs_f64() * f / self.dt) as u64 + 1).min(limit),
        };
        (target > granted).then_some(target)
    }
}

/// The first tick a live fault may start at: one nobody has been granted yet, and one the
/// channel, which runs a tick behind the plant's grant, has not begun either.
pub(crate) fn first_live_tick(granted: u64, next: u64) -> u64 {
    granted.max(next) + 1
}

/// One complete tick, in order.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AssembledTick {
    /// The tick.
    pub(crate) k: u64,
    /// Every vehicle's record from the plant.
    pub(crate) records: Vec<VehicleRecord>,
    /// The channel's events.
    pub(crate) events: Vec<Event>,
}

/// Puts ticks back together from the plant's `records` stream and the channel's
/// `channel-events` stream, which arrive independently, and hands them out in tick order.
#[derive(Debug, Clone, Default)]
pub(crate) struct TickAssembler {
    ticks: u64,
    next: u64,
    records: BTreeMap<u64, Vec<VehicleRecord>>,
    events: BTreeMap<u64, Vec<Event>>,
    final_states: Option<Vec<VehicleState>>,
}

impl TickAssembler {
    /// An assembler for a run of K = `ticks` ticks.
    pub(crate) fn new(ticks: u64) -> Self {
        Self {
            ticks,
            ..Self::default()
        }
    }

    /// The plant's message of tick k (k = K carries the final states).
    pub(crate) fn records(&mut self, k: u64, records: &[VehicleRecord]) {
        if k == self.ticks {
            self.final_states = Some(records.iter().map(|r| r.state).collect());
        } else if k >= self.next {
            self.records.insert(k, records.to_vec());
        }
    }

    /// The channel's message of tick k.
    pub(crate) fn events(&mut self, k: u64, events: &[Event]) {
        if k >= self.next && k < self.ticks {
            self.events.insert(k, events.to_vec());
        }
    }

    /// The next complete tick, if both of its halves arrived.
    pub(crate) fn pop(&mut self) -> Option<AssembledTick> {
        let k = self.next;
        if !(self.records.contains_key(&k) && self.events.contains_key(&k)) {
            return None;
        }
        let records = self.records.remove(&k).unwrap_or_default();
        let events = self.events.remove(&k).unwrap_or_default();
        self.next += 1;
        Some(AssembledTick { k, records, events })
    }

    /// The next tick to hand out: every tick before it was handed out.
    pub(crate) fn next(&self) -> u64 {
        self.next
    }

    /// The states at t_K, once every tick was handed out and the plant's last message came.
    pub(crate) fn finished(&self) -> Option<&[VehicleState]> {
        self.final_states
            .as_deref()
            .filter(|_| self.next == self.ticks)
    }
}

/// What the supervisor must do to an agent process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AgentAction {
    /// Kill the agent of `vehicle`: the run has passed its `agent_crash` tick (the agent
    /// stopped itself there, so nothing it computed can reach the trace).
    Kill {
        /// The node.
        vehicle: u32,
    },
    /// Start a fresh agent for `vehicle` that joins at `tick` (`agent_restart`).
    Start {
        /// The node.
        vehicle: u32,
        /// The tick it joins at.
        tick: u64,
    },
}

/// The scripted (and injected) agent crashes and restarts of a run, as kill and start actions
/// due when the recorder passes their tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct CrashSchedule {
    /// (tick, node), sorted.
    crashes: Vec<(u64, u32)>,
    /// (tick, node), sorted.
    restarts: Vec<(u64, u32)>,
    /// (tick, node) of the restarted agents started but not yet ready.
    starting: Vec<(u64, u32)>,
}

impl CrashSchedule {
    /// The crashes and restarts of `schedule` that fall inside a run of `ticks` ticks, for the
    /// nodes `ids`.
    pub(crate) fn new(
        schedule: &FaultSchedule,
        ids: impl IntoIterator<Item = u32>,
        ticks: u64,
    ) -> Self {
        let mut s = Self::default();
        for f in &schedule.faults {
            if let FaultAction::AgentCrash { vehicle } = f.action
                && f.start_tick < ticks
            {
                s.crashes.push((f.start_tick, vehicle));
            }
        }
        for id in ids {
            for t in schedule.restart_ticks(id) {
                if t < ticks {
                    s.restarts.push((t, id));
                }
            }
        }
        s.crashes.sort_unstable();
        s.restarts.sort_unstable();
        s
    }

    /// A fault injected into the running simulation.
    pub(crate) fn add_live(&mut self, f: &ScheduledFault) {
        match f.action {
            FaultAction::AgentCrash { vehicle } => {
                self.crashes.push((f.start_tick, vehicle));
                if let Some(e) = f.end_tick {
                    self.restarts.push((e, vehicle));
                }
            }
            FaultAction::AgentRestart { vehicle } => self.restarts.push((f.start_tick, vehicle)),
            _ => {}
        }
        self.crashes.sort_unstable();
        self.restarts.sort_unstable();
    }

    /// What is due once every tick before `next` is recorded: each crash whose tick has been
    /// reached, followed by the start of that node's next restart.
    pub(crate) fn due(&mut self, next: u64) -> Vec<AgentAction> {
        let mut out = Vec::new();
        while self.crashes.first().is_some_and(|&(k, _)| next >= k) {
            let (k, vehicle) = self.crashes.remove(0);
            out.push(AgentAction::Kill { vehicle });
            if let Some(pos) = self
                .restarts
                .iter()
                .position(|&(r, id)| id == vehicle && r > k)
            {
                let (tick, _) = self.restarts.remove(pos);
                self.starting.push((tick, vehicle));
                out.push(AgentAction::Start { vehicle, tick });
            }
        }
        out
    }

    /// The restarted agent of `vehicle` said it is ready: its ports are open.
    pub(crate) fn ready(&mut self, vehicle: u32) {
        self.starting.retain(|&(_, v)| v != vehicle);
    }

    /// How far the grant may go while a restart is pending: ticks before r − 1 for the earliest
    /// restart tick r whose agent is not ready yet (or not even started, its crash still to
    /// come). Publishers send only to the subscribers that exist, so the plant's states of tick
    /// r and the channel's deliveries of tick r (sent once the samples of r − 1 are in) must
    /// wait until the restarted agent has subscribed; without this a slow start-up missed them
    /// and the run deadlocked at r.
    pub(crate) fn grant_ceiling(&self) -> Option<u64> {
        let awaited = self
            .restarts
            .iter()
            .filter(|&&(r, v)| self.crashes.iter().any(|&(c, cv)| cv == v && c < r));
        self.starting
            .iter()
            .chain(awaited)
            .map(|&(r, _)| r.saturating_sub(1))
            .min()
    }
}

/// Whether the run made progress recently enough.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StallWatch {
    limit: Duration,
    last: Instant,
}

impl StallWatch {
    /// A watch started at `now`; the run stalls after `limit` without progress.
    pub(crate) fn new(limit: Duration, now: Instant) -> Self {
        Self { limit, last: now }
    }

    /// The run moved at `now`.
    pub(crate) fn moved(&mut self, now: Instant) {
        self.last = now;
    }

    /// Whether nothing moved for longer than the limit before `now`.
    pub(crate) fn stalled(&self, now: Instant) -> bool {
        now.saturating_duration_since(self.last) > self.limit
    }
}

/// What the supervisor saw of one live child during a stall: its park word and what the kernel
/// says of it (`/proc/<pid>/stat` and `schedstat`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Look {
    /// The tick it is parked waiting for, or None when it is not parked (computing, asleep
    /// elsewhere, or stopped before it could park).
    pub(crate) parked: Option<u64>,
    /// The kernel's one-letter state: R running, S sleeping, D in I/O, T/t stopped, Z dead.
    pub(crate) state: char,
    /// Nanoseconds it has spent runnable but waiting for a CPU, when the kernel keeps it.
    pub(crate) run_delay_ns: Option<u64>,
    /// Started so recently (a restarted agent) that it may still be starting up: it has work.
    pub(crate) starting: bool,
}

/// Why a stalled run has not moved, from two looks at every live child a window apart.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Verdict {
    /// Child `index` stopped making progress; `why` says how.
    Hung { index: usize, why: &'static str },
    /// Someone who has work waited for a CPU: the machine is busy, not the run broken.
    Starved,
    /// Every child was parked both times: each waits for another (the list says for what).
    AllWaiting,
    /// Nothing conclusive (a child between two states): look again.
    Unclear,
}

/// A child counts as starved if it spent this share of the window runnable but off-CPU.
const STARVED_SHARE: f64 = 0.1;

/// Judge a stall from `before` and `after`, looks at the same children `window` apart with no
/// tick completed in between. A stopped child (SIGSTOP, a debugger) is hung whatever else is
/// seen; a child asleep outside the lockstep both times, that did not wait for a CPU, is hung
/// (it is neither parked for data nor computing); a child that has work but waited for a CPU
/// means the machine is starved, and the run just goes slowly. Deadlines therefore measure
/// progress, not wall time: a busy machine slows a run down, it never fails it.
pub(crate) fn judge(before: &[Look], after: &[Look], window: Duration) -> Verdict {
    let stopped = |l: &Look| matches!(l.state, 'T' | 't');
    let pairs = || before.iter().zip(after).enumerate();
    if let Some((i, _)) = pairs().find(|(_, (b, a))| stopped(b) && stopped(a)) {
        return Verdict::Hung {
            index: i,
            why: "is stopped (by a signal or a debugger)",
        };
    }
    let waited_for_cpu = |b: &Look, a: &Look| match (b.run_delay_ns, a.run_delay_ns) {
        (Some(x), Some(y)) => {
            y.saturating_sub(x) as f64 >= STARVED_SHARE * window.as_nanos() as f64
        }
        _ => false,
    };
    let asleep = |l: &Look| l.parked.is_none() && !l.starting && matches!(l.state, 'S' | 'I');
    if let Some((i, _)) =
        pairs().find(|(_, (b, a))| asleep(b) && asleep(a) && !waited_for_cpu(b, a))
    {
        return Verdict::Hung {
            index: i,
            why: "is running but publishes nothing (asleep outside the lockstep)",
        };
    }
    let has_work = |b: &Look, a: &Look| {
        waited_for_cpu(b, a) || (a.parked.is_none() && (a.starting || matches!(a.state, 'R' | 'D')))
    };
    if pairs().any(|(_, (b, a))| has_work(b, a)) {
        return Verdict::Starved;
    }
    if before.iter().chain(after).all(|l| l.parked.is_some()) {
        return Verdict::AllWaiting;
    }
    Verdict::Unclear
}

/// How often something happens in wall time (the registry's heartbeat for `shoal ps`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Every {
    period: Duration,
    last: Instant,
}

impl Every {
    /// First due `period` after `now`.
    pub(crate) fn new(period: Duration, now: Instant) -> Self {
        Self { period, last: now }
    }

    /// Whether it is due at `now` (and if so, the next one is a period later).
    pub(crate) fn due(&mut self, now: Instant) -> bool {
        if now.saturating_duration_since(self.last) > self.period {
            self.last = now;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_protocol::{AgentTelemetry, EventKind};

    fn policy(pace: Pace) -> GrantPolicy {
        GrantPolicy {
            pace,
            window: 100,
            ticks: 1000,
            dt: 0.01,
        }
    }

    #[test]
    fn full_pace_grants_a_window_ahead_of_the_recorder() {
        let p = policy(Pace::Max);
        let z = Duration::ZERO;
        assert_eq!(p.next_grant(0, 0, z, None), Some(100));
        assert_eq!(
            p.next_grant(0, 100, z, None),
            None,
            "the recorder has not moved"
        );
        assert_eq!(p.next_grant(40, 100, z, None), Some(140));
        // Never past K.
        assert_eq!(p.next_grant(990, 1000, z, None), None);
        assert_eq!(p.next_grant(950, 990, z, None), Some(1000));
    }

    #[test]
    fn paced_grants_follow_the_wall_clock_and_never_pass_the_window() {
        let p = policy(Pace::Scaled(1.0));
        // 0.5 s of wall time at dt 0.01: ticks 0..=50 may run.
        assert_eq!(
            p.next_grant(0, 0, Duration::from_millis(500), None),
            Some(51)
        );
        assert_eq!(p.next_grant(0, 51, Duration::from_millis(505), None), None);
        // Far behind the clock: bounded by the recorder's window.
        assert_eq!(
            p.next_grant(10, 51, Duration::from_secs(100), None),
            Some(110)
        );
        let fast = policy(Pace::Scaled(10.0));
        assert_eq!(
            fast.next_grant(0, 0, Duration::from_millis(50), None),
            Some(51)
        );
    }

    #[test]
    fn live_faults_start_after_everything_granted_or_recorded() {
        assert_eq!(first_live_tick(100, 40), 101);
        assert_eq!(first_live_tick(0, 0), 1);
        assert_eq!(first_live_tick(10, 12), 13);
    }

    fn record(x: f64) -> VehicleRecord {
        VehicleRecord {
            state: VehicleState {
                id: 1,
                dof: 3,
                eta: [x; 6],
                nu: [0.0; 6],
            },
            tau: [0.0; 6],
            tau_act: [0.0; 6],
            telemetry: AgentTelemetry::NONE,
        }
    }

    #[test]
    fn ticks_come_out_whole_and_in_order_whatever_the_arrival_order() {
        let mut a = TickAssembler::new(3);
        a.events(1, &[Event::new(1, EventKind::Topology)]);
        a.records(1, &[record(1.0)]);
        assert_eq!(a.pop(), None, "tick 0 is not complete");
        a.records(0, &[record(0.0)]);
        assert_eq!(a.pop(), None, "tick 0 has no events yet");
        a.events(0, &[]);
        let t0 = a.pop().expect("tick 0");
        assert_eq!((t0.k, t0.records[0].state.eta[0]), (0, 0.0));
        let t1 = a.pop().expect("tick 1");
        assert_eq!((t1.k, t1.events.len()), (1, 1));
        assert_eq!(a.next(), 2);
        a.records(3, &[record(3.0)]);
        assert!(a.finished().is_none(), "tick 2 is still missing");
        a.records(2, &[record(2.0)]);
        a.events(2, &[]);
        assert_eq!(a.pop().map(|t| t.k), Some(2));
        assert_eq!(a.finished().map(|s| s[0].eta[0]), Some(3.0));
        // A late duplicate of a tick already handed out is ignored.
        a.records(1, &[record(9.0)]);
        assert_eq!(a.pop(), None);
    }

    fn fault(start: u64, end: Option<u64>, action: FaultAction) -> ScheduledFault {
        ScheduledFault {
            index: 0,
            at_s: start as f64 * 0.01,
            until_s: end.map(|e| e as f64 * 0.01),
            start_tick: start,
            end_tick: end,
            action,
        }
    }

    #[test]
    fn crashes_kill_once_reached_and_start_the_next_restart() {
        let schedule = FaultSchedule {
            faults: vec![
                fault(100, None, FaultAction::AgentCrash { vehicle: 3 }),
                fault(250, None, FaultAction::AgentRestart { vehicle: 3 }),
                fault(400, Some(450), FaultAction::AgentCrash { vehicle: 2 }),
                // After the end of the run: never due.
                fault(5000, None, FaultAction::AgentCrash { vehicle: 1 }),
            ],
        };
        let mut c = CrashSchedule::new(&schedule, 0..=3, 1000);
        assert!(c.due(99).is_empty());
        assert_eq!(
            c.due(100),
            vec![
                AgentAction::Kill { vehicle: 3 },
                AgentAction::Start {
                    vehicle: 3,
                    tick: 250
                }
            ]
        );
        assert!(c.due(101).is_empty(), "each action is due once");
        assert_eq!(
            c.due(999),
            vec![
                AgentAction::Kill { vehicle: 2 },
                AgentAction::Start {
                    vehicle: 2,
                    tick: 450
                }
            ]
        );
        assert!(c.due(u64::MAX).is_empty());
        c.add_live(&fault(
            1200,
            Some(1300),
            FaultAction::AgentCrash { vehicle: 1 },
        ));
        assert_eq!(
            c.due(1200),
            vec![
                AgentAction::Kill { vehicle: 1 },
                AgentAction::Start {
                    vehicle: 1,
                    tick: 1300
                }
            ]
        );
    }

    #[test]
    fn a_pending_restart_holds_the_grant_before_its_tick_until_the_agent_is_ready() {
        let schedule = FaultSchedule {
            faults: vec![
                fault(100, Some(105), FaultAction::AgentCrash { vehicle: 3 }),
                fault(300, Some(400), FaultAction::AgentCrash { vehicle: 2 }),
                // No crash before it: nobody is started for it, so it holds nothing.
                fault(50, None, FaultAction::AgentRestart { vehicle: 1 }),
            ],
        };
        let mut c = CrashSchedule::new(&schedule, 0..=3, 1000);
        // Before any crash: ticks up to 104 − 1, so that neither states nor deliveries of tick
        // 105 are sent before the restarted agent listens.
        assert_eq!(c.grant_ceiling(), Some(104));
        let p = policy(Pace::Max);
        assert_eq!(
            p.next_grant(0, 0, Duration::ZERO, c.grant_ceiling()),
            Some(100)
        );
        assert_eq!(
            p.next_grant(60, 100, Duration::ZERO, c.grant_ceiling()),
            Some(104)
        );
        assert_eq!(c.due(100).len(), 2, "kill and start");
        assert_eq!(c.grant_ceiling(), Some(104), "started, not ready yet");
        assert_eq!(
            p.next_grant(100, 104, Duration::ZERO, c.grant_ceiling()),
            None
        );
        c.ready(3);
        assert_eq!(c.grant_ceiling(), Some(399), "the next restart holds");
        assert_eq!(
            p.next_grant(100, 104, Duration::ZERO, c.grant_ceiling()),
            Some(200)
        );
        assert_eq!(c.due(300).len(), 2);
        c.ready(2);
        assert_eq!(c.grant_ceiling(), None);
    }

    #[test]
    fn stall_and_heartbeat_measure_wall_time_handed_in() {
        let t0 = Instant::now();
        let mut w = StallWatch::new(Duration::from_secs(2), t0);
        assert!(!w.stalled(t0 + Duration::from_secs(2)));
        assert!(w.stalled(t0 + Duration::from_millis(2001)));
        w.moved(t0 + Duration::from_secs(2));
        assert!(!w.stalled(t0 + Duration::from_secs(3)));
        let mut e = Every::new(Duration::from_millis(500), t0);
        assert!(!e.due(t0 + Duration::from_millis(400)));
        assert!(e.due(t0 + Duration::from_millis(600)));
        assert!(!e.due(t0 + Duration::from_millis(700)));
        assert!(e.due(t0 + Duration::from_millis(1200)));
    }

    fn look(parked: Option<u64>, state: char, run_delay_ms: u64) -> Look {
        Look {
            parked,
            state,
            run_delay_ns: Some(run_delay_ms * 1_000_000),
            starting: false,
        }
    }

    #[test]
    fn a_child_still_starting_up_is_not_hung_but_has_work() {
        let w = Duration::from_millis(300);
        let parked = look(Some(5), 'S', 0);
        let starting = Look {
            starting: true,
            ..look(None, 'S', 0)
        };
        assert_eq!(
            judge(&[parked, starting], &[parked, starting], w),
            Verdict::Starved
        );
        // Once parked it is judged like any other child.
        let joined = Look {
            starting: true,
            ..look(Some(9), 'S', 0)
        };
        assert_eq!(
            judge(&[parked, joined], &[parked, joined], w),
            Verdict::AllWaiting
        );
    }

    #[test]
    fn a_stopped_child_is_hung_even_when_others_starve() {
        let w = Duration::from_millis(300);
        let before = [
            look(Some(5), 'S', 0),
            look(Some(7), 'T', 10),
            look(None, 'R', 0),
        ];
        let after = [
            look(Some(5), 'S', 0),
            look(Some(7), 'T', 10),
            look(None, 'R', 200),
        ];
        assert_eq!(
            judge(&before, &after, w),
            Verdict::Hung {
                index: 1,
                why: "is stopped (by a signal or a debugger)"
            }
        );
        // Stopped in only one of the two looks: it was resumed, so not hung.
        let resumed = [
            look(Some(5), 'S', 0),
            look(None, 'R', 10),
            look(None, 'R', 200),
        ];
        assert_eq!(judge(&before, &resumed, w), Verdict::Starved);
    }

    #[test]
    fn a_child_asleep_outside_the_lockstep_is_hung_unless_it_waited_for_a_cpu() {
        let w = Duration::from_millis(300);
        let before = [look(Some(5), 'S', 0), look(None, 'S', 100)];
        let mute = [look(Some(5), 'S', 0), look(None, 'S', 129)];
        assert!(matches!(
            judge(&before, &mute, w),
            Verdict::Hung { index: 1, .. }
        ));
        // 30 ms of 300 runnable but off-CPU: it was starved, it has work to do.
        let starved = [look(Some(5), 'S', 0), look(None, 'S', 130)];
        assert_eq!(judge(&before, &starved, w), Verdict::Starved);
        // Parked the second time: it reached the lockstep's wait, nothing to blame it for.
        let parked = [look(Some(5), 'S', 0), look(Some(6), 'S', 100)];
        assert_eq!(judge(&before, &parked, w), Verdict::Unclear);
    }

    #[test]
    fn a_runnable_child_means_a_busy_machine_and_all_parked_means_all_waiting() {
        let w = Duration::from_millis(300);
        let parked = [look(Some(5), 'S', 0), look(Some(6), 'S', 0)];
        let running = [look(Some(5), 'S', 0), look(None, 'R', 0)];
        let in_io = [look(Some(5), 'S', 0), look(None, 'D', 0)];
        assert_eq!(judge(&parked, &running, w), Verdict::Starved);
        assert_eq!(judge(&parked, &in_io, w), Verdict::Starved);
        assert_eq!(judge(&parked, &parked, w), Verdict::AllWaiting);
        // Without schedstat a sleeping unparked child is still judged on its state alone.
        let no_stats = |parked, state| Look {
            parked,
            state,
            run_delay_ns: None,
            starting: false,
        };
        let a = [no_stats(Some(1), 'S'), no_stats(None, 'S')];
        assert!(matches!(judge(&a, &a, w), Verdict::Hung { index: 1, .. }));
    }
}
