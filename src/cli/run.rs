//! `torqueloop run`, `plant`, `controller` and `record`: the closed-loop
//! experiment as three processes (see [`crate::process`]; `run` starts and
//! supervises them with [`crate::process::launcher`]). This file holds the
//! arguments and the printing.

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::Duration;

use anyhow::Context;
use clap::Args;

use super::{BadInput, EXIT_BAD_INPUT, LoopFailure, PeerLost, bad_input};
use crate::config::{ClockMode, Experiment, Overrides};
use crate::ipc::telemetry::ForwarderStats;
use crate::ipc::{RunId, RunIdentity};
use crate::process::launcher::{self, Launch, Notice, Role};
use crate::process::loops::{
    self, ControllerOutcome, LoopOptions, NanInjection, PlantOutcome, ProcessError,
};
use crate::process::recorder;
use crate::safety::Resume;

/// The exit codes, for `--help`.
pub const RUN_EXIT_CODES: &str = "\
Exit codes:
  0  success (also after SIGINT/SIGTERM or a Ctrl-C at the terminal: the
     run stops early, the log is finalized; a second one SIGKILLs the
     children and `run` dies of the signal)
  2  bad configuration or usage (also a --live address in use); a child
     refused the configuration (a plant of another experiment file under
     the same name: handshake mismatch)
  3  a child failed (killed, crashed, lost its peer), or the plant ended the
     run in safe mode (always after an entry with [safety] resume = \"never\")
  1  anything else";

/// The exit codes of `plant` / `controller`, for `--help`.
pub const LOOP_EXIT_CODES: &str = "\
Exit codes:
  0  success (also after SIGINT/SIGTERM)
  2  bad configuration or usage; controller: the plant runs a different
     experiment (name, rate, DOF or plant model fingerprint)
  3  the loop failed; plant: the run ended in safe mode
  4  the peer process died, exited without its final state, or fell silent
  1  anything else";

/// The experiment `run` uses without an argument.
pub const DEFAULT_EXPERIMENT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/configs/panda_opspace_circle.toml"
);

/// Values that replace the experiment file's.
#[derive(Debug, Clone, Args)]
pub struct OverrideArgs {
    /// Clock mode: lockstep (as fast as possible, reproducible) or realtime.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    pub clock: Option<String>,
    /// Duration of the run [s].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Plant rate [Hz].
    #[arg(long)]
    pub rate: Option<f64>,
    /// Output MCAP file (used by the recorder), or a directory for a new
    /// file <experiment>[-N].mcap in it. The log is always a new file:
    /// an existing one is refused unless --force.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing log file (atomically: a new file renamed over
    /// it; a symlink is replaced, never followed).
    #[arg(long)]
    pub force: bool,
}

impl OverrideArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            clock: self.clock.as_deref().map(|c| {
                if c == "lockstep" {
                    ClockMode::Lockstep
                } else {
                    ClockMode::Realtime
                }
            }),
            duration: self.duration,
            rate_hz: self.rate,
            out: self.out.clone(),
        }
    }

    /// The same overrides as command-line arguments for a child.
    fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(c) = &self.clock {
            a.extend(["--clock".into(), c.clone()]);
        }
        if let Some(d) = self.duration {
            a.extend(["--duration".into(), d.to_string()]);
        }
        if let Some(r) = self.rate {
            a.extend(["--rate".into(), r.to_string()]);
        }
        if let Some(o) = &self.out {
            a.extend(["--out".into(), o.display().to_string()]);
        }
        if self.force {
            a.push("--force".into());
        }
        a
    }
}

