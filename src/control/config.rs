//! The `[controller]` table of an experiment file and [`build_controller`].
//!
//! ```toml
//! [controller]
//! law = "opspace"          # "pd" | "pd_gravity" | "computed_torque" | "cartesian_pd" | "opspace"
//!                          # (| "adaptive" | "cartesian_impedance" | "hybrid_force" | "admittance": own keys, below)
//! kp = 400.0               # one number, or a list: per joint (joint laws) / per task axis
//! kd = 40.0                # optional, default 2√kp entry by entry
//! orientation = true       # optional: 6-D task (default: true for spatial arms with ≥ 6 joints)
//! damping = 0.05           # optional: DLS damping λ₀ near singularities (default 0.05)
//! manipulability_threshold = 1e-3  # optional: w₀, damping (and flag SINGULAR) below it
//! # Cartesian laws only:
//! orientation_kp = 200.0   # optional: gains of the 3 rotation axes (kp then has 1 or 3 entries)
//! orientation_kd = 28.0    # optional, default 2√orientation_kp
//! kp_null = 10.0           # optional: null-space posture stiffness (redundant arms), default 10
//! kd_null = 6.0            # optional, default 2√kp_null
//! posture = [0, -0.785, 0, -2.356, 0, 1.571, 0.785]  # optional, default: q at the first tick
//! ```
//!
//! The adaptive law (Slotine–Li, [`super::Adaptive`]) has its own keys:
//!
//! ```toml
//! [controller]
//! law = "adaptive"
//! lambda = 20.0            # Λ [1/s]: s = q̃̇ + Λ q̃; one, or one per joint
//! kd = 30.0                # K_D [N·m·s/rad]: τ = Y â − K_D s; one, or one per joint
//! gamma = [5, 1, 1, 1, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]  # Γ diagonal: 1, 10 (per kind) or 10·bodies
//! adapt = "payload"        # "payload" (end-effector body) | "all" | ["joint", ...]
//! lower = [0.0, -10, -10, -10, -1, -1, -1, -1, -1, -1]  # optional bounds, sized like gamma
//! upper = 20.0             # optional
//! ```
//!
//! (`orientation`, `damping`, `manipulability_threshold` as for the joint
//! laws, for the IK of a Cartesian reference.)
//!
//! `cartesian_impedance` ([`super::CartesianImpedance`]) takes `stiffness`,
//! `orientation_stiffness`, `damping_ratio`, `damping_design`,
//! `torque_rate_limit`, `target_time_constant` and the Cartesian laws'
//! `orientation`, `damping`, `manipulability_threshold`, `kp_null`,
//! `kd_null`, `posture` ([`super::impedance::ImpedanceLawConfig`]).
//!
//! `hybrid_force` ([`super::HybridForce`]) takes the `opspace` keys for its
//! motion axes plus `task_frame`, `selection`, `force`, `force_ramp`,
//! `force_profile`, `force_kp`, `force_ki`, `force_damping`,
//! `force_integral_limit`, `force_source`, `contact_threshold`,
//! `approach_velocity` ([`super::hybrid::HybridLawConfig`]).
//!
//! `admittance` ([`super::Admittance`]) takes the `opspace` keys for its
//! inner motion law plus `admittance_mass`, `admittance_damping`,
//! `admittance_stiffness`, `force`, `force_source`
//! ([`super::admittance::AdmittanceLawConfig`]).
//!
//! Joint laws (`pd`, `pd_gravity`, `computed_torque`) take `kp`, `kd`,
//! `orientation`, `damping` and `manipulability_threshold` (the last three
//! matter only for the IK of a Cartesian reference); any other key is an
//! error.

use serde::{Deserialize, Serialize};

use super::admittance::{Admittance, AdmittanceLawConfig};
use super::core::{DEFAULT_DAMPING, DEFAULT_MANIPULABILITY_THRESHOLD};
use super::gains::{Gains, opt_scalar_or_list, scalar_or_list};
use super::hybrid::{ForceSource, HybridForce, HybridLawConfig};
use super::impedance::{CartesianImpedance, ImpedanceLawConfig};
use super::task_config::{TaskLawConfig, default_damping, default_threshold};
use super::{
    AdaptSet, Adaptive, CartesianPd, ComputedTorque, ControlError, Controller, JointPd, OpSpace,
    PdGravity, Reference,
};
use crate::model::Model;
use crate::model::diag::TableFields;

