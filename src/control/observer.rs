//! The generalized-momentum observer of the external joint torque
//! (A. De Luca, R. Mattone, "Sensorless robot collision detection and
//! hybrid force/motion control", ICRA 2005, eq. (9); A. De Luca,
//! A. Albu-Schäffer, S. Haddadin, G. Hirzinger, "Collision detection and
//! safe reaction with the DLR-III lightweight manipulator arm", IROS 2006;
//! S. Haddadin, A. De Luca, A. Albu-Schäffer, "Robot collisions: a survey
//! on detection, isolation, and identification", IEEE T-RO 33(6), 2017,
//! §IV-B). Franka's `tau_ext_hat_filtered` is this estimate.
//!
//! With the generalized momentum `p = M(q) q̇`, the dynamics
//! `M q̈ + C q̇ + g = τ − τ_f(q̇) + τ_ext` read `ṗ = τ − τ_f + Cᵀ q̇ − g + τ_ext`
//! (since `Ṁ = C + Cᵀ` for the Christoffel `C`), and the residual
//!
//! ```text
//! r(t) = K_O ( p(t) − ∫₀ᵗ (τ − τ_f + Cᵀ q̇ − g + r) ds − p(0) )
//! ```
//!
//! obeys `ṙ = K_O (τ_ext − r)`: each component is a first-order low-pass
//! of the external torque with time constant `1/K_O`, computed from `q`,
//! `q̇` and the applied `τ` only (no `q̈`, no inversion of `M`). The model
//! is the controller's own; a model error, the plant's friction when the
//! controller's model has none, or joint-limit springs all show up in `r`.
//!
//! # Discrete form
//!
//! At state `k` (time `t_k`), with `Δ = t_k − t_{k−1}`, the torque held
//! over the interval (`τ_k`, the plant's `tau_applied` of state `k`: zero
//! order hold, so its integral is exact) and `β = Cᵀ q̇ − g − τ_f`:
//!
//! ```text
//! I_k = I_{k−1} + Δ (τ_k + ½ (β_{k−1} + β_k) + r_{k−1}),   r_k = K_O (p_k − p_0 − I_k)
//! ```
//!
//! (trapezoidal `β`, the residual from the previous step so the update
//! stays explicit), which is the exact-discretisation of `ṙ = K_O (τ_ext − r)`
//! up to `O(Δ²)` as long as `K_O Δ < 1` (checked by [`ObserverConfig`]
//! against the rate).
//!
//! # One O(n) sweep
//!
//! `p`, `g` and `Cᵀ q̇` come from one world-frame pass: with the world
//! motion subspaces `Sᵢ`, body velocities `vᵢ` and inertias `Iᵢ` about the
//! world origin ([`dynamics`](crate::dynamics), Pinocchio's WORLD
//! convention) and the subtree sums `Hᵢ = Σ_{j ⪰ i} Iⱼ vⱼ` (spatial
//! momentum) and `Gᵢ = Σ_{j ⪰ i} Iⱼ a_g` (`a_g = [−g; 0]`):
//!
//! ```text
//! pᵢ = Sᵢᵀ Hᵢ,     gᵢ = Sᵢᵀ Gᵢ,     (Cᵀ q̇)ᵢ = ∂T/∂qᵢ = −Sᵢᵀ (v_λ(i) ×* Hᵢ)
//! ```
//!
//! (`λ(i)` the parent, `v = 0` for the base). The last follows from
//! `ṗ = ∂T/∂q + τ − g` (Lagrange) and `ṗ = τ + Cᵀ q̇ − g`: a change `δqᵢ`
//! moves the subtree of `i` by the spatial motion `Sᵢ δqᵢ`, which changes
//! every `Iⱼ` by `(Sᵢ×)* Iⱼ − Iⱼ (Sᵢ×)` and every descendant subspace `Sₖ`
//! by `Sᵢ × Sₖ`, so `δvⱼ = Sᵢ × (vⱼ − v_λ(i)) δqᵢ`; summing
//! `∂(½ vⱼᵀ Iⱼ vⱼ)/∂qᵢ` over the subtree leaves `−Sᵢᵀ (v_λ(i) ×* Hᵢ)`
//! (Featherstone (2.32)–(2.36) for the cross products). The unit test
//! checks it against `C(q, q̇)ᵀ q̇` of
//! [`coriolis_matrix`](crate::dynamics::coriolis_matrix) on a branched tree
//! with prismatic joints.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::all_finite;
use super::gains::opt_scalar_or_list;
use crate::dynamics::Data;
use crate::dynamics::friction::joint_friction;
use crate::dynamics::kinematics::{world_kinematics, world_motion_pass};
use crate::dynamics::spatial::{Force, Motion};
use crate::model::Model;

