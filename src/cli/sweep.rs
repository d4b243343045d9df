//! `torqueloop sweep plan|run|slurm|report`: studies of many cases of one
//! experiment (the logic: [`crate::sweep`]). This file parses and prints.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::Command;

use clap::{Args, Subcommand};

use super::{BadInput, bad_input};
use crate::sweep::runner::{self, RunOptions};
use crate::sweep::shard::Shard;
use crate::sweep::slurm::{self, ArrayJob};
use crate::sweep::{Plan, SweepError, manifest, report};

/// The exit codes, for `--help`.
pub const SWEEP_EXIT_CODES: &str = "\
Exit codes:
  0  success (`run`: every case of the shard is done or failed; failed cases are
     recorded in failed.json and listed by `report`)
  2  bad input: the sweep file, a key the experiment lacks, a value it refuses
     (every case is checked before any runs), an unwritable output directory,
     no Slurm (`slurm --submit`)
  1  anything else (e.g. the disk filled up)";

/// `torqueloop sweep`.
#[derive(Debug, Args)]
#[command(after_help = SWEEP_EXIT_CODES)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub command: SweepCommand,
}

/// The sweep subcommands.
#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Print the manifest: each case's index, id and values, and the total
    /// (every case is checked with the experiment's loader first).
    Plan(PlanArgs),
    /// Run the cases (of one shard), in parallel, skipping the done ones.
    Run(SweepRunArgs),
    /// Write (and with --submit, submit) a Slurm array job of the study.
    Slurm(SlurmArgs),
    /// Merge the cases' summaries into table.csv / table.jsonl, plot them,
    /// list the worst cases.
    Report(ReportArgs),
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The sweep file (e.g. configs/sweeps/planar2r_gain_grid.toml).
    pub sweep: PathBuf,
    /// Print the manifest as JSON lines (the study, then one line per case).
    #[arg(long)]
    pub json: bool,
}

/// The study directory: `--out`, else `runs/<sweep name>`.
#[derive(Debug, Clone, Args)]
pub struct OutArg {
    /// The study directory (default: runs/<sweep name>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

impl OutArg {
    fn dir(&self, plan: &Plan) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(&plan.study.name))
    }
}

#[derive(Debug, Args)]
pub struct SweepRunArgs {
    pub sweep: PathBuf,
    #[command(flatten)]
    pub out: OutArg,
    /// Cases at once (default: the usable cores; a realtime study runs one).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub jobs: Option<u32>,
    /// Run only shard I of N: the cases whose index is I modulo N
    /// (Slurm: $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT; Kubernetes
    /// Indexed Job: $JOB_COMPLETION_INDEX/<completions>).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Run the cases that failed before again (default: keep their record).
    #[arg(long)]
    pub retry_failed: bool,
}

#[derive(Debug, Args)]
pub struct SlurmArgs {
    pub sweep: PathBuf,
    #[command(flatten)]
    pub out: OutArg,
    /// Array tasks (shards); at most the number of cases.
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub array_size: u32,
    /// CPUs per task (each task's `--jobs`).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub cpus_per_task: u32,
    /// Extra #SBATCH option, e.g. --sbatch=--partition=debug (repeatable).
    #[arg(long, value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// Where to write the script (default: <study dir>/sweep.sbatch).
    #[arg(long, value_name = "FILE")]
    pub script: Option<PathBuf>,
    /// Submit the script with sbatch.
    #[arg(long)]
    pub submit: bool,
    /// With --submit: wait until the array job has ended (sbatch --wait).
    #[arg(long, requires = "submit")]
    pub wait: bool,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The study directory (runs/<sweep>).
    pub dir: PathBuf,
    /// The figure to rank and plot (a table column; default: the Cartesian
    /// RMS error if there is one, else the largest joint RMS error).
    #[arg(long)]
    pub metric: Option<String>,
    /// Compare the groups of this column side by side (e.g. controller.law).
    #[arg(long, value_name = "COLUMN")]
    pub by: Option<String>,
    /// How many worst cases to list.
    #[arg(long, default_value_t = 5)]
    pub worst: usize,
    /// Do not draw the plots.
    #[arg(long)]
    pub no_plots: bool,
}

fn sweep_error(e: SweepError) -> anyhow::Error {
    if e.is_bad_input() {
        anyhow::Error::new(BadInput(e.into()))
    } else {
        anyhow::Error::new(e)
    }
}

fn load(path: &Path) -> anyhow::Result<Plan> {
    Plan::load(path).map_err(sweep_error)
}

/// Runs `torqueloop sweep …`.
pub fn run(args: &SweepArgs) -> anyhow::Result<()> {
    match &args.command {
        SweepCommand::Plan(a) => plan(a),
        SweepCommand::Run(a) => run_study(a),
        SweepCommand::Slurm(a) => slurm_job(a),
        SweepCommand::Report(a) => report_study(a),
    }
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn plan(args: &PlanArgs) -> anyhow::Result<()> {
    let plan = load(&args.sweep)?;
    plan.check_all(cores()).map_err(sweep_error)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        manifest::write(&plan, &mut out).map_err(sweep_error)?;
        return Ok(out.flush()?);
    }
    let s = &plan.study;
    writeln!(
        out,
        "sweep {}: base {}, clock {:?}, keep {:?}, seed {}",
        s.name,
        s.experiment.display(),
        s.clock,
        s.keep,
        s.seed
    )?;
    for a in &s.axes {
        let what = match &a.kind {
            crate::sweep::AxisKind::Grid(v) => format!("{} values", v.len()),
            crate::sweep::AxisKind::Random(d) => format!("random {d:?}"),
        };
        writeln!(
            out,
            "axis {}: {what}{}",
            a.key,
            a.zip
                .as_ref()
                .map_or(String::new(), |z| format!(" (zip {z})"))
        )?;
    }
    writeln!(out, "{:>7}  {:<16}  values", "case", "id")?;
    for i in 0..plan.len() {
        let c = plan.case(i).map_err(sweep_error)?;
        writeln!(out, "{:>7}  {:<16}  {}", c.index, c.id, plan.describe(&c))?;
    }
    writeln!(out, "total: {} cases", plan.len())?;
    Ok(out.flush()?)
}

