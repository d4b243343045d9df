//! The plant's and the controller's models of an experiment: the robot
//! with the payload ([`Payload::attach_to`]), and the controller's variant
//! of it (`[controller_model]`), both checked to give finite dynamics at
//! `q0`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::{ConfigError, Source};
use crate::dynamics::{self, Data};
use crate::model::{Model, Payload};

/// `[controller_model]`: how the controller's model differs from the
/// plant's (robustness experiments).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerModelSection {
    /// Factor on every body's mass and inertia.
    pub mass_scale: f64,
    /// Whether the controller's model includes the plant's payload.
    pub knows_payload: bool,
    /// Whether the controller's model keeps the friction parameters.
    pub friction: bool,
    /// A file with a `[plant.payload]` table (as `torqueloop identify
    /// --payload-of FRAME --out FILE` writes it), relative to the
    /// experiment file: the controller's model carries that payload
    /// instead of the plant's (needs `knows_payload = false`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub payload_file: Option<PathBuf>,
    /// `[controller_model.tool]`: the tool beyond the F/T sensor as the
    /// controller knows it (`config::reality`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tool: Option<crate::reality::Tool>,
}

impl Default for ControllerModelSection {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            knows_payload: true,
            friction: true,
            payload_file: None,
            tool: None,
        }
    }
}

impl ControllerModelSection {
    /// True when the controller's model is the plant's.
    pub fn is_exact(&self, has_payload: bool) -> bool {
        self.mass_scale == 1.0
            && self.friction
            && (self.knows_payload || !has_payload)
            && self.payload_file.is_none()
    }

    /// Checks the section; errors: (key in `[controller_model]`, message).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.mass_scale.is_finite() && self.mass_scale > 0.0) {
            return Err(("mass_scale", "must be a positive number".into()));
        }
        if self.payload_file.is_some() && self.knows_payload {
            return Err((
                "payload_file",
                "the controller's model carries the payload of this file instead of the \
                 plant's: set knows_payload = false"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// The `[plant.payload]` table of a payload file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PayloadFile {
    plant: PayloadFilePlant,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PayloadFilePlant {
    payload: Payload,
}

/// The payload of `path` (a file with only a `[plant.payload]` table);
/// the error says what is wrong with the file, with its line.
pub fn load_payload_file(path: &Path) -> Result<Payload, String> {
    let text = crate::model::read_text(path).map_err(|e| format!("{}: {e}", path.display()))?;
    toml::from_str::<PayloadFile>(&text)
        .map(|f| f.plant.payload)
        .map_err(|e| {
            let line = e.span().map(|r| {
                1 + text.as_bytes()[..r.start.min(text.len())]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count()
            });
            let at = line.map_or(String::new(), |l| format!(":{l}"));
            format!(
                "{}{at}: {} (expected a [plant.payload] table, as `torqueloop identify \
                 --payload-of FRAME --out FILE` writes it)",
                path.display(),
                e.message()
            )
        })
}

/// The plant's model (`robot` with `payload`) and the controller's (as
/// `section` says, its `payload_file` relative to `base`), both with
/// finite dynamics at `q0`.
pub(super) fn build(
    robot: &Model,
    payload: Option<&Payload>,
    section: &ControllerModelSection,
    base: &Path,
    q0: &[f64],
    src: &Source,
) -> Result<(Model, Model), ConfigError> {
    let attach = |model: Model, p: &Payload| {
        p.attach_to(model)
            .map_err(|(f, m)| src.invalid(&["plant", "payload", f], m))
    };
    let plant = match payload {
        Some(p) => attach(robot.clone(), p)?,
        None => robot.clone(),
    };
    section
        .validate()
        .map_err(src.in_section("controller_model"))?;
    let scale = section.mass_scale;
    let mut controller = robot.clone().with_scaled_masses(scale);
    if let (Some(p), true) = (payload, section.knows_payload) {
        controller = attach(controller, &p.scaled(scale))?;
    }
    if let Some(file) = &section.payload_file {
        let key = ["controller_model", "payload_file"];
        let p = load_payload_file(&base.join(file)).map_err(|m| src.invalid(&key, m))?;
        controller = p.scaled(scale).attach_to(controller).map_err(|(f, m)| {
            src.invalid(
                &key,
                format!("{}: payload.{f}: {m}", base.join(file).display()),
            )
        })?;
    }
    if !section.friction {
        controller = controller.without_friction();
    }
    // The plant integrates with ABA (needs M(q) positive definite), both
    // sides evaluate gravity: absurd but finite numbers (a 1e308 kg
    // payload, mass_scale = 1e300) overflow there into inf and NaN.
    let plant_key: &[&str] = match payload {
        Some(_) => &["plant", "payload"],
        None => &["experiment", "robot"],
    };
    check_dynamics(&plant, q0, true)
        .map_err(|m| src.invalid(plant_key, format!("the plant's model {m}")))?;
    let controller_key: &[&str] = match (scale != 1.0, payload.is_some()) {
        (true, _) => &["controller_model", "mass_scale"],
        (false, true) => &["plant", "payload"],
        (false, false) => &["experiment", "robot"],
    };
    check_dynamics(&controller, q0, false)
        .map_err(|m| src.invalid(controller_key, format!("the controller's model {m}")))?;
    Ok((plant, controller))
}

/// `M(q0)` and the gravity torques of `model` are finite and, with
/// `invertible`, `M(q0)` is positive definite; the error completes "the
/// plant's model …".
fn check_dynamics(model: &Model, q0: &[f64], invertible: bool) -> Result<(), String> {
    let mut data = Data::new(model);
    let m = dynamics::crba(model, &mut data, q0).clone();
    if !m.iter().all(|v| v.is_finite()) {
        return Err(
            "has a mass matrix at q0 that is not finite (masses or lengths too large)".into(),
        );
    }
    if invertible && m.clone().cholesky().is_none() {
        return Err(
            "has a mass matrix at q0 that is not positive definite: some joint moves no mass or \
             inertia about its axis, so the forward dynamics cannot be integrated"
                .into(),
        );
    }
    let g = dynamics::gravity(model, &mut data, q0);
    if !g.iter().all(|v| v.is_finite()) {
        return Err("has gravity torques at q0 that are not finite (masses too large)".into());
    }
    Ok(())
}
