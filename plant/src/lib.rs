//! `shoal-plant` owns the vehicles' physics: the Otter 3-DOF USV and REMUS 100 6-DOF AUV of
//! `models/vehicle-models.md`, constant current through the relative velocity, RK4 with τ held
//! over the tick, and the actuator fault model τ_act = Λτ + b. (Stub: the API the other crates
//! build against; the implementation lands next.)

pub mod model;

pub use model::{Dynamics, ModelKind, Otter, Remus100, Singularity};
