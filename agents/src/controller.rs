//! The distributed adaptive fault-tolerant controller (DAFTC, paper §3.2) as docs/design.md §4.7
//! fixes it and §5.9 states it step by step: sliding surface (eq. 18), RBF network with a
//! constant neuron (eq. 21–23, with Shoal's input Z), control law (eq. 24) with an optional
//! nominal feed-forward, and the adaptive laws for Ŵ (eq. 26) and Λ̂ (eq. 25 corrected, with
//! dead-zone and projection), each one explicit Euler step per tick. With actuator limits the
//! adaptive laws, the robust term and the trigger read the compensated error z = s − ζ of an
//! auxiliary system driven by what the saturation took away (docs/design.md §4.12), so nothing
//! integrates what the actuators could not deliver.

use nalgebra::{Const, DVector, Dyn, OMatrix, SMatrix, SVector};
use serde::{Deserialize, Serialize};
use shoal_plant::{AttitudeTerms, Dynamics};

/// Controller gains and adaptation settings (docs/scenario.md `[control]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlGains {
    /// K of the sliding surface s = e_v + K e_η (eq. 18).
    pub k: f64,
    /// K_s, the linear sliding gain (eq. 24).
    pub k_s: f64,
    /// K_r, the robust gain on tanh(s/ε) (the paper's K_d).
    pub k_r: f64,
    /// ε, the boundary layer of tanh(s/ε).
    pub epsilon: f64,
    /// Γ_W, the adaptation gain of the Ŵ law (eq. 26), scalar.
    pub gamma_w: f64,
    /// σ_W, the leakage of the Ŵ law (eq. 26): keeps Ŵ bounded without persistent excitation.
    pub sigma_w: f64,
    /// γ_λ, the adaptation gain of the Λ̂ law (eq. 25 corrected).
    pub gamma_lambda: f64,
    /// σ_λ, the leakage of the Λ̂ law, towards λ̂ = 1 (a healthy actuator), not 0.
    pub sigma_lambda: f64,
    /// λ_min, the projection floor of λ̂ (Assumption 2 gives λ ≥ λ_min > 0).
    pub lambda_min: f64,
    /// d, the dead-zone of the Λ̂ gradient: it acts only while ‖s‖, ‖e_v‖ and ‖K e_η‖ are all
    /// below d (strictly), because in the sliding phase of a transient ‖s‖ is small while τ is
    /// huge (docs/design.md §5.9 step 7). Outside, only the leakage acts; d = 0 switches the
    /// gradient off.
    pub lambda_deadzone: f64,
    /// m, the number of Gaussian neurons (a constant neuron is added).
    pub rbf_neurons: usize,
    /// b, the Gaussian width.
    pub rbf_width: f64,
}

impl ControlGains {
    /// The paper's values (§4.1(4)) with Shoal's adaptation settings (docs/design.md §4.7).
    pub const PAPER: Self = Self {
        k: 1.5,
        k_s: 10.0,
        k_r: 0.5,
        epsilon: 0.5,
        gamma_w: 5.0,
        sigma_w: 0.01,
        gamma_lambda: 0.8,
        sigma_lambda: 0.01,
        lambda_min: 0.2,
        lambda_deadzone: 0.5,
        rbf_neurons: 20,
        rbf_width: 2.0,
    };
}

/// What the controller adds to the network's estimate (docs/design.md §4.7 `control.feedforward`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Feedforward {
    /// f_ff = 0: the network learns all of f_total (eq. 21), as in the paper.
    None,
    /// f_ff = f̂ − η̈_d + K e_v with the nominal model f̂ (current unknown to the controller).
    Nominal,
}

/// The formation error a follower feeds its controller (eq. 13, or its consensus form), native
/// DOFs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FormationError<const N: usize> {
    /// e_η, m and rad (angles wrapped to (−π, π]).
    pub(crate) e_eta: SVector<f64, N>,
    /// e_v = η̇ − η̇_d, the inertial velocity error, m/s and rad/s.
    pub(crate) e_v: SVector<f64, N>,
    /// η̈_d, the desired inertial acceleration, m/s² and rad/s².
    pub(crate) eta_ddot_d: SVector<f64, N>,
}

