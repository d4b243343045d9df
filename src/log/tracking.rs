//! Signals for the plots that the raw topics cannot give a plot panel
//! (Foxglove's Plot panel cannot subtract one topic from another):
//!
//! | topic | type | content |
//! |---|---|---|
//! | [`TOPIC_TRACKING_ERROR`] | `sensor_msgs/msg/JointState` | per command: position = q_d − q, velocity = q̇_d − q̇ of the state it answers (same joint names, full rate) |
//! | [`TOPIC_EE_ERROR`] | `geometry_msgs/msg/Vector3Stamped` | Cartesian references: x_d − p(q), the command's target minus the recorder's FK of the answered state's q, frame `world` |
//! | [`TOPIC_EFFORT_LIMITS`] | `sensor_msgs/msg/JointState` | effort = the plant model's effort limit per joint (the plant saturates to ±limit; ∞ where there is none), at state 0, once per second of plant time and at the final state |
//!
//! **Why a topic for the effort limits.** Foxglove's Plot panel has fixed
//! y-axis bounds (`minYValue`/`maxYValue`) and draws a constant series for
//! a path that is a bare number, but both are constants *of the layout*:
//! right for one robot, silently wrong for any other robot file. The
//! limits belong to the run (the plant's model, as `analyze` reads them
//! from the attached robot file), so the log carries them, and one layout
//! plots `effort[i]` and `effort[i].@negative` next to the torques for
//! every robot. One message per second is enough for a horizontal line,
//! reaches a viewer that joins mid-run within a second, and costs the log
//! nothing measurable.
//!
//! **Pairing.** A command answers state k (`answers_seq`); the plant's and
//! the controller's records reach the recorder on two streams, in batches,
//! either one first. Both sides wait in preallocated rings of
//! [`PAIR_WINDOW`] slots indexed by `seq mod PAIR_WINDOW`, so the work and
//! memory are bounded: the error is written as soon as both halves are
//! there. A command whose state never arrives (a dropped record, a state
//! older than the window, the states before `record --attach` joined)
//! writes nothing and is counted ([`TrackingLog::unmatched`]); a state the
//! controller did not answer has no error.

use serde::{Deserialize, Serialize};

use super::ros::{self, Header, JointState, Time, Vector3, WORLD_FRAME};
use super::writer::{LogError, McapLog};
use crate::ipc::{CommandMsg, MAX_DOF};

pub const TOPIC_TRACKING_ERROR: &str = "/controller/tracking_error";
pub const TOPIC_EE_ERROR: &str = "/reference/ee_error";
pub const TOPIC_EFFORT_LIMITS: &str = "/robot/effort_limits";

/// Slots of each pairing ring: states and commands further apart than
/// this in the recorder's arrival order are not paired (0.4 s at 10 kHz,
/// 4 s at 1 kHz; the streams' batches are 64 records).
pub const PAIR_WINDOW: usize = 4096;

/// `geometry_msgs/msg/Vector3Stamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3Stamped {
    pub header: Header,
    pub vector: Vector3,
}

impl Vector3Stamped {
    pub const NAME: &'static str = "geometry_msgs/msg/Vector3Stamped";
    /// The `ros2msg` text with its dependencies.
    pub fn schema() -> String {
        ros::with_deps(
            "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n",
            &[
                ("std_msgs/Header", ros::HEADER_DEF),
                ("builtin_interfaces/Time", ros::TIME_DEF),
                ros::VECTOR3_DEP,
            ],
        )
    }
}

const EMPTY: u64 = u64::MAX;

#[derive(Clone, Copy)]
struct StateSlot {
    seq: u64,
    n: usize,
    q: [f64; MAX_DOF],
    qd: [f64; MAX_DOF],
    ee: Option<[f64; 3]>,
}

#[derive(Clone, Copy)]
struct CommandSlot {
    seq: u64,
    n: usize,
    q_d: [f64; MAX_DOF],
    qd_d: [f64; MAX_DOF],
    x_d: Option<[f64; 3]>,
    t_sent_ns: u64,
}

