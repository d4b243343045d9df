//! Cartesian impedance control (`law = "cartesian_impedance"`): the tool
//! behaves like a spring–damper of stiffness `K` [N/m, N·m/rad] around the
//! target, which is what makes contact with an unknown environment safe
//! (N. Hogan, "Impedance control: an approach to manipulation", ASME J.
//! Dyn. Syst. Meas. Control 107, 1985; Siciliano et al. §9.3; Franka's
//! `cartesian_impedance_example_controller`):
//!
//! ```text
//! τ = Jᵀ (K e_x − D ẋ) + C(q, q̇) q̇ + g(q) + τ_f(q̇) + (1 − Jᵀ J̄ᵀ) τ₀
//! ```
//!
//! with `e_x = −(x − x_d) = [p_d − p; log(R_d Rᵀ)^∨]` (the orientation error
//! of the `opspace` law, world axes, [`crate::control`]), `ẋ = J q̇` (the
//! world-aligned frame Jacobian of the end-effector frame), `K` diagonal
//! and the null-space posture `τ₀ = Kp_null (q_posture − q) − Kd_null q̇`
//! projected with the dynamically consistent `J̄` (redundant arms). No
//! inertia shaping: the apparent inertia stays the robot's own `Λ(q)`, so
//! no force measurement is needed. At rest in contact the external wrench
//! `F_ext` balances the spring, `K e_x = −F_ext`: along a wall's normal of
//! stiffness `K_w`, a target `d` behind the surface settles at the
//! penetration `δ = K d / (K + K_w)` with the force `K K_w d / (K + K_w)`
//! (two springs in series).
//!
//! **Damping.** `D` follows from the damping ratios `ζ` (per task axis,
//! default 1):
//! * `damping_design = "lambda"` (default): the factorisation design of
//!   A. Albu-Schäffer, C. Ott, U. Frese, G. Hirzinger, "Cartesian impedance
//!   control of redundant robots: recent results with the DLR-light-weight-
//!   arms", ICRA 2003, eq. (13): `D = Λ½ Z K½ + K½ Z Λ½`, `Z = diag(ζ)`,
//!   with the symmetric square root of `Λ = (J M⁻¹ Jᵀ)⁻¹` (damped near
//!   singularities like the `opspace` law). For a diagonal `Λ` it is the
//!   `D_ii = 2 ζ_i √(Λ_ii K_ii)` of a mass–spring–damper per axis.
//! * `damping_design = "unit_mass"`: `D = 2 ζ √K` entry by entry (Franka's
//!   example; critical damping only for a unit apparent mass).
//!
//! **Torque-rate limit** (optional `torque_rate_limit` [N·m/s], Franka's
//! 1 N·m per 1 kHz tick is 1000): `τ_k ∈ τ_{k−1} ± rate·Δt` entry by entry,
//! `Δt` the time since the previous tick (nothing on the first tick).
//!
//! **Target filtering** (optional `target_time_constant` `T` [s]): the law
//! tracks a first-order filtered target, `x_f ← x_f + α (x_d − x_f)`,
//! `R_f ← slerp(R_f, R_d, α)`, `α = 1 − e^{−Δt/T}` (Franka's
//! `filter_params` = 0.005 per 1 kHz tick is `T ≈ 0.2 s`), so a jump of the
//! set point does not jump the torque. The reported `x_d` is the filtered
//! one.
//!
//! A joint reference is converted by forward kinematics as for the other
//! Cartesian laws ([`super::task`]).

use nalgebra::{DVector, Matrix6, SMatrix, Vector6};
use serde::{Deserialize, Serialize};

use super::core::DEFAULT_DAMPING;
use super::core::DEFAULT_MANIPULABILITY_THRESHOLD;
use super::gains::{Space, expand, opt_scalar_or_list, scalar_or_list};
use super::linalg::{add_jt_mul, jac_mul, variable_damping};
use super::task::{TargetFilter, TaskCore};
use super::task_config::{TaskLawConfig, task_law_config};
use super::{ControlError, ControlOutput, Controller, Reference, SINGULAR};
use crate::dynamics::{
    ReferenceFrame, frame_jacobian, joint_space_dynamics, operational_space_from_jacobian,
};
use crate::model::Model;

