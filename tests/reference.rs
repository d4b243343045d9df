//! The library against the Pinocchio reference data
//! (`tests/data/reference/<robot>.json`, imported from
//! `../shared/reference/cases` by `tools/import_reference.py`).
//!
//! For every shipped robot file (`configs/robots/<robot>.toml`, and for the
//! Puma 560 also its URDF, so that the DH and the URDF loader are both
//! checked) and every public state: RNEA, gravity, Coriolis, CRBA, ABA, the
//! end-effector, frame and joint placements, the world-aligned Jacobian,
//! `J̇ q̇`, and the operational-space inertias; plus the free-fall RK4
//! simulation. Normwise per quantity, `max|x − ref| ≤ tol · max(1,
//! max|ref|)`, with tolerances far below the reference README's `1e-9`
//! (`1e-8` for `Λ`): what the library holds, with a small margin (from
//! `1e-14` for kinematics, RNEA and CRBA to `2e-12` for ABA and `Λ`; the
//! `TOL_*` constants; the test prints the largest errors it sees). Entries
//! marked `valid: false` are skipped.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{DMatrix, Matrix4, Vector3};
use serde::Deserialize;
use torqueloop::dynamics::{
    Data, OpSpaceBlock, ReferenceFrame, aba, coriolis, crba, energy, forward_kinematics,
    frame_classical_acceleration, frame_jacobian, gravity, operational_space_inertia, rnea,
};
use torqueloop::model::Model;
use torqueloop::model::robot_file::load_model;
use torqueloop::sim::{Integrator, IntegratorWorkspace};

mod common;

/// The reference README's normwise tolerance (`1e-8` for `Λ`), which the
/// self-test of the check below uses. The library holds much tighter ones:
const TOL: f64 = 1e-9;
// The tolerances asserted, a small margin above the largest normwise error
// measured over the five models (this test prints them; 2026-12-22, in
// brackets), and what README.md ("Dynamics") claims:
/// Poses, Jacobian, `J̇ q̇`, RNEA, `g`, CRBA `M` (≤ 1.7e-15).
const TOL_KINEMATICS: f64 = 1e-14;
/// `C(q, q̇) q̇` (≤ 1.5e-14).
const TOL_CORIOLIS: f64 = 5e-14;
/// ABA `q̈` (≤ 5.6e-13: the Puma's ill-conditioned `M`).
const TOL_ABA: f64 = 2e-12;
/// The operational-space inertias `Λ` (≤ 3.0e-13; cond up to 1e6).
const TOL_LAMBDA: f64 = 2e-12;
/// The free-fall RK4 simulation's `q`, `q̇` (≤ 5.2e-14).
const TOL_SIMULATION: f64 = 2e-13;
/// Its total energy (≤ 5.1e-15).
const TOL_ENERGY: f64 = 2e-14;

// ---------------------------------------------------------------- fixture

#[derive(Debug, Deserialize)]
struct Fixture {
    robot: String,
    dof: usize,
    gravity: [f64; 3],
    ee_frame: String,
    frames: Vec<String>,
    lambda_linear_rows: Vec<usize>,
    states: Vec<State>,
    simulation: Simulation,
}

type Rows = Vec<Vec<f64>>;

#[derive(Debug, Deserialize)]
struct State {
    id: u64,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    tau: Vec<f64>,
    rnea_tau: Vec<f64>,
    gravity_g: Vec<f64>,
    #[serde(rename = "coriolis_Cqd")]
    coriolis_cqd: Vec<f64>,
    mass_matrix: Rows,
    aba_qdd: Vec<f64>,
    ee_placement: Rows,
    frame_placements: BTreeMap<String, Rows>,
    joint_placements: Vec<Rows>,
    jacobian_lwa: Rows,
    jdot_qd_lwa: Vec<f64>,
    lambda_linear: LambdaRef,
    lambda_full: Option<LambdaRef>,
}

#[derive(Debug, Deserialize)]
struct LambdaRef {
    valid: bool,
    matrix: Option<Rows>,
}

#[derive(Debug, Deserialize)]
struct Simulation {
    q0: Vec<f64>,
    qd0: Vec<f64>,
    tau: Vec<f64>,
    record_times: Vec<f64>,
    h: f64,
    steps: usize,
    q: Rows,
    qd: Rows,
    energy0: f64,
    energy: Vec<f64>,
}

