//! Experiment files: raw serde structs (`deny_unknown_fields`) validated
//! into an [`Experiment`]. Every error names the file, the line and the key.
//!
//! ```toml
//! [experiment]
//! name = "panda_opspace_circle"   # iceoryx2 services are named after it
//! robot = "robots/panda.toml"     # relative to this file
//! rate_hz = 1000.0                # plant rate, 1 Hz … 20 kHz
//! duration = 4.0                  # s
//! clock = "lockstep"              # or "realtime"
//! q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]   # default: zeros
//!
//! [realtime]                      # used with clock = "realtime"
//! plant_core = 0
//! controller_core = 1
//! priority = 80                   # SCHED_FIFO priority (controller: priority − 1)
//! wait = "hybrid"                 # controller: "event" | "spin" | "hybrid"
//! hybrid_margin_us = 100.0
//!
//! [plant]                         # sim::PlantOptions, plus an optional payload
//! integrator = "rk4"              # or "semi_implicit_euler"
//! substeps = 1
//! payload = { mass = 1.0, com = [0.0, 0.0, 0.05] }   # at the end-effector frame
//!
//! [controller]                    # control::ControllerConfig
//! law = "opspace"
//! kp = 400.0
//!
//! [controller_model]              # how the controller's model differs
//! mass_scale = 1.0
//! knows_payload = true
//!
//! [trajectory.cartesian]          # or [trajectory.joint]
//! type = "circle"
//! radius = 0.1
//! duration = 4.0
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use thiserror::Error;

use crate::control::{ControlError, Controller, ControllerConfig, Reference, build_controller};
use crate::dynamics::{self, Data};
use crate::model::{Body, Model, ModelError};
use crate::sim::{Integrator, PlantFriction, PlantLimits, PlantOptions};
use crate::trajectory::{CartesianTrajectoryConfig, JointTrajectoryConfig, TrajectoryError};

/// Highest plant rate the loop supports [Hz].
pub const MAX_RATE_HZ: f64 = 20_000.0;

/// An experiment file that cannot be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Names file, line (where known) and key.
    #[error("{path}{}: {key}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        path: String,
        line: Option<usize>,
        key: String,
        message: String,
    },
    /// The robot file named by `experiment.robot` is bad.
    #[error("{0}")]
    Model(#[from] ModelError),
}

/// How the plant advances time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Absolute-deadline sleeping at the plant rate, real-time scheduling.
    Realtime,
    /// The plant waits for the command answering each state: as fast as
    /// possible and bit-reproducible.
    Lockstep,
}

/// Controller wait strategy (see `rt::WaitStrategy`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WaitKind {
    Event,
    Spin,
    Hybrid,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    experiment: RawExperiment,
    #[serde(default)]
    realtime: RealtimeSection,
    #[serde(default)]
    plant: RawPlant,
    controller: ControllerConfig,
    #[serde(default)]
    controller_model: ControllerModelSection,
    trajectory: RawTrajectory,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExperiment {
    name: String,
    robot: PathBuf,
    #[serde(default = "default_rate")]
    rate_hz: f64,
    duration: f64,
    #[serde(default = "default_clock")]
    clock: ClockMode,
    #[serde(default)]
    q0: Option<Vec<f64>>,
    #[serde(default)]
    out: Option<PathBuf>,
}

fn default_rate() -> f64 {
    1000.0
}

fn default_clock() -> ClockMode {
    ClockMode::Realtime
}

/// `[realtime]`: scheduling of the two loops.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    pub plant_core: Option<usize>,
    pub controller_core: Option<usize>,
    /// SCHED_FIFO priority of the plant; the controller runs one below.
    pub priority: i32,
    pub wait: WaitKind,
    /// Hybrid wait: sleep until this long before the next state is due.
    pub hybrid_margin_us: f64,
    pub lock_memory: bool,
    pub dma_latency: bool,
}

impl Default for RealtimeSection {
    fn default() -> Self {
        Self {
            plant_core: Some(0),
            controller_core: Some(1),
            priority: 80,
            wait: WaitKind::Hybrid,
            hybrid_margin_us: 100.0,
            lock_memory: true,
            dma_latency: true,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlant {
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
    payload: Option<PayloadSection>,
}

/// A rigid payload at a frame of the robot (default: the end effector).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadSection {
    pub mass: f64,
    #[serde(default)]
    pub com: [f64; 3],
    /// Rotational inertia about the payload's COM, frame axes; default a
    /// point mass.
    #[serde(default)]
    pub inertia: Option<[[f64; 3]; 3]>,
    #[serde(default)]
    pub frame: Option<String>,
}

/// `[controller_model]`: how the controller's model differs from the
/// plant's (robustness experiments).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerModelSection {
    /// Factor on every body's mass and inertia.
    pub mass_scale: f64,
    /// Whether the controller's model includes the plant's payload.
    pub knows_payload: bool,
    /// Whether the controller's model keeps the friction parameters.
    pub friction: bool,
}

impl Default for ControllerModelSection {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            knows_payload: true,
            friction: true,
        }
    }
}

