//! The simulated manipulator: forward dynamics by ABA with friction, effort
//! saturation and joint limits, integrated at a fixed step. One `step` is
//! one plant tick (zero-order hold of the commanded torque over the period,
//! optionally split into substeps); nothing here allocates after
//! [`Plant::new`]. An [`Environment`] of contact planes
//! ([`Plant::with_environment`]) adds its `τ_ext = J_cᵀ F` at every
//! integrator stage.

use nalgebra::DVector;
use serde::Deserialize;

use super::contact::{ContactState, Environment, ForceSensor};
use super::integrator::{Integrator, IntegratorWorkspace};
use crate::dynamics::kinematics::{frame_world_placement, joint_kinematics};
use crate::dynamics::spatial::Se3;
use crate::dynamics::{self, Data};
use crate::model::Model;

/// Friction as the plant applies it (the model gives the coefficients).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantFriction {
    pub enabled: bool,
    /// Velocity scale ε [rad/s or m/s] of the smooth sign `tanh(q̇/ε)`.
    /// Near q̇ = 0 friction then acts as a stiff viscous term of slope
    /// `f_s/ε` instead of a jump, which an explicit integrator resolves
    /// without chattering as long as `h f_s / (ε I) ≲ 2`; the default
    /// suits the shipped robots at 1 kHz.
    pub smoothing: f64,
    /// Stribeck velocity v_s: the Coulomb level falls from the static
    /// `f_s` to the dynamic `f_c` as `exp(−(q̇/v_s)²)` (stiction-aware).
    pub stribeck_velocity: f64,
}

impl Default for PlantFriction {
    fn default() -> Self {
        Self {
            enabled: true,
            smoothing: 0.02,
            stribeck_velocity: 0.1,
        }
    }
}

/// Joint position limits as stiff one-sided spring–dampers: past a limit by
/// `δ`, joint i feels `τ = −K_i δ − D_i q̇` (damping only while moving
/// further in, so the joint does not stick to the stop). The stiffness is
/// given as a natural frequency so that it stays resolvable by the
/// integrator whatever the joint's inertia: `K_i = M_ii(q₀) ω²`,
/// `D_i = 2 ζ M_ii(q₀) ω` with `ω = 2π f` (a wrist with 1e-4 kg m² and a
/// shoulder with 1 kg m² both ring at `f`). Keep `ω h ≲ 1` for the
/// integration step `h`; [`PlantOptions::validate`] checks it.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantLimits {
    pub enabled: bool,
    /// Natural frequency f of a joint against its stop [Hz].
    pub natural_frequency_hz: f64,
    /// Damping ratio ζ of the stop.
    pub damping_ratio: f64,
}

impl Default for PlantLimits {
    fn default() -> Self {
        Self {
            enabled: true,
            natural_frequency_hz: 30.0,
            damping_ratio: 0.7,
        }
    }
}

/// Plant options of an experiment (`[plant]` table).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantOptions {
    pub integrator: Integrator,
    /// Integration substeps per plant tick (≥ 1).
    pub substeps: usize,
    pub friction: PlantFriction,
    pub limits: PlantLimits,
    /// Clip commanded torques to the model's effort limits.
    pub saturate: bool,
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self {
            integrator: Integrator::Rk4,
            substeps: 1,
            friction: PlantFriction::default(),
            limits: PlantLimits::default(),
            saturate: true,
        }
    }
}

impl PlantOptions {
    /// Checks the options for a plant ticking every `period` seconds: 1 to
    /// 1000 substeps, friction and stop parameters in range, and stops
    /// soft enough for the integration step (`ω h ≤ 1`, see
    /// [`PlantLimits`]). Errors: (key of the `[plant]` table, message).
    pub fn validate(&self, period: f64) -> Result<(), (&'static str, String)> {
        if !(1..=1000).contains(&self.substeps) {
            return Err(("substeps", "must be between 1 and 1000".into()));
        }
        let f = &self.friction;
        if !(f.smoothing.is_finite()
            && f.smoothing >= 0.0
            && f.stribeck_velocity.is_finite()
            && f.stribeck_velocity >= 0.0)
        {
            return Err((
                "friction",
                "smoothing and stribeck_velocity must be finite and ≥ 0".into(),
            ));
        }
        let l = &self.limits;
        if !(l.natural_frequency_hz.is_finite()
            && l.natural_frequency_hz > 0.0
            && l.damping_ratio.is_finite()
            && l.damping_ratio >= 0.0)
        {
            return Err((
                "limits",
                "natural_frequency_hz must be > 0 and damping_ratio ≥ 0".into(),
            ));
        }
        let h = period / self.substeps as f64;
        let wh = 2.0 * std::f64::consts::PI * l.natural_frequency_hz * h;
        if l.enabled && wh > 1.0 {
            return Err((
                "limits",
                format!(
                    "joint stops at {} Hz are too stiff for the integration step {h:e} s (ω h = {wh:.2} > 1): raise the rate or plant.substeps, or lower natural_frequency_hz",
                    l.natural_frequency_hz
                ),
            ));
        }
        Ok(())
    }
}

