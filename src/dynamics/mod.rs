//! Rigid-body dynamics on `(&Model, &mut Data)`, spatial-vector formulation
//! (Featherstone, *Rigid Body Dynamics Algorithms*), as Pinocchio does it:
//! RNEA in local joint frames; CRBA, ABA, `J̇ q̇` and the operational-space
//! terms in world coordinates about the world origin (Pinocchio's
//! `Convention::WORLD`), where composite and articulated inertias are summed
//! without transforms and one kinematics pass serves `M`, `g`, `C q̇`, `J`
//! and `J̇ q̇` together ([`joint_space_dynamics`], [`operational_space`]).
//!
//! [`Data`] is preallocated once per model and thread; every algorithm here
//! writes into it and never allocates, so the functions can run inside a
//! real-time loop (a test with a counting allocator checks this).
//!
//! Sign conventions match the shared reference data:
//! `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)`; gravity enters as a base acceleration
//! `a₀ = −g` (Featherstone §5.3, "Craig's trick"); Jacobians are 6×n with the
//! linear rows first.

pub mod aba;
pub mod axis_frames;
pub mod crba;
pub mod friction;
pub mod identification;
pub mod ik;
pub mod kinematics;
pub mod opspace;
pub mod regressor;
pub mod rnea;
pub mod spatial;

use nalgebra::{DMatrix, DVector, Matrix6, Vector3, Vector6};

use crate::model::{JointKind, Model};
use axis_frames::{FrameJoint, FrameX};
use spatial::{Force, Motion, Se3, SpatialInertia};

pub use aba::aba;
pub use crba::{crba, factorize_mass_matrix, solve_mass_matrix};
pub use friction::friction_torque;
pub use kinematics::{
    ReferenceFrame, forward_kinematics, frame_classical_acceleration, frame_jacobian, frame_pose,
};
pub use opspace::{
    OpSpaceBlock, joint_space_dynamics, manipulability, operational_space,
    operational_space_from_jacobian, operational_space_inertia,
};
pub use regressor::{
    RegressorData, coriolis_matrix, joint_torque_regressor, slotine_li_regressor, slotine_li_split,
    slotine_li_torque,
};
pub use rnea::{coriolis, gravity, rnea};

