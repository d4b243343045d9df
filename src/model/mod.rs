//! Robot description: one immutable [`Model`] for a fixed-base kinematic tree.
//!
//! Both loaders ([`urdf`] and [`dh`]) build this same type through
//! [`ModelBuilder`], so every algorithm in [`crate::dynamics`] has exactly one
//! code path. Conventions follow Pinocchio / the shared reference data:
//!
//! * joints are stored parent-before-child, `q[k]` is the coordinate of
//!   `joints[k]`;
//! * joint `k`'s frame is its child body's frame:
//!   `X_world_k(q) = X_world_parent(q) · placement_k · Rot(axis_k, q_k)`
//!   (revolute) or `· Trans(axis_k q_k)` (prismatic);
//! * each body's inertial parameters are expressed in its joint frame: mass,
//!   centre of mass, and rotational inertia about the centre of mass;
//! * fixed URDF joints are merged: their inertias are lumped into the parent
//!   body and their frames are kept as named [`Frame`]s.

pub mod dh;
pub mod diag;
pub mod error;
mod files;
pub mod params;
pub mod payload;
pub mod robot_file;
pub mod urdf;

use nalgebra::{Isometry3, Matrix3, Vector3};

pub use diag::line_at;
pub use error::ModelError;
pub use files::{MAX_FILE_BYTES, NotUtf8, open_regular, read_capped, read_text, text_of};
pub use payload::Payload;

/// Kind of a moving joint (fixed joints are merged away by the loaders).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis` (unit, in the joint frame) by `q` radians.
    Revolute,
    /// Translation along `axis` (unit, in the joint frame) by `q` metres.
    Prismatic,
}

/// Position, velocity and effort limits of one joint. Unbounded entries are
/// `±f64::INFINITY`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

impl Default for JointLimits {
    fn default() -> Self {
        Self {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: f64::INFINITY,
            effort: f64::INFINITY,
        }
    }
}

/// Joint friction parameters of the classic model
/// `τ_f = f_c · sgn(q̇) + b · q̇` (viscous + Coulomb, Siciliano et al. §7.1.1),
/// with a static (breakaway) Coulomb level `fs ≥ fc` used by stiction-aware
/// plants. All zero means frictionless.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Friction {
    /// Viscous coefficient `b` [N·m·s/rad or N·s/m].
    pub viscous: f64,
    /// Dynamic Coulomb level `f_c` [N·m or N].
    pub coulomb: f64,
    /// Static (breakaway) Coulomb level `f_s` [N·m or N]; `f_s ≥ f_c`.
    pub static_coulomb: f64,
}

impl Friction {
    /// True when every coefficient is zero.
    pub fn is_zero(&self) -> bool {
        self.viscous == 0.0 && self.coulomb == 0.0 && self.static_coulomb == 0.0
    }
}

/// How the joints' [`Friction`] coefficients become a torque: the velocity
/// scale `ε` of the smooth sign and the Stribeck velocity `v_s`
/// ([`crate::dynamics::friction::joint_friction`]). A description file does
/// not give it: an experiment sets its `[plant.friction]` shape on both the
/// plant's and the controller's model, so that friction compensation, the
/// momentum observer and identification use the plant's own friction law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionShape {
    /// `ε` [rad/s or m/s] of `tanh(q̇/ε)`; 0: the discontinuous sign.
    pub smoothing: f64,
    /// `v_s` [rad/s or m/s]; 0: no Stribeck rise.
    pub stribeck_velocity: f64,
}

impl Default for FrictionShape {
    /// The default plant's (`sim::PlantFriction::default()`).
    fn default() -> Self {
        Self {
            smoothing: 0.02,
            stribeck_velocity: 0.1,
        }
    }
}

/// One moving joint of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Index of the parent moving joint, `None` for the fixed base (world).
    pub parent: Option<usize>,
    /// Pose of this joint's frame at `q = 0` in the parent joint's frame (or
    /// in the world frame when `parent` is `None`).
    pub placement: Isometry3<f64>,
    /// Unit joint axis in the joint's own frame.
    pub axis: Vector3<f64>,
    pub limits: JointLimits,
    pub friction: Friction,
}

/// Rigid body moved by a joint, expressed in that joint's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Mass [kg]; zero is legal (the Puma 560's link 1).
    pub mass: f64,
    /// Centre of mass in the joint frame [m].
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, joint-frame axes [kg·m²].
    pub inertia_com: Matrix3<f64>,
}

