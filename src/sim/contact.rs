//! Contact with the environment: compliant planes pushed by points (or
//! spheres) of the robot, in physical units, and the force/torque sensor
//! that measures the push.
//!
//! # Contact law (penalty, Hunt–Crossley-free linear spring–damper)
//!
//! A plane `{x : nᵀ(x − p) = 0}` with outward unit normal `n` is touched by
//! a robot frame whose origin `o` carries a sphere of radius `r ≥ 0` (a
//! point for `r = 0`). The contact point is `c = o − r n`, the penetration
//! `δ = r − nᵀ(o − p)` (negative: the distance to the surface). With `v_c`
//! the velocity of the body's material point at `c` (`v_c = J_c q̇`, `J_c`
//! the 3×n point Jacobian, Siciliano et al. (3.30)) split into its normal
//! part `v_n = nᵀ v_c` and tangential part `v_t = v_c − v_n n`:
//!
//! ```text
//!   F_n = max(0, k δ − d v_n)                    (δ > 0; else F = 0)
//!   F_t = −μ F_n tanh(|v_t| / ε) v_t / |v_t|     (regularised Coulomb)
//!   F   = F_n n + F_t,        τ_ext = J_cᵀ F      (Featherstone (5.24))
//! ```
//!
//! `k` stiffness [N/m], `d` damping [N s/m], `μ` Coulomb coefficient, `ε`
//! the slip velocity [m/s] below which friction acts as a viscous term of
//! slope `μ F_n / ε` (no stick spring: a body under a tangential load
//! below `μ F_n` creeps at a speed below `ε`). The damping acts only in
//! contact and the clamp keeps the surface from pulling (`F_n ≥ 0`).
//! The law is stateless, so the integrator may evaluate it anywhere:
//! [`Environment::apply`] is called at every stage of every step.
//!
//! # Stability of the sampled contact
//!
//! Along its normal the contact is, to first order at the initial pose, a
//! mass–spring–damper `m ẍ + d ẋ + k x = 0` with the effective mass of the
//! contact direction `m = (nᵀ J_c M⁻¹ J_cᵀ n)⁻¹` (Khatib's `Λ` projected
//! on `n`). One integration step of size `h` maps `(x, ẋ)` linearly; the
//! contact is stable iff the spectral radius `ρ` of that map is ≤ 1
//! ([`contact_step_growth`]: `R(hA)` of the scheme's stability function).
//! In terms of `ω = √(k/m)` and `ζ = d / (2 m ω)`, undamped RK4 is stable
//! up to `ω h ≤ 2√2 ≈ 2.83`, semi-implicit Euler up to `ω h ≤ 2`; damping
//! shrinks both (pure damping: `h d / m ≤ 2.79` and `≤ 2`).
//! [`Environment::new`] refuses `ρ > 1` with the numbers and warns when
//! `ω h > 1` (fewer than 2π steps per contact period: the bounce is
//! resolved poorly, RK4 dissipates energy that the physics would not).
//! Not checked: the regularised friction is, while sticking, a tangential
//! damper of slope `μ F_n / ε`, stable for RK4 while
//! `h μ F_n / (ε m_t) ≲ 2.79` (`m_t` the tangential effective mass) —
//! `F_n` is not known before the run; raise `slip_velocity` if a sliding
//! contact chatters.

use nalgebra::{Matrix2, Vector3};
use serde::Deserialize;

use super::Integrator;
use crate::dynamics::kinematics::{frame_world_placement, joint_kinematics};
use crate::dynamics::spatial::Se3;
use crate::dynamics::{self, Data};
use crate::model::{JointKind, Model};

/// Default slip velocity ε of the regularised friction [m/s].
pub const DEFAULT_SLIP_VELOCITY: f64 = 0.01;

/// Tolerance on `‖n‖ = 1` of a plane's normal (the accepted normal is then
/// normalised exactly).
pub const NORMAL_TOLERANCE: f64 = 1e-6;

