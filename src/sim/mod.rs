//! Plant simulation: fixed-step integrators of the forward dynamics and the
//! simulated manipulator (friction, saturation, joint limits).

pub mod integrator;
pub mod plant;

pub use integrator::{Integrator, IntegratorWorkspace};
pub use plant::{Plant, PlantFriction, PlantLimits, PlantOptions, StepReport};
