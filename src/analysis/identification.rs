//! The samples of a recorded run for identification
//! ([`crate::dynamics::identification`]), and what the log says about the
//! run's robot.
//!
//! * `/joint_states` give `q`, `q̇` and the applied torque `τ` (effort,
//!   after saturation) of every plant tick; the effort of state `k+1` is
//!   the torque held over `[t_k, t_k+1]` (docs/LOGGING.md). Consecutive
//!   ticks form [`Segment`]s; a gap (messages lost by the recorder) starts
//!   a new one.
//! * The run's plant friction: `[plant.friction]` of the attached
//!   experiment file (enabled, and its shape), the default plant's without
//!   one.
//! * The robot: the robot file the recorder attached (and the URDF it
//!   names), loaded from the log itself ([`LogSamples::attached_robot`]),
//!   so that a log identifies from any directory and on any machine; the
//!   plant model's name and joints (metadata `torqueloop.model.plant`)
//!   against which another robot file is checked
//!   ([`LogSamples::check_robot`]).
//! * Whether the log is complete: a log without its summary (a killed
//!   recorder) or cut mid-chunk is read up to its last complete chunk, and
//!   [`LogSamples::truncated`] says so.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;

use super::limits::AttachedFile;
use crate::dynamics::identification::Segment;
use crate::log::reader::{
    ChannelInfo, JointStateBuf, LogVisitor, MessageRef, ReadError, ReadOptions, decode_joint_state,
    read_file,
};
use crate::log::ros::TOPIC_JOINT_STATES;
use crate::model::robot_file::load_robot_toml_str_with;
use crate::model::urdf::load_urdf_str;
use crate::model::{FrictionShape, MAX_FILE_BYTES, Model};
use crate::sim::PlantFriction;

/// The log cannot be used for identification (bad input).
#[derive(Debug, thiserror::Error)]
pub enum SamplesError {
    /// The reader's error (an I/O error names the path itself).
    #[error("{}", read_message(.path, .source))]
    Read { path: String, source: ReadError },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

fn read_message(path: &str, e: &ReadError) -> String {
    match e {
        ReadError::Io { .. } => e.to_string(),
        other => format!("{path}: {other}"),
    }
}

/// The plant model as the log's metadata (`torqueloop.model.plant`)
/// describes it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoggedModel {
    pub name: String,
    pub joints: Vec<String>,
    /// [`Model::fingerprint`] of the plant's model (payload included).
    pub fingerprint: String,
}

/// The samples of a log and what it says about its run.
#[derive(Clone, Debug)]
pub struct LogSamples {
    /// The log file.
    pub path: PathBuf,
    /// Plant period [s].
    pub period: f64,
    pub segments: Vec<Segment>,
    pub ticks: usize,
    /// `robot_file` of `torqueloop.run`: the path the run loaded (relative
    /// to the run's working directory).
    pub robot_file: Option<String>,
    /// `[plant.friction]` of the attached experiment file.
    pub plant_friction: PlantFriction,
    /// The attached experiment file was found (else `plant_friction` is
    /// the default plant's).
    pub experiment_attached: bool,
    pub plant_model: Option<LoggedModel>,
    /// The attached TOML and URDF files (robot and experiment files).
    pub attachments: Vec<AttachedFile>,
    /// The log ends with its summary.
    pub finalized: bool,
    /// Why reading stopped early, if it did.
    pub note: Option<String>,
}

/// One `/joint_states` message: log time [ns], positions, velocities,
/// efforts.
type Row = (u64, Vec<f64>, Vec<f64>, Vec<f64>);

#[derive(Default)]
struct Collect {
    channel: Option<u16>,
    buf: JointStateBuf,
    period_ns: Option<u64>,
    robot_file: Option<String>,
    plant_model: Option<LoggedModel>,
    plant_friction: Option<PlantFriction>,
    attachments: Vec<AttachedFile>,
    rows: Vec<Row>,
    error: Option<String>,
}

impl LogVisitor for Collect {
    fn channel(&mut self, c: &ChannelInfo) {
        if c.topic == TOPIC_JOINT_STATES {
            self.channel = Some(c.id);
        }
    }

    fn message(&mut self, m: &MessageRef<'_>) {
        if Some(m.channel_id) != self.channel || self.error.is_some() {
            return;
        }
        if let Err(e) = decode_joint_state(m.data, &mut self.buf, false) {
            self.error = Some(format!(
                "{TOPIC_JOINT_STATES} message {}: {e:?}",
                m.sequence
            ));
            return;
        }
        if let Err(e) = check_joint_state(&self.buf) {
            self.error = Some(format!("{TOPIC_JOINT_STATES} message {}: {e}", m.sequence));
            return;
        }
        let b = &self.buf;
        self.rows.push((
            m.log_time,
            b.position.clone(),
            b.velocity.clone(),
            b.effort.clone(),
        ));
    }

