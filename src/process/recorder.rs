//! The recorder: telemetry records → one MCAP file per run.
//!
//! [`Recorder`] turns [`PlantRecord`]s, [`ControllerRecord`]s and
//! [`ReportMsg`]s into the log's messages (see [`crate::log::ros`]): it
//! computes the end-effector pose from each state with its own model,
//! checks every sequence number (a gap is counted and logged as a `drop`
//! event, never silent), turns safe-mode flag changes into events, writes
//! histogram snapshots to `/histograms` and to `.hgrm` files next to the
//! log, and records the metadata and attachments of the run.
//!
//! [`run_recorder`] is the `torqueloop record` process: it subscribes to the
//! experiment's log services and writes until the plant's final record has
//! arrived and both loops have gone (or SIGINT/SIGTERM, or the plant falls
//! silent), then finalizes the file. [`record_lockstep_in_process`] writes
//! the same log from an in-process lockstep run (tests, benchmarks).

mod view;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::{Rotation3, UnitQuaternion};
use serde::Serialize;
use thiserror::Error;

use super::core::{ControllerCore, PlantCore, PlantSetup, Summary};
use crate::config::{BuildError, Experiment};
use crate::dynamics::{self, Data};
use crate::ipc::estimate::EstimateRecord;
use crate::ipc::telemetry::{
    ControllerRecord, ForeignTelemetry, LogRecord, NO_COMMAND, PlantRecord, Received, ReportMsg,
    TelemetrySubscriber, report_kind,
};
use crate::ipc::{IpcError, Peer, state_flags};
use crate::log::events::EventKind;
use crate::log::ros::{Event, Histogram};
use crate::log::scene::SceneTrack;
use crate::log::writer::{LogError, LogInfo, McapLog};
use crate::model::Model;
use crate::rt::clock::now_ns;
use crate::rt::hist;
use crate::safety::events as plant_events;

/// How long the recorder waits for the loops to appear.
pub const RECORDER_STARTUP_TIMEOUT: Duration = Duration::from_secs(30);
/// After the plant's final record: how long to wait for the loops' last
/// records and reports.
pub const RECORDER_LINGER: Duration = Duration::from_secs(2);
/// With no data and no plant publisher for this long, the plant is gone.
pub const RECORDER_SILENCE: Duration = Duration::from_secs(2);
/// After SIGINT/SIGTERM: how long to wait for the loops (stopped by the
/// same signal) to deliver their final records and reports.
pub const RECORDER_STOP_LINGER: Duration = Duration::from_millis(400);
/// Without data for this long, look for dead nodes every this often (a
/// killed loop's log publisher stays registered until someone removes it).
pub const RECORDER_CLEANUP_EVERY: Duration = Duration::from_millis(200);

/// Failures of the recorder.
#[derive(Debug, Error)]
pub enum RecordError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Live(#[from] super::live::LiveError),
}

/// Counts of one record stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct StreamStats {
    pub records: u64,
    /// Records missing from the sequence (dropped somewhere on the way).
    pub dropped: u64,
    /// Records that arrived twice or out of order (ignored).
    pub out_of_order: u64,
    /// Sender restarts (a new epoch).
    pub restarts: u64,
}

/// What a recorder wrote.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecorderStats {
    pub path: String,
    pub plant: StreamStats,
    pub controller: StreamStats,
    /// Parameter-estimate records (`log/estimate`; adaptive laws only).
    pub estimate: StreamStats,
    pub reports: u64,
    pub messages: u64,
    /// Safe-mode entries (`safe_mode_enter` events).
    pub safe_mode_events: u64,
    /// `controller_dead` events (dead-node detection in the plant).
    pub controller_dead_events: u64,
    /// Commands the plant rejected (NaN/∞ or out of range), from the
    /// plant's event bits.
    pub rejected_commands: u64,
    /// The plant's final state was recorded.
    pub complete: bool,
    /// The recording ended on SIGINT/SIGTERM.
    pub interrupted: bool,
    /// The plant went away without its final state.
    pub plant_lost: bool,
    pub hgrm_files: Vec<String>,
    /// Recorder process CPU time [s] (user + system) over the recording.
    pub cpu_s: f64,
    pub wall_s: f64,
    /// Joined a running experiment (`record --attach`): the log starts at
    /// the first tick that arrived, earlier ones are not drops.
    pub attached: bool,
    /// The live view's counts (`--live`); its drops are not the log's.
    pub live: Option<super::live::LiveStats>,
    /// Commands whose state never reached the recorder: no
    /// `/controller/tracking_error` for them (`log::tracking`).
    pub tracking_unmatched: u64,
    /// Batches and reports refused: not this run's nonce, or implausible
    /// (`foreign_telemetry` events; docs/SECURITY.md).
    pub foreign: ForeignTelemetry,
}

