//! `sweep report`: reads a study directory (the manifest and every case's
//! files) into the merged [`Table`], writes `table.csv` and `table.jsonl`
//! next to the manifest, the figures into `plots/`, and says what a person
//! looks at first: the counts, the worst cases with the command that
//! re-runs one alone, and with `by` the groups side by side.

use std::fmt::Write as _;
use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde_json::Value as Json;

use super::SweepError;
use super::casedir;
use super::manifest::MANIFEST_FILE;
use super::plots::{self, Group};
use super::table::{CaseRecord, Cell, Table};

/// A read study.
pub struct Study {
    pub dir: PathBuf,
    pub header: Json,
    pub axis_keys: Vec<String>,
    /// Per axis: grid or random, and for grid axes whether it is numeric.
    pub axis_kinds: Vec<String>,
    pub table: Table,
}

fn bad(path: &Path, message: String) -> SweepError {
    SweepError::Invalid {
        path: path.display().to_string(),
        line: None,
        key: "(study directory)".into(),
        message,
    }
}

fn read_json(path: &Path) -> Option<Json> {
    let text = std::fs::read(path).ok()?;
    serde_json::from_slice(&text).ok()
}

/// Reads the study in `dir`.
pub fn read(dir: &Path) -> Result<Study, SweepError> {
    let mpath = dir.join(MANIFEST_FILE);
    let f = std::fs::File::open(&mpath).map_err(|e| {
        bad(
            &mpath,
            format!("cannot read the manifest ({e}): is this a study directory written by `torqueloop sweep run`?"),
        )
    })?;
    let mut lines = std::io::BufReader::new(f).lines();
    let line_err = |k: usize, m: String| bad(&mpath, format!("line {}: {m}", k + 1));
    let header: Json = match lines.next() {
        Some(Ok(l)) => serde_json::from_str(&l).map_err(|e| line_err(0, e.to_string()))?,
        _ => return Err(bad(&mpath, "empty manifest".into())),
    };
    if header.get("manifest").and_then(Json::as_u64)
        != Some(super::manifest::MANIFEST_VERSION as u64)
    {
        return Err(bad(
            &mpath,
            "not a manifest of this version of torqueloop".into(),
        ));
    }
    let axes = header["axes"].as_array().cloned().unwrap_or_default();
    let axis_keys: Vec<String> = axes
        .iter()
        .map(|a| a["key"].as_str().unwrap_or("?").to_string())
        .collect();
    let axis_kinds: Vec<String> = axes
        .iter()
        .map(|a| a["kind"].as_str().unwrap_or("?").to_string())
        .collect();
    let mut records = Vec::new();
    for (k, l) in lines.enumerate() {
        let l = l.map_err(|e| line_err(k + 1, e.to_string()))?;
        let c: Json = serde_json::from_str(&l).map_err(|e| line_err(k + 1, e.to_string()))?;
        let id = c["id"].as_str().unwrap_or_default().to_string();
        if id.is_empty() || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(line_err(k + 1, "a case without a valid id".into()));
        }
        let cdir = casedir::dir(dir, &id);
        let mut r = CaseRecord {
            index: c["index"].as_u64().unwrap_or(k as u64) as usize,
            sample: c["sample"].as_u64(),
            values: c["values"].as_array().cloned().unwrap_or_default(),
            id,
            ..CaseRecord::default()
        };
        match casedir::status(&cdir) {
            casedir::Status::Done => {
                r.summary = read_json(&cdir.join(casedir::SUMMARY));
                r.figures = read_json(&cdir.join(casedir::FIGURES));
            }
            casedir::Status::Failed => {
                let f = read_json(&cdir.join(casedir::FAILED)).unwrap_or(Json::Null);
                r.failed = Some(
                    f["reason"]
                        .as_str()
                        .unwrap_or("(no reason recorded)")
                        .to_string(),
                );
                r.summary = f.get("summary").filter(|s| !s.is_null()).cloned();
            }
            casedir::Status::Pending => {}
        }
        records.push(r);
    }
    let table = Table::build(&axis_keys, records);
    Ok(Study {
        dir: dir.to_path_buf(),
        header,
        axis_keys,
        axis_kinds,
        table,
    })
}

/// Writes `table.csv` and `table.jsonl`.
pub fn write_tables(s: &Study) -> Result<Vec<PathBuf>, SweepError> {
    let mut out = Vec::new();
    for (name, text) in [
        ("table.csv", s.table.csv()),
        ("table.jsonl", s.table.json_lines()),
    ] {
        let p = s.dir.join(name);
        casedir::write_atomic(&p, text.as_bytes())
            .map_err(|e| SweepError::output(&p, "cannot write", e))?;
        out.push(p);
    }
    Ok(out)
}

