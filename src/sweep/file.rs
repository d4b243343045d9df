//! The sweep file: raw serde structs (`deny_unknown_fields`) validated
//! into a [`Study`]. Every error names the file, the line and the key.
//!
//! ```toml
//! [sweep]
//! name = "planar2r_gains"          # runs/<name>/; 1–32 letters, digits, '_' or '-'
//! experiment = "../planar2r_pd_gravity.toml"   # the base experiment, relative to this file
//! seed = 1                         # the study seed (random axes); default 0
//! samples = 100                    # Monte Carlo draws: needed with, refused without random axes
//! clock = "lockstep"               # default; "realtime" cases run one at a time
//! duration = 2.0                   # replaces experiment.duration (optional)
//! keep = "log"                     # per case: "log" (MCAP + summary) or "summary"
//!
//! [[axis]]                         # a grid axis: values, linspace or logspace
//! key = "controller.kp"            # any key of the experiment file (dotted;
//! values = [50.0, 100.0, 200.0]    # array elements by index: environment.plane.0.stiffness)
//!
//! [[axis]]
//! key = "controller.kd"
//! linspace = { from = 2.0, to = 20.0, num = 4 }   # logspace: geometric, from, to > 0
//! zip = "gains"                    # axes of one zip group vary together (same length)
//!
//! [[axis]]                         # a random axis: uniform, normal, lognormal or choice
//! key = "plant.payload.mass"
//! uniform = { low = 0.0, high = 3.0 }   # normal = { mean, std }; lognormal = { mu, sigma }
//!                                  # (of ln x); choice = ["a", "b"]
//! ```
//!
//! Grid axes (zip groups counting as one) form a Cartesian product in the
//! order of the file, the last varying fastest; the `samples` Monte Carlo
//! draws are the innermost dimension (see [`super::plan`]).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::{Spanned, Value};

use super::error::SweepError;
use crate::config::ClockMode;
use crate::model::diag;

/// Longest sweep name (the run identity appends a case id and a process id
/// within iceoryx2's 64 characters: [`super::identity`]).
pub const MAX_SWEEP_NAME_LEN: usize = 32;

/// Most cases one study may have.
pub const MAX_CASES: usize = 10_000_000;

