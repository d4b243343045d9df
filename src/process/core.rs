//! One tick of each loop, free of transport and timing: the plant side
//! ([`PlantCore`]) turns the command answering state k−1 into state k, the
//! controller side ([`ControllerCore`]) turns a state into its command. The
//! IPC loops in [`super::plant`] / [`super::controller`] wrap them, and
//! [`run_lockstep_in_process`] chains them directly, which is the same
//! computation as a lockstep run over IPC and is what the closed-loop tests
//! use. Nothing here allocates after construction.

use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::config::Experiment;
use crate::control::{self, ControlOutput, Controller};
use crate::dynamics::{self, Data, ik::rotation_log};
use crate::ipc::{CommandMsg, StateMsg, command_flags, state_flags};
use crate::sim::Plant;

/// Running tracking-error statistics (RMS, max, final) from the commands'
/// references against the plant's own state, after `skip_until` seconds.
#[derive(Clone, Debug)]
pub struct TrackingStats {
    skip_until: f64,
    samples: u64,
    joint_sq: DVector<f64>,
    joint_max: DVector<f64>,
    joint_final: DVector<f64>,
    cart_samples: u64,
    cart_sq: f64,
    cart_max: f64,
    rot_samples: u64,
    rot_sq: f64,
    rot_max: f64,
}

impl TrackingStats {
    pub fn new(n: usize, skip_until: f64) -> Self {
        Self {
            skip_until,
            samples: 0,
            joint_sq: DVector::zeros(n),
            joint_max: DVector::zeros(n),
            joint_final: DVector::zeros(n),
            cart_samples: 0,
            cart_sq: 0.0,
            cart_max: 0.0,
            rot_samples: 0,
            rot_sq: 0.0,
            rot_max: 0.0,
        }
    }

    fn joint(&mut self, t: f64, q_d: &[f64], q: &[f64]) {
        if t < self.skip_until {
            return;
        }
        self.samples += 1;
        for i in 0..q.len() {
            let e = q_d[i] - q[i];
            self.joint_sq[i] += e * e;
            self.joint_max[i] = self.joint_max[i].max(e.abs());
            self.joint_final[i] = e;
        }
    }

    fn cartesian(&mut self, t: f64, pos_err: f64, rot_err: Option<f64>) {
        if t < self.skip_until {
            return;
        }
        self.cart_samples += 1;
        self.cart_sq += pos_err * pos_err;
        self.cart_max = self.cart_max.max(pos_err);
        if let Some(r) = rot_err {
            self.rot_samples += 1;
            self.rot_sq += r * r;
            self.rot_max = self.rot_max.max(r);
        }
    }
}

/// End-of-run numbers of one experiment (printed by `run`, asserted by
/// tests).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub experiment: String,
    pub controller: String,
    pub ticks: u64,
    pub duration_s: f64,
    /// Ticks whose command answering the previous state was not there.
    pub missed_commands: u64,
    /// Ticks in which the plant clipped a torque to its effort limit.
    pub saturated_ticks: u64,
    /// Commands rejected because they held NaN or infinity.
    pub non_finite_commands: u64,
    /// Commands in which the controller's NaN guard fired.
    pub controller_guard_ticks: u64,
    pub joint_rms_error_rad: Vec<f64>,
    pub joint_max_error_rad: Vec<f64>,
    pub joint_final_error_rad: Vec<f64>,
    /// `None` for joint-space references. For Cartesian laws the joint
    /// errors above are against the null-space posture they report as q_d.
    pub cartesian_rms_error_m: Option<f64>,
    pub cartesian_max_error_m: Option<f64>,
    pub orientation_rms_error_rad: Option<f64>,
    pub orientation_max_error_rad: Option<f64>,
    /// Seconds excluded from the error statistics at the start.
    pub skip_transient_s: f64,
    pub final_q: Vec<f64>,
}

/// The plant side of the loop.
pub struct PlantCore {
    plant: Plant,
    period: f64,
    state: StateMsg,
    tau: DVector<f64>,
    stats: TrackingStats,
    fk: Data,
    missed: u64,
    saturated: u64,
    non_finite: u64,
    guard: u64,
    last_missed: bool,
    name: String,
    controller: String,
}

