//! Small allocation-free linear algebra on the leading `k` rows of the
//! 6×n frame Jacobian (`k` = 2, 3 or 6), with fixed-size stack matrices.

use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector6};

/// Manipulability-dependent damping `λ = λ₀ (1 − w/w₀)²` for `w < w₀`,
/// zero otherwise (variable damping in the spirit of Nakamura & Hanafusa,
/// ASME J. Dyn. Syst. Meas. Control 108, 1986): exact inverses away from
/// singularities, damped least squares near them, continuous in `w`.
pub(crate) fn variable_damping(w: f64, w0: f64, lambda0: f64) -> f64 {
    if w >= w0 || w0 <= 0.0 || w0.is_nan() {
        0.0
    } else {
        let r = 1.0 - (w / w0).max(0.0);
        lambda0 * r * r
    }
}

/// `J v` on the first `k` rows (entries `k..6` zero).
pub(crate) fn jac_mul(j: &DMatrix<f64>, k: usize, v: &[f64]) -> Vector6<f64> {
    let mut out = Vector6::zeros();
    for r in 0..k {
        let mut acc = 0.0;
        for (c, vc) in v.iter().enumerate() {
            acc += j[(r, c)] * vc;
        }
        out[r] = acc;
    }
    out
}

/// `out += Jᵀ f` on the first `k` rows.
pub(crate) fn add_jt_mul(j: &DMatrix<f64>, k: usize, f: &Vector6<f64>, out: &mut DVector<f64>) {
    for c in 0..j.ncols() {
        let mut acc = 0.0;
        for r in 0..k {
            acc += j[(r, c)] * f[r];
        }
        out[c] += acc;
    }
}

/// `out = M x + a + b` for the n×n `m` (all n-vectors).
pub(crate) fn mul_add2(
    m: &DMatrix<f64>,
    x: &DVector<f64>,
    a: &DVector<f64>,
    b: &DVector<f64>,
    out: &mut DVector<f64>,
) {
    let n = m.nrows();
    for r in 0..n {
        let mut acc = a[r] + b[r];
        for c in 0..n {
            acc += m[(r, c)] * x[c];
        }
        out[r] = acc;
    }
}

pub(crate) use crate::dynamics::ik::dls_solve;

/// `out = J⁻¹ x` for a square task (`k` rows, `k` joints) by LU with
/// partial pivoting; `false` when `J` is singular to working precision.
pub(crate) fn square_solve(
    j: &DMatrix<f64>,
    k: usize,
    x: &Vector6<f64>,
    out: &mut DVector<f64>,
) -> bool {
    macro_rules! go {
        ($k:literal) => {{
            let a = SMatrix::<f64, $k, $k>::from_fn(|r, c| j[(r, c)]);
            let b = SVector::<f64, $k>::from_fn(|r, _| x[r]);
            match a.lu().solve(&b) {
                Some(y) if y.iter().all(|v| v.is_finite()) => {
                    for r in 0..$k {
                        out[r] = y[r];
                    }
                    true
                }
                _ => false,
            }
        }};
    }
    if j.ncols() != k {
        return false;
    }
    match k {
        2 => go!(2),
        3 => go!(3),
        6 => go!(6),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dls_is_the_inverse_for_square_and_min_norm_for_wide() {
        let j = DMatrix::from_row_slice(
            6,
            2,
            &[2.0, 1.0, 0.5, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        let x = Vector6::new(1.0, -2.0, 0.0, 0.0, 0.0, 0.0);
        let mut a = DVector::zeros(2);
        let mut b = DVector::zeros(2);
        assert!(dls_solve(&j, 2, &x, 0.0, &mut a));
        assert!(square_solve(&j, 2, &x, &mut b));
        assert!((&a - &b).norm() < 1e-14);
        let back = jac_mul(&j, 2, a.as_slice());
        assert!((back - x).norm() < 1e-14);
        // wide (2 rows, 3 joints): J out = x and out = Jᵀ y lies in the row space
        let mut jw = DMatrix::zeros(6, 3);
        jw.row_mut(0).copy_from_slice(&[1.0, 0.5, -0.2]);
        jw.row_mut(1).copy_from_slice(&[0.0, 1.0, 0.7]);
        let mut w = DVector::zeros(3);
        assert!(dls_solve(&jw, 2, &x, 0.0, &mut w));
        assert!((jac_mul(&jw, 2, w.as_slice()) - x).norm() < 1e-14);
        let normal = jw.row(0).transpose().cross(&jw.row(1).transpose());
        assert!(normal.dot(&w).abs() < 1e-14);
        assert!(!square_solve(&jw, 2, &x, &mut w));
        assert_eq!(variable_damping(2.0, 1.0, 0.1), 0.0);
        assert!((variable_damping(0.0, 1.0, 0.1) - 0.1).abs() < 1e-16);
        assert!((variable_damping(0.5, 1.0, 0.1) - 0.025).abs() < 1e-16);
    }
}
