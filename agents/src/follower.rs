//! A closed-loop follower: what it knows of the leader and its neighbours (docs/design.md §5.5),
//! its formation error in `leader` (eq. 13) or `consensus` mode (§5.8), its DAFTC controller, and
//! its event trigger with the measurement error ξ (eq. 15, §5.11). One tick is §5.4.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use shoal_plant::{Dynamics, Otter, Remus100};
use shoal_protocol::{
    AgentTelemetry, Delivery, Dof6, Hold, LeaderEstimate, StateSample, TELEMETRY_DAFTC,
    TELEMETRY_WAITING, VehicleKind,
};

use crate::controller::{ControlGains, Daftc, Feedforward, FormationError, RbfScales};
use crate::crab::{CrabGuidance, heading_index};
use crate::hold::{Reconstruction, extrapolate_leader, reconstruct};
use crate::reference::wrap_angle;
use crate::trigger::{DynamicTrigger, TriggerRule};
use crate::{AgentError, AgentOutput};

/// Where a follower's reference comes from (docs/design.md §4.6 `control.reference`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ReferenceMode {
    /// Paper eq. 13: track the (extrapolated) leader estimate plus the own offset.
    Leader,
    /// What C = L + B implies: the weighted disagreement with neighbours and the leader.
    Consensus,
}

/// How neighbours enter the consensus-mode error (docs/design.md §4.6 `control.consensus`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ConsensusForm {
    /// Positions only, each neighbour's sample moved along with the receiver's own leader
    /// estimate over the sample's age; the velocity reference and η̈_d from that leader estimate
    /// alone. Nothing that arrives late is fed back as a velocity, so the loop is stable for any
    /// delay (docs/design.md §4.6).
    DelayRobust,
    /// Every neighbour's reconstructed pose and velocity (with the hold its sample names) as
    /// if it were the present state: the formulation before issue 13, kept for comparison; it
    /// feeds neighbours' velocities back a delay late.
    Reconstructed,
}

/// How a follower with actuator limits steers (docs/design.md §4.13 `control.crab`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CrabMode {
    /// Turn the heading reference by the integral line-of-sight crab angle (only with
    /// `tau_max`).
    Ilos,
    /// Hold ψ₀ as a fully actuated vehicle would, whatever the limits.
    None,
}

/// Everything a follower is configured with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerConfig {
    /// Node id (≥ 1).
    pub id: u32,
    /// Tick length, s: the Euler step of every adaptive law and of σ.
    pub dt: f64,
    /// The hull, which fixes the nominal model and the DOFs.
    pub kind: VehicleKind,
    /// h_i, NED offset from the leader, m (δ_i = [h_i; 0]).
    pub offset_ned_m: [f64; 3],
    /// Offsets of every graph node by id (the leader's is 0), for the consensus error; a node
    /// without an entry counts as offset 0.
    pub offsets: Vec<(u32, [f64; 3])>,
    /// Where the reference comes from (`control.reference`).
    pub reference: ReferenceMode,
    /// How neighbours enter in consensus mode (`control.consensus`).
    pub consensus: ConsensusForm,
    /// How a follower with `tau_max` steers (`control.crab`).
    pub crab: CrabMode,
    /// T_nb, s: in consensus mode a neighbour's sample (and b_i's direct leader broadcast) counts
    /// while younger than this.
    pub neighbor_timeout_s: f64,
    /// R, m: in the delay-robust consensus form each term's position disagreement is clipped to
    /// this length (docs/design.md §4.6), so a neighbour far off its slot pulls with at most
    /// K·R m/s of closing speed; below R the term is exact.
    pub consensus_bound_m: f64,
    /// In consensus mode a follower that has been silent this long samples anyway (a heartbeat),
    /// so that neighbours, which drop a sample older than `neighbor_timeout_s`, never take a
    /// quiet neighbour for a dead one, and the leader estimate its samples relay stays young
    /// (docs/design.md §4.6). Ignored in leader mode, where neighbours' samples only relay.
    pub heartbeat_s: f64,
    /// What the control law adds to the network's estimate (`control.feedforward`).
    pub feedforward: Feedforward,
    /// Gains and adaptation settings of the controller.
    pub gains: ControlGains,
    /// e of the nominal model M̂ = (1 + e)·M.
    pub nominal_model_error: f64,
    /// Per-channel command saturation, native layout (a missing entry leaves its channel
    /// unclamped; extra entries are ignored).
    pub tau_max: Option<Vec<f64>>,
    /// When to sample (DETM eq. 16–17, or a baseline).
    pub trigger: TriggerRule,
    /// The hold this follower's samples name, used by its receivers and by its own ξ.
    pub hold: Hold,
    /// Weights of ‖ξ‖², full layout [η (6), η̇ (6)].
    pub trigger_weights: [f64; 12],
}

