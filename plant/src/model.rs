//! The two vehicle models of `docs/models.md` in Fossen's Euler–Lagrange form (§4):
//!
//! ```text
//! η̇ = J(η) ν
//! M ν̇_r + C(ν_r) ν_r + D(ν_r) ν_r + g(η) = τ,      ν_r = ν − ν_c
//! ```
//!
//! ν is the body velocity over ground; the constant irrotational current enters only through the
//! relative velocity ν_r. Every number is typed in as the page gives it (12 significant digits);
//! the matrices are built from those parameters with the page's formulas (§5.2, §6.2), and the
//! tests check them against the page's printed matrices.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

/// Pitch singularity tolerance (§3): J(η) is treated as singular when |cos θ| < this.
pub(crate) const PITCH_SINGULARITY_EPS: f64 = 1e-9;

/// |cos θ| fell below the singularity tolerance: J(η) is not invertible.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("pitch singularity (theta = {theta} rad)")]
pub struct Singularity {
    /// The pitch angle θ the failing evaluation saw, rad.
    pub theta: f64,
}

/// Everything at one (η, ν) that depends on the attitude and that a controller needs each tick,
/// from one evaluation of the attitude's sines and cosines: each field is, bit for bit, what its
/// own method of [`Dynamics`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTerms<const N: usize> {
    /// J(η) ([`Dynamics::kinematics`]).
    pub j: SMatrix<f64, N, N>,
    /// J(η)⁻¹ ([`Dynamics::kinematics_inverse`]).
    pub j_inv: SMatrix<f64, N, N>,
    /// g(η) ([`Dynamics::restoring`]).
    pub restoring: SVector<f64, N>,
    /// J̇(η, ν)ν ([`Dynamics::kinematics_rate_times`]).
    pub j_dot_nu: SVector<f64, N>,
}

/// Fossen's Euler–Lagrange model of one vehicle with N DOFs (docs/models.md §4), native layout:
/// η, ν and τ have the vehicle's own N entries (docs/models.md §2). The plant integrates it; the
/// controller in `shoal-agents` uses a scaled copy as its nominal model.
pub trait Dynamics<const N: usize> {
    /// Mass matrix M = M_RB + M_A about the CO, kg and kg·m² (docs/models.md §5.2, §6.2).
    fn mass(&self) -> &SMatrix<f64, N, N>;
    /// M⁻¹, computed once when the model is built.
    fn mass_inv(&self) -> &SMatrix<f64, N, N>;
    /// (C_RB(ν_r) + C_A(ν_r)) ν_r, with the AUV's C_A zeroing (docs/models.md §6.4).
    fn coriolis(&self, nu_r: &SVector<f64, N>) -> SVector<f64, N>;
    /// D(ν_r) ν_r, diagonal linear + quadratic (docs/models.md §4.4).
    fn damping(&self, nu_r: &SVector<f64, N>) -> SVector<f64, N>;
    /// Restoring forces g(η) (docs/models.md §3 gvect, §6.3; 0 for the USV).
    fn restoring(&self, eta: &SVector<f64, N>) -> SVector<f64, N>;
    /// J(η), η̇ = J(η) ν (docs/models.md §3); fails at the AUV's pitch singularity.
    fn kinematics(&self, eta: &SVector<f64, N>) -> Result<SMatrix<f64, N, N>, Singularity>;
    /// J(η)⁻¹ in closed form (the controller needs it every tick: G⁻¹ = M̂ J⁻¹).
    fn kinematics_inverse(&self, eta: &SVector<f64, N>) -> Result<SMatrix<f64, N, N>, Singularity>;
    /// J̇(η, ν) ν along the motion η̇ = J(η) ν, analytic (docs/design.md §5.6): the controller's
    /// feed-forward needs η̈ = J ν̇ + J̇ν.
    fn kinematics_rate_times(
        &self,
        eta: &SVector<f64, N>,
        nu: &SVector<f64, N>,
    ) -> Result<SVector<f64, N>, Singularity>;
    /// J, J⁻¹, g and J̇ν at once ([`AttitudeTerms`]): the sines and cosines are the costly part of
    /// each, and the controller needs all four every tick.
    fn attitude_terms(
        &self,
        eta: &SVector<f64, N>,
        nu: &SVector<f64, N>,
    ) -> Result<AttitudeTerms<N>, Singularity>;
    /// Body-frame current ν_c and its derivative ν̇_c along the motion, for the constant
    /// inertial current v_c in {n}, m/s (docs/models.md §4.2).
    fn current(
        &self,
        eta: &SVector<f64, N>,
        nu: &SVector<f64, N>,
        v_c: &Vector3<f64>,
    ) -> (SVector<f64, N>, SVector<f64, N>);
    /// (η̇, ν̇): the right-hand side of docs/models.md §4.3,
    /// ν̇ = ν̇_c + M⁻¹[τ_act − C(ν_r)ν_r − D(ν_r)ν_r − g(η)] and η̇ = J(η)ν with the ground
    /// velocity ν.
    fn derivative(
        &self,
        eta: &SVector<f64, N>,
        nu: &SVector<f64, N>,
        tau_act: &SVector<f64, N>,
        v_c: &Vector3<f64>,
    ) -> Result<(SVector<f64, N>, SVector<f64, N>), Singularity>;
}

