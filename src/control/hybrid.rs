//! Hybrid force/motion control (`law = "hybrid_force"`) in the operational
//! space: some task-frame directions are force-controlled, the others
//! motion-controlled (M. H. Raibert, J. J. Craig, "Hybrid position/force
//! control of manipulators", ASME J. Dyn. Syst. Meas. Control 103, 1981;
//! with the dynamics of O. Khatib, "A unified approach for motion and force
//! control of robot manipulators: the operational space formulation", IEEE
//! J. Robotics and Automation 3(1), 1987, §IV; Siciliano et al. §9.6–9.7).
//!
//! With the task frame's rotation `R_t` (world axes; `task_frame` = roll,
//! pitch, yaw), the diagonal selection `S` (1 = force-controlled task axis),
//! `R = diag(R_t, R_t)` and the world-axes projections
//! `Ω_f = R S Rᵀ`, `Ω_m = 1 − Ω_f`:
//!
//! ```text
//! F = Λ (Ω_m ẍ* − Ω_f K_v ẋ) + Ω_f (F_d + K_P,f (F_d − F_m) + F_I) + μ + p
//! τ = Jᵀ F + (1 − Jᵀ J̄ᵀ) τ₀ + τ_f(q̇),     Ḟ_I = K_I,f Ω_f (F_d − F_m)
//! ```
//!
//! * motion: `ẍ* = ẍ_d + Kd ė_x + Kp e_x` exactly as the `opspace` law
//!   (errors, orientation, `Λ`, `μ`, `p`, damping near singularities,
//!   null-space posture `τ₀`): Λ-weighted, so with an exact model the motion
//!   directions follow `ë + Kd ė + Kp e = 0` and the motion command puts no
//!   acceleration into the force directions;
//! * force: the reference `F_d` (the wrench the tool is to exert on the
//!   environment, task axes → world) as feed-forward, a PI on the measured
//!   wrench `F_m` and active damping `K_v` [1/s] of the velocity along the
//!   force directions (the contact is a stiff spring; `K_v` damps it).
//!
//! **Measured wrench** (`force_source`): `"sensor"` — the F/T sensor of the
//! state ([`SensorWrench`](super::SensorWrench)), moved to the end-effector
//! frame's origin in world axes; `"observer"` — the momentum observer's
//! `τ_ext` ([`MomentumObserver`](super::MomentumObserver)) mapped by the
//! dynamically consistent inverse, `F_ext = J̄ᵀ τ_ext`. Either way
//! `F_m = −F_ext` (what the tool exerts on the environment).
//!
//! **Force reference** (exactly one of):
//! `force` — constant (one entry per force axis, in the order of the axes),
//! optionally ramped from 0 over `force_ramp` seconds after first contact;
//! `force_profile` — rows `[t, f_1, …]`, piecewise linear in the time
//! since first contact, held after the last row. Before the first contact
//! the reference is its value at 0.
//!
//! **Contact and its loss (declared behaviour).** The tool is in contact
//! when the measured force along the reference direction `u` (of the
//! constant force, or of the profile's first non-zero row) reaches `contact_threshold` [N], and leaves it
//! when that force falls below half the threshold (hysteresis). Out of
//! contact — before the first touch, or after losing it — the integral is
//! frozen and the force directions are velocity-controlled towards the
//! surface: `Ω_f`-part `= Λ K_v (v_a u − Ω_f ẋ)` with `approach_velocity`
//! `v_a` [m/s], so the tool approaches (again) at `v_a` instead of
//! accelerating into the void under the feed-forward force; the motion
//! directions go on tracking.
//!
//! **Reported target.** The law reports `x_d` with its force-axis
//! components replaced by the measured position (`p_d + Ω_f (p − p_d)`),
//! so the Cartesian tracking figures of a run are those of the motion
//! directions; the force reference is reported separately
//! ([`ControlOutput::force_ref`](super::ControlOutput::force_ref)).
//!
//! **Anti-windup.** The integral `F_I` does not integrate while out of
//! contact or when the previous tick's torque saturated, and its norm is
//! clamped to `force_integral_limit` [N] (default: the largest `|F_d|` of
//! the reference).

