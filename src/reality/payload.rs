//! Payload changes during a run (`[[plant.payload_event]]`): at time `t`
//! a payload is attached to a frame, or the one at a frame released. The
//! Model/Data discipline is kept: every model the run will need is built
//! at setup ([`PayloadSchedule::build`]: the robot with the payloads
//! present after each event, lumped as `Payload::attach_to` does), and an
//! event only swaps the prepared model in (`sim::Plant::swap_model`) —
//! no allocation, no rebuild on the hot path. The structure (joints,
//! frames) never changes, so the plant's `Data` stays valid.
//!
//! An event takes effect at tick `k = round(t / h)`: the step from state
//! `k` to state `k + 1` runs on the new model. Whether the controller is
//! told (libfranka's `setLoad`) is the event's `tell_controller`.

use serde::Deserialize;

use crate::dynamics::Data;
use crate::model::{Model, Payload};

/// Attach or release.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PayloadAction {
    Attach,
    Release,
}

/// One `[[plant.payload_event]]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadEvent {
    /// Time of the event [s].
    pub t: f64,
    pub action: PayloadAction,
    /// The frame (default: the end effector).
    #[serde(default)]
    pub frame: Option<String>,
    /// Mass [kg] (attach only).
    #[serde(default)]
    pub mass: Option<f64>,
    /// Centre of mass in the frame [m] (attach only).
    #[serde(default)]
    pub com: Option<[f64; 3]>,
    /// Inertia about the COM, frame axes [kg m²] (attach only).
    #[serde(default)]
    pub inertia: Option<[[f64; 3]; 3]>,
    /// The controller's model changes too (libfranka's `setLoad`).
    #[serde(default)]
    pub tell_controller: bool,
}

/// One prepared change: the tick it happens and the plant's model after.
#[derive(Clone, Debug)]
pub struct ScheduledChange {
    pub tick: u64,
    pub action: PayloadAction,
    /// The frame's index.
    pub frame: usize,
    pub mass: f64,
    pub tell_controller: bool,
    /// The plant's model from this tick on, and its workspace (after a
    /// swap: the model and workspace before).
    pub model: Model,
    pub data: Data,
}

/// The prepared payload changes of a run, in time order.
#[derive(Clone, Debug, Default)]
pub struct PayloadSchedule {
    changes: Vec<ScheduledChange>,
    next: usize,
}