impl Body {
    /// A massless body with no inertia.
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// Combined body of `self` and `other` (both expressed in the same frame):
    /// mass-weighted centre of mass and the parallel-axis theorem
    /// (Featherstone (2.63) in (m, c, I_c) form).
    pub fn lumped(&self, other: &Body) -> Body {
        let m = self.mass + other.mass;
        if m <= 0.0 {
            return Body {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia_com: self.inertia_com + other.inertia_com,
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / m;
        let shift = |b: &Body| {
            let d = b.com - com;
            b.inertia_com + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Body {
            mass: m,
            com,
            inertia_com: shift(self) + shift(other),
        }
    }

    /// The same body expressed in another frame: `pose` maps this body's
    /// frame into the target frame.
    pub fn transformed(&self, pose: &Isometry3<f64>) -> Body {
        let r = pose.rotation.to_rotation_matrix();
        let r = r.matrix();
        Body {
            mass: self.mass,
            com: pose
                .transform_point(&nalgebra::Point3::from(self.com))
                .coords,
            inertia_com: r * self.inertia_com * r.transpose(),
        }
    }
}

/// A named frame rigidly attached to a joint's body (or to the world).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub name: String,
    /// Joint whose body carries the frame; `None` for the world.
    pub parent: Option<usize>,
    /// Fixed pose of the frame in its parent joint's frame.
    pub placement: Isometry3<f64>,
}

/// Immutable robot model. Build with [`ModelBuilder`] (or a loader), then
/// share it; per-thread scratch space lives in [`crate::dynamics::Data`].
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub name: String,
    pub joints: Vec<Joint>,
    /// `bodies[k]` is moved by `joints[k]`.
    pub bodies: Vec<Body>,
    pub frames: Vec<Frame>,
    /// Gravity in world coordinates [m/s²].
    pub gravity: Vector3<f64>,
    /// Index into `frames` of the end-effector frame.
    pub ee_frame: usize,
    /// How the joints' friction coefficients become a torque (the default
    /// plant's unless an experiment sets its own).
    pub friction_shape: FrictionShape,
}

/// Gravity used when a description does not say (URDF cannot).
pub const DEFAULT_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

impl Model {
    /// Number of degrees of freedom (`nq = nv`).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Index of the frame called `name`.
    pub fn frame_index(&self, name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == name)
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Sum of all body masses [kg].
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// A 64-bit fingerprint of the model as loaded: FNV-1a over the full
    /// `Debug` text of every field (names, tree, limits, friction, inertias,
    /// placements, gravity, frames; floats at round-trip precision). Two
    /// processes built from the same source that loaded the same
    /// description agree on it; any parameter change alters it.
    pub fn fingerprint(&self) -> u64 {
        let text = format!("{self:?}");
        text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    /// A 64-bit key of the constants the dynamics algorithms take from the
    /// model (and that [`crate::dynamics::Data`] caches): the tree, joint
    /// kinds, axes and placements, body inertias and frame placements. Names,
    /// limits, friction and gravity (read from the model at every call) are
    /// left out. FxHash over the numbers' bit patterns (one multiply per
    /// number, no allocation), cheap enough to be checked at every call in
    /// debug builds ([`crate::dynamics::check_data`]).
    pub fn dynamics_key(&self) -> u64 {
        struct Fx(u64);
        impl Fx {
            fn word(&mut self, w: u64) {
                self.0 = (self.0.rotate_left(5) ^ w).wrapping_mul(0x517c_c1b7_2722_0a95);
            }
            fn floats(&mut self, v: &[f64]) {
                v.iter().for_each(|x| self.word(x.to_bits()));
            }
            fn pose(&mut self, p: &Isometry3<f64>) {
                self.floats(p.translation.vector.as_slice());
                self.floats(p.rotation.coords.as_slice());
            }
        }
        let mut h = Fx(0);
        h.word(self.joints.len() as u64);
        for (j, b) in self.joints.iter().zip(&self.bodies) {
            h.word(j.parent.map_or(u64::MAX, |p| p as u64));
            h.word(j.kind as u64);
            h.floats(j.axis.as_slice());
            h.pose(&j.placement);
            h.floats(&[b.mass]);
            h.floats(b.com.as_slice());
            h.floats(b.inertia_com.as_slice());
        }
        h.word(self.frames.len() as u64);
        for f in &self.frames {
            h.word(f.parent.map_or(u64::MAX, |p| p as u64));
            h.pose(&f.placement);
        }
        h.0
    }

    /// True if joint `ancestor` is `joint` or lies on its path to the base.
    pub fn is_ancestor(&self, ancestor: usize, joint: usize) -> bool {
        let mut j = Some(joint);
        while let Some(k) = j {
            if k == ancestor {
                return true;
            }
            j = self.joints[k].parent;
        }
        false
    }

    /// True when no joint can move a frame out of the world x–y plane:
    /// every revolute axis is parallel to world z and every prismatic axis is
    /// perpendicular to it (checked at `q = 0`; rotations about z keep both
    /// properties for every `q`). Planar arms then have a 2-row linear
    /// operational space.
    pub fn is_planar_xy(&self) -> bool {
        let mut rot = Vec::with_capacity(self.dof());
        for j in &self.joints {
            let parent_rot = j
                .parent
                .map_or(nalgebra::UnitQuaternion::identity(), |p| rot[p]);
            let r = parent_rot * j.placement.rotation;
            let a = r * j.axis;
            let ok = match j.kind {
                JointKind::Revolute => a.x.abs() < 1e-12 && a.y.abs() < 1e-12,
                JointKind::Prismatic => a.z.abs() < 1e-12,
            };
            if !ok {
                return false;
            }
            rot.push(r);
        }
        self.dof() > 0
    }

    /// Sets the gravity vector (URDF cannot say it).
    pub fn with_gravity(mut self, g: Vector3<f64>) -> Self {
        self.gravity = g;
        self
    }

    /// Copies the model with every body's mass and rotational inertia scaled
    /// by `factor` (robustness experiments with a mismatched controller model).
    pub fn with_scaled_masses(mut self, factor: f64) -> Self {
        for b in &mut self.bodies {
            b.mass *= factor;
            b.inertia_com *= factor;
        }
        self
    }

    /// Copies the model with every joint's friction removed.
    pub fn without_friction(mut self) -> Self {
        for j in &mut self.joints {
            j.friction = Friction::default();
        }
        self
    }

    /// Copies the model with a point-like payload (mass, inertia about its
    /// own COM) rigidly attached to `frame`, expressed in that frame.
    pub fn with_payload(mut self, frame: usize, payload: &Body) -> Result<Self, ModelError> {
        let f = &self.frames[frame];
        let Some(j) = f.parent else {
            return Err(ModelError::invalid(
                &self.name,
                &f.name,
                "payload",
                "cannot attach a payload to a frame fixed to the world",
            ));
        };
        let moved = payload.transformed(&f.placement);
        self.bodies[j] = self.bodies[j].lumped(&moved);
        Ok(self)
    }
}

/// Assembles and validates a [`Model`]. Loaders add joints parent-first and
/// frames afterwards; [`ModelBuilder::build`] checks everything the
/// algorithms rely on (unit axes, finite numbers, physical inertias).
#[derive(Clone, Debug, Default)]
pub struct ModelBuilder {
    /// Source name used in error messages (usually the file path).
    pub source: String,
    pub name: String,
    pub joints: Vec<Joint>,
    pub bodies: Vec<Body>,
    pub frames: Vec<Frame>,
    pub gravity: Option<Vector3<f64>>,
    pub ee_frame: Option<String>,
    /// Accept rotational inertias that violate the triangle inequality (they
    /// must still be positive semi-definite). Published data sets do: the
    /// Puma 560's link 3 (Armstrong et al. 1986, as in Corke's toolbox).
    pub skip_triangle_inequality: bool,
}

impl ModelBuilder {
    pub fn new(source: impl Into<String>, name: impl Into<String>) -> Self {
        Self {
            source: source.into(),
            name: name.into(),
            ..Default::default()
        }
    }

