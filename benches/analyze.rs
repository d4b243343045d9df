//! Throughput of `torqueloop analyze` on a generated large log.
//!
//! Run: `cargo bench --bench analyze` (options after `--`: `--minutes M`
//! of 1 kHz run to generate, default 10; `--runs R`, default 5).
//!
//! The log is generated once into `target/analyze-bench/` and reused: a
//! 1 kHz lockstep run of `configs/panda_joint_ct_exact.toml` (7 joints, a
//! sinusoid that keeps moving, so the data compresses like a real run)
//! written with the recorder's [`McapLog`] in the layout of a real-time
//! recording — every message of a tick, one chunk per 100 ticks (the
//! recorder closes a chunk every 100 ms), timestamps with a few µs of
//! jitter, histogram snapshots and events at the end.
//!
//! It prints messages per second (median of the runs) for: the reader alone
//! (decompression + record framing), and the whole analysis with the
//! allocation-free CDR views and with serde (`cdr` crate), each on one
//! thread and with the reader on a second thread (the default).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Rotation3, UnitQuaternion};
use torqueloop::analysis::{self, AnalyzeOptions, Decoder};
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::dynamics::{self, Data};
use torqueloop::ipc::telemetry::{ControllerRecord, PlantRecord};
use torqueloop::log::events::EventKind;
use torqueloop::log::reader::{self, LogVisitor, MessageRef, ReadOptions};
use torqueloop::log::ros::Event;
use torqueloop::log::writer::{LogInfo, McapLog};
use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};
use torqueloop::rt::hist::LatencyHistogram;

#[path = "../tests/common/mod.rs"]
mod common;

const EXPERIMENT: &str = "panda_joint_ct_exact";
const TICKS_PER_CHUNK: u64 = 100;

fn jitter(k: u64, salt: u64) -> u64 {
    let mut z = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) % 40_000
}

