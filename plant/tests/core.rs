//! `PlantCore`: configuration checks, stepping, actuator faults at the right ticks, errors.

use nalgebra::{Vector3, Vector6};
use shoal_plant::{Otter, PlantConfig, PlantCore, PlantError, PlantVehicle, Remus100, rk4_step};
use shoal_protocol::time::{first_tick_at_or_after, tick_time};
use shoal_protocol::{
    Dof6, FaultAction, FaultQuantity, FaultSchedule, ScheduledFault, VehicleKind,
};

const DT: f64 = 0.01;

fn usv(id: u32) -> PlantVehicle {
    PlantVehicle {
        id,
        kind: VehicleKind::Usv,
        buoyancy_ratio: 1.0,
        eta0: [1.0, 2.0, 0.3, 0.0, 0.0, 0.0],
        nu0: [0.5, 0.1, 0.02, 0.0, 0.0, 0.0],
        tau_max: None,
    }
}

fn auv(id: u32) -> PlantVehicle {
    PlantVehicle {
        id,
        kind: VehicleKind::Auv,
        buoyancy_ratio: 1.0,
        eta0: [-3.0, 4.0, 20.0, 0.05, -0.04, 1.2],
        nu0: [1.0, 0.1, -0.05, 0.02, 0.01, -0.03],
        tau_max: None,
    }
}

fn config(vehicles: Vec<PlantVehicle>, faults: Vec<ScheduledFault>) -> PlantConfig {
    PlantConfig {
        dt: DT,
        current_ned_mps: [0.3, 0.0, 0.0],
        vehicles,
        faults: FaultSchedule { faults },
    }
}

/// A fault scheduled the way the orchestrator does it: first ticks with t_k ≥ at_s / until_s.
fn scheduled(index: usize, at_s: f64, until_s: Option<f64>, action: FaultAction) -> ScheduledFault {
    ScheduledFault {
        index,
        at_s,
        until_s,
        start_tick: first_tick_at_or_after(at_s, DT),
        end_tick: until_s.map(|u| first_tick_at_or_after(u, DT)),
        action,
    }
}

/// Steps the plant `n` ticks with constant commands and returns τ_act of every tick.
fn drive(plant: &mut PlantCore, commands: &[Dof6], n: usize) -> Vec<Vec<Dof6>> {
    let mut out = Vec::new();
    let mut tau_act = vec![[0.0; 6]; commands.len()];
    for _ in 0..n {
        plant.step(commands, &mut tau_act).unwrap();
        out.push(tau_act.clone());
    }
    out
}

#[test]
fn initial_states_and_layout() {
    let plant = PlantCore::new(config(vec![usv(1), auv(3)], vec![])).unwrap();
    assert_eq!(plant.tick(), 0);
    let s = plant.states();
    assert_eq!((s[0].id, s[0].dof, s[1].id, s[1].dof), (1, 3, 3, 6));
    assert_eq!(s[0].eta, usv(1).eta0);
    assert_eq!(s[1].nu, auv(3).nu0);
}

#[test]
fn step_is_one_rk4_step_per_vehicle_with_the_current() {
    let mut plant = PlantCore::new(config(vec![usv(1), auv(3)], vec![])).unwrap();
    let commands = [
        [80.0, 5.0, -2.0, 99.0, 99.0, 99.0],
        [15.0, -1.0, 2.0, 0.1, -0.2, 0.3],
    ];
    let mut tau_act = [[0.0; 6]; 2];
    plant.step(&commands, &mut tau_act).unwrap();
    assert_eq!(plant.tick(), 1);
    // Entries past a USV's 3 DOFs are ignored; without faults τ_act = τ.
    assert_eq!(tau_act[0], [80.0, 5.0, -2.0, 0.0, 0.0, 0.0]);
    assert_eq!(tau_act[1], commands[1]);

    let v_c = Vector3::new(0.3, 0.0, 0.0);
    let (u, a) = (usv(1), auv(3));
    let (eta, nu) = rk4_step(
        &Otter::new(),
        &Vector3::from_column_slice(&u.eta0[..3]),
        &Vector3::from_column_slice(&u.nu0[..3]),
        &Vector3::new(80.0, 5.0, -2.0),
        &v_c,
        DT,
    )
    .unwrap();
    assert_eq!(&plant.states()[0].eta[..3], eta.as_slice());
    assert_eq!(&plant.states()[0].nu[..3], nu.as_slice());
    assert_eq!(&plant.states()[0].eta[3..], &[0.0; 3]);
    let (eta, nu) = rk4_step(
        &Remus100::new(1.0),
        &Vector6::from(a.eta0),
        &Vector6::from(a.nu0),
        &Vector6::from(commands[1]),
        &v_c,
        DT,
    )
    .unwrap();
    assert_eq!(plant.states()[1].eta, <[f64; 6]>::from(eta));
    assert_eq!(plant.states()[1].nu, <[f64; 6]>::from(nu));
}

