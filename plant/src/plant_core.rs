//! The sans-IO plant: every vehicle's state, stepped tick by tick (docs/design.md §2.1).
//!
//! Tick k covers [t_k, t_k+1). `step` takes the commands τ_k, applies the actuator faults at t_k,
//! integrates every vehicle with one RK4 step under the held τ_act, and advances to k + 1. Nothing
//! here reads a clock or allocates per step; the plant process and the inline engine drive the
//! same core.

use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};
use shoal_protocol::time::tick_time;
use shoal_protocol::{Dof6, FaultSchedule, ScheduledFault, VehicleKind, VehicleState};

use crate::faults::VehicleFaults;
use crate::model::{Dynamics, Otter, PITCH_SINGULARITY_EPS, Remus100, Singularity};
use crate::rk4::rk4_step;

/// One vehicle of the plant, native layout (`[x, y, ψ]`, `[u, v, r]` for a USV, padded with 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantVehicle {
    /// The vehicle's node id (unique in the plant).
    pub id: u32,
    /// The hull: an Otter for a USV, a REMUS 100 for an AUV.
    pub kind: VehicleKind,
    /// B/W of a REMUS 100 (1.0 = neutrally buoyant). Not used by the Otter.
    pub buoyancy_ratio: f64,
    /// η at t = 0 (m, rad); entries past the vehicle's DOFs must be 0.
    pub eta0: Dof6,
    /// ν at t = 0, body velocity over ground (m/s, rad/s); entries past the DOFs must be 0.
    pub nu0: Dof6,
    /// What the vehicle's actuators can give, |τ_i| ≤ tau_max_i per channel, native layout (N,
    /// N·m; `f64::INFINITY` leaves a channel unlimited, entries past the DOFs are ignored). The
    /// plant saturates whatever command it receives – a built-in agent's or an external one's –
    /// before the actuator faults act: τ_act = Λ sat(τ) + b. None: no limit (the paper's
    /// assumption).
    pub tau_max: Option<Dof6>,
}

/// Everything the plant needs for a run; crosses to the plant process with bincode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantConfig {
    /// Tick length (s).
    pub dt: f64,
    /// Constant current v_c in {n} (m/s). Its vertical component does not act on a USV.
    pub current_ned_mps: [f64; 3],
    /// The vehicles, in the order of [`PlantCore::states`] and of the command slices.
    pub vehicles: Vec<PlantVehicle>,
    /// The run's schedule; the plant uses only its actuator faults.
    pub faults: FaultSchedule,
}

/// Why the plant refused a configuration or a step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// |cos θ| < 1e-9 in some RK4 stage of the step starting at t.
    #[error("vehicle {vehicle}: pitch singularity (|cos theta| < 1e-9) in the step from t = {t} s")]
    PitchSingularity {
        /// The vehicle's node id.
        vehicle: u32,
        /// t_k of the failed step, s.
        t: f64,
    },
    /// The state after the step starting at t has a NaN or an infinity.
    #[error("vehicle {vehicle}: non-finite state after the step from t = {t} s")]
    NonFinite {
        /// The vehicle's node id.
        vehicle: u32,
        /// t_k of the failed step, s.
        t: f64,
    },
    /// An inconsistent configuration, command slice or fault; the text says what.
    #[error("plant configuration: {0}")]
    Config(String),
}

#[derive(Debug, Clone)]
#[allow(
    clippy::large_enum_variant,
    reason = "a handful of vehicles, kept inline so a step walks one contiguous Vec"
)]
enum Body {
    Otter(Otter),
    Remus100(Remus100),
}

#[derive(Debug, Clone)]
struct Vehicle {
    id: u32,
    body: Body,
    faults: VehicleFaults,
    tau_max: Option<Dof6>,
}

/// The plant state machine. `states()` are at t_k for k = `tick()`.
#[derive(Debug, Clone)]
pub struct PlantCore {
    dt: f64,
    k: u64,
    current: Vector3<f64>,
    vehicles: Vec<Vehicle>,
    states: Vec<VehicleState>,
    /// Scratch for the states at t_k+1, so a failed step leaves the plant at t_k.
    next: Vec<VehicleState>,
}

fn config(msg: String) -> PlantError {
    PlantError::Config(msg)
}

fn all_finite(x: &Dof6) -> bool {
    x.iter().all(|v| v.is_finite())
}

