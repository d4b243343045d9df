//! The `torqueloop` binary: parses the command line, runs the subcommand
//! (everything lives in [`torqueloop::cli`]) and maps its error to an exit
//! code ([`torqueloop::cli::exit_code`], by the marker found in the error's
//! `source()` chain):
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success; also `run`, `plant`, `controller` and `record` stopped by SIGINT/SIGTERM (the run ends early, the log is finalized), and `--help` / `--version` |
//! | 1 | any other failure (e.g. a failed write to stdout; a write to a closed pipe, `torqueloop … \| head`, exits 1 without a message) |
//! | 2 | bad input or usage ([`torqueloop::cli::BadInput`]: a malformed config or robot file, named with file, line and key; a bad flag; clap's own usage errors); `run`: a child refused the configuration; `controller`: the plant runs another experiment (handshake mismatch) |
//! | 3 | a process of the run failed ([`torqueloop::cli::LoopFailure`]): `run`: a child failed (killed, crashed, lost its peer, or the plant below); `plant`: the loop failed, or the run ended in safe mode; `controller`: the loop failed; `record`: the recorder failed (e.g. its disk is full) |
//! | 4 | `plant` / `controller` only: the peer process died, exited without its final state or fell silent ([`torqueloop::cli::PeerLost`]) |
//!
//! The same table per command is in `--help` (`cli::run::RUN_EXIT_CODES`,
//! `cli::run::LOOP_EXIT_CODES`) and in README.md.

use std::process::ExitCode;

use clap::Parser;
use torqueloop::cli::{Cli, error_report, exit_code, is_broken_pipe};

fn main() -> ExitCode {
    // iceoryx2 reports "no config file loaded" and similar notes at Warn;
    // IOX2_LOG_LEVEL still overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if !is_broken_pipe(&e) {
                eprintln!("torqueloop: error: {}", error_report(&e));
            }
            ExitCode::from(exit_code(&e))
        }
    }
}
