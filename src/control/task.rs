//! Cartesian (operational-space) laws on the model's end-effector frame.
//!
//! Task coordinates are the leading `k` rows of the world-aligned frame
//! Jacobian: `k = 6` (position and orientation) when `orientation = true`
//! (the default for spatial arms with ≥ 6 joints), else the linear block of
//! [`OpSpaceBlock::linear_for`](crate::dynamics::OpSpaceBlock::linear_for):
//! `k = 2` for planar arms, `k = 3` otherwise. Errors (module docs of
//! [`crate::control`]): `e_x = [p_d − p; log(R_d Rᵀ)^∨]`,
//! `ė_x = ẋ_d − J q̇` with the world-aligned `ω` of `J q̇`.
//!
//! * [`CartesianPd`]: `τ = Jᵀ(Kp e_x + Kd ė_x) + g(q)` (Siciliano et al.
//!   §8.6, PD control with gravity compensation in the operational space,
//!   there with `−Kd ẋ`; for a set-point `ẋ_d = 0` both are the same, with a
//!   moving reference we damp the velocity error, as for
//!   [`PdGravity`](super::PdGravity)). Gains are a Cartesian stiffness
//!   [N/m, N·m/rad] and damping.
//! * [`OpSpace`]: `F = Λ(ẍ_d + Kd ė_x + Kp e_x) + μ + p`,
//!   `τ = Jᵀ F + (1 − Jᵀ J̄ᵀ) τ₀` (Khatib 1987; Siciliano et al. §8.6,
//!   inverse dynamics control in the operational space) with the
//!   operational-space inertia `Λ = (J M⁻¹ Jᵀ)⁻¹`, the bias `μ` and gravity
//!   `p = J̄ᵀ g` from [`operational_space`], the dynamically consistent
//!   inverse `J̄ = M⁻¹ Jᵀ Λ`, and the posture torque
//!   `τ₀ = Kp_null (q_posture − q) − Kd_null q̇` acting only in the null
//!   space (redundant arms, `n > k`, e.g. the Panda with `k = 6`). With an
//!   exact model the task error obeys `ë_x + Kd ė_x + Kp e_x = 0`.
//!
//! **Singularities.** Let `w = √det(J Jᵀ)` (task rows, at the measured `q`)
//! and `w₀` the configured `manipulability_threshold`.
//! * Square `J` (`n = k`) with `w ≥ w₀`: `J⁻ᵀ` is used directly, i.e. the
//!   `Λ = J⁻ᵀ M J⁻¹` path (Craig's `M_x`, see [`lambda_square`]): then
//!   `μ = J⁻ᵀ C q̇ − Λ J̇ q̇` and `p = J⁻ᵀ g`, so
//!   `τ = Jᵀ F = M J⁻¹(ẍ* − J̇ q̇) + C q̇ + g` with `ẍ* = ẍ_d + Kd ė_x + Kp e_x`,
//!   computed with one LU solve of `J` and no inversion of `J M⁻¹ Jᵀ`.
//! * Otherwise (redundant, or `w < w₀`): damped least squares
//!   `Λ = (J M⁻¹ Jᵀ + λ² 1)⁻¹` via [`operational_space`] with the variable
//!   damping `λ = λ₀ (1 − w/w₀)²` for `w < w₀`, 0 above (`λ₀` = `damping`),
//!   so nothing changes away from singularities and the torque stays
//!   bounded near them; [`SINGULAR`] is set while `w < w₀`.
//!
//! [`CartesianPd`] uses `Jᵀ` only (always defined); it adds the same
//! null-space posture term for redundant arms, with `J̄` from
//! [`operational_space`].
//!
//! A joint [`Reference`] is converted by forward kinematics at `q_d`:
//! `x_d = FK(q_d)`, `ẋ_d = J(q_d) q̇_d`, `ẍ_d = J q̈_d + J̇ q̇_d`.
//!
//! [`lambda_square`]: crate::dynamics::opspace::lambda_square

use nalgebra::{DVector, Matrix3, Rotation3, UnitQuaternion, Vector3, Vector6};

use crate::dynamics::ik::rotation_log;
use crate::dynamics::{
    ReferenceFrame, frame_classical_acceleration, frame_jacobian, gravity, joint_space_dynamics,
    operational_space_from_jacobian,
};
use crate::model::Model;
use crate::trajectory::{CartesianReference, CartesianTrajectory, JointReference, JointTrajectory};

