//! URDF loader (parsing by the `urdf-rs` crate) producing a [`ModelBuilder`].
//!
//! * Joint types: `revolute`, `continuous` (revolute without position
//!   limits), `prismatic` and `fixed`. `floating`, `planar`, `spherical` and
//!   unknown types are rejected (the model is a fixed-base tree).
//! * The tree is walked depth-first from the single root link, children in
//!   document order, so joints come parent-before-child.
//! * Fixed joints are merged (as Pinocchio does): a link attached by fixed
//!   joints to a moving joint's child link has its inertia lumped into that
//!   joint's body ([`Body::transformed`] + [`Body::lumped`]). Links fixed to
//!   the root belong to the fixed base: their inertia is ignored.
//! * Every link becomes a named [`Frame`] on the joint whose body carries it
//!   (`None` for the root and links fixed to it), placed by the accumulated
//!   fixed-joint transforms.
//! * `<inertial>` has its own origin: `com = xyz`, `I_link = R I R^T` with
//!   `R = rpy(...)`. A massless body keeps its rotational inertia (its centre
//!   of mass is set to the frame origin, where it has no meaning).
//! * `<origin rpy>`: `R = Rz(yaw)·Ry(pitch)·Rx(roll)` (URDF spec).
//! * Limits from `<limit lower upper velocity effort>`; a joint without
//!   `<limit>` is unlimited; continuous joints get `±∞` position limits.
//!   `<dynamics damping friction>` become viscous / Coulomb friction.
//! * The end-effector frame defaults to the deepest link: most moving joints
//!   from the root, then most fixed joints, the first in depth-first order on
//!   a tie (e.g. `tip` of the planar arm, `dh_frame_6` of the Puma 560).
//!   Robot TOML files name it explicitly.
//!
//! * Extension element (ignored by other URDF readers, like `<gazebo>`):
//!   `<torqueloop skip_triangle_inequality="true"/>` inside `<robot>` accepts
//!   inertias that violate the triangle inequality (published Puma 560 data
//!   do; MuJoCo's `<compiler balanceinertia>` exists for the same reason).
//!
//! [`load_urdf_str`] runs every check of [`ModelBuilder::build`] before it
//! returns, so validation errors carry the line of the offending
//! `<joint name=…>` / `<link name=…>` element.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use super::{
    Body, Frame, Friction, Joint, JointKind, JointLimits, ModelBuilder, ModelError,
    check_body_with, line_at,
};

/// Reads and loads a URDF file; see [`load_urdf_str`].
pub fn load_urdf(path: &Path) -> Result<ModelBuilder, ModelError> {
    let source = path.display().to_string();
    let text = super::read_text(path).map_err(|e| ModelError::Io {
        path: source.clone(),
        source: e,
    })?;
    load_urdf_str(&text, &source)
}

/// Loads a URDF document; `source` names it in error messages. The returned
/// builder is already validated (gravity unset: the URDF cannot say it).
pub fn load_urdf_str(text: &str, source: &str) -> Result<ModelBuilder, ModelError> {
    load_urdf_str_with(text, source, false)
}

