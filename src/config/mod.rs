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
//! wait = "hybrid"                 # controller: "event" | "spin" | "hybrid" (rt::WaitStrategy)
//! hybrid_margin_us = 100.0        # spin this long before the state is due (≤ half a period;
//!                                 # default rt::wait::DEFAULT_HYBRID_MARGIN_NS)
//! answer_window_us = 500.0        # plant: least time between a state and the tick that needs
//!                                 # its answer, when the plant runs late (default and at most:
//!                                 # half a period; 0: strict)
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
//! # payload_file = "identified/panda_payload.toml"   # its [plant.payload] instead
//! #                               # (from `torqueloop identify --out`; knows_payload = false)
//!
//! [trajectory.cartesian]          # or [trajectory.joint]
//! type = "circle"
//! radius = 0.1
//! duration = 4.0
//!
//! [observer]                      # optional: momentum observer of τ_ext (control::ObserverConfig)
//! gain = 50.0                     # K_O [1/s], one or one per joint
//!
//! [safety]                        # the plant's watchdog; every key optional
//! watchdog_ms = 20                # no fresh command this long → safe mode (or watchdog_ticks = N)
//! reaction = "damp"               # safe mode: "damp" | "hold" | "zero"
//! damping = 5.0                   # D of "damp"/"hold" [N·m·s/rad], one or one per joint
//! resume = "auto"                 # "auto": leave safe mode on good commands | "never"
//! resume_ticks = 10               # consecutive good commands before resuming (≥ 1)
//! velocity_limit_trigger = true   # a joint above its model velocity limit → safe mode
//!
//! [[environment.plane]]           # a contact plane (sim::contact), up to 4; repeat the
//! frame = "panda_hand_tcp"        # table for more planes or more touching frames
//! point = [0.5, 0.0, 0.0]         # a point on the plane [m], world
//! normal = [-1.0, 0.0, 0.0]       # outward unit normal, world
//! stiffness = 1.0e4               # N/m
//! damping = 30.0                  # N s/m (only in contact, never pulls); default 0
//! friction = 0.3                  # Coulomb μ, regularised; default 0
//! slip_velocity = 0.01            # ε of the regularisation [m/s]; default 0.01
//! radius = 0.0                    # a sphere of this radius at the frame [m]; default 0
//!
//! [sensor]                        # a 6-axis F/T sensor (StateMsg::wrench)
//! frame = "panda_hand_tcp"
//! ```
//!
//! Every error names the file, the line (where the key is in the file)
//! and the dotted key, and says what was expected. Values given on the
//! command line ([`Overrides`]) are named by their flag instead.
//!
//! [`Experiment::from_str`] parses the file into the raw structs of
//! `config/raw.rs`, validates each section next to its type, and
//! assembles:
//!
//! | section | validated by |
//! |---|---|
//! | `[experiment]` | `config/experiment.rs` (the name by [`crate::ipc::validate_experiment_name`]), the output file by `config/output.rs` |
//! | `[realtime]` | `config/realtime.rs`, through [`crate::rt::sched::check_core`] and [`check_priority`](crate::rt::sched::check_priority) |
//! | `[plant]` | [`PlantOptions::validate`]; its payload [`Payload::attach_to`] |
//! | `[controller_model]` | [`ControllerModelSection::validate`], the two models by `config/models.rs` |
//! | `[controller]`, `[trajectory.*]` | their types, and building the controller once |
//! | `[safety]` | [`crate::safety::settings::validate`] |
//! | `[[environment.plane]]`, `[sensor]` | `config/environment.rs`, through [`crate::sim::Environment::new`] |
//!
//! Lines and keys come from [`crate::model::diag`], as for robot files.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

use crate::control::{ControlError, Controller, ControllerConfig, Reference, build_controller};
use crate::dynamics::{self, Data};
use crate::model::{Model, Payload};
use crate::safety::{self, Safety};
use crate::sim::{Environment, PlantOptions};
use crate::trajectory::TrajectoryError;

mod environment;
mod error;
mod experiment;
mod models;
mod output;
mod raw;
mod realtime;
mod trajectory;