impl RecorderStats {
    pub fn dropped(&self) -> u64 {
        self.plant.dropped + self.controller.dropped + self.estimate.dropped
    }
}

#[derive(Debug, Default)]
struct SeqCheck {
    epoch: Option<u64>,
    next: u64,
    stats: StreamStats,
    /// The first sender's numbering starts where we joined (attach).
    joined_mid_run: bool,
}

impl SeqCheck {
    /// Account for `seq` from the sender `epoch`; returns the number of
    /// records missing before it, or None if it is a duplicate/old.
    fn check(&mut self, epoch: u64, seq: u64) -> Option<u64> {
        if self.epoch != Some(epoch) {
            if self.epoch.is_some() {
                self.stats.restarts += 1;
            }
            // Every sender numbers from 0: records missing at its start are
            // drops too (unless we joined the first sender mid-run).
            self.next = if self.epoch.is_none() && self.joined_mid_run {
                seq
            } else {
                0
            };
            self.epoch = Some(epoch);
        }
        if seq < self.next {
            self.stats.out_of_order += 1;
            return None;
        }
        let gap = seq - self.next;
        self.stats.dropped += gap;
        self.stats.records += 1;
        self.next = seq + 1;
        Some(gap)
    }
}

/// Machine facts recorded in the log's metadata.
pub fn machine_metadata() -> BTreeMap<String, String> {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpuinfo = read("/proc/cpuinfo");
    let cpu_model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .unwrap_or("unknown")
        .trim()
        .to_string();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mut m = BTreeMap::new();
    m.insert(
        "kernel".into(),
        read("/proc/sys/kernel/osrelease").trim().to_string(),
    );
    m.insert(
        "kernel_version".into(),
        read("/proc/sys/kernel/version").trim().to_string(),
    );
    m.insert(
        "hostname".into(),
        read("/proc/sys/kernel/hostname").trim().to_string(),
    );
    m.insert("cpu_model".into(), cpu_model);
    m.insert("cores".into(), cores.to_string());
    let preempt_rt = std::path::Path::new("/sys/kernel/realtime").exists();
    m.insert("preempt_rt".into(), preempt_rt.to_string());
    m
}