/// `ρ` above `1 + GROWTH_TOLERANCE` is unstable (semi-implicit Euler is
/// symplectic: its stable undamped contact has `ρ = 1` up to rounding).
pub const GROWTH_TOLERANCE: f64 = 1e-9;

/// One `[[environment.plane]]` table as written.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneConfig {
    /// The robot frame that touches (its origin, or the centre of a sphere).
    pub frame: String,
    /// A point on the plane [m], world.
    pub point: [f64; 3],
    /// Outward unit normal, world.
    pub normal: [f64; 3],
    /// [N/m], > 0.
    pub stiffness: f64,
    /// [N s/m], ≥ 0 (acts only in contact, never pulls).
    #[serde(default)]
    pub damping: f64,
    /// Coulomb coefficient μ ≥ 0 (0: frictionless).
    #[serde(default)]
    pub friction: f64,
    /// Slip velocity ε of the regularised friction [m/s], > 0.
    #[serde(default = "default_slip")]
    pub slip_velocity: f64,
    /// Radius of a sphere centred at the frame origin [m], ≥ 0.
    #[serde(default)]
    pub radius: f64,
}

fn default_slip() -> f64 {
    DEFAULT_SLIP_VELOCITY
}

/// A validated contact pair: a plane and the robot frame touching it.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactPlane {
    /// Index of the touching frame in `Model::frames`.
    pub frame: usize,
    pub point: Vector3<f64>,
    /// Exactly unit.
    pub normal: Vector3<f64>,
    pub stiffness: f64,
    pub damping: f64,
    pub friction: f64,
    pub slip_velocity: f64,
    pub radius: f64,
}

/// What one contact pair does at one state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactState {
    /// `δ > 0` (the surface pushes, possibly with `F = 0` while the
    /// damping cancels the spring on the way out).
    pub active: bool,
    /// `δ` [m]; negative: the distance to the surface.
    pub penetration: f64,
    /// Force of the surface on the robot, world [N].
    pub force: Vector3<f64>,
    /// `F_n = nᵀ F ≥ 0` [N].
    pub normal_force: f64,
    /// Contact point `c = o − r n`, world [m].
    pub point: Vector3<f64>,
}

/// A plane's error: (index of the plane, key in its table, message).
pub type PlaneError = (usize, &'static str, String);

/// The environment of a plant: contact pairs, checked against the model,
/// the initial pose and the integration step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Environment {
    pub planes: Vec<ContactPlane>,
    /// The effective mass along each plane's normal at `q0` [kg]
    /// (`f64::INFINITY` where the frame cannot move along it).
    pub effective_mass: Vec<f64>,
    /// Stable but poorly resolved contacts (`ω h > 1`), one line each.
    pub warnings: Vec<String>,
}

impl PlaneConfig {
    /// The contact pair on `model`, its values checked (not yet the pose or
    /// the step: [`Environment::new`]). Errors: (key, message).
    pub fn resolve(&self, model: &Model) -> Result<ContactPlane, (&'static str, String)> {
        let frame = model.frame_index(&self.frame).ok_or_else(|| {
            let known: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).collect();
            (
                "frame",
                format!(
                    "unknown frame {:?}; known frames: {}",
                    self.frame,
                    known.join(", ")
                ),
            )
        })?;
        if model.frames[frame].parent.is_none() {
            return Err((
                "frame",
                format!(
                    "frame {:?} is fixed to the world: it cannot touch",
                    self.frame
                ),
            ));
        }
        if self.point.iter().any(|v| !v.is_finite()) {
            return Err(("point", "must be finite".into()));
        }
        let n = Vector3::from(self.normal);
        let len = n.norm();
        if !len.is_finite() || len == 0.0 {
            return Err(("normal", format!("must be a unit vector, has length {len}")));
        }
        if (len - 1.0).abs() > NORMAL_TOLERANCE {
            return Err((
                "normal",
                format!(
                    "must be a unit vector (‖n‖ = 1 within {NORMAL_TOLERANCE:e}), has length {len}"
                ),
            ));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !positive(self.stiffness) {
            return Err((
                "stiffness",
                format!("must be a finite number > 0 [N/m], is {}", self.stiffness),
            ));
        }
        if !non_negative(self.damping) {
            return Err((
                "damping",
                format!("must be a finite number ≥ 0 [N s/m], is {}", self.damping),
            ));
        }
        if !non_negative(self.friction) {
            return Err((
                "friction",
                format!("must be a finite number ≥ 0, is {}", self.friction),
            ));
        }
        if !positive(self.slip_velocity) {
            return Err((
                "slip_velocity",
                format!(
                    "must be a finite number > 0 [m/s], is {}",
                    self.slip_velocity
                ),
            ));
        }
        if !non_negative(self.radius) {
            return Err((
                "radius",
                format!("must be a finite number ≥ 0 [m], is {}", self.radius),
            ));
        }
        Ok(ContactPlane {
            frame,
            point: Vector3::from(self.point),
            normal: n / len,
            stiffness: self.stiffness,
            damping: self.damping,
            friction: self.friction,
            slip_velocity: self.slip_velocity,
            radius: self.radius,
        })
    }
}

