//! External controllers ("bring your own controller", issue 13) with real
//! processes: `torqueloop run --external-controller` plus the Rust example
//! client (`examples/pd_gravity_client.rs`) or the Python one
//! (`python/examples/pd_gravity.py`):
//!
//! - lockstep: each client gives the joint trajectory of the built-in
//!   `pd_gravity` law on the same experiment to 1e-9 rad;
//! - realtime 1 kHz, 2 s, Python: runs to the end, the log is complete,
//!   missed commands are reported;
//! - nobody attaches: a clear message and a non-zero exit;
//! - a client with the wrong DOF, another protocol version, or for another
//!   experiment file is refused, naming both sides;
//! - two clients: the second is refused; the first killed (SIGKILL): safe
//!   mode, and a new client re-attaches and resumes control;
//! - SIGINT or SIGTERM to the Python client while it waits: STOP, both
//!   exit 0.
//!
//! The Python side runs in the venv that `tools/test.sh` makes
//! (`tools/client_venv.sh`: `pip install ./python pin`) or the interpreter
//! in `TORQUELOOP_CLIENT_PYTHON`; without it these tests fail (no skip).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use common::{NO_WATCHDOG, StateProbe, experiment_copy, in_safe_mode, scratch_dir, serial};
use torqueloop::ipc::PROTOCOL_VERSION;
use torqueloop::log::ros;

const EXE: &str = env!("CARGO_BIN_EXE_torqueloop");
const CONFIG: &str = "planar2r_pd_gravity.toml";

/// The example client, built next to the binary (`cargo test
/// --all-targets` and `cargo build --examples` build it).
fn rust_client() -> PathBuf {
    let exe = Path::new(EXE);
    let p = exe
        .parent()
        .expect("target dir")
        .join("examples/pd_gravity_client");
    assert!(
        p.exists(),
        "{} is missing: build it with `cargo build --example pd_gravity_client` \
         (`cargo test --all-targets` does)",
        p.display()
    );
    p
}

/// The Python interpreter with `torqueloop_client` and `pin` installed.
fn python() -> PathBuf {
    let p = std::env::var_os("TORQUELOOP_CLIENT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| common::repo_path("tools/.venv-client/bin/python"));
    assert!(
        p.exists(),
        "{} is missing: run tools/client_venv.sh (tools/test.sh does) or set \
         TORQUELOOP_CLIENT_PYTHON to a python with `pip install ./python pin`",
        p.display()
    );
    p
}

fn py_example() -> PathBuf {
    common::repo_path("python/examples/pd_gravity.py")
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn spawn(cmd: &mut Command) -> Child {
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("process starts")
}

/// `run` with the given extra arguments (in `dir`).
fn run_cmd(cfg: &Path, dir: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(EXE);
    c.arg("run").arg(cfg).args(extra).current_dir(dir);
    c
}

/// Waits for `child` at most `limit` (then kills it and fails).
fn finish(child: Child, limit: Duration, who: &str) -> Output {
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(o) => o.expect("wait"),
        Err(_) => {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            panic!("{who} did not finish within {limit:?}");
        }
    }
}

/// The joint positions of every `/joint_states` message of a log.
fn trajectory(log: &Path) -> Vec<Vec<f64>> {
    let bytes = std::fs::read(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let mut q = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("a clean log");
        if m.channel.topic == ros::TOPIC_JOINT_STATES {
            let js: ros::JointState = ros::decode(&m.data).expect("JointState");
            q.push(js.position);
        }
    }
    q
}

fn plant_json(dir: &Path) -> serde_json::Value {
    let p = dir.join("json/plant.json");
    let t = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&t).unwrap()
}