fn fixture(robot: &str) -> Fixture {
    let path = common::repo_path("tests/data/reference").join(format!("{robot}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run python3 tools/import_reference.py)",
            path.display()
        )
    });
    let f: Fixture =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(f.robot, robot, "{}", path.display());
    assert!(!f.states.is_empty(), "{}: no states", path.display());
    f
}

/// Loads `configs/robots/<file>`; `gravity` overrides the file's.
fn model(file: &str, gravity: Option<[f64; 3]>) -> Model {
    let path = common::repo_path("configs/robots").join(file);
    let m = load_model(&path).unwrap_or_else(|e| panic!("loading {}: {e}", path.display()));
    match gravity {
        Some(g) => m.with_gravity(Vector3::from(g)),
        None => m,
    }
}

// ---------------------------------------------------------------- comparison

/// A row-major array with its shape, so that errors name `(row, col)`.
struct Arr {
    data: Vec<f64>,
    rows: usize,
    cols: usize,
}

impl Arr {
    fn vector(v: &[f64]) -> Self {
        Arr {
            data: v.to_vec(),
            rows: v.len(),
            cols: 1,
        }
    }
    fn nested(m: &[Vec<f64>]) -> Self {
        Arr {
            data: m.iter().flatten().copied().collect(),
            rows: m.len(),
            cols: m.first().map_or(0, Vec::len),
        }
    }
    fn dmatrix(m: &DMatrix<f64>) -> Self {
        Self::top_left(m.nrows(), m.ncols(), |r, c| m[(r, c)])
    }
    fn matrix4(m: &Matrix4<f64>) -> Self {
        Self::top_left(4, 4, |r, c| m[(r, c)])
    }
    fn top_left(rows: usize, cols: usize, at: impl Fn(usize, usize) -> f64) -> Self {
        Arr {
            data: (0..rows)
                .flat_map(|r| (0..cols).map(move |c| (r, c)))
                .map(|(r, c)| at(r, c))
                .collect(),
            rows,
            cols,
        }
    }
}

/// Collects the comparisons of one model against one fixture and fails the
/// test at the end with every mismatch, each naming the model, the state,
/// the quantity, the largest error and where it is.
struct Report {
    label: String,
    checks: usize,
    failures: Vec<String>,
    /// Per quantity (`frame_placements[x]` counted as `frame_placements`):
    /// the largest normwise error `max|x − ref| / max(1, max|ref|)` seen.
    worst: BTreeMap<String, f64>,
}

impl Report {
    fn new(label: impl Into<String>) -> Self {
        Report {
            label: label.into(),
            checks: 0,
            failures: Vec::new(),
            worst: BTreeMap::new(),
        }
    }

    fn fail(&mut self, at: &str, msg: impl AsRef<str>) {
        self.failures
            .push(format!("{} {at}: {}", self.label, msg.as_ref()));
    }

    /// Normwise check `max|got − want| ≤ tol · max(1, max|want|)`.
    fn close(&mut self, at: &str, quantity: &str, got: Arr, want: Arr, tol: f64) {
        self.checks += 1;
        if (got.rows, got.cols) != (want.rows, want.cols) || got.data.len() != want.data.len() {
            let msg = format!(
                "{quantity}: shape {}×{}, reference {}×{}",
                got.rows, got.cols, want.rows, want.cols
            );
            return self.fail(at, msg);
        }
        let (worst, err, scale) = common::normwise_error(&got.data, &want.data);
        let kind = quantity.split('[').next().unwrap_or(quantity).to_string();
        let w = self.worst.entry(kind).or_insert(0.0);
        *w = w.max(err / scale);
        if err > tol * scale {
            let place = if want.cols == 1 {
                format!("[{worst}]")
            } else {
                format!("[{}][{}]", worst / want.cols, worst % want.cols)
            };
            let msg = format!(
                "{quantity}: max |x − ref| = {err:.3e} at {place} (got {:e}, ref {:e}) > {tol:e} · {scale:.3}",
                got.data[worst], want.data[worst]
            );
            self.fail(at, msg);
        }
    }

