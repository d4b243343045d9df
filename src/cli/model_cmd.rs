//! `torqueloop model PATH [--json]`: a summary of a robot file.
//!
//! The text form is for people (aligned tables); `--json` prints the same
//! [`ModelSummary`] as one JSON document with full-precision numbers.
//! Unbounded limits print as `inf` in text and as `null` in JSON.

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Args;
use serde::Serialize;

use super::load_model_arg;
use crate::model::{JointKind, Model};

/// Arguments of `torqueloop model`.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Robot file: a .urdf or a robot .toml.
    pub path: PathBuf,
    /// Print a machine-readable JSON document instead of the text summary.
    #[arg(long)]
    pub json: bool,
}

/// Loads the model and prints its summary to stdout.
pub fn run(args: &ModelArgs) -> anyhow::Result<()> {
    let model = load_model_arg(&args.path)?;
    let summary = ModelSummary::new(&model, &args.path);
    let mut out = std::io::stdout().lock();
    let text = if args.json {
        serde_json::to_string_pretty(&summary)? + "\n"
    } else {
        summary.to_text()
    };
    out.write_all(text.as_bytes())?;
    out.flush()?;
    Ok(())
}

/// Everything `model` reports about a robot.
#[derive(Clone, Debug, Serialize)]
pub struct ModelSummary {
    pub name: String,
    /// The file it was loaded from, as given on the command line.
    pub source: String,
    pub dof: usize,
    /// Sum of the body masses [kg].
    pub total_mass: f64,
    /// World gravity [m/s²].
    pub gravity: [f64; 3],
    /// Name of the end-effector frame.
    pub ee_frame: String,
    pub joints: Vec<JointSummary>,
    pub frames: Vec<FrameSummary>,
}

/// One moving joint.
#[derive(Clone, Debug, Serialize)]
pub struct JointSummary {
    pub index: usize,
    pub name: String,
    /// `revolute` or `prismatic`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Parent joint name; `None` (JSON `null`) for the world.
    pub parent: Option<String>,
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    pub limits: LimitsSummary,
    pub friction: FrictionSummary,
}

/// Joint limits; `None` means unbounded (JSON has no infinity).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LimitsSummary {
    pub lower: Option<f64>,
    pub upper: Option<f64>,
    pub velocity: Option<f64>,
    pub effort: Option<f64>,
}

/// Friction coefficients of the joint.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FrictionSummary {
    pub viscous: f64,
    pub coulomb: f64,
    #[serde(rename = "static")]
    pub static_coulomb: f64,
}

