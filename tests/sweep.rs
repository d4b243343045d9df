//! `torqueloop sweep`: a small study run for real (each case three
//! processes in lockstep), its determinism (a case equals `torqueloop run`
//! of its resolved configuration; kill + resume and shards in any order
//! give the table of one run), bad input (exit 2, nothing a resume would
//! take for done), and the Slurm job array on a one-node cluster this test
//! starts and stops itself (tools/slurm_cluster.sh).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::repo_path;
use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_torqueloop");

fn tl(args: &[&str]) -> Output {
    Command::new(EXE)
        .args(args)
        .output()
        .expect("torqueloop runs")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tl-sweep-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 4-case study of the planar 2R: kp grid × 2 Monte Carlo draws of an
/// unknown payload, 0.3 s each. Its name carries the PID (shared memory).
fn study(dir: &Path, tag: &str) -> PathBuf {
    let text = format!(
        "[sweep]\nname = \"t{pid}_{tag}\"\nexperiment = \"{base}\"\nseed = 7\nsamples = 2\n\
         duration = 0.3\n\n[[axis]]\nkey = \"controller.kp\"\nvalues = [60.0, 100.0]\n\n\
         [[axis]]\nkey = \"plant.payload.mass\"\nuniform = {{ low = 0.0, high = 1.0 }}\n",
        pid = std::process::id(),
        base = repo_path("configs/planar2r_pd_gravity.toml").display()
    );
    let p = dir.join(format!("{tag}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn report_csv(out: &Path) -> String {
    ok(&tl(&["sweep", "report", s(out), "--no-plots"]));
    std::fs::read_to_string(out.join("table.csv")).unwrap()
}

/// The manifest's case ids.
fn ids(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["id"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect()
}

/// `analyze --json` without what differs between two runs of one
/// configuration even in lockstep (the file name, wall-clock timing).
fn deterministic(mut v: Value) -> Value {
    let m = v.as_object_mut().unwrap();
    for k in ["file", "latency_us", "latency_source", "overruns"] {
        m.remove(k);
    }
    v
}

#[test]
fn a_study_runs_resumes_and_shards_to_the_same_table() {
    let dir = scratch("main");
    let sweep = study(&dir, "main");

    // plan: deterministic, from any working directory
    let plan = ok(&tl(&["sweep", "plan", s(&sweep), "--json"]));
    let elsewhere = Command::new(EXE)
        .args(["sweep", "plan", s(&sweep), "--json"])
        .current_dir("/")
        .output()
        .unwrap();
    assert_eq!(plan, ok(&elsewhere));
    assert_eq!(plan.lines().count(), 5, "{plan}");
    let text = ok(&tl(&["sweep", "plan", s(&sweep)]));
    assert!(text.contains("total: 4 cases"), "{text}");

    // one uninterrupted run
    let one = dir.join("one");
    let r = ok(&tl(&[
        "sweep",
        "run",
        s(&sweep),
        "--out",
        s(&one),
        "--jobs",
        "2",
    ]));
    assert!(r.contains("4 cases: 4 done, 0 failed now"), "{r}");
    let table = report_csv(&one);
    assert_eq!(table.lines().count(), 5, "{table}");
    assert!(
        table.lines().skip(1).all(|l| l.contains(",done,")),
        "{table}"
    );
    assert_eq!(
        table,
        report_csv(&one),
        "the same study's table twice: the same bytes"
    );
    // a second run skips every case
    let again = ok(&tl(&["sweep", "run", s(&sweep), "--out", s(&one)]));
    assert!(
        again.contains("0 done, 0 failed now; 4 done and 0 failed before"),
        "{again}"
    );

    // each case is `torqueloop run` of its resolved configuration, bit for bit
    for id in ids(&one).iter().take(2) {
        let case = one.join(id);
        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(case.join("summary.json")).unwrap())
                .unwrap();
        let log = case.join("run.mcap");
        let same_log: Value =
            serde_json::from_str(&ok(&tl(&["analyze", "--json", s(&log)]))).unwrap();
        assert_eq!(
            summary, same_log,
            "summary.json is `analyze --json` of the case's log"
        );
        let alone = dir.join(format!("{id}-alone.mcap"));
        ok(&tl(&[
            "run",
            s(&case.join("config.toml")),
            "--clock",
            "lockstep",
            "--out",
            s(&alone),
        ]));
        let rerun: Value =
            serde_json::from_str(&ok(&tl(&["analyze", "--json", s(&alone)]))).unwrap();
        assert_eq!(deterministic(summary), deterministic(rerun), "case {id}");
    }

    // kill the study after its first case, resume: the same table
    let killed = dir.join("killed");
    let mut child = Command::new(EXE)
        .args([
            "sweep",
            "run",
            s(&sweep),
            "--out",
            s(&killed),
            "--jobs",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let done = |d: &Path| {
        std::fs::read_dir(d)
            .map(|e| {
                e.flatten()
                    .filter(|e| e.path().join("summary.json").is_file())
                    .count()
            })
            .unwrap_or(0)
    };
    while done(&killed) < 1 && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL: no chance to clean up
    child.wait().unwrap();
    let partial = done(&killed);
    assert!(
        (1..4).contains(&partial),
        "{partial} cases done when killed"
    );
    // nothing that looks done but is not
    for id in ids(&killed) {
        let c = killed.join(&id);
        if c.join("summary.json").exists() {
            assert!(c.join("figures.json").exists() && c.join("config.toml").exists());
        }
    }
    let r = ok(&tl(&["sweep", "run", s(&sweep), "--out", s(&killed)]));
    assert!(
        r.contains(&format!("{partial} done and 0 failed before")),
        "{r}"
    );
    assert_eq!(report_csv(&killed), table, "kill + resume = one run");

    // shards, in any order: the same table
    let sharded = dir.join("sharded");
    for shard in ["2/3", "0/3", "1/3"] {
        ok(&tl(&[
            "sweep",
            "run",
            s(&sweep),
            "--out",
            s(&sharded),
            "--shard",
            shard,
        ]));
    }
    assert_eq!(report_csv(&sharded), table, "shards = one run");

    // the report: JSON lines, the worst cases with a re-run command, plots
    let rep = ok(&tl(&["sweep", "report", s(&one), "--by", "controller.kp"]));
    assert!(
        rep.contains("4 cases: 4 done, 0 failed, 0 pending"),
        "{rep}"
    );
    assert!(
        rep.contains("re-run: torqueloop run ") && rep.contains("config.toml --clock lockstep"),
        "{rep}"
    );
    assert!(
        rep.contains("joint_rms_error_max_rad by controller.kp:"),
        "{rep}"
    );
    let jl = std::fs::read_to_string(one.join("table.jsonl")).unwrap();
    assert_eq!(jl.lines().count(), 4);
    let first: Value = serde_json::from_str(jl.lines().next().unwrap()).unwrap();
    assert_eq!(first["status"], "done");
    assert!(first["joint_rms_error_max_rad"].as_f64().unwrap() > 0.0);
    assert!(first["settling_time_max_s"].is_number() || first["settling_time_max_s"].is_null());
    let plots: Vec<_> = std::fs::read_dir(one.join("plots"))
        .unwrap()
        .flatten()
        .collect();
    assert!(plots.len() >= 2, "{plots:?}");

    // keep = "summary": no log left
    let lean = dir.join("lean.toml");
    std::fs::write(
        &lean,
        std::fs::read_to_string(&sweep)
            .unwrap()
            .replace("duration = 0.3", "duration = 0.3\nkeep = \"summary\"")
            .replace("values = [60.0, 100.0]", "values = [60.0]")
            .replace("samples = 2", "samples = 1"),
    )
    .unwrap();
    let lean_out = dir.join("lean");
    ok(&tl(&["sweep", "run", s(&lean), "--out", s(&lean_out)]));
    let id = &ids(&lean_out)[0];
    assert!(lean_out.join(id).join("summary.json").is_file());
    assert!(!lean_out.join(id).join("run.mcap").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failing_case_is_recorded_with_its_reason() {
    let dir = scratch("fail");
    // kp = 1e9 is accepted by the loader; the plant leaves its limits → safe mode
    let text = format!(
        "[sweep]\nname = \"t{}_fail\"\nexperiment = \"{}\"\nduration = 0.2\n\
         [[axis]]\nkey = \"controller.kp\"\nvalues = [100.0, 1.0e9]\n",
        std::process::id(),
        repo_path("configs/planar2r_pd_gravity.toml").display()
    );
    let sweep = dir.join("fail.toml");
    std::fs::write(&sweep, text).unwrap();
    let out = dir.join("out");
    let r = ok(&tl(&["sweep", "run", s(&sweep), "--out", s(&out)]));
    assert!(r.contains("1 done, 1 failed now"), "{r}");
    let table = report_csv(&out);
    let bad = table.lines().nth(2).unwrap();
    assert!(bad.starts_with("1,") && bad.contains(",failed,"), "{table}");
    let id = &ids(&out)[1];
    let f: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(id).join("failed.json")).unwrap())
            .unwrap();
    assert!(f["reason"].as_str().unwrap().len() > 10, "{f}");
    assert!(!out.join(id).join("summary.json").exists());
    // a resume keeps the record; --retry-failed runs it again
    let r = ok(&tl(&["sweep", "run", s(&sweep), "--out", s(&out)]));
    assert!(r.contains("1 done and 1 failed before"), "{r}");
    let r = ok(&tl(&[
        "sweep",
        "run",
        s(&sweep),
        "--out",
        s(&out),
        "--retry-failed",
    ]));
    assert!(r.contains("0 done, 1 failed now"), "{r}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn exit2(o: &Output, wants: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for w in wants {
        assert!(err.contains(w), "{err:?} lacks {w:?}");
    }
}

#[test]
fn bad_input_exits_2_before_any_case_runs() {
    let dir = scratch("bad");
    let base = repo_path("configs/planar2r_pd_gravity.toml");
    let write = |name: &str, axes: &str| {
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!(
                "[sweep]\nname = \"t{}_bad\"\nexperiment = \"{}\"\n{axes}",
                std::process::id(),
                base.display()
            ),
        )
        .unwrap();
        p
    };
    let out = dir.join("out");
    let syntax = write(
        "syntax.toml",
        "[[axis]]\nkey = \"controller.kp\"\nvalus = [1.0]\n",
    );
    exit2(
        &tl(&["sweep", "run", s(&syntax), "--out", s(&out)]),
        &["syntax.toml:6: axis[0].valus: unknown field `valus`"],
    );
    let lacks = write(
        "lacks.toml",
        "[[axis]]\nkey = \"controller.kq\"\nvalues = [1.0, 2.0]\n",
    );
    exit2(
        &tl(&["sweep", "run", s(&lacks), "--out", s(&out)]),
        &[
            "lacks.toml:5: axis controller.kq: case 0 (controller.kq = 1.0) is refused by the experiment",
            "unknown field `kq`",
        ],
    );
    let refuses = write(
        "refuses.toml",
        "[[axis]]\nkey = \"controller.kp\"\nvalues = [1.0, 2.0]\n[[axis]]\nkey = \"experiment.q0\"\nvalues = [[0.0, 1.0], [0.0, 99.0]]\n",
    );
    exit2(
        &tl(&["sweep", "run", s(&refuses), "--out", s(&out)]),
        &[
            "refuses.toml:8: axis experiment.q0: case 1 (",
            "outside the limits",
        ],
    );
    assert!(
        !out.exists(),
        "nothing is written for a study that cannot run"
    );
    let good = write(
        "good.toml",
        "[[axis]]\nkey = \"controller.kp\"\nvalues = [1.0]\n",
    );
    exit2(
        &tl(&["sweep", "run", s(&good), "--out", "/proc/torqueloop/no"]),
        &["/proc/torqueloop/no", "cannot create the study directory"],
    );
    exit2(
        &tl(&["sweep", "run", s(&good), "--shard", "3/3"]),
        &["need 0 ≤ I < N"],
    );
    exit2(&tl(&["sweep", "report", s(&dir)]), &["manifest"]);
    // no Slurm on PATH
    let o = Command::new(EXE)
        .args([
            "sweep",
            "slurm",
            s(&good),
            "--out",
            s(&dir.join("sl")),
            "--submit",
        ])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    exit2(&o, &["Slurm is not there"]);
    assert!(
        dir.join("sl/sweep.sbatch").is_file(),
        "the script is written all the same"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Stops the cluster when the test ends, however it ends.
struct Cluster(PathBuf);

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(repo_path("tools/slurm_cluster.sh"))
            .args(["stop", s(&self.0)])
            .status();
    }
}

#[test]
fn a_slurm_array_job_runs_the_study_on_a_real_cluster() {
    let ci = std::env::var_os("CI").is_some_and(|v| v == "true");
    let root = unsafe { libc::geteuid() } == 0;
    let have = |c: &str| {
        std::env::var_os("PATH")
            .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(c).is_file()))
    };
    let missing: Vec<&str> = ["slurmctld", "slurmd", "sbatch", "sinfo", "munged"]
        .into_iter()
        .filter(|c| !have(c))
        .collect();
    if !root || !missing.is_empty() {
        let why = format!("root: {root}, missing: {missing:?} (apt-get install slurm-wlm munge)");
        assert!(!ci, "CI must run the Slurm test: {why}");
        eprintln!("skipped: {why}");
        return;
    }
    let dir = scratch("slurm");
    let cluster = Cluster(dir.join("cluster"));
    let start = Command::new(repo_path("tools/slurm_cluster.sh"))
        .args(["start", s(&cluster.0)])
        .output()
        .unwrap();
    let started = ok(&start);
    let conf = started
        .trim()
        .strip_prefix("export SLURM_CONF=")
        .expect("the script says SLURM_CONF")
        .to_string();
    let sweep = study(&dir, "slurm");
    let out = dir.join("shared");
    let o = Command::new(EXE)
        .args([
            "sweep",
            "slurm",
            s(&sweep),
            "--out",
            s(&out),
            "--array-size",
            "3",
            "--submit",
            "--wait",
        ])
        .env("SLURM_CONF", &conf)
        .output()
        .unwrap();
    let said = ok(&o);
    assert!(
        said.contains("3 array tasks over 4 cases") && said.contains("submitted job"),
        "{said}"
    );
    let logs: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("slurm-"))
        .collect();
    assert_eq!(logs.len(), 3, "one log per array task");
    for l in &logs {
        let t = std::fs::read_to_string(l.path()).unwrap();
        assert!(
            t.contains("shard ") && t.contains(" done, 0 failed now"),
            "{t}"
        );
    }
    let table = report_csv(&out);
    // the same study run here, in one piece
    let here = dir.join("here");
    ok(&tl(&["sweep", "run", s(&sweep), "--out", s(&here)]));
    assert_eq!(
        table,
        report_csv(&here),
        "the array job's table = one local run"
    );
    drop(cluster);
    let _ = std::fs::remove_dir_all(&dir);
}