/// Turns telemetry into an MCAP file.
pub struct Recorder {
    log: McapLog<BufWriter<File>>,
    path: PathBuf,
    model: Model,
    data: Data,
    plant_seq: SeqCheck,
    controller_seq: SeqCheck,
    /// The parameter estimates' channel (laws with an estimate only).
    estimates: Option<super::estimates::EstimateLog>,
    estimate_seq: SeqCheck,
    last_plant_flags: u32,
    last_tick: u64,
    period_ns: u64,
    /// Tick the current safe-mode episode began, and whether a rejected
    /// command was logged in it.
    safe_since: Option<u64>,
    rejection_logged: bool,
    reaction: &'static str,
    watchdog_ticks: u32,
    /// The experiment's law (for messages).
    law: String,
    stats: RecorderStats,
    started: Instant,
    cpu0: f64,
    /// The robot description and `/tf` (`log::scene`).
    scene: SceneTrack,
    /// Tracking error, Cartesian error, effort limits (`log::tracking`).
    tracking: crate::log::tracking::TrackingLog,
    /// `/scene/markers` (`log::markers`).
    markers: crate::log::markers::SceneMarkers,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// The `.hgrm` file of `source`'s `metric` for the log at `out`:
/// `<dir>/<stem>.<source>.<metric>.hgrm`.
pub fn hgrm_path(out: &Path, source: &str, metric: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.{source}.{metric}.hgrm"))
}

/// The contact planes' touching frames (`contact_frames`, comma-separated,
/// plane order) and the sensor frame (`sensor_frame`, also the frame id of
/// `/sensor/wrench`) of `exp`, when it has them.
fn contact_metadata<W: std::io::Write + std::io::Seek>(
    exp: &Experiment,
    log: &mut McapLog<W>,
    run: &mut BTreeMap<String, String>,
) {
    let frames = &exp.plant_model.frames;
    if !exp.environment.is_empty() {
        let names: Vec<&str> = exp
            .environment
            .planes
            .iter()
            .map(|p| frames[p.frame].name.as_str())
            .collect();
        run.insert("contact_frames".into(), names.join(","));
        run.insert("tool_planes".into(), tool_planes(exp));
        if let Some(p) = exp.controller.force_directions() {
            // row-major 3×3, world axes
            let rows: Vec<[f64; 3]> = (0..3).map(|r| [p[(r, 0)], p[(r, 1)], p[(r, 2)]]).collect();
            run.insert(
                "force_directions".into(),
                serde_json::json!(rows).to_string(),
            );
        }
    }
    if let Some(f) = exp.sensor_frame {
        run.insert("sensor_frame".into(), frames[f].name.clone());
        log.set_sensor_frame(&frames[f].name);
    }
}

/// The planes touched by the tool (`tool_planes`, comma-separated plane
/// indices): those whose touching frame is on the end-effector frame's body
/// or a body beyond it — the force a force law regulates
/// (`analysis::contact`'s force error), unlike e.g. the elbow on a second
/// surface.
fn tool_planes(exp: &Experiment) -> String {
    let m = &exp.plant_model;
    let ee = m.frames[m.ee_frame].parent;
    let on_tool = |frame: usize| {
        let mut j = m.frames[frame].parent;
        loop {
            if j == ee {
                return true;
            }
            match j {
                Some(k) => j = m.joints[k].parent,
                None => return false,
            }
        }
    };
    let planes = exp.environment.planes.iter().enumerate();
    let idx: Vec<String> = planes
        .filter(|(_, p)| on_tool(p.frame))
        .map(|(i, _)| i.to_string())
        .collect();
    idx.join(",")
}

impl Recorder {
    /// Create the log at `out` for `exp` and write its metadata and
    /// attachments.
    pub fn create(exp: &Experiment, out: &Path) -> Result<Self, RecordError> {
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RecordError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let model = exp.plant_model.clone();
        let info = LogInfo {
            period_ns: exp.period_ns,
            joint_names: model.joints.iter().map(|j| j.name.clone()).collect(),
        };
        let mut log = McapLog::create(out, info)?;
        let t0 = now_ns();
        let mut run = BTreeMap::new();
        run.insert(
            "torqueloop_version".into(),
            env!("CARGO_PKG_VERSION").to_string(),
        );
        run.insert("experiment".into(), exp.name.clone());
        run.insert("experiment_file".into(), exp.path.display().to_string());
        run.insert("robot_file".into(), exp.robot_path.display().to_string());
        run.insert("rate_hz".into(), exp.rate_hz.to_string());
        run.insert("period_ns".into(), exp.period_ns.to_string());
        run.insert("duration_s".into(), exp.duration.to_string());
        run.insert("ticks".into(), exp.ticks.to_string());
        run.insert("clock".into(), format!("{:?}", exp.clock).to_lowercase());
        run.insert("controller_law".into(), exp.controller.law().to_string());
        run.insert(
            "reference".into(),
            match &exp.trajectory {
                crate::config::TrajectorySection::Joint(_) => "joint",
                crate::config::TrajectorySection::Cartesian(_) => "cartesian",
            }
            .to_string(),
        );
        run.insert("start_monotonic_ns".into(), t0.to_string());
        contact_metadata(exp, &mut log, &mut run);
        log.metadata("torqueloop.run", run)?;
        log.metadata(
            "torqueloop.experiment_config",
            BTreeMap::from([
                ("path".into(), exp.path.display().to_string()),
                ("toml".into(), exp.text.clone()),
            ]),
        )?;
        for (name, m) in [
            ("plant", &exp.plant_model),
            ("controller", &exp.controller_model),
        ] {
            log.metadata(&format!("torqueloop.model.{name}"), model_metadata(m))?;
        }
        log.metadata("torqueloop.machine", machine_metadata())?;
        log.attach(
            &file_name(&exp.path),
            "application/toml",
            exp.text.as_bytes(),
            0,
        )?;
        // The robot description: the robot file and, if it points to one,
        // the URDF it loads.
        for p in robot_files(&exp.robot_path) {
            if let Ok(bytes) = std::fs::read(&p) {
                let media = match p.extension().and_then(|e| e.to_str()) {
                    Some("urdf") => "application/xml",
                    Some("toml") => "application/toml",
                    _ => "application/octet-stream",
                };
                log.attach(&file_name(&p), media, &bytes, 0)?;
            }
        }
        // The law's names and initial estimate, if it has one (a law that
        // cannot be built here, e.g. one outside this process, has none).
        let law = exp.build_controller().ok();
        let estimate = law.as_ref().and_then(|l| l.parameter_estimate());
        let estimates = super::estimates::EstimateLog::create(exp, estimate, &mut log)?;
        let scene = SceneTrack::new(&model, exp.rate_hz, exp.period_ns);
        scene.write_description(&mut log, t0)?;
        let (tracking, markers) = view::topics(exp, &model, &mut log)?;
        log.flush()?;
        let data = Data::new(&model);
        Ok(Self {
            log,
            path: out.to_path_buf(),
            model,
            data,
            plant_seq: SeqCheck::default(),
            controller_seq: SeqCheck::default(),
            estimates,
            estimate_seq: SeqCheck::default(),
            last_plant_flags: 0,
            last_tick: 0,
            period_ns: exp.period_ns,
            safe_since: None,
            rejection_logged: false,
            reaction: match exp.safety.reaction {
                crate::safety::Reaction::Damp => "damp",
                crate::safety::Reaction::Hold => "hold",
                crate::safety::Reaction::Zero => "zero",
            },
            watchdog_ticks: exp.safety.watchdog_ticks,
            law: exp.controller.law().to_string(),
            stats: RecorderStats {
                path: out.display().to_string(),
                ..RecorderStats::default()
            },
            started: Instant::now(),
            cpu0: crate::rt::clock::process_cpu_s(),
            scene,
            tracking,
            markers,
        })
    }