fn run_study(args: &SweepRunArgs) -> anyhow::Result<()> {
    let plan = load(&args.sweep)?;
    let opts = RunOptions {
        out: args.out.dir(&plan),
        jobs: args.jobs.map_or_else(cores, |j| j as usize),
        shard: args.shard.unwrap_or(Shard::ALL),
        retry_failed: args.retry_failed,
        progress: std::io::stderr().is_terminal(),
    };
    let started = std::time::Instant::now();
    let r = runner::run(&plan, &opts).map_err(sweep_error)?;
    let wall = started.elapsed().as_secs_f64();
    let ran = r.done + r.failed;
    println!(
        "sweep {}{}: {} cases: {} done, {} failed now; {} done and {} failed before (skipped){}; {:.1} s, {:.2} cases/s; {}",
        plan.study.name,
        if opts.shard == Shard::ALL {
            String::new()
        } else {
            format!(" shard {}", opts.shard)
        },
        r.selected,
        r.done,
        r.failed,
        r.already_done,
        r.already_failed,
        if r.interrupted {
            ", INTERRUPTED (run it again to resume)"
        } else {
            ""
        },
        wall,
        ran as f64 / wall.max(1e-9),
        opts.out.display()
    );
    Ok(())
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

fn slurm_job(args: &SlurmArgs) -> anyhow::Result<()> {
    let plan = load(&args.sweep)?;
    plan.check_all(cores()).map_err(sweep_error)?;
    let out = absolute(&args.out.dir(&plan));
    runner::prepare(&plan, &out).map_err(sweep_error)?;
    let exe = std::env::current_exe()?;
    let workdir = std::env::current_dir()?;
    let sweep_file = absolute(&args.sweep);
    let tasks = (args.array_size as usize).min(plan.len().max(1));
    let text = slurm::script(&ArrayJob {
        sweep_name: &plan.study.name,
        exe: &exe,
        sweep_file: &sweep_file,
        out: &out,
        workdir: &workdir,
        tasks,
        cpus_per_task: args.cpus_per_task as usize,
        extra: &args.sbatch,
    });
    let script = args
        .script
        .clone()
        .unwrap_or_else(|| out.join("sweep.sbatch"));
    crate::sweep::casedir::write_atomic(&script, text.as_bytes())
        .map_err(|e| sweep_error(SweepError::output(&script, "cannot write the script", e)))?;
    println!(
        "sweep {}: wrote {} ({} array tasks over {} cases)",
        plan.study.name,
        script.display(),
        tasks,
        plan.len()
    );
    if !args.submit {
        return Ok(());
    }
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable");
    if args.wait {
        cmd.arg("--wait");
    }
    let res = cmd.arg(&script).output();
    let o = match res {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return bad_input(
                "Slurm is not there: `sbatch` is not on PATH (run this on a cluster's login node, \
                 or install Slurm; the script is written, submit it with `sbatch` yourself)",
            );
        }
        Err(e) => return Err(anyhow::Error::new(e).context("cannot run sbatch")),
    };
    let stderr = String::from_utf8_lossy(&o.stderr);
    if !o.status.success() {
        let why = stderr.trim();
        return if String::from_utf8_lossy(&o.stdout).trim().is_empty() {
            bad_input(format!("sbatch refused the job ({}): {why}", o.status))
        } else {
            Err(anyhow::anyhow!(
                "the array job did not end well ({}): {why}",
                o.status
            ))
        };
    }
    println!(
        "sweep {}: submitted job {}{}",
        plan.study.name,
        String::from_utf8_lossy(&o.stdout).trim(),
        if args.wait { ", ended" } else { "" }
    );
    Ok(())
}

fn report_study(args: &ReportArgs) -> anyhow::Result<()> {
    let s = report::read(&args.dir).map_err(sweep_error)?;
    let files = report::write_tables(&s).map_err(sweep_error)?;
    let metric = args
        .metric
        .clone()
        .unwrap_or_else(|| report::default_metric(&s.table));
    let mut out = std::io::stdout().lock();
    out.write_all(
        report::summary_text(&s, &metric, args.worst)
            .map_err(sweep_error)?
            .as_bytes(),
    )?;
    if let Some(by) = &args.by {
        out.write_all(
            report::compare_text(&s, by, &metric)
                .map_err(sweep_error)?
                .as_bytes(),
        )?;
    }
    for f in &files {
        writeln!(out, "wrote {}", f.display())?;
    }
    if !args.no_plots {
        let (plots, skipped) =
            report::write_plots(&s, &metric, args.by.as_deref()).map_err(sweep_error)?;
        for p in &plots {
            writeln!(out, "wrote {}", p.display())?;
        }
        for m in &skipped {
            writeln!(out, "no plot: {m}")?;
        }
    }
    Ok(out.flush()?)
}
