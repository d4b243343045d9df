//! Denavit–Hartenberg tables → [`ModelBuilder`], both conventions.
//!
//! * **Standard** (distal; Spong, Hutchinson & Vidyasagar (3.10), Corke):
//!   `ⁱ⁻¹Tᵢ = Rz(θᵢ)·Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)`; joint `i` moves about/along
//!   `z` of frame `{i−1}`.
//! * **Modified** (proximal; Craig (3.6)): `ⁱ⁻¹Tᵢ = Rx(αᵢ₋₁)·Tx(aᵢ₋₁)·Rz(θᵢ)·Tz(dᵢ)`;
//!   row `i` holds `αᵢ₋₁, aᵢ₋₁, θᵢ, dᵢ`, joint `i` moves about `z` of `{i}`.
//!
//! The joint variable is `θᵢ = qᵢ + offsetᵢ` on revolute rows and
//! `dᵢ = qᵢ + offsetᵢ` on prismatic rows (Corke's `RevoluteDH(d, a, alpha,
//! offset)` / `PrismaticDH(theta, a, alpha, offset)`): a revolute row takes
//! `d` and no `theta`, a prismatic row `theta` and no `d`.
//!
//! Mapping to the [`Model`](super::Model) (every joint axis is local `z`):
//! * standard: joint `i`'s frame is `{i−1}·Rz(offsetᵢ)` (revolute) or
//!   `{i−1}·Rz(θᵢ)·Tz(offsetᵢ)` (prismatic); frame `{i}` sits on joint `i` at
//!   `Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)` (revolute) or `Tx(aᵢ)·Rx(αᵢ)` (prismatic), which
//!   also starts the next joint's placement;
//! * modified: joint `i`'s frame is frame `{i}` itself, its placement
//!   `Rx(αᵢ₋₁)·Tx(aᵢ₋₁)·Rz(offsetᵢ)·Tz(dᵢ)` (revolute) or
//!   `Rx(αᵢ₋₁)·Tx(aᵢ₋₁)·Rz(θᵢ)·Tz(offsetᵢ)` (prismatic).
//!
//! The base transform premultiplies joint 1's placement. Every DH frame
//! `{i}` is kept as frame `dh_frame_i` (i = 1..n); a tool transform adds
//! frame `tool` = `dh_frame_n · tool`. The end effector defaults to `tool`,
//! else `dh_frame_n`. Link inertial parameters (mass, centre of mass,
//! inertia about the centre of mass) are given in DH frame `{i}` and moved
//! into the joint frame.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use toml::Spanned;

use super::urdf::pose_xyz_rpy;
use super::{
    Body, Frame, Friction, Joint, JointKind, JointLimits, ModelBuilder, ModelError,
    check_body_with, line_at,
};

/// Which DH convention a table uses.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum DhConvention {
    /// Distal: Spong (3.10), Corke.
    Standard,
    /// Proximal: Craig (3.6).
    Modified,
}

/// Kind of a DH row's joint.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum DhJointType {
    #[default]
    Revolute,
    Prismatic,
}

/// A fixed transform `{ xyz = [..], rpy = [..] }` (URDF rpy convention).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    #[serde(default)]
    pub xyz: [f64; 3],
    #[serde(default)]
    pub rpy: [f64; 3],
}

type Num = Option<Spanned<f64>>;

/// One `[[dh.link]]` row. Lengths in m, angles in rad. The DH columns are
/// required: `a`, `alpha` and the constant `d` (revolute rows) or `theta`
/// (prismatic rows), so that a forgotten column is an error rather than a
/// silent 0; `offset` defaults to 0. Absent inertial and friction numbers
/// are 0, absent limits unbounded. The inertia about the centre of mass is either
/// `inertia = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]` or the six
/// keys `ixx iyy izz ixy ixz iyz` (absent ones 0), not both.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    /// Joint name; default `joint<i>` (1-based).
    pub name: Option<String>,
    /// `"revolute"` (default) or `"prismatic"`.
    #[serde(rename = "type", default)]
    pub kind: DhJointType,
    pub a: Num,
    pub alpha: Num,
    /// Constant `d` (revolute rows only).
    pub d: Num,
    /// Constant `θ` (prismatic rows only).
    pub theta: Num,
    /// Offset added to the joint variable.
    pub offset: Num,
    pub mass: Num,
    pub com: Option<Spanned<[f64; 3]>>,
    pub inertia: Option<Spanned<[[f64; 3]; 3]>>,
    pub ixx: Num,
    pub iyy: Num,
    pub izz: Num,
    pub ixy: Num,
    pub ixz: Num,
    pub iyz: Num,
    pub lower: Num,
    pub upper: Num,
    pub velocity: Num,
    pub effort: Num,
    pub viscous: Num,
    pub coulomb: Num,
    #[serde(rename = "static")]
    pub static_coulomb: Num,
}