/// `torqueloop run [EXPERIMENT.toml]`.
#[derive(Debug, Args)]
#[command(after_help = RUN_EXIT_CODES)]
pub struct RunArgs {
    /// Experiment file; default: the built-in Panda operational-space circle.
    pub experiment: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// Do not start the recorder (no MCAP log, no .hgrm files).
    #[arg(long)]
    pub no_record: bool,
    /// Write each child's end-of-run numbers as JSON into this directory
    /// (`plant.json`, `controller.json`, `recorder.json`).
    #[arg(long)]
    pub json_dir: Option<PathBuf>,
    #[command(flatten)]
    pub inject: InjectArgs,
    /// Start the recorder and the plant only, and wait for a controller of
    /// your own to attach (docs/PROTOCOL.md; the Rust `torqueloop::client`
    /// or the Python package in python/).
    #[arg(long)]
    pub external_controller: bool,
    /// With --external-controller: how long the plant waits for the
    /// controller to attach [s]; nobody attaching ends the run (exit 3).
    #[arg(
        long,
        value_name = "S",
        default_value_t = DEFAULT_ATTACH_TIMEOUT_S,
        requires = "external_controller",
        value_parser = parse_timeout
    )]
    pub attach_timeout: f64,
    /// Serve the run live to Foxglove (WebSocket, default 127.0.0.1:8765)
    /// from the recorder: the log's channels, decimated twins, /tf and the
    /// robot description. Open it in Foxglove: Open connection → ws://ADDR.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = crate::process::live::DEFAULT_LIVE_ADDR)]
    pub live: Option<String>,
}

/// `--attach-timeout`'s default [s].
pub const DEFAULT_ATTACH_TIMEOUT_S: f64 = 30.0;

/// A timeout in seconds: a positive finite number.
fn parse_timeout(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err(format!("`{s}` is not a positive number of seconds")),
        Err(_) => Err(format!("`{s}` is not a number")),
    }
}

/// Test hooks (hidden from `--help`): fault injection in the controller.
#[derive(Debug, Clone, Default, Args)]
pub struct InjectArgs {
    /// Test hook: answer the states from this sequence number on with a
    /// NaN torque on joint 0 (the plant must reject it and enter safe mode).
    #[arg(long, hide = true, value_name = "SEQ")]
    pub inject_nan_after: Option<u64>,
    /// Test hook: how many states get a NaN answer (default: all).
    #[arg(long, hide = true, value_name = "N", requires = "inject_nan_after")]
    pub inject_nan_count: Option<u64>,
}

impl InjectArgs {
    fn injection(&self) -> Option<NanInjection> {
        self.inject_nan_after.map(|after| NanInjection {
            after,
            count: self.inject_nan_count.unwrap_or(u64::MAX),
        })
    }

    fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(s) = self.inject_nan_after {
            a.extend(["--inject-nan-after".into(), s.to_string()]);
        }
        if let Some(n) = self.inject_nan_count {
            a.extend(["--inject-nan-count".into(), n.to_string()]);
        }
        a
    }
}

/// `torqueloop plant --config EXP.toml` / `torqueloop controller --config EXP.toml`.
#[derive(Debug, Args)]
#[command(after_help = LOOP_EXIT_CODES)]
pub struct LoopArgs {
    /// Experiment file.
    #[arg(long)]
    pub config: PathBuf,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// Also write the end-of-run summary as JSON to this file.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// Wait (up to 10 s) for `torqueloop record` to subscribe before the
    /// first tick (what `run` passes when it starts the recorder).
    #[arg(long)]
    pub wait_recorder: bool,
    /// Plant: how long to wait for a controller to attach [s] (default 10;
    /// `run --external-controller` passes its `--attach-timeout`).
    #[arg(long, value_name = "S", value_parser = parse_timeout)]
    pub attach_timeout: Option<f64>,
    /// The run (16 hex digits, as `run` and the plant print it). Plant:
    /// without it, it draws one and prints it. Controller: without it, it
    /// attaches to the one running run of the experiment (exit 2 listing
    /// them when several run).
    #[arg(long, value_name = "RUN")]
    pub run_id: Option<RunId>,
    #[command(flatten)]
    pub inject: InjectArgs,
}

fn load(path: &Path, o: &OverrideArgs) -> anyhow::Result<Experiment> {
    Experiment::load(path, &o.overrides()).map_err(|e| anyhow::Error::new(BadInput(e.into())))
}

fn print_rt(who: &str, rt: &Option<crate::rt::RtReport>) {
    if let Some(r) = rt {
        eprintln!("{who}: real-time: {}", r.summary());
        for w in &r.warnings {
            eprintln!("{who}: warning: {w}");
        }
    }
}

