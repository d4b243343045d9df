//! Forward kinematics, frame Jacobians and the classical acceleration bias
//! `J̇ q̇` (Featherstone ch. 4; Siciliano et al. §3.1).

use nalgebra::{Vector3, Vector6};

use super::spatial::{Motion, Se3};
use super::{Data, JointKind};
use crate::model::Model;

/// Axes in which a frame Jacobian is expressed (always at the frame origin).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// World-aligned axes at the frame origin (Pinocchio's
    /// `LOCAL_WORLD_ALIGNED`): `[v; ω] = J q̇` in world coordinates.
    LocalWorldAligned,
    /// The frame's own axes.
    Local,
}

/// Joint and frame placements at `q`: fills `li_m_i`, `o_m_i` and `o_m_f`
/// (`X_world_k = X_world_parent · placement_k · joint_k(q_k)`).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) {
    super::debug_check_data(model, data);
    joint_kinematics(data, q);
    for k in 0..data.frames.len() {
        frame_world_placement(data, k);
    }
}

/// `li_m_i` and the joints' world poses at `q`.
#[inline]
pub(crate) fn joint_kinematics(data: &mut Data, q: &[f64]) {
    let n = data.joints.len();
    assert_eq!(
        q.len(),
        n,
        "q has {} entries, the model has {n} joints",
        q.len()
    );
    for ((m, joint), &qi) in data.li_m_i.iter_mut().zip(&data.joints).zip(q) {
        *m = joint.transform(qi);
    }
    joint_world_placements(data);
}

/// Joint placements at `q`, plus what the world-frame algorithms share:
/// every joint's world motion subspace `o_s` and every body's world inertia
/// `o_inertia` (one kinematics pass for CRBA, the Jacobian, `g`, `C q̇` and
/// `J̇ q̇`).
#[inline]
pub(crate) fn world_kinematics(model: &Model, data: &mut Data, q: &[f64]) {
    joint_kinematics(data, q);
    world_terms_from_placements(model, data);
}

/// `o_s` and `o_inertia` from the current joint placements `o_m_i`.
#[inline]
pub(crate) fn world_terms_from_placements(model: &Model, data: &mut Data) {
    for i in 0..data.joints.len() {
        let o = &data.o_m_i[i];
        data.o_s[i] = data.joints[i].world_s(o);
        data.o_inertia[i] = o.act_body_origin(&model.bodies[i]);
    }
}

/// World poses of the joints only, from the current `li_m_i`.
#[inline]
pub(crate) fn joint_world_placements(data: &mut Data) {
    for i in 0..data.joints.len() {
        let li = data.li_m_i[i];
        data.o_m_i[i] = match data.joints[i].parent {
            Some(p) => data.o_m_i[p].compose(&li),
            None => li,
        };
    }
}

/// World pose of one frame from the current joint poses.
#[inline]
pub(crate) fn frame_world_placement(data: &mut Data, k: usize) {
    let (parent, placement) = data.frames[k];
    data.o_m_f[k] = match parent {
        Some(p) => data.o_m_i[p].compose(&placement),
        None => placement,
    };
}

/// Joint poses and the pose of one frame at `q` (what the per-frame
/// algorithms need; cheaper than [`forward_kinematics`] on models with
/// many frames). Other frames' poses in `data.o_m_f` are left stale.
#[inline]
pub(crate) fn kinematics_to_frame(data: &mut Data, q: &[f64], frame: usize) {
    joint_kinematics(data, q);
    frame_world_placement(data, frame);
}

/// World pose of `frame` as computed by the last [`forward_kinematics`].
pub fn frame_pose(data: &Data, frame: usize) -> Se3 {
    data.o_m_f[frame]
}

/// Frame Jacobian (6×n, linear rows first) at the origin of `frame`, written
/// to `data.jacobian`; also updates the joint poses and the pose of `frame`
/// (not of the other frames). Column k of a
/// revolute ancestor is `[a_k × (p_f − p_k); a_k]`, of a prismatic one
/// `[a_k; 0]` (Siciliano et al. (3.30)); non-ancestors give zero columns.
pub fn frame_jacobian(model: &Model, data: &mut Data, q: &[f64], frame: usize, rf: ReferenceFrame) {
    super::debug_check_data(model, data);
    kinematics_to_frame(data, q, frame);
    jacobian_from_placements(data, frame, rf);
}

/// [`frame_jacobian`] from the current world placements.
pub(crate) fn jacobian_from_placements(data: &mut Data, frame: usize, rf: ReferenceFrame) {
    data.jacobian.fill(0.0);
    let of = data.o_m_f[frame];
    let mut next = data.frames[frame].0;
    while let Some(k) = next {
        let jc = &data.joints[k];
        let ok = &data.o_m_i[k];
        let a = jc.world_axis(ok);
        let (lin, ang) = match jc.kind {
            JointKind::Revolute => (a.cross(&(of.trans - ok.trans)), a),
            JointKind::Prismatic => (a, Vector3::zeros()),
        };
        let (lin, ang) = match rf {
            ReferenceFrame::LocalWorldAligned => (lin, ang),
            ReferenceFrame::Local => (of.rot.tr_mul(&lin), of.rot.tr_mul(&ang)),
        };
        let mut col = data.jacobian.column_mut(k);
        col.fixed_rows_mut::<3>(0).copy_from(&lin);
        col.fixed_rows_mut::<3>(3).copy_from(&ang);
        next = jc.parent;
    }
}

