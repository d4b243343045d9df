//! Composite-rigid-body algorithm for the joint-space mass matrix
//! (Featherstone Table 6.2) and its sparse `LᵀDL` factorisation
//! (Featherstone §6.5, Tables 6.3–6.4), which gives `M⁻¹ b` without
//! allocating and exploits branch-induced sparsity of trees.

use nalgebra::{DMatrix, DVectorViewMut};

use super::kinematics::world_kinematics;
use super::{Data, JointCache};
use crate::model::Model;

/// Mass matrix `M(q)` (full, symmetric) into `data.mass_matrix`.
///
/// Featherstone Table 6.2 in local joint frames, as Pinocchio's `crba`
/// (`Convention::LOCAL`): composite inertias `Iᶜᵢ` in origin form in each
/// joint's frame, `Iᶜ_λ += X* Iᶜᵢ X⁻¹`, and each column walked to the root
/// as a force `F = Iᶜᵢ Sᵢ`, `F ← X* F`, `M_ji = Sⱼᵀ F`. The frames are the
/// axis-aligned joint frames of [`super::axis_frames`]: for revolute
/// joints about a coordinate axis behind a signed-permutation placement
/// (every joint of the shipped robots) `X` is a rotation about a coordinate
/// axis and a translation ([`FrameX::act_force`], [`FrameX::act_inertia`]),
/// `Iᶜ S` a column of the inertia and `Sᵀ F` one component.
///
/// [`FrameX::act_force`]: super::axis_frames::FrameX::act_force
/// [`FrameX::act_inertia`]: super::axis_frames::FrameX::act_inertia
pub fn crba<'a>(model: &Model, data: &'a mut Data, q: &[f64]) -> &'a DMatrix<f64> {
    super::debug_check_data(model, data);
    let n = model.dof();
    assert_eq!(
        q.len(),
        n,
        "q has {} entries, the model has {n} joints",
        q.len()
    );
    for (x, (fj, &qi)) in data.frame_x.iter_mut().zip(data.frame_joints.iter().zip(q)) {
        *x = fj.at(qi);
    }
    data.ycrb.copy_from_slice(&data.frame_inertias);
    if is_chain(&data.joints) {
        crba_chain(data);
        return &data.mass_matrix;
    }
    // Entries between joints on different branches stay structurally zero.
    data.mass_matrix.fill(0.0);
    for i in (0..n).rev() {
        let fj = &data.frame_joints[i];
        let y = data.ycrb[i];
        let mut f = fj.inertia_s(&y);
        data.mass_matrix[(i, i)] = fj.s_dot(&f);
        let mut j = i;
        while let Some(p) = data.joints[j].parent {
            f = data.frame_x[j].act_force(&f);
            j = p;
            let mji = data.frame_joints[j].s_dot(&f);
            data.mass_matrix[(j, i)] = mji;
            data.mass_matrix[(i, j)] = mji;
        }
        if let Some(p) = data.joints[i].parent {
            let moved = data.frame_x[i].act_inertia(&y);
            data.ycrb[p].add_assign(&moved);
        }
    }
    &data.mass_matrix
}

/// [`crba`] for a serial chain (the ancestors of `i` are `0..i`): every
/// entry of `M` is written, so nothing is zeroed first, and the last step
/// of each column forms only the base joint's component
/// ([`FrameX::act_force_s_dot`]).
///
/// [`FrameX::act_force_s_dot`]: super::axis_frames::FrameX::act_force_s_dot
fn crba_chain(data: &mut Data) {
    let n = data.joints.len();
    let (fx, fjs, ycrb) = (&data.frame_x, &data.frame_joints, &mut data.ycrb);
    let mm = data.mass_matrix.as_mut_slice();
    for i in (0..n).rev() {
        let y = ycrb[i];
        let mut f = fjs[i].inertia_s(&y);
        mm[i + i * n] = fjs[i].s_dot(&f);
        for j in (0..i).rev() {
            let mji = if j == 0 {
                fx[1].act_force_s_dot(&f, &fjs[0])
            } else {
                f = fx[j + 1].act_force(&f);
                fjs[j].s_dot(&f)
            };
            mm[j + i * n] = mji;
            mm[i + j * n] = mji;
        }
        if i > 0 {
            let moved = fx[i].act_inertia(&y);
            ycrb[i - 1].add_assign(&moved);
        }
    }
}