fn print_histograms(who: &str, h: &[(&'static str, crate::rt::LatencyStats)]) {
    if !h.is_empty() {
        print!(
            "{}",
            crate::rt::hist::format_table(&format!("{who} latency"), h.iter().copied())
        );
    }
}

fn loop_options(args: &LoopArgs, run: Option<RunIdentity>) -> LoopOptions {
    LoopOptions {
        wait_for_recorder: args
            .wait_recorder
            .then_some(Duration::from_secs(RECORDER_WAIT_S)),
        inject_nan: args.inject.injection(),
        attach_timeout: args.attach_timeout.map(Duration::from_secs_f64),
        run,
    }
}

/// The plant's run: `--run-id` with the nonce `run` handed down (or a
/// fresh one), else a fresh run, whose id is printed for the processes
/// that join it by hand.
fn plant_run(args: &LoopArgs) -> anyhow::Result<RunIdentity> {
    let nonce = crate::ipc::Nonce::from_env()
        .map_err(|e| anyhow::Error::new(BadInput(e.into())))?
        .unwrap_or_else(crate::ipc::Nonce::random);
    Ok(match args.run_id {
        Some(id) => RunIdentity { id, nonce },
        None => {
            let run = RunIdentity {
                id: RunId::random(),
                nonce,
            };
            eprintln!(
                "plant: run id {} (a controller or recorder started by hand finds it; \
                 when several runs of the experiment exist, pass --run-id {})",
                run.id, run.id
            );
            run
        }
    })
}

/// A loop's error with the exit code it deserves: 4 for a lost peer, 2 for
/// a configuration mismatch, else 3.
fn loop_error(who: &str, e: ProcessError) -> anyhow::Error {
    let marked = if e.is_peer_lost() {
        anyhow::Error::new(PeerLost(e.into()))
    } else if e.is_config_mismatch() {
        anyhow::Error::new(BadInput(e.into()))
    } else {
        anyhow::Error::new(LoopFailure(e.into()))
    };
    marked.context(who.to_string())
}

/// How long `--wait-recorder` waits for the recorder [s].
pub const RECORDER_WAIT_S: u64 = 10;

/// `torqueloop plant`.
pub fn run_plant(args: &LoopArgs) -> anyhow::Result<()> {
    let exp = load(&args.config, &args.overrides)?;
    exp.environment
        .warnings
        .iter()
        .for_each(|w| eprintln!("plant: warning: {w}"));
    if args.inject.inject_nan_after.is_some() {
        return bad_input("--inject-nan-after is a controller option");
    }
    let run = plant_run(args)?;
    let out: PlantOutcome = loops::run_plant(&exp, &loop_options(args, Some(run)))
        .map_err(|e| loop_error("plant", e))?;
    print_rt("plant", &out.rt);
    let s = &out.summary;
    println!(
        "plant: {} ticks ({:.3} s plant time), {} missed commands, {} saturated ticks, {} rejected non-finite commands{}",
        s.ticks,
        s.duration_s,
        s.missed_commands,
        s.saturated_ticks,
        s.non_finite_commands,
        if out.interrupted { ", interrupted" } else { "" }
    );
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.3e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    // For Cartesian laws q_d is their null-space posture.
    println!("tracking: joint RMS [rad] {}", fmt(&s.joint_rms_error_rad));
    println!("tracking: joint max [rad] {}", fmt(&s.joint_max_error_rad));
    if let (Some(r), Some(m)) = (s.cartesian_rms_error_m, s.cartesian_max_error_m) {
        println!(
            "tracking: Cartesian position RMS {:.3} mm, max {:.3} mm",
            r * 1e3,
            m * 1e3
        );
    }
    if let (Some(r), Some(m)) = (s.orientation_rms_error_rad, s.orientation_max_error_rad) {
        println!("tracking: orientation RMS {:.3e} rad, max {:.3e} rad", r, m);
    }
    println!(
        "safety: {} safe-mode entries ({}), {} ticks in safe mode{}, {} out-of-range commands, {} controller deaths detected; ended in {} mode",
        s.safe_mode_entries,
        s.safe_mode_reasons.describe(),
        s.safe_mode_ticks,
        s.first_safe_mode_tick
            .map_or(String::new(), |t| format!(" (first at tick {t})")),
        s.out_of_range_commands,
        s.controller_deaths,
        if s.ended_in_safe_mode {
            "safe"
        } else {
            "normal"
        },
    );
    if let Some(r) = &out.last_refusal {
        println!(
            "plant: refused {} commands (counted as missed): {r}",
            out.refused
        );
    }
    print_histograms("plant", &out.histograms);
    if exp.clock == ClockMode::Realtime {
        println!(
            "timing: {} missed deadlines (commands), {} clock overruns",
            s.missed_commands, out.overruns
        );
    }
    print_telemetry("plant", &out.telemetry);
    if let Some(path) = &args.summary_json {
        let v = serde_json::json!({
            "summary": s,
            "interrupted": out.interrupted,
            "overruns": out.overruns,
            "refused_commands": out.refused,
            "realtime": out.rt,
            "histograms": histogram_json(&out.histograms),
            "telemetry": telemetry_json(&out.telemetry),
            "cpu_s": crate::rt::clock::process_cpu_s(),
        });
        write_json(path, &v)?;
    }
    // An interrupted run may stop in a safe-mode episode that would have
    // ended; with resume = "never" any entry is final.
    if s.ended_in_safe_mode && (exp.safety.resume == Resume::Never || !out.interrupted) {
        let why = match exp.safety.resume {
            Resume::Never => "[safety] resume = \"never\"",
            Resume::Auto => "no good commands resumed control before the end",
        };
        return Err(anyhow::Error::new(LoopFailure(
            format!(
                "plant: the run ended in safe mode ({why}); {} safe-mode entries ({})",
                s.safe_mode_entries,
                s.safe_mode_reasons.describe()
            )
            .into(),
        )));
    }
    Ok(())
}

fn histogram_json(h: &[(&'static str, crate::rt::LatencyStats)]) -> serde_json::Value {
    serde_json::Value::Object(
        h.iter()
            .map(|(n, s)| (n.to_string(), serde_json::to_value(s).unwrap_or_default()))
            .collect(),
    )
}

fn telemetry_json(t: &ForwarderStats) -> serde_json::Value {
    serde_json::json!({
        "records_sent": t.records_sent,
        "batches_sent": t.batches_sent,
        "ring_dropped": t.ring_dropped,
        "records_undelivered": t.records_undelivered,
        "reports_sent": t.reports_sent,
        "acknowledged": t.acknowledged,
    })
}

fn write_json(path: &Path, v: &serde_json::Value) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(v)?;
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn print_telemetry(who: &str, t: &ForwarderStats) {
    let lost = t.ring_dropped + t.records_undelivered;
    println!(
        "telemetry: {who} sent {} records in {} batches{}",
        t.records_sent,
        t.batches_sent,
        if lost > 0 {
            format!(
                ", LOST {lost} ({} at the ring, {} not accepted by the recorder)",
                t.ring_dropped, t.records_undelivered
            )
        } else {
            String::new()
        }
    );
}

/// `torqueloop controller`.
pub fn run_controller(args: &LoopArgs) -> anyhow::Result<()> {
    let exp = load(&args.config, &args.overrides)?;
    // With --run-id: that run (its nonce from `run` or the plant's run
    // file); without: the link finds the one run of the experiment.
    let run = match args.run_id {
        Some(id) => Some(
            crate::ipc::run::join_run(
                &exp.name,
                Some(id),
                Duration::from_secs_f64(
                    args.attach_timeout
                        .unwrap_or(loops::STARTUP_TIMEOUT_NS as f64 * 1e-9),
                ),
            )
            .map_err(|e| loop_error("controller", e.into()))?,
        ),
        None => None,
    };
    let out: ControllerOutcome = loops::run_controller(&exp, &loop_options(args, run))
        .map_err(|e| loop_error("controller", e))?;
    print_rt("controller", &out.rt);
    println!(
        "controller: {} {} commands{}",
        out.ticks,
        exp.controller.law(),
        if out.interrupted { ", interrupted" } else { "" }
    );
    print_histograms("controller", &out.histograms);
    print_telemetry("controller", &out.telemetry);
    if let Some(path) = &args.summary_json {
        let v = serde_json::json!({
            "ticks": out.ticks,
            "interrupted": out.interrupted,
            "realtime": out.rt,
            "histograms": histogram_json(&out.histograms),
            "telemetry": telemetry_json(&out.telemetry),
            "cpu_s": crate::rt::clock::process_cpu_s(),
        });
        write_json(path, &v)?;
    }
    Ok(())
}

/// `torqueloop record --config EXP.toml [--out FILE.mcap]`, or
/// `torqueloop record --attach EXP.toml` to join a running experiment.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Experiment file.
    #[arg(long, required_unless_present = "attach", conflicts_with = "attach")]
    pub config: Option<PathBuf>,
    /// Join the experiment of this file that is already running, from its
    /// next tick (a second recorder, e.g. to watch it live with --live);
    /// the log defaults to `runs/<experiment>-attached.mcap`.
    #[arg(long, value_name = "EXPERIMENT.toml")]
    pub attach: Option<PathBuf>,
    /// Serve the recording live to Foxglove (WebSocket, default
    /// 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = crate::process::live::DEFAULT_LIVE_ADDR)]
    pub live: Option<String>,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// Also write the recorder's statistics as JSON to this file.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// `run`'s hook: write one byte to this inherited file descriptor once
    /// the recorder is ready (a recorder that exits without it failed at
    /// start, and `run` stops the loops that wait for it).
    #[arg(long, hide = true, value_name = "FD")]
    pub ready_fd: Option<i32>,
    /// The run to record (16 hex digits); without it, the one running run
    /// of the experiment (waited for up to 30 s; exit 2 listing them when
    /// several run).
    #[arg(long, value_name = "RUN")]
    pub run_id: Option<RunId>,
}

/// The address `--live` asks for, checked free before anything starts: a
/// malformed address or one already in use is bad input (exit 2).
fn live_addr(a: &str) -> anyhow::Result<std::net::SocketAddr> {
    let bad = |e: crate::process::live::LiveError| anyhow::Error::new(BadInput(e.into()));
    let addr = crate::process::live::parse_addr(a).map_err(bad)?;
    crate::process::live::check_available(addr).map_err(bad)?;
    Ok(addr)
}

/// Tells `run` through `--ready-fd` that the recorder is ready (then
/// closes the descriptor). Nothing happens for a descriptor that is not
/// open.
fn tell_ready(fd: Option<i32>) {
    use std::io::Write;
    use std::os::fd::FromRawFd;
    let Some(fd) = fd.filter(|&fd| fd > 2) else {
        return;
    };
    // SAFETY: F_GETFD only queries whether the descriptor is open.
    if unsafe { libc::fcntl(fd, libc::F_GETFD) } == -1 {
        return;
    }
    // SAFETY: `run` passed this descriptor for this process to own; it is
    // open (checked above) and nothing else in the recorder uses it.
    let mut f = unsafe { std::fs::File::from_raw_fd(fd) };
    let _ = f.write_all(b"r");
}

/// The log file of an experiment: `--out`, else the file's `out`, else
/// `runs/<experiment>.mcap` in the working directory.
pub fn log_path(exp: &Experiment) -> PathBuf {
    exp.out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}.mcap", exp.name)))
}

/// Refuses (exit 2, naming the path) a log that would replace an existing
/// file without `--force` ([`crate::config::check_new_log`]).
fn check_log(path: &Path, force: bool) -> anyhow::Result<()> {
    crate::config::check_new_log(path, force).or_else(bad_input)
}

/// A recorder's error as `record` reports it (exit code 3), with its whole
/// cause chain: a full disk must say *No space left on device*, not only
/// that the MCAP writer failed.
fn recorder_error(e: recorder::RecordError) -> anyhow::Error {
    // An unsafe iceoryx2 root, no or several runs: the user's to fix.
    if let recorder::RecordError::Ipc(i) = &e
        && i.is_bad_input()
    {
        return anyhow::Error::new(BadInput(e.into())).context("recorder");
    }
    anyhow::Error::new(LoopFailure(e.into())).context("recorder")
}

/// `torqueloop record`.
pub fn run_record(args: &RecordArgs) -> anyhow::Result<()> {
    let (config, attach) = match (&args.config, &args.attach) {
        (_, Some(a)) => (a, true),
        (Some(c), None) => (c, false),
        (None, None) => return bad_input("record needs --config EXP.toml or --attach EXP.toml"),
    };
    let mut exp = load(config, &args.overrides)?;
    let out = if attach && exp.out.is_none() {
        PathBuf::from("runs").join(format!("{}-attached.mcap", exp.name))
    } else {
        log_path(&exp)
    };
    check_log(&out, args.overrides.force)?;
    exp.replace_log = args.overrides.force;
    let live = args.live.as_deref().map(live_addr).transpose()?;
    if let Some(w) = live
        .as_ref()
        .and_then(crate::process::live::exposure_warning)
    {
        eprintln!("record: {w}");
    }
    let opts = recorder::RecorderOptions {
        live,
        attach,
        run: args.run_id,
    };
    let stats = recorder::run_recorder_with(&exp, &out, &opts, || tell_ready(args.ready_fd))
        .map_err(recorder_error)?;
    println!(
        "record: {} messages to {} ({} plant + {} controller records, {} dropped, {} reports){}{}",
        stats.messages,
        out.display(),
        stats.plant.records,
        stats.controller.records,
        stats.dropped(),
        stats.reports,
        if stats.interrupted {
            ", interrupted"
        } else {
            ""
        },
        if stats.plant_lost { ", plant lost" } else { "" },
    );
    println!(
        "record: CPU {:.3} s over {:.3} s wall ({:.1} %), {} .hgrm files",
        stats.cpu_s,
        stats.wall_s,
        100.0 * stats.cpu_s / stats.wall_s.max(1e-9),
        stats.hgrm_files.len()
    );
    if let Some(l) = &stats.live {
        println!(
            "record: live view: {} connections, {} messages served (+{} decimated), {} not copied (no subscriber), {} live-view drops (the log's drops are counted above)",
            l.connections, l.forwarded, l.decimated, l.unsubscribed, l.queue_dropped
        );
    }
    if let Some(path) = &args.summary_json {
        write_json(path, &serde_json::to_value(&stats)?)?;
    }
    if stats.foreign.total() > 0 {
        eprintln!(
            "record: warning: refused {} batches and {} reports that did not come from this run's \
             processes (another process publishes on its log services); see the log's /events",
            stats.foreign.batches, stats.foreign.reports
        );
    }
    if stats.dropped() > 0 {
        eprintln!(
            "record: warning: {} records were lost on the way (gaps in their sequence numbers); see the log's /events",
            stats.dropped()
        );
    }
    Ok(())
}

fn describe(s: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => "unknown status".into(),
    }
}

/// `torqueloop run`: validates the experiment, then starts the recorder,
/// the plant and the controller as children and supervises them
/// ([`launcher::launch`]: the loops pin themselves to their configured
/// cores; the recorder stays unpinned at normal priority; SIGINT/SIGTERM
/// are forwarded), printing what a failing child means for the others and
/// each child's exit status.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let path = args
        .experiment
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_EXPERIMENT));
    if !path.exists() {
        return bad_input(format!("{}: no such experiment file", path.display()));
    }
    let exp = load(&path, &args.overrides)?;
    if args.external_controller && args.inject.inject_nan_after.is_some() {
        return bad_input(
            "--inject-nan-after needs the built-in controller, not --external-controller",
        );
    }
    if args.live.is_some() && args.no_record {
        return bad_input("--live is served by the recorder: it cannot go with --no-record");
    }
    if let Some(a) = &args.live {
        live_addr(a)?;
    }
    let log = (!args.no_record).then(|| log_path(&exp));
    // before anything starts: nothing runs for a log that cannot be written
    if let Some(l) = &log {
        check_log(l, args.overrides.force)?;
    }
    let identity = RunIdentity::random();
    println!(
        "run: experiment {:?} run {} ({}, {} Hz, {} s, {:?} clock), robot {}, log {}",
        exp.name,
        identity.id,
        if args.external_controller {
            "external controller".to_string()
        } else {
            format!("{} law", exp.controller.law())
        },
        exp.rate_hz,
        exp.duration,
        exp.clock,
        exp.robot_path.display(),
        log.as_ref()
            .map_or("off".into(), |p| p.display().to_string()),
    );
    let plan = Launch {
        experiment: path.clone(),
        overrides: args.overrides.to_args(),
        recorder_overrides: log.map(|out| {
            let mut over = args.overrides.clone();
            over.out = Some(out);
            let mut a = over.to_args();
            if let Some(live) = &args.live {
                a.extend(["--live".into(), live.clone()]);
            }
            a
        }),
        json_dir: args.json_dir.clone(),
        controller_args: args.inject.to_args(),
        external_controller: args
            .external_controller
            .then(|| Duration::from_secs_f64(args.attach_timeout)),
        clock: exp.clock,
        refusal_exit_code: EXIT_BAD_INPUT.into(),
        run: Some(identity),
    };
    if args.external_controller {
        println!(
            "run: external controller: the plant waits up to {} s for a controller of experiment {:?} \
             ({} DOF, {} Hz, protocol version {}) to attach to its services torqueloop/{}/{}/… \
             (by experiment name, or with --run-id {} when several runs exist), e.g.\n  \
             cargo run --release --example pd_gravity_client -- --config {}\n  \
             python3 python/examples/pd_gravity.py --config {}",
            args.attach_timeout,
            exp.name,
            exp.plant_model.dof(),
            exp.rate_hz,
            crate::ipc::PROTOCOL_VERSION,
            exp.name,
            identity.id,
            identity.id,
            path.display(),
            path.display()
        );
    }
    let outcome = launcher::launch(&plan, &mut |notice, st| match notice {
        Notice::ControllerGoneLockstep => eprintln!(
            "run: the controller stopped ({}); a lockstep plant stops too",
            describe(st)
        ),
        Notice::ControllerGoneSafeMode => eprintln!(
            "run: the controller stopped ({}); the plant goes on in safe mode — \
             `torqueloop controller --config {}` re-attaches a new one",
            describe(st),
            path.display()
        ),
        Notice::PlantGone => eprintln!(
            "run: the plant stopped ({}); waiting for the controller and the recorder \
             to notice",
            describe(st)
        ),
        Notice::RecorderGone => eprintln!(
            "run: the recorder stopped ({}); the loops go on without a log",
            describe(st)
        ),
        Notice::RecorderFailedAtStart => eprintln!(
            "run: the recorder failed at start ({}, see its message above); stopping the run",
            describe(st)
        ),
    })?;
    let report: Vec<String> = outcome
        .children
        .iter()
        .map(|(role, s)| format!("{role} {}", describe(s)))
        .collect();
    println!("run: {}", report.join(", "));
    let names =
        |roles: Vec<Role>| -> Vec<&'static str> { roles.into_iter().map(Role::name).collect() };
    let failed = names(outcome.failed());
    let refused = names(outcome.refused());
    if !refused.is_empty() {
        bad_input(format!(
            "{} refused the configuration (see its message above)",
            refused.join(" and ")
        ))
    } else if failed.is_empty() {
        Ok(())
    } else {
        Err(anyhow::Error::new(LoopFailure(
            format!("{} failed", failed.join(", ")).into(),
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{EXIT_LOOP_FAILED, error_report, exit_code};
    use crate::log::writer::{LogInfo, McapLog};

    #[test]
    fn a_full_disk_is_reported_down_to_no_space_left_on_device() {
        // /dev/full fails every write with ENOSPC, as a full log disk does.
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["a".into()],
        };
        // (opened as it is: the log itself is only ever a new file)
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .expect("/dev/full");
        let e = McapLog::new(std::io::BufWriter::new(full), info)
            .and_then(|mut log| log.flush())
            .expect_err("/dev/full is full");
        let err = recorder_error(recorder::RecordError::Log(e));
        assert_eq!(exit_code(&err), EXIT_LOOP_FAILED);
        let report = error_report(&err);
        assert!(
            report.starts_with("recorder: MCAP: I/O error from writing"),
            "{report}"
        );
        assert!(report.contains(": No space left on device"), "{report}");
    }
}
