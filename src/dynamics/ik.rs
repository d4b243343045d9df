//! Inverse kinematics: numerical damped least squares for any model
//! (Siciliano et al. §3.7, (3.62); Wampler/Nakamura), and the closed-form
//! planar 2R solution (Craig §4.4) as a check.

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SMatrix, SVector, Vector3, Vector6};

use super::Data;
use super::kinematics::{ReferenceFrame, frame_jacobian};
use super::opspace::OpSpaceBlock;
use super::spatial::Se3;
use crate::model::Model;

/// Settings of [`ik_dls`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// Task rows: [`OpSpaceBlock::Full`] matches position and orientation,
    /// the linear blocks position only.
    pub block: OpSpaceBlock,
    pub max_iterations: usize,
    /// Position tolerance [m].
    pub position_tolerance: f64,
    /// Orientation tolerance [rad] (angle of the rotation error).
    pub orientation_tolerance: f64,
    /// DLS damping λ in `Δq = Jᵀ (J Jᵀ + λ² 1)⁻¹ e`.
    pub damping: f64,
    /// Largest joint step per iteration [rad or m], keeps far starts stable.
    pub max_step: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            block: OpSpaceBlock::Full,
            max_iterations: 100,
            position_tolerance: 1e-9,
            orientation_tolerance: 1e-9,
            damping: 1e-3,
            max_step: 0.5,
        }
    }
}

/// Outcome of [`ik_dls`]; the joint vector is updated in place either way.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkResult {
    pub converged: bool,
    pub iterations: usize,
    pub position_error: f64,
    pub orientation_error: f64,
}