/// What happened to the command in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepReport {
    /// At least one torque was clipped to its effort limit.
    pub saturated: bool,
    /// The command held a NaN or infinity; zero torque was applied instead.
    pub non_finite: bool,
}

/// Simulated manipulator state and its preallocated workspace.
#[derive(Clone, Debug)]
pub struct Plant {
    model: Model,
    options: PlantOptions,
    data: Data,
    ws: IntegratorWorkspace,
    /// Joint positions.
    pub q: DVector<f64>,
    /// Joint velocities.
    pub qd: DVector<f64>,
    /// Torque applied in the last step (after saturation / rejection).
    pub tau_applied: DVector<f64>,
    /// Plant time [s].
    pub t: f64,
    friction: DVector<f64>,
    total: DVector<f64>,
    /// Per-joint stop stiffness K_i and damping D_i ([`PlantLimits`]).
    limit_k: DVector<f64>,
    limit_d: DVector<f64>,
    /// Contact planes (empty: free space).
    env: Environment,
    /// Each plane's contact at the current state (after [`Plant::step`]).
    contacts: Vec<ContactState>,
    /// Scratch: the contact torques at the current state.
    contact_tau: DVector<f64>,
    sensor: Option<ForceSensor>,
    /// The sensor frame's world pose at the current state.
    sensor_pose: Se3,
}

impl Plant {
    /// A plant at rest at `q0`.
    pub fn new(model: Model, options: PlantOptions, q0: &[f64]) -> Self {
        let n = model.dof();
        assert_eq!(
            q0.len(),
            n,
            "initial q has {} entries, the model has {n} joints",
            q0.len()
        );
        let mut data = Data::new(&model);
        dynamics::crba(&model, &mut data, q0);
        let w = 2.0 * std::f64::consts::PI * options.limits.natural_frequency_hz;
        let mii = DVector::from_fn(n, |i, _| data.mass_matrix[(i, i)]);
        let limit_k = mii.map(|m| m * w * w);
        let limit_d = mii.map(|m| 2.0 * options.limits.damping_ratio * m * w);
        Self {
            data,
            limit_k,
            limit_d,
            ws: IntegratorWorkspace::new(n),
            q: DVector::from_column_slice(q0),
            qd: DVector::zeros(n),
            tau_applied: DVector::zeros(n),
            t: 0.0,
            friction: DVector::zeros(n),
            total: DVector::zeros(n),
            env: Environment::empty(),
            contacts: Vec::new(),
            contact_tau: DVector::zeros(n),
            sensor: None,
            sensor_pose: Se3::IDENTITY,
            options: PlantOptions {
                substeps: options.substeps.max(1),
                ..options
            },
            model,
        }
    }

    /// This plant in the environment `env` (its planes checked for this
    /// model by [`Environment::new`]), with a force/torque sensor at the
    /// frame `sensor` (an index of `Model::frames`) if given. Allocates
    /// the per-plane buffers once; [`step`](Self::step) stays
    /// allocation-free.
    pub fn with_environment(mut self, env: Environment, sensor: Option<usize>) -> Self {
        assert!(
            env.planes
                .iter()
                .map(|p| p.frame)
                .chain(sensor)
                .all(|f| f < self.model.frames.len()),
            "an environment or sensor frame is not a frame of the model"
        );
        self.contacts = vec![ContactState::default(); env.planes.len()];
        self.sensor = sensor.map(|f| ForceSensor::new(&self.model, f, &env));
        self.env = env;
        self.refresh_contacts();
        self
    }

    /// The contact planes.
    pub fn environment(&self) -> &Environment {
        &self.env
    }

    /// Each plane's contact at the current state (in the order of
    /// [`Environment::planes`]).
    pub fn contacts(&self) -> &[ContactState] {
        &self.contacts
    }

