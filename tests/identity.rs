//! Runs that cannot hurt each other (issue 23, items 2, 3 and 6; the
//! promises of docs/SECURITY.md): a run has an identity, the recorder
//! accepts only its own run's publishers, and iceoryx2's state is the
//! user's own.

mod common;

use std::collections::BTreeMap;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use torqueloop::ipc::telemetry::{
    PlantRecord, ReportMsg, TelemetryOptions, TelemetryPipe, report_kind,
};
use torqueloop::ipc::{Nonce, Peer, RunIdentity, state_flags};
use torqueloop::log::ros;

fn torqueloop() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_torqueloop"));
    c.current_dir(std::env::temp_dir());
    c
}

fn text(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn spawn(c: &mut Command) -> Child {
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("torqueloop starts")
}

/// A lockstep `run` of `cfg` for `duration` s into `out`.
fn run_cmd(cfg: &Path, duration: &str, out: &Path) -> Command {
    run_clock(cfg, "lockstep", duration, out)
}

/// A `run` of `cfg` with `clock` for `duration` s into `out`.
fn run_clock(cfg: &Path, clock: &str, duration: &str, out: &Path) -> Command {
    let mut c = torqueloop();
    c.args(["run", cfg.to_str().unwrap(), "--clock", clock])
        .args(["--duration", duration, "--out", out.to_str().unwrap()]);
    c
}

/// The `tracking:` lines of a run's stdout (lockstep: a pure function of
/// the experiment).
fn tracking(o: &Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter(|l| l.starts_with("tracking: "))
        .map(str::to_string)
        .collect()
}

/// (topic → [(sequence, data)]) of a finished log.
fn messages(path: &Path) -> BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = BTreeMap::<String, Vec<(u64, Vec<u8>)>>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone())
            .or_default()
            .push((m.sequence as u64, m.data.into_owned()));
    }
    out
}

/// The recorder's metadata of a finished log.
fn recorder_meta(path: &Path) -> BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&bytes, i).unwrap())
        .find(|m| m.name == "torqueloop.recorder")
        .expect("recorder metadata")
        .metadata
}

fn events(msgs: &BTreeMap<String, Vec<(u64, Vec<u8>)>>) -> Vec<ros::Event> {
    msgs.get(ros::TOPIC_EVENTS)
        .map(|v| v.iter().map(|m| ros::decode(&m.1).unwrap()).collect())
        .unwrap_or_default()
}

