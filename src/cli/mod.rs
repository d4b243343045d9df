//! Command-line interface: the clap definitions of every subcommand and the
//! one dispatch point [`Command::run`]. `main.rs` only parses [`Cli`], calls
//! `run` and turns the result into an exit code with [`exit_code`].
//!
//! Adding a subcommand: write `src/cli/<name>.rs` with a `#[derive(Args)]`
//! struct and a `run(&Args) -> anyhow::Result<()>`, add a variant to
//! [`Command`] and one arm to [`Command::run`].
//!
//! Exit codes: 0 success; 2 bad input or usage (a [`BadInput`] anywhere in
//! the error chain; clap's own usage errors exit 2 as well); 3 a control
//! loop or a child of `run` failed ([`LoopFailure`]); 4 (`plant` and
//! `controller` only) the peer process died or went away ([`PeerLost`]);
//! 1 anything else (for example a failed write to stdout).

pub mod analyze;
pub mod eval;
pub mod identify;
pub mod jitter;
pub mod model_cmd;
pub mod run;
pub mod sweep;

use std::path::Path;

use clap::{Parser, Subcommand};

use crate::model::Model;
use crate::model::robot_file::load_model;

/// torqueloop: real-time robot control-loop daemon and tools.
#[derive(Debug, Parser)]
#[command(name = "torqueloop", version, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print a summary of a robot file (.urdf or robot .toml).
    Model(model_cmd::ModelArgs),
    /// Evaluate dynamics and kinematics for JSON-lines states read from stdin.
    Eval(eval::EvalArgs),
    /// Run a closed-loop experiment: plant and controller as two processes.
    Run(run::RunArgs),
    /// The plant process of an experiment (started by `run`).
    Plant(run::LoopArgs),
    /// The controller process of an experiment (started by `run`).
    Controller(run::LoopArgs),
    /// The recorder process of an experiment (started by `run`): writes
    /// every tick to one MCAP file.
    Record(run::RecordArgs),
    /// Measure timer wake-up lateness per core with the plant's clock path
    /// (optionally iceoryx2 round trips and a cyclictest comparison).
    Jitter(jitter::JitterArgs),
    /// Analyse recorded runs (.mcap): tracking and timing figures, plots,
    /// a Markdown report, side-by-side comparison of several runs.
    Analyze(analyze::AnalyzeArgs),
    /// Identify inertial parameters (base parameters, or a payload) from a
    /// recorded run (.mcap) by least squares.
    Identify(identify::IdentifyArgs),
    /// Studies: gain grids and Monte Carlo of one experiment, in parallel
    /// here or as a Slurm job array (plan, run, slurm, report).
    Sweep(sweep::SweepArgs),
}

impl Command {
    /// Runs the subcommand.
    pub fn run(&self) -> anyhow::Result<()> {
        match self {
            Command::Model(args) => model_cmd::run(args),
            Command::Eval(args) => eval::run(args),
            Command::Run(args) => run::run(args),
            Command::Plant(args) => run::run_plant(args),
            Command::Controller(args) => run::run_controller(args),
            Command::Record(args) => run::run_record(args),
            Command::Jitter(args) => jitter::run(args),
            Command::Analyze(args) => analyze::run(args),
            Command::Identify(args) => identify::run(args),
            Command::Sweep(args) => sweep::run(args),
        }
    }
}

/// Exit code for bad input or usage.
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for any other failure.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code when a loop process (or a child of `run`) failed.
pub const EXIT_LOOP_FAILED: u8 = 3;
/// Exit code of `plant` / `controller` when the peer process died, left
/// or fell silent.
pub const EXIT_PEER_LOST: u8 = 4;

/// The error a marker wraps: an error with its whole `source()` chain, or
/// a plain message (`"…".into()`).
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Marks an error as a lost peer: exit code [`EXIT_PEER_LOST`]. Shows as
/// its cause, which is its `source()`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct PeerLost(#[source] pub Cause);

/// Marks an error as a failed control loop: exit code [`EXIT_LOOP_FAILED`].
/// Shows as its cause, which is its `source()`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct LoopFailure(#[source] pub Cause);

/// Marks an error as the user's fault (bad file, bad flag, bad input line):
/// the process exits with [`EXIT_BAD_INPUT`]. The cause is the whole
/// explanation (it names file, line and key); it shows as its cause,
/// which is its `source()`. Wrap it in `anyhow::Error::new` to return it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(#[source] pub Cause);

