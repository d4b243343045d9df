//! The sections of what a real arm adds to the ideal plant
//! ([`crate::reality`]): `[link]`, `[sensor.joints]`, the F/T options of
//! `[sensor]`, `[actuator]`, `[[plant.payload_event]]` and
//! `[controller_model.tool]`; their raw structs and their validation,
//! every error at its `file:line: key`.
//!
//! ```toml
//! [link]
//! seed = 1                          # of both directions' loss and random delay
//! state = { delay_ticks = 2, loss = 0.01 }                   # plant → controller
//! command = { delay_ticks = [0, 3], loss = 0.02, mean_burst = 4.0 }   # bursts: Gilbert–Elliott
//!
//! [sensor]                          # the F/T sensor (frame) and its imperfections
//! frame = "panda_hand_tcp"
//! bias = [0.5, -0.3, 1.0, 0.0, 0.0, 0.01]   # [N, N m]
//! force_noise = 0.1                 # σ [N]
//! torque_noise = 0.005              # σ [N m]
//! cutoff_hz = 100.0                 # first-order low-pass
//! tool = { mass = 0.7, com = [0.0, 0.0, 0.05] }   # beyond the sensor: the plant carries it
//!
//! [sensor.joints]                   # what the controller measures of the joints
//! counts_per_revolution = 524288    # encoder (revolute joints)
//! q_noise = 1e-5                    # σ [rad], one or one per joint
//! qd_noise = 0.0                    # σ [rad/s]
//! q_bias = 0.0                      # [rad]
//! velocity = "filtered"             # "true" | "difference" | "filtered"
//! cutoff_hz = 100.0                 # of "filtered"
//! seed = 2
//!
//! [actuator]
//! bandwidth_hz = 50.0               # first-order torque lag
//! torque_resolution = 0.01          # [N m]
//!
//! [[plant.payload_event]]           # attach or release a payload during the run
//! t = 2.0
//! action = "attach"                 # or "release" (frame only)
//! frame = "panda_hand_tcp"          # default: the end effector
//! mass = 1.0
//! com = [0.0, 0.0, 0.05]
//! tell_controller = false           # libfranka's setLoad
//!
//! [controller_model.tool]           # the tool the controller compensates in the wrench
//! mass = 0.7
//! com = [0.0, 0.0, 0.05]
//! ```

use serde::Deserialize;

use super::error::{ConfigError, Source};
use super::raw::RawSensor;
use crate::model::{Model, Payload};
use crate::reality::{
    ActuatorConfig, Delay, FtSensingConfig, JointSensingConfig, LinkDirection, Loss, PayloadEvent,
    PayloadSchedule, Reality, Tool, VelocitySource,
};

/// `[link]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLink {
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub state: Option<RawDirection>,
    #[serde(default)]
    pub command: Option<RawDirection>,
}

/// `[link.state]`, `[link.command]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDirection {
    #[serde(default)]
    pub delay_ticks: Option<DelayTicks>,
    #[serde(default)]
    pub loss: f64,
    #[serde(default)]
    pub mean_burst: Option<f64>,
}

/// A fixed delay or `[min, max]`.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub(super) enum DelayTicks {
    Fixed(u32),
    Range([u32; 2]),
}

/// One number for every joint, or one per joint.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub(super) enum PerJoint {
    One(f64),
    Each(Vec<f64>),
}

impl PerJoint {
    fn expand(v: &Option<PerJoint>, n: usize) -> Result<Vec<f64>, String> {
        match v {
            None => Ok(vec![0.0; n]),
            Some(PerJoint::One(x)) => Ok(vec![*x; n]),
            Some(PerJoint::Each(e)) if e.len() == n => Ok(e.clone()),
            Some(PerJoint::Each(e)) => {
                Err(format!("has {} entries, the robot has {n} joints", e.len()))
            }
        }
    }
}

/// `[sensor]`: the F/T sensor's frame and options, and `[sensor.joints]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSensorSection {
    #[serde(default)]
    pub frame: Option<String>,
    #[serde(default)]
    pub bias: Option<[f64; 6]>,
    #[serde(default)]
    pub force_noise: f64,
    #[serde(default)]
    pub torque_noise: f64,
    #[serde(default)]
    pub cutoff_hz: Option<f64>,
    #[serde(default)]
    pub tool: Option<Tool>,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub joints: Option<RawJointSensing>,
}

