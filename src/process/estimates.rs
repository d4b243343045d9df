//! The parameter estimate of an adaptive law, from the controller's tick
//! to the log.
//!
//! * Controller side ([`EstimateSource`]): after each answer of a law with
//!   an estimate ([`Controller::parameter_estimate`]), one
//!   [`EstimateRecord`] — `â_k` (the estimate the torque used), the
//!   sliding variable `s_k` and the state's `q_k` — is copied into the
//!   telemetry ring of `log/estimate` ([`crate::ipc::estimate`]): no
//!   allocation, no lock, no syscall (`tests/alloc_loop.rs`).
//! * Recorder side ([`EstimateLog`]): each record becomes a
//!   `torqueloop_msgs/msg/ParameterEstimate` on
//!   [`TOPIC_PARAMETER_ESTIMATE`], with the parameter names and the
//!   Lyapunov function of Slotine & Li (1987, eq. (11))
//!
//!   ```text
//!   V_k = ½ s_kᵀ M(q_k) s_k + ½ ãᵀ Γ⁻¹ ã,    ã = â_k − π
//!   ```
//!
//!   computed with the **plant's** model (the recorder's, which also gives
//!   `/ee_pose`): `M` its CRBA mass matrix, `π` its inertial parameters of
//!   the estimated bodies (link and payload lumped) — the truth the
//!   controller does not know; parameters with `Γ = 0` (frozen) are left
//!   out of the sum. For the continuous-time law `V̇ = −sᵀ K_D s ≤ 0`; the
//!   log shows how closely the sampled loop keeps that.
//!   The metadata record `torqueloop.parameter_estimate` holds the names,
//!   the true values, the initial estimate and `Γ` (JSON arrays).
//!
//! [`Controller::parameter_estimate`]: crate::control::Controller::parameter_estimate

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use crate::config::Experiment;
use crate::control::ParameterEstimate as LawEstimate;
use crate::dynamics::{self, Data};
use crate::ipc::estimate::{EstimateRecord, MAX_ESTIMATED_PARAMETERS};
use crate::ipc::telemetry::{ForwarderStats, TelemetryPipe};
use crate::ipc::{MAX_DOF, StateMsg};
use crate::log::ros::{Header, ParameterEstimate, TOPIC_PARAMETER_ESTIMATE, Time};
use crate::log::writer::{LogError, McapLog};
use crate::model::Model;
use crate::model::params::{PARAMETER_NAMES, PARAMS_PER_BODY};

/// Name of the metadata record with the names, true values, initial
/// estimate and gains.
pub const ESTIMATE_METADATA: &str = "torqueloop.parameter_estimate";

const _: () = assert!(MAX_ESTIMATED_PARAMETERS == PARAMS_PER_BODY * MAX_DOF);

/// The record of one answer: `state` answered with `est` (after the law's
/// `compute`), the command published at `t_sent_ns`. Allocation-free.
/// A law estimates at most 10 parameters per body of a model with at most
/// [`MAX_DOF`] joints, which is the record's room
/// ([`MAX_ESTIMATED_PARAMETERS`]).
#[inline]
pub fn record_of(
    log_seq: u64,
    state: &StateMsg,
    t_sent_ns: u64,
    est: &LawEstimate<'_>,
) -> EstimateRecord {
    let mut r = EstimateRecord::zeroed();
    r.log_seq = log_seq;
    r.answers_seq = state.seq;
    r.t_sent_ns = t_sent_ns;
    let count = est.applied.len().min(MAX_ESTIMATED_PARAMETERS);
    r.count = count as u32;
    r.estimate[..count].copy_from_slice(&est.applied[..count]);
    let n = (state.dof as usize).min(MAX_DOF).min(est.sliding.len());
    r.dof = n as u32;
    r.sliding[..n].copy_from_slice(&est.sliding[..n]);
    r.q[..n].copy_from_slice(&state.q[..n]);
    r
}

/// The controller's end: the pipe to `log/estimate` and the record count.
pub struct EstimateSource {
    pipe: TelemetryPipe<EstimateRecord>,
    log_seq: u64,
}

impl EstimateSource {
    pub fn new(pipe: TelemetryPipe<EstimateRecord>) -> Self {
        Self { pipe, log_seq: 0 }
    }

    /// One answer (module docs). Real-time safe.
    #[inline]
    pub fn tick(&mut self, state: &StateMsg, t_sent_ns: u64, est: &LawEstimate<'_>) {
        self.pipe
            .push(record_of(self.log_seq, state, t_sent_ns, est));
        self.log_seq += 1;
    }

    /// Records dropped at the ring so far.
    pub fn dropped(&self) -> u64 {
        self.pipe.dropped()
    }

    /// Flush and stop the forwarder.
    pub fn finish(self) -> ForwarderStats {
        self.pipe.finish()
    }
}

/// The recorder's end: the channel, the names and what `V` needs.
#[derive(Debug)]
pub struct EstimateLog {
    channel: u16,
    names: Vec<String>,
    truth: Vec<f64>,
    gamma: Vec<f64>,
    model: Model,
    data: Data,
    msg: ParameterEstimate,
    period_ns: u64,
}

