//! State shared by every law: the controller's own model and workspace,
//! the effort limits, the task block of the end-effector frame and the
//! singularity handling parameters.

use crate::dynamics::friction::joint_friction;
use crate::dynamics::{Data, OpSpaceBlock, ReferenceFrame, frame_jacobian, manipulability};
use crate::model::Model;
use crate::trajectory::{CartesianReference, CartesianTrajectory};

use super::ControlError;

/// Default DLS damping `λ₀` (see [`super::linalg::variable_damping`]).
pub(crate) const DEFAULT_DAMPING: f64 = 0.05;
/// Default manipulability threshold `w₀` below which damping starts.
pub(crate) const DEFAULT_MANIPULABILITY_THRESHOLD: f64 = 1e-3;

#[derive(Clone, Debug)]
pub(crate) struct Common {
    pub model: Model,
    pub data: Data,
    /// `|τ_i| ≤ effort[i]` (∞ when the model gives no limit).
    pub effort: Vec<f64>,
    /// The model's end-effector frame.
    pub frame: usize,
    /// Task rows of the frame Jacobian.
    pub block: OpSpaceBlock,
    /// `λ₀` of the variable damping.
    pub damping: f64,
    /// `w₀` of the variable damping and of the [`super::SINGULAR`] flag.
    pub threshold: f64,
}

impl Common {
    /// `orientation`: `None` chooses the 6-D task for spatial arms with at
    /// least 6 joints and the linear block
    /// ([`OpSpaceBlock::linear_for`]) otherwise.
    pub fn new(
        model: Model,
        orientation: Option<bool>,
        damping: f64,
        threshold: f64,
    ) -> Result<Self, ControlError> {
        let n = model.dof();
        let spatial6 = n >= 6 && !model.is_planar_xy();
        let block = match orientation {
            None if spatial6 => OpSpaceBlock::Full,
            None | Some(false) => OpSpaceBlock::linear_for(&model),
            Some(true) if spatial6 => OpSpaceBlock::Full,
            Some(true) => {
                return Err(ControlError::InvalidParameter {
                    field: "orientation",
                    message: format!(
                        "orientation control needs a spatial arm with at least 6 joints, `{}` has {n}{}",
                        model.name,
                        if model.is_planar_xy() {
                            " and is planar"
                        } else {
                            ""
                        }
                    ),
                });
            }
        };
        if !(damping.is_finite() && damping >= 0.0) {
            return Err(ControlError::InvalidParameter {
                field: "damping",
                message: format!("must be finite and ≥ 0, got {damping}"),
            });
        }
        if !(threshold.is_finite() && threshold >= 0.0) {
            return Err(ControlError::InvalidParameter {
                field: "manipulability_threshold",
                message: format!("must be finite and ≥ 0, got {threshold}"),
            });
        }
        let effort = model
            .joints
            .iter()
            .map(|j| {
                if j.limits.effort.is_nan() {
                    f64::INFINITY
                } else {
                    j.limits.effort
                }
            })
            .collect();
        Ok(Self {
            data: Data::new(&model),
            frame: model.ee_frame,
            effort,
            block,
            damping,
            threshold,
            model,
        })
    }

    pub fn dof(&self) -> usize {
        self.model.dof()
    }

    /// Adds friction compensation `τ_f(q̇)` from the controller's model
    /// (zero when the model has no friction, e.g. `[controller_model]
    /// friction = false`), with the model's smooth Coulomb/Stribeck shape
    /// ([`crate::model::FrictionShape`]: the experiment's `[plant.friction]`
    /// one), so an exact model cancels the plant's friction.
    pub fn add_friction_compensation(&self, qd: &[f64], tau: &mut nalgebra::DVector<f64>) {
        let shape = self.model.friction_shape;
        for (i, j) in self.model.joints.iter().enumerate() {
            if !j.friction.is_zero() {
                tau[i] +=
                    joint_friction(&j.friction, qd[i], shape.smoothing, shape.stribeck_velocity);
            }
        }
    }

    /// Frame Jacobian at `q` into `data.jacobian` (and forward kinematics),
    /// returning the manipulability of the task rows.
    pub fn jacobian_at(&mut self, q: &[f64]) -> f64 {
        frame_jacobian(
            &self.model,
            &mut self.data,
            q,
            self.frame,
            ReferenceFrame::LocalWorldAligned,
        );
        manipulability(&self.data, self.block)
    }

    /// Errors when a Cartesian target makes no sense for this model: an
    /// end-effector frame fixed to the world, or a planar arm whose
    /// reference leaves the arm's plane (checked on 33 samples).
    pub fn check_cartesian(
        &mut self,
        law: &'static str,
        traj: Option<&CartesianTrajectory>,
    ) -> Result<(), ControlError> {
        let err = |message: String| ControlError::Reference {
            law,
            kind: "Cartesian",
            message,
        };
        if self.model.frames[self.frame].parent.is_none() {
            return Err(err(format!(
                "the end-effector frame `{}` is fixed to the world",
                self.model.frames[self.frame].name
            )));
        }
        let Some(traj) = traj else {
            return Ok(());
        };
        if self.block != OpSpaceBlock::PlanarXY {
            return Ok(());
        }
        let zero = vec![0.0; self.dof()];
        self.jacobian_at(&zero);
        let z = self.data.o_m_f[self.frame].trans.z;
        let end = traj.end_time();
        let mut sample = CartesianReference::default();
        let count = 32;
        for i in 0..=count {
            let t = if end.is_finite() {
                end * i as f64 / count as f64
            } else {
                0.0
            };
            traj.sample(t, &mut sample);
            let off = (sample.position.z - z)
                .abs()
                .max(sample.velocity.z.abs())
                .max(sample.acceleration.z.abs());
            if off > 1e-6 {
                return Err(err(format!(
                    "`{}` moves in the x–y plane z = {z}, but the reference leaves it at t = {t} s \
                     (z = {}, ż = {}, z̈ = {}); no joint motion can follow it",
                    self.model.name, sample.position.z, sample.velocity.z, sample.acceleration.z
                )));
            }
        }
        Ok(())
    }
}