/// Per-thread workspace of the dynamics algorithms, sized for one [`Model`].
///
/// Fields are public so that callers can read results without copies; the
/// algorithm that last wrote a field is named in its doc.
#[derive(Clone, Debug)]
pub struct Data {
    /// The model's joints, converted once.
    pub joints: Vec<JointCache>,
    /// The model's frames: parent joint and placement.
    pub frames: Vec<(Option<usize>, Se3)>,
    /// Joint placement relative to its parent at the current `q`
    /// (`placement · joint(q)`).
    pub li_m_i: Vec<Se3>,
    /// World pose of every joint frame ([`forward_kinematics`]).
    pub o_m_i: Vec<Se3>,
    /// World pose of every named frame ([`forward_kinematics`]).
    pub o_m_f: Vec<Se3>,
    /// Spatial velocity of every body in its joint frame.
    pub v: Vec<Motion>,
    /// Spatial acceleration of every body in its joint frame.
    pub a: Vec<Motion>,
    /// Spatial force transmitted by every joint, joint frame (RNEA).
    pub f: Vec<Force>,
    /// The bodies' inertias in origin form, joint frames, converted once
    /// ([`crba`]).
    pub inertias: Vec<SpatialInertia>,
    /// Composite rigid-body inertias, origin form, in the axis-aligned
    /// joint frames of [`axis_frames`] ([`crba`]).
    pub ycrb: Vec<SpatialInertia>,
    /// Composite rigid-body inertias, origin form about the world origin,
    /// world axes (the world-frame CRBA of [`operational_space`] and
    /// [`joint_space_dynamics`]).
    pub o_ycrb: Vec<SpatialInertia>,
    /// Motion subspace of every joint in world coordinates at the world
    /// origin ([`JointCache::world_s`]; CRBA, ABA, operational space).
    pub o_s: Vec<Motion>,
    /// Every body's inertia in world axes about the world origin (CRBA,
    /// operational space).
    pub o_inertia: Vec<SpatialInertia>,
    /// Spatial force of every joint, world coordinates (the world-frame
    /// bias pass of [`operational_space`]).
    pub of: Vec<Force>,
    /// Articulated-body inertias, world coordinates about the world origin
    /// (ABA).
    pub ia: Vec<Matrix6<f64>>,
    /// Articulated bias forces, world coordinates (ABA).
    pub pa: Vec<Vector6<f64>>,
    /// `U D⁻¹` with `U = I^A S` (ABA).
    pub u_vec: Vec<Vector6<f64>>,
    /// `D⁻¹ = (Sᵀ U)⁻¹` (ABA).
    pub d_inv: Vec<f64>,
    /// `u = τ − Sᵀ p^A` (ABA).
    pub u: Vec<f64>,
    /// Velocity-product accelerations `c = v_λ × S q̇`, world coordinates
    /// (ABA).
    pub c: Vec<Motion>,
    /// Spatial velocity of every body in world coordinates (ABA,
    /// [`frame_classical_acceleration`], [`operational_space`]).
    pub ov: Vec<Motion>,
    /// Spatial acceleration of every body in world coordinates: with
    /// gravity as the base acceleration `−g` after ABA, without it after
    /// [`frame_classical_acceleration`] and [`operational_space`].
    pub oa: Vec<Motion>,
    /// Joint torques ([`rnea`]).
    pub tau: DVector<f64>,
    /// Gravity torques `g(q)` ([`gravity`]).
    pub g: DVector<f64>,
    /// Coriolis/centrifugal torques `C(q, q̇) q̇` ([`coriolis`]).
    pub cqd: DVector<f64>,
    /// Joint accelerations ([`aba`]).
    pub ddq: DVector<f64>,
    /// Joint-space mass matrix, full symmetric ([`crba`]).
    pub mass_matrix: DMatrix<f64>,
    /// `LᵀDL` factor of the mass matrix exploiting branch-induced sparsity
    /// ([`factorize_mass_matrix`]): unit `L` strictly below the diagonal,
    /// `D` on the diagonal.
    pub mass_factor: DMatrix<f64>,
    /// Frame Jacobian, 6×n, linear rows first ([`frame_jacobian`]).
    pub jacobian: DMatrix<f64>,
    /// Scratch n×6: `M⁻¹ Jᵀ` (operational space).
    pub minv_jt: DMatrix<f64>,
    /// Operational-space inertia `Λ`; for a linear block only the top-left
    /// block is meaningful ([`operational_space_inertia`]).
    pub lambda: Matrix6<f64>,
    /// Dynamically consistent inverse `J̄ = M⁻¹ Jᵀ Λ`, n×6 ([`operational_space`]).
    pub jbar: DMatrix<f64>,
    /// Cartesian Coriolis/centrifugal force `μ` ([`operational_space`]).
    pub mu: Vector6<f64>,
    /// Cartesian gravity force `p = J̄ᵀ g` ([`operational_space`]).
    pub p: Vector6<f64>,
    /// Scratch n-vectors.
    pub tmp: DVector<f64>,
    pub tmp2: DVector<f64>,
    pub tmp3: DVector<f64>,
    /// The joints in the axis-aligned frames of [`axis_frames`], converted
    /// once ([`crba`]).
    pub frame_joints: Vec<FrameJoint>,
    /// The bodies' origin-form inertias in the axis-aligned joint frames,
    /// converted once ([`crba`]).
    pub frame_inertias: Vec<SpatialInertia>,
    /// The joint transforms between axis-aligned frames at the current `q`
    /// ([`crba`]).
    pub frame_x: Vec<FrameX>,
    /// [`Model::dynamics_key`] of the model this workspace was built for
    /// ([`check_data`]).
    model_key: u64,
}

