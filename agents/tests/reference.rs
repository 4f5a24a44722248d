//! Cross-check of one follower control step against the independent Python/numpy reference
//! `tests/reference/daftc_reference.py`, which was written from `docs/design.md` §4–§5 and
//! `docs/models.md`, not from this crate's source.
//!
//! For each case the test builds a follower through the public API, feeds it deterministic
//! pseudo-random inputs (its own state on a smooth trajectory around its slot with a
//! time-varying perturbation, leader broadcasts with delays, losses and an outage, and in some
//! cases neighbour samples with every hold, relayed leader estimates, a neighbour far off its
//! slot and one that falls silent), writes inputs and outputs to a JSON file and runs the
//! reference on it, which must agree on every output of every tick to 1e-9 relative (with a
//! small absolute floor, explained in the script). A missing `python3` or `numpy` fails the test.

use std::f64::consts::{PI, TAU};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{Value, json};
use shoal_agents::{
    Agent, AgentSpec, ConsensusForm, ControlGains, CrabMode, Feedforward, FollowerConfig,
    LeaderPath, LeaderReference, ReferenceMode, TriggerRule,
};
use shoal_plant::RealActuators;
use shoal_protocol::{
    Delivery, Dof6, Hold, LeaderEstimate, StateSample, VehicleKind, VehicleState,
};

const DT: f64 = 0.01;
/// The follower under test.
const OWN_ID: u32 = 1;
/// The paper's dynamic trigger (docs/design.md §4.8).
const PAPER_TRIGGER: TriggerRule = TriggerRule::Dynamic {
    alpha: 0.5,
    beta: 1.0,
    gamma: 5.0,
    sigma0: 10.0,
    sigma_min: 0.001,
};

/// SplitMix64: a small deterministic generator, so the inputs are the same on every run.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }

    fn chance(&mut self, p: f64) -> bool {
        self.uniform(0.0, 1.0) < p
    }
}

/// One case: the follower's configuration and what its inputs look like.
struct Case {
    name: &'static str,
    kind: VehicleKind,
    ticks: u64,
    reference: ReferenceMode,
    consensus: ConsensusForm,
    crab: CrabMode,
    /// The real vehicle's limits (docs/models.md §8.5), or none.
    limited: bool,
    trigger: TriggerRule,
    hold: Hold,
    feedforward: Feedforward,
    nominal_model_error: f64,
    trigger_weights: [f64; 12],
    /// Neighbour samples (ids 2, 3, 4, plus ignored senders) are delivered.
    neighbours: bool,
    /// Leader broadcasts sent in [from, to) s are lost.
    leader_outage: (f64, f64),
    /// Peak perturbation of the own state around its slot, full layout (m, rad).
    amplitude: [f64; 6],
    /// Period of the perturbation's envelope, s: it is 0 (exact tracking) half of the time.
    envelope_period: f64,
    /// Whole turns added to the own heading (the state does not wrap angles).
    heading_turns: f64,
    /// A displacement of the own position (full layout, m) over [from, to) s: far enough off
    /// the slot that the consensus clip acts on the own term.
    excursion: (f64, f64, [f64; 3]),
    seed: u64,
    /// Branches the Python reference must see excited (names of its coverage counters).
    require: &'static [&'static str],
}

fn usv_offset() -> [f64; 3] {
    [-20.0, 15.0, 0.0]
}

fn auv_offset() -> [f64; 3] {
    [-30.0, -10.0, 20.0]
}