/// The built-in law's lockstep trajectory, and the one of the client that
/// `client` starts against `run --external-controller`.
fn compare_lockstep(tag: &str, client: impl FnOnce(&Path) -> Command) {
    let _g = serial();
    let dir = scratch_dir(&format!("ext-{tag}"));
    let (cfg, _) = experiment_copy(&dir, CONFIG, tag, "");
    let builtin = dir.join("builtin.mcap");
    let o = run_cmd(&cfg, &dir, &["--out", builtin.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "built-in run: {}", text(&o));

    let external = dir.join("external.mcap");
    let json = dir.join("json");
    let run = spawn(&mut run_cmd(
        &cfg,
        &dir,
        &[
            "--external-controller",
            "--out",
            external.to_str().unwrap(),
            "--json-dir",
            json.to_str().unwrap(),
        ],
    ));
    let c = spawn(&mut client(&cfg));
    let co = finish(c, Duration::from_secs(60), "the client");
    let ro = finish(run, Duration::from_secs(60), "run");
    assert!(co.status.success(), "client: {}", text(&co));
    assert!(ro.status.success(), "run: {}", text(&ro));
    let s = &plant_json(&dir)["summary"];
    assert_eq!(s["missed_commands"], 0, "{s}");
    assert_eq!(s["ticks"], 2000, "{s}");

    let (a, b) = (trajectory(&builtin), trajectory(&external));
    assert_eq!(a.len(), 2001, "built-in: states 0..=2000 logged");
    assert_eq!(a.len(), b.len(), "both logs have every state");
    let mut worst = (0, 0.0f64);
    for (k, (qa, qb)) in a.iter().zip(&b).enumerate() {
        assert_eq!(qa.len(), 2);
        for (x, y) in qa.iter().zip(qb) {
            let e = (x - y).abs();
            if e.is_nan() || e > worst.1 {
                worst = (k, if e.is_nan() { f64::INFINITY } else { e });
            }
        }
    }
    assert!(
        worst.1 <= 1e-9,
        "{tag}: the trajectories differ by {:.3e} rad at state {} (built-in {:?}, client {:?})",
        worst.1,
        worst.0,
        a[worst.0],
        b[worst.0]
    );
    // The comparison is not vacuous: the arm moved half a radian.
    let moved = (a[2000][0] - a[0][0]).abs();
    assert!(moved > 0.4, "the arm moved {moved} rad");
}

#[test]
fn lockstep_rust_client_gives_the_built_in_trajectory_to_1e_9_rad() {
    compare_lockstep("rust", |cfg| {
        let mut c = Command::new(rust_client());
        c.arg("--config").arg(cfg);
        c
    });
}

#[test]
fn lockstep_python_client_gives_the_built_in_trajectory_to_1e_9_rad() {
    compare_lockstep("py", |cfg| {
        let mut c = Command::new(python());
        c.arg(py_example()).arg("--config").arg(cfg);
        c
    });
}

#[test]
fn python_client_runs_2_s_realtime_at_1_khz_with_a_complete_log() {
    let _g = serial();
    let dir = scratch_dir("ext-pyrt");
    let (cfg, _) = experiment_copy(&dir, CONFIG, "pyrt", NO_WATCHDOG);
    let log = dir.join("rt.mcap");
    let run = spawn(&mut run_cmd(
        &cfg,
        &dir,
        &[
            "--external-controller",
            "--clock",
            "realtime",
            "--out",
            log.to_str().unwrap(),
            "--json-dir",
            dir.join("json").to_str().unwrap(),
        ],
    ));
    let c = spawn(
        Command::new(python())
            .arg(py_example())
            .arg("--config")
            .arg(&cfg)
            .arg("--core")
            .arg("1"),
    );
    let co = finish(c, Duration::from_secs(60), "the Python client");
    let ro = finish(run, Duration::from_secs(60), "run");
    assert!(co.status.success(), "client: {}", text(&co));
    assert!(ro.status.success(), "run: {}", text(&ro));
    let out = String::from_utf8_lossy(&ro.stdout);
    let missed = common::missed_commands(&out);
    let s = &plant_json(&dir)["summary"];
    assert_eq!(s["ticks"], 2000, "ran to the end: {s}");
    assert_eq!(s["missed_commands"], missed, "reported in both places");
    // A loose bound only (timing belongs in the benchmarks): most commands
    // arrive in time.
    assert!(missed < 1000, "{missed} of 2000 commands missed");
    assert_eq!(trajectory(&log).len(), 2001, "every state is in the log");
    // Every answer of the client is in it too (its command log).
    let answered: u64 = String::from_utf8_lossy(&co.stdout)
        .lines()
        .find_map(|l| {
            l.strip_prefix("pd_gravity.py: ")?
                .strip_suffix(" commands")?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no command count: {}", text(&co)));
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("json/recorder.json")).unwrap())
            .unwrap();
    assert_eq!(rec["controller"]["records"], answered, "{rec}");
    assert_eq!(rec["controller"]["dropped"], 0, "{rec}");
}

/// SIGINT (Ctrl-C) or SIGTERM to the Python example client while it blocks
/// in iceoryx2's listener wait, which the bindings end with
/// `ListenerWaitError('InterruptSignal')` before Python's handler runs: the
/// client sends STOP and exits 0, and the plant ends the run early, marked
/// interrupted, with exit 0 (issue 23 item 10).
fn signal_to_the_python_client_sends_stop_and_both_exit_0(signal: i32, tag: &str) {
    let _g = serial();
    let dir = scratch_dir(&format!("ext-py{tag}"));
    let (cfg, name) = experiment_copy(&dir, CONFIG, &format!("py{tag}"), NO_WATCHDOG);
    let run = spawn(&mut run_cmd(
        &cfg,
        &dir,
        &[
            "--external-controller",
            "--clock",
            "realtime",
            "--duration",
            "60",
            "--no-record",
            "--json-dir",
            dir.join("json").to_str().unwrap(),
        ],
    ));
    let c = spawn(
        Command::new(python())
            .arg(py_example())
            .arg("--config")
            .arg(&cfg),
    );
    let probe = StateProbe::attach(&name);
    probe.wait_for("control past tick 300", |s| s.seq > 300 && !in_safe_mode(s));
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(c.id() as i32, signal) }, 0);
    let co = finish(c, Duration::from_secs(20), "the interrupted Python client");
    let ro = finish(run, Duration::from_secs(20), "run");
    assert!(co.status.success(), "client: {}", text(&co));
    let out = String::from_utf8_lossy(&co.stdout);
    assert!(
        out.lines()
            .any(|l| l.starts_with("pd_gravity.py: ") && l.ends_with(" commands, interrupted")),
        "the client reports the interruption: {}",
        text(&co)
    );
    let err = String::from_utf8_lossy(&co.stderr);
    assert!(
        !err.contains("ListenerWaitError") && !err.contains("Traceback"),
        "{}",
        text(&co)
    );
    assert!(ro.status.success(), "run: {}", text(&ro));
    let p = plant_json(&dir);
    assert_eq!(p["interrupted"], true, "the STOP ended the run: {p}");
    let ticks = p["summary"]["ticks"].as_u64().unwrap();
    assert!(
        ticks > 300 && ticks < 60_000,
        "stopped early: {ticks} ticks"
    );
}

