//! The ROS 2 messages of a torqueloop log, their `ros2msg` schema texts and
//! their CDR encoding (little-endian XCDR1 with the 4-byte encapsulation
//! header, as ROS 2 / rosbag2 write it) through the `cdr` crate.
//!
//! Standard types (read by Foxglove, PlotJuggler, `ros2 bag`, Python's
//! `mcap-ros2-support` without plugins): `sensor_msgs/msg/JointState`,
//! `geometry_msgs/msg/PoseStamped`. Project types live in the package
//! `torqueloop_msgs`; their definitions travel in the schema records, so
//! the same readers decode them too.
//!
//! | topic                      | type                                 |
//! |----------------------------|--------------------------------------|
//! | `/joint_states`            | sensor_msgs/msg/JointState (q, q̇, applied τ) |
//! | `/reference/joint_states`  | sensor_msgs/msg/JointState (q_d, q̇_d, commanded τ) |
//! | `/ee_pose`                 | geometry_msgs/msg/PoseStamped (FK of q) |
//! | `/reference/ee_pose`       | geometry_msgs/msg/PoseStamped (Cartesian target) |
//! | `/timing/plant`            | torqueloop_msgs/msg/PlantTiming      |
//! | `/timing/controller`       | torqueloop_msgs/msg/ControllerTiming |
//! | `/controller/status`       | torqueloop_msgs/msg/ControllerStatus |
//! | `/events`                  | torqueloop_msgs/msg/Event            |
//! | `/histograms`              | torqueloop_msgs/msg/Histogram        |
//! | `/controller/tau_ext_estimate` | sensor_msgs/msg/JointState (effort: the momentum observer's τ_ext, runs with `[observer]`) |
//! | `/sensor/wrench`           | geometry_msgs/msg/WrenchStamped (the `[sensor]`'s reading, its frame) |
//! | `/contact`                 | torqueloop_msgs/msg/Contact (true contact per plane) |
//! | `/reference/wrench`        | geometry_msgs/msg/WrenchStamped (a force law's reference, world) |
//! | `/plant/tau_ext`           | sensor_msgs/msg/JointState (effort: the plant's true τ_ext = Σ J_cᵀ F_c, runs with contact planes) |
//!
//! Time base: every message's `header.stamp` and MCAP log time is plant
//! time (`seq · period` of the state it belongs to, from 0); MCAP publish
//! time is the `CLOCK_MONOTONIC` ns at which the loop published it.

use serde::{Deserialize, Serialize};

/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// MCAP schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP header profile.
pub const PROFILE: &str = "ros2";

pub const TOPIC_JOINT_STATES: &str = "/joint_states";
pub const TOPIC_REFERENCE_JOINT_STATES: &str = "/reference/joint_states";
pub const TOPIC_EE_POSE: &str = "/ee_pose";
pub const TOPIC_REFERENCE_EE_POSE: &str = "/reference/ee_pose";
pub const TOPIC_PLANT_TIMING: &str = "/timing/plant";
pub const TOPIC_CONTROLLER_TIMING: &str = "/timing/controller";
pub const TOPIC_CONTROLLER_STATUS: &str = "/controller/status";
pub const TOPIC_EVENTS: &str = "/events";
pub const TOPIC_HISTOGRAMS: &str = "/histograms";
pub const TOPIC_TAU_EXT_ESTIMATE: &str = "/controller/tau_ext_estimate";
pub const TOPIC_SENSOR_WRENCH: &str = "/sensor/wrench";
pub const TOPIC_CONTACT: &str = "/contact";
pub const TOPIC_REFERENCE_WRENCH: &str = "/reference/wrench";
pub const TOPIC_PLANT_TAU_EXT: &str = "/plant/tau_ext";

/// Frame id of poses (the model's world frame).
pub const WORLD_FRAME: &str = "world";

pub(crate) const SEP: &str =
    "================================================================================\n";

pub(crate) const TIME_DEF: &str = "int32 sec\nuint32 nanosec\n";
pub(crate) const HEADER_DEF: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";

/// The `ros2msg` text of a message: its own definition, then each
/// dependency after a separator line and `MSG: name`.
pub(crate) fn with_deps(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, def) in deps {
        s.push_str(SEP);
        s.push_str("MSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(def);
    }
    s
}