/// What a follower has heard: the freshest leader estimate (direct or relayed) and the latest
/// sample of every neighbour.
#[derive(Debug, Clone)]
struct Heard {
    own_id: u32,
    /// Latest sample per neighbour id (index = node id).
    neighbours: Vec<Option<StateSample>>,
    leader: LeaderEstimate,
    /// t_sent of the latest sample received directly from the leader (b_i in consensus mode).
    leader_direct_t: Option<f64>,
}

impl Heard {
    fn ingest(&mut self, deliveries: &[Delivery]) {
        for d in deliveries {
            let s = &d.sample;
            if s.leader.is_valid()
                && (!self.leader.is_valid() || s.leader.t_origin > self.leader.t_origin)
            {
                self.leader = s.leader;
            }
            if s.sender == 0 {
                self.leader_direct_t =
                    Some(self.leader_direct_t.map_or(s.t_sent, |t| t.max(s.t_sent)));
                continue;
            }
            let slot = s.sender as usize;
            if slot >= self.neighbours.len() || s.sender == self.own_id {
                continue;
            }
            // By time, not by seq: a restarted agent numbers its samples from 0 again, and by seq
            // its neighbours would ignore it until it passed its old count. Links are FIFO, so
            // t_sent only goes back across a restart.
            if self.neighbours[slot].is_none_or(|h| s.t_sent > h.t_sent) {
                self.neighbours[slot] = Some(*s);
            }
        }
    }
}

/// The follower of one hull with N DOFs around its nominal model M.
struct FollowerCore<const N: usize, M: Dynamics<N>> {
    cfg: FollowerConfig,
    controller: Daftc<N, M>,
    /// The crab guidance of a vehicle with actuator limits (None without `tau_max`).
    crab: Option<CrabGuidance>,
    trigger: DynamicTrigger,
    heard: Heard,
    /// δ per node id (position part; angles of δ are 0).
    offsets: Vec<[f64; 3]>,
    last_sample: Option<StateSample>,
    seq: u64,
}

/// A closed-loop follower agent (the USV or AUV variant of one core).
pub(crate) struct Follower {
    inner: Inner,
}

enum Inner {
    Usv(Box<FollowerCore<3, Otter>>),
    Auv(Box<FollowerCore<6, Remus100>>),
}

fn vec_of<const N: usize>(native: &Dof6) -> SVector<f64, N> {
    SVector::from_fn(|i, _| native[i])
}

fn native_of<const N: usize>(v: &SVector<f64, N>) -> Dof6 {
    let mut out = [0.0; 6];
    out[..N].copy_from_slice(v.as_slice());
    out
}

fn is_angle(full: usize) -> bool {
    full >= 3
}

impl Follower {
    /// A follower in its initial state (docs/design.md §5.3), with the nominal model of its hull.
    pub(crate) fn new(cfg: FollowerConfig) -> Self {
        let scale = 1.0 + cfg.nominal_model_error;
        let inner = match cfg.kind {
            VehicleKind::Usv => {
                let nominal = Otter::new().with_inertia_scale(scale);
                Inner::Usv(Box::new(FollowerCore::new(cfg, nominal, RbfScales::usv())))
            }
            // The controller knows the hull, not a scenario's trim: nominal buoyancy B = W.
            VehicleKind::Auv => {
                let nominal = Remus100::new(1.0).with_inertia_scale(scale);
                Inner::Auv(Box::new(FollowerCore::new(cfg, nominal, RbfScales::auv())))
            }
        };
        Self { inner }
    }

