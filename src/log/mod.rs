//! The run log: MCAP files with ROS 2 messages in CDR.
//!
//! * [`ros`]: the message types, their `ros2msg` schemas and the CDR
//!   encoding; the topic names.
//! * [`events`]: [`events::EventKind`], the names of the `/events` topic's
//!   kinds, shared by the recorder that writes them and `analyze`.
//! * [`writer`]: [`writer::McapLog`], the recorder's MCAP writer (chunked,
//!   zstd on the writer's own thread, indexed, chunks closed at least every
//!   100 ms so a killed recorder loses at most that much).
//! * [`scene`]: the 3D scene — the robot description (a URDF with
//!   primitive visuals generated from the model) and `/tf`.
//! * [`tracking`]: what the plots need beyond the raw topics — the
//!   tracking error (q_d − q per command), the Cartesian error and the
//!   effort limits.
//! * [`markers`]: scene primitives for the 3D panel (target, end-effector
//!   path, contact planes) as `visualization_msgs/msg/MarkerArray`.
//! * [`reader`]: streaming reading of a log (finalized, unfinished or cut
//!   mid-chunk) and allocation-free CDR views of its messages.
//!
//! Nothing here runs in a real-time loop: the loops hand POD records to
//! [`crate::ipc::telemetry`], the recorder process turns them into messages.

pub mod events;
pub mod markers;
pub mod reader;
pub mod ros;
pub mod scene;
pub mod scene_msgs;
pub mod tracking;
pub mod writer;