impl PlantCore {
    /// Plant at rest at the experiment's `q0`; `skip_transient` seconds are
    /// left out of the error statistics.
    pub fn new(exp: &Experiment, skip_transient: f64) -> Self {
        let model = exp.plant_model.clone();
        let n = model.dof();
        let fk = Data::new(&model);
        let plant = Plant::new(model, exp.plant, &exp.q0);
        let mut core = Self {
            plant,
            period: exp.period(),
            state: StateMsg::zeroed(),
            tau: DVector::zeros(n),
            stats: TrackingStats::new(n, skip_transient),
            fk,
            missed: 0,
            saturated: 0,
            non_finite: 0,
            guard: 0,
            last_missed: false,
            name: exp.name.clone(),
            controller: exp.controller.law().to_string(),
        };
        core.state.dof = n as u32;
        core.write_state(0);
        core
    }

    /// The state of the current tick (state 0 before the first `tick`).
    pub fn state(&self) -> &StateMsg {
        &self.state
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    fn write_state(&mut self, seq: u64) {
        let s = &mut self.state;
        s.seq = seq;
        s.t_plant = seq as f64 * self.period;
        let n = self.plant.q.len();
        s.q[..n].copy_from_slice(self.plant.q.as_slice());
        s.qd[..n].copy_from_slice(self.plant.qd.as_slice());
        s.tau_applied[..n].copy_from_slice(self.plant.tau_applied.as_slice());
    }

    /// One plant tick: applies `cmd` (which must answer the current state;
    /// anything else counts as a missed command and the previous torque is
    /// held), integrates one period and returns state k+1 with
    /// `t_pub_ns` stamped.
    pub fn tick(&mut self, cmd: Option<&CommandMsg>, t_pub_ns: u64) -> &StateMsg {
        let n = self.plant.q.len();
        self.last_missed = false;
        match cmd {
            Some(c) if c.answers_seq == self.state.seq && c.dof as usize == n => {
                self.tau.as_mut_slice().copy_from_slice(&c.tau[..n]);
                if c.flags & command_flags::NONFINITE_GUARD != 0 {
                    self.guard += 1;
                }
                self.record_tracking(c);
            }
            _ => {
                self.missed += 1;
                self.last_missed = true;
            }
        }
        let report = self.plant.step(self.tau.as_slice(), self.period);
        self.saturated += report.saturated as u64;
        self.non_finite += report.non_finite as u64;
        let seq = self.state.seq + 1;
        self.write_state(seq);
        self.state.flags = if report.saturated {
            state_flags::SATURATED
        } else {
            0
        };
        self.state.t_pub_ns = t_pub_ns;
        &self.state
    }

    /// The last [`tick`](Self::tick) had no command answering its state
    /// (the previous torque was held).
    pub fn last_missed(&self) -> bool {
        self.last_missed
    }

    /// Marks the current state as the last of the run.
    pub fn mark_final(&mut self) -> &StateMsg {
        self.state.flags |= state_flags::FINAL;
        &self.state
    }

    /// Error of the reference the command tracked at the state it answers
    /// (the plant's current state, before integrating).
    fn record_tracking(&mut self, c: &CommandMsg) {
        let t = self.state.t_plant;
        let n = self.plant.q.len();
        self.stats.joint(t, &c.q_d[..n], self.plant.q.as_slice());
        if let Some((x, quat)) = c.cartesian() {
            let m = self.plant.model();
            dynamics::forward_kinematics(m, &mut self.fk, self.plant.q.as_slice());
            let f = self.fk.o_m_f[m.ee_frame];
            let pos = (Vector3::from(x) - f.trans).norm();
            let rot = (c.flags & command_flags::ORIENTATION != 0).then(|| {
                let rd = UnitQuaternion::from_quaternion(Quaternion::new(
                    quat[3], quat[0], quat[1], quat[2],
                ));
                rotation_log(&(rd.to_rotation_matrix().matrix() * f.rot.transpose())).norm()
            });
            self.stats.cartesian(t, pos, rot);
        }
    }

    /// The numbers of the run so far.
    pub fn summary(&self) -> Summary {
        let s = &self.stats;
        let k = s.samples.max(1) as f64;
        let c = s.cart_samples.max(1) as f64;
        let cart = s.cart_samples > 0;
        Summary {
            experiment: self.name.clone(),
            controller: self.controller.clone(),
            ticks: self.state.seq,
            duration_s: self.state.t_plant,
            missed_commands: self.missed,
            saturated_ticks: self.saturated,
            non_finite_commands: self.non_finite,
            controller_guard_ticks: self.guard,
            joint_rms_error_rad: s.joint_sq.iter().map(|v| (v / k).sqrt()).collect(),
            joint_max_error_rad: s.joint_max.iter().copied().collect(),
            joint_final_error_rad: s.joint_final.iter().copied().collect(),
            cartesian_rms_error_m: cart.then(|| (s.cart_sq / c).sqrt()),
            cartesian_max_error_m: cart.then_some(s.cart_max),
            orientation_rms_error_rad: (s.rot_samples > 0)
                .then(|| (s.rot_sq / s.rot_samples as f64).sqrt()),
            orientation_max_error_rad: (s.rot_samples > 0).then_some(s.rot_max),
            skip_transient_s: s.skip_until,
            final_q: self.plant.q.iter().copied().collect(),
        }
    }
}

/// The controller side of the loop.
pub struct ControllerCore {
    controller: Box<dyn Controller>,
    out: ControlOutput,
    cmd: CommandMsg,
}

impl ControllerCore {
    pub fn new(controller: Box<dyn Controller>) -> Self {
        let n = controller.dof();
        Self {
            controller,
            out: ControlOutput::new(n),
            cmd: CommandMsg::zeroed(),
        }
    }