#[test]
fn same_inputs_same_trajectory_bit_for_bit() {
    let cfg = config(vec![usv(1), usv(2), auv(3), auv(4), auv(5)], vec![]);
    let mut a = PlantCore::new(cfg.clone()).unwrap();
    let mut b = PlantCore::new(cfg).unwrap();
    let commands = [[50.0, 1.0, 2.0, 0.0, 0.0, 0.0]; 5];
    drive(&mut a, &commands, 500);
    drive(&mut b, &commands, 500);
    assert_eq!(a.states(), b.states());
    assert_eq!(a.tick(), 500);
}

#[test]
fn configuration_errors() {
    let bad = |cfg: PlantConfig| matches!(PlantCore::new(cfg), Err(PlantError::Config(_)));
    assert!(bad(config(vec![usv(1), usv(1)], vec![])), "duplicate id");
    let mut c = config(vec![usv(1)], vec![]);
    c.dt = 0.0;
    assert!(bad(c), "dt = 0");
    let mut c = config(vec![usv(1)], vec![]);
    c.current_ned_mps[1] = f64::NAN;
    assert!(bad(c), "non-finite current");
    let mut v = usv(1);
    v.eta0[4] = 0.1;
    assert!(bad(config(vec![v], vec![])), "USV state past its 3 DOFs");
    let mut v = auv(3);
    v.nu0[2] = f64::INFINITY;
    assert!(bad(config(vec![v], vec![])), "non-finite initial state");
    let mut v = auv(3);
    v.buoyancy_ratio = 0.0;
    assert!(bad(config(vec![v], vec![])), "buoyancy ratio 0");
    let mut v = auv(3);
    v.eta0[4] = std::f64::consts::FRAC_PI_2;
    assert!(
        bad(config(vec![v], vec![])),
        "initial pitch at the singularity"
    );
    for limit in [0.0, -5.0, f64::NAN] {
        let mut v = usv(1);
        v.tau_max = Some([240.0, limit, 74.0, 0.0, 0.0, 0.0]);
        assert!(bad(config(vec![v], vec![])), "tau_max entry {limit}");
    }
    let mut v = usv(1);
    // Past the DOFs nothing is read; infinity leaves a channel without a limit.
    v.tau_max = Some([240.0, f64::INFINITY, 74.0, 0.0, -1.0, f64::NAN]);
    assert!(PlantCore::new(config(vec![v], vec![])).is_ok());
    let yaw_on_usv_index_5 = FaultAction::Bias {
        vehicle: 1,
        actuator: 5,
        value: 1.0,
    };
    assert!(bad(config(
        vec![usv(1)],
        vec![scheduled(0, 1.0, None, yaw_on_usv_index_5)]
    )));
    let unknown = FaultAction::Bias {
        vehicle: 7,
        actuator: 0,
        value: 1.0,
    };
    assert!(bad(config(
        vec![usv(1)],
        vec![scheduled(0, 1.0, None, unknown)]
    )));
    // Link and agent faults are not the plant's business, whatever they target.
    let others = vec![
        scheduled(0, 1.0, None, FaultAction::LinkDown { from: 0, to: 9 }),
        scheduled(1, 1.0, None, FaultAction::AgentCrash { vehicle: 9 }),
    ];
    assert!(PlantCore::new(config(vec![usv(1)], others)).is_ok());

    let mut plant = PlantCore::new(config(vec![usv(1), auv(3)], vec![])).unwrap();
    let mut tau_act = [[0.0; 6]; 2];
    assert!(matches!(
        plant.step(&[[0.0; 6]], &mut tau_act),
        Err(PlantError::Config(_))
    ));
    assert!(matches!(
        plant.step(&[[0.0; 6]; 2], &mut tau_act[..1]),
        Err(PlantError::Config(_))
    ));
    assert_eq!(plant.tick(), 0);
}