#[test]
fn sigint_to_the_python_client_sends_stop_and_both_exit_0() {
    signal_to_the_python_client_sends_stop_and_both_exit_0(libc::SIGINT, "sigint");
}

#[test]
fn sigterm_to_the_python_client_sends_stop_and_both_exit_0() {
    signal_to_the_python_client_sends_stop_and_both_exit_0(libc::SIGTERM, "sigterm");
}

#[test]
fn nobody_attaching_ends_the_run_with_a_clear_message() {
    let _g = serial();
    let dir = scratch_dir("ext-none");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "none", "");
    let o = run_cmd(
        &cfg,
        &dir,
        &[
            "--external-controller",
            "--attach-timeout",
            "0.5",
            "--no-record",
        ],
    )
    .output()
    .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(
            "no controller attached to experiment {name:?} within 0.5 s"
        )),
        "{}",
        text(&o)
    );
}

/// The plant of `cfg` alone (lockstep), waiting `attach` s for a controller.
fn plant_alone(cfg: &Path, dir: &Path, attach: &str) -> Child {
    spawn(
        Command::new(EXE)
            .args(["plant", "--config"])
            .arg(cfg)
            .args(["--attach-timeout", attach])
            .current_dir(dir),
    )
}

#[test]
fn a_client_with_the_wrong_dof_or_experiment_file_is_refused_naming_both_sides() {
    let _g = serial();
    let dir = scratch_dir("ext-refuse");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "refuse", "");

    // Python, 3 DOF against the 2-DOF plant: the client refuses (exit 2).
    let plant = plant_alone(&cfg, &dir, "3");
    let script = format!(
        "import sys\nfrom torqueloop_client import Client, Refused\n\
         try:\n    c = Client({name:?}, dof=3)\n    for s in c.states(): c.answer([0.0] * 3)\n\
         except Refused as e:\n    print(e, file=sys.stderr); sys.exit(2)\n"
    );
    let o = finish(
        spawn(Command::new(python()).arg("-c").arg(&script)),
        Duration::from_secs(30),
        "the 3-DOF client",
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains(&format!(
            "refusing the plant of experiment {name:?}: it has 2 DOF, this controller 3"
        )),
        "{}",
        text(&o)
    );

    // The Rust client loaded with the file at another rate: the handshake
    // differs (exit 2), naming the plant's and the client's side.
    let o = finish(
        spawn(
            Command::new(rust_client())
                .arg("--config")
                .arg(&cfg)
                .args(["--rate", "500"]),
        ),
        Duration::from_secs(30),
        "the 500 Hz client",
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("it differs in rate")
            && err.contains(&format!("plant:      protocol version {PROTOCOL_VERSION}"))
            && err.contains("1000 Hz")
            && err.contains("500 Hz"),
        "{}",
        text(&o)
    );
    // Nobody was accepted: the plant gives up.
    let po = finish(plant, Duration::from_secs(30), "the plant");
    assert_eq!(po.status.code(), Some(3), "{}", text(&po));
}