/// The mass matrix in world coordinates (Pinocchio's `crba` with
/// `Convention::WORLD`) from the current [`world_kinematics`]: with the
/// world motion subspaces `Sᵢ` and composites `Iᶜᵢ` about the world origin,
/// `M_ji = Sⱼᵀ Iᶜᵢ Sᵢ` for every ancestor `j` of `i`, and
/// `Iᶜ_λ(i) += Iᶜᵢ` is a plain sum: one 6-D dot product per entry, no
/// transform. Cheaper than [`crba`] when the world kinematics are needed
/// anyway (Jacobian, `g`, `C q̇`); leaves the composites in `data.o_ycrb`.
pub(crate) fn crba_from_kinematics(data: &mut Data) {
    let n = data.joints.len();
    data.o_ycrb.copy_from_slice(&data.o_inertia);
    data.mass_matrix.fill(0.0);
    for i in (0..n).rev() {
        let y = data.o_ycrb[i];
        let f = y.mul(&data.o_s[i]);
        data.mass_matrix[(i, i)] = data.o_s[i].dot(&f);
        let mut j = data.joints[i].parent;
        while let Some(jj) = j {
            let mji = data.o_s[jj].dot(&f);
            data.mass_matrix[(jj, i)] = mji;
            data.mass_matrix[(i, jj)] = mji;
            j = data.joints[jj].parent;
        }
        if let Some(p) = data.joints[i].parent {
            data.o_ycrb[p].add_assign(&y);
        }
    }
}

/// [`crba`] through [`world_kinematics`] and [`crba_from_kinematics`].
pub(crate) fn crba_world(model: &Model, data: &mut Data, q: &[f64]) {
    super::debug_check_data(model, data);
    assert_eq!(q.len(), model.dof(), "q does not match the model");
    world_kinematics(model, data, q);
    crba_from_kinematics(data);
}

/// Factorises `data.mass_matrix` as `M = Lᵀ D L` in place of
/// `data.mass_factor` (Featherstone Table 6.3, "LTDL"). Only ancestor pairs
/// are touched, so a tree's zero pattern is preserved. Returns `false` when a
/// pivot is not positive (M not positive definite).
pub fn factorize_mass_matrix(data: &mut Data) -> bool {
    let h = &mut data.mass_factor;
    h.copy_from(&data.mass_matrix);
    let n = h.nrows();
    if is_chain(&data.joints) {
        return factorize_chain(h.as_mut_slice(), n);
    }
    for k in (0..n).rev() {
        let hkk = h[(k, k)];
        // Written so that a NaN pivot fails too.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(hkk > 0.0) {
            return false;
        }
        let mut i = data.joints[k].parent;
        while let Some(ii) = i {
            let a = h[(k, ii)] / hkk;
            let mut j = Some(ii);
            while let Some(jj) = j {
                h[(ii, jj)] -= a * h[(k, jj)];
                j = data.joints[jj].parent;
            }
            h[(k, ii)] = a;
            i = data.joints[ii].parent;
        }
    }
    true
}

/// True when every joint's parent is the joint before it (a serial chain,
/// the common manipulator): then the ancestors of `k` are `0..k` and the
/// factorisation and solves run as dense triangular loops on the
/// column-major storage, in the same order of operations as the tree walk.
#[inline]
pub(crate) fn is_chain(joints: &[JointCache]) -> bool {
    joints
        .iter()
        .enumerate()
        .all(|(i, j)| j.parent == i.checked_sub(1))
}