/// How `D` follows from the damping ratios (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingDesign {
    /// `D = Λ½ Z K½ + K½ Z Λ½` (Albu-Schäffer et al. 2003).
    #[default]
    Lambda,
    /// `D = 2 ζ √K` (unit apparent mass, Franka's example).
    UnitMass,
}

task_law_config! {
    /// Parameters of [`CartesianImpedance`] (`law = "cartesian_impedance"`).
    ///
    /// ```toml
    /// [controller]
    /// law = "cartesian_impedance"
    /// stiffness = [800.0, 800.0, 400.0]   # N/m: 1 or 3 entries with orientation_stiffness, else 1 or k
    /// orientation_stiffness = 40.0        # N·m/rad, 1 or 3 entries (6-D task only)
    /// damping_ratio = 1.0                 # ζ, 1 or k entries (default 1)
    /// damping_design = "lambda"           # or "unit_mass"
    /// torque_rate_limit = 1000.0          # optional, N·m/s (Franka: 1 N·m per 1 kHz tick)
    /// target_time_constant = 0.05         # optional, s: first-order filter of the target
    /// kp_null = 10.0                      # null-space posture (redundant arms), as for opspace
    /// posture = [...]                     # optional, default q at the first tick
    /// ```
    ///
    /// (`orientation`, `damping`, `manipulability_threshold`, `kd_null` as for
    /// the other Cartesian laws.)
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct ImpedanceLawConfig {
        /// Translational stiffness [N/m] (all `k` task axes [N/m, N·m/rad]
        /// without `orientation_stiffness`).
        #[serde(deserialize_with = "scalar_or_list")]
        pub stiffness: Vec<f64>,
        /// Rotational stiffness [N·m/rad] (6-D task), 1 or 3 entries.
        #[serde(
            default,
            deserialize_with = "opt_scalar_or_list",
            skip_serializing_if = "Option::is_none"
        )]
        pub orientation_stiffness: Option<Vec<f64>>,
        /// `ζ` per task axis (or one for all); default 1.
        #[serde(
            default,
            deserialize_with = "opt_scalar_or_list",
            skip_serializing_if = "Option::is_none"
        )]
        pub damping_ratio: Option<Vec<f64>>,
        #[serde(default)]
        pub damping_design: DampingDesign,
        /// `|τ_k − τ_{k−1}| ≤ rate · Δt` [N·m/s].
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub torque_rate_limit: Option<f64>,
        /// Time constant of the target filter [s].
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub target_time_constant: Option<f64>,
        ..TaskShared,
    }
}

impl ImpedanceLawConfig {
    /// `stiffness` (one for all task axes or one per axis), all else
    /// default.
    pub fn new(stiffness: Vec<f64>) -> Self {
        Self {
            stiffness,
            orientation_stiffness: None,
            damping_ratio: None,
            damping_design: DampingDesign::default(),
            torque_rate_limit: None,
            target_time_constant: None,
            orientation: None,
            damping: DEFAULT_DAMPING,
            manipulability_threshold: DEFAULT_MANIPULABILITY_THRESHOLD,
            kp_null: None,
            kd_null: None,
            posture: None,
        }
    }

    /// The task-law keys shared with `cartesian_pd`/`opspace` (the
    /// stiffness as `kp`).
    fn task(&self) -> TaskLawConfig {
        let (kp, okp) = (self.stiffness.clone(), self.orientation_stiffness.clone());
        self.task_law_with(kp, None, okp, None)
    }
}

/// An optional positive, finite parameter; errors name `field`.
pub(super) fn positive(field: &'static str, v: Option<f64>) -> Result<Option<f64>, ControlError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(ControlError::InvalidParameter {
            field,
            message: format!("must be finite and > 0, got {x}"),
        }),
        v => Ok(v),
    }
}

/// Joint-torque rate limiter `τ_k ∈ τ_{k−1} ± rate·Δt`.
#[derive(Clone, Debug)]
pub(super) struct RateLimit {
    rate: f64,
    prev: DVector<f64>,
    t_prev: f64,
    ready: bool,
}

