//! The manifest's cases: the Cartesian product of the grid axes and the
//! Monte Carlo draws, each with its seed, its values, its resolved
//! configuration and its id; and the up-front check of every case with the
//! experiment's own loader.
//!
//! **Case order.** Case `c` is grid point `c / S`, draw `c % S` (`S` =
//! `samples`, 1 without random axes): the draws are the innermost
//! dimension, and the grid is row-major over its dimensions in the file's
//! order (the last axis, or zip group, varies fastest).
//!
//! **Seeds.** The seed of a case is [`rng::derive`]`(study seed, draw)`:
//! it depends on the draw's index only, so the cases of one draw at
//! different grid points (two laws, two gains) see the same random values —
//! common random numbers, a paired comparison. Every case is computed
//! from its own index alone (no stream is replayed): the same on any
//! machine, in any order, in any shard.
//!
//! Nothing here keeps per-case state: [`Plan::case`] computes a case from
//! its index.

use std::path::{Path, PathBuf};

use toml::{Table, Value};

use super::error::SweepError;
use super::file::{AxisKind, Distribution, Study};
use super::overrides;
use super::rng::{self, SplitMix64};
use crate::config::{ClockMode, ConfigError, Experiment, Overrides};
use crate::model::diag;

/// One case of the study.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    pub index: usize,
    /// The Monte Carlo draw (with random axes).
    pub sample: Option<usize>,
    pub seed: u64,
    /// One value per axis, in the axes' order.
    pub values: Vec<Value>,
    pub id: String,
}

/// A study with its base experiment.
#[derive(Clone, Debug)]
pub struct Plan {
    pub study: Study,
    /// The base experiment as a TOML table.
    pub base: Table,
    /// The base experiment's directory, absolute.
    pub base_dir: PathBuf,
    dims: Vec<Vec<usize>>,
    len: usize,
}

impl Plan {
    /// Reads the base experiment of `study`.
    pub fn new(study: Study) -> Result<Self, SweepError> {
        let exp = &study.experiment;
        let text = crate::model::read_text(exp).map_err(|e| SweepError::Invalid {
            path: study.path.display().to_string(),
            line: diag::key_line(&study.text, &["sweep", "experiment"]),
            key: "sweep.experiment".into(),
            message: format!("cannot read {}: {e}", exp.display()),
        })?;
        let base: Table = toml::from_str(&text).map_err(|e| {
            let d = diag::error_location(&text, &e, &[]);
            SweepError::Invalid {
                path: exp.display().to_string(),
                line: d.line,
                key: d.key,
                message: d.message,
            }
        })?;
        let dir = exp.parent().unwrap_or(Path::new("."));
        let base_dir = std::fs::canonicalize(dir)
            .or_else(|_| std::path::absolute(dir))
            .unwrap_or_else(|_| dir.to_path_buf());
        let dims = study.dimensions();
        let len = study.case_count().unwrap_or(0);
        Ok(Self {
            study,
            base,
            base_dir,
            dims,
            len,
        })
    }