impl Data {
    /// Allocates a workspace for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.dof();
        let nf = model.frames.len();
        let joints: Vec<JointCache> = model.joints.iter().map(JointCache::of).collect();
        let inertias: Vec<SpatialInertia> =
            model.bodies.iter().map(SpatialInertia::from_body).collect();
        let (frame_joints, frame_inertias) = axis_frames::axis_frames(&joints, &inertias);
        let frame_x = frame_joints.iter().map(|j| j.at(0.0)).collect();
        Self {
            joints,
            frames: model
                .frames
                .iter()
                .map(|f| (f.parent, Se3::from_isometry(&f.placement)))
                .collect(),
            li_m_i: vec![Se3::IDENTITY; n],
            o_m_i: vec![Se3::IDENTITY; n],
            o_m_f: vec![Se3::IDENTITY; nf],
            v: vec![Motion::ZERO; n],
            a: vec![Motion::ZERO; n],
            f: vec![Force::ZERO; n],
            ycrb: frame_inertias.clone(),
            inertias,
            o_ycrb: model.bodies.iter().map(SpatialInertia::from_body).collect(),
            o_s: vec![Motion::ZERO; n],
            o_inertia: model.bodies.iter().map(SpatialInertia::from_body).collect(),
            of: vec![Force::ZERO; n],
            ia: vec![Matrix6::zeros(); n],
            pa: vec![Vector6::zeros(); n],
            u_vec: vec![Vector6::zeros(); n],
            d_inv: vec![0.0; n],
            u: vec![0.0; n],
            c: vec![Motion::ZERO; n],
            ov: vec![Motion::ZERO; n],
            oa: vec![Motion::ZERO; n],
            tau: DVector::zeros(n),
            g: DVector::zeros(n),
            cqd: DVector::zeros(n),
            ddq: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            mass_factor: DMatrix::zeros(n, n),
            jacobian: DMatrix::zeros(6, n),
            minv_jt: DMatrix::zeros(n, 6),
            lambda: Matrix6::zeros(),
            jbar: DMatrix::zeros(n, 6),
            mu: Vector6::zeros(),
            p: Vector6::zeros(),
            tmp: DVector::zeros(n),
            tmp2: DVector::zeros(n),
            tmp3: DVector::zeros(n),
            frame_joints,
            frame_inertias,
            frame_x,
            model_key: model.dynamics_key(),
        }
    }

    /// [`Model::dynamics_key`] of the model this workspace was built for.
    pub fn model_key(&self) -> u64 {
        self.model_key
    }
}

/// Why a [`Data`] does not belong to a [`Model`] ([`check_data`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DataMismatch {
    #[error("the workspace was built for {data} joints, the model has {dof}")]
    Dof { dof: usize, data: usize },
    #[error(
        "the workspace was built for another model: its tree, joint axes or placements, \
         body inertias or frames differ (build a Data for each model, e.g. one for the \
         plant and one for a controller's scaled model)"
    )]
    Model,
}

/// Checks that `data` was built by [`Data::new`] for `model` (Pinocchio's
/// `checkData`): [`Data`] caches the model's joints, frames and inertias,
/// and the algorithms combine those caches with the model, so a workspace
/// built for another model (say the plant's, used with a controller's
/// mass-scaled copy) would give silently wrong results. Every algorithm
/// here asserts this in debug builds; release builds skip the check (it
/// hashes the model's constants, [`Model::dynamics_key`]), so call this
/// once where a model and a workspace meet.
pub fn check_data(model: &Model, data: &Data) -> Result<(), DataMismatch> {
    if data.joints.len() != model.dof() {
        return Err(DataMismatch::Dof {
            dof: model.dof(),
            data: data.joints.len(),
        });
    }
    if data.model_key != model.dynamics_key() {
        return Err(DataMismatch::Model);
    }
    Ok(())
}

/// The debug-build assertion of [`check_data`] at the entry of each
/// algorithm.
#[inline(always)]
pub(crate) fn debug_check_data(model: &Model, data: &Data) {
    if cfg!(debug_assertions)
        && let Err(e) = check_data(model, data)
    {
        panic!("dynamics called with a Data of another model: {e}");
    }
}

/// Motion subspace `S` of a 1-DOF joint, joint frame (Featherstone Table 4.1):
/// `[0; a]` for revolute, `[a; 0]` for prismatic.
#[inline(always)]
pub(crate) fn subspace(kind: JointKind, axis: &Vector3<f64>) -> Motion {
    match kind {
        JointKind::Revolute => Motion::new(Vector3::zeros(), *axis),
        JointKind::Prismatic => Motion::new(*axis, Vector3::zeros()),
    }
}