// ---------------------------------------------------------------------------------------------
// §3 helpers

/// S(a), so that a × b = S(a) b (§3).
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// H(r) = [[I₃, S(r)ᵀ], [0, I₃]] (§3): M_CO = H(r_g)ᵀ M_CG H(r_g).
fn system_transformation(r: &Vector3<f64>) -> Matrix6<f64> {
    let mut h = Matrix6::identity();
    h.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&skew(r).transpose());
    h
}

/// (M + Mᵀ)/2: m2c uses the symmetric part of M (§3). Applied once at construction.
fn symmetrised<const N: usize>(m: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}

/// M⁻¹ of a constant model matrix. M is SPD by construction (§5.2, §6.2; checked by the tests),
/// so the inverse exists for every parameter set this module builds.
fn spd_inverse<const N: usize>(m: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    m.try_inverse()
        .expect("M = M_RB + M_A is SPD by construction")
}

/// 3-DOF m2c(M, ν) (§3), M already symmetric.
fn m2c3(m: &Matrix3<f64>, nu: &Vector3<f64>) -> Matrix3<f64> {
    let (u, v, r) = (nu[0], nu[1], nu[2]);
    let c02 = -m[(1, 1)] * v - m[(1, 2)] * r;
    let c12 = m[(0, 0)] * u;
    Matrix3::new(0.0, 0.0, c02, 0.0, 0.0, c12, -c02, -c12, 0.0)
}

/// m2c3(M, ν) ν without forming the matrix.
fn m2c3_times(m: &Matrix3<f64>, nu: &Vector3<f64>) -> Vector3<f64> {
    let (u, v, r) = (nu[0], nu[1], nu[2]);
    let a = m[(1, 1)] * v + m[(1, 2)] * r;
    let b = m[(0, 0)] * u;
    Vector3::new(-a * r, b * r, a * u - b * v)
}

/// 6-DOF m2c(M, ν) = [[0, −S(a)], [−S(a), −S(b)]], [a; b] = M ν (§3), M already symmetric.
fn m2c6(m: &Matrix6<f64>, nu: &Vector6<f64>) -> Matrix6<f64> {
    let ab = m * nu;
    let sa = skew(&ab.fixed_rows::<3>(0).into_owned());
    let sb = skew(&ab.fixed_rows::<3>(3).into_owned());
    let mut c = Matrix6::zeros();
    c.fixed_view_mut::<3, 3>(0, 3).copy_from(&-sa);
    c.fixed_view_mut::<3, 3>(3, 0).copy_from(&-sa);
    c.fixed_view_mut::<3, 3>(3, 3).copy_from(&-sb);
    c
}

/// m2c6(M, ν) ν = [ν₂ × a; ν₁ × a + ν₂ × b] without forming the matrix.
fn m2c6_times(m: &Matrix6<f64>, nu: &Vector6<f64>) -> Vector6<f64> {
    let ab = m * nu;
    let a = ab.fixed_rows::<3>(0).into_owned();
    let b = ab.fixed_rows::<3>(3).into_owned();
    let nu1 = nu.fixed_rows::<3>(0).into_owned();
    let nu2 = nu.fixed_rows::<3>(3).into_owned();
    let top = nu2.cross(&a);
    let bottom = nu1.cross(&a) + nu2.cross(&b);
    Vector6::new(top.x, top.y, top.z, bottom.x, bottom.y, bottom.z)
}

/// [D(ν_r) ν_r]_i = d_lin_i ν_r,i + d_quad_i |ν_r,i| ν_r,i (§4).
fn diagonal_damping<const N: usize>(
    d_lin: &SVector<f64, N>,
    d_quad: &SVector<f64, N>,
    nu_r: &SVector<f64, N>,
) -> SVector<f64, N> {
    SVector::<f64, N>::from_fn(|i, _| {
        let x = nu_r[i];
        d_lin[i] * x + d_quad[i] * x.abs() * x
    })
}

/// Sines and cosines of the Euler angles, computed once per right-hand-side evaluation and shared
/// by R, T, g and the current.
#[derive(Debug, Clone, Copy)]
struct Attitude {
    theta: f64,
    sphi: f64,
    cphi: f64,
    sth: f64,
    cth: f64,
    spsi: f64,
    cpsi: f64,
}

impl Attitude {
    fn new(phi: f64, theta: f64, psi: f64) -> Self {
        let (sphi, cphi) = phi.sin_cos();
        let (sth, cth) = theta.sin_cos();
        let (spsi, cpsi) = psi.sin_cos();
        Self {
            theta,
            sphi,
            cphi,
            sth,
            cth,
            spsi,
            cpsi,
        }
    }

    fn of_eta6(eta: &Vector6<f64>) -> Self {
        Self::new(eta[3], eta[4], eta[5])
    }