    fn event(
        &mut self,
        tick: u64,
        source: &str,
        kind: EventKind,
        detail: String,
    ) -> Result<(), RecordError> {
        self.named_event(tick, source, kind.as_str(), detail)
    }

    /// An event of any name (a loop process's own, from a report).
    fn named_event(
        &mut self,
        tick: u64,
        source: &str,
        kind: &str,
        detail: String,
    ) -> Result<(), RecordError> {
        let ev = Event {
            tick,
            t_plant: tick as f64 * self.log_period_s(),
            source: source.into(),
            kind: kind.into(),
            detail,
        };
        self.log.write_event(&ev, now_ns())?;
        Ok(())
    }

    fn log_period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// One plant record from the sender `epoch`.
    pub fn plant(&mut self, epoch: u64, rec: &PlantRecord) -> Result<(), RecordError> {
        let seq = rec.state.seq;
        let Some(gap) = self.plant_seq.check(epoch, seq) else {
            return Ok(());
        };
        if gap > 0 {
            self.event(
                seq,
                "recorder",
                EventKind::Drop,
                format!("{gap} plant records missing before state {seq}"),
            )?;
        }
        if seq == 0 {
            self.event(
                0,
                "plant",
                EventKind::Start,
                format!("experiment started, {} joints", rec.state.dof),
            )?;
        }
        self.safety_events(seq, rec)?;
        self.last_tick = seq;
        let n = (rec.state.dof as usize).min(self.model.dof());
        let ee = (n == self.model.dof()).then(|| {
            dynamics::forward_kinematics(&self.model, &mut self.data, &rec.state.q[..n]);
            let f = dynamics::kinematics::frame_pose(&self.data, self.model.ee_frame);
            let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(f.rot));
            ([f.trans.x, f.trans.y, f.trans.z], [q.i, q.j, q.k, q.w])
        });
        self.log.write_plant(rec, ee)?;
        if ee.is_some() {
            let last = rec.state.is_final();
            let (data, log) = (&self.data, &mut self.log);
            self.scene.state(data, seq, last, rec.state.t_pub_ns, log)?;
        }
        self.view_state(rec, ee.map(|(p, _)| p))?;
        if rec.state.is_final() {
            self.stats.complete = true;
            self.event(seq, "plant", EventKind::End, format!("final state {seq}"))?;
        }
        Ok(())
    }

    /// Safe-mode transitions (from the state's SAFE_MODE flag, named by
    /// the plant's event bits), dead controllers and rejected commands.
    fn safety_events(&mut self, seq: u64, rec: &PlantRecord) -> Result<(), RecordError> {
        let flags = rec.state.flags;
        let ev = plant_events::decode(rec.events);
        let was_safe = self.last_plant_flags & state_flags::SAFE_MODE != 0;
        let safe = flags & state_flags::SAFE_MODE != 0;
        self.last_plant_flags = flags;
        if ev.controller_dead {
            self.stats.controller_dead_events += 1;
            self.event(
                seq,
                "plant",
                EventKind::ControllerDead,
                plant_events::CONTROLLER_DEAD_DETAIL.into(),
            )?;
        }
        let rejected = ev.rejected.is_some();
        self.stats.rejected_commands += rejected as u64;
        if safe && !was_safe {
            self.stats.safe_mode_events += 1;
            self.safe_since = Some(seq);
            self.rejection_logged = rejected;
            let reason = ev.describe_reason(self.watchdog_ticks);
            self.event(
                seq,
                "plant",
                EventKind::SafeModeEnter,
                format!(
                    "{reason}; tick {seq}; reaction {}; state flags {flags:#x}, event bits {:#x}",
                    self.reaction, rec.events
                ),
            )?;
        } else if !safe && was_safe {
            let since = self.safe_since.take();
            self.event(
                seq,
                "plant",
                EventKind::SafeModeExit,
                format!(
                    "control resumed at tick {seq}{}",
                    since.map_or(String::new(), |t| format!(
                        " after {} ticks in safe mode (since tick {t})",
                        seq - t
                    ))
                ),
            )?;
        } else if let Some(rejection) = ev.rejected.filter(|_| safe && !self.rejection_logged) {
            // Once per episode; the plant's summary counts them all.
            self.rejection_logged = true;
            let what = rejection.describe();
            self.event(
                seq,
                "plant",
                EventKind::CommandRejected,
                format!("the command answering state {} held {what}", seq - 1),
            )?;
        }
        Ok(())
    }