/// `(schema name, ros2msg text)` of every message type in a log.
pub fn schemas() -> Vec<(&'static str, String)> {
    let header_deps = [
        ("std_msgs/Header", HEADER_DEF),
        ("builtin_interfaces/Time", TIME_DEF),
    ];
    vec![
        (
            JointState::NAME,
            with_deps(
                "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
                &header_deps,
            ),
        ),
        (
            PoseStamped::NAME,
            with_deps(
                "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
                &[
                    header_deps[0],
                    header_deps[1],
                    (
                        "geometry_msgs/Pose",
                        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                    ),
                    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
                    (
                        "geometry_msgs/Quaternion",
                        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
                    ),
                ],
            ),
        ),
        (PlantTiming::NAME, PlantTiming::DEF.to_string()),
        (ControllerTiming::NAME, ControllerTiming::DEF.to_string()),
        (ControllerStatus::NAME, ControllerStatus::DEF.to_string()),
        (Event::NAME, Event::DEF.to_string()),
        (Histogram::NAME, Histogram::DEF.to_string()),
        (
            WrenchStamped::NAME,
            with_deps(
                "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
                &[
                    header_deps[0],
                    header_deps[1],
                    (
                        "geometry_msgs/Wrench",
                        "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n",
                    ),
                    VECTOR3_DEP,
                ],
            ),
        ),
        (Contact::NAME, with_deps(Contact::DEF, &[VECTOR3_DEP])),
    ]
}

pub(crate) const VECTOR3_DEP: (&str, &str) =
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");

/// `builtin_interfaces/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the start of the run.
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    pub fn to_ns(self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + self.nanosec as u64
    }

    pub fn to_secs(self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl JointState {
    pub const NAME: &'static str = "sensor_msgs/msg/JointState";
}

/// `geometry_msgs/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

impl PoseStamped {
    pub const NAME: &'static str = "geometry_msgs/msg/PoseStamped";
}

/// `geometry_msgs/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vector3 {
    pub fn from_array(v: [f64; 3]) -> Self {
        Self {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

/// `geometry_msgs/Wrench`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    pub force: Vector3,
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    pub header: Header,
    pub wrench: Wrench,
}

impl WrenchStamped {
    pub const NAME: &'static str = "geometry_msgs/msg/WrenchStamped";
}

/// Contact planes a [`Contact`] message has room for (the telemetry's).
pub const CONTACT_SLOTS: usize = crate::ipc::telemetry::MAX_CONTACTS;

/// `torqueloop_msgs/msg/Contact`: the plant's true contact with each
/// plane of the experiment's `[[environment.plane]]` at one state (what a
/// simulation knows and a sensor does not). Fixed size, no strings: the
/// planes' touching frames are in the run metadata (`contact_frames`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    /// The state's sequence number.
    pub seq: u64,
    /// Planes (the first `count` entries are valid).
    pub count: u32,
    /// Bit i: plane i in contact.
    pub active: u32,
    pub in_contact: [bool; CONTACT_SLOTS],
    /// Penetration δ [m]; negative: the distance to the surface.
    pub penetration: [f64; CONTACT_SLOTS],
    /// Normal force F_n ≥ 0 [N].
    pub normal_force: [f64; CONTACT_SLOTS],
    /// Force of the plane on the robot, world [N].
    pub force: [Vector3; CONTACT_SLOTS],
}

impl Contact {
    pub const NAME: &'static str = "torqueloop_msgs/msg/Contact";
    const DEF: &'static str = "\
# The plant's true contact with the planes of [[environment.plane]] (file
# order; the first `count` entries are valid) at one state.
uint64 seq
uint32 count
# bit i: plane i in contact
uint32 active
bool[4] in_contact
# penetration [m]; negative: the distance to the surface
float64[4] penetration
# normal force F_n >= 0 [N]
float64[4] normal_force
# force of the plane on the robot, world [N]
geometry_msgs/Vector3[4] force
";
}

/// `torqueloop_msgs/msg/PlantTiming`: one plant tick.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantTiming {
    /// Sequence number of the state published at the end of the tick.
    pub seq: u64,
    pub scheduled_ns: u64,
    pub woken_ns: u64,
    pub done_ns: u64,
    /// woken − scheduled.
    pub lateness_ns: i64,
    /// done − woken (command intake, integration, publish).
    pub compute_ns: i64,
    /// Command publish − publish of the state it answers; −1: no command.
    pub round_trip_ns: i64,
    /// `seq` of the state the applied command answered; −1: missed.
    pub answered_seq: i64,
    /// No fresh command for this tick (the controller missed its deadline).
    pub missed: bool,
    /// The plant woke after the next deadline had already passed.
    pub overrun: bool,
    pub safe_mode: bool,
    pub saturated: bool,
    /// `StateMsg::flags` of the published state.
    pub state_flags: u32,
    /// Plant event bits of the tick.
    pub events: u32,
}

impl PlantTiming {
    pub const NAME: &'static str = "torqueloop_msgs/msg/PlantTiming";
    const DEF: &'static str = "\
# One plant tick of a torqueloop run. Times: CLOCK_MONOTONIC ns.
uint64 seq
uint64 scheduled_ns
uint64 woken_ns
uint64 done_ns
int64 lateness_ns
int64 compute_ns
int64 round_trip_ns
int64 answered_seq
bool missed
bool overrun
bool safe_mode
bool saturated
uint32 state_flags
uint32 events
";
}

/// `torqueloop_msgs/msg/ControllerTiming`: one controller answer.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerTiming {
    /// The controller's record number (0, 1, ... per controller process).
    pub seq: u64,
    /// The state it answered.
    pub answers_seq: u64,
    pub state_published_ns: u64,
    pub received_ns: u64,
    pub sent_ns: u64,
    /// received − state published.
    pub receive_latency_ns: i64,
    /// sent − received (reference, control law, publish).
    pub compute_ns: i64,
}

