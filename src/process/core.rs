//! One tick of each loop, free of transport and timing: the plant side
//! ([`PlantCore`]) turns the command answering state k−1 into state k, the
//! controller side ([`ControllerCore`]) turns a state into its command. The
//! IPC loops in [`super::loops`] ([`PlantLoop`](super::loops::PlantLoop),
//! [`ControllerLoop`](super::loops::ControllerLoop)) wrap them, and
//! [`run_lockstep_in_process`] chains them directly, which is the same
//! computation as a lockstep run over IPC and is what the closed-loop tests
//! use. Nothing here allocates after construction.
//!
//! Each core takes the sections of the experiment it needs
//! ([`PlantSetup`], a built [`Controller`]); [`PlantSetup::of`] and
//! [`Experiment::build_controller`] assemble them.

use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::config::Experiment;
use crate::control::{self, ControlOutput, Controller};
use crate::dynamics::{self, Data, ik::rotation_log};
use crate::ipc::telemetry::{ContactRecord, ControllerRecord, record_flags};
use crate::ipc::{
    CommandMsg, Handshake, PROTOCOL_VERSION, StateMsg, command_flags, experiment_hash, state_flags,
};
use crate::model::Model;
use crate::safety::{Action, CommandVerdict, SafeModeReasons, Safety, SafetyState, Supervisor};
use crate::sim::{Environment, Plant, PlantOptions, StepReport};

/// The handshake a plant of `exp` publishes and a controller of `exp`
/// expects: experiment name, rate, DOF and the fingerprint of the *plant's*
/// model as the experiment defines it.
pub fn handshake_of(exp: &Experiment) -> Handshake {
    Handshake {
        experiment_hash: experiment_hash(&exp.name),
        period_ns: exp.period_ns,
        dof: exp.plant_model.dof() as u32,
        model_fingerprint: exp.plant_model.fingerprint(),
        protocol_version: PROTOCOL_VERSION,
    }
}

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
    /// Commands rejected because a torque exceeded
    /// [`OUT_OF_RANGE_FACTOR`](crate::safety::OUT_OF_RANGE_FACTOR) × its effort limit.
    pub out_of_range_commands: u64,
    /// Times the plant entered safe mode, and why.
    pub safe_mode_entries: u64,
    pub safe_mode_reasons: SafeModeReasons,
    /// Ticks spent in safe mode (reaction torque applied).
    pub safe_mode_ticks: u64,
    /// Tick of the first entry.
    pub first_safe_mode_tick: Option<u64>,
    /// The run ended in safe mode.
    pub ended_in_safe_mode: bool,
    /// Deaths of the controller's process seen by dead-node detection.
    pub controller_deaths: u64,
    /// Ticks the plant held the torque or reacted for want of a good
    /// command: the timing misses above plus what the link injected
    /// (equal to `missed_commands` without `[link]`).
    pub commands_not_applied: u64,
    /// What the reality models injected and the estimation errors
    /// (`None` without them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reality: Option<super::reality::RealityCounts>,
}

/// The sections of an experiment a [`PlantCore`] runs:
/// [`PlantSetup::of`] assembles them from an [`Experiment`].
#[derive(Clone, Copy, Debug)]
pub struct PlantSetup<'a> {
    /// The plant's model (payload included).
    pub model: &'a Model,
    pub options: PlantOptions,
    /// Initial joint positions (the plant starts at rest).
    pub q0: &'a [f64],
    /// Plant period [s].
    pub period: f64,
    pub safety: &'a Safety,
    /// What every state carries ([`handshake_of`]).
    pub handshake: Handshake,
    /// Experiment name and control law, for the [`Summary`].
    pub experiment: &'a str,
    pub controller: &'a str,
    /// Contact planes (empty: free space).
    pub environment: &'a Environment,
    /// The force/torque sensor's frame (index in the model's frames).
    pub sensor_frame: Option<usize>,
    /// The link, sensing, actuator and payload models.
    pub reality: &'a crate::reality::Reality,
}

impl<'a> PlantSetup<'a> {
    /// The plant of `exp`.
    pub fn of(exp: &'a Experiment) -> Self {
        Self {
            model: &exp.plant_model,
            options: exp.plant,
            q0: &exp.q0,
            period: exp.period(),
            safety: &exp.safety,
            handshake: handshake_of(exp),
            experiment: &exp.name,
            controller: exp.controller.law(),
            environment: &exp.environment,
            sensor_frame: exp.sensor_frame,
            reality: &exp.reality,
        }
    }
}

