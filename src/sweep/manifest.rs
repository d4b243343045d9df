//! The manifest: `runs/<sweep>/manifest.jsonl`, one JSON object per line —
//! first the study (name, files, seed, axes, the algorithms of seeds and
//! ids, the number of cases), then one line per case (`index`, `id`,
//! `seed`, `sample`, `values` in the axes' order). Written by every shard
//! (the same bytes), streamed: no per-case state is kept to write it.

use std::io::Write;

use serde_json::{Value as Json, json};

use super::file::{AxisKind, Distribution};
use super::plan::{Case, Plan};
use super::{overrides, rng};

/// The manifest format's version.
pub const MANIFEST_VERSION: u32 = 1;

/// File name of the manifest in the study's directory.
pub const MANIFEST_FILE: &str = "manifest.jsonl";

/// The study line.
pub fn header(plan: &Plan) -> Json {
    let s = &plan.study;
    let axes: Vec<Json> = s
        .axes
        .iter()
        .map(|a| match &a.kind {
            AxisKind::Grid(v) => json!({"key": a.key, "kind": "grid", "values": v, "zip": a.zip}),
            AxisKind::Random(d) => json!({
                "key": a.key,
                "kind": "random",
                "distribution": match d {
                    Distribution::Uniform { low, high } => json!({"uniform": {"low": low, "high": high}}),
                    Distribution::Normal { mean, std } => json!({"normal": {"mean": mean, "std": std}}),
                    Distribution::LogNormal { mu, sigma } => json!({"lognormal": {"mu": mu, "sigma": sigma}}),
                    Distribution::Choice(c) => json!({"choice": c}),
                },
            }),
        })
        .collect();
    json!({
        "manifest": MANIFEST_VERSION,
        "sweep": s.name,
        "sweep_file": std::path::absolute(&s.path).unwrap_or_else(|_| s.path.clone()),
        "experiment": std::path::absolute(&s.experiment).unwrap_or_else(|_| s.experiment.clone()),
        "seed": s.seed,
        "samples": s.samples,
        "clock": s.clock,
        "keep": s.keep,
        "rng": rng::ALGORITHM,
        "case_id": overrides::CASE_ID_VERSION,
        "cases": plan.len(),
        "axes": axes,
    })
}

/// A case line.
pub fn case_line(case: &Case) -> Json {
    json!({
        "index": case.index,
        "id": case.id,
        "seed": case.seed,
        "sample": case.sample,
        "values": case.values,
    })
}

/// Writes the whole manifest to `out`.
pub fn write(plan: &Plan, out: &mut dyn Write) -> Result<(), super::SweepError> {
    let io = |e: std::io::Error| super::SweepError::Output {
        path: MANIFEST_FILE.into(),
        message: format!("cannot write the manifest: {e}"),
        source: Some(e),
    };
    writeln!(out, "{}", header(plan)).map_err(io)?;
    for i in 0..plan.len() {
        writeln!(out, "{}", case_line(&plan.case(i)?)).map_err(io)?;
    }
    Ok(())
}
