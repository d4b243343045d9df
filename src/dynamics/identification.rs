//! Least-squares identification of inertial parameters from sampled motion
//! (Atkeson, An & Hollerbach, IJRR 5(3), 1986; Gautier & Khalil, "Direct
//! calculation of minimum set of inertial parameters of serial robots",
//! IEEE TRA 6(3), 1990; Khalil & Dombre, *Modeling, Identification and
//! Control of Robots*, ch. 12).
//!
//! Every sample `(q, q̇, q̈, τ)` gives `n` equations `τ − τ_known =
//! Y(q, q̇, q̈)_est π_est`, where `Y_est` are the column blocks of the
//! estimated bodies of [`joint_torque_regressor`] and `τ_known` the torque
//! of the other bodies with the model's parameters (zero when every body is
//! estimated). Stacked over `N` samples, `W π = b` with `W` of `N n` rows.
//!
//! `W` is never stored: [`Identification::add`] folds each block of rows
//! into the upper-triangular `R` of a QR factorisation of `[W | b]`
//! (Householder QR of `[R; new rows]`, Golub & Van Loan §5.2; Lawson &
//! Hanson ch. 27, sequential accumulation), so memory is `O(p²)` however
//! long the log. [`Identification::solve`] then takes the SVD of the
//! `p × p` block `R_W = U Σ Vᵀ` (the singular values of `W`):
//!
//! * the **base parameters** are the identifiable combinations
//!   `β = V_rᵀ π` over the `r` singular values above
//!   `tol · σ_max` (the column space of `W`; combinations in the null space
//!   — parameters that do not move the joints, or only together — are not
//!   identifiable from any data set of this robot);
//! * `β̂ = Σ_r⁻¹ U_rᵀ (Qᵀ b)`, and `π̂ = V_r β̂` the minimum-norm parameter
//!   vector with those base values;
//! * the residual variance `σ² = ‖W π̂ − b‖² / (N n − r)` and the
//!   covariance `cov β̂ = σ² Σ_r⁻²` give each base parameter's standard
//!   deviation (Gauss–Markov, assuming white equation errors);
//! * the condition number `σ_max / σ_r` of the stacked regressor, the
//!   usual measure of how well the excitation separates the base
//!   parameters (Gautier & Khalil 1992).
//!
//! # Accelerations from a log
//!
//! A sampled loop holds `τ_k` over `[t_k, t_{k+1})`, so the acceleration
//! that `τ_k` produced is best seen at the interval's midpoint.
//! [`Identification::add_log`] therefore forms, for every interval, the
//! midpoint state `q_{k+½} = (q_k + q_{k+1})/2`, `q̇_{k+½} = (q̇_k + q̇_{k+1})/2`
//! and `q̈_{k+½}` by a non-causal smoothing differentiator: the slope of
//! the least-squares line through the `2m` velocity samples centred on the
//! midpoint,
//!
//! ```text
//! q̈_{k+½} = Σ_{i=1−m..m} (i − ½) q̇_{k+i} / (h Σ_{i=1−m..m} (i − ½)²)
//! ```
//!
//! (a Savitzky–Golay first-derivative filter, Savitzky & Golay, Anal. Chem.
//! 36(8), 1964): zero phase, exact for velocities quadratic in time, and
//! with `m = 1` exactly the mean acceleration over the interval. A larger
//! `m` averages measurement noise over `2m h` seconds (its white-noise gain
//! falls like `m^{-3/2}`) at the cost of smoothing the signal.

use nalgebra::{DMatrix, DVector, Matrix3};

use super::Data;
use super::friction::joint_friction;
use super::regressor::{RegressorData, joint_torque_regressor};
use super::rnea;
use crate::model::params::{PARAMS_PER_BODY, check_consistency};
use crate::model::{Body, Model};

/// Rows folded into the factor at once.
const BLOCK_SAMPLES: usize = 64;

/// Sequential least-squares identification of some bodies' parameters
/// (module docs).
#[derive(Clone, Debug)]
pub struct Identification {
    known: Model,
    bodies: Vec<usize>,
    data: Data,
    rd: RegressorData,
    /// `(p + 1) × (p + 1)` triangular factor of `[W | b]`.
    r: DMatrix<f64>,
    /// Pending rows of `[W | b]`.
    block: DMatrix<f64>,
    pending: usize,
    samples: usize,
    factored: bool,
}