    fn metadata(&mut self, name: &str, e: &BTreeMap<String, String>) {
        match name {
            "torqueloop.run" => {
                self.period_ns = e.get("period_ns").and_then(|v| v.trim().parse().ok());
                self.robot_file = e.get("robot_file").cloned();
            }
            "torqueloop.model.plant" => {
                let get = |k: &str| e.get(k).cloned().unwrap_or_default();
                self.plant_model = Some(LoggedModel {
                    name: get("name"),
                    joints: get("joints")
                        .split(',')
                        .filter(|j| !j.is_empty())
                        .map(str::to_string)
                        .collect(),
                    fingerprint: get("fingerprint"),
                });
            }
            _ => {}
        }
    }

    fn attachment(&mut self, name: &str, media_type: &str, data: &[u8]) {
        if !matches!(media_type, "application/toml" | "application/xml")
            || data.len() as u64 > MAX_FILE_BYTES
        {
            return;
        }
        // The experiment file is the first TOML attachment with an
        // [experiment] table.
        if self.plant_friction.is_none()
            && media_type == "application/toml"
            && let Ok(text) = std::str::from_utf8(data)
            && let Ok(doc) = text.parse::<toml::Table>()
            && doc.contains_key("experiment")
        {
            let friction = doc
                .get("plant")
                .and_then(|p| p.get("friction"))
                .and_then(|f| f.clone().try_into::<PlantFriction>().ok());
            self.plant_friction = Some(friction.unwrap_or_default());
        }
        self.attachments.push(AttachedFile {
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: data.to_vec(),
        });
    }
}

/// A state message usable for identification: equal numbers of
/// positions, velocities and efforts, all finite.
fn check_joint_state(b: &JointStateBuf) -> Result<(), String> {
    let n = b.position.len();
    if b.effort.is_empty() {
        return Err("no effort: the log has no joint torques τ to identify from".into());
    }
    if b.velocity.len() != n || b.effort.len() != n {
        return Err(format!(
            "{n} positions, {} velocities and {} efforts",
            b.velocity.len(),
            b.effort.len()
        ));
    }
    if !b
        .position
        .iter()
        .chain(&b.velocity)
        .chain(&b.effort)
        .all(|v| v.is_finite())
    {
        return Err("a value is not finite".into());
    }
    Ok(())
}

/// Reads the samples of `path` (module docs). A log that is not a regular
/// file, not MCAP, or has no usable `/joint_states` is an error.
pub fn read_samples(path: &Path) -> Result<LogSamples, SamplesError> {
    let shown = path.display().to_string();
    let invalid = |message: String| SamplesError::Invalid {
        path: shown.clone(),
        message,
    };
    let mut c = Collect::default();
    let report =
        read_file(path, &mut c, &ReadOptions::default()).map_err(|source| SamplesError::Read {
            path: shown.clone(),
            source,
        })?;
    if let Some(e) = c.error {
        return Err(invalid(e));
    }
    if c.rows.is_empty() {
        let why = if c.channel.is_none() {
            format!("no {TOPIC_JOINT_STATES} channel")
        } else {
            format!("no {TOPIC_JOINT_STATES} message")
        };
        let note = report.note.map(|n| format!(" ({n})")).unwrap_or_default();
        return Err(invalid(format!("{why}{note}")));
    }
    let period_ns = match c.period_ns {
        Some(p) if p > 0 => p,
        _ => {
            // the smallest positive step between consecutive messages
            c.rows
                .windows(2)
                .map(|w| w[1].0.saturating_sub(w[0].0))
                .filter(|d| *d > 0)
                .min()
                .ok_or_else(|| invalid("cannot tell the plant period".into()))?
        }
    };
    let n = c.rows[0].1.len();
    if let Some(r) = c.rows.iter().find(|r| r.1.len() != n) {
        return Err(invalid(format!(
            "joint count changes from {n} to {} at log time {} ns",
            r.1.len(),
            r.0
        )));
    }
    let mut segments = Vec::new();
    let mut start = 0;
    for k in 1..=c.rows.len() {
        if k == c.rows.len() || Some(c.rows[k].0) != c.rows[k - 1].0.checked_add(period_ns) {
            let seg = &c.rows[start..k];
            let mat =
                |f: fn(&Row) -> &Vec<f64>| DMatrix::from_fn(seg.len(), n, |i, j| f(&seg[i])[j]);
            // The effort of state k+1 is the torque held over [t_k, t_k+1].
            let tau = DMatrix::from_fn(seg.len().saturating_sub(1), n, |i, j| seg[i + 1].3[j]);
            segments.push(Segment {
                q: mat(|r| &r.1),
                qd: mat(|r| &r.2),
                tau,
            });
            start = k;
        }
    }
    Ok(LogSamples {
        path: path.to_path_buf(),
        period: period_ns as f64 * 1e-9,
        ticks: c.rows.len(),
        segments,
        robot_file: c.robot_file,
        experiment_attached: c.plant_friction.is_some(),
        plant_friction: c.plant_friction.unwrap_or_default(),
        plant_model: c.plant_model,
        attachments: c.attachments,
        finalized: report.finalized,
        note: report.note,
    })
}