pub use error::ConfigError;
use error::Source;
pub use models::{ControllerModelSection, load_payload_file};
pub use output::check_new_log;
pub use realtime::RealtimeSection;
pub use trajectory::TrajectorySection;

/// Highest plant rate the loop supports [Hz].
pub const MAX_LOOP_RATE_HZ: f64 = 20_000.0;

/// Longest run [s] (about 11.6 days): `duration · rate` ticks and the
/// plant time in nanoseconds stay far inside `u64`.
pub const MAX_DURATION_S: f64 = 1e6;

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
    pub payload: Option<Payload>,
    pub controller: ControllerConfig,
    pub controller_model_section: ControllerModelSection,
    pub trajectory: TrajectorySection,
    pub out: Option<PathBuf>,
    /// The recorder replaces an existing log (`--force`; set by the command
    /// line, never by the file): see [`check_new_log`].
    pub replace_log: bool,
    /// `[safety]`: the plant's watchdog and safe mode.
    pub safety: Safety,
    /// `[observer]`: the momentum observer's per-joint gains `K_O` [1/s],
    /// when the file has the section or the law needs the observer.
    pub observer: Option<nalgebra::DVector<f64>>,
    /// `[[environment.plane]]`: the contact planes (empty: free space),
    /// with the warnings of their stability check.
    pub environment: Environment,
    /// `[sensor] frame`: index in the plant model's frames.
    pub sensor_frame: Option<usize>,
}

