//! [`ProcessError`]: what can end a loop process.

use thiserror::Error;

use super::policy::{LOCKSTEP_ANSWER_TIMEOUT_NS, STARTUP_TIMEOUT_NS};
use crate::config::BuildError;
use crate::ipc::{Handshake, IpcError};
use crate::rt::RtError;

/// Failures of a loop process.
#[derive(Debug, Error)]
pub enum ProcessError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("real-time settings: {0}")]
    Rt(#[from] RtError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error(
        "no controller attached to experiment {experiment:?} within {waited_s} s: start one for it (`torqueloop controller --config EXP.toml`, or your own client: docs/PROTOCOL.md)"
    )]
    NoController { experiment: String, waited_s: f64 },
    #[error("no plant published within {} s (is `torqueloop plant` running for experiment {experiment:?}?)", STARTUP_TIMEOUT_NS / 1_000_000_000)]
    NoPlant { experiment: String },
    #[error("the controller stopped answering at tick {tick} (lockstep waits at most {} ms)", LOCKSTEP_ANSWER_TIMEOUT_NS / 1_000_000)]
    ControllerLost { tick: u64 },
    #[error(
        "the controller's process died at tick {tick} (iceoryx2 dead-node detection); a lockstep plant cannot go on without it"
    )]
    ControllerDied { tick: u64 },
    #[error("the plant went silent after state {last_seq}: no state for {silent_ms} ms")]
    PlantLost { last_seq: u64, silent_ms: u64 },
    #[error("the plant's process died {}(iceoryx2 dead-node detection, {silent_ms} ms after its last state)", after_state(*last_seq))]
    PlantDied {
        last_seq: Option<u64>,
        silent_ms: u64,
    },
    #[error("the plant exited {}without its final state ({silent_ms} ms after its last state)", after_state(*last_seq))]
    PlantLeft {
        last_seq: Option<u64>,
        silent_ms: u64,
    },
    #[error(
        "refusing the plant of experiment {experiment:?}: it speaks torqueloop protocol version {plant}, this controller version {controller}. Use a controller (client library) built for protocol version {plant}, or a plant built for version {controller}."
    )]
    ProtocolMismatch {
        experiment: String,
        plant: u32,
        controller: u32,
    },
    #[error(
        "refusing the plant of experiment {experiment:?}: it has {plant} DOF, this controller {controller}. Attach a controller for the plant's robot."
    )]
    DofMismatch {
        experiment: String,
        plant: u32,
        controller: u32,
    },
    #[error("{}", mismatch_message(experiment, file, plant, expected, *declared_mismatch))]
    HandshakeMismatch {
        experiment: String,
        /// The controller's experiment file.
        file: String,
        plant: Handshake,
        expected: Handshake,
        declared_mismatch: bool,
    },
}

impl ProcessError {
    /// The peer process died, left or fell silent (exit code 4 of the loop
    /// commands).
    pub fn is_peer_lost(&self) -> bool {
        matches!(
            self,
            ProcessError::ControllerLost { .. }
                | ProcessError::ControllerDied { .. }
                | ProcessError::PlantLost { .. }
                | ProcessError::PlantDied { .. }
                | ProcessError::PlantLeft { .. }
        )
    }

    /// The two sides run different configurations (exit code 2).
    pub fn is_config_mismatch(&self) -> bool {
        matches!(
            self,
            ProcessError::HandshakeMismatch { .. }
                | ProcessError::ProtocolMismatch { .. }
                | ProcessError::DofMismatch { .. }
        )
    }
}

fn after_state(last_seq: Option<u64>) -> String {
    last_seq.map_or_else(
        || "before sending a state ".into(),
        |s| format!("after state {s} "),
    )
}

fn mismatch_message(
    experiment: &str,
    file: &str,
    plant: &Handshake,
    expected: &Handshake,
    declared_mismatch: bool,
) -> String {
    let note = if declared_mismatch {
        "\n  (this experiment gives the controller a deliberately different model; that is \
         allowed, but the plant must still run the plant model the experiment defines)"
    } else {
        ""
    };
    format!(
        "refusing the plant of experiment {experiment:?}: it differs in {}.\n  \
         plant:      {}\n  controller: {} (expected from {file}){note}\n  \
         Start both sides from the same experiment file (or give different experiments \
         different names).",
        expected.differences(plant).join(", "),
        plant.describe(),
        expected.describe(),
    )
}