/// `[controller]` of an experiment file (module docs), tagged by `law`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "law", rename_all = "snake_case")]
pub enum ControllerConfig {
    /// [`JointPd`].
    Pd(JointLawConfig),
    /// [`PdGravity`].
    PdGravity(JointLawConfig),
    /// [`ComputedTorque`].
    ComputedTorque(JointLawConfig),
    /// [`CartesianPd`].
    CartesianPd(TaskLawConfig),
    /// [`OpSpace`].
    Opspace(TaskLawConfig),
    /// [`Adaptive`].
    Adaptive(AdaptiveLawConfig),
    /// [`CartesianImpedance`].
    CartesianImpedance(ImpedanceLawConfig),
    /// [`HybridForce`] (boxed: by far the largest table).
    HybridForce(Box<HybridLawConfig>),
    /// [`Admittance`] (boxed, as the hybrid law's table).
    Admittance(Box<AdmittanceLawConfig>),
}

impl ControllerConfig {
    /// What the TOML diagnostics ([`crate::model::diag`]) may know of this
    /// table: serde reports an error inside it (an internally tagged enum)
    /// on the whole table, and with these the error names the field.
    pub const TOML_FIELDS: TableFields = TableFields {
        tag: "law",
        // every `scalar_or_list` / `opt_scalar_or_list` field
        number_or_list: &[
            "kp",
            "kd",
            "orientation_kp",
            "orientation_kd",
            "kp_null",
            "kd_null",
            "stiffness",
            "orientation_stiffness",
            "damping_ratio",
            "force",
            "admittance_mass",
            "admittance_damping",
            "admittance_stiffness",
        ],
        // the untagged enum behind them (`gains::ScalarOrList`)
        number_or_list_enum: "ScalarOrList",
    };

    /// The key of this table an error of [`build_controller`] is about:
    /// the field it names, else the law.
    pub fn error_key(e: &ControlError) -> &str {
        match e {
            ControlError::Count { field, .. } | ControlError::InvalidGain { field, .. } => field,
            ControlError::InvalidParameter { field, .. } => field,
            ControlError::ReferenceDof { .. } | ControlError::Reference { .. } => "law",
        }
    }

    /// Whether the law reads the momentum observer's estimate (the
    /// experiment then runs one even without an `[observer]` section).
    pub fn needs_observer(&self) -> bool {
        match self {
            Self::HybridForce(c) => c.force_source == ForceSource::Observer,
            Self::Admittance(c) => c.force_source == ForceSource::Observer,
            _ => false,
        }
    }

    /// Whether the law reads the force/torque sensor (the experiment must
    /// have a `[sensor]`).
    pub fn needs_sensor(&self) -> bool {
        match self {
            Self::HybridForce(c) => c.force_source == ForceSource::Sensor,
            Self::Admittance(c) => c.force_source == ForceSource::Sensor,
            _ => false,
        }
    }

    /// The world-axes projection on the force-controlled translational
    /// directions of a law with a selection (`hybrid_force`, see
    /// [`HybridLawConfig::force_directions`]); `None` for the others.
    pub fn force_directions(&self) -> Option<nalgebra::Matrix3<f64>> {
        match self {
            Self::HybridForce(c) => c.force_directions(),
            _ => None,
        }
    }

    /// The `law` tag, as [`Controller::name`] will report it.
    pub fn law(&self) -> &'static str {
        match self {
            Self::Pd(_) => "pd",
            Self::PdGravity(_) => "pd_gravity",
            Self::ComputedTorque(_) => "computed_torque",
            Self::CartesianPd(_) => "cartesian_pd",
            Self::Opspace(_) => "opspace",
            Self::Adaptive(_) => "adaptive",
            Self::CartesianImpedance(_) => "cartesian_impedance",
            Self::HybridForce(_) => "hybrid_force",
            Self::Admittance(_) => "admittance",
        }
    }
}