impl ControllerModelSection {
    /// True when the controller's model is the plant's.
    pub fn is_exact(&self, has_payload: bool) -> bool {
        self.mass_scale == 1.0 && self.friction && (self.knows_payload || !has_payload)
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrajectory {
    #[serde(default)]
    joint: Option<JointTrajectoryConfig>,
    #[serde(default)]
    cartesian: Option<CartesianTrajectoryConfig>,
}

/// The reference of an experiment.
#[derive(Clone, Debug, PartialEq)]
pub enum TrajectorySection {
    Joint(JointTrajectoryConfig),
    Cartesian(CartesianTrajectoryConfig),
}

/// Values given on the command line that replace the file's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    pub clock: Option<ClockMode>,
    pub duration: Option<f64>,
    pub rate_hz: Option<f64>,
    pub out: Option<PathBuf>,
}

/// A validated experiment: everything the plant and controller processes
/// need, built the same way in both so they agree.
#[derive(Clone, Debug)]
pub struct Experiment {
    /// The experiment file (for messages and the log).
    pub path: PathBuf,
    /// Its text (recorded in the log).
    pub text: String,
    pub name: String,
    pub robot_path: PathBuf,
    /// The plant's model (with payload).
    pub plant_model: Model,
    /// The controller's model (see [`ControllerModelSection`]).
    pub controller_model: Model,
    pub rate_hz: f64,
    pub period_ns: u64,
    pub duration: f64,
    /// Number of plant ticks: `round(duration · rate)`.
    pub ticks: u64,
    pub clock: ClockMode,
    pub q0: Vec<f64>,
    pub realtime: RealtimeSection,
    pub plant: PlantOptions,
    pub payload: Option<PayloadSection>,
    pub controller: ControllerConfig,
    pub controller_model_section: ControllerModelSection,
    pub trajectory: TrajectorySection,
    pub out: Option<PathBuf>,
}

impl Experiment {
    /// Reads, parses and validates an experiment file.
    pub fn load(path: &Path, overrides: &Overrides) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_str(&text, path, overrides)
    }

