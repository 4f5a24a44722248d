//! Wall-clock cost of one RK4 step per vehicle and of one `PlantCore::step` for the paper's
//! 2 USV + 3 AUV fleet. Informative only: `cargo run -p shoal-plant --release --example step_cost`.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{Vector3, Vector6};
use shoal_plant::{Otter, PlantConfig, PlantCore, PlantVehicle, Remus100, rk4_step};
use shoal_protocol::{FaultSchedule, VehicleKind};

const STEPS: u32 = 2_000_000;

fn ns_per(start: Instant, n: u32) -> f64 {
    start.elapsed().as_nanos() as f64 / f64::from(n)
}

fn main() {
    let v_c = Vector3::new(0.3, 0.0, 0.0);

    let otter = Otter::new();
    let (mut eta, mut nu) = (Vector3::new(0.0, 0.0, 0.1), Vector3::new(1.0, 0.1, 0.01));
    let tau = Vector3::new(100.0, 5.0, 10.0);
    let start = Instant::now();
    for _ in 0..STEPS {
        (eta, nu) = rk4_step(black_box(&otter), &eta, &nu, black_box(&tau), &v_c, 0.01).unwrap();
    }
    println!(
        "Otter    RK4 step: {:6.1} ns  (ψ = {:.3})",
        ns_per(start, STEPS),
        eta[2]
    );

    let auv = Remus100::new(1.0);
    let (mut eta, mut nu) = (
        Vector6::new(0.0, 0.0, 20.0, 0.01, 0.02, 0.1),
        Vector6::new(1.0, 0.1, 0.05, 0.01, 0.02, 0.01),
    );
    let tau = Vector6::new(20.0, 1.0, 1.0, 0.1, 0.2, 0.5);
    let start = Instant::now();
    for _ in 0..STEPS {
        (eta, nu) = rk4_step(black_box(&auv), &eta, &nu, black_box(&tau), &v_c, 0.01).unwrap();
    }
    println!(
        "Remus100 RK4 step: {:6.1} ns  (ψ = {:.3})",
        ns_per(start, STEPS),
        eta[5]
    );

    let vehicle = |id, kind| PlantVehicle {
        id,
        kind,
        buoyancy_ratio: 1.0,
        eta0: [0.0; 6],
        nu0: [0.0; 6],
        tau_max: None,
    };
    let mut plant = PlantCore::new(PlantConfig {
        dt: 0.01,
        current_ned_mps: [0.3, 0.0, 0.0],
        vehicles: vec![
            vehicle(1, VehicleKind::Usv),
            vehicle(2, VehicleKind::Usv),
            vehicle(3, VehicleKind::Auv),
            vehicle(4, VehicleKind::Auv),
            vehicle(5, VehicleKind::Auv),
        ],
        faults: FaultSchedule::default(),
    })
    .unwrap();
    let commands = [[50.0, 1.0, 2.0, 0.1, 0.1, 0.1]; 5];
    let mut tau_act = [[0.0; 6]; 5];
    let ticks = 80_000;
    let start = Instant::now();
    for _ in 0..ticks {
        plant.step(black_box(&commands), &mut tau_act).unwrap();
    }
    println!(
        "PlantCore::step, 2 USV + 3 AUV: {:6.1} ns per tick ({} ticks)",
        ns_per(start, ticks),
        plant.tick()
    );
}
