//! The recorder's MCAP writer.
//!
//! Chunked and zstd-compressed on the calling thread (`compression_threads
//! = 0`: no zstd worker threads), indexed, with a summary section written by
//! [`McapLog::finish`]. Crash safety: [`McapLog::tick`] closes the open
//! chunk at least every [`CHUNK_MAX_AGE`], and the file is flushed to the
//! OS then, so a killed recorder loses at most that much; such a file has
//! no summary but every closed chunk is readable.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use super::ros::{self, *};
use crate::ipc::telemetry::{ControllerRecord, NO_COMMAND, PlantRecord, record_flags};
use crate::ipc::{command_flags, state_flags};

/// Longest time a chunk stays open.
pub const CHUNK_MAX_AGE: Duration = Duration::from_millis(100);
/// Target uncompressed chunk size (chunks close earlier by age at any
/// realistic rate).
pub const CHUNK_SIZE: u64 = 4 << 20;
/// zstd level (fast: the recorder must keep up with 10 kHz on a loaded
/// machine).
pub const ZSTD_LEVEL: u32 = 1;

/// Writing the log failed.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error(transparent)]
    Cdr(#[from] ros::CdrError),
}

/// What the writer needs to know about the run.
#[derive(Clone, Debug)]
pub struct LogInfo {
    /// Plant period [ns] (log time = seq · period).
    pub period_ns: u64,
    /// Joint names, in model order.
    pub joint_names: Vec<String>,
}

#[derive(Clone, Copy, Debug)]
struct Channels {
    joint_states: u16,
    reference_joint_states: u16,
    ee_pose: u16,
    reference_ee_pose: u16,
    plant_timing: u16,
    controller_timing: u16,
    controller_status: u16,
    events: u16,
    histograms: u16,
    tau_ext_estimate: u16,
    sensor_wrench: u16,
    contact: u16,
    reference_wrench: u16,
    plant_tau_ext: u16,
}

/// A channel of the log: what a live view needs to serve the same data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// Schema name, e.g. `sensor_msgs/msg/JointState`.
    pub schema_name: String,
    /// The `ros2msg` schema text.
    pub schema: String,
}

/// Sees every message the log writes (its channel id, log time and CDR
/// bytes), right after it is written: the live view's hook. Must not block.
pub trait Tap: Send {
    fn message(&mut self, channel: u16, log_time: u64, cdr: &[u8]);
}

/// Messages written per topic.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WrittenCounts {
    pub per_topic: BTreeMap<&'static str, u64>,
    pub total: u64,
}

/// An MCAP log being written.
pub struct McapLog<W: Write + Seek> {
    w: mcap::Writer<W>,
    ch: Channels,
    info: LogInfo,
    buf: Vec<u8>,
    js: JointState,
    pose: PoseStamped,
    last_chunk: Instant,
    counts: WrittenCounts,
    event_seq: u32,
    histogram_seq: u32,
    /// `/sensor/wrench` and `/reference/wrench` (reused; the frame ids set
    /// by [`McapLog::set_sensor_frame`] and `world`).
    wrench: WrenchStamped,
    reference_wrench: WrenchStamped,
    /// Every channel, in id order.
    channels: Vec<ChannelInfo>,
    tf: u16,
    robot_description: u16,
    tf_seq: u32,
    tap: Option<Box<dyn Tap>>,
}

impl McapLog<BufWriter<File>> {
    /// Create `path` as a new file (mode 0640 before the umask): never
    /// through a symlink, never over an existing file (`O_CREAT | O_EXCL |
    /// O_NOFOLLOW`; an existing path fails with `AlreadyExists`).
    pub fn create(path: &Path, info: LogInfo) -> Result<Self, LogError> {
        let file = create_new(path).map_err(|source| io_error(path, source))?;
        Self::new(BufWriter::with_capacity(1 << 20, file), info)
    }

    /// Replace `path` atomically (`--force`): the log is created as a new
    /// file next to it and renamed over it, which replaces a symlink itself,
    /// never its target, and leaves the old file whole until the rename.
    pub fn replace(path: &Path, info: LogInfo) -> Result<Self, LogError> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let Some(name) = name else {
            return Err(io_error(
                path,
                std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
            ));
        };
        let tmp = path.with_file_name(format!(".{name}.new-{}", std::process::id()));
        let file = create_new(&tmp).map_err(|source| io_error(&tmp, source))?;
        // (the old log stays whole until the new one has its header)
        let made = Self::new(BufWriter::with_capacity(1 << 20, file), info).and_then(|log| {
            std::fs::rename(&tmp, path).map_err(|source| io_error(path, source))?;
            Ok(log)
        });
        if made.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        made
    }
}