/// [`factorize_mass_matrix`] for a chain; `h` is the n×n column-major copy
/// of `M` (entry `(r, c)` at `r + c n`).
fn factorize_chain(h: &mut [f64], n: usize) -> bool {
    for k in (0..n).rev() {
        let hkk = h[k + k * n];
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(hkk > 0.0) {
            return false;
        }
        for i in (0..k).rev() {
            let a = h[k + i * n] / hkk;
            for j in (0..=i).rev() {
                h[i + j * n] -= a * h[k + j * n];
            }
            h[k + i * n] = a;
        }
    }
    true
}

/// [`solve_factored`] for a chain (see [`factorize_chain`]).
fn solve_chain(h: &[f64], n: usize, x: &mut [f64]) {
    for i in (0..n).rev() {
        let xi = x[i];
        for j in (0..i).rev() {
            x[j] -= h[i + j * n] * xi;
        }
    }
    for i in 0..n {
        x[i] /= h[i + i * n];
    }
    for i in 0..n {
        let mut acc = x[i];
        for j in (0..i).rev() {
            acc -= h[i + j * n] * x[j];
        }
        x[i] = acc;
    }
}

/// Solves `M x = b` in place with the factor from
/// [`factorize_mass_matrix`] (Featherstone Table 6.4: `x = L⁻¹ D⁻¹ L⁻ᵀ b`).
pub fn solve_mass_matrix(data: &Data, x: DVectorViewMut<'_, f64>) {
    solve_factored(&data.mass_factor, &data.joints, x);
}

