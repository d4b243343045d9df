//! Control laws: pure algorithms behind one [`Controller`] trait.
//!
//! The control loop calls [`Controller::compute`] once per tick inside its
//! real-time thread with the measured joint state; the law writes the joint
//! torques and some diagnostics into a caller-owned [`ControlOutput`].
//! Every law owns its own [`Model`](crate::model::Model) (which may differ
//! from the plant's: payload, scaled masses, no friction — the caller
//! decides), a [`Data`](crate::dynamics::Data) workspace, its gains, its
//! reference trajectory and all scratch space, so `compute` performs **no
//! heap allocation, takes no lock, makes no system call and formats
//! nothing** (unless a length assertion fails, which is a programming error).
//!
//! | law (`law = ...`)  | struct            | torque                                                           |
//! |--------------------|-------------------|------------------------------------------------------------------|
//! | `pd`               | [`JointPd`]       | `τ = Kp e − Kd q̇`                                               |
//! | `pd_gravity`       | [`PdGravity`]     | `τ = Kp e + Kd ė + g(q)`                                         |
//! | `computed_torque`  | [`ComputedTorque`]| `τ = M(q)(q̈_d + Kd ė + Kp e) + C(q, q̇) q̇ + g(q)`                 |
//! | `cartesian_pd`     | [`CartesianPd`]   | `τ = Jᵀ(Kp e_x + Kd ė_x) + g(q)` (+ null-space posture)          |
//! | `opspace`          | [`OpSpace`]       | `τ = Jᵀ(Λ(ẍ_d + Kd ė_x + Kp e_x) + μ + p) + (1 − Jᵀ J̄ᵀ) τ₀`       |
//! | `adaptive`         | [`Adaptive`]      | `τ = Y(q, q̇, q̇_r, q̈_r) â − K_D s`, `â̇ = −Γ Yᵀ s` (Slotine–Li)     |
//! | `cartesian_impedance` | [`CartesianImpedance`] | `τ = Jᵀ(K e_x − D ẋ) + C q̇ + g` (+ null-space posture), [`impedance`] |
//! | `hybrid_force`     | [`HybridForce`]   | `F = Λ(Ω_m ẍ* − Ω_f K_v ẋ) + Ω_f(F_d + K_P,f(F_d − F_m) + F_I) + μ + p`, [`hybrid`] |
//! | `admittance`       | [`Admittance`]    | `M_a δ̈ + D_a δ̇ + K_a δ = F_ext − F_ref`, opspace on `x_d + δ` with `F_m` cancelled, [`admittance`] |
//!
//! Every law except `pd` adds friction compensation `τ_f(q̇)` computed
//! from the controller's model (nothing when that model has no friction).
//!
//! with `e = q_d − q`, `ė = q̇_d − q̇` and the task error
//! `e_x = [p_d − p; log(R_d Rᵀ)^∨]`, `ė_x = [ṗ_d − ṗ; ω_d − ω]`, where
//! `[ṗ; ω] = J q̇` with `J` the world-aligned frame Jacobian of the model's
//! end-effector frame. The orientation error is the rotation vector of
//! `R_d Rᵀ` ([`rotation_log`](crate::dynamics::ik::rotation_log)), i.e. the
//! rotation, in **world axes**, that carries the current orientation onto
//! the desired one; for small errors its rate is `ω_d − ω` (the
//! angle-axis orientation error of Siciliano et al. §3.7, in world axes; the rate is
//! exact only to first order in the error, which is what the laws assume).
//!
//! After the law, every controller applies the same output stage,
//! [`sanitize_torque`]: a NaN/∞ guard that never emits a non-finite torque
//! (flag [`NONFINITE_GUARD`]), then saturation to the model's effort limits
//! (flag [`SATURATED`]).
//!
//! Joint-space laws given a Cartesian [`Reference`] convert it every tick
//! with damped-least-squares IK warm-started from the previous solution
//! (flag [`IK_FAILED`] when it does not converge); Cartesian laws given a
//! joint reference convert it by forward kinematics. See [`joint`] and
//! [`task`] for the details of each law.
//!
//! # Testing for allocations
//!
//! A counting `#[global_allocator]` can only be installed once per binary,
//! so the zero-allocation check belongs in its own binary: an integration
//! test under `tests/` (like `tests/alloc_free.rs`), or this example, which
//! runs as a doctest. Everything it needs is public:
//!
//! ```
//! use std::alloc::{GlobalAlloc, Layout, System};
//! use std::cell::Cell;
//! use std::path::Path;
//!
//! use torqueloop::config::{Experiment, Overrides};
//! use torqueloop::control::{ControlOutput, build_controller};
//!
//! /// Counts this thread's allocations.
//! struct Counting;
//! thread_local! {
//!     static ALLOCS: Cell<u64> = const { Cell::new(0) };
//! }
//! unsafe impl GlobalAlloc for Counting {
//!     unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
//!         ALLOCS.with(|c| c.set(c.get() + 1));
//!         unsafe { System.alloc(layout) }
//!     }
//!     unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
//!         unsafe { System.dealloc(ptr, layout) }
//!     }
//! }
//! #[global_allocator]
//! static COUNTING: Counting = Counting;
//!
//! fn allocations_in(f: impl FnOnce()) -> u64 {
//!     let before = ALLOCS.with(|c| c.get());
//!     f();
//!     ALLOCS.with(|c| c.get()) - before
//! }
//!
//! fn main() -> Result<(), Box<dyn std::error::Error>> {
//!     // The Panda's operational-space law on its Cartesian circle.
//!     let file = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/panda_opspace_circle.toml");
//!     let exp = Experiment::load(Path::new(file), &Overrides::default())?;
//!     let mut c = build_controller(&exp.controller, exp.controller_model.clone(), exp.reference()?)?;
//!     assert_eq!(c.name(), "opspace");
//!     let mut out = ControlOutput::new(c.dof());
//!     let (q, qd) = (vec![0.1; c.dof()], vec![0.0; c.dof()]);
//!     c.compute(0.0, &q, &qd, &mut out); // the first tick may latch the posture/IK start
//!     let n = allocations_in(|| {
//!         for k in 1..100 {
//!             c.compute(k as f64 * 1e-3, &q, &qd, &mut out);
//!         }
//!     });
//!     assert_eq!(n, 0, "{n} allocations in 99 ticks");
//!     assert!(out.tau.iter().all(|t| t.is_finite()));
//!     Ok(())
//! }
//! ```
//!
//! Inside this crate's unit tests (which cannot set a global allocator) a
//! weaker check asserts that `compute` keeps writing into the same buffers.
//!
//! Sources: B. Siciliano, L. Sciavicco, L. Villani, G. Oriolo, *Robotics:
//! Modelling, Planning and Control*, Springer 2009, ch. 8 (motion control:
//! §8.5 centralized joint-space control, §8.6 operational-space control);
//! J. J. Craig, *Introduction to Robotics*, 3rd ed., ch. 10 (model-based,
//! partitioned control); O. Khatib, "A unified approach for motion and
//! force control of robot manipulators: the operational space
//! formulation", IEEE J. Robotics and Automation 3(1), 1987; M. Takegaki,
//! S. Arimoto, "A new feedback method for dynamic control of manipulators",
//! ASME J. Dyn. Syst. Meas. Control 103, 1981 (PD + gravity stability).