    /// One controller record from the sender `epoch`.
    pub fn controller(&mut self, epoch: u64, rec: &ControllerRecord) -> Result<(), RecordError> {
        let restarts = self.controller_seq.stats.restarts;
        let had_epoch = self.controller_seq.epoch.is_some();
        let Some(gap) = self.controller_seq.check(epoch, rec.log_seq) else {
            return Ok(());
        };
        let tick = rec.cmd.answers_seq;
        if had_epoch && self.controller_seq.stats.restarts > restarts {
            self.event(
                tick,
                "controller",
                EventKind::Reattach,
                "a new controller process attached".into(),
            )?;
        }
        if gap > 0 {
            self.event(
                tick,
                "recorder",
                EventKind::Drop,
                format!(
                    "{gap} controller records missing before record {}",
                    rec.log_seq
                ),
            )?;
        }
        self.log.write_controller(rec)?;
        self.view_command(rec)?;
        Ok(())
    }

    /// One parameter-estimate record from the sender `epoch` (a record
    /// the experiment's law does not make is counted and dropped).
    pub fn estimate(&mut self, epoch: u64, rec: &EstimateRecord) -> Result<(), RecordError> {
        let Some(gap) = self.estimate_seq.check(epoch, rec.log_seq) else {
            return Ok(());
        };
        let tick = rec.answers_seq;
        if gap > 0 {
            self.event(
                tick,
                "recorder",
                EventKind::Drop,
                format!(
                    "{gap} parameter-estimate records missing before record {}",
                    rec.log_seq
                ),
            )?;
        }
        match self.estimates.as_mut() {
            Some(e) => e.write(&mut self.log, rec)?,
            None if rec.log_seq == 0 => self.event(
                tick,
                "controller",
                EventKind::BadReport,
                format!(
                    "parameter estimates from a controller whose law ({}) has none",
                    self.law
                ),
            )?,
            None => {}
        }
        Ok(())
    }

    /// A report of a loop process.
    pub fn report(&mut self, msg: &ReportMsg) -> Result<(), RecordError> {
        self.stats.reports += 1;
        let source = msg.source().map_or("unknown", Peer::name);
        let name = msg.name();
        match msg.kind {
            report_kind::HISTOGRAM => match hist::decode_v2(msg.data()) {
                Ok(h) => {
                    let s = hist::LatencyStats::of(&h);
                    let m = Histogram::from_stats(source, &name, &s, msg.data().to_vec());
                    let t = self.last_tick.saturating_mul(self.period_ns);
                    self.log.write_histogram(&m, t, now_ns())?;
                    let path = hgrm_path(&self.path, source, &name);
                    let mut f = File::create(&path).map_err(|source| RecordError::Io {
                        path: path.display().to_string(),
                        source,
                    })?;
                    hist::write_hgrm(&h, &mut f).map_err(|source| RecordError::Io {
                        path: path.display().to_string(),
                        source,
                    })?;
                    self.stats.hgrm_files.push(path.display().to_string());
                }
                Err(e) => self.event(
                    self.last_tick,
                    source,
                    EventKind::BadReport,
                    format!("histogram {name}: {e}"),
                )?,
            },
            report_kind::RT_SETTINGS | report_kind::SUMMARY => {
                let what = if msg.kind == report_kind::RT_SETTINGS {
                    "realtime"
                } else {
                    "summary"
                };
                let text = String::from_utf8_lossy(msg.data()).into_owned();
                let mut m = BTreeMap::new();
                if let Ok(serde_json::Value::Object(obj)) =
                    serde_json::from_str::<serde_json::Value>(&text)
                {
                    for (k, v) in obj {
                        m.insert(
                            k,
                            match v {
                                serde_json::Value::String(s) => s,
                                v => v.to_string(),
                            },
                        );
                    }
                } else {
                    m.insert("text".into(), text);
                }
                self.log
                    .metadata(&format!("torqueloop.{what}.{source}"), m)?;
            }
            report_kind::EVENT => {
                let text = String::from_utf8_lossy(msg.data()).into_owned();
                self.named_event(self.last_tick, source, &name, text)?;
            }
            k => self.event(
                self.last_tick,
                source,
                EventKind::UnknownReport,
                format!("kind {k}"),
            )?,
        }
        Ok(())
    }