/// [`load_urdf_str`], optionally accepting inertias that violate the
/// triangle inequality (see [`ModelBuilder::skip_triangle_inequality`]);
/// the URDF's `<torqueloop skip_triangle_inequality="true"/>` also does.
pub fn load_urdf_str_with(
    text: &str,
    source: &str,
    skip_triangle_inequality: bool,
) -> Result<ModelBuilder, ModelError> {
    check_nesting(text, source)?;
    check_joint_types(text, source)?;
    let mut skip_triangle_inequality = skip_triangle_inequality;
    for (at, attrs) in start_tags(text, "torqueloop") {
        match attribute(attrs, "skip_triangle_inequality") {
            Some("true") => skip_triangle_inequality = true,
            Some("false") | None => {}
            Some(other) => {
                let msg = format!("expected \"true\" or \"false\", found \"{other}\"");
                let e = ModelError::invalid(source, "torqueloop", "skip_triangle_inequality", msg);
                return Err(e.at_line(Some(line_at(text, at))));
            }
        }
    }
    let robot = urdf_rs::read_from_string(text).map_err(|e| {
        let message = e.to_string();
        // RustyXML reports "Line: N, Column: M"; serde-xml-rs errors have none.
        let line = message.split_once("Line: ").and_then(|(_, r)| {
            r.split(|c: char| !c.is_ascii_digit())
                .next()
                .and_then(|n| n.parse().ok())
        });
        ModelError::Parse {
            path: source.to_string(),
            line,
            message: format!("not a valid URDF: {message}"),
        }
    })?;
    let builder = convert(&robot, source, skip_triangle_inequality).map_err(|e| locate(text, e))?;
    builder.clone().build().map_err(|e| locate(text, e))?;
    Ok(builder)
}

/// Pose from URDF-style `xyz` and `rpy` (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
pub fn pose_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Attaches to a validation error the line of the element it names: the
/// `<joint name="ITEM" …>` start tag, else the `<link name="ITEM" …>` one.
fn locate(text: &str, err: ModelError) -> ModelError {
    let line = match &err {
        ModelError::Invalid {
            item, line: None, ..
        } => element(text, "joint", item)
            .or_else(|| element(text, "link", item))
            .map(|(at, _)| line_at(text, at)),
        _ => None,
    };
    err.at_line(line)
}

/// Start tags `<tag …>` outside comments: byte offset and attribute text.
fn start_tags<'a>(text: &'a str, tag: &'a str) -> impl Iterator<Item = (usize, &'a str)> + 'a {
    let mut pos = 0;
    std::iter::from_fn(move || {
        loop {
            let rest = text.get(pos..)?;
            let lt = rest.find('<')?;
            let at = pos + lt;
            let rest = &text[at..];
            if rest.starts_with("<!--") {
                pos = rest.find("-->").map_or(text.len(), |e| at + e + 3);
                continue;
            }
            pos = at + 1;
            let Some(after) = rest.strip_prefix('<').and_then(|r| r.strip_prefix(tag)) else {
                continue;
            };
            if !after.starts_with(|c: char| c.is_whitespace() || c == '>' || c == '/') {
                continue;
            }
            let attrs = match after.find('>') {
                Some(end) => &after[..end],
                None => {
                    // no `>` left: no later tag is complete either (and
                    // searching again from every `<` would be quadratic)
                    pos = text.len();
                    after
                }
            };
            return Some((at, attrs));
        }
    })
}

/// Deepest element nesting accepted. Real URDFs nest about 6 deep
/// (`robot/link/visual/geometry/mesh`); the XML parser recurses once per
/// level, so a hostile file nested 30 000 deep would overflow the stack.
pub const MAX_XML_DEPTH: usize = 256;

/// Rejects documents nested deeper than [`MAX_XML_DEPTH`] before the
/// recursive parser sees them. A linear scan of tags: comments, CDATA,
/// processing instructions and declarations are skipped, quoted attribute
/// values may contain `>`.
fn check_nesting(text: &str, source: &str) -> Result<(), ModelError> {
    let skip_to = |from: usize, end: &str| text[from..].find(end).map(|e| from + e + end.len());
    let mut depth = 0usize;
    let mut pos = 0;
    while let Some(lt) = text[pos..].find('<') {
        let at = pos + lt;
        let rest = &text[at..];
        let next = if rest.starts_with("<!--") {
            skip_to(at, "-->")
        } else if rest.starts_with("<![CDATA[") {
            skip_to(at, "]]>")
        } else if rest.starts_with("<?") {
            skip_to(at, "?>")
        } else if rest.starts_with("<!") || rest.starts_with("</") {
            if rest.starts_with("</") {
                depth = depth.saturating_sub(1);
            }
            skip_to(at, ">")
        } else {
            // a start tag: its end is the first `>` outside quotes
            let mut quote = None;
            let end = rest.char_indices().skip(1).find_map(|(i, c)| {
                match (quote, c) {
                    (None, '"' | '\'') => quote = Some(c),
                    (Some(q), c) if c == q => quote = None,
                    (None, '>') => return Some(i),
                    _ => {}
                }
                None
            });
            match end {
                Some(e) => {
                    if !rest[..e].ends_with('/') {
                        depth += 1;
                        if depth > MAX_XML_DEPTH {
                            return Err(ModelError::Parse {
                                path: source.to_string(),
                                line: Some(line_at(text, at)),
                                message: format!(
                                    "not a valid URDF: elements are nested more than \
                                     {MAX_XML_DEPTH} deep"
                                ),
                            });
                        }
                    }
                    Some(at + e + 1)
                }
                None => None,
            }
        };
        match next {
            Some(n) => pos = n,
            None => break, // unterminated: the parser reports it
        }
    }
    Ok(())
}