use nalgebra::{DVector, Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::gains::opt_scalar_or_list;
use super::linalg::{add_jt_mul, jac_mul, variable_damping};
use super::task::TaskCore;
use super::task_config::task_law_config;
use super::{
    ControlError, ControlOutput, Controller, Reference, SATURATED, SINGULAR, Sensed, SensorWrench,
};
use crate::dynamics::{OpSpaceBlock, gravity, operational_space_from_jacobian};
use crate::model::Model;

/// Default `K_P,f` (dimensionless).
pub const DEFAULT_FORCE_KP: f64 = 0.2;
/// Default `K_I,f` [1/s].
pub const DEFAULT_FORCE_KI: f64 = 20.0;
/// Default `K_v` [1/s].
pub const DEFAULT_FORCE_DAMPING: f64 = 100.0;
/// Default contact threshold [N].
pub const DEFAULT_CONTACT_THRESHOLD: f64 = 1.0;
/// Default approach velocity [m/s].
pub const DEFAULT_APPROACH_VELOCITY: f64 = 0.05;

/// Where the law reads the contact wrench (`force_source`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceSource {
    /// The plant's force/torque sensor (`[sensor]`).
    #[default]
    Sensor,
    /// The momentum observer's `τ_ext`.
    Observer,
}

task_law_config! {
    /// Parameters of [`HybridForce`] (`law = "hybrid_force"`).
    ///
    /// ```toml
    /// [controller]
    /// law = "hybrid_force"
    /// kp = 400.0                  # motion axes, 1/s² (Λ-weighted, as opspace); kd default 2√kp
    /// orientation_kp = 400.0      # (6-D task)
    /// task_frame = [3.14159, 0.0, 0.0]  # roll, pitch, yaw of the task frame in world (default 0)
    /// selection = [0, 0, 1, 0, 0, 0]    # per task axis: 1 = force-controlled
    /// force = 10.0                # N (N·m) along the force axes: what the tool exerts
    /// force_ramp = 0.2            # optional: s from first contact to the full force
    /// # force_profile = [[0.0, 5.0], [1.0, 10.0]]   # instead of force: [t, f_1, ...]
    /// force_kp = 0.2              # K_P,f
    /// force_ki = 20.0             # K_I,f [1/s]
    /// force_damping = 100.0       # K_v [1/s] along the force axes
    /// force_integral_limit = 10.0 # N, default max |F_d|
    /// force_source = "sensor"     # or "observer"
    /// contact_threshold = 1.0     # N
    /// approach_velocity = 0.05    # m/s, out of contact
    /// ```
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct HybridLawConfig {
        ..TaskGains,
        ..TaskShared,
        /// Roll, pitch, yaw [rad] of the task frame in world axes.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub task_frame: Option<[f64; 3]>,
        /// Per task axis: 1 = force-controlled, 0 = motion-controlled.
        pub selection: Vec<f64>,
        #[serde(
            default,
            deserialize_with = "opt_scalar_or_list",
            skip_serializing_if = "Option::is_none"
        )]
        pub force: Option<Vec<f64>>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force_ramp: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force_profile: Option<Vec<Vec<f64>>>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force_kp: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force_ki: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force_damping: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force_integral_limit: Option<f64>,
        #[serde(default)]
        pub force_source: ForceSource,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub contact_threshold: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub approach_velocity: Option<f64>,
    }
}

impl HybridLawConfig {
    /// The world-axes projection on the force-controlled translational
    /// directions, the upper-left block of `Ω_f = R S Rᵀ` (module docs):
    /// what the force error of a run is measured along
    /// (`analysis::contact`). `None` for a task frame or selection the law
    /// refuses.
    pub fn force_directions(&self) -> Option<Matrix3<f64>> {
        let rpy = self.task_frame.unwrap_or([0.0; 3]);
        if rpy.iter().any(|v| !v.is_finite()) || self.selection.len() < 2 {
            return None;
        }
        let rt = *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix();
        let mut sel = Matrix3::zeros();
        for (i, &v) in self.selection.iter().take(3).enumerate() {
            sel[(i, i)] = v;
        }
        Some(rt * sel * rt.transpose())
    }
}