impl RateLimit {
    pub fn new(rate: f64, n: usize) -> Self {
        Self {
            rate,
            prev: DVector::zeros(n),
            t_prev: 0.0,
            ready: false,
        }
    }

    /// Limits `tau` against the previous output and remembers it.
    pub fn apply(&mut self, t: f64, tau: &mut DVector<f64>) {
        if self.ready && t > self.t_prev {
            let step = self.rate * (t - self.t_prev);
            for i in 0..tau.len() {
                tau[i] = tau[i].clamp(self.prev[i] - step, self.prev[i] + step);
            }
        }
        self.prev.copy_from(tau);
        self.t_prev = t;
        self.ready = true;
    }
}

/// Cartesian impedance control (module docs).
#[derive(Clone, Debug)]
pub struct CartesianImpedance {
    s: TaskCore,
    zeta: Vector6<f64>,
    design: DampingDesign,
    rate: Option<RateLimit>,
}

impl CartesianImpedance {
    /// Builds the law on its own copy of `model`.
    pub fn new(
        model: Model,
        reference: Reference,
        cfg: &ImpedanceLawConfig,
    ) -> Result<Self, ControlError> {
        let n = model.dof();
        let mut s = TaskCore::new("cartesian_impedance", model, reference, &cfg.task())?;
        let k = s.k();
        let mut zeta = Vector6::zeros();
        let z = expand(
            "damping_ratio",
            cfg.damping_ratio.as_deref().unwrap_or(&[1.0]),
            k,
            Space::Task,
        )?;
        zeta.rows_mut(0, k).copy_from(&z);
        let rate =
            positive("torque_rate_limit", cfg.torque_rate_limit)?.map(|r| RateLimit::new(r, n));
        s.filter =
            positive("target_time_constant", cfg.target_time_constant)?.map(TargetFilter::new);
        Ok(Self {
            s,
            zeta,
            design: cfg.damping_design,
            rate,
        })
    }

    /// Number of task rows `k` (2, 3 or 6).
    pub fn task_dim(&self) -> usize {
        self.s.k()
    }

    /// The stiffness per task axis (entries `k..6` zero).
    pub fn stiffness(&self) -> &Vector6<f64> {
        &self.s.kp
    }
}

/// `D = Λ½ Z K½ + K½ Z Λ½` on the leading `k×k` block of `lambda`
/// (`k` = 2, 3 or 6), with the symmetric square root of `Λ` from its
/// eigendecomposition (fixed-size, on the stack).
fn lambda_damping(
    k: usize,
    lambda: &Matrix6<f64>,
    kp: &Vector6<f64>,
    zeta: &Vector6<f64>,
) -> Matrix6<f64> {
    macro_rules! go {
        ($k:literal) => {{
            let l = SMatrix::<f64, $k, $k>::from_fn(|r, c| 0.5 * (lambda[(r, c)] + lambda[(c, r)]));
            let eig = l.symmetric_eigen();
            let sq = eig.eigenvalues.map(|v| v.max(0.0).sqrt());
            let v = eig.eigenvectors;
            let root = v * SMatrix::<f64, $k, $k>::from_diagonal(&sq) * v.transpose();
            let kz =
                SMatrix::<f64, $k, $k>::from_fn(
                    |r, c| {
                        if r == c { zeta[r] * kp[r].sqrt() } else { 0.0 }
                    },
                );
            let d = root * kz + kz * root;
            let mut out = Matrix6::zeros();
            out.fixed_view_mut::<$k, $k>(0, 0).copy_from(&d);
            out
        }};
    }
    match k {
        2 => go!(2),
        3 => go!(3),
        _ => go!(6),
    }
}

fn unit_mass_damping(kp: &Vector6<f64>, zeta: &Vector6<f64>) -> Matrix6<f64> {
    Matrix6::from_diagonal(&Vector6::from_fn(|i, _| 2.0 * zeta[i] * kp[i].sqrt()))
}

