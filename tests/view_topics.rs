//! The topics the recorder derives for the panels (`log::tracking`,
//! `log::markers`), checked against the raw topics of the same log: the
//! tracking error is q_d − q of the same state, bit for bit; the Cartesian
//! error is the target minus `/ee_pose`; the effort limits are the plant
//! model's; the markers show the target, a bounded path and the planes.

mod common;

use std::collections::BTreeMap;

use torqueloop::log::markers::{
    MarkerArray, PATH_POINTS, TOPIC_SCENE_MARKERS, action, marker_type,
};
use torqueloop::log::ros::{self, JointState, PoseStamped};
use torqueloop::log::scene::tf_stride;
use torqueloop::log::tracking::{
    TOPIC_EE_ERROR, TOPIC_EFFORT_LIMITS, TOPIC_TRACKING_ERROR, Vector3Stamped,
};
use torqueloop::process::recorder::record_lockstep_in_process;

#[derive(Default)]
struct Log {
    q: BTreeMap<u64, JointState>,
    q_d: BTreeMap<u64, JointState>,
    error: BTreeMap<u64, JointState>,
    ee: BTreeMap<u64, PoseStamped>,
    target: BTreeMap<u64, PoseStamped>,
    ee_error: BTreeMap<u64, Vector3Stamped>,
    limits: Vec<(u64, JointState)>,
    markers: Vec<(u64, MarkerArray)>,
}

fn read(path: &std::path::Path) -> Log {
    let bytes = std::fs::read(path).unwrap();
    let mut l = Log::default();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let k = m.sequence as u64;
        match m.channel.topic.as_str() {
            ros::TOPIC_JOINT_STATES => {
                l.q.insert(k, ros::decode(&m.data).unwrap());
            }
            ros::TOPIC_REFERENCE_JOINT_STATES => {
                l.q_d.insert(k, ros::decode(&m.data).unwrap());
            }
            ros::TOPIC_EE_POSE => {
                l.ee.insert(k, ros::decode(&m.data).unwrap());
            }
            ros::TOPIC_REFERENCE_EE_POSE => {
                l.target.insert(k, ros::decode(&m.data).unwrap());
            }
            TOPIC_TRACKING_ERROR => {
                assert_eq!(m.log_time, k * 1_000_000);
                assert!(l.error.insert(k, ros::decode(&m.data).unwrap()).is_none());
            }
            TOPIC_EE_ERROR => {
                l.ee_error.insert(k, ros::decode(&m.data).unwrap());
            }
            TOPIC_EFFORT_LIMITS => l.limits.push((m.log_time, ros::decode(&m.data).unwrap())),
            TOPIC_SCENE_MARKERS => l.markers.push((m.log_time, ros::decode(&m.data).unwrap())),
            _ => {}
        }
    }
    l
}

