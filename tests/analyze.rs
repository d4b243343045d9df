//! `torqueloop analyze` on logs written by deterministic in-process
//! lockstep runs: the analyzer's numbers against the plant's own summary
//! and an independent computation from the decoded messages, truncated and
//! re-chunked logs, bad input through the real binary, plots that decode.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;
use torqueloop::analysis::{self, AnalyzeOptions, Decoder, RunAnalysis, compare, plots, report};
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::log::ros::{self, ControllerStatus, JointState, PlantTiming, PoseStamped};
use torqueloop::process::core::Summary;
use torqueloop::process::recorder::record_lockstep_in_process;

fn dir() -> &'static Path {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| common::shared_scratch_dir("analyze-test"))
}

/// A lockstep log (written once per test binary), its experiment and the
/// plant's summary.
struct Golden {
    path: PathBuf,
    exp: Experiment,
    summary: Summary,
    skip: f64,
}

fn golden(name: &'static str, duration: f64, skip: f64) -> &'static Golden {
    static LOGS: OnceLock<std::sync::Mutex<BTreeMap<&'static str, &'static Golden>>> =
        OnceLock::new();
    let logs = LOGS.get_or_init(Default::default);
    let mut m = logs.lock().unwrap_or_else(|e| e.into_inner());
    m.entry(name).or_insert_with(|| {
        let exp = common::lockstep_experiment(name, duration);
        let path = dir().join(format!("{name}.mcap"));
        let (summary, stats) = record_lockstep_in_process(&exp, &path, skip).unwrap();
        assert!(stats.complete && stats.dropped() == 0);
        Box::leak(Box::new(Golden {
            path,
            exp,
            summary,
            skip,
        }))
    })
}

/// The quintic joint-space run (no Cartesian target), 1 s, transient cut
/// between ticks.
fn quintic() -> &'static Golden {
    golden("planar2r_quintic_computed_torque", 1.0, 0.2505)
}

/// The lecture circle: joint-space computed torque on a Cartesian circle.
fn circle() -> &'static Golden {
    golden("planar2r_circle_computed_torque", 1.5, 0.0)
}

/// Operational-space law on the Panda, orientation tracked.
fn opspace() -> &'static Golden {
    golden("panda_opspace_circle", 0.4, 0.1)
}

fn analyze(g: &Golden) -> RunAnalysis {
    let opts = AnalyzeOptions {
        skip_transient_s: g.skip,
        ..AnalyzeOptions::default()
    };
    analysis::analyze_file(&g.path, &opts, &mut |_, _| {}).unwrap_or_else(|e| panic!("{e}"))
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) || (a - b).abs() < 1e-300
}

fn assert_all_close(what: &str, got: &[f64], want: &[f64], rel: f64) {
    assert_eq!(got.len(), want.len(), "{what}: {got:?} vs {want:?}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(close(*g, *w, rel), "{what}[{i}]: {g:e} vs {w:e}");
    }
}

/// The numbers computed the plain way: every message decoded with serde
/// through `mcap::MessageStream`, paired by log time in maps.
#[derive(Debug, Default)]
struct Independent {
    q: BTreeMap<u64, Vec<f64>>,
    tau: BTreeMap<u64, Vec<f64>>,
    q_d: BTreeMap<u64, Vec<f64>>,
    ee: BTreeMap<u64, [f64; 7]>,
    ref_ee: BTreeMap<u64, [f64; 7]>,
    orient: BTreeMap<u64, bool>,
    timing: Vec<PlantTiming>,
    /// Ticks whose command the plant applied.
    applied: std::collections::BTreeSet<u64>,
    messages: u64,
}

fn pose7(p: &PoseStamped) -> [f64; 7] {
    let (a, o) = (p.pose.position, p.pose.orientation);
    [a.x, a.y, a.z, o.x, o.y, o.z, o.w]
}

impl Independent {
    fn add(&mut self, m: &mcap::Message<'_>) {
        self.messages += 1;
        let t = m.log_time;
        match m.channel.topic.as_str() {
            ros::TOPIC_JOINT_STATES => {
                let js: JointState = ros::decode(&m.data).unwrap();
                self.q.insert(t, js.position);
                self.tau.insert(t, js.effort);
            }
            ros::TOPIC_REFERENCE_JOINT_STATES => {
                let js: JointState = ros::decode(&m.data).unwrap();
                self.q_d.insert(t, js.position);
            }
            ros::TOPIC_EE_POSE => {
                self.ee.insert(t, pose7(&ros::decode(&m.data).unwrap()));
            }
            ros::TOPIC_REFERENCE_EE_POSE => {
                self.ref_ee.insert(t, pose7(&ros::decode(&m.data).unwrap()));
            }
            ros::TOPIC_CONTROLLER_STATUS => {
                let s: ControllerStatus = ros::decode(&m.data).unwrap();
                self.orient.insert(t, s.tracks_orientation);
            }
            ros::TOPIC_PLANT_TIMING => {
                let t: PlantTiming = ros::decode(&m.data).unwrap();
                if !t.missed && t.answered_seq >= 0 {
                    self.applied.insert(t.answered_seq as u64);
                }
                self.timing.push(t);
            }
            _ => {}
        }
    }

