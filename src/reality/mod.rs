//! Between the model and the robot: what a real arm adds to the ideal
//! plant of [`crate::sim`]. The link between plant and controller (delay,
//! Bernoulli and Gilbert–Elliott loss per direction), joint sensing
//! (encoder quantization, noise, bias, measured velocity), F/T sensing
//! (bias, noise, low-pass, a tool's weight), the actuators' lag and
//! torque quantization, and payload changes during a run.
//!
//! Every model is pure (no transport, no clock), seeded and deterministic
//! ([`rng::Rng`], a fixed xoshiro256** with one stream per model), and
//! allocation-free after construction; `process::core::PlantCore` runs
//! them inside the plant's tick.

pub mod actuator;
pub mod ft_sensing;
pub mod joint_sensing;
pub mod link;
pub mod payload;
pub mod rng;

pub use actuator::{Actuator, ActuatorConfig};
pub use ft_sensing::{FtSensing, FtSensingConfig, Tool, tool_wrench};
pub use joint_sensing::{JointSensing, JointSensingConfig, VelocitySource};
pub use link::{Delay, DelayLine, Delivery, LinkCounts, LinkDirection, Loss};
pub use payload::{PayloadAction, PayloadEvent, PayloadSchedule};
pub use rng::Rng;