#[test]
fn two_runs_of_one_experiment_run_side_by_side_each_with_its_own_log() {
    let _g = common::serial();
    let dir = common::scratch_dir("id-side");
    let (cfg, _) = common::experiment_copy(&dir, "planar2r_pd_gravity.toml", "side", "");
    let (a, b, solo) = (
        dir.join("a.mcap"),
        dir.join("b.mcap"),
        dir.join("solo.mcap"),
    );
    let ca = spawn(&mut run_cmd(&cfg, "5", &a));
    let cb = spawn(&mut run_cmd(&cfg, "5", &b));
    let (oa, ob) = (
        ca.wait_with_output().unwrap(),
        cb.wait_with_output().unwrap(),
    );
    assert_eq!(oa.status.code(), Some(0), "{}", text(&oa));
    assert_eq!(ob.status.code(), Some(0), "{}", text(&ob));
    let os = run_cmd(&cfg, "5", &solo).output().unwrap();
    assert_eq!(os.status.code(), Some(0), "{}", text(&os));
    // Two runs, two identities.
    let run_id = |o: &Output| {
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        let line = out
            .lines()
            .find(|l| l.starts_with("run: experiment"))
            .unwrap()
            .to_string();
        line.split_whitespace().nth(4).unwrap().to_string()
    };
    assert_ne!(run_id(&oa), run_id(&ob), "{}\n{}", text(&oa), text(&ob));
    let solo_msgs = messages(&solo);
    let n = 5000; // 5 s at 1 kHz
    for (o, log) in [(&oa, &a), (&ob, &b)] {
        // The run's summary is the solo run's (lockstep is deterministic).
        assert_eq!(tracking(o), tracking(&os), "{}", text(o));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(out.contains("0 dropped"), "{}", text(o));
        // Its log has exactly its own run's records: every state once, the
        // values of the solo run, nothing of the other run.
        let msgs = messages(log);
        let js = &msgs[ros::TOPIC_JOINT_STATES];
        let seqs: Vec<u64> = js.iter().map(|m| m.0).collect();
        assert_eq!(seqs, (0..=n).collect::<Vec<_>>(), "{}", log.display());
        let solo_js = &solo_msgs[ros::TOPIC_JOINT_STATES];
        for (x, y) in js.iter().zip(solo_js) {
            let (p, q): (ros::JointState, ros::JointState) =
                (ros::decode(&x.1).unwrap(), ros::decode(&y.1).unwrap());
            assert_eq!(p, q, "{} at seq {}", log.display(), x.0);
        }
        assert_eq!(
            msgs[ros::TOPIC_CONTROLLER_TIMING].len(),
            solo_msgs[ros::TOPIC_CONTROLLER_TIMING].len()
        );
        let meta = recorder_meta(log);
        assert_eq!(meta["complete"], "true");
        assert!(meta["plant"].contains("\"dropped\":0"), "{meta:?}");
        assert!(
            !events(&msgs)
                .iter()
                .any(|e| e.kind == "drop" || e.kind == "foreign_telemetry"),
            "{:?}",
            events(&msgs)
        );
    }
    std::fs::remove_dir_all(dir).ok();
}

/// The run id a plant started by hand prints on stderr.
fn printed_run_id(child: &mut Child) -> (String, Vec<String>) {
    use std::io::BufRead;
    let err = child.stderr.take().unwrap();
    let mut lines = std::io::BufReader::new(err).lines();
    let mut seen = Vec::new();
    for line in lines.by_ref() {
        let line = line.unwrap();
        seen.push(line.clone());
        if let Some(rest) = line.strip_prefix("plant: run id ") {
            let id = rest.split_whitespace().next().unwrap().to_string();
            // Keep draining in the background so the plant never blocks.
            std::thread::spawn(move || for _ in lines.by_ref() {});
            return (id, seen);
        }
    }
    panic!("no run id printed: {seen:?}");
}

