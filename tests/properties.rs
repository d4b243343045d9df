//! Property tests of the dynamics on the shipped robots (proptest):
//! M symmetric positive definite; RNEA ∘ ABA = id; J = ∂FK/∂q;
//! J̇q̇ = (∂J/∂q · q̇) q̇; energy balance dE/dt = q̇ᵀτ.

mod common;

use nalgebra::{DMatrix, DVector, Vector3};
use proptest::prelude::*;
use torqueloop::dynamics::{self, Data, ReferenceFrame};
use torqueloop::model::Model;

fn models() -> &'static [Model] {
    static MODELS: std::sync::OnceLock<Vec<Model>> = std::sync::OnceLock::new();
    MODELS.get_or_init(|| common::ROBOTS.iter().map(|r| common::robot(r)).collect())
}

/// (robot index, q, q̇, τ) with q inside the position limits (clipped to ±π).
fn state() -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>, Vec<f64>)> {
    (0..models().len()).prop_flat_map(|r| {
        let m = &models()[r];
        let n = m.dof();
        let q = m
            .joints
            .iter()
            .map(|j| j.limits.lower.max(-3.1)..j.limits.upper.min(3.1))
            .collect::<Vec<_>>();
        (
            Just(r),
            q,
            prop::collection::vec(-2.0..2.0f64, n),
            prop::collection::vec(-20.0..20.0f64, n),
        )
    })
}

fn rel_err(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).amax() / b.amax().max(1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn mass_matrix_is_symmetric_positive_definite((r, q, _qd, _tau) in state()) {
        let m = &models()[r];
        let mut d = Data::new(m);
        let mm = dynamics::crba(m, &mut d, &q).clone();
        prop_assert!((&mm - mm.transpose()).amax() <= 1e-14 * mm.amax());
        let eig = nalgebra::SymmetricEigen::new(mm).eigenvalues;
        prop_assert!(eig.min() > 0.0, "{}: eigenvalues {eig}", m.name);
    }

    #[test]
    fn rnea_inverts_aba((r, q, qd, tau) in state()) {
        let m = &models()[r];
        let mut d = Data::new(m);
        let qdd = dynamics::aba(m, &mut d, &q, &qd, &tau).clone();
        let back = dynamics::rnea(m, &mut d, &q, &qd, qdd.as_slice()).clone();
        prop_assert!(rel_err(&back, &DVector::from_vec(tau.clone())) < 1e-9, "{}: {back} vs {tau:?}", m.name);
    }

    #[test]
    fn jacobian_is_the_derivative_of_forward_kinematics((r, q, _qd, _tau) in state()) {
        let m = &models()[r];
        let mut d = Data::new(m);
        let f = m.ee_frame;
        dynamics::frame_jacobian(m, &mut d, &q, f, ReferenceFrame::LocalWorldAligned);
        let j = d.jacobian.clone();
        let r0 = d.o_m_f[f].rot;
        let h = 1e-6;
        let mut fd = DMatrix::zeros(6, m.dof());
        for k in 0..m.dof() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += h;
            qm[k] -= h;
            dynamics::forward_kinematics(m, &mut d, &qp);
            let p = d.o_m_f[f];
            dynamics::forward_kinematics(m, &mut d, &qm);
            let n = d.o_m_f[f];
            let dp = (p.trans - n.trans) / (2.0 * h);
            let w = (p.rot - n.rot) / (2.0 * h) * r0.transpose();
            let w = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            fd.fixed_view_mut::<3, 1>(0, k).copy_from(&dp);
            fd.fixed_view_mut::<3, 1>(3, k).copy_from(&w);
        }
        prop_assert!((&j - &fd).amax() < 1e-7, "{}: max diff {}", m.name, (&j - &fd).amax());
    }

    #[test]
    fn jdot_qd_is_the_derivative_of_j_along_qd((r, q, qd, _tau) in state()) {
        let m = &models()[r];
        let mut d = Data::new(m);
        let f = m.ee_frame;
        let jdqd = dynamics::frame_classical_acceleration(m, &mut d, &q, &qd, None, f);
        let h = 1e-6;
        let shifted = |s: f64| q.iter().zip(&qd).map(|(a, b)| a + s * b).collect::<Vec<_>>();
        dynamics::frame_jacobian(m, &mut d, &shifted(h), f, ReferenceFrame::LocalWorldAligned);
        let jp = d.jacobian.clone();
        dynamics::frame_jacobian(m, &mut d, &shifted(-h), f, ReferenceFrame::LocalWorldAligned);
        let jdot = (jp - &d.jacobian) / (2.0 * h);
        let fd = jdot * DVector::from_vec(qd.clone());
        let err = (0..6).map(|i| (fd[i] - jdqd[i]).abs()).fold(0.0, f64::max);
        prop_assert!(err < 1e-6 * jdqd.amax().max(1.0), "{}: {err}", m.name);
    }

    #[test]
    fn power_balance_de_dt_equals_qd_tau((r, q, qd, tau) in state()) {
        // Along the motion q̈ = ABA(q, q̇, τ): d(K + P)/dt = q̇ᵀ τ (no friction).
        let m = &models()[r];
        let mut d = Data::new(m);
        let qdd = dynamics::aba(m, &mut d, &q, &qd, &tau).clone();
        let h = 1e-6;
        let mut e = |s: f64| {
            let qs: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + s * b).collect();
            let vs: Vec<f64> = qd.iter().zip(qdd.iter()).map(|(a, b)| a + s * b).collect();
            let (k, p) = dynamics::energy(m, &mut d, &qs, &vs);
            k + p
        };
        let de = (e(h) - e(-h)) / (2.0 * h);
        let power: f64 = qd.iter().zip(&tau).map(|(a, b)| a * b).sum();
        prop_assert!((de - power).abs() < 1e-5 * power.abs().max(1.0), "{}: dE/dt {de} vs q̇ᵀτ {power}", m.name);
    }
}
