//! Adaptive computed torque of Slotine & Li: tracking with unknown inertial
//! parameters, estimated online with a Lyapunov guarantee.
//!
//! With `q̃ = q − q_d`, the sliding variable and the reference velocity
//! (J.-J. E. Slotine, W. Li, "On the adaptive control of robot
//! manipulators", IJRR 6(3), 1987, eqs. (5)–(6); Slotine & Li, *Applied
//! Nonlinear Control*, 1991, §9.2):
//!
//! ```text
//! s = q̃̇ + Λ q̃ = q̇ − q̇_r,     q̇_r = q̇_d − Λ q̃,     q̈_r = q̈_d − Λ q̃̇
//! τ = Y(q, q̇, q̇_r, q̈_r) â − K_D s                      (control law, eq. (9))
//! â̇ = −Γ Yᵀ(q, q̇, q̇_r, q̈_r) s                          (adaptation law, eq. (10))
//! ```
//!
//! where `Y â = M̂ q̈_r + Ĉ(q, q̇) q̇_r + ĝ` is the Slotine–Li regressor
//! ([`slotine_li_split`]) with the Christoffel `C`, for which `Ṁ − 2C` is
//! skew. For the true parameters `π`, `M ṡ + (C + K_D) s = Y ã`
//! (`ã = â − π`), and `V = ½ sᵀ M s + ½ ãᵀ Γ⁻¹ ã` has
//! `V̇ = −sᵀ K_D s ≤ 0`: `s → 0` (Barbalat), hence `q̃ → 0`; the estimate
//! converges to the truth along the directions the trajectory excites
//! (persistent excitation).
//!
//! Which bodies adapt is `adapt`: `"payload"` — the body carrying the
//! end-effector frame, where a load attaches (its 10 parameters) —,
//! `"all"`, or a list of joint names. The other bodies keep the
//! controller's model, whose values also start the estimate. `Γ` is
//! diagonal, one gain per estimated parameter (or one per parameter kind
//! `[m, mc_x, …, I_zz]`, repeated for each body); a zero gain freezes that
//! parameter, so `Γ = 0` is the fixed-model law `τ = M q̈_r + C q̇_r + g −
//! K_D s`. Optional box bounds `lower`/`upper` project the estimate after
//! every step; with a diagonal `Γ` this clamp is the `Γ⁻¹`-metric
//! projection onto the box, which never increases `ãᵀ Γ⁻¹ ã` when the truth
//! lies in the box (Ioannou & Sun, *Robust Adaptive Control*, §4.11), so
//! the Lyapunov argument survives (e.g. `lower` mass ≥ 0).
//!
//! Per tick the adaptation is integrated by explicit Euler over the time
//! since the previous call (`t − t_prev`; nothing on the first tick or when
//! time does not advance): the torque uses `â_k`, then
//! `â_{k+1} = Π(â_k − Γ Yᵀ s Δt)`. The torque is then friction-compensated
//! from the controller's model and passed through
//! [`sanitize_torque`](super::sanitize_torque) like every law.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::config::AdaptiveLawConfig;
use super::core::Common;
use super::gains::Space;
use super::gains::expand;
use super::joint::JointTarget;
use super::{ControlError, ControlOutput, Controller, all_finite, sanitize_torque};
use crate::dynamics::{RegressorData, gravity, slotine_li_split};
use crate::model::Model;
use crate::model::params::{PARAMETER_NAMES, PARAMS_PER_BODY};

/// Which bodies' parameters the law estimates (`adapt = ...`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum AdaptSet {
    /// `"payload"` (the end-effector body) or `"all"`.
    Keyword(String),
    /// The bodies moved by these joints.
    Joints(Vec<String>),
}

impl Default for AdaptSet {
    fn default() -> Self {
        Self::Keyword("payload".into())
    }
}

