//! The merged table of a study: one row per case of the manifest, in case
//! order — so it does not depend on the shards, the jobs or the order in
//! which cases finished — with the case's status (`done`, `failed` with its
//! reason, `pending`), its axis values and its figures.
//!
//! Columns: `index`, `id`, `status`, `reason`, `sample`, one per axis (its
//! key), then the figures: the deterministic keys of `analyze --json`
//! ([`SUMMARY_KEYS`]: tracking, effort, safety, contact; per-joint arrays
//! as `key[j]`), the maximum over the joints of the joint errors
//! (`joint_rms_error_max_rad`, `joint_max_error_max_rad`) and the sweep's
//! own figures (`figures.json`: settling time, overshoot). Timing (the
//! latency percentiles, overruns) is left out: it differs from run to run
//! even in lockstep, and the table must be the same bytes for the same
//! study. A figure column no case has is left out.

use serde_json::Value as Json;

/// The deterministic figures of `analyze --json`, in table order.
pub const SUMMARY_KEYS: &[&str] = &[
    "controller_law",
    "duration_s",
    "ticks",
    "missed_commands",
    "dropped_messages",
    "safe_mode_events",
    "joint_rms_error_rad",
    "joint_max_error_rad",
    "joint_final_error_rad",
    "cartesian_rms_error_m",
    "cartesian_max_error_m",
    "orientation_rms_error_rad",
    "orientation_max_error_rad",
    "effort_rms",
    "effort_max_abs",
    "saturated_fraction",
    "contact_force_mean_n",
    "peak_contact_force_n",
    "contact_losses",
    "time_in_contact_s",
    "penetration_max_m",
    "contact_energy_injected_j",
    "force_rms_error_n",
    "force_max_error_n",
    "force_steady_error_n",
    "tau_ext_estimate_rms_error_nm",
    "tau_ext_estimate_max_error_nm",
];

/// The sweep's own figures (`figures.json`), in table order.
pub const FIGURE_KEYS: &[&str] = &[
    "settling_time_max_s",
    "overshoot_max_pct",
    "settling_time_s",
    "overshoot_pct",
];

/// What the report read of one case.
#[derive(Clone, Debug, Default)]
pub struct CaseRecord {
    pub index: usize,
    pub id: String,
    pub sample: Option<u64>,
    pub values: Vec<Json>,
    /// `summary.json` (done) or the summary inside `failed.json`.
    pub summary: Option<Json>,
    pub figures: Option<Json>,
    /// The failure's reason (`failed.json`).
    pub failed: Option<String>,
}

impl CaseRecord {
    pub fn status(&self) -> &'static str {
        match (&self.failed, &self.summary) {
            (Some(_), _) => "failed",
            (None, Some(_)) => "done",
            (None, None) => "pending",
        }
    }
}

/// A cell.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Empty,
    Int(i64),
    Float(f64),
    Text(String),
}

impl Cell {
    fn of(v: &Json) -> Cell {
        match v {
            Json::Null => Cell::Empty,
            Json::Bool(b) => Cell::Text(b.to_string()),
            Json::Number(n) => match n.as_i64() {
                Some(i) if !n.is_f64() => Cell::Int(i),
                _ => n.as_f64().map_or(Cell::Empty, Cell::Float),
            },
            Json::String(s) => Cell::Text(s.clone()),
            other => Cell::Text(other.to_string()),
        }
    }

    /// The number, if it is one.
    pub fn number(&self) -> Option<f64> {
        match self {
            Cell::Int(i) => Some(*i as f64),
            Cell::Float(f) => Some(*f),
            _ => None,
        }
    }

    /// The CSV text (numbers in their shortest round-trip form).
    pub fn csv(&self) -> String {
        match self {
            Cell::Empty => String::new(),
            Cell::Int(i) => i.to_string(),
            Cell::Float(f) => format!("{f:?}"),
            Cell::Text(s) if s.contains([',', '"', '\n', '\r']) => {
                format!("\"{}\"", s.replace('"', "\"\""))
            }
            Cell::Text(s) => s.clone(),
        }
    }