impl ControllerTiming {
    pub const NAME: &'static str = "torqueloop_msgs/msg/ControllerTiming";
    const DEF: &'static str = "\
# One controller answer of a torqueloop run. Times: CLOCK_MONOTONIC ns.
uint64 seq
uint64 answers_seq
uint64 state_published_ns
uint64 received_ns
uint64 sent_ns
int64 receive_latency_ns
int64 compute_ns
";
}

/// `torqueloop_msgs/msg/ControllerStatus`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerStatus {
    pub answers_seq: u64,
    pub saturated: bool,
    pub singular: bool,
    pub nonfinite_guard: bool,
    pub ik_failed: bool,
    pub tracks_orientation: bool,
    /// The state it answered was flagged safe mode by the plant.
    pub plant_safe_mode: bool,
    /// Yoshikawa manipulability √det(J Jᵀ) (0 if not computed).
    pub manipulability: f64,
    pub command_flags: u32,
}

impl ControllerStatus {
    pub const NAME: &'static str = "torqueloop_msgs/msg/ControllerStatus";
    const DEF: &'static str = "\
# Status of one controller answer.
uint64 answers_seq
bool saturated
bool singular
bool nonfinite_guard
bool ik_failed
bool tracks_orientation
bool plant_safe_mode
float64 manipulability
uint32 command_flags
";
}

/// `torqueloop_msgs/msg/Event`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Plant tick (state seq) the event belongs to.
    pub tick: u64,
    /// Plant time [s].
    pub t_plant: f64,
    /// "plant", "controller" or "recorder".
    pub source: String,
    /// The name of an [`EventKind`](super::events::EventKind) (or, from a
    /// loop process's own report, another name).
    pub kind: String,
    pub detail: String,
}

impl Event {
    pub const NAME: &'static str = "torqueloop_msgs/msg/Event";
    const DEF: &'static str = "\
# Something that happened during a run (start, end, drop, safe mode, ...).
uint64 tick
float64 t_plant
string source
string kind
string detail
";
}

/// `torqueloop_msgs/msg/Histogram`: a latency histogram snapshot.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    pub source: String,
    pub metric: String,
    pub count: u64,
    pub min_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub p9999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
    /// The full histogram, HdrHistogram V2 encoding (values in ns).
    pub hdr_v2: Vec<u8>,
}

impl Histogram {
    /// The message for `stats` of `source`'s `metric`, with the histogram's
    /// V2 encoding (values in ns; the fields in µs).
    pub fn from_stats(
        source: &str,
        metric: &str,
        s: &crate::rt::LatencyStats,
        hdr_v2: Vec<u8>,
    ) -> Self {
        let us = |v: u64| v as f64 / 1e3;
        Self {
            source: source.to_string(),
            metric: metric.to_string(),
            count: s.count,
            min_us: us(s.min_ns),
            p50_us: us(s.p50_ns),
            p90_us: us(s.p90_ns),
            p99_us: us(s.p99_ns),
            p999_us: us(s.p999_ns),
            p9999_us: us(s.p9999_ns),
            max_us: us(s.max_ns),
            mean_us: s.mean_ns / 1e3,
            hdr_v2,
        }
    }