    /// What the force/torque sensor reads at the current state (`[F; M]`
    /// in its frame, see [`ForceSensor`]); `None` without a sensor.
    pub fn sensor_wrench(&self) -> Option<[f64; 6]> {
        self.sensor
            .as_ref()
            .map(|s| s.read(&self.contacts, &self.sensor_pose))
    }

    /// The true external joint torque of the environment at the current
    /// state, `τ_ext = Σ_c J_cᵀ F_c` (Featherstone (5.24), every plane's
    /// contact force through its point Jacobian), from the same evaluation
    /// as [`contacts`](Self::contacts) and the sensor reading; zero in free
    /// space. Allocation-free.
    pub fn contact_torque(&self) -> &[f64] {
        self.contact_tau.as_slice()
    }

    /// The contact states and the sensor pose at the current `(q, q̇)`.
    fn refresh_contacts(&mut self) {
        if self.env.is_empty() && self.sensor.is_none() {
            return;
        }
        super::contact::contact_torque(
            &self.env,
            &mut self.data,
            self.q.as_slice(),
            self.qd.as_slice(),
            self.contact_tau.as_mut_slice(),
            &mut self.contacts,
        );
        if let Some(s) = &self.sensor {
            frame_world_placement(&mut self.data, s.frame);
            self.sensor_pose = self.data.o_m_f[s.frame];
        }
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Swaps the plant's model and its workspace with `other` and
    /// `other_data` (built for `other` at setup), a model of the same
    /// structure (joints, frames; only inertias differ, e.g. a payload
    /// attached or released: `reality::PayloadSchedule`). The joint-stop
    /// stiffness keeps its `q₀` value. No allocation (the pairs trade
    /// places); the contact states and the sensor pose are refreshed.
    pub fn swap_model(&mut self, other: &mut Model, other_data: &mut Data) {
        assert!(
            other.dof() == self.model.dof() && other.frames.len() == self.model.frames.len(),
            "a swapped-in model must have the plant's joints and frames"
        );
        debug_assert!(dynamics::check_data(other, other_data).is_ok());
        std::mem::swap(&mut self.model, other);
        std::mem::swap(&mut self.data, other_data);
        self.refresh_contacts();
    }

    /// The force/torque sensor frame's world pose at the current state
    /// (identity without a sensor).
    pub fn sensor_pose(&self) -> &Se3 {
        &self.sensor_pose
    }

    pub fn options(&self) -> &PlantOptions {
        &self.options
    }

    /// Stop stiffness `K_i` of each joint ([`PlantLimits`]).
    pub fn limit_stiffness(&self) -> &DVector<f64> {
        &self.limit_k
    }

    /// Advances the plant by `dt` with `tau` held constant. A non-finite
    /// command never reaches the integrator: zero torque is applied and the
    /// report says so (the caller decides about safe mode).
    pub fn step(&mut self, tau: &[f64], dt: f64) -> StepReport {
        let n = self.model.dof();
        assert_eq!(
            tau.len(),
            n,
            "torque command has {} entries, the model has {n} joints",
            tau.len()
        );
        let mut report = StepReport::default();
        if tau.iter().any(|v| !v.is_finite()) {
            report.non_finite = true;
            self.tau_applied.fill(0.0);
        } else {
            for (i, (&t, j)) in tau.iter().zip(&self.model.joints).enumerate() {
                let e = j.limits.effort;
                let clipped = if self.options.saturate {
                    t.clamp(-e, e)
                } else {
                    t
                };
                report.saturated |= clipped != t;
                self.tau_applied[i] = clipped;
            }
        }
        let h = dt / self.options.substeps as f64;
        let Plant {
            model,
            options,
            data,
            ws,
            q,
            qd,
            tau_applied,
            friction,
            total,
            limit_k,
            limit_d,
            env,
            contacts,
            ..
        } = self;
        for _ in 0..options.substeps {
            options
                .integrator
                .step(q.as_mut_slice(), qd.as_mut_slice(), h, ws, |q, qd, qdd| {
                    external_torque(
                        model,
                        options,
                        limit_k,
                        limit_d,
                        q,
                        qd,
                        friction.as_mut_slice(),
                    );
                    for i in 0..q.len() {
                        total[i] = tau_applied[i] + friction[i];
                    }
                    if !env.is_empty() {
                        joint_kinematics(data, q);
                        env.apply(data, qd, total.as_mut_slice(), contacts);
                    }
                    let a = dynamics::aba(model, data, q, qd, total.as_slice());
                    qdd.copy_from_slice(a.as_slice());
                });
        }
        self.t += dt;
        self.refresh_contacts();
        report
    }

    /// The gravity torques `g(q)` of the plant's own model at its current
    /// `q`, written to `out` (what the `hold` reaction of the plant's safe
    /// mode compensates). Allocation-free.
    pub fn gravity_torque(&mut self, out: &mut [f64]) {
        let n = self.model.dof();
        assert!(
            out.len() == n,
            "gravity torque of {n} joints into {} entries",
            out.len()
        );
        let g = dynamics::gravity(&self.model, &mut self.data, self.q.as_slice());
        out.copy_from_slice(g.as_slice());
    }

    /// Index of the first joint whose `|q̇|` exceeds its velocity limit.
    pub fn velocity_violation(&self) -> Option<usize> {
        self.qd
            .iter()
            .zip(&self.model.joints)
            .position(|(v, j)| v.abs() > j.limits.velocity)
    }

    /// Total energy `(kinetic, potential)` of the current state.
    pub fn energy(&mut self) -> (f64, f64) {
        dynamics::energy(
            &self.model,
            &mut self.data,
            self.q.as_slice(),
            self.qd.as_slice(),
        )
    }
}

/// Torques the environment adds to the motor torque: minus friction, plus
/// the joint-limit spring–dampers.
fn external_torque(
    model: &Model,
    options: &PlantOptions,
    limit_k: &DVector<f64>,
    limit_d: &DVector<f64>,
    q: &[f64],
    qd: &[f64],
    out: &mut [f64],
) {
    let fr = &options.friction;
    let lim = &options.limits;
    for (i, j) in model.joints.iter().enumerate() {
        let mut t = 0.0;
        let v = qd[i];
        if fr.enabled && !j.friction.is_zero() {
            t -= dynamics::friction::joint_friction(
                &j.friction,
                v,
                fr.smoothing,
                fr.stribeck_velocity,
            );
        }
        if lim.enabled {
            let (lo, hi) = (j.limits.lower, j.limits.upper);
            let (k, d) = (limit_k[i], limit_d[i]);
            if q[i] > hi {
                t -= k * (q[i] - hi) + if v > 0.0 { d * v } else { 0.0 };
            } else if q[i] < lo {
                t -= k * (q[i] - lo) + if v < 0.0 { d * v } else { 0.0 };
            }
        }
        out[i] = t;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::test_models;

    fn frictionless() -> PlantOptions {
        PlantOptions {
            friction: PlantFriction {
                enabled: false,
                ..Default::default()
            },
            limits: PlantLimits {
                enabled: false,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    #[test]
    fn options_are_validated_for_the_period() {
        assert_eq!(PlantOptions::default().validate(1e-3), Ok(()));
        let key = |o: PlantOptions, h: f64| o.validate(h).map_err(|(k, _)| k);
        for substeps in [0, 1001] {
            let o = PlantOptions {
                substeps,
                ..Default::default()
            };
            assert_eq!(key(o, 1e-3), Err("substeps"));
        }
        let mut o = PlantOptions::default();
        o.friction.smoothing = f64::NAN;
        assert_eq!(key(o, 1e-3), Err("friction"));
        let mut o = PlantOptions::default();
        o.limits.damping_ratio = -1.0;
        assert_eq!(key(o, 1e-3), Err("limits"));
        // 30 Hz stops: ω h = 2π·30·h ≤ 1 needs h ≤ 5.3 ms, or substeps
        let (_, m) = PlantOptions::default().validate(0.01).unwrap_err();
        assert!(m.contains("too stiff") && m.contains("ω h = 1.88"), "{m}");
        let o = PlantOptions {
            substeps: 2,
            ..Default::default()
        };
        assert_eq!(o.validate(0.01), Ok(()));
        let mut o = PlantOptions::default();
        o.limits.enabled = false;
        assert_eq!(o.validate(0.01), Ok(()));
    }

    #[test]
    fn free_plant_conserves_energy_and_substeps_converge() {
        let m = test_models::planar2r();
        let mut p = Plant::new(m.clone(), frictionless(), &[0.3, 0.2]);
        let (k0, p0) = p.energy();
        for _ in 0..1000 {
            p.step(&[0.0, 0.0], 1e-3);
        }
        let (k1, p1) = p.energy();
        assert!(
            ((k1 + p1) - (k0 + p0)).abs() < 1e-8,
            "energy drift {}",
            (k1 + p1) - (k0 + p0)
        );
        let mut fine = Plant::new(
            m,
            PlantOptions {
                substeps: 4,
                ..frictionless()
            },
            &[0.3, 0.2],
        );
        for _ in 0..1000 {
            fine.step(&[0.0, 0.0], 1e-3);
        }
        assert!(
            (&fine.q - &p.q).amax() < 1e-7,
            "{}",
            (&fine.q - &p.q).amax()
        );
    }

    #[test]
    fn saturation_and_non_finite_commands() {
        let mut m = test_models::planar2r();
        m.joints[0].limits.effort = 5.0;
        let mut p = Plant::new(m, frictionless(), &[0.0, 0.0]);
        let r = p.step(&[10.0, 1.0], 1e-3);
        assert!(r.saturated && !r.non_finite);
        assert_eq!(p.tau_applied.as_slice(), &[5.0, 1.0]);
        let r = p.step(&[f64::NAN, 1.0], 1e-3);
        assert!(r.non_finite);
        assert_eq!(p.tau_applied.as_slice(), &[0.0, 0.0]);
        assert!(p.q.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn gravity_torque_and_velocity_limits() {
        let m = test_models::planar2r();
        let mut p = Plant::new(m.clone(), frictionless(), &[0.4, -0.3]);
        p.qd[0] = 1.0;
        p.qd[1] = -2.0;
        let mut out = [0.0; 2];
        p.gravity_torque(&mut out);
        let mut d = Data::new(&m);
        let g = dynamics::gravity(&m, &mut d, &[0.4, -0.3]).clone();
        assert_eq!(out, [g[0], g[1]]);
        // at rest with gravity compensated the arm does not move
        let mut still = Plant::new(m, frictionless(), &[0.4, -0.3]);
        for _ in 0..500 {
            still.gravity_torque(&mut out);
            still.step(&out, 1e-3);
        }
        assert!((still.q[0] - 0.4).abs() < 1e-9 && (still.q[1] + 0.3).abs() < 1e-9);
        // velocity limits (unbounded by default)
        assert_eq!(p.velocity_violation(), None);
        let mut lim = test_models::planar2r();
        lim.joints[1].limits.velocity = 1.5;
        let mut p = Plant::new(lim, frictionless(), &[0.0, 0.0]);
        p.qd[1] = -1.4;
        assert_eq!(p.velocity_violation(), None);
        p.qd[1] = -1.6;
        assert_eq!(p.velocity_violation(), Some(1));
    }

    #[test]
    fn friction_holds_a_joint_at_rest_without_chatter() {
        // Horizontal single joint (gravity along the axis): a torque below
        // the static friction level must not move it noticeably, and the
        // velocity must not flip sign tick after tick.
        let mut m = test_models::planar2r();
        m.gravity = nalgebra::Vector3::zeros();
        for j in &mut m.joints {
            j.friction = crate::model::Friction {
                viscous: 0.1,
                coulomb: 0.5,
                static_coulomb: 0.8,
            };
        }
        let mut p = Plant::new(m, PlantOptions::default(), &[0.0, 0.0]);
        let mut flips = 0;
        let mut last = 0.0f64;
        for _ in 0..2000 {
            p.step(&[0.3, 0.0], 1e-3);
            if p.qd[0] * last < 0.0 {
                flips += 1;
            }
            last = p.qd[0];
        }
        assert_eq!(flips, 0);
        assert!(
            p.qd[0].abs() < 0.02 && p.qd[0] > 0.0,
            "creep velocity {}",
            p.qd[0]
        );
        // above the breakaway level it accelerates freely
        let mut fast = p.clone();
        for _ in 0..500 {
            fast.step(&[2.0, 0.0], 1e-3);
        }
        assert!(fast.qd[0] > 1.0);
    }

    #[test]
    fn joint_limits_push_back() {
        let mut m = test_models::planar2r();
        m.gravity = nalgebra::Vector3::zeros();
        m.joints[1].limits.upper = 0.5;
        let opts = PlantOptions {
            friction: PlantFriction {
                enabled: false,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut p = Plant::new(m, opts, &[0.0, 0.0]);
        for _ in 0..3000 {
            p.step(&[0.0, 1.0], 1e-3);
        }
        // static balance: K δ = τ (the coupling to joint 1 shifts it a little)
        let delta = 1.0 / p.limit_stiffness()[1];
        assert!(
            p.q[1] > 0.5 && (p.q[1] - 0.5 - delta).abs() < 0.2 * delta,
            "q2 = {}, δ = {delta}",
            p.q[1]
        );
    }
}