/// The force reference in task axes (entries of motion axes zero).
#[derive(Clone, Debug)]
enum ForceReference {
    Constant { force: Vector6<f64>, ramp: f64 },
    Profile { t: Vec<f64>, f: Vec<Vector6<f64>> },
}

impl ForceReference {
    /// At `s` seconds since first contact (`s ≤ 0` before it).
    fn at(&self, s: f64) -> Vector6<f64> {
        match self {
            Self::Constant { force, ramp } => {
                if *ramp > 0.0 {
                    force * (s / ramp).clamp(0.0, 1.0)
                } else {
                    *force
                }
            }
            Self::Profile { t, f } => {
                if s <= t[0] {
                    return f[0];
                }
                for i in 1..t.len() {
                    if s <= t[i] {
                        let a = (s - t[i - 1]) / (t[i] - t[i - 1]);
                        return f[i - 1] * (1.0 - a) + f[i] * a;
                    }
                }
                f[t.len() - 1]
            }
        }
    }

    /// The direction the tool pushes in (task axes): of the constant force,
    /// or of the profile's first non-zero row; zero for a zero reference.
    fn direction(&self) -> Vector6<f64> {
        let f = match self {
            Self::Constant { force, .. } => *force,
            Self::Profile { f, .. } => f
                .iter()
                .copied()
                .find(|v| v.norm() > 0.0)
                .unwrap_or_default(),
        };
        if f.norm() > 0.0 { f / f.norm() } else { f }
    }

    fn max_norm(&self) -> f64 {
        match self {
            Self::Constant { force, .. } => force.norm(),
            Self::Profile { f, .. } => f.iter().map(|v| v.norm()).fold(0.0, f64::max),
        }
    }
}

fn invalid(field: &'static str, message: String) -> ControlError {
    ControlError::InvalidParameter { field, message }
}

fn nonneg(field: &'static str, v: Option<f64>, default: f64) -> Result<f64, ControlError> {
    let x = v.unwrap_or(default);
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(invalid(field, format!("must be finite and ≥ 0, got {x}")))
    }
}

/// Hybrid force/motion control (module docs).
#[derive(Clone, Debug)]
pub struct HybridForce {
    s: TaskCore,
    /// Task → world, `diag(R_t, R_t)`.
    rot: Matrix6<f64>,
    omega_f: Matrix6<f64>,
    omega_m: Matrix6<f64>,
    reference: ForceReference,
    kp_f: f64,
    ki_f: f64,
    kv: f64,
    i_limit: f64,
    threshold: f64,
    v_approach: f64,
    source: ForceSource,
    /// Unit direction of the reference in world axes (zero for a zero
    /// reference): contact is measured and approached along it.
    u: Vector6<f64>,
    integral: Vector6<f64>,
    t_prev: Option<f64>,
    t_contact: Option<f64>,
    in_contact: bool,
    saturated: bool,
    tau_ext: DVector<f64>,
    has_tau_ext: bool,
    wrench: Option<SensorWrench>,
}