/// The recorder's writer of the three topics.
pub struct TrackingLog {
    error_channel: u16,
    ee_channel: Option<u16>,
    limits_channel: u16,
    period_ns: u64,
    limits_stride: u64,
    states: Vec<StateSlot>,
    commands: Vec<CommandSlot>,
    js: JointState,
    limits: JointState,
    ee: Vector3Stamped,
    lost: u64,
    written: u64,
    limits_written: u64,
}

impl std::fmt::Debug for TrackingLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrackingLog")
            .field("written", &self.written)
            .field("lost", &self.lost)
            .finish_non_exhaustive()
    }
}

fn schema_of(name: &str) -> String {
    ros::schemas()
        .into_iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| s)
        .unwrap_or_default()
}

impl TrackingLog {
    /// Registers the topics on `log` for joints `names` with
    /// `effort_limits`, a run at `rate_hz`; `cartesian`: the reference has
    /// a Cartesian target (`/reference/ee_error` exists only then).
    pub fn create<W: std::io::Write + std::io::Seek>(
        log: &mut McapLog<W>,
        names: &[String],
        effort_limits: &[f64],
        rate_hz: f64,
        period_ns: u64,
        cartesian: bool,
    ) -> Result<Self, LogError> {
        let js_schema = schema_of(JointState::NAME);
        let error_channel = log.add_channel(TOPIC_TRACKING_ERROR, JointState::NAME, &js_schema)?;
        let ee_channel = match cartesian {
            true => Some(log.add_channel(
                TOPIC_EE_ERROR,
                Vector3Stamped::NAME,
                &Vector3Stamped::schema(),
            )?),
            false => None,
        };
        let limits_channel = log.add_channel(TOPIC_EFFORT_LIMITS, JointState::NAME, &js_schema)?;
        let limits_stride = if rate_hz.is_finite() && rate_hz >= 1.0 {
            rate_hz.ceil() as u64
        } else {
            1
        };
        let js = JointState {
            name: names.to_vec(),
            position: Vec::with_capacity(names.len()),
            velocity: Vec::with_capacity(names.len()),
            ..JointState::default()
        };
        let limits = JointState {
            name: names.to_vec(),
            effort: effort_limits.to_vec(),
            ..JointState::default()
        };
        let empty_state = StateSlot {
            seq: EMPTY,
            n: 0,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            ee: None,
        };
        let empty_command = CommandSlot {
            seq: EMPTY,
            n: 0,
            q_d: [0.0; MAX_DOF],
            qd_d: [0.0; MAX_DOF],
            x_d: None,
            t_sent_ns: 0,
        };
        Ok(Self {
            error_channel,
            ee_channel,
            limits_channel,
            period_ns,
            limits_stride,
            states: vec![empty_state; PAIR_WINDOW],
            commands: vec![empty_command; PAIR_WINDOW],
            js,
            limits,
            ee: Vector3Stamped {
                header: Header {
                    stamp: Time::default(),
                    frame_id: WORLD_FRAME.to_string(),
                },
                vector: Vector3::default(),
            },
            lost: 0,
            written: 0,
            limits_written: 0,
        })
    }

    /// State `seq` (q, q̇ and the recorder's FK position `ee` of q, when it
    /// has one) published at `publish_ns`; `last`: the final state.
    #[allow(clippy::too_many_arguments)]
    pub fn state<W: std::io::Write + std::io::Seek>(
        &mut self,
        log: &mut McapLog<W>,
        seq: u64,
        last: bool,
        q: &[f64],
        qd: &[f64],
        ee: Option<[f64; 3]>,
        publish_ns: u64,
    ) -> Result<(), LogError> {
        if seq.is_multiple_of(self.limits_stride) || last {
            let t = seq.saturating_mul(self.period_ns);
            self.limits.header.stamp = Time::from_ns(t);
            let n = self.limits_written;
            self.limits_written += 1;
            log.write_message(
                self.limits_channel,
                TOPIC_EFFORT_LIMITS,
                n,
                t,
                publish_ns,
                &self.limits,
            )?;
        }
        let i = (seq % PAIR_WINDOW as u64) as usize;
        let n = q.len().min(qd.len()).min(MAX_DOF);
        let s = &mut self.states[i];
        s.seq = seq;
        s.n = n;
        s.q[..n].copy_from_slice(&q[..n]);
        s.qd[..n].copy_from_slice(&qd[..n]);
        s.ee = ee;
        let c = self.commands[i];
        if c.seq == seq {
            self.commands[i].seq = EMPTY;
            self.write(log, i, &c)?;
        } else if c.seq != EMPTY && c.seq < seq {
            // Its state went by without arriving: it never will.
            self.commands[i].seq = EMPTY;
            self.lost += 1;
        }
        Ok(())
    }