    /// Loads the sweep file and its base experiment.
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        Self::new(Study::load(path)?)
    }

    /// Number of cases.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Case `index` (< [`Plan::len`]).
    pub fn case(&self, index: usize) -> Result<Case, SweepError> {
        let s = self.study.samples.unwrap_or(1);
        let (mut grid, draw) = (index / s, index % s);
        let mut pos = vec![0; self.dims.len()];
        for (d, members) in self.dims.iter().enumerate().rev() {
            let n = self.study.grid_len(members[0]);
            pos[d] = grid % n;
            grid /= n;
        }
        let seed = rng::derive(self.study.seed, draw as u64);
        let values: Vec<Value> = self
            .study
            .axes
            .iter()
            .enumerate()
            .map(|(k, a)| match &a.kind {
                AxisKind::Grid(v) => {
                    let d = self.dims.iter().position(|m| m.contains(&k)).unwrap_or(0);
                    v[pos[d]].clone()
                }
                AxisKind::Random(dist) => draw_value(dist, rng::derive(seed, k as u64)),
            })
            .collect();
        let resolved = self.resolved(&values)?;
        let id = overrides::case_id(&resolved, seed);
        Ok(Case {
            index,
            sample: self.study.samples.map(|_| draw),
            seed,
            values,
            id,
        })
    }

    /// The base experiment with the study's clock and duration and the
    /// case's `values`: what the case id is the hash of.
    pub fn resolved(&self, values: &[Value]) -> Result<Table, SweepError> {
        let mut t = self.base.clone();
        let seg = |k: &str| -> Vec<String> { k.split('.').map(str::to_string).collect() };
        let clock = match self.study.clock {
            ClockMode::Lockstep => "lockstep",
            ClockMode::Realtime => "realtime",
        };
        let sweep_err = |key: &str, m: String| SweepError::Invalid {
            path: self.study.path.display().to_string(),
            line: diag::key_line(&self.study.text, &["sweep", key]),
            key: format!("sweep.{key}"),
            message: m,
        };
        overrides::set(
            &mut t,
            &seg("experiment.clock"),
            Value::String(clock.into()),
        )
        .map_err(|m| sweep_err("experiment", m))?;
        if let Some(d) = self.study.duration {
            overrides::set(&mut t, &seg("experiment.duration"), Value::Float(d))
                .map_err(|m| sweep_err("duration", m))?;
        }
        for (a, v) in self.study.axes.iter().zip(values) {
            overrides::set(&mut t, &a.segments, v.clone()).map_err(|m| SweepError::Invalid {
                path: self.study.path.display().to_string(),
                line: a.line,
                key: format!("axis {}", a.key),
                message: m,
            })?;
        }
        Ok(t)
    }

    /// The configuration file a case runs: [`Plan::resolved`] with its
    /// paths absolute, the experiment name `name` (its run identity) and
    /// no `experiment.out` (the sweep passes `--out`).
    pub fn config_text(&self, case: &Case, name: &str) -> Result<String, SweepError> {
        let mut t = self.resolved(&case.values)?;
        overrides::absolutize_paths(&mut t, &self.base_dir);
        if let Some(Value::Table(x)) = t.get_mut("experiment") {
            x.insert("name".into(), Value::String(name.into()));
            x.remove("out");
        }
        toml::to_string(&t).map_err(|e| SweepError::Invalid {
            path: self.study.experiment.display().to_string(),
            line: None,
            key: "(top level)".into(),
            message: format!("cannot write the resolved configuration: {e}"),
        })
    }

    /// `key = value, …` of a case, for messages and the manifest.
    pub fn describe(&self, case: &Case) -> String {
        self.study
            .axes
            .iter()
            .zip(&case.values)
            .map(|(a, v)| format!("{} = {v}", a.key))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Checks one case with the experiment's own loader.
    pub fn check_case(&self, case: &Case) -> Result<(), SweepError> {
        let name =
            super::identity::case_experiment_name(&self.study.name, &case.id, std::process::id());
        let text = self.config_text(case, &name)?;
        let o = Overrides {
            clock: Some(self.study.clock),
            ..Overrides::default()
        };
        match Experiment::from_str(&text, &self.study.experiment, &o) {
            Ok(_) => Ok(()),
            Err(e) => Err(self.refused(case, e)),
        }
    }

    /// The loader's error about a case, at the sweep file's axis that set
    /// the key it names (else at `[sweep] experiment`).
    fn refused(&self, case: &Case, e: ConfigError) -> SweepError {
        let (key, message) = match &e {
            ConfigError::Invalid { key, message, .. } => (normalize_key(key), message.clone()),
            other => (String::new(), other.to_string()),
        };
        let matches = |a: &str| {
            key == a || key.starts_with(&format!("{a}.")) || a.starts_with(&format!("{key}."))
        };
        let axis = self
            .study
            .axes
            .iter()
            .filter(|a| matches(&a.key))
            .max_by_key(|a| a.key.len());
        let (line, at) = match axis {
            Some(a) => (a.line, format!("axis {}", a.key)),
            None if key == "experiment.duration" && self.study.duration.is_some() => (
                diag::key_line(&self.study.text, &["sweep", "duration"]),
                "sweep.duration".into(),
            ),
            None => (
                diag::key_line(&self.study.text, &["sweep", "experiment"]),
                "sweep.experiment".into(),
            ),
        };
        SweepError::CaseRefused(Box::new(super::error::CaseRefused {
            path: self.study.path.display().to_string(),
            line,
            key: at,
            case: case.index,
            overrides: self.describe(case),
            reason: if key.is_empty() {
                message
            } else {
                format!("{key}: {message}")
            },
            source: e,
        }))
    }

    /// Checks every case before any runs, on `threads` threads; the error
    /// of the lowest failing case index.
    pub fn check_all(&self, threads: usize) -> Result<(), SweepError> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let threads = threads.clamp(1, self.len.max(1));
        let first_bad = AtomicUsize::new(usize::MAX);
        let errors: Vec<Option<(usize, SweepError)>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    let first_bad = &first_bad;
                    s.spawn(move || {
                        let mut i = t;
                        while i < self.len && i < first_bad.load(Ordering::Relaxed) {
                            if let Err(e) = self.case(i).and_then(|c| self.check_case(&c)) {
                                first_bad.fetch_min(i, Ordering::Relaxed);
                                return Some((i, e));
                            }
                            i += threads;
                        }
                        None
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().ok().flatten())
                .collect()
        });
        match errors.into_iter().flatten().min_by_key(|(i, _)| *i) {
            Some((_, e)) => Err(e),
            None => Ok(()),
        }
    }
}