    /// Its node id.
    pub(crate) fn id(&self) -> u32 {
        match &self.inner {
            Inner::Usv(c) => c.cfg.id,
            Inner::Auv(c) => c.cfg.id,
        }
    }

    /// One tick at t_k (docs/design.md §5.4): read the deliveries, compute τ_k, decide whether
    /// to sample. `eta`, `nu` are the vehicle's native state at t_k.
    pub(crate) fn step(
        &mut self,
        k: u64,
        eta: &Dof6,
        nu: &Dof6,
        deliveries: &[Delivery],
    ) -> Result<AgentOutput, AgentError> {
        match &mut self.inner {
            Inner::Usv(c) => c.step(k, eta, nu, deliveries),
            Inner::Auv(c) => c.step(k, eta, nu, deliveries),
        }
    }
}

impl<const N: usize, M: Dynamics<N>> FollowerCore<N, M> {
    fn new(cfg: FollowerConfig, nominal: M, scales: RbfScales<N>) -> Self {
        let tau_max = cfg
            .tau_max
            .as_ref()
            .map(|t| SVector::<f64, N>::from_fn(|i, _| t.get(i).copied().unwrap_or(f64::INFINITY)));
        let max_id = cfg
            .offsets
            .iter()
            .map(|(id, _)| *id)
            .chain([cfg.id])
            .max()
            .unwrap_or(0) as usize;
        let mut offsets = vec![[0.0; 3]; max_id + 1];
        for (id, h) in &cfg.offsets {
            offsets[*id as usize] = *h;
        }
        offsets[cfg.id as usize] = cfg.offset_ned_m;
        Self {
            crab: (tau_max.is_some() && cfg.crab == CrabMode::Ilos)
                .then(|| CrabGuidance::new(cfg.dt)),
            controller: Daftc::new(nominal, cfg.gains, cfg.feedforward, scales, tau_max, cfg.dt),
            trigger: DynamicTrigger::new(cfg.trigger, cfg.dt),
            heard: Heard {
                own_id: cfg.id,
                neighbours: vec![None; max_id + 1],
                leader: LeaderEstimate::NONE,
                leader_direct_t: None,
            },
            offsets,
            last_sample: None,
            seq: 0,
            cfg,
        }
    }

    fn step(
        &mut self,
        k: u64,
        eta: &Dof6,
        nu: &Dof6,
        deliveries: &[Delivery],
    ) -> Result<AgentOutput, AgentError> {
        let id = self.cfg.id;
        let t = shoal_protocol::time::tick_time(k, self.cfg.dt);
        self.heard.ingest(deliveries);

        let eta_n: SVector<f64, N> = vec_of(eta);
        let nu_n: SVector<f64, N> = vec_of(nu);
        let singular = |_| AgentError::Singularity { vehicle: id, t };
        // The nominal model's: J does not depend on the model's parameters, and the controller
        // needs its g(η) and J̇ν.
        let at = self
            .controller
            .nominal()
            .attitude_terms(&eta_n, &nu_n)
            .map_err(singular)?;
        let eta_dot_n = at.j * nu_n;

        let full = self.cfg.kind.full_index();
        let mut eta_full = [0.0; 6];
        let mut eta_dot_full = [0.0; 6];
        for (i, &f) in full.iter().enumerate() {
            eta_full[f] = eta_n[i];
            eta_dot_full[f] = eta_dot_n[i];
        }

        let mut reference = self.formation_error(t, &eta_n, &eta_dot_n);
        if let (Some(err), Some(crab)) = (reference.as_mut(), self.crab.as_mut()) {
            let psi = heading_index::<N>();
            crab.turn(err, psi, eta_n[psi]);
        }
        let (tau, s_norm, z_norm, kind, bhat) = match reference {
            // Until a follower holds any reference it commands τ = 0.
            None => ([0.0; 6], 0.0, 0.0, TELEMETRY_WAITING, [0.0; 6]),
            Some(err) => {
                let out = self.controller.step(&nu_n, &at, &err);
                (
                    native_of(&out.tau),
                    out.s.norm(),
                    out.z.norm(),
                    TELEMETRY_DAFTC,
                    native_of(&out.bhat),
                )
            }
        };
        if tau.iter().any(|x| !x.is_finite()) {
            return Err(AgentError::NonFinite { vehicle: id, t });
        }

        // Trigger (eq. 16): ξ is the gap between the vehicle and what its receivers reconstruct.
        let xi_sq = match &self.last_sample {
            None => f64::INFINITY,
            Some(last) => weighted_gap(
                &self.cfg.trigger_weights,
                full,
                &eta_full,
                &eta_dot_full,
                &reconstruct(last, t),
            ),
        };
        // Eq. 17 reads the compensated error z, not s: the part of s a saturation holds large is
        // not something more samples could reduce, and on ‖s‖² σ would sit at σ_min and the
        // trigger fire every tick (docs/design.md §4.12). Without saturation z = s.
        let mut decision = self.trigger.step(k, xi_sq, z_norm * z_norm);
        if self.cfg.reference == ReferenceMode::Consensus
            && self
                .last_sample
                .is_some_and(|last| t - last.t_sent >= self.cfg.heartbeat_s)
        {
            decision.triggered = true;
        }
        let sample = decision.triggered.then(|| {
            let sample = StateSample {
                sender: id,
                hold: self.cfg.hold as u32,
                seq: self.seq,
                t_sent: t,
                eta: eta_full,
                eta_dot: eta_dot_full,
                leader: self.heard.leader,
            };
            self.seq += 1;
            self.last_sample = Some(sample);
            sample
        });

        Ok(AgentOutput {
            tau,
            sample,
            telemetry: AgentTelemetry {
                kind,
                triggered: decision.triggered as u32,
                sample_seq: sample.map_or(0, |s| s.seq),
                sigma: decision.sigma,
                xi_sq: if xi_sq.is_finite() { xi_sq } else { 0.0 },
                s_norm,
                w_hat_norm: self.controller.w_hat_norm(),
                lambda_hat: native_of(self.controller.lambda_hat()),
                bhat,
            },
        })
    }