impl HybridForce {
    /// Builds the law on its own copy of `model`; errors name the key.
    pub fn new(
        model: Model,
        reference: Reference,
        cfg: &HybridLawConfig,
    ) -> Result<Self, ControlError> {
        let n = model.dof();
        let s = TaskCore::new("hybrid_force", model, reference, &cfg.to_task_law())?;
        let k = s.k();
        if cfg.selection.len() != k {
            return Err(ControlError::Count {
                field: "selection".into(),
                got: cfg.selection.len(),
                expected: k,
                space: "task space",
                unit: "axes",
            });
        }
        if let Some(i) = cfg.selection.iter().position(|v| *v != 0.0 && *v != 1.0) {
            return Err(invalid(
                "selection",
                format!(
                    "entry {i} is {}: each entry is 0 (motion) or 1 (force)",
                    cfg.selection[i]
                ),
            ));
        }
        let axes: Vec<usize> = (0..k).filter(|&i| cfg.selection[i] == 1.0).collect();
        if axes.is_empty() {
            return Err(invalid(
                "selection",
                "selects no force-controlled axis (use opspace for pure motion)".into(),
            ));
        }
        let rpy = cfg.task_frame.unwrap_or([0.0; 3]);
        if rpy.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                "task_frame",
                format!("must be finite, got {rpy:?}"),
            ));
        }
        if s.c.block == OpSpaceBlock::PlanarXY && (rpy[0] != 0.0 || rpy[1] != 0.0) {
            return Err(invalid(
                "task_frame",
                "a planar arm's task frame can only turn about z (roll = pitch = 0)".into(),
            ));
        }
        let rt: Matrix3<f64> = *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix();
        let mut rot = Matrix6::zeros();
        rot.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        rot.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
        let mut sel = Matrix6::zeros();
        for &i in &axes {
            sel[(i, i)] = 1.0;
        }
        let mut omega_f = rot * sel * rot.transpose();
        // only the task rows exist (planar: x, y)
        for r in 0..6 {
            for c in 0..6 {
                if r >= k || c >= k {
                    omega_f[(r, c)] = 0.0;
                }
            }
        }
        let mut omega_m = -omega_f;
        for i in 0..k {
            omega_m[(i, i)] += 1.0;
        }
        let per_axis = |v: &[f64]| {
            let mut f = Vector6::zeros();
            for (j, &i) in axes.iter().enumerate() {
                f[i] = v[j];
            }
            f
        };
        let reference = match (&cfg.force, &cfg.force_profile) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "force_profile",
                    "give either force or force_profile, not both".into(),
                ));
            }
            (None, None) => {
                return Err(invalid(
                    "force",
                    "missing: the force reference (force = ..., or force_profile = [[t, f], ...])"
                        .into(),
                ));
            }
            (Some(f), None) => {
                let f = match f.len() {
                    1 => vec![f[0]; axes.len()],
                    l if l == axes.len() => f.clone(),
                    l => {
                        return Err(invalid(
                            "force",
                            format!(
                                "has {l} entries, the selection has {} force axes",
                                axes.len()
                            ),
                        ));
                    }
                };
                if let Some(i) = f.iter().position(|v| !v.is_finite()) {
                    return Err(invalid(
                        "force",
                        format!("entry {i} is not finite ({})", f[i]),
                    ));
                }
                let ramp = match cfg.force_ramp {
                    None => 0.0,
                    Some(r) if r.is_finite() && r > 0.0 => r,
                    Some(r) => {
                        return Err(invalid(
                            "force_ramp",
                            format!("must be finite and > 0, got {r}"),
                        ));
                    }
                };
                ForceReference::Constant {
                    force: per_axis(&f),
                    ramp,
                }
            }
            (None, Some(rows)) => {
                if cfg.force_ramp.is_some() {
                    return Err(invalid(
                        "force_ramp",
                        "only with a constant force (a profile ramps itself)".into(),
                    ));
                }
                if rows.is_empty() {
                    return Err(invalid("force_profile", "has no rows".into()));
                }
                let mut t = Vec::with_capacity(rows.len());
                let mut f = Vec::with_capacity(rows.len());
                for (i, row) in rows.iter().enumerate() {
                    if row.len() != 1 + axes.len() {
                        return Err(invalid(
                            "force_profile",
                            format!(
                                "row {i} has {} entries, expected 1 + {} ([t, one force per force axis])",
                                row.len(),
                                axes.len()
                            ),
                        ));
                    }
                    if row.iter().any(|v| !v.is_finite()) {
                        return Err(invalid("force_profile", format!("row {i} is not finite")));
                    }
                    if row[0] < 0.0 || t.last().is_some_and(|&p| row[0] <= p) {
                        return Err(invalid(
                            "force_profile",
                            format!(
                                "row {i}: times must start at ≥ 0 and increase, got {}",
                                row[0]
                            ),
                        ));
                    }
                    t.push(row[0]);
                    f.push(per_axis(&row[1..]));
                }
                ForceReference::Profile { t, f }
            }
        };
        let kp_f = nonneg("force_kp", cfg.force_kp, DEFAULT_FORCE_KP)?;
        let ki_f = nonneg("force_ki", cfg.force_ki, DEFAULT_FORCE_KI)?;
        let kv = nonneg("force_damping", cfg.force_damping, DEFAULT_FORCE_DAMPING)?;
        let i_limit = nonneg(
            "force_integral_limit",
            cfg.force_integral_limit,
            reference.max_norm(),
        )?;
        let v_approach = nonneg(
            "approach_velocity",
            cfg.approach_velocity,
            DEFAULT_APPROACH_VELOCITY,
        )?;
        let threshold = cfg.contact_threshold.unwrap_or(DEFAULT_CONTACT_THRESHOLD);
        if !(threshold.is_finite() && threshold > 0.0) {
            return Err(invalid(
                "contact_threshold",
                format!("must be finite and > 0, got {threshold}"),
            ));
        }
        let direction = reference.direction();
        Ok(Self {
            s,
            rot,
            omega_f,
            omega_m,
            reference,
            kp_f,
            ki_f,
            kv,
            i_limit,
            threshold,
            v_approach,
            source: cfg.force_source,
            u: rot * direction,
            integral: Vector6::zeros(),
            t_prev: None,
            t_contact: None,
            in_contact: false,
            saturated: false,
            tau_ext: DVector::zeros(n),
            has_tau_ext: false,
            wrench: None,
        })
    }

    /// Number of task rows `k` (2, 3 or 6).
    pub fn task_dim(&self) -> usize {
        self.s.k()
    }

    /// The force reference (world axes) at `t`, given the first contact.
    fn reference_at(&self, t: f64) -> Vector6<f64> {
        let since = self.t_contact.map_or(0.0, |tc| t - tc);
        self.rot * self.reference.at(since)
    }

    /// The measured wrench the tool exerts on the environment
    /// ([`measured_wrench`]).
    fn measured(&self) -> Option<Vector6<f64>> {
        let tau_ext = self.has_tau_ext.then_some(&self.tau_ext);
        measured_wrench(&self.s, self.source, tau_ext, self.wrench.as_ref())
    }
}