    pub fn name(&self) -> &'static str {
        self.controller.name()
    }

    /// The last control output (for inspection).
    pub fn output(&self) -> &ControlOutput {
        &self.out
    }

    /// Computes the command answering `state`, received at `received_ns`.
    /// The caller stamps `t_sent_ns` just before publishing.
    pub fn answer(&mut self, state: &StateMsg, received_ns: u64) -> &mut CommandMsg {
        let n = self.out.dof();
        self.controller
            .compute(state.t_plant, &state.q[..n], &state.qd[..n], &mut self.out);
        let c = &mut self.cmd;
        *c = CommandMsg::answering(state, received_ns);
        c.dof = n as u32;
        c.tau[..n].copy_from_slice(self.out.tau.as_slice());
        c.q_d[..n].copy_from_slice(self.out.q_d.as_slice());
        c.qd_d[..n].copy_from_slice(self.out.qd_d.as_slice());
        if let Some((p, r)) = self.out.x_d() {
            c.set_cartesian([p.x, p.y, p.z], [r.i, r.j, r.k, r.w]);
        }
        let orientation = if self.out.x_d_tracks_orientation {
            command_flags::ORIENTATION
        } else {
            0
        };
        let f = self.out.flags;
        let map = [
            (control::SATURATED, command_flags::SATURATED),
            (control::SINGULAR, command_flags::SINGULAR),
            (control::NONFINITE_GUARD, command_flags::NONFINITE_GUARD),
            (control::IK_FAILED, command_flags::IK_FAILED),
        ];
        c.flags = map
            .iter()
            .filter(|(a, _)| f & a != 0)
            .fold(orientation, |acc, (_, b)| acc | b);
        c
    }
}

/// Runs an experiment's closed loop in this thread, plant and controller
/// chained directly (the lockstep semantics without transport): the command
/// answering state k is applied at tick k+1. Bit-reproducible.
pub fn run_lockstep_in_process(
    exp: &Experiment,
    skip_transient: f64,
) -> Result<Summary, crate::config::BuildError> {
    let mut plant = PlantCore::new(exp, skip_transient);
    let mut ctrl = ControllerCore::new(exp.build_controller()?);
    for _ in 0..exp.ticks {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        plant.tick(Some(&cmd), 0);
    }
    Ok(plant.summary())
}