/// One tick of control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ControlOutput<const N: usize> {
    /// τ_k after the `tau_max` clamp, held over the tick, N and N·m: what the actuators apply
    /// (before their faults).
    pub(crate) tau: SVector<f64, N>,
    /// The sliding surface s_k (eq. 18).
    pub(crate) s: SVector<f64, N>,
    /// z_k = s_k − ζ_k, the compensated error: s without the part the saturation caused (= s
    /// without `tau_max`).
    pub(crate) z: SVector<f64, N>,
    /// b̂ = G⁻¹ŴΦ, the network's compensation in actuator units (before this tick's update).
    pub(crate) bhat: SVector<f64, N>,
}

/// RBF input scales per native DOF: e_η (10 m / 0.5 rad), e_v (2 m/s / 0.5 rad/s), ν (4, 2, 2 m/s
/// and 0.5 rad/s). The paper's Z of absolute positions (eq. 23) leaves every Gaussian at 0.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RbfScales<const N: usize> {
    /// s_e, divides e_η.
    pub(crate) e_eta: SVector<f64, N>,
    /// s_v, divides e_v.
    pub(crate) e_v: SVector<f64, N>,
    /// s_ν, divides the body velocity ν.
    pub(crate) nu: SVector<f64, N>,
}

impl RbfScales<3> {
    /// A USV: [x, y, ψ] and [u, v, r].
    pub(crate) fn usv() -> Self {
        Self {
            e_eta: SVector::from([10.0, 10.0, 0.5]),
            e_v: SVector::from([2.0, 2.0, 0.5]),
            nu: SVector::from([4.0, 2.0, 0.5]),
        }
    }
}

impl RbfScales<6> {
    /// An AUV: [x, y, z, φ, θ, ψ] and [u, v, w, p, q, r].
    pub(crate) fn auv() -> Self {
        Self {
            e_eta: SVector::from([10.0, 10.0, 10.0, 0.5, 0.5, 0.5]),
            e_v: SVector::from([2.0, 2.0, 2.0, 0.5, 0.5, 0.5]),
            nu: SVector::from([4.0, 2.0, 2.0, 0.5, 0.5, 0.5]),
        }
    }
}

/// The controller of one follower with N DOFs, around a nominal model `M` (M̂ = (1 + e)·M).
#[derive(Debug, Clone)]
pub(crate) struct Daftc<const N: usize, M: Dynamics<N>> {
    nominal: M,
    gains: ControlGains,
    feedforward: Feedforward,
    dt: f64,
    scales: RbfScales<N>,
    tau_max: Option<SVector<f64, N>>,
    /// c_j, evenly spaced on [−1, 1]; neuron j is centred at c_j·𝟙.
    centers: Vec<f64>,
    /// Ŵ, N × (m + 1); column 0 belongs to the constant neuron.
    w_hat: OMatrix<f64, Const<N>, Dyn>,
    /// λ̂, one effectiveness estimate per actuator channel, projected onto [λ_min, 1].
    lambda_hat: SVector<f64, N>,
    /// ζ, the auxiliary system's state (inertial, the units of s): stays 0 while no channel
    /// saturates, and always without `tau_max`.
    zeta: SVector<f64, N>,
    /// Φ(Z), reused every tick.
    phi: DVector<f64>,
}

impl<const N: usize, M: Dynamics<N>> Daftc<N, M> {
    /// A controller in its initial state: Ŵ = 0, λ̂ = 1, centres c_j = −1 + 2j/(m − 1) (c_0 = 0
    /// when m = 1). `tau_max` clamps τ per channel (native layout), `dt` is the Euler step.
    pub(crate) fn new(
        nominal: M,
        gains: ControlGains,
        feedforward: Feedforward,
        scales: RbfScales<N>,
        tau_max: Option<SVector<f64, N>>,
        dt: f64,
    ) -> Self {
        let m = gains.rbf_neurons;
        let centers = (0..m)
            .map(|j| {
                if m == 1 {
                    0.0
                } else {
                    -1.0 + 2.0 * j as f64 / (m - 1) as f64
                }
            })
            .collect();
        Self {
            nominal,
            gains,
            feedforward,
            dt,
            scales,
            tau_max,
            centers,
            w_hat: OMatrix::<f64, Const<N>, Dyn>::zeros(m + 1),
            lambda_hat: SVector::repeat(1.0),
            zeta: SVector::zeros(),
            phi: DVector::zeros(m + 1),
        }
    }

    /// λ̂ after the last step.
    pub(crate) fn lambda_hat(&self) -> &SVector<f64, N> {
        &self.lambda_hat
    }