    /// Parses and validates experiment text; `path` names it in errors and
    /// relative paths inside resolve against its directory.
    pub fn from_str(text: &str, path: &Path, overrides: &Overrides) -> Result<Self, ConfigError> {
        let shown = path.display().to_string();
        // `lines`: the key whose line is reported; `key`: the key named.
        let at = |lines: &[&str], key: &str, message: String| ConfigError::Invalid {
            path: shown.clone(),
            line: key_line(text, lines),
            key: key.into(),
            message,
        };
        let err = |keys: &[&str], message: String| at(keys, &keys.join("."), message);
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| crate::model::line_at(text, s.start));
            ConfigError::Invalid {
                path: shown.clone(),
                line,
                key: "toml".into(),
                message: e.message().trim_end().to_string(),
            }
        })?;
        let x = raw.experiment;
        if x.name.is_empty()
            || !x
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(err(
                &["experiment", "name"],
                format!(
                    "{:?} must be non-empty ASCII letters, digits, '_' or '-'",
                    x.name
                ),
            ));
        }
        let rate_hz = overrides.rate_hz.unwrap_or(x.rate_hz);
        if !(rate_hz.is_finite() && rate_hz >= 1.0 && rate_hz <= MAX_RATE_HZ) {
            return Err(err(
                &["experiment", "rate_hz"],
                format!("{rate_hz} Hz is outside the supported range 1 … {MAX_RATE_HZ} Hz"),
            ));
        }
        let duration = overrides.duration.unwrap_or(x.duration);
        if !(duration.is_finite() && duration > 0.0) {
            return Err(err(
                &["experiment", "duration"],
                format!("must be a positive number of seconds, not {duration}"),
            ));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let robot_path = base.join(&x.robot);
        let robot = crate::model::robot_file::load_model(&robot_path).map_err(|e| match e {
            ModelError::Io { source, .. } => err(
                &["experiment", "robot"],
                format!("cannot read robot file {}: {source}", robot_path.display()),
            ),
            other => ConfigError::Model(other),
        })?;
        let n = robot.dof();
        if n > crate::ipc::MAX_DOF {
            return Err(err(
                &["experiment", "robot"],
                format!(
                    "the robot has {n} joints; at most {} are supported",
                    crate::ipc::MAX_DOF
                ),
            ));
        }
        let q0 = x.q0.unwrap_or_else(|| vec![0.0; n]);
        if q0.len() != n {
            return Err(err(
                &["experiment", "q0"],
                format!("has {} entries, the robot has {n} joints", q0.len()),
            ));
        }
        if q0.iter().any(|v| !v.is_finite()) {
            return Err(err(&["experiment", "q0"], "must be finite".into()));
        }
        for (i, (v, j)) in q0.iter().zip(&robot.joints).enumerate() {
            if *v < j.limits.lower || *v > j.limits.upper {
                return Err(err(
                    &["experiment", "q0"],
                    format!(
                        "q0[{i}] = {v} is outside the limits [{}, {}] of joint {}",
                        j.limits.lower, j.limits.upper, j.name
                    ),
                ));
            }
        }
        let cores = std::thread::available_parallelism()
            .map(|c| c.get())
            .unwrap_or(1);
        for (key, core) in [
            ("plant_core", raw.realtime.plant_core),
            ("controller_core", raw.realtime.controller_core),
        ] {
            if let Some(c) = core {
                if c >= cores {
                    return Err(err(
                        &["realtime", key],
                        format!(
                            "core {c} does not exist: this machine has cores 0 … {}",
                            cores - 1
                        ),
                    ));
                }
            }
        }
        if !(1..=99).contains(&raw.realtime.priority) {
            return Err(err(
                &["realtime", "priority"],
                "SCHED_FIFO priorities run from 1 to 99".into(),
            ));
        }
        if !(raw.realtime.hybrid_margin_us.is_finite() && raw.realtime.hybrid_margin_us >= 0.0) {
            return Err(err(&["realtime", "hybrid_margin_us"], "must be ≥ 0".into()));
        }
        let rp = raw.plant;
        let mut plant = PlantOptions {
            integrator: rp.integrator,
            ..PlantOptions::default()
        };
        if let Some(s) = rp.substeps {
            if s == 0 || s > 1000 {
                return Err(err(
                    &["plant", "substeps"],
                    "must be between 1 and 1000".into(),
                ));
            }
            plant.substeps = s;
        }
        if let Some(s) = rp.saturate {
            plant.saturate = s;
        }
        if let Some(f) = rp.friction {
            if !(f.smoothing.is_finite()
                && f.smoothing >= 0.0
                && f.stribeck_velocity.is_finite()
                && f.stribeck_velocity >= 0.0)
            {
                return Err(err(
                    &["plant", "friction"],
                    "smoothing and stribeck_velocity must be finite and ≥ 0".into(),
                ));
            }
            plant.friction = f;
        }
        if let Some(l) = rp.limits {
            if !(l.natural_frequency_hz.is_finite()
                && l.natural_frequency_hz > 0.0
                && l.damping_ratio.is_finite()
                && l.damping_ratio >= 0.0)
            {
                return Err(err(
                    &["plant", "limits"],
                    "natural_frequency_hz must be > 0 and damping_ratio ≥ 0".into(),
                ));
            }
            plant.limits = l;
        }
        let h = 1.0 / rate_hz / plant.substeps as f64;
        let wh = 2.0 * std::f64::consts::PI * plant.limits.natural_frequency_hz * h;
        if plant.limits.enabled && wh > 1.0 {
            return Err(err(
                &["plant", "limits"],
                format!(
                    "joint stops at {} Hz are too stiff for the integration step {h:e} s (ω h = {wh:.2} > 1): raise the rate or plant.substeps, or lower natural_frequency_hz",
                    plant.limits.natural_frequency_hz
                ),
            ));
        }
        let mut plant_model = robot.clone();
        if let Some(p) = &rp.payload {
            plant_model =
                attach_payload(plant_model, p).map_err(|m| err(&["plant", "payload"], m))?;
        }
        let cm = raw.controller_model;
        if !(cm.mass_scale.is_finite() && cm.mass_scale > 0.0) {
            return Err(err(
                &["controller_model", "mass_scale"],
                "must be a positive number".into(),
            ));
        }
        let mut controller_model = robot.with_scaled_masses(cm.mass_scale);
        if let (Some(p), true) = (&rp.payload, cm.knows_payload) {
            let scaled = PayloadSection {
                mass: p.mass * cm.mass_scale,
                inertia: p.inertia.map(|i| i.map(|r| r.map(|v| v * cm.mass_scale))),
                ..p.clone()
            };
            controller_model = attach_payload(controller_model, &scaled)
                .map_err(|m| err(&["plant", "payload"], m))?;
        }
        if !cm.friction {
            controller_model = controller_model.without_friction();
        }
        let trajectory = match (raw.trajectory.joint, raw.trajectory.cartesian) {
            (Some(j), None) => TrajectorySection::Joint(j),
            (None, Some(c)) => TrajectorySection::Cartesian(c),
            _ => {
                return Err(err(
                    &["trajectory"],
                    "give exactly one of [trajectory.joint] and [trajectory.cartesian]".into(),
                ));
            }
        };
        let period_ns = (1e9 / rate_hz).round() as u64;
        let ticks = (duration * rate_hz).round().max(1.0) as u64;
        let out = overrides.out.clone().or(x.out.map(|o| base.join(o)));
        let exp = Experiment {
            path: path.to_path_buf(),
            text: text.to_string(),
            name: x.name,
            robot_path,
            plant_model,
            controller_model,
            rate_hz,
            period_ns,
            duration,
            ticks,
            clock: overrides.clock.unwrap_or(x.clock),
            q0,
            realtime: raw.realtime,
            plant,
            payload: rp.payload,
            controller: raw.controller,
            controller_model_section: cm,
            trajectory,
            out,
        };
        // Build the reference and the controller once now, so that every
        // mistake in them is reported at load time with its key.
        // The line is the offending key's; the key named is the section
        // (the message itself already says `controller.<field>`).
        exp.build_controller().map_err(|e| match e {
            BuildError::Trajectory(t) => {
                let section = match exp.trajectory {
                    TrajectorySection::Joint(_) => "joint",
                    TrajectorySection::Cartesian(_) => "cartesian",
                };
                at(&["trajectory", section], "trajectory", t.to_string())
            }
            BuildError::Control(c) => {
                let field = match &c {
                    ControlError::Count { field, .. } | ControlError::InvalidGain { field, .. } => {
                        field.as_str()
                    }
                    ControlError::InvalidParameter { field, .. } => field,
                    _ => "law",
                };
                at(&["controller", field], "controller", c.to_string())
            }
        })?;
        Ok(exp)
    }

    /// Plant period [s].
    pub fn period(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// The reference trajectory, built from the initial state of the
    /// controller's model (a Cartesian one starts at its end-effector pose).
    pub fn reference(&self) -> Result<Reference, TrajectoryError> {
        Ok(match &self.trajectory {
            TrajectorySection::Joint(j) => {
                Reference::Joint(j.build(&nalgebra::DVector::from_column_slice(&self.q0))?)
            }
            TrajectorySection::Cartesian(c) => {
                let m = &self.controller_model;
                let mut d = Data::new(m);
                dynamics::forward_kinematics(m, &mut d, &self.q0);
                let f = d.o_m_f[m.ee_frame];
                let iso = nalgebra::Isometry3::from_parts(
                    f.trans.into(),
                    nalgebra::UnitQuaternion::from_matrix(&f.rot),
                );
                Reference::Cartesian(c.build(&iso)?)
            }
        })
    }

    /// The experiment's controller on its own model.
    pub fn build_controller(&self) -> Result<Box<dyn Controller>, BuildError> {
        let reference = self.reference().map_err(BuildError::Trajectory)?;
        build_controller(&self.controller, self.controller_model.clone(), reference)
            .map_err(BuildError::Control)
    }

    /// True when the controller's model deliberately differs from the plant's.
    pub fn declares_model_mismatch(&self) -> bool {
        !self
            .controller_model_section
            .is_exact(self.payload.is_some())
    }
}

