//! `shoal-plant` owns the vehicles' physics: the Otter 3-DOF USV and REMUS 100 6-DOF AUV of
//! `models/vehicle-models.md`, constant current through the relative velocity, RK4 with τ held
//! over the tick, and the actuator fault model τ_act = Λτ + b (paper eq. 7–8).
//!
//! - [`model`]: the [`Dynamics`] trait and the two models (the controller in `shoal-agents`
//!   uses them as its nominal model, scaled with `with_inertia_scale`).
//! - [`rk4`]: one classic RK4 step on (η, ν).
//! - [`faults`]: per-vehicle actuator fault evaluation from the shared `FaultSchedule`.
//! - [`core`]: [`PlantCore`], the sans-IO state machine the plant process and the inline engine
//!   drive tick by tick.
//! - [`node`]: the plant process, which only moves the core's inputs and outputs over iceoryx2.

pub mod core;
pub mod faults;
pub mod model;
pub mod node;
pub mod rk4;

pub use crate::core::{PlantConfig, PlantCore, PlantError, PlantVehicle};
pub use faults::{ActuatorState, FaultError, VehicleFaults};
pub use model::{Dynamics, ModelKind, Otter, PITCH_SINGULARITY_EPS, Remus100, Singularity};
pub use rk4::rk4_step;