/// The `[dh]` table of a robot file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhTable {
    /// `"standard"` or `"modified"`.
    pub convention: DhConvention,
    /// World → frame `{0}`; identity when absent.
    pub base: Option<Spanned<PoseSpec>>,
    /// Frame `{n}` → frame `tool`; no `tool` frame when absent.
    pub tool: Option<Spanned<PoseSpec>>,
    /// The rows, joint 1 first.
    #[serde(rename = "link", default)]
    pub links: Vec<Spanned<DhRow>>,
}

fn rot_x(a: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a),
    )
}
fn rot_z(a: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a),
    )
}
fn tr(x: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, 0.0, z)
}
fn val(n: &Num) -> f64 {
    n.as_ref().map_or(0.0, |s| *s.get_ref())
}

impl DhRow {
    /// The numeric keys with their values and spans, for validation and
    /// error lines.
    fn numbers(&self) -> Vec<(&'static str, f64, std::ops::Range<usize>)> {
        let mut out = Vec::new();
        let scalars: [(&'static str, &Num); 19] = [
            ("a", &self.a),
            ("alpha", &self.alpha),
            ("d", &self.d),
            ("theta", &self.theta),
            ("offset", &self.offset),
            ("mass", &self.mass),
            ("ixx", &self.ixx),
            ("iyy", &self.iyy),
            ("izz", &self.izz),
            ("ixy", &self.ixy),
            ("ixz", &self.ixz),
            ("iyz", &self.iyz),
            ("lower", &self.lower),
            ("upper", &self.upper),
            ("velocity", &self.velocity),
            ("effort", &self.effort),
            ("viscous", &self.viscous),
            ("coulomb", &self.coulomb),
            ("static", &self.static_coulomb),
        ];
        for (key, n) in scalars {
            if let Some(s) = n {
                out.push((key, *s.get_ref(), s.span()));
            }
        }
        if let Some(c) = &self.com {
            out.extend(c.get_ref().iter().map(|&v| ("com", v, c.span())));
        }
        if let Some(i) = &self.inertia {
            out.extend(
                i.get_ref()
                    .iter()
                    .flatten()
                    .map(|&v| ("inertia", v, i.span())),
            );
        }
        out
    }

    fn span_of_err(&self, e: &ModelError) -> Option<std::ops::Range<usize>> {
        match e {
            ModelError::Invalid { field, .. } => self.span_of(field),
            _ => None,
        }
    }

    /// Span of the key a validation error's `field` refers to.
    fn span_of(&self, field: &str) -> Option<std::ops::Range<usize>> {
        let key = field.rsplit('.').next().unwrap_or(field);
        let num = |n: &Num| n.as_ref().map(|s| s.span());
        match key {
            "mass" => num(&self.mass),
            "com" => self.com.as_ref().map(|c| c.span()),
            "inertia" => self.inertia.as_ref().map(|i| i.span()).or_else(|| {
                [
                    &self.ixx, &self.iyy, &self.izz, &self.ixy, &self.ixz, &self.iyz,
                ]
                .into_iter()
                .find_map(num)
            }),
            "lower" => num(&self.lower),
            "upper" => num(&self.upper),
            "limit" => num(&self.lower).or(num(&self.upper)),
            "velocity" => num(&self.velocity),
            "effort" => num(&self.effort),
            "viscous" => num(&self.viscous),
            "coulomb" => num(&self.coulomb),
            "static" => num(&self.static_coulomb),
            _ => None,
        }
    }

    fn inertia(&self) -> Matrix3<f64> {
        match &self.inertia {
            Some(m) => Matrix3::from_fn(|r, c| m.get_ref()[r][c]),
            None => {
                let (xy, xz, yz) = (val(&self.ixy), val(&self.ixz), val(&self.iyz));
                Matrix3::new(
                    val(&self.ixx),
                    xy,
                    xz,
                    xy,
                    val(&self.iyy),
                    yz,
                    xz,
                    yz,
                    val(&self.izz),
                )
            }
        }
    }
}

/// Builds the joints, bodies and frames of a DH table. `name` is the robot's
/// name, `source` the file name for messages and `text` the TOML text the
/// table was parsed from (for line numbers). The builder is validated
/// before it is returned; its `ee_frame` is `tool` or `dh_frame_n`.
/// `skip_triangle_inequality`: see [`ModelBuilder::skip_triangle_inequality`].
pub fn build_dh(
    name: &str,
    dh: &DhTable,
    source: &str,
    text: &str,
    skip_triangle_inequality: bool,
) -> Result<ModelBuilder, ModelError> {
    let line = |span: std::ops::Range<usize>| Some(line_at(text, span.start));
    let err = |item: &str, field: &str, msg: String, span| {
        ModelError::invalid(source, item, field, msg).at_line(line(span))
    };
    if dh.links.is_empty() {
        return Err(ModelError::invalid(
            source,
            name,
            "dh.link",
            "the DH table has no rows",
        ));
    }
    let pose = |p: &Option<Spanned<PoseSpec>>, field: &str| -> Result<Isometry3<f64>, ModelError> {
        let Some(p) = p else {
            return Ok(Isometry3::identity());
        };
        let s = p.get_ref();
        if !s.xyz.iter().chain(&s.rpy).all(|v| v.is_finite()) {
            return Err(err(name, field, "is not finite".into(), p.span()));
        }
        Ok(pose_xyz_rpy(s.xyz, s.rpy))
    };
    let base = pose(&dh.base, "dh.base")?;
    let tool = pose(&dh.tool, "dh.tool")?;

    let mut b = ModelBuilder::new(source, name);
    b.skip_triangle_inequality = skip_triangle_inequality;
    let mut names = Vec::with_capacity(dh.links.len());
    // Frame {i-1} in joint (i-1)'s frame (standard) — base for i = 1.
    let mut prev = base;
    for (k, row) in dh.links.iter().enumerate() {
        let span = row.span();
        let row = row.get_ref();
        let jname = row
            .name
            .clone()
            .unwrap_or_else(|| format!("joint{}", k + 1));
        for (key, v, s) in row.numbers() {
            let limit = matches!(key, "lower" | "upper" | "velocity" | "effort");
            if v.is_nan() || (!limit && !v.is_finite()) {
                return Err(err(&jname, key, format!("is not a finite number ({v})"), s));
            }
        }
        let revolute = row.kind == DhJointType::Revolute;
        let (constant_key, constant) = match revolute {
            true => ("d", &row.d),
            false => ("theta", &row.theta),
        };
        for (key, v) in [
            ("a", &row.a),
            ("alpha", &row.alpha),
            (constant_key, constant),
        ] {
            if v.is_none() {
                let kind = if revolute { "revolute" } else { "prismatic" };
                let msg = format!(
                    "missing DH column in row {} ([[dh.link]] number {}): every {kind} row gives \
                     a, alpha and {constant_key} (write 0.0 explicitly); offset is optional",
                    k + 1,
                    k + 1
                );
                return Err(err(&jname, key, msg, span.clone()));
            }
        }
        let (key, misplaced, kind, fix) = match revolute {
            true => ("theta", &row.theta, "revolute", "d and offset"),
            false => ("d", &row.d, "prismatic", "theta and offset"),
        };
        if let Some(s) = misplaced {
            let msg = format!(
                "is the joint variable of a {kind} row (joint variable = q + offset); give {fix}"
            );
            return Err(err(&jname, key, msg, s.span()));
        }
        if row.inertia.is_some() {
            let six = [&row.ixx, &row.iyy, &row.izz, &row.ixy, &row.ixz, &row.iyz];
            if let Some(s) = six.into_iter().flatten().next() {
                return Err(err(
                    &jname,
                    "inertia",
                    "give either `inertia` or ixx..iyz, not both".into(),
                    s.span(),
                ));
            }
        }
        let (a, alpha, offset) = (val(&row.a), val(&row.alpha), val(&row.offset));
        let (d, theta) = (val(&row.d), val(&row.theta));
        // `motion`: the joint-variable factor at q = 0 (Rz(θ) or Tz(d) with
        // q = 0), `fixed_d`: the constant d of a revolute row.
        let motion = if revolute {
            rot_z(offset)
        } else {
            rot_z(theta) * tr(0.0, offset)
        };
        let fixed_d = if revolute {
            tr(0.0, d)
        } else {
            Isometry3::identity()
        };
        // (joint i's placement, frame {i} in joint i's frame)
        let (placement, link) = match dh.convention {
            // joint i = {i-1}·motion; {i} = joint i · Rot(z, q)·Tz(d)·Tx(a)·Rx(α)
            DhConvention::Standard => (prev * motion, fixed_d * tr(a, 0.0) * rot_x(alpha)),
            // joint i = {i} = {i-1}·Rx(α)·Tx(a)·motion·Tz(d), moved by Rot(z, q)
            DhConvention::Modified => {
                let first = if k == 0 { base } else { Isometry3::identity() };
                (
                    first * rot_x(alpha) * tr(a, 0.0) * motion * fixed_d,
                    Isometry3::identity(),
                )
            }
        };
        prev = link;
        let body_dh = Body {
            mass: val(&row.mass),
            com: row
                .com
                .as_ref()
                .map_or(Vector3::zeros(), |c| Vector3::from(*c.get_ref())),
            inertia_com: row.inertia(),
        };
        check_body_with(source, &jname, &body_dh, !skip_triangle_inequality).map_err(|e| {
            let at = row.span_of_err(&e).unwrap_or(span.clone());
            e.at_line(line(at))
        })?;
        let mut body = body_dh.transformed(&link);
        if body.mass == 0.0 {
            body.com = Vector3::zeros();
        }
        let opt = |n: &Num, default: f64| n.as_ref().map_or(default, |s| *s.get_ref());
        let joint = Joint {
            name: jname.clone(),
            kind: if revolute {
                JointKind::Revolute
            } else {
                JointKind::Prismatic
            },
            parent: k.checked_sub(1),
            placement,
            axis: Vector3::z(),
            limits: JointLimits {
                lower: opt(&row.lower, f64::NEG_INFINITY),
                upper: opt(&row.upper, f64::INFINITY),
                velocity: opt(&row.velocity, f64::INFINITY),
                effort: opt(&row.effort, f64::INFINITY),
            },
            friction: Friction {
                viscous: val(&row.viscous),
                coulomb: val(&row.coulomb),
                static_coulomb: val(&row.static_coulomb),
            },
        };
        b.add_joint(joint, body);
        b.add_frame(Frame {
            name: format!("dh_frame_{}", k + 1),
            parent: Some(k),
            placement: link,
        });
        names.push(jname);
    }
    let n = dh.links.len();
    if dh.tool.is_some() {
        b.add_frame(Frame {
            name: "tool".into(),
            parent: Some(n - 1),
            placement: prev * tool,
        });
    }
    b.ee_frame = Some(if dh.tool.is_some() {
        "tool".into()
    } else {
        format!("dh_frame_{n}")
    });
    b.clone().build().map_err(|e| {
        let row = match &e {
            ModelError::Invalid { item, .. } => {
                names.iter().position(|n| n == item).map(|k| &dh.links[k])
            }
            _ => None,
        };
        let at = row.map(|r| r.get_ref().span_of_err(&e).unwrap_or(r.span()));
        e.at_line(at.and_then(line))
    })?;
    Ok(b)
}

#[cfg(test)]
mod tests {
    use nalgebra::Matrix4;

