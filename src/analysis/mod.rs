//! Offline analysis of run logs: tracking and timing figures, plots,
//! reports and run comparisons (`torqueloop analyze`).
//!
//! [`analyze_file`] streams one MCAP log through [`crate::log::reader`]
//! into a [`RunAnalysis`]: duration, ticks, missed commands (and the
//! longest streak), messages missing from the log (sequence gaps found per
//! topic, plus `drop` events), safe-mode events; joint tracking error per
//! joint (RMS, max, time of max, final); Cartesian position and
//! orientation error for Cartesian runs; effort RMS per joint and the share
//! of saturated ticks; latency percentiles per `<source>.<metric>`.
//!
//! * Pairing: the error at plant tick k is the reference of the command
//!   answering state k (`/reference/joint_states`, log time k·T) minus
//!   `/joint_states` at the same log time, for the commands the plant
//!   applied (`/timing/plant` of tick k+1 has `answered_seq` = k; the answer
//!   to the final state and late answers are not applied) — what the plant's
//!   own `TrackingStats` computes; `/reference/ee_pose` against `/ee_pose` for
//!   the Cartesian error (position norm; orientation = angle of R_d Rᵀ, for
//!   commands that track orientation per `/controller/status`). Topics
//!   interleave within and across chunks, so messages meet in a ring of
//!   [`PAIRING_WINDOW`] ticks and are evaluated in tick order as the window
//!   moves on: bounded memory, deterministic sums.
//! * Timing: see [`timing`].
//! * Effort limits for the plots: see [`limits`].
//!
//! * Parameter estimates of adaptive runs: see [`estimates`].
//!
//! [`report`] renders the table for people, the JSON line and the Markdown
//! report, [`compare`] the side-by-side table of several runs, [`plots`]
//! the PNG/SVG figures.

pub mod compare;
pub mod contact;
pub mod estimates;
pub mod identification;
pub mod limits;
pub mod observer;
pub mod plots;
pub mod report;
mod run;
pub mod series;
pub mod stats;
pub mod table;
pub mod timing;

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::log::reader::{self, ReadError, ReadOptions};
pub use run::PAIRING_WINDOW;
use series::{PathSeries, Series};
pub use timing::{LatencyRow, LatencySource};

/// How to decode the CDR messages (the benchmark compares both).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Decoder {
    /// The allocation-free views of [`crate::log::reader`].
    #[default]
    Views,
    /// `serde` through the `cdr` crate ([`crate::log::ros::decode`]), for
    /// comparison in the benchmark. Not for untrusted files: the `cdr`
    /// crate allocates a string's declared length (up to 4 GiB) before
    /// reading it. `/events` and `/histograms` always use the views.
    Serde,
}

/// What to analyse and how.
#[derive(Clone, Debug)]
pub struct AnalyzeOptions {
    /// Only messages with plant time ≥ this [s].
    pub from_s: Option<f64>,
    /// Only messages with plant time ≤ this [s].
    pub to_s: Option<f64>,
    /// Tracking errors only from this plant time on [s] (like the plant's
    /// `skip_transient`; absolute, not relative to `from_s`).
    pub skip_transient_s: f64,
    /// Keep decimated series for plots.
    pub collect_plots: bool,
    /// Buckets per plotted signal.
    pub plot_points: usize,
    /// Look up effort limits in the attached robot file.
    pub effort_limits: bool,
    pub decoder: Decoder,
    pub read: ReadOptions,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        Self {
            from_s: None,
            to_s: None,
            skip_transient_s: 0.0,
            collect_plots: false,
            plot_points: 2000,
            effort_limits: true,
            decoder: Decoder::Views,
            read: ReadOptions::default(),
        }
    }
}

impl AnalyzeOptions {
    /// Checks the numbers (finite, non-negative, from ≤ to).
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let bad = |m: String| Err(AnalysisError::BadOption(m));
        for (name, v) in [
            ("--from", self.from_s),
            ("--to", self.to_s),
            ("--skip-transient", Some(self.skip_transient_s)),
        ] {
            if let Some(v) = v
                && (!v.is_finite() || v < 0.0)
            {
                return bad(format!("{name} must be a finite time ≥ 0 s, got {v}"));
            }
        }
        if let (Some(a), Some(b)) = (self.from_s, self.to_s)
            && a > b
        {
            return bad(format!("--from {a} is after --to {b}"));
        }
        Ok(())
    }

    fn windowed(&self) -> bool {
        self.from_s.is_some() || self.to_s.is_some()
    }
}