/// The plant side of the loop: one tick receives the command answering
/// the current state, lets the [`Supervisor`] classify it (watchdog and
/// safe mode, see [`crate::safety::supervisor`]), steps the plant with the
/// torque that results and publishes the next state.
///
/// In `Normal` a good command is applied; a missed one holds the previous
/// torque (until the watchdog fires). In `Safe` the reaction of
/// `[safety]` is applied and the state carries
/// [`state_flags::SAFE_MODE`].
pub struct PlantCore {
    plant: Plant,
    period: f64,
    state: StateMsg,
    tau: DVector<f64>,
    safety: Supervisor,
    stats: TrackingStats,
    fk: Data,
    /// The initial model, for the forward kinematics of the tracking
    /// error (a payload change swaps the plant's model, not its
    /// kinematics).
    fk_model: Model,
    reality: Option<super::reality::PlantReality>,
    timing_missed: u64,
    saturated: u64,
    guard: u64,
    last_missed: bool,
    name: String,
    controller: String,
}

impl PlantCore {
    /// Plant at rest at the setup's `q0`; `skip_transient` seconds are
    /// left out of the error statistics.
    pub fn new(setup: &PlantSetup<'_>, skip_transient: f64) -> Self {
        let model = setup.model.clone();
        let n = model.dof();
        let fk = Data::new(&model);
        let safety = Supervisor::new(setup.safety, &model);
        let fk_model = model.clone();
        let plant = Plant::new(model, setup.options, setup.q0)
            .with_environment(setup.environment.clone(), setup.sensor_frame);
        let reality = super::reality::PlantReality::new(setup.reality, &plant, setup.period);
        let mut core = Self {
            plant,
            fk_model,
            reality,
            timing_missed: 0,
            period: setup.period,
            state: StateMsg::zeroed(),
            tau: DVector::zeros(n),
            safety,
            stats: TrackingStats::new(n, skip_transient),
            fk,
            saturated: 0,
            guard: 0,
            last_missed: false,
            name: setup.experiment.to_string(),
            controller: setup.controller.to_string(),
        };
        core.state.set_handshake(&setup.handshake);
        core.write_state(0);
        if setup.sensor_frame.is_some() {
            core.state.flags |= state_flags::WRENCH_VALID;
        }
        core
    }

    /// The safety state machine's current state.
    pub fn safety_state(&self) -> SafetyState {
        self.safety.state()
    }

    /// In safe mode now.
    pub fn in_safe_mode(&self) -> bool {
        self.safety.in_safe_mode()
    }

    /// The [`events`](crate::safety::events) bits of the last [`tick`](Self::tick).
    pub fn last_events(&self) -> u32 {
        self.safety.events()
    }

    /// Dead-node detection found the controller dead: the next tick enters
    /// safe mode (reason
    /// [`ControllerDead`](crate::safety::SafeReason::ControllerDead)) unless already
    /// there. Real-time safe.
    pub fn controller_died(&mut self) {
        self.safety.controller_died();
    }

