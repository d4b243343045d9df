//! `torqueloop identify LOG.mcap [--model ROBOT] [--payload-of FRAME]
//! [--out FILE] [--json] [--half-window M] [--tolerance T]`: least-squares
//! identification of inertial parameters from a recorded run
//! ([`crate::dynamics::identification`]).
//!
//! The samples, the run's friction and its robot come from the log
//! ([`crate::analysis::identification`]): `q`, `q̇` and the applied `τ` of
//! every plant tick, `q̈` from the midpoint Savitzky–Golay differentiator
//! of half-width `M` (default 2: 4 velocity samples), a gap in the ticks
//! starting a new segment. The robot is the robot file the log attaches
//! (loaded from the log, so any directory works), or `--model`, which must
//! be the run's robot: its joints must be the logged plant model's (else
//! exit 2); other parameters may differ (that is what identification
//! finds; the plant's model also carries a payload), which a note on
//! stderr says. When the run's plant had joint friction (the attached
//! experiment file's `[plant.friction] enabled`, default on), the model's
//! friction with the run's `[plant.friction]` shape is subtracted from `τ`
//! first — friction is not identified. A log without its summary (a killed
//! recorder) is identified from the ticks it has, with a warning.
//!
//! * Without `--payload-of`, every body is estimated: the report lists the
//!   `r` base parameters (singular values above `T · σ_max`, default
//!   `T = 1e-8`) as combinations of the standard ones, each with its
//!   estimate and standard deviation, and the condition number.
//! * With `--payload-of FRAME`, the other bodies keep the robot file's
//!   parameters and the 10 parameters of the body carrying `FRAME` are
//!   estimated; minus the link's own they are the load's, reported as
//!   mass, centre of mass and inertia in `FRAME`, and `--out FILE` writes
//!   them as a `[plant.payload]` section that experiment files accept:
//!   pasted into one, or read by `[controller_model] payload_file = FILE`
//!   (the controller's model carries the identified payload, the plant its
//!   own: `configs/panda_payload_identified.toml`, the chain in
//!   `tools/identify_payload.sh`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;

use super::{bad_input, load_model_arg};
use crate::analysis::identification::{LogSamples, read_samples};
use crate::dynamics::identification::{
    IdentifiedParameters, Payload, identify_segments, payload_of,
};
use crate::model::Model;
use crate::model::params::PARAMETER_NAMES;

/// Arguments of `torqueloop identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// A recorded run (.mcap).
    pub log: PathBuf,
    /// Robot file [default: the robot file the log attaches]; must be the
    /// run's robot (its joints).
    #[arg(long, value_name = "PATH")]
    pub model: Option<PathBuf>,
    /// Estimate only the load carried at this frame (the other bodies
    /// known).
    #[arg(long, value_name = "FRAME")]
    pub payload_of: Option<String>,
    /// Write the identified payload as a [plant.payload] section here
    /// (with --payload-of).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Half-width M of the q̈ differentiator (2M velocity samples).
    #[arg(long, default_value_t = 2, value_name = "M")]
    pub half_window: usize,
    /// Relative singular-value tolerance of the base parameters.
    #[arg(long, default_value_t = 1e-8, value_name = "T")]
    pub tolerance: f64,
}

/// `0.5·j1.m − 0.25·j2.mc_x …`: the significant terms of a combination.
fn combination_text(names: &[String], row: &[f64]) -> String {
    let max = row.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    let mut terms: Vec<(usize, f64)> = row
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, c)| c.abs() > 1e-6 * max)
        .collect();
    terms.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
    let mut s = String::new();
    for (k, (i, c)) in terms.iter().take(6).enumerate() {
        let sign = if *c < 0.0 {
            "−"
        } else if k > 0 {
            "+"
        } else {
            ""
        };
        let _ = write!(
            s,
            "{}{sign}{:.4}·{}",
            if k > 0 { " " } else { "" },
            c.abs(),
            names[*i]
        );
    }
    if terms.len() > 6 {
        let _ = write!(s, " … ({} terms)", terms.len());
    }
    s
}