/// Analysis failed.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        #[source]
        source: ReadError,
    },
    #[error(
        "{path}: none of the expected torqueloop channels (/joint_states, /reference/joint_states, /timing/plant, …) are in this MCAP file{}",
        found_list(.found)
    )]
    NoExpectedChannels { path: String, found: Vec<String> },
    #[error("{0}")]
    BadOption(String),
    #[error("{path}: {message}")]
    Output { path: String, message: String },
}

fn found_list(found: &[String]) -> String {
    if found.is_empty() {
        " (it has no channels at all)".to_string()
    } else {
        format!(" (it has: {})", found.join(", "))
    }
}

impl AnalysisError {
    /// The input or the options are at fault (exit code 2), not the
    /// machine.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Read { source, .. } => match source {
                ReadError::NotMcap(_) => true,
                ReadError::Io { source, .. } => matches!(
                    source.kind(),
                    std::io::ErrorKind::NotFound
                        | std::io::ErrorKind::PermissionDenied
                        | std::io::ErrorKind::IsADirectory
                        | std::io::ErrorKind::InvalidData
                        // a FIFO, device or socket (model::open_regular)
                        | std::io::ErrorKind::InvalidInput
                ),
            },
            Self::NoExpectedChannels { .. } | Self::BadOption(_) => true,
            Self::Output { .. } => false,
        }
    }
}

/// Joint-space tracking error.
#[derive(Clone, Debug, Serialize)]
pub struct JointErrors {
    /// Ticks with both a state and a reference, after the transient.
    pub samples: u64,
    pub rms_rad: Vec<f64>,
    pub max_rad: Vec<f64>,
    pub max_time_s: Vec<f64>,
    pub final_rad: Vec<f64>,
    /// The law is Cartesian: q_d is its null-space posture, not a
    /// trajectory.
    pub reference_is_posture: bool,
}

/// Cartesian tracking error.
#[derive(Clone, Debug, Serialize)]
pub struct CartesianErrors {
    pub samples: u64,
    pub rms_m: f64,
    pub max_m: f64,
    pub max_time_s: f64,
    /// Ticks whose command tracks orientation.
    pub orientation_samples: u64,
    pub orientation_rms_rad: Option<f64>,
    pub orientation_max_rad: Option<f64>,
}

/// Applied torques.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EffortStats {
    pub samples: u64,
    pub rms: Vec<f64>,
    pub max_abs: Vec<f64>,
    /// Effort limits per joint (`None` entries: unbounded).
    pub limits: Option<Vec<Option<f64>>>,
    /// Where the limits came from, or why there are none.
    pub limits_source: String,
}

/// Controller status flags over the run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ControllerFlags {
    pub answers: u64,
    pub saturated: u64,
    pub singular: u64,
    pub nonfinite_guard: u64,
    pub ik_failed: u64,
}

/// One `/events` message.
#[derive(Clone, Debug, Serialize)]
pub struct EventRow {
    pub tick: u64,
    pub t_s: f64,
    pub source: String,
    pub kind: String,
    pub detail: String,
}

/// What the run metadata says.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunMeta {
    pub experiment: Option<String>,
    pub controller_law: Option<String>,
    /// "joint" or "cartesian".
    pub reference: Option<String>,
    pub clock: Option<String>,
    pub rate_hz: Option<f64>,
    pub period_ns: Option<u64>,
    pub planned_ticks: Option<u64>,
    pub robot_file: Option<String>,
    /// The recorder's own count of missing records (`torqueloop.recorder`).
    pub recorder_dropped: Option<u64>,
}