fn cases() -> Vec<Case> {
    let ones = [1.0; 12];
    let usv_amp = [1.2, 1.0, 0.0, 0.0, 0.0, 0.2];
    let auv_amp = [1.0, 0.8, 0.6, 0.06, 0.06, 0.2];
    let base = |name, kind| Case {
        name,
        kind,
        ticks: 600,
        reference: ReferenceMode::Leader,
        consensus: ConsensusForm::DelayRobust,
        crab: CrabMode::Ilos,
        limited: false,
        trigger: PAPER_TRIGGER,
        hold: Hold::Formation,
        feedforward: Feedforward::Nominal,
        nominal_model_error: 0.0,
        trigger_weights: ones,
        neighbours: false,
        leader_outage: (2.0, 3.2),
        amplitude: if kind == VehicleKind::Usv {
            usv_amp
        } else {
            auv_amp
        },
        envelope_period: 3.0,
        heading_turns: 0.0,
        excursion: (0.0, 0.0, [0.0; 3]),
        seed: 1,
        require: &["gate_open", "gate_closed", "triggers", "waiting"],
    };
    vec![
        Case {
            seed: 11,
            ..base("usv_leader_formation_dynamic", VehicleKind::Usv)
        },
        Case {
            limited: true,
            hold: Hold::Zoh,
            neighbours: true,
            heading_turns: 1.0,
            seed: 12,
            require: &[
                "gate_open",
                "gate_closed",
                "saturated",
                "coupled",
                "unsaturated",
                "proj",
                "triggers",
            ],
            ..base("usv_leader_limits_ilos_zoh", VehicleKind::Usv)
        },
        Case {
            limited: true,
            hold: Hold::Predictive,
            seed: 13,
            require: &[
                "gate_open",
                "gate_closed",
                "saturated",
                "coupled",
                "unsaturated",
                "triggers",
            ],
            ..base("auv_leader_limits_ilos_predictive", VehicleKind::Auv)
        },
        Case {
            trigger: TriggerRule::Static { threshold: 0.5 },
            feedforward: Feedforward::None,
            nominal_model_error: 0.1,
            trigger_weights: [1.0, 2.0, 0.5, 3.0, 3.0, 4.0, 0.2, 0.3, 0.4, 1.0, 1.0, 0.5],
            neighbours: true,
            heading_turns: -1.0,
            seed: 14,
            ..base("auv_leader_static_formation_noff", VehicleKind::Auv)
        },
        Case {
            ticks: 800,
            reference: ReferenceMode::Consensus,
            neighbours: true,
            leader_outage: (1.0, 7.2),
            envelope_period: 6.0,
            excursion: (3.5, 4.5, [6.0, -4.0, 0.0]),
            seed: 15,
            require: &[
                "gate_open",
                "gate_closed",
                "triggers",
                "clip",
                "clip_own",
                "heartbeat",
                "stale",
            ],
            ..base("usv_consensus_formation_dynamic", VehicleKind::Usv)
        },
        Case {
            ticks: 800,
            reference: ReferenceMode::Consensus,
            crab: CrabMode::None,
            limited: true,
            neighbours: true,
            leader_outage: (1.0, 7.2),
            envelope_period: 6.0,
            heading_turns: 1.0,
            seed: 16,
            require: &[
                "gate_closed",
                "saturated",
                "coupled",
                "unsaturated",
                "triggers",
                "clip",
                "heartbeat",
                "stale",
            ],
            ..base("auv_consensus_limits_nocrab_formation", VehicleKind::Auv)
        },
        Case {
            ticks: 800,
            reference: ReferenceMode::Consensus,
            limited: true,
            trigger: TriggerRule::Periodic { period_ticks: 25 },
            hold: Hold::Zoh,
            neighbours: true,
            leader_outage: (1.0, 7.2),
            envelope_period: 6.0,
            seed: 17,
            require: &[
                "gate_closed",
                "saturated",
                "coupled",
                "unsaturated",
                "triggers",
                "clip",
                "stale",
            ],
            ..base("usv_consensus_limits_ilos_periodic_zoh", VehicleKind::Usv)
        },
        Case {
            ticks: 800,
            reference: ReferenceMode::Consensus,
            consensus: ConsensusForm::Reconstructed,
            hold: Hold::Predictive,
            neighbours: true,
            leader_outage: (1.0, 7.2),
            envelope_period: 6.0,
            seed: 18,
            require: &["gate_open", "gate_closed", "triggers", "stale"],
            ..base("usv_consensus_reconstructed_predictive", VehicleKind::Usv)
        },
    ]
}

fn leader_path(kind: VehicleKind) -> LeaderPath {
    LeaderPath::Sine {
        speed_mps: if kind == VehicleKind::Usv { 1.5 } else { 1.0 },
        amplitude_m: 20.0,
        omega_radps: 0.1,
        start_ned_m: [0.0, 0.0, 0.0],
    }
}