/// Default observer gain `K_O` [1/s] (time constant 20 ms).
pub const DEFAULT_OBSERVER_GAIN: f64 = 50.0;

/// `[observer]` of an experiment file: the controller runs the momentum
/// observer every tick and logs its estimate of `τ_ext`
/// (`/controller/tau_ext_estimate`); laws with `force_source = "observer"`
/// use it.
///
/// ```toml
/// [observer]
/// gain = 50.0      # K_O [1/s], one or one per joint; K_O·period must stay < 1
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverConfig {
    /// `K_O` per joint (or one for all) [1/s]; default
    /// [`DEFAULT_OBSERVER_GAIN`].
    #[serde(
        default,
        deserialize_with = "opt_scalar_or_list",
        skip_serializing_if = "Option::is_none"
    )]
    pub gain: Option<Vec<f64>>,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            gain: Some(vec![DEFAULT_OBSERVER_GAIN]),
        }
    }
}

impl ObserverConfig {
    /// The per-joint gains for `n` joints: one entry or one per joint,
    /// finite and > 0, and `K_O · period < 1` (else the explicit update is
    /// not a low-pass any more). Errors: (key in `[observer]`, message).
    pub fn gains(&self, n: usize, period: f64) -> Result<DVector<f64>, (&'static str, String)> {
        let v = self.gain.as_deref().unwrap_or(&[DEFAULT_OBSERVER_GAIN]);
        let k = match v.len() {
            1 => DVector::from_element(n, v[0]),
            l if l == n => DVector::from_column_slice(v),
            l => {
                return Err((
                    "gain",
                    format!("has {l} entries, the model has {n} joints (give 1 or {n})"),
                ));
            }
        };
        if let Some(i) = k.iter().position(|g| !(g.is_finite() && *g > 0.0)) {
            return Err((
                "gain",
                format!("entry {i} is {}: must be finite and > 0", k[i]),
            ));
        }
        if let Some(i) = k.iter().position(|&g| g * period >= 1.0) {
            return Err((
                "gain",
                format!(
                    "{} 1/s times the period {period} s is {} ≥ 1: the discrete observer \
                     would not be a low-pass (use K_O < {} 1/s at this rate)",
                    k[i],
                    k[i] * period,
                    1.0 / period
                ),
            ));
        }
        Ok(k)
    }
}

/// The observer's state; [`update`](Self::update) once per state.
#[derive(Clone, Debug)]
pub struct MomentumObserver {
    model: Model,
    data: Data,
    gain: DVector<f64>,
    /// `p(0)`.
    p0: DVector<f64>,
    /// `∫ (τ − τ_f + Cᵀ q̇ − g + r)`.
    integral: DVector<f64>,
    /// `β = Cᵀ q̇ − g − τ_f` of the previous state.
    beta_prev: DVector<f64>,
    /// The residual `r ≈ τ_ext`.
    r: DVector<f64>,
    /// Scratch: `p`, `β` of the current state.
    p: DVector<f64>,
    beta: DVector<f64>,
    h: Vec<Force>,
    gf: Vec<Force>,
    t_prev: f64,
    started: bool,
}

impl MomentumObserver {
    /// An observer on `model` (the controller's) with per-joint gains
    /// `gain` [1/s] ([`ObserverConfig::gains`]); it starts at the first
    /// [`update`](Self::update) (`r = 0` there).
    pub fn new(model: Model, gain: DVector<f64>) -> Self {
        let n = model.dof();
        assert_eq!(gain.len(), n, "one observer gain per joint");
        Self {
            data: Data::new(&model),
            model,
            gain,
            p0: DVector::zeros(n),
            integral: DVector::zeros(n),
            beta_prev: DVector::zeros(n),
            r: DVector::zeros(n),
            p: DVector::zeros(n),
            beta: DVector::zeros(n),
            h: vec![Force::ZERO; n],
            gf: vec![Force::ZERO; n],
            t_prev: 0.0,
            started: false,
        }
    }

    pub fn dof(&self) -> usize {
        self.model.dof()
    }

    /// The estimate `r ≈ τ_ext` of the last update (zeros before the
    /// second).
    pub fn estimate(&self) -> &DVector<f64> {
        &self.r
    }