    /// Panics with every failure, or returns the number of checks done.
    /// Prints the largest normwise error per quantity either way (what the
    /// tolerances and README's "≤ 2e-14" are measured against).
    fn finish(self) -> usize {
        let worst: Vec<String> = self
            .worst
            .iter()
            .map(|(q, e)| format!("{q} {e:.1e}"))
            .collect();
        eprintln!(
            "{}: largest normwise errors: {}",
            self.label,
            worst.join(", ")
        );
        if !self.failures.is_empty() {
            let mut msg = format!(
                "{} of {} checks failed:\n",
                self.failures.len(),
                self.checks
            );
            for f in self.failures.iter().take(60) {
                let _ = writeln!(msg, "  {f}");
            }
            if self.failures.len() > 60 {
                let _ = writeln!(msg, "  … and {} more", self.failures.len() - 60);
            }
            panic!("{msg}");
        }
        self.checks
    }
}

// ---------------------------------------------------------------- checks

/// Every per-state quantity of `model` against `fx`; returns the number of
/// comparisons made.
fn check_states(label: &str, m: &Model, fx: &Fixture) -> usize {
    let mut rep = Report::new(label);
    let n = m.dof();
    if n != fx.dof {
        rep.fail("model", format!("{n} joints, the reference has {}", fx.dof));
        return rep.finish();
    }
    rep.close(
        "model",
        "gravity",
        Arr::vector(m.gravity.as_slice()),
        Arr::vector(&fx.gravity),
        1e-12,
    );
    let ee = m.ee_frame;
    if m.frames[ee].name != fx.ee_frame {
        rep.fail(
            "model",
            format!(
                "ee frame is `{}`, the reference's is `{}`",
                m.frames[ee].name, fx.ee_frame
            ),
        );
    }
    let frames: Vec<(String, Option<usize>)> = fx
        .frames
        .iter()
        .map(|f| (f.clone(), m.frame_index(f)))
        .collect();
    for (name, k) in &frames {
        if k.is_none() {
            let known: Vec<&str> = m.frames.iter().map(|f| f.name.as_str()).collect();
            rep.fail(
                "model",
                format!("no frame `{name}`; frames: {}", known.join(", ")),
            );
        }
    }
    let block = match fx.lambda_linear_rows.as_slice() {
        [0, 1] => OpSpaceBlock::PlanarXY,
        [0, 1, 2] => OpSpaceBlock::Linear,
        rows => panic!("{label}: unexpected lambda_linear rows {rows:?}"),
    };
    if OpSpaceBlock::linear_for(m) != block {
        rep.fail(
            "model",
            format!(
                "linear_for gives {:?}, the reference uses {block:?}",
                OpSpaceBlock::linear_for(m)
            ),
        );
    }

    let mut d = Data::new(m);
    for s in &fx.states {
        let at = format!("state {}", s.id);
        let at = at.as_str();
        let v = |x: &[f64]| Arr::vector(x);
        let got = v(rnea(m, &mut d, &s.q, &s.qd, &s.qdd).as_slice());
        rep.close(at, "rnea", got, v(&s.rnea_tau), TOL_KINEMATICS);
        let got = v(gravity(m, &mut d, &s.q).as_slice());
        rep.close(at, "gravity", got, v(&s.gravity_g), TOL_KINEMATICS);
        let got = v(coriolis(m, &mut d, &s.q, &s.qd).as_slice());
        rep.close(at, "coriolis", got, v(&s.coriolis_cqd), TOL_CORIOLIS);
        let got = Arr::dmatrix(crba(m, &mut d, &s.q));
        rep.close(
            at,
            "mass_matrix",
            got,
            Arr::nested(&s.mass_matrix),
            TOL_KINEMATICS,
        );
        let got = v(aba(m, &mut d, &s.q, &s.qd, &s.tau).as_slice());
        rep.close(at, "aba", got, v(&s.aba_qdd), TOL_ABA);

        forward_kinematics(m, &mut d, &s.q);
        let pose = |d: &Data, k: usize| Arr::matrix4(&d.o_m_f[k].to_homogeneous());
        rep.close(
            at,
            "ee_placement",
            pose(&d, ee),
            Arr::nested(&s.ee_placement),
            TOL_KINEMATICS,
        );
        for (name, k) in &frames {
            if let (Some(k), Some(want)) = (k, s.frame_placements.get(name)) {
                rep.close(
                    at,
                    &format!("frame_placements[{name}]"),
                    pose(&d, *k),
                    Arr::nested(want),
                    TOL_KINEMATICS,
                );
            }
        }
        for (k, want) in s.joint_placements.iter().enumerate() {
            let got = Arr::matrix4(&d.o_m_i[k].to_homogeneous());
            rep.close(
                at,
                &format!("joint_placements[{k}]"),
                got,
                Arr::nested(want),
                TOL_KINEMATICS,
            );
        }

        frame_jacobian(m, &mut d, &s.q, ee, ReferenceFrame::LocalWorldAligned);
        rep.close(
            at,
            "jacobian_lwa",
            Arr::dmatrix(&d.jacobian),
            Arr::nested(&s.jacobian_lwa),
            TOL_KINEMATICS,
        );
        let got = frame_classical_acceleration(m, &mut d, &s.q, &s.qd, None, ee);
        rep.close(
            at,
            "jdot_qd_lwa",
            v(got.as_slice()),
            v(&s.jdot_qd_lwa),
            TOL_KINEMATICS,
        );

        let mut lambda = |name: &str, block: OpSpaceBlock, r: &LambdaRef| {
            let Some(want) = r.matrix.as_ref().filter(|_| r.valid) else {
                return;
            };
            match operational_space_inertia(m, &mut d, &s.q, ee, block, 0.0) {
                Ok(()) => {
                    let k = block.dim();
                    let got = Arr::top_left(k, k, |r, c| d.lambda[(r, c)]);
                    rep.close(at, name, got, Arr::nested(want), TOL_LAMBDA);
                }
                Err(e) => rep.fail(at, format!("{name}: {e}")),
            }
        };
        lambda("lambda_linear", block, &s.lambda_linear);
        match (&s.lambda_full, n >= 6) {
            (Some(r), true) => lambda("lambda_full", OpSpaceBlock::Full, r),
            (None, false) => {}
            (r, _) => panic!("{label}: lambda_full is {r:?} for a robot with {n} joints"),
        }
    }
    rep.finish()
}

