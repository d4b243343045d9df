//! The experiment file as written: serde structs (`deny_unknown_fields`)
//! with the defaults of missing keys, before any section is validated.
//! Sections that are already validated by their types (`[controller]`,
//! `[controller_model]`, the trajectory tables, the payload) are read into
//! those types directly.

use std::path::PathBuf;

use serde::Deserialize;

use super::ClockMode;
use super::models::ControllerModelSection;
use crate::control::ControllerConfig;
use crate::model::Payload;
use crate::model::diag::TableFields;
use crate::rt::{WaitStrategy, sched};
use crate::safety::RawSafety;
use crate::sim::{Integrator, PlaneConfig, PlantFriction, PlantLimits, PlantOptions};
use crate::trajectory::{CartesianTrajectoryConfig, JointTrajectoryConfig};

/// The tables whose errors serde reports on the whole table, and what
/// their types tell the diagnostics of their fields.
pub(super) const TABLE_FIELDS: &[(&str, TableFields)] =
    &[("controller", ControllerConfig::TOML_FIELDS)];

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFile {
    pub experiment: RawExperiment,
    #[serde(default)]
    pub realtime: RawRealtime,
    #[serde(default)]
    pub plant: RawPlant,
    pub controller: ControllerConfig,
    #[serde(default)]
    pub controller_model: ControllerModelSection,
    pub trajectory: RawTrajectory,
    #[serde(default)]
    pub safety: RawSafety,
    #[serde(default)]
    pub observer: Option<crate::control::ObserverConfig>,
    #[serde(default)]
    pub environment: RawEnvironment,
    #[serde(default)]
    pub sensor: Option<super::reality::RawSensorSection>,
    #[serde(default)]
    pub link: super::reality::RawLink,
    #[serde(default)]
    pub actuator: super::reality::RawActuator,
}

/// `[environment]`: the contact planes (`[[environment.plane]]`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawEnvironment {
    #[serde(default)]
    pub plane: Vec<PlaneConfig>,
}

/// `[sensor]`: a 6-axis force/torque sensor at a robot frame.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSensor {
    pub frame: String,
}

/// `[experiment]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawExperiment {
    pub name: String,
    pub robot: PathBuf,
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    pub duration: f64,
    #[serde(default = "default_clock")]
    pub clock: ClockMode,
    #[serde(default)]
    pub q0: Option<Vec<f64>>,
    #[serde(default)]
    pub out: Option<PathBuf>,
}

fn default_rate() -> f64 {
    1000.0
}

fn default_clock() -> ClockMode {
    ClockMode::Realtime
}

/// `[realtime]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(super) struct RawRealtime {
    pub plant_core: Option<usize>,
    pub controller_core: Option<usize>,
    pub priority: i32,
    pub wait: WaitStrategy,
    pub hybrid_margin_us: Option<f64>,
    pub answer_window_us: Option<f64>,
    pub lock_memory: bool,
    pub dma_latency: bool,
}

impl Default for RawRealtime {
    fn default() -> Self {
        Self {
            plant_core: Some(0),
            controller_core: Some(1),
            priority: sched::DEFAULT_FIFO_PRIORITY.into(),
            wait: WaitStrategy::hybrid_default(),
            hybrid_margin_us: None,
            answer_window_us: None,
            lock_memory: true,
            dma_latency: true,
        }
    }
}

/// `[plant]`: the plant's options, each defaulting to
/// [`PlantOptions::default`]'s, and the payload.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPlant {
    #[serde(default)]
    integrator: Integrator,
    #[serde(default)]
    substeps: Option<usize>,
    #[serde(default)]
    saturate: Option<bool>,
    #[serde(default)]
    friction: Option<PlantFriction>,
    #[serde(default)]
    limits: Option<PlantLimits>,
    #[serde(default)]
    pub payload: Option<Payload>,
    #[serde(default)]
    pub payload_event: Vec<crate::reality::PayloadEvent>,
}

impl RawPlant {
    /// The options as written, the defaults for the rest (not validated:
    /// [`PlantOptions::validate`]).
    pub fn options(&self) -> PlantOptions {
        let d = PlantOptions::default();
        PlantOptions {
            integrator: self.integrator,
            substeps: self.substeps.unwrap_or(d.substeps),
            friction: self.friction.unwrap_or(d.friction),
            limits: self.limits.unwrap_or(d.limits),
            saturate: self.saturate.unwrap_or(d.saturate),
        }
    }
}

/// `[trajectory]`: one of its tables.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTrajectory {
    #[serde(default)]
    pub joint: Option<JointTrajectoryConfig>,
    #[serde(default)]
    pub cartesian: Option<CartesianTrajectoryConfig>,
}