    /// ‖Ŵ‖_F after the last step.
    pub(crate) fn w_hat_norm(&self) -> f64 {
        self.w_hat.norm()
    }

    /// ζ after the last step.
    #[cfg(test)]
    pub(crate) fn zeta(&self) -> &SVector<f64, N> {
        &self.zeta
    }

    /// Φ(Z) (eq. 22) with Z = [e_η/s_e, e_v/s_v, ν/s_ν] in place of eq. 23's,
    /// φ_j = exp(−‖Z − c_j𝟙‖²/(2b²)), plus φ_0 = 1.
    fn basis(&mut self, err: &FormationError<N>, nu: &SVector<f64, N>) {
        let mut zz = 0.0;
        let mut zsum = 0.0;
        for i in 0..N {
            for z in [
                err.e_eta[i] / self.scales.e_eta[i],
                err.e_v[i] / self.scales.e_v[i],
                nu[i] / self.scales.nu[i],
            ] {
                zz += z * z;
                zsum += z;
            }
        }
        let dim = (3 * N) as f64;
        let two_b2 = 2.0 * self.gains.rbf_width * self.gains.rbf_width;
        self.phi[0] = 1.0;
        for (j, &c) in self.centers.iter().enumerate() {
            // ‖Z − c𝟙‖² expanded so each neuron costs O(1).
            let d2 = (zz - 2.0 * c * zsum + c * c * dim).max(0.0);
            self.phi[j + 1] = (-d2 / two_b2).exp();
        }
    }

    /// The nominal model M̂.
    pub(crate) fn nominal(&self) -> &M {
        &self.nominal
    }