fn config(case: &Case) -> FollowerConfig {
    let own = if case.kind == VehicleKind::Usv {
        usv_offset()
    } else {
        auv_offset()
    };
    FollowerConfig {
        id: OWN_ID,
        dt: DT,
        kind: case.kind,
        offset_ned_m: own,
        // Node 2 has no entry on purpose (its offset counts as 0).
        offsets: vec![
            (0, [0.0; 3]),
            (OWN_ID, own),
            (3, [-40.0, 30.0, 0.0]),
            (4, [-10.0, -25.0, 5.0]),
        ],
        reference: case.reference,
        consensus: case.consensus,
        crab: case.crab,
        neighbor_timeout_s: 5.0,
        consensus_bound_m: 5.0,
        heartbeat_s: 2.5,
        feedforward: case.feedforward,
        gains: ControlGains::PAPER,
        nominal_model_error: case.nominal_model_error,
        tau_max: case
            .limited
            .then(|| RealActuators::of(case.kind).tau_max.to_vec()),
        trigger: case.trigger,
        hold: case.hold,
        trigger_weights: case.trigger_weights,
    }
}

/// A perturbation that is 0 for half of every envelope period and a sum of three sines for the
/// other half, with its time derivative, per full-layout DOF.
struct Wobble {
    amp: [f64; 6],
    freq: [[f64; 3]; 6],
    phase: [[f64; 3]; 6],
    env_period: f64,
    env_phase: f64,
}

impl Wobble {
    fn new(rng: &mut Rng, amp: [f64; 6], env_period: f64) -> Self {
        let mut freq = [[0.0; 3]; 6];
        let mut phase = [[0.0; 3]; 6];
        for f in 0..6 {
            for m in 0..3 {
                freq[f][m] = rng.uniform(0.5, 4.0);
                phase[f][m] = rng.uniform(0.0, TAU);
            }
        }
        Self {
            amp,
            freq,
            phase,
            env_period,
            env_phase: rng.uniform(0.0, 1.0),
        }
    }

    /// env(t) = max(0, sin)², C¹, and its derivative.
    fn envelope(&self, t: f64) -> (f64, f64) {
        let w = TAU / self.env_period;
        let s = (w * t + TAU * self.env_phase).sin();
        if s <= 0.0 {
            return (0.0, 0.0);
        }
        let c = (w * t + TAU * self.env_phase).cos();
        (s * s, 2.0 * s * c * w)
    }

    fn at(&self, t: f64) -> ([f64; 6], [f64; 6]) {
        let (e, de) = self.envelope(t);
        let weights = [0.5, 0.3, 0.2];
        let mut p = [0.0; 6];
        let mut dp = [0.0; 6];
        for f in 0..6 {
            let (mut s, mut ds) = (0.0, 0.0);
            for ((w, freq), phase) in weights.iter().zip(self.freq[f]).zip(self.phase[f]) {
                let arg = freq * t + phase;
                s += w * arg.sin();
                ds += w * freq * arg.cos();
            }
            p[f] = self.amp[f] * e * s;
            dp[f] = self.amp[f] * (de * s + e * ds);
        }
        (p, dp)
    }
}

/// ν = J⁻¹(η) η̇ in native layout (docs/design.md §5.6), so the own state is self-consistent.
fn body_velocity(kind: VehicleKind, eta_full: &Dof6, eta_dot_full: &Dof6) -> Dof6 {
    let (sphi, cphi) = eta_full[3].sin_cos();
    let (sth, cth) = eta_full[4].sin_cos();
    let (spsi, cpsi) = eta_full[5].sin_cos();
    let d = eta_dot_full;
    if kind == VehicleKind::Usv {
        return [
            cpsi * d[0] + spsi * d[1],
            -spsi * d[0] + cpsi * d[1],
            d[5],
            0.0,
            0.0,
            0.0,
        ];
    }
    let r = [
        [
            cpsi * cth,
            -spsi * cphi + cpsi * sth * sphi,
            spsi * sphi + cpsi * cphi * sth,
        ],
        [
            spsi * cth,
            cpsi * cphi + sphi * sth * spsi,
            -cpsi * sphi + sth * spsi * cphi,
        ],
        [-sth, cth * sphi, cth * cphi],
    ];
    let t_inv = [
        [1.0, 0.0, -sth],
        [0.0, cphi, cth * sphi],
        [0.0, -sphi, cth * cphi],
    ];
    let mut nu = [0.0; 6];
    for i in 0..3 {
        nu[i] = (0..3).map(|j| r[j][i] * d[j]).sum();
        nu[3 + i] = (0..3).map(|j| t_inv[i][j] * d[3 + j]).sum();
    }
    nu
}

