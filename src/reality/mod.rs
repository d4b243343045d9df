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

/// The validated reality sections of an experiment (`config::reality`
/// reads them): everything off by default, so an experiment without them
/// runs the ideal plant exactly as before.
#[derive(Clone, Debug)]
pub struct Reality {
    /// `[link.state]`: plant → controller.
    pub link_state: LinkDirection,
    /// `[link.command]`: controller → plant.
    pub link_command: LinkDirection,
    /// `[link] seed`.
    pub link_seed: u64,
    /// `[sensor.joints]`; `None`: the controller sees the true state.
    pub joints: Option<JointSensingConfig>,
    /// The F/T options of `[sensor]` (exact by default).
    pub ft: FtSensingConfig,
    /// `[actuator]`.
    pub actuator: ActuatorConfig,
    /// `[[plant.payload_event]]`, prepared.
    pub payload: PayloadSchedule,
    /// `[controller_model.tool]`: the tool the controller compensates in
    /// the sensed wrench.
    pub controller_tool: Option<Tool>,
}

impl Default for Reality {
    fn default() -> Self {
        Self {
            link_state: LinkDirection::PERFECT,
            link_command: LinkDirection::PERFECT,
            link_seed: 0,
            joints: None,
            ft: FtSensingConfig::default(),
            actuator: ActuatorConfig::default(),
            payload: PayloadSchedule::default(),
            controller_tool: None,
        }
    }
}

impl Reality {
    /// True when every model is off (the ideal plant and link).
    pub fn is_ideal(&self) -> bool {
        self.link_state.is_perfect()
            && self.link_command.is_perfect()
            && self.joints.as_ref().is_none_or(|j| j.is_exact())
            && self.ft.is_exact()
            && self.actuator.is_ideal()
            && self.payload.is_empty()
    }
}

/// The seed streams of the two link directions in [`Rng::new`].
pub const STATE_LINK_STREAM: u64 = 0x0073_7461_7465;
pub const COMMAND_LINK_STREAM: u64 = 0x0063_6d64;