mod adaptive;
pub mod admittance;
mod config;
mod core;
mod gains;
pub mod hybrid;
pub mod impedance;
pub mod joint;
mod linalg;
pub mod observer;
pub mod task;
mod task_config;

#[cfg(test)]
mod contact_tests;
#[cfg(test)]
mod tests;

use nalgebra::{DVector, UnitQuaternion, Vector3, Vector6};
use thiserror::Error;

use crate::trajectory::{CartesianTrajectory, JointTrajectory};

pub use adaptive::{AdaptSet, Adaptive};
pub use admittance::{Admittance, AdmittanceLawConfig};
pub use config::{AdaptiveLawConfig, ControllerConfig, JointLawConfig, build_controller};
pub use gains::Gains;
pub use hybrid::{ForceSource, HybridForce, HybridLawConfig};
pub use impedance::{CartesianImpedance, DampingDesign, ImpedanceLawConfig};
pub use joint::{ComputedTorque, JointPd, PdGravity};
pub use observer::{MomentumObserver, ObserverConfig};
pub use task::{CartesianPd, OpSpace};
pub use task_config::TaskLawConfig;

/// [`ControlOutput::flags`] bit: at least one torque was clipped to the
/// model's effort limit.
pub const SATURATED: u32 = 1 << 0;
/// [`ControlOutput::flags`] bit: the task Jacobian's manipulability is below
/// the configured threshold (damped least squares is active).
pub const SINGULAR: u32 = 1 << 1;
/// [`ControlOutput::flags`] bit: the inputs or the law produced a non-finite
/// number; the torque was replaced (gravity compensation if finite, else
/// zeros).
pub const NONFINITE_GUARD: u32 = 1 << 2;
/// [`ControlOutput::flags`] bit: the per-tick IK of a Cartesian reference did
/// not converge (the law tracked the best iterate).
pub const IK_FAILED: u32 = 1 << 3;