/// The result of [`Identification::solve`].
#[derive(Clone, Debug)]
pub struct IdentifiedParameters {
    /// Samples used and equations (`samples · n`).
    pub samples: usize,
    pub equations: usize,
    /// Number of base parameters `r`.
    pub rank: usize,
    /// The relative tolerance on the singular values that fixed `r`.
    pub tolerance: f64,
    /// All singular values of the stacked regressor, descending.
    pub singular_values: Vec<f64>,
    /// `σ_max / σ_r`.
    pub condition_number: f64,
    /// `r × p`: row `k` holds the coefficients of base parameter `k` on
    /// the estimated parameters (`β = V_rᵀ π`).
    pub combinations: DMatrix<f64>,
    /// `β̂`.
    pub base: DVector<f64>,
    /// Standard deviation of every `β̂_k`.
    pub base_std: DVector<f64>,
    /// Minimum-norm `π̂ = V_r β̂` of the estimated bodies, 10 per body.
    pub parameters: DVector<f64>,
    /// Standard deviation of every entry of `π̂` (`cov π̂ = V_r cov β̂ V_rᵀ`;
    /// meaningful as a parameter's own uncertainty when `r = p`).
    pub parameters_std: DVector<f64>,
    /// Residual RMS `‖W π̂ − b‖ / √(N n)` [N·m or N].
    pub residual_rms: f64,
}

impl IdentifiedParameters {
    /// `β = V_rᵀ π` of a parameter vector of the estimated bodies (to
    /// compare an estimate with the truth where only `β` is identifiable).
    pub fn base_of(&self, pi: &[f64]) -> DVector<f64> {
        &self.combinations * DVector::from_column_slice(pi)
    }
}

/// Why identification cannot be done.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IdentificationError {
    #[error("no samples")]
    NoSamples,
    #[error("{equations} equations cannot determine {rank} base parameters")]
    TooFewEquations { equations: usize, rank: usize },
    #[error("the data excite no parameter (every singular value of the regressor is 0)")]
    NotExcited,
}

impl Identification {
    /// Identifies the parameters of `bodies` (joint indices) of `model`;
    /// the other bodies keep `model`'s values (`τ_known`).
    pub fn new(model: &Model, bodies: &[usize]) -> Self {
        let p = PARAMS_PER_BODY * bodies.len();
        let n = model.dof();
        let mut known = model.clone();
        for &b in bodies {
            known.bodies[b] = crate::model::Body::zero();
        }
        Self {
            data: Data::new(&known),
            rd: RegressorData::new(&known),
            known,
            bodies: bodies.to_vec(),
            r: DMatrix::zeros(p + 1, p + 1),
            block: DMatrix::zeros(p + 1 + BLOCK_SAMPLES * n, p + 1),
            pending: 0,
            samples: 0,
            factored: false,
        }
    }

    /// Number of estimated parameters `p`.
    pub fn parameter_count(&self) -> usize {
        PARAMS_PER_BODY * self.bodies.len()
    }

    /// Adds the `n` equations of one sample.
    pub fn add(&mut self, q: &[f64], qd: &[f64], qdd: &[f64], tau: &[f64]) {
        let n = self.known.dof();
        let p = self.parameter_count();
        let tau_known = rnea(&self.known, &mut self.data, q, qd, qdd);
        let y = joint_torque_regressor(&self.known, &mut self.rd, q, qd, qdd);
        let row0 = p + 1 + self.pending * n;
        for i in 0..n {
            for (b, &body) in self.bodies.iter().enumerate() {
                for k in 0..PARAMS_PER_BODY {
                    self.block[(row0 + i, PARAMS_PER_BODY * b + k)] =
                        y[(i, PARAMS_PER_BODY * body + k)];
                }
            }
            self.block[(row0 + i, p)] = tau[i] - tau_known[i];
        }
        self.pending += 1;
        self.samples += 1;
        if self.pending == BLOCK_SAMPLES {
            self.fold();
        }
    }

