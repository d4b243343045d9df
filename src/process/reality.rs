//! The [`crate::reality`] models inside the plant's tick
//! ([`super::core::PlantCore`]): the link's two directions, the payload
//! changes, the actuators, and the sensing that turns the plant's true
//! state into the measured state the controller gets. Nothing here
//! allocates after [`PlantReality::new`].
//!
//! The link keeps the protocol intact: a state keeps its `seq` (the
//! controller answers it as always) and carries the measured content of
//! `seq − delay`; a command that comes out of the command direction `a`
//! ticks late is classified against the state it answered then. A state
//! lost on the way is still published over IPC (the transport knows
//! nothing of the link) but its answer is discarded, so the plant sees
//! exactly what a lost state causes: no command for it. Both are counted
//! as injected ([`RealityCounts`]), apart from the timing misses.

use nalgebra::Vector3;
use serde::Serialize;

use crate::ipc::{CommandMsg, MAX_DOF, StateMsg};
use crate::model::JointKind;
use crate::reality::{
    Actuator, COMMAND_LINK_STREAM, DelayLine, Delivery, FtSensing, JointSensing, PayloadSchedule,
    Reality, Rng, STATE_LINK_STREAM,
};
use crate::sim::Plant;

/// What the controller is sent of one state: the measured content.
#[derive(Clone, Copy, Debug)]
struct Measured {
    q: [f64; MAX_DOF],
    qd: [f64; MAX_DOF],
    wrench: [f64; 6],
}

/// The injected imperfections of a run so far (the end-of-run summary's).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RealityCounts {
    /// States the link lost or delivered late past a newer one (their
    /// answers were discarded).
    pub injected_state_losses: u64,
    /// Commands the link lost.
    pub injected_command_losses: u64,
    /// Ticks at which nothing came out of the command direction (its
    /// losses, its delay, and the timing misses fed into it).
    pub command_gap_ticks: u64,
    /// Payload changes applied.
    pub payload_changes: u64,
    /// RMS of measured − true `q` and `q̇` per joint, over every state.
    pub q_estimation_rms: Vec<f64>,
    pub qd_estimation_rms: Vec<f64>,
    /// Mean of the sensed − contact wrench (bias and tool weight seen).
    pub wrench_bias_seen: Option<[f64; 6]>,
}

/// The models of one plant.
pub struct PlantReality {
    actuator: Option<Actuator>,
    joints: Option<JointSensing>,
    ft: Option<FtSensing>,
    gravity: Vector3<f64>,
    payload: PayloadSchedule,
    state_link: Option<DelayLine<Measured>>,
    command_link: Option<DelayLine<CommandMsg>>,
    /// The content last delivered to the controller.
    delivered: Measured,
    /// The current state's content was not delivered: drop its answer.
    state_lost: bool,
    counts: RealityCounts,
    est_q_sq: Vec<f64>,
    est_qd_sq: Vec<f64>,
    wrench_sum: [f64; 6],
    samples: u64,
    this_tick_injected: bool,
}

impl PlantReality {
    /// The models of `reality` for `plant` at `period`; `None` when every
    /// model is off (the plant then runs exactly as without them).
    pub fn new(reality: &Reality, plant: &Plant, period: f64) -> Option<Self> {
        if reality.is_ideal() {
            return None;
        }
        let model = plant.model();
        let n = model.dof();
        let revolute: Vec<bool> = model
            .joints
            .iter()
            .map(|j| j.kind == JointKind::Revolute)
            .collect();
        Some(Self {
            actuator: (!reality.actuator.is_ideal())
                .then(|| Actuator::new(reality.actuator, n, period)),
            joints: reality
                .joints
                .clone()
                .filter(|j| !j.is_exact())
                .map(|j| JointSensing::new(j, &revolute, period)),
            ft: (!reality.ft.is_exact()).then(|| FtSensing::new(reality.ft.clone(), period)),
            gravity: model.gravity,
            payload: reality.payload.clone(),
            state_link: link(reality.link_state, reality.link_seed, STATE_LINK_STREAM),
            command_link: link(reality.link_command, reality.link_seed, COMMAND_LINK_STREAM),
            delivered: Measured {
                q: [0.0; MAX_DOF],
                qd: [0.0; MAX_DOF],
                wrench: [0.0; 6],
            },
            state_lost: false,
            counts: RealityCounts {
                q_estimation_rms: vec![0.0; n],
                qd_estimation_rms: vec![0.0; n],
                ..Default::default()
            },
            est_q_sq: vec![0.0; n],
            est_qd_sq: vec![0.0; n],
            wrench_sum: [0.0; 6],
            samples: 0,
            this_tick_injected: false,
        })
    }

    /// The command the plant classifies this tick, and the state `seq` it
    /// must answer: `arrived` (the transport's, answering state `seq`,
    /// `None` or stale on a timing miss: `timing_missed`) through the
    /// dropped answers of lost states and the command direction.
    pub fn command(
        &mut self,
        arrived: Option<&CommandMsg>,
        timing_missed: bool,
        seq: u64,
    ) -> (Option<CommandMsg>, u64) {
        self.this_tick_injected = false;
        let mut sent = arrived.filter(|_| !timing_missed).copied();
        if self.state_lost {
            self.state_lost = false;
            self.counts.injected_state_losses += 1;
            self.this_tick_injected = true;
            sent = None;
        }
        match &mut self.command_link {
            None => (sent, seq),
            Some(line) => {
                let lost_before = line.counts().lost;
                let out = line.pass(sent);
                if line.counts().lost != lost_before {
                    self.counts.injected_command_losses += 1;
                }
                match out {
                    Delivery::Packet { packet, age } => (Some(packet), seq - u64::from(age)),
                    Delivery::Nothing => {
                        self.counts.command_gap_ticks += 1;
                        self.this_tick_injected |= sent.is_some();
                        (None, seq)
                    }
                }
            }
        }
    }