impl Environment {
    /// No contact.
    pub fn empty() -> Self {
        Self::default()
    }

    /// The planes of `configs` on `model`, checked at the initial pose `q0`
    /// (no frame starts inside its surface) and for the integration step
    /// `h` of `integrator` (the contact mode along each normal is stable:
    /// [`contact_step_growth`] ≤ 1; see the module doc).
    pub fn new(
        model: &Model,
        configs: &[PlaneConfig],
        q0: &[f64],
        integrator: Integrator,
        h: f64,
    ) -> Result<Self, PlaneError> {
        let mut env = Self::default();
        let mut data = Data::new(model);
        dynamics::crba(model, &mut data, q0);
        let chol = data.mass_matrix.clone().cholesky();
        dynamics::forward_kinematics(model, &mut data, q0);
        for (i, c) in configs.iter().enumerate() {
            let p = c.resolve(model).map_err(|(k, m)| (i, k, m))?;
            let (delta, point) = penetration(&p, &data.o_m_f[p.frame]);
            if delta > 0.0 {
                return Err((
                    i,
                    "point",
                    format!(
                        "frame {:?} starts {:.3} mm inside the plane at q0 (contact point {:?}): \
                         start the robot outside every surface",
                        c.frame,
                        delta * 1e3,
                        [point.x, point.y, point.z]
                    ),
                ));
            }
            // nᵀ J_c: the generalized direction of the normal.
            let mut jn = nalgebra::DVector::zeros(model.dof());
            for_each_ancestor(&data, p.frame, &point, |k, col| jn[k] = col.dot(&p.normal));
            let inv_m = match &chol {
                Some(ch) => jn.dot(&ch.solve(&jn)),
                None => f64::NAN,
            };
            let m_eff = if inv_m > 0.0 {
                1.0 / inv_m
            } else {
                f64::INFINITY
            };
            if m_eff.is_finite() {
                let w = (p.stiffness / m_eff).sqrt();
                let rho = contact_step_growth(integrator, m_eff, p.stiffness, p.damping, h);
                if rho > 1.0 + GROWTH_TOLERANCE {
                    return Err((
                        i,
                        "stiffness",
                        format!(
                            "the contact of frame {:?} is unstable at the integration step \
                             h = {h:e} s: effective mass m = {m_eff:.4} kg along the normal at q0, \
                             ω h = √(k/m) h = {:.3}, damping h d/m = {:.3}, growth per step \
                             ρ = {rho:.4} > 1 ({integrator:?}); lower stiffness or damping, or \
                             raise rate_hz or plant.substeps",
                            c.frame,
                            w * h,
                            h * p.damping / m_eff
                        ),
                    ));
                }
                if w * h > 1.0 {
                    env.warnings.push(format!(
                        "environment.plane[{i}]: the contact of frame {:?} is resolved poorly: \
                         ω h = {:.3} > 1 (m = {m_eff:.4} kg, k = {} N/m, h = {h:e} s; stable, \
                         ρ = {rho:.4}): fewer than 2π steps per contact period",
                        c.frame,
                        w * h,
                        p.stiffness
                    ));
                }
            }
            env.effective_mass.push(m_eff);
            env.planes.push(p);
        }
        Ok(env)
    }

