//! Scene primitives for the 3D panel: `visualization_msgs/msg/MarkerArray`
//! on [`TOPIC_SCENE_MARKERS`], beside the robot of `log::scene`.
//!
//! Every message is self-contained (a viewer that joins late, or a replay
//! that seeks, sees the whole scene from one message), in frame
//! [`WORLD_FRAME`], stamped with the plant time of its state:
//!
//! | ns | type | what |
//! |---|---|---|
//! | `target` | SPHERE | the Cartesian target `x_d` of the latest command the recorder has (Cartesian references only; DELETE until the first one) |
//! | `ee_path` | LINE_STRIP | the end effector's recent path, the last [`PATH_POINTS`] positions at the marker rate |
//! | `contact_plane` | CUBE | each `[[environment.plane]]` as a thin square slab through its point, normal along z (red while in contact, grey else) |
//! | `contact_normal` | ARROW | each plane's outward normal from its point |
//!
//! Rate: every [`tf_stride`] plant ticks, like `/tf` (≤ 60 Hz), and at the
//! final state. The recorder writes them (never a loop); the path window
//! is a preallocated ring, so the work per message is bounded.
//!
//! The message definition is ROS 2 Humble's (and later: the `texture`,
//! `uv_coordinates` and `mesh_file` fields exist, empty), so `ros2 bag`
//! on Humble or Jazzy and Foxglove decode the same CDR bytes.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::ros::{
    HEADER_DEF, Header, Point, Pose, Quaternion, TIME_DEF, Time, VECTOR3_DEP, Vector3, WORLD_FRAME,
    with_deps,
};
use super::scene::tf_stride;
use super::writer::{LogError, McapLog};

pub const TOPIC_SCENE_MARKERS: &str = "/scene/markers";

/// Positions in the end-effector path (3 s at 60 Hz).
pub const PATH_POINTS: usize = 180;
/// Edge of a contact plane's drawn square [m].
pub const PLANE_SIZE: f64 = 1.0;
/// Thickness of a contact plane's slab [m].
pub const PLANE_THICKNESS: f64 = 0.002;
/// Length of a plane's normal arrow [m].
pub const NORMAL_LENGTH: f64 = 0.1;
/// Diameter of the target sphere [m].
pub const TARGET_DIAMETER: f64 = 0.03;
/// Width of the path line [m].
pub const PATH_WIDTH: f64 = 0.004;

/// `visualization_msgs/msg/Marker` types used here.
pub mod marker_type {
    pub const ARROW: i32 = 0;
    pub const CUBE: i32 = 1;
    pub const SPHERE: i32 = 2;
    pub const LINE_STRIP: i32 = 4;
}

/// `visualization_msgs/msg/Marker` actions used here.
pub mod action {
    pub const ADD: i32 = 0;
    pub const DELETE: i32 = 2;
}

/// `std_msgs/ColorRGBA`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// `builtin_interfaces/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// `sensor_msgs/CompressedImage` (always empty here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/UVCoordinate`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    pub u: f32,
    pub v: f32,
}

/// `visualization_msgs/MeshFile` (always empty here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/Marker` (ROS 2 Humble field order).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub r#type: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRgba,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UvCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

impl MarkerArray {
    pub const NAME: &'static str = "visualization_msgs/msg/MarkerArray";
}

