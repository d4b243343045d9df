//! IPC tests. Every test uses its own experiment name (pid + tag), so tests
//! running in parallel, or a second `cargo test` at the same time, never see
//! each other's services.

use std::sync::{Arc, Barrier};
use std::thread;

use super::names::{COMMAND_SLOTS, SERVICE_PREFIX, ServiceNames};
use super::*;
use crate::rt::{WaitStrategy, now_ns};

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

fn experiment(tag: &str) -> String {
    format!("t{}-{}", std::process::id(), tag)
}

/// The run id of the tests' runs of `exp` (one run per experiment).
fn run_of(exp: &str) -> RunId {
    RunId(experiment_hash(exp))
}

fn endpoint(exp: &str, node: &str) -> Endpoint {
    Endpoint::builder(exp)
        .run(run_of(exp))
        .node_name(node)
        .create()
        .unwrap()
}

fn state(seq: u64) -> StateMsg {
    let mut s = StateMsg::with_dof(2).unwrap();
    s.seq = seq;
    s.t_plant = seq as f64 * 1e-3;
    s.set_q(&[seq as f64, -(seq as f64)]).unwrap();
    s
}

#[test]
fn experiment_name_validation() {
    assert!(validate_experiment_name("pd_sweep-01").is_ok());
    assert!(validate_experiment_name(&"a".repeat(64)).is_ok());
    for bad in ["", "a/b", "with space", "ünï", "x.y", "semi;colon"] {
        assert!(
            matches!(
                validate_experiment_name(bad),
                Err(IpcError::InvalidExperimentName { .. })
            ),
            "{bad:?} accepted"
        );
    }
    assert!(validate_experiment_name(&"a".repeat(65)).is_err());
    assert!(Endpoint::builder("no/slash").create().is_err());
    assert!(
        Endpoint::builder("no/slash")
            .run(RunId(1))
            .create()
            .is_err()
    );
}

#[test]
fn service_names() {
    let n = ServiceNames::for_run("exp1", RunId(0xab)).unwrap();
    let run = "00000000000000ab";
    assert_eq!(n.state, format!("{SERVICE_PREFIX}/exp1/{run}/state"));
    assert_eq!(n.command, format!("torqueloop/exp1/{run}/command"));
    assert_eq!(n.state_event, format!("torqueloop/exp1/{run}/state_event"));
    assert_eq!(
        n.command_event,
        format!("torqueloop/exp1/{run}/command_event")
    );
    assert_eq!(n.log_plant, format!("torqueloop/exp1/{run}/log/plant"));
    assert_eq!(n.log_ack, format!("torqueloop/exp1/{run}/log/ack"));
    assert_eq!(
        super::names::legacy_state_name("exp1").unwrap(),
        "torqueloop/exp1/state"
    );
}

#[test]
fn two_runs_of_one_experiment_do_not_meet() {
    let exp = experiment("tworuns");
    let (a, b) = (RunId(1), RunId(2));
    let ep = |run, node| {
        Endpoint::builder(&exp)
            .run(run)
            .node_name(node)
            .create()
            .unwrap()
    };
    let plant_a = ep(a, "plant-a");
    let plant_b = ep(b, "plant-b");
    // Both plants get the one writer of their own run's state.
    let pa = plant_a.state_publisher().unwrap();
    let pb = plant_b.state_publisher().unwrap();
    let ctrl_a = ep(a, "ctrl-a");
    let sa = ctrl_a.state_subscriber().unwrap();
    pb.publish(&state(7)).unwrap();
    assert_eq!(sa.try_latest(), None, "run a sees nothing of run b");
    pa.publish(&state(3)).unwrap();
    assert_eq!(sa.try_latest().map(|s| s.seq), Some(3));
    assert_eq!(super::run::runs_of(&exp).unwrap(), [a, b]);
    // By experiment name alone: refused, naming both runs.
    let e = Endpoint::builder(&exp).create().unwrap_err();
    assert!(matches!(e, IpcError::SeveralRuns { .. }), "{e}");
    assert!(e.is_bad_input());
    let text = e.to_string();
    assert!(
        text.contains(&a.to_string()) && text.contains(&b.to_string()),
        "{text}"
    );
    drop((pb, plant_b));
    // One run left: attaching by name finds it.
    let by_name = Endpoint::builder(&exp).node_name("probe").create().unwrap();
    assert_eq!(by_name.run(), a);
}