fn native_of(kind: VehicleKind, full: &Dof6) -> Dof6 {
    let mut out = [0.0; 6];
    for (i, &f) in kind.full_index().iter().enumerate() {
        out[i] = full[f];
    }
    out
}

fn estimate_at(reference: &LeaderReference, k: u64) -> LeaderEstimate {
    let t = k as f64 * DT;
    let s = reference.state(t);
    LeaderEstimate {
        t_origin: t,
        eta: s.eta,
        eta_dot: s.eta_dot,
        eta_ddot: s.eta_ddot,
        valid: 1,
        _pad: 0,
    }
}

/// A synthetic neighbour: when it samples, where it is relative to its slot, which holds its
/// samples name and how old the leader estimate it relays is.
struct Neighbour {
    id: u32,
    /// Offset used to place it (0 for an id without a configured offset).
    slot: [f64; 3],
    /// Extra displacement from the slot (a neighbour far off its slot makes the clip act).
    off_slot: [f64; 3],
    /// It samples only inside these windows (s).
    active: Vec<(f64, f64)>,
    gap: (f64, f64),
    wobble: Wobble,
    heading_turns: f64,
}

/// Every delivery of the case, as (arrival tick, delivery), in generation order.
fn plan_deliveries(
    case: &Case,
    reference: &LeaderReference,
    rng: &mut Rng,
) -> Vec<(u64, Delivery)> {
    let (delay_lo, delay_hi) = if case.kind == VehicleKind::Usv {
        (0.1, 0.3)
    } else {
        (0.8, 1.2)
    };
    let mut plan = Vec::new();
    let deliver = |rng: &mut Rng, sample: StateSample, plan: &mut Vec<(u64, Delivery)>| {
        let arrival_t = sample.t_sent + rng.uniform(delay_lo, delay_hi);
        let k = (arrival_t / DT).ceil() as u64;
        plan.push((
            k,
            Delivery {
                to: OWN_ID,
                from: sample.sender,
                arrival_t,
                sample,
            },
        ));
    };
    // The leader's broadcasts, through the public API: every 10 ticks, 10 % lost, an outage.
    let mut leader = AgentSpec::Leader {
        path: leader_path(case.kind),
        dt: DT,
        period_ticks: 10,
    }
    .build();
    for k in 0..case.ticks {
        let out = leader.step(k, None, &[]).expect("the leader never fails");
        if let Some(sample) = out.sample {
            let (from, to) = case.leader_outage;
            if (from..to).contains(&sample.t_sent) || rng.chance(0.1) {
                continue;
            }
            deliver(rng, sample, &mut plan);
        }
    }
    if !case.neighbours {
        return plan;
    }
    let end = case.ticks as f64 * DT;
    let neighbours = [
        Neighbour {
            id: 2,
            slot: [0.0; 3],
            off_slot: [0.3, -0.2, 0.0],
            active: vec![(0.0, end)],
            gap: (0.3, 1.2),
            wobble: Wobble::new(rng, [0.8, 0.8, 0.3, 0.05, 0.05, 0.3], 2.5),
            heading_turns: 0.0,
        },
        Neighbour {
            id: 3,
            slot: [-40.0, 30.0, 0.0],
            off_slot: [15.0, -12.0, 3.0],
            active: vec![(0.05, 1.9)],
            gap: (0.3, 0.6),
            wobble: Wobble::new(rng, [0.5, 0.5, 0.2, 0.02, 0.02, 0.1], 2.0),
            heading_turns: -1.0,
        },
        Neighbour {
            id: 4,
            slot: [-10.0, -25.0, 5.0],
            off_slot: [-0.5, 0.4, 0.1],
            active: vec![(0.0, 3.0), (6.5, end)],
            gap: (0.2, 0.8),
            wobble: Wobble::new(rng, [1.0, 0.6, 0.3, 0.05, 0.05, 0.2], 3.5),
            heading_turns: 2.0,
        },
    ];
    let holds = [0u32, 1, 2, 7];
    for nb in &neighbours {
        let mut seq = 0;
        for &(from, to) in &nb.active {
            let mut t = from + rng.uniform(0.0, nb.gap.1);
            while t < to {
                let k = (t / DT).round() as u64;
                let t_sent = k as f64 * DT;
                let ls = reference.state(t_sent);
                let (p, dp) = nb.wobble.at(t_sent);
                let mut eta = ls.eta;
                let mut eta_dot = ls.eta_dot;
                for f in 0..6 {
                    let slot = if f < 3 {
                        nb.slot[f] + nb.off_slot[f]
                    } else {
                        0.0
                    };
                    eta[f] += slot + p[f];
                    eta_dot[f] += dp[f];
                }
                eta[5] += TAU * nb.heading_turns;
                // The relayed leader estimate: 0.2–0.6 s old, sometimes none.
                let age = (rng.uniform(0.2, 0.6) / DT).round() as u64;
                let leader = if rng.chance(0.1) {
                    LeaderEstimate::NONE
                } else {
                    estimate_at(reference, k.saturating_sub(age) / 10 * 10)
                };
                let sample = StateSample {
                    sender: nb.id,
                    hold: holds[(rng.next_u64() % 4) as usize],
                    seq,
                    t_sent,
                    eta,
                    eta_dot,
                    leader,
                };
                seq += 1;
                if !rng.chance(0.1) {
                    deliver(rng, sample, &mut plan);
                }
                t += rng.uniform(nb.gap.0, nb.gap.1);
            }
        }
    }
    // Senders the follower must not store (its own id, an id past its slots), which still
    // carry the freshest leader estimate, and a late copy of an old sample of neighbour 2.
    for (i, sender) in [OWN_ID, 9, OWN_ID, 9].into_iter().enumerate() {
        let k = (case.ticks / 5) * (i as u64 + 1);
        let ls = reference.state(k as f64 * DT);
        deliver(
            rng,
            StateSample {
                sender,
                hold: 0,
                seq: 0,
                t_sent: k as f64 * DT,
                eta: ls.eta,
                eta_dot: ls.eta_dot,
                leader: estimate_at(reference, k / 10 * 10),
            },
            &mut plan,
        );
    }
    let ls = reference.state(0.5);
    plan.push((
        case.ticks / 2,
        Delivery {
            to: OWN_ID,
            from: 2,
            arrival_t: case.ticks as f64 * DT / 2.0,
            sample: StateSample {
                sender: 2,
                hold: 1,
                seq: 0,
                t_sent: 0.5,
                eta: ls.eta,
                eta_dot: ls.eta_dot,
                leader: estimate_at(reference, 40),
            },
        },
    ));
    plan
}

