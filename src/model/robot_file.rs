//! Robot files: the one entry point [`load_model`] for everything that needs
//! a [`Model`].
//!
//! * `*.urdf`: a URDF ([`super::urdf`]) with gravity `(0, 0, −9.81)` and the
//!   deepest link as end effector (see [`super::urdf`]).
//! * `*.toml`: a robot file (unknown keys are errors):
//!
//! ```toml
//! [robot]
//! name = "planar2r"            # default: the URDF's name, else the file stem
//! gravity = [0.0, -9.81, 0.0]  # default (0, 0, -9.81)
//! ee_frame = "tip"             # default: see the URDF / DH loader
//! skip_triangle_inequality = false  # true accepts inertias violating it
//! urdf = "planar2r.urdf"       # relative to this file's directory ...
//!
//! [dh]                         # ... or a DH table (exactly one of the two)
//! convention = "standard"      # or "modified"
//! base = { xyz = [0, 0, 0], rpy = [0, 0, 0] }   # optional
//! tool = { xyz = [0, 0, 0.1] }                  # optional: adds frame "tool"
//! [[dh.link]]                  # one row per joint, see dh::DhRow
//! type = "revolute"            # or "prismatic"
//! a = 0.5
//! alpha = 0.0
//! d = 0.0
//! offset = 0.0
//! mass = 1.0
//! com = [-0.25, 0, 0]                          # in DH frame {i}
//! inertia = [[0, 0, 0], [0, 0.02, 0], [0, 0, 0.02]]  # about the COM, or ixx..iyz
//! lower = -3.14
//! upper = 3.14
//! velocity = 10.0
//! effort = 100.0
//! viscous = 0.1
//! coulomb = 0.2
//! static = 0.3
//!
//! [friction.joint1]            # overrides, per joint name (URDF cannot say static)
//! viscous = 0.1
//! coulomb = 0.2
//! static = 0.3
//! [limits.joint1]              # overrides of single limits
//! velocity = 2.0
//! ```
//!
//! Errors name the file, the line and the key or joint: TOML syntax and type
//! errors from the parser's span, DH-row problems from the row's key, URDF
//! problems from the URDF element.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;
use toml::Spanned;

use super::dh::{DhTable, build_dh};
use super::diag::{self, line_at};
use super::urdf::{load_urdf, load_urdf_str_with};
use super::{Model, ModelBuilder, ModelError};