#[test]
fn attaching_by_name_to_no_run_is_refused() {
    let e = Endpoint::builder(&experiment("norun"))
        .create()
        .unwrap_err();
    assert!(matches!(e, IpcError::NoRun { .. }), "{e}");
    assert!(e.is_bad_input());
}

#[test]
fn a_protocol_2_client_finds_the_legacy_announcement_with_version_3() {
    // What a version-2 client does: open the state blackboard at
    // torqueloop/<exp>/state (the same slot type) and read its entry.
    use super::ports::slot::StateSlot;
    use iceoryx2::prelude::PortFactory as _;
    let exp = experiment("legacy");
    let plant = endpoint(&exp, "plant");
    let _p = plant.state_publisher().unwrap();
    let node = super::endpoint::node_without_cleanup(
        &iceoryx2::node::node_name::NodeName::new("old-client").unwrap(),
        "old client",
    )
    .unwrap();
    let name = super::names::service_name(&format!("{SERVICE_PREFIX}/{exp}/state")).unwrap();
    let svc = node
        .service_builder(&name)
        .blackboard_opener::<u32>()
        .open()
        .expect("the legacy announcement exists");
    let reader = svc.reader_builder().create().unwrap();
    let slot: StateSlot = *reader.entry::<StateSlot>(&0).unwrap().get();
    let msg = <StateMsg as super::ports::slot::Sealed>::msg(&slot);
    let g = <StateMsg as super::ports::slot::Sealed>::generation(&slot);
    assert!(g.count > 0, "a late joiner of version 2 takes it as new");
    assert_eq!(msg.protocol_version, PROTOCOL_VERSION);
    assert_eq!(PROTOCOL_VERSION, 3);
    assert_eq!(msg.experiment_hash, experiment_hash(&exp));
    assert_eq!(svc.dynamic_config().number_of_writers(), 0);
}

/// Plant and controller in two threads (each with its own node, like two
/// processes), lockstep: the plant publishes state k and waits for the
/// answer to k; the controller answers every state until FINAL.
fn round_trip(tag: &str, strategy: WaitStrategy) {
    const N: u64 = 50;
    let exp = experiment(tag);
    let ready = Arc::new(Barrier::new(2));

    let controller = {
        let exp = exp.clone();
        let ready = ready.clone();
        thread::spawn(move || {
            let ep = endpoint(&exp, "controller");
            let (states, commands) = ep.controller_ports().unwrap();
            ready.wait();
            let mut answered = 0u64;
            loop {
                let now = now_ns();
                match states.wait(strategy, now + 50_000, now + 2 * S) {
                    WaitOutcome::Received(s) => {
                        assert_eq!(s.q(), &[s.seq as f64, -(s.seq as f64)]);
                        let mut cmd = CommandMsg::answering(&s, now_ns());
                        cmd.set_tau(&[2.0 * s.seq as f64, 1.0]).unwrap();
                        commands.publish_now(&cmd).unwrap();
                        answered += 1;
                        if s.is_final() {
                            return answered;
                        }
                    }
                    other => panic!("controller: {other:?} after {answered} answers"),
                }
            }
        })
    };

    let ep = endpoint(&exp, "plant");
    let (states, commands) = ep.plant_ports().unwrap();
    ready.wait();
    for k in 0..N {
        let mut s = state(k);
        if k == N - 1 {
            s.set_flags(state_flags::FINAL);
        }
        let t_pub = states.publish_now(&s).unwrap();
        match commands.wait_for_answer(k, 2, strategy, t_pub + 50_000, t_pub + 2 * S) {
            WaitOutcome::Received(c) => {
                assert_eq!(c.answers_seq, k);
                assert_eq!(c.tau(), &[2.0 * k as f64, 1.0]);
                assert!(c.t_state_received_ns >= t_pub);
                assert!(c.t_sent_ns >= c.t_state_received_ns);
            }
            other => panic!("plant: {other:?} waiting for answer {k}"),
        }
    }
    assert_eq!(controller.join().unwrap(), N);
    assert_eq!(commands.received(), N);
}

#[test]
fn round_trip_event() {
    round_trip("rt-event", WaitStrategy::Event);
}

#[test]
fn round_trip_spin() {
    round_trip("rt-spin", WaitStrategy::Spin);
}