/// What each case keeps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Keep {
    /// The MCAP log, the summary and the resolved configuration.
    #[default]
    Log,
    /// The summary and the resolved configuration (the log is deleted
    /// after its analysis).
    Summary,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    sweep: RawSweep,
    #[serde(default)]
    axis: Vec<RawAxis>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSweep {
    name: String,
    experiment: PathBuf,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    samples: Option<usize>,
    #[serde(default)]
    clock: Option<ClockMode>,
    #[serde(default)]
    duration: Option<f64>,
    #[serde(default)]
    keep: Keep,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAxis {
    key: Spanned<String>,
    values: Option<Vec<Value>>,
    linspace: Option<RawRange>,
    logspace: Option<RawRange>,
    uniform: Option<RawUniform>,
    normal: Option<RawNormal>,
    lognormal: Option<RawLogNormal>,
    choice: Option<Vec<Value>>,
    zip: Option<String>,
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRange {
    from: f64,
    to: f64,
    num: usize,
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUniform {
    low: f64,
    high: f64,
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNormal {
    mean: f64,
    std: f64,
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLogNormal {
    mu: f64,
    sigma: f64,
}

/// A random axis's distribution.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Distribution {
    Uniform { low: f64, high: f64 },
    Normal { mean: f64, std: f64 },
    LogNormal { mu: f64, sigma: f64 },
    Choice(Vec<Value>),
}

/// What an axis varies over.
#[derive(Clone, Debug, PartialEq)]
pub enum AxisKind {
    /// The values of a grid axis, in order.
    Grid(Vec<Value>),
    /// A random axis: one draw per Monte Carlo sample.
    Random(Distribution),
}

/// One axis of the study.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// The dotted experiment key, as written.
    pub key: String,
    /// Its segments (`environment.plane.0.stiffness` → 4 segments).
    pub segments: Vec<String>,
    /// The line of its `key` in the sweep file.
    pub line: Option<usize>,
    pub kind: AxisKind,
    pub zip: Option<String>,
}

impl Axis {
    pub fn is_random(&self) -> bool {
        matches!(self.kind, AxisKind::Random(_))
    }
}

/// A validated sweep file.
#[derive(Clone, Debug)]
pub struct Study {
    /// The sweep file (for messages).
    pub path: PathBuf,
    pub text: String,
    pub name: String,
    /// The base experiment file (resolved against the sweep file's directory).
    pub experiment: PathBuf,
    pub seed: u64,
    /// Monte Carlo draws (with random axes).
    pub samples: Option<usize>,
    pub clock: ClockMode,
    pub duration: Option<f64>,
    pub keep: Keep,
    pub axes: Vec<Axis>,
}

impl Study {
    /// Reads and validates a sweep file.
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        let text = crate::model::read_text(path).map_err(|source| SweepError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_str(&text, path)
    }

    /// Validates sweep-file text; `path` names it and relative paths in it
    /// resolve against its directory.
    pub fn from_str(text: &str, path: &Path) -> Result<Self, SweepError> {
        let shown = path.display().to_string();
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let d = diag::error_location(text, &e, &[]);
            SweepError::Invalid {
                path: shown.clone(),
                line: d.line,
                key: d.key,
                message: d.message,
            }
        })?;
        let at = |keys: &[&str], line: Option<usize>, message: String| SweepError::Invalid {
            path: shown.clone(),
            line: line.or_else(|| diag::key_line(text, keys)),
            key: keys.join("."),
            message,
        };
        let s = raw.sweep;
        let name_ok = !s.name.is_empty()
            && s.name.len() <= MAX_SWEEP_NAME_LEN
            && s.name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !name_ok {
            return Err(at(
                &["sweep", "name"],
                None,
                format!(
                    "{:?} must be 1 to {MAX_SWEEP_NAME_LEN} ASCII letters, digits, '_' or '-'",
                    s.name
                ),
            ));
        }
        if let Some(d) = s.duration
            && !(d.is_finite() && d > 0.0)
        {
            return Err(at(
                &["sweep", "duration"],
                None,
                format!("must be a positive number of seconds, not {d}"),
            ));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let experiment = base.join(&s.experiment);
        let mut axes = Vec::with_capacity(raw.axis.len());
        for (i, a) in raw.axis.into_iter().enumerate() {
            let line = Some(diag::line_at(text, a.key.span().start));
            let key = a.key.get_ref().clone();
            let here = |m: String| at(&["axis", "key"], line, format!("axis {i} ({key}): {m}"));
            let axis = validate_axis(key.clone(), line, a).map_err(here)?;
            if axes.iter().any(|b: &Axis| b.key == axis.key) {
                return Err(at(
                    &["axis", "key"],
                    line,
                    format!("{}: a second axis over the same key", axis.key),
                ));
            }
            axes.push(axis);
        }
        let random = axes.iter().any(Axis::is_random);
        match (random, s.samples) {
            (true, None) => {
                return Err(at(
                    &["sweep"],
                    None,
                    "random axes need `samples = N` (the number of Monte Carlo draws)".into(),
                ));
            }
            (false, Some(_)) => {
                return Err(at(
                    &["sweep", "samples"],
                    None,
                    "`samples` is the number of draws of the random axes, and there is none".into(),
                ));
            }
            (_, Some(0)) => {
                return Err(at(&["sweep", "samples"], None, "must be ≥ 1".into()));
            }
            _ => {}
        }
        check_zip_groups(&axes).map_err(|(line, m)| at(&["axis", "zip"], line, m))?;
        let study = Study {
            path: path.to_path_buf(),
            text: text.to_string(),
            name: s.name,
            experiment,
            seed: s.seed,
            samples: s.samples,
            clock: s.clock.unwrap_or(ClockMode::Lockstep),
            duration: s.duration,
            keep: s.keep,
            axes,
        };
        if study.case_count().is_none() {
            return Err(at(
                &["axis"],
                None,
                format!("the study has more than {MAX_CASES} cases"),
            ));
        }
        Ok(study)
    }

    /// The grid's dimensions: per dimension the indices of its axes (a zip
    /// group is one dimension, at its first member's place).
    pub fn dimensions(&self) -> Vec<Vec<usize>> {
        let mut dims: Vec<(Option<&str>, Vec<usize>)> = Vec::new();
        for (i, a) in self.axes.iter().enumerate() {
            if a.is_random() {
                continue;
            }
            match a
                .zip
                .as_deref()
                .and_then(|z| dims.iter_mut().find(|(g, _)| *g == Some(z)))
            {
                Some((_, members)) => members.push(i),
                None => dims.push((a.zip.as_deref(), vec![i])),
            }
        }
        dims.into_iter().map(|(_, m)| m).collect()
    }

    /// Length of a grid axis (0 for a random one).
    pub fn grid_len(&self, axis: usize) -> usize {
        match &self.axes[axis].kind {
            AxisKind::Grid(v) => v.len(),
            AxisKind::Random(_) => 0,
        }
    }

    /// The number of cases (`None`: more than [`MAX_CASES`]).
    pub fn case_count(&self) -> Option<usize> {
        let mut n = self.samples.unwrap_or(1);
        for d in self.dimensions() {
            n = n.checked_mul(self.grid_len(d[0]))?;
        }
        (n <= MAX_CASES).then_some(n)
    }
}

/// Keys the study itself owns.
const RESERVED: &[(&str, &str)] = &[
    (
        "experiment.name",
        "the sweep names each case's experiment itself (its run identity)",
    ),
    (
        "experiment.out",
        "each case's log is runs/<sweep>/<case id>/run.mcap",
    ),
    ("experiment.clock", "set [sweep] clock instead"),
];

fn validate_axis(key: String, line: Option<usize>, a: RawAxis) -> Result<Axis, String> {
    let segments: Vec<String> = key.split('.').map(str::to_string).collect();
    if segments
        .iter()
        .any(|s| s.trim().is_empty() || s.trim() != s)
    {
        return Err("the key must be dotted names without spaces, e.g. controller.kp".into());
    }
    if let Some((_, why)) = RESERVED.iter().find(|(k, _)| *k == key) {
        return Err(format!("cannot be an axis: {why}"));
    }
    let finite = |name: &str, v: &[f64]| match v.iter().all(|x| x.is_finite()) {
        true => Ok(()),
        false => Err(format!("{name}: every number must be finite")),
    };
    let mut kinds = Vec::new();
    if let Some(v) = a.values {
        if v.is_empty() {
            return Err("values: must not be empty".into());
        }
        kinds.push(AxisKind::Grid(v));
    }
    for (name, r, geometric) in [
        ("linspace", a.linspace, false),
        ("logspace", a.logspace, true),
    ] {
        let Some(r) = r else { continue };
        finite(name, &[r.from, r.to])?;
        if r.num == 0 {
            return Err(format!("{name}.num: must be ≥ 1"));
        }
        if geometric && !(r.from > 0.0 && r.to > 0.0) {
            return Err(format!("{name}: from and to must be > 0"));
        }
        kinds.push(AxisKind::Grid(spaced(r, geometric)));
    }
    if let Some(u) = a.uniform {
        finite("uniform", &[u.low, u.high])?;
        if u.low >= u.high {
            return Err("uniform: low must be < high".into());
        }
        kinds.push(AxisKind::Random(Distribution::Uniform {
            low: u.low,
            high: u.high,
        }));
    }
    if let Some(n) = a.normal {
        finite("normal", &[n.mean, n.std])?;
        if n.std < 0.0 {
            return Err("normal.std: must be ≥ 0".into());
        }
        kinds.push(AxisKind::Random(Distribution::Normal {
            mean: n.mean,
            std: n.std,
        }));
    }
    if let Some(n) = a.lognormal {
        finite("lognormal", &[n.mu, n.sigma])?;
        if n.sigma < 0.0 {
            return Err("lognormal.sigma: must be ≥ 0".into());
        }
        kinds.push(AxisKind::Random(Distribution::LogNormal {
            mu: n.mu,
            sigma: n.sigma,
        }));
    }
    if let Some(c) = a.choice {
        if c.is_empty() {
            return Err("choice: must not be empty".into());
        }
        kinds.push(AxisKind::Random(Distribution::Choice(c)));
    }
    if kinds.len() != 1 {
        return Err(format!(
            "needs exactly one of values, linspace, logspace, uniform, normal, lognormal, \
             choice (it has {})",
            kinds.len()
        ));
    }
    let kind = kinds.remove(0);
    if a.zip.is_some() && matches!(kind, AxisKind::Random(_)) {
        return Err("zip: only grid axes can be zipped (random axes are drawn together)".into());
    }
    Ok(Axis {
        key,
        segments,
        line,
        kind,
        zip: a.zip,
    })
}

/// `num` values from `from` to `to` (both included), evenly or
/// geometrically spaced.
fn spaced(r: RawRange, geometric: bool) -> Vec<Value> {
    if r.num == 1 {
        return vec![Value::Float(r.from)];
    }
    let step = |k: usize| k as f64 / (r.num - 1) as f64;
    (0..r.num)
        .map(|k| {
            let t = step(k);
            let v = if k == r.num - 1 {
                r.to
            } else if geometric {
                r.from * (r.to / r.from).powf(t)
            } else {
                r.from + (r.to - r.from) * t
            };
            Value::Float(v)
        })
        .collect()
}

/// The members of a zip group must have the same number of values.
fn check_zip_groups(axes: &[Axis]) -> Result<(), (Option<usize>, String)> {
    for a in axes {
        let (Some(z), AxisKind::Grid(v)) = (&a.zip, &a.kind) else {
            continue;
        };
        if let Some(first) = axes
            .iter()
            .find(|b| b.zip.as_ref() == Some(z) && b.key != a.key)
            && let AxisKind::Grid(w) = &first.kind
            && w.len() != v.len()
        {
            return Err((
                a.line,
                format!(
                    "zip group {z:?}: {} has {} values, {} has {}",
                    a.key,
                    v.len(),
                    first.key,
                    w.len()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"[sweep]
name = "t"
experiment = "base.toml"
seed = 3
samples = 4

[[axis]]
key = "controller.kp"
values = [1.0, 2.0]

[[axis]]
key = "controller.kd"
linspace = { from = 0.0, to = 1.0, num = 3 }

[[axis]]
key = "plant.payload.mass"
uniform = { low = 0.0, high = 2.0 }
"#;

    fn load(text: &str) -> Result<Study, SweepError> {
        Study::from_str(text, Path::new("/d/s.toml"))
    }

    #[test]
    fn the_good_file_loads() {
        let s = load(GOOD).unwrap();
        assert_eq!(s.experiment, Path::new("/d/base.toml"));
        assert_eq!(s.clock, ClockMode::Lockstep);
        assert_eq!(s.keep, Keep::Log);
        assert_eq!(s.axes.len(), 3);
        assert_eq!(s.axes[1].line, Some(12));
        assert_eq!(
            s.axes[1].kind,
            AxisKind::Grid(vec![
                Value::Float(0.0),
                Value::Float(0.5),
                Value::Float(1.0)
            ])
        );
        assert_eq!(s.dimensions(), vec![vec![0], vec![1]]);
        assert_eq!(s.case_count(), Some(2 * 3 * 4));
    }

    #[test]
    fn logspace_and_zip_groups() {
        let text = r#"[sweep]
name = "z"
experiment = "b.toml"
[[axis]]
key = "a.x"
logspace = { from = 1.0, to = 100.0, num = 3 }
zip = "g"
[[axis]]
key = "a.y"
values = [1, 2, 3]
[[axis]]
key = "a.z"
values = ["p", "q", "r"]
zip = "g"
"#;
        let s = load(text).unwrap();
        let AxisKind::Grid(v) = &s.axes[0].kind else {
            panic!()
        };
        assert_eq!(v[0], Value::Float(1.0));
        assert!((v[1].as_float().unwrap() - 10.0).abs() < 1e-12);
        assert_eq!(v[2], Value::Float(100.0));
        assert_eq!(s.dimensions(), vec![vec![0, 2], vec![1]]);
        assert_eq!(s.case_count(), Some(9));
        let bad = text.replace("values = [\"p\", \"q\", \"r\"]", "values = [\"p\"]");
        let e = load(&bad).unwrap_err().to_string();
        assert!(
            e.contains("s.toml:5: axis.zip: zip group \"g\": a.x has 3 values, a.z has 1"),
            "{e}"
        );
    }

    #[test]
    fn bad_files_name_file_line_and_key() {
        // (replace, with, text the message must contain)
        let cases: &[(&str, &str, &str)] = &[
            (
                "name = \"t\"",
                "name = \"a b\"",
                "s.toml:2: sweep.name: \"a b\" must be",
            ),
            (
                "seed = 3",
                "seed = 3\nspeed = 1",
                "s.toml:5: sweep.speed: unknown field",
            ),
            ("seed = 3", "seed = -1", "s.toml:4: sweep.seed"),
            (
                "samples = 4",
                "samples = 0",
                "s.toml:5: sweep.samples: must be ≥ 1",
            ),
            (
                "samples = 4\n",
                "",
                "s.toml:1: sweep: random axes need `samples",
            ),
            (
                "values = [1.0, 2.0]",
                "values = []",
                "s.toml:8: axis.key: axis 0 (controller.kp): values: must not be empty",
            ),
            (
                "values = [1.0, 2.0]",
                "values = [1.0]\nuniform = { low = 0.0, high = 1.0 }",
                "needs exactly one of",
            ),
            (
                "num = 3",
                "num = 0",
                "s.toml:12: axis.key: axis 1 (controller.kd): linspace.num: must be ≥ 1",
            ),
            ("num = 3", "num = 3, step = 2", "unknown field `step`"),
            (
                "low = 0.0, high = 2.0",
                "low = 2.0, high = 2.0",
                "s.toml:16: axis.key: axis 2 (plant.payload.mass): uniform: low must be < high",
            ),
            (
                "key = \"controller.kd\"",
                "key = \"controller.kp\"",
                "s.toml:12: axis.key: controller.kp: a second axis",
            ),
            (
                "key = \"controller.kd\"",
                "key = \"experiment.name\"",
                "cannot be an axis",
            ),
            (
                "key = \"controller.kd\"",
                "key = \"controller..kd\"",
                "dotted names",
            ),
            (
                "seed = 3",
                "seed = 3\nduration = -1.0",
                "s.toml:5: sweep.duration: must be a positive",
            ),
            (
                "seed = 3",
                "seed = 3\nkeep = \"all\"",
                "s.toml:5: sweep.keep: unknown variant `all`",
            ),
        ];
        for (from, to, want) in cases {
            assert!(GOOD.contains(from), "{from}");
            let e = load(&GOOD.replacen(from, to, 1))
                .err()
                .unwrap_or_else(|| panic!("accepted: {to}"))
                .to_string();
            assert!(e.contains(want), "{to:?}: {e:?} lacks {want:?}");
        }
        let grid_only = GOOD.replace("uniform = { low = 0.0, high = 2.0 }", "values = [1.0]");
        let e = load(&grid_only).unwrap_err().to_string();
        assert!(
            e.contains("s.toml:5: sweep.samples: `samples` is the number of draws"),
            "{e}"
        );
    }
}