impl Controller for CartesianImpedance {
    fn compute(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut ControlOutput) {
        let s = &mut self.s;
        let Some(st) = s.begin(t, q, qd, out) else {
            return;
        };
        let k = s.k();
        let lambda = variable_damping(st.w, s.c.threshold, s.c.damping);
        let (m, d) = (&s.c.model, &mut s.c.data);
        // begin() left J (and the placements) at q.
        let ok = operational_space_from_jacobian(m, d, qd, s.c.frame, s.c.block, lambda).is_ok();
        if !ok {
            // Only with zero damping at a singularity: no Λ, no null space.
            out.flags |= SINGULAR;
            joint_space_dynamics(m, d, q, qd, s.c.frame);
            frame_jacobian(m, d, q, s.c.frame, ReferenceFrame::LocalWorldAligned);
        }
        let damping = match (self.design, ok) {
            (DampingDesign::Lambda, true) => lambda_damping(k, &d.lambda, &s.kp, &self.zeta),
            _ => unit_mass_damping(&s.kp, &self.zeta),
        };
        let xdot = jac_mul(&d.jacobian, k, qd);
        let f = s.kp.component_mul(&st.e) - damping * xdot;
        for i in 0..q.len() {
            out.tau[i] = d.cqd[i] + d.g[i];
        }
        add_jt_mul(&d.jacobian, k, &f, &mut out.tau);
        if ok && s.redundant() {
            s.posture_torque(q, qd);
            s.add_null_space(&mut out.tau);
        }
        s.c.add_friction_compensation(qd, &mut out.tau);
        if let Some(r) = &mut self.rate {
            r.apply(t, &mut out.tau);
        }
        s.sanitize(out);
    }

    fn dof(&self) -> usize {
        self.s.c.dof()
    }

    fn name(&self) -> &'static str {
        "cartesian_impedance"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_design_is_critical_damping_per_axis_for_a_diagonal_inertia() {
        let mut l = Matrix6::zeros();
        l[(0, 0)] = 2.0;
        l[(1, 1)] = 8.0;
        l[(2, 2)] = 0.5;
        let kp = Vector6::new(100.0, 200.0, 50.0, 0.0, 0.0, 0.0);
        let z = Vector6::new(1.0, 0.7, 1.0, 0.0, 0.0, 0.0);
        let d = lambda_damping(3, &l, &kp, &z);
        for i in 0..3 {
            let want = 2.0 * z[i] * (l[(i, i)] * kp[i]).sqrt();
            assert!((d[(i, i)] - want).abs() < 1e-12 * want, "{d}");
        }
        assert!(
            (d[(0, 1)].abs() + d[(0, 2)].abs() + d[(1, 2)].abs()) < 1e-12,
            "{d}"
        );
        // rotated Λ: D is symmetric positive definite and reduces to the
        // same design in Λ's eigenbasis when K is isotropic
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.5, 1.1);
        let full = r.matrix() * l.fixed_view::<3, 3>(0, 0) * r.matrix().transpose();
        let mut l2 = Matrix6::zeros();
        l2.fixed_view_mut::<3, 3>(0, 0).copy_from(&full);
        let iso = Vector6::new(100.0, 100.0, 100.0, 0.0, 0.0, 0.0);
        let one = Vector6::new(1.0, 1.0, 1.0, 0.0, 0.0, 0.0);
        let d2 = lambda_damping(3, &l2, &iso, &one)
            .fixed_view::<3, 3>(0, 0)
            .into_owned();
        let back = r.matrix().transpose() * d2 * r.matrix();
        for i in 0..3 {
            let want = 2.0 * (l[(i, i)] * 100.0).sqrt();
            assert!((back[(i, i)] - want).abs() < 1e-9 * want, "{back}");
        }
        assert!(
            (back[(0, 1)].abs() + back[(0, 2)].abs() + back[(1, 2)].abs()) < 1e-9,
            "{back}"
        );
    }

    #[test]
    fn the_rate_limit_bounds_each_step() {
        let mut r = RateLimit::new(1000.0, 2);
        let mut tau = DVector::from_vec(vec![5.0, -5.0]);
        r.apply(0.0, &mut tau);
        assert_eq!(tau.as_slice(), &[5.0, -5.0], "first tick unlimited");
        let mut tau = DVector::from_vec(vec![10.0, -5.5]);
        r.apply(1e-3, &mut tau);
        assert!(
            (tau[0] - 6.0).abs() < 1e-12 && (tau[1] + 5.5).abs() < 1e-12,
            "{tau}"
        );
    }
}
