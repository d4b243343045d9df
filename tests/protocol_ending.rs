//! docs/PROTOCOL.md §4.4 and §4.5 as the program does them, with a real
//! plant process and a client in this test:
//!
//! - a lockstep plant that refuses the only controller (another protocol
//!   version) ends at once with exit 2, and so does `run`, instead of
//!   waiting out its attach timeout;
//! - STOP in lockstep takes the place of the awaited answer: the plant
//!   re-publishes the state it waited on (same `seq`) marked FINAL, with
//!   nothing missed;
//! - STOP in realtime: the tick that reads it counts as missed and its state
//!   is FINAL;
//! - STOP before the start: the plant ends without a first tick and without
//!   a FINAL state; its state writer disappears.

mod common;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{NO_WATCHDOG, experiment_copy, scratch_dir, serial, wait_until};
use torqueloop::client::{Client, ClientOptions};
use torqueloop::config::{ClockMode, Overrides};
use torqueloop::ipc::{CommandMsg, Endpoint, PROTOCOL_VERSION, command_flags, state_flags};
use torqueloop::log::ros::{self, PlantTiming};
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

fn spawn(cmd: &mut Command) -> Child {
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("torqueloop starts")
}

/// Waits for `child` at most `limit` (a guard against a hang: then it is
/// killed and the test fails); also returns how long it took.
fn finish(mut child: Child, limit: Duration, who: &str) -> (Output, Duration) {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("{who} did not finish within {limit:?}: {}", text(&o));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let took = t0.elapsed();
    (child.wait_with_output().unwrap(), took)
}

fn lockstep() -> Overrides {
    Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Overrides::default()
    }
}

/// `torqueloop plant` of `cfg` alone, waiting up to 30 s for a controller.
fn plant(cfg: &Path, dir: &Path, clock: &str, duration: &str) -> Child {
    spawn(
        Command::new(EXE)
            .args(["plant", "--config"])
            .arg(cfg)
            .args(["--clock", clock, "--duration", duration])
            .args(["--attach-timeout", "30"])
            .current_dir(dir),
    )
}

/// The `plant: … ticks …, N missed commands` figures of the plant's output.
fn plant_line(out: &str) -> &str {
    out.lines()
        .find(|l| l.starts_with("plant: ") && l.contains(" ticks ("))
        .unwrap_or_else(|| panic!("no plant summary in\n{out}"))
}