    /// One tick (docs/design.md §5.9): τ_k from eq. 24, then one Euler step of the Ŵ law
    /// (eq. 26), of the Λ̂ law (eq. 25 corrected) and of the auxiliary system. `nu` is the
    /// vehicle's own native body velocity and `at` the nominal model's attitude terms at its
    /// (η, ν) (the caller has them already: it needs J for η̇).
    pub(crate) fn step(
        &mut self,
        nu: &SVector<f64, N>,
        at: &AttitudeTerms<N>,
        err: &FormationError<N>,
    ) -> ControlOutput<N> {
        let (j, j_inv) = (&at.j, &at.j_inv);
        let g = self.gains;
        let m_hat = *self.nominal.mass();

        // Eq. 18.
        let s = err.e_v + err.e_eta * g.k;
        // The compensated error: ζ is what the saturation added to s, so z evolves as the
        // unsaturated loop would (docs/design.md §4.12). ζ = 0 without saturation, and s − 0 is
        // s bit for bit.
        let z = s - self.zeta;

        self.basis(err, nu);
        let w_phi: SVector<f64, N> = &self.w_hat * &self.phi;

        let f_ff = match self.feedforward {
            Feedforward::None => SVector::zeros(),
            Feedforward::Nominal => {
                // f̂ = J M̂⁻¹(−C(ν)ν − D(ν)ν − g(η)) + J̇ν, ground velocity: the controller does
                // not know the current.
                let forces = -self.nominal.coriolis(nu) - self.nominal.damping(nu) - at.restoring;
                let f_hat = j * (self.nominal.mass_inv() * forces) + at.j_dot_nu;
                f_hat - err.eta_ddot_d + err.e_v * g.k
            }
        };

        // Eq. 24: τ = Λ̂⁻¹ G⁻¹ [−ŴΦ − f_ff − K_s s − K_r tanh(z/ε)], G⁻¹ = M̂ J⁻¹. The robust
        // term acts on z: a saturated channel cannot deliver it anyway, and on z it keeps the
        // Lyapunov argument free of cross terms.
        let robust = z.map(|x| (x / g.epsilon).tanh());
        let u = -w_phi - f_ff - s * g.k_s - robust * g.k_r;
        let demand = (m_hat * (j_inv * u)).component_div(&self.lambda_hat);
        let mut tau = demand;
        // ĜΛ̂Δτ with Δτ = sat(τ) − τ: what the saturation took from the demanded ṡ, with the λ̂
        // the demand was computed with.
        let taken = match &self.tau_max {
            None => None,
            Some(limit) => {
                tau = saturate_coupled(
                    &m_hat,
                    self.nominal.mass_inv(),
                    &self.lambda_hat,
                    &demand,
                    limit,
                );
                let delta = tau - demand;
                Some(j * (self.nominal.mass_inv() * delta.component_mul(&self.lambda_hat)))
            }
        };
        let bhat = m_hat * (j_inv * w_phi);

        // Eq. 26 on z: Ŵ̇ = Γ_W (z Φᵀ − σ_W Ŵ).
        let dt = self.dt;
        self.w_hat.scale_mut(1.0 - dt * g.gamma_w * g.sigma_w);
        self.w_hat.ger(dt * g.gamma_w, &z, &self.phi, 1.0);
        // With limits, Ŵ is projected so that the network's compensation, in actuator units, is
        // no larger than the actuators can give: |(Ĝ⁻¹ŴΦ)_i| ≤ tau_max_i for this tick's Φ
        // (docs/design.md §4.12). The correction is the smallest change of Ŵ (Frobenius) that
        // takes the excess off, −Ĝ e Φᵀ/‖Φ‖²; ‖Φ‖ ≥ 1 through the constant neuron.
        if let Some(limit) = &self.tau_max {
            let b_next = m_hat * (j_inv * (&self.w_hat * &self.phi));
            let excess =
                SVector::<f64, N>::from_fn(|i, _| b_next[i] - b_next[i].clamp(-limit[i], limit[i]));
            if excess.iter().any(|&e| e != 0.0) {
                let dy = j * (self.nominal.mass_inv() * excess);
                let phi_sq = self.phi.norm_squared();
                self.w_hat.ger(-1.0 / phi_sq, &dy, &self.phi, 1.0);
            }
        }

        // Λ̂: λ̂̇_k = γ_λ τ_k (Gᵀz)_k − γ_λ σ_λ (λ̂_k − 1) (the law that cancels the cross term of
        // the proof), projected onto [λ_min, 1]; τ is the applied (saturated) command, because
        // the cross term is G(Λ − Λ̂) times what the actuators apply. The gradient scales with
        // τ, so it may only act once the transient is over: a dead-zone on ‖s‖ < d alone is not
        // enough, because in the sliding phase of a transient s is small while e_v ≈ −K e_η
        // and τ are huge (measured: λ̂ fell from 1 to 0.26 in one tick at τ_Y = −36 kN and the
        // run diverged, in 4 of 40 seeds of a single USV and 6 of 20 seeds of the paper
        // scenario). So both parts of s must be inside the dead-zone as well.
        let gts = self.nominal.mass_inv() * (j.transpose() * z);
        let learn = g.lambda_deadzone > s.norm()
            && g.lambda_deadzone > err.e_v.norm()
            && g.lambda_deadzone > (err.e_eta * g.k).norm();
        for i in 0..N {
            let grad = if learn { tau[i] * gts[i] } else { 0.0 };
            let next = self.lambda_hat[i]
                + dt * g.gamma_lambda * (grad - g.sigma_lambda * (self.lambda_hat[i] - 1.0));
            self.lambda_hat[i] = next.clamp(g.lambda_min, 1.0);
        }

        // The auxiliary system ζ̇ = −K_s ζ + ĜΛ̂Δτ (Chen, Ge & Ren 2011), its decay the loop's
        // own K_s so that Δτ cancels from ż exactly.
        if let Some(taken) = taken {
            self.zeta += (taken - self.zeta * g.k_s) * dt;
        }

        ControlOutput { tau, s, z, bhat }
    }
}