/// The metric the report ranks and plots by default: the Cartesian RMS
/// error when the study has one, else the largest joint RMS error.
pub fn default_metric(t: &Table) -> String {
    for m in ["cartesian_rms_error_m", "joint_rms_error_max_rad"] {
        if let Some(c) = t.column(m)
            && t.rows.iter().any(|r| r[c].number().is_some())
        {
            return m.to_string();
        }
    }
    "joint_rms_error_max_rad".into()
}

fn cell_text(c: &Cell) -> String {
    match c {
        Cell::Text(s) => s.clone(),
        other => other.csv(),
    }
}

/// The counts, the worst `worst` cases by `metric` (largest first; failed
/// cases first of all) with their re-run commands.
pub fn summary_text(s: &Study, metric: &str, worst: usize) -> Result<String, SweepError> {
    let t = &s.table;
    let col = |n: &str| t.column(n);
    let status = col("status").unwrap_or(2);
    let count = |w: &str| t.rows.iter().filter(|r| cell_text(&r[status]) == w).count();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "sweep {}: {} cases: {} done, {} failed, {} pending",
        s.header["sweep"].as_str().unwrap_or("?"),
        t.rows.len(),
        count("done"),
        count("failed"),
        count("pending")
    );
    let Some(m) = col(metric) else {
        return Err(bad(
            &s.dir,
            format!(
                "no column {metric:?} in the table (columns: {})",
                t.columns.join(", ")
            ),
        ));
    };
    let clock = s.header["clock"].as_str().unwrap_or("lockstep");
    let mut ranked: Vec<&Vec<Cell>> = t
        .rows
        .iter()
        .filter(|r| cell_text(&r[status]) != "pending")
        .collect();
    ranked.sort_by(|a, b| {
        let key = |r: &Vec<Cell>| {
            (
                cell_text(&r[status]) == "failed",
                r[m].number().unwrap_or(f64::INFINITY),
            )
        };
        let (fa, va) = key(a);
        let (fb, vb) = key(b);
        fb.cmp(&fa).then(vb.total_cmp(&va))
    });
    let _ = writeln!(out, "worst {} cases by {metric}:", worst.min(ranked.len()));
    let reason = col("reason").unwrap_or(3);
    for r in ranked.iter().take(worst) {
        let id = cell_text(&r[1]);
        let values: Vec<String> = s
            .axis_keys
            .iter()
            .filter_map(|k| col(k).map(|c| format!("{k} = {}", cell_text(&r[c]))))
            .collect();
        let what = match cell_text(&r[status]).as_str() {
            "failed" => format!("FAILED: {}", cell_text(&r[reason])),
            _ => format!("{metric} = {}", cell_text(&r[m])),
        };
        let _ = writeln!(
            out,
            "  case {} [{id}] {}: {what}",
            cell_text(&r[0]),
            values.join(", ")
        );
        let _ = writeln!(
            out,
            "    re-run: torqueloop run {} --clock {clock} --out {id}.mcap",
            casedir::dir(&s.dir, &id).join(casedir::CONFIG).display()
        );
    }
    Ok(out)
}

/// Statistics of `metric` per value of the column `by`, side by side.
pub fn compare_text(s: &Study, by: &str, metric: &str) -> Result<String, SweepError> {
    let t = &s.table;
    let (Some(b), Some(m)) = (t.column(by), t.column(metric)) else {
        return Err(bad(
            &s.dir,
            format!("--by {by:?} / metric {metric:?}: no such column"),
        ));
    };
    let status = t.column("status").unwrap_or(2);
    let mut groups: Vec<(String, Vec<f64>, usize, usize)> = Vec::new();
    for r in &t.rows {
        let g = cell_text(&r[b]);
        let k = match groups.iter().position(|x| x.0 == g) {
            Some(k) => k,
            None => {
                groups.push((g, Vec::new(), 0, 0));
                groups.len() - 1
            }
        };
        groups[k].2 += 1;
        if cell_text(&r[status]) == "failed" {
            groups[k].3 += 1;
        } else if let Some(v) = r[m].number() {
            groups[k].1.push(v);
        }
    }
    let mut out = String::new();
    let _ = writeln!(out, "{metric} by {by}:");
    let _ = writeln!(
        out,
        "  {:<24} {:>6} {:>6} {:>12} {:>12} {:>12} {:>12}",
        by, "cases", "failed", "mean", "median", "p90", "max"
    );
    for (g, mut v, n, f) in groups {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            v.get(((v.len() as f64 - 1.0) * p).round() as usize)
                .copied()
        };
        let mean = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let f3 = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.4e}"));
        let _ = writeln!(
            out,
            "  {:<24} {:>6} {:>6} {:>12} {:>12} {:>12} {:>12}",
            g,
            n,
            f,
            f3(mean),
            f3(q(0.5)),
            f3(q(0.9)),
            f3(v.last().copied())
        );
    }
    Ok(out)
}

