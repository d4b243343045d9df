//! Running a study on this machine: each case a `torqueloop run` child
//! process (`--clock lockstep` by default; a realtime study runs one case
//! at a time), analysed in-process with the library's `analyze` (the same
//! JSON as `analyze --json`), its files written as [`super::casedir`]
//! says, with a progress bar (indicatif) of cases done and failed, the
//! rate and the time left.
//!
//! The parent keeps no per-case state: workers take the shard's next case
//! index from one counter, the main thread only counts.
//!
//! Signals: SIGINT/SIGTERM stop the study — no new case starts, and the
//! cases that were running leave no summary and no failure record (their
//! `run` children get the signal too and stop early). Each child dies
//! with its parent (`PR_SET_PDEATHSIG`), so a killed study leaves no
//! orphan writing into a case directory.

use std::io::Write as _;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use super::casedir::{self, Status};
use super::plan::{Case, Plan};
use super::shard::Shard;
use super::{Keep, SweepError, identity, manifest};
use crate::analysis::{self, AnalyzeOptions, RunAnalysis};
use crate::config::ClockMode;
use crate::ipc::termination::{install_termination_handler, termination_requested};

/// Bytes of a failed child's stderr kept in `failed.json`.
const STDERR_TAIL: usize = 4096;

/// How to run a study.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The study's directory (`runs/<sweep>`).
    pub out: PathBuf,
    /// Cases at once (forced to 1 for a realtime study).
    pub jobs: usize,
    pub shard: Shard,
    /// Run cases again that have a failure record.
    pub retry_failed: bool,
    /// Show the progress bar (on a terminal).
    pub progress: bool,
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    /// The shard's cases.
    pub selected: usize,
    /// Skipped: already done.
    pub already_done: usize,
    /// Skipped: already failed (without `retry_failed`).
    pub already_failed: usize,
    pub done: usize,
    pub failed: usize,
    /// Stopped by a signal before every case ran.
    pub interrupted: bool,
}

/// One case's result, for the main thread.
enum Outcome {
    AlreadyDone,
    AlreadyFailed,
    Done,
    Failed(String),
    Interrupted,
    Error(SweepError),
}

/// Creates the study directory and writes the manifest; an unwritable
/// directory is an error before any case runs.
pub fn prepare(plan: &Plan, out: &Path) -> Result<(), SweepError> {
    std::fs::create_dir_all(out)
        .map_err(|e| SweepError::output(out, "cannot create the study directory", e))?;
    let mut text = Vec::new();
    manifest::write(plan, &mut text)?;
    let path = out.join(manifest::MANIFEST_FILE);
    casedir::write_atomic(&path, &text)
        .map_err(|e| SweepError::output(&path, "cannot write the manifest", e))
}