    /// T(φ, θ) has 1/cos θ entries (§3).
    fn check(&self) -> Result<(), Singularity> {
        if self.cth.abs() < PITCH_SINGULARITY_EPS {
            Err(Singularity { theta: self.theta })
        } else {
            Ok(())
        }
    }

    /// R(φ, θ, ψ), zyx convention (§3).
    fn rotation(&self) -> Matrix3<f64> {
        let Self {
            sphi,
            cphi,
            sth,
            cth,
            spsi,
            cpsi,
            ..
        } = *self;
        Matrix3::new(
            cpsi * cth,
            -spsi * cphi + cpsi * sth * sphi,
            spsi * sphi + cpsi * cphi * sth,
            spsi * cth,
            cpsi * cphi + sphi * sth * spsi,
            -cpsi * sphi + sth * spsi * cphi,
            -sth,
            cth * sphi,
            cth * cphi,
        )
    }

    /// T(φ, θ) (§3); call only after `check`.
    fn euler_rate(&self) -> Matrix3<f64> {
        let Self {
            sphi,
            cphi,
            sth,
            cth,
            ..
        } = *self;
        let tth = sth / cth;
        Matrix3::new(
            1.0,
            sphi * tth,
            cphi * tth,
            0.0,
            cphi,
            -sphi,
            0.0,
            sphi / cth,
            cphi / cth,
        )
    }

    /// J(η) = blkdiag(R, T) (§3) with `rot` = R; call only after `check`.
    fn kinematics(&self, rot: &Matrix3<f64>) -> Matrix6<f64> {
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(rot);
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.euler_rate());
        j
    }

    /// J⁻¹ = blkdiag(Rᵀ, T⁻¹) with T⁻¹ = [[1, 0, −sθ], [0, cφ, cθ sφ], [0, −sφ, cθ cφ]] and
    /// `rot` = R; call only after `check`.
    fn kinematics_inverse(&self, rot: &Matrix3<f64>) -> Matrix6<f64> {
        let Self {
            sphi,
            cphi,
            sth,
            cth,
            ..
        } = *self;
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rot.transpose());
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&Matrix3::new(
            1.0,
            0.0,
            -sth, //
            0.0,
            cphi,
            cth * sphi, //
            0.0,
            -sphi,
            cth * cphi,
        ));
        j
    }

    /// J̇ν = [Ṙ ν₁; Ṫ ν₂] with Ṙ = R S(ω) and Ṫ = ∂T/∂φ φ̇ + ∂T/∂θ θ̇, [φ̇, θ̇, ψ̇] = T ν₂ and
    /// `rot` = R; call only after `check`.
    fn kinematics_rate_times(&self, rot: &Matrix3<f64>, nu: &Vector6<f64>) -> Vector6<f64> {
        let nu1 = Vector3::new(nu[0], nu[1], nu[2]);
        let (p, q, r) = (nu[3], nu[4], nu[5]);
        let omega = Vector3::new(p, q, r);
        let lin = rot * omega.cross(&nu1);
        let Self {
            sphi,
            cphi,
            sth,
            cth,
            ..
        } = *self;
        let tth = sth / cth;
        let sec2 = 1.0 / (cth * cth);
        // θ̇ = q cφ − r sφ; ∂T/∂φ ν₂ = [tθ θ̇, −a, θ̇/cθ], ∂T/∂θ ν₂ = [a/cθ², 0, a sθ/cθ²] with
        // a = q sφ + r cφ.
        let theta_dot = q * cphi - r * sphi;
        let a = q * sphi + r * cphi;
        let phi_dot = p + tth * a;
        Vector6::new(
            lin.x,
            lin.y,
            lin.z,
            phi_dot * tth * theta_dot + theta_dot * a * sec2,
            -phi_dot * a,
            phi_dot * theta_dot / cth + theta_dot * a * sth * sec2,
        )
    }
}

// ---------------------------------------------------------------------------------------------
// §5 Otter USV, 3 DOF

/// Normative Otter parameters, docs/models.md §5.1 (MSS `otter.m`, 2026 revision).
mod otter_params {
    /// m = m_hull 55 + m_payload 25 (kg).
    pub(super) const M: f64 = 80.0;
    /// x_g of the combined CG (m).
    pub(super) const X_G: f64 = 0.153125;
    /// y_g (m).
    pub(super) const Y_G: f64 = 0.0;
    /// I_z about the CO (kg m²).
    pub(super) const I_Z: f64 = 16.0125;
    /// A_11 = −X_u̇ (kg), Söding's formula.
    pub(super) const A_11: f64 = 5.28152100958;
    /// A_22 = −Y_v̇ = 1.5 m_hull (kg).
    pub(super) const A_22: f64 = 82.5;
    /// A_66 = −N_ṙ = 1.7 I_z,CG (kg m²).
    pub(super) const A_66: f64 = 24.032421875;
    /// Linear damping −X_u, −Y_v, −N_r (N s/m, N s/m, N m s).
    pub(super) const D_LIN: [f64; 3] = [77.5544323484, 162.5, 40.044921875];
    /// Quadratic damping −X_|u|u, −Y_|v|v, −N_|r|r (N s²/m², N s²/m², N m s²).
    pub(super) const D_QUAD: [f64; 3] = [0.0, 200.836894198, 450.658442299];
}

