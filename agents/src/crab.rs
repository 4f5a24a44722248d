//! Crab guidance for a follower whose actuators are limited (docs/design.md §4.13): the real
//! Otter and REMUS 100 have next to no sway force (docs/models.md §8.4), so a lateral error, a
//! cross current or a turn cannot be answered sideways as the fully actuated law would. The
//! heading reference is turned instead, by the integral line-of-sight (ILOS) angle of Børhaug,
//! Pavlov & Pettersen (2008) and Caharija et al. (2016), so that the surge thrust carries the
//! lateral demand and the vehicle crabs into a current as a real one does. Only followers with
//! `tau_max` use it; without limits the heading tracks ψ₀ as in the paper.

use crate::controller::FormationError;
use crate::reference::wrap_angle;

/// Δ, the lookahead distance of the ILOS law, m: about 2.5 hull lengths of an Otter (2 m), so
/// that the lateral loop (time constant Δ/U ≈ 3 s at 1.7 m/s) stays slower than the heading
/// loop it commands (1/K ≈ 0.7 s).
pub(crate) const LOOKAHEAD_M: f64 = 5.0;

/// κ, the integral gain of the ILOS law, m/s: a quarter of Δ per second, below the vehicles'
/// speed through the water, which keeps the lateral loop damped (ζ ≈ 0.6 at 1.7 m/s).
pub(crate) const INTEGRAL_GAIN_MPS: f64 = 1.25;

/// The ILOS state of one follower: the integral of its cross-track error.
#[derive(Debug, Clone)]
pub(crate) struct CrabGuidance {
    dt: f64,
    /// y_int, s (the integral term is κ·y_int, in m).
    y_int: f64,
}

impl CrabGuidance {
    /// A guidance law with y_int = 0; `dt` is the Euler step.
    pub(crate) fn new(dt: f64) -> Self {
        Self { dt, y_int: 0.0 }
    }

    /// Turn the heading reference of `err` by the crab angle β and advance y_int by one Euler
    /// step. `psi` is the index of ψ among the native DOFs and `heading` the vehicle's ψ. With
    /// ψ_r = ψ − e_ψ the heading the error is taken against, the cross-track error is
    /// y_e = −sin ψ_r e_x + cos ψ_r e_y (positive: starboard of the slot), and
    ///
    /// ```text
    /// a = y_e + κ y_int,   β = −atan(a/Δ),   ẏ_int = Δ y_e / (a² + Δ²)
    /// β̇ = −Δ (ẏ_e + κ ẏ_int) / (a² + Δ²),   ẏ_e = −sin ψ_r e_vx + cos ψ_r e_vy
    /// e_ψ ← wrap(e_ψ − β),   e_vψ ← e_vψ − β̇
    /// ```
    pub(crate) fn turn<const N: usize>(
        &mut self,
        err: &mut FormationError<N>,
        psi: usize,
        heading: f64,
    ) {
        let (d, k) = (LOOKAHEAD_M, INTEGRAL_GAIN_MPS);
        let (s, c) = (heading - err.e_eta[psi]).sin_cos();
        let y_e = -s * err.e_eta[0] + c * err.e_eta[1];
        let y_e_dot = -s * err.e_v[0] + c * err.e_v[1];
        let a = y_e + k * self.y_int;
        let den = a * a + d * d;
        let y_int_dot = d * y_e / den;
        let beta = -(a / d).atan();
        let beta_dot = -d * (y_e_dot + k * y_int_dot) / den;
        err.e_eta[psi] = wrap_angle(err.e_eta[psi] - beta);
        err.e_v[psi] -= beta_dot;
        self.y_int += self.dt * y_int_dot;
    }

    /// κ·y_int, m: the part of the crab angle the integral holds.
    #[cfg(test)]
    pub(crate) fn integral_m(&self) -> f64 {
        INTEGRAL_GAIN_MPS * self.y_int
    }
}

/// The native index of ψ: 2 for a USV, 5 for an AUV.
pub(crate) fn heading_index<const N: usize>() -> usize {
    N - 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SVector;

    fn err(e_x: f64, e_y: f64) -> FormationError<3> {
        FormationError {
            e_eta: SVector::from([e_x, e_y, 0.0]),
            e_v: SVector::zeros(),
            eta_ddot_d: SVector::zeros(),
        }
    }

    #[test]
    fn a_vehicle_to_port_of_its_slot_turns_to_starboard() {
        let mut g = CrabGuidance::new(0.01);
        // Heading north (ψ = 0), 2 m west of the slot: to port; β = atan(2/5) to starboard.
        let mut e = err(0.0, -2.0);
        g.turn(&mut e, 2, 0.0);
        assert!((e.e_eta[2] + (2.0f64 / 5.0).atan()).abs() < 1e-12);
        // Heading east (ψ = π/2), 2 m south of the slot: to starboard; turn to port.
        let mut e = err(-2.0, 0.0);
        e.e_eta[2] = 0.0;
        let mut g = CrabGuidance::new(0.01);
        g.turn(&mut e, 2, std::f64::consts::FRAC_PI_2);
        assert!((e.e_eta[2] - (2.0f64 / 5.0).atan()).abs() < 1e-12);
        // On the slot nothing turns.
        let mut e = err(0.0, 0.0);
        CrabGuidance::new(0.01).turn(&mut e, 2, 0.3);
        assert_eq!(e.e_eta[2], 0.0);
    }

    #[test]
    fn a_steady_drift_builds_the_crab_angle_into_the_integral() {
        // A cross-track error held at 0.1 m to port: the integral grows until it alone holds the
        // angle, as it must to hold a crab against a current once the error is gone.
        let mut g = CrabGuidance::new(0.01);
        for _ in 0..10_000 {
            let mut e = err(0.0, -0.1);
            g.turn(&mut e, 2, 0.0);
        }
        // 100 s at ẏ_int ≈ y_e/Δ = −0.02 /s: κ y_int ≈ −2.5 m.
        assert!(g.integral_m() < -2.0, "{}", g.integral_m());
        let mut e = err(0.0, 0.0);
        g.turn(&mut e, 2, 0.0);
        assert!(
            e.e_eta[2] < -0.3,
            "the crab survives the error: {}",
            e.e_eta[2]
        );
    }
}