/// Value of attribute `key` in a start tag's attribute text.
fn attribute<'a>(attrs: &'a str, key: &str) -> Option<&'a str> {
    let mut from = 0;
    while let Some(i) = attrs[from..].find(key) {
        let start = from + i;
        from = start + key.len();
        if start > 0 && !attrs[..start].ends_with(char::is_whitespace) {
            continue;
        }
        let Some(rest) = attrs[from..].trim_start().strip_prefix('=') else {
            continue;
        };
        let rest = rest.trim_start();
        let quote = rest.chars().next().filter(|&q| q == '"' || q == '\'')?;
        let value = &rest[1..];
        return value.find(quote).map(|e| &value[..e]);
    }
    None
}

/// The element defining joint or link `name`: offset and attribute text.
/// For joints, only start tags with a `type` (definitions, not the
/// `<transmission><joint name=…>` references) count.
fn element<'a>(text: &'a str, tag: &'a str, name: &str) -> Option<(usize, &'a str)> {
    start_tags(text, tag).find(|(_, attrs)| {
        attribute(attrs, "name") == Some(name)
            && (tag != "joint" || attribute(attrs, "type").is_some())
    })
}

/// Rejects unsupported joint types before `urdf-rs` (whose message would not
/// name the joint) sees them.
fn check_joint_types(text: &str, source: &str) -> Result<(), ModelError> {
    for (at, attrs) in start_tags(text, "joint") {
        let Some(kind) = attribute(attrs, "type") else {
            continue;
        };
        let message = match kind {
            "revolute" | "continuous" | "prismatic" | "fixed" => continue,
            "floating" | "planar" | "spherical" => format!(
                "`{kind}` joints are not supported: the model is a fixed-base tree of revolute, continuous, \
                 prismatic and fixed joints"
            ),
            _ => format!(
                "unknown joint type `{kind}` (expected revolute, continuous, prismatic or fixed)"
            ),
        };
        let name = attribute(attrs, "name").unwrap_or("?");
        return Err(
            ModelError::invalid(source, name, "type", message).at_line(Some(line_at(text, at)))
        );
    }
    Ok(())
}

/// Inertial parameters of a link in its own frame, validated.
fn link_body(link: &urdf_rs::Link, src: &str, triangle: bool) -> Result<Body, ModelError> {
    let inertial = &link.inertial;
    let i = &inertial.inertia;
    let inertia = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    let mass = inertial.mass.value;
    let origin = pose_xyz_rpy(*inertial.origin.xyz, *inertial.origin.rpy);
    let raw = Body {
        mass,
        com: Vector3::zeros(),
        inertia_com: inertia,
    };
    // (positive semi-definiteness and the triangle inequality are invariant
    // under the rotation; NaN in the origin shows up in com or inertia)
    let mut body = raw.transformed(&origin);
    if mass == 0.0 {
        body.com = Vector3::zeros();
    }
    check_body_with(src, &link.name, &body, triangle)?;
    Ok(body)
}