impl AdaptSet {
    /// The estimated bodies of `model`, ascending; errors name `adapt`.
    pub fn bodies(&self, model: &Model) -> Result<Vec<usize>, ControlError> {
        let err = |message: String| ControlError::InvalidParameter {
            field: "adapt",
            message,
        };
        let joints = || {
            model
                .joints
                .iter()
                .map(|j| j.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        match self {
            Self::Keyword(k) if k == "all" => Ok((0..model.dof()).collect()),
            Self::Keyword(k) if k == "payload" => {
                let f = &model.frames[model.ee_frame];
                match f.parent {
                    Some(j) => Ok(vec![j]),
                    None => Err(err(format!(
                        "\"payload\" estimates the body carrying the end-effector frame `{}`, \
                         but that frame is fixed to the world",
                        f.name
                    ))),
                }
            }
            Self::Keyword(k) => Err(err(format!(
                "unknown set {k:?}: expected \"payload\", \"all\" or a list of joint names \
                 (joints of `{}`: {})",
                model.name,
                joints()
            ))),
            Self::Joints(names) => {
                if names.is_empty() {
                    return Err(err("the list of joints is empty".into()));
                }
                let mut out = Vec::with_capacity(names.len());
                for name in names {
                    let Some(k) = model.joint_index(name) else {
                        return Err(err(format!(
                            "no joint `{name}` in `{}`, so no body to estimate; joints: {}",
                            model.name,
                            joints()
                        )));
                    };
                    if out.contains(&k) {
                        return Err(err(format!("joint `{name}` is listed twice")));
                    }
                    out.push(k);
                }
                out.sort_unstable();
                Ok(out)
            }
        }
    }
}

/// A per-parameter list as configured: 1 entry (all), 10 (per parameter
/// kind, repeated for every body) or `10 · bodies`.
fn per_parameter(
    field: &'static str,
    v: &[f64],
    bodies: usize,
    check_gain: bool,
) -> Result<DVector<f64>, ControlError> {
    let p = PARAMS_PER_BODY * bodies;
    let out = match v.len() {
        1 => DVector::from_element(p, v[0]),
        PARAMS_PER_BODY => DVector::from_fn(p, |i, _| v[i % PARAMS_PER_BODY]),
        k if k == p => DVector::from_column_slice(v),
        k => {
            return Err(ControlError::InvalidParameter {
                field,
                message: format!(
                    "has {k} entries: give 1, {PARAMS_PER_BODY} (one per parameter {:?}) or \
                     {p} ({bodies} estimated bodies × {PARAMS_PER_BODY})",
                    PARAMETER_NAMES
                ),
            });
        }
    };
    if check_gain {
        super::gains::check_gains(field, v)?;
    } else if let Some(i) = v.iter().position(|x| x.is_nan()) {
        return Err(ControlError::InvalidParameter {
            field,
            message: format!("entry {i} is NaN"),
        });
    }
    Ok(out)
}

/// The Slotine–Li adaptive law (module docs).
#[derive(Clone, Debug)]
pub struct Adaptive {
    c: Common,
    target: JointTarget,
    rd: RegressorData,
    lambda: DVector<f64>,
    kd: DVector<f64>,
    /// `estimated[i]`: body `i`'s parameters are estimated.
    estimated: Vec<bool>,
    /// The estimated bodies, ascending (parameter block `k` is body
    /// `bodies[k]`).
    bodies: Vec<usize>,
    gamma: DVector<f64>,
    lower: DVector<f64>,
    upper: DVector<f64>,
    estimate: DVector<f64>,
    /// `â_k`: the estimate the last torque used (before that tick's
    /// adaptation step).
    applied: DVector<f64>,
    initial: DVector<f64>,
    names: Vec<String>,
    qd_r: DVector<f64>,
    qdd_r: DVector<f64>,
    s: DVector<f64>,
    t_prev: Option<f64>,
}

impl Adaptive {
    /// Builds the law on its own copy of `model` (which also gives the
    /// initial estimate and the fixed bodies).
    pub fn new(
        model: Model,
        reference: super::Reference,
        cfg: &AdaptiveLawConfig,
    ) -> Result<Self, ControlError> {
        let n = model.dof();
        let lambda = expand("lambda", &cfg.lambda, n, Space::Joints)?;
        let kd = expand("kd", &cfg.kd, n, Space::Joints)?;
        let bodies = cfg.adapt.bodies(&model)?;
        let k = bodies.len();
        let gamma = per_parameter("gamma", &cfg.gamma, k, true)?;
        let bound = |field, v: &Option<Vec<f64>>, default: f64| match v {
            Some(v) => per_parameter(field, v, k, false),
            None => Ok(DVector::from_element(PARAMS_PER_BODY * k, default)),
        };
        let lower = bound("lower", &cfg.lower, f64::NEG_INFINITY)?;
        let upper = bound("upper", &cfg.upper, f64::INFINITY)?;
        let mut initial = DVector::zeros(PARAMS_PER_BODY * k);
        let mut names = Vec::with_capacity(PARAMS_PER_BODY * k);
        for (b, &body) in bodies.iter().enumerate() {
            let pi = model.bodies[body].to_parameters();
            for (p, (v, kind)) in pi.iter().zip(PARAMETER_NAMES).enumerate() {
                let i = PARAMS_PER_BODY * b + p;
                initial[i] = *v;
                names.push(format!("{}.{kind}", model.joints[body].name));
                if lower[i] > upper[i] {
                    return Err(ControlError::InvalidParameter {
                        field: "lower",
                        message: format!(
                            "bound of {} is above `upper` ({} > {})",
                            names[i], lower[i], upper[i]
                        ),
                    });
                }
                if !(lower[i]..=upper[i]).contains(v) {
                    return Err(ControlError::InvalidParameter {
                        field: "lower",
                        message: format!(
                            "the initial estimate {} = {v} (the controller's model) is outside \
                             [{}, {}]",
                            names[i], lower[i], upper[i]
                        ),
                    });
                }
            }
        }
        let mut c = Common::new(
            model,
            cfg.orientation,
            cfg.damping,
            cfg.manipulability_threshold,
        )?;
        let target = JointTarget::new("adaptive", &mut c, reference)?;
        let estimated = (0..n).map(|i| bodies.contains(&i)).collect();
        Ok(Self {
            rd: RegressorData::new(&c.model),
            c,
            target,
            lambda,
            kd,
            estimated,
            bodies,
            gamma,
            lower,
            upper,
            estimate: initial.clone(),
            applied: initial.clone(),
            initial,
            names,
            qd_r: DVector::zeros(n),
            qdd_r: DVector::zeros(n),
            s: DVector::zeros(n),
            t_prev: None,
        })
    }

    /// The controller's model.
    pub fn model(&self) -> &Model {
        &self.c.model
    }

    /// The current estimate `â`, 10 per estimated body in
    /// [`parameter_names`](Self::parameter_names) order.
    pub fn estimate(&self) -> &[f64] {
        self.estimate.as_slice()
    }

    /// The initial estimate (the controller's model).
    pub fn initial_estimate(&self) -> &[f64] {
        self.initial.as_slice()
    }

    /// `"<joint>.<parameter>"` of every estimated parameter.
    pub fn parameter_names(&self) -> &[String] {
        &self.names
    }

    /// The estimated bodies (joint indices), ascending.
    pub fn estimated_bodies(&self) -> &[usize] {
        &self.bodies
    }

    /// The diagonal of `Γ`.
    pub fn gamma(&self) -> &[f64] {
        self.gamma.as_slice()
    }

    /// The sliding variable `s = q̃̇ + Λ q̃` of the last tick (NaN after a
    /// tick with a non-finite measurement).
    pub fn sliding(&self) -> &[f64] {
        self.s.as_slice()
    }

    /// `â_k`: the estimate the last tick's torque used (the estimate
    /// before that tick's adaptation step).
    pub fn applied_estimate(&self) -> &[f64] {
        self.applied.as_slice()
    }
}

impl Controller for Adaptive {
    fn compute(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut ControlOutput) {
        let n = self.c.dof();
        self.applied.copy_from(&self.estimate);
        if !self.target.begin(&mut self.c, t, q, qd, out) {
            self.s.fill(f64::NAN);
            return;
        }
        let r = &self.target.r;
        for i in 0..n {
            let e = q[i] - r.q[i];
            let ed = qd[i] - r.qd[i];
            self.qd_r[i] = r.qd[i] - self.lambda[i] * e;
            self.qdd_r[i] = r.qdd[i] - self.lambda[i] * ed;
            self.s[i] = ed + self.lambda[i] * e;
        }
        slotine_li_split(
            &self.c.model,
            &mut self.rd,
            q,
            qd,
            self.qd_r.as_slice(),
            self.qdd_r.as_slice(),
            &self.estimated,
        );
        // τ = τ_known + Y_est â − K_D s
        let y = &self.rd.regressor;
        for i in 0..n {
            let mut tau = self.rd.tau[i] - self.kd[i] * self.s[i];
            for (b, &body) in self.bodies.iter().enumerate() {
                for p in 0..PARAMS_PER_BODY {
                    tau +=
                        y[(i, PARAMS_PER_BODY * body + p)] * self.estimate[PARAMS_PER_BODY * b + p];
                }
            }
            out.tau[i] = tau;
        }
        // â ← Π(â − Γ Yᵀ s Δt)
        let dt = self.t_prev.map_or(0.0, |tp| t - tp);
        if dt > 0.0 && dt.is_finite() {
            for (b, &body) in self.bodies.iter().enumerate() {
                for p in 0..PARAMS_PER_BODY {
                    let k = PARAMS_PER_BODY * b + p;
                    let col = PARAMS_PER_BODY * body + p;
                    let mut yts = 0.0;
                    for i in 0..n {
                        yts += y[(i, col)] * self.s[i];
                    }
                    let a = self.estimate[k] - self.gamma[k] * yts * dt;
                    if a.is_finite() {
                        self.estimate[k] = a.clamp(self.lower[k], self.upper[k]);
                    }
                }
            }
        }
        if t.is_finite() {
            self.t_prev = Some(t);
        }
        self.c.add_friction_compensation(qd, &mut out.tau);
        if !all_finite(out.tau.as_slice()) {
            gravity(&self.c.model, &mut self.c.data, q);
        }
        sanitize_torque(
            &mut out.tau,
            Some(&self.c.data.g),
            &self.c.effort,
            &mut out.flags,
        );
    }

    fn dof(&self) -> usize {
        self.c.dof()
    }

    fn name(&self) -> &'static str {
        "adaptive"
    }

    fn parameter_estimate(&self) -> Option<super::ParameterEstimate<'_>> {
        Some(super::ParameterEstimate {
            names: &self.names,
            values: self.estimate.as_slice(),
            applied: self.applied.as_slice(),
            gamma: self.gamma.as_slice(),
            sliding: self.s.as_slice(),
        })
    }
}