#[test]
fn a_refused_lockstep_controller_ends_the_run_at_once_with_exit_2() {
    let _g = serial();
    let dir = scratch_dir("proto-refused");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "refused", "");
    let run = spawn(
        Command::new(EXE)
            .arg("run")
            .arg(&cfg)
            .args([
                "--clock",
                "lockstep",
                "--no-record",
                "--external-controller",
            ])
            .args(["--attach-timeout", "30"])
            .current_dir(&dir),
    );
    // A controller of another protocol version that does not check the
    // plant's: it answers state 0 with its own version.
    // The run this test's plant is the clock master of (waited for).
    let joined = torqueloop::ipc::run::join_run(&name, None, Duration::from_secs(20)).unwrap();
    let ep = Endpoint::builder(&name)
        .run(joined.id)
        .node_name("old_client")
        .events(true)
        .create()
        .unwrap();
    let (states, commands) = ep.controller_ports().unwrap();
    assert!(
        wait_until(Duration::from_secs(20), || states.peek().is_some()),
        "no state 0"
    );
    let s0 = states.peek().unwrap();
    let mut c = CommandMsg::zeroed();
    c.answers_seq = s0.seq;
    c.dof = s0.dof;
    c.protocol_version = PROTOCOL_VERSION + 5;
    commands.publish_now(&c).unwrap();
    let t0 = Instant::now();
    // Well inside the 30 s attach timeout (a guard, not a timing bound).
    let (o, took) = finish(run, Duration::from_secs(20), "run");
    eprintln!(
        "a refused lockstep controller: run exited {:?} {:?} after the command",
        o.status,
        t0.elapsed().max(took)
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(
            "the plant refused the controller's command at tick 0: the controller speaks \
             torqueloop protocol version {}, the plant version {PROTOCOL_VERSION}",
            PROTOCOL_VERSION + 5
        )),
        "{}",
        text(&o)
    );
    assert!(
        err.contains("plant refused the configuration"),
        "{}",
        text(&o)
    );
    assert!(!err.contains("no controller attached"), "{}", text(&o));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stop_in_lockstep_republishes_the_awaited_state_as_final_with_nothing_missed() {
    let _g = serial();
    let dir = scratch_dir("proto-stop-lockstep");
    let (cfg, _) = experiment_copy(&dir, CONFIG, "stoplock", "");
    let p = plant(&cfg, &dir, "lockstep", "10");
    let mut client =
        Client::connect(ClientOptions::config(&cfg).overrides(lockstep()).log(false)).unwrap();
    let tau = vec![0.0; client.dof()];
    let mut awaited = None;
    while let Some(tick) = client.next_tick().unwrap() {
        assert!(!tick.is_final(), "the run ended before the STOP");
        if tick.seq() == 50 {
            awaited = Some(tick.seq());
            break; // not answered
        }
        tick.answer(&tau).unwrap();
    }
    assert_eq!(awaited, Some(50));
    client.stop().unwrap();
    let (seq, fin) = client
        .next_tick()
        .unwrap()
        .map(|last| (last.seq(), last.is_final()))
        .expect("the final state");
    assert_eq!(
        (seq, fin),
        (50, true),
        "state 50 again, marked final (seq, final)"
    );
    let (o, _) = finish(p, Duration::from_secs(20), "the plant");
    let _ = client.finish();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let line = plant_line(&out);
    assert!(
        line.starts_with("plant: 50 ticks (") && line.contains(" 0 missed commands"),
        "{line}"
    );
    assert!(line.ends_with(", interrupted"), "{line}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stop_before_the_start_ends_the_plant_without_a_final_state() {
    let _g = serial();
    let dir = scratch_dir("proto-stop-start");
    let (cfg, name) = experiment_copy(&dir, CONFIG, "stopstart", "");
    let p = plant(&cfg, &dir, "realtime", "10");
    // The run this test's plant is the clock master of (waited for).
    let joined = torqueloop::ipc::run::join_run(&name, None, Duration::from_secs(20)).unwrap();
    let ep = Endpoint::builder(&name)
        .run(joined.id)
        .node_name("stopper")
        .events(true)
        .create()
        .unwrap();
    let (states, commands) = ep.controller_ports().unwrap();
    assert!(
        wait_until(Duration::from_secs(20), || states.peek().is_some()),
        "no state 0"
    );
    let s0 = states.peek().unwrap();
    assert_eq!(s0.seq, 0);
    let mut c = CommandMsg::zeroed();
    c.answers_seq = s0.seq;
    c.dof = s0.dof;
    c.protocol_version = PROTOCOL_VERSION;
    c.flags = command_flags::STOP;
    commands.publish_now(&c).unwrap();
    // Watch every state until the plant's writer is gone.
    let mut finals = 0;
    let mut newest_seq = 0;
    let gone = wait_until(Duration::from_secs(20), || {
        if let Some(s) = states.peek() {
            newest_seq = newest_seq.max(s.seq);
            finals += u32::from(s.flags & state_flags::FINAL != 0);
        }
        ep.state_writers() == 0
    });
    assert!(gone, "the plant's state writer is still there");
    let (o, _) = finish(p, Duration::from_secs(20), "the plant");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_eq!((newest_seq, finals), (0, 0), "no tick, no FINAL state");
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let line = plant_line(&out);
    assert!(line.starts_with("plant: 0 ticks ("), "{line}");
    assert!(line.ends_with(", interrupted"), "{line}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stop_in_realtime_makes_the_tick_that_reads_it_missed_and_final() {
    let _g = serial();
    let dir = scratch_dir("proto-stop-rt");
    let (cfg, _) = experiment_copy(&dir, CONFIG, "stoprt", NO_WATCHDOG);
    let log = dir.join("stoprt.mcap");
    let run = spawn(
        Command::new(EXE)
            .arg("run")
            .arg(&cfg)
            .args([
                "--clock",
                "realtime",
                "--duration",
                "20",
                "--external-controller",
            ])
            .arg("--out")
            .arg(&log)
            .current_dir(&dir),
    );
    let realtime = Overrides {
        clock: Some(ClockMode::Realtime),
        duration: Some(20.0),
        ..Overrides::default()
    };
    // Event waits: the test's thread does not spin on a shared machine
    // (late answers are missed ones, which the check below tolerates).
    let mut client = Client::connect(
        ClientOptions::config(&cfg)
            .overrides(realtime)
            .wait(WaitStrategy::Event),
    )
    .unwrap();
    let tau = vec![0.0; client.dof()];
    let mut stopped_after = None;
    while let Some(tick) = client.next_tick().unwrap() {
        assert!(!tick.is_final(), "the run ended before the STOP");
        let seq = tick.seq();
        tick.answer(&tau).unwrap();
        if seq >= 300 {
            stopped_after = Some(seq);
            break;
        }
    }
    let stopped_after = stopped_after.expect("the run ended before tick 300");
    // After the STOP nothing more is written: the states are only read.
    client.stop().unwrap();
    let mut final_seq = None;
    while let Some(tick) = client.next_tick().unwrap() {
        if tick.is_final() {
            final_seq = Some(tick.seq());
            break;
        }
    }
    let final_seq = final_seq.expect("a FINAL state");
    let _ = client.finish();
    let (o, _) = finish(run, Duration::from_secs(30), "run");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // The log's per-tick timing: the last tick is FINAL and missed.
    let bytes = std::fs::read(&log).unwrap();
    let mut timing: Vec<PlantTiming> = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == ros::TOPIC_PLANT_TIMING {
            timing.push(ros::decode(&m.data).unwrap());
        }
    }
    let last = timing.last().expect("timing records");
    assert_eq!(last.seq, final_seq);
    assert!(last.state_flags & state_flags::FINAL != 0, "{last:?}");
    assert!(
        last.missed,
        "the tick that read the STOP applied a command (stopped after answering state \
         {stopped_after}; {} ticks logged)",
        timing.len()
    );
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(plant_line(&out).ends_with(", interrupted"), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}