/// Otter USV reduced to 3 DOF: η = [x, y, ψ], ν = [u, v, r], τ = [X, Y, N] (docs/models.md §5).
///
/// Simplified relative to the source (docs/models.md §5.3):
/// * Fully actuated: τ = [X, Y, N] is applied directly. The real Otter has two propellers, which
///   give X and N but no Y; Fossen's propeller dynamics, saturation and n|n| thrust are left out.
/// * The cross-flow drag integral, which couples v and r, is replaced by its pure-sway and
///   pure-yaw diagonal terms integrated exactly over the length (Fossen's 21-strip sum
///   over-counts by 5 % in sway and 21 % in yaw).
/// * Heave, roll and pitch (hydrostatics G, payload moment g_0) are dropped: z, φ, θ, w, p, q are
///   frozen at 0 and g(η) = 0.
/// * Inertia follows MSS `otter.m` (2026): inertia about the combined CG, then shifted to the CO
///   (M_66 = 40.0449). `otter.py` double-counts the parallel-axis term and uses A_11 = 5.5 kg.
/// * A vertical component of the current has no effect on this model (z is frozen).
#[derive(Debug, Clone, PartialEq)]
pub struct Otter {
    m_rb: Matrix3<f64>,
    m_a: Matrix3<f64>,
    mass: Matrix3<f64>,
    mass_inv: Matrix3<f64>,
    d_lin: Vector3<f64>,
    d_quad: Vector3<f64>,
}

impl Default for Otter {
    fn default() -> Self {
        Self::new()
    }
}

impl Otter {
    /// The model of docs/models.md §5.1–5.2.
    pub fn new() -> Self {
        use otter_params as p;
        // §5.2: rows and columns (u, v, r) of the 6-DOF M_RB about the CO.
        let m_rb = symmetrised(&Matrix3::new(
            p::M,
            0.0,
            -p::M * p::Y_G,
            0.0,
            p::M,
            p::M * p::X_G,
            -p::M * p::Y_G,
            p::M * p::X_G,
            p::I_Z,
        ));
        let m_a = Matrix3::from_diagonal(&Vector3::new(p::A_11, p::A_22, p::A_66));
        let mass = m_rb + m_a;
        Self {
            m_rb,
            m_a,
            mass,
            mass_inv: spd_inverse(&mass),
            d_lin: Vector3::from(p::D_LIN),
            d_quad: Vector3::from(p::D_QUAD),
        }
    }

    /// Scales M_RB and M_A (so M and both Coriolis matrices) by `factor`; D and g are unchanged.
    /// This is the controller's nominal model M̂ = (1 + e)·M (docs/design.md §5.10). `factor`
    /// must be positive.
    pub fn with_inertia_scale(mut self, factor: f64) -> Self {
        self.m_rb *= factor;
        self.m_a *= factor;
        self.mass = self.m_rb + self.m_a;
        // (f M)⁻¹ = M⁻¹ / f: no second inversion, nothing that can fail.
        self.mass_inv /= factor;
        self
    }

    /// Test model: every damping coefficient 0 (the energy checks of docs/models.md §7).
    pub fn without_damping(mut self) -> Self {
        self.d_lin = Vector3::zeros();
        self.d_quad = Vector3::zeros();
        self
    }

    /// Rigid-body inertia M_RB about the CO, kg and kg·m² (docs/models.md §5.2).
    pub fn rigid_body_mass(&self) -> &Matrix3<f64> {
        &self.m_rb
    }

    /// Added mass M_A = diag(A_11, A_22, A_66), kg and kg·m² (docs/models.md §5.2).
    pub fn added_mass(&self) -> &Matrix3<f64> {
        &self.m_a
    }

    /// C_RB(ν_r) + C_A(ν_r) as a matrix (docs/models.md §5.2): the USV keeps its full C_A,
    /// Munk moment included.
    pub fn coriolis_matrix(&self, nu_r: &Vector3<f64>) -> Matrix3<f64> {
        m2c3(&self.m_rb, nu_r) + m2c3(&self.m_a, nu_r)
    }

    /// §4, 3-DOF: ν_c = [u_c, v_c, 0] with [u_c, v_c] the horizontal current rotated into {b}
    /// (= V_c[cos(β_c − ψ), sin(β_c − ψ)]), ν̇_c = [r v_c, −r u_c, 0].
    fn current_from(
        spsi: f64,
        cpsi: f64,
        r: f64,
        v_c: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let u_c = cpsi * v_c.x + spsi * v_c.y;
        let v_c_b = -spsi * v_c.x + cpsi * v_c.y;
        (
            Vector3::new(u_c, v_c_b, 0.0),
            Vector3::new(r * v_c_b, -r * u_c, 0.0),
        )
    }
}