fn estimate_json(l: &LeaderEstimate) -> Value {
    json!({
        "t_origin": l.t_origin,
        "eta": l.eta,
        "eta_dot": l.eta_dot,
        "eta_ddot": l.eta_ddot,
        "valid": l.valid,
    })
}

fn sample_json(s: &StateSample) -> Value {
    json!({
        "sender": s.sender,
        "hold": s.hold,
        "seq": s.seq,
        "t_sent": s.t_sent,
        "eta": s.eta,
        "eta_dot": s.eta_dot,
        "leader": estimate_json(&s.leader),
    })
}

/// Steps the follower through the case and writes inputs and outputs to `dir/<name>.json`.
fn write_case(case: &Case, dir: &Path) -> PathBuf {
    let mut rng = Rng(case.seed);
    let cfg = config(case);
    let reference = LeaderReference::new(leader_path(case.kind));
    let mut plan = plan_deliveries(case, &reference, &mut rng);
    plan.sort_by_key(|(k, _)| *k); // stable: within a tick, generation order
    let wobble = Wobble::new(&mut rng, case.amplitude, case.envelope_period);
    let mut follower: Agent = AgentSpec::Follower(Box::new(cfg.clone())).build();
    let mut next = 0;
    let mut ticks = Vec::new();
    for k in 0..case.ticks {
        let t = k as f64 * DT;
        let ls = reference.state(t);
        let (p, dp) = wobble.at(t);
        let (env, _) = wobble.envelope(t);
        let mut eta_full = ls.eta;
        let mut eta_dot_full = ls.eta_dot;
        for f in 0..6 {
            let slot = if f < 3 { cfg.offset_ned_m[f] } else { 0.0 };
            eta_full[f] += slot + p[f];
            eta_dot_full[f] += dp[f];
        }
        eta_full[5] += TAU * case.heading_turns;
        let (from, to, jump) = case.excursion;
        if (from..to).contains(&t) {
            for f in 0..3 {
                eta_full[f] += jump[f];
            }
        }
        let eta = native_of(case.kind, &eta_full);
        let mut nu = body_velocity(case.kind, &eta_full, &eta_dot_full);
        for v in nu.iter_mut().take(case.kind.dof()) {
            *v += env * rng.uniform(-0.02, 0.02); // measurement-like noise, 0 while env = 0
        }
        let mut deliveries = Vec::new();
        while next < plan.len() && plan[next].0 <= k {
            deliveries.push(plan[next].1);
            next += 1;
        }
        let state = VehicleState {
            id: OWN_ID,
            dof: case.kind.dof() as u32,
            eta,
            nu,
        };
        let out = follower
            .step(k, Some(&state), &deliveries)
            .unwrap_or_else(|e| panic!("case {}: tick {k}: {e}", case.name));
        let tel = &out.telemetry;
        ticks.push(json!({
            "k": k,
            "eta": eta,
            "nu": nu,
            "deliveries": deliveries.iter().map(|d| json!({
                "to": d.to,
                "from": d.from,
                "arrival_t": d.arrival_t,
                "sample": sample_json(&d.sample),
            })).collect::<Vec<_>>(),
            "rust": {
                "tau": out.tau,
                "sample": out.sample.as_ref().map(sample_json),
                "telemetry": {
                    "kind": tel.kind,
                    "triggered": tel.triggered,
                    "sample_seq": tel.sample_seq,
                    "sigma": tel.sigma,
                    "xi_sq": tel.xi_sq,
                    "s_norm": tel.s_norm,
                    "w_hat_norm": tel.w_hat_norm,
                    "lambda_hat": tel.lambda_hat,
                    "bhat": tel.bhat,
                },
            },
        }));
    }
    let doc = json!({
        "name": case.name,
        "config": serde_json::to_value(&cfg).expect("the config serialises"),
        "require": case.require,
        "ticks": ticks,
    });
    let path = dir.join(format!("{}.json", case.name));
    std::fs::write(
        &path,
        serde_json::to_string(&doc).expect("the case serialises"),
    )
    .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
    path
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/reference/daftc_reference.py")
}

