//! Logs written through the recorder, read back with the `mcap` crate.

mod common;

use std::collections::BTreeMap;

use torqueloop::log::ros::{self, JointState, PlantTiming, PoseStamped};
use torqueloop::process::recorder::record_lockstep_in_process;

#[test]
fn in_process_lockstep_log_has_every_tick_once_with_the_published_values() {
    let exp = common::lockstep_experiment("planar2r_circle_computed_torque", 0.2);
    let dir = tempdir();
    let out = dir.join("run.mcap");
    let (summary, stats) = record_lockstep_in_process(&exp, &out, 0.0).unwrap();
    assert!(stats.complete);
    assert_eq!(stats.dropped(), 0);
    let bytes = std::fs::read(&out).unwrap();
    let mut per_topic = BTreeMap::<String, Vec<u64>>::new();
    let mut last_q = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        per_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(m.sequence as u64);
        assert_eq!(m.channel.message_encoding, "cdr");
        assert_eq!(m.channel.schema.as_ref().unwrap().encoding, "ros2msg");
        match m.channel.topic.as_str() {
            ros::TOPIC_JOINT_STATES => {
                let js: JointState = ros::decode(&m.data).unwrap();
                assert_eq!(js.header.stamp.to_ns(), m.log_time);
                assert_eq!(m.log_time, m.sequence as u64 * exp.period_ns);
                last_q = js.position;
            }
            ros::TOPIC_PLANT_TIMING => {
                let t: PlantTiming = ros::decode(&m.data).unwrap();
                assert!(!t.missed, "lockstep never misses");
                assert_eq!(t.answered_seq, t.seq as i64 - 1);
            }
            ros::TOPIC_EE_POSE => {
                let _: PoseStamped = ros::decode(&m.data).unwrap();
            }
            _ => {}
        }
    }
    let ticks = exp.ticks;
    // States 0..=ticks; one timing message per tick; one command per tick.
    let seqs = &per_topic[ros::TOPIC_JOINT_STATES];
    assert_eq!(seqs, &(0..=ticks).collect::<Vec<_>>());
    assert_eq!(
        per_topic[ros::TOPIC_PLANT_TIMING],
        (1..=ticks).collect::<Vec<_>>()
    );
    // The final state is answered too (that command is never applied).
    assert_eq!(
        per_topic[ros::TOPIC_CONTROLLER_TIMING],
        (0..=ticks).collect::<Vec<_>>()
    );
    assert_eq!(per_topic[ros::TOPIC_EE_POSE].len() as u64, ticks + 1);
    // The last logged state is the plant's final state.
    assert_eq!(last_q, summary.final_q);
    // Metadata: config text, model fingerprint, machine.
    let summary_section = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut names = Vec::new();
    for idx in summary_section.metadata_indexes.iter() {
        let meta = mcap::read::metadata(&bytes, idx).unwrap();
        if meta.name == "torqueloop.experiment_config" {
            assert_eq!(meta.metadata["toml"], exp.text);
        }
        if meta.name == "torqueloop.model.plant" {
            assert_eq!(
                meta.metadata["fingerprint"],
                format!("{:016x}", exp.plant_model.fingerprint())
            );
        }
        names.push(meta.name);
    }
    for want in [
        "torqueloop.run",
        "torqueloop.machine",
        "torqueloop.recorder",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing in {names:?}"
        );
    }
    // The experiment, the robot TOML and the URDF it points to.
    let attached: Vec<&str> = summary_section
        .attachment_indexes
        .iter()
        .map(|a| a.name.as_str())
        .collect();
    for want in [
        "planar2r_circle_computed_torque.toml",
        "planar2r.toml",
        "planar2r.urdf",
    ] {
        assert!(attached.contains(&want), "{want} not in {attached:?}");
    }
    std::fs::remove_dir_all(dir).ok();
}

