//! Plant simulation: fixed-step integrators of the forward dynamics.

pub mod integrator;

pub use integrator::{Integrator, IntegratorWorkspace};