/// `Err` of a [`BadInput`] with `message`.
pub fn bad_input<T>(message: impl Into<String>) -> anyhow::Result<T> {
    Err(anyhow::Error::new(BadInput(message.into().into())))
}

/// Process exit code for an error returned by [`Command::run`].
pub fn exit_code(err: &anyhow::Error) -> u8 {
    let ipc_bad_input = |e: &(dyn std::error::Error + 'static)| {
        e.downcast_ref::<crate::ipc::IpcError>()
            .is_some_and(crate::ipc::IpcError::is_bad_input)
    };
    if err.chain().any(|e| e.is::<BadInput>() || ipc_bad_input(e)) {
        EXIT_BAD_INPUT
    } else if err.chain().any(|e| e.is::<PeerLost>()) {
        EXIT_PEER_LOST
    } else if err.chain().any(|e| e.is::<LoopFailure>()) {
        EXIT_LOOP_FAILED
    } else {
        EXIT_FAILURE
    }
}

/// The one-line report of `err` for the user: every error of its
/// `source()` chain, outermost first, joined by `": "` — so the root cause
/// (*No space left on device*) is always said. A cause whose text the
/// error before it already includes is not repeated (many errors name
/// their cause in their own message, `"{path}: cannot read: {source}"`,
/// and return it from `source()` as well).
pub fn error_report(err: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut prev = String::new();
    for e in err.chain() {
        let text = e.to_string();
        if !prev.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        prev = text;
    }
    out
}

/// True when the error is a write to a closed pipe (`torqueloop … | head`):
/// the reader has gone, so there is nobody to tell.
pub fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Loads a robot file for a command; a loader error (it names the file, the
/// line and the field) is bad input.
pub fn load_model_arg(path: &Path) -> anyhow::Result<Model> {
    load_model(path)
        .map_err(|e| anyhow::Error::new(BadInput(e.into())).context("cannot load model"))
}

/// Value parser for `X,Y,Z` vectors of finite numbers (e.g. `--gravity`).
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected three comma-separated numbers X,Y,Z, got {} value(s)",
            parts.len()
        ));
    }
    let mut v = [0.0; 3];
    for (slot, p) in v.iter_mut().zip(&parts) {
        let x: f64 = p.parse().map_err(|_| format!("`{p}` is not a number"))?;
        if !x.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
        *slot = x;
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vec3_parser_accepts_numbers_and_names_the_bad_part() {
        assert_eq!(parse_vec3("0, -9.81,0"), Ok([0.0, -9.81, 0.0]));
        assert!(parse_vec3("1,2").unwrap_err().contains("three"));
        assert!(parse_vec3("1,x,2").unwrap_err().contains("`x`"));
        assert!(parse_vec3("1,inf,2").unwrap_err().contains("not finite"));
    }

    #[test]
    fn bad_input_maps_to_exit_2_even_under_context() {
        let e = bad_input::<()>("nope")
            .unwrap_err()
            .context("while doing x");
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        assert_eq!(exit_code(&anyhow::anyhow!("io")), EXIT_FAILURE);
        let pipe = anyhow::Error::new(std::io::Error::from(std::io::ErrorKind::BrokenPipe));
        assert!(is_broken_pipe(&pipe.context("writing")));
        assert!(!is_broken_pipe(&e));
    }

    #[test]
    fn markers_keep_the_cause_chain_and_the_report_says_each_cause_once() {
        let full = || std::io::Error::from_raw_os_error(libc::ENOSPC);
        let cause = full().to_string();
        let e = anyhow::Error::new(LoopFailure(Box::new(full()))).context("recorder");
        assert_eq!(exit_code(&e), EXIT_LOOP_FAILED);
        assert_eq!(error_report(&e), format!("recorder: {cause}"));
        // A message that already names its cause does not repeat it.
        #[derive(Debug, thiserror::Error)]
        #[error("x.toml: cannot read: {0}")]
        struct Read(#[source] std::io::Error);
        let missing = std::io::Error::from(std::io::ErrorKind::NotFound);
        let shown = missing.to_string();
        let e = anyhow::Error::new(BadInput(Box::new(Read(missing))));
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        assert_eq!(e.chain().count(), 3, "the cause stays in the chain");
        assert!(e.chain().any(|c| c.is::<Read>()));
        assert_eq!(error_report(&e), format!("x.toml: cannot read: {shown}"));
        assert_eq!(error_report(&bad_input::<()>("nope").unwrap_err()), "nope");
    }

    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
