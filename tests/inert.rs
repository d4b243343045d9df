//! Issue 23 item 4: a refused command is inert. A rogue writer (the test
//! itself, attached to the run's command blackboard through the public
//! [`ControllerLink`]) writes commands with protocol version 7, 99 DOF,
//! the STOP flag and a huge torque into a lockstep and a realtime run of
//! `run --external-controller`, beside the real answers. Today's plant obeyed
//! their STOP (the run ended "interrupted"); now the run goes to its end,
//! exit 0, the plant counts the refusals and the log holds a
//! `command_refused` event.

mod common;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use common::{NO_WATCHDOG, experiment_copy, scratch_dir, serial};
use torqueloop::ipc::{CommandMsg, StateMsg, command_flags};
use torqueloop::log::ros::{self, Event};
use torqueloop::process::loops::{ControllerLink, Expect, LinkSetup, Next};
use torqueloop::rt::WaitStrategy;

const EXE: &str = env!("CARGO_BIN_EXE_torqueloop");
const CONFIG: &str = "planar2r_pd_gravity.toml";

fn text(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Waits for `child` at most `limit` (then kills it and fails).
fn finish(child: Child, limit: Duration) -> Output {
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
            panic!("run did not finish within {limit:?}");
        }
    }
}

fn events(log: &Path) -> Vec<Event> {
    let bytes = std::fs::read(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("a clean log");
        if m.channel.topic == ros::TOPIC_EVENTS {
            out.push(ros::decode(&m.data).expect("Event"));
        }
    }
    out
}

/// What a rogue writer puts into the command blackboard: the wrong
/// protocol version, the wrong DOF, STOP and a torque far beyond any limit.
fn rogue(state: &StateMsg, received_ns: u64) -> CommandMsg {
    let mut c = CommandMsg::answering(state, received_ns);
    c.protocol_version = 7;
    c.dof = 99;
    c.flags = command_flags::STOP;
    c.tau.fill(1e9);
    c
}

/// PD towards the hold goal of the experiment (q = 0.5 rad), with gravity
/// left to the gains: a good answer.
fn good(state: &StateMsg, received_ns: u64) -> CommandMsg {
    let mut c = CommandMsg::answering(state, received_ns);
    for i in 0..2 {
        c.tau[i] = 100.0 * (0.5 - state.q[i]) - 7.0 * state.qd[i];
    }
    c
}

/// `run --external-controller` of a copy of the experiment with `clock`;
/// the test answers every state, and for states 100..110 first writes a
/// rogue command (lockstep: then, after a pause in which the plant reads
/// it, the good answer; realtime: the rogue command only). Returns run's
/// output, the plant's JSON summary and the log's events.
fn rogue_run(tag: &str, clock: &str) -> (Output, serde_json::Value, Vec<Event>) {
    let _g = serial();
    let dir = scratch_dir(&format!("inert-{tag}"));
    let (cfg, name) = experiment_copy(&dir, CONFIG, tag, NO_WATCHDOG);
    let log = dir.join("run.mcap");
    let json = dir.join("json");
    let run = Command::new(EXE)
        .arg("run")
        .arg(&cfg)
        .args(["--external-controller", "--clock", clock, "--duration", "1"])
        .arg("--out")
        .arg(&log)
        .arg("--json-dir")
        .arg(&json)
        .current_dir(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run starts");
    let mut link = ControllerLink::new(LinkSetup {
        experiment: name,
        run: None,
        node_name: "rogue".into(),
        expect: Expect::FirstState { dof: Some(2) },
        period_ns: None,
        strategy: WaitStrategy::Event,
        telemetry: None,
        attach_timeout_ns: 20_000_000_000,
    })
    .unwrap_or_else(|e| panic!("{e}"));
    let lockstep = clock == "lockstep";
    loop {
        match link.wait().unwrap_or_else(|e| panic!("{e}")) {
            Next::State { state, received_ns } => {
                let rogue_tick = (100..110).contains(&state.seq);
                if rogue_tick {
                    let mut r = rogue(&state, received_ns);
                    link.send(&state, &mut r, |_| {}).unwrap();
                    if !lockstep {
                        continue;
                    }
                    // Let the lockstep plant read (and refuse) it first.
                    std::thread::sleep(Duration::from_millis(30));
                }
                let mut c = good(&state, received_ns);
                let flow = link.send(&state, &mut c, |_| {}).unwrap();
                if flow == torqueloop::process::loops::Flow::Stop {
                    break;
                }
            }
            Next::Idle => {}
            Next::Stop => break,
        }
    }
    let ticks = link.ticks();
    link.finish(None)
        .unwrap_or_else(|e| panic!("the test's controller: {e}"));
    // Lockstep answers every state (and the rogue ones twice); realtime
    // may skip states when this test is slow, never all of them.
    if lockstep {
        assert!(ticks >= 1010, "answered {ticks} states");
    } else {
        assert!(ticks > 0, "answered no state");
    }
    let o = finish(run, Duration::from_secs(60));
    let t = std::fs::read_to_string(json.join("plant.json"))
        .unwrap_or_else(|e| panic!("plant.json: {e}\n{}", text(&o)));
    let plant: serde_json::Value = serde_json::from_str(&t).unwrap();
    let ev = events(&log);
    (o, plant, ev)
}

fn check(o: &Output, plant: &serde_json::Value, events: &[Event]) {
    let s = &plant["summary"];
    // The run was not stopped by the rogue STOP …
    assert!(o.status.success(), "{}", text(o));
    assert_eq!(plant["interrupted"], false, "{plant}");
    assert_eq!(s["ticks"].as_u64(), Some(1000), "{s}");
    // … its torque was neither applied nor rejected (it is not a command
    // for this plant at all) …
    assert_eq!(s["out_of_range_commands"].as_u64(), Some(0), "{s}");
    assert_eq!(s["safe_mode_entries"].as_u64(), Some(0), "{s}");
    // … the refusals are counted and in the log as events.
    let refused = plant["refused_commands"]
        .as_u64()
        .expect("refused_commands");
    assert!((1..=10).contains(&refused), "{plant}");
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    assert!(
        kinds.contains(&"command_refused"),
        "no command_refused event: {kinds:?}"
    );
    let e = events.iter().find(|e| e.kind == "command_refused").unwrap();
    assert!(e.detail.contains("STOP"), "{e:?}");
    assert!(kinds.contains(&"end"), "the log is complete: {kinds:?}");
}

#[test]
fn a_refused_stop_does_not_end_a_lockstep_run_and_is_logged() {
    let (o, plant, events) = rogue_run("lock", "lockstep");
    check(&o, &plant, &events);
}

#[test]
fn a_refused_stop_does_not_end_a_realtime_run_and_is_logged() {
    let (o, plant, events) = rogue_run("rt", "realtime");
    check(&o, &plant, &events);
}
