//! Vehicle models (stub signatures).
use nalgebra::{SMatrix, SVector, Vector3};

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ModelKind {
    Otter,
    Remus100,
}

/// |cos θ| fell below the singularity tolerance: J(η) is not invertible.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("pitch singularity (theta = {theta} rad)")]
pub struct Singularity {
    pub theta: f64,
}

/// Fossen's Euler–Lagrange model of one vehicle with N DOFs (vehicle-models.md §4).
pub trait Dynamics<const N: usize> {
    /// M = M_RB + M_A.
    fn mass(&self) -> &SMatrix<f64, N, N>;
    /// M⁻¹, precomputed.
    fn mass_inv(&self) -> &SMatrix<f64, N, N>;
    /// (C_RB(ν_r) + C_A(ν_r)) ν_r.
    fn coriolis(&self, nu_r: &SVector<f64, N>) -> SVector<f64, N>;
    /// D(ν_r) ν_r.
    fn damping(&self, nu_r: &SVector<f64, N>) -> SVector<f64, N>;
    /// g(η).
    fn restoring(&self, eta: &SVector<f64, N>) -> SVector<f64, N>;
    /// J(η).
    fn kinematics(&self, eta: &SVector<f64, N>) -> Result<SMatrix<f64, N, N>, Singularity>;
    /// J̇(η, ν) ν.
    fn kinematics_rate_times(
        &self,
        eta: &SVector<f64, N>,
        nu: &SVector<f64, N>,
    ) -> Result<SVector<f64, N>, Singularity>;
    /// Body-frame current ν_c and ν̇_c for the inertial current v_c (vehicle-models.md §4).
    fn current(
        &self,
        eta: &SVector<f64, N>,
        nu: &SVector<f64, N>,
        v_c: &Vector3<f64>,
    ) -> (SVector<f64, N>, SVector<f64, N>);
}

#[derive(Debug, Clone)]
pub struct Otter;
#[derive(Debug, Clone)]
pub struct Remus100;