/// Runs `torqueloop identify`.
pub fn run(args: &IdentifyArgs) -> anyhow::Result<()> {
    if !(args.tolerance.is_finite() && args.tolerance > 0.0 && args.tolerance < 1.0) {
        return bad_input(format!("--tolerance {}: must be in (0, 1)", args.tolerance));
    }
    if args.half_window == 0 {
        return bad_input("--half-window must be at least 1");
    }
    if args.out.is_some() && args.payload_of.is_none() {
        return bad_input(
            "--out needs --payload-of: identifying every body gives base parameters only, \
             not a robot file",
        );
    }
    let samples = read_samples(&args.log).or_else(|e| bad_input(e.to_string()))?;
    let (mut model, model_shown) = robot(args, &samples)?;
    // the run's friction law, to subtract what the plant applied
    model.friction_shape = samples.friction_shape();
    let n = samples.dof();
    if n != model.dof() {
        return bad_input(format!(
            "{}: the log has {n} joints, {model_shown} has {}",
            args.log.display(),
            model.dof()
        ));
    }
    let truncated = samples.truncated();
    if let Some(why) = &truncated {
        eprintln!(
            "torqueloop: warning: {}: the log is incomplete ({why}): identified from the {} \
             ticks before that",
            args.log.display(),
            samples.ticks
        );
    }
    let (bodies, frame) = match &args.payload_of {
        None => ((0..n).collect::<Vec<_>>(), None),
        Some(name) => {
            let Some(f) = model.frame_index(name) else {
                let known: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).collect();
                return bad_input(format!(
                    "--payload-of {name}: no such frame in {}; frames: {}",
                    model_shown,
                    known.join(", ")
                ));
            };
            let Some(b) = model.frames[f].parent else {
                return bad_input(format!(
                    "--payload-of {name}: the frame is fixed to the world"
                ));
            };
            (vec![b], Some(f))
        }
    };
    let started = std::time::Instant::now();
    let r = identify_segments(
        &model,
        &samples.segments,
        samples.period,
        samples.plant_friction.enabled,
        &bodies,
        args.half_window,
        args.tolerance,
    )
    .or_else(|e| bad_input(format!("{}: {e}", args.log.display())))?;
    let seconds = started.elapsed().as_secs_f64();
    let names: Vec<String> = bodies
        .iter()
        .flat_map(|&b| {
            let j = model.joints[b].name.clone();
            PARAMETER_NAMES.iter().map(move |p| format!("{j}.{p}"))
        })
        .collect();
    let payload = frame.and_then(|f| payload_of(&model, f, r.parameters.as_slice()));
    if let (Some(f), None) = (frame, &payload) {
        return bad_input(format!(
            "the estimate of {} has a first moment without mass: no payload",
            model.frames[f].name
        ));
    }
    if let Some(p) = &payload
        && !p.inconsistencies.is_empty()
    {
        eprintln!(
            "torqueloop: warning: the identified payload is not physically consistent: {}",
            p.inconsistencies.join("; ")
        );
    }
    if let (Some(out), Some(p)) = (&args.out, &payload) {
        let text = payload_toml(p, &args.log, &r);
        std::fs::write(out, text)
            .or_else(|e| bad_input(format!("cannot write {}: {e}", out.display())))?;
    }
    let base: Vec<serde_json::Value> = (0..r.rank)
        .map(|k| {
            let row: Vec<f64> = r.combinations.row(k).iter().copied().collect();
            serde_json::json!({
                "combination": combination_text(&names, &row),
                "coefficients": row,
                "estimate": r.base[k],
                "std": r.base_std[k],
            })
        })
        .collect();
    if args.json {
        let v = serde_json::json!({
            "log": args.log.display().to_string(),
            "model": model_shown,
            "samples": r.samples,
            "equations": r.equations,
            "parameter_names": names,
            "rank": r.rank,
            "tolerance": r.tolerance,
            "condition_number": r.condition_number,
            "singular_values": r.singular_values,
            "residual_rms": r.residual_rms,
            "base_parameters": base,
            "parameters_min_norm": r.parameters.as_slice(),
            "parameters_std": r.parameters_std.as_slice(),
            "payload": payload,
            "friction_subtracted": samples.plant_friction.enabled,
            "friction_shape": {
                "smoothing": model.friction_shape.smoothing,
                "stribeck_velocity": model.friction_shape.stribeck_velocity,
            },
            "truncated": truncated,
            "seconds": seconds,
        });
        println!("{v}");
        return Ok(());
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} ticks ({} segment(s)), {} equations, {} parameters of {}",
        args.log.display(),
        samples.ticks,
        samples.segments.len(),
        r.equations,
        names.len(),
        model.name
    );
    let _ = writeln!(
        s,
        "base parameters: {} (singular values > {:e} · σ_max), condition number {:.3e}, \
         residual RMS {:.3e}, friction {}",
        r.rank,
        r.tolerance,
        r.condition_number,
        r.residual_rms,
        if samples.plant_friction.enabled {
            "subtracted"
        } else {
            "none in the run"
        }
    );
    for k in 0..r.rank {
        let row: Vec<f64> = r.combinations.row(k).iter().copied().collect();
        let _ = writeln!(
            s,
            "  β{k:<2} = {:>12.6} ± {:.2e}   {}",
            r.base[k],
            r.base_std[k],
            combination_text(&names, &row)
        );
    }
    if let Some(p) = &payload {
        let _ = writeln!(
            s,
            "payload at {}: mass {:.6} ± {:.1e} kg, com [{:.5}, {:.5}, {:.5}] m",
            p.frame, p.mass, r.parameters_std[0], p.com[0], p.com[1], p.com[2]
        );
    }
    print!("{s}");
    Ok(())
}

