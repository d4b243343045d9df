//! The 3D scene of a run: the robot description and the link transforms.
//!
//! * [`robot_urdf`] writes a URDF of a [`Model`] as loaded (URDF or DH,
//!   payload lumped), with primitive visuals (a sphere per moving joint, a
//!   cylinder from every link's origin to each child's), so Foxglove's 3D
//!   panel draws the arm without meshes. Its links are the model's frames
//!   (URDF robots keep their link names; DH robots get `dh_frame_k`), its
//!   root link is [`WORLD_FRAME`].
//! * [`TfTree`] turns the placements of one forward-kinematics pass into a
//!   `tf2_msgs/msg/TFMessage` with one `parent link → child link`
//!   transform per URDF joint, fixed ones included (as
//!   `robot_state_publisher` computes them from the same URDF).
//! * The message types: `tf2_msgs/msg/TFMessage` on [`TOPIC_TF`],
//!   `std_msgs/msg/String` (the URDF text) on [`TOPIC_ROBOT_DESCRIPTION`].
//!
//! Nothing here runs in a real-time loop: the recorder computes the
//! transforms from the logged q (decimated to [`TF_MAX_RATE_HZ`]).

use std::fmt::Write as _;

use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::ros::{Header, Quaternion, Time, WORLD_FRAME};
pub use super::scene_msgs::{
    RosString, TOPIC_ROBOT_DESCRIPTION, TOPIC_TF, TfMessage, Transform, TransformStamped,
    Vector3Msg, schemas,
};
use crate::dynamics::Data;
use crate::dynamics::spatial::Se3;
use crate::model::{JointKind, Model};

/// Highest rate of `/tf` in the log and the live view [Hz]: what a person
/// can see; the joint states keep the full rate.
pub const TF_MAX_RATE_HZ: f64 = 60.0;

/// Every `stride` plant ticks a `/tf` message: the smallest stride that
/// keeps the rate ≤ [`TF_MAX_RATE_HZ`].
pub fn tf_stride(rate_hz: f64) -> u64 {
    if rate_hz.is_finite() && rate_hz > 0.0 {
        (rate_hz / TF_MAX_RATE_HZ).ceil().max(1.0) as u64
    } else {
        1
    }
}

/// Where a URDF link hangs: the moving joint whose body carries it (None:
/// the world) and its fixed pose in that joint's frame.
#[derive(Clone, Debug)]
enum Edge {
    /// Moving joint `k`: `li_m_i[k]` from the link of its parent.
    Joint(usize),
    /// A fixed link: frame `f` of the model.
    Frame(usize),
}

/// The link tree of a model: the link name of every moving joint's frame
/// and the fixed links, with their parents.
#[derive(Clone, Debug)]
pub struct TfTree {
    /// Link carried by the frame of joint k.
    joint_links: Vec<String>,
    /// (parent link, child link, edge) per URDF joint, parents first.
    edges: Vec<(String, String, Edge)>,
    msg: TfMessage,
}

fn is_identity(p: &Isometry3<f64>) -> bool {
    p.translation.vector.norm() < 1e-12 && p.rotation.angle() < 1e-12
}

impl TfTree {
    /// The tree of `model`: joint k's link is the frame at its origin
    /// (a URDF's child link) or, without one, `<joint>_link`; every other
    /// frame is a fixed link on its joint's link (or on the world).
    pub fn of(model: &Model) -> Self {
        let n = model.dof();
        let mut link_frame: Vec<Option<usize>> = vec![None; n];
        for (f, fr) in model.frames.iter().enumerate() {
            if let Some(k) = fr.parent
                && link_frame[k].is_none()
                && is_identity(&fr.placement)
            {
                link_frame[k] = Some(f);
            }
        }
        let joint_links: Vec<String> = (0..n)
            .map(|k| match link_frame[k] {
                Some(f) => model.frames[f].name.clone(),
                None => format!("{}_link", model.joints[k].name),
            })
            .collect();
        let parent_link = |p: Option<usize>| match p {
            Some(j) => joint_links[j].clone(),
            None => WORLD_FRAME.to_string(),
        };
        let mut edges = Vec::new();
        // Joints come parents first in a model.
        for (k, j) in model.joints.iter().enumerate() {
            edges.push((
                parent_link(j.parent),
                joint_links[k].clone(),
                Edge::Joint(k),
            ));
        }
        for (f, fr) in model.frames.iter().enumerate() {
            let is_link = fr.parent.is_some_and(|k| link_frame[k] == Some(f));
            let is_world = fr.parent.is_none() && fr.name == WORLD_FRAME;
            if !is_link && !is_world {
                edges.push((parent_link(fr.parent), fr.name.clone(), Edge::Frame(f)));
            }
        }
        let msg = TfMessage {
            transforms: edges
                .iter()
                .map(|(p, c, _)| TransformStamped {
                    header: Header {
                        stamp: Time::default(),
                        frame_id: p.clone(),
                    },
                    child_frame_id: c.clone(),
                    transform: Transform::default(),
                })
                .collect(),
        };
        Self {
            joint_links,
            edges,
            msg,
        }
    }