    /// Joining a running experiment: the log starts at the first record
    /// of each loop that arrives (earlier ones are not drops).
    pub fn join_mid_run(&mut self) {
        self.plant_seq.joined_mid_run = true;
        self.controller_seq.joined_mid_run = true;
        self.stats.attached = true;
    }

    /// Serve everything written from now on over `view` as well.
    pub fn serve_live(&mut self, view: &super::live::LiveView) {
        self.log.set_tap(view.tap());
    }

    /// The channels of the log.
    pub fn channels(&self) -> &[crate::log::writer::ChannelInfo] {
        self.log.channels()
    }

    /// The robot description (URDF) written into the log.
    pub fn robot_description(&self) -> &str {
        self.scene.urdf()
    }

    /// Close the open chunk if it is old enough; call often.
    pub fn tick(&mut self) -> Result<(), RecordError> {
        Ok(self.log.tick()?)
    }

    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    /// Write the recorder's own metadata and the summary; close the file.
    /// Log what was refused since the last call (`foreign_telemetry`),
    /// if anything was: `now` is the subscriber's running count.
    pub fn foreign_telemetry(&mut self, now: ForeignTelemetry) -> Result<(), RecordError> {
        let before = self.stats.foreign;
        if now == before {
            return Ok(());
        }
        self.stats.foreign = now;
        self.event(
            self.last_tick,
            "recorder",
            EventKind::ForeignTelemetry,
            format!(
                "refused {} batches and {} reports on this run's log services \
                 ({} and {} in all): not this run's nonce, or implausible — another process \
                 publishes there",
                now.batches - before.batches,
                now.reports - before.reports,
                now.batches,
                now.reports
            ),
        )
    }