/// The measured wrench the tool exerts on the environment, world axes
/// about the end-effector origin (`F_m = −F_ext`), from `source`: the
/// observer's `τ_ext` through `J̄ᵀ`, or the sensor reading moved to the
/// end-effector origin; `None` without that measurement. Needs `J`, `J̄`
/// and the joint placements of `s` current. Allocation-free.
pub(super) fn measured_wrench(
    s: &TaskCore,
    source: ForceSource,
    tau_ext: Option<&DVector<f64>>,
    wrench: Option<&SensorWrench>,
) -> Option<Vector6<f64>> {
    let (d, k, n) = (&s.c.data, s.k(), s.c.dof());
    let ext = match source {
        ForceSource::Observer => {
            let tau_ext = tau_ext?;
            let mut f = Vector6::zeros();
            for r in 0..k {
                f[r] = (0..n).map(|c| d.jbar[(c, r)] * tau_ext[c]).sum();
            }
            f
        }
        ForceSource::Sensor => {
            let w = wrench?;
            let (parent, placement) = *d.frames.get(w.frame)?;
            let pose = match parent {
                Some(p) => d.o_m_i[p].compose(&placement),
                None => placement,
            };
            let f = pose.rot * Vector3::new(w.wrench[0], w.wrench[1], w.wrench[2]);
            let m_s = pose.rot * Vector3::new(w.wrench[3], w.wrench[4], w.wrench[5]);
            // moment about the end-effector origin
            let ee = d.o_m_f[s.c.frame].trans;
            let m = m_s + (pose.trans - ee).cross(&f);
            let mut v = Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
            for i in k..6 {
                v[i] = 0.0;
            }
            v
        }
    };
    Some(-ext)
}

