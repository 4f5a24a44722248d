//! The figures of `metrics.json`, tallied tick by tick from exactly what is recorded: the
//! formation errors, the triggers, losses and topology counters read off the tick's events, the
//! commands and the controllers' telemetry. No core is asked for its counters, so the figures do
//! not depend on the engine.

use shoal_engine::{Role, Roster};
use shoal_protocol::{
    EventKind, FaultAction, FaultSchedule, ScheduledFault, TELEMETRY_NONE, VehicleKind,
    VehicleRecord,
};

use super::{Sink, TickView};
use crate::metrics::{Communication, ErrorStats, FaultMetrics, FollowerMetrics};

/// Per-vehicle running figures.
#[derive(Debug, Clone)]
struct VehicleTrack {
    id: u32,
    kind: VehicleKind,
    role: Role,
    window: ErrorStats,
    triggers: u64,
    last_trigger_t: Option<f64>,
    min_interval: Option<f64>,
    samples_lost: u64,
    tau_peak: [f64; 6],
    bhat_peak: [f64; 6],
    /// The plant's limits (native layout), and the ticks each channel's command sat at them.
    tau_max: Option<Vec<f64>>,
    saturated_ticks: [u64; 6],
    last: Option<VehicleRecord>,
}

/// How long before and after a fault its response is judged over, s.
const RESPONSE_WINDOW_S: f64 = 50.0;
/// How long the error must stay back inside the noise to count as recovered, s.
const SETTLE_S: f64 = 10.0;
/// How far past the noise a peak must reach to count as a response. The same 1.5 the recovery
/// rule used before it had a noise floor; below it, the paper run's AUV bias "response" is the
/// oscillation every AUV shows.
const RESPONSE_FACTOR: f64 = 1.5;
/// How long before the end of the active window b̂ is averaged, s.
const BHAT_WINDOW_S: f64 = 10.0;

/// Per-fault running figures. The error signal a fault is judged by is the target's, or the
/// worst follower's for a fault without a target vehicle (a link fault).
#[derive(Debug, Clone)]
struct FaultTrack {
    fault: ScheduledFault,
    /// Followers of the target's kind that no fault touches within ±50 s of this one: what the
    /// formation does anyway over the same window.
    peers: Vec<u32>,
    /// Peak of the judged signal over [at − 50, at).
    own_before: Option<f64>,
    /// Peak of the peers' errors over [at, at + 50].
    peers_after: Option<f64>,
    /// The judged signal over [at, at + 60]: the recovery is found once the noise is known.
    after: Vec<(f64, f64)>,
    bhat_before: (f64, u64),
    bhat_active: (f64, u64),
    lambda_after: Option<f64>,
}

fn max_into(slot: &mut Option<f64>, e: f64) {
    *slot = Some(slot.map_or(e, |p| p.max(e)));
}

impl FaultTrack {
    fn new(fault: ScheduledFault, roster: &Roster, schedule: &FaultSchedule) -> Self {
        let at = fault.at_s;
        let touched = |id: u32| {
            schedule.faults.iter().chain([&fault]).any(|g| {
                g.action.vehicle() == Some(id)
                    && g.at_s <= at + RESPONSE_WINDOW_S
                    && g.until_s.is_none_or(|u| u > at - RESPONSE_WINDOW_S)
            })
        };
        let kind = fault
            .action
            .vehicle()
            .and_then(|id| roster.get(id))
            .map(|m| m.kind);
        let peers = roster
            .vehicles()
            .filter(|m| m.role == Role::Daftc && Some(m.kind) == kind && !touched(m.id))
            .map(|m| m.id)
            .collect();
        Self {
            fault,
            peers,
            own_before: None,
            peers_after: None,
            after: Vec::new(),
            bhat_before: (0.0, 0),
            bhat_active: (0.0, 0),
            lambda_after: None,
        }
    }

    /// The end of the window b̂'s shift is read over: the end of the fault, or 50 s after its
    /// start for a lasting one (the adaptation has settled by then on the paper run).
    fn bhat_window_end(&self) -> f64 {
        let f = &self.fault;
        f.until_s.map_or(f.at_s + RESPONSE_WINDOW_S, |u| {
            u.min(f.at_s + RESPONSE_WINDOW_S)
        })
    }

    fn observe_bhat(&mut self, t: f64, b: f64) {
        let at = self.fault.at_s;
        let end = self.bhat_window_end();
        if t >= at - BHAT_WINDOW_S && t < at {
            self.bhat_before.0 += b;
            self.bhat_before.1 += 1;
        }
        if t >= (end - BHAT_WINDOW_S).max(at) && t < end {
            self.bhat_active.0 += b;
            self.bhat_active.1 += 1;
        }
    }