/// `environment.plane[0].stiffness` (the loader's form) →
/// `environment.plane.0.stiffness` (the axis form).
fn normalize_key(k: &str) -> String {
    k.replace('[', ".").replace(']', "")
}

/// One draw of `dist` from the stream seeded with `seed`.
fn draw_value(dist: &Distribution, seed: u64) -> Value {
    let mut r = SplitMix64::new(seed);
    match dist {
        Distribution::Uniform { low, high } => Value::Float(low + (high - low) * r.unit()),
        Distribution::Normal { mean, std } => Value::Float(mean + std * r.standard_normal()),
        Distribution::LogNormal { mu, sigma } => {
            Value::Float(libm::exp(mu + sigma * r.standard_normal()))
        }
        Distribution::Choice(c) => c[r.index(c.len())].clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
    }

    fn plan(axes: &str, head: &str) -> Result<Plan, SweepError> {
        let text = format!(
            "[sweep]\nname = \"t\"\nexperiment = \"../planar2r_pd_gravity.toml\"\n{head}\n{axes}"
        );
        Plan::new(Study::from_str(&text, &repo("configs/sweeps/test.toml"))?)
    }

    const GRID: &str = "[[axis]]\nkey = \"controller.kp\"\nvalues = [50.0, 100.0, 200.0]\n\
                        [[axis]]\nkey = \"controller.kd\"\nvalues = [5.0, 10.0]\n";
    const MC: &str = "[[axis]]\nkey = \"controller.law\"\nvalues = [\"pd_gravity\", \"computed_torque\"]\n\
                      [[axis]]\nkey = \"plant.payload.mass\"\nuniform = { low = 0.0, high = 2.0 }\n\
                      [[axis]]\nkey = \"controller.kp\"\nnormal = { mean = 100.0, std = 10.0 }\n";

    #[test]
    fn the_product_is_row_major_with_the_last_axis_fastest() {
        let p = plan(GRID, "").unwrap();
        assert_eq!(p.len(), 6);
        let v: Vec<(f64, f64)> = (0..6)
            .map(|i| {
                let c = p.case(i).unwrap();
                (
                    c.values[0].as_float().unwrap(),
                    c.values[1].as_float().unwrap(),
                )
            })
            .collect();
        assert_eq!(v[0], (50.0, 5.0));
        assert_eq!(v[1], (50.0, 10.0));
        assert_eq!(v[5], (200.0, 10.0));
        let ids: std::collections::BTreeSet<String> =
            (0..6).map(|i| p.case(i).unwrap().id).collect();
        assert_eq!(ids.len(), 6, "distinct configurations, distinct ids");
        p.check_all(2).unwrap();
    }

    #[test]
    fn plans_are_deterministic_in_any_order_and_draws_are_paired() {
        let p = plan(MC, "seed = 42\nsamples = 5\n").unwrap();
        assert_eq!(p.len(), 10);
        let forward: Vec<Case> = (0..10).map(|i| p.case(i).unwrap()).collect();
        let backward: Vec<Case> = (0..10).rev().map(|i| p.case(i).unwrap()).collect();
        let again = plan(MC, "seed = 42\nsamples = 5\n").unwrap();
        for c in &forward {
            assert_eq!(Some(c), backward.iter().find(|b| b.index == c.index));
            assert_eq!(c, &again.case(c.index).unwrap());
        }
        // draw j of both laws: the same payload and gain
        for j in 0..5 {
            assert_eq!(forward[j].values[1..], forward[5 + j].values[1..]);
            assert_eq!(forward[j].seed, forward[5 + j].seed);
            assert_ne!(forward[j].id, forward[5 + j].id);
        }
        let m = forward[0].values[1].as_float().unwrap();
        assert!((0.0..2.0).contains(&m));
        let other = plan(MC, "seed = 43\nsamples = 5\n").unwrap();
        assert_ne!(other.case(0).unwrap().values[1], forward[0].values[1]);
        // the seed of draw j is the study seed's (j+1)-th SplitMix64 output
        assert_eq!(forward[3].seed, rng::derive(42, 3));
    }

    #[test]
    fn ids_do_not_depend_on_where_the_checkout_is() {
        let p = plan(GRID, "").unwrap();
        let c = p.case(0).unwrap();
        let t = p.resolved(&c.values).unwrap();
        assert_eq!(
            t["experiment"]["robot"].as_str(),
            Some("robots/planar2r.toml")
        );
        let text = p.config_text(&c, "n").unwrap();
        let written: Table = toml::from_str(&text).unwrap();
        assert_eq!(
            written["experiment"]["robot"].as_str().map(PathBuf::from),
            Some(repo("configs/robots/planar2r.toml"))
        );
        assert_eq!(written["experiment"]["name"].as_str(), Some("n"));
        assert_eq!(written["experiment"]["clock"].as_str(), Some("lockstep"));
    }

    #[test]
    fn refused_cases_name_the_sweep_line_and_the_axis() {
        let bad_key = "[[axis]]\nkey = \"controller.kpp\"\nvalues = [1.0]\n";
        let e = plan(bad_key, "")
            .unwrap()
            .check_all(2)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test.toml:6: axis controller.kpp: case 0 (controller.kpp = 1.0)"),
            "{e}"
        );
        assert!(e.contains("unknown field `kpp`"), "{e}");
        let bad_value = "[[axis]]\nkey = \"controller.kp\"\nvalues = [10.0, 20.0, -1.0]\n";
        let e = plan(bad_value, "")
            .unwrap()
            .check_all(2)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test.toml:6: axis controller.kp: case 2 (controller.kp = -1.0)"),
            "{e}"
        );
        let e = plan(GRID, "duration = 1e-12").unwrap().check_all(1);
        assert!(e.is_ok() || e.unwrap_err().to_string().contains("sweep.duration"));
        let bad_index = "[[axis]]\nkey = \"environment.plane.0.stiffness\"\nvalues = [1.0]\n";
        let e = plan(bad_index, "")
            .unwrap()
            .case(0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test.toml:6: axis environment.plane.0.stiffness: "),
            "{e}"
        );
    }
}