    /// The link names of the moving joints' frames.
    pub fn joint_links(&self) -> &[String] {
        &self.joint_links
    }

    /// `(parent, child)` of every transform, in message order.
    pub fn pairs(&self) -> impl Iterator<Item = (&str, &str)> {
        self.edges.iter().map(|(p, c, _)| (p.as_str(), c.as_str()))
    }

    /// The transforms at the placements of `data` (after
    /// [`crate::dynamics::forward_kinematics`]) stamped `stamp`; reuses
    /// the message's allocations.
    pub fn update(&mut self, data: &Data, stamp: Time) -> &TfMessage {
        for (t, (_, _, edge)) in self.msg.transforms.iter_mut().zip(&self.edges) {
            let m = match edge {
                Edge::Joint(k) => data.li_m_i[*k],
                Edge::Frame(f) => data.frames[*f].1,
            };
            t.header.stamp = stamp;
            t.transform = transform_of(&m);
        }
        &self.msg
    }
}

/// The recorder's side of the scene: the robot description written once,
/// `/tf` every [`tf_stride`] ticks (and at the final state) from the
/// placements of the recorder's own forward kinematics of the logged q.
#[derive(Clone, Debug)]
pub struct SceneTrack {
    tree: TfTree,
    urdf: String,
    stride: u64,
    period_ns: u64,
}

impl SceneTrack {
    pub fn new(model: &Model, rate_hz: f64, period_ns: u64) -> Self {
        Self {
            tree: TfTree::of(model),
            urdf: robot_urdf(model),
            stride: tf_stride(rate_hz),
            period_ns,
        }
    }

    /// The generated URDF.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }

    /// Write `/robot_description` (and the URDF as an attachment).
    pub fn write_description<W: std::io::Write + std::io::Seek>(
        &self,
        log: &mut super::writer::McapLog<W>,
        now_ns: u64,
    ) -> Result<(), super::writer::LogError> {
        log.write_robot_description(&self.urdf, now_ns)?;
        log.attach(
            "robot_description.urdf",
            "application/xml",
            self.urdf.as_bytes(),
            0,
        )
    }

    /// After the forward kinematics of state `seq` into `data`: its `/tf`
    /// if `seq` is on the stride or `last`.
    pub fn state<W: std::io::Write + std::io::Seek>(
        &mut self,
        data: &Data,
        seq: u64,
        last: bool,
        publish_ns: u64,
        log: &mut super::writer::McapLog<W>,
    ) -> Result<(), super::writer::LogError> {
        if !seq.is_multiple_of(self.stride) && !last {
            return Ok(());
        }
        let stamp = Time::from_ns(seq.saturating_mul(self.period_ns));
        let msg = self.tree.update(data, stamp);
        log.write_tf(msg, seq, publish_ns)
    }
}