    fn observe(&mut self, t: f64, e: f64) {
        let at = self.fault.at_s;
        if t >= at - RESPONSE_WINDOW_S && t < at {
            max_into(&mut self.own_before, e);
        }
        if t >= at && t <= at + RESPONSE_WINDOW_S + SETTLE_S {
            self.after.push((t, e));
        }
    }

    fn observe_peer(&mut self, t: f64, e: f64) {
        let at = self.fault.at_s;
        if t >= at && t <= at + RESPONSE_WINDOW_S {
            max_into(&mut self.peers_after, e);
        }
    }

    /// The peak over [at, at + 50], when it was, and the noise it is judged against: the larger
    /// of the signal's own peak before the fault and its peers' peak over the same window.
    fn response(&self) -> (Option<(f64, f64)>, Option<f64>) {
        let at = self.fault.at_s;
        let peak = self
            .after
            .iter()
            .filter(|(t, _)| *t <= at + RESPONSE_WINDOW_S)
            .fold(None, |best: Option<(f64, f64)>, &(t, e)| match best {
                Some((_, p)) if p >= e => best,
                _ => Some((t, e)),
            });
        let noise = match (self.own_before, self.peers_after) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
        (peak, noise)
    }

    /// From the peak on, the first time the signal is back inside the noise and stays there
    /// for 10 s, minus `at`.
    fn recovery(&self, peak_t: f64, noise: f64) -> Option<f64> {
        let mut start: Option<f64> = None;
        for &(t, e) in self.after.iter().filter(|(t, _)| *t >= peak_t) {
            if e <= noise {
                let s = *start.get_or_insert(t);
                if t - s >= SETTLE_S - 1e-9 {
                    return Some(s - self.fault.at_s);
                }
            } else {
                start = None;
            }
        }
        None
    }

    fn metrics(&self, roster: &Roster) -> FaultMetrics {
        let f = &self.fault;
        let target = f.action.vehicle();
        let kind = target
            .and_then(|id| roster.get(id))
            .map_or(VehicleKind::Auv, |m| m.kind);
        let (kind_value, link) = match f.action {
            FaultAction::Effectiveness { value, .. }
            | FaultAction::Bias { value, .. }
            | FaultAction::Stuck { value, .. }
            | FaultAction::Ramp { value, .. }
            | FaultAction::Intermittent { value, .. } => (Some(value), None),
            FaultAction::LinkDown { from, to } | FaultAction::LinkUp { from, to } => {
                (None, Some(format!("{from}->{to}")))
            }
            FaultAction::DelaySpike { links, extra_s } => (Some(extra_s), Some(links.describe())),
            FaultAction::Loss { links, probability } => (Some(probability), Some(links.describe())),
            FaultAction::AgentCrash { .. } | FaultAction::AgentRestart { .. } => (None, None),
        };
        let mean = |(s, n): (f64, u64)| (n > 0).then(|| s / n as f64);
        let (peak, noise) = self.response();
        let response = match (peak, noise) {
            (Some((_, p)), Some(n)) => Some(p > RESPONSE_FACTOR * n),
            _ => None,
        };
        let recovery_s = match (peak, noise, response) {
            (Some((t, _)), Some(n), Some(true)) => self.recovery(t, n),
            _ => None,
        };
        FaultMetrics {
            at_s: f.at_s,
            until_s: f.until_s,
            target,
            link,
            kind: f.action.kind_name().to_string(),
            channel: f.action.actuator().map(|c| {
                kind.actuator_names()
                    .get(c)
                    .copied()
                    .unwrap_or("?")
                    .to_string()
            }),
            value: kind_value,
            peak_error_m: peak.map(|(_, p)| p),
            noise_m: noise,
            response,
            // Only an actuator fault's b̂ and λ̂ are observed (`Tally::errors_and_faults`).
            bhat_shift: match (mean(self.bhat_active), mean(self.bhat_before)) {
                (Some(a), Some(b)) => Some(a - b),
                _ => None,
            },
            lambda_hat_after: self.lambda_after,
            recovery_s,
        }
    }
}

/// The running figures of a whole run.
pub(crate) struct Tally {
    roster: Roster,
    dt: f64,
    schedule: FaultSchedule,
    window_s: [f64; 2],
    vehicles: Vec<VehicleTrack>,
    faults: Vec<FaultTrack>,
    comm: Communication,
}

/// What [`Tally::summary`] reports.
pub(crate) struct Summary {
    pub(crate) followers: Vec<FollowerMetrics>,
    pub(crate) faults: Vec<FaultMetrics>,
    pub(crate) communication: Communication,
}