    pub fn finish(mut self) -> Result<RecorderStats, RecordError> {
        self.stats.plant = self.plant_seq.stats;
        self.stats.controller = self.controller_seq.stats;
        self.stats.estimate = self.estimate_seq.stats;
        self.stats.wall_s = self.started.elapsed().as_secs_f64();
        self.stats.cpu_s = crate::rt::clock::process_cpu_s() - self.cpu0;
        self.stats.tracking_unmatched = self.tracking.unmatched();
        let tick = self.last_tick;
        if !self.stats.complete {
            let why = if self.stats.interrupted {
                "interrupted"
            } else {
                "plant lost"
            };
            self.event(
                tick,
                "recorder",
                EventKind::Incomplete,
                format!("recording ended without the final state ({why})"),
            )?;
        }
        self.stats.messages = self.log.counts().total;
        let json = serde_json::to_value(&self.stats).unwrap_or_default();
        let mut m = BTreeMap::new();
        if let serde_json::Value::Object(obj) = json {
            for (k, v) in obj {
                m.insert(k, v.to_string());
            }
        }
        self.log.metadata("torqueloop.recorder", m)?;
        self.log.finish()?;
        Ok(self.stats)
    }
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The robot file and, for a robot TOML that names a URDF, that URDF.
fn robot_files(robot: &Path) -> Vec<PathBuf> {
    let mut out = vec![robot.to_path_buf()];
    if robot.extension().and_then(|e| e.to_str()) == Some("toml")
        && let Ok(text) = std::fs::read_to_string(robot)
        && let Ok(v) = text.parse::<toml::Table>()
    {
        // `urdf = "…"` lives in the `[robot]` table.
        let urdf = v
            .get("robot")
            .and_then(|r| r.get("urdf"))
            .or_else(|| v.get("urdf"))
            .and_then(|u| u.as_str());
        if let Some(u) = urdf {
            let p = robot.parent().unwrap_or(Path::new(".")).join(u);
            out.push(p);
        }
    }
    out
}

/// Model summary and fingerprint for the metadata.
pub fn model_metadata(m: &Model) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    out.insert("name".into(), m.name.clone());
    out.insert("dof".into(), m.dof().to_string());
    out.insert("fingerprint".into(), format!("{:016x}", m.fingerprint()));
    out.insert("total_mass_kg".into(), m.total_mass().to_string());
    out.insert(
        "joints".into(),
        m.joints
            .iter()
            .map(|j| j.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    out.insert("ee_frame".into(), m.frames[m.ee_frame].name.clone());
    out.insert(
        "gravity".into(),
        format!("{} {} {}", m.gravity.x, m.gravity.y, m.gravity.z),
    );
    out
}

/// The `torqueloop record` process: subscribes to `exp`'s log services and
/// writes `out` until the run is over. `ready` is called once the
/// subscribers exist (the launcher starts the loops then).
pub fn run_recorder(
    exp: &Experiment,
    out: &Path,
    ready: impl FnOnce(),
) -> Result<RecorderStats, RecordError> {
    run_recorder_with(exp, out, &RecorderOptions::default(), ready)
}

/// What a `torqueloop record` does besides writing the log.
#[derive(Clone, Debug, Default)]
pub struct RecorderOptions {
    /// Serve the run live over the Foxglove WebSocket protocol here.
    pub live: Option<std::net::SocketAddr>,
    /// Join an experiment that is already running (from its next tick).
    pub attach: bool,
    /// The run to record (`--run-id`); `None`: *the* run of the
    /// experiment, waited for up to [`JOIN_WAIT`]. Its nonce comes from
    /// the environment (`run`) or the plant's run file
    /// ([`crate::ipc::run::join_run`]).
    pub run: Option<crate::ipc::RunId>,
}

/// At most one `foreign_telemetry` event per this interval (a flood of
/// forged batches must not flood the log).
const FOREIGN_EVENT_EVERY: Duration = Duration::from_millis(500);

/// How long a recorder started without `--run-id` waits for the run of its
/// experiment to appear.
pub const JOIN_WAIT: Duration = Duration::from_secs(30);

/// [`run_recorder`] with a live view and/or joining a running experiment;
/// `ready` is called once the subscribers (and the live view) exist.
pub fn run_recorder_with(
    exp: &Experiment,
    out: &Path,
    opts: &RecorderOptions,
    ready: impl FnOnce(),
) -> Result<RecorderStats, RecordError> {
    let run = crate::ipc::run::join_run(&exp.name, opts.run, JOIN_WAIT)?;
    let sub = TelemetrySubscriber::create(&exp.name, &run, "recorder")?;
    crate::ipc::install_termination_handler()
        .map_err(|e| IpcError::setup("installing the SIGINT/SIGTERM handler", e))?;
    let mut rec = Recorder::create(exp, out)?;
    if opts.attach {
        rec.join_mid_run();
    }
    let view = match opts.live {
        Some(addr) => {
            let description = crate::log::ros::encode(&crate::log::scene::RosString {
                data: rec.robot_description().to_string(),
            })
            .map_err(crate::log::writer::LogError::from)?;
            let latched = vec![(
                crate::log::scene::TOPIC_ROBOT_DESCRIPTION.to_string(),
                description,
            )];
            let view = super::live::LiveView::start(addr, rec.channels(), latched)?;
            eprintln!(
                "record: live view on ws://{} (Foxglove: Open connection → Foxglove WebSocket)",
                view.addr()
            );
            rec.serve_live(&view);
            Some(view)
        }
        None => None,
    };
    ready();
    let start = Instant::now();
    let mut last_data = Instant::now();
    let mut last_cleanup = Instant::now();
    let mut seen_publisher = false;
    let mut final_at: Option<Instant> = None;
    let mut stop_by: Option<Instant> = None;
    let mut error: Option<RecordError> = None;
    let mut last_foreign = Instant::now();
    loop {
        let n = sub.drain(|item| {
            if error.is_some() {
                return;
            }
            let r = match item {
                Received::Plant(b) => {
                    let epoch = PlantRecord::epoch(b);
                    PlantRecord::records(b)
                        .iter()
                        .try_for_each(|r| rec.plant(epoch, r))
                }
                Received::Controller(b) => {
                    let epoch = ControllerRecord::epoch(b);
                    ControllerRecord::records(b)
                        .iter()
                        .try_for_each(|r| rec.controller(epoch, r))
                }
                Received::Report(m) => rec.report(m),
            };
            if let Err(e) = r {
                error = Some(e);
            }
        })?;
        let n = n + sub.drain_estimates(|b| {
            if error.is_none() {
                let epoch = EstimateRecord::epoch(b);
                if let Err(e) = EstimateRecord::records(b)
                    .iter()
                    .try_for_each(|r| rec.estimate(epoch, r))
                {
                    error = Some(e);
                }
            }
        })?;
        if let Some(e) = error {
            return Err(e);
        }
        if last_foreign.elapsed() >= FOREIGN_EVENT_EVERY {
            rec.foreign_telemetry(sub.foreign())?;
            last_foreign = Instant::now();
        }
        rec.tick()?;
        let (plant_pubs, controller_pubs) = sub.publishers();
        seen_publisher |= plant_pubs > 0;
        if n > 0 {
            last_data = Instant::now();
        }
        if rec.stats.complete && final_at.is_none() {
            final_at = Some(Instant::now());
        }
        // A killed loop's publisher stays registered until its dead node is
        // removed: look for dead nodes while nothing arrives.
        if last_data.elapsed() > RECORDER_CLEANUP_EVERY
            && last_cleanup.elapsed() > RECORDER_CLEANUP_EVERY
        {
            let _ = sub.cleanup_dead_nodes();
            last_cleanup = Instant::now();
        }
        let loops_gone = plant_pubs == 0 && controller_pubs == 0 && n == 0;
        if crate::ipc::termination_requested() && stop_by.is_none() {
            // The loops got the same signal and are finishing: take their
            // last records and reports, but stop soon whatever happens.
            rec.stats.interrupted = !rec.stats.complete;
            stop_by = Some(Instant::now() + RECORDER_STOP_LINGER);
        }
        if let Some(t) = stop_by {
            if (rec.stats.complete && loops_gone) || Instant::now() > t {
                break;
            }
        } else if let Some(t) = final_at {
            // Done once both loops have flushed and left (their publishers
            // disappear), or after the linger time.
            if loops_gone || t.elapsed() > RECORDER_LINGER {
                break;
            }
        } else if (seen_publisher && plant_pubs == 0 && last_data.elapsed() > RECORDER_SILENCE)
            || (!seen_publisher && start.elapsed() > RECORDER_STARTUP_TIMEOUT)
        {
            // The plant went away without its final state (or never came).
            rec.stats.plant_lost = true;
            break;
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    rec.foreign_telemetry(sub.foreign())?;
    // The counts so far go into the log's metadata, the final ones to the
    // caller.
    rec.stats.live = view.as_ref().map(super::live::LiveView::stats);
    let mut stats = rec.finish()?;
    stats.live = view.map(super::live::LiveView::stop);
    Ok(stats)
}

/// Runs `exp` as an in-process lockstep loop (plant and controller chained
/// in this thread, the semantics of a lockstep run over IPC) and records it
/// to `out` through the same [`Recorder`]. Timestamps are real, the values
/// bit-reproducible.
pub fn record_lockstep_in_process(
    exp: &Experiment,
    out: &Path,
    skip_transient: f64,
) -> Result<(Summary, RecorderStats), RecordError> {
    let mut plant = PlantCore::new(&PlantSetup::of(exp), skip_transient);
    let mut ctrl = ControllerCore::of(exp)?;
    let mut rec = Recorder::create(exp, out)?;
    let (pe, ce) = (1, 1);
    let mut state = *plant.state();
    state.t_pub_ns = now_ns();
    rec.plant(
        pe,
        &PlantRecord {
            state,
            contact: plant.contact_record(),
            tau_ext: plant.tau_ext_record(),
            ..PlantRecord::zeroed()
        },
    )?;
    // Like the controller process, answer every state including the final
    // one (whose command is never applied).
    for k in 0..=exp.ticks {
        let t_rx = now_ns();
        let mut cmd = *ctrl.answer(&state, t_rx);
        cmd.t_sent_ns = now_ns();
        let mut crec = ControllerRecord {
            log_seq: k,
            cmd,
            t_state_pub_ns: state.t_pub_ns,
            t_done_ns: cmd.t_sent_ns,
            state_flags: state.flags,
            ..ControllerRecord::zeroed()
        };
        ctrl.fill_record(&mut crec);
        rec.controller(ce, &crec)?;
        if let Some(est) = ctrl.parameter_estimate() {
            let r = super::estimates::record_of(k, &state, cmd.t_sent_ns, &est);
            rec.estimate(ce, &r)?;
        }
        if k == exp.ticks {
            break;
        }
        let woke = now_ns();
        plant.tick(Some(&cmd));
        if k + 1 == exp.ticks {
            plant.mark_final();
        }
        let mut next = *plant.state();
        next.t_pub_ns = now_ns();
        let missed = plant.last_missed();
        rec.plant(
            pe,
            &PlantRecord {
                state: next,
                t_scheduled_ns: t_rx,
                t_woke_ns: woke,
                t_done_ns: next.t_pub_ns,
                round_trip_ns: if missed {
                    NO_COMMAND
                } else {
                    cmd.t_sent_ns - state.t_pub_ns
                },
                answered_seq: if missed { NO_COMMAND } else { cmd.answers_seq },
                missed: missed as u32,
                events: plant.last_events(),
                contact: plant.contact_record(),
                tau_ext: plant.tau_ext_record(),
            },
        )?;
        rec.tick()?;
        state = next;
    }
    let summary = plant.summary();
    let stats = rec.finish()?;
    Ok((summary, stats))
}
