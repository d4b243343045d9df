//! The live view (`run --live`) with a real WebSocket client: the Python
//! Foxglove client `tools/live_client.py` (`websockets` and the CDR decoder
//! of `mcap-ros2-support`, in the venv it makes) connects during realtime
//! runs. What it receives must be what the log holds, and a viewer that
//! stalls or disconnects must cost the log nothing.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use torqueloop::log::markers::{MarkerArray, TOPIC_SCENE_MARKERS};
use torqueloop::log::ros::{self, JointState};
use torqueloop::log::scene::{RosString, TOPIC_ROBOT_DESCRIPTION, TOPIC_TF, TfMessage};
use torqueloop::log::tracking::TOPIC_TRACKING_ERROR;

const RATE_HZ: f64 = 1000.0;
const DURATION_S: f64 = 3.0;

/// A port nobody listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start_run(exp: &Path, out: &Path, json_dir: &Path, live: Option<u16>) -> Child {
    let mut args: Vec<String> = vec![
        "run".into(),
        exp.display().to_string(),
        "--clock".into(),
        "realtime".into(),
        "--duration".into(),
        DURATION_S.to_string(),
        "--rate".into(),
        RATE_HZ.to_string(),
        "--out".into(),
        out.display().to_string(),
        "--json-dir".into(),
        json_dir.display().to_string(),
    ];
    if let Some(p) = live {
        args.extend(["--live".into(), format!("127.0.0.1:{p}")]);
    }
    Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(&args)
        .current_dir(std::env::temp_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("torqueloop runs")
}

fn start_client(port: u16, topics: &[&str], out: &Path, extra: &[&str]) -> Child {
    let script = common::repo_path("tools/live_client.py");
    let mut c = Command::new("python3");
    c.arg(&script).arg(format!("ws://127.0.0.1:{port}"));
    for t in topics {
        c.args(["--topic", t]);
    }
    c.arg("--out").arg(out).args(extra);
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs tools/live_client.py (the CI machine has Python 3)")
}

struct Finished {
    stdout: String,
    recorder: serde_json::Value,
    plant: serde_json::Value,
}

fn finish(run: Child, json_dir: &Path) -> Finished {
    let out = run.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "run failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    let read = |name: &str| -> serde_json::Value {
        let p = json_dir.join(name);
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
    };
    Finished {
        stdout,
        recorder: read("recorder.json"),
        plant: read("plant.json"),
    }
}

fn client_rows(client: Child, out: &Path) -> (Vec<serde_json::Value>, serde_json::Value) {
    let o = client.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "live_client failed\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(out).unwrap();
    let mut rows: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary = rows.pop().expect("a summary line")["summary"].clone();
    (rows, summary)
}

/// The log is complete: every state of the run once, nothing dropped.
fn assert_log_complete(f: &Finished, log: &Path) -> u64 {
    let r = &f.recorder;
    assert_eq!(r["complete"], true, "{r}");
    assert_eq!(r["plant"]["dropped"], 0, "{r}");
    assert_eq!(r["controller"]["dropped"], 0, "{r}");
    let bytes = std::fs::read(log).unwrap();
    let mut seqs = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == ros::TOPIC_JOINT_STATES {
            seqs.push(m.sequence as u64);
        }
    }
    let ticks = (RATE_HZ * DURATION_S) as u64;
    assert_eq!(seqs, (0..=ticks).collect::<Vec<_>>(), "every state once");
    f.plant["summary"]["missed_commands"].as_u64().unwrap()
}