impl RawSensorSection {
    /// The F/T sensor's frame (what `config::environment` checks).
    pub fn ft_sensor(&self) -> Option<RawSensor> {
        self.frame.clone().map(|frame| RawSensor { frame })
    }
}

/// `[sensor.joints]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawJointSensing {
    #[serde(default)]
    pub counts_per_revolution: Option<u64>,
    #[serde(default)]
    pub q_noise: Option<PerJoint>,
    #[serde(default)]
    pub qd_noise: Option<PerJoint>,
    #[serde(default)]
    pub q_bias: Option<PerJoint>,
    #[serde(default)]
    pub velocity: VelocitySource,
    #[serde(default)]
    pub cutoff_hz: f64,
    #[serde(default)]
    pub seed: u64,
}

/// `[actuator]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawActuator {
    #[serde(default)]
    pub bandwidth_hz: Option<f64>,
    #[serde(default)]
    pub torque_resolution: Option<f64>,
}

/// What [`validate`] reads.
pub(super) struct RawReality<'a> {
    pub link: &'a RawLink,
    pub sensor: Option<&'a RawSensorSection>,
    pub actuator: &'a RawActuator,
    pub payload_events: &'a [PayloadEvent],
    pub controller_tool: Option<&'a Tool>,
}

/// The models for the experiment (`sensor_frame`: the F/T sensor's frame
/// as written), and the plant's and the controller's
/// models with the tool: the plant carries `[sensor] tool` at the sensor
/// frame, the controller's model `[controller_model.tool]` (its belief).
/// `robot` is the robot as its file describes it, `payload` the
/// `[plant.payload]`, `ticks` the run's length.
#[allow(clippy::too_many_arguments)]
pub(super) fn validate(
    raw: RawReality<'_>,
    robot: &Model,
    payload: Option<&Payload>,
    models: (Model, Model),
    sensor_frame: Option<&str>,
    period: f64,
    ticks: u64,
    src: &Source,
) -> Result<(Reality, Model, Model), ConfigError> {
    let sensor_frame = match sensor_frame {
        None => None,
        Some(name) => Some(robot.frame_index(name).ok_or_else(|| {
            let known: Vec<&str> = robot.frames.iter().map(|f| f.name.as_str()).collect();
            src.invalid(
                &["sensor", "frame"],
                format!("unknown frame {name:?}; known frames: {}", known.join(", ")),
            )
        })?),
    };
    let link_state = direction(raw.link.state.as_ref(), "state", src)?;
    let link_command = direction(raw.link.command.as_ref(), "command", src)?;
    let n = robot.dof();
    let joints = match raw.sensor.and_then(|s| s.joints.as_ref()) {
        None => None,
        Some(j) => Some(joint_sensing(j, n, period, src)?),
    };
    let ft = match raw.sensor {
        None => FtSensingConfig::default(),
        Some(s) => {
            let c = FtSensingConfig {
                bias: s.bias.unwrap_or([0.0; 6]),
                force_noise: s.force_noise,
                torque_noise: s.torque_noise,
                cutoff_hz: s.cutoff_hz,
                tool: s.tool,
                seed: s.seed,
            };
            c.validate(period)
                .map_err(|(k, m)| match k.split_once('.') {
                    Some((a, b)) => src.invalid(&["sensor", a, b], m),
                    None => src.invalid(&["sensor", k], m),
                })?;
            if !c.is_exact() && s.frame.is_none() {
                return Err(src.invalid(
                    &["sensor", "frame"],
                    "the F/T options (bias, noise, cutoff_hz, tool) need the sensor's frame",
                ));
            }
            c
        }
    };
    let actuator = ActuatorConfig {
        bandwidth_hz: raw.actuator.bandwidth_hz,
        torque_resolution: raw.actuator.torque_resolution,
    };
    actuator.validate().map_err(src.in_section("actuator"))?;
    if let Some(t) = raw.controller_tool {
        t.validate()
            .map_err(|(k, m)| src.invalid(&["controller_model", "tool", k], m))?;
        if sensor_frame.is_none() {
            return Err(src.invalid(
                &["controller_model", "tool"],
                "compensating a tool needs the F/T sensor it is mounted on: add [sensor] frame",
            ));
        }
    }
    // the tools as payloads at the sensor frame
    let tool_payload = |t: &Tool, frame: usize| Payload {
        mass: t.mass,
        com: t.com,
        inertia: None,
        frame: Some(robot.frames[frame].name.clone()),
    };
    let plant_tool = ft
        .tool
        .zip(sensor_frame)
        .map(|(t, f)| (f, tool_payload(&t, f)));
    let (mut plant_model, mut controller_model) = models;
    if let Some((_, p)) = &plant_tool {
        plant_model = p
            .attach_to(plant_model)
            .map_err(|(k, m)| src.invalid(&["sensor", "tool", k], m))?;
    }
    if let (Some(t), Some(f)) = (raw.controller_tool, sensor_frame) {
        controller_model = tool_payload(t, f)
            .attach_to(controller_model)
            .map_err(|(k, m)| src.invalid(&["controller_model", "tool", k], m))?;
    }
    let permanent: Vec<(usize, Payload)> = plant_tool.into_iter().collect();
    let payload = PayloadSchedule::build(
        robot,
        &permanent,
        payload,
        raw.payload_events,
        period,
        ticks,
    )
    .map_err(|(i, k, m)| {
        let row = format!("payload_event[{i}]");
        src.invalid(&["plant", &row, k], m)
    })?;
    if let Some(i) = payload.changes().iter().position(|c| c.tell_controller) {
        let row = format!("payload_event[{i}]");
        return Err(src.invalid(
            &["plant", &row, "tell_controller"],
            "telling the controller (setLoad) is not supported yet: the controller keeps \
             its model; leave tell_controller = false",
        ));
    }
    Ok((
        Reality {
            link_state,
            link_command,
            link_seed: raw.link.seed,
            joints,
            ft,
            actuator,
            payload,
            controller_tool: raw.controller_tool.copied(),
        },
        plant_model,
        controller_model,
    ))
}