#[test]
fn the_plant_refuses_a_client_of_another_protocol_version_naming_both() {
    let _g = serial();
    let dir = scratch_dir("ext-version");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "version", "");
    // Realtime: that plant keeps waiting for another controller (a lockstep
    // one ends at once with exit 2: tests/protocol_ending.rs).
    let plant = spawn(
        Command::new(EXE)
            .args(["plant", "--config"])
            .arg(&cfg)
            .args(["--attach-timeout", "5", "--clock", "realtime"])
            .current_dir(&dir),
    );
    // A client that speaks protocol version 1 refuses the plant itself …
    let script = format!(
        "import sys\nfrom torqueloop_client import Client, Refused\n\
         try:\n    c = Client({name:?}, protocol_version=1)\n    for s in c.states(): c.answer([0.0] * 2)\n\
         except Refused as e:\n    print(e, file=sys.stderr); sys.exit(2)\n"
    );
    let o = finish(
        spawn(Command::new(python()).arg("-c").arg(&script)),
        Duration::from_secs(30),
        "the checking version-1 client",
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains(&format!(
            "refusing the plant of experiment {name:?}: it speaks torqueloop protocol version \
             {PROTOCOL_VERSION}, this client version 1"
        )),
        "{}",
        text(&o)
    );
    // … and one that does not check is refused by the plant.
    let script = format!(
        "import sys\nfrom torqueloop_client import Client, Handshake, PlantLost, State\n\
         class Old(Client):\n\
         \x20   def _check_handshake(self, msg):\n\
         \x20       if self.handshake is None:\n\
         \x20           self.handshake, self.dof = Handshake.of(msg), msg.dof\n\
         \x20           self._state = State(self._slot.msg, msg.dof)\n\
         try:\n    c = Old({name:?}, protocol_version=1)\n    for s in c.states(): c.answer([0.0] * c.dof)\n\
         except PlantLost as e:\n    print(e, file=sys.stderr); sys.exit(4)\n"
    );
    let c = spawn(Command::new(python()).arg("-c").arg(&script));
    let po = finish(plant, Duration::from_secs(30), "the plant");
    let co = finish(c, Duration::from_secs(30), "the version-1 client");
    assert_eq!(po.status.code(), Some(3), "{}", text(&po));
    let err = String::from_utf8_lossy(&po.stderr);
    assert!(
        err.contains("refusing the controller that answered for experiment \"f")
            && err.contains(&format!(
                "the controller speaks torqueloop protocol version 1, the plant version \
             {PROTOCOL_VERSION}; waiting for another"
            )),
        "{}",
        text(&po)
    );
    assert!(
        err.contains("no controller attached"),
        "the refused client never attached: {}",
        text(&po)
    );
    // The client learns that the plant went away.
    assert_eq!(co.status.code(), Some(4), "{}", text(&co));
}

#[test]
fn a_second_client_is_refused_and_a_killed_one_is_replaced() {
    let _g = serial();
    let dir = scratch_dir("ext-swap");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "swap", &format!("{NO_WATCHDOG}\n"));
    // 5 s realtime: long enough for the swap on a loaded machine.
    let run = spawn(&mut run_cmd(
        &cfg,
        &dir,
        &[
            "--external-controller",
            "--clock",
            "realtime",
            "--duration",
            "5",
            "--no-record",
            "--json-dir",
            dir.join("json").to_str().unwrap(),
        ],
    ));
    let client = || {
        let mut c = Command::new(rust_client());
        c.arg("--config")
            .arg(&cfg)
            .args(["--clock", "realtime", "--duration", "5"]);
        c
    };
    let mut first = spawn(&mut client());
    let probe = StateProbe::attach(&name);
    probe.wait_for("control past tick 300", |s| s.seq > 300 && !in_safe_mode(s));

    // A second client while the first one runs: refused (one writer).
    let o = finish(
        spawn(&mut client()),
        Duration::from_secs(30),
        "the second client",
    );
    assert_ne!(o.status.code(), Some(0), "{}", text(&o));
    // The services are the run's: torqueloop/<exp>/<run>/command.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("torqueloop/{name}/"))
            && err.contains("/command already has a writer"),
        "{}",
        text(&o)
    );

    // The first one dies: safe mode (controller dead) …
    first.kill().unwrap();
    let _ = first.wait();
    let dead = probe.wait_for("safe mode after the kill", in_safe_mode);
    // … and a new client takes over.
    let third = spawn(&mut client());
    probe.wait_for("control resumed", |s| s.seq > dead.seq && !in_safe_mode(s));
    let to = finish(third, Duration::from_secs(30), "the new client");
    let ro = finish(run, Duration::from_secs(30), "run");
    assert!(to.status.success(), "new client: {}", text(&to));
    assert!(ro.status.success(), "run: {}", text(&ro));
    let s = &plant_json(&dir)["summary"];
    assert_eq!(s["controller_deaths"], 1, "{s}");
    assert_eq!(s["safe_mode_reasons"]["controller_dead"], 1, "{s}");
    assert_eq!(s["ended_in_safe_mode"], false, "{s}");
}