    /// Starts again at the next update.
    pub fn reset(&mut self) {
        self.started = false;
        self.r.fill(0.0);
    }

    /// Advances to the state `(q, q̇)` at time `t`, reached with the torque
    /// `tau` held since the previous update (the plant's `tau_applied`).
    /// Non-finite inputs or time that does not advance leave the estimate
    /// unchanged. Allocation-free.
    pub fn update(&mut self, t: f64, q: &[f64], qd: &[f64], tau: &[f64]) -> &DVector<f64> {
        let n = self.dof();
        assert!(
            q.len() == n && qd.len() == n && tau.len() == n,
            "observer state has {} entries, the model has {n} joints",
            q.len()
        );
        if !(all_finite(q) && all_finite(qd) && all_finite(tau) && t.is_finite()) {
            return &self.r;
        }
        if self.started && t <= self.t_prev {
            return &self.r;
        }
        self.momentum_terms(q, qd);
        if !self.started {
            self.p0.copy_from(&self.p);
            self.integral.fill(0.0);
            self.r.fill(0.0);
            self.beta_prev.copy_from(&self.beta);
            self.t_prev = t;
            self.started = true;
            return &self.r;
        }
        let dt = t - self.t_prev;
        for (i, tau_i) in tau.iter().enumerate() {
            self.integral[i] += dt * (tau_i + 0.5 * (self.beta_prev[i] + self.beta[i]) + self.r[i]);
            self.r[i] = self.gain[i] * (self.p[i] - self.p0[i] - self.integral[i]);
        }
        self.beta_prev.copy_from(&self.beta);
        self.t_prev = t;
        &self.r
    }