    fn of_file(path: &Path) -> Self {
        let bytes = std::fs::read(path).unwrap();
        let mut me = Self::default();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            me.add(&m.unwrap());
        }
        me
    }

    /// (rms, max) per joint of q_d − q for log times ≥ the transient.
    fn joint(&self, period_ns: u64, skip: f64) -> (Vec<f64>, Vec<f64>, u64) {
        let n = self.q.values().next().map_or(0, Vec::len);
        let (mut sq, mut mx, mut k) = (vec![0.0; n], vec![0.0f64; n], 0u64);
        for (t, qd) in &self.q_d {
            let Some(q) = self.q.get(t) else { continue };
            let tick = t / period_ns;
            if !self.applied.contains(&tick) || tick as f64 * (period_ns as f64 * 1e-9) < skip {
                continue;
            }
            k += 1;
            for i in 0..n {
                let e = qd[i] - q[i];
                sq[i] += e * e;
                mx[i] = mx[i].max(e.abs());
            }
        }
        (
            sq.iter().map(|s| (s / k.max(1) as f64).sqrt()).collect(),
            mx,
            k,
        )
    }

    fn effort_rms(&self) -> Vec<f64> {
        let n = self.tau.values().next().map_or(0, Vec::len);
        let mut sq = vec![0.0; n];
        for tau in self.tau.values() {
            for i in 0..n {
                sq[i] += tau[i] * tau[i];
            }
        }
        sq.iter()
            .map(|s| (s / self.tau.len() as f64).sqrt())
            .collect()
    }

    /// (position rms, max, orientation rms, max) for log times ≥ skip.
    fn cartesian(&self, period_ns: u64, skip: f64) -> (f64, f64, Option<(f64, f64)>) {
        let (mut sq, mut mx, mut k) = (0.0, 0.0f64, 0u64);
        let (mut osq, mut omx, mut ok) = (0.0, 0.0f64, 0u64);
        for (t, r) in &self.ref_ee {
            let Some(a) = self.ee.get(t) else { continue };
            let tick = t / period_ns;
            if !self.applied.contains(&tick) || tick as f64 * (period_ns as f64 * 1e-9) < skip {
                continue;
            }
            let d = nalgebra::Vector3::new(r[0] - a[0], r[1] - a[1], r[2] - a[2]).norm();
            k += 1;
            sq += d * d;
            mx = mx.max(d);
            if self.orient.get(t) == Some(&true) {
                let qd = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    r[6], r[3], r[4], r[5],
                ));
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    a[6], a[3], a[4], a[5],
                ));
                let r = qd * q.inverse();
                let ang = 2.0 * r.imag().norm().atan2(r.w.abs());
                ok += 1;
                osq += ang * ang;
                omx = omx.max(ang);
            }
        }
        let o = (ok > 0).then(|| ((osq / ok as f64).sqrt(), omx));
        ((sq / k.max(1) as f64).sqrt(), mx, o)
    }
}