/// Everything the analysis found in one log.
#[derive(Clone, Debug, Serialize)]
pub struct RunAnalysis {
    pub file: String,
    pub meta: RunMeta,
    /// Plant period [ns] (metadata, else inferred from the log times).
    pub period_ns: u64,
    pub first_tick: Option<u64>,
    pub last_tick: Option<u64>,
    /// Plant ticks covered (last − first logged state).
    pub ticks: u64,
    pub duration_s: f64,
    pub from_s: Option<f64>,
    pub to_s: Option<f64>,
    pub skip_transient_s: f64,
    pub messages: u64,
    pub bytes: u64,
    /// The file has its summary (the recorder finished it).
    pub finalized: bool,
    /// The plant's final state is in the log (`end` event).
    pub complete: bool,
    /// Reading stopped after the `--to` window (so whether the final state
    /// is in the log is not known).
    pub stopped_at_window_end: bool,
    /// Why reading stopped early, if it did.
    pub truncated: Option<String>,
    pub notes: Vec<String>,
    pub missed_commands: u64,
    pub longest_missed_streak: u64,
    /// Ticks in which the plant woke after the next deadline.
    pub overruns: u64,
    /// Messages missing from the log (sequence gaps per topic).
    pub dropped_messages: u64,
    pub dropped_per_topic: BTreeMap<String, u64>,
    /// `drop` events the recorder logged.
    pub drop_events: u64,
    pub safe_mode_events: u64,
    pub joints: Vec<String>,
    pub joint: Option<JointErrors>,
    pub cartesian: Option<CartesianErrors>,
    pub effort: EffortStats,
    pub plant_ticks: u64,
    pub saturated_ticks: u64,
    pub saturated_fraction: Option<f64>,
    pub controller: ControllerFlags,
    pub latency: Vec<LatencyRow>,
    /// The first [`run::MAX_EVENT_ROWS`] events.
    pub events: Vec<EventRow>,
    /// Runs with contact planes (`/contact`): see [`contact`].
    pub contact: Option<contact::ContactFigures>,
    #[serde(skip)]
    pub plot: PlotData,
    /// For laws that estimate parameters (`adaptive`): the estimates and
    /// the Lyapunov function ([`estimates`]).
    pub parameter_estimates: Option<estimates::ParameterEstimates>,
}

impl RunAnalysis {
    /// The file name without directories (for tables and plot names).
    pub fn short_name(&self) -> String {
        Path::new(&self.file)
            .file_name()
            .map_or_else(|| self.file.clone(), |n| n.to_string_lossy().into_owned())
    }

    /// The latency row of `key`.
    pub fn latency(&self, key: &str) -> Option<&LatencyRow> {
        self.latency.iter().find(|r| r.key == key)
    }
}

/// Decimated signals for the plots (empty unless
/// [`AnalyzeOptions::collect_plots`]).
#[derive(Clone, Debug, Default)]
pub struct PlotData {
    pub q: Vec<Series>,
    pub q_d: Vec<Series>,
    pub joint_error: Vec<Series>,
    pub tau: Vec<Series>,
    pub cartesian_error: Option<Series>,
    pub orientation_error: Option<Series>,
    pub path: Option<PathSeries>,
    /// Wake-up lateness [µs] per tick.
    pub lateness: Option<Series>,
    /// Contact force, its reference and penetration.
    pub contact: contact::ContactPlots,
}

/// Analyses the log at `path`. `progress(bytes_read, file_size)` is
/// called about once per MiB.
pub fn analyze_file(
    path: &Path,
    opts: &AnalyzeOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<RunAnalysis, AnalysisError> {
    opts.validate()?;
    let name = path.display().to_string();
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let mut a = run::RunAnalyzer::new(opts, progress, size);
    let report =
        reader::read_file(path, &mut a, &opts.read).map_err(|source| AnalysisError::Read {
            path: name.clone(),
            source,
        })?;
    a.finish(name, report)
}

/// Analyses a log held in memory (`name` names it in the results).
pub fn analyze_bytes(
    name: &str,
    bytes: &[u8],
    opts: &AnalyzeOptions,
) -> Result<RunAnalysis, AnalysisError> {
    opts.validate()?;
    let mut nop = |_: u64, _: u64| {};
    let mut a = run::RunAnalyzer::new(opts, &mut nop, bytes.len() as u64);
    let report =
        reader::read_bytes(bytes, &mut a, &opts.read).map_err(|source| AnalysisError::Read {
            path: name.to_string(),
            source,
        })?;
    a.finish(name.to_string(), report)
}