/// Checks every case, prepares `opts.out` and runs the shard's cases.
pub fn run(plan: &Plan, opts: &RunOptions) -> Result<RunReport, SweepError> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    plan.check_all(threads)?;
    check_unique_ids(plan)?;
    prepare(plan, &opts.out)?;
    install_termination_handler().map_err(|e| SweepError::Output {
        path: opts.out.display().to_string(),
        message: "cannot install the signal handler".into(),
        source: Some(e),
    })?;
    let jobs = match plan.study.clock {
        ClockMode::Realtime => 1,
        ClockMode::Lockstep => opts.jobs.max(1),
    };
    let selected = opts.shard.len_of(plan.len());
    let bar = progress_bar(selected as u64, opts.progress);
    let next = AtomicUsize::new(0);
    let mut report = RunReport {
        selected,
        ..RunReport::default()
    };
    let mut first_error = None;
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::channel::<(usize, Outcome)>();
        for _ in 0..jobs.min(selected.max(1)) {
            let tx = tx.clone();
            let next = &next;
            s.spawn(move || {
                loop {
                    if termination_requested() {
                        break;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(i) = opts.shard.nth(k).filter(|&i| i < plan.len()) else {
                        break;
                    };
                    let outcome = match plan.case(i) {
                        Ok(case) => run_case(plan, &case, opts),
                        Err(e) => Outcome::Error(e),
                    };
                    let stop = matches!(outcome, Outcome::Error(_));
                    if tx.send((i, outcome)).is_err() || stop {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, outcome) in rx {
            match outcome {
                Outcome::AlreadyDone => report.already_done += 1,
                Outcome::AlreadyFailed => report.already_failed += 1,
                Outcome::Done => report.done += 1,
                Outcome::Failed(why) => {
                    report.failed += 1;
                    bar.println(format!("case {i} failed: {why}"));
                }
                Outcome::Interrupted => report.interrupted = true,
                Outcome::Error(e) => {
                    first_error.get_or_insert(e);
                    crate::ipc::termination::request_termination();
                }
            }
            if !report.interrupted {
                bar.inc(1);
            }
            bar.set_message(format!(
                "{} done, {} failed",
                report.done + report.already_done,
                report.failed + report.already_failed
            ));
        }
    });
    bar.finish_and_clear();
    if let Some(e) = first_error {
        return Err(e);
    }
    report.interrupted |= termination_requested();
    Ok(report)
}

/// Two cases with the same id would share a directory (two equal values
/// on an axis).
fn check_unique_ids(plan: &Plan) -> Result<(), SweepError> {
    let mut seen = std::collections::HashMap::with_capacity(plan.len());
    for i in 0..plan.len() {
        let c = plan.case(i)?;
        if let Some(j) = seen.insert(c.id.clone(), i) {
            return Err(SweepError::Invalid {
                path: plan.study.path.display().to_string(),
                line: None,
                key: "axis".into(),
                message: format!(
                    "cases {j} and {i} are the same configuration ({}): an axis repeats a value",
                    plan.describe(&c)
                ),
            });
        }
    }
    Ok(())
}

fn progress_bar(len: u64, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} cases ({msg}) {per_sec} eta {eta}",
    ) {
        b.set_style(style.progress_chars("=> "));
    }
    b
}

/// The command line that runs `config` alone, as the case runs it.
pub fn child_args(config: &Path, clock: ClockMode, log: &Path) -> Vec<std::ffi::OsString> {
    let clock = match clock {
        ClockMode::Lockstep => "lockstep",
        ClockMode::Realtime => "realtime",
    };
    vec![
        "run".into(),
        config.into(),
        "--clock".into(),
        clock.into(),
        "--out".into(),
        log.into(),
    ]
}

fn run_case(plan: &Plan, case: &Case, opts: &RunOptions) -> Outcome {
    let dir = casedir::dir(&opts.out, &case.id);
    match casedir::status(&dir) {
        Status::Done => return Outcome::AlreadyDone,
        Status::Failed if !opts.retry_failed => return Outcome::AlreadyFailed,
        _ => {}
    }
    match attempt(plan, case, &dir) {
        Ok(o) => o,
        Err(e) => Outcome::Error(e),
    }
}