/// The Otter's J(ψ) from sin ψ, cos ψ: a rotation about z.
fn otter_j(s: f64, c: f64) -> Matrix3<f64> {
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// The Otter's J̇ν from sin ψ, cos ψ.
fn otter_j_dot_nu(s: f64, c: f64, nu: &Vector3<f64>) -> Vector3<f64> {
    let (u, v, r) = (nu[0], nu[1], nu[2]);
    Vector3::new(-r * (u * s + v * c), r * (u * c - v * s), 0.0)
}

impl Dynamics<3> for Otter {
    fn mass(&self) -> &Matrix3<f64> {
        &self.mass
    }

    fn mass_inv(&self) -> &Matrix3<f64> {
        &self.mass_inv
    }

    fn coriolis(&self, nu_r: &Vector3<f64>) -> Vector3<f64> {
        m2c3_times(&self.m_rb, nu_r) + m2c3_times(&self.m_a, nu_r)
    }

    fn damping(&self, nu_r: &Vector3<f64>) -> Vector3<f64> {
        diagonal_damping(&self.d_lin, &self.d_quad, nu_r)
    }

    fn restoring(&self, _eta: &Vector3<f64>) -> Vector3<f64> {
        Vector3::zeros()
    }

    fn kinematics(&self, eta: &Vector3<f64>) -> Result<Matrix3<f64>, Singularity> {
        let (s, c) = eta[2].sin_cos();
        Ok(otter_j(s, c))
    }

    /// J is a rotation about z: J⁻¹ = Jᵀ.
    fn kinematics_inverse(&self, eta: &Vector3<f64>) -> Result<Matrix3<f64>, Singularity> {
        let (s, c) = eta[2].sin_cos();
        Ok(otter_j(s, c).transpose())
    }

    /// J̇ν = R(ψ) S(r) [u, v]: [−r(u sψ + v cψ), r(u cψ − v sψ), 0].
    fn kinematics_rate_times(
        &self,
        eta: &Vector3<f64>,
        nu: &Vector3<f64>,
    ) -> Result<Vector3<f64>, Singularity> {
        let (s, c) = eta[2].sin_cos();
        Ok(otter_j_dot_nu(s, c, nu))
    }

    fn attitude_terms(
        &self,
        eta: &Vector3<f64>,
        nu: &Vector3<f64>,
    ) -> Result<AttitudeTerms<3>, Singularity> {
        let (s, c) = eta[2].sin_cos();
        let j = otter_j(s, c);
        Ok(AttitudeTerms {
            j,
            j_inv: j.transpose(),
            restoring: Vector3::zeros(),
            j_dot_nu: otter_j_dot_nu(s, c, nu),
        })
    }

    fn current(
        &self,
        eta: &Vector3<f64>,
        nu: &Vector3<f64>,
        v_c: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let (s, c) = eta[2].sin_cos();
        Self::current_from(s, c, nu[2], v_c)
    }

    fn derivative(
        &self,
        eta: &Vector3<f64>,
        nu: &Vector3<f64>,
        tau_act: &Vector3<f64>,
        v_c: &Vector3<f64>,
    ) -> Result<(Vector3<f64>, Vector3<f64>), Singularity> {
        let (s, c) = eta[2].sin_cos();
        let (nu_c, nu_c_dot) = Self::current_from(s, c, nu[2], v_c);
        let nu_r = nu - nu_c;
        // g(η) = 0 for the surface vehicle (§5.2).
        let forces = tau_act - self.coriolis(&nu_r) - self.damping(&nu_r);
        let nu_dot = nu_c_dot + self.mass_inv * forces;
        let eta_dot = Vector3::new(c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2]);
        Ok((eta_dot, nu_dot))
    }
}

// ---------------------------------------------------------------------------------------------
// §6 REMUS 100 AUV, 6 DOF

/// Normative REMUS 100 parameters, docs/models.md §6.1 (PythonVehicleSimulator `remus100.py`).
mod remus100_params {
    /// m = (4/3) π ρ a b², a neutrally buoyant spheroid (kg).
    pub(super) const M: f64 = 31.0293849758;
    /// W = m g (N).
    pub(super) const W: f64 = 304.398266613;
    /// CG relative to the CO, 2 cm below it (m).
    pub(super) const R_G: [f64; 3] = [0.0, 0.0, 0.02];
    /// CB at the CO (m).
    pub(super) const R_B: [f64; 3] = [0.0, 0.0, 0.0];
    /// I_x about the CG, (2/5) m b² (kg m²).
    pub(super) const I_X: f64 = 0.112016079763;
    /// I_y about the CG, (1/5) m (a² + b²) (kg m²).
    pub(super) const I_Y: f64 = 4.02776931678;
    /// I_z = I_y about the CG (kg m²).
    pub(super) const I_Z: f64 = 4.02776931678;
    /// Added mass diag(A_11 … A_66): Lamb's k-factors and r44 = 0.3 (kg ×3, kg m² ×3).
    pub(super) const A: [f64; 6] = [
        0.838908593338,
        29.4376366157,
        29.4376366157,
        0.0336048239288,
        3.42621011472,
        3.42621011472,
    ];
    /// Linear damping d_lin,u … d_lin,r (N s/m ×3, N m s ×3).
    pub(super) const D_LIN: [f64; 6] = [
        1.59341467846,
        3.02335107958,
        3.02335107958,
        0.588519364914,
        10.7872672433,
        7.45397943151,
    ];
    /// Quadratic damping d_quad,u … d_quad,r (N s²/m² ×3, N m s² ×3).
    pub(super) const D_QUAD: [f64; 6] = [
        6.10891016711,
        186.788207175,
        186.788207175,
        0.0,
        23.9088905185,
        23.9088905185,
    ];
}