    /// The JSON value.
    pub fn json(&self) -> Json {
        match self {
            Cell::Empty => Json::Null,
            Cell::Int(i) => Json::from(*i),
            Cell::Float(f) => serde_json::Number::from_f64(*f).map_or(Json::Null, Json::Number),
            Cell::Text(s) => Json::String(s.clone()),
        }
    }
}

/// The merged table.
#[derive(Clone, Debug)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Cell>>,
}

/// The figure columns of `key` in `v`: a number, or an array expanded to
/// `key[j]` (`len` entries).
fn figure_cells(v: Option<&Json>, len: usize) -> Vec<Cell> {
    match v {
        Some(Json::Array(a)) => (0..len)
            .map(|j| a.get(j).map_or(Cell::Empty, Cell::of))
            .collect(),
        Some(x) if len == 0 => vec![Cell::of(x)],
        _ => vec![Cell::Empty; len.max(1)],
    }
}

/// Array length of `key` over the records (`0`: a scalar; `None`: no
/// record has it).
fn shape(
    records: &[CaseRecord],
    key: &str,
    from: fn(&CaseRecord) -> Option<&Json>,
) -> Option<usize> {
    let mut shape = None;
    for r in records {
        match from(r).and_then(|o| o.get(key)) {
            Some(Json::Array(a)) => shape = Some(shape.unwrap_or(0).max(a.len())),
            Some(Json::Null) | None => {}
            Some(_) => shape = Some(shape.unwrap_or(0)),
        }
    }
    shape
}

fn summary_of(r: &CaseRecord) -> Option<&Json> {
    r.summary.as_ref()
}

fn figures_of(r: &CaseRecord) -> Option<&Json> {
    r.figures.as_ref()
}

fn max_of(v: Option<&Json>) -> Cell {
    match v {
        Some(Json::Array(a)) if !a.is_empty() => a
            .iter()
            .map(|x| x.as_f64())
            .try_fold(f64::NEG_INFINITY, |m, x| x.map(|x| m.max(x)))
            .map_or(Cell::Empty, Cell::Float),
        _ => Cell::Empty,
    }
}