use super::core::Common;
use super::gains::{Gains, Space, task_gains};
use super::linalg::{add_jt_mul, jac_mul, square_solve, variable_damping};
use super::task_config::TaskLawConfig;
use super::{ControlError, ControlOutput, Controller, NONFINITE_GUARD, Reference, SINGULAR};
use super::{all_finite, sanitize_torque};

#[derive(Clone, Debug)]
enum Source {
    Cartesian(CartesianTrajectory),
    Joint(JointTrajectory, JointReference),
}

/// The Cartesian reference of a task-space law.
#[derive(Clone, Debug)]
struct TaskTarget {
    source: Source,
    cart: CartesianReference,
    rot: Matrix3<f64>,
}

impl TaskTarget {
    fn update(&mut self, c: &mut Common, t: f64) {
        match &mut self.source {
            Source::Cartesian(traj) => {
                traj.sample(t, &mut self.cart);
                self.rot = *self.cart.orientation.to_rotation_matrix().matrix();
            }
            Source::Joint(traj, r) => {
                traj.sample(t, r);
                c.jacobian_at(r.q.as_slice());
                let pose = c.data.o_m_f[c.frame];
                let v = jac_mul(&c.data.jacobian, 6, r.qd.as_slice());
                let a = frame_classical_acceleration(
                    &c.model,
                    &mut c.data,
                    r.q.as_slice(),
                    r.qd.as_slice(),
                    Some(r.qdd.as_slice()),
                    c.frame,
                );
                self.rot = pose.rot;
                self.cart = CartesianReference {
                    position: pose.trans,
                    velocity: v.fixed_rows::<3>(0).into_owned(),
                    acceleration: a.fixed_rows::<3>(0).into_owned(),
                    orientation: UnitQuaternion::from_rotation_matrix(
                        &Rotation3::from_matrix_unchecked(pose.rot),
                    ),
                    angular_velocity: v.fixed_rows::<3>(3).into_owned(),
                    angular_acceleration: a.fixed_rows::<3>(3).into_owned(),
                };
            }
        }
    }

    fn velocity(&self) -> Vector6<f64> {
        stack(&self.cart.velocity, &self.cart.angular_velocity)
    }

    fn acceleration(&self) -> Vector6<f64> {
        stack(&self.cart.acceleration, &self.cart.angular_acceleration)
    }
}