/// REMUS 100 AUV, 6 DOF: η = [x, y, z, φ, θ, ψ], ν = [u, v, w, p, q, r], τ = [X, Y, Z, K, M, N]
/// (docs/models.md §6), with the exact 6-DOF current of docs/models.md §4.2.
///
/// Simplified relative to `remus100.py` (docs/models.md §6.5):
/// * Fully actuated τ ∈ R⁶ is applied directly: no propeller, rudder or stern-plane model, no
///   actuator dynamics or saturation.
/// * The linear damping is constant (Fossen scales D_11, D_22 by exp(−3 U_r); MSS only D_11).
/// * forceLiftDrag is reduced to its α = 0 drag: angle-of-attack lift and induced drag are dropped.
///   The cross-flow integral, which couples v/r and w/q, is reduced to its diagonal terms (exact
///   integrals); heave and pitch get the sway and yaw values by symmetry.
/// * The propeller roll moment is dropped.
/// * Mass is `remus100.py`'s 31.03 kg (MSS scales the hull to 31.9 kg and uses a Re-dependent
///   cross-flow C_D).
/// * The current is the exact ν_c = [Rᵀ v_c; 0] (Fossen's code uses the planar formula).
#[derive(Debug, Clone, PartialEq)]
pub struct Remus100 {
    m_rb: Matrix6<f64>,
    /// diag(M_A).
    a: Vector6<f64>,
    mass: Matrix6<f64>,
    mass_inv: Matrix6<f64>,
    d_lin: Vector6<f64>,
    d_quad: Vector6<f64>,
    weight: f64,
    buoyancy: f64,
    r_g: Vector3<f64>,
    r_b: Vector3<f64>,
}

impl Remus100 {
    /// The model of docs/models.md §6 with B = `buoyancy_ratio`·W (1.0 is the neutrally buoyant
    /// vehicle of `remus100.py`).
    /// The ratio is taken as given; `PlantCore::new` rejects a non-positive or non-finite one.
    pub fn new(buoyancy_ratio: f64) -> Self {
        use remus100_params as p;
        let r_g = Vector3::from(p::R_G);
        // §6.2: M_RB = H(r_g)ᵀ diag(m, m, m, I_x, I_y, I_z) H(r_g), about the CO.
        let m_cg = Matrix6::from_diagonal(&Vector6::new(p::M, p::M, p::M, p::I_X, p::I_Y, p::I_Z));
        let h = system_transformation(&r_g);
        let m_rb = symmetrised(&(h.transpose() * m_cg * h));
        let a = Vector6::from(p::A);
        let mass = m_rb + Matrix6::from_diagonal(&a);
        Self {
            m_rb,
            a,
            mass,
            mass_inv: spd_inverse(&mass),
            d_lin: Vector6::from(p::D_LIN),
            d_quad: Vector6::from(p::D_QUAD),
            weight: p::W,
            buoyancy: buoyancy_ratio * p::W,
            r_g,
            r_b: Vector3::from(p::R_B),
        }
    }

    /// Scales M_RB and M_A (so M and both Coriolis matrices) by `factor`; D and g (W, B) are
    /// unchanged. This is the controller's nominal model M̂ = (1 + e)·M (docs/design.md §5.10).
    /// `factor` must be positive.
    pub fn with_inertia_scale(mut self, factor: f64) -> Self {
        self.m_rb *= factor;
        self.a *= factor;
        self.mass = self.m_rb + Matrix6::from_diagonal(&self.a);
        // (f M)⁻¹ = M⁻¹ / f: no second inversion, nothing that can fail.
        self.mass_inv /= factor;
        self
    }

    /// Test model: every damping coefficient 0 (the energy checks of docs/models.md §7).
    pub fn without_damping(mut self) -> Self {
        self.d_lin = Vector6::zeros();
        self.d_quad = Vector6::zeros();
        self
    }

    /// Test model: W = B = 0, so g(η) = 0 while M (with its r_g coupling) is kept
    /// (docs/models.md §7, "with g = 0").
    pub fn without_restoring(mut self) -> Self {
        self.weight = 0.0;
        self.buoyancy = 0.0;
        self
    }

    /// Weight W = m g, N.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Buoyancy B, N.
    pub fn buoyancy(&self) -> f64 {
        self.buoyancy
    }

    /// r_g, CG relative to the CO (m).
    pub fn r_g(&self) -> &Vector3<f64> {
        &self.r_g
    }

    /// Rigid-body inertia M_RB = H(r_g)ᵀ diag(m, m, m, I_x, I_y, I_z) H(r_g) about the CO,
    /// kg and kg·m² (docs/models.md §6.2).
    pub fn rigid_body_mass(&self) -> &Matrix6<f64> {
        &self.m_rb
    }