fn tempdir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!(
        "torqueloop-recording-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn torqueloop(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(args)
        .current_dir(std::env::temp_dir())
        .output()
        .expect("torqueloop runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// topic → [(sequence, log time, data)].
type Messages = BTreeMap<String, Vec<(u64, u64, Vec<u8>)>>;

/// (topic → [(sequence, log time, data)]) of every readable message; stops
/// at the first unreadable record (a file cut by a crash).
fn messages(bytes: &[u8]) -> (Messages, bool) {
    let mut out = Messages::new();
    let mut clean = true;
    let Ok(stream) = mcap::MessageStream::new(bytes) else {
        return (out, false);
    };
    for m in stream {
        match m {
            Ok(m) => out.entry(m.channel.topic.clone()).or_default().push((
                m.sequence as u64,
                m.log_time,
                m.data.into_owned(),
            )),
            Err(_) => {
                clean = false;
                break;
            }
        }
    }
    (out, clean)
}

fn seqs(v: &[(u64, u64, Vec<u8>)]) -> Vec<u64> {
    v.iter().map(|m| m.0).collect()
}

#[test]
fn two_process_lockstep_log_equals_the_in_process_run_tick_for_tick() {
    let _g = common::serial();
    let name = "planar2r_quintic_computed_torque";
    let dir = tempdir();
    let ipc_log = dir.join("ipc.mcap");
    let cfg = common::repo_path(&format!("configs/{name}.toml"));
    let (code, out, err) = torqueloop(&[
        "run",
        cfg.to_str().unwrap(),
        "--clock",
        "lockstep",
        "--duration",
        "0.5",
        "--out",
        ipc_log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("0 dropped"), "{out}");
    // The same experiment in-process: lockstep is a pure function of the
    // config, so every published value must be bit-identical.
    let exp = common::lockstep_experiment(name, 0.5);
    let local_log = dir.join("local.mcap");
    record_lockstep_in_process(&exp, &local_log, 0.0).unwrap();
    let ipc_bytes = std::fs::read(&ipc_log).unwrap();
    let (ipc, clean) = messages(&ipc_bytes);
    assert!(clean);
    let (local, _) = messages(&std::fs::read(&local_log).unwrap());
    let n = exp.ticks;
    for topic in [
        ros::TOPIC_JOINT_STATES,
        ros::TOPIC_REFERENCE_JOINT_STATES,
        ros::TOPIC_EE_POSE,
    ] {
        let (a, b) = (&ipc[topic], &local[topic]);
        assert_eq!(seqs(a), seqs(b), "{topic}");
        for (x, y) in a.iter().zip(b) {
            assert_eq!(x.1, y.1, "{topic} log time");
            if topic == ros::TOPIC_EE_POSE {
                assert_eq!(x.2, y.2, "{topic} at seq {}", x.0);
            } else {
                // Header and values equal (the stamps are plant time).
                let (p, q): (JointState, JointState) =
                    (ros::decode(&x.2).unwrap(), ros::decode(&y.2).unwrap());
                assert_eq!(p, q, "{topic} at seq {}", x.0);
            }
        }
    }
    assert_eq!(
        seqs(&ipc[ros::TOPIC_JOINT_STATES]),
        (0..=n).collect::<Vec<_>>()
    );
    assert_eq!(
        seqs(&ipc[ros::TOPIC_PLANT_TIMING]),
        (1..=n).collect::<Vec<_>>()
    );
    assert_eq!(
        seqs(&ipc[ros::TOPIC_CONTROLLER_TIMING]),
        (0..=n).collect::<Vec<_>>()
    );
    // Histogram snapshots from both loops, and their .hgrm files.
    let hists: Vec<ros::Histogram> = ipc[ros::TOPIC_HISTOGRAMS]
        .iter()
        .map(|m| ros::decode(&m.2).unwrap())
        .collect();
    for (source, metric) in [
        ("plant", "plant_compute"),
        ("plant", "round_trip"),
        ("controller", "receive_latency"),
    ] {
        let h = hists
            .iter()
            .find(|h| h.source == source && h.metric == metric)
            .unwrap_or_else(|| panic!("{source}.{metric} missing"));
        let full = torqueloop::rt::hist::decode_v2(&h.hdr_v2).unwrap();
        assert_eq!(full.len(), h.count);
        // One value per tick; the controller also answered the final state.
        let want = if source == "plant" { n } else { n + 1 };
        assert_eq!(h.count, want, "{source}.{metric}");
        let hgrm =
            std::fs::read_to_string(dir.join(format!("ipc.{source}.{metric}.hgrm"))).unwrap();
        let total = format!("Total count    = {want:>12}]");
        assert!(
            hgrm.contains("1/(1-Percentile)") && hgrm.contains(&total),
            "{hgrm}"
        );
    }
    // The recorder's metadata says it saw everything.
    let summary = mcap::Summary::read(&ipc_bytes).unwrap().unwrap();
    let meta: BTreeMap<String, BTreeMap<String, String>> = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&ipc_bytes, i).unwrap())
        .map(|m| (m.name, m.metadata))
        .collect();
    assert_eq!(meta["torqueloop.recorder"]["complete"], "true");
    assert!(meta["torqueloop.recorder"]["plant"].contains("\"dropped\":0"));
    assert!(meta.contains_key("torqueloop.summary.plant"));
    std::fs::remove_dir_all(dir).ok();
}

/// An adaptive law's estimates travel on their own log service: over IPC
/// the log has one `/controller/parameter_estimate` per answer, equal
/// byte for byte to the in-process recording (lockstep is deterministic;
/// the recorder computes V from identical records).
#[test]
fn two_process_adaptive_log_has_the_parameter_estimate_of_every_answer() {
    let _g = common::serial();
    let name = "planar2r_payload_adaptive";
    let dir = tempdir();
    let ipc_log = dir.join("ipc.mcap");
    let cfg = common::repo_path(&format!("configs/{name}.toml"));
    let (code, out, err) = torqueloop(&[
        "run",
        cfg.to_str().unwrap(),
        "--clock",
        "lockstep",
        "--duration",
        "0.5",
        "--out",
        ipc_log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("0 dropped"), "{out}");
    let exp = common::lockstep_experiment(name, 0.5);
    let local_log = dir.join("local.mcap");
    record_lockstep_in_process(&exp, &local_log, 0.0).unwrap();
    let ipc_bytes = std::fs::read(&ipc_log).unwrap();
    let (ipc, clean) = messages(&ipc_bytes);
    assert!(clean);
    let (local, _) = messages(&std::fs::read(&local_log).unwrap());
    let topic = ros::TOPIC_PARAMETER_ESTIMATE;
    let n = exp.ticks;
    assert_eq!(seqs(&ipc[topic]), (0..=n).collect::<Vec<_>>());
    assert_eq!(
        ipc[topic], local[topic],
        "IPC and in-process estimates differ"
    );
    let first: ros::ParameterEstimate = ros::decode(&ipc[topic][0].2).unwrap();
    assert_eq!(first.name.len(), 10);
    assert_eq!(first.name[0], "joint2.m");
    assert_eq!(first.estimate.len(), 10);
    assert_eq!(first.sliding.len(), 2);
    assert!(first.lyapunov > 0.0 && first.lyapunov.is_finite());
    let last: ros::ParameterEstimate = ros::decode(&ipc[topic][n as usize].2).unwrap();
    assert_eq!(last.answers_seq, n);
    assert_ne!(last.estimate, first.estimate, "the estimate adapts");
    let summary = mcap::Summary::read(&ipc_bytes).unwrap().unwrap();
    let meta: BTreeMap<String, BTreeMap<String, String>> = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&ipc_bytes, i).unwrap())
        .map(|m| (m.name, m.metadata))
        .collect();
    let est = &meta["torqueloop.parameter_estimate"];
    assert!(
        est["names"].starts_with("[\"joint2.m\",\"joint2.mc_x\""),
        "{est:?}"
    );
    assert!(meta["torqueloop.recorder"]["estimate"].contains("\"dropped\":0"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn realtime_log_has_no_gaps_and_records_the_rt_settings() {
    let _g = common::serial();
    let dir = tempdir();
    let log = dir.join("rt.mcap");
    let (cfg, _) =
        common::experiment_copy(&dir, "ur5_cartesian_pd.toml", "rt", common::NO_WATCHDOG);
    let (code, out, err) = torqueloop(&[
        "run",
        cfg.to_str().unwrap(),
        "--clock",
        "realtime",
        "--rate",
        "5000",
        "--duration",
        "0.4",
        "--out",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    let bytes = std::fs::read(&log).unwrap();
    let (m, clean) = messages(&bytes);
    assert!(clean);
    assert_eq!(
        seqs(&m[ros::TOPIC_JOINT_STATES]),
        (0..=2000).collect::<Vec<_>>()
    );
    let c = seqs(&m[ros::TOPIC_CONTROLLER_TIMING]);
    assert_eq!(
        c,
        (0..c.len() as u64).collect::<Vec<_>>(),
        "controller records without gaps"
    );
    // The watchdog is off; the controller still answers most states.
    assert!(c.len() > 1000, "{} controller records", c.len());
    // Missed commands are counted in the log, not hidden.
    let missed = m[ros::TOPIC_PLANT_TIMING]
        .iter()
        .filter(|x| ros::decode::<PlantTiming>(&x.2).unwrap().missed)
        .count();
    assert!(
        out.contains(&format!("{missed} missed commands")),
        "{missed} vs\n{out}"
    );
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|i| i.name.clone())
        .collect();
    for want in [
        "torqueloop.realtime.plant",
        "torqueloop.realtime.controller",
        "torqueloop.machine",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing in {names:?}"
        );
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_killed_recorder_leaves_a_file_readable_up_to_its_last_closed_chunk() {
    let _g = common::serial();
    use std::process::{Command, Stdio};
    let dir = tempdir();
    let log = dir.join("killed.mcap");
    let (cfg, name) = common::experiment_copy(
        &dir,
        "panda_opspace_circle.toml",
        "killed",
        common::NO_WATCHDOG,
    );
    let exe = env!("CARGO_BIN_EXE_torqueloop");
    let common_args = [
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "2.5",
        "--clock",
        "realtime",
    ];
    let spawn = |role: &str, extra: &[&str]| {
        Command::new(exe)
            .arg(role)
            .args(common_args)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut recorder = spawn("record", &["--out", log.to_str().unwrap()]);
    let plant = spawn("plant", &["--wait-recorder"]);
    let controller = spawn("controller", &["--wait-recorder"]);
    // Killed 1.2 s into the plant's run (however long the start took).
    common::StateProbe::attach(&name).wait_for("state 1200", |s| s.seq >= 1200);
    // CLOCK_MONOTONIC, the clock of the plant's timing stamps.
    let killed_ns = torqueloop::rt::now_ns();
    recorder.kill().unwrap(); // SIGKILL
    recorder.wait().unwrap();
    // The loops do not care: they finish their run and exit 0.
    let p = plant.wait_with_output().unwrap();
    let c = controller.wait_with_output().unwrap();
    let ptext = String::from_utf8_lossy(&p.stdout);
    assert!(
        p.status.success(),
        "{ptext}\n{}",
        String::from_utf8_lossy(&p.stderr)
    );
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    assert!(ptext.contains("2500 ticks"), "{ptext}");
    assert!(common::missed_commands(&ptext) < 1250, "{ptext}");
    // The partial file: no summary, but every closed chunk reads back, in
    // order, without gaps.
    let bytes = std::fs::read(&log).unwrap();
    assert!(
        mcap::Summary::read(&bytes).ok().flatten().is_none(),
        "not finalized"
    );
    let (m, _) = messages(&bytes);
    let states = seqs(&m[ros::TOPIC_JOINT_STATES]);
    assert_eq!(states, (0..states.len() as u64).collect::<Vec<_>>());
    // Killed after 1.2 s of a 1 kHz run with chunks closed every 100 ms:
    // most of that second is on disk.
    assert!(states.len() > 300, "only {} states readable", states.len());
    assert!(
        states.len() < 2501,
        "the recorder was killed before the end"
    );
    // What the kill cost: from the plant's stamp of the last state on disk
    // (when it finished that tick) to the kill.
    let timing = &m[ros::TOPIC_PLANT_TIMING];
    let last: PlantTiming = ros::decode(&timing.last().unwrap().2).unwrap();
    assert_eq!(last.seq, *states.last().unwrap());
    let lost_ms = (killed_ns as f64 - last.done_ns as f64) / 1e6;
    // And what bounds it for a kill at any moment: the plant time each
    // closed chunk added to the file (a kill just before a chunk closes
    // loses that much).
    let ends = chunk_ends_ms(&bytes);
    let mut added: Vec<f64> = ends.windows(2).map(|w| w[1] - w[0]).collect();
    added.sort_by(f64::total_cmp);
    eprintln!(
        "killed recorder: {} chunks on disk, adding {added:?} ms of plant time each; \
         {lost_ms:.1} ms of the run before the kill lost (state {} was the last kept)",
        ends.len(),
        last.seq
    );
    assert!(ends.len() >= 5, "{} chunks", ends.len());
    let bound = RECORDER_LOSS_MS + RECORDER_LOSS_MARGIN_MS;
    assert!(lost_ms <= bound, "a killed recorder lost {lost_ms:.1} ms");
    let widest = added.last().copied().unwrap_or(0.0);
    assert!(
        widest <= bound,
        "a chunk added {widest:.1} ms of plant time: a kill just before it closed would have \
         lost that much"
    );
    std::fs::remove_dir_all(dir).ok();
}

/// README: "a killed recorder loses at most 100 ms" (of the run before the
/// kill), because the recorder closes its chunk and hands it to the OS at
/// least every 100 ms (`log::writer::CHUNK_MAX_AGE`; the number here is the
/// claim's, not read from the code).
const RECORDER_LOSS_MS: f64 = 100.0;
/// What comes on top as the code stands: a record's way to the open chunk
/// (up to `ipc::telemetry::FLUSH_AFTER` = 5 ms in the forwarder's batch,
/// 0.5 ms forwarder poll, 1 ms recorder poll), the chunk's compression and
/// write, and the time the plant's forwarder thread and the recorder (both
/// SCHED_OTHER, unpinned) wait for a core. On the 2-core VM at load average
/// ~16 with `stress-ng --cpu 2`, chunks added up to 128 ms and kills lost
/// up to 105 ms; a chunk interval of 150 ms or more fails here every time.
const RECORDER_LOSS_MARGIN_MS: f64 = 50.0;

/// The plant time [ms] of the last message of every chunk that reads back
/// whole, in file order (the log time of every message is plant time).
fn chunk_ends_ms(bytes: &[u8]) -> Vec<f64> {
    let mut out = Vec::new();
    let Ok(records) = mcap::read::LinearReader::new(bytes) else {
        return out;
    };
    for r in records {
        match r {
            Ok(mcap::records::Record::Chunk { header, .. }) => {
                out.push(header.message_end_time as f64 / 1e6)
            }
            Ok(_) => {}
            // the record the kill cut
            Err(_) => break,
        }
    }
    out
}