#[test]
fn round_trip_hybrid() {
    round_trip("rt-hybrid", WaitStrategy::Hybrid { margin_ns: 20_000 });
}

#[test]
fn every_strategy_times_out_without_publisher() {
    let ep = endpoint(&experiment("timeout"), "controller");
    let states = ep.state_subscriber().unwrap();
    let commands = ep.command_subscriber().unwrap();
    for strategy in [
        WaitStrategy::Event,
        WaitStrategy::Spin,
        WaitStrategy::Hybrid { margin_ns: MS },
    ] {
        let t0 = now_ns();
        let out = states.wait(strategy, t0 + 2 * MS, t0 + 3 * MS);
        assert!(out.is_timeout(), "{strategy:?}: {out:?}");
        assert!(now_ns() >= t0 + 3 * MS);
        assert!(
            commands
                .wait_for_answer_timeout(0, 2, strategy, 2 * MS)
                .is_timeout()
        );
    }
}

#[test]
fn stop_token_terminates_every_strategy() {
    let ep = endpoint(&experiment("stop"), "controller");
    let states = ep.state_subscriber().unwrap();
    ep.stop_token().request_stop();
    for strategy in [
        WaitStrategy::Event,
        WaitStrategy::Spin,
        WaitStrategy::hybrid_default(),
    ] {
        let now = now_ns();
        let out = states.wait(strategy, now + S, now + 10 * S);
        assert!(out.is_terminated(), "{strategy:?}: {out:?}");
    }
}

#[test]
fn stop_from_another_thread_wakes_a_blocked_event_wait() {
    let ep = endpoint(&experiment("stop-async"), "controller");
    let states = ep.state_subscriber().unwrap();
    let token = ep.stop_token();
    let stopper = thread::spawn(move || {
        thread::sleep(std::time::Duration::from_millis(20));
        token.request_stop();
    });
    let t0 = now_ns();
    let out = states.wait_timeout(WaitStrategy::Event, 10 * S);
    assert!(out.is_terminated(), "{out:?}");
    assert!(now_ns() - t0 < 5 * S);
    stopper.join().unwrap();
}

#[test]
fn try_latest_keeps_newest_and_counts_skipped() {
    let ep = endpoint(&experiment("latest"), "both");
    let publisher = ep.state_publisher().unwrap();
    let subscriber = ep.state_subscriber().unwrap();
    assert!(subscriber.try_latest().is_none());
    assert!(subscriber.peek().is_none());
    for k in 0..5 {
        publisher.publish(&state(k)).unwrap();
    }
    let s = subscriber.try_latest().unwrap();
    assert_eq!(s, state(4));
    assert_eq!(subscriber.last_skipped(), 4);
    assert!(subscriber.try_latest().is_none());
    assert_eq!(subscriber.peek().map(|s| s.seq), Some(4));
    publisher.publish(&state(5)).unwrap();
    assert_eq!(subscriber.try_latest().map(|s| s.seq), Some(5));
    assert_eq!(subscriber.last_skipped(), 0);
    assert_eq!(subscriber.skipped(), 4);
    assert_eq!(subscriber.received(), 2);
    assert_eq!(publisher.published(), 6);
}

/// Issue 23 item 4: a command that fails the handshake is inert. Protocol
/// version 7, 99 DOF and STOP: refused and counted, and its STOP is not
/// obeyed; a good STOP afterwards is.
#[test]
fn a_refused_command_is_inert_flags_included() {
    let ep = endpoint(&experiment("inert"), "both");
    let publisher = ep.command_publisher().unwrap();
    let subscriber = ep.command_subscriber().unwrap();
    let mut rogue = CommandMsg::with_dof(1).unwrap();
    rogue.protocol_version = 7;
    rogue.dof = 99;
    rogue.answers_seq = 4;
    rogue.flags = command_flags::STOP;
    rogue.tau[0] = 1e9;
    publisher.publish(&rogue).unwrap();
    assert!(subscriber.try_receive_answer(4, 2).is_none());
    assert!(!subscriber.stop_requested(), "a refused STOP was obeyed");
    assert_eq!(subscriber.refused(), 1);
    assert_eq!(
        subscriber.last_refusal(),
        Some(Refusal {
            controller_version: 7,
            controller_dof: 99,
            plant_version: PROTOCOL_VERSION,
            plant_dof: 2,
        })
    );
    assert_eq!((subscriber.received(), subscriber.ignored()), (0, 0));
    // The right version with another DOF is refused too, STOP and all.
    rogue.protocol_version = PROTOCOL_VERSION;
    rogue.answers_seq = 5;
    publisher.publish(&rogue).unwrap();
    assert!(subscriber.try_receive_answer(5, 2).is_none());
    assert!(!subscriber.stop_requested());
    assert_eq!(subscriber.refused(), 2);
    // A STOP that passes the handshake is a stop request.
    rogue.dof = 2;
    rogue.answers_seq = 6;
    publisher.publish(&rogue).unwrap();
    assert!(subscriber.try_receive_answer(6, 2).is_none());
    assert!(subscriber.stop_requested());
    assert_eq!(subscriber.refused(), 2);
}

