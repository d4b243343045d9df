//! The shipped Foxglove layouts cannot rot silently: every topic a panel
//! of `tools/foxglove/torqueloop.json` (live) or `torqueloop-replay.json`
//! (the MCAP) reads is one the log writes — with messages — for the
//! experiment the layouts are drawn for (a 7-joint Panda with a Cartesian
//! reference), or one the live view serves for that log (the decimated
//! twins); every field a path names is in the topic's schema, and every
//! joint index is within the message's array. The live layout reads no
//! full-rate channel: only the decimated twins and the sparse topics.

mod common;

use std::collections::BTreeMap;

use torqueloop::log::ros::{self, JointState};
use torqueloop::log::writer::ChannelInfo;
use torqueloop::process::live::served_topics;
use torqueloop::process::recorder::record_lockstep_in_process;

/// (topic, the whole message path) of every topic reference in a layout.
fn references(layout: &serde_json::Value) -> Vec<(String, String)> {
    fn walk(v: &serde_json::Value, key: &str, out: &mut Vec<(String, String)>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    // What a 3D panel publishes (clicked points, goals) is
                    // not read from the data source.
                    if k == "publish" {
                        continue;
                    }
                    if k == "topics"
                        && let serde_json::Value::Object(t) = v
                    {
                        for name in t.keys() {
                            out.push((name.clone(), name.clone()));
                        }
                    }
                    walk(v, k, out);
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|v| walk(v, key, out)),
            serde_json::Value::String(s)
                if s.starts_with('/') && ["value", "topicPath", "topic"].contains(&key) =>
            {
                let topic = s.split(['.', '{', '[']).next().unwrap_or(s);
                out.push((topic.to_string(), s.clone()));
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(layout, "", &mut out);
    out
}

fn load(name: &str) -> serde_json::Value {
    let p = common::repo_path("tools/foxglove").join(name);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The field names a `ros2msg` schema text declares (second word of each
/// field line, constants and comments left out).
fn fields(schema: &str) -> Vec<String> {
    schema
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("MSG:") && !l.contains('='))
        .filter_map(|l| l.split_whitespace().nth(1).map(str::to_string))
        .collect()
}

#[test]
fn every_topic_and_field_of_the_shipped_layouts_is_in_the_log_or_the_live_view() {
    let exp = common::lockstep_experiment("panda_opspace_circle", 1.2);
    let dir = common::scratch_dir("layouts");
    let log = dir.join("layouts.mcap");
    record_lockstep_in_process(&exp, &log, 0.0).unwrap();
    let bytes = std::fs::read(&log).unwrap();
    let mut channels = BTreeMap::<String, ChannelInfo>::new();
    let mut counts = BTreeMap::<String, u64>::new();
    let mut first_js = BTreeMap::<String, JointState>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        let topic = m.channel.topic.clone();
        channels
            .entry(topic.clone())
            .or_insert_with(|| ChannelInfo {
                id: m.channel.id,
                topic: topic.clone(),
                schema_name: schema.name.clone(),
                schema: String::from_utf8_lossy(&schema.data).into_owned(),
            });
        *counts.entry(topic.clone()).or_default() += 1;
        if schema.name == JointState::NAME && !first_js.contains_key(&topic) {
            first_js.insert(topic, ros::decode(&m.data).unwrap());
        }
    }
    let infos: Vec<ChannelInfo> = channels.values().cloned().collect();
    let served = served_topics(&infos);
    for (file, live) in [("torqueloop.json", true), ("torqueloop-replay.json", false)] {
        let layout = load(file);
        let refs = references(&layout);
        assert!(refs.len() > 20, "{file}: {refs:?}");
        let mut topics: Vec<&str> = refs.iter().map(|(t, _)| t.as_str()).collect();
        topics.sort();
        topics.dedup();
        for (topic, path) in &refs {
            // The log's topic behind it (a live twin is its channel's copy).
            let base = match topic.strip_prefix("/decimated") {
                Some(b) if live => b,
                _ => topic.as_str(),
            };
            if live {
                assert!(
                    served.contains(topic),
                    "{file}: {path}: the live view serves no {topic}"
                );
                // Nothing at the loop's rate: a channel with a ≤ 60 Hz
                // twin is read through the twin (a 10 kHz /ee_pose would
                // cost the viewer, and the recorder's copies, 170× more
                // than the screen can show).
                assert!(
                    !served.contains(&format!("/decimated{topic}")),
                    "{file}: {path}: full-rate {topic}; the live layout reads /decimated{topic}"
                );
            }
            assert!(
                counts.get(base).copied().unwrap_or(0) > 0,
                "{file}: {path}: the log has no message on {base} (written: {:?})",
                counts.keys().collect::<Vec<_>>()
            );
            let info = &channels[base];
            let names = fields(&info.schema);
            let rest = path.strip_prefix(topic.as_str()).unwrap_or("");
            for seg in rest.split('.').filter(|s| !s.is_empty()) {
                if seg.starts_with('@') {
                    continue;
                }
                let (name, index) = match seg.split_once('[') {
                    Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
                    None => (seg, None),
                };
                assert!(
                    names.iter().any(|f| f == name),
                    "{file}: {path}: {} has no field {name}",
                    info.schema_name
                );
                if let (Some(i), Some(js)) = (index, first_js.get(base)) {
                    let len = match name {
                        "position" => js.position.len(),
                        "velocity" => js.velocity.len(),
                        "effort" => js.effort.len(),
                        "name" => js.name.len(),
                        _ => usize::MAX,
                    };
                    assert!(i < len, "{file}: {path}: {base}.{name} has {len} values");
                }
            }
        }
        // What the issue asks the layouts to show.
        for t in [
            "/tf",
            "/robot_description",
            "/scene/markers",
            "/robot/effort_limits",
            "/events",
        ] {
            assert!(topics.contains(&t), "{file}: no panel reads {t}");
        }
        let p = if live { "/decimated" } else { "" };
        for t in [
            "/joint_states",
            "/reference/joint_states",
            "/controller/tracking_error",
            "/reference/ee_error",
            "/timing/plant",
        ] {
            let t = format!("{p}{t}");
            assert!(topics.contains(&t.as_str()), "{file}: no panel reads {t}");
        }
        let tau = refs
            .iter()
            .filter(|(t, _)| t == "/robot/effort_limits")
            .count();
        assert_eq!(tau, 14, "{file}: ± limit of 7 joints");
    }
    std::fs::remove_dir_all(dir).ok();
}
