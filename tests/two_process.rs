//! `torqueloop run` with real processes and real iceoryx2 services: a short
//! realtime run and a lockstep run, checking ticks and exit codes.

mod common;

use std::process::Command;

fn torqueloop(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_torqueloop"))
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

fn ticks(stdout: &str) -> u64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("plant: ") && l.contains(" ticks"))
        .expect("plant summary line");
    line["plant: ".len()..]
        .split_whitespace()
        .next()
        .and_then(|t| t.parse().ok())
        .expect("tick count")
}

#[test]
fn realtime_run_of_two_processes() {
    let dir = common::scratch_dir("2p-rt");
    let (exp, _) =
        common::experiment_copy(&dir, "puma560_pd_gravity.toml", "rt", common::NO_WATCHDOG);
    let (code, out, err) = torqueloop(&[
        "run",
        exp.to_str().unwrap(),
        "--clock",
        "realtime",
        "--duration",
        "0.3",
        "--out",
        dir.join("rt.mcap").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    assert_eq!(ticks(&out), 300, "{out}");
    // The watchdog is off; the controller still answers (a loaded machine
    // makes it miss a few).
    assert!(common::missed_commands(&out) < 150, "{out}");
    assert!(
        out.contains("run: recorder exit code 0, plant exit code 0, controller exit code 0"),
        "{out}"
    );
    assert!(out.contains("wakeup_lateness"), "{out}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn lockstep_run_of_two_processes() {
    let exp = common::repo_path("configs/planar2r_circle_computed_torque.toml");
    // The default log runs/<experiment>.mcap: an earlier run's is replaced
    // (a log is never overwritten without --force).
    let (code, out, err) = torqueloop(&[
        "run",
        exp.to_str().unwrap(),
        "--duration",
        "1.5",
        "--rate",
        "2000",
        "--force",
    ]);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    assert_eq!(ticks(&out), 3000, "{out}");
    assert!(out.contains("0 missed commands"), "{out}");
}

#[test]
fn bad_experiment_exits_2_and_names_the_file() {
    let (code, _out, err) = torqueloop(&["run", "/nonexistent/exp.toml"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("/nonexistent/exp.toml"), "{err}");
}

#[test]
fn realtime_run_at_10_khz() {
    // Timing is not asserted (noisy machines); the run must complete every
    // tick and report its misses rather than fail.
    let dir = common::scratch_dir("2p-10k");
    let (exp, _) =
        common::experiment_copy(&dir, "ur5_cartesian_pd.toml", "rt10k", common::NO_WATCHDOG);
    let (code, out, err) = torqueloop(&[
        "run",
        exp.to_str().unwrap(),
        "--clock",
        "realtime",
        "--rate",
        "10000",
        "--duration",
        "0.2",
        "--out",
        dir.join("rt10k.mcap").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    assert_eq!(ticks(&out), 2000, "{out}");
    assert!(common::missed_commands(&out) < 1000, "{out}");
    std::fs::remove_dir_all(dir).ok();
}