    /// The last [`command`](Self::command) lost or held back a command
    /// that the transport delivered in time (an injected miss, not a
    /// timing one).
    pub fn injected_this_tick(&self) -> bool {
        self.this_tick_injected
    }

    /// Applies the payload change due at `tick`, if any (a prepared model
    /// swapped in). True when one was applied.
    pub fn payload_change(&mut self, tick: u64, plant: &mut Plant) -> bool {
        match self.payload.due(tick) {
            Some(c) => {
                plant.swap_model(&mut c.model, &mut c.data);
                self.counts.payload_changes += 1;
                true
            }
            None => false,
        }
    }

    /// The torque the actuators deliver for the command `tau`.
    pub fn actuate<'a>(&'a mut self, tau: &'a [f64]) -> &'a [f64] {
        match &mut self.actuator {
            Some(a) => a.apply(tau),
            None => tau,
        }
    }

    /// Writes the measured content of the plant's current (true) state
    /// into `state` (`q`, `qd`, `wrench`), through the state direction of
    /// the link.
    pub fn measure(&mut self, plant: &Plant, state: &mut StateMsg) {
        let n = plant.q.len();
        let mut m = Measured {
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            wrench: [0.0; 6],
        };
        match &mut self.joints {
            Some(j) => {
                j.measure(plant.q.as_slice(), plant.qd.as_slice());
                m.q[..n].copy_from_slice(&j.q);
                m.qd[..n].copy_from_slice(&j.qd);
            }
            None => {
                m.q[..n].copy_from_slice(plant.q.as_slice());
                m.qd[..n].copy_from_slice(plant.qd.as_slice());
            }
        }
        for i in 0..n {
            let (eq, ev) = (m.q[i] - plant.q[i], m.qd[i] - plant.qd[i]);
            self.est_q_sq[i] += eq * eq;
            self.est_qd_sq[i] += ev * ev;
        }
        if let Some(contact) = plant.sensor_wrench() {
            m.wrench = match &mut self.ft {
                Some(ft) => ft.measure(&contact, &plant.sensor_pose().rot, &self.gravity),
                None => contact,
            };
            for ((s, w), c) in self.wrench_sum.iter_mut().zip(&m.wrench).zip(&contact) {
                *s += w - c;
            }
        }
        self.samples += 1;
        let out = match &mut self.state_link {
            None => Some(m),
            Some(line) => match line.pass(Some(m)) {
                Delivery::Packet { packet, .. } => Some(packet),
                // the first ticks of a delay: the initial state stands in
                Delivery::Nothing if self.samples <= u64::from(line.config().delay.max) => {
                    Some(if self.samples == 1 { m } else { self.delivered })
                }
                Delivery::Nothing => None,
            },
        };
        match out {
            Some(c) => self.delivered = c,
            None => self.state_lost = true,
        }
        let d = &self.delivered;
        state.q[..n].copy_from_slice(&d.q[..n]);
        state.qd[..n].copy_from_slice(&d.qd[..n]);
        state.wrench = d.wrench;
    }

    /// The counts so far (allocates: for the end-of-run summary).
    pub fn counts(&self) -> RealityCounts {
        let k = self.samples.max(1) as f64;
        let mut c = self.counts.clone();
        c.q_estimation_rms = self.est_q_sq.iter().map(|s| (s / k).sqrt()).collect();
        c.qd_estimation_rms = self.est_qd_sq.iter().map(|s| (s / k).sqrt()).collect();
        c.wrench_bias_seen = self.ft.as_ref().map(|_| self.wrench_sum.map(|s| s / k));
        c
    }
}

/// A direction of the link, `None` when it is perfect.
fn link<T: Copy>(d: crate::reality::LinkDirection, seed: u64, stream: u64) -> Option<DelayLine<T>> {
    (!d.is_perfect()).then(|| DelayLine::new(d, Rng::new(seed, stream)))
}

/// `[controller_model.tool]` on the controller's side: the tool's weight
/// as the controller believes it, subtracted from every sensed wrench at
/// the measured `q` ([`crate::reality::tool_wrench`] at the sensor frame
/// of the controller's model). Allocation-free after construction.
pub struct ToolCompensation {
    tool: crate::reality::Tool,
    model: crate::model::Model,
    data: crate::dynamics::Data,
    frame: usize,
}

impl ToolCompensation {
    pub fn new(tool: crate::reality::Tool, model: &crate::model::Model, frame: usize) -> Self {
        Self {
            tool,
            data: crate::dynamics::Data::new(model),
            model: model.clone(),
            frame,
        }
    }

    /// `wrench` minus the tool's weight at the joint positions `q`.
    pub fn compensate(&mut self, wrench: &mut [f64; 6], q: &[f64]) {
        crate::dynamics::forward_kinematics(&self.model, &mut self.data, q);
        let rot = self.data.o_m_f[self.frame].rot;
        let t = crate::reality::tool_wrench(&self.tool, &rot, &self.model.gravity);
        for i in 0..6 {
            wrench[i] -= t[i];
        }
    }
}