/// Writes a file that goes with the log (the `.hgrm` files next to it) the
/// way [`McapLog::replace`] writes the log: a new file created exclusively
/// next to `path`, filled by `write`, renamed over `path` — never written
/// through a symlink or into an existing file.
pub fn replace_file(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"))?;
    let tmp = path.with_file_name(format!(".{name}.new-{}", std::process::id()));
    let mut w = BufWriter::new(create_new(&tmp)?);
    let done = write(&mut w)
        .and_then(|()| w.flush())
        .and_then(|()| std::fs::rename(&tmp, path));
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done
}

/// A new file at `path`, exclusively, not through a final symlink.
fn create_new(path: &Path) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o640)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
}

fn io_error(path: &Path, source: std::io::Error) -> LogError {
    LogError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .profile(PROFILE)
        .library(concat!("torqueloop ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(ZSTD_LEVEL)
        .compression_threads(0)
        .chunk_size(Some(CHUNK_SIZE))
}

impl<W: Write + Seek> McapLog<W> {
    /// Start a log on `w`: header, schemas and channels.
    pub fn new(w: W, info: LogInfo) -> Result<Self, LogError> {
        let mut w = options().create(w)?;
        let mut schema_ids = BTreeMap::new();
        let mut schema_defs = BTreeMap::new();
        for (name, def) in schemas().into_iter().chain(super::scene_msgs::schemas()) {
            let id = w.add_schema(name, SCHEMA_ENCODING, def.as_bytes())?;
            schema_ids.insert(name, id);
            schema_defs.insert(name, def);
        }
        let none = BTreeMap::new();
        let mut channels = Vec::new();
        let mut channel = |topic: &str, ty: &str| -> Result<u16, LogError> {
            let id = w.add_channel(schema_ids[ty], topic, MESSAGE_ENCODING, &none)?;
            channels.push(ChannelInfo {
                id,
                topic: topic.to_string(),
                schema_name: ty.to_string(),
                schema: schema_defs[ty].clone(),
            });
            Ok(id)
        };
        let ch = Channels {
            joint_states: channel(TOPIC_JOINT_STATES, JointState::NAME)?,
            reference_joint_states: channel(TOPIC_REFERENCE_JOINT_STATES, JointState::NAME)?,
            ee_pose: channel(TOPIC_EE_POSE, PoseStamped::NAME)?,
            reference_ee_pose: channel(TOPIC_REFERENCE_EE_POSE, PoseStamped::NAME)?,
            plant_timing: channel(TOPIC_PLANT_TIMING, PlantTiming::NAME)?,
            controller_timing: channel(TOPIC_CONTROLLER_TIMING, ControllerTiming::NAME)?,
            controller_status: channel(TOPIC_CONTROLLER_STATUS, ControllerStatus::NAME)?,
            events: channel(TOPIC_EVENTS, Event::NAME)?,
            histograms: channel(TOPIC_HISTOGRAMS, Histogram::NAME)?,
            tau_ext_estimate: channel(TOPIC_TAU_EXT_ESTIMATE, JointState::NAME)?,
            sensor_wrench: channel(TOPIC_SENSOR_WRENCH, WrenchStamped::NAME)?,
            contact: channel(TOPIC_CONTACT, Contact::NAME)?,
            reference_wrench: channel(TOPIC_REFERENCE_WRENCH, WrenchStamped::NAME)?,
            plant_tau_ext: 0,
        };
        let tf = channel(
            super::scene_msgs::TOPIC_TF,
            super::scene_msgs::TfMessage::NAME,
        )?;
        let robot_description = channel(
            super::scene_msgs::TOPIC_ROBOT_DESCRIPTION,
            super::scene_msgs::RosString::NAME,
        )?;
        let ch = Channels {
            plant_tau_ext: channel(TOPIC_PLANT_TAU_EXT, JointState::NAME)?,
            ..ch
        };
        let js = JointState {
            name: info.joint_names.clone(),
            ..JointState::default()
        };
        Ok(Self {
            w,
            ch,
            info,
            buf: Vec::with_capacity(1024),
            js,
            pose: PoseStamped {
                header: Header {
                    stamp: Time::default(),
                    frame_id: WORLD_FRAME.to_string(),
                },
                pose: Pose::default(),
            },
            last_chunk: Instant::now(),
            counts: WrittenCounts::default(),
            event_seq: 0,
            histogram_seq: 0,
            channels,
            tf,
            robot_description,
            tf_seq: 0,
            tap: None,

            wrench: WrenchStamped::default(),
            reference_wrench: WrenchStamped {
                header: Header {
                    stamp: Time::default(),
                    frame_id: WORLD_FRAME.to_string(),
                },
                wrench: Wrench::default(),
            },
        })
    }

    /// The frame id of `/sensor/wrench` (the `[sensor]` frame's name).
    pub fn set_sensor_frame(&mut self, frame: &str) {
        self.wrench.header.frame_id = frame.to_string();
    }

    fn put_wrench(
        &mut self,
        reference: bool,
        seq: u64,
        publish: u64,
        w: &[f64; 6],
    ) -> Result<(), LogError> {
        let t = self.log_time(seq);
        let (channel, topic) = match reference {
            false => (self.ch.sensor_wrench, TOPIC_SENSOR_WRENCH),
            true => (self.ch.reference_wrench, TOPIC_REFERENCE_WRENCH),
        };
        let buf = match reference {
            false => &mut self.wrench,
            true => &mut self.reference_wrench,
        };
        buf.header.stamp = Time::from_ns(t);
        buf.wrench = Wrench {
            force: Vector3::from_array([w[0], w[1], w[2]]),
            torque: Vector3::from_array([w[3], w[4], w[5]]),
        };
        let msg = std::mem::take(buf);
        let r = self.put(channel, topic, seq, t, publish, &msg);
        match reference {
            false => self.wrench = msg,
            true => self.reference_wrench = msg,
        }
        r
    }

    /// A force law's wrench reference answering state `seq`: `/reference/wrench`,
    /// world axes, `[f; m]` the tool is to exert on the environment
    /// (`ControllerRecord::force_ref` of the force-controlled laws).
    pub fn write_force_reference(
        &mut self,
        seq: u64,
        publish: u64,
        wrench: &[f64; 6],
    ) -> Result<(), LogError> {
        self.put_wrench(true, seq, publish, wrench)
    }

    /// `/sensor/wrench` (states with a sensor reading) and `/contact`
    /// (runs with contact planes) of a plant record.
    fn write_contact(&mut self, rec: &PlantRecord) -> Result<(), LogError> {
        let s = &rec.state;
        if let Some(w) = s.sensor_wrench() {
            self.put_wrench(false, s.seq, s.t_pub_ns, &w)?;
        }
        let c = &rec.contact;
        if c.count > 0 {
            let msg = Contact {
                seq: s.seq,
                count: c.count,
                active: c.active,
                in_contact: std::array::from_fn(|i| c.in_contact(i)),
                penetration: c.penetration,
                normal_force: c.normal_force,
                force: c.force.map(Vector3::from_array),
            };
            let t = self.log_time(s.seq);
            self.put(self.ch.contact, TOPIC_CONTACT, s.seq, t, s.t_pub_ns, &msg)?;
            self.write_plant_tau_ext(rec)?;
        }
        Ok(())
    }

    /// `/plant/tau_ext` (runs with contact planes): the plant's true
    /// `τ_ext = Σ_c J_cᵀ F_c` at the state, as the effort of a joint state.
    fn write_plant_tau_ext(&mut self, rec: &PlantRecord) -> Result<(), LogError> {
        let s = &rec.state;
        let n = (s.dof as usize).min(crate::ipc::MAX_DOF);
        let t = self.log_time(s.seq);
        self.fill_joint_state(Time::from_ns(t), &[], &[], &rec.tau_ext[..n]);
        let js = std::mem::take(&mut self.js);
        let r = self.put(
            self.ch.plant_tau_ext,
            TOPIC_PLANT_TAU_EXT,
            s.seq,
            t,
            s.t_pub_ns,
            &js,
        );
        self.js = js;
        r
    }

    /// Every channel of the log.
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    /// Hand every message written from now on to `tap` as well.
    pub fn set_tap(&mut self, tap: Box<dyn Tap>) {
        self.tap = Some(tap);
    }

    /// A `/tf` message at plant tick `seq` (its log time).
    pub fn write_tf(
        &mut self,
        msg: &super::scene_msgs::TfMessage,
        seq: u64,
        publish_time: u64,
    ) -> Result<(), LogError> {
        let n = self.tf_seq;
        self.tf_seq += 1;
        let t = self.log_time(seq);
        self.put(
            self.tf,
            super::scene_msgs::TOPIC_TF,
            n as u64,
            t,
            publish_time,
            msg,
        )
    }

    /// The `/robot_description` message (the URDF text) at log time 0.
    pub fn write_robot_description(
        &mut self,
        urdf: &str,
        publish_time: u64,
    ) -> Result<(), LogError> {
        let msg = super::scene_msgs::RosString {
            data: urdf.to_string(),
        };
        self.put(
            self.robot_description,
            super::scene_msgs::TOPIC_ROBOT_DESCRIPTION,
            0,
            0,
            publish_time,
            &msg,
        )
    }

    fn log_time(&self, seq: u64) -> u64 {
        seq.saturating_mul(self.info.period_ns)
    }

    fn put<T: serde::Serialize>(
        &mut self,
        channel: u16,
        topic: &'static str,
        sequence: u64,
        log_time: u64,
        publish_time: u64,
        msg: &T,
    ) -> Result<(), LogError> {
        ros::encode_into(msg, &mut self.buf)?;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: sequence as u32,
            log_time,
            publish_time,
        };
        self.w.write_to_known_channel(&header, &self.buf)?;
        *self.counts.per_topic.entry(topic).or_insert(0) += 1;
        self.counts.total += 1;
        if let Some(tap) = &mut self.tap {
            tap.message(channel, log_time, &self.buf);
        }
        Ok(())
    }

    fn fill_joint_state(&mut self, stamp: Time, q: &[f64], qd: &[f64], tau: &[f64]) {
        self.js.header.stamp = stamp;
        for (v, src) in [
            (&mut self.js.position, q),
            (&mut self.js.velocity, qd),
            (&mut self.js.effort, tau),
        ] {
            v.clear();
            v.extend_from_slice(src);
        }
    }

    fn put_pose(
        &mut self,
        channel: u16,
        topic: &'static str,
        seq: u64,
        publish: u64,
        position: [f64; 3],
        quat_xyzw: [f64; 4],
    ) -> Result<(), LogError> {
        let t = self.log_time(seq);
        self.pose.header.stamp = Time::from_ns(t);
        self.pose.pose = Pose {
            position: Point {
                x: position[0],
                y: position[1],
                z: position[2],
            },
            orientation: Quaternion {
                x: quat_xyzw[0],
                y: quat_xyzw[1],
                z: quat_xyzw[2],
                w: quat_xyzw[3],
            },
        };
        let pose = std::mem::take(&mut self.pose);
        let r = self.put(channel, topic, seq, t, publish, &pose);
        self.pose = pose;
        r
    }

    /// One plant record: `/joint_states`, `/ee_pose` (if `ee` = position,
    /// quaternion xyzw is given) and, for ticks (seq ≥ 1), `/timing/plant`.
    pub fn write_plant(
        &mut self,
        rec: &PlantRecord,
        ee: Option<([f64; 3], [f64; 4])>,
    ) -> Result<(), LogError> {
        let s = &rec.state;
        let seq = s.seq;
        let t = self.log_time(seq);
        self.fill_joint_state(Time::from_ns(t), s.q(), s.qd(), s.tau_applied());
        let js = std::mem::take(&mut self.js);
        let r = self.put(
            self.ch.joint_states,
            TOPIC_JOINT_STATES,
            seq,
            t,
            s.t_pub_ns,
            &js,
        );
        self.js = js;
        r?;
        if let Some((p, q)) = ee {
            self.put_pose(self.ch.ee_pose, TOPIC_EE_POSE, seq, s.t_pub_ns, p, q)?;
        }
        if seq >= 1 {
            let lateness = rec.t_woke_ns as i64 - rec.t_scheduled_ns as i64;
            let timing = PlantTiming {
                seq,
                scheduled_ns: rec.t_scheduled_ns,
                woken_ns: rec.t_woke_ns,
                done_ns: rec.t_done_ns,
                lateness_ns: lateness,
                compute_ns: rec.t_done_ns as i64 - rec.t_woke_ns as i64,
                round_trip_ns: signed_or_none(rec.round_trip_ns),
                answered_seq: signed_or_none(rec.answered_seq),
                missed: rec.missed != 0,
                overrun: lateness >= self.info.period_ns as i64,
                safe_mode: s.flags & state_flags::SAFE_MODE != 0,
                saturated: s.flags & state_flags::SATURATED != 0,
                state_flags: s.flags,
                events: rec.events,
            };
            self.put(
                self.ch.plant_timing,
                TOPIC_PLANT_TIMING,
                seq,
                t,
                rec.t_done_ns,
                &timing,
            )?;
        }
        self.write_contact(rec)
    }

    /// One controller record: `/reference/joint_states`,
    /// `/reference/ee_pose` (Cartesian commands), `/timing/controller`,
    /// `/controller/status`.
    pub fn write_controller(&mut self, rec: &ControllerRecord) -> Result<(), LogError> {
        let c = &rec.cmd;
        let n = (c.dof as usize).min(crate::ipc::MAX_DOF);
        let answers = c.answers_seq;
        let t = self.log_time(answers);
        let sent = c.t_sent_ns;
        self.fill_joint_state(Time::from_ns(t), &c.q_d[..n], &c.qd_d[..n], &c.tau[..n]);
        let js = std::mem::take(&mut self.js);
        let r = self.put(
            self.ch.reference_joint_states,
            TOPIC_REFERENCE_JOINT_STATES,
            answers,
            t,
            sent,
            &js,
        );
        self.js = js;
        r?;
        if let Some((x, q)) = c.cartesian() {
            self.put_pose(
                self.ch.reference_ee_pose,
                TOPIC_REFERENCE_EE_POSE,
                answers,
                sent,
                x,
                q,
            )?;
        }
        let timing = ControllerTiming {
            seq: rec.log_seq,
            answers_seq: answers,
            state_published_ns: rec.t_state_pub_ns,
            received_ns: c.t_state_received_ns,
            sent_ns: sent,
            receive_latency_ns: c.t_state_received_ns as i64 - rec.t_state_pub_ns as i64,
            compute_ns: sent as i64 - c.t_state_received_ns as i64,
        };
        self.put(
            self.ch.controller_timing,
            TOPIC_CONTROLLER_TIMING,
            rec.log_seq,
            t,
            sent,
            &timing,
        )?;
        let f = c.flags;
        let status = ControllerStatus {
            answers_seq: answers,
            saturated: f & command_flags::SATURATED != 0,
            singular: f & command_flags::SINGULAR != 0,
            nonfinite_guard: f & command_flags::NONFINITE_GUARD != 0,
            ik_failed: f & command_flags::IK_FAILED != 0,
            tracks_orientation: f & command_flags::ORIENTATION != 0,
            plant_safe_mode: rec.state_flags & state_flags::SAFE_MODE != 0,
            manipulability: rec.manipulability,
            command_flags: f,
        };
        self.put(
            self.ch.controller_status,
            TOPIC_CONTROLLER_STATUS,
            rec.log_seq,
            t,
            sent,
            &status,
        )?;
        if rec.contact_flags & record_flags::FORCE != 0 {
            self.write_force_reference(answers, sent, &rec.force_ref)?;
        }
        if rec.contact_flags & record_flags::OBSERVER != 0 {
            self.fill_joint_state(Time::from_ns(t), &[], &[], &rec.tau_ext_estimate[..n]);
            let js = std::mem::take(&mut self.js);
            let r = self.put(
                self.ch.tau_ext_estimate,
                TOPIC_TAU_EXT_ESTIMATE,
                answers,
                t,
                sent,
                &js,
            );
            self.js = js;
            r?;
        }
        Ok(())
    }

    /// An `/events` message at plant tick `ev.tick`.
    pub fn write_event(&mut self, ev: &Event, publish_time: u64) -> Result<(), LogError> {
        let t = self.log_time(ev.tick);
        let seq = self.event_seq;
        self.event_seq += 1;
        self.put(
            self.ch.events,
            TOPIC_EVENTS,
            seq as u64,
            t,
            publish_time,
            ev,
        )
    }

    /// A `/histograms` snapshot at plant time `log_time_ns`.
    pub fn write_histogram(
        &mut self,
        h: &Histogram,
        log_time_ns: u64,
        publish_time: u64,
    ) -> Result<(), LogError> {
        let seq = self.histogram_seq;
        self.histogram_seq += 1;
        self.put(
            self.ch.histograms,
            TOPIC_HISTOGRAMS,
            seq as u64,
            log_time_ns,
            publish_time,
            h,
        )
    }

    /// A channel of `schema_name` (registered with its `ros2msg` text
    /// `schema`) on `topic`, for topics only some runs have; returns its id
    /// for [`write_message`](Self::write_message).
    pub fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &str,
    ) -> Result<u16, LogError> {
        let id = self
            .w
            .add_schema(schema_name, SCHEMA_ENCODING, schema.as_bytes())?;
        let id = self
            .w
            .add_channel(id, topic, MESSAGE_ENCODING, &BTreeMap::new())?;
        // Listed with the others, so a live view serves it too.
        self.channels.push(ChannelInfo {
            id,
            topic: topic.to_string(),
            schema_name: schema_name.to_string(),
            schema: schema.to_string(),
        });
        Ok(id)
    }

    /// One message on a channel of [`add_channel`](Self::add_channel).
    pub fn write_message<T: serde::Serialize>(
        &mut self,
        channel: u16,
        topic: &'static str,
        sequence: u64,
        log_time: u64,
        publish_time: u64,
        msg: &T,
    ) -> Result<(), LogError> {
        self.put(channel, topic, sequence, log_time, publish_time, msg)
    }

    /// A metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), LogError> {
        self.w.write_metadata(&mcap::records::Metadata {
            name: name.to_string(),
            metadata: entries,
        })?;
        Ok(())
    }

    /// An attachment (e.g. the experiment file).
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        data: &[u8],
        time_ns: u64,
    ) -> Result<(), LogError> {
        self.w.attach(&mcap::Attachment {
            log_time: time_ns,
            create_time: time_ns,
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: std::borrow::Cow::Borrowed(data),
        })?;
        Ok(())
    }

    /// Close the open chunk if it is [`CHUNK_MAX_AGE`] old (and hand the
    /// bytes to the OS). Call often.
    pub fn tick(&mut self) -> Result<(), LogError> {
        if self.last_chunk.elapsed() >= CHUNK_MAX_AGE {
            self.flush()?;
        }
        Ok(())
    }

    /// Close the open chunk now and flush the file.
    pub fn flush(&mut self) -> Result<(), LogError> {
        self.w.flush()?;
        self.last_chunk = Instant::now();
        Ok(())
    }

    /// Messages written so far.
    pub fn counts(&self) -> &WrittenCounts {
        &self.counts
    }

    /// Write the summary section and footer; returns the inner writer.
    pub fn finish(mut self) -> Result<W, LogError> {
        self.w.finish()?;
        let mut inner = self.w.into_inner();
        inner.flush().map_err(|source| LogError::Io {
            path: "log".into(),
            source,
        })?;
        Ok(inner)
    }
}

