//! `torqueloop run`, `plant` and `controller`: the closed-loop experiment as
//! two processes (see [`crate::process`]).

use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, ExitStatus};
use std::time::Duration;

use anyhow::Context;
use clap::Args;

use super::{BadInput, LoopFailure, bad_input};
use crate::config::{ClockMode, Experiment, Overrides};
use crate::process::loops::{self, ControllerOutcome, PlantOutcome};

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
    /// Output MCAP file (used by the recorder).
    #[arg(long)]
    pub out: Option<PathBuf>,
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
        a
    }
}

/// `torqueloop run [EXPERIMENT.toml]`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Experiment file; default: the built-in Panda operational-space circle.
    pub experiment: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: OverrideArgs,
}

/// `torqueloop plant --config EXP.toml` / `torqueloop controller --config EXP.toml`.
#[derive(Debug, Args)]
pub struct LoopArgs {
    /// Experiment file.
    #[arg(long)]
    pub config: PathBuf,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// Also write the end-of-run summary as JSON to this file.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
}

fn load(path: &Path, o: &OverrideArgs) -> anyhow::Result<Experiment> {
    Experiment::load(path, &o.overrides()).map_err(|e| anyhow::Error::new(BadInput(e.to_string())))
}

fn print_rt(who: &str, rt: &Option<crate::rt::RtReport>) {
    if let Some(r) = rt {
        eprintln!("{who}: real-time: {}", r.summary());
        for w in &r.warnings {
            eprintln!("{who}: warning: {w}");
        }
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// `torqueloop plant`.
pub fn run_plant(args: &LoopArgs) -> anyhow::Result<()> {
    let exp = load(&args.config, &args.overrides)?;
    let out: PlantOutcome = loops::run_plant(&exp)
        .map_err(|e| anyhow::Error::new(LoopFailure(format!("plant: {e}"))))?;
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
    if let Some([p50, p99, max]) = out.lateness_ns {
        println!(
            "timing: plant wake-up lateness p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} overruns",
            us(p50),
            us(p99),
            us(max),
            out.overruns
        );
    }
    if let Some(path) = &args.summary_json {
        let text = serde_json::to_string_pretty(s)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// `torqueloop controller`.
pub fn run_controller(args: &LoopArgs) -> anyhow::Result<()> {
    let exp = load(&args.config, &args.overrides)?;
    let out: ControllerOutcome = loops::run_controller(&exp)
        .map_err(|e| anyhow::Error::new(LoopFailure(format!("controller: {e}"))))?;
    print_rt("controller", &out.rt);
    let [r50, r99, rmax] = out.receive_latency_ns;
    let [c50, c99, cmax] = out.compute_ns;
    println!(
        "controller: {} {} commands{}",
        out.ticks,
        exp.controller.law(),
        if out.interrupted { ", interrupted" } else { "" }
    );
    println!(
        "timing: state publish → controller receive p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        us(r50),
        us(r99),
        us(rmax)
    );
    println!(
        "timing: controller compute + publish p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        us(c50),
        us(c99),
        us(cmax)
    );
    Ok(())
}

fn spawn(role: &str, exp_path: &Path, args: &OverrideArgs) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("locating the torqueloop executable")?;
    Proc::new(exe)
        .arg(role)
        .arg("--config")
        .arg(exp_path)
        .args(args.to_args())
        .spawn()
        .with_context(|| format!("starting the {role} process"))
}

fn describe(s: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => "unknown status".into(),
    }
}

/// `torqueloop run`: validates the experiment, starts the plant and the
/// controller as children (each pins itself to its configured core),
/// forwards SIGINT/SIGTERM to them, waits and reports their exit status.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let path = args
        .experiment
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_EXPERIMENT));
    if !path.exists() {
        return bad_input(format!("{}: no such experiment file", path.display()));
    }
    let exp = load(&path, &args.overrides)?;
    println!(
        "run: experiment {:?} ({} law, {} Hz, {} s, {:?} clock), robot {}",
        exp.name,
        exp.controller.law(),
        exp.rate_hz,
        exp.duration,
        exp.clock,
        exp.robot_path.display()
    );
    crate::ipc::install_termination_handler().context("installing the signal handler")?;
    let mut plant = spawn("plant", &path, &args.overrides)?;
    let mut controller = match spawn("controller", &path, &args.overrides) {
        Ok(c) => c,
        Err(e) => {
            let _ = plant.kill();
            return Err(e);
        }
    };
    let mut statuses: [Option<ExitStatus>; 2] = [None, None];
    let mut forwarded = false;
    while statuses.iter().any(Option::is_none) {
        for (slot, child) in statuses.iter_mut().zip([&mut plant, &mut controller]) {
            if slot.is_none() {
                *slot = child.try_wait().context("waiting for a child")?;
            }
        }
        // A signal to `run`, or one child failing, stops the other child.
        let failed = statuses.iter().flatten().any(|s| !s.success());
        if (crate::ipc::termination_requested() || failed) && !forwarded {
            forwarded = true;
            for (slot, child) in statuses.iter().zip([&plant, &controller]) {
                if slot.is_none() {
                    // SAFETY: plain kill(2) on our own child's pid.
                    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let [p, c] = statuses.map(|s| s.expect("both children exited"));
    println!("run: plant {}, controller {}", describe(&p), describe(&c));
    if p.success() && c.success() {
        Ok(())
    } else {
        Err(anyhow::Error::new(LoopFailure(
            "a child process failed".into(),
        )))
    }
}