impl PayloadSchedule {
    /// Prepares the models of `events` for `robot` (without payload) that
    /// carries the `permanent` payloads (frame index, payload: a tool
    /// beyond the F/T sensor) and starts with `initial` (the
    /// `[plant.payload]`, which an event may release), at `period` for a
    /// run of `ticks` ticks. Errors: (event index, key, message).
    pub fn build(
        robot: &Model,
        permanent: &[(usize, Payload)],
        initial: Option<&Payload>,
        events: &[PayloadEvent],
        period: f64,
        ticks: u64,
    ) -> Result<Self, (usize, &'static str, String)> {
        let mut active: Vec<(usize, Payload)> = Vec::new();
        if let Some(p) = initial {
            let f = p
                .frame
                .as_ref()
                .and_then(|n| robot.frame_index(n))
                .unwrap_or(robot.ee_frame);
            active.push((f, p.clone()));
        }
        let mut changes = Vec::with_capacity(events.len());
        let mut last_tick = 0;
        let end = ticks as f64 * period;
        for (i, e) in events.iter().enumerate() {
            if !(e.t.is_finite() && e.t >= 0.0 && e.t <= end) {
                return Err((
                    i,
                    "t",
                    format!("{} s is outside the run (0 … {end} s)", e.t),
                ));
            }
            let tick = (e.t / period).round() as u64;
            if i > 0 && tick <= last_tick {
                return Err((
                    i,
                    "t",
                    "events must be in time order, at least one tick apart".into(),
                ));
            }
            last_tick = tick;
            let frame = match &e.frame {
                Some(name) => robot.frame_index(name).ok_or_else(|| {
                    let known: Vec<&str> = robot.frames.iter().map(|f| f.name.as_str()).collect();
                    (
                        i,
                        "frame",
                        format!("unknown frame {name:?}; known frames: {}", known.join(", ")),
                    )
                })?,
                None => robot.ee_frame,
            };
            let mass = match e.action {
                PayloadAction::Attach => {
                    let Some(mass) = e.mass else {
                        return Err((i, "mass", "an attach event needs the payload's mass".into()));
                    };
                    if active.iter().any(|(f, _)| *f == frame) {
                        return Err((
                            i,
                            "frame",
                            "a payload is already attached there: release it first".into(),
                        ));
                    }
                    active.push((
                        frame,
                        Payload {
                            mass,
                            com: e.com.unwrap_or([0.0; 3]),
                            inertia: e.inertia,
                            frame: Some(robot.frames[frame].name.clone()),
                        },
                    ));
                    mass
                }
                PayloadAction::Release => {
                    if e.mass.is_some() || e.com.is_some() || e.inertia.is_some() {
                        return Err((
                            i,
                            "action",
                            "a release event names only its frame (no mass, com, inertia)".into(),
                        ));
                    }
                    let Some(k) = active.iter().position(|(f, _)| *f == frame) else {
                        return Err((
                            i,
                            "frame",
                            "no payload is attached to this frame at that time".into(),
                        ));
                    };
                    active.remove(k).1.mass
                }
            };
            let mut model = robot.clone();
            for (_, p) in permanent.iter().chain(&active) {
                model = p.attach_to(model).map_err(|(k, m)| {
                    let key = match k {
                        "mass" => "mass",
                        "com" => "com",
                        "inertia" => "inertia",
                        _ => "frame",
                    };
                    (i, key, m)
                })?;
            }
            changes.push(ScheduledChange {
                tick,
                action: e.action,
                frame,
                mass,
                tell_controller: e.tell_controller,
                data: Data::new(&model),
                model,
            });
        }
        Ok(Self { changes, next: 0 })
    }

    pub fn is_empty(&self) -> bool {
        self.changes.is_empty()
    }

    pub fn changes(&self) -> &[ScheduledChange] {
        &self.changes
    }