impl EstimateLog {
    /// For an experiment whose law estimates parameters: registers the
    /// channel on `log` and writes the metadata record; `None` for the
    /// other laws. `law` is the experiment's controller, freshly built
    /// (its estimate is the initial one).
    pub fn create<W: Write + Seek>(
        exp: &Experiment,
        law: Option<LawEstimate<'_>>,
        log: &mut McapLog<W>,
    ) -> Result<Option<Self>, LogError> {
        let Some(est) = law else {
            return Ok(None);
        };
        let model = exp.plant_model.clone();
        let names = est.names.to_vec();
        let truth = truth_of(&model, &names);
        let est_gamma = est.gamma.to_vec();
        let json = |v: &[f64]| {
            serde_json::to_string(
                &v.iter()
                    .map(|x| x.is_finite().then_some(*x))
                    .collect::<Vec<_>>(),
            )
            .unwrap_or_default()
        };
        let meta = BTreeMap::from([
            ("topic".to_string(), TOPIC_PARAMETER_ESTIMATE.to_string()),
            ("law".to_string(), exp.controller.law().to_string()),
            (
                "names".to_string(),
                serde_json::to_string(&names).unwrap_or_default(),
            ),
            ("true".to_string(), json(&truth)),
            ("initial".to_string(), json(est.values)),
            ("gamma".to_string(), json(&est_gamma)),
            (
                "lyapunov".to_string(),
                "V = ½ sᵀ M(q) s + ½ (â − π)ᵀ Γ⁻¹ (â − π), plant's M and π, Γ = 0 left out"
                    .to_string(),
            ),
        ]);
        log.metadata(ESTIMATE_METADATA, meta)?;
        let channel = log.add_channel(
            TOPIC_PARAMETER_ESTIMATE,
            ParameterEstimate::NAME,
            ParameterEstimate::DEF,
        )?;
        let data = Data::new(&model);
        Ok(Some(Self {
            channel,
            msg: ParameterEstimate {
                name: names.clone(),
                ..ParameterEstimate::default()
            },
            names,
            truth,
            gamma: est_gamma,
            model,
            data,
            period_ns: exp.period_ns,
        }))
    }

    /// The estimated parameters' names.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// `(V, ½ sᵀ M s, ½ ãᵀ Γ⁻¹ ã)` of `rec` (NaN when its sizes do not
    /// match the model and the names).
    pub fn lyapunov(&mut self, rec: &EstimateRecord) -> (f64, f64, f64) {
        let n = self.model.dof();
        if rec.dof as usize != n || rec.count as usize != self.names.len() {
            return (f64::NAN, f64::NAN, f64::NAN);
        }
        let s = rec.sliding();
        let m = dynamics::crba(&self.model, &mut self.data, rec.q());
        let mut kinetic = 0.0;
        for i in 0..n {
            for j in 0..n {
                kinetic += s[i] * m[(i, j)] * s[j];
            }
        }
        kinetic *= 0.5;
        let parameter = 0.5
            * rec
                .estimate()
                .iter()
                .zip(&self.truth)
                .zip(&self.gamma)
                .filter(|(_, g)| **g > 0.0)
                .map(|((a, p), g)| (a - p) * (a - p) / g)
                .sum::<f64>();
        (kinetic + parameter, kinetic, parameter)
    }

    /// Writes `rec` as a message (publish time: when the command was
    /// sent).
    pub fn write<W: Write + Seek>(
        &mut self,
        log: &mut McapLog<W>,
        rec: &EstimateRecord,
    ) -> Result<(), LogError> {
        let (v, kinetic, parameter) = self.lyapunov(rec);
        let t = rec.answers_seq.saturating_mul(self.period_ns);
        let mut msg = std::mem::take(&mut self.msg);
        msg.header = Header {
            stamp: Time::from_ns(t),
            frame_id: String::new(),
        };
        msg.answers_seq = rec.answers_seq;
        msg.estimate.clear();
        msg.estimate.extend_from_slice(rec.estimate());
        msg.sliding.clear();
        msg.sliding.extend_from_slice(rec.sliding());
        msg.lyapunov = v;
        msg.lyapunov_kinetic = kinetic;
        msg.lyapunov_parameter = parameter;
        let r = log.write_message(
            self.channel,
            TOPIC_PARAMETER_ESTIMATE,
            rec.log_seq,
            t,
            rec.t_sent_ns,
            &msg,
        );
        self.msg = msg;
        r
    }
}

/// `model`'s value of the parameter `"<joint>.<parameter>"` (NaN if the
/// model has no such joint or parameter).
fn true_value(model: &Model, name: &str) -> f64 {
    let Some((joint, param)) = name.rsplit_once('.') else {
        return f64::NAN;
    };
    match (
        model.joint_index(joint),
        PARAMETER_NAMES.iter().position(|p| *p == param),
    ) {
        (Some(j), Some(k)) => model.bodies[j].to_parameters()[k],
        _ => f64::NAN,
    }
}

fn truth_of(model: &Model, names: &[String]) -> Vec<f64> {
    names.iter().map(|n| true_value(model, n)).collect()
}