impl Controller for HybridForce {
    fn sense(&mut self, sensed: &Sensed<'_>) {
        self.has_tau_ext = false;
        if let Some(r) = sensed.tau_ext
            && r.len() == self.tau_ext.len()
        {
            self.tau_ext.as_mut_slice().copy_from_slice(r);
            self.has_tau_ext = true;
        }
        self.wrench = sensed.wrench;
    }

    fn compute(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut ControlOutput) {
        let dt = self.t_prev.map_or(0.0, |p| (t - p).max(0.0));
        self.t_prev = Some(t);
        let Some(st) = self.s.begin(t, q, qd, out) else {
            return;
        };
        let k = self.s.k();
        // Report the motion target only: along the force axes the measured
        // position (so tracking statistics see the motion directions).
        let x = self.s.c.data.o_m_f[self.s.c.frame].trans;
        let pd = out.x_d_position;
        let of = self.omega_f.fixed_view::<3, 3>(0, 0).into_owned();
        out.x_d_position = pd + of * (x - pd);
        let mut xdd = self.s.target_acceleration()
            + self.s.kd.component_mul(&st.edot)
            + self.s.kp.component_mul(&st.e);
        for i in k..6 {
            xdd[i] = 0.0;
        }
        let lambda = variable_damping(st.w, self.s.c.threshold, self.s.c.damping);
        {
            let s = &mut self.s;
            let (m, d) = (&s.c.model, &mut s.c.data);
            if operational_space_from_jacobian(m, d, qd, s.c.frame, s.c.block, lambda).is_err() {
                // Only with zero damping at a singularity: hold against gravity.
                out.flags |= SINGULAR;
                gravity(m, d, q);
                out.tau.copy_from(&d.g);
                s.finish(out, qd);
                return;
            }
        }
        let xdot = jac_mul(&self.s.c.data.jacobian, k, qd);
        let f_m = self.measured();
        // contact along the reference direction, with hysteresis
        let u = self.u;
        let along = f_m.map(|f| {
            if u.norm() > 0.0 {
                u.dot(&f)
            } else {
                (self.omega_f * f).norm()
            }
        });
        self.in_contact = match along {
            None => false,
            Some(a) if self.in_contact => a >= 0.5 * self.threshold,
            Some(a) => a >= self.threshold,
        };
        if self.in_contact && self.t_contact.is_none() {
            self.t_contact = Some(t);
        }
        let f_d = self.reference_at(t);
        let lam = self.s.c.data.lambda;
        let force_part = match (self.in_contact, f_m) {
            (true, Some(fm)) => {
                let err = self.omega_f * (f_d - fm);
                if !self.saturated {
                    self.integral += err * (self.ki_f * dt);
                    let norm = self.integral.norm();
                    if norm > self.i_limit {
                        self.integral *= self.i_limit / norm;
                    }
                }
                self.omega_f * f_d + err * self.kp_f + self.integral
                    - lam * (self.omega_f * xdot) * self.kv
            }
            _ => lam * (u * self.v_approach - self.omega_f * xdot) * self.kv,
        };
        let d = &self.s.c.data;
        let f = lam * (self.omega_m * xdd) + force_part + d.mu + d.p;
        out.tau.fill(0.0);
        add_jt_mul(&d.jacobian, k, &f, &mut out.tau);
        if self.s.redundant() {
            self.s.posture_torque(q, qd);
            self.s.add_null_space(&mut out.tau);
        }
        self.s.finish(out, qd);
        self.saturated = out.flags & SATURATED != 0;
        out.has_force = true;
        out.in_contact = self.in_contact;
        out.force_ref = f_d;
        out.force_feedback = f_m.unwrap_or_else(Vector6::zeros);
    }

    fn dof(&self) -> usize {
        self.s.c.dof()
    }

    fn name(&self) -> &'static str {
        "hybrid_force"
    }
}
