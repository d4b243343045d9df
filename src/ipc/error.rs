//! [`IpcError`]: what can go wrong in the IPC layer (all of it at setup).

use core::time::Duration;

/// The cause of an [`IpcError::Setup`]: the iceoryx2 (or OS) error, kept
/// whole so its `source()` chain reaches the binary's error report.
pub type SetupCause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Errors of the IPC layer (all of them at setup; the per-tick calls cannot
/// fail).
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The experiment name breaks the naming rules.
    #[error("invalid experiment name {name:?}: {reason}")]
    InvalidExperimentName {
        /// The rejected name.
        name: String,
        /// Which rule it breaks.
        reason: &'static str,
    },
    /// The data service already has its one writer: another plant (state)
    /// or controller (command) is running for this experiment.
    #[error("{service} already has a writer: another process publishes on this experiment")]
    WriterExists {
        /// The service name.
        service: String,
    },
    /// Every entry of the command blackboard is held by a controller that
    /// died while the service stayed open (see
    /// [`COMMAND_SLOTS`](super::names::COMMAND_SLOTS)).
    #[error(
        "{service}: all {slots} command entries are held by controllers that died while the plant kept the service open; restart the plant"
    )]
    SlotsExhausted {
        /// The service name.
        service: String,
        /// [`COMMAND_SLOTS`](super::names::COMMAND_SLOTS).
        slots: usize,
    },
    /// A telemetry pipe told to wait for the recorder found no subscriber
    /// on its log service in time.
    #[error(
        "waiting for the recorder on {service}: no subscriber within {} s",
        waited.as_secs_f64()
    )]
    NoSubscriber {
        /// The log service name.
        service: String,
        /// How long it waited.
        waited: Duration,
    },
    /// iceoryx2's root directory (or a management segment) is not this
    /// user's own private one (see [`super::user`]).
    #[error(
        "{path}: refusing to use it for iceoryx2's shared state: {reason} (see docs/SECURITY.md)"
    )]
    UnsafeIpcRoot {
        /// The directory or file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Attaching by experiment name, and no run of it exists.
    #[error("no run of experiment {experiment:?} is running (no plant publishes its state)")]
    NoRun {
        /// The experiment name.
        experiment: String,
    },
    /// Attaching by experiment name, and several runs of it exist: the
    /// user must pick one with `--run-id`.
    #[error(
        "{} runs of experiment {experiment:?} are running; pick one with --run-id: {}",
        runs.len(),
        runs.join("; ")
    )]
    SeveralRuns {
        /// The experiment name.
        experiment: String,
        /// One line per run (run id, the plant's PID when known).
        runs: Vec<String>,
    },
    /// A run's identity file (its nonce) could not be read or written.
    #[error("run identity file {path}: {reason}")]
    RunFile {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// Creating the node, a service or a port failed.
    #[error("iceoryx2: {what} failed: {source}")]
    Setup {
        /// What was being created.
        what: String,
        /// The iceoryx2 (or OS) error.
        #[source]
        source: SetupCause,
    },
}

impl IpcError {
    /// [`IpcError::Setup`]: creating `what` failed because of `source`.
    pub fn setup(what: impl Into<String>, source: impl Into<SetupCause>) -> Self {
        IpcError::Setup {
            what: what.into(),
            source: source.into(),
        }
    }

    /// The user's to fix (exit code 2): an unsafe iceoryx2 root, no run or
    /// several runs to attach to, an unreadable run identity file.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            IpcError::UnsafeIpcRoot { .. }
                | IpcError::NoRun { .. }
                | IpcError::SeveralRuns { .. }
                | IpcError::RunFile { .. }
                | IpcError::InvalidExperimentName { .. }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::service::service_name::ServiceNameError;
    use std::error::Error as _;

    #[test]
    fn a_setup_error_keeps_its_iceoryx2_cause_as_source() {
        // iceoryx2 refuses an empty service name.
        let e = super::super::names::service_name("").expect_err("empty name refused");
        assert!(matches!(e, IpcError::Setup { .. }), "{e:?}");
        let source = e.source().expect("Setup has a source");
        assert!(
            source.downcast_ref::<ServiceNameError>().is_some(),
            "{source:?}"
        );
        // The message still says what failed and why.
        assert!(e.to_string().ends_with(&source.to_string()), "{e}");
    }
}