fn direction(
    raw: Option<&RawDirection>,
    name: &'static str,
    src: &Source,
) -> Result<LinkDirection, ConfigError> {
    let Some(r) = raw else {
        return Ok(LinkDirection::PERFECT);
    };
    let delay = match r.delay_ticks {
        None => Delay::NONE,
        Some(DelayTicks::Fixed(d)) => Delay::fixed(d),
        Some(DelayTicks::Range([min, max])) => Delay { min, max },
    };
    let loss = match r.mean_burst {
        _ if r.loss == 0.0 => Loss::None,
        None => Loss::Bernoulli { p: r.loss },
        Some(mean_burst) => Loss::GilbertElliott {
            p: r.loss,
            mean_burst,
        },
    };
    if r.mean_burst.is_some() && r.loss == 0.0 {
        return Err(src.invalid(
            &["link", name, "mean_burst"],
            "a mean burst length needs a loss rate: set loss",
        ));
    }
    let d = LinkDirection { delay, loss };
    d.validate()
        .map_err(|(k, m)| src.invalid(&["link", name, k], m))?;
    Ok(d)
}

fn joint_sensing(
    j: &RawJointSensing,
    n: usize,
    period: f64,
    src: &Source,
) -> Result<JointSensingConfig, ConfigError> {
    let key = |k: &'static str| ["sensor", "joints", k];
    let per = |v: &Option<PerJoint>, k: &'static str| {
        PerJoint::expand(v, n).map_err(|m| src.invalid(&key(k), m))
    };
    let c = JointSensingConfig {
        counts_per_revolution: j.counts_per_revolution,
        q_noise: per(&j.q_noise, "q_noise")?,
        qd_noise: per(&j.qd_noise, "qd_noise")?,
        q_bias: per(&j.q_bias, "q_bias")?,
        velocity: j.velocity,
        cutoff_hz: j.cutoff_hz,
        seed: j.seed,
    };
    c.validate(period)
        .map_err(|(k, m)| src.invalid(&key(k), m))?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::config::{Experiment, Overrides};
    use crate::reality::{Delay, Loss, PayloadAction, VelocitySource};

    /// The planar 2R with every reality section.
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