impl Tally {
    pub(crate) fn new(
        roster: &Roster,
        schedule: &FaultSchedule,
        window_s: [f64; 2],
        dt: f64,
    ) -> Self {
        let vehicles = roster
            .vehicles()
            .map(|m| VehicleTrack {
                id: m.id,
                kind: m.kind,
                role: m.role,
                window: ErrorStats::default(),
                triggers: 0,
                last_trigger_t: None,
                min_interval: None,
                samples_lost: 0,
                tau_peak: [0.0; 6],
                bhat_peak: [0.0; 6],
                tau_max: m.tau_max.clone(),
                saturated_ticks: [0; 6],
                last: None,
            })
            .collect();
        Self {
            roster: roster.clone(),
            dt,
            schedule: schedule.clone(),
            window_s,
            vehicles,
            faults: schedule
                .faults
                .iter()
                .map(|&f| FaultTrack::new(f, roster, schedule))
                .collect(),
            comm: Communication {
                follower_triggers: 0,
                leader_samples_sent: 0,
                deliveries: 0,
                lost: 0,
                periodic_baseline: 0,
                reduction: None,
                topology_switches: 0,
                topology_redraws: 0,
                assumption1_violations: 0,
            },
        }
    }

    /// A fault injected into the running simulation: from now on reported like a scripted one.
    pub(crate) fn add_fault(&mut self, fault: ScheduledFault) {
        self.faults
            .push(FaultTrack::new(fault, &self.roster, &self.schedule));
        self.schedule.faults.push(fault);
    }

    /// Every vehicle's last record so far (plant order).
    pub(crate) fn last_records(&self) -> impl Iterator<Item = Option<VehicleRecord>> + '_ {
        self.vehicles.iter().map(|v| v.last)
    }

    fn count_events(&mut self, view: &TickView<'_>) {
        for e in view.events {
            match e.kind() {
                Some(EventKind::Trigger) if e.node == 0 => self.comm.leader_samples_sent += 1,
                Some(EventKind::Trigger) => {
                    let Some(track) = self.vehicles.iter_mut().find(|v| v.id as i32 == e.node)
                    else {
                        continue;
                    };
                    track.triggers += 1;
                    if let Some(prev) = track.last_trigger_t {
                        let gap = view.t - prev;
                        track.min_interval =
                            Some(track.min_interval.map_or(gap, |m: f64| m.min(gap)));
                    }
                    track.last_trigger_t = Some(view.t);
                    if track.role == Role::Daftc {
                        self.comm.follower_triggers += 1;
                    }
                }
                Some(EventKind::Delivery) => self.comm.deliveries += 1,
                Some(EventKind::Loss) => {
                    self.comm.lost += 1;
                    if let Some(v) = self.vehicles.iter_mut().find(|v| v.id as i32 == e.from) {
                        v.samples_lost += 1;
                    }
                }
                Some(EventKind::Topology) => self.comm.topology_switches += 1,
                Some(EventKind::Redraw) => self.comm.topology_redraws += 1,
                Some(EventKind::Violation) => self.comm.assumption1_violations += 1,
                _ => {}
            }
        }
    }

    fn errors_and_faults(&mut self, view: &TickView<'_>) {
        let t = view.t;
        let [w0, w1] = self.window_s;
        let in_window = t >= w0 && t <= w1;
        let mut max_follower_err: Option<f64> = None;
        for ((track, rec), err) in self.vehicles.iter().zip(view.records).zip(view.errors) {
            if let (Some(e), Role::Daftc) = (*err, track.role) {
                max_follower_err = Some(max_follower_err.map_or(e, |m| m.max(e)));
            }
            let tel = &rec.telemetry;
            for f in self.faults.iter_mut() {
                if let Some(e) = *err
                    && f.peers.contains(&track.id)
                {
                    f.observe_peer(t, e);
                }
                if f.fault.action.vehicle() != Some(track.id) {
                    continue;
                }
                if let Some(ch) = f.fault.action.actuator() {
                    f.observe_bhat(t, tel.bhat[ch]);
                    if f.fault.active_at(view.k) && tel.kind != TELEMETRY_NONE {
                        f.lambda_after = Some(tel.lambda_hat[ch]);
                    }
                }
                if let Some(e) = *err {
                    f.observe(t, e);
                }
            }
        }
        for (track, err) in self.vehicles.iter_mut().zip(view.errors) {
            if let (Some(e), Role::Daftc, true) = (*err, track.role, in_window) {
                track.window.add(e);
            }
        }
        for f in self.faults.iter_mut() {
            if f.fault.action.vehicle().is_none()
                && let Some(e) = max_follower_err
            {
                f.observe(t, e);
            }
        }
    }

    /// The figures of every follower and fault, and the communication block, for a run of
    /// `duration_s` seconds.
    pub(crate) fn summary(&self, duration_s: f64) -> Summary {
        let followers: Vec<FollowerMetrics> = self
            .vehicles
            .iter()
            .filter(|v| v.role == Role::Daftc)
            .map(|v| {
                let member = self.roster.get(v.id);
                let tel = v.last.map(|r| r.telemetry);
                let dof = v.kind.dof();
                let crashed_at_s = self.schedule.faults.iter().find_map(|f| match f.action {
                    FaultAction::AgentCrash { vehicle } if vehicle == v.id => Some(f.at_s),
                    _ => None,
                });
                FollowerMetrics {
                    id: v.id,
                    name: member.map_or_else(String::new, |m| m.name.clone()),
                    kind: v.kind.name().to_string(),
                    rmse_m: v.window.rmse(),
                    mae_m: v.window.mae(),
                    max_error_m: v.window.max(),
                    triggers: v.triggers,
                    mean_trigger_interval_s: (v.triggers > 0)
                        .then(|| duration_s / v.triggers as f64),
                    min_trigger_interval_s: v.min_interval,
                    samples_lost: v.samples_lost,
                    lambda_hat_final: tel.map_or_else(Vec::new, |t| t.lambda_hat[..dof].to_vec()),
                    bhat_final: tel.map_or_else(Vec::new, |t| t.bhat[..dof].to_vec()),
                    tau_peak: v.tau_peak[..dof].to_vec(),
                    bhat_peak: v.bhat_peak[..dof].to_vec(),
                    saturated_s: v.tau_max.as_ref().map(|_| {
                        v.saturated_ticks[..dof]
                            .iter()
                            .map(|&n| n as f64 * self.dt)
                            .collect()
                    }),
                    crashed_at_s,
                }
            })
            .collect();
        let faults = self
            .faults
            .iter()
            .map(|f| f.metrics(&self.roster))
            .collect();
        let mut communication = self.comm.clone();
        let n_followers = followers.len() as u64;
        communication.periodic_baseline = (n_followers as f64 * duration_s / 0.1).round() as u64;
        communication.reduction = (communication.periodic_baseline > 0).then(|| {
            1.0 - communication.follower_triggers as f64 / communication.periodic_baseline as f64
        });
        Summary {
            followers,
            faults,
            communication,
        }
    }
}

