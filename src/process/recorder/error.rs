//! [`RecordError`]: what can fail in the recorder.

use thiserror::Error;

use crate::config::BuildError;
use crate::ipc::IpcError;
use crate::log::writer::LogError;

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
    Live(#[from] crate::process::live::LiveError),
}