impl PlantCore {
    /// Validate `cfg` and put every vehicle at its initial state, tick 0.
    pub fn new(cfg: PlantConfig) -> Result<Self, PlantError> {
        if !(cfg.dt.is_finite() && cfg.dt > 0.0) {
            return Err(config(format!(
                "dt = {} must be positive and finite",
                cfg.dt
            )));
        }
        if !cfg.current_ned_mps.iter().all(|v| v.is_finite()) {
            return Err(config(format!(
                "current {:?} is not finite",
                cfg.current_ned_mps
            )));
        }
        let mut vehicles = Vec::with_capacity(cfg.vehicles.len());
        let mut states = Vec::with_capacity(cfg.vehicles.len());
        for (i, v) in cfg.vehicles.iter().enumerate() {
            if cfg.vehicles[..i].iter().any(|w| w.id == v.id) {
                return Err(config(format!("vehicle id {} appears twice", v.id)));
            }
            let dof = v.kind.dof();
            for (name, x) in [("eta0", &v.eta0), ("nu0", &v.nu0)] {
                if !all_finite(x) {
                    return Err(config(format!(
                        "vehicle {}: {name} {x:?} is not finite",
                        v.id
                    )));
                }
                if x[dof..].iter().any(|&e| e != 0.0) {
                    return Err(config(format!(
                        "vehicle {}: {name} {x:?} has entries past the {dof} DOFs of a {:?} \
                         (native layout expected)",
                        v.id, v.kind
                    )));
                }
            }
            let body = match v.kind {
                VehicleKind::Usv => Body::Otter(Otter::new()),
                VehicleKind::Auv => {
                    if !(v.buoyancy_ratio.is_finite() && v.buoyancy_ratio > 0.0) {
                        return Err(config(format!(
                            "vehicle {}: buoyancy_ratio = {} must be positive and finite",
                            v.id, v.buoyancy_ratio
                        )));
                    }
                    if v.eta0[4].cos().abs() < PITCH_SINGULARITY_EPS {
                        return Err(config(format!(
                            "vehicle {}: initial pitch {} rad is at the ±90° singularity",
                            v.id, v.eta0[4]
                        )));
                    }
                    Body::Remus100(Remus100::new(v.buoyancy_ratio))
                }
            };
            if let Some(limit) = &v.tau_max
                && let Some(bad) = limit[..dof].iter().find(|&&l| l.is_nan() || l <= 0.0)
            {
                return Err(config(format!(
                    "vehicle {}: tau_max {limit:?} has {bad}; every limit must be positive \
                     (infinity for none)",
                    v.id
                )));
            }
            let faults = VehicleFaults::new(v.id, dof, cfg.dt, &cfg.faults.faults)
                .map_err(|e| config(e.to_string()))?;
            vehicles.push(Vehicle {
                id: v.id,
                body,
                faults,
                tau_max: v.tau_max,
            });
            states.push(VehicleState {
                id: v.id,
                dof: dof as u32,
                eta: v.eta0,
                nu: v.nu0,
            });
        }
        for f in &cfg.faults.faults {
            if let (true, Some(id)) = (f.action.is_actuator(), f.action.vehicle())
                && !cfg.vehicles.iter().any(|v| v.id == id)
            {
                return Err(config(format!(
                    "fault #{} ({}) targets vehicle {id}, which is not in the plant",
                    f.index,
                    f.action.kind_name()
                )));
            }
        }
        Ok(Self {
            dt: cfg.dt,
            k: 0,
            current: Vector3::from(cfg.current_ned_mps),
            vehicles,
            next: states.clone(),
            states,
        })
    }

    /// k: `states()` are at t_k.
    pub fn tick(&self) -> u64 {
        self.k
    }

    /// The states at t_k, in configuration order, native layout, unused slots 0.
    pub fn states(&self) -> &[VehicleState] {
        &self.states
    }

