//! Faults with real processes and real iceoryx2 services: a killed
//! controller (safe mode, then a new controller re-attaches and control
//! resumes; seven in a row, and the limit behind that: a ninth after eight
//! is refused), a lockstep plant whose controller dies (exit 4), a killed
//! plant (the controller exits 4, the recorder finalizes its file), SIGTERM
//! to `run` (everything stops within 1 s, the log is finalized, nothing is
//! left behind), SIGKILL of everything (the next run starts normally),
//! injected NaN commands, a handshake mismatch, two experiments side by
//! side, and a run on loaded cores.
//!
//! Every test copies a shipped experiment under its own name (pid + tag),
//! so tests never share services. The tests take a lock so that only one
//! of them runs its loops at a time (the realtime loops pin themselves to
//! cores 0 and 1).

mod common;

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use common::{StateProbe, in_safe_mode, serial, wait_until};
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::ipc::{StateMsg, existing_services};
use torqueloop::log::ros::{self, Event, PlantTiming};

const EXE: &str = env!("CARGO_BIN_EXE_torqueloop");

/// A scratch directory for one test.
fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("torqueloop-faults-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `<name>.toml` next to `cfg`: a copy with `from` replaced by `to` (which
/// must occur).
fn variant(cfg: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(cfg).unwrap();
    assert!(text.contains(from), "{} has no {from:?}", cfg.display());
    let path = cfg.with_file_name(format!("{name}.toml"));
    std::fs::write(&path, text.replace(from, to)).unwrap();
    path
}

fn spawn(args: &[&str], dir: &Path) -> Child {
    Command::new(EXE)
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("torqueloop starts")
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn code(s: &ExitStatus) -> i32 {
    s.code().unwrap_or(-1)
}

/// The children of `pid` with their command lines.
fn children(pid: u32) -> Vec<(u32, String)> {
    let list =
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap_or_default();
    list.split_whitespace()
        .filter_map(|c| c.parse::<u32>().ok())
        .map(|c| {
            let cmd = std::fs::read(format!("/proc/{c}/cmdline"))
                .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
                .unwrap_or_default();
            (c, cmd)
        })
        .collect()
}

/// The pid of `run`'s child `role` ("plant", "controller", "record").
fn child_pid(run: &Child, role: &str) -> u32 {
    let t0 = Instant::now();
    loop {
        let found = children(run.id())
            .into_iter()
            .find(|(_, cmd)| cmd.split_whitespace().nth(1) == Some(role));
        if let Some((pid, _)) = found {
            return pid;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no {role} child");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits (at most 5 s) for `run` to exit: its status, how long it took
/// from now, its stdout and stderr.
fn wait_exit(run: &mut Child) -> (ExitStatus, Duration, String, String) {
    wait_exit_within(run, Duration::from_secs(5))
}

/// [`wait_exit`] with another limit.
fn wait_exit_within(run: &mut Child, limit: Duration) -> (ExitStatus, Duration, String, String) {
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = run.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < limit,
            "pid {} did not stop within {limit:?}",
            run.id()
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    let took = t0.elapsed();
    let mut out = String::new();
    run.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let mut err = String::new();
    run.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status, took, out, err)
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid this test started (directly or via `run`).
    unsafe { libc::kill(pid as i32, sig) };
}

/// Processes a test started, killed (SIGKILL) and reaped when it ends,
/// passed or failed, so that a failed test leaves no loop running into
/// the next one. (`Child::kill` sends nothing to a child already reaped.)
#[derive(Default)]
struct Reaper(Vec<Child>);

impl Reaper {
    /// [`spawn`]s `args`; returns the index of the child.
    fn start(&mut self, args: &[&str], dir: &Path) -> usize {
        self.0.push(spawn(args, dir));
        self.0.len() - 1
    }
}

impl Drop for Reaper {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

struct Log {
    /// Positions of the last `/joint_states` message.
    last_q: Option<Vec<f64>>,
    events: Vec<Event>,
    timing: Vec<PlantTiming>,
    /// The file reads to its end without a broken record.
    clean: bool,
    finalized: bool,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

fn read_log(path: &Path) -> Log {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut log = Log {
        last_q: None,
        events: Vec::new(),
        timing: Vec::new(),
        clean: true,
        finalized: false,
        metadata: BTreeMap::new(),
    };
    match mcap::MessageStream::new(&bytes) {
        Ok(stream) => {
            for m in stream {
                let Ok(m) = m else {
                    log.clean = false;
                    break;
                };
                match m.channel.topic.as_str() {
                    ros::TOPIC_EVENTS => log.events.push(ros::decode(&m.data).unwrap()),
                    ros::TOPIC_PLANT_TIMING => log.timing.push(ros::decode(&m.data).unwrap()),
                    ros::TOPIC_JOINT_STATES => {
                        let js: ros::JointState = ros::decode(&m.data).unwrap();
                        log.last_q = Some(js.position);
                    }
                    _ => {}
                }
            }
        }
        Err(_) => log.clean = false,
    }
    if let Ok(Some(summary)) = mcap::Summary::read(&bytes) {
        log.finalized = true;
        for i in summary.metadata_indexes.iter() {
            if let Ok(m) = mcap::read::metadata(&bytes, i) {
                log.metadata.insert(m.name, m.metadata);
            }
        }
    }
    log
}

impl Log {
    fn of_kind(&self, kind: &str) -> Vec<&Event> {
        self.events.iter().filter(|e| e.kind == kind).collect()
    }
}

fn load(path: &Path) -> Experiment {
    Experiment::load(path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn plant_json(dir: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(dir.join("json/plant.json")).expect("plant.json");
    serde_json::from_str(&t).unwrap()
}

/// A killed controller is found by the plant's dead-node detection within
/// this many ticks (1 kHz) of its last command, no later than the default
/// 20 ms watchdog would fire: the monitor polls every 2 ms (measured: 1–4
/// ticks), the margin is for a loaded machine's scheduling of the helper
/// thread.
const DEAD_NODE_TICKS: u64 = 20;

#[test]
fn a_killed_controller_sends_the_plant_to_safe_mode_and_a_new_one_resumes_control() {
    let _g = serial();
    let dir = tempdir("ckill");
    // hold: the arm keeps its pose in safe mode, so the new controller
    // takes over close to the reference. The watchdog is far longer than
    // the detection bound: the kill must be found by dead-node detection,
    // not by the watchdog (and the stalls of a loaded VM do not enter safe
    // mode near the end of the run, which would end it in safe mode).
    let (cfg, _) = common::experiment_copy(
        &dir,
        "panda_opspace_circle.toml",
        "ckill",
        "\n[safety]\nreaction = \"hold\"\nwatchdog_ms = 1000\nresume_ticks = 10\n",
    );
    let exp = load(&cfg);
    let log = dir.join("ckill.mcap");
    let cfg_s = cfg.to_str().unwrap();
    let run = spawn(
        &[
            "run",
            cfg_s,
            "--duration",
            "3",
            "--out",
            log.to_str().unwrap(),
            "--json-dir",
            dir.join("json").to_str().unwrap(),
        ],
        &dir,
    );
    let controller = child_pid(&run, "controller");
    // let the loop run for a while (the children wait for the recorder)
    std::thread::sleep(Duration::from_millis(1000));
    signal(controller, libc::SIGKILL);
    let killed_at = Instant::now();
    std::thread::sleep(Duration::from_millis(400));
    // The run goes on; a new controller (a new process and node) attaches.
    let second = spawn(&["controller", "--config", cfg_s], &dir);
    let second = second.wait_with_output().unwrap();
    let run = run.wait_with_output().unwrap();
    let all = format!("{}\n{}", text(&run), text(&second));
    assert!(second.status.success(), "{all}");
    // `run` reports its own controller child as killed: exit 3
    assert_eq!(code(&run.status), 3, "{all}");
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        out.contains("plant exit code 0") && out.contains("controller killed by signal 9"),
        "{all}"
    );
    assert!(out.contains("3000 ticks"), "{all}");
    let p = plant_json(&dir);
    let s = &p["summary"];
    assert!(s["safe_mode_entries"].as_u64().unwrap() >= 1, "{p}");
    assert_eq!(s["ended_in_safe_mode"], false, "{p}");
    assert_eq!(s["controller_deaths"], 1, "{p}");

    let l = read_log(&log);
    assert!(l.clean && l.finalized, "log not finalized");
    let dead = l.of_kind("controller_dead");
    assert_eq!(dead.len(), 1, "{:?}", l.events);
    // The entry the kill caused: the last one at or before the death was
    // seen (a loaded machine can put the plant in safe mode before the
    // kill as well, each time resumed).
    let enter = l.of_kind("safe_mode_enter");
    let first = enter
        .iter()
        .rev()
        .find(|e| e.tick <= dead[0].tick)
        .expect("safe_mode_enter event");
    assert!(first.detail.contains("reason controller_dead"), "{first:?}");
    // Detection: the last tick with a command before the entry, and the
    // entry tick: at most DEAD_NODE_TICKS apart (the watchdog would take
    // 1000).
    let entry = first.tick;
    let last_applied = l
        .timing
        .iter()
        .filter(|t| t.seq < entry && !t.missed)
        .map(|t| t.seq)
        .max()
        .unwrap();
    let latency = entry - last_applied;
    eprintln!(
        "controller kill: safe mode {latency} ticks after the last command ({}), \
         dead-node detection {} ticks after it",
        first.detail,
        dead[0].tick as i64 - last_applied as i64
    );
    assert!(exp.safety.watchdog_ticks as u64 > 10 * DEAD_NODE_TICKS);
    assert!(latency <= DEAD_NODE_TICKS, "{latency} ticks");
    assert!(dead[0].tick >= last_applied, "{:?}", dead[0]);
    // the death is named on the entry tick
    assert_eq!(dead[0].tick, entry, "{:?}", dead[0]);
    // every tick in safe mode between the entry and the new controller
    let exit = l.of_kind("safe_mode_exit");
    let resumed = exit
        .iter()
        .find(|e| e.tick > entry)
        .expect("safe_mode_exit");
    assert!(
        l.timing
            .iter()
            .filter(|t| t.seq >= entry && t.seq < resumed.tick)
            .all(|t| t.safe_mode),
        "safe mode between {entry} and {}",
        resumed.tick
    );
    assert!(!l.of_kind("reattach").is_empty(), "{:?}", l.events);
    // the plant ran on: every state is in the log
    assert_eq!(l.timing.len(), 3000, "plant ticks in the log");
    assert!(killed_at.elapsed() < Duration::from_secs(10));
    std::fs::remove_dir_all(&dir).ok();
}

/// The `[safety]` table of the controller-replacement tests: no watchdog
/// (a loaded machine's late commands would add entries of their own; a
/// killed controller is found by the plant's dead-node monitor), `hold`
/// (the arm keeps its pose, so each new controller takes over near the
/// reference), and control resumes after 10 good commands in a row.
fn replacement_safety() -> String {
    format!(
        "{}reaction = \"hold\"\nresume = \"auto\"\nresume_ticks = 10\n",
        common::NO_WATCHDOG
    )
}

/// `n` times: starts a controller (`args`) against the running realtime
/// plant, waits until it has had control for 100 ticks (states out of safe
/// mode: the plant has applied `resume_ticks` good commands in a row, and
/// every earlier controller is dead; by then its telemetry has reached the
/// recorder too), SIGKILLs it and waits until the plant is in safe mode
/// (its dead-node monitor found the death).
fn kill_controllers(n: usize, args: &[&str], dir: &Path, probe: &StateProbe, procs: &mut Reaper) {
    for i in 1..=n {
        let c = procs.start(args, dir);
        let s = wait_for_control(probe, &mut procs.0[c], &format!("controller {i}"));
        let s = probe.wait_for(&format!("100 ticks under controller {i}"), |t| {
            t.seq >= s.seq + 100 && !in_safe_mode(t)
        });
        signal(procs.0[c].id(), libc::SIGKILL);
        let _ = procs.0[c].wait();
        probe.wait_for(&format!("safe mode after killing controller {i}"), |t| {
            t.seq > s.seq && in_safe_mode(t)
        });
    }
}

/// Waits until the controller `c` has control (a state after the first,
/// out of safe mode) and returns that state; fails at once, with the
/// controller's output, if it exits first (e.g. refused).
fn wait_for_control(probe: &StateProbe, c: &mut Child, who: &str) -> StateMsg {
    let (mut newest, mut exited) = (None, None);
    let found = wait_until(Duration::from_secs(20), || {
        newest = probe.newest();
        exited = c.try_wait().unwrap();
        exited.is_some() || newest.is_some_and(|s| s.seq > 0 && !in_safe_mode(&s))
    });
    if let Some(status) = exited {
        let (_, _, out, err) = wait_exit(c);
        panic!("{who} exited ({status}) before it had control:\n{out}\n{err}");
    }
    assert!(
        found,
        "{who} never had control; the newest state (seq, flags): {:?}",
        newest.map(|s| (s.seq, s.flags))
    );
    newest.unwrap()
}

/// The arguments of a realtime plant, recorder or controller of `cfg` that
/// runs (at most) 60 s: the tests end it earlier with SIGTERM.
fn realtime_60_s(role: &str, cfg: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [role, "--config", cfg.to_str().unwrap()]
        .into_iter()
        .chain(["--clock", "realtime", "--duration", "60"])
        .map(String::from)
        .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn a_plant_survives_7_killed_controllers_and_the_8th_ends_the_run_normally() {
    let _g = serial();
    let dir = tempdir("ckill7");
    let (cfg, name) = common::experiment_copy(
        &dir,
        "planar2r_circle_computed_torque.toml",
        "ckill7",
        &replacement_safety(),
    );
    let log = dir.join("ckill7.mcap");
    let summary = dir.join("plant.json");
    let mut procs = Reaper::default();
    let rec = procs.start(
        &strs(&realtime_60_s(
            "record",
            &cfg,
            &["--out", log.to_str().unwrap()],
        )),
        &dir,
    );
    let plant = procs.start(
        &strs(&realtime_60_s(
            "plant",
            &cfg,
            &[
                "--wait-recorder",
                "--summary-json",
                summary.to_str().unwrap(),
            ],
        )),
        &dir,
    );
    let probe = StateProbe::attach(&name);
    let controller = realtime_60_s("controller", &cfg, &["--wait-recorder"]);
    kill_controllers(7, &strs(&controller), &dir, &probe, &mut procs);
    // The 8th takes the last free command entry and keeps control.
    let last = procs.start(&strs(&controller), &dir);
    let resumed = wait_for_control(&probe, &mut procs.0[last], "the 8th controller");
    probe.wait_for("200 ticks under the 8th controller", |s| {
        s.seq >= resumed.seq + 200 && !in_safe_mode(s)
    });
    signal(procs.0[plant].id(), libc::SIGTERM);
    let limit = Duration::from_secs(10);
    let (status, _, out, err) = wait_exit_within(&mut procs.0[plant], limit);
    let (c_status, _, c_out, c_err) = wait_exit_within(&mut procs.0[last], limit);
    let (r_status, _, r_out, r_err) = wait_exit_within(&mut procs.0[rec], limit);
    let all = format!(
        "plant:\n{out}\n{err}\ncontroller 8:\n{c_out}\n{c_err}\nrecorder:\n{r_out}\n{r_err}"
    );
    assert_eq!(code(&status), 0, "{all}");
    // The 8th controller answered the plant's final state.
    assert_eq!(code(&c_status), 0, "{all}");
    assert_eq!(code(&r_status), 0, "{all}");
    assert!(
        out.contains("7 controller deaths detected; ended in normal mode"),
        "{all}"
    );
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let s = &p["summary"];
    assert_eq!(s["controller_deaths"], 7, "{p}");
    // One entry per death, each for that reason, none left open.
    assert_eq!(s["safe_mode_entries"], 7, "{p}");
    assert_eq!(s["safe_mode_reasons"]["controller_dead"], 7, "{p}");
    assert_eq!(s["ended_in_safe_mode"], false, "{p}");
    let ticks = s["ticks"].as_u64().unwrap();

    let l = read_log(&log);
    assert!(l.clean && l.finalized, "log not finalized");
    assert_eq!(l.of_kind("controller_dead").len(), 7, "{:?}", l.events);
    assert_eq!(l.of_kind("reattach").len(), 7, "{:?}", l.events);
    assert_eq!(l.of_kind("end").len(), 1, "the final state is logged");
    // Each death: safe mode, then control resumed by the next controller
    // before the next death.
    let enter = l.of_kind("safe_mode_enter");
    let exit = l.of_kind("safe_mode_exit");
    assert_eq!((enter.len(), exit.len()), (7, 7), "{:?}", l.events);
    for k in 0..7 {
        assert!(
            enter[k].detail.contains("reason controller_dead"),
            "{:?}",
            enter[k]
        );
        assert!(enter[k].tick < exit[k].tick, "{:?} {:?}", enter[k], exit[k]);
        if k + 1 < 7 {
            assert!(exit[k].tick < enter[k + 1].tick, "{:?}", l.events);
        }
    }
    // The 8th controller had control from its take-over to the end, and
    // the plant published every tick.
    assert!(
        l.timing
            .iter()
            .filter(|t| t.seq >= exit[6].tick)
            .all(|t| !t.safe_mode),
        "safe mode after {:?}",
        exit[6]
    );
    assert_eq!(l.timing.len() as u64, ticks, "plant ticks in the log");
    eprintln!(
        "7 controllers killed: the plant ran {ticks} ticks; ticks in safe mode per death: {:?}",
        enter
            .iter()
            .zip(&exit)
            .map(|(a, b)| b.tick - a.tick)
            .collect::<Vec<_>>()
    );
    drop(procs);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn after_8_killed_controllers_a_9th_is_refused_naming_the_held_entries() {
    // The limit behind "a plant survives 7 killed controllers": the command
    // blackboard has 8 entries and a killed controller's entry stays
    // claimed while the plant keeps the service open.
    let _g = serial();
    let dir = tempdir("ckill8");
    let (cfg, name) = common::experiment_copy(
        &dir,
        "planar2r_circle_computed_torque.toml",
        "ckill8",
        &replacement_safety(),
    );
    let summary = dir.join("plant.json");
    let mut procs = Reaper::default();
    let plant = procs.start(
        &strs(&realtime_60_s(
            "plant",
            &cfg,
            &["--summary-json", summary.to_str().unwrap()],
        )),
        &dir,
    );
    let probe = StateProbe::attach(&name);
    let controller = realtime_60_s("controller", &cfg, &[]);
    kill_controllers(8, &strs(&controller), &dir, &probe, &mut procs);
    let ninth = procs.start(&strs(&controller), &dir);
    let (status, _, out, err) = wait_exit_within(&mut procs.0[ninth], Duration::from_secs(10));
    let all = format!("stdout:\n{out}\nstderr:\n{err}");
    assert_eq!(code(&status), 3, "{all}");
    assert!(
        err.contains(
            "all 8 command entries are held by controllers that died while the plant kept \
             the service open; restart the plant"
        ),
        "{all}"
    );
    // The plant runs on, in safe mode, until it is stopped.
    let s = probe.wait_for("the plant running on in safe mode", in_safe_mode);
    probe.wait_for("100 more ticks", |t| t.seq >= s.seq + 100);
    signal(procs.0[plant].id(), libc::SIGTERM);
    let (status, _, out, err) = wait_exit_within(&mut procs.0[plant], Duration::from_secs(10));
    // Stopped by a signal in a safe-mode episode that `resume = "auto"`
    // would have ended: exit 0 (see `plant --help`).
    assert_eq!(code(&status), 0, "{out}\n{err}");
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(p["summary"]["controller_deaths"], 8, "{p}");
    assert_eq!(
        p["summary"]["safe_mode_reasons"]["controller_dead"], 8,
        "{p}"
    );
    assert_eq!(p["summary"]["ended_in_safe_mode"], true, "{p}");
    assert_eq!(p["interrupted"], true, "{p}");
    drop(procs);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_lockstep_plant_exits_4_naming_the_death_of_its_controller() {
    let _g = serial();
    let dir = tempdir("lsdead");
    // Lockstep waits for every answer, so no command is ever missed; the
    // watchdog is off all the same, so that only the death can end the run.
    let (cfg, name) = common::experiment_copy(
        &dir,
        "planar2r_circle_computed_torque.toml",
        "lsdead",
        common::NO_WATCHDOG,
    );
    // 600 s of plant time: far more than the test runs.
    let args = |role: &'static str| {
        [role, "--config", cfg.to_str().unwrap()]
            .into_iter()
            .chain(["--clock", "lockstep", "--duration", "600"])
            .collect::<Vec<_>>()
    };
    let mut procs = Reaper::default();
    let plant = procs.start(&args("plant"), &dir);
    let probe = StateProbe::attach(&name);
    let ctl = procs.start(&args("controller"), &dir);
    let before = probe.wait_for("100 lockstep ticks", |s| s.seq >= 100);
    signal(procs.0[ctl].id(), libc::SIGKILL);
    let _ = procs.0[ctl].wait();
    let (status, _, out, err) = wait_exit_within(&mut procs.0[plant], Duration::from_secs(10));
    let all = format!("stdout:\n{out}\nstderr:\n{err}");
    assert_eq!(code(&status), 4, "{all}");
    // Named as a death (dead-node detection), not as the silence after
    // LOCKSTEP_ANSWER_TIMEOUT_NS ("stopped answering").
    let line = err
        .lines()
        .find(|l| l.contains("plant: the controller's process died at tick "))
        .unwrap_or_else(|| panic!("no death named: {all}"));
    assert!(
        line.contains("(iceoryx2 dead-node detection); a lockstep plant cannot go on without it"),
        "{line}"
    );
    let tick: u64 = line
        .split("at tick ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(
        tick >= before.seq,
        "{line}: state {} was out before the kill",
        before.seq
    );
    drop(procs);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_killed_plant_makes_the_controller_exit_4_and_the_recorder_finalize() {
    let _g = serial();
    let dir = tempdir("pkill");
    let (cfg, name) = common::experiment_copy(&dir, "puma560_pd_gravity.toml", "pkill", "");
    let log = dir.join("pkill.mcap");
    let run = spawn(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "3",
            "--out",
            log.to_str().unwrap(),
        ],
        &dir,
    );
    let plant = child_pid(&run, "plant");
    // Killed mid-run: once the loop has run 300 ticks, not at a fixed time
    // after the spawn, which a slow start-up (a cold binary) can outlast.
    let probe = StateProbe::attach(&name);
    probe.wait_for("300 ticks", |s| s.seq >= 300);
    signal(plant, libc::SIGKILL);
    let t0 = Instant::now();
    let run = run.wait_with_output().unwrap();
    let took = t0.elapsed();
    let all = text(&run);
    assert_eq!(code(&run.status), 3, "{all}");
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        out.contains("plant killed by signal 9") && out.contains("controller exit code 4"),
        "{all}"
    );
    assert!(out.contains("recorder exit code 0"), "{all}");
    let err = String::from_utf8_lossy(&run.stderr);
    let line = err
        .lines()
        .find(|l| l.contains("the plant's process died"))
        .unwrap_or_else(|| panic!("no message: {all}"));
    let ms: u64 = line
        .split(", ")
        .find_map(|p| p.strip_suffix(" ms after its last state)"))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    eprintln!(
        "plant kill: the controller noticed {ms} ms after the last state; run ended {took:?} after the kill"
    );
    assert!(ms < 100, "{line}");
    let l = read_log(&log);
    assert!(l.clean && l.finalized, "the recorder finalizes its file");
    assert!(
        l.of_kind("incomplete")
            .iter()
            .any(|e| e.detail.contains("plant lost")),
        "{:?}",
        l.events
    );
    assert!(took < Duration::from_secs(5), "{took:?}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Waits (up to 2 s) until no iceoryx2 service of experiment `name` is
/// left.
fn assert_nothing_left(name: &str) {
    assert!(
        wait_until(Duration::from_secs(2), || existing_services(name)
            .unwrap()
            .is_empty()),
        "left behind: {:?}",
        existing_services(name)
    );
}

/// A run stopped by SIGTERM, checked to have stopped cleanly.
struct Stopped {
    dir: PathBuf,
    cfg: PathBuf,
    name: String,
    out: String,
    l: Log,
}

/// Starts the Panda opspace experiment (without watchdog) with `run`,
/// sends SIGTERM after 1.5 s to `run` itself or to its child `role`, and
/// checks that everything exits 0 within a second with a finalized log.
fn sigterm_after_1_5_s(tag: &str, role: Option<&str>) -> Stopped {
    let dir = tempdir(tag);
    let (cfg, name) =
        common::experiment_copy(&dir, "panda_opspace_circle.toml", tag, common::NO_WATCHDOG);
    let log = dir.join(format!("{tag}.mcap"));
    let args = ["run", cfg.to_str().unwrap(), "--out", log.to_str().unwrap()];
    let mut run = spawn(&args, &dir);
    // Wait for the children either way (they exist once `run` started them).
    let child = child_pid(&run, role.unwrap_or("plant"));
    std::thread::sleep(Duration::from_millis(1500));
    signal(if role.is_some() { child } else { run.id() }, libc::SIGTERM);
    let (status, took, out, err) = wait_exit(&mut run);
    eprintln!(
        "SIGTERM to {}: everything stopped after {took:?}",
        role.unwrap_or("run")
    );
    assert_eq!(code(&status), 0, "{out}\n{err}");
    assert!(
        out.contains("recorder exit code 0, plant exit code 0, controller exit code 0"),
        "{out}\n{err}"
    );
    assert!(took < Duration::from_secs(1), "stopping took {took:?}");
    let l = read_log(&log);
    assert!(l.clean && l.finalized, "finalized with its summary");
    Stopped {
        dir,
        cfg,
        name,
        out,
        l,
    }
}

#[test]
fn sigterm_to_run_stops_everything_within_a_second_and_leaves_nothing_behind() {
    let _g = serial();
    let Stopped {
        dir,
        cfg,
        name,
        out,
        l,
    } = sigterm_after_1_5_s("term", None);
    assert!(out.contains("interrupted"), "{out}");
    assert!(l.metadata.contains_key("torqueloop.recorder"));
    assert!(
        l.metadata.contains_key("torqueloop.summary.plant"),
        "{:?}",
        l.metadata.keys()
    );
    // Nothing of the experiment is left in iceoryx2.
    assert_nothing_left(&name);
    // A second run of the same experiment right after works.
    let again = Command::new(EXE)
        .args(["run", cfg.to_str().unwrap(), "--duration", "0.3"])
        .args(["--out", dir.join("again.mcap").to_str().unwrap()])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(again.status.success(), "{}", text(&again));
    assert!(String::from_utf8_lossy(&again.stdout).contains("300 ticks"));
    assert!(existing_services(&name).unwrap().is_empty());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sigterm_to_the_controller_alone_ends_the_run_within_a_second() {
    let _g = serial();
    // Only the controller: it asks the plant to end the run.
    let Stopped {
        dir, name, out, l, ..
    } = sigterm_after_1_5_s("termctl", Some("controller"));
    // The plant stopped early (the experiment has 5000 ticks; start-up of
    // a debug build on a loaded machine can take most of the 1.5 s) and
    // not in safe mode.
    let ticks = l.timing.len();
    assert!(ticks > 0 && ticks < 4000, "{ticks} ticks");
    // Stopping is not a fault: the controller's end is not taken for a
    // death. (The watchdog is off so that a loaded machine's late commands
    // do not enter safe mode either.)
    assert!(l.of_kind("controller_dead").is_empty(), "{out}");
    assert!(l.of_kind("safe_mode_enter").is_empty(), "{out}");
    // ...and the plant ended promptly after the controller's last answer,
    // not after the ticks a death detection takes.
    let unanswered_at_end = l.timing.iter().rev().take_while(|t| t.missed).count();
    eprintln!("SIGTERM to the controller: {unanswered_at_end} missed ticks at the end");
    assert!(
        unanswered_at_end < 20,
        "{unanswered_at_end} missed ticks at the end"
    );
    assert_nothing_left(&name);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn after_a_sigkill_of_everything_the_next_run_starts_normally() {
    let _g = serial();
    let dir = tempdir("killall");
    let (cfg, name) = common::experiment_copy(
        &dir,
        "ur5_cartesian_pd.toml",
        "killall",
        common::NO_WATCHDOG,
    );
    let log = dir.join("killall.mcap");
    let run = spawn(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--clock",
            "realtime",
            "--out",
            log.to_str().unwrap(),
        ],
        &dir,
    );
    let roles = ["record", "plant", "controller"].map(|r| child_pid(&run, r));
    std::thread::sleep(Duration::from_millis(1000));
    signal(run.id(), libc::SIGKILL);
    for pid in roles {
        signal(pid, libc::SIGKILL);
    }
    let _ = run.wait_with_output();
    // The orphans are reaped by init; wait until they are gone.
    assert!(wait_until(Duration::from_secs(5), || roles
        .iter()
        .all(|p| !Path::new(&format!("/proc/{p}")).exists()
            || std::fs::read_to_string(format!("/proc/{p}/stat"))
                .is_ok_and(|s| s.contains(") Z")))));
    // Their resources are still there (dead nodes)...
    let stale = existing_services(&name).unwrap();
    eprintln!("after SIGKILL: {} stale services: {stale:?}", stale.len());
    assert!(!stale.is_empty());
    // ...and the next run cleans them up and starts normally.
    let again = Command::new(EXE)
        .args(["run", cfg.to_str().unwrap(), "--duration", "0.3"])
        .args(["--clock", "realtime"])
        .args(["--out", dir.join("again.mcap").to_str().unwrap()])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(again.status.success(), "{}", text(&again));
    assert!(String::from_utf8_lossy(&again.stdout).contains("300 ticks"));
    assert_nothing_left(&name);
    let l = read_log(&dir.join("again.mcap"));
    // The stale nodes are not taken for a dead controller.
    assert!(l.finalized && l.of_kind("safe_mode_enter").is_empty());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn nan_commands_are_rejected_and_control_resumes() {
    let _g = serial();
    let dir = tempdir("nan");
    let (cfg, _) = common::experiment_copy(&dir, "planar2r_circle_computed_torque.toml", "nan", "");
    let exp = load(&cfg);
    let log = dir.join("nan.mcap");
    let out = Command::new(EXE)
        .args(["run", cfg.to_str().unwrap(), "--duration", "1"])
        .args(["--out", log.to_str().unwrap()])
        .args(["--json-dir", dir.join("json").to_str().unwrap()])
        .args(["--inject-nan-after", "300", "--inject-nan-count", "5"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let p = plant_json(&dir);
    let s = &p["summary"];
    assert_eq!(s["non_finite_commands"], 5, "{p}");
    assert_eq!(s["safe_mode_entries"], 1, "{p}");
    assert_eq!(s["safe_mode_reasons"]["non_finite"], 1, "{p}");
    // the 5 NaN answers + resume_ticks good ones
    assert_eq!(
        s["safe_mode_ticks"],
        5 + exp.safety.resume_ticks as u64 - 1,
        "{p}"
    );
    assert_eq!(s["ended_in_safe_mode"], false);
    assert!(s["final_q"].as_array().unwrap().iter().all(|v| v.is_f64()));
    let l = read_log(&log);
    assert!(l.finalized);
    let enter = l.of_kind("safe_mode_enter");
    assert_eq!(enter.len(), 1, "{:?}", l.events);
    // the answer to state 300 is applied at tick 301
    assert_eq!(enter[0].tick, 301, "{:?}", enter[0]);
    assert!(
        enter[0].detail.contains("reason non_finite"),
        "{:?}",
        enter[0]
    );
    // The entry names the rejection; the further ones are counted.
    assert!(l.of_kind("command_rejected").is_empty(), "{:?}", l.events);
    assert_eq!(l.metadata["torqueloop.recorder"]["rejected_commands"], "5");
    assert_eq!(l.of_kind("safe_mode_exit").len(), 1, "{:?}", l.events);
    // Lockstep is deterministic: the exit comes resume_ticks good commands
    // after the last NaN (answering state 304, applied at 305).
    assert_eq!(
        l.of_kind("safe_mode_exit")[0].tick,
        305 + exp.safety.resume_ticks as u64,
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_nan_with_resume_never_ends_the_run_in_safe_mode_with_exit_3() {
    let _g = serial();
    let dir = tempdir("nan_never");
    let (cfg, _) = common::experiment_copy(
        &dir,
        "planar2r_circle_computed_torque.toml",
        "nan_never",
        "\n[safety]\nresume = \"never\"\nreaction = \"damp\"\n",
    );
    let out = Command::new(EXE)
        .args([
            "run",
            cfg.to_str().unwrap(),
            "--duration",
            "0.5",
            "--no-record",
        ])
        .args(["--inject-nan-after", "100", "--inject-nan-count", "1"])
        .current_dir(&dir)
        .output()
        .unwrap();
    let all = text(&out);
    assert_eq!(code(&out.status), 3, "{all}");
    assert!(
        all.contains("plant exit code 3, controller exit code 0"),
        "{all}"
    );
    assert!(all.contains("the run ended in safe mode"), "{all}");
    assert!(all.contains("resume = \"never\""), "{all}");
    assert!(all.contains("ended in safe mode"), "{all}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_plant_of_another_experiment_file_is_refused_naming_both_sides() {
    let _g = serial();
    let dir = tempdir("hs");
    let (plant_cfg, name) = common::experiment_copy(&dir, "panda_joint_ct_exact.toml", "hs", "");
    // same name, other rate / other plant model
    let faster = variant(&plant_cfg, "faster", "rate_hz = 1000.0", "rate_hz = 500.0");
    let heavier = variant(&plant_cfg, "heavier", "mass = 2.0", "mass = 3.0");
    for (other, differs, side) in [
        (&faster, "rate", "500 Hz"),
        (&heavier, "model fingerprint", "7 DOF"),
    ] {
        let mut plant = spawn(&["plant", "--config", plant_cfg.to_str().unwrap()], &dir);
        let c = Command::new(EXE)
            .args(["controller", "--config", other.to_str().unwrap()])
            .current_dir(&dir)
            .output()
            .unwrap();
        signal(plant.id(), libc::SIGTERM);
        let _ = plant.wait();
        let all = text(&c);
        assert_eq!(code(&c.status), 2, "{all}");
        assert!(
            all.contains(&format!("refusing the plant of experiment \"{name}\"")),
            "{all}"
        );
        assert!(all.contains(&format!("it differs in {differs}")), "{all}");
        assert!(all.contains("plant:") && all.contains("1000 Hz"), "{all}");
        assert!(all.contains("controller:") && all.contains(side), "{all}");
        assert!(all.contains(other.to_str().unwrap()), "{all}");
    }
    // A controller model that differs by declaration is fine: the plant
    // model is still what the experiment says.
    let (mismatch, _) = common::experiment_copy(&dir, "panda_payload_mismatch.toml", "hs_mm", "");
    let out = Command::new(EXE)
        .args([
            "run",
            mismatch.to_str().unwrap(),
            "--duration",
            "0.2",
            "--no-record",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_run_beside_a_plant_of_the_same_name_is_neither_refused_nor_disturbed() {
    let _g = serial();
    let dir = tempdir("hs_run");
    let (cfg, _) =
        common::experiment_copy(&dir, "planar2r_circle_computed_torque.toml", "hs_run", "");
    // a plant of the same name at another rate is already running
    let other = variant(&cfg, "other", "rate_hz = 1000.0", "rate_hz = 250.0");
    let mut plant = spawn(&["plant", "--config", other.to_str().unwrap()], &dir);
    std::thread::sleep(Duration::from_millis(300));
    // Before run identities, this run's plant could not start (the other
    // held the state writer) and its controller refused the other plant
    // (exit 2). Now the run has its own services and runs beside it; the
    // controller that attaches by name alone and refuses the other is
    // a_plant_of_another_experiment_file_is_refused_naming_both_sides.
    let out = Command::new(EXE)
        .args([
            "run",
            cfg.to_str().unwrap(),
            "--duration",
            "0.5",
            "--no-record",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    let still_running = plant.try_wait().unwrap().is_none();
    signal(plant.id(), libc::SIGTERM);
    let _ = plant.wait();
    let all = text(&out);
    assert_eq!(code(&out.status), 0, "{all}");
    assert!(!all.contains("refused the configuration"), "{all}");
    assert!(all.contains("plant: 500 ticks"), "{all}");
    assert!(still_running, "the other plant ended during the run");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn two_experiments_side_by_side_do_not_cross_talk() {
    let _g = serial();
    let dir = tempdir("side");
    let (a, _) =
        common::experiment_copy(&dir, "planar2r_circle_computed_torque.toml", "side_a", "");
    let (b, _) = common::experiment_copy(&dir, "puma560_pd_gravity.toml", "side_b", "");
    let start = |cfg: &Path, tag: &str| {
        Command::new(EXE)
            .args(["run", cfg.to_str().unwrap(), "--duration", "1"])
            .args(["--out", dir.join(format!("{tag}.mcap")).to_str().unwrap()])
            .args(["--json-dir", dir.join(tag).to_str().unwrap()])
            .current_dir(&dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (ra, rb) = (start(&a, "a"), start(&b, "b"));
    let (oa, ob) = (
        ra.wait_with_output().unwrap(),
        rb.wait_with_output().unwrap(),
    );
    assert!(oa.status.success(), "{}", text(&oa));
    assert!(ob.status.success(), "{}", text(&ob));
    // Lockstep is a pure function of the config: each run equals its
    // experiment computed in-process, so nothing leaked between them.
    for (cfg, tag) in [(&a, "a"), (&b, "b")] {
        let exp = Experiment::load(
            cfg,
            &Overrides {
                duration: Some(1.0),
                clock: Some(ClockMode::Lockstep),
                ..Overrides::default()
            },
        )
        .unwrap();
        let want = torqueloop::process::run_lockstep_in_process(&exp, 0.0).unwrap();
        let p: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(tag).join("plant.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(p["summary"]["missed_commands"], 0);
        assert_eq!(p["summary"]["safe_mode_entries"], 0);
        let l = read_log(&dir.join(format!("{tag}.mcap")));
        assert_eq!(l.timing.len() as u64, exp.ticks);
        // bit for bit (the log carries the f64 values as they were)
        let last = l.last_q.as_ref().expect("joint states");
        assert!(
            last.iter()
                .zip(&want.final_q)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{tag}: {last:?} vs {:?}",
            want.final_q
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Busy loops pinned to every core, at normal priority, while it lives.
struct Load(Vec<Child>);

impl Load {
    fn start() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self(
            (0..cores)
                .map(|c| {
                    let mut cmd = Command::new("sh");
                    cmd.args(["-c", "while :; do :; done"]);
                    use std::os::unix::process::CommandExt;
                    // SAFETY: only async-signal-safe calls between fork and
                    // exec (sched_setaffinity).
                    unsafe {
                        cmd.pre_exec(move || {
                            let mut set: libc::cpu_set_t = std::mem::zeroed();
                            libc::CPU_SET(c, &mut set);
                            libc::sched_setaffinity(
                                0,
                                std::mem::size_of::<libc::cpu_set_t>(),
                                &set,
                            );
                            Ok(())
                        });
                    }
                    cmd.spawn().expect("busy loop")
                })
                .collect(),
        )
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Threads pinned to every core at SCHED_FIFO 90 (above the loops) that
/// spin for `busy` every `every`: a periodic interferer that takes the
/// cores from the loops. None if SCHED_FIFO is not permitted.
struct Bursts {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Bursts {
    fn start(busy: Duration, every: Duration) -> Option<Self> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let (tx, rx) = std::sync::mpsc::channel();
        let threads = (0..cores)
            .map(|c| {
                let stop = stop.clone();
                let tx = tx.clone();
                std::thread::spawn(move || {
                    // SAFETY: plain affinity/scheduler calls on this thread.
                    let ok = unsafe {
                        let mut set: libc::cpu_set_t = std::mem::zeroed();
                        libc::CPU_SET(c, &mut set);
                        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                        let p = libc::sched_param { sched_priority: 90 };
                        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) == 0
                    };
                    let _ = tx.send(ok);
                    if !ok {
                        return;
                    }
                    while !stop.load(Ordering::Relaxed) {
                        let t0 = Instant::now();
                        while t0.elapsed() < busy {
                            std::hint::spin_loop();
                        }
                        std::thread::sleep(every - busy);
                    }
                })
            })
            .collect();
        let ok = (0..cores).all(|_| rx.recv().unwrap_or(false));
        let b = Self { stop, threads };
        ok.then_some(b)
    }
}

impl Drop for Bursts {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A 1 s realtime Panda run while `load` lives; checks that it degrades
/// honestly and returns (missed, safe-mode entries, overruns).
fn loaded_run(tag: &str, load: impl FnOnce() -> Box<dyn std::any::Any>) -> (u64, u64, u64) {
    let dir = tempdir(tag);
    // A 3-tick watchdog (the default until the 20 ms one) and the strict
    // miss rule (no answer window): the bursts below stall both loops, and
    // the plant's catch-up ticks after each burst are meant to miss and
    // make the watchdog fire. (With the default window the plant gives the
    // controller its time after a stall, and they would not.)
    let (cfg, _) = common::experiment_copy(
        &dir,
        "panda_opspace_circle.toml",
        tag,
        "\n[realtime]\nanswer_window_us = 0.0\n[safety]\nwatchdog_ticks = 3\n",
    );
    let log = dir.join(format!("{tag}.mcap"));
    let out = {
        let _load = load();
        std::thread::sleep(Duration::from_millis(100));
        Command::new(EXE)
            .args(["run", cfg.to_str().unwrap(), "--duration", "1"])
            .args(["--out", log.to_str().unwrap()])
            .args(["--json-dir", dir.join("json").to_str().unwrap()])
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    let all = text(&out);
    // Safe mode may trigger (and resume): nothing crashes, and the exit
    // code says whether the run ended in safe mode.
    let c = code(&out.status);
    let p = plant_json(&dir);
    let s = &p["summary"];
    let ended_safe = s["ended_in_safe_mode"].as_bool().unwrap();
    assert_eq!(c, if ended_safe { 3 } else { 0 }, "{all}");
    assert_eq!(s["ticks"], 1000, "{all}");
    let l = read_log(&log);
    assert!(l.clean && l.finalized, "the log stays readable");
    // Misses are counted the same in the summary and in the log.
    let missed = l.timing.iter().filter(|t| t.missed).count() as u64;
    assert_eq!(s["missed_commands"].as_u64().unwrap(), missed, "{p}");
    assert_eq!(l.timing.len(), 1000);
    let entries = l.of_kind("safe_mode_enter").len() as u64;
    assert_eq!(s["safe_mode_entries"].as_u64().unwrap(), entries, "{p}");
    let safe_ticks = l.timing.iter().filter(|t| t.safe_mode).count() as u64;
    assert_eq!(s["safe_mode_ticks"].as_u64().unwrap(), safe_ticks, "{p}");
    let overruns = p["overruns"].as_u64().unwrap();
    eprintln!(
        "{tag}: {missed} missed commands, {entries} safe-mode entries ({}), {safe_ticks} safe \
         ticks, {overruns} clock overruns, wake-up p99 {} µs max {} µs, exit code {c}",
        s["safe_mode_reasons"],
        p["histograms"]["wakeup_lateness"]["p99_ns"]
            .as_f64()
            .unwrap_or(0.0)
            / 1e3,
        p["histograms"]["wakeup_lateness"]["max_ns"]
            .as_f64()
            .unwrap_or(0.0)
            / 1e3,
    );
    std::fs::remove_dir_all(&dir).ok();
    (missed, entries, overruns)
}

#[test]
fn a_realtime_run_on_loaded_cores_degrades_honestly() {
    let _g = serial();
    // Busy loops at normal priority on every core (without SCHED_FIFO the
    // loops compete with them).
    loaded_run("load", || Box::new(Load::start()));
    // Bursts above the loops' priority take both cores for 30 ms every
    // 200 ms: the watchdog must fire and control resume each time.
    let bursts = Bursts::start(Duration::from_millis(30), Duration::from_millis(200));
    if bursts.is_none() {
        common::cannot_run(
            "SCHED_FIFO is not permitted, so the burst half of \
             a_realtime_run_on_loaded_cores_degrades_honestly did not run",
        );
        return;
    }
    drop(bursts);
    let (missed, entries, overruns) = loaded_run("bursts", || {
        Box::new(Bursts::start(
            Duration::from_millis(30),
            Duration::from_millis(200),
        ))
    });
    assert!(missed > 0 && overruns > 0, "{missed} {overruns}");
    assert!(entries > 0, "the watchdog fired");
}

#[test]
fn the_exit_codes_are_in_the_help() {
    for (cmd, want) in [
        (
            "run",
            &["Exit codes:", "safe mode", "handshake mismatch"][..],
        ),
        (
            "controller",
            &["Exit codes:", "4  the peer process died"][..],
        ),
        ("plant", &["Exit codes:", "the run ended in safe mode"][..]),
    ] {
        let out = Command::new(EXE).args([cmd, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success());
        for w in want {
            assert!(help.contains(w), "{cmd} --help lacks {w:?}:\n{help}");
        }
        // the test hooks stay hidden
        assert!(!help.contains("inject"), "{help}");
    }
}