    /// Appends a joint with its body; returns the joint's index.
    pub fn add_joint(&mut self, joint: Joint, body: Body) -> usize {
        self.joints.push(joint);
        self.bodies.push(body);
        self.joints.len() - 1
    }

    pub fn add_frame(&mut self, frame: Frame) {
        self.frames.push(frame);
    }

    /// Validates and freezes the model. When no end-effector frame is named,
    /// the last frame is used (or, without frames, one is created at the last
    /// joint, called `<joint>_frame`).
    pub fn build(mut self) -> Result<Model, ModelError> {
        let src = self.source.clone();
        if self.joints.is_empty() {
            return Err(ModelError::invalid(
                &src,
                &self.name,
                "joints",
                "the model has no moving joint",
            ));
        }
        let mut names = std::collections::HashSet::new();
        for (k, j) in self.joints.iter_mut().enumerate() {
            if !names.insert(j.name.clone()) {
                return Err(ModelError::invalid(
                    &src,
                    &j.name,
                    "name",
                    "duplicate joint name",
                ));
            }
            if let Some(p) = j.parent
                && p >= k
            {
                return Err(ModelError::invalid(
                    &src,
                    &j.name,
                    "parent",
                    "parent joint must come before its child (missing parent or cycle)",
                ));
            }
            let n = j.axis.norm();
            if !n.is_finite() || n < 1e-9 {
                return Err(ModelError::invalid(
                    &src,
                    &j.name,
                    "axis",
                    "joint axis is zero or not finite",
                ));
            }
            if (n - 1.0).abs() > 1e-6 {
                return Err(ModelError::invalid(
                    &src,
                    &j.name,
                    "axis",
                    format!("joint axis must be a unit vector (norm {n})"),
                ));
            }
            j.axis /= n;
            check_pose(&src, &j.name, "origin", &j.placement)?;
            let l = &j.limits;
            for (field, v) in [("limit.lower", l.lower), ("limit.upper", l.upper)] {
                if v.is_nan() {
                    return Err(ModelError::invalid(&src, &j.name, field, "is NaN"));
                }
            }
            if l.lower > l.upper {
                return Err(ModelError::invalid(
                    &src,
                    &j.name,
                    "limit",
                    "lower limit exceeds upper limit",
                ));
            }
            for (field, v) in [("limit.velocity", l.velocity), ("limit.effort", l.effort)] {
                if v.is_nan() || v < 0.0 {
                    return Err(ModelError::invalid(
                        &src,
                        &j.name,
                        field,
                        "must be ≥ 0 (or absent)",
                    ));
                }
            }
            let f = &mut j.friction;
            for (field, v) in [
                ("friction.viscous", f.viscous),
                ("friction.coulomb", f.coulomb),
                ("friction.static", f.static_coulomb),
            ] {
                if !v.is_finite() || v < 0.0 {
                    return Err(ModelError::invalid(
                        &src,
                        &j.name,
                        field,
                        "must be finite and ≥ 0",
                    ));
                }
            }
            if f.static_coulomb < f.coulomb {
                f.static_coulomb = f.coulomb;
            }
        }
        for (j, b) in self.joints.iter().zip(&self.bodies) {
            check_body_with(&src, &j.name, b, !self.skip_triangle_inequality)?;
        }
        let mut fnames = std::collections::HashSet::new();
        for f in &self.frames {
            if !fnames.insert(f.name.clone()) {
                return Err(ModelError::invalid(
                    &src,
                    &f.name,
                    "frame",
                    "duplicate frame name",
                ));
            }
            if let Some(p) = f.parent
                && p >= self.joints.len()
            {
                return Err(ModelError::invalid(
                    &src,
                    &f.name,
                    "parent",
                    "frame refers to a missing joint",
                ));
            }
            check_pose(&src, &f.name, "origin", &f.placement)?;
        }
        if self.frames.is_empty() {
            let last = self.joints.len() - 1;
            self.frames.push(Frame {
                name: format!("{}_frame", self.joints[last].name),
                parent: Some(last),
                placement: Isometry3::identity(),
            });
        }
        let ee_frame = match &self.ee_frame {
            Some(name) => self
                .frames
                .iter()
                .position(|f| &f.name == name)
                .ok_or_else(|| {
                    ModelError::invalid(
                        &src,
                        name,
                        "ee_frame",
                        format!(
                            "unknown frame; known frames: {}",
                            self.frames
                                .iter()
                                .map(|f| f.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    )
                })?,
            None => self.frames.len() - 1,
        };
        let gravity = self.gravity.unwrap_or(Vector3::from(DEFAULT_GRAVITY));
        if !gravity.iter().all(|v| v.is_finite()) {
            return Err(ModelError::invalid(
                &src,
                &self.name,
                "gravity",
                "must be finite",
            ));
        }
        Ok(Model {
            name: self.name,
            joints: self.joints,
            bodies: self.bodies,
            frames: self.frames,
            gravity,
            ee_frame,
            friction_shape: FrictionShape::default(),
        })
    }
}

fn check_pose(src: &str, what: &str, field: &str, pose: &Isometry3<f64>) -> Result<(), ModelError> {
    let t = pose.translation.vector;
    let r = pose.rotation.coords;
    if t.iter().chain(r.iter()).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ModelError::invalid(src, what, field, "pose is not finite"))
    }
}

/// Physical validity of a body: finite, non-negative mass, symmetric positive
/// semi-definite rotational inertia whose principal moments satisfy the
/// triangle inequality `I_a + I_b ≥ I_c`. The triangle inequality holds for
/// any mass distribution, so it is not required of massless bodies, whose
/// inertia is not one (Puma 560 link 1: mass 0, `I = diag(0, 0, 0.35)`).
pub fn check_body(src: &str, joint: &str, b: &Body) -> Result<(), ModelError> {
    check_body_with(src, joint, b, true)
}

/// [`check_body`], with the triangle inequality optional.
pub fn check_body_with(src: &str, joint: &str, b: &Body, triangle: bool) -> Result<(), ModelError> {
    if !b.mass.is_finite() {
        return Err(ModelError::invalid(src, joint, "mass", "is not finite"));
    }
    if b.mass < 0.0 {
        return Err(ModelError::invalid(
            src,
            joint,
            "mass",
            format!("is negative ({})", fmt_num(b.mass)),
        ));
    }
    if !b.com.iter().all(|v| v.is_finite()) {
        return Err(ModelError::invalid(src, joint, "com", "is not finite"));
    }
    let i = &b.inertia_com;
    if !i.iter().all(|v| v.is_finite()) {
        return Err(ModelError::invalid(src, joint, "inertia", "is not finite"));
    }
    let scale = i.abs().max().max(1e-12);
    if (i - i.transpose()).abs().max() > 1e-9 * scale {
        return Err(ModelError::invalid(
            src,
            joint,
            "inertia",
            "is not symmetric",
        ));
    }
    let eig = nalgebra::SymmetricEigen::new(*i).eigenvalues;
    let tol = 1e-9 * scale;
    if eig.iter().any(|&e| e < -tol) {
        return Err(ModelError::invalid(
            src,
            joint,
            "inertia",
            format!(
                "is not positive semi-definite (eigenvalues {:.3e}, {:.3e}, {:.3e})",
                eig[0], eig[1], eig[2]
            ),
        ));
    }
    let (a, bb, c) = (eig[0], eig[1], eig[2]);
    if triangle && b.mass > 0.0 && (a + bb < c - tol || a + c < bb - tol || bb + c < a - tol) {
        return Err(ModelError::invalid(
            src,
            joint,
            "inertia",
            format!(
                "violates the triangle inequality (principal moments {a:.3e}, {bb:.3e}, {c:.3e}); to accept \
                 such data: `skip_triangle_inequality = true` in the robot file, or \
                 <torqueloop skip_triangle_inequality=\"true\"/> in the URDF"
            ),
        ));
    }
    Ok(())
}

/// A number for a message: `1e308`, not its 309 decimal digits.
pub fn fmt_num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-6..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rod(m: f64, l: f64) -> Body {
        Body {
            mass: m,
            com: Vector3::new(l / 2.0, 0.0, 0.0),
            inertia_com: Matrix3::from_diagonal(&Vector3::new(
                0.0,
                m * l * l / 12.0,
                m * l * l / 12.0,
            )),
        }
    }

