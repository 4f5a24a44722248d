//! The top speeds of docs/models.md §8.6, measured in Shoal's own models: one vehicle at its
//! surge limit (docs/models.md §8.5) in still water for 300 s, from rest.

use shoal_plant::{PlantConfig, PlantCore, PlantVehicle, RealActuators};
use shoal_protocol::{FaultSchedule, VehicleKind};

fn steady_surge(kind: VehicleKind) -> f64 {
    let mut plant = PlantCore::new(PlantConfig {
        dt: 0.01,
        current_ned_mps: [0.0; 3],
        vehicles: vec![PlantVehicle {
            id: 1,
            kind,
            buoyancy_ratio: 1.0,
            eta0: [0.0; 6],
            nu0: [0.0; 6],
            tau_max: None,
        }],
        faults: FaultSchedule::default(),
    })
    .expect("valid plant");
    let mut tau = [0.0; 6];
    tau[0] = RealActuators::of(kind).tau_max[0];
    let mut act = [[0.0; 6]];
    let mut last = 0.0;
    for k in 0..30_000 {
        plant.step(&[tau], &mut act).expect("finite");
        let u = plant.states()[0].nu[0];
        if k == 29_000 {
            last = u;
        }
    }
    let u = plant.states()[0].nu[0];
    assert!(
        (u - last).abs() < 1e-6,
        "{kind:?} still accelerating: {last} → {u}"
    );
    u
}

#[test]
fn the_surge_limit_gives_the_documented_top_speed() {
    for kind in [VehicleKind::Usv, VehicleKind::Auv] {
        let u = steady_surge(kind);
        let documented = RealActuators::of(kind).top_speed_mps;
        // The document rounds to 0.1 mm/s.
        assert!(
            (u - documented).abs() < 1e-4,
            "{kind:?}: {u:.5} m/s measured, {documented} m/s documented"
        );
    }
}

#[test]
fn required_force_is_the_inverse_of_the_model() {
    // A turning, sinking, accelerating motion in a current: the force it needs, fed forward
    // through the model, gives back the prescribed acceleration.
    use nalgebra::{SVector, Vector3};
    use shoal_plant::{Dynamics, Otter, Remus100, required_force};
    let v_c = [0.3, -0.1, 0.05];
    let eta = [10.0, -4.0, 20.0, 0.05, -0.1, 0.7];
    let eta_dot = [1.6, 1.1, 0.2, 0.01, -0.02, 0.04];
    let eta_ddot = [0.05, -0.03, 0.01, 0.0, 0.002, -0.004];
    fn check<const N: usize, M: Dynamics<N>>(
        m: &M,
        eta: &[f64],
        eta_dot: &[f64],
        eta_ddot: &[f64],
        tau: &[f64],
        v_c: [f64; 3],
    ) {
        let v = |x: &[f64]| SVector::<f64, N>::from_fn(|i, _| x[i]);
        let eta = v(eta);
        let nu = m.kinematics_inverse(&eta).expect("regular") * v(eta_dot);
        let (_, nu_dot) = m
            .derivative(&eta, &nu, &v(tau), &Vector3::from(v_c))
            .expect("regular");
        let back = m.kinematics(&eta).expect("regular") * nu_dot
            + m.kinematics_rate_times(&eta, &nu).expect("regular");
        assert!((back - v(eta_ddot)).norm() < 1e-9, "{back} vs {eta_ddot:?}");
    }
    let auv = required_force(VehicleKind::Auv, 1.01, &eta, &eta_dot, &eta_ddot, v_c).expect("ok");
    check(
        &Remus100::new(1.01),
        &eta,
        &eta_dot,
        &eta_ddot,
        &auv.tau,
        v_c,
    );
    let pick = |x: &[f64; 6]| [x[0], x[1], x[5], 0.0, 0.0, 0.0];
    let (e, d, dd) = (pick(&eta), pick(&eta_dot), pick(&eta_ddot));
    let usv = required_force(VehicleKind::Usv, 1.0, &e, &d, &dd, v_c).expect("ok");
    check(&Otter::new(), &e, &d, &dd, &usv.tau, v_c);
    assert_eq!(&usv.tau[3..], &[0.0; 3]);
    // In still water on a straight line at constant speed the need is the surge drag alone.
    let line = required_force(
        VehicleKind::Auv,
        1.0,
        &[0.0, 0.0, 20.0, 0.0, 0.0, 0.0],
        &[1.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        &[0.0; 6],
        [0.0; 3],
    )
    .expect("ok");
    let drag = 1.59341467846 * 1.5 + 6.10891016711 * 1.5 * 1.5;
    assert!((line.tau[0] - drag).abs() < 1e-9, "{:?}", line.tau);
    assert!(
        line.tau[1..].iter().all(|t| t.abs() < 1e-12),
        "{:?}",
        line.tau
    );
    assert_eq!(line.nu_r[0], 1.5);
}
