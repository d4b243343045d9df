//! `[[environment.plane]]` and `[sensor]`: the contact planes
//! ([`Environment::new`] checks them against the plant's model, `q0` and
//! the integration step) and the force/torque sensor's frame, with every
//! error at its `environment.plane[i].key`.

use super::error::{ConfigError, Source};
use super::raw::{RawEnvironment, RawSensor};
use crate::ipc::telemetry::MAX_CONTACTS;
use crate::model::Model;
use crate::sim::{Environment, PlantOptions};

/// The plant's environment and the sensor's frame index.
pub(super) fn validate(
    env: &RawEnvironment,
    sensor: Option<&RawSensor>,
    model: &Model,
    q0: &[f64],
    plant: &PlantOptions,
    period: f64,
    src: &Source,
) -> Result<(Environment, Option<usize>), ConfigError> {
    if env.plane.len() > MAX_CONTACTS {
        return Err(src.invalid(
            &["environment", "plane"],
            format!(
                "{} contact planes, the telemetry carries at most {MAX_CONTACTS}",
                env.plane.len()
            ),
        ));
    }
    let h = period / plant.substeps.max(1) as f64;
    let environment = Environment::new(model, &env.plane, q0, plant.integrator, h).map_err(
        |(i, key, message)| {
            let row = format!("plane[{i}]");
            src.invalid(&["environment", &row, key], message)
        },
    )?;
    let sensor = match sensor {
        Some(s) => Some(model.frame_index(&s.frame).ok_or_else(|| {
            let known: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).collect();
            src.invalid(
                &["sensor", "frame"],
                format!(
                    "unknown frame {:?}; known frames: {}",
                    s.frame,
                    known.join(", ")
                ),
            )
        })?),
        None => None,
    };
    Ok((environment, sensor))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::config::{Experiment, Overrides};

    /// The planar 2R at q0 = [0, 1.5]: its tip is at (0.535, 0.499, 0),
    /// 6.5 mm before the wall.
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

[[environment.plane]]
frame = "tip"
point = [0.542, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
stiffness = 1.0e4
damping = 30.0
friction = 0.3

[[environment.plane]]
frame = "link2"
point = [0.0, -0.2, 0.0]
normal = [0.0, 1.0, 0.0]
stiffness = 5.0e3

[sensor]
frame = "tip"
"#;

    fn load(text: &str) -> Result<Experiment, crate::config::ConfigError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/test_experiment.toml");
        Experiment::from_str(text, &path, &Overrides::default())
    }

    #[test]
    fn planes_and_the_sensor_are_read() {
        let e = load(GOOD).unwrap_or_else(|e| panic!("{e}"));
        let env = &e.environment;
        assert_eq!(env.planes.len(), 2);
        let tip = e.plant_model.frame_index("tip").unwrap();
        assert_eq!(env.planes[0].frame, tip);
        assert_eq!(env.planes[0].stiffness, 1.0e4);
        assert_eq!(env.planes[0].friction, 0.3);
        assert_eq!(env.planes[1].damping, 0.0);
        assert_eq!(
            env.planes[1].slip_velocity,
            crate::sim::contact::DEFAULT_SLIP_VELOCITY
        );
        assert_eq!(e.sensor_frame, Some(tip));
        // the effective mass along the wall's normal is finite and positive
        assert!(env.effective_mass[0] > 0.0 && env.effective_mass[0].is_finite());
        assert!(env.warnings.is_empty(), "{:?}", env.warnings);
        let free = GOOD.split("[[environment.plane]]").next().unwrap();
        let e = load(free).unwrap();
        assert!(e.environment.is_empty() && e.sensor_frame.is_none());
    }

    #[test]
    fn bad_planes_name_file_line_and_key() {
        // (replace, with, marker of the expected line, key, text)
        let cases: &[(&str, &str, &str, &str, &str)] = &[
            (
                "normal = [-1.0, 0.0, 0.0]",
                "normal = [0.0, 0.0, 0.0]",
                "normal = [0.0, 0.0, 0.0]",
                "environment.plane[0].normal",
                "has length 0",
            ),
            (
                "normal = [-1.0, 0.0, 0.0]",
                "normal = [-1.0, 1.0, 0.0]",
                "normal = [-1.0, 1.0",
                "environment.plane[0].normal",
                "must be a unit vector",
            ),
            (
                "stiffness = 5.0e3",
                "stiffness = -5.0e3",
                "stiffness = -5.0e3",
                "environment.plane[1].stiffness",
                "> 0 [N/m]",
            ),
            (
                "damping = 30.0",
                "damping = -1.0",
                "damping = -1.0",
                "environment.plane[0].damping",
                "≥ 0 [N s/m]",
            ),
            (
                "friction = 0.3",
                "friction = nan",
                "friction = nan",
                "environment.plane[0].friction",
                "≥ 0",
            ),
            (
                "frame = \"link2\"",
                "frame = \"elbow\"",
                "frame = \"elbow\"",
                "environment.plane[1].frame",
                "unknown frame \"elbow\"; known frames: ",
            ),
            (
                "point = [0.542, 0.0, 0.0]",
                "point = [0.5, 0.0, 0.0]",
                "point = [0.5, 0.0",
                "environment.plane[0].point",
                "mm inside the plane at q0",
            ),
            (
                "stiffness = 1.0e4",
                "stiffness = 1.0e9",
                "stiffness = 1.0e9",
                "environment.plane[0].stiffness",
                "unstable",
            ),
            (
                "friction = 0.3",
                "friction = 0.3\nstiction = 1.0",
                "stiction",
                "environment.plane[0].stiction",
                "unknown field",
            ),
            (
                "stiffness = 5.0e3",
                "stiffness = \"soft\"",
                "stiffness = \"soft\"",
                "environment.plane[1].stiffness",
                "invalid type",
            ),
            (
                "[sensor]\nframe = \"tip\"",
                "[sensor]\nframe = \"wrist\"",
                "frame = \"wrist\"",
                "sensor.frame",
                "unknown frame \"wrist\"",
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

    #[test]
    fn the_stability_refusal_states_the_numbers() {
        let bad = GOOD.replacen("stiffness = 1.0e4", "stiffness = 1.0e9", 1);
        let e = load(&bad).unwrap_err().to_string();
        for f in [
            "effective mass m = ",
            "ω h = √(k/m) h = ",
            "ρ = ",
            "plant.substeps",
        ] {
            assert!(e.contains(f), "{e} lacks {f:?}");
        }
        // enough substeps make the same wall stable
        let sub = format!("{bad}\n[plant]\nsubsteps = 100\n");
        let e = load(&sub).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(e.environment.planes[0].stiffness, 1.0e9);
        // and a poorly resolved but stable wall warns
        let stiff = GOOD.replacen("stiffness = 1.0e4", "stiffness = 2.0e6", 1);
        let e = load(&stiff).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            e.environment.warnings.len(),
            1,
            "{:?}",
            e.environment.warnings
        );
        assert!(e.environment.warnings[0].contains("environment.plane[0]"));
    }

    #[test]
    fn too_many_planes_are_refused() {
        let plane = GOOD
            .split("[sensor]")
            .next()
            .unwrap()
            .split_once("[[environment.plane]]")
            .unwrap()
            .1;
        let mut text = GOOD.to_string();
        for _ in 0..2 {
            text.push_str("\n[[environment.plane]]");
            text.push_str(plane);
        }
        // 2 + 2·2 = 6 planes
        let e = load(&text).unwrap_err().to_string();
        assert!(e.contains("environment.plane: 6 contact planes"), "{e}");
    }
}