    /// No planes.
    pub fn is_empty(&self) -> bool {
        self.planes.is_empty()
    }

    /// Adds the contact torques `J_cᵀ F` of every plane to `tau` and writes
    /// each pair's [`ContactState`] into `states` (one per plane), at the
    /// joint placements in `data` (from [`joint_kinematics`] at the `q` of
    /// `qd`). Allocation-free.
    pub fn apply(&self, data: &mut Data, qd: &[f64], tau: &mut [f64], states: &mut [ContactState]) {
        for (p, s) in self.planes.iter().zip(states.iter_mut()) {
            frame_world_placement(data, p.frame);
            let (delta, c) = penetration(p, &data.o_m_f[p.frame]);
            *s = ContactState {
                active: delta > 0.0,
                penetration: delta,
                force: Vector3::zeros(),
                normal_force: 0.0,
                point: c,
            };
            if delta <= 0.0 {
                continue;
            }
            let mut v = Vector3::zeros();
            for_each_ancestor(data, p.frame, &c, |k, col| v += col * qd[k]);
            let n = &p.normal;
            let vn = n.dot(&v);
            let f_n = (p.stiffness * delta - p.damping * vn).max(0.0);
            let vt = v - n * vn;
            let speed = vt.norm();
            let mut f = n * f_n;
            if p.friction > 0.0 && speed > 0.0 {
                f -= vt * (p.friction * f_n * (speed / p.slip_velocity).tanh() / speed);
            }
            s.force = f;
            s.normal_force = f_n;
            for_each_ancestor(data, p.frame, &c, |k, col| tau[k] += col.dot(&f));
        }
    }
}

/// `(δ, c)` of plane `p` for its frame at world pose `o`.
#[inline]
fn penetration(p: &ContactPlane, o: &Se3) -> (f64, Vector3<f64>) {
    let c = o.trans - p.normal * p.radius;
    (-p.normal.dot(&(c - p.point)), c)
}

/// Calls `f(k, J_c column k)` for every ancestor joint `k` of `frame`, for
/// the point `c` (world) of its body: `a_k × (c − p_k)` for a revolute
/// joint, `a_k` for a prismatic one (Siciliano et al. (3.30)); needs the
/// joints' world placements in `data`.
#[inline]
fn for_each_ancestor(
    data: &Data,
    frame: usize,
    c: &Vector3<f64>,
    mut f: impl FnMut(usize, Vector3<f64>),
) {
    let mut next = data.frames[frame].0;
    while let Some(k) = next {
        let jc = &data.joints[k];
        let ok = &data.o_m_i[k];
        let a = jc.world_axis(ok);
        let col = match jc.kind {
            JointKind::Revolute => a.cross(&(c - ok.trans)),
            JointKind::Prismatic => a,
        };
        f(k, col);
        next = jc.parent;
    }
}

/// The contact states and the joint torques `J_cᵀ F` at `(q, q̇)`:
/// [`joint_kinematics`] then [`Environment::apply`] (with `tau` zeroed).
pub fn contact_torque(
    env: &Environment,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    tau: &mut [f64],
    states: &mut [ContactState],
) {
    tau.fill(0.0);
    joint_kinematics(data, q);
    env.apply(data, qd, tau, states);
}