/// A control law, called once per tick by the real-time loop.
///
/// Implementations never allocate, lock or format in
/// [`compute`](Self::compute); all buffers are sized in the constructor.
pub trait Controller: Send {
    /// Computes the torque for the measured state `(q, q̇)` at time `t` (seconds)
    /// (the time of the reference trajectories) into `out`, which must have
    /// been made by [`ControlOutput::new`] with [`dof`](Self::dof) joints.
    /// Overwrites `tau`, `q_d`, `qd_d`, `flags`, `has_x_d` (and `x_d_*`
    /// when it sets them) and `manipulability`.
    ///
    /// # Panics
    /// If `q`, `qd` or `out` do not have [`dof`](Self::dof) entries.
    fn compute(&mut self, t: f64, q: &[f64], qd: &[f64], out: &mut ControlOutput);
    /// Number of joints of the controller's model.
    fn dof(&self) -> usize;
    /// The law's config name (`"pd"`, `"pd_gravity"`, `"computed_torque"`,
    /// `"cartesian_pd"`, `"opspace"`, `"adaptive"`).
    fn name(&self) -> &'static str;
    /// The law's current estimate of inertial parameters, for laws that
    /// estimate some (`adaptive`); `None` for the others.
    fn parameter_estimate(&self) -> Option<ParameterEstimate<'_>> {
        None
    }
    /// What the plant measured besides `(q, q̇)` for the state about to be
    /// passed to [`compute`](Self::compute), called just before it by the
    /// loop (force-controlled laws read the wrench or the observer's
    /// estimate here). The default ignores it. Real-time safe.
    fn sense(&mut self, _sensed: &Sensed<'_>) {}
}

/// Measurements of one state beyond `(q, q̇)` ([`Controller::sense`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sensed<'a> {
    /// The momentum observer's estimate of the external joint torque
    /// `τ_ext` at this state ([`MomentumObserver`]), when the loop runs one.
    pub tau_ext: Option<&'a [f64]>,
    /// A 6-axis force/torque sensor's reading at this state, when the plant
    /// has one.
    pub wrench: Option<SensorWrench>,
}

/// A force/torque sensor reading: the wrench `[f; m]` the environment
/// exerts on the bodies beyond the sensor, in the axes of the model's frame
/// `frame` (the sensor frame), moment about its origin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorWrench {
    /// Index of the sensor frame in the model's frames.
    pub frame: usize,
    pub wrench: [f64; 6],
}