#[test]
fn stale_answers_are_ignored() {
    let ep = endpoint(&experiment("stale"), "both");
    let publisher = ep.command_publisher().unwrap();
    let subscriber = ep.command_subscriber().unwrap();
    let answer = |seq: u64| {
        let mut c = CommandMsg::with_dof(1).unwrap();
        c.protocol_version = PROTOCOL_VERSION;
        c.answers_seq = seq;
        c.tau[0] = seq as f64;
        c
    };
    publisher.publish(&answer(1)).unwrap();
    assert!(subscriber.try_receive_answer(2, 1).is_none());
    assert_eq!(subscriber.ignored(), 1);
    // Consumed: asking for 1 now finds nothing new.
    assert!(subscriber.try_receive_answer(1, 1).is_none());
    publisher.publish(&answer(2)).unwrap();
    assert_eq!(
        subscriber.try_receive_answer(2, 1).map(|c| c.tau[0]),
        Some(2.0)
    );
    assert!(subscriber.try_receive_answer(2, 1).is_none());
    let out = subscriber.wait_for_answer_timeout(3, 1, WaitStrategy::Spin, MS);
    assert!(out.is_timeout());
}

#[test]
fn experiments_are_isolated() {
    let a = endpoint(&experiment("iso-a"), "a");
    let b = endpoint(&experiment("iso-b"), "b");
    let pub_a = a.state_publisher().unwrap();
    let sub_a = a.state_subscriber().unwrap();
    let sub_b = b.state_subscriber().unwrap();
    pub_a.publish(&state(42)).unwrap();
    assert_eq!(sub_a.try_latest().map(|s| s.seq), Some(42));
    assert!(sub_b.try_latest().is_none());
    assert!(sub_b.wait_timeout(WaitStrategy::Event, 2 * MS).is_timeout());
    assert_eq!(a.state_writers(), 1);
    assert_eq!(b.state_writers(), 0);
    assert_eq!(a.state_readers(), 1);
    assert_eq!(b.state_readers(), 1);
}

#[test]
fn late_subscriber_gets_latest_state_but_no_old_command() {
    let exp = experiment("late");
    let plant = endpoint(&exp, "plant");
    let states = plant.state_publisher().unwrap();
    states.publish(&state(6)).unwrap();
    states.publish(&state(7)).unwrap();
    let controller = endpoint(&exp, "controller");
    let commands = controller.command_publisher().unwrap();
    commands
        .publish(&CommandMsg::answering(&state(7), 0))
        .unwrap();

    let recorder = endpoint(&exp, "recorder");
    let late_states = recorder.state_subscriber().unwrap();
    let late_commands = recorder.command_subscriber().unwrap();
    assert_eq!(late_states.try_latest().map(|s| s.seq), Some(7));
    assert_eq!(late_states.last_skipped(), 0);
    // A command published before subscribing belongs to the past.
    assert!(late_commands.try_receive_answer(7, 2).is_none());
    assert_eq!(late_commands.peek().map(|c| c.answers_seq), Some(7));
}

#[test]
fn one_writer_per_data_service() {
    let exp = experiment("writers");
    let a = endpoint(&exp, "plant-a");
    let b = endpoint(&exp, "plant-b");
    let _states = a.state_publisher().unwrap();
    assert!(matches!(
        b.state_publisher(),
        Err(IpcError::WriterExists { .. })
    ));
    // Readers are not limited to one.
    let _r1 = a.state_subscriber().unwrap();
    let _r2 = b.state_subscriber().unwrap();
}