/// Spectral radius of one step of `integrator` with step `h` on the
/// contact mode `m ẍ + d ẋ + k x = 0` (state `(x, ẋ)`, `A = [[0, 1],
/// [−k/m, −d/m]]`): `R(hA) = Σ_{j≤4} (hA)ʲ/j!` for RK4, and
/// `[[1 − h²k/m, h(1 − h d/m)], [−h k/m, 1 − h d/m]]` for semi-implicit
/// Euler (`ẋ⁺ = ẋ + h ẍ(x, ẋ)`, `x⁺ = x + h ẋ⁺`). `> 1`: the sampled
/// contact grows (unstable).
pub fn contact_step_growth(integrator: Integrator, m: f64, k: f64, d: f64, h: f64) -> f64 {
    let (w2, g) = (k / m, d / m);
    let step = match integrator {
        Integrator::Rk4 => {
            let z = Matrix2::new(0.0, h, -h * w2, -h * g);
            let z2 = z * z;
            let z3 = z2 * z;
            let z4 = z3 * z;
            Matrix2::identity() + z + z2 / 2.0 + z3 / 6.0 + z4 / 24.0
        }
        Integrator::SemiImplicitEuler => {
            Matrix2::new(1.0 - h * h * w2, h * (1.0 - h * g), -h * w2, 1.0 - h * g)
        }
    };
    spectral_radius(&step)
}

/// `max |λ|` of a real 2×2 matrix.
fn spectral_radius(a: &Matrix2<f64>) -> f64 {
    let half_tr = 0.5 * (a[(0, 0)] + a[(1, 1)]);
    let det = a.determinant();
    let disc = half_tr * half_tr - det;
    if disc >= 0.0 {
        let s = disc.sqrt();
        (half_tr + s).abs().max((half_tr - s).abs())
    } else {
        det.sqrt()
    }
}

/// A 6-axis force/torque sensor at a robot frame: it reads the wrench
/// that the contacts on the bodies beyond it (the subtree of its body)
/// exert, expressed in the sensor frame's axes with the moment about its
/// origin — an ideal sensor, its own tool's weight and inertia
/// compensated, sign as the force on the robot (Franka's `K_F_ext_hat_K`
/// convention).
#[derive(Clone, Debug, PartialEq)]
pub struct ForceSensor {
    /// Index in `Model::frames`.
    pub frame: usize,
    /// Per plane: its frame is beyond the sensor.
    behind: Vec<bool>,
}

impl ForceSensor {
    /// The sensor at `frame` for the planes of `env`.
    pub fn new(model: &Model, frame: usize, env: &Environment) -> Self {
        let base = model.frames[frame].parent;
        let behind = env
            .planes
            .iter()
            .map(|p| {
                let Some(base) = base else {
                    return true;
                };
                let mut next = model.frames[p.frame].parent;
                while let Some(k) = next {
                    if k == base {
                        return true;
                    }
                    next = model.joints[k].parent;
                }
                false
            })
            .collect();
        Self { frame, behind }
    }