fn transform_of(m: &Se3) -> Transform {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m.rot));
    Transform {
        translation: Vector3Msg {
            x: m.trans.x,
            y: m.trans.y,
            z: m.trans.z,
        },
        rotation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn xyz(v: &Vector3<f64>) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

fn rpy(r: &Rotation3<f64>) -> String {
    // URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll), nalgebra's convention.
    let (r, p, y) = r.euler_angles();
    format!("{r} {p} {y}")
}

/// The rotation taking the z axis to the direction of `d`.
fn z_to(d: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::rotation_between(&Vector3::z(), d)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
}

/// A URDF of `model` with primitive visuals (see the module
/// documentation): the robot description of the log and the live view.
pub fn robot_urdf(model: &Model) -> String {
    let tree = TfTree::of(model);
    // The arm's size sets the thickness of its drawing.
    let reach: f64 = model
        .joints
        .iter()
        .map(|j| j.placement.translation.vector.norm())
        .chain(
            model
                .frames
                .iter()
                .map(|f| f.placement.translation.vector.norm()),
        )
        .sum();
    let radius = (0.03 * reach).clamp(0.005, 0.06);
    // Children of every link: the origins of the links hung on it.
    let mut children: std::collections::BTreeMap<&str, Vec<Vector3<f64>>> = Default::default();
    for (p, c, edge) in &tree.edges {
        let offset = match edge {
            Edge::Joint(k) => model.joints[*k].placement.translation.vector,
            Edge::Frame(f) => model.frames[*f].placement.translation.vector,
        };
        children.entry(p.as_str()).or_default().push(offset);
        children.entry(c.as_str()).or_default();
    }
    let moving: std::collections::BTreeSet<&str> =
        tree.joint_links.iter().map(String::as_str).collect();
    let mut s = String::new();
    let _ = writeln!(s, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        s,
        "<!-- Generated by torqueloop {} from the plant model {:?} (fingerprint {:016x}): \
         the model's kinematics with primitive visuals. -->",
        env!("CARGO_PKG_VERSION"),
        model.name,
        model.fingerprint()
    );
    let _ = writeln!(s, "<robot name=\"{}\">", xml_escape(&model.name));
    let material = |s: &mut String, name: &str, rgba: &str| {
        let _ = writeln!(
            s,
            "      <material name=\"{name}\"><color rgba=\"{rgba}\"/></material>"
        );
    };
    let mut links: Vec<&str> = vec![WORLD_FRAME];
    links.extend(tree.edges.iter().map(|(_, c, _)| c.as_str()));
    for link in links {
        let _ = writeln!(s, "  <link name=\"{}\">", xml_escape(link));
        if moving.contains(link) {
            let _ = writeln!(s, "    <visual>");
            let _ = writeln!(
                s,
                "      <geometry><sphere radius=\"{}\"/></geometry>",
                1.3 * radius
            );
            material(&mut s, "joint", "0.85 0.45 0.1 1");
            let _ = writeln!(s, "    </visual>");
        }
        for d in children.get(link).into_iter().flatten() {
            let len = d.norm();
            if len < 1e-6 {
                continue;
            }
            let mid = d * 0.5;
            let _ = writeln!(s, "    <visual>");
            let _ = writeln!(
                s,
                "      <origin xyz=\"{}\" rpy=\"{}\"/>",
                xyz(&mid),
                rpy(&z_to(d))
            );
            let _ = writeln!(
                s,
                "      <geometry><cylinder radius=\"{radius}\" length=\"{len}\"/></geometry>"
            );
            material(&mut s, "link", "0.75 0.75 0.8 1");
            let _ = writeln!(s, "    </visual>");
        }
        let _ = writeln!(s, "  </link>");
    }
    for (p, c, edge) in &tree.edges {
        let (name, kind, placement, axis, limits) = match edge {
            Edge::Joint(k) => {
                let j = &model.joints[*k];
                let kind = match (
                    j.kind,
                    j.limits.lower.is_finite() && j.limits.upper.is_finite(),
                ) {
                    (JointKind::Revolute, true) => "revolute",
                    (JointKind::Revolute, false) => "continuous",
                    (JointKind::Prismatic, _) => "prismatic",
                };
                (
                    j.name.clone(),
                    kind,
                    j.placement,
                    Some(j.axis),
                    Some(j.limits),
                )
            }
            Edge::Frame(f) => (
                format!("{}_fixed", model.frames[*f].name),
                "fixed",
                model.frames[*f].placement,
                None,
                None,
            ),
        };
        let rot: Matrix3<f64> = *placement.rotation.to_rotation_matrix().matrix();
        let _ = writeln!(
            s,
            "  <joint name=\"{}\" type=\"{kind}\">",
            xml_escape(&name)
        );
        let _ = writeln!(s, "    <parent link=\"{}\"/>", xml_escape(p));
        let _ = writeln!(s, "    <child link=\"{}\"/>", xml_escape(c));
        let _ = writeln!(
            s,
            "    <origin xyz=\"{}\" rpy=\"{}\"/>",
            xyz(&placement.translation.vector),
            rpy(&Rotation3::from_matrix_unchecked(rot))
        );
        if let Some(a) = axis {
            let _ = writeln!(s, "    <axis xyz=\"{}\"/>", xyz(&a));
        }
        if let Some(l) = limits.filter(|_| kind != "continuous") {
            let fin = |v: f64, d: f64| if v.is_finite() { v } else { d };
            let _ = writeln!(
                s,
                "    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>",
                fin(l.lower, -1e3),
                fin(l.upper, 1e3),
                fin(l.effort, 1e6),
                fin(l.velocity, 1e6)
            );
        }
        let _ = writeln!(s, "  </joint>");
    }
    let _ = writeln!(s, "</robot>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics;
    use crate::log::ros;
    use crate::model::robot_file::load_model;
    use std::path::Path;

    fn robot(name: &str) -> Model {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs/robots")
            .join(name);
        load_model(&p).unwrap()
    }

    /// Chains the transforms of `msg` from the world to `link`.
    fn world_pose(msg: &TfMessage, link: &str) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        let mut cur = link.to_string();
        while cur != WORLD_FRAME {
            let t = msg
                .transforms
                .iter()
                .find(|t| t.child_frame_id == cur)
                .unwrap_or_else(|| panic!("no parent of {cur}"));
            let r = t.transform.rotation;
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z));
            let v = t.transform.translation;
            pose = Isometry3::from_parts(nalgebra::Translation3::new(v.x, v.y, v.z), q) * pose;
            cur = t.header.frame_id.clone();
        }
        pose
    }

    #[test]
    fn chained_transforms_give_the_forward_kinematics_of_every_frame() {
        for name in ["panda.toml", "puma560.toml", "planar2r.toml", "ur5.toml"] {
            let m = robot(name);
            let mut d = Data::new(&m);
            let q: Vec<f64> = (0..m.dof()).map(|k| 0.3 + 0.2 * k as f64).collect();
            dynamics::forward_kinematics(&m, &mut d, &q);
            let mut tree = TfTree::of(&m);
            let msg = tree.update(&d, Time::from_ns(5)).clone();
            // Every child has one parent.
            let mut kids: Vec<&str> = msg
                .transforms
                .iter()
                .map(|t| t.child_frame_id.as_str())
                .collect();
            kids.sort();
            let n = kids.len();
            kids.dedup();
            assert_eq!(kids.len(), n, "{name}: a frame with two parents");
            for (f, fr) in m.frames.iter().enumerate() {
                if fr.name == WORLD_FRAME {
                    continue;
                }
                let p = world_pose(&msg, &fr.name);
                let o = &d.o_m_f[f];
                assert!(
                    (p.translation.vector - o.trans).norm() < 1e-9,
                    "{name} {}",
                    fr.name
                );
                let r = p.rotation.to_rotation_matrix();
                assert!((r.matrix() - o.rot).norm() < 1e-9, "{name} {}", fr.name);
            }
            assert!(msg.transforms.iter().all(|t| t.header.stamp.nanosec == 5));
            // CDR round trip.
            let back: TfMessage = ros::decode(&ros::encode(&msg).unwrap()).unwrap();
            assert_eq!(back, msg);
        }
    }

    #[test]
    fn the_generated_urdf_loads_back_as_the_same_kinematics() {
        for name in ["panda.toml", "puma560.toml"] {
            let m = robot(name);
            let urdf = robot_urdf(&m);
            let dir = std::env::temp_dir().join(format!("torqueloop-scene-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join(format!("{name}.urdf"));
            std::fs::write(&path, &urdf).unwrap();
            let parsed = urdf_rs::read_from_string(&urdf).unwrap();
            let tree = TfTree::of(&m);
            assert_eq!(parsed.joints.len(), tree.pairs().count(), "{name}");
            for (p, c) in tree.pairs() {
                assert!(
                    parsed
                        .joints
                        .iter()
                        .any(|j| j.parent.link == p && j.child.link == c),
                    "{name}: {p} → {c}"
                );
            }
            assert!(urdf.contains("<cylinder") && urdf.contains("<sphere"));
            // The URDF's own forward kinematics (joint origins and axes)
            // puts the end effector where the model does.
            let q: Vec<f64> = (0..m.dof()).map(|k| 0.1 * (k as f64 + 1.0)).collect();
            let mut d = Data::new(&m);
            dynamics::forward_kinematics(&m, &mut d, &q);
            let ee = &m.frames[m.ee_frame].name;
            let mut pose = Isometry3::identity();
            let mut cur = ee.clone();
            while cur != WORLD_FRAME {
                let j = parsed.joints.iter().find(|j| j.child.link == cur).unwrap();
                let o = &j.origin;
                let r = Rotation3::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]);
                let t = nalgebra::Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]);
                let mut local = Isometry3::from_parts(t, UnitQuaternion::from_rotation_matrix(&r));
                if let Some(k) = m.joint_index(&j.name) {
                    let a = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                    let motion = match j.joint_type {
                        urdf_rs::JointType::Prismatic => {
                            Isometry3::translation(a.x * q[k], a.y * q[k], a.z * q[k])
                        }
                        _ => Isometry3::rotation(a * q[k]),
                    };
                    local *= motion;
                }
                pose = local * pose;
                cur = j.parent.link.clone();
            }
            let o = &d.o_m_f[m.ee_frame];
            assert!((pose.translation.vector - o.trans).norm() < 1e-9, "{name}");
            std::fs::remove_dir_all(&dir).ok();
        }
    }

    #[test]
    fn tf_is_decimated_to_at_most_60_hz() {
        assert_eq!(tf_stride(1000.0), 17);
        assert_eq!(tf_stride(10_000.0), 167);
        assert_eq!(tf_stride(50.0), 1);
        assert!(1000.0 / tf_stride(1000.0) as f64 <= TF_MAX_RATE_HZ);
    }
}
