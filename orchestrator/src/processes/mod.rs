//! The process engine and everything around it: the control plane to the children, their
//! supervision, the role entry points, and the registry of running simulations.

pub mod children;
pub mod control;
pub mod engine;
pub mod live;
pub mod registry;
pub mod roles;
