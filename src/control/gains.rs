//! Feedback gains: per joint or per task axis, scalar-or-list in configs,
//! with the critically damped default `Kd = 2√Kp`.

use nalgebra::{DVector, Vector6};
use serde::{Deserialize, Deserializer};

use super::ControlError;

/// Proportional and derivative gains, one entry per joint (joint laws) or
/// per task axis (Cartesian laws). A single entry applies to every joint or
/// axis. Without `kd`, `Kd = 2√Kp` entry by entry: critical damping of
/// `ë + Kd ė + Kp e = 0`, i.e. for unit inertia, which is exactly the error
/// dynamics of the computed-torque laws (Siciliano et al. §8.5; Craig
/// ch. 10); for the PD laws it is only a starting point.
#[derive(Clone, Debug, PartialEq)]
pub struct Gains {
    pub kp: Vec<f64>,
    pub kd: Option<Vec<f64>>,
}

/// Which space a gain list is sized for (for error messages).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Space {
    Joints,
    Task,
}

impl Space {
    fn words(self) -> (&'static str, &'static str) {
        match self {
            Self::Joints => ("model", "joints"),
            Self::Task => ("task space", "axes"),
        }
    }
}

impl Gains {
    /// Gains with `Kd = 2√Kp`.
    pub fn new(kp: Vec<f64>) -> Self {
        Self { kp, kd: None }
    }

    /// The same `kp` for every joint or axis, `Kd = 2√Kp`.
    pub fn uniform(kp: f64) -> Self {
        Self::new(vec![kp])
    }

    /// Sets explicit derivative gains.
    pub fn with_kd(mut self, kd: Vec<f64>) -> Self {
        self.kd = Some(kd);
        self
    }

    /// Resolves to `dim` entries each, `(Kp, Kd)`, for `dim` joints; errors
    /// name the config key (`controller.kp has 6 entries, the model has 7
    /// joints`) or the offending entry (negative or not finite).
    pub fn resolve(&self, dim: usize) -> Result<(DVector<f64>, DVector<f64>), ControlError> {
        self.resolve_named("kp", "kd", dim, Space::Joints)
    }

    pub(crate) fn resolve_named(
        &self,
        kp_field: &str,
        kd_field: &str,
        dim: usize,
        space: Space,
    ) -> Result<(DVector<f64>, DVector<f64>), ControlError> {
        let kp = expand(kp_field, &self.kp, dim, space)?;
        let kd = match &self.kd {
            Some(kd) => expand(kd_field, kd, dim, space)?,
            None => kp.map(critical_kd),
        };
        Ok((kp, kd))
    }
}

/// `Kd = 2√Kp`: critical damping for unit inertia.
pub fn critical_kd(kp: f64) -> f64 {
    2.0 * kp.sqrt()
}

/// One entry broadcast to `dim`, or exactly `dim` entries; all finite ≥ 0.
pub(crate) fn expand(
    field: &str,
    v: &[f64],
    dim: usize,
    space: Space,
) -> Result<DVector<f64>, ControlError> {
    let out = match v.len() {
        1 => DVector::from_element(dim, v[0]),
        n if n == dim => DVector::from_column_slice(v),
        n => {
            let (space, unit) = space.words();
            return Err(ControlError::Count {
                field: field.to_string(),
                got: n,
                expected: dim,
                space,
                unit,
            });
        }
    };
    check_gains(field, v)?;
    Ok(out)
}

pub(crate) fn check_gains(field: &str, v: &[f64]) -> Result<(), ControlError> {
    match v.iter().position(|g| !(g.is_finite() && *g >= 0.0)) {
        None => Ok(()),
        Some(index) => Err(ControlError::InvalidGain {
            field: field.to_string(),
            index,
            value: v[index],
        }),
    }
}

/// Task-space gains for a `k`-row task (`k` = 2, 3 or 6) as fixed-size
/// vectors (entries `k..6` zero). With `k = 6` the linear rows come first;
/// `orientation` (if given) sets the three angular rows separately, and `kp`
/// then has 1 or 3 entries for the linear rows.
pub(crate) fn task_gains(
    linear: &Gains,
    orientation: Option<&Gains>,
    k: usize,
) -> Result<(Vector6<f64>, Vector6<f64>), ControlError> {
    let mut kp = Vector6::zeros();
    let mut kd = Vector6::zeros();
    match orientation {
        Some(o) if k == 6 => {
            let (lp, ld) = linear.resolve_named("kp", "kd", 3, Space::Task)?;
            let (op, od) = o.resolve_named("orientation_kp", "orientation_kd", 3, Space::Task)?;
            for i in 0..3 {
                kp[i] = lp[i];
                kd[i] = ld[i];
                kp[3 + i] = op[i];
                kd[3 + i] = od[i];
            }
        }
        Some(_) => {
            return Err(ControlError::InvalidParameter {
                field: "orientation_kp",
                message: format!(
                    "only used with orientation control, but the task space has {k} axes"
                ),
            });
        }
        None => {
            let (p, d) = linear.resolve_named("kp", "kd", k, Space::Task)?;
            for i in 0..k {
                kp[i] = p[i];
                kd[i] = d[i];
            }
        }
    }
    Ok((kp, kd))
}

/// A gain as written in a config: one number or a list.
#[derive(Deserialize)]
#[serde(untagged)]
enum ScalarOrList {
    Scalar(f64),
    List(Vec<f64>),
}

impl From<ScalarOrList> for Vec<f64> {
    fn from(v: ScalarOrList) -> Self {
        match v {
            ScalarOrList::Scalar(x) => vec![x],
            ScalarOrList::List(v) => v,
        }
    }
}

/// `kp = 100` or `kp = [100, 50]` into a list.
pub(crate) fn scalar_or_list<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    ScalarOrList::deserialize(d).map(Into::into)
}

/// Optional [`scalar_or_list`].
pub(crate) fn opt_scalar_or_list<'de, D: Deserializer<'de>>(
    d: D,
) -> Result<Option<Vec<f64>>, D::Error> {
    Option::<ScalarOrList>::deserialize(d).map(|o| o.map(Into::into))
}