/// Pose error `[p_t − p; log(R_t Rᵀ)]` in world axes.
pub fn pose_error(target: &Se3, current: &Se3) -> Vector6<f64> {
    let dp = target.trans - current.trans;
    let dr = rotation_log(&(target.rot * current.rot.transpose()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Rotation vector `θ a = log(R)^∨` (Siciliano et al. (2.22)–(2.23)),
/// accurate to machine precision near the identity, where the `acos` form
/// loses half the digits: `θ = atan2(|v|, (tr R − 1)/2)` with
/// `v = (R − Rᵀ)^∨ / 2 = sin θ · a`.
pub fn rotation_log(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let s = v.norm();
    let c = 0.5 * (r.trace() - 1.0);
    if c < 0.0 && s < 1e-6 {
        // Near θ = π the antisymmetric part vanishes: use the symmetric one.
        return Rotation3::from_matrix_unchecked(*r).scaled_axis();
    }
    let theta = s.atan2(c);
    if s < 1e-300 { v } else { v * (theta / s) }
}

/// Damped-least-squares IK of `frame` towards `target`, starting from and
/// updating `q`. Allocation-free (uses `data.jacobian`), so a controller may
/// call it every tick warm-started from the previous solution.
pub fn ik_dls(
    model: &Model,
    data: &mut Data,
    frame: usize,
    target: &Se3,
    q: &mut [f64],
    opts: &IkOptions,
) -> IkResult {
    let mut result = IkResult {
        converged: false,
        iterations: 0,
        position_error: f64::INFINITY,
        orientation_error: f64::INFINITY,
    };
    for it in 0..=opts.max_iterations {
        frame_jacobian(model, data, q, frame, ReferenceFrame::LocalWorldAligned);
        let e = pose_error(target, &data.o_m_f[frame]);
        let k = opts.block.dim();
        result.iterations = it;
        result.position_error = e.fixed_rows::<3>(0).rows(0, k.min(3)).norm();
        result.orientation_error = if k == 6 {
            e.fixed_rows::<3>(3).norm()
        } else {
            0.0
        };
        if result.position_error <= opts.position_tolerance
            && result.orientation_error <= opts.orientation_tolerance
        {
            result.converged = true;
            break;
        }
        if it == opts.max_iterations {
            break;
        }
        if !dls_solve(
            &data.jacobian,
            opts.block.dim(),
            &e,
            opts.damping,
            &mut data.tmp,
        ) {
            break;
        }
        let largest = data.tmp.amax();
        let scale = if largest > opts.max_step {
            opts.max_step / largest
        } else {
            1.0
        };
        for (qi, d) in q.iter_mut().zip(data.tmp.iter()) {
            *qi += scale * d;
        }
    }
    result
}

/// Damped least squares `out = Jᵀ (J Jᵀ + λ² 1)⁻¹ x` on the first `k`
/// rows (the damped pseudo-inverse of [`ik_dls`]; `λ = 0` is the right
/// pseudo-inverse, `J⁻¹` for square `J`). `false` (and `out` untouched)
/// when the k×k system is not positive definite.
pub fn dls_solve(
    j: &DMatrix<f64>,
    k: usize,
    x: &Vector6<f64>,
    damping: f64,
    out: &mut DVector<f64>,
) -> bool {
    fn go<const K: usize>(
        j: &DMatrix<f64>,
        x: &Vector6<f64>,
        damping: f64,
        out: &mut DVector<f64>,
    ) -> bool {
        let n = j.ncols();
        let mut a = SMatrix::<f64, K, K>::zeros();
        for r in 0..K {
            for s in r..K {
                let mut acc = 0.0;
                for c in 0..n {
                    acc += j[(r, c)] * j[(s, c)];
                }
                a[(r, s)] = acc;
                a[(s, r)] = acc;
            }
            a[(r, r)] += damping * damping;
        }
        let b = SVector::<f64, K>::from_fn(|r, _| x[r]);
        let Some(y) = a.cholesky().map(|c| c.solve(&b)) else {
            return false;
        };
        if !y.iter().all(|v| v.is_finite()) {
            return false;
        }
        for c in 0..n {
            let mut acc = 0.0;
            for r in 0..K {
                acc += j[(r, c)] * y[r];
            }
            out[c] = acc;
        }
        true
    }
    match k {
        2 => go::<2>(j, x, damping, out),
        3 => go::<3>(j, x, damping, out),
        6 => go::<6>(j, x, damping, out),
        _ => false,
    }
}

/// Both closed-form solutions `[elbow_up, elbow_down]` (`q₂ ≥ 0` first) of a
/// planar 2R arm with link lengths `l1`, `l2` reaching `(x, y)`
/// (Craig (4.8)–(4.14)): `c₂ = (x² + y² − l₁² − l₂²) / (2 l₁ l₂)`,
/// `q₂ = atan2(±√(1 − c₂²), c₂)`, `q₁ = atan2(y, x) − atan2(l₂ s₂, l₁ + l₂ c₂)`.
/// `None` when the point is out of reach.
pub fn planar_2r_ik(l1: f64, l2: f64, x: f64, y: f64) -> Option<[[f64; 2]; 2]> {
    let c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
    if !(-1.0..=1.0).contains(&c2) {
        return None;
    }
    let s = (1.0 - c2 * c2).sqrt();
    let sol = |s2: f64| {
        let q2 = s2.atan2(c2);
        let q1 = y.atan2(x) - (l2 * s2).atan2(l1 + l2 * c2);
        [q1, q2]
    };
    Some([sol(s), sol(-s)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{forward_kinematics, test_models};

    #[test]
    fn closed_form_2r_reaches_the_point_with_both_elbows() {
        let m = test_models::planar2r();
        let mut d = Data::new(&m);
        let sols = planar_2r_ik(0.5, 0.5, 0.3, 0.55).unwrap();
        assert!(sols[0][1] > 0.0 && sols[1][1] < 0.0);
        for q in sols {
            forward_kinematics(&m, &mut d, &q);
            let p = d.o_m_f[m.ee_frame].trans;
            assert!((p - Vector3::new(0.3, 0.55, 0.0)).norm() < 1e-14);
        }
        assert!(planar_2r_ik(0.5, 0.5, 1.2, 0.0).is_none());
    }

    #[test]
    fn dls_matches_closed_form_on_the_planar_arm() {
        let m = test_models::planar2r();
        let mut d = Data::new(&m);
        let target = Se3 {
            rot: Matrix3::identity(),
            trans: Vector3::new(0.3, 0.55, 0.0),
        };
        let mut q = [0.2, 0.4];
        let opts = IkOptions {
            block: OpSpaceBlock::PlanarXY,
            ..Default::default()
        };
        let r = ik_dls(&m, &mut d, m.ee_frame, &target, &mut q, &opts);
        assert!(r.converged, "{r:?}");
        let sols = planar_2r_ik(0.5, 0.5, 0.3, 0.55).unwrap();
        assert!((q[0] - sols[0][0]).abs() < 1e-8 && (q[1] - sols[0][1]).abs() < 1e-8);
    }

    #[test]
    fn rotation_log_is_exact_near_identity_and_pi() {
        for (axis, angle) in [
            (Vector3::x(), 1e-9),
            (Vector3::new(1.0, 2.0, 2.0) / 3.0, 1.3),
            (Vector3::y(), std::f64::consts::PI - 2.6e-6),
        ] {
            let r = super::super::spatial::axis_angle(&axis, angle);
            let w = rotation_log(&r);
            assert!(
                (w - axis * angle).norm() < 1e-12 * angle.max(1.0),
                "{w} vs {}",
                axis * angle
            );
        }
    }

    #[test]
    fn dls_full_pose_on_a_tree() {
        let m = test_models::tree();
        let mut d = Data::new(&m);
        let q_goal: Vec<f64> = (0..m.dof()).map(|i| 0.3 - 0.1 * i as f64).collect();
        forward_kinematics(&m, &mut d, &q_goal);
        let target = d.o_m_f[m.ee_frame];
        let mut q: Vec<f64> = q_goal.iter().map(|v| v + 0.1).collect();
        let r = ik_dls(
            &m,
            &mut d,
            m.ee_frame,
            &target,
            &mut q,
            &IkOptions::default(),
        );
        assert!(r.converged, "{r:?}");
    }
}