    /// A command (the reference and target of the state it answers).
    pub fn command<W: std::io::Write + std::io::Seek>(
        &mut self,
        log: &mut McapLog<W>,
        cmd: &CommandMsg,
    ) -> Result<(), LogError> {
        let seq = cmd.answers_seq;
        let i = (seq % PAIR_WINDOW as u64) as usize;
        let n = (cmd.dof as usize).min(MAX_DOF);
        let c = CommandSlot {
            seq,
            n,
            q_d: cmd.q_d,
            qd_d: cmd.qd_d,
            x_d: cmd.cartesian().map(|(x, _)| x),
            t_sent_ns: cmd.t_sent_ns,
        };
        let s = self.states[i].seq;
        if s == seq {
            return self.write(log, i, &c);
        }
        if s != EMPTY && s > seq {
            // Its state was overwritten by a newer one (or never came).
            self.lost += 1;
            return Ok(());
        }
        if self.commands[i].seq != EMPTY {
            self.lost += 1;
        }
        self.commands[i] = c;
        Ok(())
    }

    fn write<W: std::io::Write + std::io::Seek>(
        &mut self,
        log: &mut McapLog<W>,
        slot: usize,
        c: &CommandSlot,
    ) -> Result<(), LogError> {
        let s = &self.states[slot];
        let n = s.n.min(c.n);
        let t = c.seq.saturating_mul(self.period_ns);
        self.js.header.stamp = Time::from_ns(t);
        self.js.position.clear();
        self.js.velocity.clear();
        for k in 0..n {
            self.js.position.push(c.q_d[k] - s.q[k]);
            self.js.velocity.push(c.qd_d[k] - s.qd[k]);
        }
        self.written += 1;
        log.write_message(
            self.error_channel,
            TOPIC_TRACKING_ERROR,
            c.seq,
            t,
            c.t_sent_ns,
            &self.js,
        )?;
        if let (Some(ch), Some(x), Some(p)) = (self.ee_channel, c.x_d, s.ee) {
            self.ee.header.stamp = Time::from_ns(t);
            self.ee.vector = Vector3::from_array([x[0] - p[0], x[1] - p[1], x[2] - p[2]]);
            log.write_message(ch, TOPIC_EE_ERROR, c.seq, t, c.t_sent_ns, &self.ee)?;
        }
        Ok(())
    }

