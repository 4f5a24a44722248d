//! What the real vehicles' actuators can give, and how fast that lets them go: the limits
//! derived in `docs/models.md` §8.5 from Fossen's Otter and REMUS 100, and the top speeds they
//! give in Shoal's own models (§8.6; `tests/top_speed.rs` measures them). The plant and the
//! controller keep the paper's fully actuated model: the limits of channels the real vehicles
//! lack (Otter sway; REMUS 100 sway, heave, roll) are small documented stand-ins. And the inverse
//! of the model: what force a prescribed motion needs.

use nalgebra::{SVector, Vector3};
use shoal_protocol::{Dof6, VehicleKind};

use crate::model::{Dynamics, Otter, Remus100, Singularity};

/// The actuators of a real vehicle of one kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealActuators {
    /// Per-channel limit of |τ| in the native layout (N, N·m), docs/models.md §8.5.
    pub tau_max: &'static [f64],
    /// Steady surge speed at the surge limit in still water, m/s (docs/models.md §8.6).
    pub top_speed_mps: f64,
}

/// Otter: both propellers full ahead (surge), 5 % of that in sway (no actuator), one propeller
/// full ahead and one full astern (yaw).
const OTTER: RealActuators = RealActuators {
    tau_max: &[239.4, 12.0, 73.6],
    top_speed_mps: 3.0869,
};

/// REMUS 100: the propeller at 1525 rpm at 2.5 m/s (surge); rudder and stern planes at 15° and
/// 2.5 m/s (sway, heave, pitch, yaw); a stand-in of 5 % of the restoring moment (roll).
const REMUS100: RealActuators = RealActuators {
    tau_max: &[41.2, 5.6, 7.8, 0.3, 6.25, 4.47],
    top_speed_mps: 2.4698,
};

impl RealActuators {
    /// The real vehicle of `kind`.
    pub fn of(kind: VehicleKind) -> Self {
        match kind {
            VehicleKind::Usv => OTTER,
            VehicleKind::Auv => REMUS100,
        }
    }
}

/// The generalized force a vehicle needs to follow a prescribed motion, and the velocity through
/// the water it has on the way: the inverse of the model (docs/models.md §4.3),
/// τ = M(ν̇ − ν̇_c) + C(ν_r)ν_r + D(ν_r)ν_r + g(η) with ν = J⁻¹η̇, ν̇ = J⁻¹(η̈ − J̇ν) and
/// ν_r = ν − ν_c. `eta`, `eta_dot`, `eta_ddot` are native layout (inertial rates), entries past the
/// DOFs ignored; `current_ned_mps` is the constant current. What the feasibility verdict compares
/// with a vehicle's limits before a run.
pub fn required_force(
    kind: VehicleKind,
    buoyancy_ratio: f64,
    eta: &Dof6,
    eta_dot: &Dof6,
    eta_ddot: &Dof6,
    current_ned_mps: [f64; 3],
) -> Result<RequiredForce, Singularity> {
    let v_c = Vector3::from(current_ned_mps);
    match kind {
        VehicleKind::Usv => inverse::<3, _>(&Otter::new(), eta, eta_dot, eta_ddot, &v_c),
        VehicleKind::Auv => {
            inverse::<6, _>(&Remus100::new(buoyancy_ratio), eta, eta_dot, eta_ddot, &v_c)
        }
    }
}

/// What [`required_force`] finds, native layout padded with 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequiredForce {
    /// τ, N and N·m.
    pub tau: Dof6,
    /// ν_r, the body velocity through the water, m/s and rad/s.
    pub nu_r: Dof6,
}

fn inverse<const N: usize, M: Dynamics<N>>(
    model: &M,
    eta: &Dof6,
    eta_dot: &Dof6,
    eta_ddot: &Dof6,
    v_c: &Vector3<f64>,
) -> Result<RequiredForce, Singularity> {
    let native = |x: &Dof6| SVector::<f64, N>::from_fn(|i, _| x[i]);
    let eta = native(eta);
    let j_inv = model.kinematics_inverse(&eta)?;
    let nu = j_inv * native(eta_dot);
    let nu_dot = j_inv * (native(eta_ddot) - model.kinematics_rate_times(&eta, &nu)?);
    let (nu_c, nu_c_dot) = model.current(&eta, &nu, v_c);
    let nu_r = nu - nu_c;
    let tau = model.mass() * (nu_dot - nu_c_dot)
        + model.coriolis(&nu_r)
        + model.damping(&nu_r)
        + model.restoring(&eta);
    let padded = |v: SVector<f64, N>| {
        let mut out = [0.0; 6];
        out[..N].copy_from_slice(v.as_slice());
        out
    };
    Ok(RequiredForce {
        tau: padded(tau),
        nu_r: padded(nu_r),
    })
}
