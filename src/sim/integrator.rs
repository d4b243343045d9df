//! Fixed-step integrators for `ẋ = (q̇, q̈(q, q̇))`: classic fourth-order
//! Runge–Kutta and semi-implicit (symplectic) Euler. The acceleration comes
//! from a closure (ABA plus whatever the plant adds), and all stage buffers
//! are preallocated in [`IntegratorWorkspace`], so a step never allocates.

use nalgebra::DVector;

/// Integration scheme of the plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classic RK4 (Butcher tableau 1/6, 1/3, 1/3, 1/6): four acceleration
    /// evaluations per step, local error O(h⁵).
    #[default]
    Rk4,
    /// `q̇ ← q̇ + h q̈(q, q̇)`, then `q ← q + h q̇` (the new velocity): one
    /// evaluation per step, first order but energy-stable.
    SemiImplicitEuler,
}

/// Stage buffers for one state size.
#[derive(Clone, Debug)]
pub struct IntegratorWorkspace {
    q: DVector<f64>,
    qd: DVector<f64>,
    kq: [DVector<f64>; 4],
    kv: [DVector<f64>; 4],
}

impl IntegratorWorkspace {
    pub fn new(n: usize) -> Self {
        let z = || DVector::zeros(n);
        Self {
            q: z(),
            qd: z(),
            kq: [z(), z(), z(), z()],
            kv: [z(), z(), z(), z()],
        }
    }
}

impl Integrator {
    /// Advances `(q, q̇)` by `h`. `accel(q, q̇, q̈_out)` evaluates the forward
    /// dynamics.
    pub fn step<F>(
        self,
        q: &mut [f64],
        qd: &mut [f64],
        h: f64,
        ws: &mut IntegratorWorkspace,
        mut accel: F,
    ) where
        F: FnMut(&[f64], &[f64], &mut [f64]),
    {
        let n = q.len();
        match self {
            Integrator::SemiImplicitEuler => {
                accel(q, qd, ws.kv[0].as_mut_slice());
                for i in 0..n {
                    qd[i] += h * ws.kv[0][i];
                    q[i] += h * qd[i];
                }
            }
            Integrator::Rk4 => {
                // Stage s evaluates at x + c_s h k_{s-1}, c = (0, ½, ½, 1).
                let c = [0.0, 0.5 * h, 0.5 * h, h];
                for s in 0..4 {
                    let IntegratorWorkspace {
                        q: qs,
                        qd: vs,
                        kq,
                        kv,
                    } = ws;
                    if s == 0 {
                        qs.as_mut_slice().copy_from_slice(q);
                        vs.as_mut_slice().copy_from_slice(qd);
                    } else {
                        for i in 0..n {
                            qs[i] = q[i] + c[s] * kq[s - 1][i];
                            vs[i] = qd[i] + c[s] * kv[s - 1][i];
                        }
                    }
                    kq[s].copy_from(vs);
                    accel(qs.as_slice(), vs.as_slice(), kv[s].as_mut_slice());
                }
                let w = h / 6.0;
                for i in 0..n {
                    q[i] += w * (ws.kq[0][i] + 2.0 * ws.kq[1][i] + 2.0 * ws.kq[2][i] + ws.kq[3][i]);
                    qd[i] +=
                        w * (ws.kv[0][i] + 2.0 * ws.kv[1][i] + 2.0 * ws.kv[2][i] + ws.kv[3][i]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harmonic_oscillator_orders() {
        // q̈ = −q, exact q(t) = cos t.
        for (scheme, tol) in [
            (Integrator::Rk4, 1e-9),
            (Integrator::SemiImplicitEuler, 1e-2),
        ] {
            let mut q = [1.0];
            let mut qd = [0.0];
            let mut ws = IntegratorWorkspace::new(1);
            let h = 1e-3;
            for _ in 0..1000 {
                scheme.step(&mut q, &mut qd, h, &mut ws, |q, _, a| a[0] = -q[0]);
            }
            assert!((q[0] - 1f64.cos()).abs() < tol, "{scheme:?}: {}", q[0]);
        }
    }
}