/// `Sᵀ f` for a 1-DOF joint.
#[inline(always)]
pub(crate) fn subspace_dot(kind: JointKind, axis: &Vector3<f64>, f: &Force) -> f64 {
    match kind {
        JointKind::Revolute => axis.dot(&f.ang),
        JointKind::Prismatic => axis.dot(&f.lin),
    }
}

/// Joint placement at coordinate `q`: `placement · joint(q)`.
#[inline(always)]
pub(crate) fn joint_transform(
    placement: &Se3,
    kind: JointKind,
    axis_id: AxisId,
    axis: &Vector3<f64>,
    q: f64,
) -> Se3 {
    match kind {
        JointKind::Revolute => {
            // Rotations about a coordinate axis touch two columns only
            // (Pinocchio's RX/RY/RZ joints); other axes use Rodrigues.
            let p = &placement.rot;
            let rot = match axis_id {
                AxisId::Other => p * spatial::axis_angle(axis, q),
                id => {
                    let (s, c) = q.sin_cos();
                    let (a, b) = match id {
                        AxisId::X => (1, 2),
                        AxisId::Y => (2, 0),
                        _ => (0, 1),
                    };
                    let (pa, pb) = (p.column(a), p.column(b));
                    let mut rot = *p;
                    rot.set_column(a, &(pa * c + pb * s));
                    rot.set_column(b, &(pb * c - pa * s));
                    rot
                }
            };
            Se3 {
                rot,
                trans: placement.trans,
            }
        }
        JointKind::Prismatic => Se3 {
            rot: placement.rot,
            trans: placement.trans + placement.rot * (axis * q),
        },
    }
}

/// Kinetic and potential energy `(½ q̇ᵀ M q̇, −Σ mᵢ g·cᵢ)` (potential zero at
/// the world origin), the quantity of the energy-balance test dE/dt = q̇ᵀτ.
/// Uses [`crba`] (writes `mass_matrix`) and [`forward_kinematics`].
pub fn energy(model: &Model, data: &mut Data, q: &[f64], qd: &[f64]) -> (f64, f64) {
    crba(model, data, q);
    let mut kinetic = 0.0;
    for i in 0..model.dof() {
        for j in 0..model.dof() {
            kinetic += 0.5 * qd[i] * data.mass_matrix[(i, j)] * qd[j];
        }
    }
    forward_kinematics(model, data, q);
    let mut potential = 0.0;
    for (i, b) in model.bodies.iter().enumerate() {
        let c = data.o_m_i[i].transform_point(&b.com);
        potential -= b.mass * model.gravity.dot(&c);
    }
    (kinetic, potential)
}

/// A moving joint as the algorithms read it: compact, and with the
/// placement already converted to a rotation matrix (done once in
/// [`Data::new`]).
#[derive(Clone, Copy, Debug)]
pub struct JointCache {
    pub parent: Option<usize>,
    pub kind: JointKind,
    pub axis: Vector3<f64>,
    /// `axis` recognised as a coordinate axis, for a cheaper transform.
    pub axis_id: AxisId,
    pub placement: Se3,
}

/// A joint axis that is exactly +x, +y or +z, or any other unit vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisId {
    X,
    Y,
    Z,
    Other,
}

impl AxisId {
    pub fn of(axis: &Vector3<f64>) -> Self {
        match (axis.x, axis.y, axis.z) {
            (1.0, 0.0, 0.0) => AxisId::X,
            (0.0, 1.0, 0.0) => AxisId::Y,
            (0.0, 0.0, 1.0) => AxisId::Z,
            _ => AxisId::Other,
        }
    }
}

impl JointCache {
    /// The constants of `joint` that the algorithms read every call.
    pub fn of(joint: &crate::model::Joint) -> Self {
        Self {
            parent: joint.parent,
            kind: joint.kind,
            axis: joint.axis,
            axis_id: AxisId::of(&joint.axis),
            placement: Se3::from_isometry(&joint.placement),
        }
    }

    /// `placement · joint(q)`.
    #[inline(always)]
    pub fn transform(&self, q: f64) -> Se3 {
        joint_transform(&self.placement, self.kind, self.axis_id, &self.axis, q)
    }

    /// Motion subspace `S`.
    #[inline(always)]
    pub fn s(&self) -> Motion {
        subspace(self.kind, &self.axis)
    }