/// The free-fall simulation: RK4 with the reference's step from `q0`, `qd0`
/// under the constant `tau`, compared at every record time.
fn check_simulation(label: &str, m: &Model, fx: &Fixture) -> usize {
    let sim = &fx.simulation;
    let mut rep = Report::new(label);
    let n = m.dof();
    let mut d = Data::new(m);
    let (mut q, mut qd) = (sim.q0.clone(), sim.qd0.clone());
    let mut ws = IntegratorWorkspace::new(n);
    let total = |d: &mut Data, q: &[f64], qd: &[f64]| {
        let (k, p) = energy(m, d, q, qd);
        k + p
    };
    let e0 = total(&mut d, &q, &qd);
    rep.close(
        "t=0",
        "energy",
        Arr::vector(&[e0]),
        Arr::vector(&[sim.energy0]),
        TOL_ENERGY,
    );
    let mut step = 0usize;
    for (i, &t) in sim.record_times.iter().enumerate() {
        let target = (t / sim.h).round() as usize;
        assert!(
            (target as f64 * sim.h - t).abs() < 1e-9,
            "{label}: record time {t} is not a multiple of h"
        );
        while step < target {
            Integrator::Rk4.step(&mut q, &mut qd, sim.h, &mut ws, |q, qd, qdd| {
                qdd.copy_from_slice(aba(m, &mut d, q, qd, &sim.tau).as_slice());
            });
            step += 1;
        }
        let at = format!("simulation t={t}");
        rep.close(
            &at,
            "q",
            Arr::vector(&q),
            Arr::vector(&sim.q[i]),
            TOL_SIMULATION,
        );
        rep.close(
            &at,
            "qd",
            Arr::vector(&qd),
            Arr::vector(&sim.qd[i]),
            TOL_SIMULATION,
        );
        let e = total(&mut d, &q, &qd);
        rep.close(
            &at,
            "energy",
            Arr::vector(&[e]),
            Arr::vector(&[sim.energy[i]]),
            TOL_ENERGY,
        );
    }
    assert_eq!(step, sim.steps, "{label}: steps");
    rep.finish()
}