    pub const NAME: &'static str = "torqueloop_msgs/msg/Histogram";
    const DEF: &'static str = "\
# A latency histogram of one loop metric, recorded in the loop process.
string source
string metric
uint64 count
float64 min_us
float64 p50_us
float64 p90_us
float64 p99_us
float64 p999_us
float64 p9999_us
float64 max_us
float64 mean_us
# HdrHistogram V2 encoding of the whole histogram (values in ns)
uint8[] hdr_v2
";
}

/// A message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrError(String);

/// Encode `msg` as CDR (little endian, with encapsulation header) into
/// `out`, replacing its contents (reuses the allocation).
pub fn encode_into<T: Serialize>(msg: &T, out: &mut Vec<u8>) -> Result<(), CdrError> {
    out.clear();
    cdr::serialize_into::<_, _, _, cdr::CdrLe>(&mut *out, msg, cdr::Infinite)
        .map_err(|e| CdrError(e.to_string()))
}

/// Encode `msg` as CDR into a new buffer.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut v = Vec::new();
    encode_into(msg, &mut v)?;
    Ok(v)
}

/// Decode a CDR message (either endianness, with encapsulation header).
pub fn decode<'de, T: Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, CdrError> {
    cdr::deserialize::<T>(bytes).map_err(|e| CdrError(e.to_string()))
}

/// Topic of [`ParameterEstimate`] (only in logs of laws that estimate
/// parameters).
pub const TOPIC_PARAMETER_ESTIMATE: &str = "/controller/parameter_estimate";

/// `torqueloop_msgs/msg/ParameterEstimate`: the inertial parameters a
/// control law estimates online, one message per controller answer.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParameterEstimate {
    /// Plant time of the state answered.
    pub header: Header,
    pub answers_seq: u64,
    /// `"<joint>.<parameter>"` (parameters `m, mc_x, mc_y, mc_z, I_xx,
    /// I_xy, I_yy, I_xz, I_yz, I_zz` of each estimated body).
    pub name: Vec<String>,
    /// The estimate `â_k` the torque answering this state used.
    pub estimate: Vec<f64>,
    /// The law's error signal at the state (`s = q̃̇ + Λ q̃`).
    pub sliding: Vec<f64>,
    /// `V = ½ sᵀ M(q) s + ½ ãᵀ Γ⁻¹ ã` (recorder, plant's model).
    pub lyapunov: f64,
    /// `½ sᵀ M(q) s`.
    pub lyapunov_kinetic: f64,
    /// `½ ãᵀ Γ⁻¹ ã`.
    pub lyapunov_parameter: f64,
}