type Num = Option<Spanned<f64>>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotToml {
    robot: RobotSection,
    dh: Option<DhTable>,
    #[serde(default)]
    friction: BTreeMap<Spanned<String>, FrictionOverride>,
    #[serde(default)]
    limits: BTreeMap<Spanned<String>, LimitOverride>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSection {
    name: Option<String>,
    gravity: Option<Spanned<[f64; 3]>>,
    ee_frame: Option<Spanned<String>>,
    urdf: Option<Spanned<String>>,
    #[serde(default)]
    skip_triangle_inequality: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FrictionOverride {
    viscous: Num,
    coulomb: Num,
    #[serde(rename = "static")]
    static_coulomb: Num,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitOverride {
    lower: Num,
    upper: Num,
    velocity: Num,
    effort: Num,
}

/// Loads a robot from a `.urdf` or `.toml` file (see the module docs).
pub fn load_model(path: &Path) -> Result<Model, ModelError> {
    let source = path.display().to_string();
    match path.extension().and_then(|e| e.to_str()) {
        Some("urdf") => load_urdf(path)?.build(),
        Some("toml") => {
            let text = super::read_text(path).map_err(|e| ModelError::Io {
                path: source.clone(),
                source: e,
            })?;
            let dir = path.parent().unwrap_or(Path::new("."));
            let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("robot");
            load_robot_toml_str(&text, &source, dir, stem)
        }
        _ => Err(ModelError::invalid(
            &source,
            "robot",
            "file",
            "expected a .urdf or .toml robot file",
        )),
    }
}

/// Loads a robot TOML document: `source` names it in messages, `dir`
/// resolves a relative `urdf = …` path, `default_name` is used when neither
/// `[robot] name` nor the URDF gives one.
pub fn load_robot_toml_str(
    text: &str,
    source: &str,
    dir: &Path,
    default_name: &str,
) -> Result<Model, ModelError> {
    load_robot_toml_str_with(text, source, dir, default_name, &|p| super::read_text(p))
}

/// [`load_robot_toml_str`] with the URDF a `urdf = "…"` names (joined to
/// `dir`) read by `read_urdf`: e.g. from the files attached to a log.
pub fn load_robot_toml_str_with(
    text: &str,
    source: &str,
    dir: &Path,
    default_name: &str,
    read_urdf: &dyn Fn(&Path) -> std::io::Result<String>,
) -> Result<Model, ModelError> {
    let line = |span: Range<usize>| Some(line_at(text, span.start));
    let file: RobotToml = toml::from_str(text).map_err(|e| parse_error(text, source, &e))?;
    let r = &file.robot;
    let name = r.name.clone().unwrap_or_else(|| default_name.to_string());
    let mut b: ModelBuilder = match (&r.urdf, &file.dh) {
        (Some(u), None) => {
            let path = dir.join(u.get_ref());
            let urdf_text = read_urdf(&path).map_err(|e| {
                let msg = format!("cannot read {}: {e}", path.display());
                ModelError::invalid(source, "robot", "urdf", msg).at_line(line(u.span()))
            })?;
            let mut b = load_urdf_str_with(
                &urdf_text,
                &path.display().to_string(),
                r.skip_triangle_inequality,
            )?;
            b.source = source.to_string();
            if let Some(n) = &r.name {
                b.name = n.clone();
            }
            b
        }
        (None, Some(dh)) => build_dh(&name, dh, source, text, r.skip_triangle_inequality)?,
        (Some(u), Some(_)) => {
            let e = ModelError::invalid(
                source,
                "robot",
                "urdf",
                "give either `urdf` or a [dh] table, not both",
            );
            return Err(e.at_line(line(u.span())));
        }
        (None, None) => {
            return Err(ModelError::invalid(
                source,
                "robot",
                "urdf",
                "needs `urdf = \"…\"` or a [dh] table",
            ));
        }
    };

    let joint = |b: &ModelBuilder, key: &Spanned<String>, table: &str| {
        b.joints
            .iter()
            .position(|j| &j.name == key.get_ref())
            .ok_or_else(|| {
                let known: Vec<&str> = b.joints.iter().map(|j| j.name.as_str()).collect();
                let msg = format!("unknown joint; known joints: {}", known.join(", "));
                ModelError::invalid(source, key.get_ref(), table, msg).at_line(line(key.span()))
            })
    };
    let set = |slot: &mut f64, v: &Num| {
        if let Some(v) = v {
            *slot = *v.get_ref();
        }
    };
    for (key, f) in &file.friction {
        let k = joint(&b, key, "friction")?;
        let jf = &mut b.joints[k].friction;
        set(&mut jf.viscous, &f.viscous);
        set(&mut jf.coulomb, &f.coulomb);
        set(&mut jf.static_coulomb, &f.static_coulomb);
    }
    for (key, l) in &file.limits {
        let k = joint(&b, key, "limits")?;
        let jl = &mut b.joints[k].limits;
        set(&mut jl.lower, &l.lower);
        set(&mut jl.upper, &l.upper);
        set(&mut jl.velocity, &l.velocity);
        set(&mut jl.effort, &l.effort);
    }
    if let Some(g) = &r.gravity {
        b.gravity = Some(Vector3::from(*g.get_ref()));
    }
    if let Some(ee) = &r.ee_frame {
        b.ee_frame = Some(ee.get_ref().clone());
    }
    b.build().map_err(|e| {
        let at = match &e {
            ModelError::Invalid { item, field, .. } => locate_override(&file, item, field),
            _ => None,
        };
        e.at_line(at.and_then(line))
    })
}

/// A TOML syntax or type error as a [`ModelError::Parse`]: the line of the
/// parser's span, and the key there named in the message.
fn parse_error(text: &str, source: &str, e: &toml::de::Error) -> ModelError {
    let d = diag::error_location(text, e, &[]);
    ModelError::Parse {
        path: source.to_string(),
        line: d.line,
        message: format!("{}: {}", d.key, d.message),
    }
}

/// Span of the robot-file key a validation error of the final build refers
/// to (the URDF and DH loaders have located their own errors already).
fn locate_override(file: &RobotToml, item: &str, field: &str) -> Option<Range<usize>> {
    let num = |n: &Num| n.as_ref().map(|s| s.span());
    let key = field.rsplit('.').next().unwrap_or(field);
    match field {
        "ee_frame" => file.robot.ee_frame.as_ref().map(|s| s.span()),
        "gravity" => file.robot.gravity.as_ref().map(|s| s.span()),
        f if f.starts_with("friction") => file
            .friction
            .iter()
            .find(|(k, _)| k.get_ref() == item)
            .map(|(k, o)| {
                let v = match key {
                    "viscous" => num(&o.viscous),
                    "coulomb" => num(&o.coulomb),
                    _ => num(&o.static_coulomb).or(num(&o.coulomb)),
                };
                v.unwrap_or(k.span())
            }),
        f if f.starts_with("limit") => {
            file.limits
                .iter()
                .find(|(k, _)| k.get_ref() == item)
                .map(|(k, o)| {
                    let v = match key {
                        "lower" => num(&o.lower),
                        "upper" => num(&o.upper),
                        "velocity" => num(&o.velocity),
                        "effort" => num(&o.effort),
                        _ => num(&o.lower).or(num(&o.upper)),
                    };
                    v.unwrap_or(k.span())
                })
        }
        _ => None,
    }
}

/// Helpers shared by the loaders' tests: the shared reference data and
/// forward kinematics by composing placements.
#[cfg(test)]
pub(crate) mod reference {
    use std::path::{Path, PathBuf};

    use nalgebra::{Isometry3, Matrix3, Matrix4, Translation3, Unit, UnitQuaternion, Vector3};
    use serde_json::Value;

    use crate::model::{JointKind, Model};

    pub const TOL: f64 = 1e-12;

    /// A path relative to the crate root.
    pub fn manifest(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
    }

    /// `tests/data/reference/robots/<file>`: the shared reference robots,
    /// copied into the repository (its README.md) so that these tests always
    /// compare. Always `Some` (a missing file fails the test: it used to
    /// return `None` and let the test pass without comparing anything).
    pub fn reference_file(file: &str) -> Option<PathBuf> {
        let p = manifest("tests/data/reference/robots").join(file);
        assert!(
            p.is_file(),
            "{} is missing: the reference robots are checked in (copies of \
             ../shared/reference/robots, see the README.md beside them)",
            p.display()
        );
        Some(p)
    }

    pub fn json(robot: &str) -> Option<Value> {
        let p = reference_file(&format!("{robot}.json"))?;
        let text = std::fs::read_to_string(&p).expect("reference json readable");
        Some(serde_json::from_str(&text).expect("reference json parses"))
    }

    fn num(v: &Value) -> f64 {
        v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
    }
    pub fn vec3(v: &Value) -> Vector3<f64> {
        Vector3::from_fn(|r, _| num(&v[r]))
    }
    pub fn mat3(v: &Value) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| num(&v[r][c]))
    }
    pub fn mat4(v: &Value) -> Matrix4<f64> {
        Matrix4::from_fn(|r, c| num(&v[r][c]))
    }

    fn close(what: &str, a: impl Iterator<Item = f64>, b: impl Iterator<Item = f64>) {
        let (a, b): (Vec<f64>, Vec<f64>) = (a.collect(), b.collect());
        assert_eq!(a.len(), b.len(), "{what}");
        let err = a
            .iter()
            .zip(&b)
            .map(|(x, y)| if x == y { 0.0 } else { (x - y).abs() })
            .fold(0.0, f64::max);
        assert!(
            err <= TOL,
            "{what}: {a:?} vs reference {b:?} (max error {err:e})"
        );
    }

    /// What of the reference to compare.
    pub struct Check {
        /// Velocity and effort limits (URDF only; DH tables do not carry them).
        pub velocity_effort: bool,
        /// Frames to compare (by name); `None`: all, and no others allowed.
        pub frames: Option<fn(&str) -> bool>,
        /// The reference's end-effector frame (robot files name it; a bare
        /// URDF gets the deepest link).
        pub ee: bool,
    }

    /// Asserts `model` equals the reference `joints` and `frames` to 1e-12.
    pub fn compare(model: &Model, r: &Value, check: Check) {
        let joints = r["joints"].as_array().expect("joints");
        assert_eq!(
            model.dof(),
            joints.len(),
            "{}: number of joints",
            model.name
        );
        for (k, (j, rj)) in model.joints.iter().zip(joints).enumerate() {
            let what = |s: &str| format!("{}: joint {k} ({}) {s}", model.name, j.name);
            assert_eq!(j.name, rj["name"].as_str().unwrap(), "{}", what("name"));
            let parent = rj["parent"].as_i64().unwrap();
            assert_eq!(
                j.parent.map_or(-1, |p| p as i64),
                parent,
                "{}",
                what("parent")
            );
            assert_eq!(j.kind, JointKind::Revolute, "{}", what("kind"));
            let m = j.placement.to_homogeneous();
            let rm = mat4(&rj["parent_to_joint"]["matrix"]);
            close(
                &what("parent_to_joint"),
                m.iter().copied(),
                rm.iter().copied(),
            );
            close(
                &what("axis"),
                j.axis.iter().copied(),
                vec3(&rj["axis"]).iter().copied(),
            );
            let l = &rj["limits"];
            let mut ours = vec![j.limits.lower, j.limits.upper];
            let mut theirs = vec![num(&l["lower"]), num(&l["upper"])];
            if check.velocity_effort {
                ours.extend([j.limits.velocity, j.limits.effort]);
                theirs.extend([num(&l["velocity"]), num(&l["effort"])]);
            }
            close(&what("limits"), ours.into_iter(), theirs.into_iter());
            let (b, rb) = (&model.bodies[k], &rj["body"]);
            close(
                &what("mass"),
                [b.mass].into_iter(),
                [num(&rb["mass"])].into_iter(),
            );
            close(
                &what("com"),
                b.com.iter().copied(),
                vec3(&rb["com"]).iter().copied(),
            );
            close(
                &what("inertia_com"),
                b.inertia_com.iter().copied(),
                mat3(&rb["inertia_com"]).iter().copied(),
            );
        }
        let frames = r["frames"].as_object().expect("frames");
        let mut compared = 0;
        for (name, rf) in frames {
            if check.frames.is_some_and(|keep| !keep(name)) {
                continue;
            }
            compared += 1;
            let f = &model.frames[model
                .frame_index(name)
                .unwrap_or_else(|| panic!("{}: no frame {name}", model.name))];
            let parent = rf["parent_joint"].as_i64().unwrap();
            assert_eq!(
                f.parent.map_or(-1, |p| p as i64),
                parent,
                "{}: frame {name} parent",
                model.name
            );
            close(
                &format!("{}: frame {name} placement", model.name),
                f.placement.to_homogeneous().iter().copied(),
                mat4(&rf["joint_to_frame"]["matrix"]).iter().copied(),
            );
        }
        if check.frames.is_none() {
            assert_eq!(model.frames.len(), compared, "{}: frame count", model.name);
        }
        assert!(compared > 0);
        if check.ee {
            let ee = r["ee_frame"].as_str().unwrap();
            assert_eq!(
                model.frames[model.ee_frame].name, ee,
                "{}: end-effector frame",
                model.name
            );
        }
    }

    /// World poses of every joint frame at `q`:
    /// `X_k = X_parent · placement_k · Rot(axis_k, q_k)` (or `· Trans(axis_k q_k)`).
    pub fn joint_poses(model: &Model, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut out: Vec<Isometry3<f64>> = Vec::with_capacity(model.dof());
        for (j, &qk) in model.joints.iter().zip(q) {
            let parent = j.parent.map_or(Isometry3::identity(), |p| out[p]);
            let motion = match j.kind {
                JointKind::Revolute => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Unit::new_normalize(j.axis), qk),
                ),
                JointKind::Prismatic => {
                    Isometry3::translation(j.axis.x * qk, j.axis.y * qk, j.axis.z * qk)
                }
            };
            out.push(parent * j.placement * motion);
        }
        out
    }

    /// World pose of frame `name` at `q`.
    pub fn frame_pose(model: &Model, q: &[f64], name: &str) -> Isometry3<f64> {
        let f = &model.frames[model
            .frame_index(name)
            .unwrap_or_else(|| panic!("no frame {name}"))];
        f.parent
            .map_or(Isometry3::identity(), |p| joint_poses(model, q)[p])
            * f.placement
    }

    /// Max absolute difference of two poses' homogeneous matrices.
    pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        (a.to_homogeneous() - b.to_homogeneous()).abs().max()
    }

    /// Deterministic pseudo-random numbers in [lo, hi) (SplitMix64).
    pub struct Rng(pub u64);
    impl Rng {
        pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::reference::{Check, compare, json, manifest, reference_file};
    use super::*;

    const ROBOTS: [&str; 4] = ["planar2r", "panda", "ur5", "puma560"];

    fn all_frames(ee: bool) -> Check {
        Check {
            velocity_effort: true,
            frames: None,
            ee,
        }
    }

    #[test]
    fn every_shipped_config_loads() {
        let dir = manifest("configs/robots");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).expect("configs/robots exists") {
            let path = entry.unwrap().path();
            if matches!(
                path.extension().and_then(|e| e.to_str()),
                Some("toml" | "urdf")
            ) {
                let m = load_model(&path).unwrap_or_else(|e| panic!("{e}"));
                assert!(m.dof() > 0);
                n += 1;
            }
        }
        assert!(
            n >= 8,
            "expected the four robots as .toml and .urdf, found {n} files"
        );
        let expect = [
            ("planar2r.toml", 2, "tip", [0.0, -9.81, 0.0]),
            ("panda.toml", 7, "panda_link8", [0.0, 0.0, -9.81]),
            ("ur5.toml", 6, "tool0", [0.0, 0.0, -9.81]),
            ("puma560.toml", 6, "dh_frame_6", [0.0, 0.0, -9.81]),
            ("puma560.urdf", 6, "dh_frame_6", [0.0, 0.0, -9.81]),
        ];
        for (file, dof, ee, g) in expect {
            let m = load_model(&dir.join(file)).unwrap();
            assert_eq!(
                (m.name.as_str(), m.dof()),
                (file.split('.').next().unwrap(), dof)
            );
            assert_eq!(m.frames[m.ee_frame].name, ee);
            assert_eq!(m.gravity, Vector3::from(g));
        }
        let panda = load_model(&dir.join("panda.toml")).unwrap();
        assert!(
            panda
                .joints
                .iter()
                .all(|j| j.friction.viscous > 0.0 && j.friction.coulomb > 0.0)
        );
        // rigid-body part only (see the comment in puma560.toml)
        let puma = load_model(&dir.join("puma560.toml")).unwrap();
        assert!(puma.joints.iter().all(|j| j.friction.is_zero()));
    }

    #[test]
    fn reference_urdfs_load_equal_to_the_reference_json() {
        for robot in ROBOTS {
            let (Some(r), Some(path)) = (json(robot), reference_file(&format!("{robot}.urdf")))
            else {
                continue;
            };
            let text = std::fs::read_to_string(&path).unwrap();
            let source = path.display().to_string();
            let load = |skip| crate::model::urdf::load_urdf_str_with(&text, &source, skip);
            if robot == "puma560" {
                // the shared URDF lacks our extension element: strict loading
                // rejects its link 3, and says how to accept it
                let e = load(false).unwrap_err().to_string();
                assert!(
                    e.contains("link3: inertia: violates the triangle inequality"),
                    "{e}"
                );
                assert!(e.contains("skip_triangle_inequality"), "{e}");
            }
            let m = load(robot == "puma560")
                .and_then(|b| b.build())
                .unwrap_or_else(|e| panic!("{e}"));
            compare(&m, &r, all_frames(false));
        }
    }

    #[test]
    fn shipped_robot_files_equal_the_reference_json() {
        // The URDFs are those written by tools/gen_urdf.py; puma560.toml is
        // the DH table (no velocity/effort limits, only the DH frames).
        let dh = Check {
            velocity_effort: false,
            frames: Some(|n| n.starts_with("dh_frame_")),
            ee: true,
        };
        let files = [
            ("planar2r.toml", "planar2r", all_frames(true)),
            ("planar2r.urdf", "planar2r", all_frames(false)),
            ("panda.toml", "panda", all_frames(true)),
            ("panda.urdf", "panda", all_frames(false)),
            ("ur5.toml", "ur5", all_frames(true)),
            ("ur5.urdf", "ur5", all_frames(false)),
            ("puma560.toml", "puma560", dh),
            ("puma560.urdf", "puma560", all_frames(true)),
        ];
        for (file, robot, check) in files {
            let Some(r) = json(robot) else { continue };
            let m = load_model(&manifest(&format!("configs/robots/{file}"))).unwrap();
            if file.ends_with(".toml") {
                assert_eq!(m.gravity, super::reference::vec3(&r["gravity"]), "{file}");
            }
            compare(&m, &r, check);
        }
    }

    #[test]
    fn dh_and_urdf_puma_agree() {
        use super::reference::{Rng, frame_pose, pose_error};
        let dh = load_model(&manifest("configs/robots/puma560.toml")).unwrap();
        let urdf = load_model(&manifest("configs/robots/puma560.urdf")).unwrap();
        let mut rng = Rng(3);
        for _ in 0..20 {
            let q: Vec<f64> = (0..6).map(|_| rng.uniform(-3.0, 3.0)).collect();
            for k in 1..=6 {
                let f = format!("dh_frame_{k}");
                assert!(
                    pose_error(&frame_pose(&dh, &q, &f), &frame_pose(&urdf, &q, &f)) < 1e-12,
                    "{f}"
                );
            }
        }
        for (a, b) in dh.bodies.iter().zip(&urdf.bodies) {
            let err = (a.mass - b.mass).abs()
                + (a.com - b.com).norm()
                + (a.inertia_com - b.inertia_com).norm();
            assert!(err < 1e-12, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn bare_urdf_gets_default_gravity_and_the_deepest_link() {
        let m = load_model(&manifest("configs/robots/planar2r.urdf")).unwrap();
        assert_eq!(m.gravity, Vector3::from(crate::model::DEFAULT_GRAVITY));
        assert_eq!(m.frames[m.ee_frame].name, "tip");
        let e = load_model(Path::new("robot.yaml")).unwrap_err().to_string();
        assert!(e.starts_with("robot.yaml: "), "{e}");
    }

    /// Line (1-based) of the first line of `text` containing `marker`.
    fn line_of(text: &str, marker: &str) -> usize {
        text.lines()
            .position(|l| l.contains(marker))
            .expect("marker in text")
            + 1
    }

    const DH_OK: &str = r#"
[robot]
name = "two"
ee_frame = "tool"

[dh]
convention = "standard"
tool = { xyz = [0.1, 0, 0] }

[[dh.link]]
a = 0.5
alpha = 0.0
d = 0.0
mass = 1.0
com = [-0.25, 0, 0]
inertia = [[0, 0, 0], [0, 0.02, 0], [0, 0, 0.02]]

[[dh.link]]
a = 0.5
alpha = 0.0
d = 0.0
mass = 1.0
com = [-0.25, 0, 0]
ixx = 0.0
iyy = 0.02
izz = 0.02
"#;

    fn load_str(text: &str) -> Result<Model, ModelError> {
        load_robot_toml_str(
            text,
            "configs/robots/bad.toml",
            Path::new("configs/robots"),
            "bad",
        )
    }

    #[test]
    fn dh_robot_file_from_a_string() {
        let m = load_str(DH_OK).unwrap();
        assert_eq!(m.dof(), 2);
        assert_eq!(m.joints[1].name, "joint2");
        assert_eq!(m.frames[m.ee_frame].name, "tool");
        let p = super::reference::frame_pose(&m, &[0.0, 0.0], "tool");
        assert!((p.translation.vector - Vector3::new(1.1, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn bad_robot_files_name_file_line_item_and_field() {
        let cases: Vec<(String, &str, &[&str])> = vec![
            // (text, line marker, fragments the message must contain)
            (
                DH_OK.replacen("mass = 1.0", "mass = -1", 1),
                "mass = -1",
                &["joint1", "mass", "negative (-1)"],
            ),
            (
                DH_OK.replacen("a = 0.5", "a = nan", 1),
                "a = nan",
                &["joint1", ": a:", "not a finite"],
            ),
            (
                DH_OK.replacen("com = [-0.25, 0, 0]\nixx", "com = [-0.25, nan, 0]\nixx", 1),
                "nan",
                &["joint2", "com"],
            ),
            (
                DH_OK.replacen("a = 0.5", "a = 0.5\nfoo = 1", 1),
                "foo = 1",
                &["unknown field", "foo"],
            ),
            (
                DH_OK.replacen("name = \"two\"", "name = \"two\"\ncolour = 1", 1),
                "colour",
                &["colour"],
            ),
            (
                DH_OK.replacen("ee_frame = \"tool\"", "ee_frame = \"hand\"", 1),
                "hand",
                &["hand", "ee_frame", "unknown frame"],
            ),
            (
                format!("{DH_OK}\n[friction.elbow]\nviscous = 1.0\n"),
                "[friction.elbow]",
                &["elbow", "friction", "unknown joint", "joint1, joint2"],
            ),
            (
                format!("{DH_OK}\n[limits.joint2]\nlower = 1.0\nupper = -1.0\n"),
                "lower = 1.0",
                &["joint2", "limit"],
            ),
            (
                format!("{DH_OK}\n[friction.joint1]\nviscous = -1.0\n"),
                "viscous = -1.0",
                &["joint1", "friction.viscous"],
            ),
            (
                DH_OK.replacen(
                    "[0, 0.02, 0], [0, 0, 0.02]]",
                    "[0, -0.02, 0], [0, 0, 0.02]]",
                    1,
                ),
                "inertia = [[0, 0, 0], [0, -0.02",
                &["joint1", "inertia", "positive semi-definite"],
            ),
            (
                DH_OK.replacen("iyy = 0.02", "iyy = 0.5", 1),
                "ixx = 0.0",
                &["joint2", "inertia", "triangle"],
            ),
            (
                DH_OK.replacen("a = 0.5", "a = 0.5\ntheta = 0.1", 1),
                "theta = 0.1",
                &["joint1", "theta", "offset"],
            ),
            (
                DH_OK.replacen("convention = \"standard\"", "convention = \"craig\"", 1),
                "craig",
                &["craig"],
            ),
            (
                DH_OK.replacen("a = 0.5", "a = \"x\"", 1),
                "a = \"x\"",
                &["invalid type"],
            ),
            (
                DH_OK.replacen("a = 0.5\n", "a = 0.5\ntype = \"helical\"\n", 1),
                "helical",
                &["helical"],
            ),
            (
                DH_OK.replacen("mass = 1.0", "mass = 1.0\nlower = nan", 1),
                "lower = nan",
                &["joint1", "lower"],
            ),
            (
                DH_OK.replacen("[robot]", "[robot]\nurdf = \"x.urdf\"", 1),
                "x.urdf",
                &["robot", "urdf", "not both"],
            ),
            (
                DH_OK.replacen(
                    "tool = { xyz = [0.1, 0, 0] }",
                    "tool = { xyz = [0.1, 0, nan] }",
                    1,
                ),
                "tool =",
                &["dh.tool", "not finite"],
            ),
            (
                {
                    // the second row without alpha
                    let at = DH_OK.rfind("[[dh.link]]").expect("two rows");
                    let (head, tail) = DH_OK.split_at(at);
                    let tail = tail.replacen("[[dh.link]]", "[[dh.link]] # second", 1);
                    format!("{head}{}", tail.replacen("alpha = 0.0\n", "", 1))
                },
                "# second",
                &["joint2", "alpha", "missing DH column in row 2"],
            ),
            (
                DH_OK.replacen("d = 0.0\n", "type = \"prismatic\"\n", 1),
                "[[dh.link]]",
                &["joint1", "theta", "missing DH column", "prismatic"],
            ),
            (
                DH_OK.replacen("[robot]", "[robot\n", 1),
                "[robot",
                &["bad.toml"],
            ),
        ];
        for (text, marker, fragments) in &cases {
            let e = load_str(text).map(|_| ()).expect_err(marker).to_string();
            let at = format!("configs/robots/bad.toml:{}:", line_of(text, marker));
            assert!(
                e.starts_with(&at),
                "expected `{at}` in: {e}\n--- input\n{text}"
            );
            for f in *fragments {
                assert!(e.contains(f), "expected `{f}` in: {e}");
            }
        }
    }

    #[test]
    fn missing_urdf_is_reported_at_its_key() {
        let text = "[robot]\nname = \"x\"\nurdf = \"does_not_exist.urdf\"\n";
        let e = load_str(text).unwrap_err().to_string();
        assert!(
            e.starts_with("configs/robots/bad.toml:3: robot: urdf: cannot read"),
            "{e}"
        );
        assert!(e.contains("does_not_exist.urdf"), "{e}");
    }

    #[test]
    fn urdf_robot_file_overrides_friction_and_limits() {
        let dir = manifest("configs/robots");
        let text = "[robot]\nurdf = \"planar2r.urdf\"\ngravity = [0, -9.81, 0]\nee_frame = \"tip\"\n\
                    [friction.joint1]\nviscous = 0.5\n[limits.joint2]\neffort = 3.0\n";
        let m = load_robot_toml_str(text, "x.toml", &dir, "x").unwrap();
        assert_eq!(m.name, "planar2r");
        assert_eq!(m.joints[0].friction.viscous, 0.5);
        assert_eq!(m.joints[1].limits.effort, 3.0);
        assert_eq!(m.joints[1].limits.velocity, 10.0);
        // a URDF error names the URDF file
        let bad = "[robot]\nurdf = \"planar2r.toml\"\n";
        let e = load_robot_toml_str(bad, "x.toml", &dir, "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("planar2r.toml"), "{e}");
    }
}