    /// Adds every interval of a uniformly sampled log (rows = samples, one
    /// column per joint; `τ_k` applied over `[t_k, t_k + h)`) with the
    /// midpoint differentiator of half-width `m ≥ 1` (module docs). Returns
    /// the number of samples added (`N − 2m + 1`).
    pub fn add_log(
        &mut self,
        h: f64,
        m: usize,
        q: &DMatrix<f64>,
        qd: &DMatrix<f64>,
        tau: &DMatrix<f64>,
    ) -> usize {
        let n = self.known.dof();
        assert!(m >= 1 && h > 0.0, "half-width m ≥ 1 and h > 0");
        assert!(
            q.ncols() == n && qd.ncols() == n && tau.ncols() == n,
            "one column per joint"
        );
        let rows = q.nrows().min(qd.nrows()).min(tau.nrows());
        let norm: f64 = (1..=m).map(|i| 2.0 * (i as f64 - 0.5).powi(2)).sum::<f64>() * h;
        let (mut qm, mut vm, mut am, mut tk) =
            (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut added = 0;
        // interval k needs velocity samples k+1−m ..= k+m
        for k in (m - 1)..rows.saturating_sub(m) {
            for j in 0..n {
                qm[j] = 0.5 * (q[(k, j)] + q[(k + 1, j)]);
                vm[j] = 0.5 * (qd[(k, j)] + qd[(k + 1, j)]);
                let mut slope = 0.0;
                for i in 1..=m {
                    let w = i as f64 - 0.5;
                    slope += w * (qd[(k + i, j)] - qd[(k + 1 - i, j)]);
                }
                am[j] = slope / norm;
                tk[j] = tau[(k, j)];
            }
            self.add(&qm, &vm, &am, &tk);
            added += 1;
        }
        added
    }

    /// Folds the pending rows into `R`: `R ← triu(qr([R; rows]))`.
    fn fold(&mut self) {
        if self.pending == 0 {
            return;
        }
        let n = self.known.dof();
        let p1 = self.parameter_count() + 1;
        let rows = p1 + self.pending * n;
        self.block.view_mut((0, 0), (p1, p1)).copy_from(&self.r);
        let stacked = self.block.rows(0, rows).into_owned();
        let r = stacked.qr().r();
        self.r.fill(0.0);
        let k = r.nrows().min(p1);
        self.r.view_mut((0, 0), (k, p1)).copy_from(&r.rows(0, k));
        self.pending = 0;
        self.factored = true;
    }

    /// Solves for the base parameters with singular values above
    /// `tol · σ_max` (e.g. `1e-8`; module docs).
    pub fn solve(&mut self, tol: f64) -> Result<IdentifiedParameters, IdentificationError> {
        self.fold();
        if self.samples == 0 {
            return Err(IdentificationError::NoSamples);
        }
        let p = self.parameter_count();
        let equations = self.samples * self.known.dof();
        let rw = self.r.view((0, 0), (p, p)).into_owned();
        let qtb = self.r.view((0, p), (p, 1)).into_owned();
        // ‖b‖² − ‖Qᵀb‖² of the first p rows is the last diagonal entry².
        let resid_tail = self.r[(p, p)];
        let svd = rw.svd(true, true);
        let u = svd.u.expect("requested");
        let vt = svd.v_t.expect("requested");
        let mut order: Vec<usize> = (0..p).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
        let sv: Vec<f64> = order.iter().map(|&k| svd.singular_values[k]).collect();
        let smax = sv.first().copied().unwrap_or(0.0);
        if smax <= 0.0 {
            return Err(IdentificationError::NotExcited);
        }
        let rank = sv.iter().take_while(|s| **s > tol * smax).count();
        if equations <= rank {
            return Err(IdentificationError::TooFewEquations { equations, rank });
        }
        let mut combinations = DMatrix::zeros(rank, p);
        let mut base = DVector::zeros(rank);
        let mut resid2 = resid_tail * resid_tail;
        let mut utb_all = DVector::zeros(p);
        for (j, &k) in order.iter().enumerate() {
            let utb = u.column(k).dot(&qtb.column(0));
            utb_all[j] = utb;
            if j < rank {
                combinations.row_mut(j).copy_from(&vt.row(k));
                base[j] = utb / sv[j];
            } else {
                resid2 += utb * utb;
            }
        }
        let dof = (equations - rank) as f64;
        let sigma2 = resid2 / dof;
        let base_std = DVector::from_fn(rank, |j, _| (sigma2).sqrt() / sv[j]);
        let parameters = combinations.transpose() * &base;
        let parameters_std = DVector::from_fn(p, |k, _| {
            (0..rank)
                .map(|j| (combinations[(j, k)] * base_std[j]).powi(2))
                .sum::<f64>()
                .sqrt()
        });
        Ok(IdentifiedParameters {
            samples: self.samples,
            equations,
            rank,
            tolerance: tol,
            condition_number: smax / sv[rank - 1],
            singular_values: sv,
            combinations,
            base,
            base_std,
            parameters,
            parameters_std,
            residual_rms: (resid2 / equations as f64).sqrt(),
        })
    }
}

/// One contiguous run of uniformly sampled ticks of a log: `q` and `q̇`
/// one row per tick, one column per joint; row `k` of `τ` is the torque
/// held over `[t_k, t_k+1]` (one row fewer).
#[derive(Clone, Debug)]
pub struct Segment {
    pub q: DMatrix<f64>,
    pub qd: DMatrix<f64>,
    pub tau: DMatrix<f64>,
}

/// Identifies the parameters of `bodies` of `model` from the segments of a
/// log sampled every `h` seconds ([`Identification::add_log`] with
/// half-width `m`, tolerance `tol`). With `subtract_friction` (the run's
/// plant applied joint friction), the model's friction — its coefficients
/// with its [`crate::model::FrictionShape`], which must be the run's
/// `[plant.friction]` shape — is subtracted from `τ` first: friction is
/// not identified. Segments shorter than `2m` ticks give no sample.
pub fn identify_segments(
    model: &Model,
    segments: &[Segment],
    h: f64,
    subtract_friction: bool,
    bodies: &[usize],
    m: usize,
    tol: f64,
) -> Result<IdentifiedParameters, IdentificationError> {
    let mut id = Identification::new(model, bodies);
    let shape = model.friction_shape;
    for s in segments {
        let mut tau = s.tau.clone();
        if subtract_friction {
            for r in 0..tau.nrows() {
                for (j, joint) in model.joints.iter().enumerate() {
                    tau[(r, j)] -= joint_friction(
                        &joint.friction,
                        s.qd[(r, j)],
                        shape.smoothing,
                        shape.stribeck_velocity,
                    );
                }
            }
        }
        if s.q.nrows() >= 2 * m {
            id.add_log(h, m, &s.q, &s.qd, &tau);
        }
    }
    id.solve(tol)
}

/// An identified payload in its frame.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Payload {
    pub frame: String,
    pub mass: f64,
    pub com: [f64; 3],
    /// About the payload's COM, frame axes.
    pub inertia: [[f64; 3]; 3],
    /// Why these parameters are not physically consistent (empty when
    /// they are; [`crate::model::params::check_consistency`]).
    pub inconsistencies: Vec<String>,
}

