//! What a recording came to: [`RecorderStats`], one [`StreamStats`] per
//! record stream.

use serde::Serialize;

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
    /// Ticks in which the plant refused a command that failed the
    /// handshake (another protocol version or DOF), from its event bits.
    pub refused_command_ticks: u64,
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
    pub live: Option<crate::process::live::LiveStats>,
    /// Commands whose state never reached the recorder: no
    /// `/controller/tracking_error` for them (`log::tracking`).
    pub tracking_unmatched: u64,
    /// Batches and reports refused: not this run's nonce, or implausible
    /// (`foreign_telemetry` events; docs/SECURITY.md).
    pub foreign: crate::ipc::telemetry::ForeignTelemetry,
}

impl RecorderStats {
    pub fn dropped(&self) -> u64 {
        self.plant.dropped + self.controller.dropped + self.estimate.dropped
    }
}