/// Classical acceleration `[p̈; ω̇]` of the origin of `frame` in world axes at
/// joint accelerations `qdd` (without gravity); with `qdd = 0` this is the
/// Jacobian bias `J̇ q̇` (Siciliano et al. (3.98)). Updates the joint
/// placements, the pose of `frame`, `data.o_s` and the world-frame
/// velocities and accelerations `data.ov`, `data.oa`.
pub fn frame_classical_acceleration(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: Option<&[f64]>,
    frame: usize,
) -> Vector6<f64> {
    super::debug_check_data(model, data);
    kinematics_to_frame(data, q, frame);
    for i in 0..model.dof() {
        data.o_s[i] = data.joints[i].world_s(&data.o_m_i[i]);
    }
    world_motion_pass(data, qd, qdd);
    frame_classical_from_world(data, frame)
}

/// World-frame velocities and accelerations (no gravity) from the current
/// `o_s`: `vᵢ = v_λ + Sᵢ q̇ᵢ`, `aᵢ = a_λ + v_λ × Sᵢ q̇ᵢ + Sᵢ q̈ᵢ`
/// (Featherstone (2.40), `Ṡᵢ = vᵢ × Sᵢ` for an axis fixed in the body).
#[inline]
pub(crate) fn world_motion_pass(data: &mut Data, qd: &[f64], qdd: Option<&[f64]>) {
    let n = data.joints.len();
    assert!(
        qd.len() == n && qdd.is_none_or(|v| v.len() == n),
        "state size does not match the model ({n} joints)"
    );
    for i in 0..n {
        let s = data.o_s[i];
        let vj = s * qd[i];
        let (mut v, mut a) = (vj, Motion::ZERO);
        if let Some(p) = data.joints[i].parent {
            let vp = data.ov[p];
            v = vp + vj;
            a = data.oa[p] + vp.cross(&vj);
        }
        if let Some(qdd) = qdd {
            a = a + s * qdd[i];
        }
        data.ov[i] = v;
        data.oa[i] = a;
    }
}

/// The classical acceleration of `frame`'s origin `r` from the world-frame
/// spatial velocity `[v_O; ω]` and acceleration `[a_O; α]` of its body
/// (reference point: the world origin): `r̈ = a_O + α × r + ω × (v_O + ω × r)`,
/// `ω̇ = α` (Featherstone (2.40)); needs `o_m_f[frame]`, `ov` and `oa`.
#[inline]
pub(crate) fn frame_classical_from_world(data: &Data, frame: usize) -> Vector6<f64> {
    let Some(p) = data.frames[frame].0 else {
        return Vector6::zeros();
    };
    let (v, a) = (&data.ov[p], &data.oa[p]);
    let r = data.o_m_f[frame].trans;
    let vr = v.lin + v.ang.cross(&r);
    let lin = a.lin + a.ang.cross(&r) + v.ang.cross(&vr);
    Vector6::new(lin.x, lin.y, lin.z, a.ang.x, a.ang.y, a.ang.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::test_models;

    #[test]
    fn planar_fk_matches_closed_form() {
        let m = test_models::planar2r();
        let mut d = Data::new(&m);
        let q = [0.3, -0.8];
        forward_kinematics(&m, &mut d, &q);
        let tip = frame_pose(&d, m.ee_frame).trans;
        let x = 0.5 * q[0].cos() + 0.5 * (q[0] + q[1]).cos();
        let y = 0.5 * q[0].sin() + 0.5 * (q[0] + q[1]).sin();
        assert!((tip - Vector3::new(x, y, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn jacobian_is_fk_derivative_on_a_tree() {
        let m = test_models::tree();
        let mut d = Data::new(&m);
        let q: Vec<f64> = (0..m.dof()).map(|i| 0.3 * i as f64 - 0.4).collect();
        frame_jacobian(
            &m,
            &mut d,
            &q,
            m.ee_frame,
            ReferenceFrame::LocalWorldAligned,
        );
        let j = d.jacobian.clone();
        let r0 = d.o_m_f[m.ee_frame].rot;
        let h = 1e-6;
        for k in 0..m.dof() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += h;
            qm[k] -= h;
            forward_kinematics(&m, &mut d, &qp);
            let fp = d.o_m_f[m.ee_frame];
            forward_kinematics(&m, &mut d, &qm);
            let fm = d.o_m_f[m.ee_frame];
            let dp = (fp.trans - fm.trans) / (2.0 * h);
            let dr = (fp.rot - fm.rot) / (2.0 * h) * r0.transpose();
            let w = Vector3::new(dr[(2, 1)], dr[(0, 2)], dr[(1, 0)]);
            for r in 0..3 {
                assert!((j[(r, k)] - dp[r]).abs() < 1e-8, "lin {r},{k}");
                assert!((j[(r + 3, k)] - w[r]).abs() < 1e-7, "ang {r},{k}");
            }
        }
        // local = rotated world-aligned
        frame_jacobian(&m, &mut d, &q, m.ee_frame, ReferenceFrame::Local);
        let rot = d.o_m_f[m.ee_frame].rot;
        for k in 0..m.dof() {
            let lin = rot * d.jacobian.fixed_view::<3, 1>(0, k);
            assert!((lin - j.fixed_view::<3, 1>(0, k)).norm() < 1e-14);
        }
    }
}
