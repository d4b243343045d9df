//! [`SweepError`]: what can be wrong with a study, each naming the sweep
//! file, the line and the key (through [`crate::model::diag`], as the
//! experiment loader does).

use thiserror::Error;

use crate::model::diag;

/// A study that cannot be planned or run.
#[derive(Debug, Error)]
pub enum SweepError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A mistake in the sweep file (or a case the experiment refuses):
    /// names file, line (where known) and key.
    #[error("{path}{}: {key}: {message}", diag::line_suffix(*line))]
    Invalid {
        path: String,
        line: Option<usize>,
        key: String,
        message: String,
    },
    /// The experiment's own loader refused a case (boxed: the loader's
    /// error is large).
    #[error(transparent)]
    CaseRefused(Box<CaseRefused>),
    /// A file of the study's output directory.
    #[error("{path}: {message}")]
    Output {
        path: String,
        message: String,
        #[source]
        source: Option<std::io::Error>,
    },
}

/// The experiment's own loader refused a case: the sweep file's line and
/// axis key, the case, and the loader's error as the source.
#[derive(Debug, Error)]
#[error("{path}{}: {key}: case {case} ({overrides}) is refused by the experiment: {reason}",
        diag::line_suffix(*line))]
pub struct CaseRefused {
    pub path: String,
    pub line: Option<usize>,
    pub key: String,
    pub case: usize,
    pub overrides: String,
    pub reason: String,
    #[source]
    pub source: crate::config::ConfigError,
}

impl SweepError {
    /// True for the user's mistakes (exit code 2).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Self::Output { source: Some(e), .. } if e.kind() == std::io::ErrorKind::StorageFull)
    }

    pub(crate) fn output(
        path: &std::path::Path,
        message: impl Into<String>,
        source: std::io::Error,
    ) -> Self {
        Self::Output {
            path: path.display().to_string(),
            message: message.into(),
            source: Some(source),
        }
    }
}