#[test]
fn a_clients_nan_out_of_range_and_stale_answers_are_rejected_or_missed() {
    let _g = serial();
    let dir = scratch_dir("ext-bad");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "bad", NO_WATCHDOG);
    let run = spawn(&mut run_cmd(
        &cfg,
        &dir,
        &[
            "--external-controller",
            "--clock",
            "realtime",
            "--no-record",
            "--json-dir",
            dir.join("json").to_str().unwrap(),
        ],
    ));
    // PD on the hold goal, with 3 NaN answers, 2 far out of range (the
    // effort limit is 100 N m) and 10 stale ones (answering the state
    // before) along the way.
    let script = format!(
        "import math\nfrom torqueloop_client import Client\n\
         c = Client({name:?}, dof=2, core=1)\n\
         for s in c.states():\n\
         \x20   tau = [100.0 * (0.5 - s.q[i]) - 7.0 * s.qd[i] for i in range(2)]\n\
         \x20   k = s.seq\n\
         \x20   if 300 <= k < 303: tau[0] = math.nan\n\
         \x20   if 600 <= k < 602: tau[1] = 1e4\n\
         \x20   if 900 <= k < 910: c._pending = k - 1\n\
         \x20   c.answer(tau)\n\
         print('answered', c.ticks)\n"
    );
    let c = spawn(Command::new(python()).arg("-c").arg(&script));
    let co = finish(c, Duration::from_secs(60), "the faulty client");
    let ro = finish(run, Duration::from_secs(60), "run");
    assert!(co.status.success(), "client: {}", text(&co));
    let s = &plant_json(&dir)["summary"];
    // Rejected, each entering safe mode (the reasons name them) …
    assert!(s["non_finite_commands"].as_u64() >= Some(1), "{s}");
    assert!(s["out_of_range_commands"].as_u64() >= Some(1), "{s}");
    assert!(
        s["safe_mode_reasons"]["non_finite"].as_u64() >= Some(1),
        "{s}"
    );
    assert!(
        s["safe_mode_reasons"]["out_of_range"].as_u64() >= Some(1),
        "{s}"
    );
    // … stale answers are missed, and control resumed by the end.
    assert!(s["missed_commands"].as_u64() >= Some(10), "{s}");
    assert_eq!(s["ended_in_safe_mode"], false, "{s}");
    assert!(ro.status.success(), "run: {}", text(&ro));
}

#[test]
fn the_python_layouts_equal_the_protocol_doc() {
    // docs/PROTOCOL.md is checked against the Rust types
    // (src/ipc/protocol_doc.rs); this checks the Python ctypes against it.
    let check = |doc: &Path| {
        let o = Command::new(python())
            .arg("-c")
            .arg(
                "import sys\nfrom torqueloop_client.messages import check_against_protocol_doc\n\
                 for e in check_against_protocol_doc(sys.argv[1]): print(e)\n",
            )
            .arg(doc)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let doc = common::repo_path("docs/PROTOCOL.md");
    assert_eq!(
        check(&doc),
        "",
        "the Python layouts differ from docs/PROTOCOL.md"
    );
    // And it speaks the Rust side's protocol version.
    let o = Command::new(python())
        .args([
            "-c",
            "import torqueloop_client as t; print(t.PROTOCOL_VERSION)",
        ])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        PROTOCOL_VERSION.to_string(),
        "PROTOCOL_VERSION of python/torqueloop_client/messages.py and src/ipc/messages.rs"
    );
    // It notices a difference (a field moved in the document).
    let dir = scratch_dir("ext-layout");
    let text = std::fs::read_to_string(&doc).unwrap();
    let row = "| reserved | u32 | 348 | 4 |";
    assert!(text.contains(row));
    let moved = dir.join("PROTOCOL.md");
    std::fs::write(&moved, text.replace(row, "| reserved | u32 | 352 | 4 |")).unwrap();
    let out = check(&moved);
    assert!(
        out.contains("StateMsg field 13 is ('reserved', 'u32', 348, 4)"),
        "{out}"
    );
}