fn signed_or_none(v: u64) -> i64 {
    if v == NO_COMMAND { -1 } else { v as i64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::{CommandMsg, StateMsg};
    use std::io::Cursor;

    fn info() -> LogInfo {
        LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["a".into(), "b".into()],
        }
    }

    fn plant(seq: u64) -> PlantRecord {
        let mut s = StateMsg::with_dof(2).unwrap();
        s.seq = seq;
        s.t_pub_ns = 1000 + seq;
        s.fill(&[seq as f64, 1.0], &[0.5, -0.5], &[2.0, 3.0])
            .unwrap();
        PlantRecord {
            state: s,
            t_scheduled_ns: 10,
            t_woke_ns: 15,
            t_done_ns: 40,
            round_trip_ns: 7,
            answered_seq: seq.saturating_sub(1),
            ..PlantRecord::zeroed()
        }
    }

    /// The log never goes through a planted symlink nor over an existing
    /// file; `replace` swaps the symlink itself, leaving its target whole.
    #[test]
    fn the_log_is_a_new_file_and_replace_does_not_follow_a_symlink() {
        let dir = std::env::temp_dir().join(format!("torqueloop-create-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("precious");
        std::fs::write(&target, "keep me").unwrap();
        let link = dir.join("run.mcap");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = McapLog::create(&link, info())
            .err()
            .expect("a symlink is refused");
        assert!(
            matches!(&e, LogError::Io { source, .. }
                if source.kind() == std::io::ErrorKind::AlreadyExists),
            "{e}"
        );
        let file = dir.join("file.mcap");
        std::fs::write(&file, "old").unwrap();
        assert!(McapLog::create(&file, info()).is_err());
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "old");
        for p in [&link, &file] {
            McapLog::replace(p, info()).unwrap().finish().unwrap();
            let meta = std::fs::symlink_metadata(p).unwrap();
            assert!(meta.is_file(), "{} is now a regular file", p.display());
            assert!(std::fs::read(p).unwrap().starts_with(b"\x89MCAP"));
        }
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");
        McapLog::create(&dir.join("new.mcap"), info())
            .unwrap()
            .finish()
            .unwrap();
        // a file beside the log: a planted symlink is replaced, not followed
        let hgrm = dir.join("run.plant.wake.hgrm");
        std::os::unix::fs::symlink(&target, &hgrm).unwrap();
        replace_file(&hgrm, |w| w.write_all(b"histogram")).unwrap();
        assert_eq!(std::fs::read_to_string(&hgrm).unwrap(), "histogram");
        assert!(std::fs::symlink_metadata(&hgrm).unwrap().is_file());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");
        // nothing but the five files: no temporary left behind
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_disk_that_fills_up_mid_run_says_no_space_left_on_device() {
        use std::os::fd::AsRawFd;
        let dir = std::env::temp_dir().join(format!("torqueloop-full-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = File::create(dir.join("run.mcap")).unwrap();
        let fd = file.as_raw_fd();
        let mut log = McapLog::new(BufWriter::new(file), info()).unwrap();
        log.write_plant(&plant(0), None).unwrap();
        log.flush().unwrap();
        // The disk fills up: from now on the log's descriptor is /dev/full,
        // which fails every write with ENOSPC.
        let full = File::options().write(true).open("/dev/full").unwrap();
        // SAFETY: both descriptors are open; dup2 only re-points `fd`.
        assert_eq!(unsafe { libc::dup2(full.as_raw_fd(), fd) }, fd);
        // Whichever write reaches the file first fails (the next chunk's
        // start, or closing this one).
        let e = (1..100)
            .find_map(|k| log.write_plant(&plant(k), None).err())
            .or_else(|| log.flush().err())
            .expect("the disk is full");
        std::fs::remove_dir_all(&dir).ok();
        assert!(matches!(e, LogError::Mcap(_)), "{e:?}");
        let chain: Vec<String> =
            std::iter::successors(Some(&e as &dyn std::error::Error), |e| e.source())
                .map(|e| e.to_string())
                .collect();
        assert!(chain.len() >= 3, "{chain:?}");
        let root = chain.last().unwrap();
        assert!(root.starts_with("No space left on device"), "{chain:?}");
    }

    #[test]
    fn written_log_reads_back() {
        let mut log = McapLog::new(Cursor::new(Vec::new()), info()).unwrap();
        for k in 0..5 {
            log.write_plant(&plant(k), Some(([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])))
                .unwrap();
        }
        let mut c = CommandMsg::with_dof(2).unwrap();
        c.answers_seq = 3;
        c.set_cartesian([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 1.0]);
        let rec = ControllerRecord {
            cmd: c,
            ..ControllerRecord::zeroed()
        };
        log.write_controller(&rec).unwrap();
        log.metadata("m", BTreeMap::from([("k".into(), "v".into())]))
            .unwrap();
        let bytes = log.finish().unwrap().into_inner();
        let mut topics = BTreeMap::<String, u64>::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *topics.entry(m.channel.topic.clone()).or_default() += 1;
            if m.channel.topic == TOPIC_JOINT_STATES {
                let js: JointState = ros::decode(&m.data).unwrap();
                assert_eq!(js.name, ["a", "b"]);
                assert_eq!(js.position[0] as u64 * 1_000_000, m.log_time);
                assert_eq!(js.effort, [2.0, 3.0]);
            }
            if m.channel.topic == TOPIC_REFERENCE_EE_POSE {
                let p: PoseStamped = ros::decode(&m.data).unwrap();
                assert_eq!(p.pose.position.z, 0.3);
                assert_eq!(m.log_time, 3_000_000);
            }
        }
        assert_eq!(topics[TOPIC_JOINT_STATES], 5);
        assert_eq!(topics[TOPIC_EE_POSE], 5);
        assert_eq!(topics[TOPIC_PLANT_TIMING], 4, "state 0 has no tick");
        assert_eq!(topics[TOPIC_REFERENCE_JOINT_STATES], 1);
        assert_eq!(topics[TOPIC_CONTROLLER_STATUS], 1);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        // 5 + 5 + 4 plant, 4 controller messages.
        assert_eq!(summary.stats.unwrap().message_count, 18);
    }
}
