//! `shoal-plant` owns the vehicles' physics: the Otter 3-DOF USV and REMUS 100 6-DOF AUV of
//! `docs/models.md`, constant current through the relative velocity, RK4 with τ held over the
//! tick, and the actuator fault model τ_act = Λτ + b (paper eq. 7–8).
//!
//! - [`Dynamics`] with its two models [`Otter`] and [`Remus100`] (the controller in
//!   `shoal-agents` uses them as its nominal model, scaled with `with_inertia_scale`).
//! - [`rk4_step`]: one classic RK4 step on (η, ν).
//! - [`PlantCore`]: the sans-IO state machine the plant process and the inline engine drive
//!   tick by tick; it evaluates every vehicle's actuator faults from the shared `FaultSchedule`
//!   and compiles without any transport.

mod faults;
mod limits;
mod model;
mod plant_core;
mod rk4;

pub use limits::{RealActuators, RequiredForce, required_force};
pub use model::{AttitudeTerms, Dynamics, Otter, Remus100, Singularity};
pub use plant_core::{PlantConfig, PlantCore, PlantError, PlantVehicle};
pub use rk4::rk4_step;