#[test]
fn effectiveness_and_bias_at_the_right_ticks() {
    // The paper scenario's faults, on a short clock: USV 2 surge λ = 0.75 from t = 0.3; AUV 4 yaw bias +5 from
    // t = 0.505 (first tick t_k ≥ 0.505 is k = 51) until 0.7.
    let faults = vec![
        scheduled(
            0,
            0.3,
            None,
            FaultAction::Effectiveness {
                vehicle: 2,
                actuator: 0,
                value: 0.75,
            },
        ),
        scheduled(
            1,
            0.505,
            Some(0.7),
            FaultAction::Bias {
                vehicle: 4,
                actuator: 5,
                value: 5.0,
            },
        ),
    ];
    let mut plant = PlantCore::new(config(vec![usv(1), usv(2), auv(4)], faults)).unwrap();
    let commands = [
        [100.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [100.0, 1.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 2.0],
    ];
    let log = drive(&mut plant, &commands, 100);
    for (k, t) in log.iter().enumerate() {
        assert_eq!(t[0][0], 100.0, "USV 1 is healthy");
        let want_surge = if k >= 30 { 75.0 } else { 100.0 };
        assert_eq!(t[1][0], want_surge, "USV 2 surge at tick {k}");
        assert_eq!(&t[1][1..3], &[1.0, 1.0]);
        let want_yaw = if (51..70).contains(&k) { 7.0 } else { 2.0 };
        assert_eq!(t[2][5], want_yaw, "AUV 4 yaw at tick {k}");
    }
}

#[test]
fn the_plant_saturates_any_command_before_the_faults_act() {
    // An external agent may send anything: the plant gives at most tau_max per channel, and an
    // effectiveness fault scales what the saturated actuator gives; a bias adds on top.
    let faults = vec![
        scheduled(
            0,
            0.0,
            None,
            FaultAction::Effectiveness {
                vehicle: 1,
                actuator: 0,
                value: 0.75,
            },
        ),
        scheduled(
            1,
            0.0,
            None,
            FaultAction::Bias {
                vehicle: 3,
                actuator: 5,
                value: 5.0,
            },
        ),
    ];
    let mut limited_usv = usv(1);
    limited_usv.tau_max = Some([239.4, 12.0, 73.6, 0.0, 0.0, 0.0]);
    let mut limited_auv = auv(3);
    limited_auv.tau_max = Some([41.2, 5.6, 7.8, 0.3, 6.25, 4.47]);
    let mut plant = PlantCore::new(config(vec![limited_usv, usv(2), limited_auv], faults)).unwrap();
    let commands = [
        [46_000.0, -14_000.0, 10.0, 0.0, 0.0, 0.0],
        [46_000.0, -14_000.0, 10.0, 0.0, 0.0, 0.0],
        [-100.0, 3.0, 8.0, -0.5, 6.25, -10.0],
    ];
    let log = drive(&mut plant, &commands, 3);
    for t in &log {
        assert_eq!(&t[0][..3], &[0.75 * 239.4, -12.0, 10.0]);
        assert_eq!(
            &t[1][..3],
            &[46_000.0, -14_000.0, 10.0],
            "no limit, no clamp"
        );
        assert_eq!(t[2], [-41.2, 3.0, 7.8, -0.3, 6.25, -4.47 + 5.0]);
    }
}

#[test]
fn stuck_ramp_and_intermittent_through_the_core() {
    let faults = vec![
        scheduled(
            0,
            0.1,
            Some(0.2),
            FaultAction::Stuck {
                vehicle: 1,
                actuator: 1,
                value: -3.0,
            },
        ),
        scheduled(
            1,
            0.0,
            None,
            FaultAction::Bias {
                vehicle: 1,
                actuator: 1,
                value: 0.5,
            },
        ),
        scheduled(
            2,
            0.2,
            Some(0.6),
            FaultAction::Ramp {
                vehicle: 3,
                actuator: 0,
                of: FaultQuantity::Effectiveness,
                value: 0.2,
            },
        ),
        scheduled(
            3,
            0.5,
            Some(0.9),
            FaultAction::Intermittent {
                vehicle: 3,
                actuator: 4,
                of: FaultQuantity::Bias,
                value: -1.0,
                duty: 0.25,
                period_s: 0.2,
            },
        ),
    ];
    let mut plant = PlantCore::new(config(vec![usv(1), auv(3)], faults)).unwrap();
    let commands = [
        [0.0, 10.0, 0.0, 0.0, 0.0, 0.0],
        [10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    let log = drive(&mut plant, &commands, 120);
    for (k, t) in log.iter().enumerate() {
        let sway = if (10..20).contains(&k) { -3.0 } else { 10.5 };
        assert_eq!(t[0][1], sway, "USV sway at tick {k}");
        // λ from 1 at tick 20 to 0.2 at tick 60, held after.
        let lambda = if k < 20 {
            1.0
        } else if k >= 60 {
            0.2
        } else {
            1.0 - 0.8 * (k - 20) as f64 / 40.0
        };
        assert!(
            (t[1][0] - 10.0 * lambda).abs() < 1e-12,
            "AUV surge at tick {k}: {}",
            t[1][0]
        );
        // 0.2 s period, 25 % duty: on for 5 ticks of every 20, from tick 50 to 89.
        let on = (50..90).contains(&k) && (k - 50) % 20 < 5;
        assert_eq!(
            t[1][4],
            if on { -1.0 } else { 0.0 },
            "AUV pitch at tick {k}"
        );
    }
}

#[test]
fn live_faults_take_effect_at_their_start_tick() {
    let mut plant = PlantCore::new(config(vec![usv(1)], vec![])).unwrap();
    let commands = [[10.0, 0.0, 0.0, 0.0, 0.0, 0.0]];
    drive(&mut plant, &commands, 10);
    plant
        .try_add_fault(scheduled(
            0,
            0.15,
            None,
            FaultAction::Effectiveness {
                vehicle: 1,
                actuator: 0,
                value: 0.5,
            },
        ))
        .unwrap();
    // Not the plant's: ignored.
    plant
        .try_add_fault(scheduled(
            1,
            0.12,
            None,
            FaultAction::LinkDown { from: 1, to: 2 },
        ))
        .unwrap();
    let bad = scheduled(
        2,
        0.12,
        None,
        FaultAction::Bias {
            vehicle: 1,
            actuator: 4,
            value: 1.0,
        },
    );
    assert!(matches!(
        plant.try_add_fault(bad),
        Err(PlantError::Config(_))
    ));
    let log = drive(&mut plant, &commands, 10);
    for (i, t) in log.iter().enumerate() {
        let k = 10 + i;
        assert_eq!(t[0][0], if k >= 15 { 5.0 } else { 10.0 }, "tick {k}");
        assert_eq!(t[0][1], 0.0);
    }
}

#[test]
fn pitch_singularity_mid_step_is_an_error_and_keeps_the_state() {
    // θ̇ = q = 1 rad/s puts RK4's second stage exactly on θ = 90°.
    let mut v = auv(3);
    v.eta0 = [
        0.0,
        0.0,
        10.0,
        0.0,
        std::f64::consts::FRAC_PI_2 - 0.5 * DT,
        0.0,
    ];
    v.nu0 = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let mut plant = PlantCore::new(config(vec![usv(1), v], vec![])).unwrap();
    let before = plant.states().to_vec();
    let mut tau_act = [[0.0; 6]; 2];
    let err = plant.step(&[[0.0; 6]; 2], &mut tau_act).unwrap_err();
    assert_eq!(err, PlantError::PitchSingularity { vehicle: 3, t: 0.0 });
    assert!(err.to_string().contains("vehicle 3"));
    assert_eq!(plant.tick(), 0);
    assert_eq!(plant.states(), &before[..]);
}

#[test]
fn non_finite_command_is_an_error_not_a_nan_state() {
    let mut plant = PlantCore::new(config(vec![usv(1), auv(3)], vec![])).unwrap();
    let mut tau_act = [[0.0; 6]; 2];
    drive(&mut plant, &[[1.0; 6]; 2], 7);
    let before = plant.states().to_vec();
    let mut commands = [[1.0; 6]; 2];
    commands[1][3] = f64::NAN;
    let err = plant.step(&commands, &mut tau_act).unwrap_err();
    assert_eq!(
        err,
        PlantError::NonFinite {
            vehicle: 3,
            t: tick_time(7, DT)
        }
    );
    assert_eq!(plant.states(), &before[..]);
    commands = [[f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0; 6]];
    assert!(matches!(
        plant.step(&commands, &mut tau_act),
        Err(PlantError::NonFinite { vehicle: 1, .. })
    ));
    assert!(
        plant
            .states()
            .iter()
            .all(|s| s.eta.iter().chain(&s.nu).all(|x| x.is_finite()))
    );
    // A stuck channel replaces the command, NaN or not.
    plant
        .try_add_fault(scheduled(
            0,
            0.0,
            None,
            FaultAction::Stuck {
                vehicle: 1,
                actuator: 0,
                value: 2.0,
            },
        ))
        .unwrap();
    plant.step(&commands, &mut tau_act).unwrap();
    assert_eq!(tau_act[0][0], 2.0);
}

#[test]
fn the_actuator_range_is_lambda_times_the_limit_about_the_bias_and_a_point_when_stuck() {
    let mut limited = usv(1);
    limited.tau_max = Some([100.0, 50.0, 20.0, 0.0, 0.0, 0.0]);
    let faults = vec![
        scheduled(
            0,
            1.0,
            None,
            FaultAction::Effectiveness {
                vehicle: 1,
                actuator: 0,
                value: 0.5,
            },
        ),
        scheduled(
            1,
            1.0,
            None,
            FaultAction::Bias {
                vehicle: 1,
                actuator: 0,
                value: 7.0,
            },
        ),
        scheduled(
            2,
            2.0,
            None,
            FaultAction::Stuck {
                vehicle: 1,
                actuator: 2,
                value: -3.0,
            },
        ),
    ];
    let plant = PlantCore::new(config(vec![limited, auv(3)], faults)).unwrap();
    let healthy = plant.actuator_range(0, 0).expect("vehicle 0");
    assert_eq!(
        &healthy[..3],
        &[[-100.0, 100.0], [-50.0, 50.0], [-20.0, 20.0]]
    );
    // From 1 s: surge 0.5·[−100, 100] + 7; from 2 s the yaw channel gives −3 whatever it is told.
    let k2 = first_tick_at_or_after(2.0, DT);
    let faulted = plant.actuator_range(0, k2).expect("vehicle 0");
    assert_eq!(&faulted[..3], &[[-43.0, 57.0], [-50.0, 50.0], [-3.0, -3.0]]);
    // No limit: the whole line.
    let auv_range = plant.actuator_range(1, k2).expect("vehicle 1");
    assert!(
        auv_range
            .iter()
            .all(|r| *r == [f64::NEG_INFINITY, f64::INFINITY])
    );
    assert_eq!(plant.actuator_range(2, 0), None, "past the last vehicle");
}

/// A state RK4 can step into finite poses but not finite velocities (only its last stage
/// overflows: the quadratic sway damping squares a 1e30 m/s sway at every stage) must be
/// refused as well: a step is refused when either half of the state is not finite.
#[test]
fn a_step_that_leaves_only_the_velocity_non_finite_is_refused() {
    let mut v = usv(1);
    v.nu0 = [0.0, 1e30, 0.0, 0.0, 0.0, 0.0];
    let (eta, nu) = rk4_step(
        &Otter::default(),
        &Vector3::from_fn(|i, _| v.eta0[i]),
        &Vector3::from_fn(|i, _| v.nu0[i]),
        &Vector3::zeros(),
        &Vector3::new(0.3, 0.0, 0.0),
        DT,
    )
    .unwrap();
    assert!(eta.iter().all(|x| x.is_finite()), "η = {eta:?}");
    assert!(!nu.iter().all(|x| x.is_finite()), "ν = {nu:?}");
    let mut plant = PlantCore::new(config(vec![v], vec![])).unwrap();
    let before = plant.states().to_vec();
    let mut tau_act = [[0.0; 6]; 1];
    assert_eq!(
        plant.step(&[[0.0; 6]], &mut tau_act),
        Err(PlantError::NonFinite { vehicle: 1, t: 0.0 })
    );
    assert_eq!(plant.states(), &before[..]);
}