fn stack(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// Task error and manipulability at the measured state.
pub(super) struct TaskState {
    pub e: Vector6<f64>,
    pub edot: Vector6<f64>,
    pub w: f64,
}

/// First-order filter of the Cartesian target (Franka's `filter_params`):
/// every tick `x_f ← x_f + α (x_d − x_f)` and `R_f ← slerp(R_f, R_d, α)` with
/// `α = 1 − e^{−Δt/T}`, `Δt` the time since the previous tick; the law
/// then tracks `x_f` (its velocity and acceleration are those of `x_d`).
#[derive(Clone, Debug)]
pub(super) struct TargetFilter {
    /// `T` [s].
    pub time_constant: f64,
    position: Vector3<f64>,
    orientation: UnitQuaternion<f64>,
    t_prev: f64,
    ready: bool,
}

impl TargetFilter {
    pub fn new(time_constant: f64) -> Self {
        Self {
            time_constant,
            position: Vector3::zeros(),
            orientation: UnitQuaternion::identity(),
            t_prev: 0.0,
            ready: false,
        }
    }

    /// Filters `cart` in place (position and orientation).
    fn apply(&mut self, t: f64, cart: &mut CartesianReference) {
        if !self.ready {
            self.position = cart.position;
            self.orientation = cart.orientation;
            self.ready = true;
        } else if t > self.t_prev {
            let a = 1.0 - (-(t - self.t_prev) / self.time_constant).exp();
            self.position += (cart.position - self.position) * a;
            self.orientation = self
                .orientation
                .try_slerp(&cart.orientation, a, 1e-12)
                .unwrap_or(cart.orientation);
        }
        self.t_prev = t;
        cart.position = self.position;
        cart.orientation = self.orientation;
    }
}

/// Parts shared by the Cartesian laws (also those of
/// [`super::impedance`] and [`super::hybrid`]).
#[derive(Clone, Debug)]
pub(super) struct TaskCore {
    pub c: Common,
    target: TaskTarget,
    /// Task gains; entries `k..6` are zero.
    pub kp: Vector6<f64>,
    pub kd: Vector6<f64>,
    kp_null: DVector<f64>,
    kd_null: DVector<f64>,
    posture: DVector<f64>,
    posture_ready: bool,
    /// Scratch: `τ₀`.
    tau0: DVector<f64>,
    /// Optional target filter (the impedance law's).
    pub filter: Option<TargetFilter>,
}

/// Default null-space stiffness [N·m/rad] (damping `2√Kp_null`).
pub const DEFAULT_KP_NULL: f64 = 10.0;

impl TaskCore {
    pub fn new(
        law: &'static str,
        model: Model,
        reference: Reference,
        cfg: &TaskLawConfig,
    ) -> Result<Self, ControlError> {
        let n = model.dof();
        let mut c = Common::new(
            model,
            cfg.orientation,
            cfg.damping,
            cfg.manipulability_threshold,
        )?;
        c.check_cartesian(law, None)?;
        let k = c.block.dim();
        let orientation = cfg.orientation_kp.as_ref().map(|kp| Gains {
            kp: kp.clone(),
            kd: cfg.orientation_kd.clone(),
        });
        if orientation.is_none() && cfg.orientation_kd.is_some() {
            return Err(ControlError::InvalidParameter {
                field: "orientation_kd",
                message: "needs orientation_kp".into(),
            });
        }
        let (kp, kd) = task_gains(
            &Gains {
                kp: cfg.kp.clone(),
                kd: cfg.kd.clone(),
            },
            orientation.as_ref(),
            k,
        )?;
        let null = Gains {
            kp: cfg.kp_null.clone().unwrap_or_else(|| vec![DEFAULT_KP_NULL]),
            kd: cfg.kd_null.clone(),
        };
        let (kp_null, kd_null) = null.resolve_named("kp_null", "kd_null", n, Space::Joints)?;
        let (posture, posture_ready) = match &cfg.posture {
            None => (DVector::zeros(n), false),
            Some(p) if p.len() != n => {
                return Err(ControlError::Count {
                    field: "posture".into(),
                    got: p.len(),
                    expected: n,
                    space: "model",
                    unit: "joints",
                });
            }
            Some(p) => {
                if let Some(i) = p.iter().position(|v| !v.is_finite()) {
                    return Err(ControlError::InvalidParameter {
                        field: "posture",
                        message: format!("entry {i} is not finite ({})", p[i]),
                    });
                }
                (DVector::from_column_slice(p), true)
            }
        };
        let source = match reference {
            Reference::Cartesian(traj) => {
                c.check_cartesian(law, Some(&traj))?;
                Source::Cartesian(traj)
            }
            Reference::Joint(traj) => {
                if traj.dof() != n {
                    return Err(ControlError::ReferenceDof {
                        expected: n,
                        got: traj.dof(),
                    });
                }
                Source::Joint(traj, JointReference::zeros(n))
            }
        };
        Ok(Self {
            c,
            target: TaskTarget {
                source,
                cart: CartesianReference::default(),
                rot: Matrix3::identity(),
            },
            kp,
            kd,
            kp_null,
            kd_null,
            posture,
            posture_ready,
            tau0: DVector::zeros(n),
            filter: None,
        })
    }

    /// `[p̈_d; ω̇_d]` of this tick's target.
    pub fn target_acceleration(&self) -> Vector6<f64> {
        self.target.acceleration()
    }

    pub fn k(&self) -> usize {
        self.c.block.dim()
    }

    /// Reference update, outputs and task error; `None` (torque already
    /// zeroed and flagged) when the measurement is not finite.
    pub fn begin(
        &mut self,
        t: f64,
        q: &[f64],
        qd: &[f64],
        out: &mut ControlOutput,
    ) -> Option<TaskState> {
        let n = self.c.dof();
        assert!(
            q.len() == n && qd.len() == n,
            "state has {} entries, the controller has {n} joints",
            q.len()
        );
        out.begin(n);
        self.target.update(&mut self.c, t);
        if let Some(f) = &mut self.filter {
            f.apply(t, &mut self.target.cart);
            self.target.rot = *self.target.cart.orientation.to_rotation_matrix().matrix();
        }
        out.set_x_d(
            self.target.cart.position,
            self.target.cart.orientation,
            self.c.block == crate::dynamics::OpSpaceBlock::Full,
        );
        let finite = all_finite(q) && all_finite(qd);
        if finite && !self.posture_ready {
            self.posture.copy_from_slice(q);
            self.posture_ready = true;
        }
        match &self.target.source {
            Source::Joint(_, r) => {
                out.q_d.copy_from(&r.q);
                out.qd_d.copy_from(&r.qd);
            }
            Source::Cartesian(_) => {
                out.q_d.copy_from(&self.posture);
                out.qd_d.fill(0.0);
            }
        }
        if !finite {
            out.tau.fill(0.0);
            out.flags |= NONFINITE_GUARD;
            return None;
        }
        let w = self.c.jacobian_at(q);
        out.manipulability = w;
        if w < self.c.threshold || w.is_nan() {
            out.flags |= SINGULAR;
        }
        let k = self.k();
        let x = self.c.data.o_m_f[self.c.frame];
        let dp = self.target.cart.position - x.trans;
        let dr = rotation_log(&(self.target.rot * x.rot.transpose()));
        let mut e = stack(&dp, &dr);
        let mut edot = self.target.velocity() - jac_mul(&self.c.data.jacobian, 6, qd);
        for i in k..6 {
            e[i] = 0.0;
            edot[i] = 0.0;
        }
        Some(TaskState { e, edot, w })
    }

    /// `τ₀ = Kp_null (q_posture − q) − Kd_null q̇` into `self.tau0`.
    pub fn posture_torque(&mut self, q: &[f64], qd: &[f64]) {
        for i in 0..q.len() {
            self.tau0[i] = self.kp_null[i] * (self.posture[i] - q[i]) - self.kd_null[i] * qd[i];
        }
    }

    /// `τ += (1 − Jᵀ J̄ᵀ) τ₀` with `J`, `J̄` current in `data`.
    pub fn add_null_space(&self, tau: &mut DVector<f64>) {
        let (d, k, n) = (&self.c.data, self.k(), self.c.dof());
        let mut y = Vector6::zeros();
        for r in 0..k {
            let mut acc = 0.0;
            for c in 0..n {
                acc += d.jbar[(c, r)] * self.tau0[c];
            }
            y[r] = acc;
        }
        for c in 0..n {
            let mut acc = self.tau0[c];
            for r in 0..k {
                acc -= d.jacobian[(r, c)] * y[r];
            }
            tau[c] += acc;
        }
    }

    pub fn redundant(&self) -> bool {
        self.c.dof() > self.k()
    }

    /// Friction compensation, then the common output stage.
    pub fn finish(&self, out: &mut ControlOutput, qd: &[f64]) {
        self.c.add_friction_compensation(qd, &mut out.tau);
        self.sanitize(out);
    }

    /// The common output stage only (gravity as the NaN fallback).
    pub fn sanitize(&self, out: &mut ControlOutput) {
        sanitize_torque(
            &mut out.tau,
            Some(&self.c.data.g),
            &self.c.effort,
            &mut out.flags,
        );
    }
}

macro_rules! task_law {
    ($(#[$doc:meta])* $name:ident, $law:literal) => {
        $(#[$doc])*
        #[derive(Clone, Debug)]
        pub struct $name(TaskCore);

        impl $name {
            /// Builds the law on its own copy of `model` (checks the gains,
            /// posture and reference against it).
            pub fn new(model: Model, reference: Reference, cfg: &TaskLawConfig) -> Result<Self, ControlError> {
                TaskCore::new($law, model, reference, cfg).map(Self)
            }

            /// The controller's model.
            pub fn model(&self) -> &Model {
                &self.0.c.model
            }

            /// Number of task rows `k` (2, 3 or 6).
            pub fn task_dim(&self) -> usize {
                self.0.k()
            }
        }
    };
}

task_law!(
    /// Cartesian PD with gravity compensation (module docs).
    CartesianPd,
    "cartesian_pd"
);
task_law!(
    /// Operational-space inverse dynamics control (module docs).
    OpSpace,
    "opspace"
);

impl Controller for CartesianPd {
    fn compute(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut ControlOutput) {
        let s = &mut self.0;
        let Some(st) = s.begin(t, q, qd, out) else {
            return;
        };
        let k = s.k();
        let f = s.kp.component_mul(&st.e) + s.kd.component_mul(&st.edot);
        let mut null_ok = false;
        if s.redundant() {
            let lambda = variable_damping(st.w, s.c.threshold, s.c.damping);
            let (m, d) = (&s.c.model, &mut s.c.data);
            // begin() left J (and the placements) at q.
            null_ok =
                operational_space_from_jacobian(m, d, qd, s.c.frame, s.c.block, lambda).is_ok();
            if !null_ok {
                out.flags |= SINGULAR;
                // operational_space stopped early: make J and g current again
                frame_jacobian(m, d, q, s.c.frame, ReferenceFrame::LocalWorldAligned);
                gravity(m, d, q);
            }
        } else {
            gravity(&s.c.model, &mut s.c.data, q);
        }
        out.tau.copy_from(&s.c.data.g);
        add_jt_mul(&s.c.data.jacobian, k, &f, &mut out.tau);
        if null_ok {
            s.posture_torque(q, qd);
            s.add_null_space(&mut out.tau);
        }
        s.finish(out, qd);
    }

    fn dof(&self) -> usize {
        self.0.c.dof()
    }

    fn name(&self) -> &'static str {
        "cartesian_pd"
    }
}

impl Controller for OpSpace {
    fn compute(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut ControlOutput) {
        let s = &mut self.0;
        let Some(st) = s.begin(t, q, qd, out) else {
            return;
        };
        let (k, n) = (s.k(), s.c.dof());
        // ẍ* = ẍ_d + Kd ė_x + Kp e_x
        let mut xdd =
            s.target.acceleration() + s.kd.component_mul(&st.edot) + s.kp.component_mul(&st.e);
        for i in k..6 {
            xdd[i] = 0.0;
        }
        let well = st.w >= s.c.threshold;
        let mut lambda = variable_damping(st.w, s.c.threshold, s.c.damping);
        if n == k && well {
            // Λ = J⁻ᵀ M J⁻¹:  τ = M J⁻¹ (ẍ* − J̇ q̇) + C q̇ + g
            let (m, d) = (&s.c.model, &mut s.c.data);
            let rhs = xdd - joint_space_dynamics(m, d, q, qd, s.c.frame);
            if square_solve(&d.jacobian, k, &rhs, &mut d.tmp) {
                for r in 0..n {
                    let mut acc = d.cqd[r] + d.g[r];
                    for c in 0..n {
                        acc += d.mass_matrix[(r, c)] * d.tmp[c];
                    }
                    out.tau[r] = acc;
                }
                s.finish(out, qd);
                return;
            }
            // numerically singular after all: damped path below
            out.flags |= SINGULAR;
            lambda = s.c.damping;
        }
        let (m, d) = (&s.c.model, &mut s.c.data);
        // begin() left J and the placements at q (the square path above, if
        // it ran, recomputed the same placements).
        if operational_space_from_jacobian(m, d, qd, s.c.frame, s.c.block, lambda).is_err() {
            // Only with zero damping at a singularity: hold against gravity.
            out.flags |= SINGULAR;
            gravity(m, d, q);
            out.tau.copy_from(&d.g);
            s.finish(out, qd);
            return;
        }
        let f = d.lambda * xdd + d.mu + d.p;
        out.tau.fill(0.0);
        add_jt_mul(&d.jacobian, k, &f, &mut out.tau);
        if s.redundant() {
            s.posture_torque(q, qd);
            s.add_null_space(&mut out.tau);
        }
        s.finish(out, qd);
    }

    fn dof(&self) -> usize {
        self.0.c.dof()
    }

    fn name(&self) -> &'static str {
        "opspace"
    }
}

#[cfg(test)]
impl OpSpace {
    pub(crate) fn buffers(&self) -> Vec<*const f64> {
        let d = &self.0.c.data;
        vec![
            d.mass_matrix.as_ptr(),
            d.jacobian.as_ptr(),
            d.jbar.as_ptr(),
            d.minv_jt.as_ptr(),
            d.g.as_ptr(),
            d.tmp.as_ptr(),
            self.0.tau0.as_ptr(),
            self.0.posture.as_ptr(),
        ]
    }
}