    /// M_A = diag(A_11 … A_66) (§6.2).
    fn added_mass(&self) -> Matrix6<f64> {
        Matrix6::from_diagonal(&self.a)
    }

    /// C_A(ν_r) after Fossen's zeroing (docs/models.md §6.4): m2c(M_A, ν_r) with entries (4,0),
    /// (0,4), (4,2), (2,4), (5,0), (0,5), (5,1), (1,5) set to 0, i.e. without the Munk moments in
    /// pitch and yaw ("CA-terms in roll, pitch and yaw can destabilize the model if quadratic
    /// rotational damping is missing").
    pub fn added_mass_coriolis_matrix(&self, nu_r: &Vector6<f64>) -> Matrix6<f64> {
        let mut c = m2c6(&self.added_mass(), nu_r);
        for (i, j) in [
            (4, 0),
            (0, 4),
            (4, 2),
            (2, 4),
            (5, 0),
            (0, 5),
            (5, 1),
            (1, 5),
        ] {
            c[(i, j)] = 0.0;
        }
        c
    }

    /// C_RB(ν_r) + C_A(ν_r) as a matrix (C_RB in full, C_A zeroed per docs/models.md §6.4).
    pub fn coriolis_matrix(&self, nu_r: &Vector6<f64>) -> Matrix6<f64> {
        m2c6(&self.m_rb, nu_r) + self.added_mass_coriolis_matrix(nu_r)
    }

    /// The zeroed C_A(ν_r) ν_r of §6.4, written out for diagonal M_A.
    fn added_mass_coriolis_times(&self, nu: &Vector6<f64>) -> Vector6<f64> {
        let a = &self.a;
        let (v, w, p, q, r) = (nu[1], nu[2], nu[3], nu[4], nu[5]);
        Vector6::new(
            0.0,
            -a[2] * w * p,
            a[1] * v * p,
            (a[2] - a[1]) * v * w + (a[5] - a[4]) * q * r,
            (a[3] - a[5]) * p * r,
            (a[4] - a[3]) * p * q,
        )
    }

    /// gvect(W, B, θ, φ, r_g, r_b) (§3, §6.3).
    fn restoring_from(&self, att: &Attitude) -> Vector6<f64> {
        let (w, b) = (self.weight, self.buoyancy);
        let (rg, rb) = (&self.r_g, &self.r_b);
        let Attitude {
            sphi,
            cphi,
            sth,
            cth,
            ..
        } = *att;
        let xm = rg.x * w - rb.x * b;
        let ym = rg.y * w - rb.y * b;
        let zm = rg.z * w - rb.z * b;
        Vector6::new(
            (w - b) * sth,
            -(w - b) * cth * sphi,
            -(w - b) * cth * cphi,
            -ym * cth * cphi + zm * cth * sphi,
            zm * sth + xm * cth * cphi,
            -xm * cth * sphi - ym * sth,
        )
    }

    /// §4, 6-DOF exact: ν_c = [Rᵀ v_c; 0], ν̇_c = [−ω × v_c^b; 0] (the current does not rotate,
    /// so ω is the same for ν and ν_r).
    fn current_from(
        rot: &Matrix3<f64>,
        nu: &Vector6<f64>,
        v_c: &Vector3<f64>,
    ) -> (Vector6<f64>, Vector6<f64>) {
        let v_b = rot.tr_mul(v_c);
        let omega = Vector3::new(nu[3], nu[4], nu[5]);
        let v_b_dot = v_b.cross(&omega);
        (
            Vector6::new(v_b.x, v_b.y, v_b.z, 0.0, 0.0, 0.0),
            Vector6::new(v_b_dot.x, v_b_dot.y, v_b_dot.z, 0.0, 0.0, 0.0),
        )
    }
}

impl Dynamics<6> for Remus100 {
    fn mass(&self) -> &Matrix6<f64> {
        &self.mass
    }

    fn mass_inv(&self) -> &Matrix6<f64> {
        &self.mass_inv
    }

    fn coriolis(&self, nu_r: &Vector6<f64>) -> Vector6<f64> {
        m2c6_times(&self.m_rb, nu_r) + self.added_mass_coriolis_times(nu_r)
    }

    fn damping(&self, nu_r: &Vector6<f64>) -> Vector6<f64> {
        diagonal_damping(&self.d_lin, &self.d_quad, nu_r)
    }

    fn restoring(&self, eta: &Vector6<f64>) -> Vector6<f64> {
        self.restoring_from(&Attitude::of_eta6(eta))
    }

    fn kinematics(&self, eta: &Vector6<f64>) -> Result<Matrix6<f64>, Singularity> {
        let att = Attitude::of_eta6(eta);
        att.check()?;
        Ok(att.kinematics(&att.rotation()))
    }

    fn kinematics_inverse(&self, eta: &Vector6<f64>) -> Result<Matrix6<f64>, Singularity> {
        let att = Attitude::of_eta6(eta);
        att.check()?;
        Ok(att.kinematics_inverse(&att.rotation()))
    }