/// Fails (never skips) when the reference cannot run at all.
fn require_python() {
    let probe = Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "python3 is needed for the reference test and could not be started ({e}); \
                 install python3 and then `python3 -m pip install numpy`"
            )
        });
    assert!(
        probe.status.success(),
        "the reference test needs numpy: `python3 -m pip install numpy` ({})",
        String::from_utf8_lossy(&probe.stderr).trim()
    );
}

#[test]
fn the_python_reference_agrees_on_every_output_of_every_tick() {
    require_python();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("daftc-reference");
    std::fs::create_dir_all(&dir).expect("the temp dir can be created");
    let mut failed = Vec::new();
    for case in cases() {
        let path = write_case(&case, &dir);
        let out = Command::new("python3")
            .arg(script())
            .arg(&path)
            .output()
            .expect("python3 starts (it did for the numpy probe)");
        print!("{}", String::from_utf8_lossy(&out.stdout));
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        if !out.status.success() {
            failed.push(format!("{} ({})", case.name, path.display()));
        }
    }
    assert!(
        failed.is_empty(),
        "the Rust follower and the Python reference disagree (or a case misses a branch) in: {}",
        failed.join(", ")
    );
}

/// The helpers above must not drift from the conventions they rely on.
#[test]
fn the_generated_own_state_is_consistent() {
    let eta = [1.0, 2.0, 3.0, 0.1, -0.2, 0.7 + PI];
    let eta_dot = [0.5, -0.3, 0.2, 0.01, 0.02, -0.03];
    let nu = body_velocity(VehicleKind::Auv, &eta, &eta_dot);
    // J(η)ν must give η̇ back (docs/design.md §5.6).
    let (sphi, cphi) = eta[3].sin_cos();
    let (sth, cth) = eta[4].sin_cos();
    let tth = sth / cth;
    let euler_rates = [
        nu[3] + sphi * tth * nu[4] + cphi * tth * nu[5],
        cphi * nu[4] - sphi * nu[5],
        sphi / cth * nu[4] + cphi / cth * nu[5],
    ];
    for i in 0..3 {
        assert!((euler_rates[i] - eta_dot[3 + i]).abs() < 1e-12);
    }
    let speed2: f64 = nu[..3].iter().map(|v| v * v).sum();
    let want2: f64 = eta_dot[..3].iter().map(|v| v * v).sum();
    assert!((speed2 - want2).abs() < 1e-12);
}