[link]
seed = 4
state = { delay_ticks = 2, loss = 0.01 }
command = { delay_ticks = [1, 3], loss = 0.02, mean_burst = 4.0 }

[sensor]
frame = "tip"
bias = [0.5, -0.3, 1.0, 0.0, 0.0, 0.01]
force_noise = 0.1
torque_noise = 0.005
cutoff_hz = 100.0
tool = { mass = 0.5, com = [0.0, 0.0, 0.05] }

[sensor.joints]
counts_per_revolution = 4096
q_noise = [1e-5, 2e-5]
qd_noise = 0.001
velocity = "filtered"
cutoff_hz = 100.0

[actuator]
bandwidth_hz = 50.0
torque_resolution = 0.01

[[plant.payload_event]]
t = 0.5
action = "attach"
mass = 1.0
com = [0.0, 0.0, 0.05]

[[plant.payload_event]]
t = 0.8
action = "release"

[controller_model.tool]
mass = 0.5
com = [0.0, 0.0, 0.05]
"#;

    fn load(text: &str) -> Result<Experiment, crate::config::ConfigError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/test_experiment.toml");
        Experiment::from_str(text, &path, &Overrides::default())
    }

    #[test]
    fn every_section_is_read() {
        let e = load(GOOD).unwrap_or_else(|e| panic!("{e}"));
        let r = &e.reality;
        assert_eq!(r.link_seed, 4);
        assert_eq!(r.link_state.delay, Delay::fixed(2));
        assert_eq!(r.link_state.loss, Loss::Bernoulli { p: 0.01 });
        assert_eq!(r.link_command.delay, Delay { min: 1, max: 3 });
        assert_eq!(
            r.link_command.loss,
            Loss::GilbertElliott {
                p: 0.02,
                mean_burst: 4.0
            }
        );
        let j = r.joints.as_ref().unwrap();
        assert_eq!(j.counts_per_revolution, Some(4096));
        assert_eq!(j.q_noise, [1e-5, 2e-5]);
        assert_eq!(j.qd_noise, [0.001, 0.001]);
        assert_eq!(j.q_bias, [0.0, 0.0]);
        assert_eq!(j.velocity, VelocitySource::Filtered);
        assert_eq!(r.ft.bias[2], 1.0);
        assert_eq!(r.ft.tool.unwrap().mass, 0.5);
        assert_eq!(r.actuator.bandwidth_hz, Some(50.0));
        let c = r.payload.changes();
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].tick, c[0].action), (500, PayloadAction::Attach));
        assert_eq!((c[1].tick, c[1].action), (800, PayloadAction::Release));
        // the plant carries the tool; the controller's model knows it
        let robot = crate::model::robot_file::load_model(&e.robot_path).unwrap();
        assert!((e.plant_model.total_mass() - robot.total_mass() - 0.5).abs() < 1e-12);
        assert_eq!(
            e.controller_model.fingerprint(),
            e.plant_model.fingerprint()
        );
        // after the release the plant's model is the one with the tool only
        assert_eq!(c[1].model.fingerprint(), e.plant_model.fingerprint());
        assert!(!r.is_ideal());
        // an experiment without the sections is ideal
        let plain = GOOD.split("[link]").next().unwrap();
        let e = load(plain).unwrap();
        assert!(e.reality.is_ideal());
        assert!(e.reality.joints.is_none() && e.sensor_frame.is_none());
    }

    #[test]
    fn bad_values_name_file_line_and_key() {
        // (replace, with, marker of the expected line, key, text)
        let cases: &[(&str, &str, &str, &str, &str)] = &[
            (
                "state = { delay_ticks = 2, loss = 0.01 }",
                "state = { delay_ticks = 2, loss = 1.5 }",
                "loss = 1.5",
                "link.state.loss",
                "not a probability",
            ),
            (
                "mean_burst = 4.0",
                "mean_burst = 0.5",
                "mean_burst = 0.5",
                "link.command.mean_burst",
                "≥ 1",
            ),
            (
                "delay_ticks = [1, 3]",
                "delay_ticks = [3, 1]",
                "delay_ticks = [3, 1]",
                "link.command.delay_ticks",
                "min ≤ max",
            ),
            (
                "force_noise = 0.1",
                "force_noise = -0.1",
                "force_noise = -0.1",
                "sensor.force_noise",
                "≥ 0",
            ),
            (
                "tool = { mass = 0.5,",
                "tool = { mass = -0.5,",
                "tool = { mass = -0.5",
                "sensor.tool.mass",
                "≥ 0",
            ),
            (
                "counts_per_revolution = 4096",
                "counts_per_revolution = 0",
                "counts_per_revolution = 0",
                "sensor.joints.counts_per_revolution",
                "resolution of 0",
            ),
            (
                "q_noise = [1e-5, 2e-5]",
                "q_noise = [1e-5, -2e-5]",
                "q_noise = [1e-5, -2e-5]",
                "sensor.joints.q_noise",
                "σ of joint 1",
            ),
            (
                "q_noise = [1e-5, 2e-5]",
                "q_noise = [1e-5]",
                "q_noise = [1e-5]",
                "sensor.joints.q_noise",
                "has 1 entries",
            ),
            (
                "qd_noise = 0.001",
                "qd_noise = -0.001",
                "qd_noise = -0.001",
                "sensor.joints.qd_noise",
                "≥ 0",
            ),
            (
                "velocity = \"filtered\"\ncutoff_hz = 100.0",
                "velocity = \"filtered\"\ncutoff_hz = 900.0",
                "cutoff_hz = 900.0",
                "sensor.joints.cutoff_hz",
                "half the loop rate",
            ),
            (
                "velocity = \"filtered\"",
                "velocity = \"guessed\"",
                "velocity = \"guessed\"",
                "sensor.joints.velocity",
                "unknown variant",
            ),
            (
                "bandwidth_hz = 50.0",
                "bandwidth_hz = 0.0",
                "bandwidth_hz = 0.0",
                "actuator.bandwidth_hz",
                "> 0",
            ),
            (
                "torque_resolution = 0.01",
                "torque_resolution = 0.0",
                "torque_resolution = 0.0",
                "actuator.torque_resolution",
                "resolution of 0",
            ),
            (
                "t = 0.8",
                "t = 1.8",
                "t = 1.8",
                "plant.payload_event[1].t",
                "outside the run",
            ),
            (
                "t = 0.5\naction = \"attach\"",
                "t = 0.5\naction = \"attach\"\nframe = \"hand\"",
                "frame = \"hand\"",
                "plant.payload_event[0].frame",
                "unknown frame \"hand\"",
            ),
            (
                "t = 0.8\naction = \"release\"",
                "t = 0.8\naction = \"release\"\nframe = \"link2\"",
                "frame = \"link2\"",
                "plant.payload_event[1].frame",
                "no payload is attached",
            ),
            (
                "t = 0.8\naction = \"release\"",
                "t = 0.8\naction = \"release\"\ntell_controller = true",
                "tell_controller = true",
                "plant.payload_event[1].tell_controller",
                "not supported",
            ),
            (
                "[controller_model.tool]\nmass = 0.5",
                "[controller_model.tool]\nmass = -0.5",
                "mass = -0.5",
                "controller_model.tool.mass",
                "≥ 0",
            ),
            (
                "frame = \"tip\"\nbias",
                "bias",
                "[sensor]",
                "sensor.frame",
                "need the sensor's frame",
            ),
            (
                "seed = 4",
                "seed = 4\nlatency = 3",
                "latency = 3",
                "link.latency",
                "unknown field",
            ),
        ];
        for (from, to, marker, key, text) in cases {
            assert!(GOOD.contains(from), "{from}");
            let bad = GOOD.replacen(from, to, 1);
            let line = bad.lines().position(|l| l.contains(marker)).unwrap() + 1;
            let e = load(&bad)
                .err()
                .unwrap_or_else(|| panic!("accepted: {to}"))
                .to_string();
            let want = format!("test_experiment.toml:{line}: {key}: ");
            assert!(e.contains(&want), "{to:?}: {e:?} lacks {want:?}");
            assert!(e.contains(text), "{to:?}: {e:?} lacks {text:?}");
        }
    }
}