impl Experiment {
    /// Reads, parses and validates an experiment file.
    ///
    /// The file must be a regular file of at most
    /// [`crate::model::MAX_FILE_BYTES`] (refused before it is parsed) and
    /// UTF-8: the error names the line, the key (when the invalid byte is
    /// inside one) and the byte offset of the first invalid byte.
    pub fn load(path: &Path, overrides: &Overrides) -> Result<Self, ConfigError> {
        use crate::model::{MAX_FILE_BYTES, read_capped, text_of};
        let io = |source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        };
        let bytes = read_capped(path, MAX_FILE_BYTES, "experiment files").map_err(io)?;
        let text = text_of(bytes.clone()).map_err(|e| {
            // up to the invalid byte the lossy text has the same offsets
            let lossy = String::from_utf8_lossy(&bytes);
            ConfigError::Invalid {
                path: path.display().to_string(),
                line: Some(e.line),
                key: crate::model::diag::key_at(&lossy, e.offset)
                    .unwrap_or_else(|| "(encoding)".into()),
                message: e.to_string(),
            }
        })?;
        Self::from_str(&text, path, overrides)
    }

    /// Parses and validates experiment text; `path` names it in errors and
    /// relative paths inside resolve against its directory.
    ///
    /// Parse, validate each section next to its type, assemble; then build
    /// the controller once, so that every mistake in it or its reference is
    /// reported now, with its key.
    pub fn from_str(text: &str, path: &Path, overrides: &Overrides) -> Result<Self, ConfigError> {
        let src = Source::new(path, text);
        let raw: raw::RawFile =
            toml::from_str(text).map_err(|e| src.parse_error(&e, raw::TABLE_FIELDS))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let x = experiment::validate(raw.experiment, overrides, base, &src)?;
        let period = 1.0 / x.rate_hz;
        let realtime = realtime::validate(raw.realtime).map_err(src.in_section("realtime"))?;
        let plant = raw.plant.options();
        plant.validate(period).map_err(src.in_section("plant"))?;
        let payload = raw.plant.payload;
        let (mut plant_model, mut controller_model) = models::build(
            &x.robot,
            payload.as_ref(),
            &raw.controller_model,
            base,
            &x.q0,
            &src,
        )?;
        // Both models carry the plant's friction law: compensation and the
        // observer then cancel exactly the friction the plant applies.
        let shape = crate::model::FrictionShape {
            smoothing: plant.friction.smoothing,
            stribeck_velocity: plant.friction.stribeck_velocity,
        };
        plant_model.friction_shape = shape;
        controller_model.friction_shape = shape;
        let trajectory = TrajectorySection::validate(raw.trajectory)
            .map_err(|m| src.invalid(&["trajectory"], m))?;
        let out = output::resolve(overrides.out.as_ref(), x.out, &x.name, base, &src)?;
        let safety = safety::settings::validate(raw.safety, &plant_model, &x.q0, period)
            .map_err(src.in_section("safety"))?;
        let observer = match (raw.observer, raw.controller.needs_observer()) {
            (Some(o), _) => Some(o),
            (None, true) => Some(crate::control::ObserverConfig::default()),
            (None, false) => None,
        }
        .map(|o| o.gains(controller_model.dof(), period))
        .transpose()
        .map_err(src.in_section("observer"))?;
        let (environment, sensor_frame) = environment::validate(
            &raw.environment,
            raw.sensor.as_ref(),
            &plant_model,
            &x.q0,
            &plant,
            period,
            &src,
        )?;
        if raw.controller.needs_sensor() && sensor_frame.is_none() {
            return Err(src.invalid(
                &["controller", "force_source"],
                "\"sensor\" needs a force/torque sensor: add [sensor] frame = \"...\" \
                 (or use force_source = \"observer\")",
            ));
        }
        let exp = Experiment {
            path: path.to_path_buf(),
            text: text.to_string(),
            name: x.name,
            robot_path: x.robot_path,
            plant_model,
            controller_model,
            rate_hz: x.rate_hz,
            period_ns: (1e9 / x.rate_hz).round() as u64,
            duration: x.duration,
            ticks: (x.duration * x.rate_hz).round().max(1.0) as u64,
            clock: x.clock,
            q0: x.q0,
            realtime,
            plant,
            payload,
            controller: raw.controller,
            controller_model_section: raw.controller_model,
            trajectory,
            out,
            replace_log: false,
            safety,
            observer,
            environment,
            sensor_frame,
        };
        exp.build_controller()
            .map_err(|e| exp.locate_build_error(e, &src))?;
        Ok(exp)
    }

    /// A mistake found by building the controller, at its key: the line is
    /// the offending key's; the key named is the section (the message
    /// itself already says `controller.<field>`).
    fn locate_build_error(&self, e: BuildError, src: &Source) -> ConfigError {
        match e {
            BuildError::Trajectory(t) => {
                // the key the error is about, when the file has it
                let keys = [
                    "trajectory",
                    self.trajectory.table(),
                    trajectory::error_field(&t),
                ];
                let keys = match crate::model::diag::key_found(&self.text, &keys) {
                    true => &keys[..],
                    false => &keys[..2],
                };
                src.invalid(keys, t.to_string())
            }
            BuildError::Control(c) => src.invalid_at(
                &["controller", ControllerConfig::error_key(&c)],
                "controller",
                c.to_string(),
            ),
        }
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

    /// The momentum observer of `[observer]` on the controller's model
    /// (`None` without the section, unless the law needs one).
    pub fn build_observer(&self) -> Option<crate::control::MomentumObserver> {
        self.observer.as_ref().map(|k| {
            crate::control::MomentumObserver::new(self.controller_model.clone(), k.clone())
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::{WaitStrategy, sched};
    use crate::safety::settings::{damping_step, mass_matrix};
    use crate::safety::{
        DEFAULT_DAMPING_MAX_STEP, DEFAULT_DAMPING_TIME_CONSTANT, Reaction, Resume, default_damping,
    };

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

    /// `[plant.friction]` with a non-default shape: the plant applies it,
    /// and an exact controller model compensates exactly that friction
    /// (to 1e-12), not the default plant's.
    #[test]
    fn friction_compensation_has_the_plant_friction_shape() {
        use crate::control::ControlOutput;
        use crate::dynamics::friction::joint_friction;
        let text = r#"[experiment]
name = "t"
robot = "robots/ur5.toml"
rate_hz = 1000.0
duration = 1.0
clock = "lockstep"

[plant.friction]
smoothing = 0.05
stribeck_velocity = 0.37

[controller]
law = "pd_gravity"
kp = 100.0

[trajectory.joint]
type = "hold"
"#;
        let e = load(text).unwrap_or_else(|e| panic!("{e}"));
        let shape = crate::model::FrictionShape {
            smoothing: 0.05,
            stribeck_velocity: 0.37,
        };
        assert_eq!(e.plant_model.friction_shape, shape);
        assert_eq!(e.controller_model.friction_shape, shape);
        // the default shape is the default plant's
        let d = crate::sim::PlantFriction::default();
        assert_eq!(
            crate::model::FrictionShape::default(),
            crate::model::FrictionShape {
                smoothing: d.smoothing,
                stribeck_velocity: d.stribeck_velocity
            }
        );
        let n = e.plant_model.dof();
        let mut frictionless = e.clone();
        frictionless.controller_model = e.controller_model.clone().without_friction();
        let mut a = e.build_controller().unwrap();
        let mut b = frictionless.build_controller().unwrap();
        let q = e.q0.clone();
        let qd: Vec<f64> = (0..n).map(|i| 0.05 + 0.04 * i as f64).collect();
        let (mut oa, mut ob) = (ControlOutput::new(n), ControlOutput::new(n));
        a.compute(0.0, &q, &qd, &mut oa);
        b.compute(0.0, &q, &qd, &mut ob);
        let fr = &e.plant.friction;
        for (i, &qdi) in qd.iter().enumerate().take(n) {
            let f = &e.plant_model.joints[i].friction;
            // what the plant subtracts (sim::Plant's external torque)
            let plant = joint_friction(f, qdi, fr.smoothing, fr.stribeck_velocity);
            let default = joint_friction(f, qdi, d.smoothing, d.stribeck_velocity);
            assert!(
                (plant - default).abs() > 1e-3,
                "joint {i}: the shapes must differ"
            );
            let comp = oa.tau[i] - ob.tau[i];
            assert!((comp - plant).abs() < 1e-12, "joint {i}: {comp} vs {plant}");
        }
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
                17,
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
    fn safety_defaults() {
        let e = load(GOOD).unwrap();
        let s = &e.safety;
        assert_eq!(s.watchdog_ticks, 20); // 20 ms at 1 kHz
        assert_eq!(s.reaction, Reaction::Damp);
        assert_eq!(s.resume, Resume::Auto);
        assert_eq!(s.resume_ticks, 10);
        assert!(s.velocity_limit_trigger);
        let h = e.period();
        assert_eq!(s.damping, default_damping(&e.plant_model, &e.q0, h));
        assert_eq!(s.damping.len(), 2);
        // D = diag(M(q0)) / 0.1 s, stable with margin at 1 kHz
        let m = mass_matrix(&e.plant_model, &e.q0);
        for (i, d) in s.damping.iter().enumerate() {
            assert!((d - m[(i, i)] / DEFAULT_DAMPING_TIME_CONSTANT).abs() < 1e-12);
        }
        let step = damping_step(&m, &s.damping, h).unwrap();
        assert!(step > 0.0 && step <= DEFAULT_DAMPING_MAX_STEP, "{step}");
        // an empty table is the defaults too
        let e2 = load(&format!("{GOOD}[safety]\n")).unwrap();
        assert_eq!(e2.safety, e.safety);
    }

    #[test]
    fn default_damping_is_stable_at_slow_rates() {
        // at 1 Hz, diag(M)/0.1 s would remove 10× the velocity per tick:
        // the default is scaled down to the 0.5 margin
        let e = load(GOOD).unwrap();
        let d = default_damping(&e.plant_model, &e.q0, 1.0);
        let m = mass_matrix(&e.plant_model, &e.q0);
        let step = damping_step(&m, &d, 1.0).unwrap();
        assert!((step - DEFAULT_DAMPING_MAX_STEP).abs() < 1e-9, "{step}");
    }

    #[test]
    fn safety_values_are_read() {
        let text = format!(
            "{GOOD}[safety]\nwatchdog_ticks = 1\nreaction = \"hold\"\ndamping = [1.0, 2]\n\
             resume = \"never\"\nresume_ticks = 1\nvelocity_limit_trigger = false\n"
        );
        let s = load(&text).unwrap().safety;
        assert_eq!(
            s,
            Safety {
                watchdog_ticks: 1,
                reaction: Reaction::Hold,
                damping: vec![1.0, 2.0],
                resume: Resume::Never,
                resume_ticks: 1,
                velocity_limit_trigger: false,
            }
        );
        let one = load(&format!(
            "{GOOD}[safety]\nreaction = \"zero\"\ndamping = 4\n"
        ))
        .unwrap();
        assert_eq!(one.safety.damping, vec![4.0, 4.0]);
        assert_eq!(one.safety.reaction, Reaction::Zero);
        let zero = load(&format!("{GOOD}[safety]\ndamping = 0.0\n")).unwrap();
        assert_eq!(zero.safety.damping, vec![0.0, 0.0]);
    }

    #[test]
    fn bad_safety_values_name_file_line_and_key() {
        // (line appended after `[safety]`, text the message must contain);
        // the offending key is on line 17 of the file
        let cases: &[(&str, &[&str])] = &[
            ("watchdog_ticks = 0", &["safety.watchdog_ticks", "≥ 1"]),
            ("watchdog_ticks = -1", &["safety.watchdog_ticks", "u32"]),
            ("watchdog_ticks = 2.5", &["safety.watchdog_ticks", "u32"]),
            ("watchdog_ticks = \"3\"", &["safety.watchdog_ticks", "u32"]),
            (
                "reaction = \"brake\"",
                &["safety.reaction", "`damp`, `hold`"],
            ),
            ("reaction = 1", &["safety.reaction"]),
            ("damping = -1.0", &["safety.damping", "finite number ≥ 0"]),
            (
                "damping = [1.0, nan]",
                &["safety.damping", "entry 1 is NaN"],
            ),
            ("damping = inf", &["safety.damping", "entry 0 is inf"]),
            (
                "damping = [1.0, 2.0, 3.0]",
                &["safety.damping", "has 3 entries", "2 joints"],
            ),
            ("damping = []", &["safety.damping", "has 0 entries"]),
            (
                "damping = \"lots\"",
                &["safety.damping", "a number or an array"],
            ),
            ("damping = [1.0, \"x\"]", &["safety.damping"]),
            ("damping = 1e9", &["safety.damping", "unstable", "rate_hz"]),
            (
                "resume = \"sometimes\"",
                &["safety.resume", "`auto` or `never`"],
            ),
            ("resume_ticks = 0", &["safety.resume_ticks", "≥ 1"]),
            ("resume_ticks = 5000000000", &["safety.resume_ticks"]),
            (
                "velocity_limit_trigger = \"yes\"",
                &["safety.velocity_limit_trigger", "bool"],
            ),
            (
                "watchdog = 3",
                &["safety.watchdog", "unknown field", "watchdog_ticks"],
            ),
        ];
        for (line, fragments) in cases {
            let text = format!("{GOOD}\n[safety]\n{line}\n");
            let e = load(&text)
                .err()
                .unwrap_or_else(|| panic!("accepted: {line}"))
                .to_string();
            assert!(e.contains("test_experiment.toml:17: "), "{line}: {e}");
            for f in *fragments {
                assert!(e.contains(f), "{line}: {e:?} lacks {f:?}");
            }
        }
    }

    #[test]
    fn parser_errors_name_the_key() {
        let bad = GOOD.replacen("rate_hz = 1000.0", "rate_hz = \"fast\"", 1);
        let e = load(&bad).unwrap_err().to_string();
        assert!(
            e.contains("test_experiment.toml:4: experiment.rate_hz: invalid type"),
            "{e}"
        );
        let bad = GOOD.replacen("kp = 100.0", "kp = 100.0\nki = 1.0", 1);
        let e = load(&bad).unwrap_err().to_string();
        assert!(e.contains(":12: controller.ki: unknown field `ki`"), "{e}");
    }

    #[test]
    fn overrides_are_named_by_their_flag() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/test_experiment.toml");
        let o = Overrides {
            duration: Some(-1.0),
            ..Overrides::default()
        };
        let e = Experiment::from_str(GOOD, &path, &o)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test_experiment.toml: --duration (replacing experiment.duration)"),
            "{e}"
        );
        let o = Overrides {
            rate_hz: Some(1e6),
            ..Overrides::default()
        };
        let e = Experiment::from_str(GOOD, &path, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--rate") && e.contains("supported range"), "{e}");
        let o = Overrides {
            out: Some("/proc/nope/x.mcap".into()),
            ..Overrides::default()
        };
        let e = Experiment::from_str(GOOD, &path, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--out") && e.contains("/proc"), "{e}");
    }

    #[test]
    fn the_wait_strategy_is_read() {
        assert_eq!(
            load(GOOD).unwrap().realtime.wait,
            WaitStrategy::hybrid_default()
        );
        let w = |t: &str| load(&format!("{GOOD}[realtime]\n{t}\n")).map(|e| e.realtime.wait);
        assert_eq!(
            w("hybrid_margin_us = 50.0").unwrap(),
            WaitStrategy::Hybrid { margin_ns: 50_000 }
        );
        assert_eq!(
            w("wait = \"spin\"\nhybrid_margin_us = 50.0").unwrap(),
            WaitStrategy::Spin
        );
        assert_eq!(w("wait = \"event\"").unwrap(), WaitStrategy::Event);
        let e = w("wait = \"sleepy\"").unwrap_err().to_string();
        assert!(
            e.contains(
                ":16: realtime.wait: unknown variant `sleepy`, expected one of `event`, `spin`, \
                 `hybrid`"
            ),
            "{e}"
        );
        let a = |t: &str| {
            load(&format!("{GOOD}[realtime]\n{t}\n")).map(|e| e.realtime.answer_window_ns)
        };
        assert_eq!(a("").unwrap(), None);
        assert_eq!(a("answer_window_us = 12.5").unwrap(), Some(12_500));
        let e = a("answer_window_us = -3.0").unwrap_err().to_string();
        assert!(
            e.contains(":16: realtime.answer_window_us: must be ≥ 0"),
            "{e}"
        );
        let e = w("hybrid_margin_us = -1.0").unwrap_err().to_string();
        assert!(
            e.contains(":16: realtime.hybrid_margin_us: must be ≥ 0"),
            "{e}"
        );
    }

    #[test]
    fn cores_outside_the_affinity_mask_are_rejected() {
        // (the core list's wording: `rt::sched`'s tests)
        let cores = sched::usable_cores();
        assert!(!cores.is_empty());
        let bad = cores.last().unwrap() + 1;
        let text = format!("{GOOD}[realtime]\nplant_core = {bad}\n");
        let e = load(&text).unwrap_err().to_string();
        assert!(e.contains(":16: realtime.plant_core: core"), "{e}");
    }

    #[test]
    fn a_far_payload_is_rejected_not_lumped_into_an_infinite_inertia() {
        let text = format!("{GOOD}[plant.payload]\nmass = 2.0\ncom = [1e308, 0.0, 0.0]\n");
        let e = load(&text).unwrap_err().to_string();
        assert!(e.contains(":17: plant.payload.com: "), "{e}");
        assert!(e.contains("out of range"), "{e}");
        let near = format!("{GOOD}[plant.payload]\nmass = 2.0\ncom = [0.0, 0.0, 0.05]\n");
        let m = load(&near).unwrap().plant_model;
        assert!(
            m.bodies
                .iter()
                .all(|b| b.inertia_com.iter().all(|v| v.is_finite()))
        );
    }

    #[test]
    fn absurd_masses_are_rejected_before_they_overflow() {
        let text = format!("{GOOD}[plant.payload]\nmass = 1e308\n");
        let e = load(&text).unwrap_err().to_string();
        assert!(
            e.contains(":15: plant.payload: the plant's model has"),
            "{e}"
        );
        let text = format!("{GOOD}[controller_model]\nmass_scale = 1e308\n");
        let e = load(&text).unwrap_err().to_string();
        assert!(
            e.contains(":16: controller_model.mass_scale: the controller's model has"),
            "{e}"
        );
        let e = load(&GOOD.replacen("rate_hz = 1000.0", "rate_hz = -1e300", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("-1e300 Hz"), "{e}");
    }
}