impl Sink for Tally {
    fn tick(&mut self, view: &TickView<'_>) -> std::io::Result<()> {
        self.count_events(view);
        for (track, rec) in self.vehicles.iter_mut().zip(view.records) {
            for i in 0..track.kind.dof() {
                track.tau_peak[i] = track.tau_peak[i].max(rec.tau[i].abs());
                track.bhat_peak[i] = track.bhat_peak[i].max(rec.telemetry.bhat[i].abs());
            }
            // The last view repeats the last applied command; it is no tick of its own.
            if let (Some(limit), false) = (&track.tau_max, view.last) {
                for (i, l) in limit.iter().enumerate().take(track.kind.dof()) {
                    if rec.tau[i].abs() >= *l {
                        track.saturated_ticks[i] += 1;
                    }
                }
            }
            track.last = Some(*rec);
        }
        self.errors_and_faults(view);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_engine::Member;

    fn roster() -> Roster {
        let member = |id: u32, kind: VehicleKind, role: Role| Member {
            id,
            name: format!("v{id}"),
            kind,
            role,
            offset_ned_m: Some([0.0; 3]),
            tau_max: None,
        };
        Roster {
            members: vec![
                member(0, VehicleKind::Usv, Role::Leader),
                member(1, VehicleKind::Usv, Role::Daftc),
                member(2, VehicleKind::Usv, Role::Daftc),
                member(3, VehicleKind::Usv, Role::Daftc),
                member(4, VehicleKind::Auv, Role::Daftc),
            ],
        }
    }

    fn effectiveness(
        index: usize,
        vehicle: u32,
        at_s: f64,
        until_s: Option<f64>,
    ) -> ScheduledFault {
        ScheduledFault {
            index,
            at_s,
            until_s,
            start_tick: (at_s * 100.0).round() as u64,
            end_tick: until_s.map(|u| (u * 100.0).round() as u64),
            action: FaultAction::Effectiveness {
                vehicle,
                actuator: 0,
                value: 0.5,
            },
        }
    }

    /// Feeds 0.01 s ticks over [0, 400) s: the target's error is `target(t)`, every other
    /// follower's `others(t)`.
    fn run(track: &mut FaultTrack, target: impl Fn(f64) -> f64, others: impl Fn(f64) -> f64) {
        let id = track.fault.action.vehicle().expect("a vehicle fault");
        for k in 0..40_000u64 {
            let t = k as f64 * 0.01;
            track.observe(t, target(t));
            for peer in track.peers.clone() {
                assert_ne!(peer, id);
                track.observe_peer(t, others(t));
            }
        }
    }

    #[test]
    fn a_peak_above_the_noise_is_a_response_and_recovers_when_back_inside_it() {
        let schedule = FaultSchedule::default();
        let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
        // USVs 1 and 3 are the peers; the AUV is another kind.
        assert_eq!(track.peers, vec![1, 3]);
        // 1 mm of noise on the target before the fault, 2 mm on its peers after it; the fault
        // kicks the error to 10 mm at 301 s, which decays back under 2 mm at 304 s.
        run(
            &mut track,
            |t| match t {
                t if t < 300.0 => 0.001,
                t if t < 301.0 => 0.001 + 0.009 * (t - 300.0),
                t if t < 304.0 => 0.010 - 0.0027 * (t - 301.0) * 1.0,
                _ => 0.0015,
            },
            |_| 0.002,
        );
        let m = track.metrics(&roster());
        assert_eq!(m.noise_m, Some(0.002));
        assert_eq!(m.response, Some(true));
        assert!((m.peak_error_m.expect("peak") - 0.010).abs() < 1e-4);
        // From the peak at 301 s the error falls under 2 mm at 301 + 8/2.7 ≈ 303.96 s, rising
        // in 0.01 s steps: the first tick at or after it.
        let r = m.recovery_s.expect("recovered");
        assert!((r - 3.97).abs() < 0.011, "{r}");
    }

    #[test]
    fn a_peak_inside_the_noise_is_no_measurable_response() {
        let schedule = FaultSchedule::default();
        let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
        // The target's own oscillation before the fault reaches 14 mm; after it, 13 mm (the
        // paper run's AUV bias: the peak is the oscillation every vehicle of its kind shows).
        run(
            &mut track,
            |t| if t < 300.0 { 0.014 } else { 0.013 },
            |_| 0.012,
        );
        let m = track.metrics(&roster());
        assert_eq!(m.noise_m, Some(0.014));
        assert_eq!(m.response, Some(false));
        assert_eq!(m.recovery_s, None, "nothing to recover from");
        // Just past 1.5× the noise is a response.
        let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
        run(
            &mut track,
            |t| if t < 300.0 { 0.010 } else { 0.0151 },
            |_| 0.0,
        );
        assert_eq!(track.metrics(&roster()).response, Some(true));
    }

    #[test]
    fn a_follower_that_never_triggers_has_no_interval_and_a_run_without_followers_no_reduction() {
        let schedule = FaultSchedule::default();
        let tally = Tally::new(&roster(), &schedule, [0.0, 1.0], 0.01);
        let s = tally.summary(10.0);
        assert!(s.followers.iter().all(|f| f.triggers == 0));
        assert!(
            s.followers
                .iter()
                .all(|f| f.mean_trigger_interval_s.is_none())
        );
        assert_eq!(
            s.communication.reduction,
            Some(1.0),
            "4 followers, none sent"
        );
        let alone = Roster {
            members: roster().members.into_iter().take(1).collect(),
        };
        let s = Tally::new(&alone, &schedule, [0.0, 1.0], 0.01).summary(10.0);
        assert_eq!(s.communication.periodic_baseline, 0);
        assert_eq!(s.communication.reduction, None);
    }

    #[test]
    fn a_fault_at_the_start_has_no_bhat_before_it_and_so_no_shift() {
        let schedule = FaultSchedule::default();
        let mut track = FaultTrack::new(effectiveness(0, 2, 0.0, None), &roster(), &schedule);
        for k in 0..10_000u64 {
            track.observe_bhat(k as f64 * 0.01, 1.0);
        }
        assert_eq!(track.metrics(&roster()).bhat_shift, None);
    }

    #[test]
    fn the_noise_before_a_fault_is_read_over_its_last_50_s_only() {
        let schedule = FaultSchedule::default();
        let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
        // A start-up transient of 0.5 m until 240 s, 1 mm from then on, 10 mm after the fault:
        // the transient is more than 50 s before it and is no part of the noise.
        run(
            &mut track,
            |t| match t {
                t if t < 240.0 => 0.5,
                t if t < 300.0 => 0.001,
                _ => 0.010,
            },
            |_| 0.0,
        );
        let m = track.metrics(&roster());
        assert_eq!(m.noise_m, Some(0.001));
        assert_eq!(m.response, Some(true));
    }

    #[test]
    fn the_peers_noise_is_their_peak_over_the_50_s_after_the_fault_only() {
        let schedule = FaultSchedule::default();
        let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
        // The peers are far off before the fault and again after its 50 s: 2 mm in between.
        run(
            &mut track,
            |t| if t < 300.0 { 0.001 } else { 0.010 },
            |t| {
                if (300.0..=350.0).contains(&t) {
                    0.002
                } else {
                    0.5
                }
            },
        );
        assert_eq!(track.metrics(&roster()).noise_m, Some(0.002));
    }

    #[test]
    fn the_peak_is_read_over_50_s_and_the_recovery_must_settle_within_60() {
        let schedule = FaultSchedule::default();
        // 1 mm before the fault, 10 mm at 301 s, 5 mm until `back`, 1 mm after; the peers 2 mm.
        let judged = |back: f64, late_peak: f64| {
            let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
            run(
                &mut track,
                |t| match t {
                    t if t < 300.0 => 0.001,
                    t if (301.0..301.01).contains(&t) => 0.010,
                    // A larger excursion after the response window is no part of the peak.
                    t if (355.0..356.0).contains(&t) => late_peak,
                    // A second inside the noise that does not last is no recovery.
                    t if (320.0..321.0).contains(&t) => 0.001,
                    t if t < back => 0.005,
                    _ => 0.001,
                },
                |_| 0.002,
            );
            track.metrics(&roster())
        };
        let m = judged(348.0, 0.001);
        assert_eq!(m.peak_error_m, Some(0.010));
        let r = m.recovery_s.expect("settled by 358 s");
        assert!((r - 48.0).abs() < 0.011, "{r}");
        // Back at 350 s: its 10 s end on the last tick looked at, 360 s.
        let r = judged(350.0, 0.001).recovery_s.expect("settled at 360 s");
        assert!((r - 50.0).abs() < 1e-9, "{r}");
        // Back at 365 s: its 10 s inside the noise end after 360 s, so no recovery is found.
        assert_eq!(judged(365.0, 0.001).recovery_s, None);
        let m = judged(348.0, 0.2);
        assert_eq!(
            m.peak_error_m,
            Some(0.010),
            "355 s is past the 50 s of the peak"
        );
    }

    #[test]
    fn peers_leave_out_vehicles_that_another_fault_touches_in_the_window() {
        let schedule = FaultSchedule {
            faults: vec![
                // USV 1 faulted until 240 s: 60 s before, outside the ±50 s window.
                effectiveness(0, 1, 100.0, Some(240.0)),
                // USV 3 faulted from 340 s: inside it.
                effectiveness(1, 3, 340.0, None),
            ],
        };
        let track = FaultTrack::new(effectiveness(2, 2, 300.0, None), &roster(), &schedule);
        assert_eq!(track.peers, vec![1]);
    }

    #[test]
    fn the_bhat_shift_is_read_over_the_faults_active_window() {
        let schedule = FaultSchedule::default();
        let mut track = FaultTrack::new(
            effectiveness(0, 2, 300.0, Some(320.0)),
            &roster(),
            &schedule,
        );
        for k in 0..40_000u64 {
            let t = k as f64 * 0.01;
            // b̂ learns −4 while the fault lasts and unlearns it after (to +100 to make a
            // window that reached past the end of the fault obvious).
            let b = match t {
                t if t < 300.0 => 1.0,
                t if t < 320.0 => -3.0,
                _ => 100.0,
            };
            track.observe_bhat(t, b);
        }
        let m = track.metrics(&roster());
        assert!((m.bhat_shift.expect("shift") + 4.0).abs() < 1e-9, "{m:?}");
        // A lasting fault is read over [at + 40, at + 50).
        let mut track = FaultTrack::new(effectiveness(0, 2, 300.0, None), &roster(), &schedule);
        for k in 0..40_000u64 {
            let t = k as f64 * 0.01;
            track.observe_bhat(t, if t < 340.0 { 0.0 } else { 2.0 });
        }
        let shift = track.metrics(&roster()).bhat_shift.expect("shift");
        assert!((shift - 2.0).abs() < 1e-9, "{shift}");
        // So is a fault that lasts longer than 50 s: [340, 350), not the last 10 s before its end.
        let mut track = FaultTrack::new(
            effectiveness(0, 2, 300.0, Some(390.0)),
            &roster(),
            &schedule,
        );
        for k in 0..40_000u64 {
            let t = k as f64 * 0.01;
            track.observe_bhat(
                t,
                if t < 340.0 {
                    0.0
                } else if t < 350.0 {
                    3.0
                } else {
                    50.0
                },
            );
        }
        let shift = track.metrics(&roster()).bhat_shift.expect("shift");
        assert!((shift - 3.0).abs() < 1e-9, "{shift}");
    }

    /// One hand-made tick for [`Tally`]: vehicles 1 and 2 (USVs, DAFTC) and 3 (open loop).
    struct Tick {
        k: u64,
        last: bool,
        errors: [Option<f64>; 3],
        records: [VehicleRecord; 3],
        events: Vec<shoal_protocol::Event>,
    }

    fn record(tau: [f64; 3], bhat0: f64, lambda0: f64) -> VehicleRecord {
        let mut r = VehicleRecord {
            state: shoal_protocol::VehicleState {
                id: 0,
                dof: 3,
                eta: [0.0; 6],
                nu: [0.0; 6],
            },
            tau: [tau[0], tau[1], tau[2], 0.0, 0.0, 0.0],
            tau_act: [0.0; 6],
            telemetry: shoal_protocol::AgentTelemetry::NONE,
        };
        r.telemetry.kind = shoal_protocol::TELEMETRY_DAFTC;
        r.telemetry.bhat[0] = bhat0;
        r.telemetry.lambda_hat = [lambda0, 1.0, 1.0, 0.0, 0.0, 0.0];
        r
    }

    fn event(k: u64, kind: EventKind, node: i32, from: i32) -> shoal_protocol::Event {
        let mut e = shoal_protocol::Event::new(k, kind);
        e.node = node;
        e.from = from;
        e
    }

    #[test]
    fn a_tally_of_hand_made_ticks_gives_the_hand_computed_figures() {
        let member = |id: u32, role: Role, tau_max: Option<Vec<f64>>| Member {
            id,
            name: format!("v{id}"),
            kind: VehicleKind::Usv,
            role,
            offset_ned_m: Some([0.0; 3]),
            tau_max,
        };
        let roster = Roster {
            members: vec![
                member(0, Role::Leader, None),
                member(1, Role::Daftc, Some(vec![10.0, 10.0, 5.0])),
                member(2, Role::Daftc, None),
                member(3, Role::OpenLoop, None),
            ],
        };
        let fault = |index, at_s: f64, until_s: Option<f64>, action| ScheduledFault {
            index,
            at_s,
            until_s,
            start_tick: (at_s * 10.0).round() as u64,
            end_tick: until_s.map(|u| (u * 10.0).round() as u64),
            action,
        };
        let schedule = FaultSchedule {
            faults: vec![
                // USV 1's surge at half effectiveness over ticks 3..6.
                fault(
                    0,
                    0.3,
                    Some(0.6),
                    FaultAction::Effectiveness {
                        vehicle: 1,
                        actuator: 0,
                        value: 0.5,
                    },
                ),
                fault(1, 0.5, None, FaultAction::LinkDown { from: 1, to: 2 }),
                fault(2, 0.7, None, FaultAction::AgentCrash { vehicle: 2 }),
            ],
        };
        // dt = 0.1 s, ticks 0..=9 and the final view (k = 10), metrics window [0.2, 0.5] s.
        let mut tally = Tally::new(&roster, &schedule, [0.2, 0.5], 0.1);
        // Injected while running: reported like a scripted one.
        tally.add_fault(fault(
            3,
            0.2,
            None,
            FaultAction::Bias {
                vehicle: 2,
                actuator: 1,
                value: 1.0,
            },
        ));
        let mut final_records = Vec::new();
        for k in 0..=10u64 {
            let last = k == 10;
            let kf = k as f64;
            let mut tau1 = [kf - 5.0, if k == 7 { -12.0 } else { 0.0 }, 0.0];
            if k == 3 || k == 4 {
                tau1[2] = 5.0; // at the limit: saturated
            }
            if last {
                tau1 = [4.0, 0.0, 6.0]; // the final view repeats a command: no tick at the limit
            }
            let mut events = Vec::new();
            if k == 0 || k == 5 {
                events.push(event(k, EventKind::Trigger, 0, -1));
            }
            if [0, 3, 4, 9].contains(&k) {
                events.push(event(k, EventKind::Trigger, 1, -1));
            }
            if k == 6 {
                events.push(event(k, EventKind::Trigger, 2, -1));
                events.push(event(k, EventKind::Loss, 2, 1));
                events.push(event(k, EventKind::Loss, 2, 1));
                events.push(event(k, EventKind::Loss, 1, 2));
            }
            if k == 1 {
                events.push(event(k, EventKind::Trigger, 3, -1)); // open loop: not a follower's
                events.extend((0..3).map(|_| event(k, EventKind::Delivery, 2, 1)));
                events.push(event(k, EventKind::Topology, -1, -1));
                events.extend((0..2).map(|_| event(k, EventKind::Redraw, -1, -1)));
                events.push(event(k, EventKind::Violation, -1, -1));
            }
            let t = Tick {
                k,
                last,
                // USV 1's error is k m, USV 2's 1 m; the open-loop vehicle has no slot.
                errors: [Some(kf), Some(1.0), None],
                records: [
                    record(tau1, if k == 2 { -3.0 } else { 1.0 }, 1.0 - 0.01 * kf),
                    record([0.5, 0.0, 0.0], 0.0, 1.0),
                    record([0.0; 3], 0.0, 1.0),
                ],
                events,
            };
            let leader = shoal_agents::LeaderState {
                eta: [0.0; 6],
                eta_dot: [0.0; 6],
                eta_ddot: [0.0; 6],
            };
            let members: Vec<Member> = roster.vehicles().cloned().collect();
            let view = TickView {
                k: t.k,
                t: shoal_protocol::time::tick_time(t.k, 0.1),
                last: t.last,
                leader: &leader,
                vehicles: &members,
                records: &t.records,
                errors: &t.errors,
                events: &t.events,
            };
            tally.tick(&view).expect("a tally does no I/O");
            final_records = t.records.to_vec();
        }
        let last: Vec<Option<VehicleRecord>> = tally.last_records().collect();
        assert_eq!(
            last,
            final_records.into_iter().map(Some).collect::<Vec<_>>()
        );
        let s = tally.summary(1.0);
        assert_eq!(s.followers.len(), 2, "the open-loop vehicle is no follower");
        let f1 = &s.followers[0];
        // Window [0.2, 0.5] s: errors 2, 3, 4, 5 m.
        assert_eq!(f1.rmse_m, Some(13.5f64.sqrt()));
        assert_eq!(f1.mae_m, Some(3.5));
        assert_eq!(f1.max_error_m, Some(5.0));
        assert_eq!(f1.triggers, 4);
        assert_eq!(f1.mean_trigger_interval_s, Some(0.25));
        let min = f1.min_trigger_interval_s.expect("an interval");
        assert!((min - 0.1).abs() < 1e-12, "{min}");
        assert_eq!(f1.samples_lost, 2);
        assert_eq!(f1.tau_peak, [5.0, 12.0, 6.0]);
        assert_eq!(f1.bhat_peak, [3.0, 0.0, 0.0]);
        assert_eq!(f1.lambda_hat_final, [0.9, 1.0, 1.0]);
        assert_eq!(f1.bhat_final, [1.0, 0.0, 0.0]);
        // Surge never at 10, sway once at −12, yaw twice at 5 (not the final view's 6).
        assert_eq!(f1.saturated_s, Some(vec![0.0, 0.1, 0.2]));
        assert_eq!(f1.crashed_at_s, None);
        let f2 = &s.followers[1];
        assert_eq!((f2.rmse_m, f2.triggers, f2.samples_lost), (Some(1.0), 1, 1));
        assert_eq!(
            f2.min_trigger_interval_s, None,
            "one trigger has no interval"
        );
        assert_eq!(f2.saturated_s, None, "no limits");
        assert_eq!(f2.crashed_at_s, Some(0.7));
        let c = &s.communication;
        assert_eq!(
            (
                c.follower_triggers,
                c.leader_samples_sent,
                c.deliveries,
                c.lost
            ),
            (5, 2, 3, 3)
        );
        assert_eq!(
            (
                c.topology_switches,
                c.topology_redraws,
                c.assumption1_violations
            ),
            (1, 2, 1)
        );
        // Two followers sampling at 10 Hz for 1 s would send 20; they sent 5.
        assert_eq!(c.periodic_baseline, 20);
        assert_eq!(c.reduction, Some(0.75));
        // The effectiveness fault: λ̂ at its last active tick (5); b̂ over [at − 10 s, at) is
        // ticks 0–2 (1, 1, −3: mean −1/3) and over the active window's last 10 s, cut at its
        // start, ticks 3–5 (mean 1): a shift of 4/3.
        let eff = &s.faults[0];
        let lambda = eff.lambda_hat_after.expect("λ̂");
        assert!((lambda - 0.95).abs() < 1e-12, "{lambda}");
        let shift = eff.bhat_shift.expect("a shift");
        assert!((shift - 4.0 / 3.0).abs() < 1e-12, "{shift}");
        assert_eq!(eff.channel.as_deref(), Some("surge"));
        assert_eq!(
            eff.peak_error_m,
            Some(10.0),
            "USV 1's own error, up to the final view"
        );
        // The link fault is judged by the worst follower's error from 0.5 s on.
        let link = &s.faults[1];
        assert_eq!((link.target, link.link.as_deref()), (None, Some("1->2")));
        assert_eq!(link.peak_error_m, Some(10.0));
        assert_eq!(link.bhat_shift, None, "no actuator");
        // The periodic baseline scales with the duration: 2 followers × 2 s at 10 Hz.
        assert_eq!(tally.summary(2.0).communication.periodic_baseline, 40);
        let injected = &s.faults[3];
        assert_eq!((injected.target, injected.kind.as_str()), (Some(2), "bias"));
        assert_eq!(
            injected.peak_error_m,
            Some(1.0),
            "USV 2's error from 0.2 s on"
        );
    }
}