    /// `/controller/tracking_error` messages written.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Commands that found no state (so far, those still waiting
    /// included).
    pub fn unmatched(&self) -> u64 {
        self.lost + self.commands.iter().filter(|c| c.seq != EMPTY).count() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::writer::LogInfo;
    use std::collections::BTreeMap;
    use std::io::Cursor;

    fn command(seq: u64, q_d: [f64; 2], x_d: Option<[f64; 3]>) -> CommandMsg {
        let mut c = CommandMsg::with_dof(2).unwrap();
        c.answers_seq = seq;
        c.q_d[..2].copy_from_slice(&q_d);
        c.qd_d[..2].copy_from_slice(&[0.5 * q_d[0], -1.0]);
        c.t_sent_ns = 10 + seq;
        if let Some(x) = x_d {
            c.set_cartesian(x, [0.0, 0.0, 0.0, 1.0]);
        }
        c
    }

    #[test]
    fn errors_pair_state_and_command_in_either_order_and_count_the_lost() {
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["a".into(), "b".into()],
        };
        let mut log = McapLog::new(Cursor::new(Vec::new()), info.clone()).unwrap();
        let mut t = TrackingLog::create(
            &mut log,
            &info.joint_names,
            &[87.0, f64::INFINITY],
            1000.0,
            1_000_000,
            true,
        )
        .unwrap();
        let q = |k: u64| [0.1 * k as f64, -0.2 * k as f64];
        let qd = |k: u64| [k as f64, 2.0];
        let ee = |k: u64| Some([k as f64, 1.0, 2.0]);
        let target = |k: u64| Some([k as f64 + 0.5, 1.25, 1.0]);
        // 0..100: the state first; 100..200: the command first; 200..210:
        // commands whose states are dropped.
        for k in 0..100 {
            t.state(&mut log, k, false, &q(k), &qd(k), ee(k), k)
                .unwrap();
            t.command(&mut log, &command(k, [1.0, 2.0], target(k)))
                .unwrap();
        }
        for k in 100..200 {
            t.command(&mut log, &command(k, [1.0, 2.0], target(k)))
                .unwrap();
            t.state(&mut log, k, false, &q(k), &qd(k), ee(k), k)
                .unwrap();
        }
        for k in 200..210 {
            t.command(&mut log, &command(k, [1.0, 2.0], target(k)))
                .unwrap();
        }
        assert_eq!(t.unmatched(), 10, "waiting");
        // The stream goes on past them: a later state in their slots.
        let late = 200 + PAIR_WINDOW as u64;
        t.state(&mut log, late, true, &q(late), &qd(late), None, late)
            .unwrap();
        assert_eq!(t.written(), 200);
        assert_eq!(t.unmatched(), 10, "lost");
        let bytes = log.finish().unwrap().into_inner();
        let mut n = BTreeMap::<String, u64>::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *n.entry(m.channel.topic.clone()).or_default() += 1;
            let k = m.sequence as u64;
            match m.channel.topic.as_str() {
                TOPIC_TRACKING_ERROR => {
                    let js: JointState = ros::decode(&m.data).unwrap();
                    assert_eq!(js.name, ["a", "b"]);
                    assert_eq!(js.header.stamp.to_ns(), k * 1_000_000);
                    assert_eq!(m.log_time, k * 1_000_000);
                    assert_eq!(js.position, [1.0 - q(k)[0], 2.0 - q(k)[1]], "{k}");
                    assert_eq!(js.velocity, [0.5 - qd(k)[0], -1.0 - qd(k)[1]], "{k}");
                    assert!(js.effort.is_empty());
                }
                TOPIC_EE_ERROR => {
                    let v: Vector3Stamped = ros::decode(&m.data).unwrap();
                    assert_eq!(v.header.frame_id, WORLD_FRAME);
                    assert_eq!([v.vector.x, v.vector.y, v.vector.z], [0.5, 0.25, -1.0]);
                }
                TOPIC_EFFORT_LIMITS => {
                    let js: JointState = ros::decode(&m.data).unwrap();
                    assert_eq!(js.effort, [87.0, f64::INFINITY]);
                }
                _ => {}
            }
        }
        assert_eq!(n[TOPIC_TRACKING_ERROR], 200);
        assert_eq!(n[TOPIC_EE_ERROR], 200);
        // States 0 and the final one (1 Hz: none else in 0..200).
        assert_eq!(n[TOPIC_EFFORT_LIMITS], 2);
    }

    #[test]
    fn joint_references_have_no_cartesian_error_channel() {
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["a".into(), "b".into()],
        };
        let mut log = McapLog::new(Cursor::new(Vec::new()), info.clone()).unwrap();
        TrackingLog::create(
            &mut log,
            &info.joint_names,
            &[1.0, 1.0],
            1e3,
            1e6 as u64,
            false,
        )
        .unwrap();
        let topics: Vec<&str> = log.channels().iter().map(|c| c.topic.as_str()).collect();
        assert!(topics.contains(&TOPIC_TRACKING_ERROR));
        assert!(topics.contains(&TOPIC_EFFORT_LIMITS));
        assert!(!topics.contains(&TOPIC_EE_ERROR));
        let v = Vector3Stamped {
            header: Header {
                stamp: Time::from_ns(7),
                frame_id: "world".into(),
            },
            vector: Vector3::from_array([1.0, -2.0, 3.0]),
        };
        assert_eq!(
            ros::decode::<Vector3Stamped>(&ros::encode(&v).unwrap()).unwrap(),
            v
        );
    }
}
