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
//!
//! One file per part: [`log_file`] (the [`Recorder`]), [`metadata`],
//! [`sequence`] (the sequence checks), [`stats`], [`error`] and [`run`]
//! (the loop).

pub mod error;
pub mod log_file;
pub mod metadata;
pub mod run;
mod sequence;
pub mod stats;
mod view;

pub use error::RecordError;
pub use log_file::Recorder;
pub use metadata::{hgrm_path, machine_metadata, model_metadata};
pub use run::{
    RECORDER_CLEANUP_EVERY, RECORDER_LINGER, RECORDER_SILENCE, RECORDER_STARTUP_TIMEOUT,
    RECORDER_STOP_LINGER, RecorderOptions, record_lockstep_in_process, run_recorder,
    run_recorder_with,
};
pub use stats::{RecorderStats, StreamStats};