    /// The state of the current tick (state 0 before the first `tick`).
    pub fn state(&self) -> &StateMsg {
        &self.state
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// One plant tick: `cmd` is classified (it must answer the current
    /// state; anything else is a missed command and the previous torque is
    /// held), the plant is stepped one period with the torque the
    /// [`Supervisor`] decides, and state k+1 is returned (the caller
    /// stamps `t_pub_ns` when it publishes it).
    ///
    /// The events of the tick are in [`last_events`](Self::last_events).
    pub fn tick(&mut self, cmd: Option<&CommandMsg>) -> &StateMsg {
        let tick = self.state.seq + 1;
        let mut verdict = self.safety.classify(cmd, self.state.seq, &self.plant);
        self.last_missed = verdict.command == CommandVerdict::Missed;
        self.timing_missed += u64::from(self.last_missed);
        let delivered;
        let cmd = match &mut self.reality {
            Some(r) => {
                let (c, expected) = r.command(cmd, self.last_missed, self.state.seq);
                delivered = c;
                verdict = self
                    .safety
                    .classify(delivered.as_ref(), expected, &self.plant);
                r.payload_change(self.state.seq, &mut self.plant);
                delivered.as_ref()
            }
            None => cmd,
        };
        let good = cmd.filter(|_| verdict.command == CommandVerdict::Good);
        if let Some(c) = good {
            self.record_command(c);
        }
        let tau = match self.safety.advance(verdict, tick) {
            Action::React => self.safety.reaction_torque(&mut self.plant),
            Action::Apply => {
                if let Some(c) = good {
                    let n = self.tau.len();
                    self.tau.as_mut_slice().copy_from_slice(&c.tau[..n]);
                }
                self.tau.as_slice()
            }
            Action::Hold => self.tau.as_slice(),
        };
        let tau = match &mut self.reality {
            Some(r) => r.actuate(tau),
            None => tau,
        };
        let report = self.plant.step(tau, self.period);
        self.publish(tick, report)
    }

    fn write_state(&mut self, seq: u64) {
        let s = &mut self.state;
        s.seq = seq;
        s.t_plant = seq as f64 * self.period;
        let n = self.plant.q.len();
        s.q[..n].copy_from_slice(self.plant.q.as_slice());
        s.qd[..n].copy_from_slice(self.plant.qd.as_slice());
        s.tau_applied[..n].copy_from_slice(self.plant.tau_applied.as_slice());
        s.wrench = self.plant.sensor_wrench().unwrap_or([0.0; 6]);
        if let Some(r) = &mut self.reality {
            r.measure(&self.plant, s);
        }
    }

    /// State `tick` after a step: positions, flags, the counts.
    fn publish(&mut self, tick: u64, report: StepReport) -> &StateMsg {
        self.saturated += report.saturated as u64;
        self.write_state(tick);
        let mut flags = 0;
        if report.saturated {
            flags |= state_flags::SATURATED;
        }
        if self.in_safe_mode() {
            flags |= state_flags::SAFE_MODE;
        }
        if self.plant.sensor_wrench().is_some() {
            flags |= state_flags::WRENCH_VALID;
        }
        self.state.flags = flags;
        &self.state
    }

    /// The plant's true contact with each plane at the current state (for
    /// its telemetry record). Allocation-free.
    pub fn contact_record(&self) -> ContactRecord {
        ContactRecord::of(self.plant.contacts())
    }

    /// The plant's true `τ_ext = Σ_c J_cᵀ F_c` at the current state
    /// ([`Plant::contact_torque`](crate::sim::Plant::contact_torque)), the
    /// first `dof` entries (for its telemetry record). Allocation-free.
    pub fn tau_ext_record(&self) -> [f64; crate::ipc::MAX_DOF] {
        let mut r = [0.0; crate::ipc::MAX_DOF];
        let t = self.plant.contact_torque();
        let n = t.len().min(crate::ipc::MAX_DOF);
        r[..n].copy_from_slice(&t[..n]);
        r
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

    /// A good command: its controller's NaN guard, and the error of the
    /// reference it tracked at the state it answers (the plant's current
    /// state, before integrating).
    fn record_command(&mut self, c: &CommandMsg) {
        if c.flags & command_flags::NONFINITE_GUARD != 0 {
            self.guard += 1;
        }
        let t = self.state.t_plant;
        let n = self.plant.q.len();
        self.stats.joint(t, &c.q_d[..n], self.plant.q.as_slice());
        if let Some((x, quat)) = c.cartesian() {
            let m = &self.fk_model;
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
        let safety = self.safety.counts();
        Summary {
            experiment: self.name.clone(),
            controller: self.controller.clone(),
            ticks: self.state.seq,
            duration_s: self.state.t_plant,
            missed_commands: self.timing_missed,
            commands_not_applied: safety.missed,
            reality: self.reality.as_ref().map(|r| r.counts()),
            saturated_ticks: self.saturated,
            non_finite_commands: safety.non_finite,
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
            out_of_range_commands: safety.out_of_range,
            safe_mode_entries: safety.entries,
            safe_mode_reasons: safety.reasons,
            safe_mode_ticks: safety.safe_ticks,
            first_safe_mode_tick: safety.first_entry,
            ended_in_safe_mode: self.in_safe_mode(),
            controller_deaths: safety.controller_deaths,
        }
    }
}

/// The controller side of the loop.
pub struct ControllerCore {
    controller: Box<dyn Controller>,
    out: ControlOutput,
    cmd: CommandMsg,
    /// `[observer]`: updated from every state before the law runs.
    observer: Option<control::MomentumObserver>,
    /// `[sensor]`'s frame: the states' wrench is passed to the law.
    sensor_frame: Option<usize>,
    /// `[controller_model.tool]`: subtracted from the sensed wrench.
    tool: Option<super::reality::ToolCompensation>,
    /// The wrench handed to the law at the last answer (compensated).
    last_wrench: Option<[f64; 6]>,
}

impl ControllerCore {
    pub fn new(controller: Box<dyn Controller>) -> Self {
        let n = controller.dof();
        Self {
            controller,
            out: ControlOutput::new(n),
            // The stop request before the first answer speaks the protocol too.
            cmd: CommandMsg {
                protocol_version: PROTOCOL_VERSION,
                ..CommandMsg::zeroed()
            },
            observer: None,
            sensor_frame: None,
            tool: None,
            last_wrench: None,
        }
    }

    /// The core of `exp`: its controller and, with `[observer]` (or a law
    /// that needs it), the momentum observer of `τ_ext`.
    pub fn of(exp: &Experiment) -> Result<Self, crate::config::BuildError> {
        let mut core = Self::new(exp.build_controller()?);
        core.observer = exp.build_observer();
        core.sensor_frame = exp.sensor_frame;
        core.tool = exp
            .reality
            .controller_tool
            .zip(exp.sensor_frame)
            .map(|(t, f)| super::reality::ToolCompensation::new(t, &exp.controller_model, f));
        Ok(core)
    }

    /// The observer's estimate of `τ_ext` at the last answered state.
    pub fn tau_ext_estimate(&self) -> Option<&[f64]> {
        self.observer.as_ref().map(|o| o.estimate().as_slice())
    }

    /// The fields of a [`ControllerRecord`] beyond the command: the
    /// manipulability, the observer's estimate, the force reference and
    /// feedback of force-controlled laws.
    pub fn fill_record(&self, rec: &mut ControllerRecord) {
        let o = &self.out;
        rec.manipulability = o.manipulability;
        rec.contact_flags = 0;
        if let Some(r) = self.tau_ext_estimate() {
            let n = r.len().min(crate::ipc::MAX_DOF);
            rec.tau_ext_estimate[..n].copy_from_slice(&r[..n]);
            rec.contact_flags |= record_flags::OBSERVER;
        }
        if o.has_force {
            rec.force_ref.copy_from_slice(o.force_ref.as_slice());
            rec.force_feedback
                .copy_from_slice(o.force_feedback.as_slice());
            rec.contact_flags |= record_flags::FORCE;
            if o.in_contact {
                rec.contact_flags |= record_flags::IN_CONTACT;
            }
        }
    }

    pub fn name(&self) -> &'static str {
        self.controller.name()
    }

    /// The wrench the law got at the last answer: the sensed one, minus
    /// the tool of `[controller_model.tool]` if the controller knows one.
    pub fn last_wrench(&self) -> Option<[f64; 6]> {
        self.last_wrench
    }

    /// The last control output (for inspection).
    pub fn output(&self) -> &ControlOutput {
        &self.out
    }

    /// The law's parameter estimate, if it has one (`law = "adaptive"`).
    pub fn parameter_estimate(&self) -> Option<control::ParameterEstimate<'_>> {
        self.controller.parameter_estimate()
    }

    /// The request to end the run that a controller stopped by SIGINT or
    /// SIGTERM publishes: its last command with [`command_flags::STOP`]
    /// (never applied; the plant ends the run on it).
    pub fn stop_request(&mut self) -> &mut CommandMsg {
        self.cmd.flags |= command_flags::STOP;
        &mut self.cmd
    }

    /// Computes the command answering `state`, received at `received_ns`.
    /// The caller stamps `t_sent_ns` just before publishing.
    pub fn answer(&mut self, state: &StateMsg, received_ns: u64) -> &mut CommandMsg {
        let n = self.out.dof();
        let (q, qd) = (&state.q[..n], &state.qd[..n]);
        let tau_ext = self.observer.as_mut().map(|o| {
            o.update(state.t_plant, q, qd, &state.tau_applied[..n])
                .as_slice()
        });
        let mut sensed = state.sensor_wrench();
        if let (Some(w), Some(tool)) = (sensed.as_mut(), self.tool.as_mut()) {
            tool.compensate(w, q);
        }
        self.last_wrench = sensed;
        let wrench = sensed
            .zip(self.sensor_frame)
            .map(|(wrench, frame)| control::SensorWrench { frame, wrench });
        self.controller.sense(&control::Sensed { tau_ext, wrench });
        self.controller.compute(state.t_plant, q, qd, &mut self.out);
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
    let mut plant = PlantCore::new(&PlantSetup::of(exp), skip_transient);
    let mut ctrl = ControllerCore::of(exp)?;
    for _ in 0..exp.ticks {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        plant.tick(Some(&cmd));
    }
    Ok(plant.summary())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ClockMode, Overrides};
    use crate::safety::{Reaction, Resume, SafeReason, events as plant_events};

    fn experiment(file: &str) -> Experiment {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(file);
        let over = Overrides {
            clock: Some(ClockMode::Lockstep),
            ..Overrides::default()
        };
        Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Plant and controller of the planar arm, `warm` good ticks done.
    fn pair(exp: &Experiment, warm: u64) -> (PlantCore, ControllerCore) {
        let mut p = PlantCore::new(&PlantSetup::of(exp), 0.0);
        let mut c = ControllerCore::new(exp.build_controller().unwrap());
        for _ in 0..warm {
            good_tick(&mut p, &mut c);
        }
        (p, c)
    }

    fn answer(p: &PlantCore, c: &mut ControllerCore) -> CommandMsg {
        let s = *p.state();
        *c.answer(&s, 0)
    }

    fn good_tick(p: &mut PlantCore, c: &mut ControllerCore) -> u32 {
        let cmd = answer(p, c);
        p.tick(Some(&cmd));
        p.last_events()
    }

    fn reason_of(events: u32) -> Option<SafeReason> {
        SafeReason::from_code(plant_events::reason_code(events))
    }

    #[test]
    fn watchdog_enters_after_n_missed_and_auto_resume_after_m_good() {
        let mut exp = experiment("planar2r_circle_computed_torque.toml");
        exp.safety.watchdog_ticks = 3;
        let m = exp.safety.resume_ticks;
        let (mut p, mut c) = pair(&exp, 50);
        // two misses hold the last torque, the third enters safe mode
        for _ in 0..2 {
            p.tick(None);
            assert!(!p.in_safe_mode() && p.last_events() == 0);
            assert!(!p.state().has_flags(state_flags::SAFE_MODE));
        }
        // A stale answer (to an older state) is a miss too.
        let mut stale = answer(&p, &mut c);
        stale.answers_seq -= 1;
        p.tick(Some(&stale));
        let entered = p.state().seq;
        let ev = p.last_events();
        assert!(ev & plant_events::SAFE_ENTER != 0, "{ev:#x}");
        assert_eq!(reason_of(ev), Some(SafeReason::Watchdog));
        assert!(p.state().has_flags(state_flags::SAFE_MODE));
        assert_eq!(
            p.safety_state(),
            SafetyState::Safe {
                reason: SafeReason::Watchdog,
                since_tick: entered,
                good: 0
            }
        );
        // m − 1 good commands keep it safe (torque = reaction), the m-th
        // resumes and is applied
        for _ in 0..m - 1 {
            let ev = good_tick(&mut p, &mut c);
            assert!(p.in_safe_mode() && ev & plant_events::SAFE_EXIT == 0);
        }
        let cmd = answer(&p, &mut c);
        p.tick(Some(&cmd));
        assert!(p.last_events() & plant_events::SAFE_EXIT != 0);
        assert!(!p.in_safe_mode() && !p.state().has_flags(state_flags::SAFE_MODE));
        assert_eq!(p.plant().tau_applied.as_slice(), &cmd.tau[..2]);
        let s = p.summary();
        assert_eq!(s.safe_mode_entries, 1);
        assert_eq!(s.safe_mode_reasons.watchdog, 1);
        assert_eq!(s.safe_mode_ticks, m as u64);
        assert_eq!(s.first_safe_mode_tick, Some(entered));
        assert_eq!(s.missed_commands, 3);
        assert!(!s.ended_in_safe_mode);
    }

    #[test]
    fn the_default_watchdog_holds_the_last_torque_for_20_ms() {
        for (rate_hz, n) in [(1000.0, 20), (10_000.0, 200)] {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("configs/planar2r_circle_computed_torque.toml");
            let over = Overrides {
                clock: Some(ClockMode::Lockstep),
                rate_hz: Some(rate_hz),
                ..Overrides::default()
            };
            let exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(exp.safety.watchdog_ticks, n, "{rate_hz} Hz");
            let (mut p, _) = pair(&exp, 50);
            let held = p.plant().tau_applied.clone();
            for _ in 0..n - 1 {
                p.tick(None);
                assert!(!p.in_safe_mode() && p.last_events() == 0);
                assert_eq!(p.plant().tau_applied, held);
            }
            p.tick(None);
            assert_eq!(reason_of(p.last_events()), Some(SafeReason::Watchdog));
            assert_eq!(p.summary().first_safe_mode_tick, Some(50 + n as u64));
        }
    }

    #[test]
    fn a_bad_good_command_resets_the_resume_count() {
        let mut exp = experiment("planar2r_circle_computed_torque.toml");
        exp.safety.watchdog_ticks = 3;
        let m = exp.safety.resume_ticks;
        let (mut p, mut c) = pair(&exp, 10);
        for _ in 0..3 {
            p.tick(None);
        }
        assert!(p.in_safe_mode());
        for _ in 0..m - 1 {
            good_tick(&mut p, &mut c);
        }
        p.tick(None); // one miss: start counting again
        for _ in 0..m - 1 {
            good_tick(&mut p, &mut c);
            assert!(p.in_safe_mode());
        }
        good_tick(&mut p, &mut c);
        assert!(!p.in_safe_mode());
        assert_eq!(p.summary().safe_mode_entries, 1);
    }

    #[test]
    fn nan_and_out_of_range_commands_never_reach_the_integrator() {
        let exp = experiment("planar2r_circle_computed_torque.toml");
        let (mut p, mut c) = pair(&exp, 10);
        let mut cmd = answer(&p, &mut c);
        cmd.tau[1] = f64::NAN;
        p.tick(Some(&cmd));
        let ev = p.last_events();
        assert!(ev & plant_events::REJECTED_NON_FINITE != 0);
        assert_eq!(reason_of(ev), Some(SafeReason::NonFinite));
        assert!(p.plant().tau_applied.iter().all(|t| t.is_finite()));
        assert!(p.state().q().iter().all(|q| q.is_finite()));
        // an infinite torque while already safe: rejected, counted
        let mut cmd = answer(&p, &mut c);
        cmd.tau[0] = f64::NEG_INFINITY;
        p.tick(Some(&cmd));
        assert!(p.last_events() & plant_events::REJECTED_NON_FINITE != 0);
        assert_eq!(p.summary().non_finite_commands, 2);
        assert_eq!(p.summary().safe_mode_entries, 1);

        // Out of range: 1.5× the effort limit is clipped (saturation), 3×
        // is rejected.
        let (mut p, mut c) = pair(&exp, 10);
        let effort = exp.plant_model.joints[0].limits.effort;
        let mut cmd = answer(&p, &mut c);
        cmd.tau[0] = 1.5 * effort;
        p.tick(Some(&cmd));
        assert!(!p.in_safe_mode());
        assert!(p.state().has_flags(state_flags::SATURATED));
        assert_eq!(p.plant().tau_applied[0], effort);
        let mut cmd = answer(&p, &mut c);
        cmd.tau[0] = -3.0 * effort;
        p.tick(Some(&cmd));
        assert_eq!(reason_of(p.last_events()), Some(SafeReason::OutOfRange));
        assert_eq!(p.summary().out_of_range_commands, 1);
        assert!(p.plant().tau_applied[0].abs() < effort);
    }

    #[test]
    fn resume_never_stays_safe_to_the_end() {
        let mut exp = experiment("planar2r_circle_computed_torque.toml");
        exp.safety.resume = Resume::Never;
        let (mut p, mut c) = pair(&exp, 10);
        let mut cmd = answer(&p, &mut c);
        cmd.tau[0] = f64::NAN;
        p.tick(Some(&cmd));
        for _ in 0..200 {
            good_tick(&mut p, &mut c);
            assert!(p.in_safe_mode());
        }
        let s = p.summary();
        assert!(s.ended_in_safe_mode);
        assert_eq!(s.safe_mode_ticks, 201);
    }

    #[test]
    fn a_dead_controller_enters_safe_mode_at_once() {
        let exp = experiment("planar2r_circle_computed_torque.toml");
        let (mut p, mut c) = pair(&exp, 10);
        p.controller_died();
        good_tick(&mut p, &mut c);
        let ev = p.last_events();
        assert!(ev & plant_events::CONTROLLER_DEAD != 0 && ev & plant_events::SAFE_ENTER != 0);
        assert_eq!(reason_of(ev), Some(SafeReason::ControllerDead));
        // already safe: another death is an event, not an entry
        p.controller_died();
        p.tick(None);
        assert!(p.last_events() & plant_events::CONTROLLER_DEAD != 0);
        assert!(p.last_events() & plant_events::SAFE_ENTER == 0);
        let s = p.summary();
        assert_eq!((s.safe_mode_entries, s.controller_deaths), (1, 2));
        assert_eq!(s.safe_mode_reasons.controller_dead, 1);
    }

    #[test]
    fn velocity_limit_triggers_and_blocks_resume() {
        let mut exp = experiment("planar2r_circle_computed_torque.toml");
        exp.plant_model.joints[0].limits.velocity = 1e-3;
        let (mut p, mut c) = pair(&exp, 0);
        let mut entered = None;
        for _ in 0..200 {
            let ev = good_tick(&mut p, &mut c);
            if ev & plant_events::SAFE_ENTER != 0 {
                entered = Some(p.state().seq);
                assert_eq!(reason_of(ev), Some(SafeReason::VelocityLimit));
            }
        }
        assert!(entered.is_some());
        // Without the trigger, the same run never enters safe mode.
        exp.safety.velocity_limit_trigger = false;
        let (p, _) = pair(&exp, 200);
        assert_eq!(p.summary().safe_mode_entries, 0);
    }

    #[test]
    fn reactions_damp_hold_and_let_fall() {
        // Start moving, then lose the controller: compare the reactions.
        let run = |reaction: Reaction| {
            let mut exp = experiment("planar2r_circle_computed_torque.toml");
            exp.safety.reaction = reaction;
            exp.safety.watchdog_ticks = 3;
            exp.safety.resume = Resume::Never;
            exp.safety.velocity_limit_trigger = false;
            let (mut p, _) = pair(&exp, 500);
            for _ in 0..3 {
                p.tick(None);
            }
            assert!(p.in_safe_mode());
            let q0 = p.state().q().to_vec();
            for _ in 0..1000 {
                p.tick(None);
            }
            let s = p.state();
            let moved = s
                .q()
                .iter()
                .zip(&q0)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let speed = s.qd().iter().map(|v| v.abs()).fold(0.0, f64::max);
            (moved, speed)
        };
        let (hold_moved, hold_speed) = run(Reaction::Hold);
        let (damp_moved, _) = run(Reaction::Damp);
        let (zero_moved, zero_speed) = run(Reaction::Zero);
        // hold: gravity compensated and damped, it stops where it was
        assert!(hold_speed < 1e-3, "hold speed {hold_speed}");
        assert!(hold_moved < damp_moved, "{hold_moved} vs {damp_moved}");
        // zero: free fall, the arm swings
        assert!(
            zero_moved > damp_moved && zero_speed > 0.1,
            "{zero_moved} {zero_speed}"
        );
    }

    #[test]
    fn the_state_carries_the_handshake() {
        let exp = experiment("panda_payload_mismatch.toml");
        assert!(exp.declares_model_mismatch());
        let p = PlantCore::new(&PlantSetup::of(&exp), 0.0);
        let h = p.state().handshake();
        assert_eq!(h, handshake_of(&exp));
        assert_eq!(h.dof, 7);
        assert_eq!(h.period_ns, 1_000_000);
        assert_eq!(h.model_fingerprint, exp.plant_model.fingerprint());
        // the plant model (with payload), not the controller's
        assert_ne!(h.model_fingerprint, exp.controller_model.fingerprint());
    }
}