impl LogSamples {
    /// Number of joints of the samples.
    pub fn dof(&self) -> usize {
        self.segments.first().map_or(0, |s| s.q.ncols())
    }

    /// Why the log is incomplete (no summary: a killed recorder, or cut
    /// mid-chunk), if it is: the samples are those read up to there.
    pub fn truncated(&self) -> Option<String> {
        match (&self.note, self.finalized) {
            (Some(n), _) => Some(n.clone()),
            (None, false) => Some("the log has no summary (the recorder did not finish it)".into()),
            (None, true) => None,
        }
    }

    /// The run's friction shape ([`Self::plant_friction`]), to set on the
    /// model the samples are identified with.
    pub fn friction_shape(&self) -> FrictionShape {
        FrictionShape {
            smoothing: self.plant_friction.smoothing,
            stribeck_velocity: self.plant_friction.stribeck_velocity,
        }
    }

    /// The robot file the recorder attached, loaded from the log (a robot
    /// TOML with the attached URDF it names), and its attachment name.
    pub fn attached_robot(&self) -> Result<(Model, String), String> {
        let wanted = self
            .robot_file
            .as_deref()
            .and_then(|p| Path::new(p).file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or("the log names no robot file")?;
        let robot = self
            .attachments
            .iter()
            .find(|a| a.name == wanted)
            .ok_or_else(|| format!("the robot file {wanted} is not attached to the log"))?;
        let text = std::str::from_utf8(&robot.data)
            .map_err(|_| format!("the attached {wanted} is not UTF-8"))?;
        let source = format!("{} (attached {wanted})", self.path.display());
        let model = if wanted.ends_with(".urdf") {
            load_urdf_str(text, &source).and_then(|b| b.build())
        } else {
            // its `urdf = "…"`: the attachment of that file name
            let read = |p: &Path| -> std::io::Result<String> {
                let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
                let a = self
                    .attachments
                    .iter()
                    .find(|a| Some(&a.name) == name.as_ref())
                    .ok_or_else(|| {
                        std::io::Error::new(std::io::ErrorKind::NotFound, "not attached to the log")
                    })?;
                String::from_utf8(a.data.clone())
                    .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
            };
            let stem = wanted.trim_end_matches(".toml");
            load_robot_toml_str_with(text, &source, Path::new(""), stem, &read)
        }
        .map_err(|e| format!("the attached robot file does not load: {e}"))?;
        Ok((model, wanted))
    }

    /// Refuses a robot that is not the run's: its joints (names, in order)
    /// must be those of the plant model the log describes. A model whose
    /// parameters differ is the robot of the run (identification is there
    /// to find such differences; the plant's model also carries a payload).
    pub fn check_robot(&self, model: &Model, shown: &str) -> Result<(), String> {
        let Some(logged) = &self.plant_model else {
            return Ok(());
        };
        let joints: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
        if logged.joints != joints {
            return Err(format!(
                "{shown} is not the robot of this run: it has the joints [{}] (model {:?}), \
                 the log's plant model {:?} has [{}]",
                joints.join(", "),
                model.name,
                logged.name,
                logged.joints.join(", ")
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_without_effort_is_refused_with_its_reason() {
        let b = JointStateBuf {
            position: vec![0.0, 1.0],
            velocity: vec![0.0, 0.0],
            ..JointStateBuf::default()
        };
        let e = check_joint_state(&b).unwrap_err();
        assert!(e.contains("no joint torques"), "{e}");
        let b = JointStateBuf {
            effort: vec![1.0],
            ..b
        };
        assert!(check_joint_state(&b).unwrap_err().contains("1 efforts"));
    }
}
