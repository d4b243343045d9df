//! [`Recorder`]: the records of one run into its MCAP log file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Rotation3, UnitQuaternion};

use super::error::RecordError;
use super::metadata::*;
use super::sequence::SeqCheck;
use super::stats::RecorderStats;
use super::view::ViewTopics;
use crate::config::Experiment;
use crate::dynamics::{self, Data};
use crate::ipc::estimate::EstimateRecord;
use crate::ipc::telemetry::{ControllerRecord, PlantRecord, ReportMsg, report_kind};
use crate::ipc::{Peer, state_flags};
use crate::log::events::EventKind;
use crate::log::ros::{Event, Histogram};
use crate::log::scene::SceneTrack;
use crate::log::writer::{LogInfo, McapLog};
use crate::model::Model;
use crate::rt::clock::now_ns;
use crate::rt::hist;
use crate::safety::events as plant_events;

/// Turns telemetry into an MCAP file.
pub struct Recorder {
    log: McapLog<BufWriter<File>>,
    path: PathBuf,
    model: Model,
    data: Data,
    plant_seq: SeqCheck,
    controller_seq: SeqCheck,
    /// The parameter estimates' channel (laws with an estimate only).
    estimates: Option<crate::process::estimates::EstimateLog>,
    estimate_seq: SeqCheck,
    last_plant_flags: u32,
    last_tick: u64,
    period_ns: u64,
    /// Tick the current safe-mode episode began, and whether a rejected
    /// command was logged in it.
    safe_since: Option<u64>,
    rejection_logged: bool,
    /// The last plant tick had a refused command (a `command_refused`
    /// event is written once per run of such ticks).
    refused_last: bool,
    reaction: &'static str,
    watchdog_ticks: u32,
    /// The experiment's law (for messages).
    law: String,
    pub(super) stats: RecorderStats,
    started: Instant,
    cpu0: f64,
    /// The robot description and `/tf` (`log::scene`).
    scene: SceneTrack,
    /// Tracking error, Cartesian error, effort limits, `/scene/markers`
    /// (`log::tracking`, `log::markers`).
    view: ViewTopics,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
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
        // a new file, never through a symlink; --force: renamed over it
        let mut log = match exp.replace_log {
            false => McapLog::create(out, info)?,
            true => McapLog::replace(out, info)?,
        };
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
        let estimates = crate::process::estimates::EstimateLog::create(exp, estimate, &mut log)?;
        let scene = SceneTrack::new(&model, exp.rate_hz, exp.period_ns);
        scene.write_description(&mut log, t0)?;
        let view = ViewTopics::create(exp, &model, &mut log)?;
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
            refused_last: false,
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
            view,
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
        self.view.state(&mut self.log, rec, ee.map(|(p, _)| p))?;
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
        if ev.refused {
            self.stats.refused_command_ticks += 1;
            if !self.refused_last {
                self.event(
                    seq,
                    "plant",
                    EventKind::CommandRefused,
                    plant_events::REFUSED_COMMAND_DETAIL.into(),
                )?;
            }
        }
        self.refused_last = ev.refused;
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
                    // `seq` and `t` come from shared memory: a new plant
                    // epoch may restart below `t`; say 0 ticks rather
                    // than underflow.
                    since.map_or(String::new(), |t| format!(
                        " after {} ticks in safe mode (since tick {t})",
                        seq.saturating_sub(t)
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
                // seq ≥ 1 for a tick that had a command; saturate on a
                // record from shared memory that says otherwise.
                format!(
                    "the command answering state {} held {what}",
                    seq.saturating_sub(1)
                ),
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
        self.view.command(&mut self.log, rec)?;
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
                    // never through a planted symlink (like the log)
                    crate::log::writer::replace_file(&path, |f| hist::write_hgrm(&h, f)).map_err(
                        |source| RecordError::Io {
                            path: path.display().to_string(),
                            source,
                        },
                    )?;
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
    pub fn serve_live(&mut self, view: &crate::process::live::LiveView) {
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
    pub fn foreign_telemetry(
        &mut self,
        now: crate::ipc::telemetry::ForeignTelemetry,
    ) -> Result<(), RecordError> {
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
        self.stats.tracking_unmatched = self.view.tracking.unmatched();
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