fn attempt(plan: &Plan, case: &Case, dir: &Path) -> Result<Outcome, SweepError> {
    let io = |what: &str, p: &Path| {
        let p = p.to_path_buf();
        let what = what.to_string();
        move |e: std::io::Error| SweepError::output(&p, what, e)
    };
    std::fs::create_dir_all(dir).map_err(io("cannot create the case directory", dir))?;
    casedir::remove_leftovers(dir);
    let _ = std::fs::remove_file(dir.join(casedir::FAILED));
    let pid = std::process::id();
    let name = identity::case_experiment_name(&plan.study.name, &case.id, pid);
    let config = dir.join(casedir::CONFIG);
    let text = plan.config_text(case, &name)?;
    casedir::write_atomic(&config, text.as_bytes()).map_err(io("cannot write", &config))?;
    let part = dir.join(format!("{}.part-{pid}", casedir::LOG));
    let log = dir.join(casedir::LOG);
    let exe = std::env::current_exe().map_err(io("cannot find the torqueloop executable", dir))?;
    let mut cmd = Command::new(exe);
    cmd.args(child_args(&config, plan.study.clock, &part))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let started = Instant::now();
    let out = cmd
        .output()
        .map_err(io("cannot start `torqueloop run`", dir))?;
    let wall_s = started.elapsed().as_secs_f64();
    if termination_requested() {
        let _ = std::fs::remove_file(&part);
        return Ok(Outcome::Interrupted);
    }
    if part.exists() {
        std::fs::rename(&part, &log).map_err(io("cannot rename the log", &part))?;
    }
    let fail = |reason: String, extra: serde_json::Value| -> Result<Outcome, SweepError> {
        let mut v = json!({"reason": reason, "case": case.index, "id": case.id, "wall_s": wall_s});
        if let (Some(m), serde_json::Value::Object(e)) = (v.as_object_mut(), extra) {
            m.extend(e);
        }
        let path = dir.join(casedir::FAILED);
        let text = serde_json::to_string_pretty(&v).unwrap_or_default() + "\n";
        casedir::write_atomic(&path, text.as_bytes()).map_err(io("cannot write", &path))?;
        Ok(Outcome::Failed(reason))
    };
    if !out.status.success() {
        let tail = stderr_tail(&out.stderr);
        let reason = match out.status.code() {
            Some(c) => format!(
                "`torqueloop run` exited with code {c}: {}",
                last_line(&tail)
            ),
            None => "`torqueloop run` was killed by a signal".to_string(),
        };
        let summary = analyse(&log).ok().map(|r| analysis::report::json(&r));
        return fail(
            reason,
            json!({"exit_code": out.status.code(), "stderr_tail": tail, "summary": summary}),
        );
    }
    let run = match analyse(&log) {
        Ok(r) => r,
        Err(e) => return fail(format!("analysis of the log failed: {e}"), json!({})),
    };
    let summary = analysis::report::json(&run);
    if let Some(why) = judge(&run) {
        return fail(why, json!({"summary": summary}));
    }
    let figures = super::figures::of_run(&run);
    let fpath = dir.join(casedir::FIGURES);
    let ftext = serde_json::to_string(&figures).unwrap_or_default() + "\n";
    casedir::write_atomic(&fpath, ftext.as_bytes()).map_err(io("cannot write", &fpath))?;
    let spath = dir.join(casedir::SUMMARY);
    let mut stext = serde_json::to_vec(&summary).unwrap_or_default();
    stext.push(b'\n');
    casedir::write_atomic(&spath, &stext).map_err(io("cannot write", &spath))?;
    if plan.study.keep == Keep::Summary {
        let _ = std::fs::remove_file(&log);
    }
    let _ = std::io::stderr().flush();
    Ok(Outcome::Done)
}

/// `analyze` of a case's log, as `analyze --json` does it (and with the
/// series [`super::figures`] needs: they do not change the JSON).
fn analyse(log: &Path) -> Result<RunAnalysis, analysis::AnalysisError> {
    let opts = AnalyzeOptions {
        collect_plots: true,
        plot_points: super::figures::SERIES_POINTS,
        ..AnalyzeOptions::default()
    };
    analysis::analyze_file(log, &opts, &mut |_, _| {})
}

/// Why a run that exited 0 still failed: safe mode, a non-finite figure,
/// a log without the final state, fewer ticks than planned.
pub fn judge(run: &RunAnalysis) -> Option<String> {
    if run.safe_mode_events > 0 {
        let first = run
            .events
            .iter()
            .find(|e| e.kind == "safe_mode_enter")
            .map_or(String::new(), |e| {
                format!(", first at {:.3} s: {}", e.t_s, e.detail)
            });
        return Some(format!(
            "the plant entered safe mode ({} events{first})",
            run.safe_mode_events
        ));
    }
    let mut figures: Vec<f64> = Vec::new();
    if let Some(j) = &run.joint {
        figures.extend(&j.rms_rad);
        figures.extend(&j.max_rad);
        figures.extend(&j.final_rad);
    }
    if let Some(c) = &run.cartesian {
        figures.extend([c.rms_m, c.max_m]);
    }
    figures.extend(&run.effort.rms);
    if figures.iter().any(|v| !v.is_finite()) {
        return Some(
            "a non-finite state or torque (NaN or infinite tracking error or effort)".into(),
        );
    }
    if !run.complete || !run.finalized {
        return Some("the log has no final state (the run did not end normally)".into());
    }
    if let Some(planned) = run.meta.planned_ticks
        && run.plant_ticks < planned
    {
        return Some(format!(
            "the run stopped after {} of {planned} ticks",
            run.plant_ticks
        ));
    }
    None
}

fn stderr_tail(bytes: &[u8]) -> String {
    let start = bytes.len().saturating_sub(STDERR_TAIL);
    String::from_utf8_lossy(&bytes[start..]).into_owned()
}

fn last_line(s: &str) -> &str {
    s.lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("(no message)")
}