    /// `Sᵀ f` (one component of `f` for a coordinate axis).
    #[inline(always)]
    pub fn s_dot(&self, f: &Force) -> f64 {
        match (self.kind, self.axis_id) {
            (JointKind::Revolute, AxisId::X) => f.ang.x,
            (JointKind::Revolute, AxisId::Y) => f.ang.y,
            (JointKind::Revolute, AxisId::Z) => f.ang.z,
            (kind, _) => subspace_dot(kind, &self.axis, f),
        }
    }

    /// `Y S` for an origin-form inertia `Y` in the joint frame: for a
    /// revolute joint `[−h × a; I_o a]` (a column of `I_o` and no product
    /// for a coordinate axis), for a prismatic one `[m a; h × a]`.
    #[inline(always)]
    pub fn inertia_s(&self, y: &SpatialInertia) -> Force {
        let (h, i) = (&y.h, &y.i_o);
        match (self.kind, self.axis_id) {
            (JointKind::Revolute, AxisId::X) => Force {
                lin: Vector3::new(0.0, -h.z, h.y),
                ang: i.column(0).into_owned(),
            },
            (JointKind::Revolute, AxisId::Y) => Force {
                lin: Vector3::new(h.z, 0.0, -h.x),
                ang: i.column(1).into_owned(),
            },
            (JointKind::Revolute, AxisId::Z) => Force {
                lin: Vector3::new(-h.y, h.x, 0.0),
                ang: i.column(2).into_owned(),
            },
            _ => y.mul(&self.s()),
        }
    }

    /// The joint axis in world coordinates, `R a`, for the joint's world
    /// pose `o` (a column of `R` for a coordinate axis).
    #[inline(always)]
    pub fn world_axis(&self, o: &Se3) -> Vector3<f64> {
        match self.axis_id {
            AxisId::X => o.rot.column(0).into_owned(),
            AxisId::Y => o.rot.column(1).into_owned(),
            AxisId::Z => o.rot.column(2).into_owned(),
            AxisId::Other => o.rot * self.axis,
        }
    }

    /// Motion subspace in world coordinates at the world origin,
    /// `X_o S` (Featherstone (2.24)): `[p × a; a]` for a revolute joint with
    /// world axis `a` through `p`, `[a; 0]` for a prismatic one. This is the
    /// joint's column of the world-frame joint Jacobian (Pinocchio's
    /// `data.J` in the WORLD convention).
    #[inline(always)]
    pub fn world_s(&self, o: &Se3) -> Motion {
        let a = self.world_axis(o);
        match self.kind {
            JointKind::Revolute => Motion::new(o.trans.cross(&a), a),
            JointKind::Prismatic => Motion::new(a, Vector3::zeros()),
        }
    }
}

#[cfg(test)]
pub(crate) mod test_models {
    //! Small hand-built models for unit tests of this room.
    use crate::model::{Body, Frame, Joint, JointKind, JointLimits, Model, ModelBuilder};
    use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

    /// Craig's planar RR arm (l = 0.5 m, m = 1 kg slender bars, gravity −y).
    pub fn planar2r() -> Model {
        let mut b = ModelBuilder::new("test", "planar2r");
        let bar = Body {
            mass: 1.0,
            com: Vector3::new(0.25, 0.0, 0.0),
            inertia_com: Matrix3::from_diagonal(&Vector3::new(0.0, 1.0 / 48.0, 1.0 / 48.0)),
        };
        for (k, x) in [0.0, 0.5].into_iter().enumerate() {
            b.add_joint(
                Joint {
                    name: format!("joint{}", k + 1),
                    kind: JointKind::Revolute,
                    parent: k.checked_sub(1),
                    placement: Isometry3::translation(x, 0.0, 0.0),
                    axis: Vector3::z(),
                    limits: JointLimits::default(),
                    friction: Default::default(),
                },
                bar,
            );
        }
        b.add_frame(Frame {
            name: "tip".into(),
            parent: Some(1),
            placement: Isometry3::translation(0.5, 0.0, 0.0),
        });
        b.gravity = Some(Vector3::new(0.0, -9.81, 0.0));
        b.build().expect("valid test model")
    }