#[test]
fn joint_run_equals_the_plant_summary_and_an_independent_computation() {
    let g = quintic();
    let a = analyze(g);
    let s = &g.summary;
    // The plant's TrackingStats: same pairs, same order, same formula.
    let j = a.joint.as_ref().expect("joint errors");
    assert_all_close("rms vs summary", &j.rms_rad, &s.joint_rms_error_rad, 1e-12);
    assert_all_close("max vs summary", &j.max_rad, &s.joint_max_error_rad, 1e-12);
    assert_all_close(
        "final vs summary",
        &j.final_rad,
        &s.joint_final_error_rad,
        1e-12,
    );
    assert!(!j.reference_is_posture);
    assert_eq!(a.ticks, s.ticks);
    assert!(close(a.duration_s, s.duration_s, 1e-12));
    assert_eq!(a.missed_commands, s.missed_commands);
    assert_eq!(a.saturated_ticks, s.saturated_ticks);
    assert!(a.cartesian.is_none(), "joint-space reference");
    // Independently from the decoded messages.
    let ind = Independent::of_file(&g.path);
    let (rms, max, k) = ind.joint(g.exp.period_ns, g.skip);
    assert_eq!(j.samples, k);
    assert_eq!(
        k,
        g.exp.ticks - 251,
        "ticks 251..{} after the 0.2505 s transient",
        g.exp.ticks
    );
    assert_all_close("rms vs independent", &j.rms_rad, &rms, 1e-12);
    assert_all_close("max vs independent", &j.max_rad, &max, 1e-12);
    assert_all_close("effort rms", &a.effort.rms, &ind.effort_rms(), 1e-12);
    assert_eq!(a.plant_ticks, ind.timing.len() as u64);
    assert_eq!(a.messages, ind.messages);
    assert_eq!(
        (a.dropped_messages, a.drop_events, a.safe_mode_events),
        (0, 0, 0)
    );
    assert!(
        a.finalized && a.complete && a.truncated.is_none(),
        "{:?}",
        a.notes
    );
    let names: Vec<String> = g
        .exp
        .plant_model
        .joints
        .iter()
        .map(|j| j.name.clone())
        .collect();
    assert_eq!(a.joints, names);
    assert_eq!(a.meta.reference.as_deref(), Some("joint"));
    // Effort limits come from the attached robot file.
    let limits = a
        .effort
        .limits
        .as_ref()
        .unwrap_or_else(|| panic!("{}", a.effort.limits_source));
    let want: Vec<Option<f64>> = g
        .exp
        .plant_model
        .joints
        .iter()
        .map(|j| Some(j.limits.effort).filter(|e| e.is_finite()))
        .collect();
    assert_eq!(limits, &want);
    // Per-tick timing for every metric of the in-process loop.
    for key in [
        "plant.wakeup_lateness",
        "plant.plant_compute",
        "plant.round_trip",
        "controller.receive_latency",
        "controller.controller_compute",
    ] {
        let r = a.latency(key).unwrap_or_else(|| panic!("{key} missing"));
        assert_eq!(r.source, analysis::LatencySource::PerTick);
        assert!(r.stats.count > 0);
    }
    // Both decoders agree on everything.
    let serde = analysis::analyze_file(
        &g.path,
        &AnalyzeOptions {
            skip_transient_s: g.skip,
            decoder: Decoder::Serde,
            read: torqueloop::log::reader::ReadOptions {
                threaded: false,
                ..Default::default()
            },
            ..AnalyzeOptions::default()
        },
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(report::json(&serde), report::json(&a));
}

#[test]
fn threaded_reading_in_small_batches_changes_nothing() {
    let g = circle();
    let run = |threaded: bool, batch_bytes: usize| {
        let opts = AnalyzeOptions {
            collect_plots: true,
            read: torqueloop::log::reader::ReadOptions {
                threaded,
                batch_bytes,
                ..Default::default()
            },
            ..AnalyzeOptions::default()
        };
        analysis::analyze_file(&g.path, &opts, &mut |_, _| {}).unwrap()
    };
    let one = run(false, 1 << 20);
    for batch in [64, 4096, 1 << 20] {
        let two = run(true, batch);
        assert_eq!(
            report::json(&two),
            report::json(&one),
            "batches of {batch} bytes"
        );
        assert_eq!(two.messages, Independent::of_file(&g.path).messages);
    }
}

#[test]
fn cartesian_runs_report_position_and_orientation_errors() {
    // Operational space: the joint reference is the null-space posture.
    let g = opspace();
    let a = analyze(g);
    let s = &g.summary;
    let c = a.cartesian.as_ref().expect("Cartesian errors");
    assert!(
        close(c.rms_m, s.cartesian_rms_error_m.unwrap(), 1e-9),
        "{} {:?}",
        c.rms_m,
        s.cartesian_rms_error_m
    );
    assert!(close(c.max_m, s.cartesian_max_error_m.unwrap(), 1e-9));
    let (orms, omax) = (
        c.orientation_rms_rad.unwrap(),
        c.orientation_max_rad.unwrap(),
    );
    assert!(
        (orms - s.orientation_rms_error_rad.unwrap()).abs() < 1e-12,
        "{orms:e}"
    );
    assert!((omax - s.orientation_max_error_rad.unwrap()).abs() < 1e-12);
    let ind = Independent::of_file(&g.path);
    let (rms, max, o) = ind.cartesian(g.exp.period_ns, g.skip);
    assert!(close(c.rms_m, rms, 1e-12) && close(c.max_m, max, 1e-12));
    let (ir, im) = o.unwrap();
    assert!(
        (orms - ir).abs() < 1e-13 && (omax - im).abs() < 1e-13,
        "{orms:e} {ir:e}"
    );
    let j = a.joint.as_ref().unwrap();
    assert!(j.reference_is_posture);
    assert!(
        a.notes.iter().any(|n| n.contains("null-space posture")),
        "{:?}",
        a.notes
    );
    assert_all_close(
        "joint rms vs summary",
        &j.rms_rad,
        &s.joint_rms_error_rad,
        1e-12,
    );
    let v = report::json(&a);
    assert_eq!(v["joint_reference"], "null_space_posture");
    assert!(v["cartesian_rms_error_m"].is_f64() && v["orientation_rms_error_rad"].is_f64());

    // A joint law on a Cartesian circle: Cartesian position error, no
    // orientation, joint errors against a real trajectory (IK).
    let g = circle();
    let a = analyze(g);
    let c = a.cartesian.as_ref().unwrap();
    assert!(close(
        c.rms_m,
        g.summary.cartesian_rms_error_m.unwrap(),
        1e-9
    ));
    assert!(c.orientation_rms_rad.is_none());
    assert!(!a.joint.as_ref().unwrap().reference_is_posture);
}

#[test]
fn json_has_the_documented_keys_and_the_library_numbers() {
    let g = quintic();
    let out = torqueloop(&[
        "analyze",
        path(&g.path),
        "--json",
        "--skip-transient",
        "0.2505",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1);
    let v: Value = serde_json::from_str(lines[0]).unwrap();
    for key in [
        "file",
        "duration_s",
        "ticks",
        "missed_commands",
        "dropped_messages",
        "safe_mode_events",
        "joint_rms_error_rad",
        "joint_max_error_rad",
        "cartesian_rms_error_m",
        "cartesian_max_error_m",
        "effort_rms",
        "saturated_fraction",
        "latency_us",
    ] {
        assert!(v.get(key).is_some(), "{key} missing in {v}");
    }
    assert!(v["cartesian_rms_error_m"].is_null() && v["cartesian_max_error_m"].is_null());
    assert_eq!(v["ticks"], g.exp.ticks);
    let rms: Vec<f64> = serde_json::from_value(v["joint_rms_error_rad"].clone()).unwrap();
    assert_all_close("json rms", &rms, &g.summary.joint_rms_error_rad, 1e-12);
    let lat = v["latency_us"]["plant.wakeup_lateness"]
        .as_object()
        .unwrap();
    let keys: Vec<&str> = lat.keys().map(String::as_str).collect();
    assert_eq!(keys, ["max", "p50", "p90", "p99", "p999"]);
    assert!(lat["p50"].as_f64().unwrap() <= lat["max"].as_f64().unwrap());
    // The text table shows the same numbers.
    let out = torqueloop(&["analyze", path(&g.path), "--skip-transient", "0.2505"]);
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains(&report::num(rms[0])), "{table}");
    assert!(table.contains("Timing [µs]") && table.contains("plant.wakeup_lateness"));
}

#[test]
fn a_time_window_restricts_every_figure() {
    let g = quintic();
    let opts = AnalyzeOptions {
        from_s: Some(0.2),
        to_s: Some(0.4),
        ..AnalyzeOptions::default()
    };
    let a = analysis::analyze_file(&g.path, &opts, &mut |_, _| {}).unwrap();
    assert_eq!(
        (a.first_tick, a.last_tick, a.ticks),
        (Some(200), Some(400), 200)
    );
    assert_eq!(a.plant_ticks, 201);
    assert_eq!(a.joint.as_ref().unwrap().samples, 201);
    assert!((a.duration_s - 0.2).abs() < 1e-12);
    // The final state lies after the window and is still seen.
    assert!(a.complete && !a.stopped_at_window_end, "{:?}", a.notes);
    let bad = torqueloop(&["analyze", path(&g.path), "--from", "2", "--to", "1"]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn a_window_far_before_the_end_stops_reading_and_says_so() {
    // 10 kHz for 2.5 s: reading may stop a pairing window (1.64 s) after
    // the end of the window, before the final state.
    let o = Overrides {
        clock: Some(ClockMode::Lockstep),
        duration: Some(2.5),
        rate_hz: Some(10_000.0),
        ..Overrides::default()
    };
    let exp = Experiment::load(
        &common::repo_path("configs/planar2r_quintic_computed_torque.toml"),
        &o,
    )
    .unwrap();
    let log = dir().join("long_10khz.mcap");
    record_lockstep_in_process(&exp, &log, 0.0).unwrap();
    let opts = AnalyzeOptions {
        to_s: Some(0.1),
        ..AnalyzeOptions::default()
    };
    let a = analysis::analyze_file(&log, &opts, &mut |_, _| {}).unwrap();
    assert_eq!(a.plant_ticks, 1000); // ticks 1..=1000 (tick 0 has no timing)
    assert!(a.stopped_at_window_end && !a.complete, "{:?}", a.notes);
    let all = analysis::analyze_file(&log, &AnalyzeOptions::default(), &mut |_, _| {}).unwrap();
    assert!(all.complete && !all.stopped_at_window_end);
    let out = torqueloop(&["analyze", path(&log), "--to", "0.1"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("read up to the end of the time window")
            && text.contains("reading stopped after the end of the time window"),
        "{text}"
    );
}

/// The golden log rewritten with small chunks (same records), so a cut can
/// fall inside a chunk with several complete chunks before it.
fn rechunked(src: &Path, chunk: u64) -> Vec<u8> {
    rewritten(src, chunk, |_| true)
}

/// `src` rewritten with chunks of `chunk` bytes, keeping the messages
/// `keep` accepts.
fn rewritten(src: &Path, chunk: u64, keep: impl Fn(&mcap::Message<'_>) -> bool) -> Vec<u8> {
    let bytes = std::fs::read(src).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(chunk))
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    for idx in &summary.metadata_indexes {
        w.write_metadata(&mcap::read::metadata(&bytes, idx).unwrap())
            .unwrap();
    }
    for idx in &summary.attachment_indexes {
        w.attach(&mcap::read::attachment(&bytes, idx).unwrap())
            .unwrap();
    }
    let mut ids = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if !keep(&m) {
            continue;
        }
        let id = *ids.entry(m.channel.topic.clone()).or_insert_with(|| {
            let s = m.channel.schema.as_ref().unwrap();
            let sid = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(
                sid,
                &m.channel.topic,
                &m.channel.message_encoding,
                &BTreeMap::new(),
            )
            .unwrap()
        });
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&h, &m.data).unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

#[test]
fn a_log_cut_mid_chunk_is_analysed_up_to_its_last_complete_chunk() {
    let g = quintic();
    let full = rechunked(&g.path, 16 << 10);
    let summary = mcap::Summary::read(&full).unwrap().unwrap();
    let chunks = &summary.chunk_indexes;
    assert!(chunks.len() >= 6, "{} chunks", chunks.len());
    let k = chunks.len() / 2;
    let c = &chunks[k];
    let cut = (c.chunk_start_offset + c.chunk_length / 2) as usize;
    // Independent: the messages of the chunks that end before the cut.
    let mut ind = Independent::default();
    for idx in chunks
        .iter()
        .filter(|i| (i.chunk_start_offset + i.chunk_length) as usize <= cut)
    {
        for m in summary.stream_chunk(&full, idx).unwrap() {
            ind.add(&m.unwrap());
        }
    }
    assert!(ind.messages > 0);
    let opts = AnalyzeOptions {
        skip_transient_s: g.skip,
        ..AnalyzeOptions::default()
    };
    let a = analysis::analyze_bytes("cut.mcap", &full[..cut], &opts).unwrap();
    let note = a.truncated.as_deref().expect("a note");
    assert!(
        note.starts_with(&format!("truncated after {} messages", ind.messages)),
        "{note}"
    );
    assert!(a.notes.iter().any(|n| n == note));
    assert!(!a.finalized && !a.complete);
    assert_eq!(a.messages, ind.messages);
    assert_eq!(
        a.last_tick,
        ind.q.keys().last().map(|t| t / g.exp.period_ns)
    );
    let (rms, max, samples) = ind.joint(g.exp.period_ns, g.skip);
    let j = a.joint.as_ref().unwrap();
    assert_eq!(j.samples, samples);
    assert_all_close("rms up to the cut", &j.rms_rad, &rms, 1e-12);
    assert_all_close("max up to the cut", &j.max_rad, &max, 1e-12);
    assert_eq!(a.dropped_messages, 0, "a cut is not a drop");

    // The same file cut exactly after a chunk: no summary, nothing partial.
    let end = (c.chunk_start_offset + c.chunk_length) as usize;
    let b = analysis::analyze_bytes("end.mcap", &full[..end], &opts).unwrap();
    assert!(
        b.truncated
            .as_deref()
            .unwrap()
            .contains("without its summary"),
        "{:?}",
        b.truncated
    );
    assert!(b.messages > a.messages);

    // Through the binary: a note, not an error.
    let p = dir().join("cut.mcap");
    std::fs::write(&p, &full[..cut]).unwrap();
    let out = torqueloop(&["analyze", path(&p)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("note: truncated after"));
}

#[test]
fn damaged_logs_never_panic() {
    let g = quintic();
    let full = rechunked(&g.path, 8 << 10);
    let opts = AnalyzeOptions::default();
    let mut seed = 7u64;
    let mut next = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 33) as usize
    };
    for _ in 0..40 {
        let mut v = full.clone();
        for _ in 0..1 + next() % 4 {
            let i = next() % v.len();
            v[i] ^= 1 << (next() % 8);
        }
        let cut = next() % v.len();
        if std::env::var_os("TL_DEBUG_DAMAGED").is_some() {
            std::fs::write(dir().join("damaged.mcap"), &v).unwrap();
            eprintln!("variant, cut {cut}");
        }
        let _ = analysis::analyze_bytes("x", &v, &opts);
        let _ = analysis::analyze_bytes("x", &v[..cut], &opts);
        torqueloop::log::reader::fuzz_one(&v[..cut]);
    }
}

fn torqueloop(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args(args)
        .output()
        .expect("run torqueloop")
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn bad_files_exit_2_with_a_clear_message() {
    let text = dir().join("notes.mcap");
    std::fs::write(&text, "these are my notes, not a log\n").unwrap();
    let out = torqueloop(&["analyze", path(&text)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("notes.mcap") && err.contains("not an MCAP file"),
        "{err}"
    );

    let empty = dir().join("empty.mcap");
    std::fs::write(&empty, "").unwrap();
    assert_eq!(
        torqueloop(&["analyze", path(&empty)]).status.code(),
        Some(2)
    );
    assert_eq!(
        torqueloop(&["analyze", "/nonexistent/run.mcap"])
            .status
            .code(),
        Some(2)
    );

    // A valid MCAP file with other channels only.
    let mut w = mcap::WriteOptions::new()
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    let sid = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
        .unwrap();
    let ch = w
        .add_channel(sid, "/chatter", "cdr", &BTreeMap::new())
        .unwrap();
    let h = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&h, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00")
        .unwrap();
    w.finish().unwrap();
    let other = dir().join("chatter.mcap");
    std::fs::write(&other, w.into_inner().into_inner()).unwrap();
    let out = torqueloop(&["analyze", path(&other)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("chatter.mcap")
            && err.contains("none of the expected")
            && err.contains("/chatter"),
        "{err}"
    );
}

#[test]
fn two_runs_are_compared_side_by_side() {
    let exact = golden("panda_joint_ct_exact", 0.3, 0.0);
    let mismatch = golden("panda_payload_mismatch", 0.3, 0.0);
    let (a, b) = (analyze(exact), analyze(mismatch));
    let t = compare::table(&[a.clone(), b.clone()]);
    assert_eq!(t.header.len(), 3);
    let row = t
        .rows
        .iter()
        .find(|r| r[0].starts_with("RMS error panda_joint2"))
        .unwrap();
    let ratio = b.joint.as_ref().unwrap().rms_rad[1] / a.joint.as_ref().unwrap().rms_rad[1];
    assert!(ratio > 1.0, "the unknown payload makes tracking worse");
    assert!(
        row[2].contains(&format!("×{ratio:.2}")) || row[2].contains(&format!("×{ratio:.2e}")),
        "{row:?}"
    );
    let out = torqueloop(&["analyze", path(&exact.path), path(&mismatch.path)]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Comparison of 2 runs") && text.contains("(baseline)"),
        "{text}"
    );
    assert_eq!(text.matches("== ").count(), 2);
    let json = torqueloop(&["analyze", path(&exact.path), path(&mismatch.path), "--json"]);
    assert_eq!(String::from_utf8_lossy(&json.stdout).lines().count(), 2);
}

// ---------------------------------------------------------------------------
// Plots: PNGs are decoded here (zlib inflate + PNG unfiltering), SVGs
// checked for their size attributes.

#[test]
fn plots_and_report_are_written_and_decode() {
    let g = circle();
    let out_dir = dir().join("plots");
    let report_path = dir().join("report.md");
    let out = torqueloop(&[
        "analyze",
        path(&g.path),
        "--plots",
        path(&out_dir),
        "--report",
        path(&report_path),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stem = "planar2r_circle_computed_torque";
    for fig in [
        "joints",
        "tracking_error",
        "ee_path",
        "effort",
        "lateness",
        "latency_percentiles",
    ] {
        let png = out_dir.join(format!("{stem}_{fig}.png"));
        let (w, h, ink) =
            decode_png(&std::fs::read(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display())));
        assert!(w >= 800 && h >= 500, "{fig}: {w}×{h}");
        assert!(ink > 0.01, "{fig}: {ink} of the pixels drawn");
        let svg = std::fs::read_to_string(out_dir.join(format!("{stem}_{fig}.svg"))).unwrap();
        assert!(
            svg.contains(&format!("width=\"{w}\"")) && svg.contains(&format!("height=\"{h}\"")),
            "{fig}"
        );
        assert!(svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        if fig == "latency_percentiles" {
            // A log latency axis with the marked percentiles.
            for text in [
                "latency [µs] (log scale)",
                "\np50\n",
                "\np99\n",
                "\np99.9\n",
            ] {
                assert!(svg.contains(text), "{fig}: {text}");
            }
        }
        assert!(
            svg.contains("<text")
                && svg.matches("<polyline").count() + svg.matches("<path").count() > 0
        );
    }
    let md = std::fs::read_to_string(&report_path).unwrap();
    assert!(
        md.contains("# torqueloop run analysis") && md.contains("| RMS [rad] |"),
        "{md}"
    );
    let images: Vec<&str> = md.lines().filter(|l| l.starts_with("![")).collect();
    assert_eq!(images.len(), 6);
    for l in images {
        let rel = &l[l.find("](").unwrap() + 2..l.len() - 1];
        assert!(dir().join(rel).exists(), "{rel}");
    }
    // The library reports what it drew.
    let mut a = analysis::analyze_file(
        &g.path,
        &AnalyzeOptions {
            collect_plots: true,
            ..AnalyzeOptions::default()
        },
        &mut |_, _| {},
    )
    .unwrap();
    a.effort.limits = None;
    let files = plots::write_all(&a, &dir().join("lib-plots"), "x").unwrap();
    assert_eq!(files.len(), 12);
    assert!(files.iter().filter(|f| f.is_png()).all(|f| f.ink > 0.01));
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Decodes an 8-bit RGB PNG: (width, height, share of non-white pixels).
fn decode_png(b: &[u8]) -> (u32, u32, f64) {
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    let (mut pos, mut idat, mut ihdr) = (8, Vec::new(), None);
    loop {
        let len = u32::from_be_bytes(b[pos..pos + 4].try_into().unwrap()) as usize;
        let kind = &b[pos + 4..pos + 8];
        let data = &b[pos + 8..pos + 8 + len];
        let crc = u32::from_be_bytes(b[pos + 8 + len..pos + 12 + len].try_into().unwrap());
        assert_eq!(crc, crc32(&b[pos + 4..pos + 8 + len]), "chunk CRC");
        match kind {
            b"IHDR" => ihdr = Some(data.to_vec()),
            b"IDAT" => idat.extend_from_slice(data),
            b"IEND" => break,
            _ => {}
        }
        pos += 12 + len;
    }
    let ihdr = ihdr.expect("IHDR");
    let w = u32::from_be_bytes(ihdr[0..4].try_into().unwrap());
    let h = u32::from_be_bytes(ihdr[4..8].try_into().unwrap());
    assert_eq!(
        (ihdr[8], ihdr[9], ihdr[12]),
        (8, 2, 0),
        "8-bit RGB, not interlaced"
    );
    let raw = inflate_zlib(&idat);
    let stride = w as usize * 3;
    assert_eq!(raw.len(), h as usize * (stride + 1));
    let mut prev = vec![0u8; stride];
    let mut ink = 0usize;
    for row in raw.chunks_exact(stride + 1) {
        let (f, src) = (row[0], &row[1..]);
        let mut cur = vec![0u8; stride];
        for i in 0..stride {
            let a = if i >= 3 { cur[i - 3] as i32 } else { 0 };
            let up = prev[i] as i32;
            let c = if i >= 3 { prev[i - 3] as i32 } else { 0 };
            let pred = match f {
                0 => 0,
                1 => a,
                2 => up,
                3 => (a + up) / 2,
                4 => {
                    let p = a + up - c;
                    let (pa, pb, pc) = ((p - a).abs(), (p - up).abs(), (p - c).abs());
                    if pa <= pb && pa <= pc {
                        a
                    } else if pb <= pc {
                        up
                    } else {
                        c
                    }
                }
                _ => panic!("filter {f}"),
            };
            cur[i] = src[i].wrapping_add(pred as u8);
        }
        ink += cur
            .chunks_exact(3)
            .filter(|p| p != &[255, 255, 255])
            .count();
        prev = cur;
    }
    (w, h, ink as f64 / (w as f64 * h as f64))
}

/// zlib (RFC 1950) + deflate (RFC 1951) decoder, after zlib's `puff.c`.
fn inflate_zlib(z: &[u8]) -> Vec<u8> {
    assert_eq!(z[0] & 0x0F, 8, "deflate");
    assert_eq!(
        (z[0] as u32 * 256 + z[1] as u32) % 31,
        0,
        "zlib header check"
    );
    struct Bits<'a> {
        d: &'a [u8],
        pos: usize,
        buf: u32,
        cnt: u32,
    }
    impl Bits<'_> {
        fn bits(&mut self, n: u32) -> u32 {
            while self.cnt < n {
                self.buf |= (self.d[self.pos] as u32) << self.cnt;
                self.pos += 1;
                self.cnt += 8;
            }
            let v = self.buf & ((1u64 << n) - 1) as u32;
            self.buf >>= n;
            self.cnt -= n;
            v
        }
        fn decode(&mut self, h: &Huff) -> usize {
            let (mut code, mut first, mut index) = (0i32, 0i32, 0i32);
            for len in 1..16 {
                code |= self.bits(1) as i32;
                let count = h.count[len] as i32;
                if code - count < first {
                    return h.symbol[(index + (code - first)) as usize] as usize;
                }
                index += count;
                first += count;
                first <<= 1;
                code <<= 1;
            }
            panic!("bad Huffman code");
        }
    }
    struct Huff {
        count: [u16; 16],
        symbol: Vec<u16>,
    }
    fn huff(lengths: &[u8]) -> Huff {
        let mut count = [0u16; 16];
        for &l in lengths {
            count[l as usize] += 1;
        }
        count[0] = 0;
        let mut offs = [0u16; 16];
        for len in 1..15 {
            offs[len + 1] = offs[len] + count[len];
        }
        let mut symbol = vec![0u16; lengths.len()];
        for (s, &l) in lengths.iter().enumerate() {
            if l != 0 {
                symbol[offs[l as usize] as usize] = s as u16;
                offs[l as usize] += 1;
            }
        }
        Huff { count, symbol }
    }
    const LBASE: [u16; 29] = [
        3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115,
        131, 163, 195, 227, 258,
    ];
    const LEXT: [u8; 29] = [
        0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
    ];
    const DBASE: [u16; 30] = [
        1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537,
        2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577,
    ];
    const DEXT: [u8; 30] = [
        0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12,
        13, 13,
    ];
    let mut s = Bits {
        d: &z[2..],
        pos: 0,
        buf: 0,
        cnt: 0,
    };
    let mut out: Vec<u8> = Vec::new();
    loop {
        let last = s.bits(1);
        match s.bits(2) {
            0 => {
                s.buf = 0;
                s.cnt = 0;
                let len = u16::from_le_bytes([s.d[s.pos], s.d[s.pos + 1]]) as usize;
                s.pos += 4;
                out.extend_from_slice(&s.d[s.pos..s.pos + len]);
                s.pos += len;
            }
            t @ (1 | 2) => {
                let (lit, dist) = if t == 1 {
                    let mut l = [8u8; 288];
                    l[144..256].fill(9);
                    l[256..280].fill(7);
                    (huff(&l), huff(&[5u8; 30]))
                } else {
                    let nlen = s.bits(5) as usize + 257;
                    let ndist = s.bits(5) as usize + 1;
                    let ncode = s.bits(4) as usize + 4;
                    const ORDER: [usize; 19] = [
                        16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15,
                    ];
                    let mut cl = [0u8; 19];
                    for &o in ORDER.iter().take(ncode) {
                        cl[o] = s.bits(3) as u8;
                    }
                    let lencode = huff(&cl);
                    let mut lengths = vec![0u8; nlen + ndist];
                    let mut i = 0;
                    while i < nlen + ndist {
                        let sym = s.decode(&lencode);
                        if sym < 16 {
                            lengths[i] = sym as u8;
                            i += 1;
                        } else {
                            let (v, rep) = match sym {
                                16 => (lengths[i - 1], 3 + s.bits(2) as usize),
                                17 => (0, 3 + s.bits(3) as usize),
                                _ => (0, 11 + s.bits(7) as usize),
                            };
                            lengths[i..i + rep].fill(v);
                            i += rep;
                        }
                    }
                    (huff(&lengths[..nlen]), huff(&lengths[nlen..]))
                };
                loop {
                    let sym = s.decode(&lit);
                    if sym < 256 {
                        out.push(sym as u8);
                    } else if sym == 256 {
                        break;
                    } else {
                        let k = sym - 257;
                        let len = LBASE[k] as usize + s.bits(LEXT[k] as u32) as usize;
                        let d = s.decode(&dist);
                        let back = DBASE[d] as usize + s.bits(DEXT[d] as u32) as usize;
                        let start = out.len() - back;
                        for j in 0..len {
                            out.push(out[start + j]);
                        }
                    }
                }
            }
            _ => panic!("bad block type"),
        }
        if last == 1 {
            break;
        }
    }
    // Adler-32 of the output.
    let (mut a, mut b) = (1u32, 0u32);
    for &x in &out {
        a = (a + x as u32) % 65521;
        b = (b + a) % 65521;
    }
    let tail = &z[z.len() - 4..];
    assert_eq!(
        u32::from_be_bytes(tail.try_into().unwrap()),
        (b << 16) | a,
        "Adler-32"
    );
    out
}

#[test]
fn unanswered_states_are_missed_commands_and_lost_records_are_drops() {
    let g = quintic();
    let period = g.exp.period_ns;
    // A realtime controller that skipped states 10..20 (it answers only the
    // newest state it sees): no reference for them. That is not a loss.
    let skipped = rewritten(&g.path, 1 << 20, |m| {
        !(m.channel.topic == "/reference/joint_states"
            && (10 * period..20 * period).contains(&m.log_time))
    });
    let run =
        analysis::analyze_bytes("skipped.mcap", &skipped, &AnalyzeOptions::default()).unwrap();
    assert_eq!(run.dropped_messages, 0, "{:?}", run.dropped_per_topic);
    // A controller record lost on the way (its timing and status gone):
    // that is a drop, on each contiguous topic.
    let lost = rewritten(&g.path, 1 << 20, |m| {
        !(matches!(
            m.channel.topic.as_str(),
            "/timing/controller" | "/controller/status"
        ) && (30..33).contains(&m.sequence))
    });
    let run = analysis::analyze_bytes("lost.mcap", &lost, &AnalyzeOptions::default()).unwrap();
    assert_eq!(run.dropped_messages, 6, "{:?}", run.dropped_per_topic);
    assert_eq!(run.dropped_per_topic["/timing/controller"], 3);
}
