//! `torqueloop identify LOG.mcap [--model ROBOT] [--payload-of FRAME]
//! [--out FILE] [--json] [--half-window M] [--tolerance T]`: least-squares
//! identification of inertial parameters from a recorded run
//! ([`crate::dynamics::identification`]).
//!
//! The log's `/joint_states` give `q`, `q̇` and the applied torque `τ`
//! (effort, after saturation) of every plant tick — the effort of state
//! `k+1` is the torque held over `[t_k, t_k+1]`; consecutive ticks form
//! these intervals, and `q̈` comes from the
//! midpoint Savitzky–Golay differentiator of half-width `M` (default 2:
//! 4 velocity samples). A gap in the ticks (messages lost by the recorder)
//! starts a new segment. The robot is the log's `robot_file` (metadata
//! `torqueloop.run`) unless `--model` names one; when the run's plant had
//! joint friction (the attached experiment file's `[plant.friction]
//! enabled`, default on), the model's friction with the plant's default
//! shape is subtracted from `τ` first — friction is not identified.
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

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use nalgebra::{DMatrix, Matrix3};

use super::{bad_input, load_model_arg};
use crate::dynamics::identification::{IdentificationError, IdentifiedParameters};
use crate::dynamics::{friction::joint_friction, identification::Identification};
use crate::log::reader::{
    ChannelInfo, JointStateBuf, LogVisitor, MessageRef, ReadOptions, decode_joint_state, read_file,
};
use crate::log::ros::TOPIC_JOINT_STATES;
use crate::model::params::{PARAMETER_NAMES, PARAMS_PER_BODY, check_consistency};
use crate::model::{Body, Model};
use crate::sim::PlantFriction;

/// Arguments of `torqueloop identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// A recorded run (.mcap).
    pub log: PathBuf,
    /// Robot file [default: the log's robot_file].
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

/// The samples of a log.
#[derive(Clone, Debug, Default)]
pub struct LogSamples {
    /// Plant period [s].
    pub period: f64,
    /// Contiguous runs of ticks: `(q, q̇, τ)`, one row per tick; row `k`
    /// of `τ` is the torque held over `[t_k, t_k+1]` (one row fewer).
    pub segments: Vec<(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)>,
    pub robot_file: Option<String>,
    /// `[plant.friction] enabled` of the attached experiment file.
    pub plant_friction: bool,
    pub ticks: usize,
}

/// One `/joint_states` message: log time [ns], positions, velocities,
/// efforts.
type Row = (u64, Vec<f64>, Vec<f64>, Vec<f64>);

#[derive(Default)]
struct Collect {
    channel: Option<u16>,
    buf: JointStateBuf,
    period_ns: Option<u64>,
    robot_file: Option<String>,
    plant_friction: Option<bool>,
    rows: Vec<Row>,
    error: Option<String>,
}

impl LogVisitor for Collect {
    fn channel(&mut self, c: &ChannelInfo) {
        if c.topic == TOPIC_JOINT_STATES {
            self.channel = Some(c.id);
        }
    }

    fn message(&mut self, m: &MessageRef<'_>) {
        if Some(m.channel_id) != self.channel || self.error.is_some() {
            return;
        }
        if let Err(e) = decode_joint_state(m.data, &mut self.buf, false) {
            self.error = Some(format!(
                "{TOPIC_JOINT_STATES} message {}: {e:?}",
                m.sequence
            ));
            return;
        }
        if let Err(e) = check_joint_state(&self.buf) {
            self.error = Some(format!("{TOPIC_JOINT_STATES} message {}: {e}", m.sequence));
            return;
        }
        let b = &self.buf;
        self.rows.push((
            m.log_time,
            b.position.clone(),
            b.velocity.clone(),
            b.effort.clone(),
        ));
    }

    fn metadata(&mut self, name: &str, e: &BTreeMap<String, String>) {
        if name == "torqueloop.run" {
            self.period_ns = e.get("period_ns").and_then(|v| v.trim().parse().ok());
            self.robot_file = e.get("robot_file").cloned();
        }
    }

