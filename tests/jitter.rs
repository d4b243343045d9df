//! `torqueloop jitter` as a user runs it (the real binary): the JSON report
//! is complete and consistent, `--ipc` works and leaves no iceoryx2
//! services behind, cyclictest is compared or reported missing, and bad
//! input exits 2. Only correctness is asserted, never timing.

use std::process::{Command, Output};

use serde_json::Value;

mod common;

fn jitter(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .arg("jitter")
        .args(args)
        .output()
        .expect("run torqueloop jitter")
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "exit {:?}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    // Exactly one JSON object on stdout.
    let mut stream = serde_json::Deserializer::from_str(&text).into_iter::<Value>();
    let v = stream
        .next()
        .expect("a JSON object on stdout")
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {text}"));
    assert!(stream.next().is_none(), "more than one JSON value: {text}");
    assert!(v.is_object(), "{v}");
    v
}

fn online_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

const PERCENTILES: [&str; 7] = [
    "min_us", "p50_us", "p90_us", "p99_us", "p999_us", "p9999_us", "max_us",
];

/// count, ordered percentiles, late ≤ count.
fn check_stats(v: &Value, what: &str, expected_count: u64, tolerance: u64) {
    let count = v["count"]
        .as_u64()
        .unwrap_or_else(|| panic!("{what}: count in {v}"));
    assert!(
        count.abs_diff(expected_count) <= tolerance,
        "{what}: count {count}, expected {expected_count} ± {tolerance}"
    );
    let p: Vec<f64> = PERCENTILES
        .iter()
        .map(|k| {
            v[k].as_f64()
                .unwrap_or_else(|| panic!("{what}: {k} missing in {v}"))
        })
        .collect();
    assert!(p[0] >= 0.0, "{what}: {p:?}");
    assert!(
        p.windows(2).all(|w| w[0] <= w[1]),
        "{what}: percentiles not ordered: {p:?}"
    );
}

#[test]
fn short_run_json_is_complete_and_consistent() {
    let v = json_of(&jitter(&[
        "--rate",
        "1000",
        "--duration",
        "0.2",
        "--policy",
        "other",
        "--cores",
        "0",
        "--json",
    ]));
    for key in [
        "rate_hz",
        "duration_s",
        "policy",
        "priority",
        "settings",
        "cores",
    ] {
        assert!(v.get(key).is_some(), "key {key} missing: {v}");
    }
    assert_eq!(v["rate_hz"], 1000.0);
    assert_eq!(v["duration_s"], 0.2);
    assert_eq!(v["policy"], "other");
    assert_eq!(v["interrupted"], false);
    for key in [
        "fifo",
        "mlockall",
        "dma_latency",
        "timer_slack",
        "pinned",
        "warnings",
    ] {
        assert!(v["settings"].get(key).is_some(), "settings.{key}: {v}");
    }
    // SCHED_OTHER was asked for, so FIFO is never in effect.
    assert_eq!(v["settings"]["fifo"], false);
    assert!(v.get("ipc").is_none() && v.get("cyclictest").is_none());
    let cores = v["cores"].as_array().expect("cores array");
    assert_eq!(cores.len(), 1);
    let c = &cores[0];
    assert_eq!(c["core"], 0);
    // rate · duration = 200 wake-ups (every release is counted).
    check_stats(c, "core 0", 200, 2);
    let late = c["late_count"].as_u64().expect("late_count");
    assert!(late <= c["count"].as_u64().unwrap_or(0));
    // The releases that slept plus the caught-up overruns are all of them.
    let overruns = c["overruns"].as_u64().expect("overruns");
    check_stats(&c["slept"], "core 0 slept", 200 - overruns, 0);
}