/// [`solve_mass_matrix`] on explicit parts, so callers can solve into
/// another field of [`Data`] while borrowing the factor.
pub(crate) fn solve_factored(
    h: &DMatrix<f64>,
    joints: &[JointCache],
    mut x: DVectorViewMut<'_, f64>,
) {
    let n = h.nrows();
    if is_chain(joints) {
        solve_chain(h.as_slice(), n, x.as_mut_slice());
        return;
    }
    for i in (0..n).rev() {
        let xi = x[i];
        let mut j = joints[i].parent;
        while let Some(jj) = j {
            x[jj] -= h[(i, jj)] * xi;
            j = joints[jj].parent;
        }
    }
    for i in 0..n {
        x[i] /= h[(i, i)];
    }
    for i in 0..n {
        let mut j = joints[i].parent;
        while let Some(jj) = j {
            x[i] -= h[(i, jj)] * x[jj];
            j = joints[jj].parent;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{rnea, test_models};

    #[test]
    fn crba_columns_are_rnea_differences_and_solve_inverts() {
        let m = test_models::tree();
        let mut d = Data::new(&m);
        let n = m.dof();
        let q: Vec<f64> = (0..n).map(|i| 0.5 - 0.2 * i as f64).collect();
        let qd = vec![0.0; n];
        let mm = crba(&m, &mut d, &q).clone();
        let g = rnea(&m, &mut d, &q, &qd, &vec![0.0; n]).clone();
        for k in 0..n {
            let mut e = vec![0.0; n];
            e[k] = 1.0;
            let col = rnea(&m, &mut d, &q, &qd, &e) - &g;
            assert!((col - mm.column(k)).norm() < 1e-12, "column {k}");
        }
        // joints 2,3 and 4,5 are on different branches
        assert_eq!(mm[(3, 5)], 0.0);
        d.mass_matrix.copy_from(&mm);
        assert!(factorize_mass_matrix(&mut d));
        let b = nalgebra::DVector::from_fn(n, |i, _| 1.0 + i as f64);
        let mut x = b.clone();
        solve_mass_matrix(&d, x.column_mut(0));
        assert!((&mm * x - b).norm() < 1e-12);
    }

    /// A branched tree mixing every case of the axis-aligned frames:
    /// signed-permutation placements, a placement with a rotation about the
    /// joint's own axis (`θ₀ = 0.7`), general placements and axes, a
    /// prismatic joint, and axis-aligned joints behind general ones.
    fn mixed_tree() -> Model {
        use crate::model::{Body, Joint, JointKind, JointLimits, ModelBuilder};
        use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
        use std::f64::consts::{FRAC_PI_2, PI};
        // (parent, kind, axis, xyz, rpy)
        type Spec = (Option<usize>, JointKind, [f64; 3], [f64; 3], [f64; 3]);
        let mut b = ModelBuilder::new("test", "mixed");
        #[rustfmt::skip]
        let specs: [Spec; 8] = [
            (None, JointKind::Revolute, [0.0, 0.0, 1.0], [0.0, 0.0, 0.3], [FRAC_PI_2, 0.0, 0.0]),
            (Some(0), JointKind::Revolute, [0.0, 1.0, 0.0], [0.1, -0.2, 0.05], [0.0, 0.7, FRAC_PI_2]),
            (Some(1), JointKind::Revolute, [1.0, 0.0, 0.0], [0.0, 0.2, 0.1], [0.1, 0.2, 0.3]),
            (Some(2), JointKind::Revolute, [0.0, 0.0, 1.0], [0.3, 0.0, 0.0], [-FRAC_PI_2, 0.0, PI]),
            (Some(1), JointKind::Prismatic, [1.0, 0.0, 0.0], [0.0, 0.1, 0.2], [FRAC_PI_2, 0.0, 0.0]),
            (Some(4), JointKind::Revolute, [1.0, 0.0, 0.0], [0.2, 0.0, 0.1], [0.0, FRAC_PI_2, 0.0]),
            (Some(5), JointKind::Revolute, [0.0, 0.0, -1.0], [0.0, 0.1, 0.0], [0.0, 0.0, -FRAC_PI_2]),
            (Some(6), JointKind::Revolute, [0.0, 1.0, 0.0], [0.05, 0.0, 0.1], [FRAC_PI_2, FRAC_PI_2, 0.0]),
        ];
        for (k, (parent, kind, axis, xyz, rpy)) in specs.into_iter().enumerate() {
            let m = 1.0 + k as f64 * 0.2;
            b.add_joint(
                Joint {
                    name: format!("j{k}"),
                    kind,
                    parent,
                    placement: Isometry3::from_parts(
                        Translation3::new(xyz[0], xyz[1], xyz[2]),
                        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                    ),
                    axis: Vector3::from(axis),
                    limits: JointLimits::default(),
                    friction: Default::default(),
                },
                Body {
                    mass: m,
                    com: Vector3::new(0.04 * k as f64, -0.03, 0.1),
                    inertia_com: Matrix3::new(
                        0.02, 0.001, 0.003, 0.001, 0.03, 0.002, 0.003, 0.002, 0.025,
                    ) * m,
                },
            );
        }
        b.build().expect("valid test model")
    }

    #[test]
    fn crba_in_axis_aligned_frames_matches_rnea_and_world_crba() {
        use crate::dynamics::axis_frames::FrameJoint;
        let m = mixed_tree();
        let mut d = Data::new(&m);
        let fast: Vec<bool> = d
            .frame_joints
            .iter()
            .map(|j| matches!(j, FrameJoint::Revolute { .. }))
            .collect();
        assert_eq!(
            fast,
            [true, true, false, true, false, true, false, true],
            "{:?}",
            d.frame_joints
        );
        if let FrameJoint::Revolute { offset, .. } = d.frame_joints[1] {
            assert!((offset - 0.7).abs() < 1e-15, "{offset}");
        }
        let n = m.dof();
        let qd = vec![0.0; n];
        for t in 0..5 {
            let q: Vec<f64> = (0..n)
                .map(|i| (1.3 * (t * n + i) as f64).sin() * 2.0)
                .collect();
            let mm = crba(&m, &mut d, &q).clone();
            let g = rnea(&m, &mut d, &q, &qd, &vec![0.0; n]).clone();
            for k in 0..n {
                let mut e = vec![0.0; n];
                e[k] = 1.0;
                let col = rnea(&m, &mut d, &q, &qd, &e) - &g;
                assert!((col - mm.column(k)).amax() < 1e-12, "column {k}");
            }
            crba_world(&m, &mut d, &q);
            assert!((&d.mass_matrix - &mm).amax() < 1e-12);
            // joints 3 and 5 are on different branches
            assert_eq!(mm[(3, 5)], 0.0);
        }
    }
}
