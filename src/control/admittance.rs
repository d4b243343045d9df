//! Admittance control (`law = "admittance"`): an outer force loop turns the
//! measured contact force into a compliant motion reference `x_c`, which an
//! inner operational-space motion law tracks (Siciliano et al., *Robotics:
//! Modelling, Planning and Control*, 2009, §9.3: impedance control with an
//! inner motion loop, the "compliant frame" of the admittance; the position
//! based impedance of D. A. Lawrence, "Impedance control stability
//! properties in common implementations", ICRA 1988).
//!
//! **Outer loop** (translational, world axes, per axis diagonal `M_a`,
//! `D_a`, `K_a`) on the offset `δ = x_c − x_d` of the compliant frame from
//! the reference:
//!
//! ```text
//! M_a δ̈ + D_a δ̇ + K_a δ = F_ext − F_ref,     x_c = x_d + δ
//! ```
//!
//! with `F_ext = −F_m` the force the environment exerts on the tool
//! (measured, see `force_source`) and `F_ref = −f_d`, `f_d` (`force`) the
//! force the tool is to exert on the environment. For a reference at rest
//! this is `M_a ẍ_c + D_a ẋ_c + K_a (x_c − x_d) = F_ext − F_ref`; written on
//! the offset, a moving reference is followed exactly in free space
//! (`δ ≡ 0` when `F_ext = F_ref`). It is integrated once per tick by
//! backward Euler with the force of the tick held (`Δt` the time since the
//! previous tick), unconditionally stable for any `M_a, D_a, K_a > 0`:
//!
//! ```text
//! (M_a + Δt D_a + Δt² K_a) δ̇⁺ = M_a δ̇ + Δt (F_ext − F_ref − K_a δ),   δ⁺ = δ + Δt δ̇⁺
//! ```
//!
//! and exact at rest (`K_a δ = F_ext − F_ref`).
//!
//! **Inner loop**: the `opspace` law ([`super::OpSpace`], Khatib 1987) on
//! `x_c` (position `p_d + δ`, velocity `ṗ_d + δ̇`, acceleration
//! `p̈_d + δ̈`; the orientation of the reference unchanged) with the
//! measured external wrench cancelled:
//!
//! ```text
//! F = Λ (ẍ_c + K_d (ẋ_c − ẋ) + K_p (x_c − x)) + μ + p + F_m,     τ = Jᵀ F + (1 − Jᵀ J̄ᵀ) τ₀ + τ_f
//! ```
//!
//! (`Λ ẍ + μ + p = F + F_ext`, so with an exact model `ẍ = ẍ*`): the tool
//! is a stiff motion source and the only compliance is the admittance's.
//! At rest against a wall of stiffness `K_w` along its normal, with the
//! reference `d` behind the surface, the tool exerts
//! `f_e = K_w (K_a d + f_d) / (K_a + K_w)` — the series spring of the
//! impedance law for `f_d = 0`, and exactly `f_e = f_d` (force control by
//! an integrating admittance) for `K_a = 0`. In free space with `K_a = 0`
//! the tool approaches along `f_d` at `f_d / D_a`.
//!
//! **Measured wrench** (`force_source`, as [`super::hybrid`]): `"sensor"`
//! (default, the F/T sensor moved to the end-effector origin) or
//! `"observer"` (`F_ext = J̄ᵀ τ̂_ext`). Without a measurement (the
//! observer's first tick) the outer loop sees no force. The law reports
//! the reference `x_d` (so the tracking figures show the compliance), the
//! force reference `f_d` and the measured `F_m`.