/// States and simulation of `robot` loaded from `file`.
fn check_robot(robot: &str, file: &str, gravity: Option<[f64; 3]>) {
    let fx = fixture(robot);
    let m = model(file, gravity);
    let label = format!("{robot} [{}]", Path::new(file).display());
    let checks = check_states(&label, &m, &fx);
    // per state: 8 quantities, every frame, every joint, every valid Λ;
    // plus the model's gravity
    let valid = |r: Option<&LambdaRef>| r.is_some_and(|r| r.valid) as usize;
    let expected: usize = fx
        .states
        .iter()
        .map(|s| {
            8 + fx.frames.len()
                + fx.dof
                + valid(Some(&s.lambda_linear))
                + valid(s.lambda_full.as_ref())
        })
        .sum();
    assert_eq!(checks, 1 + expected, "{label}: number of checks");
    let sim_checks = check_simulation(&label, &m, &fx);
    assert_eq!(
        sim_checks,
        1 + 3 * fx.simulation.record_times.len(),
        "{label}"
    );
}

// ---------------------------------------------------------------- tests

#[test]
fn planar2r_matches_reference() {
    check_robot("planar2r", "planar2r.toml", None);
}

#[test]
fn panda_matches_reference() {
    check_robot("panda", "panda.toml", None);
}

#[test]
fn ur5_matches_reference() {
    check_robot("ur5", "ur5.toml", None);
}

#[test]
fn puma560_dh_matches_reference() {
    check_robot("puma560", "puma560.toml", None);
}

#[test]
fn puma560_urdf_matches_reference() {
    // The same robot through the URDF loader (a URDF carries no gravity).
    check_robot("puma560", "puma560.urdf", Some([0.0, 0.0, -9.81]));
}

/// The comparison itself must catch an error just above the tolerance and
/// accept one just below (so that the tests above cannot pass vacuously).
#[test]
fn normwise_check_has_the_documented_threshold() {
    let want = Arr::vector(&[3.0, -0.5]);
    let mut rep = Report::new("self-test");
    rep.close(
        "s",
        "x",
        Arr::vector(&[3.0 + 2.9e-9, -0.5]),
        Arr::vector(&want.data),
        TOL,
    );
    rep.close(
        "s",
        "x",
        Arr::vector(&[0.01 + 0.9e-9]),
        Arr::vector(&[0.01]),
        TOL,
    );
    assert_eq!(rep.finish(), 2);
    let mut rep = Report::new("self-test");
    rep.close("s", "x", Arr::vector(&[3.0 + 3.1e-9, -0.5]), want, TOL);
    rep.close("s", "y", Arr::vector(&[f64::NAN]), Arr::vector(&[0.0]), TOL);
    rep.close(
        "s",
        "z",
        Arr::vector(&[0.01 + 1.1e-9]),
        Arr::vector(&[0.01]),
        TOL,
    );
    rep.close(
        "s",
        "w",
        Arr::vector(&[0.0; 3]),
        Arr::vector(&[0.0; 2]),
        TOL,
    );
    assert_eq!(rep.failures.len(), 4, "{:?}", rep.failures);
    assert!(
        rep.failures[0].contains("self-test s: x: max |x − ref| = 3.100e-9 at [0]"),
        "{}",
        rep.failures[0]
    );
}

/// The tight tolerances bite: an error just above `TOL_KINEMATICS` fails,
/// one just below passes (at the scale of 1).
#[test]
fn the_tight_tolerances_reject_an_error_just_above_them() {
    let mut rep = Report::new("tight");
    rep.close(
        "s",
        "below",
        Arr::vector(&[1.0 + 0.5e-14]),
        Arr::vector(&[1.0]),
        TOL_KINEMATICS,
    );
    rep.close(
        "s",
        "above",
        Arr::vector(&[1.0 + 2e-14]),
        Arr::vector(&[1.0]),
        TOL_KINEMATICS,
    );
    rep.close(
        "s",
        "aba",
        Arr::vector(&[0.5 + 3e-12]),
        Arr::vector(&[0.5]),
        TOL_ABA,
    );
    assert_eq!(rep.failures.len(), 2, "{:?}", rep.failures);
    assert!(rep.failures[0].contains("above"), "{}", rep.failures[0]);
    assert!(rep.failures[1].contains("aba"), "{}", rep.failures[1]);
}