#[test]
fn restarted_writer_is_seen_as_new() {
    let exp = experiment("restart");
    let reader_ep = endpoint(&exp, "controller");
    let states = reader_ep.state_subscriber().unwrap();
    {
        let plant = endpoint(&exp, "plant");
        let p = plant.state_publisher().unwrap();
        p.publish(&state(10)).unwrap();
        assert_eq!(states.try_latest().map(|s| s.seq), Some(10));
    }
    // The plant restarts (new writer, counting from 1 again).
    let plant = endpoint(&exp, "plant");
    let p = plant.state_publisher().unwrap();
    p.publish(&state(0)).unwrap();
    assert_eq!(states.try_latest().map(|s| s.seq), Some(0));
    assert_eq!(states.last_skipped(), 0);
}

#[test]
fn endpoint_without_events_degrades_to_spinning() {
    let exp = experiment("noevents");
    let ep = Endpoint::builder(&exp)
        .run(run_of(&exp))
        .events(false)
        .create()
        .unwrap();
    let publisher = ep.state_publisher().unwrap();
    let subscriber = ep.state_subscriber().unwrap();
    assert!(!subscriber.has_events());
    assert!(
        subscriber
            .wait_timeout(WaitStrategy::Event, MS)
            .is_timeout()
    );
    publisher.publish(&state(3)).unwrap();
    let got = subscriber.wait_timeout(WaitStrategy::Event, S).received();
    assert_eq!(got.map(|s| s.seq), Some(3));
}

#[test]
fn endpoint_installs_termination_handler() {
    let _ep = endpoint(&experiment("sig"), "sig");
    assert!(termination::termination_handler_installed());
    // Never set by the tests (it is process-wide).
    assert!(!termination_requested());
}

#[test]
fn monitor_sees_the_peer_come_and_leave() {
    let exp = experiment("monitor");
    let ep = endpoint(&exp, "controller");
    let token = ep.stop_token();
    let monitor = PeerMonitor::spawn(
        ep.names(),
        Peer::Plant,
        std::time::Duration::from_millis(1),
        Some(token.clone()),
    )
    .unwrap();
    let wait = |f: &dyn Fn() -> bool| {
        let t0 = now_ns();
        while !f() && now_ns() - t0 < 5 * S {
            thread::sleep(std::time::Duration::from_millis(1));
        }
        f()
    };
    assert_eq!(monitor.writers(), 0);
    {
        let plant = endpoint(&exp, "plant");
        let _states = plant.state_publisher().unwrap();
        assert!(wait(&|| monitor.writers() == 1));
        assert!(!token.is_stop_requested());
    }
    // The plant left cleanly: a departure, not a death; the wait is ended.
    assert!(wait(&|| monitor.departures() == 1));
    assert_eq!(monitor.deaths(), 0);
    assert!(token.is_stop_requested());
    assert!(monitor.polls() > 0);
}

#[test]
fn existing_services_lists_what_an_experiment_holds() {
    let exp = experiment("exist");
    assert!(existing_services(&exp).unwrap().is_empty());
    {
        let _ep = endpoint(&exp, "both");
        let names = existing_services(&exp).unwrap();
        for s in ["state", "command", "state_event", "command_event"] {
            assert!(
                names.contains(&format!("{SERVICE_PREFIX}/{exp}/{}/{s}", run_of(&exp))),
                "{s} in {names:?}"
            );
        }
    }
    assert!(existing_services(&exp).unwrap().is_empty());
}

#[test]
fn commands_are_read_from_whichever_entry_the_controller_holds() {
    // A controller that exits cleanly releases its entry; the next one
    // takes the first free entry again and is received.
    let exp = experiment("entries");
    let plant = endpoint(&exp, "plant");
    let commands = plant.command_subscriber().unwrap();
    for round in 0..3u64 {
        let ctrl = endpoint(&exp, "controller");
        let p = ctrl.command_publisher().unwrap();
        let mut c = CommandMsg::with_dof(1).unwrap();
        c.protocol_version = PROTOCOL_VERSION;
        c.answers_seq = round;
        p.publish(&c).unwrap();
        assert_eq!(
            commands.try_receive_answer(round, 1).map(|c| c.answers_seq),
            Some(round)
        );
        assert_eq!(commands.active_entry(), 0);
    }
    assert_eq!(commands.received(), 3);
}

// The test above needs a second blackboard entry to re-attach to.
const _: () = assert!(COMMAND_SLOTS >= 2);