    fn attachment(&mut self, _name: &str, media_type: &str, data: &[u8]) {
        // The experiment file is the first TOML attachment with an
        // [experiment] table.
        if self.plant_friction.is_some() || media_type != "application/toml" {
            return;
        }
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let Ok(doc) = text.parse::<toml::Table>() else {
            return;
        };
        if !doc.contains_key("experiment") {
            return;
        }
        let enabled = doc
            .get("plant")
            .and_then(|p| p.get("friction"))
            .and_then(|f| f.get("enabled"))
            .and_then(toml::Value::as_bool)
            .unwrap_or(PlantFriction::default().enabled);
        self.plant_friction = Some(enabled);
    }
}

/// A state message usable for identification: equal numbers of
/// positions, velocities and efforts, all finite.
fn check_joint_state(b: &JointStateBuf) -> Result<(), String> {
    let n = b.position.len();
    if b.effort.is_empty() {
        return Err("no effort: the log has no joint torques τ to identify from".into());
    }
    if b.velocity.len() != n || b.effort.len() != n {
        return Err(format!(
            "{n} positions, {} velocities and {} efforts",
            b.velocity.len(),
            b.effort.len()
        ));
    }
    if !b
        .position
        .iter()
        .chain(&b.velocity)
        .chain(&b.effort)
        .all(|v| v.is_finite())
    {
        return Err("a value is not finite".into());
    }
    Ok(())
}

/// Reads the samples of `path` (module docs).
pub fn read_samples(path: &Path) -> anyhow::Result<LogSamples> {
    let mut c = Collect::default();
    let report = read_file(path, &mut c, &ReadOptions::default())
        .or_else(|e| bad_input(format!("{}: {e}", path.display())))?;
    if let Some(e) = c.error {
        return bad_input(format!("{}: {e}", path.display()));
    }
    if c.rows.is_empty() {
        let why = if c.channel.is_none() {
            format!("no {TOPIC_JOINT_STATES} channel")
        } else {
            format!("no {TOPIC_JOINT_STATES} message")
        };
        let note = report.note.map(|n| format!(" ({n})")).unwrap_or_default();
        return bad_input(format!("{}: {why}{note}", path.display()));
    }
    let period_ns = match c.period_ns {
        Some(p) if p > 0 => p,
        _ => {
            // the smallest positive step between consecutive messages
            let step = c
                .rows
                .windows(2)
                .map(|w| w[1].0.saturating_sub(w[0].0))
                .filter(|d| *d > 0)
                .min();
            match step {
                Some(s) => s,
                None => {
                    return bad_input(format!("{}: cannot tell the plant period", path.display()));
                }
            }
        }
    };
    let n = c.rows[0].1.len();
    if let Some(r) = c.rows.iter().find(|r| r.1.len() != n) {
        return bad_input(format!(
            "{}: joint count changes from {n} to {} at log time {} ns",
            path.display(),
            r.1.len(),
            r.0
        ));
    }
    let mut segments = Vec::new();
    let mut start = 0;
    for k in 1..=c.rows.len() {
        if k == c.rows.len() || c.rows[k].0 != c.rows[k - 1].0 + period_ns {
            let seg = &c.rows[start..k];
            let mat =
                |f: fn(&Row) -> &Vec<f64>| DMatrix::from_fn(seg.len(), n, |i, j| f(&seg[i])[j]);
            // The effort of state k+1 is the torque held over [t_k, t_k+1]
            // (docs/LOGGING.md: the applied τ that led to the state).
            let tau = DMatrix::from_fn(seg.len().saturating_sub(1), n, |i, j| seg[i + 1].3[j]);
            segments.push((mat(|r| &r.1), mat(|r| &r.2), tau));
            start = k;
        }
    }
    Ok(LogSamples {
        period: period_ns as f64 * 1e-9,
        ticks: c.rows.len(),
        segments,
        robot_file: c.robot_file,
        plant_friction: c.plant_friction.unwrap_or(PlantFriction::default().enabled),
    })
}