    /// A branched 3-D tree with revolute and prismatic joints about skew
    /// axes, for algorithm tests that chains would not exercise.
    pub fn tree() -> Model {
        /// Parent, kind, axis, placement translation and rpy.
        type JointSpec = (Option<usize>, JointKind, [f64; 3], [f64; 3], [f64; 3]);
        let mut b = ModelBuilder::new("test", "tree");
        let specs: [JointSpec; 6] = [
            (
                None,
                JointKind::Revolute,
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 0.3],
                [0.1, 0.0, 0.0],
            ),
            (
                Some(0),
                JointKind::Revolute,
                [0.0, 1.0, 0.0],
                [0.1, 0.0, 0.2],
                [0.0, 0.3, 0.2],
            ),
            (
                Some(1),
                JointKind::Prismatic,
                [0.6, 0.0, 0.8],
                [0.4, 0.1, 0.0],
                [-0.2, 0.1, 0.5],
            ),
            (
                Some(2),
                JointKind::Revolute,
                [1.0, 0.0, 0.0],
                [0.0, 0.2, 0.1],
                [0.4, -0.3, 0.0],
            ),
            (
                Some(1),
                JointKind::Revolute,
                [0.0, 0.6, 0.8],
                [0.0, -0.3, 0.1],
                [0.3, 0.3, -0.3],
            ),
            (
                Some(4),
                JointKind::Prismatic,
                [0.0, 0.0, 1.0],
                [0.2, 0.0, 0.0],
                [0.0, 0.1, 0.2],
            ),
        ];
        for (k, (parent, kind, axis, xyz, rpy)) in specs.into_iter().enumerate() {
            let m = 1.0 + k as f64 * 0.3;
            b.add_joint(
                Joint {
                    name: format!("j{k}"),
                    kind,
                    parent,
                    placement: Isometry3::from_parts(
                        Translation3::new(xyz[0], xyz[1], xyz[2]),
                        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                    ),
                    axis: Vector3::from(axis).normalize(),
                    limits: JointLimits::default(),
                    friction: Default::default(),
                },
                Body {
                    mass: m,
                    com: Vector3::new(0.05 * k as f64, -0.02, 0.1),
                    inertia_com: Matrix3::new(
                        0.02, 0.001, 0.0, 0.001, 0.03, 0.002, 0.0, 0.002, 0.025,
                    ) * m,
                },
            );
        }
        b.add_frame(Frame {
            name: "ee".into(),
            parent: Some(3),
            placement: Isometry3::translation(0.1, 0.05, 0.2),
        });
        b.ee_frame = Some("ee".into());
        b.build().expect("valid test model")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_data_tells_the_workspace_of_another_model() {
        let tree = test_models::tree();
        let data = Data::new(&tree);
        assert_eq!(check_data(&tree, &data), Ok(()));
        assert_eq!(check_data(&tree.clone(), &data), Ok(()));
        // Gravity is read from the model at every call, not cached.
        let moon = tree.clone().with_gravity(Vector3::new(0.0, 0.0, -1.62));
        assert_eq!(check_data(&moon, &data), Ok(()));
        // The controller's mass-scaled model vs the plant's.
        let scaled = tree.clone().with_scaled_masses(1.2);
        assert_eq!(check_data(&scaled, &data), Err(DataMismatch::Model));
        let mut moved = tree.clone();
        moved.frames[0].placement.translation.vector.x += 1e-9;
        assert_eq!(check_data(&moved, &data), Err(DataMismatch::Model));
        let planar = test_models::planar2r();
        assert_eq!(
            check_data(&planar, &data),
            Err(DataMismatch::Dof { dof: 2, data: 6 })
        );
        assert_eq!(
            check_data(&scaled, &Data::new(&scaled)),
            Ok(()),
            "a workspace of its own fits"
        );
    }

    #[test]
    #[cfg(debug_assertions)]
    #[should_panic(expected = "Data of another model")]
    fn algorithms_assert_their_workspace_in_debug_builds() {
        let tree = test_models::tree();
        let mut data = Data::new(&tree);
        let scaled = tree.clone().with_scaled_masses(1.2);
        let z = vec![0.0; tree.dof()];
        aba(&scaled, &mut data, &z, &z, &z);
    }
}
