//! The one home of the task-space laws' configuration: [`TaskLawConfig`]
//! (`cartesian_pd`, `opspace`) and the [`task_law_config!`] macro that
//! writes the keys every task-space law shares into each law's own table
//! (`hybrid_force`, `admittance`, `cartesian_impedance`).
//!
//! The tables stay flat (`deny_unknown_fields` does not mix with
//! `#[serde(flatten)]`, and a nested table would change the config
//! format), so the shared keys are written by the macro, in one place, at
//! the position they have always had in each table (serde names the known
//! keys in that order when it refuses an unknown one).

use serde::{Deserialize, Serialize};

use super::core::{DEFAULT_DAMPING, DEFAULT_MANIPULABILITY_THRESHOLD};

/// Default of the `damping` key of every law.
pub(crate) fn default_damping() -> f64 {
    DEFAULT_DAMPING
}

/// Default of the `manipulability_threshold` key of every law.
pub(crate) fn default_threshold() -> f64 {
    DEFAULT_MANIPULABILITY_THRESHOLD
}

/// Declares the configuration struct of a task-space law: its own fields,
/// and at `..TaskShared` the keys every task-space law shares
/// (`orientation`, `damping`, `manipulability_threshold`, `kp_null`,
/// `kd_null`, `posture`). A struct that starts with `..TaskGains` takes
/// the `opspace` gains (`kp`, `kd`, `orientation_kp`, `orientation_kd`)
/// first and gets [`to_task_law`](TaskLawConfig::to_task_law). Every such
/// struct gets [`task_law_with`](TaskLawConfig::task_law_with).
macro_rules! task_law_config {
    (
        $(#[$m:meta])*
        pub struct $name:ident {
            ..TaskGains,
            ..TaskShared,
            $($rest:tt)*
        }
    ) => {
        $crate::control::task_config::task_law_config! {
            $(#[$m])*
            pub struct $name {
                /// Per task axis (or one for all): linear first, then angular;
                /// 1 or 3 entries (linear only) when `orientation_kp` is given.
                /// `cartesian_pd`: stiffness [N/m, N·m/rad]; `opspace`: [1/s²].
                #[serde(deserialize_with = "crate::control::gains::scalar_or_list")]
                pub kp: Vec<f64>,
                /// Default `2√kp`.
                #[serde(
                    default,
                    deserialize_with = "crate::control::gains::opt_scalar_or_list",
                    skip_serializing_if = "Option::is_none"
                )]
                pub kd: Option<Vec<f64>>,
                /// Gains of the rotation axes (6-D task only), 1 or 3 entries.
                #[serde(
                    default,
                    deserialize_with = "crate::control::gains::opt_scalar_or_list",
                    skip_serializing_if = "Option::is_none"
                )]
                pub orientation_kp: Option<Vec<f64>>,
                /// Default `2√orientation_kp`.
                #[serde(
                    default,
                    deserialize_with = "crate::control::gains::opt_scalar_or_list",
                    skip_serializing_if = "Option::is_none"
                )]
                pub orientation_kd: Option<Vec<f64>>,
                ..TaskShared,
                $($rest)*
            }
        }

        impl $name {
            /// The keys of the `opspace` law this table holds.
            pub fn to_task_law(&self) -> $crate::control::task_config::TaskLawConfig {
                self.task_law_with(
                    self.kp.clone(),
                    self.kd.clone(),
                    self.orientation_kp.clone(),
                    self.orientation_kd.clone(),
                )
            }
        }
    };
    (
        $(#[$m:meta])*
        pub struct $name:ident {
            $($(#[$bm:meta])* pub $bf:ident: $bt:ty,)*
            ..TaskShared,
            $($(#[$am:meta])* pub $af:ident: $at:ty,)*
        }
    ) => {
        $(#[$m])*
        pub struct $name {
            $($(#[$bm])* pub $bf: $bt,)*
            /// 6-D task (position and orientation); default true for spatial arms
            /// with ≥ 6 joints, else the 3-D (2-D for planar arms) position task.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub orientation: Option<bool>,
            /// DLS damping `λ₀` near singularities.
            #[serde(default = "crate::control::task_config::default_damping")]
            pub damping: f64,
            /// Manipulability `w₀` below which damping starts (and the law leaves
            /// the `J⁻ᵀ` path of square Jacobians).
            #[serde(default = "crate::control::task_config::default_threshold")]
            pub manipulability_threshold: f64,
            /// Null-space posture stiffness per joint [N·m/rad]; default 10.
            #[serde(
                default,
                deserialize_with = "crate::control::gains::opt_scalar_or_list",
                skip_serializing_if = "Option::is_none"
            )]
            pub kp_null: Option<Vec<f64>>,
            /// Null-space damping per joint; default `2√kp_null`.
            #[serde(
                default,
                deserialize_with = "crate::control::gains::opt_scalar_or_list",
                skip_serializing_if = "Option::is_none"
            )]
            pub kd_null: Option<Vec<f64>>,
            /// Null-space posture (one entry per joint); default: `q` at the first
            /// tick with a finite measurement.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub posture: Option<Vec<f64>>,
            $($(#[$am])* pub $af: $at,)*
        }

        impl $name {
            /// The `opspace` keys with these gains and this table's shared
            /// keys.
            pub fn task_law_with(
                &self,
                kp: Vec<f64>,
                kd: Option<Vec<f64>>,
                orientation_kp: Option<Vec<f64>>,
                orientation_kd: Option<Vec<f64>>,
            ) -> $crate::control::task_config::TaskLawConfig {
                $crate::control::task_config::TaskLawConfig {
                    kp,
                    kd,
                    orientation_kp,
                    orientation_kd,
                    orientation: self.orientation,
                    damping: self.damping,
                    manipulability_threshold: self.manipulability_threshold,
                    kp_null: self.kp_null.clone(),
                    kd_null: self.kd_null.clone(),
                    posture: self.posture.clone(),
                }
            }
        }
    };
}
pub(crate) use task_law_config;

task_law_config! {
    /// Parameters of the Cartesian laws.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct TaskLawConfig {
        ..TaskGains,
        ..TaskShared,
    }
}

impl TaskLawConfig {
    /// `kp` (one entry for all task axes or one per axis), all else
    /// default.
    pub fn new(kp: Vec<f64>) -> Self {
        Self {
            kp,
            kd: None,
            orientation_kp: None,
            orientation_kd: None,
            orientation: None,
            damping: DEFAULT_DAMPING,
            manipulability_threshold: DEFAULT_MANIPULABILITY_THRESHOLD,
            kp_null: None,
            kd_null: None,
            posture: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shared_keys_keep_their_defaults_and_their_order() {
        let c: TaskLawConfig = toml::from_str("kp = 100.0").unwrap();
        assert_eq!(c, TaskLawConfig::new(vec![100.0]));
        let e = toml::from_str::<TaskLawConfig>("kp = 1.0\nbogus = 2").unwrap_err();
        assert!(
            e.to_string().contains(
                "expected one of `kp`, `kd`, `orientation_kp`, `orientation_kd`, \
                 `orientation`, `damping`, `manipulability_threshold`, `kp_null`, \
                 `kd_null`, `posture`"
            ),
            "{e}"
        );
        let c: TaskLawConfig =
            toml::from_str("kp = [1.0, 2.0]\nkd = 3.0\nkp_null = 4.0\ndamping = 0.5").unwrap();
        let t = c.to_task_law();
        assert_eq!(t, c);
        assert_eq!(
            (t.kp, t.kd, t.kp_null, t.damping),
            (vec![1.0, 2.0], Some(vec![3.0]), Some(vec![4.0]), 0.5)
        );
    }

    /// The message of an unknown key of every law whose table the macro
    /// writes, byte for byte: the known keys in the order the hand-written
    /// structs had (what a user saw before the macro).
    #[test]
    fn unknown_key_messages_name_the_keys_in_their_old_order() {
        use crate::control::ControllerConfig;
        const SHARED: &str = "`orientation`, `damping`, `manipulability_threshold`, \
                              `kp_null`, `kd_null`, `posture`";
        const GAINS: &str = "`kp`, `kd`, `orientation_kp`, `orientation_kd`";
        let cases = [
            ("cartesian_pd", "kp = 1.0", format!("{GAINS}, {SHARED}")),
            ("opspace", "kp = 1.0", format!("{GAINS}, {SHARED}")),
            (
                "hybrid_force",
                "kp = 1.0\nselection = [1.0, 1.0, 0.0]",
                format!(
                    "{GAINS}, {SHARED}, `task_frame`, `selection`, `force`, `force_ramp`, \
                     `force_profile`, `force_kp`, `force_ki`, `force_damping`, \
                     `force_integral_limit`, `force_source`, `contact_threshold`, \
                     `approach_velocity`"
                ),
            ),
            (
                "admittance",
                "kp = 1.0\nadmittance_mass = 1.0\nadmittance_damping = 1.0",
                format!(
                    "{GAINS}, {SHARED}, `admittance_mass`, `admittance_damping`, \
                     `admittance_stiffness`, `force`, `force_source`"
                ),
            ),
            (
                "cartesian_impedance",
                "stiffness = 1.0",
                format!(
                    "`stiffness`, `orientation_stiffness`, `damping_ratio`, `damping_design`, \
                     `torque_rate_limit`, `target_time_constant`, {SHARED}"
                ),
            ),
        ];
        for (law, keys, known) in cases {
            let text = format!("law = \"{law}\"\n{keys}\nbogus = 2\n");
            let e = toml::from_str::<ControllerConfig>(&text).unwrap_err();
            assert_eq!(
                e.message(),
                format!("unknown field `bogus`, expected one of {known}"),
                "{law}"
            );
        }
    }
}