use nalgebra::{DVector, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::gains::{opt_scalar_or_list, scalar_or_list};
use super::hybrid::{DEFAULT_CONTACT_THRESHOLD, ForceSource, measured_wrench};
use super::linalg::{add_jt_mul, variable_damping};
use super::task::TaskCore;
use super::task_config::task_law_config;
use super::{ControlError, ControlOutput, Controller, Reference, SINGULAR, Sensed, SensorWrench};
use crate::dynamics::{gravity, operational_space_from_jacobian};
use crate::model::Model;

task_law_config! {
    /// Parameters of [`Admittance`] (`law = "admittance"`).
    ///
    /// ```toml
    /// [controller]
    /// law = "admittance"
    /// kp = 2500.0                  # inner opspace law, 1/s² (kd default 2√kp)
    /// orientation_kp = 400.0       # (6-D task)
    /// admittance_mass = 2.0        # M_a [kg]: one, or one per world axis (x, y, z)
    /// admittance_damping = 250.0   # D_a [N s/m] > 0
    /// admittance_stiffness = 1000.0  # K_a [N/m] ≥ 0 (default 0: force control)
    /// force = [0.0, 0.0, 0.0]      # f_d [N], world: what the tool exerts (default 0)
    /// force_source = "sensor"      # or "observer"
    /// ```
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct AdmittanceLawConfig {
        ..TaskGains,
        ..TaskShared,
        /// `M_a` per translational axis (or one for all) [kg].
        #[serde(deserialize_with = "scalar_or_list")]
        pub admittance_mass: Vec<f64>,
        /// `D_a` per translational axis (or one for all) [N s/m].
        #[serde(deserialize_with = "scalar_or_list")]
        pub admittance_damping: Vec<f64>,
        /// `K_a` per translational axis (or one for all) [N/m]; default 0.
        #[serde(
            default,
            deserialize_with = "opt_scalar_or_list",
            skip_serializing_if = "Option::is_none"
        )]
        pub admittance_stiffness: Option<Vec<f64>>,
        /// `f_d`, world axes, one entry per translational axis [N]; default 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub force: Option<Vec<f64>>,
        #[serde(default)]
        pub force_source: ForceSource,
    }
}

/// Admittance control (module docs).
#[derive(Clone, Debug)]
pub struct Admittance {
    s: TaskCore,
    /// Translational task axes `m = min(k, 3)`; entries `m..3` are zero.
    m: usize,
    mass: Vector3<f64>,
    damp: Vector3<f64>,
    stiff: Vector3<f64>,
    /// `f_d`, world.
    force: Vector3<f64>,
    source: ForceSource,
    /// The compliant frame's offset `δ` and its rate `δ̇`.
    delta: Vector3<f64>,
    delta_dot: Vector3<f64>,
    t_prev: Option<f64>,
    tau_ext: DVector<f64>,
    has_tau_ext: bool,
    wrench: Option<SensorWrench>,
}

/// One value per translational axis: 1 entry for all or exactly `m`;
/// each `check`ed (`what` says how it may be).
fn per_axis(
    field: &'static str,
    v: &[f64],
    m: usize,
    check: fn(f64) -> bool,
    what: &str,
) -> Result<Vector3<f64>, ControlError> {
    let v = match v.len() {
        1 => vec![v[0]; m],
        l if l == m => v.to_vec(),
        l => {
            return Err(ControlError::Count {
                field: field.into(),
                got: l,
                expected: m,
                space: "task space",
                unit: "translational axes (or 1 for all)",
            });
        }
    };
    if let Some(i) = v.iter().position(|&x| !check(x)) {
        return Err(ControlError::InvalidParameter {
            field,
            message: format!("entry {i} is {}: must be {what}", v[i]),
        });
    }
    let mut out = Vector3::zeros();
    out.as_mut_slice()[..m].copy_from_slice(&v);
    Ok(out)
}

impl Admittance {
    /// Builds the law on its own copy of `model`; errors name the key.
    pub fn new(
        model: Model,
        reference: Reference,
        cfg: &AdmittanceLawConfig,
    ) -> Result<Self, ControlError> {
        let n = model.dof();
        let s = TaskCore::new("admittance", model, reference, &cfg.to_task_law())?;
        let m = s.k().min(3);
        let mass = per_axis(
            "admittance_mass",
            &cfg.admittance_mass,
            m,
            |x| x.is_finite() && x > 0.0,
            "finite and > 0 [kg]",
        )?;
        let damp = per_axis(
            "admittance_damping",
            &cfg.admittance_damping,
            m,
            |x| x.is_finite() && x > 0.0,
            "finite and > 0 [N s/m] (an undamped admittance never settles)",
        )?;
        let stiff = match &cfg.admittance_stiffness {
            None => Vector3::zeros(),
            Some(k) => per_axis(
                "admittance_stiffness",
                k,
                m,
                |x| x.is_finite() && x >= 0.0,
                "finite and ≥ 0 [N/m]",
            )?,
        };
        let force = match &cfg.force {
            None => Vector3::zeros(),
            Some(f) if f.len() != m => {
                return Err(ControlError::Count {
                    field: "force".into(),
                    got: f.len(),
                    expected: m,
                    space: "world",
                    unit: "translational axes",
                });
            }
            Some(f) => per_axis("force", f, m, f64::is_finite, "finite [N]")?,
        };
        Ok(Self {
            s,
            m,
            mass,
            damp,
            stiff,
            force,
            source: cfg.force_source,
            delta: Vector3::zeros(),
            delta_dot: Vector3::zeros(),
            t_prev: None,
            tau_ext: DVector::zeros(n),
            has_tau_ext: false,
            wrench: None,
        })
    }