/// The figures: into `<dir>/plots/`. Returns the files written and the
/// figures that could not be drawn (with why).
pub fn write_plots(
    s: &Study,
    metric: &str,
    by: Option<&str>,
) -> Result<(Vec<PathBuf>, Vec<String>), SweepError> {
    let t = &s.table;
    let pdir = s.dir.join("plots");
    std::fs::create_dir_all(&pdir).map_err(|e| SweepError::output(&pdir, "cannot create", e))?;
    let Some(m) = t.column(metric) else {
        return Ok((Vec::new(), vec![format!("no column {metric}")]));
    };
    let status = t.column("status").unwrap_or(2);
    let done: Vec<&Vec<Cell>> = t
        .rows
        .iter()
        .filter(|r| cell_text(&r[status]) == "done")
        .collect();
    let group_of = |r: &Vec<Cell>| {
        by.and_then(|b| t.column(b))
            .map_or(String::new(), |c| cell_text(&r[c]))
    };
    let mut names: Vec<String> = Vec::new();
    for r in &done {
        let g = group_of(r);
        if !names.contains(&g) {
            names.push(g);
        }
    }
    let (mut files, mut skipped) = (Vec::new(), Vec::new());
    let safe = |k: &str| k.replace(['.', '[', ']'], "_");
    let numeric_axes: Vec<(usize, &String, bool)> = s
        .axis_keys
        .iter()
        .enumerate()
        .filter(|(k, key)| {
            Some(key.as_str()) != by && t.column(key).is_some() && {
                let c = t.column(key).unwrap_or(0);
                let _ = k;
                done.iter().any(|r| r[c].number().is_some())
            }
        })
        .map(|(k, key)| (k, key, s.axis_kinds[k] == "grid"))
        .collect();
    let mut push = |r: Result<PathBuf, String>, what: String| match r {
        Ok(p) => files.push(p),
        Err(e) => skipped.push(format!("{what}: {e}")),
    };
    for &(_, key, grid) in &numeric_axes {
        let Some(c) = t.column(key) else { continue };
        let groups: Vec<Group> = names
            .iter()
            .map(|n| Group {
                name: n.clone(),
                points: done
                    .iter()
                    .filter(|r| &group_of(r) == n)
                    .filter_map(|r| Some((r[c].number()?, r[m].number()?)))
                    .collect(),
            })
            .collect();
        let kind = if grid { "vs" } else { "scatter" };
        let p = pdir.join(format!("{}_{kind}_{}.png", safe(metric), safe(key)));
        let title = format!("{metric} against {key}");
        push(
            plots::xy(&p, &title, (key.as_str(), metric), &groups, grid),
            p.display().to_string(),
        );
    }
    let grids: Vec<&String> = numeric_axes.iter().filter(|a| a.2).map(|a| a.1).collect();
    if grids.len() == 2 && by.is_none() {
        let (cx, cy) = (
            t.column(grids[0]).unwrap_or(0),
            t.column(grids[1]).unwrap_or(0),
        );
        let values = |c: usize| {
            let mut v: Vec<f64> = done.iter().filter_map(|r| r[c].number()).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        };
        let (xs, ys) = (values(cx), values(cy));
        let z: Vec<Vec<Option<f64>>> = xs
            .iter()
            .map(|&x| {
                ys.iter()
                    .map(|&y| {
                        let v: Vec<f64> = done
                            .iter()
                            .filter(|r| r[cx].number() == Some(x) && r[cy].number() == Some(y))
                            .filter_map(|r| r[m].number())
                            .collect();
                        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
                    })
                    .collect()
            })
            .collect();
        let label = |v: &[f64]| v.iter().map(|x| format!("{x}")).collect::<Vec<String>>();
        let (lx, ly) = (label(&xs), label(&ys));
        let p = pdir.join(format!("{}_heatmap.png", safe(metric)));
        let title = format!("{metric} over {} × {}", grids[0], grids[1]);
        push(
            plots::heatmap(
                &p,
                &title,
                (grids[0].as_str(), lx.as_slice()),
                (grids[1].as_str(), ly.as_slice()),
                &z,
            ),
            p.display().to_string(),
        );
    }
    if s.axis_kinds.iter().any(|k| k == "random") {
        let groups: Vec<(String, Vec<f64>)> = names
            .iter()
            .map(|n| {
                (
                    n.clone(),
                    done.iter()
                        .filter(|r| &group_of(r) == n)
                        .filter_map(|r| r[m].number())
                        .collect(),
                )
            })
            .collect();
        let p = pdir.join(format!("{}_histogram_cdf.png", safe(metric)));
        push(
            plots::histogram_cdf(&p, &format!("{metric} over the draws"), metric, &groups),
            p.display().to_string(),
        );
    }
    Ok((files, skipped))
}
