//! Plant simulation: fixed-step integrators of the forward dynamics and the
//! simulated manipulator (friction, saturation, joint limits), and its
//! environment (contact planes, the force/torque sensor).

pub mod contact;
pub mod integrator;
pub mod plant;

pub use contact::{
    ContactPlane, ContactState, Environment, ForceSensor, GROWTH_TOLERANCE, PlaneConfig,
    contact_step_growth,
};
pub use integrator::{Integrator, IntegratorWorkspace};
pub use plant::{Plant, PlantFriction, PlantLimits, PlantOptions, StepReport};