/// The load of the body carrying `frame`: `π̂ − π_link` of its 10
/// estimated parameters, moved from the body's frame into `frame`; `None`
/// for a frame fixed to the world or a first moment without mass.
pub fn payload_of(model: &Model, frame: usize, estimate: &[f64]) -> Option<Payload> {
    let f = &model.frames[frame];
    let body = f.parent?;
    let link = model.bodies[body].to_parameters();
    let load: [f64; PARAMS_PER_BODY] = std::array::from_fn(|k| estimate[k] - link[k]);
    let inconsistencies = check_consistency(&load, 1e-9)
        .iter()
        .map(ToString::to_string)
        .collect();
    let in_body = Body::from_parameters(&load)?;
    let b = in_body.transformed(&f.placement.inverse());
    let i: Matrix3<f64> = b.inertia_com;
    Some(Payload {
        frame: f.name.clone(),
        mass: b.mass,
        com: [b.com.x, b.com.y, b.com.z],
        inertia: std::array::from_fn(|r| std::array::from_fn(|c| i[(r, c)])),
        inconsistencies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::test_models;

    fn excite(model: &Model, k: usize) -> [Vec<f64>; 3] {
        let n = model.dof();
        let t = k as f64 * 0.01;
        let f = |d: usize, i: usize| {
            let w = 1.0 + 0.37 * i as f64;
            let a = 0.8 / (1.0 + i as f64 * 0.2);
            match d {
                0 => a * (w * t).sin() + 0.3 * (2.3 * w * t).cos(),
                1 => a * w * (w * t).cos() - 0.3 * 2.3 * w * (2.3 * w * t).sin(),
                _ => -a * w * w * (w * t).sin() - 0.3 * (2.3 * w).powi(2) * (2.3 * w * t).cos(),
            }
        };
        [0, 1, 2].map(|d| (0..n).map(|i| f(d, i)).collect())
    }

    #[test]
    fn recovers_the_base_parameters_of_the_planar_arm_and_reports_noise() {
        let m = test_models::planar2r();
        let mut d = Data::new(&m);
        let truth = m.parameters();
        let mut id = Identification::new(&m, &[0, 1]);
        let mut noisy = Identification::new(&m, &[0, 1]);
        for k in 0..2000 {
            let [q, qd, qdd] = excite(&m, k);
            let tau = rnea(&m, &mut d, &q, &qd, &qdd).clone();
            id.add(&q, &qd, &qdd, tau.as_slice());
            // deterministic ±0.05 N·m "noise"
            let e: Vec<f64> = (0..2)
                .map(|i| 0.05 * ((k * 7 + i * 3) as f64).sin())
                .collect();
            let tn: Vec<f64> = tau.iter().zip(&e).map(|(t, e)| t + e).collect();
            noisy.add(&q, &qd, &qdd, &tn);
        }
        let r = id.solve(1e-8).expect("identifiable");
        // planar RR with in-plane gravity, both bodies: 6 base parameters,
        // I_zz1 + m2 l1², m c_x1 + m2 l1, m c_y1, I_zz2, m c_x2, m c_y2
        // (Khalil & Dombre §12.3: m2 regroups onto link 1; rotations about
        // z only leave the other inertia entries and m c_z unexcited)
        assert_eq!(r.rank, 6, "singular values {:?}", r.singular_values);
        let want = r.base_of(&truth);
        let err = (&r.base - &want).amax();
        assert!(err < 1e-9 * want.amax(), "{err:e}: {} vs {want}", r.base);
        assert!(r.residual_rms < 1e-9);
        let rn = noisy.solve(1e-8).expect("identifiable");
        assert_eq!(rn.rank, r.rank);
        for k in 0..r.rank {
            assert!(rn.base_std[k] > 10.0 * r.base_std[k], "std {k}");
        }
        assert!(
            (rn.residual_rms - 0.05 / 2f64.sqrt()).abs() < 0.01,
            "{}",
            rn.residual_rms
        );
    }
}

#[cfg(test)]
mod log_tests {
    use super::*;
    use crate::dynamics::test_models;
    use crate::model::{Friction, FrictionShape};

    /// `identify_segments` removes the friction of the model's own shape:
    /// torques that are exactly that friction leave nothing to identify
    /// (β̂ = 0, no residual); removed with the default shape they would.
    #[test]
    fn friction_is_removed_with_the_model_shape() {
        let mut m = test_models::planar2r();
        for j in &mut m.joints {
            j.friction = Friction {
                viscous: 0.2,
                coulomb: 0.9,
                static_coulomb: 1.3,
            };
        }
        m.friction_shape = FrictionShape {
            smoothing: 0.05,
            stribeck_velocity: 0.37,
        };
        // slow enough to spend most ticks where the shapes differ
        let (h, rows) = (1e-3, 2000);
        let t = |k: usize| k as f64 * h;
        let a = |j: usize| 0.3 + 0.2 * j as f64;
        let q = DMatrix::from_fn(rows, 2, |k, j| a(j) * (1.5 * t(k)).sin());
        let qd = DMatrix::from_fn(rows, 2, |k, j| 1.5 * a(j) * (1.5 * t(k)).cos());
        let tau = DMatrix::from_fn(rows - 1, 2, |k, j| {
            let s = m.friction_shape;
            joint_friction(
                &m.joints[j].friction,
                qd[(k, j)],
                s.smoothing,
                s.stribeck_velocity,
            )
        });
        let seg = vec![Segment {
            q: q.clone(),
            qd: qd.clone(),
            tau,
        }];
        let run = identify_segments(&m, &seg, h, true, &[0, 1], 2, 1e-8).expect("identifiable");
        assert!(run.base.amax() < 1e-12, "{}", run.base);
        assert!(run.residual_rms < 1e-12, "{}", run.residual_rms);
        // the default shape leaves friction in the torques
        let mut wrong = m.clone();
        wrong.friction_shape = FrictionShape::default();
        let off = identify_segments(&wrong, &seg, h, true, &[0, 1], 2, 1e-8).expect("identifiable");
        let left = off.base.amax() + off.residual_rms;
        assert!(left > 1e-3, "{left:e}");
    }
}