/// Why the controller could not be built.
#[derive(Debug, Error)]
pub enum BuildError {
    #[error("trajectory: {0}")]
    Trajectory(TrajectoryError),
    #[error("controller: {0}")]
    Control(ControlError),
}

fn attach_payload(model: Model, p: &PayloadSection) -> Result<Model, String> {
    let frame = match &p.frame {
        Some(name) => model.frame_index(name).ok_or_else(|| {
            format!(
                "unknown frame {name:?}; known frames: {}",
                frame_names(&model)
            )
        })?,
        None => model.ee_frame,
    };
    let body = Body {
        mass: p.mass,
        com: Vector3::from(p.com),
        inertia_com: p
            .inertia
            .map_or(Matrix3::zeros(), |i| Matrix3::from_fn(|r, c| i[r][c])),
    };
    crate::model::check_body("payload", "payload", &body).map_err(|e| e.to_string())?;
    model.with_payload(frame, &body).map_err(|e| e.to_string())
}

fn frame_names(model: &Model) -> String {
    model
        .frames
        .iter()
        .map(|f| f.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// 1-based line of the key `path` (e.g. `["realtime", "plant_core"]`) in a
/// TOML text, or of its deepest existing ancestor; `None` if the text does
/// not parse or nothing of the path exists.
pub fn key_line(text: &str, path: &[&str]) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut found = None;
    for key in path {
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == *key)?;
        found = Some(k.span().start);
        match v.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    found.map(|o| crate::model::line_at(text, o))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"[experiment]
name = "t"
robot = "robots/planar2r.toml"
rate_hz = 1000.0
duration = 1.0
clock = "lockstep"
q0 = [0.0, 1.5]

[controller]
law = "pd_gravity"
kp = 100.0

[trajectory.joint]
type = "hold"
"#;

    fn load(text: &str) -> Result<Experiment, ConfigError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/test_experiment.toml");
        Experiment::from_str(text, &path, &Overrides::default())
    }

    #[test]
    fn the_good_experiment_loads() {
        let e = load(GOOD).unwrap();
        assert_eq!(e.ticks, 1000);
        assert_eq!(e.period_ns, 1_000_000);
        assert!(!e.declares_model_mismatch());
    }

    #[test]
    fn bad_experiments_name_file_line_and_key() {
        // (replace, with, expected line, expected text)
        let cases: &[(&str, &str, usize, &str)] = &[
            (
                "rate_hz = 1000.0",
                "rate_hz = -5.0",
                4,
                "experiment.rate_hz",
            ),
            (
                "rate_hz = 1000.0",
                "rate_hz = 50000.0",
                4,
                "supported range",
            ),
            ("rate_hz = 1000.0", "rate_hz = \"fast\"", 4, "invalid type"),
            ("duration = 1.0", "duration = 0.0", 5, "experiment.duration"),
            (
                "duration = 1.0",
                "duration = 1.0\nspeed = 3",
                6,
                "unknown field",
            ),
            (
                "q0 = [0.0, 1.5]",
                "q0 = [0.0]",
                7,
                "has 1 entries, the robot has 2 joints",
            ),
            ("q0 = [0.0, 1.5]", "q0 = [0.0, nan]", 7, "finite"),
            ("name = \"t\"", "name = \"a/b\"", 2, "experiment.name"),
            (
                "robot = \"robots/planar2r.toml\"",
                "robot = \"robots/none.toml\"",
                3,
                "cannot read robot file",
            ),
            (
                "clock = \"lockstep\"",
                "clock = \"sometimes\"",
                6,
                "unknown variant",
            ),
            ("kp = 100.0", "kp = [100.0, 1.0, 2.0]", 11, "has 3 entries"),
            (
                "law = \"pd_gravity\"",
                "law = \"magic\"",
                10,
                "unknown variant",
            ),
            (
                "[trajectory.joint]\ntype = \"hold\"",
                "[trajectory]",
                13,
                "exactly one of",
            ),
            (
                "type = \"hold\"\n",
                "type = \"hold\"\n[realtime]\nplant_core = 64\n",
                16,
                "core 64 does not exist",
            ),
            (
                "type = \"hold\"\n",
                "type = \"hold\"\n[plant]\nsubsteps = 0\n",
                16,
                "plant.substeps",
            ),
            (
                "type = \"hold\"\n",
                "type = \"hold\"\n[plant.payload]\nmass = 1.0\nframe = \"hand\"\n",
                15,
                "unknown frame",
            ),
            (
                "type = \"hold\"\n",
                "type = \"hold\"\n[controller_model]\nmass_scale = -1.0\n",
                16,
                "controller_model.mass_scale",
            ),
        ];
        for (from, to, line, text) in cases {
            assert!(GOOD.contains(from), "{from}");
            let bad = GOOD.replacen(from, to, 1);
            let e = load(&bad)
                .err()
                .unwrap_or_else(|| panic!("accepted: {to}"))
                .to_string();
            let want = format!("test_experiment.toml:{line}");
            assert!(e.contains(&want), "{to:?}: {e:?} lacks {want}");
            assert!(e.contains(text), "{to:?}: {e:?} lacks {text:?}");
        }
    }

    #[test]
    fn key_line_finds_nested_keys() {
        let text = "[a]\nx = 1\n\n[b]\ny = 2\nz = { w = 3 }\n";
        assert_eq!(key_line(text, &["a", "x"]), Some(2));
        assert_eq!(key_line(text, &["b", "z", "w"]), Some(6));
        assert_eq!(key_line(text, &["b"]), Some(4));
        assert_eq!(key_line(text, &["c"]), None);
    }
}