    #[test]
    fn numbers_for_messages() {
        // (the TOML keys at offsets: `diag`'s tests)
        assert_eq!(fmt_num(-1e308), "-1e308");
        assert_eq!(fmt_num(0.25), "0.25");
        assert_eq!(fmt_num(f64::NAN), "NaN");
    }

    #[test]
    fn lumping_two_rods_gives_parallel_axis_result() {
        let a = rod(1.0, 1.0);
        let mut b = rod(1.0, 1.0);
        b.com.x += 1.0;
        let c = a.lumped(&b);
        assert_eq!(c.mass, 2.0);
        assert!((c.com.x - 1.0).abs() < 1e-15);
        // one rod of length 2, mass 2: I = m L²/12 = 2·4/12
        assert!((c.inertia_com[(2, 2)] - 8.0 / 12.0).abs() < 1e-14);
    }

    #[test]
    fn triangle_inequality_is_checked() {
        let mut b = rod(1.0, 1.0);
        b.inertia_com = Matrix3::from_diagonal(&Vector3::new(1.0, 0.1, 0.1));
        let e = check_body("x", "j", &b).unwrap_err().to_string();
        assert!(e.contains("triangle"), "{e}");
        b.inertia_com = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
        let e = check_body("x", "j", &b).unwrap_err().to_string();
        assert!(e.contains("positive semi-definite"), "{e}");
    }

    #[test]
    fn transformed_body_moves_com_and_rotates_inertia() {
        let b = rod(2.0, 1.0);
        let pose = Isometry3::new(
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::z() * std::f64::consts::FRAC_PI_2,
        );
        let t = b.transformed(&pose);
        assert!((t.com - Vector3::new(0.0, 1.5, 0.0)).norm() < 1e-12);
        assert!(t.inertia_com[(1, 1)].abs() < 1e-12);
        assert!((t.inertia_com[(0, 0)] - 2.0 / 12.0).abs() < 1e-12);
    }
}