#[test]
fn a_controller_by_name_with_several_runs_is_refused_with_exit_2_listing_them() {
    let _g = common::serial();
    let dir = common::scratch_dir("id-several");
    let (cfg, name) = common::experiment_copy(&dir, "planar2r_pd_gravity.toml", "several", "");
    let plant = || {
        let mut c = torqueloop();
        c.args([
            "plant",
            "--config",
            cfg.to_str().unwrap(),
            "--clock",
            "lockstep",
        ])
        .args(["--duration", "0.5", "--attach-timeout", "30"]);
        spawn(&mut c)
    };
    let (mut p1, mut p2) = (plant(), plant());
    let (id1, _) = printed_run_id(&mut p1);
    let (id2, _) = printed_run_id(&mut p2);
    assert_ne!(id1, id2);
    // Both runs exist; a controller by experiment name must not pick one.
    assert!(common::wait_until(Duration::from_secs(20), || {
        torqueloop::ipc::run::runs_of(&name).is_ok_and(|r| r.len() == 2)
    }));
    let o = torqueloop()
        .args([
            "controller",
            "--config",
            cfg.to_str().unwrap(),
            "--clock",
            "lockstep",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for (id, p) in [(&id1, &p1), (&id2, &p2)] {
        assert!(
            err.contains(&format!("--run-id {id} (plant PID {})", p.id())),
            "{err}"
        );
    }
    // With --run-id it attaches to that run, which then completes.
    let mut c = torqueloop();
    c.args([
        "controller",
        "--config",
        cfg.to_str().unwrap(),
        "--clock",
        "lockstep",
    ])
    .args(["--duration", "0.5", "--run-id", &id1]);
    let oc = c.output().unwrap();
    assert_eq!(oc.status.code(), Some(0), "{}", text(&oc));
    assert!(p1.wait().unwrap().success());
    // SAFETY: kill(2) of our own child.
    unsafe { libc::kill(p2.id() as i32, libc::SIGTERM) };
    let _ = p2.wait();
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_rogue_publisher_on_the_run_log_is_refused_counted_and_the_log_completes() {
    let _g = common::serial();
    let dir = common::scratch_dir("id-rogue");
    let (cfg, name) = common::experiment_copy(
        &dir,
        "planar2r_pd_gravity.toml",
        "rogue",
        common::NO_WATCHDOG,
    );
    let log = dir.join("rogue.mcap");
    // A 3 s realtime run: the rogue comes while it runs.
    let run = spawn(&mut run_clock(&cfg, "realtime", "3", &log));
    let id = torqueloop::ipc::run::join_run(&name, None, Duration::from_secs(20))
        .expect("the run appears")
        .id;
    // A process of the same user that knows the run id but not its nonce
    // publishes garbage on its log services: a "final" state with an
    // absurd sequence number, and a forged end-of-run summary.
    let mut opts = TelemetryOptions::new(&name);
    opts.run = Some(RunIdentity {
        id,
        nonce: Nonce::random(),
    });
    let mut rogue = TelemetryPipe::<PlantRecord>::spawn(&opts).expect("rogue pipe");
    for k in 0..500u64 {
        let mut r = PlantRecord::zeroed();
        r.state.seq = u64::MAX - k;
        r.state.flags = state_flags::FINAL;
        rogue.push(r);
    }
    rogue.report(ReportMsg::new(Peer::Plant, report_kind::SUMMARY, "summary", b"{}").unwrap());
    let stats = rogue.finish();
    assert_eq!(stats.records_sent, 500);
    assert_eq!(stats.records_undelivered, 0);
    let batches = stats.batches_sent;
    assert!(batches >= 8, "{stats:?}");
    assert!(
        !stats.acknowledged,
        "the recorder acknowledges only its own run"
    );
    let o = run.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(out.contains(" 0 dropped"), "{}", text(&o));
    assert!(
        err.contains(&format!("refused {batches} batches and 1 reports")),
        "{}",
        text(&o)
    );
    // The log is complete, has every tick once, and says what was refused.
    let msgs = messages(&log);
    let seqs: Vec<u64> = msgs[ros::TOPIC_JOINT_STATES].iter().map(|m| m.0).collect();
    assert_eq!(seqs, (0..=3000).collect::<Vec<_>>());
    let meta = recorder_meta(&log);
    assert_eq!(meta["complete"], "true");
    assert!(meta["plant"].contains("\"dropped\":0"), "{meta:?}");
    assert_eq!(
        meta["foreign"],
        format!("{{\"batches\":{batches},\"reports\":1}}"),
        "{meta:?}"
    );
    let ev = events(&msgs);
    assert!(ev.iter().any(|e| e.kind == "foreign_telemetry"), "{ev:?}");
    assert_eq!(ev.iter().filter(|e| e.kind == "end").count(), 1, "{ev:?}");
    std::fs::remove_dir_all(dir).ok();
}

/// A root for iceoryx2 named by `TORQUELOOP_IPC_ROOT`.
fn root_in(dir: &Path, tag: &str) -> PathBuf {
    dir.join(format!("ipc-{tag}"))
}

#[test]
fn the_ipc_root_is_made_0700_and_the_shm_files_of_a_run_are_not_world_writable() {
    let _g = common::serial();
    let dir = common::scratch_dir("id-root");
    let (cfg, _) = common::experiment_copy(
        &dir,
        "planar2r_pd_gravity.toml",
        "root",
        common::NO_WATCHDOG,
    );
    let root = root_in(&dir, "fresh");
    let mut c = run_clock(&cfg, "realtime", "3", &dir.join("root.mcap"));
    c.env("TORQUELOOP_IPC_ROOT", &root);
    let child = spawn(&mut c);
    // During the run: the root is private, and so is every shared-memory
    // segment of this user's prefix.
    let prefix = format!("tl{}_", unsafe { libc::geteuid() });
    assert!(common::wait_until(Duration::from_secs(20), || {
        root.join("runs").exists()
    }));
    let m = std::fs::symlink_metadata(&root).unwrap();
    assert!(m.is_dir());
    assert_eq!(m.mode() & 0o777, 0o700);
    let segments = || -> Vec<(String, u32)> {
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                let mode = e.metadata().ok()?.permissions().mode();
                n.starts_with(&prefix).then_some((n, mode & 0o777))
            })
            .collect()
    };
    // The run file comes before the services: wait for their segments.
    common::wait_until(Duration::from_secs(20), || segments().len() > 1);
    let shm = segments();
    assert!(
        shm.iter().any(|(n, _)| n.ends_with(".global_mgmt")),
        "{shm:?}"
    );
    assert!(shm.len() > 1, "the run's segments: {shm:?}");
    for (n, mode) in &shm {
        assert_eq!(mode & 0o077, 0, "/dev/shm/{n} has mode {mode:o}");
    }
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_root_with_a_wrong_mode_owner_or_a_symlink_is_refused_with_exit_2() {
    let dir = common::scratch_dir("id-bad-root");
    let (cfg, _) = common::experiment_copy(&dir, "planar2r_pd_gravity.toml", "badroot", "");
    let refused = |root: &Path, why: &str| {
        for sub in ["plant", "controller", "record"] {
            let mut c = torqueloop();
            c.args([sub, "--config", cfg.to_str().unwrap()])
                .env("TORQUELOOP_IPC_ROOT", root);
            let o = c.output().unwrap();
            assert_eq!(o.status.code(), Some(2), "{sub}, {why}: {}", text(&o));
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(
                err.contains(&root.display().to_string()) && err.contains(why),
                "{sub}: {err}"
            );
        }
    };
    let open = root_in(&dir, "open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    refused(&open, "mode is 0777");
    let link = root_in(&dir, "link");
    let target = root_in(&dir, "target");
    std::fs::create_dir(&target).unwrap();
    std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o700)).unwrap();
    std::os::unix::fs::symlink(&target, &link).unwrap();
    refused(&link, "symbolic link");
    // Another user's directory (possible to set up as root only).
    if unsafe { libc::geteuid() } == 0 {
        let theirs = root_in(&dir, "theirs");
        std::fs::create_dir(&theirs).unwrap();
        std::fs::set_permissions(&theirs, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::chown(&theirs, Some(65534), Some(65534)).unwrap();
        refused(&theirs, "belongs to user 65534");
    } else if std::env::var_os("CI").is_some_and(|v| v == "true") {
        panic!("CI=true: the other-user case needs root");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_live_view_off_loopback_warns_what_it_exposes() {
    let _g = common::serial();
    let dir = common::scratch_dir("id-live");
    let (cfg, _) = common::experiment_copy(&dir, "planar2r_pd_gravity.toml", "live", "");
    let run = |addr: &str| {
        let log = dir.join(format!("live-{}.mcap", addr.replace(['.', ':'], "_")));
        let mut c = run_cmd(&cfg, "0.2", &log);
        c.args(["--live", addr]);
        let o = c.output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let open = run("0.0.0.0:0");
    assert!(
        open.contains("WARNING: the live view on 0.0.0.0:0 is not a loopback address")
            && open.contains("no authentication")
            && open.contains("every channel of the run"),
        "{open}"
    );
    let quiet = run("127.0.0.1:0");
    assert!(!quiet.contains("WARNING"), "{quiet}");
    std::fs::remove_dir_all(dir).ok();
}