#[test]
fn a_live_viewer_receives_the_logs_joint_states_tf_and_robot_description() {
    let _serial = common::serial();
    let dir = common::scratch_dir("live-view");
    let (exp, _) = common::experiment_copy(
        &dir,
        "panda_opspace_circle.toml",
        "live",
        common::NO_WATCHDOG,
    );
    let log = dir.join("live.mcap");
    let port = free_port();
    let run = start_run(&exp, &log, &dir.join("json"), Some(port));
    let rx = dir.join("rx.jsonl");
    let topics = [
        ros::TOPIC_JOINT_STATES,
        TOPIC_TF,
        TOPIC_ROBOT_DESCRIPTION,
        "/decimated/joint_states",
        TOPIC_TRACKING_ERROR,
        TOPIC_SCENE_MARKERS,
    ];
    let client = start_client(port, &topics, &rx, &[]);
    let f = finish(run, &dir.join("json"));
    let (rows, summary) = client_rows(client, &rx);
    assert_log_complete(&f, &log);
    assert!(
        f.stdout.contains("record: live view: 1 connections"),
        "{}",
        f.stdout
    );
    let live = &f.recorder["live"];
    assert_eq!(live["queue_dropped"], 0, "{live}");
    // The advertisements name the log's channels and their twins.
    let advertised: Vec<&str> = summary["advertised"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    for t in topics {
        assert!(
            advertised.contains(&t),
            "{t} not advertised: {advertised:?}"
        );
    }
    // The log's messages by topic and header stamp.
    let bytes = std::fs::read(&log).unwrap();
    let mut positions = BTreeMap::<u64, Vec<f64>>::new();
    let mut tfs = BTreeMap::<u64, TfMessage>::new();
    let mut urdf = None;
    let mut references = BTreeMap::<u64, Vec<f64>>::new();
    let mut errors = BTreeMap::<u64, Vec<f64>>::new();
    let mut markers = BTreeMap::<u64, MarkerArray>::new();
    let mut logged = BTreeMap::<String, u64>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *logged.entry(m.channel.topic.clone()).or_default() += 1;
        match m.channel.topic.as_str() {
            ros::TOPIC_JOINT_STATES => {
                let js: JointState = ros::decode(&m.data).unwrap();
                positions.insert(js.header.stamp.to_ns(), js.position);
            }
            ros::TOPIC_REFERENCE_JOINT_STATES => {
                let js: JointState = ros::decode(&m.data).unwrap();
                references.insert(js.header.stamp.to_ns(), js.position);
            }
            TOPIC_TRACKING_ERROR => {
                let js: JointState = ros::decode(&m.data).unwrap();
                errors.insert(js.header.stamp.to_ns(), js.position);
            }
            TOPIC_SCENE_MARKERS => {
                let a: MarkerArray = ros::decode(&m.data).unwrap();
                markers.insert(a.markers[0].header.stamp.to_ns(), a);
            }
            TOPIC_TF => {
                let tf: TfMessage = ros::decode(&m.data).unwrap();
                tfs.insert(tf.transforms[0].header.stamp.to_ns(), tf);
            }
            TOPIC_ROBOT_DESCRIPTION => {
                urdf = Some(ros::decode::<RosString>(&m.data).unwrap().data);
            }
            _ => {}
        }
    }
    assert!(urdf.is_some_and(|u| u.contains("<robot")));
    // Realtime arrival order (two streams, in batches): every command found
    // the state it answers.
    assert_eq!(f.recorder["tracking_unmatched"], 0, "{}", f.recorder);
    assert_eq!(errors.len(), references.len());
    assert!(errors.keys().eq(references.keys()));
    let mut n = BTreeMap::<String, u64>::new();
    let mut decimated_stamps = Vec::new();
    for r in &rows {
        let topic = r["topic"].as_str().unwrap();
        *n.entry(topic.into()).or_default() += 1;
        match topic {
            ros::TOPIC_JOINT_STATES | "/decimated/joint_states" => {
                let stamp = r["stamp_ns"].as_u64().unwrap();
                // Bit for bit (the JSON decimal text may round).
                let got: Vec<f64> = r["position_bits"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| f64::from_bits(v.as_u64().unwrap()))
                    .collect();
                assert_eq!(positions.get(&stamp), Some(&got), "{topic} at {stamp} ns");
                if topic != ros::TOPIC_JOINT_STATES {
                    decimated_stamps.push(stamp);
                }
            }
            TOPIC_TF => {
                let stamp = r["stamp_ns"].as_u64().unwrap();
                let want = tfs.get(&stamp).unwrap_or_else(|| panic!("/tf at {stamp}"));
                let got = r["transforms"].as_array().unwrap();
                assert_eq!(got.len(), want.transforms.len());
                for (g, w) in got.iter().zip(&want.transforms) {
                    assert_eq!(g[0], w.header.frame_id.as_str());
                    assert_eq!(g[1], w.child_frame_id.as_str());
                    // Decimal JSON: equal to the last bits or two.
                    let close = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() <= 1e-15);
                    assert!(close(g[2].as_f64(), w.transform.translation.x), "{g}");
                    assert!(close(g[8].as_f64(), w.transform.rotation.w), "{g}");
                }
            }
            TOPIC_ROBOT_DESCRIPTION => assert_eq!(r["is_urdf"], true),
            TOPIC_TRACKING_ERROR => {
                let stamp = r["stamp_ns"].as_u64().unwrap();
                let got: Vec<f64> = r["position_bits"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| f64::from_bits(v.as_u64().unwrap()))
                    .collect();
                assert_eq!(errors.get(&stamp), Some(&got), "{topic} at {stamp} ns");
                // q_d − q of the same state (the log's own topics).
                let (q, q_d) = (&positions[&stamp], &references[&stamp]);
                let want: Vec<f64> = q_d.iter().zip(q).map(|(d, q)| d - q).collect();
                assert_eq!(got, want, "q_d − q at {stamp} ns");
            }
            TOPIC_SCENE_MARKERS => {
                let stamp = r["stamp_ns"].as_u64().unwrap();
                let want = markers
                    .get(&stamp)
                    .unwrap_or_else(|| panic!("no markers at {stamp} in the log"));
                let got = r["markers"].as_array().unwrap();
                assert_eq!(got.len(), want.markers.len());
                for (g, w) in got.iter().zip(&want.markers) {
                    assert_eq!(g[0], w.ns.as_str());
                    assert_eq!(g[2], w.r#type);
                    assert_eq!(g[3], w.action);
                    assert_eq!(g[4], w.points.len());
                }
                let path = want.markers.iter().find(|m| m.ns == "ee_path").unwrap();
                let p = path.points.last().unwrap();
                let bits = &r["last_point_bits"][0];
                for (i, v) in [p.x, p.y, p.z].into_iter().enumerate() {
                    assert_eq!(bits[i].as_u64(), Some(v.to_bits()), "{r}");
                }
            }
            _ => {}
        }
    }
    // At least the last second of the run at full rate, /tf at ≤ 60 Hz.
    let count = |t: &str| n.get(t).copied().unwrap_or(0);
    assert!(count(ros::TOPIC_JOINT_STATES) >= 1000, "{n:?}");
    assert!(count(TOPIC_TF) >= 50, "{n:?}");
    assert!((count(TOPIC_TF) as f64) <= 60.0 * DURATION_S + 2.0, "{n:?}");
    assert_eq!(count(TOPIC_ROBOT_DESCRIPTION), 1, "{n:?}");
    assert!(count(TOPIC_TRACKING_ERROR) >= 1000, "{n:?}");
    assert!(count(TOPIC_SCENE_MARKERS) >= 50, "{n:?}");
    assert!(
        (count(TOPIC_SCENE_MARKERS) as f64) <= 60.0 * DURATION_S + 2.0,
        "{n:?}"
    );
    // Only what the client subscribed to was copied for it: at most the
    // log's messages of its full-rate topics, one twin's ≤ 60 Hz, and the
    // other channels (/timing/plant, /ee_pose, …) not at all.
    let subscribed: u64 = topics.iter().filter_map(|t| logged.get(*t)).sum();
    let forwarded = live["forwarded"].as_u64().unwrap();
    assert!(
        forwarded <= subscribed,
        "{live} vs {subscribed} of {logged:?}"
    );
    assert!(forwarded >= count(ros::TOPIC_JOINT_STATES), "{live} {n:?}");
    let decimated = live["decimated"].as_u64().unwrap();
    assert!((decimated as f64) <= 60.0 * DURATION_S + 2.0, "{live}");
    // One /timing/plant message per tick, like /joint_states, and none
    // copied: at least as many as the /joint_states the client received.
    let unsubscribed = live["unsubscribed"].as_u64().unwrap();
    assert!(
        unsubscribed >= count(ros::TOPIC_JOINT_STATES),
        "{live} {n:?}"
    );
    // The decimated twin: ≥ 1/60 s of plant time between messages.
    assert!(decimated_stamps.len() >= 50, "{n:?}");
    for w in decimated_stamps.windows(2) {
        assert!(w[1] - w[0] >= 16_000_000, "{w:?}");
    }
    std::fs::remove_dir_all(dir).ok();
}