/// Parameters of the joint-space laws.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLawConfig {
    /// Per joint (or one for all) [N·m/rad; for computed torque 1/s²].
    #[serde(deserialize_with = "scalar_or_list")]
    pub kp: Vec<f64>,
    /// Per joint (or one for all); default `2√kp`.
    #[serde(
        default,
        deserialize_with = "opt_scalar_or_list",
        skip_serializing_if = "Option::is_none"
    )]
    pub kd: Option<Vec<f64>>,
    /// IK of a Cartesian reference matches orientation too (default: true
    /// for spatial arms with ≥ 6 joints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<bool>,
    /// DLS damping `λ₀` of the IK velocity/acceleration conversion.
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Manipulability `w₀` below which damping starts.
    #[serde(default = "default_threshold")]
    pub manipulability_threshold: f64,
}

impl JointLawConfig {
    /// `kp` (one entry for all joints or one per joint), all else default.
    pub fn new(kp: Vec<f64>) -> Self {
        Self {
            kp,
            kd: None,
            orientation: None,
            damping: DEFAULT_DAMPING,
            manipulability_threshold: DEFAULT_MANIPULABILITY_THRESHOLD,
        }
    }

    /// The joint gains.
    pub fn gains(&self) -> Gains {
        Gains {
            kp: self.kp.clone(),
            kd: self.kd.clone(),
        }
    }
}

/// Parameters of the Slotine–Li adaptive law ([`Adaptive`], module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveLawConfig {
    /// `Λ` per joint (or one for all) [1/s].
    #[serde(deserialize_with = "scalar_or_list")]
    pub lambda: Vec<f64>,
    /// `K_D` per joint (or one for all) [N·m·s/rad].
    #[serde(deserialize_with = "scalar_or_list")]
    pub kd: Vec<f64>,
    /// Diagonal of `Γ`: 1 entry, 10 (one per parameter kind, every body)
    /// or 10 per estimated body; ≥ 0 (0 freezes a parameter).
    #[serde(deserialize_with = "scalar_or_list")]
    pub gamma: Vec<f64>,
    /// Which bodies' parameters are estimated; default `"payload"`.
    #[serde(default)]
    pub adapt: AdaptSet,
    /// Lower bounds of the estimate, sized like `gamma`.
    #[serde(
        default,
        deserialize_with = "opt_scalar_or_list",
        skip_serializing_if = "Option::is_none"
    )]
    pub lower: Option<Vec<f64>>,
    /// Upper bounds of the estimate, sized like `gamma`.
    #[serde(
        default,
        deserialize_with = "opt_scalar_or_list",
        skip_serializing_if = "Option::is_none"
    )]
    pub upper: Option<Vec<f64>>,
    /// IK of a Cartesian reference matches orientation too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<bool>,
    /// DLS damping `λ₀` of the IK conversion.
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Manipulability `w₀` below which damping starts.
    #[serde(default = "default_threshold")]
    pub manipulability_threshold: f64,
}

impl AdaptiveLawConfig {
    /// `Λ`, `K_D`, `Γ` for the payload, all else default.
    pub fn new(lambda: Vec<f64>, kd: Vec<f64>, gamma: Vec<f64>) -> Self {
        Self {
            lambda,
            kd,
            gamma,
            adapt: AdaptSet::default(),
            lower: None,
            upper: None,
            orientation: None,
            damping: DEFAULT_DAMPING,
            manipulability_threshold: DEFAULT_MANIPULABILITY_THRESHOLD,
        }
    }
}