impl ParameterEstimate {
    pub const NAME: &'static str = "torqueloop_msgs/msg/ParameterEstimate";
    pub const DEF: &'static str = "\
# The inertial parameters a control law estimates online (law = \"adaptive\"),
# one message per controller answer; header.stamp is the plant time of the
# state answered.
std_msgs/Header header
uint64 answers_seq
# \"<joint>.<parameter>\", the parameters m, mc_x, mc_y, mc_z, I_xx, I_xy, I_yy,
# I_xz, I_yz, I_zz of each estimated body (first moment and inertia about the
# body frame origin, in that frame)
string[] name
# the estimate the torque answering this state used
float64[] estimate
# the law's error signal at the state: s = dq - dq_d + Lambda (q - q_d)
float64[] sliding
# Slotine-Li Lyapunov function V = 1/2 s^T M(q) s + 1/2 e^T Gamma^-1 e,
# e = estimate - true parameters, computed by the recorder with the plant's
# model (parameters with Gamma = 0 left out); NaN if it cannot be computed
float64 lyapunov
float64 lyapunov_kinetic
float64 lyapunov_parameter
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_state_has_ros2_cdr_layout() {
        let m = JointState {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "ab".into(),
            },
            name: vec!["j1".into()],
            position: vec![0.5],
            velocity: vec![],
            effort: vec![],
        };
        let b = encode(&m).unwrap();
        // Encapsulation: CDR little endian.
        assert_eq!(&b[..4], &[0x00, 0x01, 0x00, 0x00]);
        // stamp.sec, stamp.nanosec
        assert_eq!(&b[4..12], &[1, 0, 0, 0, 2, 0, 0, 0]);
        // frame_id: length 3 (with the terminating NUL), "ab\0"
        assert_eq!(&b[12..19], &[3, 0, 0, 0, b'a', b'b', 0]);
        // name[]: 1 element, padded to 4 bytes first: offset 19 → 20.
        assert_eq!(&b[20..24], &[1, 0, 0, 0]);
        assert_eq!(&b[24..31], &[3, 0, 0, 0, b'j', b'1', 0]);
        // position[]: count at 32 (aligned to 4), doubles aligned to 8
        // relative to the end of the encapsulation header.
        assert_eq!(&b[32..36], &[1, 0, 0, 0]);
        let off = 4 + (36 - 4usize).div_ceil(8) * 8;
        assert_eq!(f64::from_le_bytes(b[off..off + 8].try_into().unwrap()), 0.5);
        let back: JointState = decode(&b).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn every_type_round_trips() {
        let p = PoseStamped {
            header: Header {
                stamp: Time::from_ns(1_500_000_000),
                frame_id: WORLD_FRAME.into(),
            },
            pose: Pose {
                position: Point {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                orientation: Quaternion::default(),
            },
        };
        assert_eq!(decode::<PoseStamped>(&encode(&p).unwrap()).unwrap(), p);
        assert_eq!(p.header.stamp.to_ns(), 1_500_000_000);
        let t = PlantTiming {
            seq: 7,
            round_trip_ns: -1,
            missed: true,
            ..Default::default()
        };
        assert_eq!(decode::<PlantTiming>(&encode(&t).unwrap()).unwrap(), t);
        let h = Histogram {
            metric: "x".into(),
            hdr_v2: vec![1, 2, 3],
            ..Default::default()
        };
        assert_eq!(decode::<Histogram>(&encode(&h).unwrap()).unwrap(), h);
        let e = Event {
            kind: "drop".into(),
            ..Default::default()
        };
        assert_eq!(decode::<Event>(&encode(&e).unwrap()).unwrap(), e);
        let w = WrenchStamped {
            header: Header {
                stamp: Time::from_ns(3),
                frame_id: "tcp".into(),
            },
            wrench: Wrench {
                force: Vector3::from_array([1.0, 2.0, 3.0]),
                torque: Vector3::from_array([4.0, 5.0, 6.0]),
            },
        };
        assert_eq!(decode::<WrenchStamped>(&encode(&w).unwrap()).unwrap(), w);
        let c = Contact {
            seq: 9,
            count: 2,
            active: 2,
            in_contact: [false, true, false, false],
            penetration: [-0.1, 1e-3, 0.0, 0.0],
            normal_force: [0.0, 10.0, 0.0, 0.0],
            force: [
                Vector3::default(),
                Vector3::from_array([0.0, 1.0, 10.0]),
                Vector3::default(),
                Vector3::default(),
            ],
        };
        let b = encode(&c).unwrap();
        // fixed arrays carry no length: 4 + 8 + 4 + 4 + 4 bools, then the
        // doubles aligned to 8 (from the end of the encapsulation header)
        assert_eq!(b.len(), 4 + 8 + 4 + 4 + 4 + 4 + (4 + 4 + 12) * 8);
        assert_eq!(decode::<Contact>(&b).unwrap(), c);
    }

    #[test]
    fn schemas_name_every_dependency() {
        let s = schemas();
        assert_eq!(s.len(), 9);
        let w = &s.iter().find(|(n, _)| *n == WrenchStamped::NAME).unwrap().1;
        assert!(
            w.contains("MSG: geometry_msgs/Wrench\n") && w.contains("MSG: geometry_msgs/Vector3\n")
        );
        let c = &s.iter().find(|(n, _)| *n == Contact::NAME).unwrap().1;
        assert!(
            c.contains("float64[4] normal_force") && c.contains("MSG: geometry_msgs/Vector3\n")
        );
        let js = &s.iter().find(|(n, _)| *n == JointState::NAME).unwrap().1;
        assert!(js.contains("MSG: std_msgs/Header") && js.contains("MSG: builtin_interfaces/Time"));
        let ps = &s.iter().find(|(n, _)| *n == PoseStamped::NAME).unwrap().1;
        for dep in [
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
        ] {
            assert!(ps.contains(&format!("MSG: {dep}\n")), "{dep}");
        }
    }
}