/// URDF limits → [`JointLimits`]; a missing `<limit>` means unlimited.
fn limits(j: &urdf_rs::Joint) -> JointLimits {
    let l = &j.limit;
    if *l == urdf_rs::JointLimit::default() {
        return JointLimits::default();
    }
    let (lower, upper) = match j.joint_type {
        urdf_rs::JointType::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        _ => (l.lower, l.upper),
    };
    JointLimits {
        lower,
        upper,
        velocity: l.velocity,
        effort: l.effort,
    }
}

fn convert(
    robot: &urdf_rs::Robot,
    src: &str,
    skip_triangle: bool,
) -> Result<ModelBuilder, ModelError> {
    use urdf_rs::JointType as T;
    let mut bodies = HashMap::new();
    for link in &robot.links {
        if bodies
            .insert(link.name.as_str(), link_body(link, src, !skip_triangle)?)
            .is_some()
        {
            return Err(ModelError::invalid(
                src,
                &link.name,
                "name",
                "duplicate link name",
            ));
        }
    }
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    let mut joint_names = std::collections::HashSet::new();
    for j in &robot.joints {
        if !joint_names.insert(j.name.as_str()) {
            return Err(ModelError::invalid(
                src,
                &j.name,
                "name",
                "duplicate joint name",
            ));
        }
        for (field, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !bodies.contains_key(link.as_str()) {
                return Err(ModelError::invalid(
                    src,
                    &j.name,
                    field,
                    format!("unknown link `{link}`"),
                ));
            }
        }
        if let Some(other) = parent_joint.insert(&j.child.link, j) {
            return Err(ModelError::invalid(
                src,
                &j.name,
                "child",
                format!(
                    "link `{}` is already the child of joint `{}` (a URDF is a tree)",
                    j.child.link, other.name
                ),
            ));
        }
        if !matches!(
            j.joint_type,
            T::Revolute | T::Continuous | T::Prismatic | T::Fixed
        ) {
            return Err(ModelError::invalid(
                src,
                &j.name,
                "type",
                format!("unsupported joint type {:?}", j.joint_type),
            ));
        }
        let o = &j.origin;
        if !o.xyz.iter().chain(o.rpy.iter()).all(|v| v.is_finite()) {
            return Err(ModelError::invalid(src, &j.name, "origin", "is not finite"));
        }
        children.entry(j.parent.link.as_str()).or_default().push(j);
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !parent_joint.contains_key(n))
        .collect();
    let root = match roots.as_slice() {
        [root] => *root,
        [] if robot.links.is_empty() => {
            return Err(ModelError::invalid(
                src,
                &robot.name,
                "link",
                "the URDF has no links",
            ));
        }
        [] => {
            let j = robot
                .joints
                .first()
                .map_or(robot.name.as_str(), |j| j.name.as_str());
            return Err(ModelError::invalid(
                src,
                j,
                "parent",
                "every link has a parent joint: kinematic loop",
            ));
        }
        [a, b, ..] => {
            return Err(ModelError::invalid(
                src,
                b,
                "parent",
                format!(
                    "two root links (`{a}` and `{b}` have no parent joint); a URDF has exactly one"
                ),
            ));
        }
    };

    let mut b = ModelBuilder::new(src, &robot.name);
    b.skip_triangle_inequality = skip_triangle;
    // Depth-first walk. Stack entries: link, the moving joint leading to it
    // (None: fixed joint or root), the joint whose body carries the link's
    // parent, the link's pose in that joint's frame, depth (moving, fixed).
    type Entry<'a> = (
        &'a str,
        Option<(&'a urdf_rs::Joint, JointKind)>,
        Option<usize>,
        Isometry3<f64>,
        (usize, usize),
    );
    let mut stack: Vec<Entry> = vec![(root, None, None, Isometry3::identity(), (0, 0))];
    let mut deepest = (root, (0, 0));
    let mut visited = 0;
    while let Some((link, via, mut carrier, mut pose, depth)) = stack.pop() {
        visited += 1;
        if depth > deepest.1 {
            deepest = (link, depth);
        }
        let body = bodies[link];
        if let Some((j, kind)) = via {
            let d = j.dynamics.as_ref();
            let joint = Joint {
                name: j.name.clone(),
                kind,
                parent: carrier,
                placement: pose,
                axis: Vector3::from(*j.axis.xyz),
                limits: limits(j),
                friction: Friction {
                    viscous: d.map_or(0.0, |d| d.damping),
                    coulomb: d.map_or(0.0, |d| d.friction),
                    static_coulomb: d.map_or(0.0, |d| d.friction),
                },
            };
            carrier = Some(b.add_joint(joint, body));
            pose = Isometry3::identity();
        } else if let Some(k) = carrier
            && body != Body::zero()
        {
            b.bodies[k] = b.bodies[k].lumped(&body.transformed(&pose));
        }
        b.add_frame(Frame {
            name: link.to_string(),
            parent: carrier,
            placement: pose,
        });
        for &j in children.get(link).into_iter().flatten().rev() {
            let child_pose = pose * pose_xyz_rpy(*j.origin.xyz, *j.origin.rpy);
            let child = j.child.link.as_str();
            let entry = match j.joint_type {
                T::Fixed => (child, None, carrier, child_pose, (depth.0, depth.1 + 1)),
                T::Prismatic => (
                    child,
                    Some((j, JointKind::Prismatic)),
                    carrier,
                    child_pose,
                    (depth.0 + 1, 0),
                ),
                _ => (
                    child,
                    Some((j, JointKind::Revolute)),
                    carrier,
                    child_pose,
                    (depth.0 + 1, 0),
                ),
            };
            stack.push(entry);
        }
    }
    if visited != robot.links.len() {
        let seen: std::collections::HashSet<&str> =
            b.frames.iter().map(|f| f.name.as_str()).collect();
        let j = robot
            .joints
            .iter()
            .find(|j| !seen.contains(j.child.link.as_str()))
            .map_or("?", |j| j.name.as_str());
        return Err(ModelError::invalid(
            src,
            j,
            "parent",
            format!("not connected to the root link `{root}`: kinematic loop"),
        ));
    }
    b.ee_frame = Some(deepest.0.to_string());
    Ok(b)
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;

    /// A small tree: base ─j1→ l1 ─j2 (prismatic)→ l2, l1 ─fixed→ l1b (with a
    /// rotated inertial), l1 ─j3 (continuous)→ l3; base ─fixed→ mount.
    const TREE: &str = r#"<?xml version="1.0"?>
<robot name="tree">
  <link name="base">
    <inertial><mass value="5"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
  </link>
  <link name="l1">
    <inertial>
      <origin xyz="0 0 0.5"/>
      <mass value="1"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <link name="l1b">
    <inertial>
      <origin xyz="0.1 0 0" rpy="1.5707963267948966 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.025"/>
    </inertial>
  </link>
  <link name="l2">
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.3"/></inertial>
  </link>
  <link name="l3"/>
  <link name="mount"/>
  <joint name="j1" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="l1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="2"/>
    <dynamics damping="0.5" friction="0.25"/>
  </joint>
  <joint name="f1" type="fixed">
    <origin xyz="0 0 1" rpy="0 0 1.5707963267948966"/>
    <parent link="l1"/>
    <child link="l1b"/>
  </joint>
  <joint type="prismatic" name="j2">
    <origin xyz="0 0 1"/>
    <parent link="l1"/>
    <child link="l2"/>
    <axis xyz="1 0 0"/>
  </joint>
  <joint name="j3" type="continuous">
    <origin xyz="0 1 0"/>
    <parent link="l1"/>
    <child link="l3"/>
    <axis xyz="0 1 0"/>
    <limit effort="3" velocity="4"/>
  </joint>
  <joint name="mount_joint" type="fixed">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="mount"/>
  </joint>
</robot>
"#;

    fn rx(a: f64) -> Matrix3<f64> {
        let (c, s) = (a.cos(), a.sin());
        Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    }
    fn rz(a: f64) -> Matrix3<f64> {
        let (c, s) = (a.cos(), a.sin());
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    #[test]
    fn tree_with_fixed_joints_is_merged() {
        let m = load_urdf_str(TREE, "tree.urdf").unwrap().build().unwrap();
        let names: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["j1", "j2", "j3"]);
        assert_eq!(
            m.joints.iter().map(|j| j.parent).collect::<Vec<_>>(),
            [None, Some(0), Some(0)]
        );
        assert_eq!(m.joints[1].kind, JointKind::Prismatic);
        // limits and friction
        let l = m.joints[0].limits;
        assert_eq!(
            (l.lower, l.upper, l.velocity, l.effort),
            (-1.0, 1.0, 2.0, 10.0)
        );
        assert_eq!(m.joints[0].friction.viscous, 0.5);
        assert_eq!(m.joints[0].friction.coulomb, 0.25);
        assert_eq!(m.joints[1].limits, JointLimits::default());
        let l = m.joints[2].limits;
        assert_eq!(
            (l.lower, l.upper, l.velocity, l.effort),
            (f64::NEG_INFINITY, f64::INFINITY, 4.0, 3.0)
        );
        // body 0 = l1 + l1b lumped; l1b's inertial is rotated by rpy and by f1
        let r = rz(FRAC_PI_2) * rx(FRAC_PI_2);
        let com_b = Vector3::new(0.0, 0.0, 1.0) + rz(FRAC_PI_2) * Vector3::new(0.1, 0.0, 0.0);
        let i_b = r * Matrix3::from_diagonal(&Vector3::new(0.01, 0.02, 0.025)) * r.transpose();
        let com = (Vector3::new(0.0, 0.0, 0.5) + com_b * 2.0) / 3.0;
        let shift = |d: Vector3<f64>, m: f64| {
            (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * m
        };
        let inertia = Matrix3::from_diagonal(&Vector3::new(0.1, 0.1, 0.05))
            + shift(Vector3::new(0.0, 0.0, 0.5) - com, 1.0)
            + i_b
            + shift(com_b - com, 2.0);
        let b = &m.bodies[0];
        assert_eq!(b.mass, 3.0);
        assert!((b.com - com).norm() < 1e-15, "{}", b.com);
        assert!((b.inertia_com - inertia).abs().max() < 1e-15);
        // a massless body with inertia is legal; the base's inertia is ignored
        assert_eq!(m.bodies[1].mass, 0.0);
        assert_eq!(m.bodies[1].inertia_com[(2, 2)], 0.3);
        assert_eq!(m.bodies[2], Body::zero());
        assert!((m.total_mass() - 3.0).abs() < 1e-15);
        // every link is a frame
        let f = &m.frames[m.frame_index("l1b").unwrap()];
        assert_eq!(f.parent, Some(0));
        assert!((f.placement.translation.vector - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
        let f = &m.frames[m.frame_index("mount").unwrap()];
        assert_eq!(f.parent, None);
        assert_eq!(m.frames.len(), 6);
        // deepest link: two moving joints, first in depth-first order
        assert_eq!(m.frames[m.ee_frame].name, "l2");
    }

    /// Each case: (from, to, line marker, message fragments).
    #[test]
    fn bad_urdfs_name_file_line_item_and_field() {
        let cases: &[(&str, &str, &str, &[&str])] = &[
            (
                r#"type="revolute""#,
                r#"type="ball""#,
                r#"name="j1""#,
                &["j1", "type", "unknown joint type `ball`"],
            ),
            (
                r#"type="prismatic""#,
                r#"type="floating""#,
                r#"name="j2""#,
                &["j2", "type", "floating"],
            ),
            (
                r#"type="continuous""#,
                r#"type="planar""#,
                r#"name="j3""#,
                &["j3", "type", "planar"],
            ),
            (
                r#"<axis xyz="1 0 0"/>"#,
                r#"<axis xyz="0 0 0"/>"#,
                r#"name="j2""#,
                &["j2", "axis", "zero"],
            ),
            (
                r#"<axis xyz="1 0 0"/>"#,
                r#"<axis xyz="1 1 0"/>"#,
                r#"name="j2""#,
                &["j2", "axis", "unit"],
            ),
            (
                r#"<axis xyz="1 0 0"/>"#,
                r#"<axis xyz="nan 0 0"/>"#,
                r#"name="j2""#,
                &["j2", "axis"],
            ),
            (
                r#"ixx="0.1""#,
                r#"ixx="-0.1""#,
                r#"name="l1""#,
                &["l1", "inertia", "positive semi-definite"],
            ),
            (
                r#"ixx="0.01""#,
                r#"ixx="0.1""#,
                r#"name="l1b""#,
                &["l1b", "inertia", "triangle"],
            ),
            (
                r#"<mass value="1"/>"#,
                r#"<mass value="-1"/>"#,
                r#"name="l1""#,
                &["l1", "mass", "negative (-1)"],
            ),
            (
                r#"<mass value="1"/>"#,
                r#"<mass value="NaN"/>"#,
                r#"name="l1""#,
                &["l1", "mass", "not finite"],
            ),
            (
                r#"<origin xyz="0 1 0"/>"#,
                r#"<origin xyz="0 nan 0"/>"#,
                r#"name="j3""#,
                &["j3", "origin", "not finite"],
            ),
            (
                r#"<parent link="l1"/>
    <child link="l2"/>"#,
                r#"<parent link="nowhere"/>
    <child link="l2"/>"#,
                r#"name="j2""#,
                &["j2", "parent", "unknown link `nowhere`"],
            ),
            (
                r#"<child link="l3"/>"#,
                r#"<child link="lost"/>"#,
                r#"name="j3""#,
                &["j3", "child", "unknown link"],
            ),
            (
                r#"<link name="l3"/>"#,
                r#"<link name="l3"/><link name="stray"/>"#,
                r#"name="stray""#,
                &["stray", "two root"],
            ),
            // l1 → l2 → l1: a loop cut off from the root
            (
                r#"<parent link="base"/>
    <child link="l1"/>"#,
                r#"<parent link="l2"/>
    <child link="l1"/>"#,
                r#"name="j1""#,
                &["j1", "parent", "kinematic loop"],
            ),
            (
                r#"<child link="l3"/>"#,
                r#"<child link="l2"/>"#,
                r#"name="j3""#,
                &["j3", "child", "already the child"],
            ),
            (
                r#"<link name="l3"/>"#,
                r#"<link name="l3"/><link name="l3"/>"#,
                r#"name="l3""#,
                &["l3", "duplicate"],
            ),
            (
                r#"<limit lower="-1" upper="1""#,
                r#"<limit lower="1" upper="-1""#,
                r#"name="j1""#,
                &["j1", "limit"],
            ),
            (
                r#"damping="0.5""#,
                r#"damping="-0.5""#,
                r#"name="j1""#,
                &["j1", "friction.viscous"],
            ),
        ];
        for (from, to, marker, fragments) in cases {
            assert!(TREE.contains(from), "{from}");
            let text = TREE.replacen(from, to, 1);
            let e = load_urdf_str(&text, "bad.urdf")
                .map(|_| ())
                .expect_err(to)
                .to_string();
            let line = text.lines().position(|l| l.contains(marker)).unwrap() + 1;
            assert!(
                e.starts_with(&format!("bad.urdf:{line}: ")),
                "line {line} expected: {e}"
            );
            for f in *fragments {
                assert!(e.contains(f), "expected `{f}` in: {e}");
            }
        }
        // XML syntax errors name the file
        let e = load_urdf_str(
            "<robot name='x'>\n<link name='a' name='b'/></robot>",
            "bad.urdf",
        )
        .unwrap_err();
        assert!(
            matches!(e, ModelError::Parse { .. }) && e.to_string().starts_with("bad.urdf:2: "),
            "{e}"
        );
        let e = load_urdf_str("<robot name='x'><link name='a'></robot>", "bad.urdf").unwrap_err();
        assert!(
            e.to_string().starts_with("bad.urdf: not a valid URDF"),
            "{e}"
        );
        // a missing file names the file
        let e = load_urdf(Path::new("no/such.urdf"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("no/such.urdf: cannot read"), "{e}");
    }

    #[test]
    fn extension_element_accepts_triangle_violations() {
        let bad = TREE.replacen(r#"ixx="0.01""#, r#"ixx="0.1""#, 1);
        assert!(load_urdf_str(&bad, "x.urdf").is_err());
        let ok = bad.replacen(
            "<robot name=\"tree\">",
            "<robot name=\"tree\">\n<torqueloop skip_triangle_inequality=\"true\"/>",
            1,
        );
        let b = load_urdf_str(&ok, "x.urdf").unwrap();
        assert!(b.skip_triangle_inequality);
        assert!(b.build().is_ok());
        let typo = ok.replacen("\"true\"/>", "\"yes\"/>", 1);
        let e = load_urdf_str(&typo, "x.urdf").unwrap_err().to_string();
        assert!(
            e.starts_with("x.urdf:3: torqueloop: skip_triangle_inequality: "),
            "{e}"
        );
    }

    #[test]
    fn deep_nesting_is_rejected_before_the_parser_recurses() {
        // 30 000 levels overflowed the main thread's stack in urdf-rs
        let n = 30_000;
        let text = format!(
            "<robot name=\"x\">\n{}{}</robot>",
            "<a>".repeat(n),
            "</a>".repeat(n)
        );
        let e = load_urdf_str(&text, "deep.urdf").unwrap_err().to_string();
        assert!(
            e.starts_with("deep.urdf:2: not a valid URDF: elements are nested more than 256"),
            "{e}"
        );
        // comments, CDATA, declarations, self-closing tags and quoted `>`
        // do not count
        let ok = format!(
            "<?xml version=\"1.0\"?><!DOCTYPE robot><robot name=\"a>b\">{}<!-- <x> --><![CDATA[<y>]]></robot>",
            "<link name='l'/>".repeat(1000)
        );
        assert!(check_nesting(&ok, "x").is_ok());
        let at_limit = format!(
            "{}{}",
            "<a>".repeat(MAX_XML_DEPTH),
            "</a>".repeat(MAX_XML_DEPTH)
        );
        assert!(check_nesting(&at_limit, "x").is_ok());
        let over = format!("<b>{at_limit}</b>");
        assert!(check_nesting(&over, "x").is_err());
    }

    #[test]
    fn many_unterminated_tags_are_scanned_in_linear_time() {
        // `<joint` without any `>`: each start tag used to search to the end
        let text = "<joint ".repeat(200_000);
        let t = std::time::Instant::now();
        assert!(load_urdf_str(&text, "x.urdf").is_err());
        assert!(
            t.elapsed() < std::time::Duration::from_secs(5),
            "{:?}",
            t.elapsed()
        );
    }

    #[test]
    fn element_lines_skip_comments_and_transmissions() {
        let text = "<robot>\n<!-- <joint name=\"a\" type=\"ball\"> -->\n<transmission>\n<joint name=\"a\"/>\n\
                    </transmission>\n<joint\n  name='a' type=\"fixed\">\n</robot>";
        assert_eq!(
            element(text, "joint", "a").map(|(at, _)| line_at(text, at)),
            Some(6)
        );
        assert!(check_joint_types(text, "x").is_ok());
        assert_eq!(
            attribute(r#" xname="no" name = 'yes'"#, "name"),
            Some("yes")
        );
    }
}