    fn kinematics_rate_times(
        &self,
        eta: &Vector6<f64>,
        nu: &Vector6<f64>,
    ) -> Result<Vector6<f64>, Singularity> {
        let att = Attitude::of_eta6(eta);
        att.check()?;
        Ok(att.kinematics_rate_times(&att.rotation(), nu))
    }

    fn attitude_terms(
        &self,
        eta: &Vector6<f64>,
        nu: &Vector6<f64>,
    ) -> Result<AttitudeTerms<6>, Singularity> {
        let att = Attitude::of_eta6(eta);
        att.check()?;
        let rot = att.rotation();
        Ok(AttitudeTerms {
            j: att.kinematics(&rot),
            j_inv: att.kinematics_inverse(&rot),
            restoring: self.restoring_from(&att),
            j_dot_nu: att.kinematics_rate_times(&rot, nu),
        })
    }

    fn current(
        &self,
        eta: &Vector6<f64>,
        nu: &Vector6<f64>,
        v_c: &Vector3<f64>,
    ) -> (Vector6<f64>, Vector6<f64>) {
        Self::current_from(&Attitude::of_eta6(eta).rotation(), nu, v_c)
    }

    fn derivative(
        &self,
        eta: &Vector6<f64>,
        nu: &Vector6<f64>,
        tau_act: &Vector6<f64>,
        v_c: &Vector3<f64>,
    ) -> Result<(Vector6<f64>, Vector6<f64>), Singularity> {
        let att = Attitude::of_eta6(eta);
        att.check()?;
        let rot = att.rotation();
        let (nu_c, nu_c_dot) = Self::current_from(&rot, nu, v_c);
        let nu_r = nu - nu_c;
        let forces =
            tau_act - self.coriolis(&nu_r) - self.damping(&nu_r) - self.restoring_from(&att);
        let nu_dot = nu_c_dot + self.mass_inv * forces;
        let lin = rot * Vector3::new(nu[0], nu[1], nu[2]);
        let ang = att.euler_rate() * Vector3::new(nu[3], nu[4], nu[5]);
        Ok((
            Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z),
            nu_dot,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// REMUS 100 with every parameter the scalar forms below could drop a term of made
    /// non-zero and distinct: r_g and r_b off every axis, W ≠ B, an M_A with no two entries
    /// equal (the real vehicle's symmetric hull zeroes many of those terms).
    fn asymmetric() -> Remus100 {
        let mut m = Remus100::new(1.07);
        m.r_g = Vector3::new(0.011, -0.007, 0.023);
        m.r_b = Vector3::new(-0.013, 0.005, -0.009);
        m.a = Vector6::new(1.1, 2.3, 3.7, 0.19, 4.3, 5.9);
        m
    }

    fn attitudes() -> [[f64; 3]; 4] {
        [
            [0.3, -0.4, 1.2],
            [-0.7, 0.2, -2.5],
            [1.1, 0.9, 0.4],
            [0.0, -1.2, 3.0],
        ]
    }

    /// gvect's expanded form (§3, §6.3) against the vector form it comes from: in {b}, the
    /// weight f_g = Rᵀ [0, 0, W] at r_g and the buoyancy f_b = Rᵀ [0, 0, −B] at r_b give
    /// g(η) = −[f_g + f_b; r_g × f_g + r_b × f_b].
    #[test]
    fn restoring_is_weight_and_buoyancy_at_their_centres() {
        let m = asymmetric();
        for [phi, theta, psi] in attitudes() {
            let eta = Vector6::new(1.0, -2.0, 3.0, phi, theta, psi);
            let rt = Attitude::new(phi, theta, psi).rotation().transpose();
            let f_g = rt * Vector3::new(0.0, 0.0, m.weight);
            let f_b = rt * Vector3::new(0.0, 0.0, -m.buoyancy);
            let force = -(f_g + f_b);
            let moment = -(m.r_g.cross(&f_g) + m.r_b.cross(&f_b));
            let want = Vector6::new(force.x, force.y, force.z, moment.x, moment.y, moment.z);
            let got = m.restoring(&eta);
            assert!(
                (got - want).norm() <= 1e-12 * want.norm(),
                "attitude {:?}: {got} against {want}",
                [phi, theta, psi]
            );
        }
    }

    /// The written-out C_A(ν) ν against the zeroed matrix times ν, with an M_A whose entries
    /// all differ.
    #[test]
    fn added_mass_coriolis_times_is_the_zeroed_matrix_times_nu() {
        let m = asymmetric();
        for nu in [
            Vector6::new(1.5, -0.3, 0.2, 0.1, -0.05, 0.2),
            Vector6::new(-0.4, 0.8, -0.6, -0.3, 0.25, -0.15),
        ] {
            let want = m.added_mass_coriolis_matrix(&nu) * nu;
            let got = m.added_mass_coriolis_times(&nu);
            assert!(
                (got - want).norm() <= 1e-12 * want.norm(),
                "ν = {nu}: {got} against {want}"
            );
        }
    }
}