    /// `p = M q̇` into `self.p` and `β = Cᵀ q̇ − g − τ_f` into `self.beta`
    /// (module docs: one world-frame sweep).
    fn momentum_terms(&mut self, q: &[f64], qd: &[f64]) {
        let (m, d) = (&self.model, &mut self.data);
        world_kinematics(m, d, q);
        world_motion_pass(d, qd, None);
        let ag = Motion::new(-m.gravity, nalgebra::Vector3::zeros());
        let n = d.joints.len();
        for i in 0..n {
            self.h[i] = d.o_inertia[i].mul(&d.ov[i]);
            self.gf[i] = d.o_inertia[i].mul(&ag);
        }
        for i in (0..n).rev() {
            let (h, gf) = (self.h[i], self.gf[i]);
            let s = &d.o_s[i];
            let parent = d.joints[i].parent;
            let vp = parent.map_or(Motion::ZERO, |p| d.ov[p]);
            self.p[i] = s.dot(&h);
            let ctqd = -s.dot(&vp.cross_force(&h));
            self.beta[i] = ctqd - s.dot(&gf);
            if let Some(p) = parent {
                self.h[p] += h;
                self.gf[p] += gf;
            }
        }
        let shape = m.friction_shape;
        for (i, j) in m.joints.iter().enumerate() {
            if !j.friction.is_zero() {
                self.beta[i] -=
                    joint_friction(&j.friction, qd[i], shape.smoothing, shape.stribeck_velocity);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{RegressorData, coriolis_matrix, crba, gravity, test_models};

    /// `p = M q̇`, `g` and `Cᵀ q̇` of the sweep against CRBA, RNEA and the
    /// Christoffel matrix on a branched tree with prismatic joints.
    #[test]
    fn the_sweep_gives_momentum_gravity_and_c_transpose_qd() {
        let m = test_models::tree();
        let n = m.dof();
        let mut obs = MomentumObserver::new(m.clone(), DVector::from_element(n, 10.0));
        let (mut d, mut rd) = (Data::new(&m), RegressorData::new(&m));
        for seed in [0.3, 1.1, 2.7] {
            let q: Vec<f64> = (0..n).map(|i| (seed * (i + 1) as f64).sin()).collect();
            let qd: Vec<f64> = (0..n).map(|i| (seed + 0.7 * i as f64).cos()).collect();
            obs.momentum_terms(&q, &qd);
            let v = DVector::from_column_slice(&qd);
            let p = crba(&m, &mut d, &q).clone() * &v;
            let g = gravity(&m, &mut d, &q).clone();
            let ctqd = coriolis_matrix(&m, &mut rd, &q, &qd).transpose() * &v;
            assert!((&obs.p - &p).amax() < 1e-12, "{} vs {p}", obs.p);
            let want = &ctqd - &g;
            assert!((&obs.beta - &want).amax() < 1e-11, "{} vs {want}", obs.beta);
        }
    }

    /// A constant external torque on the planar arm, integrated by RK4 with
    /// a joint-space law holding it: the residual follows the first-order
    /// response `τ_ext (1 − e^{−K t})` and converges to `τ_ext`.
    #[test]
    fn the_residual_converges_to_a_constant_external_torque() {
        use crate::dynamics::aba;
        use crate::sim::{Integrator, IntegratorWorkspace};
        let m = test_models::planar2r();
        let k = 40.0;
        let mut obs = MomentumObserver::new(m.clone(), DVector::from_element(2, k));
        let mut d = Data::new(&m);
        let (mut q, mut qd) = (vec![0.4, 0.9], vec![0.0, 0.0]);
        let ext = [1.5, -0.7];
        let mut ws = IntegratorWorkspace::new(2);
        let h = 1e-3;
        obs.update(0.0, &q, &qd, &[0.0, 0.0]);
        let mut tau = [0.0; 2];
        for step in 1..=1000 {
            // PD + gravity, with a swinging reference so C q̇ matters
            let t = step as f64 * h;
            let g = gravity(&m, &mut d, &q).clone();
            for i in 0..2 {
                let qr = 0.4 + 0.5 * i as f64 + 0.3 * (3.0 * t).sin();
                tau[i] = g[i] + 100.0 * (qr - q[i]) - 20.0 * qd[i];
            }
            Integrator::Rk4.step(&mut q, &mut qd, h, &mut ws, |q, qd, out| {
                let all = [tau[0] + ext[0], tau[1] + ext[1]];
                out.copy_from_slice(aba(&m, &mut d, q, qd, &all).as_slice());
            });
            let r = obs.update(t, &q, &qd, &tau);
            if step == 25 {
                // one time constant: 1 − e^{−1} of the step
                for i in 0..2 {
                    let want = ext[i] * (1.0 - (-k * t).exp());
                    assert!((r[i] - want).abs() < 0.02 * ext[i].abs(), "{r} vs {want}");
                }
            }
        }
        let r = obs.estimate();
        for i in 0..2 {
            assert!((r[i] - ext[i]).abs() < 1e-4, "{r}");
        }
    }

    /// `β` subtracts the friction of the model's own shape (the
    /// experiment's `[plant.friction]`), not the default plant's.
    #[test]
    fn the_friction_term_has_the_model_shape() {
        let mut m = test_models::planar2r();
        for j in &mut m.joints {
            j.friction = crate::model::Friction {
                viscous: 0.3,
                coulomb: 0.8,
                static_coulomb: 1.1,
            };
        }
        m.friction_shape = crate::model::FrictionShape {
            smoothing: 0.05,
            stribeck_velocity: 0.37,
        };
        let k = DVector::from_element(2, 10.0);
        let mut with = MomentumObserver::new(m.clone(), k.clone());
        let mut without = MomentumObserver::new(m.clone().without_friction(), k);
        let (q, qd) = ([0.4, 0.9], [0.21, -0.33]);
        with.momentum_terms(&q, &qd);
        without.momentum_terms(&q, &qd);
        for (i, &qdi) in qd.iter().enumerate() {
            let f = joint_friction(&m.joints[i].friction, qdi, 0.05, 0.37);
            let default = crate::model::FrictionShape::default();
            let f0 = joint_friction(
                &m.joints[i].friction,
                qdi,
                default.smoothing,
                default.stribeck_velocity,
            );
            assert!((f - f0).abs() > 1e-3, "the shapes must differ here");
            let got = without.beta[i] - with.beta[i];
            assert!((got - f).abs() < 1e-12, "joint {i}: {got} vs {f}");
        }
    }

    #[test]
    fn the_gain_must_be_below_the_rate() {
        let cfg = ObserverConfig {
            gain: Some(vec![2000.0]),
        };
        let (key, e) = cfg.gains(2, 1e-3).unwrap_err();
        assert!(key == "gain" && e.contains("≥ 1"), "{e}");
        assert_eq!(
            ObserverConfig::default().gains(3, 1e-3).unwrap().as_slice(),
            &[50.0; 3]
        );
        let (_, e) = ObserverConfig {
            gain: Some(vec![1.0, 2.0]),
        }
        .gains(3, 1e-3)
        .unwrap_err();
        assert!(e.contains("3 joints"), "{e}");
    }
}