/// Parameters a law estimates online: their names
/// (`"<joint>.<parameter>"`, [`crate::model::params`]) and current values,
/// borrowed without allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParameterEstimate<'a> {
    pub names: &'a [String],
    /// The current estimate (after the last tick's adaptation step).
    pub values: &'a [f64],
    /// The estimate the last tick's torque used (`â_k`, before its
    /// adaptation step): what belongs to the state that tick answered.
    pub applied: &'a [f64],
    /// The adaptation gains, the diagonal of `Γ` (0: frozen).
    pub gamma: &'a [f64],
    /// The law's error signal at the last tick, one per joint (Slotine–Li:
    /// the sliding variable `s = q̃̇ + Λ q̃`).
    pub sliding: &'a [f64],
}

/// Everything a controller writes per tick; preallocate once with
/// [`ControlOutput::new`] and reuse.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlOutput {
    /// Joint torques to apply, finite and within the effort limits.
    pub tau: DVector<f64>,
    /// Desired joint positions the law used: the joint reference, the IK
    /// solution of a Cartesian reference, or (Cartesian laws tracking a
    /// Cartesian reference) the null-space posture.
    pub q_d: DVector<f64>,
    /// Desired joint velocities (zero for Cartesian laws tracking a
    /// Cartesian reference).
    pub qd_d: DVector<f64>,
    /// Desired end-effector position (world frame) when
    /// [`has_x_d`](Self::has_x_d); see [`x_d`](Self::x_d).
    pub x_d_position: Vector3<f64>,
    /// Desired end-effector orientation when [`has_x_d`](Self::has_x_d).
    pub x_d_orientation: UnitQuaternion<f64>,
    /// Whether the law has a Cartesian target this tick (Cartesian laws, or
    /// any law tracking a Cartesian reference).
    pub has_x_d: bool,
    /// Whether the task includes the orientation of `x_d` (6-D task).
    pub x_d_tracks_orientation: bool,
    /// Bit set of [`SATURATED`], [`SINGULAR`], [`NONFINITE_GUARD`],
    /// [`IK_FAILED`].
    pub flags: u32,
    /// Yoshikawa manipulability `√det(J Jᵀ)` of the task rows of the
    /// end-effector Jacobian at the measured `q` (NaN when `q` is not
    /// finite).
    pub manipulability: f64,
    /// Force-controlled laws: the wrench reference `[f; m]` the tool is to
    /// exert on the environment (world axes, about the end-effector frame's
    /// origin) when [`has_force`](Self::has_force); zero on motion axes.
    pub force_ref: Vector6<f64>,
    /// The wrench the law fed back this tick (measured or estimated, the
    /// same convention as `force_ref`).
    pub force_feedback: Vector6<f64>,
    /// Whether `force_ref` and `force_feedback` are set this tick.
    pub has_force: bool,
    /// Force-controlled laws: whether the law considers the tool in
    /// contact this tick (its declared contact-loss behaviour applies
    /// otherwise).
    pub in_contact: bool,
}

impl ControlOutput {
    /// Zeroed output for `n` joints.
    pub fn new(n: usize) -> Self {
        Self {
            tau: DVector::zeros(n),
            q_d: DVector::zeros(n),
            qd_d: DVector::zeros(n),
            x_d_position: Vector3::zeros(),
            x_d_orientation: UnitQuaternion::identity(),
            has_x_d: false,
            x_d_tracks_orientation: false,
            flags: 0,
            manipulability: f64::NAN,
            force_ref: Vector6::zeros(),
            force_feedback: Vector6::zeros(),
            has_force: false,
            in_contact: false,
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.tau.len()
    }

    /// The desired end-effector pose, if the law has one (stored without
    /// allocation in the `x_d_*` fields).
    pub fn x_d(&self) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
        self.has_x_d
            .then_some((self.x_d_position, self.x_d_orientation))
    }

    /// Stores a desired end-effector pose; `tracks_orientation` says
    /// whether the task includes its orientation (6-D) or only its position.
    pub fn set_x_d(
        &mut self,
        position: Vector3<f64>,
        orientation: UnitQuaternion<f64>,
        tracks_orientation: bool,
    ) {
        self.x_d_position = position;
        self.x_d_orientation = orientation;
        self.has_x_d = true;
        self.x_d_tracks_orientation = tracks_orientation;
    }