    /// Saturate `commands` (one τ per vehicle, native layout) at each vehicle's `tau_max`, apply
    /// the actuator faults at t_k, write τ_act per vehicle, RK4-integrate every vehicle over
    /// [t_k, t_k+1), advance to k+1.
    ///
    /// Entries of a command past the vehicle's DOFs are ignored. On an error no state changes and
    /// the tick does not advance (`tau_act` is still written).
    pub fn step(&mut self, commands: &[Dof6], tau_act: &mut [Dof6]) -> Result<(), PlantError> {
        let n = self.vehicles.len();
        if commands.len() != n || tau_act.len() != n {
            return Err(config(format!(
                "step got {} commands and {} tau_act slots for {n} vehicles",
                commands.len(),
                tau_act.len()
            )));
        }
        let t = tick_time(self.k, self.dt);
        let v_c = self.current;
        for (i, vehicle) in self.vehicles.iter().enumerate() {
            let state = &self.states[i];
            let dof = state.dof as usize;
            let act = if vehicle.faults.is_empty() {
                crate::faults::ActuatorState::HEALTHY
            } else {
                vehicle.faults.state_at(self.k)
            };
            tau_act[i] = match &vehicle.tau_max {
                // Saturation acts on the command, the fault on what the actuator then gives: a
                // thruster at 75 % effectiveness delivers 75 % of its saturated thrust.
                Some(limit) => act.apply(&saturate(&commands[i], limit, dof), dof),
                None => act.apply(&commands[i], dof),
            };
            let stepped = match &vehicle.body {
                Body::Otter(m) => integrate::<3, _>(m, state, &tau_act[i], &v_c, self.dt),
                Body::Remus100(m) => integrate::<6, _>(m, state, &tau_act[i], &v_c, self.dt),
            };
            let (eta, nu) = stepped.map_err(|_| PlantError::PitchSingularity {
                vehicle: vehicle.id,
                t,
            })?;
            if !(all_finite(&eta) && all_finite(&nu)) {
                return Err(PlantError::NonFinite {
                    vehicle: vehicle.id,
                    t,
                });
            }
            self.next[i] = VehicleState { eta, nu, ..*state };
        }
        std::mem::swap(&mut self.states, &mut self.next);
        self.k += 1;
        Ok(())
    }

    /// What vehicle `index`'s actuators can give at tick k, per native channel: the range
    /// [lo, hi] of τ_act = λ sat(τ) + b over every command (±∞ without `tau_max`; a single point
    /// for a stuck channel). None past the last vehicle. The feasibility verdict compares a
    /// path's needs with it, faults included.
    pub fn actuator_range(&self, index: usize, k: u64) -> Option<[[f64; 2]; 6]> {
        let v = self.vehicles.get(index)?;
        let act = if v.faults.is_empty() {
            crate::faults::ActuatorState::HEALTHY
        } else {
            v.faults.state_at(k)
        };
        let mut out = [[0.0; 2]; 6];
        for (i, range) in out.iter_mut().enumerate() {
            *range = match act.stuck[i] {
                Some(x) => [x, x],
                None => {
                    let reach = act.lambda[i] * v.tau_max.map_or(f64::INFINITY, |t| t[i]);
                    [act.bias[i] - reach, act.bias[i] + reach]
                }
            };
        }
        Some(out)
    }

    /// Adds a live fault (start_tick normally in the future). It ranks after every fault already
    /// held that starts on the same tick, so the result does not depend on when it arrived.
    /// A fault that is not an actuator fault is ignored (`Ok`). An actuator fault the plant
    /// cannot apply (unknown vehicle, channel past the vehicle's DOFs, non-finite value, ramp
    /// without an end, bad intermittent period) is an error and leaves the plant unchanged.
    pub fn try_add_fault(&mut self, fault: ScheduledFault) -> Result<(), PlantError> {
        if !fault.action.is_actuator() {
            return Ok(());
        }
        let target = fault.action.vehicle();
        let vehicle = self
            .vehicles
            .iter_mut()
            .find(|v| Some(v.id) == target)
            .ok_or_else(|| {
                config(format!(
                    "fault #{} ({}) targets vehicle {target:?}, which is not in the plant",
                    fault.index,
                    fault.action.kind_name()
                ))
            })?;
        vehicle
            .faults
            .add(&fault)
            .map_err(|e| config(e.to_string()))
    }
}

/// sat(τ): each channel clamped to [−tau_max_i, tau_max_i] (a NaN stays NaN and fails the step).
fn saturate(tau: &Dof6, limit: &Dof6, dof: usize) -> Dof6 {
    let mut out = *tau;
    for i in 0..dof {
        out[i] = tau[i].clamp(-limit[i], limit[i]);
    }
    out
}

/// One RK4 step of an N-DOF vehicle on the native Dof6 layout.
fn integrate<const N: usize, M: Dynamics<N>>(
    model: &M,
    state: &VehicleState,
    tau_act: &Dof6,
    v_c: &Vector3<f64>,
    dt: f64,
) -> Result<(Dof6, Dof6), Singularity> {
    let eta = SVector::<f64, N>::from_fn(|i, _| state.eta[i]);
    let nu = SVector::<f64, N>::from_fn(|i, _| state.nu[i]);
    let tau = SVector::<f64, N>::from_fn(|i, _| tau_act[i]);
    let (eta1, nu1) = rk4_step(model, &eta, &nu, &tau, v_c, dt)?;
    let mut out_eta = [0.0; 6];
    let mut out_nu = [0.0; 6];
    out_eta[..N].copy_from_slice(eta1.as_slice());
    out_nu[..N].copy_from_slice(nu1.as_slice());
    Ok((out_eta, out_nu))
}
