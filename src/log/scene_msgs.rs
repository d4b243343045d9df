//! The scene's ROS 2 message types: `tf2_msgs/msg/TFMessage` on
//! [`TOPIC_TF`] and `std_msgs/msg/String` (the URDF text) on
//! [`TOPIC_ROBOT_DESCRIPTION`], with their schemas. The writer registers
//! them; [`super::scene`] fills them.

use serde::{Deserialize, Serialize};

use super::ros::{HEADER_DEF, Header, Quaternion, TIME_DEF, VECTOR3_DEP, with_deps};

pub const TOPIC_TF: &str = "/tf";
pub const TOPIC_ROBOT_DESCRIPTION: &str = "/robot_description";

/// `(schema name, ros2msg text)` of the scene's message types.
pub fn schemas() -> Vec<(&'static str, String)> {
    let tf = with_deps(
        TfMessage::DEF,
        &[
            (
                "geometry_msgs/TransformStamped",
                "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
            ),
            ("std_msgs/Header", HEADER_DEF),
            ("builtin_interfaces/Time", TIME_DEF),
            (
                "geometry_msgs/Transform",
                "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            ),
            VECTOR3_DEP,
            (
                "geometry_msgs/Quaternion",
                "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
            ),
        ],
    );
    vec![
        (TfMessage::NAME, tf),
        (RosString::NAME, RosString::DEF.to_string()),
    ]
}

/// `geometry_msgs/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3Msg {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3Msg,
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    pub const NAME: &'static str = "tf2_msgs/msg/TFMessage";
    const DEF: &'static str = "geometry_msgs/TransformStamped[] transforms\n";
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RosString {
    pub data: String,
}

impl RosString {
    pub const NAME: &'static str = "std_msgs/msg/String";
    const DEF: &'static str = "string data\n";
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::ros::SEP;

    #[test]
    fn schemas_name_every_dependency() {
        let s = schemas();
        let tf = &s[0].1;
        for dep in [
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ] {
            assert!(tf.contains(&format!("{SEP}MSG: {dep}\n")), "{dep}");
        }
        assert!(tf.starts_with("geometry_msgs/TransformStamped[] transforms\n"));
    }

    /// The text `with_deps` builds is the one the hand-written sections
    /// gave before, section by section.
    #[test]
    fn tf_schema_text_is_exact() {
        let s = schemas();
        let expected = [
            "geometry_msgs/TransformStamped[] transforms\n",
            "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
            "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n",
            "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
            "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
            "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        ];
        assert_eq!(s[0].0, "tf2_msgs/msg/TFMessage");
        assert_eq!(s[0].1, expected.join(SEP));
        assert_eq!(s[1], ("std_msgs/msg/String", "string data\n".to_string()));
    }
}