/// One named frame.
#[derive(Clone, Debug, Serialize)]
pub struct FrameSummary {
    pub name: String,
    /// Joint whose body carries the frame; `None` (JSON `null`) for the world.
    pub parent: Option<String>,
    /// True for the end-effector frame.
    pub ee: bool,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl ModelSummary {
    /// Collects the summary of `model`, loaded from `source`.
    pub fn new(model: &Model, source: &Path) -> Self {
        let joint_name = |p: Option<usize>| p.map(|k| model.joints[k].name.clone());
        let joints = model
            .joints
            .iter()
            .enumerate()
            .map(|(index, j)| JointSummary {
                index,
                name: j.name.clone(),
                kind: match j.kind {
                    JointKind::Revolute => "revolute",
                    JointKind::Prismatic => "prismatic",
                },
                parent: joint_name(j.parent),
                axis: j.axis.into(),
                limits: LimitsSummary {
                    lower: finite(j.limits.lower),
                    upper: finite(j.limits.upper),
                    velocity: finite(j.limits.velocity),
                    effort: finite(j.limits.effort),
                },
                friction: FrictionSummary {
                    viscous: j.friction.viscous,
                    coulomb: j.friction.coulomb,
                    static_coulomb: j.friction.static_coulomb,
                },
            })
            .collect();
        let frames = model
            .frames
            .iter()
            .enumerate()
            .map(|(k, f)| FrameSummary {
                name: f.name.clone(),
                parent: joint_name(f.parent),
                ee: k == model.ee_frame,
            })
            .collect();
        Self {
            name: model.name.clone(),
            source: source.display().to_string(),
            dof: model.dof(),
            total_mass: model.total_mass(),
            gravity: model.gravity.into(),
            ee_frame: model.frames[model.ee_frame].name.clone(),
            joints,
            frames,
        }
    }

    /// The human-readable summary (ends with a newline).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let g = self.gravity.map(num);
        s += &format!("robot:        {}\n", self.name);
        s += &format!("source:       {}\n", self.source);
        s += &format!("DOF:          {}\n", self.dof);
        s += &format!("total mass:   {} kg\n", num(self.total_mass));
        s += &format!("gravity:      ({}, {}, {}) m/s²\n", g[0], g[1], g[2]);
        s += &format!("ee frame:     {}\n", self.ee_frame);

        s += "\njoints (limits and friction in rad, rad/s, N·m for revolute; m, m/s, N for prismatic):\n";
        let mut rows = vec![
            [
                "#", "name", "type", "parent", "lower", "upper", "velocity", "effort", "viscous",
                "coulomb", "static",
            ]
            .map(String::from)
            .to_vec(),
        ];
        let lim = |x: Option<f64>, neg: bool| match x {
            Some(v) => num(v),
            None if neg => "-inf".into(),
            None => "inf".into(),
        };
        for j in &self.joints {
            rows.push(vec![
                j.index.to_string(),
                j.name.clone(),
                j.kind.to_string(),
                j.parent.clone().unwrap_or_else(|| "world".into()),
                lim(j.limits.lower, true),
                lim(j.limits.upper, false),
                lim(j.limits.velocity, false),
                lim(j.limits.effort, false),
                num(j.friction.viscous),
                num(j.friction.coulomb),
                num(j.friction.static_coulomb),
            ]);
        }
        s += &table(
            &rows,
            &[
                true, false, false, false, true, true, true, true, true, true, true,
            ],
        );

        s += "\nframes:\n";
        let mut rows = vec![["name", "parent joint", ""].map(String::from).to_vec()];
        for f in &self.frames {
            rows.push(vec![
                f.name.clone(),
                f.parent.clone().unwrap_or_else(|| "world".into()),
                if f.ee { "(ee)".into() } else { String::new() },
            ]);
        }
        s += &table(&rows, &[false, false, false]);
        s
    }
}

/// A number for people: up to 6 decimals, trailing zeros dropped.
fn num(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    if x.abs() < 1e-4 || x.abs() >= 1e9 {
        return format!("{x:.4e}");
    }
    let s = format!("{x:.6}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Rows as aligned columns, two spaces apart and indented by two;
/// `right[c]` right-aligns column `c`.
fn table(rows: &[Vec<String>], right: &[bool]) -> String {
    let ncol = rows.iter().map(Vec::len).max().unwrap_or(0);
    let width: Vec<usize> = (0..ncol)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut s = String::new();
    for r in rows {
        let mut line = String::from(" ");
        for (c, cell) in r.iter().enumerate() {
            line.push(' ');
            if right.get(c).copied().unwrap_or(false) {
                line += &format!("{cell:>w$} ", w = width[c]);
            } else {
                line += &format!("{cell:<w$} ", w = width[c]);
            }
        }
        s += line.trim_end();
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_for_people() {
        assert_eq!(num(87.0), "87");
        assert_eq!(num(-2.8973), "-2.8973");
        assert_eq!(num(0.1 + 0.2), "0.3");
        assert_eq!(num(1.5e-7), "1.5000e-7");
    }

    #[test]
    fn table_aligns_columns() {
        let rows = vec![
            vec!["a".to_string(), "1".into()],
            vec!["long".into(), "22".into()],
        ];
        assert_eq!(table(&rows, &[false, true]), "  a      1\n  long  22\n");
    }
}