fn generate(path: &Path, minutes: f64) {
    let o = Overrides {
        clock: Some(ClockMode::Lockstep),
        duration: Some(minutes * 60.0),
        ..Overrides::default()
    };
    let exp = Experiment::load(
        &common::repo_path(&format!("configs/{EXPERIMENT}.toml")),
        &o,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let model = exp.plant_model.clone();
    let mut data = Data::new(&model);
    let info = LogInfo {
        period_ns: exp.period_ns,
        joint_names: model.joints.iter().map(|j| j.name.clone()).collect(),
    };
    let tmp = path.with_extension("partial");
    let mut log = McapLog::create(&tmp, info).unwrap();
    let mut run = BTreeMap::new();
    run.insert("experiment".to_string(), exp.name.clone());
    run.insert("period_ns".into(), exp.period_ns.to_string());
    run.insert("rate_hz".into(), exp.rate_hz.to_string());
    run.insert("ticks".into(), exp.ticks.to_string());
    run.insert("controller_law".into(), exp.controller.law().to_string());
    run.insert("reference".into(), "joint".into());
    run.insert("clock".into(), "realtime".into());
    run.insert("robot_file".into(), exp.robot_path.display().to_string());
    log.metadata("torqueloop.run", run).unwrap();
    let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
    let mut ctrl = ControllerCore::new(exp.build_controller().unwrap());
    let mut hists = [
        ("plant", LatencyHistogram::new("wakeup_lateness")),
        ("plant", LatencyHistogram::new("round_trip")),
        ("controller", LatencyHistogram::new("receive_latency")),
    ];
    let t0 = 1_000_000_000_000u64;
    let period = exp.period_ns;
    let mut ee = |q: &[f64]| {
        dynamics::forward_kinematics(&model, &mut data, q);
        let f = dynamics::kinematics::frame_pose(&data, model.ee_frame);
        let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(f.rot));
        ([f.trans.x, f.trans.y, f.trans.z], [r.i, r.j, r.k, r.w])
    };
    let mut state = *plant.state();
    state.t_pub_ns = t0 + 3_000;
    let pose = ee(&state.q[..model.dof()]);
    log.write_plant(
        &PlantRecord {
            state,
            ..PlantRecord::zeroed()
        },
        Some(pose),
    )
    .unwrap();
    log.write_event(
        &Event {
            source: "plant".into(),
            kind: EventKind::Start.as_str().into(),
            ..Default::default()
        },
        t0,
    )
    .unwrap();
    for k in 0..exp.ticks {
        let rx = state.t_pub_ns + 5_000 + jitter(k, 1) / 8;
        let mut cmd = *ctrl.answer(&state, rx);
        cmd.t_sent_ns = rx + 8_000 + jitter(k, 2) / 10;
        log.write_controller(&ControllerRecord {
            log_seq: k,
            cmd,
            t_state_pub_ns: state.t_pub_ns,
            t_done_ns: cmd.t_sent_ns + 500,
            manipulability: 0.0,
            state_flags: state.flags,
            ..ControllerRecord::zeroed()
        })
        .unwrap();
        let scheduled = t0 + (k + 1) * period;
        let woke = scheduled + 2_000 + jitter(k, 3) / 4;
        plant.tick(Some(&cmd));
        if k + 1 == exp.ticks {
            plant.mark_final();
        }
        let mut next = *plant.state();
        next.t_pub_ns = woke + 12_000 + jitter(k, 4) / 10;
        hists[0].1.record(woke - scheduled);
        hists[1].1.record(cmd.t_sent_ns - state.t_pub_ns);
        hists[2].1.record(rx - state.t_pub_ns);
        let pose = ee(&next.q[..model.dof()]);
        log.write_plant(
            &PlantRecord {
                state: next,
                t_scheduled_ns: scheduled,
                t_woke_ns: woke,
                t_done_ns: next.t_pub_ns + 300,
                round_trip_ns: cmd.t_sent_ns - state.t_pub_ns,
                answered_seq: cmd.answers_seq,
                missed: 0,
                events: 0,
                contact: plant.contact_record(),
                tau_ext: plant.tau_ext_record(),
            },
            Some(pose),
        )
        .unwrap();
        if (k + 1) % TICKS_PER_CHUNK == 0 {
            log.flush().unwrap();
        }
        state = next;
    }
    for (source, h) in &hists {
        let s = h.stats();
        let msg = torqueloop::log::ros::Histogram::from_stats(
            source,
            h.name(),
            &s,
            torqueloop::rt::hist::encode_v2(h.histogram()),
        );
        log.write_histogram(&msg, exp.ticks * period, t0).unwrap();
    }
    log.write_event(
        &Event {
            tick: exp.ticks,
            source: "plant".into(),
            kind: EventKind::End.as_str().into(),
            ..Default::default()
        },
        t0,
    )
    .unwrap();
    log.finish().unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

struct Count(u64);

impl LogVisitor for Count {
    fn message(&mut self, m: &MessageRef<'_>) {
        self.0 += 1;
        std::hint::black_box(m.data);
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str, default: f64| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    // `cargo bench` passes `--bench`; `cargo test --all-targets` runs this
    // binary without it: then only a short smoke run (a few seconds of log,
    // one pass) so CI checks the bench still works without paying for it.
    let smoke = !args.iter().any(|a| a == "--bench");
    let minutes = get("--minutes", if smoke { 0.05 } else { 10.0 });
    let runs = get("--runs", if smoke { 1.0 } else { 5.0 }).max(1.0) as usize;
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/analyze-bench");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{EXPERIMENT}-{minutes}min-v1.mcap"));
    if !path.exists() {
        eprintln!("generating {} ({minutes} min at 1 kHz) …", path.display());
        let t = Instant::now();
        generate(&path, minutes);
        eprintln!("generated in {:.1} s", t.elapsed().as_secs_f64());
    }
    let size = std::fs::metadata(&path).unwrap().len();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    println!(
        "log: {} ({:.1} MB), machine: {cpu}, {cores} cores",
        path.display(),
        size as f64 / 1e6
    );

    let mut messages = 0u64;
    let mut measure = |label: &str, f: &mut dyn FnMut() -> u64| {
        let mut rates = Vec::new();
        let mut secs = Vec::new();
        for _ in 0..runs {
            let t = Instant::now();
            let n = f();
            let s = t.elapsed().as_secs_f64();
            messages = n;
            rates.push(n as f64 / s);
            secs.push(s);
        }
        let rate = median(rates);
        println!(
            "{label:<44} {:>6.2} M msg/s  (median of {runs}: {:.3} s for {n} messages; one hour at 1 kHz ≈ {:.1} s)",
            rate / 1e6,
            median(secs),
            messages as f64 / (minutes * 60.0) * 3600.0 / rate,
            n = messages,
        );
    };
    for threaded in [false, true] {
        let label = format!(
            "reader only ({})",
            if threaded { "2 threads" } else { "1 thread" }
        );
        measure(&label, &mut || {
            let mut c = Count(0);
            let opts = ReadOptions {
                threaded,
                ..ReadOptions::default()
            };
            reader::read_file(&path, &mut c, &opts).unwrap();
            c.0
        });
    }
    for decoder in [Decoder::Views, Decoder::Serde] {
        for threaded in [false, true] {
            let label = format!(
                "analyze, {} ({})",
                match decoder {
                    Decoder::Views => "CDR views",
                    Decoder::Serde => "serde/cdr",
                },
                if threaded { "2 threads" } else { "1 thread" }
            );
            measure(&label, &mut || {
                let opts = AnalyzeOptions {
                    decoder,
                    read: ReadOptions {
                        threaded,
                        ..ReadOptions::default()
                    },
                    ..AnalyzeOptions::default()
                };
                let a = analysis::analyze_file(&path, &opts, &mut |_, _| {}).unwrap();
                a.messages
            });
        }
    }
    measure(
        "analyze with plot series (CDR views, 2 threads)",
        &mut || {
            let opts = AnalyzeOptions {
                collect_plots: true,
                ..AnalyzeOptions::default()
            };
            analysis::analyze_file(&path, &opts, &mut |_, _| {})
                .unwrap()
                .messages
        },
    );
}