/// The `ros2msg` text of [`MarkerArray`] with its dependencies.
pub fn schema() -> String {
    let deps: [(&str, &str); 12] = [
        (
            "visualization_msgs/Marker",
            "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
             int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
             int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
             int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
             std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
             geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
             builtin_interfaces/Duration lifetime\nbool frame_locked\n\
             geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\n\
             string texture_resource\nsensor_msgs/CompressedImage texture\n\
             visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n\
             string mesh_resource\nvisualization_msgs/MeshFile mesh_file\n\
             bool mesh_use_embedded_materials\n",
        ),
        ("std_msgs/Header", HEADER_DEF),
        ("builtin_interfaces/Time", TIME_DEF),
        (
            "geometry_msgs/Pose",
            "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        ),
        ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
        (
            "geometry_msgs/Quaternion",
            "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        ),
        VECTOR3_DEP,
        (
            "std_msgs/ColorRGBA",
            "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
        ),
        ("builtin_interfaces/Duration", TIME_DEF),
        (
            "sensor_msgs/CompressedImage",
            "std_msgs/Header header\nstring format\nuint8[] data\n",
        ),
        ("visualization_msgs/UVCoordinate", "float32 u\nfloat32 v\n"),
        (
            "visualization_msgs/MeshFile",
            "string filename\nuint8[] data\n",
        ),
    ];
    with_deps("visualization_msgs/Marker[] markers\n", &deps)
}

/// A contact plane as drawn: a point on it and its outward unit normal,
/// world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneShape {
    pub point: [f64; 3],
    pub normal: [f64; 3],
}

/// The rotation (x, y, z, w) taking the unit vector `from` to the unit
/// vector `n` (nalgebra's shortest-arc `rotation_between`); for `n = −from`
/// a half turn about `flip`, an axis ⟂ `from`.
fn rotation_to(
    from: nalgebra::Vector3<f64>,
    flip: nalgebra::Vector3<f64>,
    n: [f64; 3],
) -> Quaternion {
    let n = nalgebra::Vector3::from(n);
    let q = nalgebra::UnitQuaternion::rotation_between(&from, &n).unwrap_or_else(|| {
        nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(flip),
            std::f64::consts::PI,
        )
    });
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// The rotation taking the z axis (a CUBE slab's thin axis) to `n`.
fn z_to(n: [f64; 3]) -> Quaternion {
    rotation_to(nalgebra::Vector3::z(), nalgebra::Vector3::x(), n)
}

/// The rotation taking the x axis to `n` (an ARROW marker points along
/// its x axis).
fn x_to(n: [f64; 3]) -> Quaternion {
    rotation_to(nalgebra::Vector3::x(), nalgebra::Vector3::z(), n)
}

fn color(r: f32, g: f32, b: f32, a: f32) -> ColorRgba {
    ColorRgba { r, g, b, a }
}

const PLANE_FREE: ColorRgba = ColorRgba {
    r: 0.6,
    g: 0.6,
    b: 0.65,
    a: 0.5,
};
const PLANE_TOUCHED: ColorRgba = ColorRgba {
    r: 0.9,
    g: 0.2,
    b: 0.15,
    a: 0.6,
};

/// The recorder's marker track: the message (reused), the path ring, the
/// latest target.
#[derive(Clone, Debug)]
pub struct SceneMarkers {
    channel: u16,
    stride: u64,
    period_ns: u64,
    msg: MarkerArray,
    path: VecDeque<Point>,
    /// Index of the target, path and first plane marker in `msg.markers`.
    target: Option<usize>,
    path_at: usize,
    planes_at: usize,
    planes: usize,
    count: u64,
}

impl SceneMarkers {
    /// Registers [`TOPIC_SCENE_MARKERS`] on `log` for a run at `rate_hz`
    /// with `planes`; `cartesian`: the reference has a Cartesian target.
    pub fn create<W: std::io::Write + std::io::Seek>(
        log: &mut McapLog<W>,
        rate_hz: f64,
        period_ns: u64,
        cartesian: bool,
        planes: &[PlaneShape],
    ) -> Result<Self, LogError> {
        let channel = log.add_channel(TOPIC_SCENE_MARKERS, MarkerArray::NAME, &schema())?;
        let base = |ns: &str, id: i32, ty: i32| Marker {
            header: Header {
                stamp: Time::default(),
                frame_id: WORLD_FRAME.to_string(),
            },
            ns: ns.to_string(),
            id,
            r#type: ty,
            ..Marker::default()
        };
        let mut markers = Vec::new();
        let target = cartesian.then(|| {
            let mut m = base("target", 0, marker_type::SPHERE);
            m.scale = Vector3::from_array([TARGET_DIAMETER; 3]);
            m.color = color(0.84, 0.15, 0.16, 0.9);
            // Nothing to show before the first command.
            m.action = action::DELETE;
            markers.push(m);
            markers.len() - 1
        });
        let mut m = base("ee_path", 0, marker_type::LINE_STRIP);
        m.scale = Vector3::from_array([PATH_WIDTH, 0.0, 0.0]);
        m.color = color(0.12, 0.47, 0.71, 1.0);
        m.points = Vec::with_capacity(PATH_POINTS);
        markers.push(m);
        let path_at = markers.len() - 1;
        let planes_at = markers.len();
        for (i, p) in planes.iter().enumerate() {
            let mut m = base("contact_plane", i as i32, marker_type::CUBE);
            m.pose = Pose {
                position: Point {
                    x: p.point[0],
                    y: p.point[1],
                    z: p.point[2],
                },
                orientation: z_to(p.normal),
            };
            m.scale = Vector3::from_array([PLANE_SIZE, PLANE_SIZE, PLANE_THICKNESS]);
            m.color = PLANE_FREE;
            markers.push(m);
        }
        for (i, p) in planes.iter().enumerate() {
            let mut m = base("contact_normal", i as i32, marker_type::ARROW);
            m.pose = Pose {
                position: Point {
                    x: p.point[0],
                    y: p.point[1],
                    z: p.point[2],
                },
                orientation: x_to(p.normal),
            };
            // ARROW with a pose: scale = (length, shaft width, head width).
            m.scale = Vector3::from_array([NORMAL_LENGTH, 0.01, 0.02]);
            m.color = color(0.2, 0.7, 0.3, 1.0);
            markers.push(m);
        }
        Ok(Self {
            channel,
            stride: tf_stride(rate_hz),
            period_ns,
            msg: MarkerArray { markers },
            path: VecDeque::with_capacity(PATH_POINTS),
            target,
            path_at,
            planes_at,
            planes: planes.len(),
            count: 0,
        })
    }

    /// The latest command's Cartesian target (shown from the next message).
    pub fn target(&mut self, x_d: [f64; 3]) {
        if let Some(i) = self.target {
            self.msg.markers[i].action = action::ADD;
            self.msg.markers[i].pose.position = Point {
                x: x_d[0],
                y: x_d[1],
                z: x_d[2],
            };
        }
    }

    /// State `seq` with the end effector at `ee` and the planes in contact
    /// `contact_bits` (bit i: plane i): on the stride or `last`, the path
    /// gets the position and the message is written.
    #[allow(clippy::too_many_arguments)]
    pub fn state<W: std::io::Write + std::io::Seek>(
        &mut self,
        seq: u64,
        last: bool,
        ee: [f64; 3],
        contact_bits: u32,
        publish_ns: u64,
        log: &mut McapLog<W>,
    ) -> Result<(), LogError> {
        if !seq.is_multiple_of(self.stride) && !last {
            return Ok(());
        }
        if self.path.len() == PATH_POINTS {
            self.path.pop_front();
        }
        self.path.push_back(Point {
            x: ee[0],
            y: ee[1],
            z: ee[2],
        });
        let stamp = Time::from_ns(seq.saturating_mul(self.period_ns));
        for m in &mut self.msg.markers {
            m.header.stamp = stamp;
        }
        let path = &mut self.msg.markers[self.path_at].points;
        path.clear();
        path.extend(self.path.iter().copied());
        for i in 0..self.planes {
            let touched = i < 32 && contact_bits & (1 << i) != 0;
            self.msg.markers[self.planes_at + i].color =
                if touched { PLANE_TOUCHED } else { PLANE_FREE };
        }
        let n = self.count;
        self.count += 1;
        let t = seq.saturating_mul(self.period_ns);
        log.write_message(
            self.channel,
            TOPIC_SCENE_MARKERS,
            n,
            t,
            publish_ns,
            &self.msg,
        )
    }

    /// Messages written.
    pub fn count(&self) -> u64 {
        self.count
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::ros;
    use crate::log::writer::LogInfo;
    use std::io::Cursor;

    fn rotate(q: Quaternion, v: [f64; 3]) -> [f64; 3] {
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w, q.x, q.y, q.z,
        ));
        let r = q * nalgebra::Vector3::from(v);
        [r.x, r.y, r.z]
    }

    #[test]
    fn planes_and_normals_point_along_the_plane_normal() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        for n in [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, s, s],
            [-s, 0.0, -s],
        ] {
            let z = rotate(z_to(n), [0.0, 0.0, 1.0]);
            let x = rotate(x_to(n), [1.0, 0.0, 0.0]);
            for k in 0..3 {
                assert!((z[k] - n[k]).abs() < 1e-12, "{n:?}: z → {z:?}");
                assert!((x[k] - n[k]).abs() < 1e-12, "{n:?}: x → {x:?}");
            }
        }
    }

    #[test]
    fn markers_are_decimated_bounded_and_round_trip() {
        let info = LogInfo {
            period_ns: 1_000_000,
            joint_names: vec!["a".into()],
        };
        let mut log = McapLog::new(Cursor::new(Vec::new()), info).unwrap();
        let planes = [PlaneShape {
            point: [0.5, 0.0, 0.1],
            normal: [0.0, 0.0, 1.0],
        }];
        let mut m = SceneMarkers::create(&mut log, 1000.0, 1_000_000, true, &planes).unwrap();
        m.target([0.4, 0.1, 0.3]);
        let ticks = 17 * (PATH_POINTS as u64 + 20);
        for k in 0..=ticks {
            let bits = u32::from(k >= 17 * 5);
            m.state(k, k == ticks, [k as f64, 0.0, 0.0], bits, k, &mut log)
                .unwrap();
        }
        assert_eq!(m.count(), ticks / 17 + 1);
        let bytes = log.finish().unwrap().into_inner();
        let mut last = None;
        let mut n = 0;
        for msg in mcap::MessageStream::new(&bytes).unwrap() {
            let msg = msg.unwrap();
            if msg.channel.topic == TOPIC_SCENE_MARKERS {
                assert_eq!(
                    msg.channel.schema.as_ref().unwrap().name,
                    MarkerArray::NAME,
                    "schema"
                );
                let a: MarkerArray = ros::decode(&msg.data).unwrap();
                assert_eq!(a.markers.len(), 4, "target, path, plane, normal");
                n += 1;
                last = Some(a);
            }
        }
        assert_eq!(n, m.count());
        let a = last.unwrap();
        assert_eq!(a.markers[0].ns, "target");
        assert_eq!(a.markers[0].pose.position.z, 0.3);
        let path = &a.markers[1];
        assert_eq!(path.r#type, marker_type::LINE_STRIP);
        assert_eq!(path.points.len(), PATH_POINTS, "bounded window");
        assert_eq!(path.points.last().unwrap().x, ticks as f64, "newest last");
        assert_eq!(a.markers[2].r#type, marker_type::CUBE);
        assert_eq!(a.markers[2].color, PLANE_TOUCHED);
        assert_eq!(a.markers[3].r#type, marker_type::ARROW);
        assert!(a.markers.iter().all(|m| m.header.frame_id == WORLD_FRAME));
        assert_eq!(a.markers[0].header.stamp.to_ns(), ticks * 1_000_000);
    }

    #[test]
    fn the_schema_names_every_dependency_once() {
        let s = schema();
        assert!(s.starts_with("visualization_msgs/Marker[] markers\n"));
        for dep in [
            "visualization_msgs/Marker",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/Vector3",
            "std_msgs/ColorRGBA",
            "builtin_interfaces/Duration",
            "sensor_msgs/CompressedImage",
            "visualization_msgs/UVCoordinate",
            "visualization_msgs/MeshFile",
        ] {
            assert_eq!(s.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep}");
        }
    }
}
