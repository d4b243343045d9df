//! `[experiment]`: the name, the robot, the rate, the duration, the clock
//! and the initial state, with the command line's [`Overrides`] applied.

use std::path::{Path, PathBuf};

use super::error::{ConfigError, Source};
use super::raw::RawExperiment;
use super::{ClockMode, MAX_DURATION_S, MAX_LOOP_RATE_HZ, Overrides};
use crate::model::{Model, ModelError, fmt_num as num};

/// `[experiment]`, validated (but `out`: [`super::output::resolve`]).
pub(super) struct ExperimentSection {
    pub name: String,
    pub robot_path: PathBuf,
    /// The robot as its file describes it.
    pub robot: Model,
    pub rate_hz: f64,
    pub duration: f64,
    pub clock: ClockMode,
    pub q0: Vec<f64>,
    /// `out` as written.
    pub out: Option<PathBuf>,
}

/// Validates `[experiment]`, with `overrides` in place of the file's
/// values; `base` is the experiment file's directory.
pub(super) fn validate(
    raw: RawExperiment,
    overrides: &Overrides,
    base: &Path,
    src: &Source,
) -> Result<ExperimentSection, ConfigError> {
    let key = |k: &'static str| ["experiment", k];
    // the name becomes part of the iceoryx2 service names: their rule
    if crate::ipc::validate_experiment_name(&raw.name).is_err() {
        return Err(src.invalid(
            &key("name"),
            format!(
                "{:?} must be 1 to {} ASCII letters, digits, '_' or '-'",
                raw.name,
                crate::ipc::names::MAX_EXPERIMENT_NAME_LEN
            ),
        ));
    }
    // the command line's value if given (errors then name the flag)
    let number = |file: f64, given: Option<f64>, flag, k, check: fn(f64) -> Option<String>| {
        let v = given.unwrap_or(file);
        match check(v) {
            None => Ok(v),
            Some(m) => Err(src.value(given.map(|_| flag), &key(k), m)),
        }
    };
    let rate_hz = number(raw.rate_hz, overrides.rate_hz, "--rate", "rate_hz", |v| {
        (!(v.is_finite() && (1.0..=MAX_LOOP_RATE_HZ).contains(&v))).then(|| {
            format!(
                "{} Hz is outside the supported range 1 … {MAX_LOOP_RATE_HZ} Hz",
                num(v)
            )
        })
    })?;
    let duration = number(
        raw.duration,
        overrides.duration,
        "--duration",
        "duration",
        |v| {
            if !(v.is_finite() && v > 0.0) {
                Some(format!(
                    "must be a positive number of seconds, not {}",
                    num(v)
                ))
            } else if v > MAX_DURATION_S {
                Some(format!(
                    "{} s is longer than the longest run, {} s (about 11.6 days)",
                    num(v),
                    num(MAX_DURATION_S)
                ))
            } else {
                None
            }
        },
    )?;
    let robot_path = base.join(&raw.robot);
    let robot = load_robot(&robot_path, src)?;
    let q0 = initial_state(raw.q0, &robot).map_err(|m| src.invalid(&key("q0"), m))?;
    Ok(ExperimentSection {
        name: raw.name,
        robot_path,
        robot,
        rate_hz,
        duration,
        clock: overrides.clock.unwrap_or(raw.clock),
        q0,
        out: raw.out,
    })
}

/// The robot file at `path`; errors: the robot file's own, or one about
/// `experiment.robot` (a file that is no robot file, or cannot be read, or
/// a robot with too many joints).
fn load_robot(path: &Path, src: &Source) -> Result<Model, ConfigError> {
    let err = |message: String| src.invalid(&["experiment", "robot"], message);
    if !matches!(
        path.extension().and_then(|e| e.to_str()),
        Some("urdf" | "toml")
    ) {
        return Err(err(format!(
            "{}: expected a .urdf or .toml robot file",
            path.display()
        )));
    }
    let robot = crate::model::robot_file::load_model(path).map_err(|e| match e {
        ModelError::Io { source, .. } => err(format!(
            "cannot read robot file {}: {source}",
            path.display()
        )),
        other => ConfigError::Model(other),
    })?;
    let n = robot.dof();
    if n > crate::ipc::MAX_DOF {
        return Err(err(format!(
            "the robot has {n} joints; at most {} are supported",
            crate::ipc::MAX_DOF
        )));
    }
    Ok(robot)
}

/// `q0` (default: zeros) for `robot`: one finite entry per joint, within
/// the joint's limits; errors: the message about `experiment.q0`.
fn initial_state(q0: Option<Vec<f64>>, robot: &Model) -> Result<Vec<f64>, String> {
    let n = robot.dof();
    let q0 = q0.unwrap_or_else(|| vec![0.0; n]);
    if q0.len() != n {
        return Err(format!(
            "has {} entries, the robot has {n} joints",
            q0.len()
        ));
    }
    if q0.iter().any(|v| !v.is_finite()) {
        return Err("must be finite".into());
    }
    for (i, (v, j)) in q0.iter().zip(&robot.joints).enumerate() {
        if *v < j.limits.lower || *v > j.limits.upper {
            return Err(format!(
                "q0[{i}] = {} is outside the limits [{}, {}] of joint {}",
                num(*v),
                j.limits.lower,
                j.limits.upper,
                j.name
            ));
        }
    }
    Ok(q0)
}