/// The applied command for a `demand` beyond the limits, with the channels' coupling through M̂
/// kept (docs/design.md §4.12). Clamping each channel alone keeps, in the channels that are not
/// saturated, the part of their demand that only balances the inertial coupling of a saturated
/// channel's demanded acceleration, an acceleration that never happens: a REMUS 100 whose surge
/// demand was 100× its thrust during a catch-up was commanded a nose-up pitch moment (the CG
/// offset's m z_g coupling) while its pitch loop asked for nose-down, and it surfaced. Here the
/// saturated channels apply their limit and every other channel gets exactly its demanded
/// acceleration: with f = Λ̂τ = M̂a, free channels F and saturated ones S,
/// a_S = M̂_SS⁻¹(f_S − M̂_SF a_F) and f_F = M̂_FF a_F + M̂_FS a_S. Channels join S one at a
/// time, the one furthest beyond its limit (|τ_i|/tau_max_i) first, each recomputed with the
/// ones before it saturated; a demand within the limits comes back unchanged.
fn saturate_coupled<const N: usize>(
    m_hat: &SMatrix<f64, N, N>,
    m_hat_inv: &SMatrix<f64, N, N>,
    lambda_hat: &SVector<f64, N>,
    demand: &SVector<f64, N>,
    limit: &SVector<f64, N>,
) -> SVector<f64, N> {
    let clamped =
        |tau: &SVector<f64, N>| tau.map_with_location(|i, _, x| x.clamp(-limit[i], limit[i]));
    // The free channel furthest beyond its limit, if any.
    let worst = |tau: &SVector<f64, N>, saturated: &[bool; N]| {
        (0..N)
            .filter(|&i| !saturated[i] && tau[i].abs() > limit[i])
            .max_by(|&a, &b| (tau[a].abs() / limit[a]).total_cmp(&(tau[b].abs() / limit[b])))
    };
    let mut saturated = [false; N];
    let Some(first) = worst(demand, &saturated) else {
        return *demand;
    };
    let accel = m_hat_inv * demand.component_mul(lambda_hat);
    let mut tau = *demand;
    let mut next = Some(first);
    while let Some(i) = next {
        saturated[i] = true;
        tau[i] = tau[i].clamp(-limit[i], limit[i]);
        let s_idx: Vec<usize> = (0..N).filter(|&k| saturated[k]).collect();
        let f_idx: Vec<usize> = (0..N).filter(|&k| !saturated[k]).collect();
        if f_idx.is_empty() {
            break;
        }
        let a_f = DVector::from_iterator(f_idx.len(), f_idx.iter().map(|&k| accel[k]));
        let f_s =
            DVector::from_iterator(s_idx.len(), s_idx.iter().map(|&k| tau[k] * lambda_hat[k]));
        let m_ss = m_hat.select_rows(&s_idx).select_columns(&s_idx);
        let m_sf = m_hat.select_rows(&s_idx).select_columns(&f_idx);
        let Some(a_s) = m_ss.lu().solve(&(f_s - &m_sf * &a_f)) else {
            return clamped(demand);
        };
        let f_f = m_hat.select_rows(&f_idx).select_columns(&f_idx) * &a_f
            + m_hat.select_rows(&f_idx).select_columns(&s_idx) * &a_s;
        for (row, &k) in f_idx.iter().enumerate() {
            tau[k] = f_f[row] / lambda_hat[k];
        }
        next = worst(&tau, &saturated);
    }
    tau
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_plant::{Dynamics, Otter};

    fn controller(ff: Feedforward) -> Daftc<3, Otter> {
        Daftc::new(
            Otter::new(),
            ControlGains::PAPER,
            ff,
            RbfScales::usv(),
            None,
            0.01,
        )
    }

    fn step(
        c: &mut Daftc<3, Otter>,
        eta: &SVector<f64, 3>,
        nu: &SVector<f64, 3>,
        err: &FormationError<3>,
    ) -> ControlOutput<3> {
        let at = Otter::new().attitude_terms(eta, nu).expect("regular");
        c.step(nu, &at, err)
    }

    #[test]
    fn zero_error_at_rest_commands_nothing_and_leaves_estimates_alone() {
        let mut c = controller(Feedforward::Nominal);
        let z = SVector::<f64, 3>::zeros();
        let err = FormationError {
            e_eta: z,
            e_v: z,
            eta_ddot_d: z,
        };
        let out = step(&mut c, &z, &z, &err);
        assert_eq!(out.tau, z);
        assert_eq!(c.lambda_hat(), &SVector::<f64, 3>::repeat(1.0));
        assert_eq!(c.w_hat_norm(), 0.0);
    }

    #[test]
    fn behind_the_slot_pushes_forward_and_learns() {
        let mut c = controller(Feedforward::None);
        let z = SVector::<f64, 3>::zeros();
        let err = FormationError {
            e_eta: SVector::from([-1.0, 0.0, 0.0]),
            e_v: z,
            eta_ddot_d: z,
        };
        let out = step(&mut c, &z, &z, &err);
        // s = K e_η = −1.5; u = −K_s s − K_r tanh(s/ε) > 0 in x: forward thrust.
        assert!(out.tau[0] > 0.0);
        assert!(out.tau[1].abs() < 1e-9);
        assert!(c.w_hat_norm() > 0.0);
    }

    fn limited(limit: [f64; 3]) -> Daftc<3, Otter> {
        Daftc::new(
            Otter::new(),
            ControlGains::PAPER,
            Feedforward::None,
            RbfScales::usv(),
            Some(SVector::from(limit)),
            0.01,
        )
    }

    /// The real Otter's limits (docs/models.md §8.5).
    const OTTER: [f64; 3] = [239.4, 12.0, 73.6];

    #[test]
    fn limits_that_never_bind_leave_the_law_bit_for_bit_as_it_was() {
        let mut free = controller(Feedforward::None);
        let mut roomy = limited([1e9; 3]);
        let z = SVector::<f64, 3>::zeros();
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            let err = FormationError {
                e_eta: SVector::from([-2.0 * t.cos(), 0.5 * t.sin(), 0.1]),
                e_v: SVector::from([0.3, -0.1 * t, 0.0]),
                eta_ddot_d: z,
            };
            let eta = SVector::from([t, 0.0, 0.2 * t]);
            let a = step(&mut free, &eta, &z, &err);
            let b = step(&mut roomy, &eta, &z, &err);
            assert_eq!(a, b, "tick {k}");
            assert_eq!(a.z, a.s);
        }
        assert_eq!(roomy.zeta(), &z);
        assert_eq!(free.w_hat_norm(), roomy.w_hat_norm());
    }

    #[test]
    fn a_stalled_saturated_vehicle_does_not_wind_up_the_network() {
        // A vehicle held 10 m behind and 4 m to port of its slot that does not move, whatever it
        // commands: s stays at K e_η, far beyond what 12 N of sway and 239 N of surge can fix.
        // The old law integrated s into Ŵ until the leakage balanced it (b̂ in the tens of kN);
        // with the compensation the network learns only that the applied force does not move the
        // vehicle, so b̂ settles at the size of what the actuators apply.
        let mut c = limited(OTTER);
        let z = SVector::<f64, 3>::zeros();
        let err = FormationError {
            e_eta: SVector::from([-10.0, -4.0, 0.0]),
            e_v: z,
            eta_ddot_d: z,
        };
        let mut worst = [0.0f64; 3];
        let mut last = None;
        for _ in 0..60_000 {
            let out = step(&mut c, &z, &z, &err);
            for (w, b) in worst.iter_mut().zip(&out.bhat) {
                *w = w.max(b.abs());
            }
            last = Some(out);
        }
        let out = last.expect("stepped");
        assert_eq!(
            (out.tau[0], out.tau[1]),
            (OTTER[0], OTTER[1]),
            "still saturated"
        );
        assert!((out.s.norm() - 1.5 * 116f64.sqrt()).abs() < 1e-9);
        for i in 0..3 {
            assert!(
                worst[i] <= 1.05 * OTTER[i],
                "channel {i}: |b̂| reached {} against a limit of {}",
                worst[i],
                OTTER[i]
            );
        }
        assert!(out.z.norm() < 0.05, "‖z‖ = {}", out.z.norm());
    }

    #[test]
    fn a_saturated_channel_leaves_every_other_channel_its_demanded_acceleration() {
        use shoal_plant::Remus100;
        let remus = Remus100::new(1.0);
        let (m, m_inv) = (*remus.mass(), *remus.mass_inv());
        let limit = SVector::<f64, 6>::from([41.2, 5.6, 7.8, 0.3, 6.25, 4.47]);
        let lambda = SVector::<f64, 6>::from([0.9, 1.0, 1.0, 1.0, 0.8, 1.0]);
        // A catch-up: 100 m/s² of surge and 10 m/s² of heave asked for, far beyond the
        // thrusters, and a gentle nose-down pitch.
        let asked = SVector::<f64, 6>::from([100.0, 0.0, -10.0, 0.0, -0.5, 0.2]);
        let demand = (m * asked).component_div(&lambda);
        let accel = |tau: &SVector<f64, 6>| m_inv * tau.component_mul(&lambda);
        let tau = saturate_coupled(&m, &m_inv, &lambda, &demand, &limit);
        assert_eq!((tau[0], tau[2]), (41.2, -7.8), "{tau}");
        for i in [1, 3, 4, 5] {
            assert!(tau[i].abs() <= limit[i], "channel {i}: {tau}");
            let (got, asked) = (accel(&tau)[i], accel(&demand)[i]);
            assert!(
                (got - asked).abs() < 1e-9 * asked.abs().max(1.0),
                "{i}: {got} vs {asked}"
            );
        }
        // Clamping channel by channel keeps the coupling to the surge that never happens: the
        // pitch moment of a channel-wise clamp has the other sign.
        let each = demand.zip_map(&limit, |d, l| d.clamp(-l, l));
        assert!(
            tau[4] < 0.0 && each[4] > 0.0,
            "coupled {tau}, clamped {each}"
        );
        // Within the limits nothing changes.
        let small = SVector::<f64, 6>::from([10.0, 1.0, -2.0, 0.1, 1.0, -1.0]);
        assert_eq!(saturate_coupled(&m, &m_inv, &lambda, &small, &limit), small);
    }

    #[test]
    fn once_the_saturation_ends_zeta_decays_at_the_loops_own_rate() {
        // 300 N on every channel: 30 m off the slot saturates. No network (Γ_W = 0) and no robust
        // term (K_r = 0), so that on the slot at rest the demand is exactly 0 and only ζ moves.
        let mut c = Daftc::new(
            Otter::new(),
            ControlGains {
                gamma_w: 0.0,
                k_r: 0.0,
                ..ControlGains::PAPER
            },
            Feedforward::None,
            RbfScales::usv(),
            Some(SVector::from([300.0; 3])),
            0.01,
        );
        let z = SVector::<f64, 3>::zeros();
        let far = FormationError {
            e_eta: SVector::from([-30.0, -20.0, 0.0]),
            e_v: z,
            eta_ddot_d: z,
        };
        for _ in 0..300 {
            step(&mut c, &z, &z, &far);
        }
        let start = *c.zeta();
        assert!(start.norm() > 1.0, "saturated for 3 s: ζ = {start}");
        // On the slot and at rest: ζ_k+1 = (1 − dt K_s) ζ_k exactly.
        let on_slot = FormationError {
            e_eta: z,
            e_v: z,
            eta_ddot_d: z,
        };
        for n in 1..=100 {
            let out = step(&mut c, &z, &z, &on_slot);
            assert!(
                out.tau.iter().all(|t| t.abs() < 300.0),
                "tick {n} saturated: {}",
                out.tau
            );
            let want = start * 0.9f64.powi(n);
            assert!((c.zeta() - want).norm() <= 1e-12 * start.norm(), "tick {n}");
        }
    }

    #[test]
    fn lambda_gradient_stays_off_in_the_sliding_phase_of_a_transient() {
        let mut c = controller(Feedforward::None);
        let z = SVector::<f64, 3>::zeros();
        // Near the sliding surface (s = −0.3) but 5 m from the slot and closing at 7.2 m/s: the
        // gradient would see a huge τ; it must not act.
        let sliding = FormationError {
            e_eta: SVector::from([-5.0, 0.0, 0.0]),
            e_v: SVector::from([7.2, 0.0, 0.0]),
            eta_ddot_d: z,
        };
        for _ in 0..100 {
            step(&mut c, &z, &z, &sliding);
        }
        assert_eq!(c.lambda_hat(), &SVector::<f64, 3>::repeat(1.0));
    }

    #[test]
    fn lambda_gradient_is_gated_by_the_dead_zone_and_projected() {
        let mut c = controller(Feedforward::None);
        let z = SVector::<f64, 3>::zeros();
        // ‖s‖ = 1.5 > 0.5: only the leakage acts, which keeps λ̂ = 1.
        let far = FormationError {
            e_eta: SVector::from([-1.0, 0.0, 0.0]),
            e_v: z,
            eta_ddot_d: z,
        };
        step(&mut c, &z, &z, &far);
        assert_eq!(c.lambda_hat()[0], 1.0);
        // Inside the dead-zone a lagging vehicle reads as a weak actuator: λ̂ falls, never below λ_min.
        let near = FormationError {
            e_eta: SVector::from([-0.2, 0.0, 0.0]),
            e_v: z,
            eta_ddot_d: z,
        };
        let mut last = 1.0;
        for _ in 0..20000 {
            step(&mut c, &z, &z, &near);
            assert!(c.lambda_hat()[0] <= last + 1e-15);
            last = c.lambda_hat()[0];
        }
        assert!(last < 1.0);
        assert!(last >= ControlGains::PAPER.lambda_min);
    }
}