    /// Number of task rows `k` (2, 3 or 6).
    pub fn task_dim(&self) -> usize {
        self.s.k()
    }

    /// The compliant frame's offset `δ = x_c − x_d` [m] (world).
    pub fn offset(&self) -> Vector3<f64> {
        self.delta
    }

    /// One backward-Euler step of the outer loop over `dt` with the
    /// external force `f_ext` (on the tool, world); returns `δ̈`.
    fn admittance_step(&mut self, dt: f64, f_ext: &Vector3<f64>) -> Vector3<f64> {
        let mut acc = Vector3::zeros();
        if dt <= 0.0 {
            return acc;
        }
        for i in 0..self.m {
            let (m, d, k) = (self.mass[i], self.damp[i], self.stiff[i]);
            // F_ext − F_ref = F_ext + f_d
            let rhs = f_ext[i] + self.force[i];
            let v = (m * self.delta_dot[i] + dt * (rhs - k * self.delta[i]))
                / (m + dt * d + dt * dt * k);
            acc[i] = (v - self.delta_dot[i]) / dt;
            self.delta_dot[i] = v;
            self.delta[i] += dt * v;
        }
        acc
    }
}

impl Controller for Admittance {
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
        let (k, m) = (self.s.k(), self.m);
        let lambda = variable_damping(st.w, self.s.c.threshold, self.s.c.damping);
        {
            let s = &mut self.s;
            let (model, d) = (&s.c.model, &mut s.c.data);
            if operational_space_from_jacobian(model, d, qd, s.c.frame, s.c.block, lambda).is_err()
            {
                // Only with zero damping at a singularity: hold against gravity.
                out.flags |= SINGULAR;
                gravity(model, d, q);
                out.tau.copy_from(&d.g);
                s.finish(out, qd);
                return;
            }
        }
        // J, J̄ and the placements are current: the measured wrench.
        let tau_ext = self.has_tau_ext.then_some(&self.tau_ext);
        let f_m = measured_wrench(&self.s, self.source, tau_ext, self.wrench.as_ref());
        let f_ext = f_m.map_or_else(Vector3::zeros, |f| -Vector3::new(f[0], f[1], f[2]));
        let acc = self.admittance_step(dt, &f_ext);
        // ẍ* on x_c = x_d + δ
        let mut e = st.e;
        let mut edot = st.edot;
        let mut xdd_c = self.s.target_acceleration();
        for i in 0..m {
            e[i] += self.delta[i];
            edot[i] += self.delta_dot[i];
            xdd_c[i] += acc[i];
        }
        let mut xdd = xdd_c + self.s.kd.component_mul(&edot) + self.s.kp.component_mul(&e);
        for i in k..6 {
            xdd[i] = 0.0;
        }
        let d = &self.s.c.data;
        let mut f = d.lambda * xdd + d.mu + d.p;
        if let Some(fm) = f_m {
            f += fm;
        }
        out.tau.fill(0.0);
        add_jt_mul(&d.jacobian, k, &f, &mut out.tau);
        if self.s.redundant() {
            self.s.posture_torque(q, qd);
            self.s.add_null_space(&mut out.tau);
        }
        self.s.finish(out, qd);
        out.has_force = true;
        let fm = f_m.unwrap_or_else(Vector6::zeros);
        out.in_contact = Vector3::new(fm[0], fm[1], fm[2]).norm() >= DEFAULT_CONTACT_THRESHOLD;
        out.force_ref = Vector6::new(self.force.x, self.force.y, self.force.z, 0.0, 0.0, 0.0);
        out.force_feedback = fm;
    }

    fn dof(&self) -> usize {
        self.s.c.dof()
    }

    fn name(&self) -> &'static str {
        "admittance"
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Isometry3;

    use super::*;
    use crate::control::ControllerConfig;
    use crate::control::contact_tests::robot;
    use crate::trajectory::CartesianTrajectory;

    fn law(extra: &str) -> Result<Admittance, ControlError> {
        let cfg: ControllerConfig = toml::from_str(&format!(
            "law = \"admittance\"\nkp = 100.0\nadmittance_mass = 1.0\n{extra}"
        ))
        .unwrap();
        let ControllerConfig::Admittance(c) = cfg else {
            panic!("not admittance");
        };
        let hold = CartesianTrajectory::hold(Isometry3::translation(0.5, 0.3, 0.0)).unwrap();
        Admittance::new(robot("planar2r"), Reference::Cartesian(hold), &c)
    }

    /// Backward Euler settles at `K_a δ = F_ext − F_ref` exactly, and stays
    /// bounded and monotone in energy even at `ω Δt = 10` (explicit Euler
    /// diverges beyond 2).
    #[test]
    fn the_outer_loop_settles_at_its_statics_at_any_step() {
        let mut a =
            law("admittance_damping = 20.0\nadmittance_stiffness = 1.0e4\nforce = [1.0, -2.0]\n")
                .unwrap();
        assert_eq!(a.m, 2);
        let f_ext = Vector3::new(3.0, 0.5, 7.0); // z is not a task axis
        let want = Vector3::new((3.0 + 1.0) / 1e4, (0.5 - 2.0) / 1e4, 0.0);
        let energy = |a: &Admittance| {
            let e = a.delta - want;
            (0..2)
                .map(|i| 0.5 * a.mass[i] * a.delta_dot[i].powi(2) + 0.5 * a.stiff[i] * e[i].powi(2))
                .sum::<f64>()
        };
        let mut prev = energy(&a);
        for _ in 0..200 {
            a.admittance_step(0.1, &f_ext);
            let e = energy(&a);
            assert!(
                e <= prev * (1.0 + 1e-12) + 1e-20,
                "energy rose: {prev} → {e}"
            );
            prev = e;
        }
        assert!((a.offset() - want).norm() < 1e-12, "{}", a.offset());
        // no step without time
        let before = a.offset();
        assert_eq!(
            a.admittance_step(0.0, &Vector3::new(1e3, 0.0, 0.0)),
            Vector3::zeros()
        );
        assert_eq!(a.offset(), before);
        // K_a = 0: the admittance integrates the force error at F / D_a
        let mut a = law("admittance_damping = 20.0\nforce = [1.0, 0.0]\n").unwrap();
        for _ in 0..20_000 {
            a.admittance_step(1e-3, &Vector3::zeros());
        }
        assert!((a.delta_dot.x - 1.0 / 20.0).abs() < 1e-9, "{}", a.delta_dot);
    }

    #[test]
    fn bad_parameters_name_their_key() {
        let e = |extra: &str| law(extra).unwrap_err();
        assert!(matches!(
            e("admittance_damping = -1.0\n"),
            ControlError::InvalidParameter {
                field: "admittance_damping",
                ..
            }
        ));
        assert!(matches!(
            e("admittance_damping = 1.0\nadmittance_stiffness = [1.0, -1.0]\n"),
            ControlError::InvalidParameter {
                field: "admittance_stiffness",
                ..
            }
        ));
        let c = e("admittance_damping = 1.0\nforce = [1.0, 0.0, 0.0]\n");
        assert!(
            matches!(&c, ControlError::Count { field, got: 3, expected: 2, .. } if field == "force"),
            "{c}"
        );
        let c = e("admittance_damping = 1.0\nforce = [1.0, nan]\n").to_string();
        assert!(c.contains("force") && c.contains("finite"), "{c}");
    }
}