/// An identified payload in its frame.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Payload {
    pub frame: String,
    pub mass: f64,
    pub com: [f64; 3],
    /// About the payload's COM, frame axes.
    pub inertia: [[f64; 3]; 3],
    /// Why these parameters are not physically consistent (empty when
    /// they are; [`crate::model::params::check_consistency`]).
    pub inconsistencies: Vec<String>,
}

/// The load of the body carrying `frame`: `π̂ − π_link`, moved from the
/// body's frame into `frame`.
pub fn payload_of(model: &Model, frame: usize, estimate: &[f64]) -> Option<Payload> {
    let f = &model.frames[frame];
    let body = f.parent?;
    let link = model.bodies[body].to_parameters();
    let load: [f64; PARAMS_PER_BODY] = std::array::from_fn(|k| estimate[k] - link[k]);
    let inconsistencies = check_consistency(&load, 1e-9)
        .iter()
        .map(ToString::to_string)
        .collect();
    let in_body = Body::from_parameters(&load)?;
    let b = in_body.transformed(&f.placement.inverse());
    let i: Matrix3<f64> = b.inertia_com;
    Some(Payload {
        frame: f.name.clone(),
        mass: b.mass,
        com: [b.com.x, b.com.y, b.com.z],
        inertia: std::array::from_fn(|r| std::array::from_fn(|c| i[(r, c)])),
        inconsistencies,
    })
}

/// Identifies from `samples` on `model`; `bodies` the estimated ones.
pub fn identify(
    model: &Model,
    samples: &LogSamples,
    bodies: &[usize],
    half_window: usize,
    tolerance: f64,
) -> Result<IdentifiedParameters, IdentificationError> {
    let mut id = Identification::new(model, bodies);
    let n = model.dof();
    let shape = PlantFriction::default();
    for (q, qd, tau) in &samples.segments {
        let mut tau = tau.clone();
        if samples.plant_friction {
            for r in 0..tau.nrows() {
                for (j, joint) in model.joints.iter().enumerate().take(n) {
                    tau[(r, j)] -= joint_friction(
                        &joint.friction,
                        qd[(r, j)],
                        shape.smoothing,
                        shape.stribeck_velocity,
                    );
                }
            }
        }
        if q.nrows() >= 2 * half_window {
            id.add_log(samples.period, half_window, q, qd, &tau);
        }
    }
    id.solve(tolerance)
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
    let samples = read_samples(&args.log)?;
    let model_path = match (&args.model, &samples.robot_file) {
        (Some(p), _) => p.clone(),
        (None, Some(p)) => PathBuf::from(p),
        (None, None) => {
            return bad_input(format!(
                "{}: the log names no robot file; give --model",
                args.log.display()
            ));
        }
    };
    let model = load_model_arg(&model_path)?;
    let n = samples.segments[0].0.ncols();
    if n != model.dof() {
        return bad_input(format!(
            "{}: the log has {n} joints, {} has {}",
            args.log.display(),
            model_path.display(),
            model.dof()
        ));
    }
    let (bodies, frame) = match &args.payload_of {
        None => ((0..n).collect::<Vec<_>>(), None),
        Some(name) => {
            let Some(f) = model.frame_index(name) else {
                let known: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).collect();
                return bad_input(format!(
                    "--payload-of {name}: no such frame in {}; frames: {}",
                    model_path.display(),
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
    let r = identify(&model, &samples, &bodies, args.half_window, args.tolerance)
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
            "model": model_path.display().to_string(),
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
            "friction_subtracted": samples.plant_friction,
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
        if samples.plant_friction {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_without_effort_is_refused_with_its_reason() {
        let b = JointStateBuf {
            position: vec![0.0, 1.0],
            velocity: vec![0.0, 0.0],
            ..JointStateBuf::default()
        };
        let e = check_joint_state(&b).unwrap_err();
        assert!(e.contains("no joint torques"), "{e}");
        let b = JointStateBuf {
            effort: vec![1.0],
            ..b
        };
        assert!(check_joint_state(&b).unwrap_err().contains("1 efforts"));
    }
}