/// The robot to identify on and how to name it: `--model`, which must be
/// the run's robot (a note when its parameters differ from the attached
/// robot file's), else the robot file the log attaches, else (a log
/// without attachments) the recorded `robot_file` path as it is, or next
/// to the log.
fn robot(args: &IdentifyArgs, samples: &LogSamples) -> anyhow::Result<(Model, String)> {
    let attached = samples.attached_robot();
    let log = args.log.display();
    if let Some(p) = &args.model {
        let model = load_model_arg(p)?;
        let shown = p.display().to_string();
        samples
            .check_robot(&model, &shown)
            .or_else(|e| bad_input(format!("{log}: {e}")))?;
        if let Ok((a, name)) = &attached
            && a.fingerprint() != model.fingerprint()
        {
            eprintln!(
                "torqueloop: note: {shown} differs from the robot file {name} attached to {log} \
                 (fingerprint {:016x}, the run's {:016x}): the known bodies and the friction \
                 come from {shown}",
                model.fingerprint(),
                a.fingerprint()
            );
        }
        return Ok((model, shown));
    }
    match attached {
        Ok((model, name)) => {
            samples
                .check_robot(&model, &name)
                .or_else(|e| bad_input(format!("{log}: {e}")))?;
            Ok((model, format!("{name} (attached to the log)")))
        }
        Err(why) => {
            let Some(recorded) = &samples.robot_file else {
                return bad_input(format!("{log}: {why}; give --model"));
            };
            let beside = args
                .log
                .parent()
                .map(|d| d.join(Path::new(recorded).file_name().unwrap_or_default()));
            let found = [Some(PathBuf::from(recorded)), beside]
                .into_iter()
                .flatten()
                .find(|p| p.is_file());
            let Some(p) = found else {
                return bad_input(format!(
                    "{log}: {why}, and the recorded robot file {recorded} is not found (from \
                     this directory or next to the log); give --model"
                ));
            };
            let model = load_model_arg(&p)?;
            let shown = p.display().to_string();
            samples
                .check_robot(&model, &shown)
                .or_else(|e| bad_input(format!("{log}: {e}")))?;
            Ok((model, shown))
        }
    }
}

/// The `[plant.payload]` section of `p`. An inertia that is not
/// physically consistent (a point-like load identified with noise) is not
/// written — experiment files refuse it — and the comment says why: the
/// section then describes a point mass at the identified centre of mass.
fn payload_toml(p: &Payload, log: &Path, r: &IdentifiedParameters) -> String {
    let row = |v: &[f64; 3]| format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2]);
    let mut s = format!(
        "# identified by `torqueloop identify --payload-of {}` from {}\n\
         # ({} equations, condition number {:.3e}, mass std {:.2e} kg)\n",
        p.frame,
        log.display(),
        r.equations,
        r.condition_number,
        r.parameters_std[0],
    );
    let inertia = if p.inconsistencies.is_empty() {
        format!(
            "inertia = [{}, {}, {}]\n",
            row(&p.inertia[0]),
            row(&p.inertia[1]),
            row(&p.inertia[2])
        )
    } else {
        let _ = writeln!(
            s,
            "# inertia left out (a point mass), the identified one is not physically \
             consistent: {}\n# identified inertia about the COM: [{}, {}, {}]",
            p.inconsistencies.join("; "),
            row(&p.inertia[0]),
            row(&p.inertia[1]),
            row(&p.inertia[2])
        );
        String::new()
    };
    let _ = write!(
        s,
        "[plant.payload]\nframe = \"{}\"\nmass = {:?}\ncom = {}\n{inertia}",
        p.frame,
        p.mass,
        row(&p.com)
    );
    s
}