    /// e_η, e_v and η̈_d at t (docs/design.md §4.6, §5.8), or None while the follower holds no
    /// reference at all.
    fn formation_error(
        &self,
        t: f64,
        eta: &SVector<f64, N>,
        eta_dot: &SVector<f64, N>,
    ) -> Option<FormationError<N>> {
        let full = self.cfg.kind.full_index();
        let delta_i = self.offsets[self.cfg.id as usize];
        let heard = &self.heard;
        let leader = heard
            .leader
            .is_valid()
            .then(|| extrapolate_leader(&heard.leader, t));
        match self.cfg.reference {
            ReferenceMode::Leader => Some(error_against(&leader?, eta, eta_dot, &delta_i, full)),
            ReferenceMode::Consensus => match self.cfg.consensus {
                ConsensusForm::DelayRobust => {
                    self.delay_robust_error(t, eta, eta_dot, &delta_i, leader.as_ref()?)
                }
                ConsensusForm::Reconstructed => {
                    self.reconstructed_error(t, eta, eta_dot, &delta_i, leader.as_ref())
                }
            },
        }
    }

    /// Consensus on formation errors with delayed neighbours (docs/design.md §5.8): neighbour j's
    /// sample S_j, sent at t_j, is moved along with the receiver's leader estimate L over its
    /// age, ρ_j = S_j.η + η̂₀(t) − η̂₀(t_j), and only its pose enters; e_v and η̈_d come from L.
    /// The own state is never delayed and every neighbour's is, which is the case consensus
    /// holds for any delay (Moreau 2004; Atay 2013).
    fn delay_robust_error(
        &self,
        t: f64,
        eta: &SVector<f64, N>,
        eta_dot: &SVector<f64, N>,
        delta_i: &[f64; 3],
        leader: &Reconstruction,
    ) -> Option<FormationError<N>> {
        let full = self.cfg.kind.full_index();
        let heard = &self.heard;
        let fresh = |sent: f64| t - sent < self.cfg.neighbor_timeout_s;
        let own = error_against(leader, eta, eta_dot, delta_i, full);
        let bound = self.cfg.consensus_bound_m;
        let mut sum: SVector<f64, N> = SVector::zeros();
        let mut weight = 0.0;
        for (j, heard_j) in heard.neighbours.iter().enumerate() {
            let Some(sample) = heard_j else { continue };
            if !fresh(sample.t_sent) {
                continue;
            }
            let then = extrapolate_leader(&heard.leader, sample.t_sent);
            let delta_j = self.offsets.get(j).copied().unwrap_or([0.0; 3]);
            let mut term: SVector<f64, N> = SVector::zeros();
            for (i, &f) in full.iter().enumerate() {
                let rho = sample.eta[f] + (leader.eta[f] - then.eta[f]);
                term[i] = if is_angle(f) {
                    wrap_angle(eta[i] - rho)
                } else {
                    (eta[i] - delta_i[f]) - (rho - delta_j[f])
                };
            }
            sum += clip_position(term, full, bound);
            weight += 1.0;
        }
        let direct = heard.leader_direct_t.is_some_and(fresh);
        if direct || weight == 0.0 {
            sum += clip_position(own.e_eta, full, bound);
            weight += 1.0;
        }
        Some(FormationError {
            e_eta: sum / weight,
            e_v: own.e_v,
            eta_ddot_d: own.eta_ddot_d,
        })
    }