/// Builds the law `cfg` names on `model` (the controller's own model, which
/// may differ from the plant's), tracking `reference`. Joint laws convert a
/// Cartesian reference by per-tick IK, Cartesian laws a joint reference by
/// forward kinematics; errors name the offending `controller.*` key
/// (`controller.kp has 6 entries, the model has 7 joints`) or the reference
/// that cannot be used.
pub fn build_controller(
    cfg: &ControllerConfig,
    model: Model,
    reference: Reference,
) -> Result<Box<dyn Controller>, ControlError> {
    Ok(match cfg {
        ControllerConfig::Pd(c) => Box::new(JointPd::new(model, reference, c)?),
        ControllerConfig::PdGravity(c) => Box::new(PdGravity::new(model, reference, c)?),
        ControllerConfig::ComputedTorque(c) => Box::new(ComputedTorque::new(model, reference, c)?),
        ControllerConfig::CartesianPd(c) => Box::new(CartesianPd::new(model, reference, c)?),
        ControllerConfig::Opspace(c) => Box::new(OpSpace::new(model, reference, c)?),
        ControllerConfig::Adaptive(c) => Box::new(Adaptive::new(model, reference, c)?),
        ControllerConfig::CartesianImpedance(c) => {
            Box::new(CartesianImpedance::new(model, reference, c)?)
        }
        ControllerConfig::HybridForce(c) => Box::new(HybridForce::new(model, reference, c)?),
        ControllerConfig::Admittance(c) => Box::new(Admittance::new(model, reference, c)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_toml_fields_match_the_types() {
        let f = ControllerConfig::TOML_FIELDS;
        let parse = |text: &str| toml::from_str::<ControllerConfig>(text);
        let untagged = format!("untagged enum {}", f.number_or_list_enum);
        for key in f.number_or_list {
            let text = match *key {
                "kp" => "law = \"opspace\"\nkp = \"x\"\n".to_string(),
                "stiffness" => "law = \"cartesian_impedance\"\nstiffness = \"x\"\n".to_string(),
                "force" => "law = \"hybrid_force\"\nkp = 1.0\nselection = [1, 0]\nforce = \"x\"\n"
                    .to_string(),
                k @ ("admittance_mass" | "admittance_damping" | "admittance_stiffness") => {
                    let mut t = String::from("law = \"admittance\"\nkp = 1.0\n");
                    for other in ["admittance_mass", "admittance_damping"] {
                        if other != k {
                            t.push_str(&format!("{other} = 1.0\n"));
                        }
                    }
                    t.push_str(&format!("{k} = \"x\"\n"));
                    t
                }
                k @ ("orientation_stiffness" | "damping_ratio") => {
                    format!("law = \"cartesian_impedance\"\nstiffness = 1.0\n{k} = \"x\"\n")
                }
                k => format!("law = \"opspace\"\nkp = 1.0\n{k} = \"x\"\n"),
            };
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(&untagged), "{key}: {e}");
            let ok = text.replace("\"x\"", "[1.0, 2]");
            assert!(parse(&ok).is_ok(), "{key}: {ok}");
        }
        let e = parse("law = \"opspace\"\nkp = 1.0\ndamping = \"x\"\n")
            .unwrap_err()
            .to_string();
        assert!(!e.contains(&untagged), "{e}");
        let e = parse(&format!("{} = \"magic\"\nkp = 1.0\n", f.tag))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown variant `magic`"), "{e}");
    }

    /// `Ω_f` of the hybrid law's selection in world axes: the wiping task
    /// (frame turned by π about x, z force-controlled) presses along world
    /// z; a planar x selection turned by 90° about z is world y.
    #[test]
    fn the_force_directions_of_a_selection_are_world_axes() {
        let p = |text: &str| {
            toml::from_str::<ControllerConfig>(text)
                .unwrap()
                .force_directions()
                .unwrap()
        };
        let wipe = p(
            "law = \"hybrid_force\"\nkp = 1.0\ntask_frame = [3.141592653589793, 0.0, 0.0]\n\
                      selection = [0, 0, 1, 0, 0, 0]\nforce = 10.0\n",
        );
        let want = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(0.0, 0.0, 1.0));
        assert!((wipe - want).amax() < 1e-12, "{wipe}");
        let planar = p(
            "law = \"hybrid_force\"\nkp = 1.0\ntask_frame = [0.0, 0.0, 1.5707963267948966]\n\
                        selection = [1, 0]\nforce = 10.0\n",
        );
        let want = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(0.0, 1.0, 0.0));
        assert!((planar - want).amax() < 1e-12, "{planar}");
        let cfg: ControllerConfig = toml::from_str("law = \"opspace\"\nkp = 1.0\n").unwrap();
        assert!(cfg.force_directions().is_none());
    }
}