#[test]
fn tracking_error_is_q_d_minus_q_of_the_same_state_and_the_scene_has_target_path_and_planes() {
    let dir = common::scratch_dir("view-topics");
    // A Cartesian reference with a contact plane.
    let exp = common::lockstep_experiment("panda_impedance_wall", 1.5);
    assert_eq!(exp.period_ns, 1_000_000, "the checks assume 1 kHz");
    let out = dir.join("wall.mcap");
    let (_, stats) = record_lockstep_in_process(&exp, &out, 0.0).unwrap();
    assert!(stats.complete);
    assert_eq!(stats.tracking_unmatched, 0, "every command found its state");
    let l = read(&out);
    let ticks = exp.ticks;
    // One error per command, every state answered in lockstep.
    assert_eq!(l.error.len() as u64, ticks + 1);
    assert_eq!(l.q_d.len(), l.error.len());
    let names: Vec<String> = exp
        .plant_model
        .joints
        .iter()
        .map(|j| j.name.clone())
        .collect();
    let mut largest = 0.0f64;
    for (k, e) in &l.error {
        let (q, r) = (&l.q[k], &l.q_d[k]);
        assert_eq!(e.name, names);
        assert_eq!(e.header.stamp, q.header.stamp);
        for j in 0..names.len() {
            // Bit for bit: the same subtraction of the same numbers.
            assert_eq!(
                e.position[j].to_bits(),
                (r.position[j] - q.position[j]).to_bits(),
                "state {k} joint {j}"
            );
            assert_eq!(
                e.velocity[j].to_bits(),
                (r.velocity[j] - q.velocity[j]).to_bits()
            );
            largest = largest.max(e.position[j].abs());
        }
    }
    assert!(
        largest > 0.0,
        "an error that is never non-zero tests nothing"
    );
    // The Cartesian error: target − FK(q) of the same state.
    assert_eq!(l.ee_error.len(), l.target.len());
    assert!(!l.ee_error.is_empty());
    for (k, v) in &l.ee_error {
        let (x, p) = (&l.target[k].pose.position, &l.ee[k].pose.position);
        assert_eq!(v.header.frame_id, "world");
        assert_eq!(v.vector.x.to_bits(), (x.x - p.x).to_bits(), "{k}");
        assert_eq!(v.vector.y.to_bits(), (x.y - p.y).to_bits(), "{k}");
        assert_eq!(v.vector.z.to_bits(), (x.z - p.z).to_bits(), "{k}");
    }
    // Effort limits: state 0, every second, the final state.
    let want: Vec<f64> = exp
        .plant_model
        .joints
        .iter()
        .map(|j| j.limits.effort)
        .collect();
    let times: Vec<u64> = l.limits.iter().map(|(t, _)| *t).collect();
    assert_eq!(times, [0, 1_000_000_000, ticks * 1_000_000]);
    for (_, js) in &l.limits {
        assert_eq!(js.effort, want);
        assert_eq!(js.name, names);
    }
    // Markers: on the /tf stride and at the final state.
    let stride = tf_stride(exp.rate_hz);
    let n = ticks / stride + 1 + u64::from(!ticks.is_multiple_of(stride));
    assert_eq!(l.markers.len() as u64, n);
    let mut touched = false;
    for (i, (t, a)) in l.markers.iter().enumerate() {
        let ns: Vec<&str> = a.markers.iter().map(|m| m.ns.as_str()).collect();
        assert_eq!(
            ns,
            ["target", "ee_path", "contact_plane", "contact_normal"],
            "{t}"
        );
        let path = &a.markers[1];
        assert_eq!(path.r#type, marker_type::LINE_STRIP);
        assert_eq!(path.points.len(), (i + 1).min(PATH_POINTS), "bounded");
        // The newest point is the end effector at that state.
        let k = t / 1_000_000;
        let p = &l.ee[&k].pose.position;
        let last = path.points.last().unwrap();
        assert_eq!((last.x, last.y, last.z), (p.x, p.y, p.z), "{k}");
        // The target: the latest command's the recorder had (in-process
        // lockstep: the one answering the state before), none at first.
        let x = &a.markers[0].pose.position;
        match l.target.range(..k).next_back() {
            Some((_, t)) => {
                let t = t.pose.position;
                assert_eq!(a.markers[0].action, action::ADD, "{k}");
                assert_eq!((t.x, t.y, t.z), (x.x, x.y, x.z), "{k}");
            }
            None => assert_eq!(a.markers[0].action, action::DELETE, "{k}"),
        }
        let plane = &a.markers[2];
        assert_eq!(plane.r#type, marker_type::CUBE);
        let cfg = &exp.environment.planes[0];
        assert_eq!(
            [
                plane.pose.position.x,
                plane.pose.position.y,
                plane.pose.position.z
            ],
            [cfg.point.x, cfg.point.y, cfg.point.z]
        );
        touched |= plane.color.r > 0.8;
    }
    assert!(touched, "the tool presses on the wall at some point");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_joint_reference_has_the_tracking_error_but_no_cartesian_error_nor_target() {
    let dir = common::scratch_dir("view-topics-joint");
    let exp = common::lockstep_experiment("planar2r_quintic_computed_torque", 0.3);
    let out = dir.join("joint.mcap");
    record_lockstep_in_process(&exp, &out, 0.0).unwrap();
    let l = read(&out);
    assert_eq!(l.error.len() as u64, exp.ticks + 1);
    assert!(l.ee_error.is_empty());
    let a = &l.markers.last().unwrap().1;
    let ns: Vec<&str> = a.markers.iter().map(|m| m.ns.as_str()).collect();
    assert_eq!(ns, ["ee_path"]);
    std::fs::remove_dir_all(dir).ok();
}