impl Table {
    /// The table of `records` (sorted by case index here) for the axes
    /// `axis_keys`.
    pub fn build(axis_keys: &[String], mut records: Vec<CaseRecord>) -> Table {
        records.sort_by_key(|r| r.index);
        let summary: fn(&CaseRecord) -> Option<&Json> = summary_of;
        let figures: fn(&CaseRecord) -> Option<&Json> = figures_of;
        let mut columns: Vec<String> = ["index", "id", "status", "reason", "sample"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        columns.extend(axis_keys.iter().cloned());
        let mut plan: Vec<(bool, &str, usize)> = Vec::new(); // (from summary, key, len)
        for (from_summary, keys) in [(true, SUMMARY_KEYS), (false, FIGURE_KEYS)] {
            for &k in keys {
                let s = if from_summary {
                    shape(&records, k, summary)
                } else {
                    shape(&records, k, figures)
                };
                let Some(len) = s else { continue };
                if len == 0 {
                    columns.push(k.to_string());
                } else {
                    columns.extend((0..len).map(|j| format!("{k}[{j}]")));
                }
                plan.push((from_summary, k, len));
                if from_summary && k == "joint_max_error_rad" {
                    columns.push("joint_rms_error_max_rad".into());
                    columns.push("joint_max_error_max_rad".into());
                }
            }
        }
        let rows = records
            .iter()
            .map(|r| {
                let mut row = vec![
                    Cell::Int(r.index as i64),
                    Cell::Text(r.id.clone()),
                    Cell::Text(r.status().into()),
                    r.failed.clone().map_or(Cell::Empty, Cell::Text),
                    r.sample.map_or(Cell::Empty, |s| Cell::Int(s as i64)),
                ];
                row.extend(
                    (0..axis_keys.len()).map(|k| r.values.get(k).map_or(Cell::Empty, Cell::of)),
                );
                for &(from_summary, k, len) in &plan {
                    let src = if from_summary { summary(r) } else { figures(r) };
                    row.extend(figure_cells(src.and_then(|o| o.get(k)), len));
                    if from_summary && k == "joint_max_error_rad" {
                        let s = summary(r);
                        row.push(max_of(s.and_then(|o| o.get("joint_rms_error_rad"))));
                        row.push(max_of(s.and_then(|o| o.get("joint_max_error_rad"))));
                    }
                }
                row
            })
            .collect();
        Table { columns, rows }
    }

    /// Index of a column.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// The CSV text.
    pub fn csv(&self) -> String {
        let mut out = self
            .columns
            .iter()
            .map(|c| Cell::Text(c.clone()).csv())
            .collect::<Vec<_>>()
            .join(",");
        out.push('\n');
        for row in &self.rows {
            out.push_str(&row.iter().map(Cell::csv).collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        out
    }

    /// JSON lines: one object per row, keys in column order.
    pub fn json_lines(&self) -> String {
        let mut out = String::new();
        for row in &self.rows {
            out.push('{');
            for (k, (c, v)) in self.columns.iter().zip(row).enumerate() {
                if k > 0 {
                    out.push(',');
                }
                out.push_str(&Json::String(c.clone()).to_string());
                out.push(':');
                out.push_str(&v.json().to_string());
            }
            out.push_str("}\n");
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn rec(index: usize, summary: Option<Json>, failed: Option<&str>) -> CaseRecord {
        CaseRecord {
            index,
            id: format!("id{index}"),
            sample: None,
            values: vec![json!(index as f64 * 10.0), json!("law")],
            summary,
            figures: Some(json!({"settling_time_max_s": 0.5})),
            failed: failed.map(str::to_string),
        }
    }

    #[test]
    fn the_table_is_in_case_order_whatever_the_input_order() {
        let s = |e: f64| {
            json!({"ticks": 10, "joint_rms_error_rad": [e, 2.0 * e], "joint_max_error_rad": [e, e],
                               "latency_us": {"x": 1}, "cartesian_rms_error_m": null})
        };
        let recs = vec![
            rec(2, None, None),
            rec(0, Some(s(0.1)), None),
            rec(1, Some(s(0.2)), Some("exit code 3, a, \"b\"")),
        ];
        let mut rev = recs.clone();
        rev.reverse();
        let keys = vec!["controller.kp".to_string(), "controller.law".to_string()];
        let a = Table::build(&keys, recs);
        let b = Table::build(&keys, rev);
        assert_eq!(a.csv(), b.csv());
        assert_eq!(a.json_lines(), b.json_lines());
        let csv = a.csv();
        let mut lines = csv.lines();
        assert_eq!(
            lines.next().unwrap(),
            "index,id,status,reason,sample,controller.kp,controller.law,ticks,joint_rms_error_rad[0],\
             joint_rms_error_rad[1],joint_max_error_rad[0],joint_max_error_rad[1],joint_rms_error_max_rad,\
             joint_max_error_max_rad,settling_time_max_s"
        );
        assert_eq!(
            lines.next().unwrap(),
            "0,id0,done,,,0.0,law,10,0.1,0.2,0.1,0.1,0.2,0.1,0.5"
        );
        assert_eq!(
            lines.next().unwrap(),
            "1,id1,failed,\"exit code 3, a, \"\"b\"\"\",,10.0,law,10,0.2,0.4,0.2,0.2,0.4,0.2,0.5"
        );
        assert_eq!(lines.next().unwrap(), "2,id2,pending,,,20.0,law,,,,,,,,0.5");
        let first: Json = serde_json::from_str(a.json_lines().lines().next().unwrap()).unwrap();
        assert_eq!(first["joint_rms_error_max_rad"], json!(0.2));
        assert_eq!(first["status"], json!("done"));
        assert!(
            a.column("latency_us").is_none(),
            "timing is not in the table"
        );
    }
}