    /// `[F; M]` in the sensor frame from the contact `states` and the
    /// sensor frame's world pose `o`.
    pub fn read(&self, states: &[ContactState], o: &Se3) -> [f64; 6] {
        let (mut f, mut m) = (Vector3::zeros(), Vector3::zeros());
        for (s, &b) in states.iter().zip(&self.behind) {
            if b {
                f += s.force;
                m += (s.point - o.trans).cross(&s.force);
            }
        }
        let (f, m) = (o.rot.tr_mul(&f), o.rot.tr_mul(&m));
        [f.x, f.y, f.z, m.x, m.y, m.z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::test_models;
    use crate::model::Frame;

    #[test]
    fn growth_of_the_contact_mode() {
        // RK4 on the undamped oscillator: |R(iωh)|² = 1 − (ωh)⁶/72 + (ωh)⁸/576
        for wh in [0.1f64, 0.5, 1.0, 2.0, 2.8] {
            let want = (1.0 - wh.powi(6) / 72.0 + wh.powi(8) / 576.0).sqrt();
            let got = contact_step_growth(Integrator::Rk4, 2.0, 2.0 * wh * wh, 0.0, 1.0);
            assert!((got - want).abs() < 1e-12, "ωh = {wh}: {got} vs {want}");
        }
        // damping makes RK4 contract; pure damping is stable up to h d/m ≈ 2.785
        assert!(contact_step_growth(Integrator::Rk4, 1.0, 1e4, 50.0, 1e-3) < 1.0);
        assert!(contact_step_growth(Integrator::Rk4, 1.0, 1e-12, 2.7, 1.0) < 1.0);
        assert!(contact_step_growth(Integrator::Rk4, 1.0, 1e-12, 2.8, 1.0) > 1.0);
        // semi-implicit Euler: det = 1 − h d/m, unstable past h d/m = 2
        let sie = |k, d| contact_step_growth(Integrator::SemiImplicitEuler, 1.0, k, d, 1.0);
        assert!((sie(1.0, 0.0) - 1.0).abs() < 1e-12);
        assert!((sie(1.0, 0.5) - 0.5f64.sqrt()).abs() < 1e-12);
        assert!(sie(1e-12, 2.1) > 1.0);
    }

    fn plane(frame: &str, normal: [f64; 3], point: [f64; 3]) -> PlaneConfig {
        PlaneConfig {
            frame: frame.into(),
            point,
            normal,
            stiffness: 1e4,
            damping: 10.0,
            friction: 0.0,
            slip_velocity: DEFAULT_SLIP_VELOCITY,
            radius: 0.0,
        }
    }

    #[test]
    fn planes_are_checked() {
        let m = test_models::planar2r();
        let key = |p: PlaneConfig| p.resolve(&m).map(|_| ()).map_err(|(k, _)| k);
        assert_eq!(key(plane("tip", [0.0, 1.0, 0.0], [0.0; 3])), Ok(()));
        assert_eq!(key(plane("hand", [0.0, 1.0, 0.0], [0.0; 3])), Err("frame"));
        assert_eq!(key(plane("tip", [0.0, 0.0, 0.0], [0.0; 3])), Err("normal"));
        assert_eq!(key(plane("tip", [0.0, 2.0, 0.0], [0.0; 3])), Err("normal"));
        assert_eq!(
            key(plane("tip", [0.0, f64::NAN, 0.0], [0.0; 3])),
            Err("normal")
        );
        assert_eq!(
            key(plane("tip", [0.0, 1.0, 0.0], [f64::INFINITY, 0.0, 0.0])),
            Err("point")
        );
        for (f, k) in [
            (|p: &mut PlaneConfig| p.stiffness = 0.0, "stiffness"),
            (|p: &mut PlaneConfig| p.damping = -1.0, "damping"),
            (|p: &mut PlaneConfig| p.friction = f64::NAN, "friction"),
            (|p: &mut PlaneConfig| p.slip_velocity = 0.0, "slip_velocity"),
            (|p: &mut PlaneConfig| p.radius = -0.1, "radius"),
        ] as [(fn(&mut PlaneConfig), &str); 5]
        {
            let mut p = plane("tip", [0.0, 1.0, 0.0], [0.0; 3]);
            f(&mut p);
            assert_eq!(key(p), Err(k));
        }
        // a normal within the tolerance is normalised exactly
        let p = plane("tip", [0.0, 1.0 + 1e-7, 0.0], [0.0; 3])
            .resolve(&m)
            .unwrap();
        assert_eq!(p.normal.norm(), 1.0);
    }

    #[test]
    fn the_sensor_reads_the_contacts_beyond_it() {
        // planar 2R (gravity −y), a frame "elbow" on link 1 and the tip on
        // link 2; a sensor at the tip sees the tip's floor, not the elbow's.
        let mut m = test_models::planar2r();
        m.frames.push(Frame {
            name: "elbow".into(),
            parent: Some(0),
            placement: nalgebra::Isometry3::translation(0.5, 0.0, 0.0),
        });
        let q0 = [-0.3, 0.0];
        let mut d = Data::new(&m);
        dynamics::forward_kinematics(&m, &mut d, &q0);
        let below = |f: usize| [0.0, d.o_m_f[f].trans.y - 1e-4, 0.0];
        let (tip, elbow) = (
            m.frame_index("tip").unwrap(),
            m.frame_index("elbow").unwrap(),
        );
        let planes = [
            plane("tip", [0.0, 1.0, 0.0], below(tip)),
            plane("elbow", [0.0, 1.0, 0.0], below(elbow)),
        ];
        let env = Environment::new(&m, &planes, &q0, Integrator::Rk4, 1e-3).unwrap();
        assert_eq!(env.effective_mass.len(), 2);
        let sensor = ForceSensor::new(&m, tip, &env);
        assert_eq!(sensor.behind, [true, false]);
        let at_base = ForceSensor::new(&m, m.frame_index("elbow").unwrap(), &env);
        assert_eq!(at_base.behind, [true, true]);
        // pressing both: 2 N up at the tip, 5 N up at the elbow
        let states = [
            ContactState {
                active: true,
                penetration: 1e-4,
                force: Vector3::new(0.0, 2.0, 0.0),
                normal_force: 2.0,
                point: d.o_m_f[tip].trans,
            },
            ContactState {
                active: true,
                penetration: 1e-4,
                force: Vector3::new(0.0, 5.0, 0.0),
                normal_force: 5.0,
                point: d.o_m_f[elbow].trans,
            },
        ];
        let w = sensor.read(&states, &d.o_m_f[tip]);
        // in the tip's axes (rotated by −0.3 about z), no moment at its origin
        let f = d.o_m_f[tip].rot.transpose() * Vector3::new(0.0, 2.0, 0.0);
        assert!((Vector3::new(w[0], w[1], w[2]) - f).norm() < 1e-12);
        assert!(w[3..].iter().all(|v| v.abs() < 1e-12));
        // at the elbow: both forces, the tip's with its lever arm
        let we = at_base.read(&states, &d.o_m_f[elbow]);
        let r = d.o_m_f[tip].trans - d.o_m_f[elbow].trans;
        let mz = r.cross(&Vector3::new(0.0, 2.0, 0.0));
        let me = d.o_m_f[elbow].rot.transpose() * mz;
        assert!((we[5] - me.z).abs() < 1e-12, "{we:?}");
    }

    #[test]
    fn contact_torque_is_the_jacobian_transpose_of_the_force() {
        // A 2R tip pressed 1 mm into a wall: τ = Jᵀ F with the frame
        // Jacobian of the tip (a point contact at the frame origin).
        let m = test_models::planar2r();
        let q0 = [0.4, 0.6];
        let mut d = Data::new(&m);
        dynamics::forward_kinematics(&m, &mut d, &q0);
        let tip = m.frame_index("tip").unwrap();
        let x = d.o_m_f[tip].trans.x;
        let env = Environment::new(
            &m,
            &[plane("tip", [-1.0, 0.0, 0.0], [x + 1e-6, 0.0, 0.0])],
            &q0,
            Integrator::Rk4,
            1e-3,
        )
        .unwrap();
        let q = [0.4, 0.6 - 0.01];
        let qd = [0.3, -0.2];
        let mut tau = [0.0; 2];
        let mut states = [ContactState::default()];
        contact_torque(&env, &mut d, &q, &qd, &mut tau, &mut states);
        let s = states[0];
        assert!(s.active && s.penetration > 0.0);
        dynamics::frame_jacobian(
            &m,
            &mut d,
            &q,
            tip,
            dynamics::ReferenceFrame::LocalWorldAligned,
        );
        let j = d.jacobian.fixed_rows::<3>(0).into_owned();
        let want = j.transpose() * s.force;
        assert!((want[0] - tau[0]).abs() < 1e-12 && (want[1] - tau[1]).abs() < 1e-12);
        // F_n = k δ − d v_n with v_n = nᵀ J q̇
        let v = j * nalgebra::DVector::from_column_slice(&qd);
        let vn = -v[0];
        assert!((s.normal_force - (1e4 * s.penetration - 10.0 * vn)).abs() < 1e-9);
    }
}