    /// True if every bit of `flag` is set.
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag == flag
    }

    /// Clears the per-tick fields (flags, x_d, manipulability).
    pub(crate) fn begin(&mut self, n: usize) {
        assert!(
            self.tau.len() == n && self.q_d.len() == n && self.qd_d.len() == n,
            "ControlOutput has {} joints, the controller has {n}",
            self.tau.len()
        );
        self.flags = 0;
        self.has_x_d = false;
        self.manipulability = f64::NAN;
        self.has_force = false;
        self.in_contact = false;
    }
}

/// The reference a controller tracks, built by the caller from the
/// experiment's trajectory config.
#[derive(Clone, Debug, PartialEq)]
pub enum Reference {
    /// Joint-space reference `q_d(t)` with analytic derivatives.
    Joint(JointTrajectory),
    /// End-effector pose reference in the world frame.
    Cartesian(CartesianTrajectory),
}

impl Reference {
    /// `"joint"` or `"Cartesian"` (for messages).
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Joint(_) => "joint",
            Self::Cartesian(_) => "Cartesian",
        }
    }
}

/// Invalid controller description (returned by the constructors and
/// [`build_controller`]).
#[derive(Clone, Debug, Error, PartialEq)]
pub enum ControlError {
    /// A per-joint or per-axis list has the wrong length, e.g.
    /// `controller.kp has 6 entries, the model has 7 joints`.
    #[error("controller.{field} has {got} entries, the {space} has {expected} {unit}")]
    Count {
        field: String,
        got: usize,
        expected: usize,
        /// `"model"` or `"task space"`.
        space: &'static str,
        /// `"joints"` or `"axes"`.
        unit: &'static str,
    },
    /// A gain is negative or not finite.
    #[error("controller.{field}[{index}] = {value}: gains must be finite and ≥ 0")]
    InvalidGain {
        field: String,
        index: usize,
        value: f64,
    },
    /// Another parameter is out of range.
    #[error("controller.{field}: {message}")]
    InvalidParameter {
        field: &'static str,
        message: String,
    },
    /// The joint reference does not match the model.
    #[error("the joint reference has {got} joints, the controller's model has {expected}")]
    ReferenceDof { expected: usize, got: usize },
    /// The law needs the other kind of reference and this one cannot be
    /// converted for this model.
    #[error("law `{law}` cannot use this {kind} reference: {message}")]
    Reference {
        law: &'static str,
        kind: &'static str,
        message: String,
    },
}

/// The common output stage of every law, allocation-free.
///
/// 1. NaN/∞ guard: if any entry of `tau` is not finite, the whole vector is
///    replaced by `fallback` (gravity compensation `g(q)`) when that is
///    given and entirely finite, else by zeros, and [`NONFINITE_GUARD`] is
///    set.
/// 2. Saturation: each entry is clipped to `±effort[i]` (infinite limits
///    never clip) and [`SATURATED`] is set when anything was clipped.
///
/// The result is always finite (limits are non-negative by model
/// validation; a NaN limit would be treated as "no limit").
pub fn sanitize_torque(
    tau: &mut DVector<f64>,
    fallback: Option<&DVector<f64>>,
    effort: &[f64],
    flags: &mut u32,
) {
    assert_eq!(tau.len(), effort.len(), "effort limits do not match tau");
    if !all_finite(tau.as_slice()) {
        *flags |= NONFINITE_GUARD;
        match fallback {
            Some(g) if g.len() == tau.len() && all_finite(g.as_slice()) => tau.copy_from(g),
            _ => tau.fill(0.0),
        }
    }
    for (t, &limit) in tau.iter_mut().zip(effort) {
        if *t > limit {
            *t = limit;
            *flags |= SATURATED;
        } else if *t < -limit {
            *t = -limit;
            *flags |= SATURATED;
        }
    }
}

/// True when every entry is finite.
#[inline]
pub(crate) fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}