/// Runs the experiment with `client` (extra arguments of live_client.py),
/// or with no viewer at all; returns (missed commands, live stats).
fn run_with(
    dir: &Path,
    exp: &Path,
    tag: &str,
    client: Option<&[&str]>,
) -> (u64, serde_json::Value) {
    let log = dir.join(format!("{tag}.mcap"));
    let json = dir.join(tag);
    let port = free_port();
    let run = start_run(exp, &log, &json, client.map(|_| port));
    let rx: PathBuf = dir.join(format!("{tag}.jsonl"));
    let c = client.map(|extra| {
        start_client(
            port,
            &[ros::TOPIC_JOINT_STATES, TOPIC_TF, ros::TOPIC_PLANT_TIMING],
            &rx,
            extra,
        )
    });
    let f = finish(run, &json);
    if let Some(c) = c {
        let (rows, _) = client_rows(c, &rx);
        assert!(!rows.is_empty(), "{tag}: the viewer received nothing");
    }
    let missed = assert_log_complete(&f, &log);
    (missed, f.recorder["live"].clone())
}

#[test]
fn a_stalled_or_disconnecting_viewer_costs_the_log_nothing() {
    let _serial = common::serial();
    let dir = common::scratch_dir("live-stall");
    let (exp, _) = common::experiment_copy(
        &dir,
        "panda_opspace_circle.toml",
        "stall",
        common::NO_WATCHDOG,
    );
    let (base, _) = run_with(&dir, &exp, "none", None);
    // Stops reading after 200 messages for longer than the rest of the run.
    let (stalled, live_s) = run_with(
        &dir,
        &exp,
        "stalled",
        Some(&["--stall-after", "200", "--stall-s", "10"]),
    );
    let (gone, live_d) = run_with(&dir, &exp, "gone", Some(&["--disconnect-after", "300"]));
    // The numbers for the report (missed commands depend on the machine's
    // load; the log's completeness does not).
    eprintln!(
        "missed commands: no viewer {base}, stalled viewer {stalled}, disconnected viewer {gone}; \
         live view stalled {live_s}, disconnected {live_d}"
    );
    for l in [&live_s, &live_d] {
        assert_eq!(l["connections"], 1, "{l}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn record_attach_joins_a_running_experiment_from_its_next_tick() {
    let _serial = common::serial();
    let dir = common::scratch_dir("live-attach");
    let (exp, _) = common::experiment_copy(
        &dir,
        "panda_opspace_circle.toml",
        "attach",
        common::NO_WATCHDOG,
    );
    let run = start_run(&exp, &dir.join("main.mcap"), &dir.join("json"), None);
    let attached = dir.join("attached.mcap");
    // Join once the run is ticking (its log exists and grows).
    assert!(common::wait_until(
        std::time::Duration::from_secs(30),
        || { std::fs::metadata(dir.join("main.mcap")).is_ok_and(|m| m.len() > 200_000) }
    ));
    let rec = Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(["record", "--attach"])
        .arg(&exp)
        .arg("--out")
        .arg(&attached)
        .arg("--summary-json")
        .arg(dir.join("attached.json"))
        .output()
        .unwrap();
    let f = finish(run, &dir.join("json"));
    assert_log_complete(&f, &dir.join("main.mcap"));
    assert!(
        rec.status.success(),
        "{}",
        String::from_utf8_lossy(&rec.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("attached.json")).unwrap()).unwrap();
    assert_eq!(s["attached"], true, "{s}");
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["plant"]["dropped"], 0, "{s}");
    // From some tick after the start to the final state, none missing.
    let bytes = std::fs::read(&attached).unwrap();
    let seqs: Vec<u64> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == ros::TOPIC_JOINT_STATES)
        .map(|m| m.sequence as u64)
        .collect();
    let ticks = (RATE_HZ * DURATION_S) as u64;
    let first = seqs[0];
    assert!(first > 0, "joined mid-run");
    assert_eq!(seqs, (first..=ticks).collect::<Vec<_>>());
    std::fs::remove_dir_all(dir).ok();
}