    use crate::model::Model;
    use crate::model::robot_file::load_robot_toml_str;
    use crate::model::robot_file::reference::{
        Check, Rng, compare, frame_pose, joint_poses, json, pose_error,
    };

    fn load(text: &str) -> Model {
        load_robot_toml_str(text, "test.toml", std::path::Path::new("."), "test")
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn puma_from_the_reference_dh_table_equals_the_reference_json() {
        let Some(r) = json("puma560") else { return };
        let v = |x: &serde_json::Value| format!("{:?}", x.as_f64().unwrap());
        let mut text = String::from(
            "[robot]\nname = \"puma560\"\nskip_triangle_inequality = true\n[dh]\nconvention = \"standard\"\n",
        );
        for l in r["dh_standard"]["links"].as_array().unwrap() {
            let row = |k: usize| {
                format!(
                    "[{}, {}, {}]",
                    v(&l["I"][k][0]),
                    v(&l["I"][k][1]),
                    v(&l["I"][k][2])
                )
            };
            text += &format!(
                "[[dh.link]]\na = {}\nalpha = {}\nd = {}\noffset = {}\nlower = {}\nupper = {}\nmass = {}\n\
                 com = [{}, {}, {}]\ninertia = [{}, {}, {}]\n",
                v(&l["a"]),
                v(&l["alpha"]),
                v(&l["d"]),
                v(&l["offset"]),
                v(&l["qlim"][0]),
                v(&l["qlim"][1]),
                v(&l["m"]),
                v(&l["r"][0]),
                v(&l["r"][1]),
                v(&l["r"][2]),
                row(0),
                row(1),
                row(2),
            );
        }
        let m = load(&text);
        let check = Check {
            velocity_effort: false,
            frames: Some(|n| n.starts_with("dh_frame_")),
            ee: true,
        };
        compare(&m, &r, check);
    }

    /// `ⁱ⁻¹Tᵢ` written out: standard, Spong (3.10); modified, Craig (3.6).
    fn dh_matrix(modified: bool, a: f64, alpha: f64, d: f64, theta: f64) -> Matrix4<f64> {
        let (ct, st, ca, sa) = (theta.cos(), theta.sin(), alpha.cos(), alpha.sin());
        if modified {
            Matrix4::new(
                ct,
                -st,
                0.0,
                a,
                st * ca,
                ct * ca,
                -sa,
                -sa * d,
                st * sa,
                ct * sa,
                ca,
                ca * d,
                0.0,
                0.0,
                0.0,
                1.0,
            )
        } else {
            Matrix4::new(
                ct,
                -st * ca,
                st * sa,
                a * ct,
                st,
                ct * ca,
                -ct * sa,
                a * st,
                0.0,
                sa,
                ca,
                d,
                0.0,
                0.0,
                0.0,
                1.0,
            )
        }
    }

    #[test]
    fn dh_frames_and_bodies_match_the_textbook_product() {
        let mut rng = Rng(7);
        for modified in [false, true] {
            for _ in 0..20 {
                let n = 4;
                let mut rows = Vec::new();
                let base = [
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                ];
                let mut text = format!(
                    "[robot]\nname = \"r\"\n[dh]\nconvention = \"{}\"\nbase = {{ xyz = [0.1, 0.2, 0.3], rpy = [{}, {}, {}] }}\n\
                     tool = {{ xyz = [0.0, 0.0, 0.15], rpy = [0.3, 0.0, 0.0] }}\n",
                    if modified { "modified" } else { "standard" },
                    base[0],
                    base[1],
                    base[2]
                );
                for i in 0..n {
                    let prismatic = i == 2;
                    let (a, alpha, c) = (
                        rng.uniform(-0.5, 0.5),
                        rng.uniform(-3.0, 3.0),
                        rng.uniform(-0.5, 0.5),
                    );
                    let offset = rng.uniform(-1.0, 1.0);
                    let com = [
                        rng.uniform(-0.2, 0.2),
                        rng.uniform(-0.2, 0.2),
                        rng.uniform(-0.2, 0.2),
                    ];
                    let (kind, constant) = if prismatic {
                        ("prismatic", "theta")
                    } else {
                        ("revolute", "d")
                    };
                    text += &format!(
                        "[[dh.link]]\ntype = \"{kind}\"\na = {a:?}\nalpha = {alpha:?}\n{constant} = {c:?}\noffset = {offset:?}\n\
                         mass = 2.0\ncom = [{:?}, {:?}, {:?}]\nixx = 0.3\niyy = 0.2\nizz = 0.25\nixy = 0.01\n",
                        com[0], com[1], com[2]
                    );
                    rows.push((prismatic, a, alpha, c, offset, com));
                }
                let m = load(&text);
                assert_eq!(m.frames[m.ee_frame].name, "tool");
                let q: Vec<f64> = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
                let poses = joint_poses(&m, &q);
                let mut t =
                    crate::model::urdf::pose_xyz_rpy([0.1, 0.2, 0.3], base).to_homogeneous();
                let inertia_dh =
                    nalgebra::Matrix3::new(0.3, 0.01, 0.0, 0.01, 0.2, 0.0, 0.0, 0.0, 0.25);
                for (i, &(prismatic, a, alpha, c, offset, com)) in rows.iter().enumerate() {
                    let (d, theta) = if prismatic {
                        (q[i] + offset, c)
                    } else {
                        (c, q[i] + offset)
                    };
                    t *= dh_matrix(modified, a, alpha, d, theta);
                    let frame = frame_pose(&m, &q, &format!("dh_frame_{}", i + 1)).to_homogeneous();
                    assert!(
                        (frame - t).abs().max() < 1e-12,
                        "{text}\nframe {}: {frame} vs {t}",
                        i + 1
                    );
                    // the body, seen from the world, is the DH body moved by T_0i
                    let com_w = t.transform_point(&nalgebra::Point3::from(com));
                    let b = &m.bodies[i];
                    let ours = poses[i] * nalgebra::Point3::from(b.com);
                    assert!((ours - com_w).norm() < 1e-12, "com {i}");
                    let r = t.fixed_view::<3, 3>(0, 0);
                    let rj = poses[i].rotation.to_rotation_matrix();
                    let ours = rj.matrix() * b.inertia_com * rj.matrix().transpose();
                    assert!(
                        (ours - r * inertia_dh * r.transpose()).abs().max() < 1e-12,
                        "inertia {i}"
                    );
                }
                let tool = t * crate::model::urdf::pose_xyz_rpy([0.0, 0.0, 0.15], [0.3, 0.0, 0.0])
                    .to_homogeneous();
                let ours = frame_pose(&m, &q, "tool").to_homogeneous();
                assert!((ours - tool).abs().max() < 1e-12);
            }
        }
    }

    #[test]
    fn modified_and_standard_planar_2r_agree() {
        // slender bars of lengths 0.5 and 0.4, COM mid-link
        let bar = |c: f64| format!("mass = 1.0\ncom = [{c:?}, 0, 0]\niyy = 0.02\nizz = 0.02\n");
        let standard = format!(
            "[robot]\nname = \"s\"\n[dh]\nconvention = \"standard\"\n\
             [[dh.link]]\na = 0.5\nalpha = 0.0\nd = 0.0\n{}[[dh.link]]\na = 0.4\nalpha = 0.0\nd = 0.0\n{}",
            bar(-0.25),
            bar(-0.2)
        );
        let modified = format!(
            "[robot]\nname = \"m\"\nee_frame = \"tool\"\n[dh]\nconvention = \"modified\"\ntool = {{ xyz = [0.4, 0, 0] }}\n\
             [[dh.link]]\na = 0.0\nalpha = 0.0\nd = 0.0\n{}[[dh.link]]\na = 0.5\nalpha = 0.0\nd = 0.0\n{}",
            bar(0.25),
            bar(0.2)
        );
        let (s, m) = (load(&standard), load(&modified));
        let mut rng = Rng(42);
        for _ in 0..50 {
            let q = [rng.uniform(-3.2, 3.2), rng.uniform(-3.2, 3.2)];
            for (ps, pm) in joint_poses(&s, &q).iter().zip(joint_poses(&m, &q)) {
                assert!(pose_error(ps, &pm) < 1e-14);
            }
            let tip = pose_error(
                &frame_pose(&s, &q, "dh_frame_2"),
                &frame_pose(&m, &q, "tool"),
            );
            assert!(tip < 1e-14);
        }
        for k in 0..2 {
            assert!((s.bodies[k].com - m.bodies[k].com).norm() < 1e-15, "{k}");
            assert_eq!(s.bodies[k].inertia_com, m.bodies[k].inertia_com);
        }
        assert!(s.is_planar_xy() && m.is_planar_xy());
    }
}
