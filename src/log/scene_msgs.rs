//! The scene's ROS 2 message types: `tf2_msgs/msg/TFMessage` on
//! [`TOPIC_TF`] and `std_msgs/msg/String` (the URDF text) on
//! [`TOPIC_ROBOT_DESCRIPTION`], with their schemas. The writer registers
//! them; [`super::scene`] fills them.

use serde::{Deserialize, Serialize};

use super::ros::{Header, Quaternion};

pub const TOPIC_TF: &str = "/tf";
pub const TOPIC_ROBOT_DESCRIPTION: &str = "/robot_description";

const SEP: &str =
    "================================================================================\n";

/// `(schema name, ros2msg text)` of the scene's message types.
pub fn schemas() -> Vec<(&'static str, String)> {
    let tf = [
        TfMessage::DEF,
        "MSG: geometry_msgs/TransformStamped\n",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
        "MSG: std_msgs/Header\n",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
        "MSG: builtin_interfaces/Time\n",
        "int32 sec\nuint32 nanosec\n",
        "MSG: geometry_msgs/Transform\n",
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        "MSG: geometry_msgs/Vector3\n",
        "float64 x\nfloat64 y\nfloat64 z\n",
        "MSG: geometry_msgs/Quaternion\n",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ];
    let mut text = String::new();
    for (i, part) in tf.iter().enumerate() {
        // Every "MSG:" line starts a new section.
        if i > 0 && part.starts_with("MSG: ") {
            text.push_str(SEP);
        }
        text.push_str(part);
    }
    vec![
        (TfMessage::NAME, text),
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