#[test]
fn default_cores_and_text_output() {
    let out = jitter(&["--rate", "2000", "--duration", "0.05", "--policy", "other"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("timer wake-up lateness"), "{text}");
    assert!(text.contains("real-time settings in effect"), "{text}");
    assert!(
        text.contains("late (> 10 % of the period = 50.0 µs)"),
        "{text}"
    );
    for core in 0..online_cores().min(2) {
        assert!(text.contains(&format!("core {core} ")), "{text}");
    }
}

#[test]
fn ipc_ping_pong_short_run() {
    if online_cores() < 2 {
        common::cannot_run("ipc_ping_pong_short_run: --ipc needs two cores");
        return;
    }
    let v = json_of(&jitter(&[
        "--rate",
        "1000",
        "--duration",
        "0.1",
        "--policy",
        "other",
        "--cores",
        "0,1",
        "--ipc",
        "--json",
    ]));
    assert_eq!(v["cores"].as_array().map(Vec::len), Some(2));
    let ipc = &v["ipc"];
    assert_eq!(ipc["ping_core"], 0);
    assert_eq!(ipc["pong_core"], 1);
    assert_eq!(ipc["pings_per_wait"], 100);
    for wait in ["spin", "event"] {
        let lost = ipc[wait]["lost"].as_u64().expect("lost");
        // Every ping is either answered (and in the histogram) or lost.
        check_stats(&ipc[wait], wait, 100 - lost, 0);
        assert!(lost < 100, "{wait}: all pings lost");
    }
    assert_eq!(ipc["services_removed"], true, "{ipc}");
    // And seen from another process: none of the experiment's services is
    // left behind.
    use iceoryx2::prelude::*;
    set_log_level(LogLevel::Error);
    let exp = ipc["experiment"].as_str().expect("experiment name");
    assert!(exp.starts_with("jitter-"));
    // The ping-pong's one run is named after its experiment; the services
    // live in this user's iceoryx2 root (torqueloop::ipc::user).
    let run = torqueloop::ipc::RunId(torqueloop::ipc::experiment_hash(exp));
    let config = torqueloop::ipc::user::config().expect("this user's iceoryx2 config");
    for (svc, pattern) in [
        ("state", MessagingPattern::Blackboard),
        ("command", MessagingPattern::Blackboard),
        ("state_event", MessagingPattern::Event),
        ("command_event", MessagingPattern::Event),
    ] {
        let name =
            ServiceName::new(&format!("torqueloop/{exp}/{run}/{svc}")).expect("service name");
        let exists = ipc::Service::does_exist(&name, config, pattern).expect("query iceoryx2");
        assert!(!exists, "service {name:?} left behind");
    }
    let left = torqueloop::ipc::existing_services(exp).expect("list services");
    assert!(left.is_empty(), "services left behind: {left:?}");
}

#[test]
fn cyclictest_missing_is_reported_not_an_error() {
    let empty = std::env::temp_dir().join(format!("tl-jitter-empty-path-{}", std::process::id()));
    std::fs::create_dir_all(&empty).expect("temp dir");
    let out = Command::new(env!("CARGO_BIN_EXE_torqueloop"))
        .args([
            "jitter",
            "--rate",
            "1000",
            "--duration",
            "0.02",
            "--policy",
            "other",
            "--cores",
            "0",
            "--vs-cyclictest",
            "--json",
        ])
        .env("PATH", &empty)
        .output()
        .expect("run torqueloop jitter");
    let _ = std::fs::remove_dir(&empty);
    let v = json_of(&out);
    assert_eq!(v["cyclictest"]["available"], false, "{v}");
    let msg = v["cyclictest"]["message"].as_str().unwrap_or_default();
    assert!(
        msg.contains("not on PATH") && msg.contains("rt-tests"),
        "{msg}"
    );
}

#[test]
fn vs_cyclictest_when_installed() {
    let found = std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join("cyclictest").is_file()));
    // CI installs rt-tests (.ci/run), so there the comparison must run.
    if !found {
        common::cannot_run("vs_cyclictest_when_installed: cyclictest (rt-tests) is not installed");
        return;
    }
    let v = json_of(&jitter(&[
        "--rate",
        "2000",
        "--duration",
        "0.1",
        "--policy",
        "other",
        "--cores",
        "0",
        "--vs-cyclictest",
        "--json",
    ]));
    let ct = &v["cyclictest"];
    assert_eq!(ct["available"], true, "{ct}");
    if let Some(e) = ct.get("error") {
        // E.g. not permitted to lock memory as a normal user: reported.
        common::cannot_run(&format!(
            "vs_cyclictest_when_installed: cyclictest could not run: {e}"
        ));
        return;
    }
    assert_eq!(ct["interval_us"], 500);
    assert_eq!(ct["loops"], 200);
    let c = &ct["cores"][0];
    assert_eq!(c["core"], 0);
    assert_eq!(c["count"], 200, "{c}");
    for k in ["min", "p50", "p90", "p99", "p999", "p9999", "max"] {
        assert!(c["ratio"].get(k).is_some(), "ratio.{k}: {c}");
        assert!(c["ratio_slept"].get(k).is_some(), "ratio_slept.{k}: {c}");
    }
}

#[test]
fn bad_inputs_exit_2_with_a_message() {
    let cases: &[(&[&str], &str)] = &[
        (&["--cores", "0,4096"], "CPU core 4096 does not exist"),
        (&["--cores", "0,0"], "listed twice"),
        (&["--rate", "0"], "--rate"),
        (&["--rate", "-100"], "--rate"),
        (&["--rate", "200000"], "100 kHz"),
        (&["--duration", "0"], "--duration"),
        (&["--duration", "-2"], "--duration"),
        (&["--priority", "0"], "1..=99"),
        (&["--priority", "120"], "1..=99"),
        (&["--ipc", "--cores", "0"], "--ipc needs two cores"),
        // clap's own usage errors exit 2 as well.
        (&["--policy", "rr"], "rr"),
        (&["--cores", "x"], "x"),
    ];
    for (args, needle) in cases {
        let out = jitter(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: nothing measured");
    }
}