    /// The change due at `tick` (the step from state `tick` on), if any;
    /// each is handed out once. Allocation-free.
    pub fn due(&mut self, tick: u64) -> Option<&mut ScheduledChange> {
        let c = self.changes.get_mut(self.next)?;
        if c.tick > tick {
            return None;
        }
        self.next += 1;
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{self, ReferenceFrame};
    use crate::model::robot_file::load_model;
    use crate::model::robot_file::reference::manifest;
    use crate::sim::{Plant, PlantOptions};
    use nalgebra::{DVector, Vector3};

    fn attach(t: f64, mass: f64, com: [f64; 3]) -> PayloadEvent {
        PayloadEvent {
            t,
            action: PayloadAction::Attach,
            frame: None,
            mass: Some(mass),
            com: Some(com),
            inertia: None,
            tell_controller: false,
        }
    }

    fn release(t: f64) -> PayloadEvent {
        PayloadEvent {
            t,
            action: PayloadAction::Release,
            frame: None,
            mass: None,
            com: None,
            inertia: None,
            tell_controller: false,
        }
    }

    /// `J_cᵀ m g`: the gravity torque of a point mass `m` at `com` (frame
    /// axes) of `frame`, from the point's Jacobian.
    fn point_gravity(
        model: &Model,
        q: &[f64],
        frame: usize,
        com: [f64; 3],
        m: f64,
    ) -> DVector<f64> {
        let mut d = Data::new(model);
        dynamics::frame_jacobian(model, &mut d, q, frame, ReferenceFrame::LocalWorldAligned);
        let r = d.o_m_f[frame].rot * Vector3::from(com);
        let jv = d.jacobian.rows(0, 3).into_owned();
        let jw = d.jacobian.rows(3, 3).into_owned();
        let jc = jv - r.cross_matrix() * jw;
        // g(q) holds the weight: −J_cᵀ m g⃗
        -(jc.transpose() * (model.gravity * m))
    }

    #[test]
    fn an_event_changes_the_gravity_torque_by_the_payloads_jacobian_transpose_weight() {
        let robot = load_model(&manifest("configs/robots/panda.toml")).unwrap();
        let q0 = [0.1, -0.6, 0.2, -2.0, 0.1, 1.6, 0.7];
        let com = [0.01, -0.02, 0.08];
        let events = [attach(0.01, 1.5, com), release(0.02)];
        let mut s = PayloadSchedule::build(&robot, &[], None, &events, 1e-3, 100).unwrap();
        assert_eq!(
            s.changes().iter().map(|c| c.tick).collect::<Vec<_>>(),
            [10, 20]
        );
        let mut plant = Plant::new(robot.clone(), PlantOptions::default(), &q0);
        let n = robot.dof();
        let (mut before, mut after) = (vec![0.0; n], vec![0.0; n]);
        for tick in 0..30u64 {
            plant.gravity_torque(&mut before);
            let changed = match s.due(tick) {
                Some(c) => {
                    plant.swap_model(&mut c.model, &mut c.data);
                    Some(c.action)
                }
                None => None,
            };
            plant.gravity_torque(&mut after);
            let q = plant.q.as_slice().to_vec();
            let diff = DVector::from_vec(after.iter().zip(&before).map(|(a, b)| a - b).collect());
            match (tick, changed) {
                (10, Some(PayloadAction::Attach)) => {
                    let want = point_gravity(&robot, &q, robot.ee_frame, com, 1.5);
                    assert!((&diff - &want).amax() < 1e-12, "{diff} vs {want}");
                    assert!(want.amax() > 1.0);
                }
                (20, Some(PayloadAction::Release)) => {
                    let want = -point_gravity(&robot, &q, robot.ee_frame, com, 1.5);
                    assert!((&diff - &want).amax() < 1e-12, "{diff} vs {want}");
                }
                (_, None) => assert_eq!(diff.amax(), 0.0, "tick {tick}"),
                other => panic!("unexpected change {other:?}"),
            }
            plant.step(&after, 1e-3);
        }
        assert_eq!(plant.model().fingerprint(), robot.fingerprint());
    }

    #[test]
    fn bad_events_name_their_key() {
        let robot = load_model(&manifest("configs/robots/planar2r.toml")).unwrap();
        let key = |events: &[PayloadEvent]| {
            PayloadSchedule::build(&robot, &[], None, events, 1e-3, 1000)
                .err()
                .map(|(i, k, _)| (i, k))
        };
        assert_eq!(key(&[attach(0.5, 1.0, [0.0; 3])]), None);
        assert_eq!(key(&[attach(1.5, 1.0, [0.0; 3])]), Some((0, "t")));
        assert_eq!(key(&[attach(-0.1, 1.0, [0.0; 3])]), Some((0, "t")));
        let mut e = attach(0.5, 1.0, [0.0; 3]);
        e.frame = Some("hand".into());
        assert_eq!(key(&[e]), Some((0, "frame")));
        assert_eq!(key(&[release(0.5)]), Some((0, "frame")));
        assert_eq!(
            key(&[attach(0.5, 1.0, [0.0; 3]), attach(0.6, 1.0, [0.0; 3])]),
            Some((1, "frame"))
        );
        assert_eq!(
            key(&[attach(0.5, 1.0, [0.0; 3]), release(0.4)]),
            Some((1, "t"))
        );
        assert_eq!(key(&[attach(0.5, -1.0, [0.0; 3])]), Some((0, "mass")));
        let mut e = attach(0.5, 1.0, [0.0; 3]);
        e.mass = None;
        assert_eq!(key(&[e]), Some((0, "mass")));
        // releasing the initial [plant.payload]
        let p = Payload {
            mass: 2.0,
            com: [0.0; 3],
            inertia: None,
            frame: None,
        };
        let s = PayloadSchedule::build(&robot, &[], Some(&p), &[release(0.1)], 1e-3, 1000).unwrap();
        assert_eq!(s.changes()[0].model.fingerprint(), robot.fingerprint());
    }
}