    /// The consensus error before issue 13 (`control.consensus = "reconstructed"`): the
    /// weighted disagreement with every neighbour's reconstruction, pose and velocity, and the
    /// leader (docs/design.md §5.8).
    fn reconstructed_error(
        &self,
        t: f64,
        eta: &SVector<f64, N>,
        eta_dot: &SVector<f64, N>,
        delta_i: &[f64; 3],
        leader: Option<&Reconstruction>,
    ) -> Option<FormationError<N>> {
        let full = self.cfg.kind.full_index();
        let heard = &self.heard;
        let fresh = |sent: f64| t - sent < self.cfg.neighbor_timeout_s;
        let mut sum = FormationError {
            e_eta: SVector::zeros(),
            e_v: SVector::zeros(),
            eta_ddot_d: SVector::zeros(),
        };
        let mut weight = 0.0;
        for (j, heard_j) in heard.neighbours.iter().enumerate() {
            let Some(sample) = heard_j else { continue };
            if !fresh(sample.t_sent) {
                continue;
            }
            // (η_i − δ_i) − (η̂_j − δ_j), in the receiver's own DOFs.
            let r = reconstruct(sample, t);
            let delta_j = self.offsets.get(j).copied().unwrap_or([0.0; 3]);
            for (i, &f) in full.iter().enumerate() {
                if is_angle(f) {
                    sum.e_eta[i] += wrap_angle(eta[i] - r.eta[f]);
                } else {
                    sum.e_eta[i] += (eta[i] - delta_i[f]) - (r.eta[f] - delta_j[f]);
                }
                sum.e_v[i] += eta_dot[i] - r.eta_dot[f];
                sum.eta_ddot_d[i] += r.eta_ddot[f];
            }
            weight += 1.0;
        }
        let direct = heard.leader_direct_t.is_some_and(fresh);
        // Isolated for longer than the timeout: keep tracking the last leader estimate rather
        // than fall back to τ = 0 and let the current carry the vehicle off.
        if (direct || weight == 0.0)
            && let Some(lead) = leader
        {
            let e = error_against(lead, eta, eta_dot, delta_i, full);
            sum.e_eta += e.e_eta;
            sum.e_v += e.e_v;
            sum.eta_ddot_d += e.eta_ddot_d;
            weight += 1.0;
        }
        (weight > 0.0).then(|| FormationError {
            e_eta: sum.e_eta / weight,
            e_v: sum.e_v / weight,
            eta_ddot_d: sum.eta_ddot_d / weight,
        })
    }
}

/// One consensus term with its position part (the DOFs with `f < 3`) shortened to at most
/// `bound` metres, direction kept (Ren 2008, bounded consensus: each term stays odd, monotone in
/// its length and bounded); angles are already bounded by their wrap to ±π.
fn clip_position<const N: usize>(
    mut term: SVector<f64, N>,
    full: &[usize],
    bound: f64,
) -> SVector<f64, N> {
    let len = full
        .iter()
        .enumerate()
        .filter(|&(_, &f)| f < 3)
        .map(|(i, _)| term[i] * term[i])
        .sum::<f64>()
        .sqrt();
    if len > bound {
        let scale = bound / len;
        for (i, &f) in full.iter().enumerate() {
            if f < 3 {
                term[i] *= scale;
            }
        }
    }
    term
}

/// The error against the leader's reconstruction plus the own offset (eq. 13).
fn error_against<const N: usize>(
    lead: &Reconstruction,
    eta: &SVector<f64, N>,
    eta_dot: &SVector<f64, N>,
    delta: &[f64; 3],
    full: &[usize],
) -> FormationError<N> {
    let mut e = FormationError {
        e_eta: SVector::zeros(),
        e_v: SVector::zeros(),
        eta_ddot_d: SVector::zeros(),
    };
    for (i, &f) in full.iter().enumerate() {
        if f < 3 {
            e.e_eta[i] = eta[i] - lead.eta[f] - delta[f];
        } else {
            e.e_eta[i] = wrap_angle(eta[i] - lead.eta[f]);
        }
        e.e_v[i] = eta_dot[i] - lead.eta_dot[f];
        e.eta_ddot_d[i] = lead.eta_ddot[f];
    }
    e
}

/// ‖ξ‖² (eq. 15) with per-component weights: pose gap (angles wrapped) and inertial velocity
/// gap to the reconstruction `r`, over the vehicle's own full indices only.
fn weighted_gap(
    weights: &[f64; 12],
    full: &[usize],
    eta: &Dof6,
    eta_dot: &Dof6,
    r: &Reconstruction,
) -> f64 {
    let mut sum = 0.0;
    for &f in full {
        let d = if is_angle(f) {
            wrap_angle(eta[f] - r.eta[f])
        } else {
            eta[f] - r.eta[f]
        };
        let v = eta_dot[f] - r.eta_dot[f];
        sum += weights[f] * d * d + weights[6 + f] * v * v;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::leader::LeaderAgent;
    use crate::reference::{LeaderPath, LeaderReference};
    use crate::trigger::TriggerRule;
    use shoal_plant::{PlantConfig, PlantCore, PlantVehicle, RealActuators};
    use shoal_protocol::FaultSchedule;

    const DT: f64 = 0.01;

    fn auv(tau_max: Option<Vec<f64>>) -> FollowerConfig {
        let offset = [-10.0, 0.0, 5.0];
        FollowerConfig {
            id: 1,
            dt: DT,
            kind: VehicleKind::Auv,
            offset_ned_m: offset,
            offsets: vec![(0, [0.0; 3]), (1, offset)],
            reference: ReferenceMode::Leader,
            consensus: ConsensusForm::DelayRobust,
            crab: CrabMode::Ilos,
            neighbor_timeout_s: 5.0,
            consensus_bound_m: 5.0,
            heartbeat_s: 2.5,
            feedforward: Feedforward::Nominal,
            gains: ControlGains::PAPER,
            nominal_model_error: 0.0,
            tau_max,
            trigger: TriggerRule::Dynamic {
                alpha: 0.5,
                beta: 1.0,
                gamma: 5.0,
                sigma0: 10.0,
                sigma_min: 0.001,
            },
            hold: Hold::Formation,
            trigger_weights: [1.0; 12],
        }
    }

    /// One follower in closed loop with its plant (the plant saturating at the same limits) and
    /// a leader on a straight line north, every broadcast delivered at once. Starts `behind_m`
    /// behind its slot at `u0`. Returns every tick's output.
    fn closed_loop(
        cfg: FollowerConfig,
        speed_mps: f64,
        behind_m: f64,
        u0: f64,
        ticks: u64,
    ) -> Vec<AgentOutput> {
        let tau_max = cfg.tau_max.as_ref().map(|t| {
            let mut l = [f64::INFINITY; 6];
            l[..t.len()].copy_from_slice(t);
            l
        });
        let h = cfg.offset_ned_m;
        let mut plant = PlantCore::new(PlantConfig {
            dt: DT,
            current_ned_mps: [0.0; 3],
            vehicles: vec![PlantVehicle {
                id: 1,
                kind: cfg.kind,
                buoyancy_ratio: 1.0,
                eta0: [h[0] - behind_m, h[1], h[2], 0.0, 0.0, 0.0],
                nu0: [u0, 0.0, 0.0, 0.0, 0.0, 0.0],
                tau_max,
            }],
            faults: FaultSchedule::default(),
        })
        .expect("plant");
        let path = LeaderPath::Line {
            speed_mps,
            heading_rad: 0.0,
            start_ned_m: [0.0; 3],
        };
        let mut leader = LeaderAgent::new(LeaderReference::new(path), DT, 10);
        let mut follower = Follower::new(cfg);
        let mut out = Vec::new();
        let mut act = [[0.0; 6]];
        for k in 0..ticks {
            let deliveries: Vec<Delivery> = leader
                .step(k)
                .map(|sample| Delivery {
                    to: 1,
                    from: 0,
                    arrival_t: k as f64 * DT,
                    sample,
                })
                .into_iter()
                .collect();
            let state = plant.states()[0];
            let o = follower
                .step(k, &state.eta, &state.nu, &deliveries)
                .expect("finite");
            plant.step(&[o.tau], &mut act).expect("finite");
            out.push(o);
        }
        out
    }

    #[test]
    fn under_saturation_the_trigger_trades_samples_for_error_instead_of_storming() {
        // The leader runs at 3 m/s, beyond the 2.47 m/s a REMUS 100 reaches at its real surge
        // limit: the AUV falls behind at about 0.5 m/s and ‖s‖ grows without bound. On ‖s‖² eq. 17
        // would hold σ at σ_min = 0.001 and the trigger would fire whenever ξ passes 3 cm,
        // about every 0.06 s. On ‖z‖² σ stays near γ/α = 10 and a sample goes out each time the
        // sampled error is ~3 m out of date.
        let real = RealActuators::of(VehicleKind::Auv).tau_max.to_vec();
        let out = closed_loop(auv(Some(real)), 3.0, 0.0, 2.47, 6000);
        let late = &out[1000..];
        let s_min = late
            .iter()
            .map(|o| o.telemetry.s_norm)
            .fold(f64::INFINITY, f64::min);
        assert!(s_min > 1.0, "the AUV keeps up after all: ‖s‖ ≥ {s_min}");
        let sigma_min = late
            .iter()
            .map(|o| o.telemetry.sigma)
            .fold(f64::INFINITY, f64::min);
        let triggers = out.iter().filter(|o| o.sample.is_some()).count();
        assert!(sigma_min > 5.0, "σ fell to {sigma_min}");
        // Measured 23 (the t = 0 sample and one about every 2.7 s); on ‖s‖² it would be one
        // every few ticks. The bound leaves 2 samples for changes of the transient.
        assert!(triggers <= 25, "{triggers} samples in 60 s");
    }

    #[test]
    fn without_limits_a_large_error_still_lowers_the_threshold_as_in_the_paper() {
        // Without tau_max, starting 10 m behind the slot (‖s‖ = 15 m/s): the AUV catches up with
        // kilonewtons, and while ‖s‖ is large eq. 17 drives σ down to its floor, as in the paper.
        let out = closed_loop(auv(None), 3.0, 10.0, 3.0, 500);
        let sigma_min = out
            .iter()
            .map(|o| o.telemetry.sigma)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(sigma_min, 0.001);
    }

    fn consensus_auv() -> FollowerConfig {
        let mut cfg = auv(None);
        cfg.reference = ReferenceMode::Consensus;
        cfg.offsets.push((2, [-10.0, 10.0, 5.0]));
        cfg.trigger = TriggerRule::Static { threshold: 1e9 };
        cfg
    }

    /// A leader broadcast at t (on the line x = 3t, heading north) delivered to node 1.
    fn leader_delivery(t: f64) -> Delivery {
        Delivery {
            to: 1,
            from: 0,
            arrival_t: t,
            sample: StateSample {
                sender: 0,
                hold: Hold::Zoh as u32,
                seq: 0,
                t_sent: t,
                eta: [3.0 * t, 0.0, 0.0, 0.0, 0.0, 0.0],
                eta_dot: [3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                leader: LeaderEstimate {
                    t_origin: t,
                    eta: [3.0 * t, 0.0, 0.0, 0.0, 0.0, 0.0],
                    eta_dot: [3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    eta_ddot: [0.0; 6],
                    valid: 1,
                    _pad: 0,
                },
            },
        }
    }

    #[test]
    fn a_consensus_term_is_shortened_to_the_bound_and_keeps_its_direction() {
        let full = VehicleKind::Auv.full_index();
        let term = SVector::<f64, 6>::from_column_slice(&[30.0, -40.0, 0.0, 0.1, -0.2, 3.0]);
        let clipped = clip_position(term, full, 5.0);
        // ‖(30, −40, 0)‖ = 50 → scale 0.1; the angles are left as they are.
        let want = [3.0, -4.0, 0.0, 0.1, -0.2, 3.0];
        for i in 0..6 {
            assert!((clipped[i] - want[i]).abs() < 1e-12, "{i}: {}", clipped[i]);
        }
        let short = SVector::<f64, 6>::from_column_slice(&[3.0, -4.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            clip_position(short, full, 5.0),
            short,
            "at the bound: exact"
        );
    }

    #[test]
    fn a_neighbour_far_off_its_slot_pulls_with_at_most_the_bound() {
        // The AUV sits on its slot; neighbour 2 reports itself 80 m south of its own slot. The
        // receiver averages its own error (0, with the direct leader link) and the neighbour's
        // clipped 5 m: e_η = +2.5 m north, so the law pulls the AUV south, towards the laggard,
        // by half the bound instead of half of 80 m.
        let cfg = consensus_auv();
        let t = 10.0;
        let mut f = Follower::new(cfg);
        let Inner::Auv(core) = &mut f.inner else {
            unreachable!("an AUV config")
        };
        let mut neighbour = leader_delivery(t).sample;
        neighbour.sender = 2;
        neighbour.eta = [3.0 * t - 10.0 - 80.0, 10.0, 5.0, 0.0, 0.0, 0.0];
        core.heard.ingest(&[
            leader_delivery(t),
            Delivery {
                to: 1,
                from: 2,
                arrival_t: t,
                sample: neighbour,
            },
        ]);
        let eta = SVector::<f64, 6>::from_column_slice(&[3.0 * t - 10.0, 0.0, 5.0, 0.0, 0.0, 0.0]);
        let eta_dot = SVector::<f64, 6>::from_column_slice(&[3.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let e = core
            .formation_error(t, &eta, &eta_dot)
            .expect("a reference");
        assert!((e.e_eta[0] - 2.5).abs() < 1e-9, "north {}", e.e_eta[0]);
        assert!(e.e_eta[1].abs() < 1e-9 && e.e_eta[2].abs() < 1e-9);
        assert!(
            e.e_v.norm() < 1e-9,
            "the velocity reference is the leader's"
        );
    }

    #[test]
    fn in_consensus_mode_a_quiet_follower_sends_a_heartbeat_and_in_leader_mode_it_does_not() {
        // A static threshold of 1e9 never fires: only the t = 0 sample and the heartbeats go out.
        let sent = |cfg: FollowerConfig| {
            let mut f = Follower::new(cfg);
            let (eta, nu) = (
                [-10.0, 0.0, 5.0, 0.0, 0.0, 0.0],
                [3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
            (0..1000u64)
                .filter(|&k| {
                    let t = k as f64 * DT;
                    let d = [leader_delivery(t)];
                    f.step(k, &eta, &nu, &d).expect("finite").sample.is_some()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(sent(consensus_auv()), vec![0, 250, 500, 750]);
        let mut leader_mode = consensus_auv();
        leader_mode.reference = ReferenceMode::Leader;
        assert_eq!(sent(leader_mode), vec![0]);
    }

    #[test]
    fn a_follower_stepped_without_its_state_names_itself() {
        let mut cfg = auv(None);
        cfg.id = 7;
        cfg.offsets = vec![(0, [0.0; 3]), (7, cfg.offset_ned_m)];
        let mut agent = crate::AgentSpec::Follower(Box::new(cfg)).build();
        assert_eq!(
            agent.step(0, None, &[]).err(),
            Some(AgentError::NoState { vehicle: 7 })
        );
    }
}
